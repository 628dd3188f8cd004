"""Contract bags: write -> read back exactly (mcap, sqlite3), other tools read them, bad input is handled.

Every check compares against an independent reference: the synthetic input,
rosbags' own reader and deserializer, or the `mcap` package.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosReliability
from rosbags.rosbag2 import Reader
from rosbags.typesys.store import Typestore

from excavator_payload import bags
from excavator_payload.bags import (
    IMU_TYPE, PRESSURE_TYPE, TYPESTORE, BagError, BagWriter, ImuStream, PressureStream, Topics,
    encode_imus, encode_pressures, ns_to_s, read_bag, s_to_ns, write_bag,
)

NAMES = ('cabin', 'boom', 'stick', 'bucket')
T = TYPESTORE.types
Imu, Header, Time = T['sensor_msgs/msg/Imu'], T['std_msgs/msg/Header'], T['builtin_interfaces/msg/Time']
Quaternion, Vector3 = T['geometry_msgs/msg/Quaternion'], T['geometry_msgs/msg/Vector3']
F64Array, Layout, Dim = T['std_msgs/msg/Float64MultiArray'], T['std_msgs/msg/MultiArrayLayout'], T['std_msgs/msg/MultiArrayDimension']
String = T['std_msgs/msg/String']


def make_streams(seed: int = 0, duration: float = 3.0, t0: float = 1_700_000_123.25) -> tuple[dict[str, ImuStream], PressureStream]:
    """Four IMUs at jittered 200 Hz (log time 1-4 ms after the stamp) and pressures on their own phase."""
    rng = np.random.default_rng(seed)
    imus = {}
    for k, name in enumerate(NAMES):
        n = int(duration * 200)
        stamp = t0 + 0.0007 * k + np.arange(n) * 0.005 + rng.normal(0.0, 2e-4, n)
        stamp.sort()
        log = stamp + rng.uniform(0.001, 0.004, n)
        log.sort()
        q = rng.normal(size=(n, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        imus[name] = ImuStream(log, stamp, q, rng.normal(0.0, 0.3, (n, 3)), rng.normal(0.0, 2.0, (n, 3)) + [0.0, 0.0, 9.81])
    n = int(duration * 200) - 1
    t_p = t0 + 0.0031 + np.arange(n) * 0.005 + rng.uniform(0.0, 3e-4, n)
    pressures = PressureStream(t_p, rng.normal(12e6, 3e5, (n, 6)))
    return imus, pressures


@pytest.fixture(scope='module')
def streams() -> tuple[dict[str, ImuStream], PressureStream]:
    return make_streams()


def assert_same_data(a: bags.BagData, b: bags.BagData) -> None:
    """Bit-identical streams, bad counts and times."""
    for name in NAMES:
        for field in ('t_log', 't_stamp', 'quat', 'gyro', 'accel'):
            x, y = getattr(a.imus[name], field), getattr(b.imus[name], field)
            assert x.shape == y.shape and x.tobytes() == y.tobytes(), (name, field)
    assert a.pressures.t_log.tobytes() == b.pressures.t_log.tobytes()
    assert a.pressures.data.tobytes() == b.pressures.data.tobytes()
    assert a.bad == b.bad
    assert (a.start, a.end) == (b.start, b.end)


def assert_matches_input(data: bags.BagData, imus: dict[str, ImuStream], pressures: PressureStream) -> None:
    for name in NAMES:
        for field in ('t_log', 't_stamp', 'quat', 'gyro', 'accel'):
            np.testing.assert_array_equal(getattr(data.imus[name], field), getattr(imus[name], field), err_msg=f'{name}.{field}')
    np.testing.assert_array_equal(data.pressures.t_log, pressures.t_log)
    np.testing.assert_array_equal(data.pressures.data, pressures.data)


# --------------------------------------------------------------------------- time conversion


def test_seconds_nanoseconds_conversion() -> None:
    rng = np.random.default_rng(3)
    epoch = np.concatenate([1.7e9 + rng.uniform(0, 1e5, 2000), [2.0**23, 1.7e9]])
    assert np.array_equal(ns_to_s(s_to_ns(epoch)), epoch)  # epoch times come back bit-exact
    small = np.concatenate([rng.uniform(0, 100, 2000), [0.0, 1.0, 0.999999999, 0.9999999996]])
    ns = s_to_ns(small)
    assert np.all(np.abs(ns - small * 1e9) <= 0.5 + 1e-6)  # rounded to the nearest ns
    assert np.array_equal(s_to_ns(ns_to_s(ns)), ns)  # and that is stable
    assert s_to_ns([1_700_000_000.0])[0] == 1_700_000_000 * 10**9
    assert ns_to_s([1_500_000_001])[0] == 1.500000001


# --------------------------------------------------------------------------- round trips


@pytest.mark.parametrize('storage,compress', [('mcap', True), ('mcap', False), ('sqlite3', False)])
def test_write_read_round_trip_is_exact(tmp_path: Path, streams, storage: str, compress: bool) -> None:
    imus, pressures = streams
    path = write_bag(tmp_path / 'bag', imus, pressures, storage=storage, compress=compress)
    fractions: list[float] = []
    data = read_bag(path, progress=fractions.append)
    assert_matches_input(data, imus, pressures)
    assert data.bad == {}
    all_log = np.concatenate([s.t_log for s in imus.values()] + [pressures.t_log])
    assert data.start == all_log.min() and data.end == all_log.max()
    assert fractions[0] == 0.0 and fractions[-1] == 1.0 and fractions == sorted(fractions)
    assert_same_data(read_bag(path, engine='rosbags'), data)


def test_bag_as_jazzy_records_it(tmp_path: Path, streams) -> None:
    imus, pressures = streams
    path = write_bag(tmp_path / 'bag', imus, pressures)
    meta = (path / 'metadata.yaml').read_text()
    assert 'version: 9' in meta and 'storage_identifier: mcap' in meta
    with Reader(path) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert set(conns) == {t for _, t, _ in Topics().streams()}
        for _, topic, msgtype in Topics().streams():
            assert conns[topic].msgtype == msgtype
            assert conns[topic].digest == TYPESTORE.hash_rihs01(msgtype)
            (qos,) = conns[topic].ext.offered_qos_profiles
            assert qos.reliability == QosReliability.BEST_EFFORT
        stamps = [t for _, t, _ in reader.messages()]
        assert stamps == sorted(stamps)  # messages in log-time order


def test_other_tools_read_our_mcap(tmp_path: Path, streams) -> None:
    from mcap.reader import make_reader

    imus, pressures = streams
    path = write_bag(tmp_path / 'bag', imus, pressures)
    with open(path / 'bag.mcap', 'rb') as f:
        reader = make_reader(f)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        assert summary is not None
        channels = {c.topic: c for c in summary.channels.values()}
        assert set(channels) == {t for _, t, _ in Topics().streams()}
        for _, topic, msgtype in Topics().streams():
            assert channels[topic].message_encoding == 'cdr'
            schema = summary.schemas[channels[topic].schema_id]
            assert schema.name == msgtype and schema.encoding == 'ros2msg'
        assert {c.compression for c in summary.chunk_indexes} == {'zstd'}
        counts: dict[str, int] = {}
        first: dict[str, bytes] = {}
        for _, channel, message in reader.iter_messages(log_time_order=True):
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            first.setdefault(channel.topic, message.data)
    topics = Topics()
    assert counts == {**{topics.imu(n): len(imus[n]) for n in NAMES}, topics.pressures: len(pressures)}
    msg = TYPESTORE.deserialize_cdr(first[topics.cabin], IMU_TYPE)
    assert msg.header.frame_id == 'imu_cabin'
    assert (msg.orientation.x, msg.orientation.w) == (imus['cabin'].quat[0, 0], imus['cabin'].quat[0, 3])


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_writing_is_deterministic(tmp_path: Path, streams, storage: str) -> None:
    imus, pressures = streams
    a = write_bag(tmp_path / 'a' / 'bag', imus, pressures, storage=storage)  # same name: the storage
    b = write_bag(tmp_path / 'b' / 'bag', imus, pressures, storage=storage)  # embeds its file name
    files = sorted(p.name for p in a.iterdir())
    assert files == sorted(p.name for p in b.iterdir()) and len(files) == 2
    for name in files:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def test_encoders_match_rosbags_serializer(streams) -> None:
    imus, pressures = streams
    for name in NAMES:
        s = imus[name]
        raws = encode_imus(s.t_stamp, s.quat, s.gyro, s.accel, f'imu_{name}')
        ns = s_to_ns(s.t_stamp)
        for i in range(0, len(s), 37):
            msg = Imu(
                Header(Time(int(ns[i] // 10**9), int(ns[i] % 10**9)), f'imu_{name}'),
                Quaternion(*s.quat[i]), np.zeros(9), Vector3(*s.gyro[i]), np.zeros(9), Vector3(*s.accel[i]), np.zeros(9),
            )
            assert raws[i] == bytes(TYPESTORE.serialize_cdr(msg, IMU_TYPE))
    for k in (6, 5, 0, 1):
        data = pressures.data[:10, :k]
        for raw, row in zip(encode_pressures(data), data):
            assert raw == bytes(TYPESTORE.serialize_cdr(F64Array(Layout([], 0), row), PRESSURE_TYPE))


def test_writer_keeps_log_time_order(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match='before the previous'):
        with BagWriter(tmp_path / 'w') as w:
            w.write_pressure(10.0, np.ones(6))
            w.write_pressure(9.0, np.ones(6))
    assert not (tmp_path / 'w').exists()  # the partial bag is removed
    with BagWriter(tmp_path / 'ok', storage='sqlite3') as w:
        for name in NAMES:
            w.write_imu(name, 1.0, 0.99, [0, 0, 0, 1], [0.1, 0.2, 0.3], [0, 0, 9.8])
        w.write_pressure(1.5, np.arange(6.0))
    data = read_bag(tmp_path / 'ok')
    assert data.imus['stick'].t_stamp.tolist() == [0.99] and data.pressures.data.tolist() == [list(range(6))]
    with pytest.raises(BagError, match='exists'):
        BagWriter(tmp_path / 'ok')


# --------------------------------------------------------------------------- the fast path equals rosbags


def _imu_msg(stamp: tuple[int, int], frame_id: str, vals: np.ndarray) -> object:
    return Imu(Header(Time(*stamp), frame_id), Quaternion(*vals[0:4]), np.arange(9.0),
               Vector3(*vals[4:7]), -np.arange(9.0), Vector3(*vals[7:10]), np.ones(9))


def quirky_messages(rng: np.random.Generator, t0: float) -> list[tuple[str, str, float, bytes]]:
    """Messages on the contract topics that exercise every branch of the fast decoder."""
    topics = Topics()
    out: list[tuple[str, str, float, bytes]] = []
    t = t0
    for k in range(40):  # frame_ids of every length mod 8, both endiannesses, trailing padding
        name = NAMES[k % 4]
        msg = _imu_msg((1_700_000_000 + k, 1000 * k), 'f' * (k % 11), rng.normal(size=10))
        raw = bytes(TYPESTORE.serialize_cdr(msg, IMU_TYPE, little_endian=(k % 3 != 0)))
        raw += b'\0' * (k % 4)
        t += 0.0011
        out.append((topics.imu(name), IMU_TYPE, t, raw))
    for k in range(30):  # filled layouts with odd labels, other lengths, NaN, padding, big-endian
        dims = [Dim('x' * ((k + j) % 7), 6, 6) for j in range(k % 3)]
        n = 6 if k % 5 else (k % 4) * 3
        values = rng.normal(1e5, 1e3, n)
        if k % 7 == 3 and n:
            values[k % n] = np.nan
        raw = bytes(TYPESTORE.serialize_cdr(F64Array(Layout(dims, k % 4), values), PRESSURE_TYPE, little_endian=(k % 4 != 1)))
        raw += b'\0' * (k % 3)
        t += 0.0013
        out.append((topics.pressures, PRESSURE_TYPE, t, raw))
    good = bytes(TYPESTORE.serialize_cdr(_imu_msg((5, 6), 'abc', np.ones(10)), IMU_TYPE))
    good_p = bytes(TYPESTORE.serialize_cdr(F64Array(Layout([], 0), np.ones(6)), PRESSURE_TYPE))
    broken = [
        (topics.boom, IMU_TYPE, good[:-9]),  # truncated
        (topics.boom, IMU_TYPE, good + b'\0' * 4),  # more padding than CDR allows
        (topics.stick, IMU_TYPE, b'\x00\x02\x00\x00' + good[4:]),  # unknown encapsulation
        (topics.stick, IMU_TYPE, good[:12] + b'\x00\x00\x00\x00' + good[16:]),  # frame_id length 0
        (topics.stick, IMU_TYPE, good[:19] + b'x' + good[20:]),  # frame_id without its NUL
        (topics.pressures, PRESSURE_TYPE, good_p[:-1]),
        (topics.pressures, PRESSURE_TYPE, good_p[:4] + b'\x05\x00\x00\x00' + good_p[8:]),  # dims that do not fit
        (topics.pressures, PRESSURE_TYPE, b''),
    ]
    for topic, msgtype, raw in broken:
        t += 0.0017
        out.append((topic, msgtype, t, raw))
    return out


def _rosbags_accepts(raw: bytes, msgtype: str) -> bool:
    try:
        TYPESTORE.deserialize_cdr(raw, msgtype)
    except Exception:  # noqa: BLE001
        return False
    return True


def test_fast_decoder_equals_rosbags_on_every_message() -> None:
    rng = np.random.default_rng(7)
    extra = quirky_messages(rng, 100.0)
    for msgtype, decode in ((IMU_TYPE, bags._decode_imu), (PRESSURE_TYPE, bags._decode_pressure)):
        raws = [raw for _, typ, _, raw in extra if typ == msgtype]
        batch = bags._Batch.from_messages(list(range(len(raws))), raws)
        deser = lambda raw, typ=msgtype: TYPESTORE.deserialize_cdr(raw, typ)  # noqa: E731
        fast, slow = decode(batch, deser, True), decode(batch, deser, False)
        assert fast.undecodable == slow.undecodable > 0
        # numpy decodes every little-endian message rosbags accepts; only the others go to rosbags
        unusual = sum(1 for raw in raws if raw[:2] != b'\x00\x01' or not _rosbags_accepts(raw, msgtype))
        assert fast.fallback == unusual and slow.fallback == len(raws)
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
                assert (fast.sec[kept], fast.nsec[kept]) == (msg.header.stamp.sec, msg.header.stamp.nanosec)
            else:
                assert fast.count[kept] == len(msg.data)
                if len(msg.data) == 6:
                    np.testing.assert_array_equal(fast.values[kept], msg.data)
            kept += 1
        assert kept == len(fast.log_ns)


@pytest.mark.parametrize('storage,compress', [('mcap', True), ('mcap', False), ('sqlite3', False)])
def test_fast_reader_equals_rosbags_reader(tmp_path: Path, streams, storage: str, compress: bool) -> None:
    imus, pressures = streams
    extra = quirky_messages(np.random.default_rng(8), float(pressures.t_log[0]) + 0.0001)
    path = write_bag(tmp_path / 'bag', imus, pressures, storage=storage, extra=extra, compress=compress)
    fast, slow = read_bag(path), read_bag(path, engine='rosbags')
    assert_same_data(fast, slow)
    assert fast.bad['pressures.length'] > 0 and fast.bad['pressures.nonfinite'] > 0
    assert sum(v for k, v in fast.bad.items() if k.endswith('undecodable')) == 8
    assert len(fast.imus['cabin']) == len(imus['cabin']) + 10


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_fast_path_does_not_iterate_with_rosbags(tmp_path: Path, streams, storage: str, monkeypatch) -> None:
    imus, pressures = streams
    path = write_bag(tmp_path / 'bag', imus, pressures, storage=storage)

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError('per-message rosbags path used')

    monkeypatch.setattr(AnyReader, 'messages', refuse)
    monkeypatch.setattr(Typestore, 'deserialize_cdr', refuse)
    assert_matches_input(read_bag(path), imus, pressures)


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_storage_out_of_log_order_is_sorted(tmp_path: Path, streams, storage: str) -> None:
    """A recorder may store messages out of log-time order; streams come back sorted, as rosbags sorts them."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    imus, pressures = streams
    topics = Topics()
    msgs = [(int(ns), topics.pressures, PRESSURE_TYPE, raw)
            for ns, raw in zip(s_to_ns(pressures.t_log), encode_pressures(pressures.data))]
    for name in NAMES:
        s = imus[name]
        msgs += [(int(ns), topics.imu(name), IMU_TYPE, raw)
                 for ns, raw in zip(s_to_ns(s.t_log), encode_imus(s.t_stamp, s.quat, s.gyro, s.accel, 'x'))]
    order = np.random.default_rng(5).permutation(len(msgs))
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    with Writer(tmp_path / 'bag', version=9, storage_plugin=plugin) as w:
        conns = {t: w.add_connection(t, m, typestore=TYPESTORE) for _, t, m, _ in msgs[:1] + msgs[-1:]}
        for _, t, m, _ in msgs:
            conns.setdefault(t, None) or conns.__setitem__(t, w.add_connection(t, m, typestore=TYPESTORE))
        for k in order:
            ns, t, _, raw = msgs[k]
            w.write(conns[t], ns, raw)
    data = read_bag(tmp_path / 'bag')
    assert_matches_input(data, imus, pressures)
    assert_same_data(data, read_bag(tmp_path / 'bag', engine='rosbags'))


def test_bare_storage_file_and_split_bags(tmp_path: Path, streams) -> None:
    imus, pressures = streams
    path = write_bag(tmp_path / 'bag', imus, pressures)
    assert_matches_input(read_bag(path / 'bag.mcap'), imus, pressures)
    path = write_bag(tmp_path / 'sq', imus, pressures, storage='sqlite3')
    assert_matches_input(read_bag(path / 'sq.db3'), imus, pressures)


def write_with_mcap_package(path: Path, imus: dict[str, ImuStream], pressures: PressureStream, **options: object) -> Path:
    """A bare ros2-profile .mcap as another tool (the `mcap` package) writes it, with its own options."""
    from mcap.writer import Writer

    topics = Topics()
    with open(path, 'wb') as f:
        writer = Writer(f, chunk_size=100_000, **options)  # type: ignore[arg-type]
        writer.start(profile='ros2', library='another-simulator')
        schema = {t: writer.register_schema(t, 'ros2msg', TYPESTORE.generate_msgdef(t, ros_version=2)[0].encode())
                  for t in (IMU_TYPE, PRESSURE_TYPE)}
        msgs = []
        for name in NAMES:
            s = imus[name]
            cid = writer.register_channel(topics.imu(name), 'cdr', schema[IMU_TYPE])
            msgs += [(int(ns), cid, raw) for ns, raw in zip(s_to_ns(s.t_log), encode_imus(s.t_stamp, s.quat, s.gyro, s.accel, 'imu'))]
        cid = writer.register_channel(topics.pressures, 'cdr', schema[PRESSURE_TYPE])
        msgs += [(int(ns), cid, raw) for ns, raw in zip(s_to_ns(pressures.t_log), encode_pressures(pressures.data))]
        for ns, cid, raw in sorted(msgs, key=lambda m: m[0]):
            writer.add_message(cid, ns, raw, ns)
        writer.finish()
    return path


def test_bags_of_other_writers(tmp_path: Path, streams, monkeypatch) -> None:
    from mcap.writer import CompressionType, IndexType

    imus, pressures = streams
    lz4 = write_with_mcap_package(tmp_path / 'lz4.mcap', imus, pressures, compression=CompressionType.LZ4)
    no_msg_index = write_with_mcap_package(tmp_path / 'chunks.mcap', imus, pressures, index_types=IndexType.CHUNK)
    unindexed = write_with_mcap_package(tmp_path / 'plain.mcap', imus, pressures, use_chunking=False, index_types=IndexType.NONE)
    slow = read_bag(unindexed)  # no summary to work from: rosbags reads it
    assert_matches_input(slow, imus, pressures)
    # rosbags reads nothing from chunks without message indexes; that must not pass silently
    with pytest.raises(BagError, match='none of its messages could be read'):
        read_bag(no_msg_index, engine='rosbags')

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError('per-message rosbags path used')

    monkeypatch.setattr(AnyReader, 'messages', refuse)
    monkeypatch.setattr(Typestore, 'deserialize_cdr', refuse)
    for path in (lz4, no_msg_index):  # CRC-checked lz4 chunks; chunks walked record by record
        assert_same_data(read_bag(path), slow)


def test_chunk_checksum_is_verified(tmp_path: Path, streams) -> None:
    from mcap.writer import CompressionType

    imus, pressures = streams
    path = write_with_mcap_package(tmp_path / 'crc.mcap', imus, pressures, compression=CompressionType.NONE)
    raw = bytearray(path.read_bytes())
    k = raw.index(encode_pressures(pressures.data[5:6])[0])  # inside an uncompressed chunk
    raw[k + 30] ^= 0x40
    path.write_bytes(bytes(raw))
    with pytest.raises(BagError, match='checksum'):
        read_bag(path)


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_extra_topics_are_ignored(tmp_path: Path, streams, storage: str) -> None:
    imus, pressures = streams
    t = float(pressures.t_log[3])
    extra = [
        ('/rosout_text', 'std_msgs/msg/String', t, String('hello')),
        ('/other/imu', IMU_TYPE, t + 0.001, _imu_msg((1, 2), 'x', np.zeros(10))),
        ('/other/pressures', PRESSURE_TYPE, t + 0.002, F64Array(Layout([], 0), np.ones(3))),
    ]
    data = read_bag(write_bag(tmp_path / 'bag', imus, pressures, storage=storage, extra=extra))
    assert_matches_input(data, imus, pressures)
    assert data.bad == {}


def test_missing_topic_is_named(tmp_path: Path, streams) -> None:
    imus, pressures = streams
    path = write_bag(tmp_path / 'bag', imus, pressures, topics=Topics(bucket='/rocker/imu'))
    with pytest.raises(BagError, match='missing topic /excavator/imu/bucket') as err:
        read_bag(path)
    assert str(path) in str(err.value) and '\n' not in str(err.value)
    assert_matches_input(read_bag(path, Topics(bucket='/rocker/imu')), imus, pressures)


def test_wrong_type_is_named(tmp_path: Path, streams) -> None:
    imus, pressures = streams
    extra = [(Topics().pressures, 'std_msgs/msg/String', float(pressures.t_log[0]), String('1,2,3,4,5,6'))]
    path = write_bag(tmp_path / 'bag', imus, pressures, topics=Topics(pressures='/p'), extra=extra)
    with pytest.raises(BagError, match='/excavator/hydraulics/pressures has type std_msgs/msg/String, expected std_msgs/msg/Float64MultiArray'):
        read_bag(path)


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_bad_messages_are_counted_and_skipped(tmp_path: Path, streams, storage: str) -> None:
    imus, pressures = streams
    topics = Topics()
    t = float(pressures.t_log[10])
    nan_imu = encode_imus([t], [[np.nan, 0, 0, 1]], [[0, 0, 0]], [[0, 0, 9.8]], 'imu_boom')[0]
    inf_imu = encode_imus([t], [[0, 0, 0, 1]], [[0, np.inf, 0]], [[0, 0, 9.8]], 'imu_boom')[0]
    extra = [
        (topics.pressures, PRESSURE_TYPE, t + 1e-4, encode_pressures(np.ones((1, 5)))[0]),
        (topics.pressures, PRESSURE_TYPE, t + 2e-4, encode_pressures(np.ones((1, 7)))[0]),
        (topics.pressures, PRESSURE_TYPE, t + 3e-4, encode_pressures([[1, 2, np.nan, 4, 5, 6]])[0]),
        (topics.pressures, PRESSURE_TYPE, t + 4e-4, encode_pressures([[1, 2, 3, 4, 5, -np.inf]])[0]),
        (topics.pressures, PRESSURE_TYPE, t + 5e-4, encode_pressures(np.ones((1, 0)))[0]),
        (topics.boom, IMU_TYPE, t + 6e-4, nan_imu),
        (topics.boom, IMU_TYPE, t + 7e-4, inf_imu),
    ]
    data = read_bag(write_bag(tmp_path / 'bag', imus, pressures, storage=storage, extra=extra))
    assert data.bad == {'pressures.length': 3, 'pressures.nonfinite': 2, 'boom.nonfinite': 2}
    assert_matches_input(data, imus, pressures)


def test_nonexistent_path(tmp_path: Path) -> None:
    with pytest.raises(BagError, match='no such file') as err:
        read_bag(tmp_path / 'nope')
    assert str(tmp_path / 'nope') in str(err.value)


def _damaged(tmp_path: Path, streams) -> list[tuple[str, Path]]:
    """(what, path) of bags damaged in different ways."""
    imus, pressures = streams
    good = write_bag(tmp_path / 'good', imus, pressures)
    good_sq = write_bag(tmp_path / 'good_sq', imus, pressures, storage='sqlite3')
    raw = (good / 'good.mcap').read_bytes()
    cases: list[tuple[str, Path]] = []

    def variant(what: str, content: bytes, base: Path = good, name: str = 'good.mcap') -> None:
        d = tmp_path / what.replace(' ', '_')
        shutil.copytree(base, d)
        (d / name).write_bytes(content)
        cases.append((what, d))

    for cut in (len(raw) // 2, len(raw) - 10, 100, 0):
        variant(f'truncated at {cut}', raw[:cut])
    summary = int.from_bytes(raw[-37 + 9:-37 + 17], 'little')
    variant('garbage summary', raw[:summary] + bytes(range(256)) * 2 + raw[summary + 512:])
    variant('bad magic', b'\x89MCAX0\r\n' + raw[8:])
    first_chunk = raw.index(b'\x06', 8 + 9 + int.from_bytes(raw[9:17], 'little'))
    variant('chunk damaged', raw[:first_chunk + 60] + b'\xff' * 64 + raw[first_chunk + 124:])
    sq = (good_sq / 'good_sq.db3').read_bytes()
    variant('sqlite truncated', sq[:len(sq) // 3], good_sq, 'good_sq.db3')
    variant('sqlite header', b'\0' * 100 + sq[100:], good_sq, 'good_sq.db3')
    variant('metadata garbage', b'rosbag2_bagfile_information: [1, 2', good, 'metadata.yaml')
    no_meta = tmp_path / 'no_metadata'
    shutil.copytree(good, no_meta)
    (no_meta / 'metadata.yaml').unlink()
    cases.append(('no metadata', no_meta))
    text = tmp_path / 'notes.txt'
    text.write_text('not a bag')
    cases.append(('text file', text))
    empty = tmp_path / 'empty.mcap'
    empty.write_bytes(b'')
    cases.append(('empty mcap', empty))
    return cases


def test_damaged_bags_raise_one_line_bag_error(tmp_path: Path, streams) -> None:
    for what, path in _damaged(tmp_path, streams):
        with pytest.raises(BagError) as err:
            read_bag(path)
        message = str(err.value)
        assert message.startswith(str(path)) and '\n' not in message, (what, message)
