"""The one CDR codec of the suite's fixed-layout messages: sensor_msgs/msg/Imu,
std_msgs/msg/Float64MultiArray and rosgraph_msgs/msg/Clock (ROS 2 Jazzy definitions).

Every place that touches these messages' bytes uses it: the bag reader (whole
streams at once, with numpy), the bag writer and the soak (encoders), the
nodes (one message at a time, with struct: numpy costs ~150 µs per call, struct
~3). Both decoders apply the same layout rules (`_imu_fast` and the vectorised
form of the same checks; the tests prove they accept the same messages).

The layouts, after the 4-byte encapsulation header (00 01 00 00 little-endian;
alignment counts from the end of the header):
- Imu: stamp (int32 sec, uint32 nanosec), frame_id (uint32 length with the
  NUL, bytes, NUL), padding to 8, then 37 float64: orientation xyzw, 9
  covariances, angular velocity, 9, linear acceleration, 9.
- Float64MultiArray: layout.dim (uint32 count, per dimension a label string and
  uint32 size, stride), uint32 data_offset, data (uint32 count, padding to 8
  when not empty, float64 values).
- Clock: int32 sec, uint32 nanosec.

A message outside the fast layout (big-endian, a frame_id or label that is not
plain ASCII or has no NUL, an odd size) goes to the caller's deserializer
(rosbags' in the reader, rclpy's in the nodes), which decides; whatever that
refuses is undecodable. Up to 3 trailing padding bytes are accepted, as by
rosbags and rclpy.
"""
from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from excavator_payload.bags.streams import FloatArray, s_to_ns
from excavator_payload.samples import PRESSURE_COUNT
from excavator_payload.topics import IMU_TYPE, PRESSURE_TYPE

CLOCK_TYPE = 'rosgraph_msgs/msg/Clock'
JAZZY_HASHES = {
    IMU_TYPE: 'RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b',
    PRESSURE_TYPE: 'RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f',
    CLOCK_TYPE: 'RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564',
}
"""The RIHS01 type hashes of the Jazzy definitions whose layout this codec knows: a bag whose
definition of a type hashes otherwise is decoded by its own definition, message by message."""

Deserialize = Callable[[bytes], Any]
"""CDR bytes -> a message object with the ROS field names (rosbags' or rclpy's); raises if it
cannot."""
ImuValues = tuple[int, int, tuple[float, ...]]
"""One decoded Imu: stamp sec, stamp nanosec, (quat x y z w, gyro x y z, accel x y z)."""

LITTLE_ENDIAN = b'\x00\x01\x00\x00'
_PADDING = 3
_IMU_TAIL = 37 * 8
_IMU_PICK = np.array([0, 1, 2, 3, 13, 14, 15, 25, 26, 27], dtype=np.int64)
_IMU_HEAD = struct.Struct('<iII')
_IMU_VALUES = struct.Struct('<4d72x3d72x3d')
_FRAME_ID_MAX = 64
"""Longer frame_ids are checked by the deserializer (the numpy check gathers this many bytes)."""
_U32 = struct.Struct('<I')
_SIX = struct.Struct('<6d')
_CLOCK = struct.Struct('<4siI')
_STAMP = struct.Struct('<iI')
_PRESSURE_ITEMS = np.arange(PRESSURE_COUNT, dtype=np.int64)
_HEAD3 = np.arange(3, dtype=np.int64)
_HIGH_BITS = np.array([int.from_bytes(b'\x80' * k + bytes(8 - k), 'little') for k in range(9)],
                      dtype=np.uint64)
"""The high bits of the first k bytes of a little-endian 8-byte word, k = 0..8."""


class Undecodable(ValueError):
    """A message that neither the fast layout nor the deserializer can decode."""


# --------------------------------------------------------------------------- layout rules


def _imu_body(slen: Any) -> Any:
    """Offset of orientation in the message, for frame_id length(s) `slen` (with the NUL)."""
    return 4 + (12 + slen + 7) // 8 * 8


def _fits(length: Any, expect: Any) -> Any:
    return (length >= expect) & (length <= expect + _PADDING)


def _little(raw: Any) -> bool:
    return len(raw) >= 4 and raw[0] == 0 and raw[1] == 1


def _layout_end(view: Any) -> int:
    """Body offset just past MultiArrayLayout.dim of one message (bytes-like), or -1 when the
    dimensions do not fit or a label is not NUL-terminated ASCII (the deserializer decides)."""
    limit = len(view) - 4
    (ndim,) = _U32.unpack_from(view, 4)
    p = 4
    for _ in range(ndim):
        p = (p + 3) & ~3
        if p + 4 > limit:
            return -1
        (slen,) = _U32.unpack_from(view, 4 + p)
        label = 4 + p + 4
        if slen < 1 or p + 4 + slen > limit or view[label + slen - 1] != 0:
            return -1
        if not bytes(view[label:label + slen - 1]).isascii():
            return -1
        p = ((p + 4 + slen + 3) & ~3) + 8
        if p > limit:
            return -1
    return p


def _data_position(dims_end: Any) -> tuple[Any, Any]:
    """(body offset of the data count, body offset of the first value) after the dimensions."""
    cpos = ((dims_end + 3) & ~3) + 4
    return cpos, (cpos + 4 + 7) // 8 * 8


def _data_size(cpos: Any, dpos: Any, count: Any) -> Any:
    """The size a Float64MultiArray must have (without padding): an empty data sequence is not
    aligned (ints or arrays alike)."""
    return 4 + dpos + 8 * count + (cpos + 4 - dpos) * (count == 0)


# --------------------------------------------------------------------------- one message


def _imu_fast(raw: bytes) -> ImuValues | None:
    """An Imu in the fast layout, or None when it is not in it."""
    if len(raw) < 16 or raw[0] != 0 or raw[1] != 1:
        return None
    sec, nsec, slen = _IMU_HEAD.unpack_from(raw, 4)
    body = _imu_body(slen)
    if slen < 1 or slen > _FRAME_ID_MAX or not _fits(len(raw), body + _IMU_TAIL):
        return None
    if raw[15 + slen] != 0 or not raw[16:15 + slen].isascii():
        return None
    return sec, nsec, _IMU_VALUES.unpack_from(raw, body)


def _pressure_fast(raw: bytes) -> tuple[float, ...] | None:
    """The data of a Float64MultiArray in the fast layout, or None when it is not in it."""
    if len(raw) < 16 or raw[0] != 0 or raw[1] != 1:
        return None
    dims_end = 4 if _U32.unpack_from(raw, 4)[0] == 0 else _layout_end(raw)
    if dims_end < 0:
        return None
    cpos, dpos = _data_position(dims_end)
    if cpos + 4 > len(raw) - 4:
        return None
    (count,) = _U32.unpack_from(raw, 4 + cpos)
    if not _fits(len(raw), _data_size(cpos, dpos, count)):
        return None
    if count == PRESSURE_COUNT:
        return _SIX.unpack_from(raw, 4 + dpos)
    if count == 0:
        return ()
    return struct.unpack_from(f'<{count}d', raw, 4 + dpos)


def _deserialized(raw: bytes, deserialize: Deserialize) -> Any:
    try:
        return deserialize(raw)
    except Exception:  # noqa: BLE001 - any failure of the deserializer: the message is undecodable
        raise Undecodable('undecodable') from None


def _imu_fields(msg: Any) -> ImuValues:
    o, w, a = msg.orientation, msg.angular_velocity, msg.linear_acceleration
    values = (o.x, o.y, o.z, o.w, w.x, w.y, w.z, a.x, a.y, a.z)
    stamp = msg.header.stamp
    return int(stamp.sec), int(stamp.nanosec), tuple(float(v) for v in values)


def decode_imu(raw: bytes, deserialize: Deserialize) -> ImuValues:
    """One Imu message from its CDR bytes; Undecodable if neither the layout nor `deserialize`
    fit."""
    fast = _imu_fast(raw)
    if fast is not None:
        return fast
    return _imu_fields(_deserialized(raw, deserialize))


def decode_pressure(raw: bytes, deserialize: Deserialize) -> tuple[float, ...]:
    """The `data` of one Float64MultiArray (any length); Undecodable as decode_imu."""
    fast = _pressure_fast(raw)
    if fast is not None:
        return fast
    return tuple(float(v) for v in _deserialized(raw, deserialize).data)


def decode_clock(raw: bytes, deserialize: Deserialize) -> tuple[int, int]:
    """(sec, nanosec) of one rosgraph_msgs/Clock; Undecodable as decode_imu."""
    if _little(raw) and _fits(len(raw), 12):
        sec, nsec = _STAMP.unpack_from(raw, 4)
        return sec, nsec
    clock = _deserialized(raw, deserialize).clock
    return int(clock.sec), int(clock.nanosec)


# --------------------------------------------------------------------------- many messages


@dataclass
class Serialized:
    """Serialized messages of one stream: message i is buf[starts[i]:starts[i] + lens[i]],
    logged at log_ns[i]."""

    buf: NDArray[np.uint8]
    starts: NDArray[np.int64]
    lens: NDArray[np.int64]
    log_ns: NDArray[np.int64]

    @staticmethod
    def of(log_ns: Sequence[int] | NDArray[np.int64], datas: Sequence[bytes]) -> Serialized:
        """The messages `datas` logged at `log_ns`, in one buffer."""
        n = len(datas)
        lens = np.fromiter(map(len, datas), dtype=np.int64, count=n)
        starts = np.zeros(n, dtype=np.int64)
        if n > 1:
            np.cumsum(lens[:-1], out=starts[1:])
        buf = np.frombuffer(b''.join(datas), dtype=np.uint8)
        return Serialized(buf, starts, lens, np.fromiter(log_ns, dtype=np.int64, count=n))

    def __len__(self) -> int:
        return int(self.starts.shape[0])

    def message(self, i: int) -> bytes:
        s = int(self.starts[i])
        return self.buf[s:s + int(self.lens[i])].tobytes()


@dataclass
class ImuColumns:
    """Decoded Imu messages (the undecodable ones left out): log times, stamps, (N, 10) values
    (quat xyzw, gyro, accel); how many were undecodable and how many went to the deserializer."""

    log_ns: NDArray[np.int64]
    sec: NDArray[np.int64]
    nsec: NDArray[np.int64]
    values: FloatArray
    undecodable: int
    fallback: int


@dataclass
class PressureColumns:
    """Decoded Float64MultiArray messages: log times, value counts, (N, 6) values (NaN unless
    the message holds 6); undecodable and fallback counts as ImuColumns."""

    log_ns: NDArray[np.int64]
    count: NDArray[np.int64]
    values: FloatArray
    undecodable: int
    fallback: int


def gather(buf: NDArray[np.uint8], pos: NDArray[np.int64], dtype: str,
           items: NDArray[np.int64] | None = None) -> np.ndarray:
    """Values of `dtype` at byte offsets pos (N,), or (N, len(items)) at pos + items * itemsize.

    The buffer is viewed as one value starting at every byte (a stride of one byte), so an
    offset, aligned or not, is one index of one numpy gather. With items, the bytes from the
    first item to the last are copied as one block per offset (the few items of a message's
    layout lie close together) and the items taken from the blocks. The caller guarantees every
    read lies inside the buffer.
    """
    dt = np.dtype(dtype)
    data = np.ascontiguousarray(buf)
    if items is None:
        return _strided(data, dt)[pos]
    picks = np.asarray(items, dtype=np.int64).reshape(-1)
    if picks.size == 0:
        return np.empty((pos.shape[0], 0), dtype=dt)
    first = int(picks.min())
    count = int(picks.max()) - first + 1
    block = _strided(data, np.dtype(f'V{count * dt.itemsize}'))[pos + first * dt.itemsize]
    rows = block.view(dt).reshape(-1, count)
    if count == picks.size and bool(np.all(picks == np.arange(first, first + count))):
        return rows
    return np.take(rows, picks - first, axis=1)


def _strided(data: NDArray[np.uint8], dt: np.dtype) -> np.ndarray:
    """The contiguous bytes `data` as one value of `dt` starting at every byte."""
    return np.ndarray((max(data.shape[0] - dt.itemsize + 1, 0),), dtype=dt, buffer=data,
                      strides=(1,))


def _narrowed(keep: NDArray[np.bool_], *arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    """The arrays' rows where `keep` holds: the arrays themselves when it holds for all (the
    common case, no copies)."""
    if bool(keep.all()):
        return arrays
    return tuple(a[keep] for a in arrays)


def _ascii_frame_ids(buf: NDArray[np.uint8], s: NDArray[np.int64],
                     slen: NDArray[np.int64]) -> NDArray[np.bool_]:
    """Whether each frame_id (slen - 1 bytes at s + 16, slen <= _FRAME_ID_MAX) is plain ASCII: no
    byte with its high bit set, tested 8 bytes at a time. Each message holds the Imu layout's
    tail after its frame_id, so the words read past a short frame_id lie inside it."""
    words = -(-(int(slen.max(initial=1)) - 1) // 8)
    if words <= 0:
        return np.ones(s.shape[0], dtype=bool)
    w = np.arange(words, dtype=np.int64)
    valid = np.clip((slen - 1)[:, None] - 8 * w[None, :], 0, 8)
    high = gather(buf, s + 16, '<u8', w) & _HIGH_BITS[valid]
    ascii_only: NDArray[np.bool_] = ~high.any(axis=1)
    return ascii_only


def _frame_ids_ok(buf: NDArray[np.uint8], s: NDArray[np.int64],
                  slen: NDArray[np.int64]) -> NDArray[np.bool_]:
    """Whether each frame_id (slen bytes at s + 16, slen <= _FRAME_ID_MAX) is plain ASCII ending
    in its NUL. A stream's messages mostly carry one frame_id: when they all hold the same bytes
    as the first, and it is good, one comparison says so."""
    n = s.shape[0]
    if n and bool(np.all(slen == slen[0])):
        size = int(slen[0])
        ids = _strided(np.ascontiguousarray(buf), np.dtype(f'V{size}'))[s + 16]
        first = ids[0].tobytes()
        if first[-1] == 0 and first[:-1].isascii() and bool(np.all(ids == ids[0])):
            return np.ones(n, dtype=bool)
    ok: NDArray[np.bool_] = (buf[s + 15 + slen] == 0) & _ascii_frame_ids(buf, s, slen)
    return ok


def decode_imus(msgs: Serialized, deserialize: Deserialize, vectorised: bool = True) -> ImuColumns:
    """Decode Imu messages: numpy for the fast layout, `deserialize` for the rest
    (for all of them when not `vectorised`: a bag's own definition, or the tests' reference)."""
    n = len(msgs)
    buf, starts, lens = msgs.buf, msgs.starts, msgs.lens
    sel = np.arange(0)
    if vectorised and n:
        sel = np.arange(n)
        sel, s = _narrowed(lens >= 16, sel, starts)
        sel, s = _narrowed((buf[s] == 0) & (buf[s + 1] == 1), sel, s)
        head = gather(buf, s + 4, '<u4', _HEAD3)  # sec, nanosec, frame_id length
        slen = head[:, 2].astype(np.int64)
        body = _imu_body(slen)
        keep = (slen >= 1) & (slen <= _FRAME_ID_MAX) & _fits(lens[sel], body + _IMU_TAIL)
        sel, s, body, head, slen = _narrowed(keep, sel, s, body, head, slen)
        sel, s, body, head = _narrowed(_frame_ids_ok(buf, s, slen), sel, s, body, head)
        fast_sec = head[:, 0].view(np.int32).astype(np.int64)
        fast_nsec = head[:, 1].astype(np.int64)
        fast_values = gather(buf, s + body, '<f8', _IMU_PICK)
        if sel.shape[0] == n:  # every message in the layout (the common case): no copies
            return ImuColumns(msgs.log_ns, fast_sec, fast_nsec, fast_values, 0, 0)
    sec = np.zeros(n, dtype=np.int64)
    nsec = np.zeros(n, dtype=np.int64)
    values = np.zeros((n, 10))
    done = np.zeros(n, dtype=bool)
    if sel.shape[0]:
        sec[sel] = fast_sec
        nsec[sel] = fast_nsec
        values[sel] = fast_values
        done[sel] = True
    bad = np.zeros(n, dtype=bool)
    for i in np.nonzero(~done)[0]:
        try:
            msg = _deserialized(msgs.message(int(i)), deserialize)
            sec[i], nsec[i], values[i] = _imu_fields(msg)
        except Undecodable:
            bad[i] = True
    keep = ~bad
    return ImuColumns(msgs.log_ns[keep], sec[keep], nsec[keep], values[keep], int(bad.sum()),
                      int((~done).sum()))


def decode_pressures(msgs: Serialized, deserialize: Deserialize,
                     vectorised: bool = True) -> PressureColumns:
    """Decode Float64MultiArray messages: numpy for the fast layout, `deserialize` for the rest."""
    n = len(msgs)
    buf, starts, lens = msgs.buf, msgs.starts, msgs.lens
    sel = np.arange(0)
    if vectorised and n:
        sel = np.arange(n)
        sel, s = _narrowed(lens >= 16, sel, starts)
        sel, s = _narrowed((buf[s] == 0) & (buf[s + 1] == 1), sel, s)
        ndim = gather(buf, s + 4, '<u4')
        dims_end = np.full(sel.shape[0], 4, dtype=np.int64)
        for k in np.nonzero(ndim != 0)[0]:  # a filled layout: its labels are walked (rare, cheap)
            dims_end[k] = _layout_end(buf[s[k]:s[k] + lens[sel[k]]])
        sel, s, dims_end = _narrowed(dims_end >= 0, sel, s, dims_end)
        cpos, dpos = _data_position(dims_end)
        sel, s, cpos, dpos = _narrowed(cpos + 4 <= lens[sel] - 4, sel, s, cpos, dpos)
        cnt = gather(buf, s + 4 + cpos, '<u4').astype(np.int64)
        keep = _fits(lens[sel], _data_size(cpos, dpos, cnt))
        sel, s, cnt, dpos = _narrowed(keep, sel, s, cnt, dpos)
        six = cnt == PRESSURE_COUNT
        if sel.shape[0] == n and bool(six.all()):  # the common case: no copies
            return PressureColumns(msgs.log_ns, cnt, gather(buf, s + 4 + dpos, '<f8',
                                                             _PRESSURE_ITEMS), 0, 0)
    count = np.zeros(n, dtype=np.int64)
    values = np.full((n, PRESSURE_COUNT), np.nan)
    done = np.zeros(n, dtype=bool)
    if sel.shape[0]:
        count[sel] = cnt
        values[sel[six]] = gather(buf, s[six] + 4 + dpos[six], '<f8', _PRESSURE_ITEMS)
        done[sel] = True
    bad = np.zeros(n, dtype=bool)
    for i in np.nonzero(~done)[0]:
        try:
            msg = _deserialized(msgs.message(int(i)), deserialize)
            data = np.asarray(msg.data, dtype=np.float64)
        except Undecodable:
            bad[i] = True
            continue
        count[i] = data.size
        if data.size == PRESSURE_COUNT:
            values[i] = data.reshape(-1)
    keep = ~bad
    return PressureColumns(msgs.log_ns[keep], count[keep], values[keep], int(bad.sum()),
                           int((~done).sum()))


# --------------------------------------------------------------------------- encoding


def encode_imus(t_stamp: ArrayLike, quat: ArrayLike, gyro: ArrayLike, accel: ArrayLike,
                frame_id: str) -> list[bytes]:
    """Little-endian CDR Imu messages, byte for byte what rosbags' and rclpy's serializers make
    of them, with zero covariances; header stamps from float seconds."""
    ns = s_to_ns(np.asarray(t_stamp, dtype=np.float64).reshape(-1))
    n = ns.shape[0]
    label = frame_id.encode() + b'\x00'
    body = _imu_body(len(label))
    dtype = np.dtype({
        'names': ['enc', 'sec', 'nsec', 'slen', 'label', 'vals'],
        'formats': ['S4', '<i4', '<u4', '<u4', f'S{len(label)}', ('<f8', (37,))],
        'offsets': [0, 4, 8, 12, 16, body],
        'itemsize': body + _IMU_TAIL,
    })
    sec = ns // 1_000_000_000
    if n and (sec.min() < -(2**31) or sec.max() >= 2**31):
        raise ValueError('header stamps must fit builtin_interfaces/Time (int32 seconds)')
    rec = np.zeros(n, dtype=dtype)
    rec['enc'] = LITTLE_ENDIAN
    rec['sec'] = sec
    rec['nsec'] = ns % 1_000_000_000
    rec['slen'] = len(label)
    rec['label'] = label
    vals = np.zeros((n, 37))
    vals[:, 0:4] = _shaped(quat, (n, 4), 'quat')
    vals[:, 13:16] = _shaped(gyro, (n, 3), 'gyro')
    vals[:, 25:28] = _shaped(accel, (n, 3), 'accel')
    rec['vals'] = vals
    raw = rec.tobytes()
    size = dtype.itemsize
    return [raw[i * size:(i + 1) * size] for i in range(n)]


def _shaped(value: ArrayLike, shape: tuple[int, int], what: str) -> FloatArray:
    a = np.asarray(value, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f'{what}: expected shape {shape}, got {a.shape}')
    return a


def encode_pressures(data: ArrayLike) -> list[bytes]:
    """Little-endian CDR Float64MultiArray messages with an empty layout, one per row of `data`
    (N, k), as the serializers make them."""
    d = np.ascontiguousarray(data, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f'pressure data: expected (N, k), got {d.shape}')
    k = d.shape[1]
    head = LITTLE_ENDIAN + struct.pack('<III', 0, 0, k) + (b'\x00' * 4 if k else b'')
    return [head + row.tobytes() for row in d]


def encode_clock(t_ns: int) -> bytes:
    """A little-endian CDR rosgraph_msgs/Clock at `t_ns` [ns]."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return _CLOCK.pack(LITTLE_ENDIAN, sec, nsec)


__all__ = [
    'CLOCK_TYPE', 'JAZZY_HASHES', 'Deserialize', 'ImuColumns', 'ImuValues', 'PressureColumns',
    'Serialized', 'Undecodable', 'decode_clock', 'decode_imu', 'decode_imus', 'decode_pressure',
    'decode_pressures', 'encode_clock', 'encode_imus', 'encode_pressures', 'gather',
]
