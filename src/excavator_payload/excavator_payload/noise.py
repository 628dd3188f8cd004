"""What the model does not explain: the residual variance of each decoupled torque row, per sample.

The identified model predicts the empty arm's torques; what remains on the
identification bags is sensor noise plus friction the curve does not follow:
while a cylinder slides, its friction scatters about the identified curve;
while it rests, the seal holds any force within its static friction, set by
the motion that ended (the largest part). Both act through the cylinder's
lever, so per row r (τ4, τ34, τ23) the residual variance is modelled as

    σ_r² = c_r0 + Σ_k [c_rk,held · h_k + c_rk,slide · (1 − h_k)] · (D_rk ∂ℓ_k/∂θ_k)²,

with h_k = exp(−(ℓ̇_k/v_s)²) how much cylinder k rests, D the decoupling
(τ4 = τ_4, τ34 = τ3 − τ4, τ23 = τ2 − τ3) and the coefficients (N²·m², N²)
fitted by non-negative least squares to the squared residuals of the fit.
The residuals are correlated in time (a held force lasts a whole rest);
`correlation_s` is each row's integrated correlation time of the residuals
divided by σ_r, which the weighing uses to add up per-sample variances into
the variance of a lift.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import nnls

Array = NDArray[np.float64]
N_FEATURES = 7
DECOUPLING = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, -1.0], [1.0, -1.0, 0.0]])
"""D (rows τ4, τ34, τ23; columns the joint torques τ2, τ3, τ4 of the boom, stick, bucket cylinders)."""


@dataclass(frozen=True)
class NoiseModel:
    """Coefficients (3, N_FEATURES) per row and the rows' residual correlation times [s]."""

    coefficients: Array
    correlation_s: Array
    v_hold: float = 0.01

    def __post_init__(self) -> None:
        c = np.asarray(self.coefficients, dtype=float).reshape(3, N_FEATURES)
        if not np.all(np.isfinite(c)) or np.any(c < 0):
            raise ValueError('noise coefficients must be finite and non-negative')
        object.__setattr__(self, 'coefficients', c)
        object.__setattr__(self, 'correlation_s', np.asarray(self.correlation_s, dtype=float).reshape(3))

    def variance(self, jac: Array, ldot: Array) -> Array:
        """σ_r² (N,3) of the rows [τ4, τ34, τ23] at the given levers and rod speeds."""
        f = features(jac, ldot, self.v_hold)
        return np.maximum(np.einsum('nrf,rf->nr', f, self.coefficients), 1e-12)

    @staticmethod
    def constant(rms: Array, correlation_s: Array | None = None) -> NoiseModel:
        """A model with a constant variance per row (rms [N·m])."""
        c = np.zeros((3, N_FEATURES))
        c[:, 0] = np.asarray(rms, dtype=float) ** 2
        return NoiseModel(c, np.zeros(3) if correlation_s is None else correlation_s)


def features(jac: Array, ldot: Array, v_hold: float) -> Array:
    """(N,3,N_FEATURES): 1, then per cylinder its held and sliding share times its lever into the row, squared."""
    jac = np.nan_to_num(np.asarray(jac, dtype=float))
    hold = np.exp(-(np.nan_to_num(np.asarray(ldot, dtype=float)) / v_hold) ** 2)
    lever2 = (jac[:, None, :] * DECOUPLING[None, :, :]) ** 2
    out = np.empty((jac.shape[0], 3, N_FEATURES))
    out[:, :, 0] = 1.0
    out[:, :, 1:4] = lever2 * hold[:, None, :]
    out[:, :, 4:7] = lever2 * (1.0 - hold[:, None, :])
    return out


def fit(residuals: Array, jac: Array, ldot: Array, dt: float, v_hold: float) -> NoiseModel:
    """The coefficients from residuals (N,3) of an empty-arm fit at levers and rod speeds (N,3)."""
    f = features(jac, ldot, v_hold)
    coef = np.zeros((3, N_FEATURES))
    for r in range(3):
        a = f[:, r, :]
        scale = np.sqrt(np.mean(a * a, axis=0))
        used = scale > 0
        sol, _ = nnls(a[:, used] / scale[used], residuals[:, r] ** 2, maxiter=50 * N_FEATURES)
        coef[r, used] = sol / scale[used]
        if coef[r, 0] <= 0.0:
            coef[r, 0] = 1e-3 * float(np.mean(residuals[:, r] ** 2))
    model = NoiseModel(coef, np.zeros(3), v_hold)
    z = residuals / np.sqrt(model.variance(jac, ldot))
    corr = np.array([correlation_time(z[:, r]) for r in range(3)]) * dt
    return NoiseModel(coef, corr, v_hold)


def correlation_time(r: Array, max_lag: int = 2000) -> float:
    """Integrated autocorrelation time of a residual series, in samples (≥ 1).

    Friction held at rest and model errors make residuals correlated over many
    samples; weighting by 1/(σ²·τ) counts each independent stretch once, so
    priors keep their weight and a long rest is not counted a thousand times.
    """
    r = np.asarray(r, dtype=float) - np.mean(r)
    n = len(r)
    if n < 10 or not np.any(r):
        return 1.0
    f = np.fft.rfft(r, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[:min(n, max_lag)]
    acf /= acf[0]
    below = np.flatnonzero(acf < 0.05)
    cut = int(below[0]) if below.size else len(acf)
    return float(max(1.0, 1.0 + 2.0 * np.sum(acf[1:cut])))
