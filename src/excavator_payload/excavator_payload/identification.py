"""Offline identification of the empty-bucket model from static and dynamic bags.

- Static (paper section 4.1, eq. 6–10, Table 1): each rest pose averaged into
  one row triple of the gravitational regressor; least squares for π_s1…π_s6.
- τ23 (section 5.1, eq. 17–18, Table 5): the paper's seven parameters on
  moving samples, for comparison.
- Full decoupled model (eq. 14) extended with slew terms and cylinder
  friction, and friction held at rest by the last direction of motion
  (history-dependent stiction): one Bayesian least-squares fit over every
  sample of every bag and all three rows, with the physics priors of
  `priors.py` as extra rows. Each sample is weighted by the inverse of its
  residual variance (`noise.py`: what the model leaves unexplained, larger
  where a cylinder holds friction at rest) times the residuals' correlation
  time, so a long rest is not counted a thousand times. The data decide the
  parameters they excite, the priors the others (the slew terms π_w of a
  calibration without swing); each parameter's provenance (data, prior,
  both) and the posterior covariance, priors included, go to the model file,
  and so does what the slew terms' uncertainty costs a lift at 20, 40 and
  60 deg/s of swing.
- Bucket CoG polar coordinates r4, α4 from π_s1, π_s2 and the known empty
  bucket mass (eq. 22–23).
"""
from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from excavator_payload import noise as noise_model
from excavator_payload import segmentation
from excavator_payload.derivatives import SavitzkyGolay, smoothing_spline
from excavator_payload.dynamics import (
    PARAM_NAMES,
    Motion,
    point_load_regressor,
    regressor,
    static_regressor,
)
from excavator_payload.errors import UserError
from excavator_payload.estimation import geometry, motion_directions, rest_friction_regressor
from excavator_payload.friction import (
    FRICTION_NAMES,
    SHAPE_GRID,
    FrictionShape,
    friction_regressor,
)
from excavator_payload.machine import Machine
from excavator_payload.model import ALL_NAMES, STATIC_NAMES, PayloadModel
from excavator_payload.noise import NoiseModel
from excavator_payload.priors import Prior, arm_prior
from excavator_payload.records import Record

MIN_POSES = 8
TAU23_NAMES = ('pi_d3',) + STATIC_NAMES
SLEW_NAMES = tuple(n for n in PARAM_NAMES if n.startswith('pi_w'))
MIN_SLEW_RATE = np.deg2rad(5.0)
MAX_FIT_SAMPLES = 40000
SPEED_PERCENTILE = 99.5
"""The rod speed [m/s] below which this share of the identification samples lie: the curve's known
range."""
SWING_RATES_DEG = (20.0, 40.0, 60.0)
"""Swing rates at which identify states what the slew terms' uncertainty costs a lift."""
DATA_SHARE = (0.2, 0.8)
"""Provenance of a parameter from the share of its posterior variance that stays when the priors
are relaxed tenfold: below the first bound it came from the prior, above the second from the
data."""


@dataclass(frozen=True)
class Fit:
    """A least-squares fit: values, standard errors, and how well it is posed."""

    names: tuple[str, ...]
    values: np.ndarray
    std: np.ndarray
    residual_rms: np.ndarray
    condition: float
    samples: int
    covariance: np.ndarray | None = None
    provenance: dict[str, str] = field(default_factory=dict)

    def value(self, name: str) -> float:
        return float(self.values[self.names.index(name)])


@dataclass
class Identification:
    """Everything identify found: the model, the paper's tables, warnings."""

    model: PayloadModel
    static: Fit
    tau23: Fit
    full: Fit
    static_test_mape: np.ndarray
    tau23_test_mape: list[tuple[str, float]]
    dynamic: Sequence[Record] = field(default=(), repr=False, compare=False)
    warnings: list[str] = field(default_factory=list)
    slew_lift_error_kg: dict[float, float] = field(default_factory=dict)

    @cached_property
    def velocity_rmse(self) -> dict[str, np.ndarray]:
        """Table 4 on the dynamic records (`velocity_rmse`), computed when first asked for: only
        the report shows it, and its smoothing splines cost more than the whole fit."""
        return velocity_rmse(self.dynamic)


def weighted_lstsq(a: np.ndarray, b: np.ndarray,
                   w: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray,
                                                         float, np.ndarray]:
    """x, its standard errors, the condition number (column-scaled) and residuals of min ‖√w(Ax −
    b)‖.

    One SVD of the column-scaled, weighted matrix gives all three: that of R, [R Qᵀb] the
    triangular factor of [A b] (what LAPACK's thin SVD of a tall A starts from, without forming
    its U).
    """
    sw = np.ones(len(b)) if w is None else np.sqrt(w)
    aw = a if w is None else a * sw[:, None]
    scale = np.linalg.norm(aw, axis=0)
    scale[scale == 0] = 1.0
    p = a.shape[1]
    rb = np.asarray(np.linalg.qr(np.column_stack([aw / scale, b * sw]), mode='r'))
    u, sv, vt = np.linalg.svd(rb[:p, :p], full_matrices=False)
    keep = sv > sv[0] * 1e-12
    inv = np.where(keep, 1.0 / np.where(keep, sv, 1.0), 0.0)
    x = (vt.T @ (inv * (u.T @ rb[:p, p]))) / scale
    resid = b - a @ x
    dof = max(len(b) - a.shape[1], 1)
    sigma2 = float(np.sum((resid * sw) ** 2) / dof)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else float('inf')
    std = np.sqrt(np.sum((vt.T * inv) ** 2, axis=1) * sigma2) / scale
    return x, std, cond, resid


def lstsq_normal(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x of min ‖Ax − b‖ from the normal equations of the column-scaled A.

    A tenth of `weighted_lstsq`'s QR and SVD for a tall A, accurate to about cond²·ε relative
    (cond of the scaled A: 10–700 here): for ranking fits and starting values, not for the
    parameters a model states.
    """
    gram = a.T @ a
    scale = np.sqrt(np.diag(gram))
    scale[scale == 0] = 1.0
    x: np.ndarray = np.linalg.lstsq(gram / np.outer(scale, scale), (a.T @ b) / scale,
                                    rcond=None)[0] / scale
    return x


def lstsq_residual(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The residual b − Ax of `lstsq_normal` (the friction-shape search's costs then agree with
    the SVD's to 4e-10 while the shapes' differ by 4e-3 or more)."""
    resid: np.ndarray = b - a @ lstsq_normal(a, b)
    return resid


# --- static poses -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Poses:
    """Rest poses averaged: ε (K,3), g·cos ρ (K,), decoupled τ (K,3), and the rest state for
    friction."""

    eps: np.ndarray
    g_plane: np.ndarray
    tau_dec: np.ndarray
    jac: np.ndarray
    directions: np.ndarray
    source: list[str]


def collect_poses(records: Sequence[Record], v_move: float) -> Poses:
    eps, g, tau, jac, dirs, src = [], [], [], [], [], []
    for rec in records:
        s = rec.signals
        directions = motion_directions(s.ldot, v_move)
        for p in segmentation.rest_poses(s.t, s.motion.deps, s.valid):
            sl = slice(p.start, p.stop)
            eps.append(s.motion.eps[sl].mean(axis=0))
            g.append(s.motion.g_plane[sl].mean())
            tau.append(s.tau_dec[sl].mean(axis=0))
            jac.append(s.jac[sl].mean(axis=0))
            dirs.append(directions[p.start])
            src.append(str(rec.path))
    if not eps:
        return Poses(np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)),
                     np.zeros((0, 3)), [])
    return Poses(np.array(eps), np.array(g), np.array(tau), np.array(jac), np.array(dirs), src)


def fit_static(poses: Poses, index: np.ndarray | None = None) -> Fit:
    """π_s1…π_s6 from rest poses by least squares (eq. 9–10)."""
    idx = np.arange(len(poses.g_plane)) if index is None else index
    y = static_regressor(poses.eps[idx], poses.g_plane[idx])
    x, std, cond, resid = weighted_lstsq(y.reshape(-1, 6), poses.tau_dec[idx].reshape(-1))
    rms = np.sqrt(np.mean(resid.reshape(-1, 3) ** 2, axis=0))
    return Fit(STATIC_NAMES, x, std, rms, cond, len(idx))


def static_mape(fit: Fit, poses: Poses, index: np.ndarray) -> np.ndarray:
    """Mean absolute percentage error of predicted τ4, τ34, τ23 on the given poses (Table 2)."""
    pred = static_regressor(poses.eps[index], poses.g_plane[index]) @ fit.values
    meas = poses.tau_dec[index]
    mape: np.ndarray = 100.0 * np.mean(np.abs(pred - meas) / np.maximum(np.abs(meas), 1e-9),
                                       axis=0)
    return mape


# --- dynamic samples --------------------------------------------------------------------------


@dataclass(frozen=True)
class DynamicData:
    """Stacked samples of bags: rigid-body regressor y, torques, and what the friction columns need
    (levers, rod speeds, and per bag the rod speeds and kept samples for the last motion's
    direction)."""

    y: np.ndarray
    tau: np.ndarray
    omega_s: np.ndarray
    bag_index: np.ndarray
    moving: np.ndarray
    jac: np.ndarray
    ldot: np.ndarray
    history: tuple[tuple[np.ndarray, np.ndarray], ...]
    _directions: dict[float, np.ndarray] = field(default_factory=dict, init=False, repr=False,
                                                 compare=False)

    def directions(self, v_move: float) -> np.ndarray:
        """(N,3) each cylinder's last clear motion (estimation.motion_directions over each bag's
        samples), once per v_move: the friction-shape search asks for a few, many times."""
        if v_move not in self._directions:
            self._directions[v_move] = np.concatenate(
                [motion_directions(ldot, v_move)[keep] for ldot, keep in self.history])
        return self._directions[v_move]

    def friction(self, shape: FrictionShape, rows: np.ndarray | None = None,
                 out: np.ndarray | None = None) -> np.ndarray:
        """(N,3,15) friction columns: sliding (FRICTION_NAMES) and held at rest (HELD_NAMES); with
        `rows`, of those samples only (computed there alone: all but the last motion's direction
        is per sample); written into `out` when given (the design's columns: no concatenation)."""
        pick = slice(None) if rows is None else rows
        return friction_columns(self.jac[pick], self.ldot[pick],
                                self.directions(shape.v_stribeck)[pick], shape, out)

    def moving_part(self, bags: int) -> DynamicData:
        """The moving samples of the first `bags` bags of data collected with moving_only=False:
        what `collect_dynamic` of those bags gives with moving_only=True, without computing
        their regressor again."""
        pick = self.moving & (self.bag_index < bags)
        history = []
        for k, (ldot, valid) in enumerate(self.history[:bags]):
            keep = np.zeros_like(valid)
            keep[valid] = self.moving[self.bag_index == k]
            history.append((ldot, keep))
        return DynamicData(self.y[pick], self.tau[pick], self.omega_s[pick], self.bag_index[pick],
                           self.moving[pick], self.jac[pick], self.ldot[pick], tuple(history))


def friction_columns(jac: np.ndarray, ldot: np.ndarray, directions: np.ndarray,
                     shape: FrictionShape, out: np.ndarray | None = None) -> np.ndarray:
    """`DynamicData.friction` of samples' levers, rod speeds and last motions' directions (N,3)."""
    m = len(FRICTION_NAMES)
    if out is None:
        out = np.empty(jac.shape[:1] + (3, m + 3))
    friction_regressor(jac, ldot, shape, out[:, :, :m])
    out[:, :, m:] = rest_friction_regressor(jac, ldot, directions, shape.v_eps)
    return out


def collect_dynamic(machine: Machine, records: Sequence[Record],
                    moving_only: bool = True) -> DynamicData:
    ys, taus, oms, idx, mov, jacs, ldots, history = [], [], [], [], [], [], [], []
    for k, rec in enumerate(records):
        s = rec.signals
        moving = segmentation.moving_mask(s.motion.deps, s.valid)
        keep = moving if moving_only else s.valid
        history.append((np.where(s.valid[:, None], s.ldot, 0.0), keep))
        sub = s.take(keep)
        ys.append(regressor(sub.motion, geometry(machine)))
        taus.append(sub.tau_dec)
        oms.append(sub.motion.omega_s)
        idx.append(np.full(len(sub), k))
        mov.append(moving[keep])
        jacs.append(sub.jac)
        ldots.append(sub.ldot)
    return DynamicData(np.concatenate(ys), np.concatenate(taus), np.concatenate(oms),
                       np.concatenate(idx), np.concatenate(mov), np.concatenate(jacs),
                       np.concatenate(ldots), tuple(history))


def _thin(n: int, limit: int) -> np.ndarray:
    return np.arange(n) if n <= limit else np.linspace(0, n - 1, limit).astype(int)


def fit_tau23(data: DynamicData, mask: np.ndarray) -> Fit:
    """The paper's τ23 model (eq. 17–18): π_d3, π_s1…π_s6 on row τ23."""
    cols = [PARAM_NAMES.index(n) for n in TAU23_NAMES]
    rows = np.flatnonzero(mask)
    rows = rows[_thin(len(rows), MAX_FIT_SAMPLES)]
    a = data.y[rows, 2][:, cols]
    x, std, cond, resid = weighted_lstsq(a, data.tau[rows, 2])
    return Fit(TAU23_NAMES, x, std, np.array([np.sqrt(np.mean(resid ** 2))]), cond, len(rows))


def tau23_mape(fit: Fit, data: DynamicData, mask: np.ndarray) -> float:
    """MAPE of the predicted no-load τ23 on the masked samples (Table 6)."""
    cols = [PARAM_NAMES.index(n) for n in TAU23_NAMES]
    pred = data.y[mask, 2][:, cols] @ fit.values
    meas = data.tau[mask, 2]
    return float(100.0 * np.mean(np.abs(pred - meas) / np.maximum(np.abs(meas), 1e-9)))


correlation_time = noise_model.correlation_time


def _row_sums(x: np.ndarray) -> np.ndarray:
    """Σ over the three rows of x (M,3), left to right as np.sum adds three (the same bits), in a
    fifteenth of its time: its inner loop would run over three."""
    out: np.ndarray = x[:, 0] + x[:, 1] + x[:, 2]
    return out


@dataclass(frozen=True)
class Held:
    """One cylinder's held samples of `Rests`: their rows, rest indices (M_k,3), per cylinder j
    also held there the bins of SᵀD⁻¹S (rest_k·K + rest_j), and the stretches of consecutive
    rows of one rest (first row, end, rest): a rest's samples are one stretch of the fit's
    rows, so AᵀD⁻¹S is a matrix-vector product over each."""

    rows: np.ndarray
    index: np.ndarray
    both: tuple[np.ndarray, ...]
    bins: tuple[np.ndarray, ...]
    stretches: list[tuple[int, int, int]]

    @staticmethod
    def of(index: np.ndarray, k: int, count: int) -> Held:
        rows = np.flatnonzero(index[:, k] >= 0)
        held = index[rows]
        both = tuple(held[:, j] >= 0 for j in range(3))
        cut = np.flatnonzero((np.diff(rows) != 1) | (np.diff(held[:, k]) != 0)) + 1
        lo = np.concatenate(([0], cut)).astype(int)
        hi = np.concatenate((cut, [len(rows)])).astype(int)
        stretches = list(zip(rows[lo].tolist(), (rows[hi - 1] + 1).tolist(),
                             held[lo, k].tolist(), strict=True)) if len(rows) else []
        return Held(rows, held, both,
                    tuple(held[b, k] * count + held[b, j] for j, b in enumerate(both)), stretches)


@dataclass(frozen=True)
class Rests:
    """The held-friction random effects of the fit: per sample and cylinder the index of the rest
    it belongs to (−1 while the cylinder slides) and per sample, row and cylinder its amplitude.
    `held`, what only the index decides, is formed once and kept by `with_amplitude`."""

    index: np.ndarray
    amplitude: np.ndarray
    held: tuple[Held, ...] = field(default=(), repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.held:
            object.__setattr__(self, 'held',
                               tuple(Held.of(self.index, k, self.count) for k in range(3)))

    @property
    def count(self) -> int:
        return int(self.index.max()) + 1 if self.index.size and self.index.max() >= 0 else 0

    def with_amplitude(self, amplitude: np.ndarray) -> Rests:
        """The same rests with other amplitudes (M,3,3)."""
        return replace(self, amplitude=amplitude)

    def terms(self, a: np.ndarray, q: np.ndarray,
              b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """AᵀD⁻¹S (P,K), SᵀD⁻¹S (K,K) and SᵀD⁻¹b (K) for D⁻¹ = q (M,3).

        AᵀD⁻¹S rest by rest, a matrix-vector product over its stretch of rows (no copy of A's
        held rows); the others as `rest_terms`.
        """
        k_total = self.count
        p = a.shape[-1]
        ats = np.zeros((k_total, p))
        for k, held in enumerate(self.held):
            qs = q * self.amplitude[:, :, k]
            for lo, hi, rest_k in held.stretches:
                ats[rest_k] += a[lo:hi].reshape(-1, p).T @ qs[lo:hi].reshape(-1)
        sts, stb = self.rest_terms(q, b)
        return ats.T, sts, stb

    def rest_terms(self, q: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """SᵀD⁻¹S (K,K) and SᵀD⁻¹b (K) for D⁻¹ = q (M,3): each rest's sums over its samples by
        np.bincount (the samples in order, as np.add.at adds them)."""
        k_total = self.count
        sts, stb = np.zeros(k_total * k_total), np.zeros(k_total)
        for k, held in enumerate(self.held):
            amplitude = self.amplitude[held.rows]
            qs = q[held.rows] * amplitude[:, :, k]
            stb += np.bincount(held.index[:, k], _row_sums(qs * b[held.rows]), k_total)
            for j in range(3):
                sts += np.bincount(held.bins[j],
                                   _row_sums(qs * amplitude[:, :, j])[held.both[j]],
                                   k_total ** 2)
        return sts.reshape(k_total, k_total), stb


def find_rests(resting: np.ndarray, bag_index: np.ndarray, rows: np.ndarray,
               amplitude: np.ndarray) -> Rests:
    """The rests (h ≥ noise.SLIDING, within one bag) of each cylinder, numbered, at the fitted
    rows."""
    index = np.full(resting.shape, -1)
    count = 0
    for k in range(3):
        held = resting[:, k] >= noise_model.SLIDING
        for run in segmentation.runs(held):
            split = np.flatnonzero(np.diff(bag_index[run.start:run.stop])) + 1 + run.start
            for lo, hi in zip(np.concatenate(([run.start], split)),
                              np.concatenate((split, [run.stop])), strict=True):
                index[lo:hi, k] = count
                count += 1
    picked = index[rows]
    _, dense = np.unique(picked[picked >= 0], return_inverse=True)
    out = np.full(picked.shape, -1)
    out[picked >= 0] = dense
    return Rests(out, amplitude)


@dataclass(frozen=True)
class Information:
    """What the data rows say about θ, the rests integrated out (`posterior`): the information
    AᵀD⁻¹A and AᵀD⁻¹b, and the rests' part (Woodbury's) that comes off both, None without rests."""

    ata: np.ndarray
    atb: np.ndarray
    rests_ata: np.ndarray | None = None
    rests_atb: np.ndarray | None = None


def information(a: np.ndarray, b: np.ndarray, q: np.ndarray,
                rests: Rests | None = None) -> Information:
    """The data's `Information` of rows a (M,3,P)·θ = b (M,3) of inverse noise variance q (M,3)."""
    p = a.shape[-1]
    sw = np.sqrt(q)
    aw = (a * sw[:, :, None]).reshape(-1, p)
    bw = (b * sw).reshape(-1)
    if rests is None or not rests.count:
        return Information(aw.T @ aw, aw.T @ bw)
    ats, sts, stb = rests.terms(a, q, b)
    z = np.eye(rests.count) + sts
    return Information(aw.T @ aw, aw.T @ bw, ats @ np.linalg.solve(z, ats.T),
                       ats @ np.linalg.solve(z, stb))


def gaussian(data: Information, prior: Prior,
             relax: float = 1.0) -> tuple[np.ndarray, np.ndarray, float]:
    """`posterior` from the data's information: the mean, the covariance (P,P) and the condition
    number of the column-scaled information matrix."""
    pa, pb = prior.weighted(relax)
    info = data.ata + pa.T @ pa
    rhs = data.atb + pa.T @ pb
    if data.rests_ata is not None and data.rests_atb is not None:
        info -= data.rests_ata
        rhs -= data.rests_atb
    scale = np.sqrt(np.diag(info))
    values, vectors = np.linalg.eigh(info / np.outer(scale, scale))
    values = np.maximum(values, values.max() * 1e-15)
    cov = (vectors / values) @ vectors.T / np.outer(scale, scale)
    return cov @ rhs, cov, float(values.max() / values.min())


def posterior(a: np.ndarray, b: np.ndarray, q: np.ndarray, prior: Prior,
              rests: Rests | None = None,
              relax: float = 1.0) -> tuple[np.ndarray, np.ndarray, float]:
    """The Gaussian posterior of θ: data rows a (M,3,P)·θ = b (M,3) with independent noise of
    inverse variance q (M,3), one random force per rest (`rests`, integrated out by Woodbury's
    identity: C⁻¹ = D⁻¹ − D⁻¹S (I + SᵀD⁻¹S)⁻¹ SᵀD⁻¹), and the prior.

    Returns the mean, the covariance (P,P) and the condition number of the column-scaled
    information matrix. `relax` widens every prior σ by that factor.
    """
    return gaussian(information(a, b, q, rests), prior, relax)


def data_share(a: np.ndarray, b: np.ndarray, q: np.ndarray, prior: Prior, rests: Rests | None,
               cov: np.ndarray) -> np.ndarray:
    """Per parameter, its posterior variance over its variance with every prior relaxed tenfold:
    near 1 where the data decide it, near 0 where the prior does."""
    return share_of(information(a, b, q, rests), prior, cov)


def share_of(data: Information, prior: Prior, cov: np.ndarray) -> np.ndarray:
    """`data_share` from the data's information."""
    _, relaxed, _ = gaussian(data, prior, relax=10.0)
    share: np.ndarray = np.diag(cov) / np.diag(relaxed)
    return share


def provenance_of(share: np.ndarray) -> list[str]:
    """'data', 'both' or 'prior' per parameter (DATA_SHARE)."""
    return ['prior' if f < DATA_SHARE[0] else 'data' if f > DATA_SHARE[1]
            else 'both' for f in share]


SHAPE_SEARCH_SAMPLES = 12000
CLUSTER_S = 3.0
"""Length of the stretches of samples whose residuals the covariance lets be correlated in any
way."""


def cluster_robust(a: np.ndarray, resid: np.ndarray, q: np.ndarray, rests: Rests, cov: np.ndarray,
                   prior: Prior, clusters: np.ndarray) -> np.ndarray:
    """The posterior covariance with the data's part estimated from the residuals, cluster by
    cluster.

    Σ (Σ_c S_c S_cᵀ + F_prior) Σ with S_c = Σ_{i∈c} a_iᵀ (C⁻¹r)_i over stretches of CLUSTER_S:
    model errors (a friction curve not quite the true one) correlate residuals over seconds, which
    the noise model cannot know; the model-based covariance would hold no model error. Each S_c
    as matrix-vector products over the cluster's stretches of consecutive rows.
    """
    whitened = q * resid
    if rests.count:
        sts, stb = rests.rest_terms(q, resid)
        u = np.linalg.solve(np.eye(rests.count) + sts, stb)
        for k, held in enumerate(rests.held):
            rows = held.rows
            whitened[rows] -= (q[rows] * rests.amplitude[rows, :, k]
                               * u[held.index[:, k]][:, None])
    _, inverse = np.unique(clusters, return_inverse=True)
    p, count = a.shape[-1], int(inverse.max()) + 1
    cut = np.flatnonzero(np.diff(inverse)) + 1
    lo, hi = np.concatenate(([0], cut)), np.concatenate((cut, [len(inverse)]))
    sums = np.zeros((count, p))
    for start, stop, c in zip(lo.tolist(), hi.tolist(), inverse[lo].tolist(), strict=True):
        sums[c] += a[start:stop].reshape(-1, p).T @ whitened[start:stop].reshape(-1)
    robust: np.ndarray = cov @ (sums.T @ sums + prior.information()) @ cov
    return robust


def speed_range(data: DynamicData) -> np.ndarray:
    """Per cylinder the rod speed [m/s] the bags cover: the largest, over the bags,
    SPEED_PERCENTILE of |ℓ̇| (so bags of slow motion, such as swings, do not narrow what another
    bag covered)."""
    out = np.full(3, 1e-3)
    for k in np.unique(data.bag_index):
        speeds = np.abs(data.ldot[data.bag_index == k])
        out = np.maximum(out, np.percentile(speeds, SPEED_PERCENTILE, axis=0))
    return out


def fit_friction_shape(data: DynamicData,
                       grid: Sequence[FrictionShape] = SHAPE_GRID) -> FrictionShape:
    """The friction curve's shape speeds that explain the torques best: the least Σ_rows log(mean
    r²) of a plain least-squares fit of all parameters, on a thinned set of samples (the rigid-body
    columns written once, each shape's friction columns beside them; the samples' levers, rod
    speeds and directions picked once). The design (M,3,P) is stored with the samples innermost,
    so that the friction columns' writes run along them, and its rows taken torque row by torque
    row (a (3M,P) view): the costs within 1e-13 of the sample-major layout's."""
    rows = _thin(len(data.tau), SHAPE_SEARCH_SAMPLES)
    p = data.y.shape[2]
    a = np.empty((len(ALL_NAMES), 3, len(rows))).transpose(2, 1, 0)
    a[:, :, :p] = data.y[rows]
    tau = data.tau[rows].T.reshape(-1)
    by_row = a.transpose(1, 0, 2).reshape(-1, a.shape[-1])
    jac, ldot = data.jac[rows], data.ldot[rows]
    directions = {v: data.directions(v)[rows] for v in {s.v_stribeck for s in grid}}

    def cost(shape: FrictionShape) -> float:
        friction_columns(jac, ldot, directions[shape.v_stribeck], shape, a[:, :, p:])
        resid = lstsq_residual(by_row, tau)
        return float(np.sum(np.log(np.mean(resid.reshape(3, -1) ** 2, axis=1))))

    return min(grid, key=cost)


def rows_times(a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """a (M,3,P) · x (P,) as one (3M,P) matrix-vector product (BLAS: a third of the stacked
    product's time)."""
    out: np.ndarray = (a.reshape(-1, a.shape[-1]) @ x).reshape(a.shape[:-1])
    return out


def fit_full(machine: Machine, data: DynamicData, shape: FrictionShape, static_pi_s: np.ndarray,
             rate_hz: float, warn: Callable[[str], None]) -> tuple[Fit, NoiseModel]:
    """Every rigid-body and friction parameter from all rows and samples, and the priors (eq. 14
    extended)."""
    names = ALL_NAMES
    n = len(data.tau)
    rows = _thin(n, MAX_FIT_SAMPLES)
    thinning = n / len(rows)
    v_hold = shape.v_eps
    a_all = np.empty((n, 3, len(names)))
    a_all[:, :, :data.y.shape[2]] = data.y
    data.friction(shape, out=a_all[:, :, data.y.shape[2]:])
    a, b = a_all[rows], data.tau[rows]
    x0 = lstsq_normal(a.reshape(-1, len(names)), b.reshape(-1))
    estimate = dict(zip(STATIC_NAMES, static_pi_s, strict=True))
    levers = noise_model.Levers.of(data.jac, data.ldot, v_hold)
    at_rows = levers.take(rows)
    noise = noise_model.fit_at(data.tau - rows_times(a_all, x0), levers, 1.0 / rate_hz)
    prior = arm_prior(machine, names, estimate)
    rests = find_rests(levers.h, data.bag_index, rows, np.zeros((len(rows), 3, 3)))
    for _ in range(3):
        spacing = np.maximum(noise.correlation_s * rate_hz / thinning, 1.0)
        d, effects = noise.parts_at(at_rows.lever, at_rows.h[:, None, :])
        q = 1.0 / (d * spacing)
        rests = rests.with_amplitude(effects[:, :, :3])
        prior = arm_prior(machine, names, estimate)
        info = information(a, b, q, rests)
        x, cov, cond = gaussian(info, prior)
        estimate = dict(zip(names, x, strict=True))
        noise = noise_model.fit_at(data.tau - rows_times(a_all, x), levers, 1.0 / rate_hz)
    share = share_of(info, prior, cov)
    resid = b - np.einsum('mrp,p->mr', a, x)
    cov = cluster_robust(a, resid, q, rests, cov, prior,
                         data.bag_index[rows] * n + rows // max(int(CLUSTER_S * rate_hz), 1))
    provenance = dict(zip(names, provenance_of(share), strict=True))
    rms = np.sqrt(np.mean(resid ** 2, axis=0))
    std = np.sqrt(np.diag(cov))
    from_prior = [n for n in PARAM_NAMES if provenance[n] == 'prior']
    if from_prior:
        warn('the bags do not excite ' + ', '.join(from_prior) + ': taken from the physics priors '
             '(priors.py); empty-bucket swings at two reaches would identify them')
    return Fit(names, x, std, rms, cond, len(rows), cov, provenance), noise


CARRY_POSE = (0.75, 0.4, 0.25)
"""A loaded swing's pose, as fractions of each joint's working range (boom, stick, bucket)."""


def slew_lift_error(machine: Machine, pi: np.ndarray, covariance: np.ndarray,
                    load_point: tuple[float, float], rates_deg: tuple[float, ...] = SWING_RATES_DEG
                    ) -> dict[float, float]:
    """1σ [kg] of a lift weighed while swinging at each rate, from the slew terms' uncertainty
    alone.

    At the carry pose (CARRY_POSE, level machine), the τ23 row's slew part ω_s²·∂τ23/∂π
    through the posterior covariance of π, over the torque per kg of load (eq. 20).
    """
    lim = np.array([machine.limits.boom, machine.limits.stick, machine.limits.bucket], dtype=float)
    theta = lim[:, 0] + np.array(CARRY_POSE) * (lim[:, 1] - lim[:, 0])
    q = np.cumsum(theta)
    geom = geometry(machine)
    p = len(PARAM_NAMES)
    out = {}
    for rate in rates_deg:
        motion = Motion(q, np.zeros(3), np.zeros(3), 0.0, machine.gravity, np.deg2rad(rate))
        still = Motion(q, np.zeros(3), np.zeros(3), 0.0, machine.gravity, 0.0)
        g = regressor(motion, geom)[0, 2] - regressor(still, geom)[0, 2]
        y = float(point_load_regressor(motion, geom, load_point)[0, 2])
        out[rate] = float(np.sqrt(g @ covariance[:p, :p] @ g) / abs(y))
    return out


# --- the whole job ----------------------------------------------------------------------------


def velocity_rmse(records: Sequence[Record], max_s: float = 4.0) -> dict[str, np.ndarray]:
    """RMSE [deg/s] of the estimated link rates against the gyros, bias removed (Table 4).

    Over the first max_s seconds of each bag: the spline's GCV costs O(N) Python work.
    """
    out: dict[str, list[np.ndarray]] = {'savitzky_golay': [], 'smoothing_spline': []}
    for rec in records:
        s = rec.signals
        n = int(np.searchsorted(s.t, s.t[0] + max_s))
        ok = s.valid[:n]
        if ok.sum() < 100:
            continue
        gyro = s.gyro_rates[:n][ok]
        gyro = gyro - np.median(gyro - s.motion.deps[:n][ok], axis=0)
        out['savitzky_golay'].append(np.sqrt(np.mean((s.motion.deps[:n][ok] - gyro) ** 2, axis=0)))
        spl = np.column_stack([smoothing_spline(s.t[:n][ok], s.motion.eps[:n][ok, k])[1]
                               for k in range(3)])
        out['smoothing_spline'].append(np.sqrt(np.mean((spl - gyro) ** 2, axis=0)))
    return {k: np.rad2deg(np.mean(v, axis=0)) if v else np.full(3, np.nan) for k, v in out.items()}


def identify(machine: Machine, static: Sequence[Record], dynamic: Sequence[Record],
             filt_window: float, filt_order: int, shape: FrictionShape | None = None,
             log: Callable[[str], None] = lambda m: print(m, file=sys.stderr)) -> Identification:
    """Fit everything from empty-bucket records; UserError when the data cannot support a fit.

    shape: the friction curve's shape speeds; None identifies them (fit_friction_shape).
    """
    warnings: list[str] = []

    def warn(msg: str) -> None:
        warnings.append(msg)
        log(f'warning: {msg}')

    poses = collect_poses(static, (shape or FrictionShape()).v_stribeck)
    log(f'static: {len(poses.g_plane)} rest poses in {len(static)} bag(s)')
    if len(poses.g_plane) < MIN_POSES:
        raise UserError(f'static bags hold {len(poses.g_plane)} rest poses of 1 s or more; '
                        f'need at least {MIN_POSES}')
    order = np.arange(len(poses.g_plane))
    test = order[2::3]
    train = np.setdiff1d(order, test)
    static_fit = fit_static(poses, train)
    if static_fit.condition > 1e4:
        warn(f'static poses span too little of the working range (condition number '
             f'{static_fit.condition:.3g})')

    if not dynamic:
        raise UserError('no --dynamic bags given')
    everything = collect_dynamic(machine, list(dynamic) + list(static), moving_only=False)
    data = everything.moving_part(len(dynamic))
    log(f'dynamic: {len(data.tau)} moving samples in {len(dynamic)} bag(s)')
    if len(data.tau) < 2000:
        raise UserError(f'dynamic bags hold {len(data.tau)} moving samples (links faster '
                        f'than 2 deg/s); '
                        'need at least 2000 (10 s): they do not excite the dynamics')
    first = data.bag_index == 0
    tau23 = fit_tau23(data, first)
    others = sorted(set(data.bag_index.tolist()) - {0})
    tau23_test = [(str(dynamic[k].path), tau23_mape(tau23, data, data.bag_index == k))
                  for k in others]
    if not tau23_test:
        tau23_test = [(str(dynamic[0].path) + ' (training bag)', tau23_mape(tau23, data, first))]
    filt = SavitzkyGolay(window_s=filt_window, order=filt_order)
    if shape is None:
        shape = fit_friction_shape(everything)
        log(f'friction shape: sliding above {shape.v_eps * 1e3:g} mm/s, Stribeck speed '
            f'{shape.v_stribeck * 1e3:g} mm/s')
    full, noise = fit_full(machine, everything, shape, static_fit.values, filt.rate_hz, warn)
    assert full.covariance is not None, 'fit_full gives the posterior covariance'
    p = len(PARAM_NAMES)
    q = p + len(FRICTION_NAMES)
    pi_s1, pi_s2 = full.value('pi_s1'), full.value('pi_s2')
    alpha4 = float(np.arctan2(pi_s2, pi_s1))
    r4 = float(np.hypot(pi_s1, pi_s2) / machine.bucket_mass_empty)
    load_point = (r4 * np.cos(alpha4), r4 * np.sin(alpha4))
    slew_error = slew_lift_error(machine, full.values[:p], full.covariance, load_point)
    for rate, kg in slew_error.items():
        log(f'slew terms: a lift swung at {rate:g} deg/s is uncertain by ±{kg:.1f} kg '
            f'(1σ) from them')
    model = PayloadModel(
        machine_name=machine.name, pi=full.values[:p], pi_std=full.std[:p],
        friction=full.values[p:q], friction_std=full.std[p:q], rest_friction=full.values[q:],
        static_pi_s=static_fit.values, r4=r4, speed_range=speed_range(everything),
        alpha4=alpha4, friction_shape=shape, filter=filt, covariance=full.covariance, noise=noise,
        quality={'residual_rms_tau4': float(full.residual_rms[0]),
                 'residual_rms_tau34': float(full.residual_rms[1]),
                 'residual_rms_tau23': float(full.residual_rms[2]),
                 'condition_number': float(full.condition), 'fit_samples': int(full.samples),
                 'static_poses': len(poses.g_plane), 'provenance': dict(full.provenance),
                 'slew_lift_error_kg': {f'{rate:g}_deg_s': kg for rate, kg in slew_error.items()},
                 'warnings': list(warnings)},
        provenance={'static_bags': [str(r.path) for r in static],
                    'dynamic_bags': [str(r.path) for r in dynamic]},
    )
    return Identification(model=model, static=static_fit, tau23=tau23, full=full,
                          static_test_mape=static_mape(static_fit, poses, test),
                          tau23_test_mape=tau23_test, dynamic=tuple(dynamic),
                          warnings=warnings, slew_lift_error_kg=slew_error)
