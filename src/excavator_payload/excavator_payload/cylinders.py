"""Cylinder lengths ℓ(θ), lever arms ∂ℓ/∂θ, forces from pressures and joint torques τ2, τ3, τ4.

Contract section 3. Each cylinder's base is fixed in its parent link and its rod
end turns with the child about the joint between them, so both pins are written
in the parent's frame: the boom cylinder in the cabin frame (rod end turned by θ2
about the foot pin), the stick cylinder in the boom frame (by θ3 about the stick
pin (a2, 0)), the bucket cylinder in the stick frame (by θr about the rocker
pivot P, or by θ4 about the bucket pin (a3, 0)). With q the rod end, c the pivot
and p the base, ℓ = |q - p| and ∂ℓ/∂angle = (q - c) x (q - p) / ℓ. By virtual work
τj = F·∂ℓ/∂θj, counter-clockwise positive.
"""
from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from .kinematics import FloatArray, rocker_and_ratio, rocker_angle_from_bucket, rotate

if TYPE_CHECKING:
    from .machine import Machine

CYLINDERS = ('boom', 'stick', 'bucket')
PRESSURE_ORDER = ('boom_cap', 'boom_rod', 'stick_cap', 'stick_rod', 'bucket_cap', 'bucket_rod')


class PinGeometry(NamedTuple):
    """A cylinder in its parent's frame: fixed base p, pivot c of the rod end, rod end r at angle 0
    (relative to c)."""

    base: FloatArray
    pivot: FloatArray
    rod_end: FloatArray
    on_rocker: bool


def pin_geometry(machine: Machine, name: str) -> PinGeometry:
    """The pins of cylinder `name` ('boom', 'stick', 'bucket') in its parent link's frame."""
    cyl = machine.cylinders[name]
    if name == 'boom':
        pivot = (0.0, 0.0)
    elif name == 'stick':
        pivot = (machine.a2, 0.0)
    elif cyl.rod_link == 'rocker':
        if machine.linkage is None:
            raise ValueError('the bucket cylinder drives the rocker but the machine '
                             'has no linkage')
        pivot = machine.linkage.rocker_pivot
    else:
        pivot = (machine.a3, 0.0)
    return _pins(cyl.base, tuple(pivot), cyl.rod_end,
                 name == 'bucket' and cyl.rod_link == 'rocker')


@lru_cache(maxsize=64)
def _pins(base: tuple[float, float], pivot: tuple[float, float], rod_end: tuple[float, float],
          on_rocker: bool) -> PinGeometry:
    """PinGeometry of plain pins, built once (it is asked for at every sample), read-only."""
    p, c, r = (np.array(v, dtype=np.float64) for v in (base, pivot, rod_end))
    for a in (p, c, r):
        a.flags.writeable = False
    return PinGeometry(p, c, r, on_rocker)


def _theta(theta: ArrayLike) -> FloatArray:
    t = np.asarray(theta, dtype=float)
    if t.shape[-1:] != (3,):
        raise ValueError(f'joint angles must have shape (N, 3) [θ2, θ3, θ4], got {t.shape}')
    return t


def _driving_angles(machine: Machine, theta: FloatArray,
                    theta_r: ArrayLike | None) -> list[FloatArray]:
    """The angle that turns each cylinder's rod end: θ2, θ3, and θr or θ4."""
    angles = [theta[..., 0], theta[..., 1], theta[..., 2]]
    if pin_geometry(machine, 'bucket').on_rocker:
        assert machine.linkage is not None
        if theta_r is None:
            angles[2] = rocker_angle_from_bucket(machine.linkage, machine.a3, theta[..., 2])
        else:
            angles[2] = np.broadcast_to(np.asarray(theta_r, dtype=float), theta[..., 2].shape)
    return angles


def cylinder_length(geometry: PinGeometry, angle: ArrayLike) -> FloatArray:
    """ℓ = |c + R(angle)·r - p| of one cylinder at the angle of its rod end's link."""
    q = geometry.pivot + rotate(angle, geometry.rod_end)
    length: FloatArray = np.hypot(q[..., 0] - geometry.base[0], q[..., 1] - geometry.base[1])
    return length


def cylinder_lengths(machine: Machine, theta: ArrayLike,
                     theta_r: ArrayLike | None = None) -> FloatArray:
    """Lengths ℓ (N, 3) of the boom, stick and bucket cylinders at joint angles θ (N, 3).

    With the bucket cylinder on the rocker, θr is computed from θ4 through the
    linkage unless given (e.g. measured by an IMU on the rocker).
    """
    t = _theta(theta)
    angles = _driving_angles(machine, t, theta_r)
    return np.stack([cylinder_length(pin_geometry(machine, n), a)
                     for n, a in zip(CYLINDERS, angles, strict=True)], axis=-1)


def length_jacobians(machine: Machine, theta: ArrayLike) -> FloatArray:
    """∂ℓ/∂θj (N, 3) of each cylinder with respect to its own joint, closed form [m/rad].

    The bucket cylinder on the rocker goes through the linkage: ∂ℓ/∂θr · dθr/dθ4. The three
    cylinders in one pass (columns), as the nodes call this twice per block.
    """
    t = _theta(theta)
    angles = t
    ratio = None
    pins = [pin_geometry(machine, name) for name in CYLINDERS]
    if pins[2].on_rocker:
        assert machine.linkage is not None
        angles = t.copy()
        angles[..., 2], ratio = rocker_and_ratio(machine.linkage, machine.a3, t[..., 2])
    base, pivot, rod = (np.array([getattr(g, k) for g in pins]).T
                        for k in ('base', 'pivot', 'rod_end'))
    c, s = np.cos(angles), np.sin(angles)
    arm_x = c * rod[0] - s * rod[1]
    arm_z = s * rod[0] + c * rod[1]
    dx = pivot[0] + arm_x - base[0]
    dz = pivot[1] + arm_z - base[1]
    with np.errstate(invalid='ignore', divide='ignore'):
        out: FloatArray = (arm_x * dz - arm_z * dx) / np.hypot(dx, dz)
    if ratio is not None:
        out[..., 2] *= ratio
    return out


def cylinder_areas(machine: Machine) -> tuple[FloatArray, FloatArray]:
    """Cap and rod side piston areas (3,) of the boom, stick and bucket cylinders [m²]."""
    cap = np.array([machine.cylinders[n].area_cap for n in CYLINDERS])
    rod = np.array([machine.cylinders[n].area_rod for n in CYLINDERS])
    return cap, rod


def _pressures(pressures: ArrayLike) -> FloatArray:
    p = np.asarray(pressures, dtype=float)
    if p.shape[-1:] != (6,):
        raise ValueError(f'pressures must have shape (N, 6) {list(PRESSURE_ORDER)}, got {p.shape}')
    return p


def cylinder_forces(machine: Machine, pressures: ArrayLike) -> FloatArray:
    """Extension forces F = p_cap A_cap - p_rod A_rod (N, 3) [N] from raw pressures (N, 6).

    Raw values are in the order of PRESSURE_ORDER and times pressure_scale give Pa
    (contract section 2).
    """
    p = _pressures(pressures) * machine.pressure_scale
    cap, rod = cylinder_areas(machine)
    return p[..., 0::2] * cap - p[..., 1::2] * rod


def joint_torques(machine: Machine, theta: ArrayLike, pressures: ArrayLike) -> FloatArray:
    """Joint torques [τ2, τ3, τ4] (N, 3) [N·m] = F·∂ℓ/∂θj, by virtual work, counter-clockwise
    positive."""
    return cylinder_forces(machine, pressures) * length_jacobians(machine, theta)


def chamber_pressures(machine: Machine, force: ArrayLike, back_pressure: ArrayLike) -> FloatArray:
    """Raw chamber pressures (N, 6) that produce the cylinder forces (N, 3); the simulator's
    inverse.

    For F ≥ 0 the rod side holds back_pressure [Pa] and the cap side carries the
    force, for F < 0 the reverse; pressures are clipped at 0 and divided by
    pressure_scale. back_pressure is a scalar, one per cylinder (3,), or (N, 3).
    """
    f = np.asarray(force, dtype=float)
    if f.shape[-1:] != (3,):
        raise ValueError(f'forces must have shape (N, 3), got {f.shape}')
    back = np.broadcast_to(np.asarray(back_pressure, dtype=float), f.shape)
    cap, rod = cylinder_areas(machine)
    push = f >= 0.0
    p_cap = np.where(push, (f + back * rod) / cap, back)
    p_rod = np.where(push, back, (back * cap - f) / rod)
    out = np.empty(f.shape[:-1] + (6,))
    out[..., 0::2] = np.clip(p_cap, 0.0, None)
    out[..., 1::2] = np.clip(p_rod, 0.0, None)
    return out / machine.pressure_scale
