"""One pressure transducer stuck while the others live (issue 13): found within
`frozen_timeout_s` by the ingest's guard, named, its samples not weighed; nothing is stuck when
every channel repeats (a machine at rest with quantised readings) or when none does."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from std_msgs.msg import Float64MultiArray

from excavator_payload.bags import TYPESTORE, Topics
from excavator_payload.nodes.conversions import BadMessage, decode_pressures
from excavator_payload.nodes.diagnostics import ERROR, key_values
from excavator_payload.nodes.faults import PRESSURE_CHANNELS, PressureGuard, StuckChannels

REPO = Path(__file__).resolve().parents[1]
CYCLES = REPO / 'bags' / 'cycles'
TIMEOUT = 0.5


def _feed(stuck: StuckChannels, rows: np.ndarray, dt: float = 0.005) -> list[list[int]]:
    return [stuck.stuck(row.tolist(), k * dt) for k, row in enumerate(rows)]


def test_a_channel_holding_its_value_while_the_others_change_is_stuck() -> None:
    rng = np.random.default_rng(1)
    rows = 1e7 + rng.normal(0.0, 1e3, (400, 6))
    rows[100:, 2] = rows[100, 2]
    got = _feed(StuckChannels(TIMEOUT), rows)
    first = next(k for k, s in enumerate(got) if s)
    assert got[first] == [2] and (first - 100) * 0.005 == pytest.approx(TIMEOUT, abs=0.006)
    assert all(s == [2] for s in got[first:])


def test_every_channel_repeating_or_none_repeating_is_not_stuck() -> None:
    rng = np.random.default_rng(2)
    live = 1e7 + rng.normal(0.0, 1e3, (400, 6))
    assert not any(_feed(StuckChannels(TIMEOUT), live))
    still = np.repeat(live[:1], 400, axis=0)
    assert not any(_feed(StuckChannels(TIMEOUT), still))
    assert not any(_feed(StuckChannels(0.0), np.where(np.arange(6) == 3, 1e7, live)))


def test_a_stuck_channel_recovers_when_it_changes_and_time_going_back_starts_afresh() -> None:
    rng = np.random.default_rng(3)
    rows = 1e7 + rng.normal(0.0, 1e3, (400, 6))
    rows[50:250, 4] = rows[50, 4]
    got = _feed(StuckChannels(TIMEOUT), rows)
    assert got[249] == [4] and not any(got[250:])
    stuck = StuckChannels(TIMEOUT)
    _feed(stuck, rows[:249])
    assert stuck.stuck(rows[249].tolist(), 0.0) == []  # the receive time went back: a new stream


@pytest.mark.parametrize('channel', range(6))
def test_the_guard_names_the_stuck_channel(channel: int) -> None:
    guard = PressureGuard(scale=1.0, frozen_timeout_s=TIMEOUT)
    rng = np.random.default_rng(channel)
    rows = 1e7 + rng.normal(0.0, 1e3, (300, 6))
    rows[:, channel] = rows[0, channel]
    reasons = []
    for k, row in enumerate(rows):
        try:
            guard.check(row.tolist(), k * 0.005)
        except BadMessage as exc:
            reasons.append((k, exc.reason))
    assert reasons and {r for _, r in reasons} == {f'stuck_{PRESSURE_CHANNELS[channel]}'}
    assert reasons[0][0] * 0.005 == pytest.approx(TIMEOUT, abs=0.006)
    assert guard.stuck_now == (PRESSURE_CHANNELS[channel],)


def _messages() -> list[tuple[str, bytes, float]]:
    with AnyReader([CYCLES], default_typestore=TYPESTORE) as reader:
        return [(c.topic, bytes(raw), t * 1e-9) for c, t, raw in reader.messages()]


@pytest.mark.slow
@pytest.mark.parametrize('channel', [0, 3])
def test_in_the_pipeline_no_mass_while_one_channel_is_stuck(params_yaml: Path,
                                                             channel: int) -> None:
    """The cycles bag through the three nodes in process, channel `channel` stuck for 3 s from
    28 s (the arm moving, a lift in progress): from frozen_timeout_s (+ one block) after it
    sticks until it moves again no mass is published, the ingest counts the stuck messages and
    reports ERROR naming the channel; the masses come back after it."""
    from test_nodes_pipeline import InProcess

    msgs = _messages()
    t0 = msgs[0][2]
    a, b = t0 + 28.0, t0 + 31.0
    pressures = Topics().pressures
    held = None
    nodes = InProcess(params_yaml, 120 + channel)
    try:
        when: list[float] = []
        levels = []
        for topic, raw, t in msgs:
            if topic == pressures and a <= t < b:
                values = list(decode_pressures(raw))
                held = values[channel] if held is None else held
                values[channel] = held
                raw = bytes(serialize_message(Float64MultiArray(data=values)))
            before = len(nodes.masses)
            nodes.feed(topic, raw, t)
            when.extend([t] * (len(nodes.masses) - before))
            if topic == pressures and a + TIMEOUT + 0.1 < t < b:
                levels.append(nodes.ingest.extra_status())
        when_ = np.array(when)
        assert not np.any((when_ > a + TIMEOUT + 0.1) & (when_ < b)), when_[(when_ > a) & (when_ < b)]
        assert np.any(when_ > b + 1.0)
        name = PRESSURE_CHANNELS[channel]
        counts = key_values(nodes.ingest.health.status())
        assert int(counts[f'bad pressures.stuck_{name}']) > 0.8 * (3.0 - TIMEOUT) * 200
        assert levels and all(x.level == ERROR and name in x.message for x in levels)
    finally:
        nodes.close()
