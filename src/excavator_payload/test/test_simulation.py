"""The simulator (issue 3): contract bags that are as hard on the estimator as a real machine.

Acceptance: (1) bags read back with rosbags and mcap, five topics at 200 Hz, right
types; (2) kinematics and cylinder torques recover the truth within the sensor
noise, IMU on the bucket and on the rocker; (3) shipped bags keep 0–35 MPa, and
stiction makes a pose reached from above read a lower torque than from below;
(4) equal seeds give identical messages.
"""
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from excavator_payload import bags, cli, cylinders, kinematics, samples
from excavator_payload.dynamics import PARAM_NAMES, parameters_from_links
from excavator_payload.machine import Imu, load_machine
from excavator_payload.simulation import load_truth, truth_path
from excavator_payload.simulation.reference import REFERENCE_SET
from excavator_payload.simulation.scenarios import SCENARIOS, build, working_range
from excavator_payload.simulation.sensors import cabin_attitude, tilt_rotation
from excavator_payload.simulation.simulator import T0_NS, Options, simulate, write
from excavator_payload.simulation.truth import true_friction, true_links

ROOT = Path(__file__).resolve().parents[1]
MACHINE_YAML = ROOT / 'config' / 'machine.yaml'
SHIPPED = ROOT / 'bags'
TOPICS = {
    '/excavator/imu/cabin': 'sensor_msgs/msg/Imu',
    '/excavator/imu/boom': 'sensor_msgs/msg/Imu',
    '/excavator/imu/stick': 'sensor_msgs/msg/Imu',
    '/excavator/imu/bucket': 'sensor_msgs/msg/Imu',
    '/excavator/hydraulics/pressures': 'std_msgs/msg/Float64MultiArray',
}
DEG = math.pi / 180.0


@pytest.fixture(scope='module')
def machine():
    return load_machine(MACHINE_YAML)


def _on_bucket(machine):
    """The IMU on the bucket, every IMU mounted at an angle, pressures in bar."""
    imus = {'cabin': Imu('cabin', 0.3), 'boom': Imu('boom', -0.2), 'stick': Imu('stick', 1.0),
            'bucket': Imu('bucket', 0.5)}
    return dataclasses.replace(machine, imus=imus, pressure_scale=1.0e5)


def _simulate_cli(out: Path, *extra: str) -> int:
    return cli.main(['simulate', '--machine', str(MACHINE_YAML), '-o', str(out), *extra])


# --- 1. the bag follows the contract ----------------------------------------------

def test_bag_reads_back_with_rosbags_and_mcap(tmp_path, capsys):
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    bag = tmp_path / 'dyn'
    assert _simulate_cli(bag, '--scenario', 'dynamic', '--payload', '500', '--seed', '3', '--duration', '20',
                         '--pitch', '2', '--roll', '-1') == 0
    assert (bag / 'metadata.yaml').is_file()
    with AnyReader([bag], default_typestore=bags.TYPESTORE) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == TOPICS
        stamps: dict[str, list[float]] = {t: [] for t in TOPICS}
        logs: dict[str, list[int]] = {t: [] for t in TOPICS}
        for conn, t_log, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            logs[conn.topic].append(t_log)
            if conn.msgtype == 'sensor_msgs/msg/Imu':
                stamps[conn.topic].append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
                assert abs(np.linalg.norm([msg.orientation.x, msg.orientation.y, msg.orientation.z,
                                           msg.orientation.w]) - 1.0) < 1e-5
            else:
                assert len(msg.data) == 6 and min(msg.data) >= 0.0
    for topic, msgtype in TOPICS.items():
        times = np.array(stamps[topic]) if msgtype.startswith('sensor') else np.array(logs[topic]) * 1e-9
        rate = (len(times) - 1) / (times[-1] - times[0])
        assert 198.0 <= rate <= 202.0, (topic, rate)
        if msgtype.startswith('sensor'):
            latency = np.array(logs[topic]) * 1e-9 - times
            assert 0.9e-3 < latency.min() and latency.max() < 3.1e-3
    (mcap_file,) = bag.glob('*.mcap')
    counts: dict[str, int] = {}
    with open(mcap_file, 'rb') as f:
        for schema, channel, _ in make_reader(f).iter_messages():
            assert schema.name == TOPICS[channel.topic]
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts == {t: len(v) for t, v in logs.items()}
    record = load_truth(bag)
    assert truth_path(bag) == tmp_path / 'dyn.truth.json'
    assert record['scenario'] == 'dynamic' and record['seed'] == 3 and record['machine'] == 'generic-14t'
    assert record['options']['pitch'] == pytest.approx(2 * DEG)
    assert set(record['parameters']) == set(PARAM_NAMES)
    assert 0.03 <= record['load_cog_offset'] <= 0.08
    assert set(record['payload']) == {'t', 'mass_kg'} and np.allclose(record['payload']['mass_kg'], 500.0)


def test_cli_usage_errors_and_help(tmp_path, capsys):
    bag = tmp_path / 'b'
    assert _simulate_cli(bag, '--scenario', 'static', '--payload', '-5') == 2
    assert _simulate_cli(bag, '--scenario', 'cycles', '--duration', '5') == 2
    assert _simulate_cli(bag, '--scenario', 'dynamic', '--duration', '6') == 0
    assert _simulate_cli(bag, '--scenario', 'dynamic', '--duration', '6') == 1
    assert 'exists already' in capsys.readouterr().err
    assert _simulate_cli(bag, '--scenario', 'dynamic', '--duration', '6', '--overwrite') == 0
    assert cli.main(['simulate', '--machine', str(tmp_path / 'none.yaml'), '--scenario', 'static',
                     '-o', str(tmp_path / 'c')]) == 1
    with pytest.raises(SystemExit):
        cli.main(['simulate', '--help'])
    assert 'example:' in capsys.readouterr().out


# --- 2. round trips -----------------------------------------------------------------

@pytest.fixture(scope='module', params=['rocker', 'bucket'])
def round_trip(request, machine, tmp_path_factory):
    mach = machine if request.param == 'rocker' else _on_bucket(machine)
    result = simulate(mach, 'dynamic', 500.0, 21, Options(duration=25.0, pitch=2.5 * DEG, roll=-1.5 * DEG))
    bag = write(result, tmp_path_factory.mktemp(request.param) / 'bag')
    data = bags.read_bag(bag)
    paired = samples.pair_latest(data.imus, data.pressures)
    state = kinematics.arm_state(mach, paired.quats, paired.gyros)
    return mach, result, data, paired, state


def _rms(x):
    return np.sqrt(np.mean(np.square(x), axis=0))


def test_kinematics_recover_true_joint_angles(round_trip):
    mach, result, data, paired, state = round_trip
    truth = result.truth
    np.testing.assert_array_equal(data.pressures.t_log, result.pressures.t_log)
    ok = paired.valid
    assert ok.mean() > 0.99
    # On the suite's time base (each pressure with the latest IMU samples): noise plus pairing lag.
    err = np.rad2deg(kinematics.wrap_angle(state.theta[ok] - truth.theta[ok]))
    assert np.all(_rms(err) < 0.1), _rms(err)
    assert _rms(np.rad2deg(state.phi[ok] - truth.phi[ok])) < 0.05
    assert _rms(np.rad2deg(state.roll[ok] - truth.roll[ok])) < 0.05
    # At each IMU's own sample time the error is the orientation noise alone (0.03 deg per IMU).
    own = {}
    for name, stream in data.imus.items():
        i = np.searchsorted(stream.t_log, paired.t[ok] - paired.imu_age[name][ok] - 1e-7)
        t = (bags.s_to_ns(stream.t_stamp[i]) - T0_NS) * 1e-9
        theta, _, _ = result.script.joint_motion(t)
        phi, _, _ = cabin_attitude(tilt_rotation(result.options.pitch, result.options.roll),
                                   result.script.slew(t)[0])
        q = np.cumsum(theta, axis=1)
        rocker = kinematics.rocker_angle_from_bucket(mach.linkage, mach.a3, theta[:, 2])
        own[name] = {'cabin': phi, 'boom': phi + q[:, 0], 'stick': phi + q[:, 1],
                     'bucket': phi + (q[:, 1] + rocker if mach.imus['bucket'].link == 'rocker' else q[:, 2])}[name]
    measured = [state.theta[ok, 0], state.theta[ok, 1],
                state.theta_r[ok] if mach.imus['bucket'].link == 'rocker' else state.theta[ok, 2]]
    expected = [own['boom'] - own['cabin'], own['stick'] - own['boom'], own['bucket'] - own['stick']]
    for m, e in zip(measured, expected):
        rms = _rms(np.rad2deg(kinematics.wrap_angle(m - e)))
        assert 0.02 < rms < 0.06, rms


def test_torques_from_pressures_equal_true_torques(round_trip):
    mach, result, data, paired, state = round_trip
    truth = result.truth
    ok = paired.valid
    tau = cylinders.joint_torques(mach, state.theta, paired.pressures)
    err = tau[ok] - truth.tau[ok]
    cap, rod = cylinders.cylinder_areas(mach)
    noise = 0.03e6 * np.hypot(cap, rod) * _rms(truth.lever[ok])
    assert np.all(_rms(err) < 1.15 * noise), (_rms(err), noise)
    assert np.all(np.abs(err.mean(axis=0)) < 0.1 * noise)
    # the true torques include friction, well above the noise
    assert np.all(_rms(truth.tau_friction) > 5 * noise)


def test_cycles_torques_include_contact_and_load(machine):
    result = simulate(machine, 'cycles', 800.0, 5, Options(duration=45.0, pitch=2 * DEG))
    truth = result.truth
    lifts = result.record['lifts']
    assert len(lifts) == 2
    for lift in lifts:
        assert 600.0 <= lift['mass_kg'] <= 1000.0 and lift['end'] > lift['start']
    assert np.hypot(*truth.tip_force.T).max() > 5e3
    assert np.rad2deg(np.abs(result.script.slew(truth.t)[1]).max()) > 25.0
    tau = cylinders.joint_torques(machine, truth.theta, result.pressures.data)
    cap, rod = cylinders.cylinder_areas(machine)
    noise = 0.03e6 * np.hypot(cap, rod) * _rms(truth.lever)
    assert np.all(_rms(tau - truth.tau) < 1.15 * noise)


# --- 3. pressures and stiction --------------------------------------------------------

@pytest.mark.slow
def test_shipped_bags_pressures_in_range():
    total = 0
    for ref in REFERENCE_SET:
        bag = SHIPPED / ref.name
        assert truth_path(bag).is_file(), f'{bag}: run make bags'
        data = bags.read_bag(bag)
        pa = data.pressures.data * load_machine(MACHINE_YAML).pressure_scale
        assert pa.min() >= 0.0 and pa.max() <= 35e6, (ref.name, pa.min(), pa.max())
        assert len(data.pressures) == pytest.approx(200 * ref.duration, rel=0.01)
        total += sum(f.stat().st_size for f in bag.rglob('*') if f.is_file()) + truth_path(bag).stat().st_size
    assert total < 25e6


def _rest_torques(machine, data, record) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per base pose visited twice: (torque after approaching from above, from below, |lever|)."""
    paired = samples.pair_latest(data.imus, data.pressures)
    state = kinematics.arm_state(machine, paired.quats, paired.gyros)
    tau = cylinders.joint_torques(machine, state.theta, paired.pressures)
    lever = np.abs(cylinders.length_jacobians(machine, state.theta))
    rests = record['rests']
    out = []
    for i, a in enumerate(rests):
        for b in rests[i + 1:i + 3]:
            if np.allclose(a['theta'], b['theta']) and np.all(np.array(a['approach']) == -np.array(b['approach'])):
                medians = []
                for r in (a, b):
                    inside = (paired.t > r['start'] + 0.3) & (paired.t < r['end'] - 0.1) & paired.valid
                    medians.append(np.median(tau[inside], axis=0))
                    lev = np.median(lever[inside], axis=0)
                sign = np.array(a['approach'])
                above = np.where(sign < 0, medians[0], medians[1])
                below = np.where(sign < 0, medians[1], medians[0])
                out.append((above, below, lev))
    return out


@pytest.mark.slow
def test_stiction_same_pose_from_above_and_below(machine, tmp_path):
    static = np.array([f.static for f in true_friction(machine).values()])
    diffs = []
    for scale in (1.0, 0.0):
        result = simulate(machine, 'static', 600.0, 8, Options(duration=60.0, friction_scale=scale))
        bag = write(result, tmp_path / f'static_{scale:g}')
        pairs = _rest_torques(machine, bags.read_bag(bag), load_truth(bag))
        assert len(pairs) >= 2
        diffs.append([(below - above) / (lev * static) for above, below, lev in pairs])
    with_friction, without = np.array(diffs[0]), np.array(diffs[1])
    # held friction is 0.4…1 × F_static each way: the gap is 0.8…2 × F_static × lever
    assert np.all(with_friction > 0.6) and np.all(with_friction < 2.1), with_friction
    assert np.all(np.abs(without) < 0.1), without


# --- 4. determinism and scenario sanity -------------------------------------------

def _messages(bag: Path) -> list[tuple[str, int, bytes]]:
    from rosbags.highlevel import AnyReader

    with AnyReader([bag], default_typestore=bags.TYPESTORE) as reader:
        return [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]


@pytest.mark.slow
def test_same_seed_identical_messages(tmp_path):
    args = ('--scenario', 'cycles', '--payload', '700', '--duration', '25', '--pitch', '1')
    for name, seed in (('a', '4'), ('b', '4'), ('c', '5')):
        assert _simulate_cli(tmp_path / name, *args, '--seed', seed) == 0
    a, b, c = (_messages(tmp_path / n) for n in 'abc')
    assert len(a) > 20000 and a == b
    assert a != c
    assert truth_path(tmp_path / 'a').read_text() == truth_path(tmp_path / 'b').read_text()


@pytest.mark.parametrize('scenario', SCENARIOS)
def test_scenarios_stay_in_range_away_from_singular_levers(machine, scenario):
    rng_ = working_range(machine)
    limits = np.array([machine.limits.boom, machine.limits.stick, machine.limits.bucket])
    assert np.all(rng_[:, 0] > limits[:, 0]) and np.all(rng_[:, 1] < limits[:, 1])
    for seed in range(3):
        script = build(scenario, machine, 500.0, None, np.random.default_rng(seed))
        t = np.arange(0.0, script.duration, 0.01)
        theta, dtheta, _ = script.joint_motion(t)
        assert np.all(theta >= rng_[:, 0] - 1e-9) and np.all(theta <= rng_[:, 1] + 1e-9)
        lever = cylinders.length_jacobians(machine, theta)
        assert np.all(np.abs(lever).min(axis=0) > 0.05) and np.all(np.abs(np.diff(np.sign(lever), axis=0)) == 0)
        peak = np.rad2deg(np.abs(dtheta).max(axis=0))
        slew = np.rad2deg(np.abs(script.slew(t)[1]).max())
        if scenario == 'dynamic':
            assert np.all(peak > 5.0) and np.all(peak <= 30.0) and slew <= 30.0
        if scenario == 'cycles':
            assert 30.0 < slew <= 40.0
        if scenario == 'static':
            assert len(script.rests) >= 20 and all(2.0 <= r.end - r.start <= 4.0 for r in script.rests)


def test_truth_parameters_are_the_true_links(machine):
    result = simulate(machine, 'static', 0.0, 2, Options(duration=12.0))
    boom, stick, bucket = true_links(machine)
    assert result.arm.bucket.mass == machine.bucket_mass_empty
    assert boom.mass == pytest.approx(290.0 * machine.a2) and stick.mass == pytest.approx(240.0 * machine.a3)
    assert boom.com[1] > 0 and 0 < bucket.com[0] < machine.a4
    pi = parameters_from_links(result.arm.geometry, boom, stick, bucket)
    assert [result.record['parameters'][n] for n in PARAM_NAMES] == pytest.approx(list(pi))
    json.dumps(result.record)
