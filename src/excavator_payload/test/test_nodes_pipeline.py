"""The node suite end to end: in-process against the offline weighing, then over real DDS.

Over DDS the installed executables run as child processes on a private
ROS_DOMAIN_ID; the shipped cycles bag is replayed at 4x (with /clock, the
nodes on use_sim_time) and this process listens to what they publish.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import Trigger

import live_bench
from excavator_payload_msgs.msg import Lift, PayloadState, TruckStatus

from excavator_payload.bags import TYPESTORE, Topics
from excavator_payload.live.processes import NodeProcesses, executable, private_domain, ros_env
from excavator_payload.live.session import Session
from excavator_payload.nodes.common import RESET_SERVICE
from excavator_payload.nodes.conversions import BadMessage, decode_joint_state
from excavator_payload.nodes.diagnostics import key_values, level_name
from excavator_payload.nodes.payload_estimator import PROCESS_S, PayloadEstimator
from excavator_payload.nodes.qos import DIAGNOSTICS_QOS, LIFT_QOS, MASS_QOS, SENSOR_QOS, STREAM_QOS, TOTAL_QOS
from excavator_payload.live.replay import BagReplay
from excavator_payload.nodes.sensor_ingest import TICK_S, SensorIngest
from excavator_payload.nodes.torque_computation import TorqueComputation
from excavator_payload.simulation import load_truth

pytestmark = [pytest.mark.dds, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[1]
MACHINE = REPO / 'config' / 'machine.yaml'
BAGS = REPO / 'bags'
CYCLES = BAGS / 'cycles'
NODE_NAMES = ('sensor_ingest', 'torque_computation', 'payload_estimator')
RATE = 4.0


@pytest.fixture(scope='session')
def truth_lifts() -> list[float]:
    return [lift['mass_kg'] for lift in load_truth(CYCLES)['lifts']]


# --- in process: the three node classes fed a bag message by message ----------------------------

class InProcess:
    """The three nodes wired by hand (no DDS traffic): each publish goes straight to the next node.

    The estimator's production log is `production_log`, by default a new one in a temporary folder of
    this instance's own (removed on close), so that every instance weighs a fresh truck."""

    def __init__(self, params_yaml: Path, domain: int, production_log: Path | None = None,
                 extra: list[str] | None = None) -> None:
        self._own_folder = None if production_log is not None else tempfile.mkdtemp(prefix='inprocess_log_')
        self.production_log = production_log or Path(self._own_folder) / 'production.db'
        self.context = Context()
        rclpy.init(args=[], context=self.context, domain_id=domain)
        args = ['--ros-args', '--params-file', str(MACHINE), '--params-file', str(params_yaml)]
        self.ingest = SensorIngest(context=self.context, cli_args=args)
        self.torque = TorqueComputation(context=self.context, cli_args=args)
        self.estimator = PayloadEstimator(context=self.context, cli_args=[
            *args, '-p', f'production_log:={self.production_log}', *(extra or [])])
        self.lifts: list[float] = []
        self.masses: list[float] = []
        self.totals: list[float] = []
        self.ingest.output.publish = lambda raw: self._to(self.torque, 'joint_states', raw, 0.0)
        self.torque.output.publish = lambda raw: self._to(self.estimator, 'joint_torques', raw, 0.0)
        self.estimator.mass_pub.publish = lambda m: self.masses.append(m.data)
        self.estimator.lift_pub.publish = lambda m: self.lifts.append(m.data)
        self.estimator.total_pub.publish = lambda m: self.totals.append(m.data)

    @staticmethod
    def _to(node, name: str, raw: bytes, t: float) -> None:
        entry = next(e for e in node.mux.inputs if e.name == name)
        try:
            entry.handler(raw, t)
        except BadMessage as exc:
            node.health.count_bad(f'{name}.{exc.reason}')

    def feed(self, topic: str, raw: bytes, t: float) -> None:
        topics = Topics()
        names = {topics.imu(n): n for n in ('cabin', 'boom', 'stick', 'bucket')}
        if topic in names:
            self._to(self.ingest, names[topic], raw, t)
        elif topic == topics.pressures:
            self._to(self.ingest, 'pressures', raw, t)
            self._to(self.torque, 'pressures', raw, t)
            self.ingest.on_batch()
            self.torque.on_batch()
            self.estimator.on_batch()

    def feed_bag(self, bag: Path) -> None:
        with AnyReader([bag], default_typestore=TYPESTORE) as reader:
            for conn, t_ns, raw in reader.messages():
                self.feed(conn.topic, bytes(raw), t_ns * 1e-9)

    def close(self) -> None:
        for node in (self.ingest, self.torque, self.estimator):
            node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        if self._own_folder is not None:
            shutil.rmtree(self._own_folder, ignore_errors=True)


@pytest.fixture(scope='module')
def in_process(params_yaml: Path):
    nodes = InProcess(params_yaml, private_domain(61))
    try:
        nodes.feed_bag(CYCLES)
        yield nodes
    finally:
        nodes.close()


def _lost_pressures(bag: Path) -> tuple[set[int], set[int]]:
    """Log times [ns] of the pressure messages a lossy link loses: one in 400, and four in a row in
    the middle and near the start of every lift (those)."""
    with AnyReader([bag], default_typestore=TYPESTORE) as reader:
        times = np.array([t for conn, t, _ in reader.messages() if conn.topic == Topics().pressures])
    runs: set[int] = set()
    for lift in load_truth(bag)['lifts']:
        for at in (lift['start'] + 0.6, 0.5 * (lift['start'] + lift['end'])):
            i = int(np.searchsorted(times, int(at * 1e9)))
            runs.update(times[i:i + 4].tolist())
    return set(times[::400].tolist()) | runs, runs


def test_lost_pressure_messages_are_bridged_online_as_offline(params_yaml: Path, in_process: InProcess) -> None:
    """A link that loses single pressure messages and runs of four (20 ms) inside every lift: the
    runs are bridged (single losses are left, see `bridging`), online as offline to rounding, and no lift is dropped, flagged partial or
    moved beyond 0.5 % (measured: 0.36 % at most, for four samples interpolated 0.6 s into a
    lift, at the dig's end; without the bridge a run of four restarts the filter and drops the
    lift)."""
    from dataclasses import replace

    from excavator_payload.bags import read_bag
    from excavator_payload.machine import load_machine
    from excavator_payload.model import load_model
    from excavator_payload.records import record_of
    from excavator_payload.weighing import weigh_record

    lost, runs = _lost_pressures(CYCLES)
    machine = load_machine(MACHINE)
    model = load_model(params_yaml, machine.name)
    bag = read_bag(CYCLES)
    t_log = bag.pressures.t_log
    at = np.clip(np.searchsorted(t_log, np.array(sorted(lost)) * 1e-9 - 1e-6), 0, len(t_log) - 1)
    keep = np.ones(len(t_log), dtype=bool)
    keep[at[np.abs(t_log[at] - np.array(sorted(lost)) * 1e-9) < 1e-6]] = False
    assert np.count_nonzero(~keep) == len(lost)
    lossy = replace(bag, pressures=replace(bag.pressures, t_log=bag.pressures.t_log[keep],
                                           data=bag.pressures.data[keep]))
    offline = weigh_record(machine, model, record_of(machine, lossy, model.filter)).lifts
    nodes = InProcess(params_yaml, private_domain(62))
    try:
        with AnyReader([CYCLES], default_typestore=TYPESTORE) as reader:
            for conn, t_ns, raw in reader.messages():
                if not (conn.topic == Topics().pressures and t_ns in lost):
                    nodes.feed(conn.topic, bytes(raw), t_ns * 1e-9)
        bridged = nodes.estimator.bridge.filled
        listed = dict(nodes.estimator.extra_status().values)['samples_bridged']
    finally:
        nodes.close()
    assert len(runs) <= bridged < len(lost) and listed == str(bridged)
    np.testing.assert_allclose(nodes.lifts, [lift.mass_kg for lift in offline], rtol=0, atol=0.01)
    assert not any(lift.partial for lift in offline)
    assert len(nodes.lifts) == len(in_process.lifts)
    np.testing.assert_allclose(nodes.lifts, in_process.lifts, rtol=5e-3)


def test_in_process_lifts_are_the_offline_lifts(in_process: InProcess, offline_lifts: list[float]) -> None:
    """The nodes run the offline code sample by sample: the same lifts, to rounding."""
    assert len(in_process.lifts) == len(offline_lifts)
    np.testing.assert_allclose(in_process.lifts, offline_lifts, rtol=0, atol=0.01)
    assert in_process.totals[-1] == pytest.approx(sum(in_process.lifts))
    assert sum(in_process.estimator.health.bad.values()) == 0 and in_process.estimator.health.errors == 0


def test_in_process_masses_and_diagnostics(in_process: InProcess) -> None:
    """One mass per processed block (its newest sample's), not one per sample."""
    masses = np.array(in_process.masses)
    blocks = 17600 / round(PROCESS_S * 200.0)
    assert 0.5 * blocks < len(masses) <= blocks + 1
    assert np.all(np.isfinite(masses))
    status = in_process.estimator.health.status()
    values = key_values(status)
    assert status.name == 'excavator_payload/payload_estimator' and status.hardware_id == 'generic-14t'
    assert values['lifts'] == str(len(in_process.lifts))
    assert float(values['truck_total_kg']) == pytest.approx(sum(in_process.lifts), abs=0.1)


def test_bad_input_is_counted_and_skipped(params_yaml: Path) -> None:
    nodes = InProcess(params_yaml, private_domain(62))
    try:
        good_imu = TYPESTORE.serialize_cdr(_imu_msg((0.0, 0.0, 0.0, 1.0)), 'sensor_msgs/msg/Imu')
        nodes.feed('/excavator/imu/cabin', bytes(TYPESTORE.serialize_cdr(_imu_msg((0.0, 0.0, 0.0, 0.0)),
                                                                         'sensor_msgs/msg/Imu')), 1.0)
        nodes.feed('/excavator/imu/boom', bytes(TYPESTORE.serialize_cdr(_imu_msg((float('nan'), 0.0, 0.0, 1.0)),
                                                                        'sensor_msgs/msg/Imu')), 1.0)
        nodes.feed('/excavator/imu/stick', b'\x00\x01\x00\x00\x00', 1.0)
        nodes.feed('/excavator/hydraulics/pressures', bytes(TYPESTORE.serialize_cdr(
            TYPESTORE.types['std_msgs/msg/Float64MultiArray'](
                layout=TYPESTORE.types['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0),
                data=np.array([1.0, 2.0])), 'std_msgs/msg/Float64MultiArray')), 1.0)
        nodes.feed('/excavator/imu/bucket', bytes(good_imu), 1.0)
        bad = nodes.ingest.health.bad
        assert bad['cabin.zero_quaternion'] == 1 and bad['boom.nonfinite'] == 1
        assert bad['stick.undecodable'] == 1 and bad['pressures.length'] == 1
        status = nodes.ingest.health.status()
        assert level_name(status) in ('WARN', 'STALE') and nodes.ingest.health.errors == 0
    finally:
        nodes.close()


def _imu_msg(quat):
    T = TYPESTORE.types
    return T['sensor_msgs/msg/Imu'](
        header=T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](sec=1, nanosec=0), frame_id='x'),
        orientation=T['geometry_msgs/msg/Quaternion'](x=quat[0], y=quat[1], z=quat[2], w=quat[3]),
        orientation_covariance=np.zeros(9),
        angular_velocity=T['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0), angular_velocity_covariance=np.zeros(9),
        linear_acceleration=T['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=9.8),
        linear_acceleration_covariance=np.zeros(9))


# --- over DDS: the installed executables as child processes --------------------------------------

class Listener(Session):
    """This test's own subscriptions to the suite's outputs, spun in a thread on a private domain."""

    def __init__(self, domain: int) -> None:
        super().__init__(domain, 'test_listener')
        self.lifts: list[float] = []
        self.totals: list[float] = []
        self.masses = 0
        self.latest: dict[str, object] = {}
        self.reports: list[Lift] = []
        self.statuses: list[TruckStatus] = []
        self.states: list[PayloadState] = []
        self.node.create_subscription(Lift, '/excavator/payload/lift_report', self.reports.append,
                                      LIFT_QOS)
        self.node.create_subscription(TruckStatus, '/excavator/payload/truck_status',
                                      self.statuses.append, TOTAL_QOS)
        self.node.create_subscription(PayloadState, '/excavator/payload/state', self.states.append,
                                      MASS_QOS)
        self.node.create_subscription(Float64, '/excavator/payload/lift', lambda m: self.lifts.append(m.data),
                                      LIFT_QOS)
        self.node.create_subscription(Float64, '/excavator/payload/truck_total',
                                      lambda m: self.totals.append(m.data), TOTAL_QOS)
        self.node.create_subscription(Float64, '/excavator/payload/mass', self._mass, MASS_QOS)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._diag, DIAGNOSTICS_QOS)
        self.reset = self.node.create_client(Trigger, RESET_SERVICE)
        self.start()

    def _mass(self, _msg: Float64) -> None:
        self.masses += 1

    def _diag(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            self.latest[status.name] = status

    def wait_for_nodes(self, names, timeout: float = 60.0) -> bool:
        """Until every node in `names` has published its /diagnostics status (it runs and is discovered)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if all(f'excavator_payload/{n}' in self.latest for n in names):
                return True
            time.sleep(0.1)
        return False

    def received(self, node: str, topic: str) -> int:
        status = self.latest.get(f'excavator_payload/{node}')
        return int(key_values(status).get(f'received {topic}', -1)) if status is not None else -1

    def wait_settled(self, expect: int, timeout: float = 60.0) -> None:
        """Until the estimator's diagnostics count `expect` joint-torque messages (or stop changing)."""
        end = time.monotonic() + timeout
        last, since = None, time.monotonic()
        while time.monotonic() < end:
            got = self.received('payload_estimator', '/excavator/payload/joint_torques')
            if got >= expect:
                time.sleep(1.5)
                return
            if got != last:
                last, since = got, time.monotonic()
            elif time.monotonic() - since > 5.0:
                return
            time.sleep(0.1)

    def call_reset(self, timeout: float = 10.0) -> Trigger.Response:
        assert self.reset.wait_for_service(timeout_sec=timeout)
        future = self.reset.call_async(Trigger.Request())
        end = time.monotonic() + timeout
        while not future.done() and time.monotonic() < end:
            time.sleep(0.05)
        assert future.done()
        return future.result()



def _live(params_yaml: Path, pipeline: bool, salt: int, replay_cli: bool) -> dict:
    domain = private_domain(salt)
    listener = Listener(domain)
    nodes = NodeProcesses(MACHINE, params_yaml, domain, pipeline=pipeline, sim_time=True)
    try:
        nodes.start()
        assert listener.wait_for_nodes(NODE_NAMES), nodes.output()
        if replay_cli:
            r = subprocess.run([executable('excavator-payload'), 'replay', str(CYCLES), '--rate', str(RATE),
                                '--wait', '30'], env=ros_env(domain), capture_output=True, text=True, timeout=120)
            assert r.returncode == 0, r.stderr
            sent = {t: int(n) for t, n in (part.rsplit(' ', 1) for part in
                                           r.stderr.rsplit('(', 1)[1].rstrip(')\n').split(', '))}
        else:
            replay = BagReplay(listener.node, CYCLES, RATE)
            assert replay.wait_for_subscribers(30.0), nodes.output()
            sent = dict(replay.play())
        assert nodes.alive(), nodes.output()
        listener.wait_settled(sent[Topics().pressures])
        before_reset = list(listener.totals)
        reports, statuses, states = list(listener.reports), list(listener.statuses), list(listener.states)
        response = listener.call_reset()
        time.sleep(1.0)
        diagnostics = dict(listener.latest)
        received = {t: listener.received('sensor_ingest', t) for t in sent}
        result = dict(lifts=list(listener.lifts), totals=before_reset, after_reset=list(listener.totals),
                      reset=response, diagnostics=diagnostics, sent=sent, received=received,
                      masses=listener.masses, alive=nodes.alive(), reports=reports,
                      statuses=statuses, states=states,
                      statuses_after_reset=list(listener.statuses[len(statuses):]))
    finally:
        codes = nodes.stop()
        listener.close()
        nodes.close()
    result['exit_codes'] = codes
    return result


@pytest.fixture(scope='module')
def pipeline_run(params_yaml: Path) -> dict:
    return _live(params_yaml, pipeline=True, salt=71, replay_cli=True)


@pytest.fixture(scope='module')
def nodes_run(params_yaml: Path) -> dict:
    return _live(params_yaml, pipeline=False, salt=81, replay_cli=False)


@pytest.fixture(params=['payload_pipeline', 'three nodes'])
def run(request, pipeline_run, nodes_run) -> dict:
    return pipeline_run if request.param == 'payload_pipeline' else nodes_run


def test_every_lift_once_within_3_percent_of_the_truth(run: dict, truth_lifts: list[float]) -> None:
    lifts = run['lifts']
    assert len(lifts) == len(truth_lifts), (lifts, truth_lifts)
    errors = [abs(m - t) / t for m, t in zip(lifts, truth_lifts)]
    assert max(errors) < 0.03, list(zip(lifts, truth_lifts))


def test_online_lifts_agree_with_estimate_json(run: dict, offline_lifts: list[float]) -> None:
    assert len(run['lifts']) == len(offline_lifts)
    for online, offline in zip(run['lifts'], offline_lifts):
        assert abs(online - offline) <= 0.01 * offline, (run['lifts'], offline_lifts)


def _s(t) -> float:
    return t.sec + 1e-9 * t.nanosec


def test_each_lift_report_is_the_lift_with_its_numbers_interval_and_sigma(run: dict) -> None:
    """One excavator_payload_msgs/Lift per Float64 lift, the same net mass, numbered 1, 2, ...
    in truck 1, stamped at the end of its weighed interval, net = gross - tare, a positive 1σ."""
    reports = run['reports']
    assert [r.mass_kg for r in reports] == run['lifts']
    assert [r.lift_number for r in reports] == list(range(1, len(reports) + 1))
    for r in reports:
        assert r.truck_number == 1 and r.method == 'least_squares'
        assert _s(r.start) < _s(r.end) == pytest.approx(_s(r.header.stamp))
        assert r.tared and r.mass_kg == pytest.approx(r.gross_kg - r.tare_kg, abs=0.01)
        assert 0.0 < r.sigma_kg < 0.05 * r.mass_kg and not r.partial
    assert all(_s(a.end) < _s(b.start) for a, b in zip(reports, reports[1:]))


def test_truck_status_follows_the_lifts_and_the_reset(run: dict) -> None:
    statuses = run['statuses']
    last = statuses[-1]
    assert (last.truck_number, last.lifts) == (1, len(run['lifts']))
    assert last.total_kg == pytest.approx(sum(run['lifts']), abs=1e-6)
    assert last.sigma_kg >= max(r.sigma_kg for r in run['reports'])
    expected_remaining = last.target_kg - last.total_kg if last.target_kg > 0 else 0.0
    assert last.remaining_kg == pytest.approx(expected_remaining)
    assert last.overloaded == (last.target_kg > 0 and last.total_kg > last.target_kg)
    assert [s.lifts for s in statuses] == sorted(s.lifts for s in statuses)
    after = run['statuses_after_reset']
    assert after and (after[-1].truck_number, after[-1].lifts, after[-1].total_kg) == (2, 0, 0.0)


def test_payload_state_at_a_display_rate_through_every_phase(run: dict) -> None:
    """PayloadState at the default state_rate_hz (20 Hz of sample time), its phase passing
    empty, digging, loaded and dumping, NaN exactly when not valid."""
    states = run['states']
    stamps = np.array([_s(m.header.stamp) for m in states])
    assert np.all(np.diff(stamps) > 0)
    assert np.median(np.diff(stamps)) == pytest.approx(0.05, rel=0.05)
    assert {m.phase for m in states} == {PayloadState.PHASE_EMPTY, PayloadState.PHASE_DIGGING,
                                         PayloadState.PHASE_LOADED, PayloadState.PHASE_DUMPING}
    assert all(m.valid == np.isfinite(m.mass_kg) for m in states)
    loaded = [m.mass_kg for m in states if m.valid and m.phase == PayloadState.PHASE_LOADED]
    assert loaded and min(run['lifts']) * 0.8 < np.median(loaded) < max(run['lifts']) * 1.2


def test_truck_total_is_the_sum_of_the_lifts_and_resets(run: dict) -> None:
    totals = run['totals']
    assert totals and totals[-1] == pytest.approx(sum(run['lifts']), abs=1e-6)
    assert np.all(np.diff(totals) >= 0)
    assert run['reset'].success
    assert run['after_reset'][-1] == 0.0


def test_diagnostics_carry_each_node(run: dict) -> None:
    lost = sum(run['sent'].values()) - sum(run['received'].values())
    for name in NODE_NAMES:
        status = run['diagnostics'][f'excavator_payload/{name}']
        assert status.hardware_id == 'generic-14t'
        values = key_values(status)
        assert values['errors'] == '0', (name, values)
        assert values["bad_messages"] == "0" or lost > 0, (name, {k: v for k, v in values.items() if "bad" in k or "reason" in k})
        assert level_name(status) in ('OK', 'STALE', 'WARN')
    estimator = key_values(run['diagnostics']['excavator_payload/payload_estimator'])
    assert estimator['lifts'] == str(len(run['lifts'])) and estimator['truck_total_kg'] == '0.0'
    pressures = run['sent'][Topics().pressures]
    ticks = pressures / (200.0 * RATE) / TICK_S  # one mass per processed block, not per sample
    assert 0.5 * ticks < run['masses'] <= pressures / round(PROCESS_S * 200.0)
    assert run['alive'] and all(code == 0 for code in run['exit_codes'])


def test_the_pipeline_hands_its_samples_over_in_process(pipeline_run: dict) -> None:
    """In payload_pipeline every sample goes from node to node in process, none lost, and nothing goes
    out on the intermediate topics while nobody outside listens to them."""
    values = {name: key_values(pipeline_run['diagnostics'][f'excavator_payload/{name}']) for name in NODE_NAMES}
    samples = pipeline_run['received'][Topics().pressures]
    for topic, src, dst in (('/excavator/payload/joint_states', 'sensor_ingest', 'torque_computation'),
                            ('/excavator/payload/joint_torques', 'torque_computation', 'payload_estimator')):
        assert values[src][f'handed_over {topic}'] == values[dst][f'received {topic}'] == str(samples), topic
        assert f'published {topic}' not in values[src], values[src]
    assert f'received {Topics().pressures}' not in values['torque_computation']


def test_the_pipeline_publishes_its_intermediate_topics_to_a_listener(params_yaml: Path) -> None:
    """With a subscriber on joint_states and joint_torques, payload_pipeline publishes every sample on
    both, as the separate nodes do: one message per pressure message, in order, each torque message
    with the stamp and joint rows of its joint state. (What the nodes published is counted on their
    /diagnostics; this listener shares its process with the player and may miss a few at 4x.)"""
    domain = private_domain(95)
    listener = Listener(domain)
    got: dict[str, list[bytes]] = {'states': [], 'torques': []}
    subs = [listener.node.create_subscription(JointState, f'/excavator/payload/{topic}', got[key].append,
                                              STREAM_QOS, raw=True)
            for topic, key in (('joint_states', 'states'), ('joint_torques', 'torques'))]
    nodes = NodeProcesses(MACHINE, params_yaml, domain, pipeline=True, sim_time=True)
    try:
        nodes.start()
        assert listener.wait_for_nodes(NODE_NAMES), nodes.output()
        end = time.monotonic() + 30
        while not all(sub.get_publisher_count() for sub in subs) and time.monotonic() < end:
            time.sleep(0.05)
        time.sleep(1.0)  # matched both ways
        replay = BagReplay(listener.node, BAGS / 'static_empty', RATE)
        assert replay.wait_for_subscribers(30.0), nodes.output()
        sent = dict(replay.play())
        listener.wait_settled(sent[Topics().pressures])
        values = {name: key_values(listener.latest[f'excavator_payload/{name}']) for name in NODE_NAMES}
        assert nodes.alive(), nodes.output()
    finally:
        nodes.close()
        listener.close()
    n = int(values['sensor_ingest'][f'received {Topics().pressures}'])
    assert n > 0.99 * sent[Topics().pressures]
    assert values['sensor_ingest']['published /excavator/payload/joint_states'] == str(n)
    assert values['torque_computation']['published /excavator/payload/joint_torques'] == str(n)
    states = {m.stamp: m for m in map(decode_joint_state, got['states'])}
    torques = [decode_joint_state(raw) for raw in got['torques']]
    assert min(len(states), len(torques)) > 0.99 * n
    assert list(states) == sorted(states) and all(m.stamp in states for m in torques)
    rows = lambda ms: np.array([(m.stamp, *m.position, *m.velocity) for m in ms])  # noqa: E731
    np.testing.assert_array_equal(rows(states[m.stamp] for m in torques), rows(torques))  # NaN too
    effort = np.array([m.effort for m in torques[len(torques) // 2:]])
    assert effort.shape[1] == 6 and np.isfinite(effort[:, :3]).all() and (effort[:, 3:] == 0.0).all()


def test_no_message_lost_at_5x(params_yaml: Path) -> None:
    """The cycles bag at 5x into payload_pipeline: every message the replay sent was taken, at every hop."""
    figures = live_bench.loss(MACHINE, params_yaml, CYCLES, rate=5.0, domain=private_domain(87))
    print(figures)
    _unless_saturated(figures | {'load_average': os.getloadavg()[0]}, figures['lost_total'] == 0, 'loss')
    assert figures['lost_total'] == 0, figures
    assert figures['lifts'] == 4


def test_bad_messages_over_dds_do_not_kill_the_pipeline(params_yaml: Path) -> None:
    domain = private_domain(91)
    listener = Listener(domain)
    nodes = NodeProcesses(MACHINE, params_yaml, domain, pipeline=True, sim_time=False)
    try:
        nodes.start()
        imu = listener.node.create_publisher(Imu, '/excavator/imu/cabin', SENSOR_QOS)
        pressures = listener.node.create_publisher(Float64MultiArray, '/excavator/hydraulics/pressures', SENSOR_QOS)
        end = time.monotonic() + 30
        while (imu.get_subscription_count() == 0 or pressures.get_subscription_count() == 0) and \
                time.monotonic() < end:
            time.sleep(0.05)
        time.sleep(0.5)
        zero = Imu()
        zero.orientation.w = 0.0
        for _ in range(3):
            imu.publish(zero)
            pressures.publish(Float64MultiArray(data=[1.0, 2.0, 3.0]))
            pressures.publish(Float64MultiArray(data=[float('nan')] * 6))
            time.sleep(0.05)
        time.sleep(2.5)
        status = listener.latest['excavator_payload/sensor_ingest']
        values = key_values(status)
        assert values['bad cabin.zero_quaternion'] == '3'
        assert values['bad pressures.length'] == '3' and values['bad pressures.nonfinite'] == '3'
        assert nodes.alive()
    finally:
        nodes.close()
        listener.close()


def _unless_saturated(figures: dict, good: bool, what: str) -> None:
    """A real-time figure taken while other work saturated this machine's cores says nothing: xfail then."""
    load = figures.get('load_average', os.getloadavg()[0])
    if not good and load > (os.cpu_count() or 1):
        pytest.xfail(f'{what} measured while the machine was saturated (load average {load:.1f} on '
                     f'{os.cpu_count()} cores): {figures}')


def test_every_pressure_message_gets_its_mass_live(params_yaml: Path) -> None:
    """payload_pipeline at 1x over DDS: each pressure message after the filter has filled is
    followed by a mass message of its own, the last ones before the input stops too (held samples
    are flushed). The latency itself is a speed target: `make bench` reports it."""
    figures = live_bench.latency(MACHINE, params_yaml, BAGS / 'static_empty', duration_s=10.0,
                                 domain=private_domain(93))
    print(figures)
    assert figures['samples'] > 1500, figures
    assert figures['pressures_without_mass'] == 0, figures
