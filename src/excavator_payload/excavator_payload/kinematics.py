"""IMU orientation to elevation, roll and slew rate; joint angles; the bucket four-bar.

Contract sections 1-3. Angles in the arm plane are counter-clockwise positive in
the right-hand side view (rotation about -y); a 2-D point is (x, z) in its frame,
R(a) rotates it counter-clockwise, and the 2-D cross product is
a x b = a_x b_z - a_z b_x. Quaternions are ROS's (x, y, z, w), R(q) mapping the
IMU frame to a gravity-aligned world frame.

Everything is vectorised: a leading shape (N, ...) of any length, one sample live
or a whole bag offline. Invalid input (a zero quaternion, a four-bar that cannot
close) gives NaN, never an exception; the caller decides what a NaN means.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from .machine import Linkage, Machine

FloatArray = NDArray[np.float64]

ARM_IMUS = ('cabin', 'boom', 'stick', 'bucket')


def wrap_angle(angle: ArrayLike) -> FloatArray:
    """Angle wrapped to (-π, π], the range of every joint angle the suite reports."""
    a = np.asarray(angle, dtype=float)
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


def rotate(angle: ArrayLike, point: ArrayLike) -> FloatArray:
    """R(angle)·point for 2-D (x, z) points, counter-clockwise; shapes broadcast, result (...,
    2)."""
    a = np.asarray(angle, dtype=float)
    p = np.asarray(point, dtype=float)
    c, s = np.cos(a), np.sin(a)
    return _pair(c * p[..., 0] - s * p[..., 1], s * p[..., 0] + c * p[..., 1])


def _pair(x: FloatArray, z: FloatArray) -> FloatArray:
    """(..., 2) from two equal-shaped or broadcastable arrays (np.stack's work without its
    overhead: these run once per sample in the nodes)."""
    if np.shape(x) != np.shape(z):
        x, z = np.broadcast_arrays(x, z)
    out = np.empty(np.shape(x) + (2,))
    out[..., 0] = x
    out[..., 1] = z
    return out


def cross2(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """The 2-D cross product a x b = a_x b_z - a_z b_x (positive when b is counter-clockwise of
    a)."""
    u = np.asarray(a, dtype=np.float64)
    v = np.asarray(b, dtype=np.float64)
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _perp(u: FloatArray) -> FloatArray:
    """u rotated by +90°: the velocity direction of a point at u turning counter-clockwise."""
    return _pair(-u[..., 1], u[..., 0])


def _norm2(u: FloatArray) -> FloatArray:
    return np.hypot(u[..., 0], u[..., 1])


def _dot2(a: FloatArray, b: FloatArray) -> FloatArray:
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]


# --- IMUs (contract section 2) ---------------------------------------------------

def _quat_axes(quat_xyzw: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """World-frame x and y axes of the IMU, x_w = R(q)·e_x and y_w = R(q)·e_y, from a normalised
    q."""
    q = np.asarray(quat_xyzw, dtype=float)
    if q.shape[-1:] != (4,):
        raise ValueError(f'quaternions must have shape (N, 4) in (x, y, z, w) order, '
                         f'got {q.shape}')
    with np.errstate(invalid='ignore', divide='ignore'):
        q = q / np.sqrt(np.sum(q * q, axis=-1, keepdims=True))
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    x_w = np.empty(q.shape[:-1] + (3,))
    y_w = np.empty(q.shape[:-1] + (3,))
    x_w[..., 0] = 1.0 - 2.0 * (y * y + z * z)
    x_w[..., 1] = 2.0 * (x * y + z * w)
    x_w[..., 2] = 2.0 * (x * z - y * w)
    y_w[..., 0] = 2.0 * (x * y - z * w)
    y_w[..., 1] = 1.0 - 2.0 * (x * x + z * z)
    y_w[..., 2] = 2.0 * (y * z + x * w)
    return x_w, y_w


def imu_elevation_roll(quat_xyzw: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Elevation ε_imu and roll ρ of IMUs from their orientations (N, 4), contract section 2.

    ρ = asin(y_w·z_w), f = normalize(y_w x z_w), ε = atan2(x_w·z_w, cos ρ·(x_w·f)).
    The quaternion is normalised here; a zero or non-finite one gives NaN.
    """
    x_w, y_w = _quat_axes(quat_xyzw)
    with np.errstate(invalid='ignore', divide='ignore'):
        roll = np.arcsin(np.clip(y_w[..., 2], -1.0, 1.0))
        f = np.stack([y_w[..., 1], -y_w[..., 0]], axis=-1)
        f = f / _norm2(f)[..., None]
        elevation = np.arctan2(x_w[..., 2],
                               np.cos(roll) * (x_w[..., 0] * f[..., 0] + x_w[..., 1] * f[..., 1]))
    return elevation, roll


def _quat_mul(a: FloatArray, b: FloatArray) -> FloatArray:
    """Hamilton product a ⊗ b of (x, y, z, w) quaternions."""
    ax, ay, az, aw = (a[..., i] for i in range(4))
    bx, by, bz, bw = (b[..., i] for i in range(4))
    return np.stack([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ], axis=-1)


def imu_orientation(elevation: ArrayLike, roll: ArrayLike, yaw: ArrayLike) -> FloatArray:
    """Orientation (N, 4) xyzw of an IMU at a given elevation and roll, the inverse of
    imu_elevation_roll.

    R = Rz(yaw)·Rx(roll)·Ry(-elevation): pitch up in the arm plane (about -y), tilt
    that plane by the roll, then turn it by an arbitrary yaw. For simulators and tests.
    """
    e, r, y = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (elevation, roll, yaw)))
    zero = np.zeros_like(e)
    q_yaw = np.stack([zero, zero, np.sin(y / 2), np.cos(y / 2)], axis=-1)
    q_roll = np.stack([np.sin(r / 2), zero, zero, np.cos(r / 2)], axis=-1)
    q_pitch = np.stack([zero, -np.sin(e / 2), zero, np.cos(e / 2)], axis=-1)
    return _quat_mul(_quat_mul(q_yaw, q_roll), q_pitch)


def in_plane_rate(gyro: ArrayLike) -> FloatArray:
    """A link's elevation rate from its IMU's gyro (N, 3): -ω_y, since counter-clockwise is about
    -y."""
    return -np.asarray(gyro, dtype=float)[..., 1]


def slew_rate(gyro_cabin: ArrayLike, mount_angle: float) -> FloatArray:
    """Rate about the cabin's z (slew) axis, ω_s = ω_x sin m + ω_z cos m, m the cabin IMU's mount
    angle."""
    g = np.asarray(gyro_cabin, dtype=float)
    rate: FloatArray = g[..., 0] * np.sin(mount_angle) + g[..., 2] * np.cos(mount_angle)
    return rate


# --- the four-bar P-M-L-J4 (contract section 3) -------------------------------------

def _four_bar_from_bucket(linkage: Linkage, a3: float,
                          theta4: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(θr, M, L) in the stick frame for bucket angles θ4, by the branch rule.

    M lies on the circle of radius rocker_length about P and on the circle of radius
    link_length about L; its two positions mirror each other across the line P-L, so
    (M - P) x (L - M) = (M - P) x (L - P) has opposite signs on them and the branch
    picks exactly one. NaN where the circles do not meet.
    """
    theta_r, mx, mz, lx, lz = _four_bar_xz(linkage, a3, theta4)
    return theta_r, _pair(mx, mz), _pair(lx, lz)


def _four_bar_xz(linkage: Linkage, a3: float, theta4: ArrayLike) -> tuple[FloatArray, ...]:
    """`_four_bar_from_bucket` as (θr, M_x, M_z, L_x, L_z): the same operations on x and z
    arrays, without building (..., 2) pairs (the nodes close the four-bar for every block)."""
    px, pz = (float(v) for v in linkage.rocker_pivot)
    bx, bz = (float(v) for v in linkage.bucket_pin)
    th4 = np.asarray(theta4, dtype=float)
    c, s = np.cos(th4), np.sin(th4)
    lx = a3 + (c * bx - s * bz)
    lz = 0.0 + (s * bx + c * bz)
    wx, wz = lx - px, lz - pz
    with np.errstate(invalid='ignore', divide='ignore'):
        d = np.hypot(wx, wz)
        ux, uz = wx / d, wz / d
        along = (linkage.rocker_length ** 2 - linkage.link_length ** 2 + d * d) / (2.0 * d)
        h = np.sqrt(linkage.rocker_length ** 2 - along * along)
        bh = linkage.branch * h
        mx = px + along * ux - bh * -uz
        mz = pz + along * uz - bh * ux
    theta_r = wrap_angle(np.arctan2(mz - pz, mx - px))
    return theta_r, mx, mz, lx, lz


def rocker_angle_from_bucket(linkage: Linkage, a3: float, theta4: ArrayLike) -> FloatArray:
    """Rocker angle θr (relative to the stick) for bucket angles θ4, closed form, by the branch
    rule.

    Contract section 3; NaN where the four-bar cannot close.
    """
    return _four_bar_from_bucket(linkage, a3, theta4)[0]


def bucket_angle_from_rocker(linkage: Linkage, a3: float, theta_r: ArrayLike) -> FloatArray:
    """Bucket angle θ4 for rocker angles θr (IMU on the rocker), closed form, by the branch rule.

    L lies on the circle of radius |bucket_pin| about J4 = (a3, 0) and on the circle
    of radius link_length about M. Of its two positions, the one whose
    (M - P) x (L - M) has the sign of `branch` is taken (contract section 3). Beyond
    a bucket dead point both can carry that sign; the one farther from the rocker
    toggle (larger branch·cross product) is then taken. NaN where no closure has it.
    """
    return bucket_and_ratio(linkage, a3, theta_r)[0]


def bucket_and_ratio(linkage: Linkage, a3: float,
                     theta_r: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """(θ4, dθr/dθ4) at rocker angles θr from one closure of the four-bar (see drocker_dbucket)."""
    p = np.asarray(linkage.rocker_pivot, dtype=float)
    b = np.asarray(linkage.bucket_pin, dtype=float)
    j4 = np.array([a3, 0.0])
    thr = np.asarray(theta_r, dtype=float)
    m = p + rotate(thr, (linkage.rocker_length, 0.0))
    w = j4 - m
    with np.errstate(invalid='ignore', divide='ignore'):
        d = _norm2(w)
        u = w / d[..., None]
        along = (linkage.link_length ** 2 - float(b @ b) + d * d) / (2.0 * d)
        h = np.sqrt(linkage.link_length ** 2 - along * along)
        v = m - p
        c_along = along * cross2(v, u)
        c_perp = h * _dot2(v, u)
        side = np.where(linkage.branch * c_perp >= 0.0, 1.0, -1.0)
        best = linkage.branch * (c_along + side * c_perp)
        l_pt = m + along[..., None] * u + (side * h)[..., None] * _perp(u)
        ok = best >= 0.0
    rel = l_pt - j4
    theta4 = wrap_angle(np.arctan2(rel[..., 1], rel[..., 0]) - np.arctan2(b[1], b[0]))
    with np.errstate(invalid='ignore', divide='ignore'):
        ratio = cross2(rel, l_pt - m) / cross2(v, l_pt - m)
    return np.where(ok, theta4, np.nan), np.where(ok, ratio, np.nan)


def drocker_dbucket(linkage: Linkage, a3: float, theta4: ArrayLike) -> FloatArray:
    """dθr/dθ4 along the four-bar, closed form.

    Differentiating |L - M|² = link_length² with dL = perp(L - J4) dθ4 and
    dM = perp(M - P) dθr gives dθr/dθ4 = ((L - J4) x (L - M)) / ((M - P) x (L - M)).
    The denominator vanishes at the rocker toggle, the numerator at the bucket dead point.
    """
    return rocker_and_ratio(linkage, a3, theta4)[1]


def rocker_and_ratio(linkage: Linkage, a3: float,
                     theta4: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """(θr, dθr/dθ4) at bucket angles θ4 from one closure of the four-bar (see the two functions
    above)."""
    px, pz = (float(v) for v in linkage.rocker_pivot)
    theta_r, mx, mz, lx, lz = _four_bar_xz(linkage, a3, theta4)
    ex, ez = lx - mx, lz - mz
    with np.errstate(invalid='ignore', divide='ignore'):
        ratio = ((lx - a3) * ez - (lz - 0.0) * ex) / ((mx - px) * ez - (mz - pz) * ex)
    return theta_r, ratio


def four_bar_cross(linkage: Linkage, a3: float, theta4: ArrayLike) -> FloatArray:
    """The branch cross product (M - P) x (L - M) at bucket angles θ4 (its sign is `branch`)."""
    p = np.asarray(linkage.rocker_pivot, dtype=float)
    _, m, l_pt = _four_bar_from_bucket(linkage, a3, theta4)
    return cross2(m - p, l_pt - m)


# --- the arm state from the four IMUs (contract section 2) --------------------------

@dataclass(frozen=True)
class ArmState:
    """Angles and rates of the arm, one row per sample.

    phi, roll: cabin pitch φ and roll ρ; omega_s: slew rate ω_s; theta: joint angles
    [θ2, θ3, θ4] in (-π, π]; theta_r: rocker angle θr (NaN without a linkage);
    eps: elevations [ε2, ε23, ε234] = φ + cumulative joint angles (continuous
    through ±π, for differentiation); deps: in-plane rates of boom, stick and bucket;
    dtheta: joint rates [θ̇2, θ̇3, θ̇4].
    """

    phi: FloatArray
    roll: FloatArray
    omega_s: FloatArray
    theta: FloatArray
    theta_r: FloatArray
    eps: FloatArray
    deps: FloatArray
    dtheta: FloatArray


def arm_state(machine: Machine, quats: Mapping[str, ArrayLike],
              gyros: Mapping[str, ArrayLike]) -> ArmState:
    """Joint angles, elevations and rates from the four IMUs (keys cabin, boom, stick, bucket).

    Link elevation = ε_imu - mount_angle for every IMU; θ2 = ε_boom - φ,
    θ3 = ε_stick - ε_boom, and θ4 = ε_bucket - ε_stick with the IMU on the bucket,
    or θr = ε_rocker - ε_stick and θ4 through the linkage with it on the rocker.
    Rates are -ω_y of each IMU; on the rocker θ̇4 = θ̇r / (dθr/dθ4).
    """
    missing = [k for k in ARM_IMUS if k not in quats or k not in gyros]
    if missing:
        raise KeyError(f'arm_state needs quaternions and gyros for {", ".join(ARM_IMUS)}; missing '
                       f'{", ".join(missing)}')
    arrays = [np.asarray(quats[k], dtype=float) for k in ARM_IMUS]
    q = np.asarray(arrays if len({a.shape for a in arrays}) == 1 else np.broadcast_arrays(*arrays))
    e, r = imu_elevation_roll(q)
    mounts = np.array([machine.imus[k].mount_angle for k in ARM_IMUS]).reshape((4,)
                                                                               + (1,)
                                                                               * (e.ndim - 1))
    e = wrap_angle(e - mounts)
    elev = {key: e[i] for i, key in enumerate(ARM_IMUS)}
    rate = {key: in_plane_rate(gyros[key]) for key in ARM_IMUS}
    roll = r[0]
    phi = elev['cabin']
    omega_s = slew_rate(gyros['cabin'], machine.imus['cabin'].mount_angle)
    theta2 = wrap_angle(elev['boom'] - phi)
    theta3 = wrap_angle(elev['stick'] - elev['boom'])
    linkage = machine.linkage
    if machine.imus['bucket'].link == 'rocker':
        if linkage is None:
            raise ValueError('the bucket IMU is on the rocker but the machine has no linkage')
        theta_r = wrap_angle(elev['bucket'] - elev['stick'])
        theta4, ratio = bucket_and_ratio(linkage, machine.a3, theta_r)
        with np.errstate(invalid='ignore', divide='ignore'):
            dtheta4 = (rate['bucket'] - rate['stick']) / ratio
    else:
        theta4 = wrap_angle(elev['bucket'] - elev['stick'])
        dtheta4 = rate['bucket'] - rate['stick']
        if linkage is not None:
            theta_r = rocker_angle_from_bucket(linkage, machine.a3, theta4)
        else:
            theta_r = np.full(np.shape(theta4), np.nan)
    parts: list[FloatArray] = [phi, roll, omega_s, theta2, theta3, theta4, theta_r, dtheta4,
                               rate['cabin'], rate['boom'], rate['stick']]
    if len({np.shape(p) for p in parts}) > 1:
        parts = list(np.broadcast_arrays(*parts))
    phi, roll, omega_s, theta2, theta3, theta4, theta_r, dtheta4, r_cab, r_boom, r_stick = parts
    eps2 = phi + theta2
    eps23 = eps2 + theta3
    return ArmState(
        phi=np.array(phi),
        roll=np.array(roll),
        omega_s=np.array(omega_s),
        theta=np.stack([theta2, theta3, theta4], axis=-1),
        theta_r=np.array(theta_r),
        eps=np.stack([eps2, eps23, eps23 + theta4], axis=-1),
        deps=np.stack([r_boom, r_stick, r_stick + dtheta4], axis=-1),
        dtheta=np.stack([r_boom - r_cab, r_stick - r_boom, dtheta4], axis=-1),
    )
