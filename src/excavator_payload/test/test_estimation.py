"""Tests of excavator_payload.estimation: the load least squares of eq. 20 over the paper's scenarios.

ArmSignals are built directly from a smooth synthetic trajectory (minimum-jerk
moves between rests, slewing during the first move, a pitched and rolled
cabin) whose decoupled torques are the rigid-body model of the true links,
plus a point load at the empty bucket's CoG, plus cylinder friction and the
friction held at rest in the direction of the last motion. A PayloadModel
holding the true π and friction must then see Δτ = M·y exactly, so every
method weighs the load to rounding.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from excavator_payload import cylinders
from excavator_payload.dynamics import (Motion, joint_torques_from_decoupled, parameters_from_links,
                                        point_load_regressor, regressor)
from excavator_payload.estimation import (METHODS, LoadTerms, MethodResult, best_estimate, geometry, load_terms,
                                          lsq_mass, motion_directions, no_load_torques, rest_friction_regressor,
                                          weigh_methods)
from excavator_payload.friction import FRICTION_NAMES, FrictionShape, friction_regressor
from excavator_payload.machine import load_machine
from excavator_payload.model import ALL_NAMES, PayloadModel
from excavator_payload.noise import N_FEATURES, NoiseModel
from excavator_payload.segmentation import moving_mask, rest_poses
from excavator_payload.signals import ArmSignals
from excavator_payload.simulation.truth import true_links

ROOT = Path(__file__).resolve().parents[1]
RATE = 200.0
DEG = np.pi / 180.0
LOAD_KG = 650.0
PHI, ROLL = 0.03, -0.02
FRICTION = np.array([1500.0, 20000.0, 400.0, 100.0, 1600.0, 21000.0, 450.0, 120.0, 1350.0, 18000.0, 350.0, 90.0])
HELD = np.array([1200.0, 1500.0, 900.0])
START = np.array([0.0, -90.0, -60.0]) * DEG
# (start [s], duration [s], Δθ2, Δθ3, Δθ4 [deg]); rests between the moves
MOVES = ((2.0, 8.0, 30.0, -40.0, 50.0), (12.5, 8.0, -20.0, 35.0, -60.0), (23.0, 8.0, 0.0, 30.0, 0.0))
DURATION = 33.0
REST_SPANS = ((0.0, 2.0), (10.0, 12.5), (20.5, 23.0), (31.0, 33.0))


def min_jerk(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """s, ds/du, d²s/du² of the minimum-jerk blend, flat outside [0, 1]."""
    u = np.clip(u, 0.0, 1.0)
    inside = (u > 0.0) & (u < 1.0)
    s = 10 * u**3 - 15 * u**4 + 6 * u**5
    ds = np.where(inside, 30 * u**2 - 60 * u**3 + 30 * u**4, 0.0)
    dds = np.where(inside, 60 * u - 180 * u**2 + 120 * u**3, 0.0)
    return s, ds, dds


def trajectory(t: np.ndarray):
    theta = np.tile(START, (len(t), 1))
    dtheta = np.zeros_like(theta)
    ddtheta = np.zeros_like(theta)
    for t0, dur, *delta in MOVES:
        s, ds, dds = min_jerk((t - t0) / dur)
        d = np.asarray(delta) * DEG
        theta += s[:, None] * d
        dtheta += ds[:, None] * d / dur
        ddtheta += dds[:, None] * d / dur**2
    _, ds, _ = min_jerk((t - MOVES[0][0]) / MOVES[0][1])
    omega_s = 0.35 * ds  # slewing during the first move, up to 0.66 rad/s
    return theta, dtheta, ddtheta, omega_s


@pytest.fixture(scope='module')
def machine():
    return load_machine(ROOT / 'config' / 'machine.yaml')


@pytest.fixture(scope='module')
def truth(machine):
    boom, stick, bucket = true_links(machine)
    geom = geometry(machine)
    pi = parameters_from_links(geom, boom, stick, bucket)
    cx, cz = bucket.com
    model = PayloadModel(machine_name=machine.name, pi=pi, pi_std=np.zeros_like(pi), friction=FRICTION,
                         friction_std=np.zeros(len(FRICTION_NAMES)), rest_friction=HELD, static_pi_s=pi[3:9],
                         r4=float(np.hypot(cx, cz)), alpha4=float(np.arctan2(cz, cx)))
    return model


def make_signals(machine, model: PayloadModel, load_kg: float) -> ArmSignals:
    t = np.arange(0.0, DURATION, 1.0 / RATE)
    theta, dtheta, ddtheta, omega_s = trajectory(t)
    n = len(t)
    motion = Motion(eps=PHI + np.cumsum(theta, axis=1), deps=np.cumsum(dtheta, axis=1),
                    ddeps=np.cumsum(ddtheta, axis=1), phi=np.full(n, PHI),
                    g_plane=np.full(n, machine.gravity * np.cos(ROLL)), omega_s=omega_s)
    geom = geometry(machine)
    jac = cylinders.length_jacobians(machine, theta)
    ldot = jac * dtheta
    shape = model.friction_shape
    directions = motion_directions(ldot, shape.v_stribeck)
    tau_dec = (regressor(motion, geom) @ model.pi
               + load_kg * point_load_regressor(motion, geom, model.load_point)
               + friction_regressor(jac, ldot, shape) @ model.friction
               + rest_friction_regressor(jac, ldot, directions, shape.v_eps) @ model.rest_friction)
    return ArmSignals(t=t, motion=motion, theta=theta, dtheta=dtheta, jac=jac, ldot=ldot,
                      tau=joint_torques_from_decoupled(tau_dec), tau_dec=tau_dec, gyro_rates=motion.deps.copy(),
                      valid=np.ones(n, dtype=bool))


@pytest.fixture(scope='module')
def loaded(machine, truth):
    return make_signals(machine, truth, LOAD_KG)


def test_trajectory_has_every_scenario(loaded):
    """The synthetic record holds what each method needs: rests of ≥ 1 s and 5 s moving windows."""
    assert np.all(np.abs(loaded.motion.omega_s) <= 0.66) and np.abs(loaded.motion.omega_s).max() > 0.6
    poses = rest_poses(loaded.t, loaded.motion.deps, loaded.valid)
    assert len(poses) == len(REST_SPANS)
    moving = moving_mask(loaded.motion.deps, loaded.valid)
    assert 0.4 < moving.mean() < 0.85
    assert np.all(np.abs(loaded.ldot).max(axis=0) > 0.05)  # every cylinder moves, well above v_stribeck


def test_no_load_torques_are_the_empty_arm(machine, truth):
    empty = make_signals(machine, truth, 0.0)
    pred = no_load_torques(machine, truth, empty)
    np.testing.assert_allclose(pred, empty.tau_dec, rtol=1e-12, atol=1e-9 * np.abs(empty.tau_dec).max())
    terms = load_terms(machine, truth, empty)
    assert np.abs(terms.dtau).max() < 1e-9 * np.abs(empty.tau_dec).max()


def test_every_method_recovers_the_load(machine, truth, loaded):
    terms = load_terms(machine, truth, loaded)
    assert terms.valid.all()
    # Δτ = M·y on every row (eq. 20), not only on τ23
    np.testing.assert_allclose(terms.dtau, LOAD_KG * terms.y, rtol=1e-9, atol=1e-9 * np.abs(loaded.tau_dec).max())
    methods = weigh_methods(loaded, terms)
    assert set(methods) == set(METHODS)
    for name in METHODS:
        assert methods[name].mass_kg == pytest.approx(LOAD_KG, rel=1e-6), name
    moving = moving_mask(loaded.motion.deps, loaded.valid)
    assert methods['static'].samples == len(REST_SPANS)  # one estimate per rest pose
    assert methods['windowed'].samples >= 3 * 1000  # at least one 5 s window per move
    assert methods['moving'].samples == int(moving.sum())
    assert methods['all'].samples == len(loaded)
    assert best_estimate(methods) == methods['windowed'].mass_kg
    # the load rows τ34 and τ4 weigh it as well
    for row in (0, 1):
        assert lsq_mass(terms, moving, row=row).mass_kg == pytest.approx(LOAD_KG, rel=1e-6)


def test_friction_left_out_of_the_model_biases_the_load(machine, truth, loaded):
    """The check above could fail: a model without the held friction misweighs at rest."""
    no_held = dataclasses.replace(truth, rest_friction=np.zeros(3))
    methods = weigh_methods(loaded, load_terms(machine, no_held, loaded))
    assert abs(methods['static'].mass_kg - LOAD_KG) > 5.0
    no_friction = dataclasses.replace(truth, friction=np.zeros(len(FRICTION_NAMES)))
    methods = weigh_methods(loaded, load_terms(machine, no_friction, loaded))
    assert abs(methods['moving'].mass_kg - LOAD_KG) > 5.0


def test_motion_directions_follow_the_last_motion():
    v = 0.01
    ldot = np.array([[0.0, 0.0, 0.0],
                     [0.005, -0.005, 0.0],  # below v_move: not a motion yet
                     [0.05, 0.0, 0.0],
                     [0.0, -0.03, 0.0],
                     [0.0, 0.0, 0.0],
                     [-0.02, np.nan, 0.0],  # NaN is no motion
                     [0.001, 0.0, 0.0],
                     [0.0, 0.02, 0.0]])
    expected = np.array([[0, 0, 0], [0, 0, 0], [1, 0, 0], [1, -1, 0], [1, -1, 0], [-1, -1, 0], [-1, -1, 0],
                         [-1, 1, 0]], dtype=float)
    np.testing.assert_array_equal(motion_directions(ldot, v), expected)
    # the initial directions hold until a cylinder first moves
    got = motion_directions(ldot, v, initial=np.array([-1.0, 1.0, 1.0]))
    np.testing.assert_array_equal(got[:3], [[-1, 1, 1], [-1, 1, 1], [1, 1, 1]])
    np.testing.assert_array_equal(got[3:, :2], expected[3:, :2])
    np.testing.assert_array_equal(got[:, 2], 1.0)
    assert motion_directions(np.zeros((0, 3)), v).shape == (0, 3)


def test_held_friction_regressor_signs_through_the_record(machine, truth, loaded):
    shape = truth.friction_shape
    directions = motion_directions(loaded.ldot, shape.v_stribeck)
    held = rest_friction_regressor(loaded.jac, loaded.ldot, directions, shape.v_eps)
    t = loaded.t
    before = t < MOVES[0][0]
    assert np.all(held[before] == 0.0)  # no motion yet: nothing held
    ldot_sign = [np.sign(loaded.ldot[(t > t0 + 0.4 * d) & (t < t0 + 0.6 * d)].mean(axis=0))
                 for t0, d, *_ in MOVES]
    for k, (lo, hi) in enumerate(REST_SPANS[1:]):
        rest = (t > lo + 0.1) & (t < hi - 0.1)
        # the last clear motion of each cylinder before this rest (the third move is the stick's alone)
        last = np.array([ldot_sign[k][c] if MOVES[k][2 + c] != 0.0 else ldot_sign[k - 1][c] for c in range(3)])
        np.testing.assert_array_equal(directions[rest], np.tile(last, (rest.sum(), 1)))
        jac = loaded.jac[rest]
        # column c is the held force of cylinder c: τj = jac·sign at its joint, decoupled (τ4, τ3−τ4, τ2−τ3)
        np.testing.assert_allclose(held[rest][:, 2, 0], jac[:, 0] * last[0])
        np.testing.assert_allclose(held[rest][:, 1, 1], jac[:, 1] * last[1])
        np.testing.assert_allclose(held[rest][:, 2, 1], -jac[:, 1] * last[1])
        np.testing.assert_allclose(held[rest][:, 0, 2], jac[:, 2] * last[2])
        np.testing.assert_allclose(held[rest][:, 1, 2], -jac[:, 2] * last[2])
        assert np.all(held[rest][:, 0, :2] == 0.0) and np.all(held[rest][:, 2, 2] == 0.0)
    # the boom reversed between the first and second move: its held sign did too
    assert ldot_sign[0][0] == -ldot_sign[1][0] != 0.0
    # while moving fast the held term fades out (weight exp(−(ℓ̇/v_eps)²))
    fast = np.all(np.abs(loaded.ldot) > 5 * shape.v_eps, axis=1)
    assert fast.sum() > 500 and np.abs(held[fast]).max() < 1e-9


def _spoil(sig: ArmSignals, bad: np.ndarray) -> ArmSignals:
    """Invalid samples, with NaN in everything they carry (as a filter edge or a dropout gives)."""
    nan3 = np.where(bad[:, None], np.nan, 1.0)
    nan1 = np.where(bad, np.nan, 1.0)
    m = sig.motion
    motion = Motion(eps=m.eps * nan3, deps=m.deps * nan3, ddeps=m.ddeps * nan3, phi=m.phi * nan1,
                    g_plane=m.g_plane * nan1, omega_s=m.omega_s * nan1)
    return dataclasses.replace(sig, motion=motion, theta=sig.theta * nan3, dtheta=sig.dtheta * nan3,
                               jac=sig.jac * nan3, ldot=sig.ldot * nan3, tau=sig.tau * nan3,
                               tau_dec=sig.tau_dec * nan3, valid=sig.valid & ~bad)


def test_invalid_samples_are_excluded_and_never_give_nan(machine, truth, loaded):
    t = loaded.t
    bad = ((t > 5.0) & (t < 5.5)) | ((t > 15.0) & (t < 15.2)) | ((t > 11.0) & (t < 11.05)) | (t < 0.5)
    sig = _spoil(loaded, bad)
    terms = load_terms(machine, truth, sig)
    np.testing.assert_array_equal(terms.valid, ~bad)
    assert np.all(np.isfinite(terms.dtau[~bad])) and np.all(np.isfinite(terms.y[~bad]))
    methods = weigh_methods(sig, terms)
    for name in METHODS:
        mass = methods[name].mass_kg
        assert mass is not None and np.isfinite(mass), name
        assert mass == pytest.approx(LOAD_KG, rel=1e-6), name
    assert methods['all'].samples == int((~bad).sum())
    assert methods['moving'].samples == int((moving_mask(loaded.motion.deps, loaded.valid) & ~bad).sum())
    json_out = {k: v.as_json() for k, v in methods.items()}
    assert all(np.isfinite(v['mass_kg']) for v in json_out.values())


def test_all_invalid_gives_no_estimate(machine, truth, loaded):
    sig = _spoil(loaded, np.ones(len(loaded), dtype=bool))
    terms = load_terms(machine, truth, sig)
    assert not terms.valid.any()
    methods = weigh_methods(sig, terms)
    assert all(methods[m] == MethodResult(None, 0) for m in METHODS)
    assert best_estimate(methods) is None
    assert methods['static'].as_json() == {'mass_kg': None, 'samples': 0}


def test_lsq_mass_is_the_least_squares_solution():
    rng = np.random.default_rng(3)
    y = rng.normal(size=(50, 3)) * 100
    dtau = 400.0 * y + rng.normal(size=(50, 3)) * 500
    valid = np.ones(50, dtype=bool)
    valid[:5] = False
    dtau[:5] = np.nan  # invalid samples may hold anything
    terms = LoadTerms(dtau=dtau, y=y, valid=valid)
    mask = np.arange(50) % 2 == 0
    use = mask & valid
    expected, *_ = np.linalg.lstsq(y[use, 2:3], dtau[use, 2], rcond=None)
    got = lsq_mass(terms, mask)
    assert got.samples == int(use.sum())
    assert got.mass_kg == pytest.approx(float(expected[0]), rel=1e-12)
    assert lsq_mass(terms, ~valid) == MethodResult(None, 0)
    assert lsq_mass(LoadTerms(dtau=np.ones((4, 3)), y=np.zeros((4, 3)), valid=np.ones(4, dtype=bool)),
                    np.ones(4, dtype=bool)) == MethodResult(None, 0)  # no lever: no estimate, not inf


def test_sample_variance_from_the_noise_model_and_the_parameters(machine, truth, loaded):
    """A cylinder that rests holds a random force (a random effect, not noise); the parameters' covariance
    adds g·Σ·gᵀ; a rod faster than the calibration saw adds the extrapolation's share."""
    coefficients = np.zeros((3, N_FEATURES))
    coefficients[:, 0] = 100.0 ** 2
    coefficients[2, 1] = 800.0 ** 2  # the boom's held force in τ23
    noise = NoiseModel(coefficients, np.full(3, 0.1), v_hold=truth.friction_shape.v_eps)
    model = dataclasses.replace(truth, noise=noise)
    terms = load_terms(machine, model, loaded)
    rest = (loaded.t > REST_SPANS[1][0] + 0.2) & (loaded.t < REST_SPANS[1][1] - 0.2)
    sliding = np.abs(loaded.ldot[:, 0]) > 0.05
    assert np.all(terms.weight_var == pytest.approx(100.0 ** 2))  # no parameter uncertainty
    held = terms.effects[:, 0]
    assert np.all(held[rest] == pytest.approx(800.0 * np.abs(loaded.jac[rest, 0]), rel=1e-6))
    assert np.all(np.abs(held[sliding]) < 1e-6 * 800.0)
    assert np.all(terms.var[rest, 2] > terms.var[sliding, 2].max())
    # the parameters: σ² of π_s5 through its τ23 column (gravity g·cos ρ·cos ε2 and, slewing, ω²·X·sin q2)
    cov = np.zeros((len(ALL_NAMES), len(ALL_NAMES)))
    k = ALL_NAMES.index('pi_s5')
    cov[k, k] = 4.0
    uncertain = load_terms(machine, dataclasses.replace(model, covariance=cov), loaded)
    column = regressor(loaded.motion, geometry(machine))[:, 2, k]
    still = loaded.motion.omega_s == 0.0
    np.testing.assert_allclose(column[still], (loaded.motion.g_plane * np.cos(loaded.motion.eps[:, 0]))[still])
    np.testing.assert_allclose(uncertain.weight_var - terms.weight_var, 4.0 * column ** 2, rtol=1e-9)
    np.testing.assert_allclose(uncertain.g[:, k], column, rtol=1e-12)
    # faster than the calibration: more variance for those samples, none for the others
    slow = dataclasses.replace(model, speed_range=np.full(3, 0.02))
    fast = load_terms(machine, slow, loaded).weight_var - terms.weight_var
    beyond = np.any(np.abs(loaded.ldot[:, :2]) > 0.02, axis=1)
    assert np.all(fast[beyond & (np.abs(loaded.ldot[:, 0]) > 0.05)] > 0) and np.all(fast[~beyond] == 0.0)


def test_load_point_derivatives_are_the_point_load_regressor_s(machine, truth, loaded):
    """h = ∂y23/∂(x, z): central differences of the point-load regressor."""
    terms = load_terms(machine, truth, loaded)
    geom = geometry(machine)
    x, z = truth.load_point
    step = 1e-5
    for k, (dx, dz) in enumerate(((step, 0.0), (0.0, step))):
        up = point_load_regressor(loaded.motion, geom, (x + dx, z + dz))[:, 2]
        down = point_load_regressor(loaded.motion, geom, (x - dx, z - dz))[:, 2]
        np.testing.assert_allclose(terms.h[:, k], (up - down) / (2 * step), rtol=1e-6, atol=1e-6)


def test_best_estimate_prefers_windowed_then_moving_then_static():
    r = {m: MethodResult(float(k + 1), 10) for k, m in enumerate(METHODS)}  # static 1, windowed 2, moving 3, all 4
    assert best_estimate(r) == 2.0
    r['windowed'] = MethodResult(None, 0)
    assert best_estimate(r) == 3.0
    r['moving'] = MethodResult(None, 0)
    assert best_estimate(r) == 1.0
    r['static'] = MethodResult(None, 0)
    assert best_estimate(r) is None  # `all` (every sample, digging included) is never the suite's figure


def test_load_point_is_the_bucket_cog(truth, machine):
    _, _, bucket = true_links(machine)
    assert truth.load_point == pytest.approx(bucket.com, abs=1e-12)
    shape = FrictionShape()
    assert truth.friction_shape == shape
