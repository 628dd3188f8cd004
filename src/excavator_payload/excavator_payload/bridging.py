"""Lost samples bridged: a hole in the sample sequence filled at the nominal period.

Pressure messages lost on the way (datagrams, CAN frames, /clock messages
whose samples then repeat a time and are skipped) leave a hole. A hole longer
than `derivatives.GAP_FACTOR` periods is a gap: it restarts the derivative
filter and drops the lift in progress (measured: four samples lost in a row,
20 ms, inside every lift of the cycles bag dropped every lift). Bridged, it
costs the lift nothing measurable: the missing samples are filled in, spread
evenly over the hole and linearly interpolated (the arm's signals change
little in 50 ms beside the filter's 0.25 s window).

Times alone do not say how many samples are missing: live under sim time each
sample's time is the /clock published before it, which carries the player's
lateness times the rate. The rule counts instead. The phase φ_i = t_i − i·P
(P the nominal period, i the sample's place in the sequence) rises by n·P for
good where n samples are missing. At a hole of more than `HOLE_PERIODS`
periods, the median phase of the `SIDE` samples after it less that of the
`SIDE` before it, in whole periods, is the number missing (at most what the
interval holds, and only if the step is within `MARGIN` of a whole number); a
hole of up to `BRIDGE_S` between finite samples gets them, a longer one, or one
beside an invalid sample, stays a gap. Shorter holes (one or two samples) are
left as they are, online as offline: a sender's lateness that steps by a
period looks the same as one lost sample, and a bridge that guessed wrong live
would part the online samples from the offline ones. The same rule runs over a
record offline (`bridge`) and sample by sample live (`StreamingBridge`, which
holds the `SIDE` samples after a hole: that many periods of latency, only
there), on the samples each sees.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from excavator_payload.derivatives import GAP_FACTOR

BRIDGE_S = 0.05
"""The longest hole bridged [s] (ten samples at 200 Hz)."""
HOLE_PERIODS = GAP_FACTOR
"""A hole of more than this many periods (a gap otherwise) is bridged."""
SIDE = 7
"""Samples on each side of a hole whose median phases count what is missing."""
MARGIN = 0.35
"""A phase step farther than this many periods from a whole number is no clear count: nothing
is filled in (a loss shows a clean step; a sender's jitter and stalls seldom do)."""


def missing(before: np.ndarray, after: np.ndarray, interval_s: float, period_s: float) -> int:
    """How many samples are missing in a hole of `interval_s`, from the times of the samples
    before it (oldest first, the last one just before the hole) and after it (the first one just
    after)."""
    if before.size == 0 or after.size == 0:
        return 0
    phase_before = np.median(before - np.arange(1 - before.size, 1) * period_s)
    phase_after = np.median(after - np.arange(1, after.size + 1) * period_s)
    step = (phase_after - phase_before) / period_s
    counted = int(np.rint(step))
    if abs(step - counted) > MARGIN:
        return 0
    return max(0, min(counted, int(np.rint(interval_s / period_s)) - 1))


def _fill(t_a: float, t_b: float, x_a: np.ndarray, x_b: np.ndarray,
          n: int) -> tuple[np.ndarray, np.ndarray]:
    """n samples evenly spaced strictly between (t_a, x_a) and (t_b, x_b), linearly
    interpolated."""
    f = np.arange(1, n + 1, dtype=float) / (n + 1)
    return t_a + (t_b - t_a) * f, x_a + (x_b - x_a) * f[:, None]


def _bridgeable(interval_s: float, rate_hz: float, x_a: np.ndarray, x_b: np.ndarray,
                max_s: float) -> bool:
    """A hole the nodes would take for a gap (the same test as theirs), not too long, between
    finite samples."""
    return bool(HOLE_PERIODS / rate_hz < interval_s <= max_s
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
    candidates = np.flatnonzero((dt > HOLE_PERIODS / rate_hz) & (dt <= max_s))
    if candidates.size == 0:
        return t, x, 0
    back = np.flatnonzero(dt < 0.0) + 1
    t_parts, x_parts, lo, filled = [], [], 0, 0
    for i in candidates.tolist():
        if not _bridgeable(float(dt[i]), rate_hz, x[i], x[i + 1], max_s):
            continue
        went_back = int(np.searchsorted(back, i, side='right'))
        since = int(back[went_back - 1]) if went_back else 0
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
            if last is not None and _bridgeable(t - last[0], self.rate_hz, last[1], x,
                                                self.max_s):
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


__all__ = ['BRIDGE_S', 'HOLE_PERIODS', 'MARGIN', 'SIDE', 'StreamingBridge', 'bridge', 'missing']
