"""The soak benchmark's own checks: lift matching, and a short soak through payload_pipeline over DDS.

The hour-long run is `make bench` (its figures are benchmarks, not tests); here a few minutes of
simulated cycles prove the machinery counts what it claims to count.
"""
from __future__ import annotations

from pathlib import Path

import pytest

import soak
from excavator_payload.live.processes import private_domain

REPO = Path(__file__).resolve().parents[1]
MACHINE = REPO / 'config' / 'machine.yaml'
TRUTH = [{'start': 10.0, 'end': 16.0, 'mass_kg': 800.0}, {'start': 30.0, 'end': 36.0, 'mass_kg': 800.0},
         {'start': 50.0, 'end': 56.0, 'mass_kg': 800.0}]


def test_every_true_lift_matched_once() -> None:
    got = soak._match_lifts(TRUTH, [(11.0, 15.0, 808.0), (31.0, 35.5, 792.0), (52.0, 57.0, 804.0)])
    assert (got['matched'], got['missed'], got['duplicates'], got['phantoms']) == (3, 0, 0, 0)
    assert got['error_percent']['mean_abs'] == pytest.approx((1.0 + 1.0 + 0.5) / 3)
    assert got['error_percent']['max_abs'] == pytest.approx(1.0)


def test_a_missed_a_duplicated_and_a_phantom_lift_are_counted() -> None:
    reported = [(11.0, 15.0, 808.0), (13.0, 15.5, 790.0), (45.0, 48.0, 300.0), (51.0, 55.0, 800.0)]
    got = soak._match_lifts(TRUTH, reported)
    assert (got['matched'], got['missed'], got['duplicates'], got['phantoms']) == (2, 1, 1, 1)
    assert got['missed_starts_s'] == [30.0] and got['phantom_starts_s'] == [45.0]
    assert got['error_percent']['max_abs'] == pytest.approx(1.0)  # the first report of a lift is its weight


@pytest.mark.dds
@pytest.mark.slow
def test_a_short_soak_reports_every_lift_once_and_loses_nothing(params_yaml: Path) -> None:
    """At 5x: a rate the pipeline sustains here. At 10x it takes 120 % of a core on this machine
    (issue 14's budget), works off a backlog, and its memory growth measures that backlog (2 to
    19 MiB in two runs of the same code), not a leak."""
    fig = soak.soak(MACHINE, params_yaml, hours=0.04, rate=5.0, seed=5, warmup_s=30.0,
                    domain=private_domain(163), log=lambda _m: None)
    print(soak.summary(fig))
    lifts = fig['lifts']
    assert fig['alive'] and fig['exit_codes'] == [0] and fig['tracebacks'] == 0
    assert lifts['true'] >= 5
    assert (lifts['matched'], lifts['missed'], lifts['duplicates'], lifts['phantoms']) == (lifts['true'], 0, 0, 0)
    assert lifts['published'] == lifts['reported'] and lifts['published_equal_logged']
    assert fig['truck_total_kg'] == pytest.approx(fig['sum_of_lifts_kg'], abs=0.01)
    assert fig['messages_lost'] == 0, fig['messages']
    assert all(e == '0' for e in fig['errors'].values()), fig['errors']
    assert len(fig['rss_mib']['series']) >= 3 and fig['rss_mib']['growth'] < 10.0
