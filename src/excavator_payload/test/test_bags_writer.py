"""bags.writer: bags as `ros2 bag record` writes them on Jazzy, readable by others, repeatable."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbags.interfaces import QosReliability
from rosbags.rosbag2 import Reader
from ruamel.yaml import YAML
from test_bags_streams import NAMES, make_streams

from excavator_payload.bags import TYPESTORE, BagError, BagWriter, Topics, read_bag, write_bag
from excavator_payload.topics import IMU_TYPE

ZSTD_MAGIC = b'\x28\xb5\x2f\xfd'


@pytest.fixture(scope='module')
def streams():
    return make_streams()


def _metadata(path: Path) -> dict:
    text = (path / 'metadata.yaml').read_text()
    return YAML(typ='safe').load(text)['rosbag2_bagfile_information']


def test_bag_as_jazzy_records_it(tmp_path: Path, streams) -> None:
    imus, pressures = streams
    path = write_bag(tmp_path / 'bag', imus, pressures)
    meta = _metadata(path)
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
    assert meta['relative_file_paths'] == ['bag.mcap'] and meta['compression_mode'] == ''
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
    assert counts == {**{topics.imu(n): len(imus[n]) for n in NAMES},
                      topics.pressures: len(pressures)}
    msg = TYPESTORE.deserialize_cdr(first[topics.cabin], IMU_TYPE)
    assert msg.header.frame_id == 'imu_cabin'
    quat = imus['cabin'].quat
    assert (msg.orientation.x, msg.orientation.w) == (quat[0, 0], quat[0, 3])


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_writing_is_deterministic(tmp_path: Path, streams, storage: str) -> None:
    imus, pressures = streams
    # the same name: the storage embeds its file name
    a = write_bag(tmp_path / 'a' / 'bag', imus, pressures, storage=storage)
    b = write_bag(tmp_path / 'b' / 'bag', imus, pressures, storage=storage)
    files = sorted(p.name for p in a.iterdir())
    assert files == sorted(p.name for p in b.iterdir()) and len(files) == 2
    for name in files:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_compression_of_files_and_messages_as_rosbag2_writes_it(tmp_path: Path, streams,
                                                                storage: str) -> None:
    imus, pressures = streams
    suffix = '.mcap' if storage == 'mcap' else '.db3'
    by_file = write_bag(tmp_path / 'file', imus, pressures, storage=storage, compression='file')
    meta = _metadata(by_file)
    assert (meta['compression_mode'], meta['compression_format']) == ('file', 'zstd')
    assert meta['relative_file_paths'] == [f'file{suffix}.zstd']
    assert (by_file / f'file{suffix}.zstd').read_bytes()[:4] == ZSTD_MAGIC
    by_message = write_bag(tmp_path / 'message', imus, pressures, storage=storage,
                           compression='message')
    meta = _metadata(by_message)
    assert (meta['compression_mode'], meta['compression_format']) == ('message', 'zstd')
    storage_reader = Reader(by_message / f'message{suffix}')  # the storage alone: as stored
    with storage_reader:
        stored = [raw for _, _, raw in storage_reader.messages()]
    assert len(stored) == sum(len(s) for s in imus.values()) + len(pressures)
    assert all(raw[:4] == ZSTD_MAGIC for raw in stored)
    plain = write_bag(tmp_path / 'plain', imus, pressures, storage=storage, compression='none')
    with Reader(plain) as reader:
        assert not any(raw[:4] == ZSTD_MAGIC for _, _, raw in reader.messages())


def test_writer_options_are_checked(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match='chunk compression needs mcap'):
        BagWriter(tmp_path / 'a', storage='sqlite3', compression='chunk')
    with pytest.raises(ValueError, match='compression must be'):
        BagWriter(tmp_path / 'b', compression='lz4')  # type: ignore[arg-type]
    with pytest.raises(ValueError, match='storage must be'):
        BagWriter(tmp_path / 'c', storage='ros1')  # type: ignore[arg-type]
    assert not any(tmp_path.iterdir())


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
    assert data.imus['stick'].t_stamp.tolist() == [0.99]
    assert data.pressures.data.tolist() == [list(range(6))]
    with pytest.raises(BagError, match='exists'):
        BagWriter(tmp_path / 'ok')
