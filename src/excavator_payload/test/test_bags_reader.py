"""bags.reader: bags read back exactly and bit-identical to rosbags' own deserialization, in every
form rosbag2 writes them (mcap or sqlite3, other topics, service events, compressed chunks, files
or messages, split over several files); other topics' definitions are never parsed; bad input is
one line.

Every check compares against an independent reference: the synthetic input,
rosbags' own reader and deserializer, or the `mcap` package.
"""
from __future__ import annotations

import json
import shutil
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import CompressionFormat, CompressionMode, Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore
from ruamel.yaml import YAML
from std_srvs.srv import Trigger
from test_bags_codec import BROKEN, imu_msg, quirky_messages
from test_bags_streams import NAMES, assert_matches_input, assert_same_data, make_streams

from excavator_payload import cli
from excavator_payload.bags import (SENSOR_QOS, TYPESTORE, BagData, BagError, ImuStream,
                                    PressureStream, Topics, encode_imus, encode_pressures,
                                    read_bag, s_to_ns, write_bag)
from excavator_payload.bags import reader as bag_reader
from excavator_payload.topics import IMU_TYPE, PRESSURE_TYPE

T = TYPESTORE.types
String, Log = T['std_msgs/msg/String'], T['rcl_interfaces/msg/Log']
Time = T['builtin_interfaces/msg/Time']
F64Array, Layout = T['std_msgs/msg/Float64MultiArray'], T['std_msgs/msg/MultiArrayLayout']
ROOT = Path(__file__).resolve().parents[1]
MACHINE = ROOT / 'config' / 'machine.yaml'
CYCLES = ROOT / 'bags' / 'cycles'

SERVICE_TOPIC = '/excavator/payload/reset_truck/_service_event'
SERVICE_TYPE = 'std_srvs/srv/Trigger_Event'
SERVICE_DEFINITION = ('---\nbool success   # indicate successful run of triggered service\n'
                      'string message # informational, e.g. for error messages\n')
"""A service's events as rosbag2 (Jazzy) stores their definition: the .srv text, which rosbags
cannot parse."""
SERVICE_HASH = 'RIHS01_ec4a1d26b0575e61906890342aba9523a2360e9845857c5590fa6e23bc39e1c2'
"""std_srvs/srv/Trigger_Event's type hash (std_srvs' generated trigger__description.c, Jazzy)."""

Message = tuple[int, str, str, bytes]
"""(log time [ns], topic, message type, CDR bytes)"""


@pytest.fixture(scope='module')
def streams() -> tuple[dict[str, ImuStream], PressureStream]:
    return make_streams()


# ------------------------------------------------------------------- bags as rosbag2 writes them


def contract_messages(imus: dict[str, ImuStream], pressures: PressureStream,
                      topics: Topics = Topics()) -> list[Message]:
    out: list[Message] = []
    for name in NAMES:
        s = imus[name]
        raws = encode_imus(s.t_stamp, s.quat, s.gyro, s.accel, f'imu_{name}')
        topic = topics.imu(name)
        out += [(int(ns), topic, IMU_TYPE, raw) for ns, raw in zip(s_to_ns(s.t_log), raws)]
    raws = encode_pressures(pressures.data)
    times = s_to_ns(pressures.t_log)
    out += [(int(ns), topics.pressures, PRESSURE_TYPE, raw) for ns, raw in zip(times, raws)]
    return out


def other_messages(t0_ns: int, span_ns: int, events: bool = True) -> list[Message]:
    """What else a `ros2 bag record -a` on the machine holds: /rosout, a chatter, the reset
    service's events."""
    out: list[Message] = []
    for k in range(40):
        t = t0_ns + k * span_ns // 40
        log = Log(Time(*divmod(t, 10**9)), 20, 'payload_estimator', f'lift {k}', 'x.py', 'f', k)
        for dt, topic, msgtype, msg in ((7, '/rosout', 'rcl_interfaces/msg/Log', log),
                                        (11, '/chatter', 'std_msgs/msg/String', String(f'x{k}'))):
            out.append((t + dt, topic, msgtype, bytes(TYPESTORE.serialize_cdr(msg, msgtype))))
    if events:
        for k in range(6):
            event = Trigger.Event()
            event.info.event_type, event.info.sequence_number = k % 4, k // 2
            if k % 4 == 3:
                event.response = [Trigger.Response(success=True, message='new truck')]
            t = t0_ns + (k + 1) * span_ns // 8 + 3
            out.append((t, SERVICE_TOPIC, SERVICE_TYPE, serialize_message(event)))
    return out


def _metadata(path: Path) -> dict:
    return YAML(typ='safe').load((path / 'metadata.yaml').read_text())


def rosbag2_bag(path: Path, messages: Sequence[Message], *, storage: str = 'mcap',
                compression: str = 'none', split: int = 1) -> Path:
    """A bag as `ros2 bag record` writes one, by rosbags' Writer: every topic in every storage
    file, the messages in log-time order over `split` files (metadata.yaml lists them all), zstd
    compression of the chunks, files or messages."""
    ordered = sorted(messages, key=lambda m: m[0])
    topics = list(dict.fromkeys((topic, msgtype) for _, topic, msgtype, _ in ordered))
    parts = [list(p) for p in np.array_split(np.arange(len(ordered)), split)]
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    path.mkdir(parents=True)
    metas = []
    for k, part in enumerate(parts):
        tmp = path.parent / f'{path.name}.parts' / f'{path.name}_{k}'
        writer = Writer(tmp, version=9, storage_plugin=plugin)
        if compression != 'none':
            mode = {'chunk': CompressionMode.STORAGE, 'file': CompressionMode.FILE,
                    'message': CompressionMode.MESSAGE}[compression]
            writer.set_compression(mode, CompressionFormat.ZSTD)
        with writer:
            conns = {}
            for topic, msgtype in topics:
                if msgtype == SERVICE_TYPE:
                    conns[topic] = writer.add_connection(topic, msgtype, msgdef=SERVICE_DEFINITION,
                                                         rihs01=SERVICE_HASH)
                else:
                    qos = [SENSOR_QOS] if msgtype in (IMU_TYPE, PRESSURE_TYPE) else []
                    conns[topic] = writer.add_connection(topic, msgtype, typestore=TYPESTORE,
                                                         offered_qos_profiles=qos)
            for i in part:
                t, topic, _, raw = ordered[i]
                writer.write(conns[topic], t, raw)
        metas.append(_metadata(tmp)['rosbag2_bagfile_information'])
        for f in tmp.iterdir():
            if f.name != 'metadata.yaml':
                f.rename(path / f.name)
    shutil.rmtree(path.parent / f'{path.name}.parts')
    meta = metas[0]
    if split > 1:
        starts = [m['starting_time']['nanoseconds_since_epoch'] for m in metas]
        start = min(starts)
        end = max(t + m['duration']['nanoseconds'] for t, m in zip(starts, metas))
        meta['starting_time']['nanoseconds_since_epoch'] = start
        meta['duration']['nanoseconds'] = end - start
        meta['message_count'] = sum(m['message_count'] for m in metas)
        meta['relative_file_paths'] = [f for m in metas for f in m['relative_file_paths']]
        meta['files'] = [f for m in metas for f in m['files']]
        for k, entry in enumerate(meta['topics_with_message_count']):
            counts = [m['topics_with_message_count'][k]['message_count'] for m in metas]
            entry['message_count'] = sum(counts)
    yaml = YAML(typ='safe')
    yaml.default_flow_style = False
    with (path / 'metadata.yaml').open('w') as f:
        yaml.dump({'rosbag2_bagfile_information': meta}, f)
    return path


# --------------------------------------------------------------------------- round trips


@pytest.mark.parametrize('storage,compression', [('mcap', 'chunk'), ('mcap', 'none'),
                                                 ('sqlite3', 'none'), ('mcap', 'file'),
                                                 ('sqlite3', 'message')])
def test_write_read_round_trip_is_exact(tmp_path: Path, streams, storage: str,
                                        compression: str) -> None:
    imus, pressures = streams
    path = write_bag(tmp_path / 'bag', imus, pressures, storage=storage, compression=compression)
    fractions: list[float] = []
    data = read_bag(path, progress=fractions.append)
    assert_matches_input(data, imus, pressures)
    assert data.bad == {}
    all_log = np.concatenate([s.t_log for s in imus.values()] + [pressures.t_log])
    assert data.start == all_log.min() and data.end == all_log.max()
    assert fractions[0] == 0.0 and fractions[-1] == 1.0 and len(fractions) > 2
    assert fractions == sorted(fractions)
    assert_same_data(read_bag(path, engine='rosbags'), data)


VARIANTS = [
    ('mcap', 'none', 1), ('mcap', 'chunk', 1), ('mcap', 'file', 1), ('mcap', 'message', 1),
    ('mcap', 'none', 2), ('mcap', 'chunk', 3), ('mcap', 'file', 2), ('mcap', 'message', 2),
    ('sqlite3', 'none', 1), ('sqlite3', 'file', 1), ('sqlite3', 'message', 1),
    ('sqlite3', 'none', 2), ('sqlite3', 'file', 2),
]


@pytest.mark.parametrize('storage,compression,split', VARIANTS)
def test_bags_as_rosbag2_writes_them_read_as_the_plain_bag(tmp_path: Path, streams, storage: str,
                                                            compression: str, split: int) -> None:
    """Other topics, services' events (with definitions rosbags cannot parse), compression of
    chunks, files or messages, several storage files: the very streams of the plain bag."""
    imus, pressures = streams
    plain = read_bag(write_bag(tmp_path / 'plain', imus, pressures))
    t0 = int(s_to_ns(pressures.t_log[0]))
    span = int(s_to_ns(pressures.t_log[-1])) - t0
    messages = contract_messages(imus, pressures) + other_messages(t0, span)
    path = rosbag2_bag(tmp_path / 'bag', messages, storage=storage, compression=compression,
                       split=split)
    meta = _metadata(path)['rosbag2_bagfile_information']
    assert len(meta['relative_file_paths']) == split == len(meta['files'])
    with Reader(path) as reader:  # rosbags sees the service events: they are there, and ignored
        assert reader.topics[SERVICE_TOPIC].msgcount == 6
        assert len(reader.connections) == 8
    data = read_bag(path)
    assert_same_data(data, plain)
    assert_same_data(read_bag(path, engine='rosbags'), plain)


def test_definitions_of_other_topics_are_never_parsed(tmp_path: Path, streams,
                                                       monkeypatch) -> None:
    imus, pressures = streams
    t0 = int(s_to_ns(pressures.t_log[0]))
    messages = contract_messages(imus, pressures) + other_messages(t0, 10**9)
    path = rosbag2_bag(tmp_path / 'bag', messages)

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError('a definition was parsed')

    monkeypatch.setattr('rosbags.typesys.get_types_from_msg', refuse)
    monkeypatch.setattr('rosbags.typesys.get_types_from_idl', refuse)
    monkeypatch.setattr(Typestore, 'register', refuse)
    assert_matches_input(read_bag(path), imus, pressures)
    # rosbags' AnyReader, which parses every definition, cannot open it at all
    monkeypatch.undo()
    from rosbags.highlevel import AnyReader
    with pytest.raises(Exception, match='Could not parse'):
        with AnyReader([path], default_typestore=TYPESTORE):
            pass


def _imu_with_quality() -> tuple[str, Typestore]:
    """An Imu definition other than Jazzy's (a field more) and a typestore that serializes it."""
    text = TYPESTORE.generate_msgdef(IMU_TYPE)[0]
    head, rest = text.split('=' * 80, 1)
    text = head.rstrip('\n') + '\nuint8 quality\n' + '=' * 80 + rest
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(text, IMU_TYPE))
    return text, store


@pytest.mark.parametrize('with_hash', [True, False])
def test_a_contract_type_defined_otherwise_is_read_by_its_own_definition(tmp_path: Path, streams,
                                                                         with_hash: bool) -> None:
    imus, pressures = streams
    text, store = _imu_with_quality()
    ours = store.types[IMU_TYPE]
    types = store.types
    header, stamp = types['std_msgs/msg/Header'], types['builtin_interfaces/msg/Time']
    quat, vec = types['geometry_msgs/msg/Quaternion'], types['geometry_msgs/msg/Vector3']
    path = tmp_path / 'bag'
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        digest = store.hash_rihs01(IMU_TYPE) if with_hash else ''
        conns = {name: writer.add_connection(Topics().imu(name), IMU_TYPE, msgdef=text,
                                             rihs01=digest or 'x')
                 for name in NAMES}
        pconn = writer.add_connection(Topics().pressures, PRESSURE_TYPE, typestore=TYPESTORE)
        messages = []
        for name in NAMES:
            s = imus[name]
            ns = s_to_ns(s.t_stamp)
            for i in range(len(s)):
                msg = ours(header(stamp(int(ns[i] // 10**9), int(ns[i] % 10**9)), f'imu_{name}'),
                           quat(*s.quat[i]), np.zeros(9), vec(*s.gyro[i]), np.zeros(9),
                           vec(*s.accel[i]), np.zeros(9), 7)
                raw = bytes(store.serialize_cdr(msg, IMU_TYPE))
                messages.append((int(s_to_ns(s.t_log[i])), conns[name], raw))
        raws = encode_pressures(pressures.data)
        messages += [(int(t), pconn, raw) for t, raw in zip(s_to_ns(pressures.t_log), raws)]
        for t, conn, raw in sorted(messages, key=lambda m: m[0]):
            writer.write(conn, t, raw)
    if not with_hash:  # as a recorder that stores no type hash (Humble): the definition decides
        meta = (path / 'metadata.yaml').read_text()
        meta = meta.replace('type_description_hash: x', 'type_description_hash: ""')
        (path / 'metadata.yaml').write_text(meta)
    data = read_bag(path)
    assert_matches_input(data, imus, pressures)
    assert_same_data(read_bag(path, engine='rosbags'), data)


def test_a_contract_type_defined_otherwise_without_its_definition(tmp_path: Path, streams) -> None:
    imus, pressures = streams
    path = write_bag(tmp_path / 'bag', imus, pressures, storage='sqlite3')
    meta = (path / 'metadata.yaml').read_text()
    meta = meta.replace(TYPESTORE.hash_rihs01(IMU_TYPE), 'RIHS01_' + '0' * 64)
    (path / 'metadata.yaml').write_text(meta)
    import sqlite3
    con = sqlite3.connect(path / 'bag.db3')
    con.execute("UPDATE message_definitions SET encoded_message_definition = ''")
    con.commit()
    con.close()
    with pytest.raises(BagError, match="definition of sensor_msgs/msg/Imu differs from ROS 2 "
                                       "Jazzy's and the bag does not hold it") as err:
        read_bag(path)
    assert str(err.value).startswith(str(path)) and '\n' not in str(err.value)


@pytest.mark.parametrize('storage,compression', [('mcap', 'chunk'), ('mcap', 'none'),
                                                 ('sqlite3', 'none')])
def test_numpy_reader_equals_rosbags_deserializer(tmp_path: Path, streams, storage: str,
                                                  compression: str) -> None:
    imus, pressures = streams
    extra = quirky_messages(np.random.default_rng(8), float(pressures.t_log[0]) + 0.0001)
    path = write_bag(tmp_path / 'bag', imus, pressures, storage=storage, extra=extra,
                     compression=compression)
    fast, slow = read_bag(path), read_bag(path, engine='rosbags')
    assert_same_data(fast, slow)
    assert fast.bad['pressures.length'] > 0 and fast.bad['pressures.nonfinite'] > 0
    assert sum(v for k, v in fast.bad.items() if k.endswith('undecodable')) == BROKEN
    assert len(fast.imus['cabin']) > len(imus['cabin']) + 10


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_numpy_reader_does_not_deserialize_each_message(tmp_path: Path, streams, storage: str,
                                                        monkeypatch) -> None:
    imus, pressures = streams
    path = write_bag(tmp_path / 'bag', imus, pressures, storage=storage)

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError('per-message deserialization used')

    monkeypatch.setattr(Typestore, 'deserialize_cdr', refuse)
    assert_matches_input(read_bag(path), imus, pressures)
    refused = read_bag(path, engine='rosbags')  # the reference does: every message is refused
    assert refused.bad == {**{f'{n}.undecodable': len(imus[n]) for n in NAMES},
                           'pressures.undecodable': len(pressures)}


def test_decodes_in_batches(tmp_path: Path, streams, monkeypatch) -> None:
    """Messages are decoded as read, a batch at a time: only decoded columns stay in memory."""
    imus, pressures = streams
    path = write_bag(tmp_path / 'bag', imus, pressures)
    monkeypatch.setattr(bag_reader, 'BATCH', 64)
    sizes: list[int] = []
    decode = bag_reader.codec.decode_imus

    def spy(msgs, *args):
        sizes.append(len(msgs))
        return decode(msgs, *args)

    monkeypatch.setattr(bag_reader.codec, 'decode_imus', spy)
    assert_matches_input(read_bag(path), imus, pressures)
    assert max(sizes) == 64 and sum(sizes) == sum(len(s) for s in imus.values())


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_storage_out_of_log_order_is_sorted(tmp_path: Path, streams, storage: str) -> None:
    """A recorder may store messages out of log-time order; streams come back sorted, as rosbags
    sorts them."""
    imus, pressures = streams
    msgs = contract_messages(imus, pressures)
    order = np.random.default_rng(5).permutation(len(msgs))
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    with Writer(tmp_path / 'bag', version=9, storage_plugin=plugin) as w:
        conns = {}
        for _, t, m, _ in (msgs[0], msgs[-1], *msgs):  # connections not in the order of the topics
            if t not in conns:
                conns[t] = w.add_connection(t, m, typestore=TYPESTORE)
        for k in order:
            ns, t, _, raw = msgs[k]
            w.write(conns[t], ns, raw)
    data = read_bag(tmp_path / 'bag')
    assert_matches_input(data, imus, pressures)
    assert_same_data(data, read_bag(tmp_path / 'bag', engine='rosbags'))


def test_bare_storage_files(tmp_path: Path, streams) -> None:
    imus, pressures = streams
    path = write_bag(tmp_path / 'bag', imus, pressures)
    assert_matches_input(read_bag(path / 'bag.mcap'), imus, pressures)
    path = write_bag(tmp_path / 'sq', imus, pressures, storage='sqlite3')
    assert_matches_input(read_bag(path / 'sq.db3'), imus, pressures)


def write_with_mcap_package(path: Path, imus: dict[str, ImuStream], pressures: PressureStream,
                            **options: object) -> Path:
    """A bare ros2-profile .mcap as another tool (the `mcap` package) writes it, with its own
    options."""
    from mcap.writer import Writer as McapWriter

    with open(path, 'wb') as f:
        writer = McapWriter(f, chunk_size=100_000, **options)  # type: ignore[arg-type]
        writer.start(profile='ros2', library='another-simulator')
        schema = {}
        for t in (IMU_TYPE, PRESSURE_TYPE):
            text = TYPESTORE.generate_msgdef(t, ros_version=2)[0]
            schema[t] = writer.register_schema(t, 'ros2msg', text.encode())
        channels: dict[str, int] = {}
        msgs = []
        for ns, topic, msgtype, raw in contract_messages(imus, pressures):
            if topic not in channels:
                channels[topic] = writer.register_channel(topic, 'cdr', schema[msgtype])
            msgs.append((ns, channels[topic], raw))
        for ns, cid, raw in sorted(msgs, key=lambda m: m[0]):
            writer.add_message(cid, ns, raw, ns)
        writer.finish()
    return path


def test_bags_of_other_writers(tmp_path: Path, streams, monkeypatch) -> None:
    from mcap.writer import CompressionType, IndexType

    imus, pressures = streams
    lz4 = write_with_mcap_package(tmp_path / 'lz4.mcap', imus, pressures,
                                  compression=CompressionType.LZ4)
    no_msg_index = write_with_mcap_package(tmp_path / 'chunks.mcap', imus, pressures,
                                           index_types=IndexType.CHUNK)
    unindexed = write_with_mcap_package(tmp_path / 'plain.mcap', imus, pressures,
                                        use_chunking=False, index_types=IndexType.NONE)
    reference = read_bag(unindexed, engine='rosbags')
    assert_matches_input(reference, imus, pressures)
    # rosbags' indexed reader reads nothing from chunks without message indexes: they are scanned
    with Reader(no_msg_index) as reader:
        assert sum(c.msgcount for c in reader.connections) > 0 and not list(reader.messages())

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError('per-message deserialization used')

    monkeypatch.setattr(Typestore, 'deserialize_cdr', refuse)
    for path in (lz4, no_msg_index, unindexed):
        assert_same_data(read_bag(path), reference)


def test_chunk_checksum_is_verified(tmp_path: Path, streams) -> None:
    from mcap.writer import CompressionType

    imus, pressures = streams
    path = write_with_mcap_package(tmp_path / 'crc.mcap', imus, pressures,
                                   compression=CompressionType.NONE)
    raw = bytearray(path.read_bytes())
    k = raw.index(encode_pressures(pressures.data[5:6])[0])  # inside an uncompressed chunk
    raw[k + 30] ^= 0x40
    path.write_bytes(bytes(raw))
    with pytest.raises(BagError, match='checksum'):
        read_bag(path)


def test_fewer_messages_than_listed(tmp_path: Path, streams) -> None:
    """A storage that yields fewer messages of a contract topic than the bag lists is refused,
    not read short."""
    imus, pressures = streams
    path = write_bag(tmp_path / 'bag', imus, pressures)
    meta = _metadata(path)
    entry = next(e for e in meta['rosbag2_bagfile_information']['topics_with_message_count']
                 if e['topic_metadata']['name'] == Topics().boom)
    entry['message_count'] += 5
    with (path / 'metadata.yaml').open('w') as f:
        YAML(typ='safe').dump(meta, f)
    n = len(imus['boom'])
    with pytest.raises(BagError, match=f'topic /excavator/imu/boom: read {n} of the {n + 5} '
                                       'messages the bag lists'):
        read_bag(path)


def test_a_damaged_chunk_is_refused_not_read_short(tmp_path: Path) -> None:
    """rosbags' MCAP scan stops without a word at a chunk that decompresses to garbage (rosbags'
    Writer stores no chunk CRC); the count check makes that one line instead of a shorter bag."""
    imus, pressures = make_streams(seed=3, duration=12.0)
    path = write_bag(tmp_path / 'bag', imus, pressures)
    mcap = path / 'bag.mcap'
    raw = mcap.read_bytes()
    chunks, pos = [], 8 + 9 + int.from_bytes(raw[9:17], 'little')
    while raw[pos] != 0x0F and pos < len(raw):  # records up to the data end
        length = int.from_bytes(raw[pos + 1:pos + 9], 'little')
        if raw[pos] == 0x06:
            chunks.append((pos, length))
        pos += 9 + length
    assert len(chunks) >= 3
    start, length = chunks[1]
    middle = start + length // 2
    mcap.write_bytes(raw[:middle] + bytes(64) + raw[middle + 64:])
    with Reader(path) as reader:  # what rosbags makes of it: fewer messages, no error
        conns = reader.connections
        storage = reader.storage.storages[0]  # type: ignore[attr-defined]
        scanned = sum(1 for _ in storage.messages_scan(storage.connections))
        assert 0 < scanned < sum(c.msgcount for c in conns)
    with pytest.raises(BagError, match=r'topic /excavator/imu/\w+: read \d+ of the \d+ '
                                       'messages the bag lists') as err:
        read_bag(path)
    assert str(err.value).startswith(str(path))


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_extra_topics_are_ignored(tmp_path: Path, streams, storage: str) -> None:
    imus, pressures = streams
    t = float(pressures.t_log[3])
    extra = [
        ('/rosout_text', 'std_msgs/msg/String', t, String('hello')),
        ('/other/imu', IMU_TYPE, t + 0.001, imu_msg((1, 2), 'x', np.zeros(10))),
        ('/other/pressures', PRESSURE_TYPE, t + 0.002, F64Array(Layout([], 0), np.ones(3))),
    ]
    data = read_bag(write_bag(tmp_path / 'bag', imus, pressures, storage=storage, extra=extra))
    assert_matches_input(data, imus, pressures)
    assert data.bad == {}


def test_missing_topic_is_named(tmp_path: Path, streams) -> None:
    imus, pressures = streams
    path = write_bag(tmp_path / 'bag', imus, pressures, topics=Topics(bucket='/rocker/imu'))
    with pytest.raises(BagError, match=r'missing topic /excavator/imu/bucket '
                                       r'\(sensor_msgs/msg/Imu\)$') as err:
        read_bag(path)
    assert str(err.value).startswith(str(path)) and '\n' not in str(err.value)
    assert_matches_input(read_bag(path, Topics(bucket='/rocker/imu')), imus, pressures)
    path = write_bag(tmp_path / 'two', imus, pressures, topics=Topics(bucket='/b', stick='/s'))
    with pytest.raises(BagError, match='missing topic /excavator/imu/stick .* and 1 more '
                                       '.*/excavator/imu/bucket'):
        read_bag(path)


def test_bag_without_contract_topics(tmp_path: Path) -> None:
    path = rosbag2_bag(tmp_path / 'foreign', other_messages(10**18, 10**9))
    with pytest.raises(BagError) as err:
        read_bag(path)
    message = str(err.value)
    assert message == (f'{path}: no contract topics: missing topic /excavator/imu/cabin '
                       '(sensor_msgs/msg/Imu) and the other 4; the bag holds /chatter, '
                       f'{SERVICE_TOPIC}, /rosout')


def test_wrong_type_is_named(tmp_path: Path, streams) -> None:
    imus, pressures = streams
    t = float(pressures.t_log[0])
    extra = [(Topics().pressures, 'std_msgs/msg/String', t, String('1,2,3,4,5,6'))]
    path = write_bag(tmp_path / 'bag', imus, pressures, topics=Topics(pressures='/p'), extra=extra)
    with pytest.raises(BagError, match='/excavator/hydraulics/pressures has type '
                                       'std_msgs/msg/String, expected '
                                       'std_msgs/msg/Float64MultiArray'):
        read_bag(path)


def test_other_types_on_a_contract_topic_are_counted(tmp_path: Path, streams) -> None:
    imus, pressures = streams
    t = float(pressures.t_log[0])
    extra = [(Topics().boom, 'std_msgs/msg/String', t + 0.01 * k, String('no')) for k in range(3)]
    data = read_bag(write_bag(tmp_path / 'bag', imus, pressures, extra=extra))
    assert data.bad == {'boom.wrong_type': 3}
    assert_matches_input(data, imus, pressures)


def test_topic_without_messages(tmp_path: Path, streams) -> None:
    imus, pressures = streams
    fields = ('t_log', 't_stamp', 'quat', 'gyro', 'accel')
    stick = ImuStream(*(np.zeros((0,) + getattr(imus['stick'], f).shape[1:]) for f in fields))
    empty = {**imus, 'stick': stick}
    with pytest.raises(BagError, match='topic /excavator/imu/stick has no messages'):
        read_bag(write_bag(tmp_path / 'bag', empty, pressures))


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_bad_messages_are_counted_and_skipped(tmp_path: Path, streams, storage: str) -> None:
    imus, pressures = streams
    topics = Topics()
    t = float(pressures.t_log[10])
    nan_imu = encode_imus([t], [[np.nan, 0, 0, 1]], [[0, 0, 0]], [[0, 0, 9.8]], 'imu_boom')[0]
    inf_imu = encode_imus([t], [[0, 0, 0, 1]], [[0, np.inf, 0]], [[0, 0, 9.8]], 'imu_boom')[0]
    bad_rows = [np.ones(5), np.ones(7), [1, 2, np.nan, 4, 5, 6], [1, 2, 3, 4, 5, -np.inf], []]
    extra = [(topics.pressures, PRESSURE_TYPE, t + 1e-4 * (k + 1), encode_pressures([row])[0])
             for k, row in enumerate(bad_rows)]
    extra += [
        (topics.boom, IMU_TYPE, t + 6e-4, nan_imu),
        (topics.boom, IMU_TYPE, t + 7e-4, inf_imu),
        (topics.boom, IMU_TYPE, t + 8e-4, b'\x00\x01\x00\x00'),
    ]
    data = read_bag(write_bag(tmp_path / 'bag', imus, pressures, storage=storage, extra=extra))
    assert data.bad == {'pressures.length': 3, 'pressures.nonfinite': 2, 'boom.nonfinite': 2,
                        'boom.undecodable': 1}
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
    by_file = write_bag(tmp_path / 'good_file', imus, pressures, compression='file')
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
    zst = (by_file / 'good_file.mcap.zstd').read_bytes()
    variant('compressed file truncated', zst[:len(zst) // 2], by_file, 'good_file.mcap.zstd')
    no_meta = tmp_path / 'no_metadata'
    shutil.copytree(good, no_meta)
    (no_meta / 'metadata.yaml').unlink()
    cases.append(('no metadata', no_meta))
    missing_file = tmp_path / 'missing_file'
    shutil.copytree(good, missing_file)
    (missing_file / 'good.mcap').unlink()
    cases.append(('storage file missing', missing_file))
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


# --------------------------------------------------------------------------- weighing


def _excerpt(data: BagData, seconds: float) -> tuple[dict[str, ImuStream], PressureStream]:
    """The first `seconds` of a bag's streams."""
    end = data.start + seconds
    imus = {}
    for name, s in data.imus.items():
        k = s.t_log <= end
        imus[name] = ImuStream(s.t_log[k], s.t_stamp[k], s.quat[k], s.gyro[k], s.accel[k])
    k = data.pressures.t_log <= end
    return imus, PressureStream(data.pressures.t_log[k], data.pressures.data[k])


@pytest.mark.slow
def test_every_form_weighs_as_the_plain_bag(tmp_path: Path, params_yaml: Path, capsys) -> None:
    """`estimate --json` on the shipped cycles bag's first lift, in every form rosbag2 writes: the
    same figures as the plain bag; and a real rosbag2 bag without the contract topics is one line,
    exit 1."""
    imus, pressures = _excerpt(read_bag(CYCLES), 20.0)
    plain = write_bag(tmp_path / 'plain', imus, pressures)
    t0 = int(s_to_ns(pressures.t_log[0]))
    messages = contract_messages(imus, pressures) + other_messages(t0, 20 * 10**9)
    forms = [rosbag2_bag(tmp_path / f'{storage}_{compression}_{split}', messages, storage=storage,
                         compression=compression, split=split)
             for storage, compression, split in (('mcap', 'none', 1), ('mcap', 'file', 1),
                                                 ('mcap', 'message', 2), ('mcap', 'chunk', 2),
                                                 ('sqlite3', 'message', 1),
                                                 ('sqlite3', 'file', 2))]
    argv = ['estimate', '--machine', str(MACHINE), '--params', str(params_yaml), '--json',
            '--quiet']
    assert cli.main([*argv, str(plain), *map(str, forms)]) == 0
    results = json.loads(capsys.readouterr().out)['bags']
    assert len(results) == 1 + len(forms) and results[0]['lifts']
    for form in results[1:]:
        assert {**form, 'bag': ''} == {**results[0], 'bag': ''}, form['bag']
