"""Contract bags: read and write rosbag2 bags (mcap or sqlite3) of the five sensor topics.

Reading opens the bag with rosbags' AnyReader (metadata, storage, topics, types
and their hashes are checked there). Its per-message path (iterator plus
`deserialize_cdr`) needs about 4.4 s for a 5-minute 200 Hz bag, far too slow
for `estimate`, so the bulk work has a fast path for exactly the two contract
types: MCAP chunks are read through their chunk and message indexes (chunks
without message index are walked record by record; rosbags silently reads
nothing from those), sqlite3 with one query, and the fixed CDR layouts of
`sensor_msgs/msg/Imu` and `std_msgs/msg/Float64MultiArray` are decoded with
numpy. Anything unexpected (an MCAP without summary, file- or message-compressed
rosbag2 bags, type definitions other than Jazzy's, big-endian or malformed
messages) falls back to rosbags, message by message; `engine='rosbags'` forces
rosbags throughout, and the tests prove both give identical results.

Writing goes through rosbags' rosbag2 Writer (metadata version 9, as Jazzy
writes it; zstd chunk compression for mcap), in log-time order.

Times are float64 seconds; a bag stores integer nanoseconds (`s_to_ns`,
`ns_to_s`). Float -> ns -> float is exact for epoch times (beyond 2^23 s a
float's step exceeds 1 ns); times near zero come back rounded to the ns.
"""

from __future__ import annotations

import mmap
import os
import shutil
import sqlite3
import struct
import sys
import zlib
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from .samples import IMU_NAMES, PRESSURE_COUNT

if sys.version_info >= (3, 14):  # pragma: no cover
    from compression import zstd
else:
    from backports import zstd
from lz4.frame import decompress as _lz4_decompress  # rosbags' own MCAP dependency

IMU_TYPE = 'sensor_msgs/msg/Imu'
PRESSURE_TYPE = 'std_msgs/msg/Float64MultiArray'
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
"""The ROS 2 Jazzy message definitions; bags are written with them and the fast decoder assumes them."""

FloatArray = NDArray[np.float64]
Progress = Callable[[float], None]
Storage = Literal['mcap', 'sqlite3']


class BagError(ValueError):
    """A bag that cannot be used: the message is one line naming the path and the reason."""


@dataclass(frozen=True)
class Topics:
    """The contract's five topic names (defaults of section 2), each overridable."""

    cabin: str = '/excavator/imu/cabin'
    boom: str = '/excavator/imu/boom'
    stick: str = '/excavator/imu/stick'
    bucket: str = '/excavator/imu/bucket'
    pressures: str = '/excavator/hydraulics/pressures'

    def imu(self, name: str) -> str:
        """Topic of the IMU stream `name` (cabin, boom, stick, bucket)."""
        if name not in IMU_NAMES:
            raise KeyError(f'unknown IMU {name!r}; expected one of {IMU_NAMES}')
        return str(getattr(self, name))

    def streams(self) -> list[tuple[str, str, str]]:
        """(stream name, topic, message type) of the five streams, IMUs first."""
        return [(n, self.imu(n), IMU_TYPE) for n in IMU_NAMES] + [('pressures', self.pressures, PRESSURE_TYPE)]


def _array(value: ArrayLike, shape: tuple[int, ...], what: str) -> FloatArray:
    a = np.ascontiguousarray(value, dtype=np.float64)
    if a.ndim != len(shape) or any(want not in (-1, got) for want, got in zip(shape, a.shape)):
        raise ValueError(f'{what}: expected shape {shape}, got {a.shape}')
    return a


@dataclass(frozen=True)
class ImuStream:
    """One IMU topic, in log-time order: `t_log` (N,) log/receive time [s], `t_stamp` (N,) header.stamp [s],
    `quat` (N,4) orientation xyzw, `gyro` (N,3) angular velocity [rad/s], `accel` (N,3) specific force [m/s^2]."""

    t_log: FloatArray
    t_stamp: FloatArray
    quat: FloatArray
    gyro: FloatArray
    accel: FloatArray

    def __post_init__(self) -> None:
        t = _array(self.t_log, (-1,), 'ImuStream.t_log')
        n = t.shape[0]
        object.__setattr__(self, 't_log', t)
        object.__setattr__(self, 't_stamp', _array(self.t_stamp, (n,), 'ImuStream.t_stamp'))
        object.__setattr__(self, 'quat', _array(self.quat, (n, 4), 'ImuStream.quat'))
        object.__setattr__(self, 'gyro', _array(self.gyro, (n, 3), 'ImuStream.gyro'))
        object.__setattr__(self, 'accel', _array(self.accel, (n, 3), 'ImuStream.accel'))

    def __len__(self) -> int:
        return int(self.t_log.shape[0])


@dataclass(frozen=True)
class PressureStream:
    """The pressure topic, in log-time order: `t_log` (N,) [s] and `data` (N,6) raw message values
    ([boom_cap, boom_rod, stick_cap, stick_rod, bucket_cap, bucket_rod]; times `pressure_scale` gives Pa)."""

    t_log: FloatArray
    data: FloatArray

    def __post_init__(self) -> None:
        t = _array(self.t_log, (-1,), 'PressureStream.t_log')
        object.__setattr__(self, 't_log', t)
        object.__setattr__(self, 'data', _array(self.data, (t.shape[0], PRESSURE_COUNT), 'PressureStream.data'))

    def __len__(self) -> int:
        return int(self.t_log.shape[0])


@dataclass(frozen=True)
class BagData:
    """A contract bag's five streams. `bad` counts skipped messages per reason, keyed
    '<stream>.<reason>' with reason 'length' (pressures not 6 values), 'nonfinite',
    'undecodable' or 'wrong_type'; `start`/`end` are the bag's first and last log time [s]."""

    path: Path
    imus: dict[str, ImuStream]
    pressures: PressureStream
    bad: dict[str, int]
    start: float
    end: float


# --------------------------------------------------------------------------- time


def ns_to_s(ns: ArrayLike) -> FloatArray:
    """Integer nanoseconds to float seconds: sec + nsec / 1e9 (as header stamps are converted)."""
    n = np.asarray(ns, dtype=np.int64)
    return (n // 1_000_000_000).astype(np.float64) + (n % 1_000_000_000).astype(np.float64) / 1e9


def s_to_ns(s: ArrayLike) -> NDArray[np.int64]:
    """Float seconds to integer nanoseconds, the fraction rounded to the nearest ns (exact inverse of ns_to_s
    for epoch times; computed without forming t * 1e9, which would lose 256 ns at 1.7e9 s)."""
    t = np.asarray(s, dtype=np.float64)
    if not bool(np.all(np.isfinite(t))):
        raise ValueError('times must be finite')
    sec = np.floor(t)
    frac = np.rint((t - sec) * 1e9).astype(np.int64)
    return sec.astype(np.int64) * 1_000_000_000 + frac


def _stamp_to_s(sec: ArrayLike, nsec: ArrayLike) -> FloatArray:
    """header.stamp (sec, nanosec) to float seconds, the same formula as ns_to_s."""
    return np.asarray(sec, dtype=np.int64).astype(np.float64) + np.asarray(nsec, dtype=np.int64).astype(np.float64) / 1e9


# --------------------------------------------------------------------------- raw batches and decoding


@dataclass
class _Batch:
    """Serialized messages of one stream: message i is buf[starts[i]:starts[i]+lens[i]], logged at log_ns[i]."""

    buf: NDArray[np.uint8]
    starts: NDArray[np.int64]
    lens: NDArray[np.int64]
    log_ns: NDArray[np.int64]

    @staticmethod
    def from_messages(log_ns: Sequence[int], datas: Sequence[bytes]) -> _Batch:
        lens = np.fromiter((len(d) for d in datas), dtype=np.int64, count=len(datas))
        starts = np.zeros(len(datas), dtype=np.int64)
        if len(datas) > 1:
            np.cumsum(lens[:-1], out=starts[1:])
        buf = np.frombuffer(b''.join(datas), dtype=np.uint8)
        return _Batch(buf, starts, lens, np.asarray(log_ns, dtype=np.int64).reshape(-1))

    def message(self, i: int) -> bytes:
        s = int(self.starts[i])
        return self.buf[s:s + int(self.lens[i])].tobytes()


def _gather(buf: NDArray[np.uint8], pos: NDArray[np.int64], dtype: str, items: NDArray[np.int64] | None = None) -> np.ndarray:
    """Values of `dtype` at byte offsets pos (N,), or (N, len(items)) at pos + items * itemsize.

    Reads whole items, not bytes: the buffer is viewed as `dtype` once per
    residue of pos modulo the item size, so no per-byte index arrays are built.
    The caller guarantees every read lies inside the buffer.
    """
    dt = np.dtype(dtype)
    k = dt.itemsize
    it = np.zeros(1, dtype=np.int64) if items is None else np.asarray(items, dtype=np.int64)
    out = np.empty((pos.shape[0], it.shape[0]), dtype=dt)
    if pos.shape[0]:
        res = pos % k
        for r in np.nonzero(np.bincount(res, minlength=k))[0]:
            words = buf[r:r + (buf.shape[0] - r) // k * k].view(dt)
            m = res == r
            out[m] = words[((pos[m] - r) // k)[:, None] + it[None, :]]
    return out[:, 0] if items is None else out


# Imu after the frame_id (8-aligned): orientation 4, cov 9, angular_velocity 3, cov 9, linear_acceleration 3, cov 9.
_IMU_TAIL = 37 * 8
_IMU_PICK = np.array([0, 1, 2, 3, 13, 14, 15, 25, 26, 27], dtype=np.int64)  # doubles: quat xyzw, gyro, accel
_SIX = np.arange(PRESSURE_COUNT, dtype=np.int64)
_HEAD3 = np.arange(3, dtype=np.int64)


@dataclass
class _ImuDecoded:
    log_ns: NDArray[np.int64]
    sec: NDArray[np.int64]
    nsec: NDArray[np.int64]
    values: FloatArray  # (N, 10): quat xyzw, gyro, accel
    undecodable: int
    fallback: int  # messages that went to rosbags


@dataclass
class _PressureDecoded:
    log_ns: NDArray[np.int64]
    count: NDArray[np.int64]  # number of values in the message
    values: FloatArray  # (N, 6), NaN where count != 6
    undecodable: int
    fallback: int  # messages that went to rosbags


Deserialize = Callable[[bytes], object]


def _decode_imu(batch: _Batch, deserialize: Deserialize, vectorised: bool = True) -> _ImuDecoded:
    """Decode sensor_msgs/msg/Imu messages: numpy for little-endian Jazzy layout, rosbags for the rest."""
    n = batch.starts.shape[0]
    sec = np.zeros(n, dtype=np.int64)
    nsec = np.zeros(n, dtype=np.int64)
    values = np.zeros((n, 10))
    done = np.zeros(n, dtype=bool)
    buf, starts, lens = batch.buf, batch.starts, batch.lens
    if vectorised and n:
        sel = np.nonzero(lens >= 16)[0]
        s = starts[sel]
        little = (buf[s] == 0) & (buf[s + 1] == 1)
        sel, s = sel[little], s[little]
        head = _gather(buf, s + 4, '<u4', _HEAD3).astype(np.int64)  # stamp.sec, stamp.nanosec, frame_id length
        slen = head[:, 2]
        body = (12 + slen + 7) // 8 * 8  # body offset of orientation: frame_id then 8-byte alignment
        expect = 4 + body + _IMU_TAIL
        fits = (slen >= 1) & (lens[sel] >= expect) & (lens[sel] <= expect + 3)  # rosbags allows 3 bytes padding
        sel, s, body, head = sel[fits], s[fits], body[fits], head[fits]
        terminated = buf[s + 16 + head[:, 2] - 1] == 0  # frame_id's NUL, as rosbags checks it
        sel, s, body, head = sel[terminated], s[terminated], body[terminated], head[terminated]
        sec[sel] = head[:, 0].astype(np.uint32).view(np.int32)  # stamp.sec is int32
        nsec[sel] = head[:, 1]
        values[sel] = _gather(buf, s + 4 + body, '<f8', _IMU_PICK)
        done[sel] = True
    bad = np.zeros(n, dtype=bool)
    for i in np.nonzero(~done)[0]:
        try:
            msg: Any = deserialize(batch.message(int(i)))
            stamp = msg.header.stamp
            o, w, a = msg.orientation, msg.angular_velocity, msg.linear_acceleration
            sec[i], nsec[i] = stamp.sec, stamp.nanosec
            values[i] = (o.x, o.y, o.z, o.w, w.x, w.y, w.z, a.x, a.y, a.z)
        except Exception:  # noqa: BLE001 - any failure of rosbags on one message makes it undecodable
            bad[i] = True
    keep = ~bad
    return _ImuDecoded(batch.log_ns[keep], sec[keep], nsec[keep], values[keep], int(bad.sum()), int((~done).sum()))


def _layout_end(buf: NDArray[np.uint8], s: int, length: int) -> int:
    """Body offset just past MultiArrayLayout.dim of one message at s, or -1 if it does not fit."""
    view = buf[s:s + length]
    limit = length - 4  # body length
    (ndim,) = struct.unpack_from('<I', view, 4)
    p = 4
    for _ in range(ndim):
        p = (p + 3) & ~3
        if p + 4 > limit:
            return -1
        (slen,) = struct.unpack_from('<I', view, 4 + p)
        if slen < 1 or p + 4 + slen > limit or view[4 + p + 4 + slen - 1] != 0:
            return -1  # rosbags decides (and rejects) labels without their NUL
        p = ((p + 4 + slen + 3) & ~3) + 8  # label, then size and stride
        if p > limit:
            return -1
    return p


def _decode_pressure(batch: _Batch, deserialize: Deserialize, vectorised: bool = True) -> _PressureDecoded:
    """Decode std_msgs/msg/Float64MultiArray messages: numpy for little-endian Jazzy layout, rosbags for the rest."""
    n = batch.starts.shape[0]
    count = np.zeros(n, dtype=np.int64)
    values = np.full((n, PRESSURE_COUNT), np.nan)
    done = np.zeros(n, dtype=bool)
    buf, starts, lens = batch.buf, batch.starts, batch.lens
    if vectorised and n:
        sel = np.nonzero(lens >= 16)[0]  # header, dim count, data_offset, data count
        s = starts[sel]
        little = (buf[s] == 0) & (buf[s + 1] == 1)
        sel, s = sel[little], s[little]
        ndim = _gather(buf, s + 4, '<u4')
        dims_end = np.full(sel.shape[0], 4, dtype=np.int64)  # body offset after an empty dim sequence
        for k in np.nonzero(ndim != 0)[0]:  # a filled layout: walk its labels (rare, cheap)
            dims_end[k] = _layout_end(buf, int(s[k]), int(lens[sel[k]]))
        ok = dims_end >= 0
        sel, s, dims_end = sel[ok], s[ok], dims_end[ok]
        cpos = ((dims_end + 3) & ~3) + 4  # skip data_offset; the data sequence's count follows
        ok = cpos + 4 <= lens[sel] - 4
        sel, s, cpos = sel[ok], s[ok], cpos[ok]
        cnt = _gather(buf, s + 4 + cpos, '<u4').astype(np.int64)
        dpos = (cpos + 4 + 7) // 8 * 8
        expect = 4 + np.where(cnt > 0, dpos + 8 * cnt, cpos + 4)  # an empty sequence has no alignment
        fits = (lens[sel] >= expect) & (lens[sel] <= expect + 3)
        sel, s, cnt, dpos = sel[fits], s[fits], cnt[fits], dpos[fits]
        count[sel] = cnt
        six = cnt == PRESSURE_COUNT
        values[sel[six]] = _gather(buf, s[six] + 4 + dpos[six], '<f8', _SIX)
        done[sel] = True
    bad = np.zeros(n, dtype=bool)
    for i in np.nonzero(~done)[0]:
        try:
            msg: Any = deserialize(batch.message(int(i)))
            data = np.asarray(msg.data, dtype=np.float64).reshape(-1)
            count[i] = data.shape[0]
            if data.shape[0] == PRESSURE_COUNT:
                values[i] = data
        except Exception:  # noqa: BLE001 - any failure of rosbags on one message makes it undecodable
            bad[i] = True
    keep = ~bad
    return _PressureDecoded(batch.log_ns[keep], count[keep], values[keep], int(bad.sum()), int((~done).sum()))


# --------------------------------------------------------------------------- MCAP fast path


_MAGIC = b'\x89MCAP0\r\n'
_GROUP_BYTES = 32 << 20  # decompressed MCAP chunks are decoded in groups of about this size


def _decompress(data: bytes, compression: str, size: int) -> bytes | None:
    if compression == '':
        out = data
    elif compression == 'zstd':
        out = zstd.decompress(data)
    elif compression == 'lz4':
        out = _lz4_decompress(data)
    else:
        return None
    return out if len(out) == size else None


class _Unsupported(Exception):
    """The fast MCAP path does not handle this file; use rosbags."""


Sink = Callable[[str, _Batch], None]


def _mcap_batches(path: Path, wanted: Mapping[tuple[str, str], str], sink: Sink, progress: Progress | None) -> None:
    """Pass the contract messages of one MCAP file to `sink`, read through its chunk and message indexes.

    `wanted` maps (topic, schema name) to the stream name. Raises _Unsupported for
    files this reader does not handle (rosbags then reads them) and BagError for
    damage it detects. The file is memory-mapped and decoded group by group.
    """
    with path.open('rb') as f:
        if os.fstat(f.fileno()).st_size == 0:
            raise _Unsupported('empty file')
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
            _mcap_read(path, data, wanted, sink, progress)


def _mcap_read(path: Path, data: mmap.mmap, wanted: Mapping[tuple[str, str], str], sink: Sink, progress: Progress | None) -> None:
    u16, u32, u64 = struct.Struct('<H').unpack_from, struct.Struct('<I').unpack_from, struct.Struct('<Q').unpack_from
    size = len(data)
    if size < 8 + 9 + 20 + 8 or data[:8] != _MAGIC or data[-8:] != _MAGIC:
        raise _Unsupported('no MCAP magic')
    foot = size - 8 - 29
    if data[foot] != 0x02:
        raise _Unsupported('no footer')
    (summary,) = u64(data, foot + 9)
    if not summary or summary > foot:
        raise _Unsupported('no summary')

    def string(pos: int) -> tuple[str, int]:
        (n,) = u32(data, pos)
        return data[pos + 4:pos + 4 + n].decode(), pos + 4 + n

    schemas: dict[int, str] = {}
    channels: dict[int, tuple[int, str, str]] = {}
    chunk_index: list[tuple[int, dict[int, int], str, int, int]] = []
    pos = summary
    while pos < foot:
        op = data[pos]
        (rlen,) = u64(data, pos + 1)
        body = pos + 9
        if op == 0x03:
            (sid,) = u16(data, body)
            schemas[sid] = string(body + 2)[0]
        elif op == 0x04:
            cid, sid = struct.unpack_from('<HH', data, body)
            topic, p = string(body + 4)
            encoding, _ = string(p)
            channels[cid] = (sid, topic, encoding)
        elif op == 0x08:
            start = u64(data, body + 16)[0]
            (mlen,) = u32(data, body + 32)
            index = dict(struct.iter_unpack('<HQ', data[body + 36:body + 36 + mlen]))
            compression, p = string(body + 36 + mlen + 8)
            compressed, uncompressed = struct.unpack_from('<QQ', data, p)
            chunk_index.append((start, index, compression, compressed, uncompressed))
        pos = body + rlen
    if not chunk_index:
        raise _Unsupported('no chunk index')
    stream_of = {
        cid: wanted[(topic, schemas.get(sid, ''))]
        for cid, (sid, topic, encoding) in channels.items()
        if encoding == 'cdr' and (topic, schemas.get(sid, '')) in wanted
    }
    streams = set(wanted.values())
    if set(stream_of.values()) != streams:
        raise _Unsupported('contract channels not in the summary')
    # chunks without message indexes are walked record by record (rosbags skips them, reading nothing)
    todo = sorted((c for c in chunk_index if not c[1] or any(cid in stream_of for cid in c[1])), key=lambda c: c[0])
    total = sum(c[3] for c in todo) or 1
    done_bytes = 0
    group: list[bytes] = []  # decompressed chunks decoded together (fewer, larger numpy calls)
    group_size = 0
    # per stream: record offsets in the group, log times, channel ids, end of each record's chunk
    pending: dict[str, list[tuple[NDArray[np.int64], ...]]] = {name: [] for name in streams}

    def flush() -> None:
        nonlocal group, group_size
        if not group:
            return
        chunk = np.frombuffer(b''.join(group), dtype=np.uint8)
        for name, parts in pending.items():
            if not parts:
                continue
            off, log_ns, cids, ends = (np.concatenate(column) for column in zip(*parts))
            rlen = _gather(chunk, off + 1, '<u8').astype(np.int64)
            head_ok = (chunk[off] == 0x05) & (rlen >= 22) & (off + 9 + rlen <= ends)
            head_ok &= _gather(chunk, off + 9, '<u2') == cids
            head_ok &= _gather(chunk, off + 15, '<u8').astype(np.int64) == log_ns
            if not bool(np.all(head_ok)):
                raise BagError(f'{path}: MCAP message index does not match its chunk')
            sink(name, _Batch(chunk, off + 31, rlen - 22, log_ns))
            parts.clear()
        group, group_size = [], 0

    for start, index, compression, compressed, uncompressed in todo:
        if data[start] != 0x06:
            raise BagError(f'{path}: MCAP chunk index points at no chunk (offset {start})')
        clen_pos = start + 9 + 28
        (n,) = u32(data, clen_pos)
        payload = clen_pos + 4 + n + 8
        if payload + compressed > size:
            raise BagError(f'{path}: truncated MCAP chunk at offset {start}')
        raw = _decompress(data[payload:payload + compressed], compression, uncompressed)
        if raw is None:
            raise _Unsupported(f'chunk compression {compression!r}')
        (crc,) = u32(data, start + 9 + 24)
        if crc and zlib.crc32(raw) != crc:
            raise BagError(f'{path}: MCAP chunk checksum mismatch at offset {start}')
        for cid, moff in index.items():
            name = stream_of.get(cid)
            if name is None:
                continue
            if moff + 15 > size or data[moff] != 0x07 or u16(data, moff + 9)[0] != cid:
                raise BagError(f'{path}: damaged MCAP message index at offset {moff}')
            (nbytes,) = u32(data, moff + 11)
            if nbytes % 16 or moff + 15 + nbytes > size:
                raise BagError(f'{path}: damaged MCAP message index at offset {moff}')
            pairs = np.frombuffer(data, dtype='<u8', count=nbytes // 8, offset=moff + 15).reshape(-1, 2).astype(np.int64)
            log_ns, off = pairs[:, 0].copy(), pairs[:, 1].copy()
            if off.size and (off.min() < 0 or off.max() + 31 > uncompressed):
                raise BagError(f'{path}: MCAP message index outside its chunk at offset {moff}')
            pending[name].append(_located(off, log_ns, cid, group_size, uncompressed))
        if not index:
            for cid, (off, log_ns) in _scan_chunk(raw, stream_of).items():
                pending[stream_of[cid]].append(_located(off, log_ns, cid, group_size, uncompressed))
        group.append(raw)
        group_size += uncompressed
        done_bytes += compressed
        if group_size >= _GROUP_BYTES:
            flush()
        if progress is not None:
            progress(0.9 * done_bytes / total)
    flush()


def _located(off: NDArray[np.int64], log_ns: NDArray[np.int64], cid: int, base: int, size: int) -> tuple[NDArray[np.int64], ...]:
    """Message records of one channel in a chunk placed at `base` of its group: offsets, log times, ids, chunk end."""
    n = off.shape[0]
    return off + base, log_ns, np.full(n, cid, dtype=np.int64), np.full(n, base + size, dtype=np.int64)


def _scan_chunk(raw: bytes, channels: Mapping[int, str]) -> dict[int, tuple[NDArray[np.int64], NDArray[np.int64]]]:
    """(record offsets, log times) of the message records of `channels` in a chunk without message index."""
    head = struct.Struct('<BQ').unpack_from
    message = struct.Struct('<HIQ').unpack_from  # channel, sequence, log time
    found: dict[int, tuple[list[int], list[int]]] = {}
    pos, size = 0, len(raw)
    while pos + 9 <= size:
        op, rlen = head(raw, pos)
        if op == 0x05 and rlen >= 22 and pos + 31 <= size:
            cid, _, log = message(raw, pos + 9)
            if cid in channels:
                offs, logs = found.setdefault(cid, ([], []))
                offs.append(pos)
                logs.append(log)
        pos += 9 + rlen
    return {cid: (np.asarray(o, dtype=np.int64), np.asarray(t, dtype=np.int64)) for cid, (o, t) in found.items()}


# --------------------------------------------------------------------------- sqlite3 fast path


def _sqlite_batches(path: Path, wanted: Mapping[tuple[str, str], str], sink: Sink) -> None:
    """Pass the contract messages of one rosbag2 sqlite3 file to `sink`, in rowid order (sorted by log time later)."""
    uri = path.resolve().as_uri() + '?mode=ro&immutable=1'
    con = sqlite3.connect(uri, uri=True)
    try:
        topics = con.execute('SELECT id, name, type, serialization_format FROM topics ORDER BY id').fetchall()
        ids: dict[int, str] = {}
        for tid, topic, msgtype, fmt in topics:
            name = wanted.get((topic, msgtype))
            if name is None or fmt != 'cdr':
                continue
            ids[tid] = name
        if ids:
            marks = ','.join('?' * len(ids))
            rows = con.execute(f'SELECT topic_id, timestamp, data FROM messages WHERE topic_id IN ({marks})', tuple(ids)).fetchall()
            if rows:
                tids, stamps, datas = zip(*rows)
                which = np.asarray(tids, dtype=np.int64)
                log_ns = np.asarray(stamps, dtype=np.int64)
                for tid, name in ids.items():
                    idx = np.nonzero(which == tid)[0]
                    if idx.size:
                        sink(name, _Batch.from_messages(log_ns[idx], [datas[i] for i in idx.tolist()]))
    finally:
        con.close()


# --------------------------------------------------------------------------- reading


def _one_line(text: object) -> str:
    return ' '.join(str(text).split())


def _storage_files(reader: AnyReader) -> list[Path] | None:
    """The storage files under rosbags' reader when they hold messages uncompressed, else None (rosbags reads)."""
    readers = getattr(reader, 'readers', None)
    if not readers or len(readers) != 1:
        return None
    storage = getattr(readers[0], 'storage', None)
    if storage is None:
        return None
    subs = getattr(storage, 'storages', None)
    if subs is None:  # a bare .mcap/.db3 file
        subs = [storage]
    else:
        meta = getattr(storage, 'metadata', None)
        if meta is None or getattr(meta, 'compression_mode', 'unknown'):  # '' or None: uncompressed
            return None
    paths = [getattr(s, 'path', None) for s in subs]
    if not paths or not all(isinstance(p, Path) for p in paths):
        return None
    return [p for p in paths if isinstance(p, Path)]


def _same_types_as_jazzy(reader: AnyReader) -> bool:
    try:
        return all(reader.typestore.hash_rihs01(t) == TYPESTORE.hash_rihs01(t) for t in (IMU_TYPE, PRESSURE_TYPE))
    except Exception:  # noqa: BLE001 - a type the bag does not define
        return False


def read_bag(
    path: str | Path,
    topics: Topics = Topics(),
    progress: Progress | None = None,
    *,
    engine: Literal['auto', 'rosbags'] = 'auto',
) -> BagData:
    """Read the five contract streams of a rosbag2 bag (directory with metadata.yaml, or a bare .mcap/.db3).

    Streams come back in log-time order. Bad messages (pressures not of 6 values,
    non-finite values, undecodable) are skipped and counted in `BagData.bad`;
    extra topics are ignored. `progress(fraction)` is called as the read goes on.
    `engine='rosbags'` uses rosbags for every message (slow; for comparison).
    Raises BagError (one line: path and reason) for a missing path, something
    that is not a bag, damaged storage, or a contract topic missing or of the
    wrong type.
    """
    p = Path(path)
    if not p.exists():
        raise BagError(f'{p}: no such file or directory')
    try:
        with AnyReader([p], default_typestore=TYPESTORE) as reader:
            return _read_open(p, reader, topics, progress, engine)
    except BagError:
        raise
    except Exception as exc:  # noqa: BLE001 - every failure of a bag's storage becomes one line
        raise BagError(f'{p}: cannot read bag: {_one_line(exc) or type(exc).__name__}') from exc


def _read_open(p: Path, reader: AnyReader, topics: Topics, progress: Progress | None, engine: str) -> BagData:
    bad: dict[str, int] = {}

    def count(key: str, n: int) -> None:
        if n:
            bad[key] = bad.get(key, 0) + n

    available = reader.topics
    conns: list[Any] = []
    wanted: dict[tuple[str, str], str] = {}
    for name, topic, msgtype in topics.streams():
        info = available.get(topic)
        if info is None:
            raise BagError(f'{p}: missing topic {topic} ({msgtype})')
        right = [c for c in info.connections if c.msgtype == msgtype]
        if not right:
            have = ', '.join(sorted({c.msgtype for c in info.connections}))
            raise BagError(f'{p}: topic {topic} has type {have}, expected {msgtype}')
        if sum(c.msgcount for c in right) == 0:
            raise BagError(f'{p}: topic {topic} has no messages')
        count(f'{name}.wrong_type', sum(c.msgcount for c in info.connections if c.msgtype != msgtype))
        conns.extend(right)
        wanted[(topic, msgtype)] = name
    if progress is not None:
        progress(0.0)

    fast = engine == 'auto' and _same_types_as_jazzy(reader)
    imu_deser, pressure_deser = _deserializer(reader, IMU_TYPE), _deserializer(reader, PRESSURE_TYPE)
    decoded: dict[str, list[Any]] = {name: [] for name in wanted.values()}

    def sink(name: str, batch: _Batch) -> None:  # decode as read: only decoded arrays stay in memory
        if name == 'pressures':
            decoded[name].append(_decode_pressure(batch, pressure_deser, fast))
        else:
            decoded[name].append(_decode_imu(batch, imu_deser, fast))

    files = _storage_files(reader) if fast else None
    done = False
    if files is not None and all(f.suffix in ('.mcap', '.db3') for f in files):
        try:
            for k, f in enumerate(files):
                if f.suffix == '.mcap':
                    _mcap_batches(f, wanted, sink, None if progress is None else _scaled(progress, k, len(files)))
                else:
                    _sqlite_batches(f, wanted, sink)
            done = True
        except _Unsupported:
            for parts in decoded.values():
                parts.clear()
    if not done:
        _rosbags_batches(reader, conns, wanted, sink, progress)

    for name, topic, _ in topics.streams():
        if not any(d.log_ns.size + d.undecodable for d in decoded[name]):
            raise BagError(f'{p}: topic {topic}: none of its messages could be read')
    imus = {name: _imu_stream(name, decoded[name], count) for name in IMU_NAMES}
    pressures = _pressure_stream(decoded['pressures'], count)
    if progress is not None:
        progress(1.0)
    start = float(ns_to_s(reader.start_time))
    end = float(ns_to_s(reader.end_time - 1))  # rosbags reports one past the last message
    return BagData(path=p, imus=imus, pressures=pressures, bad=bad, start=start, end=end)


def _no_deserialize(raw: bytes) -> object:
    raise AssertionError('nothing to deserialize')


_EMPTY = _Batch(np.zeros(0, dtype=np.uint8), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))


def _imu_stream(name: str, parts: list[_ImuDecoded], count: Callable[[str, int], None]) -> ImuStream:
    """Sort by log time (stable) and drop non-finite samples of one decoded IMU stream."""
    parts = parts or [_decode_imu(_EMPTY, _no_deserialize)]
    count(f'{name}.undecodable', sum(d.undecodable for d in parts))
    log_ns = np.concatenate([d.log_ns for d in parts])
    order = np.argsort(log_ns, kind='stable')
    log_ns = log_ns[order]
    sec = np.concatenate([d.sec for d in parts])[order]
    nsec = np.concatenate([d.nsec for d in parts])[order]
    vals = np.concatenate([d.values for d in parts])[order]
    ok = np.all(np.isfinite(vals), axis=1)
    count(f'{name}.nonfinite', int((~ok).sum()))
    return ImuStream(
        t_log=ns_to_s(log_ns[ok]), t_stamp=_stamp_to_s(sec[ok], nsec[ok]),
        quat=vals[ok, 0:4], gyro=vals[ok, 4:7], accel=vals[ok, 7:10],
    )


def _pressure_stream(parts: list[_PressureDecoded], count: Callable[[str, int], None]) -> PressureStream:
    """Sort by log time (stable) and drop bad messages (not 6 values, non-finite) of the decoded pressures."""
    parts = parts or [_decode_pressure(_EMPTY, _no_deserialize)]
    count('pressures.undecodable', sum(d.undecodable for d in parts))
    log_ns = np.concatenate([d.log_ns for d in parts])
    order = np.argsort(log_ns, kind='stable')
    log_ns = log_ns[order]
    cnt = np.concatenate([d.count for d in parts])[order]
    vals = np.concatenate([d.values for d in parts])[order]
    six = cnt == PRESSURE_COUNT
    ok = six & np.all(np.isfinite(vals), axis=1)
    count('pressures.length', int((~six).sum()))
    count('pressures.nonfinite', int((six & ~ok).sum()))
    return PressureStream(t_log=ns_to_s(log_ns[ok]), data=vals[ok])


def _scaled(progress: Progress, k: int, n: int) -> Progress:
    return lambda f: progress((k + f) / n)


def _deserializer(reader: AnyReader, msgtype: str) -> Deserialize:
    store = reader.typestore
    return lambda raw: store.deserialize_cdr(raw, msgtype)


def _rosbags_batches(reader: AnyReader, conns: list[Any], wanted: Mapping[tuple[str, str], str], sink: Sink, progress: Progress | None) -> None:
    """Pass the contract messages to `sink` through rosbags' own iterator, one batch per stream."""
    logs: dict[str, list[int]] = {name: [] for name in wanted.values()}
    datas: dict[str, list[bytes]] = {name: [] for name in wanted.values()}
    total = max(1, sum(c.msgcount for c in conns))
    for k, (conn, t, raw) in enumerate(reader.messages(connections=conns)):
        name = wanted[(conn.topic, conn.msgtype)]
        logs[name].append(t)
        datas[name].append(raw)
        if progress is not None and k % 20000 == 0:
            progress(0.9 * k / total)
    for name in wanted.values():
        sink(name, _Batch.from_messages(logs[name], datas[name]))


# --------------------------------------------------------------------------- writing


_INFINITE = QosTime(9223372036, 854775807)
SENSOR_QOS = Qos(
    history=QosHistory.UNKNOWN, depth=0, reliability=QosReliability.BEST_EFFORT,
    durability=QosDurability.VOLATILE, deadline=_INFINITE, lifespan=_INFINITE,
    liveliness=QosLiveliness.AUTOMATIC, liveliness_lease_duration=_INFINITE,
    avoid_ros_namespace_conventions=False,
)
"""The offered QoS `ros2 bag record` stores for a sensor-data publisher (history/depth are not discovered)."""

ExtraMessage = tuple[str, str, float, Union[object, bytes]]
"""An extra message to write: (topic, message type, log time [s], rosbags message object or CDR bytes)."""


def _imu_frame_id(name: str) -> str:
    return f'imu_{name}'


def encode_imus(t_stamp: ArrayLike, quat: ArrayLike, gyro: ArrayLike, accel: ArrayLike, frame_id: str) -> list[bytes]:
    """CDR (little-endian) sensor_msgs/msg/Imu messages, byte-identical to rosbags' serialize_cdr; zero covariances."""
    ns = s_to_ns(np.asarray(t_stamp, dtype=np.float64).reshape(-1))
    n = ns.shape[0]
    label = frame_id.encode() + b'\x00'
    body = (12 + len(label) + 7) // 8 * 8
    dtype = np.dtype({
        'names': ['enc', 'sec', 'nsec', 'slen', 'label', 'vals'],
        'formats': ['<u4', '<i4', '<u4', '<u4', f'S{len(label)}', ('<f8', (37,))],
        'offsets': [0, 4, 8, 12, 16, 4 + body],
        'itemsize': 4 + body + _IMU_TAIL,
    })
    sec = ns // 1_000_000_000
    if n and (sec.min() < -(2**31) or sec.max() >= 2**31):
        raise ValueError('header stamps must fit builtin_interfaces/Time (int32 seconds)')
    rec = np.zeros(n, dtype=dtype)
    rec['enc'] = 0x0100  # bytes 00 01 00 00: CDR little-endian
    rec['sec'] = sec
    rec['nsec'] = ns % 1_000_000_000
    rec['slen'] = len(label)
    rec['label'] = label
    vals = np.zeros((n, 37))
    vals[:, 0:4] = _array(quat, (n, 4), 'quat')
    vals[:, 13:16] = _array(gyro, (n, 3), 'gyro')
    vals[:, 25:28] = _array(accel, (n, 3), 'accel')
    rec['vals'] = vals
    raw = rec.tobytes()
    size = dtype.itemsize
    return [raw[i * size:(i + 1) * size] for i in range(n)]


def encode_pressures(data: ArrayLike) -> list[bytes]:
    """CDR (little-endian) std_msgs/msg/Float64MultiArray messages with an empty layout, as serialize_cdr makes them."""
    d = np.ascontiguousarray(data, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f'pressure data: expected (N, k), got {d.shape}')
    n, k = d.shape
    head = b'\x00\x01\x00\x00' + struct.pack('<III', 0, 0, k) + (b'\x00' * 4 if k else b'')
    return [head + row.tobytes() for row in d]


class BagWriter:
    """Write a contract bag as `ros2 bag record` on Jazzy does: rosbag2 metadata version 9 with metadata.yaml,
    mcap (zstd-compressed chunks when `compress`) or sqlite3 storage, messages in log-time order.

    The five contract topics get their connections first, in a fixed order, so
    equal input gives byte-identical bags (the containers hold no creation time;
    the mcap header names the rosbags version). Use as a context manager; on an
    exception the partly written bag is removed.
    """

    def __init__(self, path: str | Path, topics: Topics = Topics(), storage: Storage = 'mcap', compress: bool = True) -> None:
        self.path = Path(path)
        if storage not in ('mcap', 'sqlite3'):
            raise ValueError(f"storage must be 'mcap' or 'sqlite3', not {storage!r}")
        if self.path.exists():
            raise BagError(f'{self.path}: exists already, not overwriting')
        plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
        self.topics = topics
        self._writer = Writer(self.path, version=9, storage_plugin=plugin)
        if storage == 'mcap' and compress:
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._writer.open()
        self._connections: dict[tuple[str, str], object] = {}
        self._last_ns = -1
        for _, topic, msgtype in topics.streams():
            self._connection(topic, msgtype)

    def _connection(self, topic: str, msgtype: str) -> object:
        key = (topic, msgtype)
        conn = self._connections.get(key)
        if conn is None:
            qos = [SENSOR_QOS] if msgtype in (IMU_TYPE, PRESSURE_TYPE) else []
            conn = self._writer.add_connection(topic, msgtype, typestore=TYPESTORE, offered_qos_profiles=qos)
            self._connections[key] = conn
        return conn

    def write_raw(self, topic: str, msgtype: str, log_ns: int, data: bytes) -> None:
        """Write one serialized (CDR) message at log time `log_ns` [ns]; log times must not decrease."""
        if log_ns < self._last_ns:
            raise ValueError(f'{topic}: log time {log_ns} ns is before the previous message ({self._last_ns} ns)')
        if log_ns < 0:
            raise ValueError(f'{topic}: negative log time {log_ns} ns')
        self._writer.write(self._connection(topic, msgtype), int(log_ns), data)  # type: ignore[arg-type]
        self._last_ns = int(log_ns)

    def write_message(self, topic: str, msgtype: str, t_log: float, msg: object | bytes) -> None:
        """Write a rosbags message object (or CDR bytes) of type `msgtype` at log time t_log [s]."""
        raw = msg if isinstance(msg, (bytes, bytearray, memoryview)) else bytes(TYPESTORE.serialize_cdr(msg, msgtype))
        self.write_raw(topic, msgtype, int(s_to_ns(t_log)), bytes(raw))

    def write_imu(self, name: str, t_log: float, t_stamp: float, quat: ArrayLike, gyro: ArrayLike, accel: ArrayLike) -> None:
        """Write one IMU sample of stream `name` (times [s], quat xyzw, gyro rad/s, accel m/s^2)."""
        (raw,) = encode_imus([t_stamp], np.reshape(quat, (1, 4)), np.reshape(gyro, (1, 3)), np.reshape(accel, (1, 3)), _imu_frame_id(name))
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


def write_bag(
    path: str | Path,
    imus: Mapping[str, ImuStream],
    pressures: PressureStream,
    topics: Topics = Topics(),
    storage: Storage = 'mcap',
    extra: Iterable[ExtraMessage] | None = None,
    *,
    compress: bool = True,
) -> Path:
    """Write the streams (and `extra` messages) to a new bag at `path`, all in log-time order; returns the path.

    Ties in log time keep the order cabin, boom, stick, bucket, pressures, extra.
    IMU frame_ids are 'imu_<name>', covariances zero, pressure layouts empty.
    """
    entries: list[tuple[str, str, NDArray[np.int64], list[bytes]]] = []
    for name in IMU_NAMES:
        if name not in imus:
            raise ValueError(f'write_bag: no {name} IMU stream')
        s = imus[name]
        entries.append((topics.imu(name), IMU_TYPE, s_to_ns(s.t_log), encode_imus(s.t_stamp, s.quat, s.gyro, s.accel, _imu_frame_id(name))))
    entries.append((topics.pressures, PRESSURE_TYPE, s_to_ns(pressures.t_log), encode_pressures(pressures.data)))
    for topic, msgtype, t_log, msg in extra or ():
        raw = msg if isinstance(msg, (bytes, bytearray, memoryview)) else TYPESTORE.serialize_cdr(msg, msgtype)
        entries.append((topic, msgtype, s_to_ns([t_log]), [bytes(raw)]))
    which = np.concatenate([np.full(len(e[3]), k, dtype=np.int64) for k, e in enumerate(entries)])
    index = np.concatenate([np.arange(len(e[3]), dtype=np.int64) for e in entries])
    log_ns = np.concatenate([e[2] for e in entries])
    order = np.argsort(log_ns, kind='stable')
    with BagWriter(path, topics, storage, compress) as writer:
        for k in order:
            topic, msgtype, _, raws = entries[which[k]]
            writer.write_raw(topic, msgtype, int(log_ns[k]), raws[index[k]])
    return Path(path)


__all__ = [
    'IMU_TYPE', 'PRESSURE_TYPE', 'SENSOR_QOS', 'TYPESTORE', 'BagData', 'BagError', 'BagWriter', 'ExtraMessage',
    'ImuStream', 'PressureStream', 'Topics', 'encode_imus', 'encode_pressures', 'ns_to_s', 'read_bag', 's_to_ns',
    'write_bag',
]
