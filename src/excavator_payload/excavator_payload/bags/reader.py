"""Reading contract bags: the five sensor streams of a rosbag2 bag, through rosbags.

rosbags' rosbag2 Reader opens the bag (a directory with metadata.yaml, split
over any number of storage files, compressed by file or by message, mcap or
sqlite3; or a bare .mcap/.db3) and yields the raw messages of the contract
topics' connections. Only those connections are looked at: other topics
(services' events among them) are never decoded, nor are their definitions
parsed. The codec decodes each connection's messages in batches with numpy,
message by message only what is outside its layout (`engine='rosbags'`
deserializes every message with rosbags instead: the tests' reference).

MCAP storage (not compressed by message) is scanned record by record, as
rosbags' `McapReader.messages_scan` does (it also reads chunks without message
index, which rosbags' indexed reader skips), but a chunk at a time: each chunk
is decompressed by rosbags, its message records are located in one pass over
their headers, and each connection's messages go to the codec as offsets into
the chunk's bytes, never as one bytes object each (0.03 s for the 88 000
messages of the shipped cycles bag, against 0.15 s for rosbags' scan). Every
message a connection lists must be read: a storage that yields fewer is a
BagError, never a silently shorter stream. Other storages (sqlite3, MCAP
compressed by message) are read through rosbags' message iterator, the
messages packed a few hundred at a time by C loops (no Python step per message
of ours) and handed to the codec the same way.
"""
from __future__ import annotations

import contextlib
import operator
import struct
from collections.abc import Callable, Iterable, Iterator, Sequence
from itertools import islice
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from rosbags.interfaces import Connection
from rosbags.rosbag2 import Reader
from rosbags.rosbag2.errors import ReaderError
from rosbags.rosbag2.reader import DirectoryReader
from rosbags.rosbag2.storage_mcap import McapReader, decompress, read_exact

from excavator_payload.bags import codec
from excavator_payload.bags.codec import ImuColumns, PressureColumns, Serialized
from excavator_payload.bags.streams import (
    BagData,
    BagError,
    ImuStream,
    PressureStream,
    ns_to_s,
    stamp_to_s,
)
from excavator_payload.bags.typestore import definition_hash, jazzy, own_typestore
from excavator_payload.errors import one_line
from excavator_payload.samples import IMU_NAMES, PRESSURE_COUNT
from excavator_payload.topics import IMU_TYPE, Topics

Progress = Callable[[float], None]
Engine = Literal['auto', 'rosbags']
BATCH = 1 << 14
"""Messages of one connection decoded at a time: only decoded columns stay in memory."""
BLOCK = 1 << 15
"""Messages of all connections read from a storage's message iterator before they are decoded."""
_TAKE = 256
"""Messages taken from the iterator at a time: packed while their bytes are in cache."""
_ID = operator.attrgetter('id')
_LISTED = 6
"""Topics named in the 'no contract topics' error."""

RawMessage = tuple[Connection, int, bytes]


class _Decoder:
    """One contract connection: its messages gathered and decoded batch by batch."""

    def __init__(self, stream: str, connection: Connection, where: str, vectorised: bool) -> None:
        self.stream = stream
        self.connection = connection
        msgtype = connection.msgtype
        digest = definition_hash(connection, where)
        if digest and digest != codec.JAZZY_HASHES[msgtype]:
            own = own_typestore(connection, where)
            self.deserialize: codec.Deserialize = lambda raw: own.deserialize_cdr(raw, msgtype)
            vectorised = False
        else:
            self.deserialize = lambda raw: jazzy().deserialize_cdr(raw, msgtype)
        self.vectorised = vectorised
        self.decode = codec.decode_imus if msgtype == IMU_TYPE else codec.decode_pressures
        self.gathered: _Gathered | None = None
        self.read = 0

    def add(self, batch: Serialized) -> None:
        """Decode messages already in one buffer."""
        assert self.gathered is not None, '_read gives each decoder its stream'
        self.gathered.add(self.decode(batch, self.deserialize, self.vectorised))
        self.read += len(batch)


class _Gathered:
    """One stream's decoded batches, copied into arrays sized for the messages the bag lists as
    they come (so a long bag's columns exist once, not also as batches to concatenate)."""

    def __init__(self, imu: bool) -> None:
        self.imu = imu
        self.capacity = 0
        self.n = 0
        self.arrays: dict[str, np.ndarray] = {}
        self.counts = {'undecodable': 0, 'fallback': 0}

    def add(self, cols: ImuColumns | PressureColumns) -> None:
        m = cols.log_ns.shape[0]
        for name, value in vars(cols).items():
            if name in self.counts:
                self.counts[name] += value
                continue
            have = self.arrays.get(name)
            if have is None or have.shape[0] < self.n + m:
                size = max(self.capacity, self.n + m, 2 * (0 if have is None else have.shape[0]))
                grown = np.empty((size,) + value.shape[1:], dtype=value.dtype)
                if have is not None:
                    grown[:self.n] = have[:self.n]
                self.arrays[name] = have = grown
            have[self.n:self.n + m] = value
        self.n += m

    def columns(self) -> ImuColumns | PressureColumns:
        arrays = {name: a[:self.n] for name, a in self.arrays.items()}
        kind = ImuColumns if self.imu else PressureColumns
        return kind(**arrays, **self.counts)  # type: ignore[arg-type]


def read_bag(path: str | Path, topics: Topics = Topics(), progress: Progress | None = None, *,
             engine: Engine = 'auto') -> BagData:
    """Read the five contract streams of a rosbag2 bag (directory with metadata.yaml, or a bare
    .mcap/.db3).

    Streams come back in log-time order. Bad messages (pressures not of 6 values,
    non-finite values, undecodable) are skipped and counted in `BagData.bad`;
    other topics are ignored. `progress(fraction)` is called as the read goes on.
    Raises BagError (one line: path and reason) for a missing path, something
    that is not a bag, damaged storage, or a contract topic missing, empty or of
    the wrong type.
    """
    p = Path(path)
    if not p.exists():
        raise BagError(f'{p}: no such file or directory')
    try:
        reader = Reader(p)
        reader.open()
    except Exception as exc:  # noqa: BLE001 - every failure of a bag's storage becomes one line
        raise BagError(f'{p}: cannot read bag: {one_line(exc)}') from None
    try:
        return _read(p, reader, topics, progress, engine == 'auto')
    except BagError:
        raise
    except Exception as exc:  # noqa: BLE001 - damage found while reading is one line too
        raise BagError(f'{p}: cannot read bag: {one_line(exc)}') from None
    finally:
        # closing a damaged bag must not hide the reason
        with contextlib.suppress(Exception):
            reader.close()


def _read(p: Path, reader: Reader, topics: Topics, progress: Progress | None,
          vectorised: bool) -> BagData:
    bad: dict[str, int] = {}
    decoders = _decoders(p, reader.connections, topics, vectorised, bad)
    streams: dict[str, _Gathered] = {}
    for d in decoders.values():
        streams.setdefault(d.stream, _Gathered(d.decode is codec.decode_imus))
        streams[d.stream].capacity += d.connection.msgcount
        d.gathered = streams[d.stream]
    conns = [d.connection for d in decoders.values()]
    total = sum(c.msgcount for c in conns)
    if progress is not None:
        progress(0.0)
    if not _mcap_read(reader, decoders, progress, total):
        _collect(reader.messages(connections=conns), decoders, progress, total)
    for d in decoders.values():
        c = d.connection
        if d.read < c.msgcount:
            raise BagError(f'{p}: topic {c.topic}: read {d.read} of the {c.msgcount} messages '
                           'the bag lists')
    parts: dict[str, list[Any]] = {name: [] for name, _, _ in topics.streams()}
    for stream, gathered in streams.items():
        if gathered.arrays:
            parts[stream].append(gathered.columns())
    del streams, decoders
    imus = {name: _imu_stream(name, parts.pop(name), bad) for name in IMU_NAMES}
    pressures = _pressure_stream(parts.pop('pressures'), bad)
    if progress is not None:
        progress(1.0)
    start = float(ns_to_s(reader.start_time))
    end = float(ns_to_s(reader.end_time - 1))  # rosbags reports one past the last message
    return BagData(path=p, imus=imus, pressures=pressures, bad=bad, start=start, end=end)


def _decoders(p: Path, connections: Sequence[Connection], topics: Topics, vectorised: bool,
              bad: dict[str, int]) -> dict[int, _Decoder]:
    """A decoder per contract connection of the right type (by connection id); BagError when a
    contract topic is missing, of another type only, or without messages."""
    by_topic: dict[str, list[Connection]] = {}
    for c in connections:
        by_topic.setdefault(c.topic, []).append(c)
    streams = topics.streams()
    missing = [(topic, msgtype) for _, topic, msgtype in streams if topic not in by_topic]
    if len(missing) == len(streams):
        held = sorted(by_topic)
        listed = ', '.join(held[:_LISTED])
        if len(held) > _LISTED:
            listed += f' and {len(held) - _LISTED} more'
        topic, msgtype = missing[0]
        raise BagError(f'{p}: no contract topics: missing topic {topic} ({msgtype}) and the other '
                       f'{len(missing) - 1}; the bag holds {listed or "no topics"}')
    if missing:
        more = ''
        if len(missing) > 1:
            more = f' and {len(missing) - 1} more ({", ".join(t for t, _ in missing[1:])})'
        raise BagError(f'{p}: missing topic {missing[0][0]} ({missing[0][1]}){more}')
    decoders: dict[int, _Decoder] = {}
    for name, topic, msgtype in streams:
        right = [c for c in by_topic[topic] if c.msgtype == msgtype]
        if not right:
            have = ', '.join(sorted({c.msgtype for c in by_topic[topic]}))
            raise BagError(f'{p}: topic {topic} has type {have}, expected {msgtype}')
        if sum(c.msgcount for c in right) == 0:
            raise BagError(f'{p}: topic {topic} has no messages')
        wrong = sum(c.msgcount for c in by_topic[topic] if c.msgtype != msgtype)
        if wrong:
            bad[f'{name}.wrong_type'] = wrong
        for c in right:
            decoders[c.id] = _Decoder(name, c, str(p), vectorised)
    return decoders


def _collect(messages: Iterable[RawMessage], decoders: dict[int, _Decoder],
             progress: Progress | None, total: int) -> None:
    """Pass the raw messages to their connections' decoders, BLOCK at a time.

    The messages are taken from the iterator _TAKE at a time and packed at once by C loops (zip,
    join, fromiter) while their bytes are still in cache: no Python step per message but
    rosbags' own. A block's packed parts are laid end to end in one buffer and each connection's
    messages in it handed on as offsets, at most BATCH at a time (as the MCAP scan does with its
    chunks)."""
    scale = 0.9 / max(total, 1)
    it = iter(messages)
    done = 0
    parts: list[tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], bytes]] = []
    held = 0
    scratch = _Scratch()
    while taken := list(islice(it, _TAKE)):
        if progress is not None and not parts:
            progress(min(done * scale, 0.9))
        conns, log_ns, raws = zip(*taken, strict=True)
        n = len(raws)
        parts.append((np.fromiter(map(_ID, conns), dtype=np.int64, count=n),
                      np.fromiter(log_ns, dtype=np.int64, count=n),
                      np.fromiter(map(len, raws), dtype=np.int64, count=n), b''.join(raws)))
        del taken, conns, log_ns, raws
        held += n
        if held >= BLOCK:
            _dispatch(parts, decoders, scratch)
            done += held
            parts, held = [], 0
    if parts:
        _dispatch(parts, decoders, scratch)


def _dispatch(parts: list[tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], bytes]],
              decoders: dict[int, _Decoder], scratch: _Scratch) -> None:
    """The packed messages of a block to their decoders (decoded before the next block reuses
    the scratch buffer)."""
    ids, log_ns, lens = (np.concatenate([p[k] for p in parts]) for k in range(3))
    buf = scratch.laid([p[3] for p in parts])
    starts = np.zeros(lens.shape[0], dtype=np.int64)
    np.cumsum(lens[:-1], out=starts[1:])
    for cid, d in decoders.items():
        sel = np.flatnonzero(ids == cid)
        for k in range(0, sel.size, BATCH):
            part = sel[k:k + BATCH]
            d.add(Serialized(buf, starts[part], lens[part], log_ns[part]))


def _mcap_read(reader: Reader, decoders: dict[int, _Decoder], progress: Progress | None,
               total: int) -> bool:
    """Read the contract messages by scanning each MCAP file chunk by chunk (module docstring);
    False, reading nothing, unless the bag's storage is MCAP not compressed by message."""
    storage = reader.storage
    if isinstance(storage, McapReader):
        storages: list[McapReader] = [storage]
    elif (isinstance(storage, DirectoryReader) and reader.compression_mode != 'message'
          and all(isinstance(s, McapReader) for s in storage.storages)):
        storages = [s for s in storage.storages if isinstance(s, McapReader)]
    else:
        return False
    wanted = {(d.connection.topic, d.connection.msgtype): d for d in decoders.values()}
    done = 0
    for s in storages:
        mine = {x.id: wanted[(x.topic, x.msgtype)] for x in s.connections
                if (x.topic, x.msgtype) in wanted}
        for channel, batch in _batches(_mcap_records(s), set(mine)):
            mine[channel].add(batch)
            done += len(batch)
            if progress is not None:
                progress(min(0.9 * done / max(total, 1), 0.9))
    return True


_RECORD = struct.Struct('<BQ')
_CHUNK = struct.Struct('<QQQI')
_U32 = struct.Struct('<I')
_U64 = struct.Struct('<Q')
_MESSAGE_HEAD = 31
"""Bytes of a message record before its data: opcode, record length, channel id, sequence, log
time, publish time."""
_MESSAGE_FIELDS = np.dtype({'names': ['size', 'channel', 'log_ns'],
                            'formats': ['<u8', '<u2', '<i8'], 'offsets': [0, 8, 14],
                            'itemsize': 22})
"""A message record's length, channel id and log time, from the byte after its opcode: copied as
one block of bytes per record."""


def _mcap_records(s: McapReader) -> Iterator[tuple[bytes, NDArray[np.int64]]]:
    """The data section of one MCAP file, in file order: per chunk its decompressed bytes and the
    offsets of its message records; a message record outside chunks alone. Like rosbags' scan, a
    record other than a message's that overruns its chunk (a damaged chunk) ends the scan of the
    file without error: the message counts then tell."""
    bio = s.bio
    assert bio is not None
    bio.seek(s.data_start)
    chunk: bytes | None = None  # the chunk last read, held until its message indexes are read
    index: list[bytes] = []
    while True:
        at_end = bio.tell() >= s.data_end
        head = b'' if at_end else read_exact(bio, 9)
        op, size = (0, 0) if at_end else _RECORD.unpack(head)
        if op == 0x07 and chunk is not None:
            index.append(read_exact(bio, size))
            continue
        if chunk is not None and (at_end or op in (0x05, 0x06)):
            found, complete = _message_records(chunk, index)
            yield chunk, found
            if not complete:
                return
            chunk, index = None, []
        if at_end:
            return
        if op == 0x05:
            if size < 22:
                raise ReaderError(f'Invalid message record length {size}.')
            yield head + read_exact(bio, size), np.zeros(1, dtype=np.int64)
        elif op == 0x06:
            if size < 40:
                raise ReaderError(f'Invalid chunk record length {size} or nested chunk.')
            record = read_exact(bio, size)
            _, _, uncompressed, crc = _CHUNK.unpack_from(record)
            (clen,) = _U32.unpack_from(record, 28)
            compression = record[32:32 + clen].decode()
            (csize,) = _U64.unpack_from(record, 32 + clen)
            begin = 40 + clen
            if begin + csize > size:
                raise ReaderError('Compressed data exceeds its chunk record boundary.')
            chunk = decompress(record[begin:begin + csize], compression, uncompressed, crc)
        else:
            bio.seek(size, 1)


def _message_records(chunk: bytes, index: Sequence[bytes]) -> tuple[NDArray[np.int64], bool]:
    """The offsets of a decompressed chunk's message records and whether its records end where
    it does. The chunk's message indexes (the records after it) give the offsets at once; every
    byte they do not account for is walked record by record, so a message missing from them is
    found all the same."""
    listed = _indexed(chunk, index)
    if listed is None:
        found, stop = _walk(chunk, 0, len(chunk))
        return np.asarray(found, dtype=np.int64), stop == len(chunk)
    offsets, ends = listed
    gaps = np.flatnonzero(np.concatenate([offsets, [len(chunk)]])
                          != np.concatenate([[0], ends]))
    if gaps.size == 0:
        return offsets, True
    bounds = np.concatenate([[0], ends])
    parts = [offsets]
    for g in gaps:
        begin, stop = int(bounds[g]), int(offsets[g]) if g < offsets.size else len(chunk)
        found, reached = _walk(chunk, begin, stop)
        if reached != stop:
            found, reached = _walk(chunk, 0, len(chunk))
            return np.asarray(found, dtype=np.int64), reached == len(chunk)
        parts.append(np.asarray(found, dtype=np.int64))
    return np.sort(np.concatenate(parts)), True


def _indexed(chunk: bytes, index: Sequence[bytes]) -> tuple[NDArray[np.int64],
                                                            NDArray[np.int64]] | None:
    """The message records the indexes list (offsets, sorted, and their ends), None unless they
    are whole message records inside the chunk that do not overlap (a record listed twice
    overlaps itself: the chunk is then walked)."""
    pairs = []
    for rec in index:
        if len(rec) < 6:
            return None
        (length,) = _U32.unpack_from(rec, 2)
        if length % 16 or 6 + length > len(rec):
            return None
        pairs.append(np.frombuffer(rec, dtype='<u8', count=length // 8, offset=6)[1::2])
    if not pairs:
        return None
    end = len(chunk)
    raw = np.sort(np.concatenate(pairs))
    if raw.size == 0 or int(raw[-1]) > end - _MESSAGE_HEAD:
        return None
    offsets = raw.astype(np.int64)
    buf = np.frombuffer(chunk, dtype=np.uint8)
    size = codec.gather(buf, offsets + 1, '<u8')
    if np.any(buf[offsets] != 0x05) or np.any(size < 22) or np.any(size > end):
        return None
    ends = offsets + 9 + size.astype(np.int64)
    if int(ends[-1]) > end or np.any(offsets[1:] < ends[:-1]):
        return None
    return offsets, ends


def _walk(chunk: bytes, pos: int, stop: int) -> tuple[list[int], int]:
    """The offsets of the message records from `pos`, record by record, up to `stop` or the first
    record that overruns it; and where the walk stopped."""
    found: list[int] = []
    unpack = _RECORD.unpack_from
    while pos < stop:
        if pos + 9 > stop:
            raise ReaderError(f'Truncated record at offset {pos}: expected 8 bytes, got '
                              f'{stop - pos - 1}.')
        op, size = unpack(chunk, pos)
        if op == 0x05:
            if size < 22:
                raise ReaderError(f'Invalid message record length {size}.')
            if pos + 9 + size > stop:
                raise ReaderError(f'Truncated record at offset {pos + 31}: expected {size - 22} '
                                  f'bytes, got {stop - pos - 31}.')
            found.append(pos)
        elif op == 0x06:
            raise ReaderError(f'Invalid chunk record length {size} or nested chunk.')
        pos += 9 + size
    return found, pos


def _batches(records: Iterable[tuple[bytes, NDArray[np.int64]]],
             channels: set[int]) -> Iterator[tuple[int, Serialized]]:
    """The wanted channels' messages, at most BATCH of a channel at a time: the chunks' bytes
    laid end to end until they hold BATCH messages, the messages' fields read with numpy. The
    batches of a group of chunks share one buffer, reused by the next group: each batch must be
    decoded before the next group is taken (as _mcap_read does)."""
    held: list[tuple[bytes, NDArray[np.int64]]] = []
    scratch = _Scratch()
    count = 0
    for chunk, found in records:
        held.append((chunk, found))
        count += len(found)
        if count >= BATCH:
            yield from _split(held, channels, scratch)
            held, count = [], 0
    if held:
        yield from _split(held, channels, scratch)


class _Scratch:
    """The buffer a group of chunks is laid end to end in, reused group after group: its memory
    is paged in once per read, not once per group (as a join's bytes each are)."""

    def __init__(self) -> None:
        self.buf = np.empty(0, dtype=np.uint8)

    def laid(self, chunks: Sequence[bytes]) -> NDArray[np.uint8]:
        if len(chunks) == 1:
            return np.frombuffer(chunks[0], dtype=np.uint8)
        total = sum(map(len, chunks))
        if self.buf.shape[0] < total:
            self.buf = np.empty(total + total // 4, dtype=np.uint8)
        at = 0
        for chunk in chunks:
            self.buf[at:at + len(chunk)] = np.frombuffer(chunk, dtype=np.uint8)
            at += len(chunk)
        return self.buf[:total]


def _split(held: list[tuple[bytes, NDArray[np.int64]]], channels: set[int],
           scratch: _Scratch) -> Iterator[tuple[int, Serialized]]:
    shift = np.cumsum([0] + [len(chunk) for chunk, _ in held[:-1]])
    at = np.concatenate([found + k
                         for (_, found), k in zip(held, shift, strict=True)])
    buf = scratch.laid([chunk for chunk, _ in held])
    head = codec.gather(buf, at + 1, f'V{_MESSAGE_FIELDS.itemsize}').view(_MESSAGE_FIELDS)
    size = head['size'].astype(np.int64)
    channel = head['channel']
    log_ns = head['log_ns']
    for c in sorted(channels):
        sel = np.flatnonzero(channel == c)
        for k in range(0, sel.size, BATCH):
            part = sel[k:k + BATCH]
            yield c, Serialized(buf, at[part] + _MESSAGE_HEAD, size[part] - 22, log_ns[part])


def _counted(bad: dict[str, int], key: str, n: int) -> None:
    if n:
        bad[key] = bad.get(key, 0) + n


def _imu_stream(name: str, parts: list[ImuColumns], bad: dict[str, int]) -> ImuStream:
    """One IMU's decoded batches, sorted by log time (stable), non-finite samples dropped."""
    if not parts:
        parts = [codec.decode_imus(Serialized.of([], []), _nothing)]
    _counted(bad, f'{name}.undecodable', sum(d.undecodable for d in parts))
    log_ns, ordered = _in_log_order(_joined([d.log_ns for d in parts]))
    sec = ordered(_joined([d.sec for d in parts]))
    nsec = ordered(_joined([d.nsec for d in parts]))
    vals = ordered(_joined([d.values for d in parts]))
    ok = np.all(np.isfinite(vals), axis=1)
    _counted(bad, f'{name}.nonfinite', int((~ok).sum()))
    kept = _kept(ok)
    return ImuStream(t_log=ns_to_s(log_ns[kept]), t_stamp=stamp_to_s(sec[kept], nsec[kept]),
                     quat=vals[kept, 0:4], gyro=vals[kept, 4:7], accel=vals[kept, 7:10])


def _pressure_stream(parts: list[PressureColumns], bad: dict[str, int]) -> PressureStream:
    """The decoded pressure batches, sorted by log time (stable), bad messages (not 6 values,
    non-finite) dropped."""
    if not parts:
        parts = [codec.decode_pressures(Serialized.of([], []), _nothing)]
    _counted(bad, 'pressures.undecodable', sum(d.undecodable for d in parts))
    log_ns, ordered = _in_log_order(_joined([d.log_ns for d in parts]))
    cnt = ordered(_joined([d.count for d in parts]))
    vals = ordered(_joined([d.values for d in parts]))
    six = cnt == PRESSURE_COUNT
    ok = six & np.all(np.isfinite(vals), axis=1)
    _counted(bad, 'pressures.length', int((~six).sum()))
    _counted(bad, 'pressures.nonfinite', int((six & ~ok).sum()))
    kept = _kept(ok)
    return PressureStream(t_log=ns_to_s(log_ns[kept]), data=vals[kept])


def _kept(ok: NDArray[np.bool_]) -> NDArray[np.bool_] | slice:
    """What selects the rows `ok` marks: every row as a slice when all are (views, not the copies
    a mask makes)."""
    return slice(None) if bool(ok.all()) else ok


def _joined(arrays: list[np.ndarray]) -> np.ndarray:
    return arrays[0] if len(arrays) == 1 else np.concatenate(arrays)


def _in_log_order(log_ns: np.ndarray) -> tuple[np.ndarray, Callable[[np.ndarray], np.ndarray]]:
    """The log times sorted (stable) and what puts another column in their order (nothing when
    they already are: no copies)."""
    if log_ns.shape[0] < 2 or bool(np.all(log_ns[1:] >= log_ns[:-1])):
        return log_ns, lambda x: x
    order = np.argsort(log_ns, kind='stable')
    return log_ns[order], lambda x: x[order]


def _nothing(raw: bytes) -> object:
    raise AssertionError('an empty batch deserializes nothing')


__all__ = ['Engine', 'Progress', 'read_bag']
