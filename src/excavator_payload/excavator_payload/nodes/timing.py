"""Sample times live: a hole that the next samples fill is a stall of the sender, not a gap.

A sample's time live is when it was received, or in sim time the /clock published before
it. Both carry the sender's delays. `ros2 bag play --clock-topics T` publishes, before
each message of T, the player's clock as read at that moment: the recorded time plus how
late the player is, times the rate. A player (or a sensor driver) that stalls for S
seconds sends what fell due meanwhile in one burst after it, so the sample times show a
hole of S × rate followed by samples microseconds apart, then the normal pace again.
Nothing is missing; a gap check on the times alone would restart the derivative filter
and drop the lift in progress for it (measured here: a Python player on a loaded 2-core
machine stalls 13 ms at its 99th percentile, and at rate 4 a stall of 2.5 ms is already
a three-period hole).

`SampleTimes` tells the two apart by counting. After a hole longer than `gap_factor`
periods it holds the samples that follow until either their number accounts for the time
elapsed since the last sample before the hole (within half a period: the sender caught
up, and the held samples get times spread evenly over the hole, i.e. their recorded
pace), or the normal pace has resumed for `resume_count` intervals without catching up
(a real gap: the samples go on with their own times, and downstream sees the gap as
before). Counting uses the nominal period (the model's), with `RATE_SLACK` per sample
for a sender a little off it; an estimate from the times themselves is biased by
the very bursts it should see through (a replay that starts late begins with one).
In the normal course nothing is held and every time is passed on as it came.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Generic, TypeVar

Item = TypeVar('Item')

RESUME_COUNT = 5
"""Intervals of normal pace (each at least half a period) after which a hole not caught up
is a gap."""
MAX_HELD = 4000
"""The most samples held while waiting for a hole to be caught up (20 s at 200 Hz)."""
RATE_SLACK = 0.02
"""A hole counts as caught up when at most 0.5 + min(RATE_SLACK × n, 0.5) samples short after n."""
IDLE_RELEASE_S = 0.5
"""Held samples whose input then stays silent this long (wall clock) are released as they came."""


@dataclass
class SampleTimes(Generic[Item]):
    """Streaming sample times with stall bursts evened out (see the module docstring).

    `push(t, item)` returns the (time, item) pairs that this sample releases, in order, each
    with the time to use; `flush_idle()` those left waiting when the input went silent.
    """

    period_s: float
    gap_factor: float
    resume_count: int = RESUME_COUNT
    clock: Callable[[], float] = time.monotonic
    stalls: int = 0
    """Holes caught up by the samples after them (sender stalls, evened out)."""
    gaps: int = 0
    """Holes not caught up (real gaps, passed on)."""
    _last: float | None = None
    _anchor: float | None = None
    _held: list[tuple[float, Item]] = field(default_factory=list)
    _held_at: float = 0.0

    @property
    def holding(self) -> int:
        """How many samples wait for a hole to be caught up."""
        return len(self._held)

    def push(self, t: float, item: Item) -> list[tuple[float, Item]]:
        if self._held:
            return self._push_held(t, item)
        last = self._last
        if last is not None and t > last and t - last > self.gap_factor * self.period_s:
            self._anchor = last
            self._held = [(t, item)]
            self._held_at = self.clock()
            return []
        self._last = t
        return [(t, item)]

    def _push_held(self, t: float, item: Item) -> list[tuple[float, Item]]:
        anchor = self._anchor
        assert anchor is not None
        if t <= anchor:
            out = self._release()
            return out + self.push(t, item)
        self._held.append((t, item))
        self._held_at = self.clock()
        n = len(self._held)
        period = self.period_s
        if (t - anchor) / period - n <= 0.5 + min(RATE_SLACK * n, 0.5):
            self.stalls += 1
            step = (t - anchor) / n
            out = [(anchor + (k + 1) * step, it) for k, (_, it) in enumerate(self._held)]
            out[-1] = (t, out[-1][1])
            self._held = []
            self._last = t
            return out
        last = [tt for tt, _ in self._held[-self.resume_count - 1 :]]
        resumed = (
            len(last) > self.resume_count
            and min(b - a for a, b in itertools.pairwise(last)) >= 0.5 * period
        )
        if resumed or n >= MAX_HELD:
            self.gaps += 1
            return self._release()
        return []

    def _release(self) -> list[tuple[float, Item]]:
        """Everything held, with its own times (a real gap, or time going back)."""
        out, self._held = self._held, []
        if out:
            self._last = out[-1][0]
        return out

    def flush_idle(self, idle_s: float = IDLE_RELEASE_S) -> list[tuple[float, Item]]:
        """What is held, as it came, once no sample has arrived for idle_s (wall clock)."""
        if self._held and self.clock() - self._held_at >= idle_s:
            self.gaps += 1
            return self._release()
        return []

    def reset(self) -> None:
        """Forget the stream (nothing may be held: call after releasing)."""
        self._last = self._anchor = None
        self._held = []


__all__ = ['IDLE_RELEASE_S', 'MAX_HELD', 'RATE_SLACK', 'RESUME_COUNT', 'SampleTimes']
