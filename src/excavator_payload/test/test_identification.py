"""Tests of excavator_payload.identification and the model file (model.py).

On IDEAL simulated bags (no friction, perfect sensors, still quantised) the
fit must find the simulator's true π and the bucket CoG (eq. 22–23); on the
realistic shipped bags π_s and the cylinders' Coulomb friction within the
accuracy the data allow. The least-squares and correlation-time helpers are
checked against closed forms; bad data and bad files give one-line errors.
"""
from __future__ import annotations

import copy
import dataclasses
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import lfilter

from excavator_payload import cli
from excavator_payload.derivatives import SavitzkyGolay
from excavator_payload.dynamics import PARAM_NAMES
from excavator_payload.errors import UserError
from excavator_payload.friction import FRICTION_NAMES
from excavator_payload.dynamics import parameters_from_links
from excavator_payload.identification import (MIN_POSES, Rests, correlation_time, data_share, identify, posterior,
                                              provenance_of, weighted_lstsq)
from excavator_payload.priors import Prior
from excavator_payload.simulation.scenarios import Style
from excavator_payload.simulation.simulator import Options, simulate, write
from excavator_payload.simulation.truth import geometry as truth_geometry
from excavator_payload.simulation.truth import true_links
from excavator_payload.machine import load_machine
from excavator_payload.model import ModelError, load_model
from excavator_payload.records import load_record
from excavator_payload.simulation import load_truth
from excavator_payload.yamlio import write_parameter_file

ROOT = Path(__file__).resolve().parents[1]
MACHINE_YAML = ROOT / 'config' / 'machine.yaml'
BAGS = ROOT / 'bags'
PI = {n: i for i, n in enumerate(PARAM_NAMES)}
STATIC = ('pi_s1', 'pi_s2', 'pi_s3', 'pi_s4', 'pi_s5', 'pi_s6')
DYNAMIC = ('pi_d1', 'pi_d2', 'pi_d3')
# per link (bucket, stick + bucket, boom + outer masses): its first moment (P_x, P_z) = (m·cx, m·cz)
FIRST_MOMENTS = {'bucket': ('pi_s1', 'pi_s2'), 'stick': ('pi_s3', 'pi_s4'), 'boom': ('pi_s5', 'pi_s6')}


def quiet(_: str) -> None:
    pass


@pytest.fixture(scope='session')
def machine():
    return load_machine(MACHINE_YAML)


@pytest.fixture(scope='session')
def ideal(tmp_path_factory, machine):
    """Short IDEAL bags (friction and noise off) from the CLI, read and identified in-process."""
    out = tmp_path_factory.mktemp('ideal')
    common = ['--machine', str(MACHINE_YAML), '--payload', '0', '--friction-scale', '0', '--noise-scale', '0']
    assert cli.main(['simulate', *common, '--scenario', 'static', '--seed', '1', '--duration', '40',
                     '-o', str(out / 'static')]) == 0
    assert cli.main(['simulate', *common, '--scenario', 'dynamic', '--seed', '2', '--duration', '25',
                     '-o', str(out / 'dynamic')]) == 0
    filt = SavitzkyGolay()
    static = [load_record(machine, out / 'static', filt)]
    dynamic = [load_record(machine, out / 'dynamic', filt)]
    ident = identify(machine, static, dynamic, filt.window_s, filt.order, log=quiet)
    return ident, static, dynamic, load_truth(out / 'dynamic')


def shipped_params(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Parameters identified in-process from bags/static_empty + bags/dynamic_empty, once per session
    (test_lifts.py uses the same file)."""
    path = tmp_path_factory.getbasetemp() / 'shipped_params.yaml'
    if not path.exists():
        machine = load_machine(MACHINE_YAML)
        filt = SavitzkyGolay()
        static = [load_record(machine, BAGS / 'static_empty', filt)]
        dynamic = [load_record(machine, BAGS / 'dynamic_empty', filt)]
        ident = identify(machine, static, dynamic, filt.window_s, filt.order, log=quiet)
        ident.model.save(path)
    return path


@pytest.fixture(scope='session')
def shipped(tmp_path_factory, machine):
    return load_model(shipped_params(tmp_path_factory), machine.name), load_truth(BAGS / 'dynamic_empty')


def _true_pi(truth: dict) -> np.ndarray:
    return np.array([truth['parameters'][n] for n in PARAM_NAMES])


def _rel(est: np.ndarray, true: np.ndarray) -> np.ndarray:
    return np.abs(est - true) / np.abs(true)


# --- ideal bags: the truth ------------------------------------------------------------------------


@pytest.mark.slow
def test_ideal_bags_recover_the_true_pi(ideal):
    ident, _, _, truth = ideal
    true = _true_pi(truth)
    model = ident.model
    s = [PI[n] for n in STATIC]
    d = [PI[n] for n in DYNAMIC]
    assert np.all(_rel(model.pi[s], true[s]) < 0.005), dict(zip(STATIC, _rel(model.pi[s], true[s])))
    assert np.all(_rel(model.pi[d], true[d]) < 0.02), dict(zip(DYNAMIC, _rel(model.pi[d], true[d])))
    # the paper's static fit (Table 1) alone, on rest poses without friction, as well
    assert np.all(_rel(ident.static.values, true[s]) < 0.005)
    assert ident.static.names == STATIC and model.static_pi_s == pytest.approx(ident.static.values)
    # the dynamic scenario slews: the slew terms the τ23 row weighs with are excited, and no
    # parameter is left at zero
    assert ident.model.quality['provenance']['pi_w5'] in ('data', 'both', 'prior')
    assert np.all(ident.model.pi != 0.0)
    assert ident.model.quality['static_poses'] >= MIN_POSES


@pytest.mark.slow
def test_ideal_bags_give_the_true_bucket_cog(ideal, machine):
    """Eq. 22–23: π_s1 = M_bu r4 cos α4, π_s2 = M_bu r4 sin α4 with the known empty mass."""
    ident, _, _, truth = ideal
    cx, cz = truth['links']['bucket']['com']
    assert truth['links']['bucket']['mass'] == machine.bucket_mass_empty
    r4, alpha4 = np.hypot(cx, cz), np.arctan2(cz, cx)
    # 0.5 % on π_s1 and π_s2 is 0.5 % on r4 and at most 0.005 rad on α4
    assert ident.model.r4 == pytest.approx(r4, rel=0.005)
    assert ident.model.alpha4 == pytest.approx(alpha4, abs=0.005)
    assert ident.model.load_point == pytest.approx((cx, cz), abs=0.005 * r4)


@pytest.mark.slow
def test_ideal_bags_find_no_friction(ideal):
    """Friction off in the simulator: Coulomb and held friction far below a real cylinder's ~1.5 kN."""
    model = ideal[0].model
    coulomb = model.friction[[FRICTION_NAMES.index(f'f_{c}_coulomb') for c in ('boom', 'stick', 'bucket')]]
    assert np.all(np.abs(coulomb) < 75.0), coulomb
    assert np.all(np.abs(model.rest_friction) < 75.0), model.rest_friction


# --- realistic shipped bags ------------------------------------------------------------------------


@pytest.mark.slow
def test_shipped_bags_static_parameters(shipped):
    """Each link's first moment (m·cx, m·cz) within 2 % (as a vector: its size and its direction,
    which is what the torques see), and the dominant components within 2 % each."""
    model, truth = shipped
    true = _true_pi(truth)
    for link, names in FIRST_MOMENTS.items():
        idx = [PI[n] for n in names]
        err = np.linalg.norm(model.pi[idx] - true[idx]) / np.linalg.norm(true[idx])
        assert err < 0.02, (link, err)
    for name in ('pi_s1', 'pi_s3', 'pi_s5'):
        assert model.pi[PI[name]] == pytest.approx(true[PI[name]], rel=0.02), name


@pytest.mark.slow
def test_shipped_bags_coulomb_friction(shipped):
    model, truth = shipped
    for cyl in ('boom', 'stick', 'bucket'):
        got = model.friction[FRICTION_NAMES.index(f'f_{cyl}_coulomb')]
        assert got == pytest.approx(truth['friction'][cyl]['coulomb'], rel=0.20), cyl


# --- least squares and correlation time ------------------------------------------------------------


def test_weighted_lstsq_against_numpy_and_the_known_covariance():
    rng = np.random.default_rng(7)
    n, p = 3000, 5
    a = rng.normal(size=(n, p)) * np.array([1.0, 10.0, 0.1, 1e3, 3.0])  # badly scaled columns
    x_true = np.array([2.0, -1.0, 30.0, 0.004, 0.5])
    w = rng.uniform(0.2, 5.0, n)
    sigma = 0.3
    b = a @ x_true + rng.normal(size=n) * sigma / np.sqrt(w)  # noise variance σ²/w: w are the right weights
    x, std, cond, resid = weighted_lstsq(a, b, w)
    sw = np.sqrt(w)
    ref, *_ = np.linalg.lstsq(a * sw[:, None], b * sw, rcond=None)
    np.testing.assert_allclose(x, ref, rtol=1e-9)
    np.testing.assert_allclose(resid, b - a @ x, rtol=1e-9, atol=1e-12)
    # covariance σ̂² (AᵀWA)⁻¹ with σ̂² = Σ w r² / (n − p)
    s2 = np.sum(w * resid**2) / (n - p)
    cov = s2 * np.linalg.inv(a.T @ (w[:, None] * a))
    np.testing.assert_allclose(std, np.sqrt(np.diag(cov)), rtol=1e-8)
    # and it is the noise's: σ̂ ≈ σ, and the truth within 4 standard errors
    assert np.sqrt(s2) == pytest.approx(sigma, rel=0.05)
    assert np.all(np.abs(x - x_true) < 4 * std)
    # the condition number is that of the column-scaled weighted matrix
    aw = a * sw[:, None]
    assert cond == pytest.approx(np.linalg.cond(aw / np.linalg.norm(aw, axis=0)), rel=1e-9)
    assert cond < 2.0  # random columns are nearly orthogonal once scaled
    # unweighted: plain least squares
    x1, *_ = weighted_lstsq(a, b)
    np.testing.assert_allclose(x1, np.linalg.lstsq(a, b, rcond=None)[0], rtol=1e-9)


def test_weighted_lstsq_unexcited_column():
    rng = np.random.default_rng(8)
    a = np.column_stack([rng.normal(size=100), np.zeros(100), rng.normal(size=100)])
    b = 3.0 * a[:, 0] - 2.0 * a[:, 2]
    x, std, cond, _ = weighted_lstsq(a, b)
    np.testing.assert_allclose(x, [3.0, 0.0, -2.0], atol=1e-12)  # minimum norm: the free column stays 0
    assert np.isinf(cond) and np.all(np.isfinite(std))


def test_correlation_time_of_white_noise_and_ar1():
    rng = np.random.default_rng(12)
    assert correlation_time(rng.normal(size=20000)) == pytest.approx(1.0, abs=0.1)
    assert correlation_time(np.zeros(100)) == 1.0 and correlation_time(np.ones(5)) == 1.0
    e = rng.normal(size=200000)
    for a in (0.5, 0.8, 0.9):
        x = lfilter([1.0], [1.0, -a], e)  # x[k] = a·x[k−1] + e[k]
        # integrated autocorrelation time of AR(1): 1 + 2 Σ a^k = (1 + a)/(1 − a); the estimator
        # truncates the sum where the autocorrelation falls below 0.05, which costs up to ~5 %
        assert correlation_time(x) == pytest.approx((1 + a) / (1 - a), rel=0.1), a


# --- user errors -----------------------------------------------------------------------------------


def _one_line(exc: BaseException) -> str:
    msg = str(exc)
    assert msg and '\n' not in msg
    return msg


@pytest.mark.slow
def test_too_few_poses_is_a_user_error(ideal, machine):
    _, static, dynamic, _ = ideal
    rec = static[0]
    short = dataclasses.replace(rec, signals=rec.signals.take(slice(0, 8 * 200)))
    with pytest.raises(UserError) as err:
        identify(machine, [short], dynamic, 0.25, 3, log=quiet)
    msg = _one_line(err.value)
    assert 'rest poses' in msg and str(MIN_POSES) in msg


@pytest.mark.slow
def test_no_dynamic_motion_is_a_user_error(ideal, machine):
    _, static, dynamic, _ = ideal
    rec = dynamic[0]
    short = dataclasses.replace(rec, signals=rec.signals.take(slice(0, 5 * 200)))  # 5 s: < 2000 moving samples
    with pytest.raises(UserError) as err:
        identify(machine, static, [short], 0.25, 3, log=quiet)
    assert 'moving samples' in _one_line(err.value)
    with pytest.raises(UserError) as err:
        identify(machine, static, [], 0.25, 3, log=quiet)
    assert 'dynamic' in _one_line(err.value)


# --- the model file ---------------------------------------------------------------------------------


@pytest.mark.slow
def test_model_file_round_trips(ideal, machine, tmp_path):
    model = ideal[0].model
    path = tmp_path / 'params.yaml'
    model.save(path)
    back = load_model(path, machine.name)
    for field in ('pi', 'pi_std', 'friction', 'friction_std', 'rest_friction', 'static_pi_s'):
        np.testing.assert_array_equal(getattr(back, field), getattr(model, field), err_msg=field)
    assert (back.machine_name, back.r4, back.alpha4) == (model.machine_name, model.r4, model.alpha4)
    assert back.friction_shape == model.friction_shape and back.filter == model.filter
    assert back.quality == dict(model.quality)
    assert back.provenance['static_bags'] == model.provenance['static_bags']
    assert 'software_version' in back.provenance
    # a ROS 2 parameter file: /**: ros__parameters: payload_model: ...
    text = path.read_text()
    assert text.startswith('/**:') and 'ros__parameters:' in text and 'payload_model:' in text


@pytest.mark.slow
def test_model_from_another_machine_is_refused(ideal, tmp_path):
    path = tmp_path / 'params.yaml'
    ideal[0].model.save(path)
    with pytest.raises(ModelError) as err:
        load_model(path, 'generic-20t')
    msg = _one_line(err.value)
    assert 'payload_model.machine_name' in msg and 'generic-14t' in msg and 'generic-20t' in msg
    assert isinstance(err.value, UserError)


def _mutated(tree: dict, key: str, value) -> dict:
    """A copy of the parameters with payload_model.<key> set to value (the ellipsis deletes it)."""
    out = copy.deepcopy(tree)
    node = out['payload_model']
    *parents, leaf = key.split('.')
    for part in parents:
        node = node[part]
    if value is ...:
        del node[leaf]
    else:
        node[leaf] = value
    return out


@pytest.mark.slow
@pytest.mark.parametrize('key, value', [
    ('parameters', ...),
    ('bucket_cog.r4', ...),
    ('format_version', ...),
    ('parameters', [1.0] * (len(PARAM_NAMES) - 1)),
    ('friction', [1.0] * (len(FRICTION_NAMES) + 1)),
    ('rest_friction', [1.0, 2.0]),
    ('covariance', [1.0] * 7),
    ('noise.coefficients', [-1.0] * 30),
    ('speed_range', [0.3, 0.0, 0.3]),
    ('friction', [float('nan')] + [1.0] * (len(FRICTION_NAMES) - 1)),
    ('static_parameters', [1.0, 2.0, float('inf'), 4.0, 5.0, 6.0]),
    ('format_version', 1),
    ('bucket_cog.r4', 'far'),
    ('machine_name', 14),
    ('parameters', 'many'),
    pytest.param('quality', [1, 2]),
    pytest.param('provenance', 'made by hand'),
])
def test_malformed_model_file_names_the_key(ideal, tmp_path, key, value):
    path = tmp_path / 'bad.yaml'
    write_parameter_file(path, _mutated(ideal[0].model.to_parameters(), key, value))
    with pytest.raises(ModelError) as err:
        load_model(path)
    msg = _one_line(err.value)
    assert f'payload_model.{key}' in msg and str(path) in msg


def test_a_machine_file_is_not_a_model():
    with pytest.raises(ModelError) as err:
        load_model(MACHINE_YAML)
    assert 'payload_model' in _one_line(err.value)


# --- priors: the data where they speak, the physics where they do not -----------------------------


def test_an_unexcited_parameter_takes_its_prior_exactly():
    """Two of three columns excited: the third's posterior is its prior (mean and σ), 'prior'; the
    excited ones are 'data', whatever their priors say."""
    rng = np.random.default_rng(3)
    a = np.zeros((400, 3, 3))
    a[:, :, :2] = rng.normal(size=(400, 3, 2))
    truth = np.array([2.0, -1.0, 0.0])
    b = a @ truth + 0.01 * rng.normal(size=(400, 3))
    prior = Prior(('x', 'y', 'z'), np.eye(3), np.array([0.0, 0.0, 5.0]), np.array([10.0, 10.0, 0.5]),
                  ('x', 'y', 'z'))
    q = np.full((400, 3), 1e4)
    mean, cov, _ = posterior(a, b, q, prior)
    assert mean[2] == pytest.approx(5.0, abs=1e-9) and np.sqrt(cov[2, 2]) == pytest.approx(0.5, rel=1e-9)
    assert mean[:2] == pytest.approx(truth[:2], abs=1e-3)
    assert provenance_of(data_share(a, b, q, prior, None, cov)) == ['data', 'data', 'prior']
    # the same column excited a little: data and prior share it
    a[:, 0, 2] = 2e-3 * rng.normal(size=400)
    mean, cov, _ = posterior(a, a @ truth, q, prior)
    assert provenance_of(data_share(a, a @ truth, q, prior, None, cov))[2] == 'both'


def test_a_rest_counts_once(machine):
    """One random held force per rest: n samples of one rest carry one sample's worth of it, so
    the posterior of a constant offset does not shrink with the rest's length."""
    a = np.zeros((2000, 3, 1))
    a[:, 2, 0] = 1.0
    b = np.zeros((2000, 3))
    prior = Prior(('c',), np.eye(1), np.zeros(1), np.array([1e3]), ('c',))
    q = np.full((2000, 3), 1.0)
    amplitude = np.zeros((2000, 3, 3))
    amplitude[:, 2, 0] = 30.0
    one_rest = Rests(np.column_stack([np.zeros(2000, int), -np.ones((2000, 2), int)]), amplitude)
    _, cov, _ = posterior(a, b, q, prior, one_rest)
    assert np.sqrt(cov[0, 0]) == pytest.approx(30.0, rel=0.01)
    _, cov_white, _ = posterior(a, b, q, prior)
    assert np.sqrt(cov_white[0, 0]) < 0.05


@pytest.fixture(scope='module')
def calibrations(tmp_path_factory, machine):
    """The paper's calibration (static poses and arm motion, no swing) and the same with two empty
    swing bags at a tucked and a stretched reach, identified once."""
    out = tmp_path_factory.mktemp('calibrations')
    still = Style(slew=False)

    def record(name, scenario, seed, duration, style):
        result = simulate(machine, scenario, 0.0, seed, Options(duration=duration, style=style))
        return load_record(machine, write(result, out / name), SavitzkyGolay())

    static = [record('static', 'static', 71, 60.0, still)]
    dynamic = [record('dynamic', 'dynamic', 72, 45.0, still)]
    swings = [record(f'swing{k}', 'swing', 73 + k, 30.0, Style(reach=r)) for k, r in enumerate((0.2, 0.85))]
    filt = SavitzkyGolay()
    paper = identify(machine, static, dynamic, filt.window_s, filt.order, log=quiet)
    swung = identify(machine, static, dynamic + swings, filt.window_s, filt.order, log=quiet)
    return paper, swung, parameters_from_links(truth_geometry(machine), *true_links(machine))


@pytest.mark.slow
def test_slew_terms_come_from_the_prior_exactly_when_nothing_swings(calibrations):
    paper, swung, true = calibrations
    slew = [n for n in PARAM_NAMES if n.startswith('pi_w')]
    where = paper.model.quality['provenance']
    assert all(where[n] == 'prior' for n in ('pi_w1', 'pi_w2', 'pi_w4', 'pi_w6')), where
    assert all(where[n] != 'data' for n in slew)
    assert any('taken from the physics priors' in w for w in paper.warnings)
    # never zero: the physics (π_w5 is tens of thousands of kg·m², (m3 + m4)·a2² alone)
    for n in slew:
        k = PI[n]
        assert abs(paper.model.pi[k] - true[k]) < 3.0 * paper.model.pi_std[k] + 0.02 * abs(true[k]), n
    assert paper.model.pi[PI['pi_w5']] > 0.9 * true[PI['pi_w5']]
    # the swings speak: the bucket's and the boom's product terms are the data's now, and sharper
    with_swings = swung.model.quality['provenance']
    assert [with_swings[n] for n in ('pi_w1', 'pi_w2', 'pi_w6')].count('prior') < 3, with_swings
    for n in ('pi_w2', 'pi_w6'):
        assert swung.model.pi_std[PI[n]] < paper.model.pi_std[PI[n]], n
    assert swung.slew_lift_error_kg[60.0] < paper.slew_lift_error_kg[60.0]


@pytest.mark.slow
def test_identify_states_what_the_slew_terms_cost_a_lift(calibrations, machine):
    paper = calibrations[0]
    kg = paper.slew_lift_error_kg
    assert sorted(kg) == [20.0, 40.0, 60.0]
    assert 0.0 < kg[20.0] < kg[40.0] < kg[60.0]
    # ω² on the slew terms' share of τ23, over a torque per kg that grows a little with ω² too
    assert 7.0 * kg[20.0] < kg[60.0] <= 9.0 * kg[20.0]
    assert paper.model.quality['slew_lift_error_kg'] == {f'{r:g}_deg_s': v for r, v in kg.items()}
