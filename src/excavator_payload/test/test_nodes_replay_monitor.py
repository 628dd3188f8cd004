"""`excavator-payload replay` and `excavator-payload monitor`."""
from __future__ import annotations

import io
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu
from std_msgs.msg import Float64, Float64MultiArray

from excavator_payload.bags import ImuStream, PressureStream, read_bag, write_bag
from excavator_payload.live.processes import executable, private_domain, ros_env
from excavator_payload.nodes.conversions import stamp_seconds
from excavator_payload.nodes.monitor import MonitorState, View
from excavator_payload.nodes.qos import CLOCK_QOS, DIAGNOSTICS_QOS, LIFT_QOS, SENSOR_QOS, TOTAL_QOS
from excavator_payload.live.replay import BagReplay

REPO = Path(__file__).resolve().parents[1]
SOURCE = REPO / 'bags' / 'static_empty'
SECONDS = 2.0


@pytest.fixture(scope='module')
def short_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The first SECONDS of a shipped bag."""
    data = read_bag(SOURCE)
    t0 = data.pressures.t_log[0]

    def cut(s):
        keep = s.t_log < t0 + SECONDS
        if isinstance(s, PressureStream):
            return PressureStream(s.t_log[keep], s.data[keep])
        return ImuStream(s.t_log[keep], s.t_stamp[keep], s.quat[keep], s.gyro[keep], s.accel[keep])
    return write_bag(tmp_path_factory.mktemp('replay') / 'short', {k: cut(v) for k, v in data.imus.items()},
                     cut(data.pressures))


@pytest.mark.dds
def test_replay_keeps_stamps_data_and_pace(short_bag: Path) -> None:
    context = Context()
    rclpy.init(args=[], context=context, domain_id=private_domain(131))
    pub_node = rclpy.create_node('replayer', context=context)
    sub_node = rclpy.create_node('checker', context=context)
    got: dict[str, list] = {'cabin': [], 'pressures': [], 'clock': []}
    sub_node.create_subscription(Imu, '/excavator/imu/cabin',
                                 lambda m: got['cabin'].append(stamp_seconds(m.header.stamp)), SENSOR_QOS)
    for name in ('boom', 'stick', 'bucket'):
        sub_node.create_subscription(Imu, f'/excavator/imu/{name}', lambda m: None, SENSOR_QOS)
    sub_node.create_subscription(Float64MultiArray, '/excavator/hydraulics/pressures',
                                 lambda m: got['pressures'].append(list(m.data)), SENSOR_QOS)
    sub_node.create_subscription(Clock, '/clock', lambda m: got['clock'].append(stamp_seconds(m.clock)), CLOCK_QOS)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(sub_node)
    stop = threading.Event()
    spinner = threading.Thread(target=lambda: [executor.spin_once(timeout_sec=0.05) for _ in iter(stop.is_set, True)])
    spinner.start()
    try:
        replay = BagReplay(pub_node, short_bag, rate=4.0)
        assert replay.wait_for_subscribers(10.0)
        started = time.monotonic()
        sent = replay.play()
        elapsed = time.monotonic() - started
        time.sleep(0.5)
    finally:
        stop.set()
        spinner.join()
        executor.shutdown(timeout_sec=0.1)
        pub_node.destroy_node()
        sub_node.destroy_node()
        rclpy.try_shutdown(context=context)
    bag = read_bag(short_bag)
    assert sent['/excavator/imu/cabin'] == len(bag.imus['cabin'])
    assert elapsed == pytest.approx((bag.end - bag.start) / 4.0, abs=0.3)
    np.testing.assert_array_equal(got['cabin'], bag.imus['cabin'].t_stamp)
    np.testing.assert_array_equal(np.array(got['pressures']), bag.pressures.data)
    clock = np.array(got['clock'])
    assert np.all(np.diff(clock) >= 0)
    nearest = clock[np.clip(np.searchsorted(clock, bag.pressures.t_log), 0, len(clock) - 1)]
    np.testing.assert_allclose(nearest, bag.pressures.t_log, atol=1e-9)


@pytest.mark.parametrize('args, code, words', [
    (['replay', '/no/such/bag'], 1, ['no such bag']),
    (['replay', str(SOURCE), '--rate', '0'], 2, ['--rate']),
    (['monitor', '--duration', '-1'], 2, ['--duration']),
])
@pytest.mark.dds
def test_user_errors_are_one_line(args: list[str], code: int, words: list[str]) -> None:
    r = subprocess.run([executable('excavator-payload'), *args], capture_output=True, text=True, timeout=60,
                       env=ros_env(private_domain(133)))
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert r.returncode == code and len(lines) == 1, r
    assert all(w in lines[0] for w in words), lines


def test_monitor_view() -> None:
    state = MonitorState()
    status = DiagnosticStatus(level=bytes([0]), name='excavator_payload/payload_estimator', message='lift',
                              values=[KeyValue(key='truck_target_kg', value='3000.0'),
                                      KeyValue(key='state', value='lift')])
    state.on_diagnostics(DiagnosticArray(status=[status]))
    state.on_total(0.0)
    state.on_mass(812.5, 10.0)
    state.on_lift(900.0)
    state.on_total(900.0)
    state.on_lift(1000.0)
    state.on_total(1900.0)
    text = state.render(10.2)
    assert '812.5 kg' in text and '900.0 kg' in text and '1,000.0 kg' in text
    assert '1,900.0 kg of 3,000.0 kg, remaining 1,100.0 kg' in text
    state.on_lift(1500.0)
    state.on_total(3400.0)
    assert 'OVER by 400.0 kg' in state.truck_line()
    state.on_total(0.0)
    assert any('new truck' in e for e in state.events)
    out = io.StringIO()
    View(out, lines=True, interval=1.0).update(state, 10.5)
    lines = out.getvalue().splitlines()
    assert any('lift 3: 1,500.0 kg' in line for line in lines) and 'mass 812.5 kg' in lines[-1]
    assert '—' in state.status_line(20.0)


@pytest.mark.dds
def test_monitor_command_line_mode() -> None:
    """`monitor --lines --duration` prints the lifts and totals it receives (a late joiner sees the last ones)."""
    domain = private_domain(135)
    context = Context()
    rclpy.init(args=[], context=context, domain_id=domain)
    node = rclpy.create_node('fake_estimator', context=context)
    try:
        lift = node.create_publisher(Float64, '/excavator/payload/lift', LIFT_QOS)
        total = node.create_publisher(Float64, '/excavator/payload/truck_total', TOTAL_QOS)
        diagnostics = node.create_publisher(DiagnosticArray, '/diagnostics', DIAGNOSTICS_QOS)
        lift.publish(Float64(data=701.5))
        total.publish(Float64(data=701.5))
        monitor = subprocess.Popen([executable('excavator-payload'), 'monitor', '--lines', '--duration', '6',
                                    '--interval', '1'], env=ros_env(domain), stdout=subprocess.PIPE,
                                   stderr=subprocess.PIPE, text=True)
        try:
            end = time.monotonic() + 5
            while time.monotonic() < end:
                status = DiagnosticStatus(level=bytes([1]), name='excavator_payload/payload_estimator',
                                          message='truck overloaded',
                                          values=[KeyValue(key='truck_target_kg', value='500.0')])
                diagnostics.publish(DiagnosticArray(status=[status]))
                time.sleep(0.25)
            out, err = monitor.communicate(timeout=30)
        finally:
            if monitor.poll() is None:
                monitor.kill()
                monitor.communicate()
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    assert monitor.returncode == 0, err
    assert 'lift 1: 701.5 kg' in out
    assert 'OVER by 201.5 kg' in out and 'payload_estimator WARN' in out
