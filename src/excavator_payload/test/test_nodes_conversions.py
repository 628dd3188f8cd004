"""Message ⇄ array conversions of the nodes: CDR decoders, JointState coding, raw channels, receive clock."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from excavator_payload import cylinders, kinematics, signals
from excavator_payload.bags import encode_imus, encode_pressures, read_bag
from excavator_payload.machine import load_machine
from excavator_payload.nodes import conversions as cv
from excavator_payload.nodes.inputs import ReceiveClock
from excavator_payload.samples import pair_latest

REPO = Path(__file__).resolve().parents[1]
MACHINE = REPO / 'config' / 'machine.yaml'
CYCLES = REPO / 'bags' / 'cycles'


def _imu(frame_id: str, quat=(0.1, -0.2, 0.3, 0.9), gyro=(0.01, -0.02, 0.03), accel=(0.5, 0.1, 9.7)) -> Imu:
    msg = Imu()
    msg.header.frame_id = frame_id
    msg.header.stamp = cv.seconds_to_stamp(1700000012.123456789)
    msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = quat
    msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = gyro
    msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = accel
    return msg


@pytest.mark.parametrize('frame_id', ['', 'a', 'imu_cabin', 'x' * 7, 'x' * 8, 'a much longer frame name'])
def test_imu_decoder_reads_what_rclpy_serializes(frame_id: str) -> None:
    sample = cv.decode_imu(serialize_message(_imu(frame_id)))
    assert sample.quat == (0.1, -0.2, 0.3, 0.9)
    assert sample.gyro == (0.01, -0.02, 0.03)
    assert sample.accel == (0.5, 0.1, 9.7)
    assert sample.stamp == pytest.approx(1700000012.123456789, abs=1e-9)


def test_imu_decoder_reads_bag_messages() -> None:
    (raw,) = encode_imus([12.5], [[0.0, 0.0, 0.0, 1.0]], [[1.0, 2.0, 3.0]], [[0.0, 0.0, 9.8]], 'imu_boom')
    sample = cv.decode_imu(raw)
    assert sample.quat == (0.0, 0.0, 0.0, 1.0) and sample.gyro == (1.0, 2.0, 3.0) and sample.stamp == 12.5


@pytest.mark.parametrize('msg, reason', [
    (_imu('f', quat=(math.nan, 0.0, 0.0, 1.0)), 'nonfinite'),
    (_imu('f', gyro=(0.0, math.inf, 0.0)), 'nonfinite'),
    (_imu('f', quat=(0.0, 0.0, 0.0, 0.0)), 'zero_quaternion'),
])
def test_bad_imu_messages_name_their_reason(msg: Imu, reason: str) -> None:
    with pytest.raises(cv.BadMessage) as err:
        cv.decode_imu(serialize_message(msg))
    assert err.value.reason == reason


def test_truncated_messages_are_undecodable() -> None:
    raw = serialize_message(_imu('imu'))
    for broken in (raw[:40], raw[:4], b''):
        with pytest.raises(cv.BadMessage) as err:
            cv.decode_imu(broken)
        assert err.value.reason == 'undecodable'
    with pytest.raises(cv.BadMessage):
        cv.decode_joint_state(b'\x00\x01\x00\x00\x01')


@pytest.mark.parametrize('values', [[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], [1.5, 2.5], [], [float(k) for k in range(9)]])
def test_pressure_decoder_any_length(values: list[float]) -> None:
    assert cv.decode_pressures(serialize_message(Float64MultiArray(data=values))) == tuple(values)
    if values:
        (raw,) = encode_pressures(np.array([values]))
        assert cv.decode_pressures(raw) == tuple(values)


def test_pressure_decoder_with_a_filled_layout() -> None:
    msg = Float64MultiArray(data=[1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    msg.layout.dim = [MultiArrayDimension(label='chambers', size=6, stride=6)]
    assert cv.decode_pressures(serialize_message(msg)) == (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)


def test_clock_decoder() -> None:
    msg = Clock()
    msg.clock = cv.seconds_to_stamp(1700000042.25)
    assert cv.decode_clock(serialize_message(msg)) == pytest.approx(1700000042.25, abs=1e-9)


@pytest.mark.parametrize('t', [0.0, 1.5, 1700000012.999999999, 1700000012.0000000004])
def test_stamps_round_trip_to_the_nanosecond(t: float) -> None:
    stamp = cv.seconds_to_stamp(t)
    assert 0 <= stamp.nanosec < 1_000_000_000
    assert cv.stamp_seconds(stamp) == pytest.approx(t, abs=1e-9)


@pytest.mark.parametrize('effort', [(), (1.0, -2.0, 3.5, 0.0, 0.0, 0.0)])
def test_joint_state_encoding_is_what_rclpy_reads(effort: tuple[float, ...]) -> None:
    pos, vel = (0.1, -1.2, 0.3, 0.01, -0.02, 0.0), (0.5, 0.6, -0.7, 0.8, 0.0, 0.9)
    raw = cv.encode_joint_state(1700000001.005, pos, vel, effort)
    msg = deserialize_message(raw, JointState)
    assert list(msg.name) == list(cv.JOINT_NAMES)
    assert cv.stamp_seconds(msg.header.stamp) == pytest.approx(1700000001.005, abs=1e-9)
    assert tuple(msg.position) == pos and tuple(msg.velocity) == vel and tuple(msg.effort) == effort
    rows = cv.decode_joint_state(serialize_message(msg))
    assert rows.position == pos and rows.velocity == vel and rows.effort == effort
    assert cv.decode_joint_state(raw) == rows


def test_foreign_joint_states_go_through_rclpy() -> None:
    msg = JointState(name=['a', 'b'], position=[1.0, 2.0], velocity=[], effort=[])
    msg.header.frame_id = 'base_link'
    rows = cv.decode_joint_state(serialize_message(msg))
    assert rows.position == (1.0, 2.0)
    with pytest.raises(cv.BadMessage) as err:
        cv.checked_rows(rows, need_effort=False)
    assert err.value.reason == 'layout'


def test_nan_rows_are_kept_but_known_invalid() -> None:
    rows = cv.JointRows(1.0, (math.nan,) * 6, (0.0,) * 6, ())
    assert cv.checked_rows(rows, need_effort=False) is rows
    assert not cv.rows_finite(rows)


@pytest.fixture(scope='module')
def paired():
    bag = read_bag(CYCLES)
    return load_machine(MACHINE), pair_latest(bag.imus, bag.pressures).select(slice(1, 4001))


def test_joint_rows_rebuild_the_offline_raw_channels_exactly(paired) -> None:
    """JointState out of the ingest and torques out of the torque node give signals.raw_channels again."""
    machine, s = paired
    state = kinematics.arm_state(machine, s.quats, s.gyros)
    pos, vel = cv.joint_state_rows(state, s.gyros['cabin'])
    tau = cylinders.joint_torques(machine, pos[:, 0:3], s.pressures)
    effort = np.zeros_like(pos)
    effort[:, 0:3] = tau
    online = cv.raw_channels_from_joint_rows(machine.gravity, pos, vel, effort)
    offline = signals.raw_channels(machine, s.quats, s.gyros, s.pressures)
    assert online.shape == offline.shape
    assert np.all(np.isfinite(online))
    np.testing.assert_allclose(online, offline, rtol=0, atol=1e-12)


def test_receive_clock_live_and_sim() -> None:
    live = ReceiveClock(sim=False)
    assert live.time(1_700_000_000_500_000_000) == pytest.approx(1700000000.5)
    sim = ReceiveClock(sim=True)
    assert sim.time(123) is None
    sim.on_clock(42.0)
    assert sim.time(999_999) == 42.0
