"""Cylinder friction as regressor columns, beyond the paper.

The paper neglects friction and names it its main error source (Tables 3, 9).
Friction acts in the cylinders, so it is modelled there, on the rod speed
ℓ̇ = (∂ℓ/∂θj)·θ̇j, and mapped to the joint by virtual work, τfj = Ff·∂ℓ/∂θj:

    Ff(ℓ̇) = [Fc·s(ℓ̇) + Fs·exp(−(ℓ̇/vs)²)·s(ℓ̇)]·(1 − h(ℓ̇)) + Fv·ℓ̇,
    s(v) = tanh(v/v_eps),   h(v) = exp(−(v/v_eps)²)

(Coulomb, viscous, Stribeck excess) — linear in (Fc, Fv, Fs) for fixed
v_eps and vs. h is how much the rod rests: at rest a seal holds whatever
force the last motion left (estimation.rest_friction_regressor, weighted by
h), not a Coulomb force whose sign would follow the noise of the estimated
rod speed (a few mm/s at rest). The decoupled rows follow as for any joint
torques: τ4 ← τf4, τ34 ← τf3 − τf4, τ23 ← τf2 − τf3. The shape speeds are
identified from the data (identification.fit_friction_shape) among
SHAPE_GRID.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CYLINDERS = ('boom', 'stick', 'bucket')
TERMS = ('coulomb', 'viscous', 'stribeck', 'broad')
FRICTION_NAMES: tuple[str, ...] = tuple(f'f_{c}_{k}' for c in CYLINDERS for k in TERMS)


@dataclass(frozen=True)
class FrictionShape:
    """The nonlinear shape of the friction curve [m/s]: the sliding/resting speed and the Stribeck
    speed."""

    v_eps: float = 0.004
    v_stribeck: float = 0.02

    def resting(self, ldot: np.ndarray) -> np.ndarray:
        """h(ℓ̇) = exp(−(ℓ̇/v_eps)²): 1 at rest, 0 sliding."""
        h: np.ndarray = np.exp(-(np.nan_to_num(np.asarray(ldot, dtype=float)) / self.v_eps) ** 2)
        return h


BROAD = 5.0
"""The second, broader Stribeck term's speed, in multiples of v_stribeck."""
SHAPE_GRID: tuple[FrictionShape, ...] = tuple(FrictionShape(e, s) for e in (0.002,
                                                                            0.004, 0.008, 0.016)
                                              for s in (0.01, 0.02, 0.04) if s > e)
"""The shapes identify chooses among (rod speeds: mm/s at rest from the rate noise, up to ~0.4
m/s)."""


def friction_basis(ldot: np.ndarray, shape: FrictionShape = FrictionShape()) -> np.ndarray:
    """(N,3,3): per cylinder the Coulomb, viscous and Stribeck basis of its rod speed."""
    ldot = np.asarray(ldot, dtype=float)
    slide = np.tanh(ldot / shape.v_eps) * (1.0 - shape.resting(ldot))
    return np.stack([slide, ldot, np.exp(-(ldot / shape.v_stribeck) ** 2) * slide,
                     np.exp(-(ldot / (BROAD * shape.v_stribeck)) ** 2) * slide], axis=-1)


def friction_regressor(jac: np.ndarray, ldot: np.ndarray,
                       shape: FrictionShape = FrictionShape(),
                       out: np.ndarray | None = None) -> np.ndarray:
    """(N,3,3·len(TERMS)) columns over FRICTION_NAMES, rows [τ4, τ34, τ23].

    jac: (N,3) ∂ℓ/∂θ of the boom, stick and bucket cylinders; ldot: (N,3) rod speeds. out:
    written in full and returned (a view into a wider design: no copy into it afterwards).
    """
    joint = np.asarray(jac, dtype=float)[:, :, None] * friction_basis(ldot, shape)
    n, t = joint.shape[0], len(TERMS)
    if out is None:
        out = np.empty((n, 3, 3 * t))
    out[:, 0, :2 * t] = 0.0
    out[:, 0, 2 * t:] = joint[:, 2]
    out[:, 1, :t] = 0.0
    out[:, 1, t:2 * t] = joint[:, 1]
    out[:, 1, 2 * t:] = -joint[:, 2]
    out[:, 2, :t] = joint[:, 0]
    out[:, 2, t:2 * t] = -joint[:, 1]
    out[:, 2, 2 * t:] = 0.0
    return out
