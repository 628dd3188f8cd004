"""Cylinders: lengths, lever arms ∂ℓ/∂θ, forces, torques (contract section 3); the default machine's working range."""
from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest

from excavator_payload import cylinders as cyl
from excavator_payload import kinematics as kin
from excavator_payload.machine import Machine, load_machine, machine_from_parameters

DEFAULT = Path(__file__).resolve().parents[1] / 'config' / 'machine.yaml'


@pytest.fixture(scope='module')
def machine() -> Machine:
    return load_machine(DEFAULT)


def _variant(base: Machine, edit: Callable[[dict[str, Any]], None]) -> Machine:
    params = copy.deepcopy(base.to_parameters())
    edit(params['machine'])
    return machine_from_parameters(params)


def _on_bucket(p: dict[str, Any]) -> None:
    p['cylinders']['bucket'].update(rod_link='bucket', rod_end=[-0.27, 0.30])
    p['imus']['bucket']['link'] = 'bucket'
    del p['linkage']


@pytest.fixture(scope='module')
def on_bucket(machine: Machine) -> Machine:
    return _variant(machine, _on_bucket)


def _grid(m: Machine, n: int = 1001) -> np.ndarray:
    return m.limits.grid(n)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


SHIPPED = sorted(DEFAULT.parent.glob('*.yaml'))


@pytest.mark.parametrize('path', SHIPPED, ids=[p.name for p in SHIPPED])
def test_shipped_machines_have_a_sane_working_range(path: Path) -> None:
    machine = load_machine(path)
    theta = _grid(machine)
    lk = machine.linkage
    assert lk is not None
    t4 = theta[:, 2]
    thr = kin.rocker_angle_from_bucket(lk, machine.a3, t4)
    assert not np.isnan(thr).any(), 'the four-bar closes over the whole bucket range'
    cross = kin.four_bar_cross(lk, machine.a3, t4)
    assert (np.sign(cross) == lk.branch).all()
    assert np.min(np.abs(cross)) / (lk.rocker_length * lk.link_length) > 0.25, 'rocker and link stay off the toggle'
    ratio = kin.drocker_dbucket(lk, machine.a3, t4)
    assert np.all(np.sign(ratio) == np.sign(ratio[0]))
    assert 0.3 < np.min(np.abs(ratio)) and np.max(np.abs(ratio)) < 3.0
    p = np.asarray(lk.rocker_pivot)
    j4 = np.array([machine.a3, 0.0])
    m_pt = p + kin.rotate(thr, (lk.rocker_length, 0.0))
    l_pt = j4 + kin.rotate(t4, lk.bucket_pin)
    u = (j4 - m_pt) / np.hypot(*(j4 - m_pt).T)[:, None]
    rel = l_pt - m_pt
    mirrored = m_pt + 2 * np.sum(rel * u, axis=1)[:, None] * u - rel
    assert (np.sign(_cross(m_pt - p, mirrored - m_pt)) == -lk.branch).all(), 'θ4 from θr is unambiguous'
    lengths = cyl.cylinder_lengths(machine, theta)
    jac = cyl.length_jacobians(machine, theta)
    assert np.min(lengths) > 0.5
    assert np.all(np.max(lengths, axis=0) / np.min(lengths, axis=0) < 1.8)
    assert np.min(np.abs(jac)) >= 0.1 * machine.a2 / 4.6  # lever arms scale with the machine
    assert np.all(np.sign(jac) == np.sign(jac[0])), 'no cylinder passes a dead point'
    np.testing.assert_array_equal(np.sign(jac[0]), [1.0, -1.0, -1.0])


def _lengths_by_chain(m: Machine, theta: np.ndarray) -> np.ndarray:
    """Cylinder lengths with every pin carried into the cabin frame through the joint chain."""
    def boom(p: Any) -> np.ndarray:
        return kin.rotate(theta[:, 0], p)

    def stick(p: Any) -> np.ndarray:
        return boom(np.array([m.a2, 0.0]) + kin.rotate(theta[:, 1], p))

    def bucket(p: Any) -> np.ndarray:
        return stick(np.array([m.a3, 0.0]) + kin.rotate(theta[:, 2], p))

    c = m.cylinders
    pairs = [(np.broadcast_to(c['boom'].base, theta[:, :2].shape), boom(c['boom'].rod_end)),
             (boom(c['stick'].base), stick(c['stick'].rod_end))]
    if c['bucket'].rod_link == 'rocker':
        lk = m.linkage
        assert lk is not None
        thr = kin.rocker_angle_from_bucket(lk, m.a3, theta[:, 2])
        rod = stick(np.asarray(lk.rocker_pivot) + kin.rotate(thr, c['bucket'].rod_end))
    else:
        rod = bucket(c['bucket'].rod_end)
    pairs.append((stick(c['bucket'].base), rod))
    return np.stack([np.hypot(*(q - p).T) for p, q in pairs], axis=1)


@pytest.mark.parametrize('variant', ['rocker', 'bucket'])
def test_lengths_vs_joint_chain(machine: Machine, on_bucket: Machine, variant: str) -> None:
    m = machine if variant == 'rocker' else on_bucket
    rng = np.random.default_rng(11)
    lim = np.array([m.limits.boom, m.limits.stick, m.limits.bucket])
    theta = rng.uniform(lim[:, 0], lim[:, 1], (500, 3))
    np.testing.assert_allclose(cyl.cylinder_lengths(m, theta), _lengths_by_chain(m, theta), rtol=0, atol=1e-12)
    if m.linkage is not None:
        thr = kin.rocker_angle_from_bucket(m.linkage, m.a3, theta[:, 2])
        np.testing.assert_array_equal(cyl.cylinder_lengths(m, theta, thr), cyl.cylinder_lengths(m, theta))
        shifted = cyl.cylinder_lengths(m, theta, thr + 0.1)
        assert np.all(shifted[:, :2] == cyl.cylinder_lengths(m, theta)[:, :2])
        assert np.all(shifted[:, 2] != cyl.cylinder_lengths(m, theta)[:, 2])


@pytest.mark.parametrize('variant', ['rocker', 'bucket'])
def test_length_jacobians_vs_finite_differences(machine: Machine, on_bucket: Machine, variant: str) -> None:
    m = machine if variant == 'rocker' else on_bucket
    theta = _grid(m)
    h = 1e-5
    fd = np.empty_like(theta)
    for j in range(3):
        step = np.zeros(3)
        step[j] = h
        fd[:, j] = (cyl.cylinder_lengths(m, theta + step)[:, j] - cyl.cylinder_lengths(m, theta - step)[:, j]) / (2 * h)
    exact = cyl.length_jacobians(m, theta)
    assert np.max(np.abs(fd - exact) / np.abs(exact)) < 1e-6


def _moment(pivot: np.ndarray, point: np.ndarray, force: np.ndarray) -> np.ndarray:
    return _cross(point - pivot, force)


@pytest.mark.parametrize('variant', ['rocker', 'bucket'])
def test_torques_by_statics_and_virtual_work(machine: Machine, on_bucket: Machine, variant: str) -> None:
    """τj = F·∂ℓ/∂θj equals the moment of the cylinder's push about the joint (through the four-bar's link)."""
    m = machine if variant == 'rocker' else on_bucket
    theta = _grid(m, 301)
    force = 1.0e5
    pressures = np.zeros((len(theta), 6))
    pressures[:, 0::2] = force / np.array([m.cylinders[n].area_cap for n in cyl.CYLINDERS])
    tau = cyl.joint_torques(m, theta, pressures)
    np.testing.assert_allclose(tau, force * cyl.length_jacobians(m, theta), rtol=1e-12)
    assert np.all(tau[:, 0] > 0), 'pushing the boom cylinder raises the boom'
    d = 1e-7
    lift = cyl.cylinder_lengths(m, theta + [d, 0, 0])[:, 0] - cyl.cylinder_lengths(m, theta)[:, 0]
    np.testing.assert_allclose(force * lift, tau[:, 0] * d, rtol=1e-5)
    for j, name in enumerate(cyl.CYLINDERS):
        g = cyl.pin_geometry(m, name)
        if g.on_rocker:
            lk = m.linkage
            assert lk is not None
            thr = kin.rocker_angle_from_bucket(lk, m.a3, theta[:, 2])
            q = g.pivot + kin.rotate(thr, g.rod_end)
            push = force * (q - g.base) / np.hypot(*(q - g.base).T)[:, None]
            m_pt = g.pivot + kin.rotate(thr, (lk.rocker_length, 0.0))
            j4 = np.array([m.a3, 0.0])
            l_pt = j4 + kin.rotate(theta[:, 2], lk.bucket_pin)
            e = (l_pt - m_pt) / lk.link_length
            tension = -_moment(g.pivot, q, push) / _cross(m_pt - g.pivot, e)
            moment = _moment(j4, l_pt, -tension[:, None] * e)
        else:
            q = g.pivot + kin.rotate(theta[:, j], g.rod_end)
            push = force * (q - g.base) / np.hypot(*(q - g.base).T)[:, None]
            moment = _moment(g.pivot, q, push)
        np.testing.assert_allclose(tau[:, j], moment, rtol=1e-10, err_msg=name)


def test_areas_and_forces(machine: Machine) -> None:
    boom = machine.cylinders['boom']
    assert boom.area_cap == pytest.approx(math.pi * 0.115 ** 2 / 4)
    assert boom.area_rod == pytest.approx(math.pi * (0.115 ** 2 - 0.080 ** 2) / 4)
    cap, rod = cyl.cylinder_areas(machine)
    np.testing.assert_allclose(cap, [math.pi * b ** 2 / 4 for b in (0.115, 0.120, 0.100)])
    np.testing.assert_allclose(rod, [math.pi * (b ** 2 - r ** 2) / 4 for b, r in ((0.115, 0.08), (0.12, 0.085), (0.1, 0.07))])
    p = np.array([[200e5, 30e5, 50e5, 120e5, 10e5, 0.0]])
    f = cyl.cylinder_forces(machine, p)
    assert f.shape == (1, 3)
    np.testing.assert_allclose(f[0], [200e5 * cap[0] - 30e5 * rod[0], 50e5 * cap[1] - 120e5 * rod[1], 10e5 * cap[2]])
    assert f[0, 0] > 0 > f[0, 1]
    with pytest.raises(ValueError):
        cyl.cylinder_forces(machine, np.zeros((2, 5)))
    with pytest.raises(ValueError):
        cyl.cylinder_lengths(machine, np.zeros((2, 2)))


def test_pressure_scale_in_bar(machine: Machine) -> None:
    bar = _variant(machine, lambda p: p.update(pressure_scale=1.0e5))
    rng = np.random.default_rng(12)
    p_bar = rng.uniform(0, 300, (20, 6))
    np.testing.assert_allclose(cyl.cylinder_forces(bar, p_bar), cyl.cylinder_forces(machine, p_bar * 1e5), rtol=1e-14)
    theta = _grid(machine, 20)
    np.testing.assert_allclose(cyl.joint_torques(bar, theta, p_bar), cyl.joint_torques(machine, theta, p_bar * 1e5))
    raw = cyl.chamber_pressures(bar, np.array([[1e5, -2e4, 0.0]]), 5e5)
    np.testing.assert_allclose(raw[0, [1, 2, 5]], [5.0, 5.0, 5.0])
    cap, rod = cyl.cylinder_areas(bar)
    assert raw[0, 4] == pytest.approx(5.0 * rod[2] / cap[2])


def test_chamber_pressures_round_trip(machine: Machine) -> None:
    rng = np.random.default_rng(13)
    force = rng.uniform(-3e5, 3e5, (1000, 3))
    force[:5] = 0.0
    back = 8e5
    p = cyl.chamber_pressures(machine, force, back)
    assert p.shape == (1000, 6) and np.all(p >= 0)
    np.testing.assert_allclose(cyl.cylinder_forces(machine, p), force, rtol=1e-12, atol=1e-6)
    cap, rod = p[:, 0::2], p[:, 1::2]
    push = force >= 0
    np.testing.assert_array_equal(rod[push], back)
    np.testing.assert_array_equal(cap[~push], back)
    areas = cyl.cylinder_areas(machine)
    np.testing.assert_allclose(cap[:5], np.broadcast_to(back * areas[1] / areas[0], (5, 3)))
    per_cylinder = cyl.chamber_pressures(machine, force, [1e5, 2e5, 3e5])
    np.testing.assert_allclose(cyl.cylinder_forces(machine, per_cylinder), force, rtol=1e-12, atol=1e-6)
    clipped = cyl.chamber_pressures(machine, np.array([[-1e4, 1e4, 0.0]]), -5e5)
    assert np.all(clipped >= 0)
    assert clipped[0, 0] == 0.0 and clipped[0, 3] == 0.0
