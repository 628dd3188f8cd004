"""Tests of excavator_payload.bridging: samples missing in a hole filled in, late messages not.

The streams are built here: lost samples, a late message, a stall caught up in a
burst (as a player under sim time makes them), invalid samples, a time going back.
"""
from __future__ import annotations

import numpy as np
import pytest

from excavator_payload.bridging import BRIDGE_S, SIDE, StreamingBridge, bridge

RATE = 200.0
P = 1.0 / RATE


def _stream(n: int = 400) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(n) * P
    return t, np.column_stack([np.sin(2 * t), 3.0 + t])


def test_samples_lost_in_a_row_are_filled_at_their_times_and_the_rest_left() -> None:
    t_full, x_full = _stream()
    lost = np.zeros(len(t_full), dtype=bool)
    lost[120:124] = True  # four in a row (20 ms): bridged
    lost[50] = True  # one: left as it is (as a sender's lateness looks)
    lost[200:215] = True  # 75 ms: a gap
    lost[300:304] = True  # beside an invalid sample: a gap
    x_full[304] = np.nan
    t, x = t_full[~lost], x_full[~lost]
    tb, xb, filled = bridge(t, x, RATE)
    assert filled == 4 and len(tb) == len(t) + 4 and np.all(np.diff(tb) > 0)
    back = [120, 121, 122, 123]
    at = np.searchsorted(tb, t_full[back] - 1e-9)
    np.testing.assert_allclose(tb[at], t_full[back], atol=1e-12)
    np.testing.assert_allclose(xb[at, 1], x_full[back, 1], atol=1e-12)  # linear: exact
    # linear interpolation's error bound max|x''| h² / 8 over the hole h (5 periods here)
    np.testing.assert_allclose(xb[at, 0], x_full[back, 0], atol=4.0 * (5 * P) ** 2 / 8)
    holes = np.diff(tb) > 1.5 * P
    assert np.count_nonzero(holes) == 3 and np.diff(tb).max() > BRIDGE_S
    same_t, _, none = bridge(t_full, x_full, RATE)
    assert none == 0 and same_t is t_full


def test_a_late_message_and_a_stall_caught_up_are_not_missing_samples() -> None:
    t, x = _stream()
    jittered = t.copy()
    jittered[100] += 2.5 * P  # one message late: a hole of 3.5 periods, closed by the next
    jittered[200:203] += np.array([3.0, 2.0, 1.0]) * P  # a stall of three periods, then a burst
    tb, _, filled = bridge(jittered, x, RATE)
    assert filled == 0 and tb is jittered
    # ...and four samples really lost beside that late message: only they are filled in
    lost = np.ones(len(t), dtype=bool)
    lost[250:254] = False
    tb, _, filled = bridge(jittered[lost], x[lost], RATE)
    assert filled == 4 and np.allclose(tb[np.searchsorted(tb, t[250:254] - 1e-9)], t[250:254])


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_streaming_releases_what_bridge_gives(seed: int) -> None:
    """Live and offline decide alike: random losses, jitter, NaN, a time going back."""
    rng = np.random.default_rng(seed)
    t = np.arange(3000) * P + rng.normal(0.0, 0.15 * P, 3000)
    t[1500:] -= 2.0  # the stream goes back (a bag looped)
    keep = rng.random(3000) > 0.02
    keep[rng.integers(0, 3000, 8)[:, None] + np.arange(4)] = False  # some runs of four
    x = rng.normal(size=(3000, 3))
    x[rng.integers(0, 3000, 10)] = np.nan
    t, x = t[keep], x[keep]
    tb, xb, filled = bridge(t, x, RATE)
    live = StreamingBridge(RATE)
    out: list[tuple[float, np.ndarray]] = []
    for k in range(len(t)):
        released = live.push(float(t[k]), x[k])
        assert len(live._held) <= SIDE
        out += released
    out += live.flush()
    assert filled > 20 and live.filled == filled and len(out) == len(tb)
    np.testing.assert_array_equal(np.array([o[0] for o in out]), tb)
    np.testing.assert_array_equal(np.array([o[1] for o in out]), xb)


def test_streaming_holds_only_after_a_hole() -> None:
    live = StreamingBridge(RATE)
    t, x = _stream(30)
    assert [len(live.push(float(t[k]), x[k])) for k in range(10)] == [1] * 10
    # a hole of four: the next SIDE samples are held, then released with the four filled in
    counts = [len(live.push(float(t[k]), x[k])) for k in range(14, 14 + SIDE)]
    assert counts == [0] * (SIDE - 1) + [SIDE + 4] and live.filled == 4
    assert live.flush() == []
