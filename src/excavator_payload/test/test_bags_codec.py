"""bags.codec: the encoders make what rosbags' and rclpy's serializers make; both decoders (numpy
over a stream, struct for one message) take the same messages and give what rosbags' deserializer
gives."""
from __future__ import annotations

import struct

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock as RclpyClock
from sensor_msgs.msg import Imu as RclpyImu
from std_msgs.msg import Float64MultiArray as RclpyF64Array
from test_bags_streams import NAMES, make_streams

from excavator_payload.bags import codec
from excavator_payload.bags.codec import (CLOCK_TYPE, JAZZY_HASHES, Serialized, Undecodable,
                                          decode_clock, decode_imu, decode_imus, decode_pressure,
                                          decode_pressures, encode_clock, encode_imus,
                                          encode_pressures)
from excavator_payload.bags.streams import s_to_ns
from excavator_payload.bags.typestore import TYPESTORE
from excavator_payload.topics import IMU_TYPE, PRESSURE_TYPE, Topics

T = TYPESTORE.types
Imu, Header = T['sensor_msgs/msg/Imu'], T['std_msgs/msg/Header']
Time = T['builtin_interfaces/msg/Time']
Quaternion, Vector3 = T['geometry_msgs/msg/Quaternion'], T['geometry_msgs/msg/Vector3']
F64Array, Layout = T['std_msgs/msg/Float64MultiArray'], T['std_msgs/msg/MultiArrayLayout']
Dim, Clock = T['std_msgs/msg/MultiArrayDimension'], T[CLOCK_TYPE]


def rosbags_deserializer(msgtype: str) -> codec.Deserialize:
    return lambda raw: TYPESTORE.deserialize_cdr(raw, msgtype)


def imu_msg(stamp: tuple[int, int], frame_id: str, vals: np.ndarray) -> object:
    return Imu(Header(Time(*stamp), frame_id), Quaternion(*vals[0:4]), np.arange(9.0),
               Vector3(*vals[4:7]), -np.arange(9.0), Vector3(*vals[7:10]), np.ones(9))


def quirky_messages(rng: np.random.Generator, t0: float) -> list[tuple[str, str, float, bytes]]:
    """Messages on the contract topics that exercise every branch of both decoders."""
    topics = Topics()
    out: list[tuple[str, str, float, bytes]] = []
    t = t0
    frame_ids = ['f' * (k % 11) for k in range(40)] + ['é', 'ü' * 5, 'f' * 64, 'f' * 70, 'x' * 200]
    for k, frame_id in enumerate(frame_ids):  # lengths mod 8, endiannesses, padding, non-ASCII
        msg = imu_msg((1_700_000_000 + k, 1000 * k), frame_id, rng.normal(size=10))
        raw = bytes(TYPESTORE.serialize_cdr(msg, IMU_TYPE, little_endian=(k % 3 != 0)))
        raw += b'\0' * (k % 4)
        t += 0.0011
        out.append((topics.imu(NAMES[k % 4]), IMU_TYPE, t, raw))
    for k in range(33):  # filled layouts with odd labels, other lengths, NaN, padding, big-endian
        labels = ['x' * ((k + j) % 7) for j in range(k % 3)] if k < 30 else ['ä' * (k - 29)]
        dims = [Dim(label, 6, 6) for label in labels]
        n = 6 if k % 5 else (k % 4) * 3
        values = rng.normal(1e5, 1e3, n)
        if k % 7 == 3 and n:
            values[k % n] = np.nan
        msg = F64Array(Layout(dims, k % 4), values)
        raw = bytes(TYPESTORE.serialize_cdr(msg, PRESSURE_TYPE, little_endian=(k % 4 != 1)))
        raw += b'\0' * (k % 3)
        t += 0.0013
        out.append((topics.pressures, PRESSURE_TYPE, t, raw))
    good = bytes(TYPESTORE.serialize_cdr(imu_msg((5, 6), 'abc', np.ones(10)), IMU_TYPE))
    good_p = bytes(TYPESTORE.serialize_cdr(F64Array(Layout([], 0), np.ones(6)), PRESSURE_TYPE))
    labelled_msg = F64Array(Layout([Dim('ab', 6, 6)], 0), np.ones(6))
    labelled = bytes(TYPESTORE.serialize_cdr(labelled_msg, PRESSURE_TYPE))
    broken = [
        (topics.boom, IMU_TYPE, good[:-9]),  # truncated
        (topics.boom, IMU_TYPE, good + b'\0' * 4),  # more padding than CDR allows
        (topics.stick, IMU_TYPE, b'\x00\x02\x00\x00' + good[4:]),  # unknown encapsulation
        (topics.stick, IMU_TYPE, good[:12] + b'\x00\x00\x00\x00' + good[16:]),  # frame_id length 0
        (topics.stick, IMU_TYPE, good[:19] + b'x' + good[20:]),  # frame_id without its NUL
        (topics.bucket, IMU_TYPE, good[:16] + b'\xff\xfe' + good[18:]),  # frame_id not UTF-8
        (topics.pressures, PRESSURE_TYPE, good_p[:-1]),
        # dims that do not fit; a label that is not UTF-8
        (topics.pressures, PRESSURE_TYPE, good_p[:4] + b'\x05\x00\x00\x00' + good_p[8:]),
        (topics.pressures, PRESSURE_TYPE, labelled.replace(b'ab\x00', b'\xff\xfe\x00')),
        (topics.pressures, PRESSURE_TYPE, b''),
    ]
    for topic, msgtype, raw in broken:
        t += 0.0017
        out.append((topic, msgtype, t, raw))
    return out


BROKEN = 10
"""Messages of quirky_messages that no deserializer accepts."""


def _rosbags_accepts(raw: bytes, msgtype: str) -> bool:
    try:
        TYPESTORE.deserialize_cdr(raw, msgtype)
    except Exception:  # noqa: BLE001
        return False
    return True


@pytest.fixture(scope='module')
def quirky() -> list[tuple[str, str, float, bytes]]:
    return quirky_messages(np.random.default_rng(7), 100.0)


@pytest.mark.parametrize('msgtype', [IMU_TYPE, PRESSURE_TYPE])
def test_numpy_decoder_equals_rosbags_on_every_message(quirky, msgtype: str) -> None:
    decode = decode_imus if msgtype == IMU_TYPE else decode_pressures
    raws = [raw for _, typ, _, raw in quirky if typ == msgtype]
    batch = Serialized.of(list(range(len(raws))), raws)
    deser = rosbags_deserializer(msgtype)
    fast, slow = decode(batch, deser, True), decode(batch, deser, False)
    assert fast.undecodable == slow.undecodable > 0
    # numpy decodes the little-endian ASCII messages rosbags accepts; the others go to rosbags
    unusual = [raw for raw in raws if raw[:2] != b'\x00\x01' or not _rosbags_accepts(raw, msgtype)]
    assert fast.fallback > len(unusual) and slow.fallback == len(raws)
    for f in ('log_ns', 'values') + (('sec', 'nsec') if msgtype == IMU_TYPE else ('count',)):
        assert getattr(fast, f).tobytes() == getattr(slow, f).tobytes(), (msgtype, f)
    # and the reference itself is right: rosbags decodes each kept message to these values
    kept = 0
    for i, raw in enumerate(raws):
        try:
            msg = TYPESTORE.deserialize_cdr(raw, msgtype)
        except Exception:  # noqa: BLE001
            continue
        assert int(fast.log_ns[kept]) == i
        if msgtype == IMU_TYPE:
            o = msg.orientation
            assert fast.values[kept, :4].tolist() == [o.x, o.y, o.z, o.w]
            stamp = msg.header.stamp
            assert (fast.sec[kept], fast.nsec[kept]) == (stamp.sec, stamp.nanosec)
        else:
            assert fast.count[kept] == len(msg.data)
            if len(msg.data) == 6:
                np.testing.assert_array_equal(fast.values[kept], msg.data)
        kept += 1
    assert kept == len(fast.log_ns)


def test_one_message_decoders_take_what_the_numpy_decoders_take(quirky) -> None:
    """Same layout rules: the struct path accepts exactly the messages the numpy path accepts, and
    every message decodes to the same values (or is undecodable) either way."""
    for msgtype, fast_one, decode_one, decode_many in (
            (IMU_TYPE, codec._imu_fast, decode_imu, decode_imus),
            (PRESSURE_TYPE, codec._pressure_fast, decode_pressure, decode_pressures)):
        raws = [raw for _, typ, _, raw in quirky if typ == msgtype]
        deser = rosbags_deserializer(msgtype)
        taken_by_numpy = []
        for i, raw in enumerate(raws):
            many = decode_many(Serialized.of([i], [raw]), deser)
            taken_by_numpy.append(many.fallback == 0)
            assert (fast_one(raw) is not None) == taken_by_numpy[-1], (msgtype, i)
            if many.undecodable:
                with pytest.raises(Undecodable):
                    decode_one(raw, deser)
                continue
            one = decode_one(raw, deser)
            if msgtype == IMU_TYPE:
                assert (one[0], one[1]) == (many.sec[0], many.nsec[0])
                assert np.array(one[2]).tobytes() == many.values[0].tobytes()
            else:
                assert len(one) == many.count[0]
                if len(one) == 6:
                    assert np.array(one).tobytes() == many.values[0].tobytes()
        assert 0 < sum(taken_by_numpy) < len(raws)


def test_undecodable_counts(quirky) -> None:
    undecodable = 0
    for msgtype, decode in ((IMU_TYPE, decode_imus), (PRESSURE_TYPE, decode_pressures)):
        raws = [raw for _, typ, _, raw in quirky if typ == msgtype]
        batch = Serialized.of(list(range(len(raws))), raws)
        undecodable += decode(batch, rosbags_deserializer(msgtype)).undecodable
    assert undecodable == BROKEN


def test_encoders_match_rosbags_serializer() -> None:
    imus, pressures = make_streams()
    for name in NAMES:
        s = imus[name]
        raws = encode_imus(s.t_stamp, s.quat, s.gyro, s.accel, f'imu_{name}')
        ns = s_to_ns(s.t_stamp)
        for i in range(0, len(s), 37):
            stamp = Time(int(ns[i] // 10**9), int(ns[i] % 10**9))
            msg = Imu(Header(stamp, f'imu_{name}'), Quaternion(*s.quat[i]), np.zeros(9),
                      Vector3(*s.gyro[i]), np.zeros(9), Vector3(*s.accel[i]), np.zeros(9))
            assert raws[i] == bytes(TYPESTORE.serialize_cdr(msg, IMU_TYPE))
    for k in (6, 5, 0, 1):
        data = pressures.data[:10, :k]
        for raw, row in zip(encode_pressures(data), data):
            msg = F64Array(Layout([], 0), row)
            assert raw == bytes(TYPESTORE.serialize_cdr(msg, PRESSURE_TYPE))
    for t_ns in (0, 1, 1_700_000_000_123_456_789, 2**31 * 10**9 - 1):
        expect = Clock(Time(*divmod(t_ns, 10**9)))
        assert encode_clock(t_ns) == bytes(TYPESTORE.serialize_cdr(expect, CLOCK_TYPE))
    with pytest.raises(ValueError, match='int32'):
        encode_imus([2.0**31], np.zeros((1, 4)), np.zeros((1, 3)), np.zeros((1, 3)), 'x')
    with pytest.raises(ValueError, match='quat'):
        encode_imus([1.0], np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)), 'x')


def test_encoders_and_decoders_agree_with_rclpy() -> None:
    """The nodes' messages: rclpy reads what the codec encodes, the codec reads what rclpy
    serializes (rclpy leaves its padding bytes unset: bytes are compared through the messages)."""
    t = 1_700_000_012.123456789
    sec, nsec = divmod(int(s_to_ns(t)), 10**9)
    values = (0.1, -0.2, 0.3, 0.9, 0.01, -0.02, 0.03, 0.5, 0.1, 9.7)
    msg = RclpyImu()
    msg.header.frame_id = 'imu_boom'
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
    msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = values[0:4]
    msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = values[4:7]
    msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = values[7:10]
    (ours,) = encode_imus([t], [values[0:4]], [values[4:7]], [values[7:10]], 'imu_boom')
    assert deserialize_message(ours, RclpyImu) == msg
    assert decode_imu(serialize_message(msg), _refuse) == (sec, nsec, values)
    for data in ([1.0, 2.0, 3.0, 4.0, 5.0, 6.0], [], [7.5]):
        (ours,) = encode_pressures(np.array([data]).reshape(1, -1))
        assert list(deserialize_message(ours, RclpyF64Array).data) == data
        raw = serialize_message(RclpyF64Array(data=data))
        # rclpy aligns even an empty data sequence (4 bytes more than rosbags allows)
        assert decode_pressure(raw, _refuse if data else _rclpy_pressures) == tuple(data)
    clock = RclpyClock()
    clock.clock.sec, clock.clock.nanosec = 1_700_000_042, 250_000_000
    assert deserialize_message(encode_clock(1_700_000_042_250_000_000), RclpyClock) == clock
    assert decode_clock(serialize_message(clock), _refuse) == (1_700_000_042, 250_000_000)


def _rclpy_pressures(raw: bytes) -> object:
    return deserialize_message(raw, RclpyF64Array)


def _refuse(raw: bytes) -> object:
    raise AssertionError('the fast layout should have taken this message')


def test_gather_reads_any_offset_as_struct_does() -> None:
    raw = bytes(np.random.default_rng(7).integers(0, 256, 97, dtype=np.uint8))
    buf = np.frombuffer(raw, dtype=np.uint8)
    pos = np.array([0, 1, 3, 5, 6, 7, 8, 17, 60], dtype=np.int64)
    items = np.array([0, 2, 3], dtype=np.int64)
    for dtype, fmt in (('<f8', '<d'), ('<u4', '<I'), ('<u2', '<H'), ('<i8', '<q')):
        size = np.dtype(dtype).itemsize
        expect = [[struct.unpack_from(fmt, raw, int(p) + int(k) * size)[0] for k in items]
                  for p in pos]
        np.testing.assert_array_equal(codec.gather(buf, pos, dtype, items), expect)
        np.testing.assert_array_equal(codec.gather(buf, pos, dtype),
                                      [struct.unpack_from(fmt, raw, int(p))[0] for p in pos])
    assert codec.gather(buf[:0], pos[:0], '<f8', items).shape == (0, 3)


def test_clock_outside_the_layout_goes_to_the_deserializer() -> None:
    big = bytes(TYPESTORE.serialize_cdr(Clock(Time(7, 8)), CLOCK_TYPE, little_endian=False))
    assert decode_clock(big, rosbags_deserializer(CLOCK_TYPE)) == (7, 8)
    with pytest.raises(Undecodable):
        decode_clock(encode_clock(5)[:-1], rosbags_deserializer(CLOCK_TYPE))


def test_the_layouts_are_those_of_the_jazzy_definitions() -> None:
    for msgtype, digest in JAZZY_HASHES.items():
        assert TYPESTORE.hash_rihs01(msgtype) == digest
