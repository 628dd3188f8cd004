"""Tests of excavator_payload.dynamics: the decoupled linear-in-parameters arm model.

The reference is Pinocchio (an independent rigid-body library): a slewing cabin
on a tilted undercarriage carrying boom, stick and bucket. Further checks: the
Lagrange equations by finite differences of independently coded energies, the
sympy derivation in tools/derive_dynamics.py, point loads and minimality.
"""
from __future__ import annotations

import importlib.util
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from excavator_payload import dynamics as dyn

G = 9.80665
WORKING_RANGE = np.deg2rad([[-45.0, 55.0], [-155.0, -35.0], [-140.0, 35.0]])  # θ2, θ3, θ4
TOOLS = Path(__file__).resolve().parents[1] / 'tools'


# --------------------------------------------------------------------------- machines

def random_link(rng: np.random.Generator, length: float) -> dyn.LinkInertia:
    """A physically valid plane-symmetric link: random mass, CoG (y = 0) and an
    inertia tensor from positive second moments, rotated about y (Ixy = Iyz = 0)."""
    mass = rng.uniform(300.0, 4000.0)
    com = (rng.uniform(-0.2, 1.0) * length, rng.uniform(-0.4, 0.4) * length)
    second = mass * rng.uniform(0.02, 0.6, 3) * length**2 / 4  # ∫x'², ∫y'², ∫z'² about the CoG
    principal = np.diag([second[1] + second[2], second[0] + second[2], second[0] + second[1]])
    b = rng.uniform(-np.pi, np.pi)
    ry = np.array([[np.cos(b), 0.0, np.sin(b)], [0.0, 1.0, 0.0], [-np.sin(b), 0.0, np.cos(b)]])
    return dyn.LinkInertia(mass, com, ry @ principal @ ry.T)


def random_machine(rng: np.random.Generator):
    geom = dyn.ArmGeometry(a2=rng.uniform(3.0, 6.5), a3=rng.uniform(1.5, 3.5),
                           slew_offset=rng.uniform(-0.3, 0.8))
    links = (random_link(rng, geom.a2), random_link(rng, geom.a3), random_link(rng, 1.4))
    height = rng.uniform(0.5, 2.0)  # boom foot pin above the slew bearing
    return geom, links, height


def random_up(rng: np.random.Generator, max_tilt_deg: float = 15.0) -> np.ndarray:
    """True 'up' in undercarriage coordinates, tilted by up to max_tilt_deg."""
    tilt = np.deg2rad(max_tilt_deg) * np.sqrt(rng.uniform())
    azimuth = rng.uniform(-np.pi, np.pi)
    return np.array([np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), np.cos(tilt)])


def pinocchio_inertia(link: dyn.LinkInertia) -> pin.Inertia:
    return pin.Inertia(link.mass, np.array([link.com[0], 0.0, link.com[1]]), link.inertia)


def build_model(geom, links, height, up, point_load=None) -> pin.Model:
    """world = undercarriage; slew joint about z; boom foot pin `slew_offset` ahead
    of the slew axis; boom, stick, bucket about -y (counter-clockwise positive)."""
    model = pin.Model()
    slew = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), 'slew')
    model.appendBodyToJoint(slew, pin.Inertia(8000.0, np.array([-0.8, 0.1, 0.9]),
                                              np.diag([9e3, 1.2e4, 1.5e4])), pin.SE3.Identity())
    offsets = ([geom.slew_offset, 0.0, height], [geom.a2, 0.0, 0.0], [geom.a3, 0.0, 0.0])
    parent = slew
    for name, link, offset in zip(('boom', 'stick', 'bucket'), links, offsets):
        joint = model.addJoint(parent, pin.JointModelRevoluteUnaligned(np.array([0.0, -1.0, 0.0])),
                               pin.SE3(np.eye(3), np.array(offset)), name)
        model.appendBodyToJoint(joint, pinocchio_inertia(link), pin.SE3.Identity())
        parent = joint
    if point_load is not None:
        mass, (x, z) = point_load
        model.appendBodyToJoint(parent, pin.Inertia(mass, np.array([x, 0.0, z]), np.zeros((3, 3))),
                                pin.SE3.Identity())
    model.gravity = pin.Motion(-G * up, np.zeros(3))
    return model


def elevation_and_roll(rotation: np.ndarray, up: np.ndarray) -> tuple[float, float]:
    """The contract's IMU elevation (section 2) of a frame, with z_w = up."""
    x_w, y_w = rotation[:, 0], rotation[:, 1]
    rho = np.arcsin(np.clip(y_w @ up, -1.0, 1.0))
    f = np.cross(y_w, up)
    f /= np.linalg.norm(f)
    return float(np.arctan2(x_w @ up, np.cos(rho) * (x_w @ f))), float(rho)


def random_states(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint positions/rates/accelerations [ψ_slew, θ2, θ3, θ4]; half in the
    working range, half anywhere; about a third without slew motion."""
    theta = np.where(rng.uniform(size=(n, 1)) < 0.5,
                     rng.uniform(WORKING_RANGE[:, 0], WORKING_RANGE[:, 1], (n, 3)),
                     rng.uniform(-np.pi, np.pi, (n, 3)))
    q = np.column_stack([rng.uniform(-np.pi, np.pi, n), theta])
    v = np.column_stack([rng.normal(0.0, 0.6, n), rng.normal(0.0, 0.8, (n, 3))])
    a = np.column_stack([rng.normal(0.0, 1.5, n), rng.normal(0.0, 3.0, (n, 3))])
    still = rng.uniform(size=n) < 0.3
    v[still, 0] = 0.0
    return q, v, a


def simulate(model: pin.Model, up: np.ndarray, q, v, a):
    """Pinocchio RNEA at each state -> (decoupled torques (N,3), Motion) with the
    motion read back the way the IMUs would: elevations from the link
    orientations, rates and accelerations as -ω_y, -α_y of each link."""
    data = model.createData()
    n = q.shape[0]
    tau = np.empty((n, 3))
    eps, deps, ddeps = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    phi, rho, omega = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        tau[i] = pin.rnea(model, data, q[i], v[i], a[i])[1:4]
        pin.forwardKinematics(model, data, q[i], v[i], a[i])
        phi[i], rho[i] = elevation_and_roll(data.oMi[1].rotation, up)
        omega[i] = data.v[1].angular[2]
        for k in range(3):
            eps[i, k] = elevation_and_roll(data.oMi[2 + k].rotation, up)[0]
            deps[i, k] = -data.v[2 + k].angular[1]
            ddeps[i, k] = -data.a[2 + k].angular[1]
    motion = dyn.Motion(eps, deps, ddeps, phi, G * np.cos(rho), omega)
    return dyn.decouple(tau), motion


def rel_err(model_tau: np.ndarray, ref_tau: np.ndarray) -> np.ndarray:
    """|diff| / max(1, |τ|) per element (N,3)."""
    return np.abs(model_tau - ref_tau) / np.maximum(1.0, np.abs(ref_tau))


@pytest.fixture(scope='module')
def pinocchio_cases():
    """Five random machines on random slopes, 300 states each (1500 in all)."""
    rng = np.random.default_rng(20240611)
    cases = []
    for _ in range(5):
        geom, links, height = random_machine(rng)
        up = random_up(rng)
        model = build_model(geom, links, height, up)
        q, v, a = random_states(rng, 300)
        tau, motion = simulate(model, up, q, v, a)
        cases.append({'geom': geom, 'links': links, 'height': height, 'up': up, 'model': model,
                      'q': q, 'v': v, 'a': a, 'tau': tau, 'motion': motion})
    return cases


# --------------------------------------------------------------------------- 1. Pinocchio

def test_matches_pinocchio_rnea(pinocchio_cases):
    worst = np.zeros(3)
    n = 0
    for case in pinocchio_cases:
        pi = dyn.parameters_from_links(case['geom'], *case['links'])
        tau = dyn.decoupled_torques(case['motion'], case['geom'], pi)
        err = rel_err(tau, case['tau'])
        worst = np.maximum(worst, err.max(axis=0))
        n += len(tau)
        # The regressor itself (not only the fast Y·π path) gives the same torques.
        y = dyn.regressor(case['motion'], case['geom'])
        assert y.shape == (len(tau), 3, len(dyn.PARAM_NAMES))
        np.testing.assert_allclose(y @ pi, tau, rtol=1e-12, atol=1e-9)
    print(f'\nmax relative error vs Pinocchio over {n} states [τ4, τ34, τ23]: {worst}')
    assert n >= 1000
    assert np.all(worst <= 1e-9), worst


def test_pinocchio_states_are_demanding(pinocchio_cases):
    """Sanity of the reference: the cabins are really tilted and slewing, the
    joint angles leave the working range, and dropping the slew or the tilt
    terms would be caught by the 1e-9 check above."""
    case = pinocchio_cases[0]
    m, geom = case['motion'], case['geom']
    pi = dyn.parameters_from_links(geom, *case['links'])
    theta = np.diff(np.column_stack([m.phi, m.eps]), axis=1)
    assert np.ptp(m.phi) > 0.05 and np.abs(m.g_plane - G).max() > 1e-3
    assert np.abs(m.omega_s).max() > 1.0
    assert np.any(np.abs(theta[:, 0]) > np.deg2rad(90))
    no_slew = dyn.Motion(m.eps, m.deps, m.ddeps, m.phi, m.g_plane, np.zeros(len(m)))
    level = dyn.Motion(m.eps - m.phi[:, None], m.deps, m.ddeps, np.zeros(len(m)),
                       np.full(len(m), G), m.omega_s)
    for wrong in (no_slew, level):
        assert rel_err(dyn.decoupled_torques(wrong, geom, pi), case['tau']).max() > 1e-4


def test_slew_acceleration_and_coriolis_give_no_pin_torque(pinocchio_cases):
    """Pinocchio: changing ω̇_s (and with it every slew Coriolis/Euler force)
    leaves τ2, τ3, τ4 unchanged, as the derivation says."""
    case = pinocchio_cases[1]
    model, data = case['model'], case['model'].createData()
    for i in range(50):
        q, v, a = case['q'][i], case['v'][i], case['a'][i].copy()
        base = pin.rnea(model, data, q, v, a)[1:4].copy()
        a[0] += 5.0
        moved = pin.rnea(model, data, q, v, a)[1:4]
        assert np.all(np.abs(moved - base) <= 1e-9 * np.maximum(1.0, np.abs(base)))
        slew_torque_change = pin.rnea(model, data, q, v, a)[0] - pin.rnea(model, data, q, v, case['a'][i])[0]
        assert abs(slew_torque_change) > 1.0  # ω̇_s does act on the slew joint itself


# --------------------------------------------------------------------------- 2. point load

def test_point_load_matches_pinocchio(pinocchio_cases):
    rng = np.random.default_rng(7)
    for case in pinocchio_cases[:3]:
        mass = rng.uniform(200.0, 2000.0)
        point = (rng.uniform(0.2, 1.2), rng.uniform(-0.3, 0.6))
        loaded = build_model(case['geom'], case['links'], case['height'], case['up'], (mass, point))
        tau_loaded, motion = simulate(loaded, case['up'], case['q'], case['v'], case['a'])
        per_kg = dyn.point_load_regressor(motion, case['geom'], point)
        assert per_kg.shape == (len(motion), 3)
        delta = tau_loaded - case['tau']
        scale = np.maximum(1.0, np.abs(tau_loaded))
        assert np.all(np.abs(mass * per_kg - delta) <= 1e-9 * scale)
        np.testing.assert_allclose(
            per_kg, dyn.regressor(motion, case['geom']) @ dyn.point_mass_delta(case['geom'], point),
            rtol=1e-12, atol=1e-12)


def test_point_mass_delta_is_the_parallel_axis_change():
    """π of the bucket plus a point mass (combined by Pinocchio's inertia
    algebra) equals π + M̂ dπ."""
    rng = np.random.default_rng(3)
    geom, (boom, stick, bucket), _ = random_machine(rng)
    mass, point = 640.0, (0.9, 0.35)
    total = pinocchio_inertia(bucket) + pin.Inertia(mass, np.array([point[0], 0.0, point[1]]),
                                                    np.zeros((3, 3)))
    c = total.lever
    combined = dyn.LinkInertia(total.mass, (c[0], c[2]), total.inertia)
    expected = dyn.parameters_from_links(geom, boom, stick, bucket) + mass * dyn.point_mass_delta(geom, point)
    np.testing.assert_allclose(dyn.parameters_from_links(geom, boom, stick, combined), expected,
                               rtol=1e-12, atol=1e-9)


def test_point_load_at_bucket_cog_is_the_papers_eq_12():
    """Static, load at the bucket CoG (r4, α4): Δτ4 = M̂ g r4 cos(ε234 + α4),
    Δτ34 = M̂ g a3 cos ε23, Δτ23 = M̂ g a2 cos ε2 (eq. 12)."""
    rng = np.random.default_rng(5)
    geom = dyn.ArmGeometry(4.6, 2.5, 0.15)
    r4, alpha4 = 0.8, 0.6
    eps = rng.uniform(-np.pi, np.pi, (100, 3))
    per_kg = dyn.point_load_regressor(dyn.Motion.static(eps, 0.1, G), geom,
                                      (r4 * np.cos(alpha4), r4 * np.sin(alpha4)))
    expected = G * np.column_stack([r4 * np.cos(eps[:, 2] + alpha4), geom.a3 * np.cos(eps[:, 1]),
                                    geom.a2 * np.cos(eps[:, 0])])
    np.testing.assert_allclose(per_kg, expected, rtol=1e-12, atol=1e-12)


# --------------------------------------------------------------------------- 3. finite differences

def potential(eps: np.ndarray, g_plane: float, geom, links) -> float:
    """Potential energy of the arm in the arm plane, from the CoG heights."""
    def unit(u):
        return np.array([np.cos(u), np.sin(u)])

    def rot(u):
        return np.array([[np.cos(u), -np.sin(u)], [np.sin(u), np.cos(u)]])

    pins = (np.zeros(2), geom.a2 * unit(eps[0]), geom.a2 * unit(eps[0]) + geom.a3 * unit(eps[1]))
    return sum(link.mass * g_plane * (pins[k] + rot(eps[k]) @ np.array(link.com))[1]
               for k, link in enumerate(links))


def test_static_regressor_is_the_potential_gradient():
    rng = np.random.default_rng(11)
    for _ in range(20):
        geom, links, _ = random_machine(rng)
        pi = dyn.parameters_from_links(geom, *links)
        eps = rng.uniform(-np.pi, np.pi, 3)
        g_plane = G * np.cos(rng.uniform(-0.25, 0.25))
        h = 1e-6
        grad = np.array([(potential(eps + h * e, g_plane, geom, links)
                          - potential(eps - h * e, g_plane, geom, links)) / (2 * h) for e in np.eye(3)])
        expected = grad[::-1]  # generalized forces of (ε2, ε23, ε234) -> rows τ23, τ34, τ4
        ys = dyn.static_regressor(eps[None], g_plane)
        assert ys.shape == (1, 3, 6)
        got = ys[0] @ pi[dyn.S1:dyn.S6 + 1]
        assert np.all(np.abs(got - expected) <= 1e-6 * max(1.0, np.abs(expected).max()))
        full = dyn.decoupled_torques(dyn.Motion.static(eps, 0.0, g_plane), geom, pi)[0]
        np.testing.assert_allclose(full, got, rtol=1e-12, atol=1e-9)


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot_minus_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


def lagrangian(u, du, psi, omega, geom, links, height, up) -> float:
    """L = T − V in 3-D vector mechanics: the cabin turns by ψ about the world z
    (undercarriage), the links by the absolute angles u about the cabin's −y."""
    rz = _rot_z(psi)
    ez = np.array([0.0, 0.0, 1.0])
    foot = np.array([geom.slew_offset, 0.0, height])
    e = [np.array([np.cos(x), 0.0, np.sin(x)]) for x in u]
    de = [np.array([-np.sin(x), 0.0, np.cos(x)]) * dx for x, dx in zip(u, du)]
    origins = [foot, foot + geom.a2 * e[0], foot + geom.a2 * e[0] + geom.a3 * e[1]]
    d_origins = [np.zeros(3), geom.a2 * de[0], geom.a2 * de[0] + geom.a3 * de[1]]
    t_kin = v_pot = 0.0
    for k, link in enumerate(links):
        r_link = rz @ _rot_minus_y(u[k])
        spin = omega * ez + rz @ np.array([0.0, -du[k], 0.0])
        lever = r_link @ np.array([link.com[0], 0.0, link.com[1]])
        o_world = rz @ origins[k]
        v_cog = rz @ d_origins[k] + np.cross(omega * ez, o_world) + np.cross(spin, lever)
        inertia_world = r_link @ link.inertia @ r_link.T
        t_kin += 0.5 * link.mass * v_cog @ v_cog + 0.5 * spin @ inertia_world @ spin
        v_pot += link.mass * G * up @ (o_world + lever)
    return t_kin - v_pot


def lagrange_torques(u, du, ddu, psi, omega, domega, args) -> np.ndarray:
    """d/dt ∂L/∂u̇ − ∂L/∂u by finite differences (L is quadratic in the rates, so
    the rate derivative is exact; the time derivative follows the trajectory)."""
    def momentum(u_, du_, psi_, om_):
        h = 1e-3
        return np.array([(lagrangian(u_, du_ + h * e, psi_, om_, *args)
                          - lagrangian(u_, du_ - h * e, psi_, om_, *args)) / (2 * h) for e in np.eye(3)])

    h = 1e-4
    ahead = momentum(u + du * h + 0.5 * ddu * h**2, du + ddu * h, psi + omega * h + 0.5 * domega * h**2,
                     omega + domega * h)
    behind = momentum(u - du * h + 0.5 * ddu * h**2, du - ddu * h, psi - omega * h + 0.5 * domega * h**2,
                      omega - domega * h)
    hq = 1e-6
    grad = np.array([(lagrangian(u + hq * e, du, psi, omega, *args)
                      - lagrangian(u - hq * e, du, psi, omega, *args)) / (2 * hq) for e in np.eye(3)])
    tau_abs = (ahead - behind) / (2 * h) - grad  # generalized forces of q2, q23, q234
    return tau_abs[::-1]  # -> [τ4, τ34, τ23]


def test_lagrange_equations_by_finite_differences():
    rng = np.random.default_rng(13)
    worst = 0.0
    for _ in range(25):
        geom, links, height = random_machine(rng)
        up = random_up(rng)
        u = rng.uniform(-np.pi, np.pi, 3)
        du, ddu = rng.normal(0.0, 0.8, 3), rng.normal(0.0, 3.0, 3)
        psi, omega, domega = rng.uniform(-np.pi, np.pi), rng.normal(0.0, 0.8), rng.normal(0.0, 2.0)
        reference = lagrange_torques(u, du, ddu, psi, omega, domega, (geom, links, height, up))
        up_cabin = _rot_z(psi).T @ up
        rho = np.arcsin(up_cabin[1])
        phi = np.arctan2(up_cabin[0], up_cabin[2])
        motion = dyn.Motion(phi + u, du, ddu, phi, G * np.cos(rho), omega)
        got = dyn.decoupled_torques(motion, geom, dyn.parameters_from_links(geom, *links))[0]
        err = np.abs(got - reference) / np.maximum(1.0, np.abs(reference).max())
        worst = max(worst, err.max())
    assert worst <= 1e-6, worst


# --------------------------------------------------------------------------- 4. sympy

def load_derivation():
    spec = importlib.util.spec_from_file_location('derive_dynamics', TOOLS / 'derive_dynamics.py')
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault('derive_dynamics', module)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_sympy_derivation_agrees_with_module():
    derivation = load_derivation()
    report = derivation.check_against_module(n_samples=200, seed=1)
    assert report['leftover'] == []          # π absorbs every mass parameter; ω̇_s drops out
    assert report['residual_zero']           # Y·π is exactly the Lagrangian torque
    assert report['max_rel_err'] < 1e-12, report
    assert report['rank'] == report['n_params'] == len(dyn.PARAM_NAMES)
    assert [str(p) for p in derivation.derive()['pi']] == list(dyn.PARAM_NAMES)


# --------------------------------------------------------------------------- 5. rank, structure

@pytest.mark.parametrize('slew_offset', [0.0, 0.15, -0.4])
def test_parameters_are_minimal(slew_offset):
    rng = np.random.default_rng(17)
    n = 400
    geom = dyn.ArmGeometry(4.6, 2.5, slew_offset)
    phi = rng.uniform(-0.2, 0.2, n)
    motion = dyn.Motion(phi[:, None] + rng.uniform(-np.pi, np.pi, (n, 3)), rng.normal(0, 1, (n, 3)),
                        rng.normal(0, 2, (n, 3)), phi, G * np.cos(rng.uniform(-0.2, 0.2, n)),
                        rng.normal(0, 0.7, n))
    stacked = dyn.regressor(motion, geom).reshape(-1, len(dyn.PARAM_NAMES))
    sv = np.linalg.svd(stacked / np.linalg.norm(stacked, axis=0), compute_uv=False)
    assert np.linalg.matrix_rank(stacked) == len(dyn.PARAM_NAMES)
    assert sv[-1] / sv[0] > 1e-3
    # Without slewing the π_w are invisible (their columns vanish), the rest stays full rank.
    still = dyn.Motion(motion.eps, motion.deps, motion.ddeps, motion.phi, motion.g_plane, np.zeros(n))
    y_still = dyn.regressor(still, geom).reshape(-1, len(dyn.PARAM_NAMES))
    assert np.all(y_still[:, dyn.W1:] == 0.0)
    assert np.linalg.matrix_rank(y_still[:, :dyn.W1]) == dyn.W1


@pytest.mark.parametrize('n', [1, 7, 9000])
def test_weighted_sums_are_the_regressor_times_each_weight_vector(n):
    """Y·w_k from one evaluation of the terms equals the full regressor times w_k (one sample, a few, more
    than one evaluation block), slewing and not."""
    rng = np.random.default_rng(n)
    geom = dyn.ArmGeometry(4.6, 2.5, 0.15)
    phi = rng.uniform(-0.2, 0.2, n)
    omega = np.where(rng.uniform(size=n) < 0.5, 0.0, rng.normal(0, 0.7, n))
    motion = dyn.Motion(phi[:, None] + rng.uniform(-np.pi, np.pi, (n, 3)), rng.normal(0, 1, (n, 3)),
                        rng.normal(0, 2, (n, 3)), phi, G * np.cos(rng.uniform(-0.2, 0.2, n)), omega)
    weights = rng.normal(size=(3, len(dyn.PARAM_NAMES)))
    got = dyn.weighted_sums(motion, geom, weights)
    y = dyn.regressor(motion, geom)
    assert got.shape == (3, n, 3)
    for k in range(3):
        np.testing.assert_allclose(got[k], y @ weights[k], rtol=1e-12, atol=1e-9)


def test_param_names_and_static_regressor_eq_10():
    assert dyn.PARAM_NAMES == ('pi_d1', 'pi_d2', 'pi_d3', 'pi_s1', 'pi_s2', 'pi_s3', 'pi_s4', 'pi_s5',
                               'pi_s6', 'pi_w1', 'pi_w2', 'pi_w3', 'pi_w4', 'pi_w5', 'pi_w6')
    eps = np.array([[0.3, -0.9, -2.0]])
    ys = dyn.static_regressor(eps, G)[0]
    c, s = np.cos(eps[0]), np.sin(eps[0])
    expected = G * np.array([[c[2], -s[2], 0, 0, 0, 0], [0, 0, c[1], -s[1], 0, 0], [0, 0, 0, 0, c[0], -s[0]]])
    np.testing.assert_allclose(ys, expected, rtol=0, atol=1e-15)
    y = dyn.regressor(dyn.Motion.static(eps, 0.05, G), dyn.ArmGeometry(4.6, 2.5, 0.15))[0]
    np.testing.assert_allclose(y[:, dyn.S1:dyn.S6 + 1], expected, atol=1e-15)
    assert np.all(y[:, :dyn.S1] == 0) and np.all(y[:, dyn.W1:] == 0)


def test_parameters_from_links_known_values():
    geom = dyn.ArmGeometry(4.0, 2.0, 0.2)
    inertia = np.array([[10.0, 0.0, -3.0], [0.0, 50.0, 0.0], [-3.0, 0.0, 45.0]])
    boom = dyn.LinkInertia(1000.0, (2.0, 0.5), inertia)
    stick = dyn.LinkInertia(500.0, (1.0, -0.2), inertia)
    bucket = dyn.LinkInertia(300.0, (0.5, 0.4), inertia)
    pi = dict(zip(dyn.PARAM_NAMES, dyn.parameters_from_links(geom, boom, stick, bucket)))
    assert pi['pi_d1'] == pytest.approx(50.0 + 300.0 * (0.25 + 0.16))
    assert pi['pi_d2'] == pytest.approx(50.0 + 500.0 * (1.0 + 0.04) + 300.0 * 4.0)
    assert pi['pi_d3'] == pytest.approx(50.0 + 1000.0 * 4.25 + 800.0 * 16.0)
    assert pi['pi_s1'] == pytest.approx(150.0) and pi['pi_s2'] == pytest.approx(120.0)
    assert pi['pi_s3'] == pytest.approx(300.0 * 2.0 + 500.0) and pi['pi_s4'] == pytest.approx(-100.0)
    assert pi['pi_s5'] == pytest.approx(800.0 * 4.0 + 2000.0) and pi['pi_s6'] == pytest.approx(500.0)
    # ∫(ξ²−ζ²) = Izz − Ixx + m(cx² − cz²); ∫ξζ = −Ixz + m cx cz
    assert pi['pi_w1'] == pytest.approx(35.0 + 300.0 * (0.25 - 0.16))
    assert pi['pi_w2'] == pytest.approx(3.0 + 300.0 * 0.2)
    assert pi['pi_w3'] == pytest.approx(35.0 + 500.0 * (1.0 - 0.04) + 300.0 * 4.0)
    assert pi['pi_w4'] == pytest.approx(3.0 - 100.0)
    assert pi['pi_w5'] == pytest.approx(35.0 + 1000.0 * (4.0 - 0.25) + 800.0 * 16.0)
    assert pi['pi_w6'] == pytest.approx(3.0 + 1000.0)


def test_decouple_round_trip():
    rng = np.random.default_rng(19)
    tau = rng.normal(0, 1e4, (50, 3))
    dec = dyn.decouple(tau)
    np.testing.assert_allclose(dec[:, 0], tau[:, 2])
    np.testing.assert_allclose(dec[:, 1], tau[:, 1] - tau[:, 2])
    np.testing.assert_allclose(dec[:, 2], tau[:, 0] - tau[:, 1])
    np.testing.assert_allclose(dyn.joint_torques_from_decoupled(dec), tau, rtol=1e-12)
    # virtual work: τ2 δθ2 + τ3 δθ3 + τ4 δθ4 = τ23 δq2 + τ34 δq23 + τ4 δq234
    dtheta = rng.normal(size=(50, 3))
    dq = np.cumsum(dtheta, axis=1)
    np.testing.assert_allclose(np.sum(tau * dtheta, axis=1), np.sum(dec[:, ::-1] * dq, axis=1), rtol=1e-9)


def test_input_validation():
    eps = np.zeros((4, 3))
    with pytest.raises(ValueError):
        dyn.Motion(eps, np.zeros((4, 2)), eps, np.zeros(4), np.full(4, G), np.zeros(4))
    with pytest.raises(ValueError):
        dyn.Motion(eps, eps, eps, np.zeros(5), np.full(4, G), np.zeros(4))
    with pytest.raises(ValueError):
        dyn.LinkInertia(100.0, (1.0, 0.0), np.array([[1.0, 0.2, 0.0], [0.2, 1.0, 0.0], [0.0, 0.0, 1.0]]))
    with pytest.raises(ValueError):
        dyn.ArmGeometry(-1.0, 2.0, 0.0)
    with pytest.raises(ValueError):
        dyn.decoupled_torques(dyn.Motion.static(eps, 0.0, G), dyn.ArmGeometry(4.6, 2.5, 0.1), np.zeros(9))
    single = dyn.Motion.static(np.array([0.1, -0.5, -1.0]), 0.0, G)  # one sample, scalars broadcast
    assert single.eps.shape == (1, 3) and single.omega_s.shape == (1,)


def test_vectorised_and_fast():
    rng = np.random.default_rng(23)
    n = 200_000
    motion = dyn.Motion(rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), rng.normal(size=(n, 3)),
                        rng.normal(0, 0.1, n), np.full(n, G), rng.normal(size=n))
    geom = dyn.ArmGeometry(4.6, 2.5, 0.15)
    pi = rng.normal(size=len(dyn.PARAM_NAMES))
    t0 = time.perf_counter()
    tau = dyn.decoupled_torques(motion, geom, pi)
    t1 = time.perf_counter()
    y = dyn.regressor(motion, geom)
    t2 = time.perf_counter()
    np.testing.assert_allclose(y[:1000] @ pi, tau[:1000], rtol=1e-12, atol=1e-12)
    assert t1 - t0 < 1.0 and t2 - t1 < 1.5, (t1 - t0, t2 - t1)  # ~0.04 s and ~0.1 s when idle
