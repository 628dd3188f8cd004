"""The second seed's analytical method (issue 6) beside the least-squares method.

Acceptance: (1) lift weights in freshly simulated cycles bags (three seeds, one
on a 5° slope) within 5 % mean |error|, with parameters identified from fresh
empty static + dynamic bags (`slow`); (2) the recursive identification
recovers the simulator's link weight moments within 5 % and the damping within
20 % on bags whose friction is free of stiction (see `viscous_only`); plus the
parameter file round trip, one-line errors, warnings and the LoadTerms the
suite's weighing and lift detection take unchanged.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from excavator_payload import analytical as an
from excavator_payload.derivatives import SavitzkyGolay
from excavator_payload.dynamics import PARAM_NAMES
from excavator_payload.errors import UserError
from excavator_payload.estimation import LoadTerms, geometry, weigh_methods
from excavator_payload.lifts import LiftConfig, Uncertainty, detect_lifts
from excavator_payload.machine import load_machine
from excavator_payload.model import ModelError
from excavator_payload.records import load_record
from excavator_payload.simulation import load_truth, truth
from excavator_payload.simulation.friction import CylinderFriction
from excavator_payload.simulation.simulator import Options, simulate, write
from excavator_payload.yamlio import flatten, load_parameter_file, write_parameter_file

ROOT = Path(__file__).resolve().parents[1]
MACHINE_YAML = ROOT / 'config' / 'machine.yaml'
DEG = math.pi / 180.0
FILTER = SavitzkyGolay()
QUIET = lambda message: None  # noqa: E731


@pytest.fixture(scope='session')
def machine():
    return load_machine(MACHINE_YAML)


_SIMULATOR_FRICTION = truth.true_friction


def viscous_only(machine, scale: float = 1.0) -> dict[str, CylinderFriction]:
    """The simulator's cylinder friction without Coulomb and stiction (static = Coulomb = 0).

    The simulator has no option for friction free of stiction: with static =
    Coulomb > 0 it still holds u·F_static at every rest, and its Coulomb part
    is no viscous damping either. Its viscous coefficient is kept, so the
    truth's damping at joint j is viscous·(∂ℓ/∂θj)², the seed's friction model.
    """
    return {name: CylinderFriction(0.0, 0.0, f.viscous) for name, f in _SIMULATOR_FRICTION(machine, scale).items()}


def _bag(machine, out: Path, scenario: str, payload: float, seed: int, duration: float, pitch: float = 0.0,
         roll: float = 0.0) -> Path:
    result = simulate(machine, scenario, payload, seed, Options(duration=duration, pitch=pitch * DEG, roll=roll * DEG))
    return write(result, out, overwrite=True)


@pytest.fixture(scope='session')
def viscous_bags(machine, tmp_path_factory):
    """Empty static + dynamic bags and a loaded free-space bag, friction free of stiction."""
    out = tmp_path_factory.mktemp('analytical_viscous')
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(truth, 'true_friction', viscous_only)
        paths = {'static': _bag(machine, out / 'static', 'static', 0.0, 31, 60.0, 0.5, -0.3),
                 'dynamic': _bag(machine, out / 'dynamic', 'dynamic', 0.0, 32, 45.0, 0.3, 0.2),
                 'loaded': _bag(machine, out / 'loaded', 'dynamic', 600.0, 33, 30.0, -0.4, 0.5)}
    return {k: load_record(machine, p, FILTER) for k, p in paths.items()}


@pytest.fixture(scope='session')
def viscous_fit(machine, viscous_bags):
    return an.identify_analytical(machine, [viscous_bags['static']], [viscous_bags['dynamic']], log=QUIET)


# --- 2. the recursive identification recovers the truth ---------------------------------------

def _true_moments(tr: dict) -> np.ndarray:
    p = tr['parameters']
    return np.array([[p['pi_s5'], p['pi_s6']], [p['pi_s3'], p['pi_s4']], [p['pi_s1'], p['pi_s2']]])


def representative_damping(records, k: int, viscous: float) -> float:
    """The constant joint damping closest (least squares) to the truth's viscous·(∂ℓ/∂θ)²·θ̇ on the
    constant-velocity segments the identification used: Σ c J² θ̇² / Σ θ̇²."""
    num = den = 0.0
    for rec in records:
        s = rec.signals
        keep, _ = an.segment_mask(s, k, 'cv')
        rate, lever = s.dtheta[keep, k], s.jac[keep, k]
        num += float(np.sum(viscous * lever ** 2 * rate ** 2))
        den += float(np.sum(rate ** 2))
    return num / den


@pytest.mark.slow
def test_recursive_identification_recovers_weight_moments_and_damping(machine, viscous_bags, viscous_fit):
    params, warnings = viscous_fit
    tr = load_truth(viscous_bags['dynamic'].path)
    true = _true_moments(tr)
    # The weight moment as a vector: its gravity torque at any pose is off by less than 5 % of its largest.
    vector_error = np.linalg.norm(params.weight_moments - true, axis=1) / np.linalg.norm(true, axis=1)
    assert np.all(vector_error < 0.05), vector_error
    assert np.all(np.abs(params.weight_moments[:, 0] / true[:, 0] - 1.0) < 0.05)
    records = [viscous_bags['static'], viscous_bags['dynamic']]
    for k, name in enumerate(an.JOINTS):
        c = tr['friction'][name]['viscous']
        rep = representative_damping(records, k, c)
        assert abs(params.damping[k] / rep - 1.0) < 0.20, (name, params.damping[k], rep)
        # ... and inside the pose-dependent truth c·(∂ℓ/∂θ)² over the segments.
        lever = np.abs(np.concatenate([r.signals.jac[an.segment_mask(r.signals, k, "cv")[0], k] for r in records]))
        assert c * lever.min() ** 2 < params.damping[k] < c * lever.max() ** 2
    # The inertias about the joints (not part of the acceptance, but they must be sane).
    p = tr['parameters']
    true_inertia = np.array([p['pi_d3'], p['pi_d2'], p['pi_d1']])
    assert np.all(np.abs(params.inertia / true_inertia - 1.0) < np.array([0.1, 0.1, 0.3]))
    assert params.link_masses[2] == machine.bucket_mass_empty
    assert all(w.startswith(str(viscous_bags['dynamic'].path)) for w in warnings), warnings


@pytest.mark.slow
def test_identified_model_predicts_the_empty_torques(machine, viscous_bags, viscous_fit):
    """The seed's model, built on the suite's regressor, explains an empty free-space bag: Δτ ≈ 0."""
    params, _ = viscous_fit
    sig = viscous_bags['dynamic'].signals
    terms = an.analytical_load_terms(machine, params, sig)
    moving = terms.valid & (np.max(np.abs(np.nan_to_num(sig.motion.deps)), axis=1) > 2 * DEG)
    rms = np.sqrt(np.mean(terms.dtau[moving] ** 2, axis=0))
    scale = np.sqrt(np.mean(sig.tau_dec[moving] ** 2, axis=0))
    assert np.all(rms < np.array([0.10, 0.05, 0.015]) * scale), (rms, scale)


@pytest.mark.slow
def test_weighs_a_free_space_load_with_the_suites_methods(machine, viscous_bags, viscous_fit):
    params, _ = viscous_fit
    sig = viscous_bags['loaded'].signals
    terms = an.analytical_load_terms(machine, params, sig)
    assert isinstance(terms, LoadTerms)
    assert terms.dtau.shape == terms.y.shape == (len(sig), 3) and terms.valid.shape == (len(sig),)
    methods = weigh_methods(sig, terms)
    for name in ('windowed', 'moving', 'all'):
        assert methods[name].mass_kg == pytest.approx(600.0, rel=0.02), (name, methods[name])
    # one load throughout: no dig, so no lift is cut out of it (its single figure stands)
    assert detect_lifts(sig.t, terms, LiftConfig.for_machine(machine.bucket_mass_empty)) == []


@pytest.mark.slow
def test_load_point_is_the_identified_bucket_cog_or_the_bucket_joint(machine, viscous_bags, viscous_fit):
    params, _ = viscous_fit
    tr = load_truth(viscous_bags['dynamic'].path)
    assert np.allclose(params.bucket_cog, tr['links']['bucket']['com'], atol=0.01)
    assert params.load_point == params.bucket_cog
    seed_choice = an.AnalyticalParameters(**{**_fields(params), 'load_reference': 'bucket_joint'})
    assert seed_choice.load_point == (0.0, 0.0)
    # At rest the τ23 row's load term is g·cosρ·a2·cos ε2 wherever the load sits: only motion tells them apart.
    sig = viscous_bags['static'].signals
    rest = sig.valid & (np.max(np.abs(np.nan_to_num(sig.motion.deps)), axis=1) < 1e-3)
    a = an.analytical_load_terms(machine, params, sig).y[rest, 2]
    b = an.analytical_load_terms(machine, seed_choice, sig).y[rest, 2]
    assert np.allclose(a, b, rtol=0.02)


def _fields(params: an.AnalyticalParameters) -> dict:
    return {f: getattr(params, f) for f in ('machine_name', 'weight_moments', 'damping', 'inertia', 'link_masses',
                                            'load_reference', 'quality', 'provenance')}


# --- parameter files ----------------------------------------------------------------------------

@pytest.mark.slow
def test_parameters_round_trip_beside_the_payload_model(machine, viscous_fit, tmp_path):
    params, _ = viscous_fit
    tree = params.to_parameters()
    assert set(tree) == {'analytical_model'}
    path = tmp_path / 'params.yaml'
    write_parameter_file(path, {'payload_model': {'format_version': 1}} | tree)
    back = an.load_analytical(path, params.machine_name)
    for f in ('weight_moments', 'damping', 'inertia', 'link_masses'):
        assert np.array_equal(getattr(back, f), getattr(params, f)), f
    assert back.load_reference == params.load_reference
    # rclpy hands a node flat, dotted names.
    flat = an.analytical_from_parameters(flatten(load_parameter_file(path)))
    geom = geometry(machine)
    assert np.array_equal(flat.pi(geom), params.pi(geom))
    with pytest.raises(ModelError, match='machine_name'):
        an.load_analytical(path, 'another-machine')


@pytest.mark.slow
def test_parameter_template_names_what_a_node_declares(viscous_fit):
    params, _ = viscous_fit
    template = an.parameter_template()
    given = flatten(params.to_parameters())
    assert set(template) <= set(given)
    assert all(type(template[k]) is type(given[k]) for k in template)
    back = an.analytical_from_parameters({k: given[k] for k in template})
    assert np.array_equal(back.damping, params.damping)


_DROP = object()


@pytest.mark.slow
@pytest.mark.parametrize('key, value, message', [
    ('', _DROP, 'missing'),
    ('joints.stick.damping', _DROP, 'missing'),
    ('joints.boom.inertia', 'big', 'wrong type str'),
    ('joints.bucket.mass', -750.0, 'must be positive'),
    ('joints.stick.mass', -1.0, 'must be >= 0'),
    ('joints.bucket.weight_moment', [1.0], 'must hold 2 numbers'),
    ('joints.boom.damping', float('nan'), 'must be finite'),
    ('load_reference', 'tip', 'must be one of bucket_cog, bucket_joint'),
    ('format_version', 9, '9 is not supported'),
])
def test_bad_parameters_give_one_line_naming_the_key(viscous_fit, key, value, message):
    params, _ = viscous_fit
    tree = params.to_parameters()
    *parents, leaf = ['analytical_model'] + [k for k in key.split('.') if k]
    node = tree
    for part in parents:
        node = node[part]
    if value is _DROP:
        del node[leaf]
    else:
        node[leaf] = value
    name = '.'.join(['analytical_model'] + [k for k in key.split('.') if k])
    with pytest.raises(ModelError) as err:
        an.analytical_from_parameters(tree, 'p.yaml')
    assert str(err.value).startswith(f'p.yaml: {name}: {message}'), str(err.value)
    assert '\n' not in str(err.value)
    assert isinstance(err.value, UserError)


@pytest.mark.slow
def test_pi_uses_the_regressor_columns_of_the_seeds_parameter_set(machine, viscous_fit):
    params, _ = viscous_fit
    pi = params.pi(geometry(machine))
    assert pi.shape == (len(PARAM_NAMES),)
    ix = {n: i for i, n in enumerate(PARAM_NAMES)}
    assert pi[ix['pi_s1']] == params.weight_moments[2, 0] and pi[ix['pi_d3']] == params.inertia[0]
    # The bucket's slew terms are those of a point mass at its CoG (the seed's eq. 1 lump).
    (cx, cz), m4 = params.bucket_cog, params.link_masses[2]
    assert pi[ix['pi_w1']] == pytest.approx(m4 * (cx * cx - cz * cz))
    assert pi[ix['pi_w2']] == pytest.approx(m4 * cx * cz)


# --- warnings and refusals ------------------------------------------------------------------------

@pytest.mark.slow
def test_too_few_segments_or_poses_are_warned_about_or_refused(machine, viscous_bags):
    static, dynamic = viscous_bags['static'], viscous_bags['dynamic']
    logged: list[str] = []
    # A static bag given as the dynamic one: its moves hold few constant-velocity stretches.
    _, warnings = an.identify_analytical(machine, [static], [static], log=logged.append)
    assert any('constant-velocity segments' in w for w in warnings)
    assert all(f'warning: {w}' in logged for w in warnings)
    # A dynamic bag given as the static one holds a single rest: refused, one line.
    with pytest.raises(UserError, match='rest poses'):
        an.identify_analytical(machine, [dynamic], [dynamic], log=QUIET)


# --- 1. lifts in cycles bags, default (Coulomb + stiction) friction --------------------------------

@pytest.mark.slow
def test_lift_weights_in_cycles_bags_within_5_percent(machine, tmp_path_factory):
    out = tmp_path_factory.mktemp('analytical_cycles')
    static = load_record(machine, _bag(machine, out / 'static', 'static', 0.0, 41, 75.0), FILTER)
    dynamic = load_record(machine, _bag(machine, out / 'dynamic', 'dynamic', 0.0, 42, 50.0), FILTER)
    params, _ = an.identify_analytical(machine, [static], [dynamic], log=QUIET)
    errors = {}
    for name, payload, seed, pitch in (('flat_800', 800.0, 43, 0.0), ('flat_600', 600.0, 44, 0.0),
                                       ('slope_1000', 1000.0, 45, 5.0)):
        path = _bag(machine, out / name, 'cycles', payload, seed, 66.0, pitch)
        sig = load_record(machine, path, FILTER).signals
        terms = an.analytical_load_terms(machine, params, sig)
        lifts = detect_lifts(sig.t, terms, LiftConfig.for_machine(machine.bucket_mass_empty),
                             Uncertainty(None, params.noise_correlation_s))
        true_lifts = load_truth(path)['lifts']
        assert len(lifts) == len(true_lifts) >= 2, name
        errors[name] = [100.0 * (l.mass_kg - t['mass_kg']) / t['mass_kg'] for l, t in zip(lifts, true_lifts)]
        for l, t in zip(lifts, true_lifts):
            assert l.start < t['end'] and t['start'] < l.end
    every = np.abs(np.concatenate(list(errors.values())))
    assert every.mean() < 5.0, errors
    assert all(np.mean(np.abs(e)) < 5.0 for e in errors.values()), errors
