"""Lost samples bridged: a hole in the sample sequence filled at the nominal period.

A pressure message lost on the way (a datagram, a CAN frame, a /clock message
whose sample then repeats a time and is skipped) leaves a hole. The derivative
filter's taps and the lift detector's blocks count samples, so without a
bridge one lost sample shifts every later sample's place in those windows
(measured: one message in 1000 lost moved 2 of 188 lifts of an hour by 1.2 %
and 2.2 %), and four in a row (20 ms) are a gap that restarts the filter and
drops the lift in progress.

Times alone do not say that a sample is missing: live under sim time each
sample's time is the /clock published before it, which carries the player's
lateness times the rate, so one late message shows a hole that the next one
closes. The rule counts instead. The phase φ_i = t_i − i·P (P the nominal
period, i the sample's place in the sequence) rises by n·P for good where n
samples are missing. At an interval of at least `HOLE_PERIODS` periods, the
median phase of the `SIDE` samples after it less that of the `SIDE` before it,
in whole periods, is the number missing (at most what the interval holds): a
late message, or a stall of up to two periods caught up in a burst, moves
fewer than half of either median's samples and counts nothing. A hole of up to
`BRIDGE_S` between finite samples gets that many samples, spread evenly over it
and linearly interpolated (the arm's signals change little in 50 ms beside the
filter's 0.25 s window); a longer one, or one beside an invalid sample, stays a
gap. The same rule runs over a record offline (`bridge`) and sample by sample
live (`StreamingBridge`, which holds the `SIDE` samples after a hole: at most
that many periods of latency, and only there), on the samples each sees.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

BRIDGE_S = 0.05
"""The longest hole bridged [s] (ten samples at 200 Hz)."""
HOLE_PERIODS = 1.5
"""An interval of at least this many periods may hide missing samples."""
SIDE = 5
"""Samples on each side of a hole whose median phases count what is missing."""


def missing(before: np.ndarray, after: np.ndarray, interval_s: float, period_s: float) -> int:
    """How many samples are missing in a hole of `interval_s`, from the times of the samples
    before it (oldest first, the last one just before the hole) and after it (the first one just
    after)."""
    if before.size == 0 or after.size == 0:
        return 0
    phase_before = np.median(before - np.arange(1 - before.size, 1) * period_s)
    phase_after = np.median(after - np.arange(1, after.size + 1) * period_s)
    counted = int(np.rint((phase_after - phase_before) / period_s))
    return max(0, min(counted, int(np.rint(interval_s / period_s)) - 1))


def _fill(t_a: float, t_b: float, x_a: np.ndarray, x_b: np.ndarray,
          n: int) -> tuple[np.ndarray, np.ndarray]:
    """n samples evenly spaced strictly between (t_a, x_a) and (t_b, x_b), linearly
    interpolated."""
    f = np.arange(1, n + 1, dtype=float) / (n + 1)
    return t_a + (t_b - t_a) * f, x_a + (x_b - x_a) * f[:, None]


def _bridgeable(interval_s: float, period_s: float, x_a: np.ndarray, x_b: np.ndarray,
                max_s: float) -> bool:
    return bool(HOLE_PERIODS * period_s <= interval_s <= max_s
                and np.all(np.isfinite(x_a)) and np.all(np.isfinite(x_b)))


def bridge(t: np.ndarray, x: np.ndarray, rate_hz: float,
           max_s: float = BRIDGE_S) -> tuple[np.ndarray, np.ndarray, int]:
    """Offline: the samples t (N,), x (N, k) with their holes bridged (module docstring), and how
    many samples were filled in. The phases before a hole count only from the last time the
    stream went back."""
    t = np.asarray(t, dtype=float)
    period = 1.0 / rate_hz
    if t.shape[0] < 2:
        return t, x, 0
    dt = np.diff(t)
    candidates = np.flatnonzero((dt >= HOLE_PERIODS * period) & (dt <= max_s))
    if candidates.size == 0:
        return t, x, 0
    back = np.flatnonzero(dt < 0.0) + 1
    t_parts, x_parts, lo, filled = [], [], 0, 0
    for i in candidates.tolist():
        if not _bridgeable(float(dt[i]), period, x[i], x[i + 1], max_s):
            continue
        since = int(back[np.searchsorted(back, i, side='right') - 1]) if back.size and \
            back[0] <= i else 0
        n = missing(t[max(i - SIDE + 1, since):i + 1], t[i + 1:i + 1 + SIDE], float(dt[i]),
                    period)
        if n == 0:
            continue
        ti, xi = _fill(float(t[i]), float(t[i + 1]), x[i], x[i + 1], n)
        t_parts += [t[lo:i + 1], ti]
        x_parts += [x[lo:i + 1], xi]
        lo, filled = i + 1, filled + n
    if not filled:
        return t, x, 0
    t_parts.append(t[lo:])
    x_parts.append(x[lo:])
    return np.concatenate(t_parts), np.concatenate(x_parts), filled


@dataclass
class StreamingBridge:
    """Live: `bridge` sample by sample. `push(t, x)` returns the samples it releases, in order
    (filled ones included); `flush()` those held for a hole when the input pauses or ends."""

    rate_hz: float
    max_s: float = BRIDGE_S
    filled: int = 0
    """Samples filled in so far."""
    _before: deque[float] = field(default_factory=lambda: deque(maxlen=SIDE))
    _last: tuple[float, np.ndarray] | None = None
    _held: list[tuple[float, np.ndarray]] = field(default_factory=list)

    def push(self, t: float, x: np.ndarray) -> list[tuple[float, np.ndarray]]:
        self._held.append((t, x))
        return self._drain(final=False)

    def flush(self) -> list[tuple[float, np.ndarray]]:
        return self._drain(final=True)

    def _drain(self, final: bool) -> list[tuple[float, np.ndarray]]:
        out: list[tuple[float, np.ndarray]] = []
        period = 1.0 / self.rate_hz
        while self._held:
            t, x = self._held[0]
            last = self._last
            if last is not None and _bridgeable(t - last[0], period, last[1], x, self.max_s):
                if len(self._held) < SIDE and not final:
                    break
                after = np.array([h[0] for h in self._held[:SIDE]])
                n = missing(np.array(self._before), after, t - last[0], period)
                if n:
                    ti, xi = _fill(last[0], t, last[1], x, n)
                    out += zip(ti.tolist(), xi, strict=True)
                    self.filled += n
            if last is not None and t < last[0]:
                self._before.clear()
            self._held.pop(0)
            self._before.append(t)
            self._last = (t, x)
            out.append((t, x))
        return out

    def reset(self) -> None:
        """Forget the stream (nothing may be held: call after flushing)."""
        self._before.clear()
        self._last = None
        self._held = []


__all__ = ['BRIDGE_S', 'HOLE_PERIODS', 'SIDE', 'StreamingBridge', 'bridge', 'missing']
