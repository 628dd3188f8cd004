"""Rates and accelerations of the link angles, offline and online alike.

The paper (section 5.1) fits smoothing splines to the angles and takes their
derivatives; it names the acceleration estimate as a main error source. The
suite's default is a fixed-lag Savitzky–Golay differentiator: a local
polynomial fit over a window of 2L+1 samples, evaluated at its centre. It is
an FIR filter, so the very same coefficients run over a whole bag offline and
sample by sample in a node, where the estimate for sample n is ready at n + L
(the fixed lag, `lag_s`). Acceleration comes from differentiating the gyro
rates (their constant bias drops out), rates from differentiating the angles
(unbiased). `smoothing_spline` keeps the paper's method for comparison
(Table 4).
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

GAP_FACTOR = 3.0
"""A spacing above this many nominal periods splits a stream into segments."""


@dataclass(frozen=True)
class SavitzkyGolay:
    """Fixed-lag local-polynomial smoother and differentiator.

    window_s: length of the fit window [s]; order: polynomial order;
    rate_hz: nominal sample rate. Lag = half the window.
    """

    rate_hz: float = 200.0
    window_s: float = 0.25
    order: int = 3

    @property
    def half(self) -> int:
        return max(round(self.window_s * self.rate_hz / 2.0), (self.order + 2) // 2)

    @property
    def length(self) -> int:
        return 2 * self.half + 1

    @property
    def lag_s(self) -> float:
        return self.half / self.rate_hz

    def coefficients(self, deriv: int) -> np.ndarray:
        """FIR taps (oldest sample first) for the deriv-th derivative at the window centre."""
        return savgol_taps(self.length, self.order, deriv, 1.0 / self.rate_hz)

    def apply(self, t: np.ndarray, x: np.ndarray, deriv: int) -> np.ndarray:
        """The deriv-th derivative of x (N,) or (N,k) at every sample; NaN near edges and gaps."""
        x = np.asarray(x, dtype=float)
        squeeze = x.ndim == 1
        x2 = x[:, None] if squeeze else x
        out = np.full_like(x2, np.nan)
        taps = self.coefficients(deriv)
        for lo, hi in segments(t, self.rate_hz):
            if hi - lo < self.length:
                continue
            seg = x2[lo:hi]
            for k in range(seg.shape[1]):
                out[lo + self.half:hi - self.half, k] = np.convolve(seg[:, k],
                                                                    taps[::-1], mode='valid')
        return out[:, 0] if squeeze else out


def segments(t: np.ndarray, rate_hz: float) -> list[tuple[int, int]]:
    """[lo, hi) index ranges of t without a gap longer than GAP_FACTOR periods."""
    t = np.asarray(t, dtype=float)
    if t.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(t) > GAP_FACTOR / rate_hz) + 1
    edges = np.concatenate(([0], breaks, [t.size]))
    return [(int(a), int(b)) for a, b in itertools.pairwise(edges)]


@dataclass
class StreamingSavitzkyGolay:
    """The same filter as samples arrive: the estimate for each sample comes L steps later.

    Gives exactly `SavitzkyGolay.apply` for the same samples (one FIR window per output, the
    same taps); a gap resets it. `push_block` takes the samples of a block at once (one numpy
    pass for all of them), `push` one.
    """

    filt: SavitzkyGolay
    derivs: tuple[int, ...] = (0, 1)
    _hist: np.ndarray | None = field(default=None, init=False, repr=False)
    _last_t: float | None = field(default=None, init=False, repr=False)
    _taps: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._taps = np.stack([self.filt.coefficients(d) for d in self.derivs])

    def reset(self) -> None:
        self._hist = None
        self._last_t = None

    def push(self, t: float, x: np.ndarray) -> np.ndarray | None:
        """Add a sample (k,) taken at t; returns (len(derivs), k) for sample t − lag, or None."""
        out, ready = self.push_block(np.array([t], dtype=float),
                                     np.asarray(x, dtype=float).reshape(1, -1))
        return out[0] if ready[0] else None

    def push_block(self, t: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Add samples (m, k) taken at t (m,): (m, len(derivs), k) estimates, row i for the
        sample L before sample i, and (m,) whether row i is one (not while the window fills,
        at the start and after a gap)."""
        n = self.filt.length
        m = t.shape[0]
        out = np.empty((m, len(self.derivs), x.shape[1]))
        ready = np.zeros(m, dtype=bool)
        if m == 0:
            return out, ready
        gap = np.diff(t, prepend=t[0] if self._last_t is None else self._last_t) > (
            GAP_FACTOR / self.filt.rate_hz)
        hist = None if gap[0] else self._hist
        cuts = [0, *(np.flatnonzero(gap[1:]) + 1).tolist(), m]
        for k, (lo, hi) in enumerate(itertools.pairwise(cuts)):
            hist = hist if k == 0 else None
            data = x[lo:hi] if hist is None else np.concatenate((hist, x[lo:hi]))
            first = data.shape[0] - (hi - lo)  # where sample lo is in data
            if data.shape[0] >= n:
                done = max(n - 1, first)  # the first sample of data whose window is full
                rows, (s0, s1) = data.shape[0] - done, data.strides
                windows = np.lib.stride_tricks.as_strided(
                    data[done - n + 1:], (rows, n, x.shape[1]), (s0, s0, s1), writeable=False)
                out[lo + done - first:hi] = np.einsum('dl,wlk->wdk', self._taps, windows)
                ready[lo + done - first:hi] = True
            self._hist = hist = data[max(len(data) - (n - 1), 0):].copy()
        self._last_t = float(t[-1])
        return out, ready


def savgol_taps(length: int, order: int, deriv: int, delta: float) -> np.ndarray:
    """Savitzky–Golay taps for the deriv-th derivative at the centre of an odd window (oldest
    first), as `scipy.signal.savgol_coeffs(length, order, deriv, delta, use='dot')` makes them:
    the minimum-norm solution of A·c = deriv!/delta^deriv·e_deriv, A the window's Vandermonde
    rows. In numpy, because importing scipy.signal loads most of scipy (optimize, stats,
    sparse) into every node.
    """
    if deriv > order:
        return np.zeros(length)
    half = length // 2
    a = np.arange(-half, length - half, dtype=float) ** np.arange(order + 1, dtype=float)[:, None]
    y = np.zeros(order + 1)
    y[deriv] = math.factorial(deriv) / delta ** deriv
    return np.linalg.lstsq(a, y, rcond=None)[0]


def smoothing_spline(t: np.ndarray, x: np.ndarray,
                     lam: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The paper's method (section 5.1): a smoothing spline of x(t) and its first two derivatives.

    lam None picks the smoothing by generalised cross-validation. Each gap-free
    segment is fitted on its own.
    """
    from scipy.interpolate import make_smoothing_spline  # offline only: the nodes never load scipy

    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    out = [np.full_like(x, np.nan) for _ in range(3)]
    rate = 1.0 / np.median(np.diff(t)) if t.size > 1 else 1.0
    for lo, hi in segments(t, rate):
        if hi - lo < 10:
            continue
        tt = t[lo:hi]
        keep = np.concatenate(([True], np.diff(tt) > 0))
        spline = make_smoothing_spline(tt[keep], x[lo:hi][keep], lam=lam)
        for d in range(3):
            out[d][lo:hi] = spline(tt, nu=d) if d else spline(tt)
    return out[0], out[1], out[2]
