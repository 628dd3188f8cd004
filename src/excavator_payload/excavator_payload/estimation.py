"""Weighing: the load mass from measured and predicted no-load torques.

Paper eq. 20: τ23_L = τ23_NL + M̂·y23, with y23 the torque per kg of a point
load (dynamics.point_load_regressor; the paper puts it at the empty bucket's
CoG (r4, α4), eq. 22–23). The paper solves eq. 21 sample by sample and
averages; here M̂ is the least-squares solution over a set of samples,
M̂ = Σ y·Δτ / Σ y², which needs no division by a small y. τ23_NL includes the
identified cylinder friction (friction.py) and, at rest, the friction held
by the last direction of motion, which the paper's static method (eq. 13)
leaves in as its main error.

Every sample also carries the variance of its no-load prediction: the
residual noise the identification found (noise.py: larger where a cylinder
holds friction at rest) plus the parameters' posterior covariance propagated
through the sample's regressor row (large in a fast swing when the slew terms
came from the priors alone). The lifts are weighed with the inverse of that
variance as each sample's weight, and a lift's uncertainty adds the same
parts up (lifts.py).

The methods are the paper's scenarios (contract section 6): `static` (rest
poses, eq. 13, Table 3), `windowed` (5 s moving windows, Table 7), `moving`
(Table 8) and `all` (Table 9).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields
from functools import lru_cache
from typing import Any

import numpy as np

from excavator_payload import segmentation
from excavator_payload.dynamics import (
    D1,
    N_PARAMS,
    S1,
    S2,
    W1,
    W2,
    ArmGeometry,
    decoupled_torques,
    point_mass_delta,
    regressor,
)
from excavator_payload.friction import TERMS, friction_regressor
from excavator_payload.machine import Machine
from excavator_payload.model import PayloadModel
from excavator_payload.noise import DECOUPLING, N_EFFECTS, zero_nan
from excavator_payload.signals import ArmSignals

TAU23 = 2
METHODS = ('static', 'windowed', 'moving', 'all')


def geometry(machine: Machine) -> ArmGeometry:
    return _geometry(machine.a2, machine.a3, machine.slew_offset)


@lru_cache(maxsize=16)
def _geometry(a2: float, a3: float, slew_offset: float) -> ArmGeometry:
    """The (frozen) ArmGeometry of these lengths [m], checked once, not at every call."""
    return ArmGeometry(a2=a2, a3=a3, slew_offset=slew_offset)


@lru_cache(maxsize=16)
def _point_columns(geom: ArmGeometry, point: tuple[float, float]) -> np.ndarray:
    """(P, 3) dπ/dM̂ of a point load at `point` and its derivatives in x and z (read-only)."""
    out = np.stack([point_mass_delta(geom, point), *load_point_derivatives(point)], axis=1)
    out.flags.writeable = False
    return out


def motion_directions(ldot: np.ndarray, v_move: float,
                      initial: np.ndarray | None = None) -> np.ndarray:
    """(N,3) sign of each cylinder's last clear motion (|ℓ̇| > v_move), carried through rests; 0
    before any."""
    ldot = zero_nan(ldot)
    n = ldot.shape[0]
    init = np.zeros(3) if initial is None else np.asarray(initial, dtype=float)
    if n == 0:
        return np.empty((0, 3))
    idx = np.where(np.abs(ldot) > v_move, np.arange(n)[:, None], -1)
    last = np.maximum.accumulate(idx, axis=0)
    signs = np.sign(np.take_along_axis(ldot, np.maximum(last, 0), axis=0))
    out: np.ndarray = np.where(last >= 0, signs, init)
    return out


def rest_friction_regressor(jac: np.ndarray, ldot: np.ndarray, directions: np.ndarray,
                            v_hold: float) -> np.ndarray:
    """(N,3,3) columns of the friction held at rest, h_j·sign_j·exp(−(ℓ̇/v_hold)²), mapped to the
    rows."""
    weight = np.exp(-(zero_nan(ldot) / v_hold) ** 2)
    joint = jac * directions * weight
    out = np.zeros((joint.shape[0], 3, 3))
    out[:, 0, 2] = joint[:, 2]
    out[:, 1, 1] = joint[:, 1]
    out[:, 1, 2] = 0.0 - joint[:, 2]
    out[:, 2, 0] = joint[:, 0]
    out[:, 2, 1] = 0.0 - joint[:, 1]
    return out


@dataclass(frozen=True)
class LoadTerms:
    """Per-sample parts of the load least squares (eq. 20), rows [τ4, τ34, τ23], and their
    uncertainty.

    dtau, y: (N,3) Δτ = τ_L − τ_NL and the torque per kg of load; valid (N,).
    var: (N,3) variance of each row's no-load prediction [N²·m²]: noise, held friction, parameters.
    For the weighing row τ23 (noise.NoiseModel, lifts.weigh):
    weight_var: (N,) the variance that weighs a sample: independent noise plus the parameters'
    part; noise: (N,) its independent-noise part (correlated in time as NoiseModel.correlation_s
    says); effects: (N,6) amplitudes of the random effects (noise.N_EFFECTS): the boom, stick and
    bucket cylinders' held forces (one per rest), then their friction curves' misfit (one per
    weighing); resting: (N,3) how much each cylinder rests (h), which bounds the rests;
    g: (N,P) ∂τ23_NL/∂θ over model.ALL_NAMES (what a parameter error does to the row);
    h: (N,2) ∂y23/∂(x, z) of the load point [N·m/(kg·m)] (what a load CoG offset does).
    Without var (None) every sample weighs the same and no uncertainty is known.
    """

    dtau: np.ndarray
    y: np.ndarray
    valid: np.ndarray
    var: np.ndarray | None = None
    weight_var: np.ndarray | None = None
    noise: np.ndarray | None = None
    effects: np.ndarray | None = None
    resting: np.ndarray | None = None
    g: np.ndarray | None = None
    h: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.valid.shape[0])

    def take(self, index: slice | np.ndarray) -> LoadTerms:
        """The terms of the given samples."""
        values: dict[str, Any] = {f.name: None if getattr(self, f.name) is None
                                  else getattr(self, f.name)[index] for f in fields(self)}
        return LoadTerms(**values)

    @staticmethod
    def join(parts: Sequence[LoadTerms]) -> LoadTerms:
        """The terms of several stretches of samples, one after the other (all with the same
        fields)."""
        def stack(name: str) -> np.ndarray | None:
            values = [getattr(p, name) for p in parts]
            return None if any(v is None for v in values) else np.concatenate(values)
        joined: dict[str, Any] = {f.name: stack(f.name) for f in fields(LoadTerms)}
        return LoadTerms(**joined)


def no_load_torques(machine: Machine, model: PayloadModel, sig: ArmSignals,
                    directions: np.ndarray | None = None) -> np.ndarray:
    """(N,3) predicted empty-bucket decoupled torques: rigid body + friction (+ held friction)."""
    clean = sig.finite()
    return _friction(model, clean, directions,
                     decoupled_torques(clean.motion, geometry(machine), model.pi))


def _friction(model: PayloadModel, clean: ArmSignals, directions: np.ndarray | None,
              tau: np.ndarray) -> np.ndarray:
    """The rigid-body torques tau (N,3) plus the identified friction and held friction."""
    tau = tau + friction_regressor(clean.jac, clean.ldot, model.friction_shape) @ model.friction
    if directions is None:
        directions = motion_directions(clean.ldot, model.friction_shape.v_stribeck)
    held = rest_friction_regressor(clean.jac, clean.ldot, directions, model.friction_shape.v_eps)
    total: np.ndarray = tau + held @ model.rest_friction
    return total


CHUNK = 4096
"""Samples whose regressor rows (CHUNK×3×P) load_terms forms at a time: memory stays that of its
outputs, whatever the record's length, and the temporaries stay in cache."""


def load_terms(machine: Machine, model: PayloadModel, sig: ArmSignals,
               directions: np.ndarray | None = None) -> LoadTerms:
    """Δτ = τ_L − τ_NL and y (torque per kg at the load point) for every sample (eq. 20), with the
    variance of each sample's no-load prediction and its sensitivities (LoadTerms).

    Per sample, so evaluated CHUNK samples at a time; only the directions of motion carry over
    (they are found over the whole record first)."""
    shape = model.friction_shape
    if directions is None:
        directions = record_directions(sig, shape.v_stribeck)
    n = len(sig)
    if n <= CHUNK:
        return _valid_terms(sig, _load_terms(machine, model, sig.finite(), directions))
    p = model.theta.shape[0]
    out = {name: np.empty((n,) + tail) for name, tail in (
        ('dtau', (3,)), ('y', (3,)), ('var', (3,)), ('weight_var', ()), ('noise', ()),
        ('effects', (N_EFFECTS,)), ('resting', (3,)), ('g', (p,)), ('h', (2,)))}
    for a in range(0, n, CHUNK):
        part = slice(a, min(n, a + CHUNK))
        for name, value in _load_terms(machine, model, sig.take(part).finite(),
                                       directions[part]).items():
            out[name][part] = value
    return _valid_terms(sig, out)


def _valid_terms(sig: ArmSignals, out: dict[str, np.ndarray]) -> LoadTerms:
    """LoadTerms of _load_terms' arrays, valid where the signals are and Δτ and y finite."""
    valid = sig.valid & np.isfinite(out['dtau']).all(axis=1) & np.isfinite(out['y']).all(axis=1)
    return LoadTerms(valid=valid, **out)


def record_directions(sig: ArmSignals, v_move: float) -> np.ndarray:
    """motion_directions of a record's rod speeds, invalid samples at rest (as sig.finite())."""
    ldot = sig.ldot if np.all(sig.valid) else np.where(sig.valid[:, None], sig.ldot, 0.0)
    return motion_directions(ldot, v_move)


def _load_terms(machine: Machine, model: PayloadModel, clean: ArmSignals,
                directions: np.ndarray) -> dict[str, np.ndarray]:
    """load_terms' arrays (but valid) for finite signals."""
    geom = geometry(machine)
    shape = model.friction_shape
    rows = np.concatenate([regressor(clean.motion, geom).transpose(1, 2, 0),
                           friction_regressor(clean.jac, clean.ldot, shape).transpose(1, 2, 0),
                           rest_friction_regressor(clean.jac, clean.ldot, directions,
                                                   shape.v_eps).transpose(1, 2, 0)], axis=1)
    dtau = clean.tau_dec - (model.theta @ rows).T
    point = _point_columns(geom, tuple(model.load_point)).T @ rows[:, :N_PARAMS]
    d, effects = model.noise.parts(clean.jac, clean.ldot)
    d = d + extrapolation_variance(model, clean.jac, clean.ldot)
    pvar = np.sum((model.covariance @ rows) * rows, axis=1).T
    c = np.ascontiguousarray
    return {'dtau': dtau, 'y': c(point[:, 0].T),
            'var': d + np.sum(effects * effects, axis=2) + pvar,
            'weight_var': d[:, TAU23] + pvar[:, TAU23], 'noise': c(d[:, TAU23]),
            'effects': c(effects[:, TAU23, :]), 'resting': model.noise.resting(clean.ldot),
            'g': c(rows[TAU23].T), 'h': c(point[TAU23, 1:].T)}


EXTRAPOLATION = 0.1
"""Relative 1σ of the viscous friction beyond the rod speeds the identification saw: the curve's
slope is fitted where the data are, and a lift raised faster than any calibration move is
extrapolated."""


def extrapolation_variance(model: PayloadModel, jac: np.ndarray, ldot: np.ndarray) -> np.ndarray:
    """(N,3) the rows' extra variance where a rod moves faster than model.speed_range [N²·m²]."""
    viscous = model.friction.reshape(3, -1)[:, TERMS.index('viscous')]
    excess = np.maximum(np.abs(zero_nan(ldot)) - model.speed_range, 0.0)
    force = EXTRAPOLATION * np.abs(viscous) * excess
    lever = (zero_nan(jac) * force)[:, None, :] * DECOUPLING[None, :, :]
    var: np.ndarray = lever**2 @ np.ones(3)
    return var


def load_point_derivatives(point: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """∂(dπ/dM̂)/∂x and ∂/∂z (P,) of a point load at (x, z) in the bucket frame
    (dynamics.point_mass_delta)."""
    x, z = point
    dx, dz = np.zeros(N_PARAMS), np.zeros(N_PARAMS)
    dx[D1], dx[S1], dx[W1], dx[W2] = 2.0 * x, 1.0, 2.0 * x, z
    dz[D1], dz[S2], dz[W1], dz[W2] = 2.0 * z, 1.0, -2.0 * z, x
    return dx, dz


@dataclass(frozen=True)
class MethodResult:
    """One method's mass estimate (None: no estimate) and the samples it used."""

    mass_kg: float | None
    samples: int

    def as_json(self) -> dict[str, Any]:
        return {'mass_kg': None if self.mass_kg is None else round(float(self.mass_kg), 3),
                'samples': self.samples}


def lsq_mass(terms: LoadTerms, mask: np.ndarray, row: int = TAU23) -> MethodResult:
    """M̂ = Σ y·Δτ / Σ y² over the masked valid samples."""
    m = np.asarray(mask, dtype=bool) & terms.valid
    den = float(np.sum(terms.y[m, row] ** 2))
    if not m.any() or den <= 0.0:
        return MethodResult(None, 0)
    return MethodResult(float(np.sum(terms.y[m, row] * terms.dtau[m, row]) / den), int(m.sum()))


def weigh_methods(sig: ArmSignals, terms: LoadTerms) -> dict[str, MethodResult]:
    """The paper's four scenarios over one record."""
    moving = segmentation.moving_mask(sig.motion.deps, terms.valid)
    poses = segmentation.rest_poses(sig.t, sig.motion.deps, terms.valid)
    pose_masses = [r.mass_kg for r in (_interval_mass(terms, p) for p in poses)
                   if r.mass_kg is not None]
    windows = segmentation.moving_windows(sig.t, moving)
    per_window = [_interval_mass(terms, w) for w in windows]
    used = [r for r in per_window if r.mass_kg is not None]
    return {
        'static': MethodResult(float(np.mean(pose_masses)) if pose_masses else None,
                               len(pose_masses)),
        'windowed': MethodResult(float(np.mean([r.mass_kg for r in used])) if used else None,
                                 int(sum(r.samples for r in used))),
        'moving': lsq_mass(terms, moving),
        'all': lsq_mass(terms, np.ones(len(sig), dtype=bool)),
    }


def best_estimate(methods: dict[str, MethodResult]) -> float | None:
    """The suite's single figure: the windowed estimate, else moving, else static."""
    for name in ('windowed', 'moving', 'static'):
        if methods[name].mass_kg is not None:
            return methods[name].mass_kg
    return None


def _interval_mass(terms: LoadTerms, interval: segmentation.Interval) -> MethodResult:
    """lsq_mass over the samples of one interval (its slice only: the same sums, in the same
    order, as over the record with a mask of it)."""
    part = slice(interval.start, interval.stop)
    return lsq_mass(LoadTerms(terms.dtau[part], terms.y[part], terms.valid[part]),
                    np.ones(len(terms.valid[part]), dtype=bool))


def _interval_mask(n: int, interval: segmentation.Interval) -> np.ndarray:
    mask = np.zeros(n, dtype=bool)
    mask[interval.start:interval.stop] = True
    return mask
