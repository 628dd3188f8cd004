"""Kinematics: IMU elevation/roll (contract section 2), joint angles and rates, the four-bar (section 3)."""
from __future__ import annotations

import copy
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from excavator_payload import kinematics as kin
from excavator_payload.machine import Machine, load_machine, machine_from_parameters

DEFAULT = Path(__file__).resolve().parents[1] / 'config' / 'machine.yaml'
MOUNTS = {'cabin': 0.04, 'boom': -0.3, 'stick': 0.7, 'bucket': 2.1}


@pytest.fixture(scope='module')
def machine() -> Machine:
    return load_machine(DEFAULT)


def _variant(base: Machine, edit: Callable[[dict[str, Any]], None]) -> Machine:
    params = copy.deepcopy(base.to_parameters())
    edit(params['machine'])
    return machine_from_parameters(params)


def _mounted(m: Machine, bucket_link: str, branch: int | None = None) -> Machine:
    def edit(p: dict[str, Any]) -> None:
        for k, v in MOUNTS.items():
            p['imus'][k]['mount_angle'] = v
        p['imus']['bucket']['link'] = bucket_link
        if branch is not None:
            p['linkage']['branch'] = branch
    return _variant(m, edit)


def _geometric_orientation(elevation: np.ndarray, roll: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """IMU frames built from the arm plane itself: forward f, plane normal y_w tilted by the roll, x_w in the plane."""
    zero = np.zeros_like(yaw)
    f = np.stack([np.cos(yaw), np.sin(yaw), zero], axis=-1)
    side = np.stack([-np.sin(yaw), np.cos(yaw), zero], axis=-1)
    up = np.array([0.0, 0.0, 1.0])
    y_w = np.cos(roll)[:, None] * side + np.sin(roll)[:, None] * up
    u = np.cross(f, y_w)
    x_w = np.cos(elevation)[:, None] * f + np.sin(elevation)[:, None] * u
    z_w = np.cross(x_w, y_w)
    return Rotation.from_matrix(np.stack([x_w, y_w, z_w], axis=-1)).as_quat()


@pytest.mark.parametrize('tilted', [False, True], ids=['level', 'tilted'])
def test_elevation_roll_vs_independent_construction(tilted: bool) -> None:
    rng = np.random.default_rng(1)
    n = 4000
    elevation = rng.uniform(-np.pi, np.pi, n)
    roll = rng.uniform(-1.3, 1.3, n) if tilted else np.zeros(n)
    yaw = rng.uniform(-np.pi, np.pi, n)
    quat = _geometric_orientation(elevation, roll, yaw)
    quat *= rng.choice([-1.0, 1.0], n)[:, None] * rng.uniform(0.2, 5.0, n)[:, None]
    e, r = kin.imu_elevation_roll(quat)
    assert np.max(np.abs(kin.wrap_angle(e - elevation))) < 1e-12
    assert np.max(np.abs(r - roll)) < 1e-12
    if not tilted:
        mat = Rotation.from_quat(quat).as_matrix()
        plain = np.arctan2(mat[:, 2, 0], np.einsum('ni,ni->n', mat[:, :, 0], np.cross(mat[:, :, 1], [0, 0, 1])))
        assert np.max(np.abs(kin.wrap_angle(e - plain))) < 1e-12


def test_imu_orientation_inverts_the_formula() -> None:
    rng = np.random.default_rng(2)
    n = 4000
    elevation = rng.uniform(-np.pi, np.pi, n)
    roll = rng.uniform(-1.4, 1.4, n)
    yaw = rng.uniform(-4.0, 4.0, n)
    quat = kin.imu_orientation(elevation, roll, yaw)
    assert quat.shape == (n, 4)
    np.testing.assert_allclose(np.linalg.norm(quat, axis=1), 1.0, atol=1e-14)
    expected = Rotation.from_euler('ZXY', np.stack([yaw, roll, -elevation], axis=1)).as_matrix()
    np.testing.assert_allclose(Rotation.from_quat(quat).as_matrix(), expected, atol=1e-13)
    e, r = kin.imu_elevation_roll(quat)
    assert np.max(np.abs(kin.wrap_angle(e - elevation))) < 1e-12
    assert np.max(np.abs(r - roll)) < 1e-12
    e1, r1 = kin.imu_elevation_roll(kin.imu_orientation(0.3, 0.1, 2.0))
    assert np.shape(e1) == () and abs(e1 - 0.3) < 1e-12 and abs(r1 - 0.1) < 1e-12


def test_invalid_quaternions_give_nan_without_errors() -> None:
    good = kin.imu_orientation(0.4, -0.2, 1.0)
    quat = np.stack([good, np.zeros(4), np.full(4, np.nan), np.array([np.inf, 0, 0, 1.0]), good])
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        e, r = kin.imu_elevation_roll(quat)
    assert np.isnan(e[1:4]).all() and np.isnan(r[1:4]).all()
    np.testing.assert_allclose([e[0], r[0], e[4], r[4]], [0.4, -0.2, 0.4, -0.2], atol=1e-12)


def _synthetic_imus(m: Machine, theta: np.ndarray, phi: np.ndarray, roll: np.ndarray,
                    rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Quaternions of the four IMUs for joint angles theta, each with its own yaw and mount angle."""
    eps2 = phi + theta[:, 0]
    eps23 = eps2 + theta[:, 1]
    if m.imus['bucket'].link == 'rocker':
        assert m.linkage is not None
        last = eps23 + kin.rocker_angle_from_bucket(m.linkage, m.a3, theta[:, 2])
    else:
        last = eps23 + theta[:, 2]
    links = {'cabin': phi, 'boom': eps2, 'stick': eps23, 'bucket': last}
    n = len(phi)
    return {k: kin.imu_orientation(v + m.imus[k].mount_angle, roll, rng.uniform(-np.pi, np.pi, n))
            for k, v in links.items()}


@pytest.mark.parametrize('bucket_link', ['bucket', 'rocker'])
def test_joint_angles_from_synthetic_quaternions(machine: Machine, bucket_link: str) -> None:
    m = _mounted(machine, bucket_link)
    rng = np.random.default_rng(3)
    n = 3000
    lim = np.array([m.limits.boom, m.limits.stick, m.limits.bucket])
    theta = rng.uniform(lim[:, 0], lim[:, 1], (n, 3))
    phi = rng.uniform(-0.3, 0.3, n)
    roll = rng.uniform(-0.3, 0.3, n)
    quats = _synthetic_imus(m, theta, phi, roll, rng)
    gyros = {k: np.zeros((n, 3)) for k in quats}
    s = kin.arm_state(m, quats, gyros)
    np.testing.assert_allclose(s.phi, phi, atol=1e-12)
    np.testing.assert_allclose(s.roll, roll, atol=1e-12)
    np.testing.assert_allclose(s.theta, theta, atol=1e-11)
    eps = np.cumsum(np.column_stack([phi + theta[:, 0], theta[:, 1:]]), axis=1)
    np.testing.assert_allclose(s.eps, eps, atol=1e-11)
    assert m.linkage is not None
    np.testing.assert_allclose(s.theta_r, kin.rocker_angle_from_bucket(m.linkage, m.a3, theta[:, 2]), atol=1e-11)
    assert s.theta.shape == (n, 3) and s.deps.shape == (n, 3) and s.dtheta.shape == (n, 3)
    assert s.omega_s.shape == (n,)


def test_no_linkage_gives_nan_rocker(machine: Machine) -> None:
    def edit(p: dict[str, Any]) -> None:
        p['imus']['bucket']['link'] = 'bucket'
        p['cylinders']['bucket'].update(rod_link='bucket', rod_end=[-0.27, 0.30])
        del p['linkage']
    m = _variant(machine, edit)
    rng = np.random.default_rng(4)
    theta = np.array([[0.2, -1.5, -0.8], [0.5, -2.0, 0.3]])
    quats = _synthetic_imus(m, theta, np.zeros(2), np.zeros(2), rng)
    s = kin.arm_state(m, quats, {k: np.zeros((2, 3)) for k in quats})
    assert np.isnan(s.theta_r).all()
    np.testing.assert_allclose(s.theta, theta, atol=1e-12)


def _rocker_range(m: Machine) -> np.ndarray:
    assert m.linkage is not None
    t4 = np.linspace(*m.limits.bucket, 2001)
    return kin.rocker_angle_from_bucket(m.linkage, m.a3, t4)


@pytest.mark.parametrize('branch', [-1, 1])
def test_four_bar_round_trip(machine: Machine, branch: int) -> None:
    m = _mounted(machine, 'rocker', branch=branch)
    assert m.linkage is not None
    t4 = np.linspace(*m.limits.bucket, 2001)
    thr = kin.rocker_angle_from_bucket(m.linkage, m.a3, t4)
    assert not np.isnan(thr).any()
    grid_r = np.linspace(np.min(thr), np.max(thr), 2001)
    back_r = kin.rocker_angle_from_bucket(m.linkage, m.a3, kin.bucket_angle_from_rocker(m.linkage, m.a3, grid_r))
    assert np.max(np.abs(back_r - grid_r)) < 1e-12
    back_4 = kin.bucket_angle_from_rocker(m.linkage, m.a3, thr)
    assert np.max(np.abs(back_4 - t4)) < 1e-12


def test_drocker_dbucket_vs_finite_differences(machine: Machine) -> None:
    lk = machine.linkage
    assert lk is not None
    t4 = np.linspace(*machine.limits.bucket, 1001)
    h = 1e-6
    fd = (kin.rocker_angle_from_bucket(lk, machine.a3, t4 + h) - kin.rocker_angle_from_bucket(lk, machine.a3, t4 - h)) / (2 * h)
    exact = kin.drocker_dbucket(lk, machine.a3, t4)
    assert np.max(np.abs(fd - exact) / np.abs(exact)) < 1e-6


@pytest.mark.parametrize('branch', [-1, 1])
def test_one_closure_gives_the_angle_and_its_ratio(machine: Machine, branch: int) -> None:
    """From either side of the four-bar, one closure's θ and dθr/dθ4 equal the separate functions'."""
    m = _mounted(machine, 'rocker', branch=branch)
    lk = m.linkage
    assert lk is not None
    t4 = np.linspace(*m.limits.bucket, 1001)
    thr, ratio = kin.rocker_and_ratio(lk, m.a3, t4)
    np.testing.assert_array_equal(thr, kin.rocker_angle_from_bucket(lk, m.a3, t4))
    np.testing.assert_array_equal(ratio, kin.drocker_dbucket(lk, m.a3, t4))
    back, ratio_r = kin.bucket_and_ratio(lk, m.a3, thr)
    np.testing.assert_array_equal(back, kin.bucket_angle_from_rocker(lk, m.a3, thr))
    np.testing.assert_allclose(ratio_r, ratio, rtol=1e-9)


@pytest.mark.parametrize('branch', [-1, 1])
def test_branch_rule(machine: Machine, branch: int) -> None:
    m = _mounted(machine, 'rocker', branch=branch)
    lk = m.linkage
    assert lk is not None
    t4 = np.linspace(*m.limits.bucket, 501)
    thr = kin.rocker_angle_from_bucket(lk, m.a3, t4)
    p = np.asarray(lk.rocker_pivot)
    mm = p + kin.rotate(thr, (lk.rocker_length, 0.0))
    ll = np.array([m.a3, 0.0]) + kin.rotate(t4, lk.bucket_pin)
    np.testing.assert_allclose(np.hypot(*(ll - mm).T), lk.link_length, atol=1e-12)
    cross = (mm[:, 0] - p[0]) * (ll[:, 1] - mm[:, 1]) - (mm[:, 1] - p[1]) * (ll[:, 0] - mm[:, 0])
    assert (np.sign(cross) == branch).all()
    np.testing.assert_allclose(kin.four_bar_cross(lk, m.a3, t4), cross, atol=1e-12)
    other = _mounted(machine, 'rocker', branch=-branch).linkage
    assert other is not None
    thr_other = kin.rocker_angle_from_bucket(other, m.a3, t4)
    assert np.min(np.abs(kin.wrap_angle(thr_other - thr))) > 0.1
    rng = np.random.default_rng(5)
    t4_from_r = kin.bucket_angle_from_rocker(lk, m.a3, rng.permutation(thr))
    assert not np.isnan(t4_from_r).any()
    assert (np.sign(kin.four_bar_cross(lk, m.a3, t4_from_r)) == branch).all()


def test_four_bar_that_cannot_close_is_nan(machine: Machine) -> None:
    lk = machine.linkage
    assert lk is not None
    short = replace(lk, link_length=1e-3)
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        assert np.isnan(kin.rocker_angle_from_bucket(short, machine.a3, np.array([-1.0, 0.0]))).all()
        assert np.isnan(kin.bucket_angle_from_rocker(short, machine.a3, np.array([-1.0, 0.5]))).all()
        assert np.isnan(kin.drocker_dbucket(short, machine.a3, np.array([0.0]))).all()
    assert np.isnan(kin.bucket_angle_from_rocker(lk, machine.a3, np.array([-0.35])))[0]


def _trajectory(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smooth joint angles, their rates, and the cabin pitch over time t."""
    amp = np.array([0.5, 0.6, 1.2])
    mid = np.array([0.1, -1.6, -0.6])
    freq = np.array([0.7, 1.1, 1.9])
    theta = mid + amp * np.sin(freq * t[:, None])
    dtheta = amp * freq * np.cos(freq * t[:, None])
    phi = 0.05 + 0.02 * np.sin(0.3 * t)
    return theta, dtheta, phi


@pytest.mark.parametrize('bucket_link', ['bucket', 'rocker'])
def test_rates_from_gyros(machine: Machine, bucket_link: str) -> None:
    m = _mounted(machine, bucket_link)
    t = np.linspace(0.0, 6.0, 400)
    h = 1e-6
    roll = np.full_like(t, 0.15)
    theta, dtheta, phi = _trajectory(t)
    dphi = 0.02 * 0.3 * np.cos(0.3 * t)
    quats_at = {}
    for dt in (-h, 0.0, h):
        th, _, ph = _trajectory(t + dt)
        quats_at[dt] = _synthetic_imus(m, th, ph, roll, np.random.default_rng(6))
    gyros = {}
    for k in quats_at[0.0]:
        rel = Rotation.from_quat(quats_at[-h][k]).inv() * Rotation.from_quat(quats_at[h][k])
        gyros[k] = rel.as_rotvec() / (2 * h)
    s = kin.arm_state(m, quats_at[0.0], gyros)
    np.testing.assert_allclose(s.dtheta, dtheta, rtol=0, atol=1e-6)
    deps = np.cumsum(np.column_stack([dphi + dtheta[:, 0], dtheta[:, 1:]]), axis=1)
    np.testing.assert_allclose(s.deps, deps, rtol=0, atol=1e-6)
    np.testing.assert_allclose(s.omega_s, 0.0, atol=1e-6)


def test_in_plane_and_slew_rates() -> None:
    rng = np.random.default_rng(7)
    gyro = rng.normal(size=(50, 3))
    np.testing.assert_array_equal(kin.in_plane_rate(gyro), -gyro[:, 1])
    n = 200
    tilt = Rotation.from_euler('xy', rng.uniform(-0.25, 0.25, (n, 2)))
    mount = 0.6
    rate = rng.uniform(-1.0, 1.0, n)
    psi = rng.uniform(-np.pi, np.pi, n)
    h = 1e-6

    def imu(at: float) -> Rotation:
        return tilt * Rotation.from_euler('z', (psi + rate * at)[:, None]) * Rotation.from_euler('y', -mount)
    body = (imu(-h).inv() * imu(h)).as_rotvec() / (2 * h)
    np.testing.assert_allclose(kin.slew_rate(body, mount), rate, atol=1e-7)
    e, _ = kin.imu_elevation_roll(imu(0.0).as_quat())
    cabin_pitch, _ = kin.imu_elevation_roll((tilt * Rotation.from_euler('z', psi[:, None])).as_quat())
    np.testing.assert_allclose(kin.wrap_angle(e - mount - cabin_pitch), 0.0, atol=1e-12)
