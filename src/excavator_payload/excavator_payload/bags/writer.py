"""Writing contract bags as `ros2 bag record` does on Jazzy, through rosbags' rosbag2 Writer.

rosbag2 metadata version 9 with metadata.yaml; mcap storage (zstd-compressed
chunks unless told otherwise) or sqlite3; optionally zstd compression of the
whole file or of each message, as rosbag2 offers them. Messages go in
log-time order; the contract topics' messages are encoded by the codec.
"""
from __future__ import annotations

import shutil
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from rosbags.interfaces import (
    Connection,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

from excavator_payload.bags.codec import encode_imus, encode_pressures
from excavator_payload.bags.streams import BagError, ImuStream, PressureStream, s_to_ns
from excavator_payload.bags.typestore import TYPESTORE
from excavator_payload.samples import IMU_NAMES
from excavator_payload.topics import IMU_TYPE, PRESSURE_TYPE, Topics

Storage = Literal['mcap', 'sqlite3']
Compression = Literal['none', 'chunk', 'file', 'message']
"""zstd compression: none, of each MCAP chunk (mcap only), of each storage file, of each
message."""

_INFINITE = QosTime(9223372036, 854775807)
SENSOR_QOS = Qos(
    history=QosHistory.UNKNOWN, depth=0, reliability=QosReliability.BEST_EFFORT,
    durability=QosDurability.VOLATILE, deadline=_INFINITE, lifespan=_INFINITE,
    liveliness=QosLiveliness.AUTOMATIC, liveliness_lease_duration=_INFINITE,
    avoid_ros_namespace_conventions=False,
)
"""The offered QoS `ros2 bag record` stores for a sensor-data publisher (history and depth are
not discovered)."""

ExtraMessage = tuple[str, str, float, object | bytes]
"""An extra message to write: (topic, message type, log time [s], rosbags message object or CDR
bytes)."""

_MODES = {'file': CompressionMode.FILE, 'message': CompressionMode.MESSAGE,
          'chunk': CompressionMode.STORAGE}


def _imu_frame_id(name: str) -> str:
    return f'imu_{name}'


class BagWriter:
    """Write a contract bag: metadata version 9, `storage` mcap or sqlite3, `compression` (default:
    zstd chunks for mcap, none for sqlite3), messages in log-time order.

    The five contract topics get their connections first, in a fixed order, so
    equal input gives byte-identical bags (the containers hold no creation time;
    the mcap header names the rosbags version). Use as a context manager; on an
    exception the partly written bag is removed.
    """

    def __init__(self, path: str | Path, topics: Topics = Topics(), storage: Storage = 'mcap',
                 compression: Compression | None = None) -> None:
        self.path = Path(path)
        if storage not in ('mcap', 'sqlite3'):
            raise ValueError(f"storage must be 'mcap' or 'sqlite3', not {storage!r}")
        if compression is None:
            compression = 'chunk' if storage == 'mcap' else 'none'
        if compression not in ('none', 'chunk', 'file', 'message'):
            raise ValueError("compression must be 'none', 'chunk', 'file' or 'message', "
                             f'not {compression!r}')
        if compression == 'chunk' and storage != 'mcap':
            raise ValueError('chunk compression needs mcap storage')
        if self.path.exists():
            raise BagError(f'{self.path}: exists already, not overwriting')
        plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
        self.topics = topics
        self._writer = Writer(self.path, version=9, storage_plugin=plugin)
        if compression != 'none':
            self._writer.set_compression(_MODES[compression], CompressionFormat.ZSTD)
        self._writer.open()
        self._connections: dict[tuple[str, str], Connection] = {}
        self._last_ns = -1
        for _, topic, msgtype in topics.streams():
            self._connection(topic, msgtype)

    def _connection(self, topic: str, msgtype: str) -> Connection:
        key = (topic, msgtype)
        conn = self._connections.get(key)
        if conn is None:
            qos = [SENSOR_QOS] if msgtype in (IMU_TYPE, PRESSURE_TYPE) else []
            conn = self._writer.add_connection(topic, msgtype, typestore=TYPESTORE,
                                               offered_qos_profiles=qos)
            self._connections[key] = conn
        return conn

    def write_raw(self, topic: str, msgtype: str, log_ns: int, data: bytes) -> None:
        """Write one serialized (CDR) message at log time `log_ns` [ns], not before the last."""
        if log_ns < self._last_ns:
            raise ValueError(f'{topic}: log time {log_ns} ns is before the previous message '
                             f'({self._last_ns} ns)')
        if log_ns < 0:
            raise ValueError(f'{topic}: negative log time {log_ns} ns')
        self._writer.write(self._connection(topic, msgtype), int(log_ns), data)
        self._last_ns = int(log_ns)

    def write_message(self, topic: str, msgtype: str, t_log: float, msg: object | bytes) -> None:
        """Write a rosbags message object (or CDR bytes) of `msgtype` at log time t_log [s]."""
        self.write_raw(topic, msgtype, int(s_to_ns(t_log)), _serialized(msg, msgtype))

    def write_imu(self, name: str, t_log: float, t_stamp: float, quat: ArrayLike, gyro: ArrayLike,
                  accel: ArrayLike) -> None:
        """Write one IMU sample of stream `name` (times [s], quat xyzw, gyro rad/s, accel m/s²)."""
        (raw,) = encode_imus([t_stamp], np.reshape(quat, (1, 4)), np.reshape(gyro, (1, 3)),
                             np.reshape(accel, (1, 3)), _imu_frame_id(name))
        self.write_raw(self.topics.imu(name), IMU_TYPE, int(s_to_ns(t_log)), raw)

    def write_pressure(self, t_log: float, data: ArrayLike) -> None:
        """Write one pressure message (raw values, normally 6) at log time t_log [s]."""
        (raw,) = encode_pressures(np.reshape(np.asarray(data, dtype=np.float64), (1, -1)))
        self.write_raw(self.topics.pressures, PRESSURE_TYPE, int(s_to_ns(t_log)), raw)

    def close(self) -> None:
        """Finish the storage and write metadata.yaml."""
        self._writer.close()

    def abort(self) -> None:
        """Stop and remove the partly written bag."""
        try:
            self._writer.abort()
        finally:
            shutil.rmtree(self.path, ignore_errors=True)

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def _serialized(msg: object | bytes, msgtype: str) -> bytes:
    if isinstance(msg, (bytes, bytearray, memoryview)):
        return bytes(msg)
    return bytes(TYPESTORE.serialize_cdr(msg, msgtype))


def write_bag(
    path: str | Path,
    imus: Mapping[str, ImuStream],
    pressures: PressureStream,
    topics: Topics = Topics(),
    storage: Storage = 'mcap',
    extra: Iterable[ExtraMessage] | None = None,
    *,
    compression: Compression | None = None,
) -> Path:
    """Write the streams (and `extra` messages) to a new bag at `path`, all in log-time order;
    returns the path.

    Ties in log time keep the order cabin, boom, stick, bucket, pressures, extra.
    IMU frame_ids are 'imu_<name>', covariances zero, pressure layouts empty.
    """
    entries: list[tuple[str, str, NDArray[np.int64], list[bytes]]] = []
    for name in IMU_NAMES:
        if name not in imus:
            raise ValueError(f'write_bag: no {name} IMU stream')
        s = imus[name]
        raws = encode_imus(s.t_stamp, s.quat, s.gyro, s.accel, _imu_frame_id(name))
        entries.append((topics.imu(name), IMU_TYPE, s_to_ns(s.t_log), raws))
    raws = encode_pressures(pressures.data)
    entries.append((topics.pressures, PRESSURE_TYPE, s_to_ns(pressures.t_log), raws))
    for topic, msgtype, t_log, msg in extra or ():
        entries.append((topic, msgtype, s_to_ns([t_log]), [_serialized(msg, msgtype)]))
    which = np.concatenate([np.full(len(e[3]), k, dtype=np.int64) for k, e in enumerate(entries)])
    index = np.concatenate([np.arange(len(e[3]), dtype=np.int64) for e in entries])
    log_ns = np.concatenate([e[2] for e in entries])
    order = np.argsort(log_ns, kind='stable')
    with BagWriter(path, topics, storage, compression) as writer:
        for k in order:
            topic, msgtype, _, raws = entries[which[k]]
            writer.write_raw(topic, msgtype, int(log_ns[k]), raws[index[k]])
    return Path(path)


__all__ = ['SENSOR_QOS', 'BagWriter', 'Compression', 'ExtraMessage', 'Storage', 'write_bag']
