"""Offline identification of the empty-bucket model from static and dynamic bags.

- Static (paper section 4.1, eq. 6–10, Table 1): each rest pose averaged into
  one row triple of the gravitational regressor; least squares for π_s1…π_s6.
- τ23 (section 5.1, eq. 17–18, Table 5): the paper's seven parameters on
  moving samples, for comparison.
- Full decoupled model (eq. 14) extended with slew terms and cylinder
  friction: weighted least squares on all three rows of the moving samples
  (each row weighted by the inverse of its residual variance, two passes).
  Parameters a bag does not excite (no slew, for example) are held at zero
  and reported.
- Friction held at rest by the last direction of motion (history-dependent
  stiction), fitted jointly with the rest on every sample of every bag.
- Bucket CoG polar coordinates r4, α4 from π_s1, π_s2 and the known empty
  bucket mass (eq. 22–23).
"""
from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from excavator_payload import segmentation
from excavator_payload.dynamics import PARAM_NAMES, regressor, static_regressor
from excavator_payload.errors import UserError
from excavator_payload.estimation import geometry, motion_directions, rest_friction_regressor
from excavator_payload.friction import FRICTION_NAMES, FrictionShape, friction_regressor
from excavator_payload.machine import Machine
from excavator_payload.model import STATIC_NAMES, PayloadModel
from excavator_payload.records import Record

MIN_POSES = 8
TAU23_NAMES = ('pi_d3',) + STATIC_NAMES
SLEW_NAMES = tuple(n for n in PARAM_NAMES if n.startswith('pi_w'))
MIN_SLEW_RATE = np.deg2rad(5.0)
MAX_FIT_SAMPLES = 40000
HELD_NAMES = ('f_boom_held', 'f_stick_held', 'f_bucket_held')


@dataclass(frozen=True)
class Fit:
    """A least-squares fit: values, standard errors, and how well it is posed."""

    names: tuple[str, ...]
    values: np.ndarray
    std: np.ndarray
    residual_rms: np.ndarray
    condition: float
    samples: int
    fixed: tuple[str, ...] = ()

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
    velocity_rmse: dict[str, np.ndarray]
    warnings: list[str] = field(default_factory=list)


def weighted_lstsq(a: np.ndarray, b: np.ndarray, w: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """x, its standard errors, the condition number (column-scaled) and residuals of min ‖√w(Ax − b)‖.

    One thin SVD of the column-scaled, weighted matrix gives all three.
    """
    sw = np.ones(len(b)) if w is None else np.sqrt(w)
    aw = a * sw[:, None]
    scale = np.linalg.norm(aw, axis=0)
    scale[scale == 0] = 1.0
    u, sv, vt = np.linalg.svd(aw / scale, full_matrices=False)
    keep = sv > sv[0] * 1e-12
    inv = np.where(keep, 1.0 / np.where(keep, sv, 1.0), 0.0)
    x = (vt.T @ (inv * (u.T @ (b * sw)))) / scale
    resid = b - a @ x
    dof = max(len(b) - a.shape[1], 1)
    sigma2 = float(np.sum((resid * sw) ** 2) / dof)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else float('inf')
    std = np.sqrt(np.sum((vt.T * inv) ** 2, axis=1) * sigma2) / scale
    return x, std, cond, resid


# --- static poses -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Poses:
    """Rest poses averaged: ε (K,3), g·cos ρ (K,), decoupled τ (K,3), and the rest state for friction."""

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
        return Poses(np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), [])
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
    return 100.0 * np.mean(np.abs(pred - meas) / np.maximum(np.abs(meas), 1e-9), axis=0)


# --- dynamic samples --------------------------------------------------------------------------


@dataclass(frozen=True)
class DynamicData:
    """Stacked regressors of bag samples: rigid body y, friction f (moving and held), torques."""

    y: np.ndarray
    f: np.ndarray
    tau: np.ndarray
    omega_s: np.ndarray
    bag_index: np.ndarray
    moving: np.ndarray


def collect_dynamic(machine: Machine, records: Sequence[Record], shape: FrictionShape,
                    moving_only: bool = True) -> DynamicData:
    ys, fs, taus, oms, idx, mov = [], [], [], [], [], []
    for k, rec in enumerate(records):
        s = rec.signals
        moving = segmentation.moving_mask(s.motion.deps, s.valid)
        keep = moving if moving_only else s.valid
        directions = motion_directions(np.where(s.valid[:, None], s.ldot, 0.0), shape.v_stribeck)[keep]
        sub = s.take(keep)
        ys.append(regressor(sub.motion, geometry(machine)))
        held = rest_friction_regressor(sub.jac, sub.ldot, directions, shape.v_eps)
        fs.append(np.concatenate([friction_regressor(sub.jac, sub.ldot, shape), held], axis=2))
        taus.append(sub.tau_dec)
        oms.append(sub.motion.omega_s)
        idx.append(np.full(len(sub), k))
        mov.append(moving[keep])
    return DynamicData(np.concatenate(ys), np.concatenate(fs), np.concatenate(taus), np.concatenate(oms),
                       np.concatenate(idx), np.concatenate(mov))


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


def correlation_time(r: np.ndarray, max_lag: int = 2000) -> float:
    """Integrated autocorrelation time of a residual series, in samples (≥ 1).

    Friction held at rest and model errors make residuals correlated over many
    samples; weighting by 1/(σ²·τ) counts each independent stretch once, so
    priors keep their weight and the standard errors are not inflated by
    counting one rest a thousand times. They still hold no model error: on the
    reference bags small π_s terms lie several standard errors from the truth.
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


def fit_full(data: DynamicData, warn: Callable[[str], None]) -> Fit:
    """All rows, all rigid-body and friction parameters, weighted by row noise (eq. 14 extended)."""
    names = PARAM_NAMES + FRICTION_NAMES + HELD_NAMES
    rows = _thin(len(data.tau), MAX_FIT_SAMPLES // 3 * 3)
    a = np.concatenate([data.y[rows], data.f[rows]], axis=2)
    fixed = []
    if np.max(np.abs(data.omega_s), initial=0.0) < MIN_SLEW_RATE:
        fixed += list(SLEW_NAMES)
        warn('the dynamic bags hold no slew motion (|ω_s| < 5 deg/s): slew terms π_w not identified, held at 0')
    free = [i for i, n in enumerate(names) if n not in fixed]
    b = data.tau[rows]
    a_free = a[:, :, free].reshape(-1, len(free))
    weights = np.ones(3)
    prior = np.zeros((0, len(free)))
    for _ in range(3):
        w = np.concatenate([np.broadcast_to(weights, b.shape).reshape(-1), np.ones(len(prior))])
        x_free, std_free, cond, resid = weighted_lstsq(np.vstack([a_free, prior]),
                                                       np.concatenate([b.reshape(-1), np.zeros(len(prior))]), w)
        r3 = resid[:b.size].reshape(-1, 3)
        rms = np.sqrt(np.mean(r3 ** 2, axis=0))
        corr = np.array([correlation_time(r3[:, k]) for k in range(3)])
        weights = 1.0 / (np.maximum(rms, 1e-6) ** 2 * corr)
        prior = _slenderness_prior([names[i] for i in free], x_free)
    x = np.zeros(len(names))
    std = np.zeros(len(names))
    x[free] = x_free
    std[free] = std_free
    for i in free:
        scale = np.sqrt(np.mean(a[:, :, i] ** 2))
        if scale * abs(x[i]) > 0 and std[i] > abs(x[i]) and scale * std[i] > 0.05 * float(np.min(rms)):
            warn(f'{names[i]} is poorly excited by the dynamic bags (±{std[i]:.3g} on {x[i]:.3g})')
    return Fit(names, x, std, rms, cond, len(rows), tuple(fixed))


SLENDERNESS = (('pi_d1', 'pi_w1', 0.5), ('pi_d2', 'pi_w3', 0.03), ('pi_d3', 'pi_w5', 0.03))
"""π_d − π_w = 2∫ζ² dm of a link (ζ across the link in the arm plane): small for the slender
boom and stick, less so for the bucket. A Gaussian prior of that relative width keeps the
slew terms, which the bags excite only during a few swings, physical."""


def _slenderness_prior(free: list[str], x: np.ndarray) -> np.ndarray:
    """Prior rows (π_d − π_w)/σ = 0 with σ = fraction·|π_d|, over the free parameters."""
    rows = []
    for d, w, fraction in SLENDERNESS:
        if d in free and w in free:
            row = np.zeros(len(free))
            sigma = max(fraction * abs(x[free.index(d)]), 1.0)
            row[free.index(d)], row[free.index(w)] = 1.0 / sigma, -1.0 / sigma
            rows.append(row)
    return np.array(rows).reshape(-1, len(free))


# --- the whole job ----------------------------------------------------------------------------


def velocity_rmse(records: Sequence[Record], max_s: float = 4.0) -> dict[str, np.ndarray]:
    """RMSE [deg/s] of the estimated link rates against the gyros, bias removed (Table 4).

    Over the first max_s seconds of each bag: the spline's GCV costs O(N) Python work.
    """
    from excavator_payload.derivatives import smoothing_spline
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
        spl = np.column_stack([smoothing_spline(s.t[:n][ok], s.motion.eps[:n][ok, k])[1] for k in range(3)])
        out['smoothing_spline'].append(np.sqrt(np.mean((spl - gyro) ** 2, axis=0)))
    return {k: np.rad2deg(np.mean(v, axis=0)) if v else np.full(3, np.nan) for k, v in out.items()}


def identify(machine: Machine, static: Sequence[Record], dynamic: Sequence[Record],
             filt_window: float, filt_order: int, shape: FrictionShape = FrictionShape(),
             log: Callable[[str], None] = lambda m: print(m, file=sys.stderr)) -> Identification:
    """Fit everything from empty-bucket records; UserError when the data cannot support a fit."""
    warnings: list[str] = []

    def warn(msg: str) -> None:
        warnings.append(msg)
        log(f'warning: {msg}')

    poses = collect_poses(static, shape.v_stribeck)
    log(f'static: {len(poses.g_plane)} rest poses in {len(static)} bag(s)')
    if len(poses.g_plane) < MIN_POSES:
        raise UserError(f'static bags hold {len(poses.g_plane)} rest poses of 1 s or more; '
                        f'need at least {MIN_POSES}')
    order = np.arange(len(poses.g_plane))
    test = order[2::3]
    train = np.setdiff1d(order, test)
    static_fit = fit_static(poses, train)
    if static_fit.condition > 1e4:
        warn(f'static poses span too little of the working range (condition number {static_fit.condition:.3g})')

    if not dynamic:
        raise UserError('no --dynamic bags given')
    data = collect_dynamic(machine, dynamic, shape)
    log(f'dynamic: {len(data.tau)} moving samples in {len(dynamic)} bag(s)')
    if len(data.tau) < 2000:
        raise UserError(f'dynamic bags hold {len(data.tau)} moving samples (links faster than 2 deg/s); '
                        'need at least 2000 (10 s): they do not excite the dynamics')
    first = data.bag_index == 0
    tau23 = fit_tau23(data, first)
    others = sorted(set(data.bag_index.tolist()) - {0})
    tau23_test = [(str(dynamic[k].path), tau23_mape(tau23, data, data.bag_index == k)) for k in others]
    if not tau23_test:
        tau23_test = [(str(dynamic[0].path) + ' (training bag)', tau23_mape(tau23, data, first))]
    everything = collect_dynamic(machine, list(dynamic) + list(static), shape, moving_only=False)
    full = fit_full(everything, warn)
    if full.condition > 1e6:
        warn(f'the dynamic bags excite the model poorly (condition number {full.condition:.3g})')
    p = len(PARAM_NAMES)
    q = p + len(FRICTION_NAMES)
    rest = full.values[q:]
    pi_s1, pi_s2 = full.value('pi_s1'), full.value('pi_s2')
    alpha4 = float(np.arctan2(pi_s2, pi_s1))
    r4 = float(np.hypot(pi_s1, pi_s2) / machine.bucket_mass_empty)
    from excavator_payload.derivatives import SavitzkyGolay
    from excavator_payload.model import PayloadModel
    model = PayloadModel(
        machine_name=machine.name, pi=full.values[:p], pi_std=full.std[:p], friction=full.values[p:q],
        friction_std=full.std[p:q], rest_friction=rest, static_pi_s=static_fit.values, r4=r4, alpha4=alpha4,
        friction_shape=shape, filter=SavitzkyGolay(window_s=filt_window, order=filt_order),
        quality={'residual_rms_tau4': float(full.residual_rms[0]), 'residual_rms_tau34': float(full.residual_rms[1]),
                 'residual_rms_tau23': float(full.residual_rms[2]), 'condition_number': float(full.condition),
                 'fit_samples': int(full.samples), 'static_poses': int(len(poses.g_plane)),
                 'fixed_parameters': list(full.fixed), 'warnings': list(warnings)},
        provenance={'static_bags': [str(r.path) for r in static], 'dynamic_bags': [str(r.path) for r in dynamic]},
    )
    return Identification(model=model, static=static_fit, tau23=tau23, full=full,
                          static_test_mape=static_mape(static_fit, poses, test), tau23_test_mape=tau23_test,
                          velocity_rmse=velocity_rmse(dynamic), warnings=warnings)
