"""What the model does not explain: the residual of each decoupled torque row, per sample.

The identified model predicts the empty arm's torques; what remains on the
identification bags is sensor noise plus friction the curve does not follow.
Friction acts through each cylinder's lever, so per row r (τ4, τ34, τ23) and
cylinder k (lever D_rk·∂ℓ_k/∂θ_k into the row, D the decoupling τ4 = τ_4,
τ34 = τ3 − τ4, τ23 = τ2 − τ3), with h_k = exp(−(ℓ̇_k/v_hold)²) how much
cylinder k rests (friction.FrictionShape.resting):

* held: at rest a seal holds whatever force the motion that ended left it,
  anywhere within its static friction. The model predicts the mean; the
  deviation is one random force F_k per rest, the same for every sample of
  that rest: the residual's part s_rk·F̃_k with amplitude
  s_rk = √c_rk,held · h_k · D_rk ∂ℓ_k/∂θ_k and F̃_k of unit variance. It does
  not average away over a rest, so the weighing treats it as a random
  effect (lifts.py), not as noise;
* sliding, and creeping (a rod moving at the speed the rates' noise makes
  uncertain, where the friction curve is least known): independent of the
  rests, with variance (c_rk,slide·(1 − h_k) + c_rk,creep·4h_k(1 − h_k))·lever²,
  plus a constant c_r0 (sensor noise);

all coefficients (N²·m², N²) fitted by non-negative least squares to the
squared residuals of the fit;
* the friction curve's own misfit: the identified curve is not the true one,
  so at a given rod speed it errs the same way every time (the mean residual
  over a band of rod speeds is not zero). Over one weighing, which sees a few
  motions, that is one random force per cylinder, of variance `form` (N²,
  per row and cylinder), from the spread of the residual's means in rod-speed
  bands (less what noise alone would leave), with amplitude
  √form · (1 − h_k) · lever: another random effect of the weighing.

`correlation_s` is each row's integrated
correlation time of the residuals over σ, on the samples where every cylinder
of the row slides: what the weighing needs to add the non-held part of
per-sample variances up into a lift's.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from itertools import pairwise

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
N_FEATURES = 10
"""Per row: the constant, then per cylinder held, sliding and creeping."""
HELD = slice(1, 4)
N_EFFECTS = 6
"""Random effects of a weighing: per cylinder its held force (one per rest), then its curve's
misfit."""
SPEED_BANDS = np.array([-0.4, -0.2, -0.1, -0.05, -0.02, 0.02, 0.05, 0.1, 0.2, 0.4])
"""Rod-speed bands [m/s] over which the friction curve's misfit is measured (sliding samples
only)."""
DECOUPLING = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, -1.0], [1.0, -1.0, 0.0]])
"""D (rows τ4, τ34, τ23; columns the joint torques τ2, τ3, τ4 of the boom, stick, bucket
cylinders)."""
SLIDING = 0.1
"""h below which a cylinder counts as sliding (for the correlation time and the rests'
boundaries)."""
COLUMNS_FROM = 256
"""Samples from which NoiseModel.parts_at works on columns of samples rather than broadcasting."""


def zero_nan(x: Array) -> Array:
    """np.nan_to_num(x) as floats: x itself when it is all finite (a tenth of the cost on the few
    samples a node's call holds), a copy with NaN as 0 and ±inf as the largest floats
    otherwise."""
    x = np.asarray(x, dtype=float)
    if np.isfinite(x).all():
        return x
    out: Array = np.nan_to_num(x)
    return out


@dataclass(frozen=True)
class NoiseModel:
    """Coefficients (3, N_FEATURES) per row, the rows' residual correlation times [s] and v_hold
    [m/s]."""

    coefficients: Array
    correlation_s: Array
    v_hold: float = 0.008
    form: Array = field(default_factory=lambda: np.zeros((3, 3)))
    _held_scale: Array = field(init=False, repr=False, compare=False)
    """√c of the held forces (1, 3, 3), the amplitudes' scale (formed once, not per call)."""
    _form_scale: Array = field(init=False, repr=False, compare=False)
    """√form (1, 3, 3), the curves' misfit amplitudes' scale."""

    def __post_init__(self) -> None:
        c = np.asarray(self.coefficients, dtype=float).reshape(3, N_FEATURES)
        form = np.asarray(self.form, dtype=float).reshape(3, 3)
        if (not np.all(np.isfinite(c)) or np.any(c < 0) or not np.all(np.isfinite(form))
            or np.any(form < 0)):
            raise ValueError('noise coefficients must be finite and non-negative')
        if not self.v_hold > 0:
            raise ValueError('v_hold must be positive')
        object.__setattr__(self, 'coefficients', c)
        object.__setattr__(self, 'form', form)
        object.__setattr__(self, 'correlation_s',
                           np.asarray(self.correlation_s, dtype=float).reshape(3))
        object.__setattr__(self, '_held_scale', np.sqrt(c[None, :, HELD]))
        object.__setattr__(self, '_form_scale', np.sqrt(form[None, :, :]))

    def resting(self, ldot: Array) -> Array:
        """h (N,3) per cylinder."""
        h: Array = np.exp(-(zero_nan(ldot) / self.v_hold) ** 2)
        return h

    def parts(self, jac: Array, ldot: Array) -> tuple[Array, Array]:
        """The independent variance d (N,3) per row and the random effects' amplitudes s (N,3 rows,
        N_EFFECTS): the three cylinders' held forces, then their curves' misfit."""
        return self.parts_at(zero_nan(jac)[:, None, :] * DECOUPLING[None, :, :],
                             self.resting(ldot)[:, None, :])

    def parts_at(self, lever: Array, h: Array) -> tuple[Array, Array]:
        """`parts` from the levers into the rows (N,3,3) and h (N,1,3).

        Many samples (identify's) go row by row and cylinder by cylinder on columns of N: a third
        of the time of broadcasting the (3,3) coefficients, whose inner loops run over three. A
        node's few samples broadcast, in fewer calls. Either way the same products, summed left
        to right (as np.sum over so short an axis).
        """
        c = self.coefficients
        if lever.shape[0] < COLUMNS_FROM:
            slide = 1.0 - h
            t = lever * lever * (c[None, :, 4:7] * slide + c[None, :, 7:10] * (4.0 * h * slide))
            d = np.maximum(c[:, 0] + np.sum(t, axis=2), 1e-12)
            out = np.empty(lever.shape[:2] + (N_EFFECTS,))
            out[:, :, :3] = self._held_scale * h * lever
            out[:, :, 3:] = self._form_scale * slide * lever
            return d, out
        held, form = self._held_scale[0], self._form_scale[0]
        d = np.empty(lever.shape[:2])
        out = np.empty(lever.shape[:2] + (N_EFFECTS,))
        hk = [h[:, 0, k] for k in range(3)]
        slides = [1.0 - x for x in hk]
        creep = [4.0 * x * y for x, y in zip(hk, slides, strict=True)]
        for r in range(3):
            terms = []
            for k in range(3):
                lk = lever[:, r, k]
                terms.append(lk * lk * (c[r, 4 + k] * slides[k] + c[r, 7 + k] * creep[k]))
                np.multiply(held[r, k] * hk[k], lk, out=out[:, r, k])
                np.multiply(form[r, k] * slides[k], lk, out=out[:, r, 3 + k])
            np.maximum(c[r, 0] + (terms[0] + terms[1] + terms[2]), 1e-12, out=d[:, r])
        return d, out

    @staticmethod
    def total(d: Array, s: Array) -> Array:
        """σ_r² (N,3) from `parts`: d + Σ s² (left to right, as np.sum)."""
        s2 = s * s
        total: Array = d + (s2[:, :, 0] + s2[:, :, 1] + s2[:, :, 2] + s2[:, :, 3] + s2[:, :, 4]
                            + s2[:, :, 5])
        return total

    def variance(self, jac: Array, ldot: Array) -> Array:
        """The total σ_r² (N,3) of the rows [τ4, τ34, τ23]."""
        return self.total(*self.parts(jac, ldot))

    @staticmethod
    def constant(rms: Array, correlation_s: Array | None = None) -> NoiseModel:
        """A model with a constant variance per row (rms [N·m])."""
        c = np.zeros((3, N_FEATURES))
        c[:, 0] = np.asarray(rms, dtype=float) ** 2
        return NoiseModel(c, np.zeros(3) if correlation_s is None else correlation_s)


@dataclass(frozen=True)
class Levers:
    """What the noise model needs of a set of samples: each cylinder's lever into each row
    D_rk·∂ℓ_k/∂θ_k (N,3 rows,3 cylinders), h (N,3) at v_hold, and the rod speeds (N,3). Formed
    once for identify's repeated fits on the same samples."""

    lever: Array
    h: Array
    ldot: Array
    v_hold: float

    @staticmethod
    def of(jac: Array, ldot: Array, v_hold: float) -> Levers:
        ldot = np.asarray(ldot, dtype=float)
        return Levers(zero_nan(jac)[:, None, :] * DECOUPLING[None, :, :],
                      np.exp(-(zero_nan(ldot) / v_hold) ** 2), ldot, v_hold)

    def take(self, rows: NDArray[np.intp]) -> Levers:
        return Levers(self.lever[rows], self.h[rows], self.ldot[rows], self.v_hold)

    @cached_property
    def row_features(self) -> tuple[Array, Array, Array]:
        """Per row the noise model's features (N,N_FEATURES): 1, then per cylinder l²h², l²(1 − h)
        and 4l²h(1 − h) (l its lever, h how much it rests); contiguous, formed row by row
        (broadcasting over (N,3,3) runs inner loops of three)."""
        hold = self.h
        out = []
        for r in range(3):
            lever2 = self.lever[:, r, :] ** 2
            f = np.empty((lever2.shape[0], N_FEATURES))
            f[:, 0] = 1.0
            f[:, 1:4] = lever2 * hold * hold
            f[:, 4:7] = lever2 * (1.0 - hold)
            f[:, 7:10] = lever2 * 4.0 * hold * (1.0 - hold)
            out.append(f)
        return out[0], out[1], out[2]

    def variance(self, coefficients: Array) -> Array:
        """σ_r² (N,3) of a model of these coefficients (3,N_FEATURES) and no misfit forms (what
        `fit_at` fits) from the features: NoiseModel.total of its parts_at, without forming the
        random effects' amplitudes."""
        c = coefficients
        var = np.empty((self.h.shape[0], 3))
        for r, f in enumerate(self.row_features):
            var[:, r] = (np.maximum(c[r, 0] + f[:, HELD.stop:] @ c[r, HELD.stop:], 1e-12)
                         + f[:, HELD] @ c[r, HELD])
        return var

    @cached_property
    def designs(self) -> tuple[Design, Design, Design]:
        """Per row what its non-negative least squares fits to: the same for every fit on these
        samples, so formed at the first."""
        out = []
        for a in self.row_features:
            scale = np.sqrt(np.mean(a * a, axis=0))
            used = scale > 0
            out.append(Design(a[:, used] / scale[used], scale[used], used))
        return out[0], out[1], out[2]

    @cached_property
    def sliding(self) -> NDArray[np.bool_]:
        """(3,N) whether every cylinder of the row slides (h < SLIDING)."""
        slides = self.h < SLIDING
        return np.array([np.logical_and.reduce([slides[:, k] for k in range(3)
                                                if DECOUPLING[r, k] != 0.0]) for r in range(3)])

    @cached_property
    def bands(self) -> dict[tuple[int, int], list[tuple[NDArray[np.intp], Array]]]:
        """Per row and cylinder of a lever into it, the rod-speed bands (SPEED_BANDS) its sliding
        samples fill with 50 or more: their indices, in order, and the lever at them."""
        band = np.digitize(self.ldot, SPEED_BANDS)
        out = {}
        for r, k in zip(*np.nonzero(DECOUPLING), strict=True):
            sliding = np.flatnonzero((self.h[:, k] < SLIDING) & (np.abs(self.lever[:, r, k]) > 0))
            order = sliding[np.argsort(band[sliding, k], kind='stable')]
            edges = np.searchsorted(band[order, k], np.arange(1, len(SPEED_BANDS) + 1))
            out[int(r), int(k)] = [(order[lo:hi], self.lever[order[lo:hi], r, k])
                                   for lo, hi in pairwise(edges.tolist()) if hi - lo >= 50]
        return out


@dataclass(frozen=True)
class Design:
    """A row's features (N,M) over the scale of each used one (M of N_FEATURES)."""

    a: Array
    scale: Array
    used: NDArray[np.bool_]


def features(jac: Array, ldot: Array, v_hold: float) -> Array:
    """(N,3,N_FEATURES): 1, then per cylinder h², (1 − h) and 4h(1 − h) times its lever into the
    row, squared."""
    return features_of(Levers.of(jac, ldot, v_hold))


def features_of(levers: Levers) -> Array:
    """`features` of samples' `Levers` (N,3,N_FEATURES): their `Levers.row_features`."""
    return np.stack(levers.row_features, axis=1)


def fit(residuals: Array, jac: Array, ldot: Array, dt: float, v_hold: float) -> NoiseModel:
    """The coefficients from residuals (N,3) of an empty-arm fit at levers and rod speeds (N,3)."""
    return fit_at(residuals, Levers.of(jac, ldot, v_hold), dt)


def fit_at(residuals: Array, levers: Levers, dt: float) -> NoiseModel:
    """`fit` at samples' `Levers`."""
    from scipy.optimize import nnls  # offline only: the nodes load no scipy

    coef = np.zeros((3, N_FEATURES))
    for r, design in enumerate(levers.designs):
        sol, _ = nnls(design.a, residuals[:, r] ** 2, maxiter=50 * N_FEATURES)
        coef[r, design.used] = sol / design.scale
        if coef[r, 0] <= 0.0:
            coef[r, 0] = 1e-3 * float(np.mean(residuals[:, r] ** 2))
    var = levers.variance(coef)
    z = residuals / np.sqrt(var)
    corr = np.ones(3)
    for r, sliding in enumerate(levers.sliding):
        corr[r] = (correlation_time(z[sliding, r]) if sliding.sum() > 100
                   else correlation_time(z[:, r]))
    return NoiseModel(coef, corr * dt, levers.v_hold, _misfit(residuals, levers, var, corr))


def _misfit(residuals: Array, levers: Levers, var: Array, corr: Array) -> Array:
    """form (3 rows, 3 cylinders) [N²]: the variance of the mean residual force over rod-speed
    bands, less what the noise alone would give a band of that many (correlated) samples."""
    form = np.zeros((3, 3))
    for (r, k), bands in levers.bands.items():
        means, expected, counts = [], [], []
        for s, lever in bands:
            n = len(s)
            means.append(float(np.mean(residuals[s, r] / lever)))
            expected.append(float(np.mean(var[s, r] / lever ** 2)) * corr[r] / n)
            counts.append(n)
        if counts:
            w = np.array(counts, dtype=float)
            form[r, k] = max(float(np.sum(w * (np.square(means) - expected)) / w.sum()), 0.0)
    return form


def correlation_time(r: Array, max_lag: int = 2000) -> float:
    """Integrated autocorrelation time of a residual series, in samples (≥ 1).

    Model errors make residuals correlated over many samples; weighting by
    1/(σ²·τ) counts each independent stretch once, so priors keep their weight
    and a long stretch is not counted a thousand times. The FFT's length is the
    first fast one from 2N (any from 2N − 1 gives the linear autocorrelation):
    2N of a few 10⁴ often holds a large prime factor, twice the time.
    """
    from scipy.fft import next_fast_len  # offline only: the nodes load no scipy

    r = np.asarray(r, dtype=float) - np.mean(r) if len(r) else np.zeros(0)
    n = len(r)
    if n < 10 or not np.any(r):
        return 1.0
    m = next_fast_len(2 * n, real=True)
    f = np.fft.rfft(r, m)
    acf = np.fft.irfft(f * np.conj(f), m)[:min(n, max_lag)]
    acf /= acf[0]
    below = np.flatnonzero(acf < 0.05)
    cut = int(below[0]) if below.size else len(acf)
    return float(max(1.0, 1.0 + 2.0 * np.sum(acf[1:cut])))
