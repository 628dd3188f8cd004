"""Sample times that see through sender stalls (`nodes.timing`); the clock check (`nodes.inputs`).

No DDS: the streams are built here, as a stalling player or a real gap makes them.
"""

from __future__ import annotations

import numpy as np
import pytest

from excavator_payload.nodes import inputs
from excavator_payload.nodes.inputs import ClockCheck
from excavator_payload.nodes.timing import RESUME_COUNT, SampleTimes

T = 0.005
GAP = 3.0


def _run(times: np.ndarray, **kwargs) -> tuple[np.ndarray, np.ndarray, SampleTimes]:
    """Push every time; (released times, released item indices, the SampleTimes)."""
    st: SampleTimes[int] = SampleTimes(T, GAP, **kwargs)
    out = [pair for k, t in enumerate(times) for pair in st.push(float(t), k)]
    return np.array([t for t, _ in out]), np.array([k for _, k in out]), st


def _stalled(recorded: np.ndarray, at: int, stall_s: float, burst_dt: float = 1e-4) -> np.ndarray:
    """The clock a per-message player gives: samples due in a stall of stall_s after sample `at`
    go out in one burst when it ends, each with the player's time then."""
    t = recorded.copy()
    resume = recorded[at] + stall_s
    late = np.flatnonzero((recorded > recorded[at]) & (recorded < resume))
    t[late] = resume + burst_dt * np.arange(len(late))
    after = late[-1] + 1 if len(late) else at + 1
    t[after:] = np.maximum(t[after:], t[late[-1]] + burst_dt if len(late) else t[after:])
    return t


def test_a_steady_stream_passes_untouched() -> None:
    rng = np.random.default_rng(1)
    recorded = 100.0 + np.cumsum(T + rng.normal(0, 2e-4, 2000))
    out, items, st = _run(recorded)
    np.testing.assert_array_equal(out, recorded)
    np.testing.assert_array_equal(items, np.arange(2000))
    assert st.stalls == 0 and st.gaps == 0 and st.holding == 0


@pytest.mark.parametrize('stall_s', [0.02, 0.08, 0.4])
def test_a_stall_caught_up_in_a_burst_is_evened_out(stall_s: float) -> None:
    recorded = 100.0 + T * np.arange(1000)
    played = _stalled(recorded, 300, stall_s)
    assert np.diff(played).max() > GAP * T  # the times alone show a gap
    out, items, st = _run(played)
    np.testing.assert_array_equal(items, np.arange(1000))
    assert np.diff(out).max() <= GAP * T and np.all(np.diff(out) > 0)
    assert st.stalls == 1 and st.gaps == 0
    hole = (items > 300) & (out <= played[300] + stall_s + 1e-3)
    np.testing.assert_allclose(out[hole], recorded[hole], atol=T)  # close to when they were due


def test_a_real_gap_is_passed_on_after_the_pace_resumes() -> None:
    recorded = 100.0 + T * np.arange(1000)
    kept = np.ones(1000, dtype=bool)
    kept[400:410] = False  # ten samples lost
    times = recorded[kept]
    out, items, st = _run(times)
    np.testing.assert_array_equal(out, times)  # its own times: downstream sees the gap
    assert st.gaps == 1 and st.stalls == 0 and st.holding == 0
    assert np.diff(out).max() == pytest.approx(11 * T)


def test_a_gap_of_three_samples_is_not_taken_for_a_slow_sender() -> None:
    """A hole short by three samples stays a gap even when the samples after it keep coming."""
    recorded = 100.0 + T * np.arange(600)
    times = np.delete(recorded, [200, 201, 202])
    out, _, st = _run(times)
    np.testing.assert_array_equal(out, times)
    assert st.gaps == 1 and st.stalls == 0


def test_a_sender_a_little_slow_still_catches_up() -> None:
    recorded = 100.0 + 1.015 * T * np.arange(800)  # 1.5 % slower than the model
    played = _stalled(recorded, 300, 0.06)
    out, _, st = _run(played)
    assert st.stalls == 1 and st.gaps == 0 and np.diff(out).max() <= GAP * T


def test_time_going_back_while_holding_releases_and_goes_on() -> None:
    recorded = 100.0 + T * np.arange(300)
    times = np.concatenate(
        [recorded[:100], [recorded[99] + 0.05], recorded[:50]]
    )  # a hole, then a loop
    out, items, st = _run(times)
    np.testing.assert_array_equal(items, np.arange(len(times)))
    np.testing.assert_array_equal(out, times)


def test_held_samples_are_released_when_the_input_goes_silent() -> None:
    now = [0.0]
    st: SampleTimes[int] = SampleTimes(T, GAP, clock=lambda: now[0])
    for k in range(50):
        assert st.push(100.0 + k * T, k) == [(100.0 + k * T, k)]
    assert st.push(101.0, 50) == []  # a hole: held
    assert st.flush_idle() == [] and st.holding == 1
    now[0] = 0.6
    assert st.flush_idle() == [(101.0, 50)] and st.holding == 0 and st.gaps == 1


def test_resume_count_intervals_end_the_wait() -> None:
    st: SampleTimes[int] = SampleTimes(T, GAP)
    for k in range(10):
        st.push(100.0 + k * T, k)
    start = 100.0 + 9 * T + 0.1
    released = []
    for k in range(RESUME_COUNT + 1):
        released += st.push(start + k * T, 10 + k)
    assert [k for _, k in released] == list(range(10, 11 + RESUME_COUNT)) and st.gaps == 1


# --- the clock check ---------------------------------------------------------------------------


def _judged(observations: list[tuple[bool, float]]) -> str:
    check = ClockCheck()
    check.clocks = 1
    for own, lag in observations:
        check.observe(own, lag)
    return check.verdict()


def test_a_clock_before_each_message_is_per_message() -> None:
    rng = np.random.default_rng(2)
    seen = [(bool(rng.random() > 0.01), float(rng.exponential(5e-5))) for _ in range(300)]
    assert _judged(seen) == 'per_message'


def _timer_seen(
    clock_hz: float, rate: float, phase_s: float, jitter_s: float
) -> list[tuple[bool, float]]:
    """What the check sees of pressures at 200 Hz x rate (wall, from phase_s, each late by up to
    jitter_s as a player is) under a /clock timer at clock_hz: own clock or not, and the lag."""
    rng = np.random.default_rng(3)
    ticks = np.arange(0.0, 12.0, 1.0 / clock_hz)
    sent = phase_s + np.arange(0.0, 10.0, 1.0 / (200.0 * rate)) + rng.uniform(0.0, jitter_s, 1)
    sent = sent + rng.exponential(jitter_s / 4, len(sent)) if jitter_s else sent
    seen, last = [], -1
    for t in sent:
        k = int(np.searchsorted(ticks, t, side='right')) - 1
        seen.append((k != last, float(t - ticks[k])))
        last = k
    return seen[-inputs.CLOCK_WINDOW :]


@pytest.mark.parametrize(
    'clock_hz, rate',
    [
        (40.0, 1.0),
        (100.0, 1.0),
        (40.0, 4.0),
        (100.0, 4.0),
        (100.0, 0.5),
        (100.0, 0.25),
        (1.0, 1.0),
        (10.0, 0.1),
    ],
)
@pytest.mark.parametrize('phase_s', [0.0033, 0.0071])
def test_a_timer_clock_is_a_timer(clock_hz: float, rate: float, phase_s: float) -> None:
    assert _judged(_timer_seen(clock_hz, rate, phase_s, jitter_s=0.004)) == 'timer'


def test_a_timer_locked_just_ahead_of_each_message_gives_it_its_time() -> None:
    """The one case the check cannot tell (a 100 Hz timer at rate 0.5, ticks a fixed 1 ms before
    every message): then each message does get a /clock of its own, 1 ms x 0.5 before its time."""
    seen = _timer_seen(100.0, 0.5, phase_s=0.001, jitter_s=0.0)
    assert all(own for own, _ in seen) and max(lag for _, lag in seen) < inputs.TIMER_LAG_S
    assert _judged(seen) == 'per_message'


def test_the_problem_names_the_fix() -> None:
    check = ClockCheck()
    check.clocks = 1
    for _ in range(200):
        check.observe(False, 0.01)
    line = check.problem('/excavator/hydraulics/pressures')
    assert line is not None and inputs.CLOCK_FIX in line and '\n' not in line
    none = ClockCheck()
    none.before_clock()
    assert none.verdict() == 'none' and inputs.CLOCK_FIX in (none.problem('/p') or '')
    assert ClockCheck().problem('/p') is None
