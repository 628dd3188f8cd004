"""The files of the fault tests: excerpts of the shipped cycles bag in every form, machine files with faults.

Built once per run by the `fault_files` fixture (conftest.py) for the DDS fault run
(test_faults_dds.py, run C) and the offline commands' exit codes (test_faults_cli.py).
"""
from __future__ import annotations

import shutil
import struct
from pathlib import Path

from rosbags.rosbag2 import StoragePlugin, Writer

from excavator_payload import bags
from excavator_payload.bags import ImuStream, PressureStream, write_bag

REPO = Path(__file__).resolve().parents[1]
MACHINE = REPO / 'config' / 'machine.yaml'
T0 = 1_700_000_000.0
"""The shipped bags' time origin: bag-relative times are log time minus this."""
EXCERPT_S = 23.0
"""The first 23 s of the cycles bag hold lift 1 (dumped at 14 s) and its carry-back tare (6 s after the dump)."""


def excerpt(data: bags.BagData, scale: float = 1.0, shift_s: float = 0.0):
    t0 = T0

    def cut(s):
        keep = s.t_log < t0 + EXCERPT_S
        if isinstance(s, PressureStream):
            return PressureStream(s.t_log[keep] + shift_s, s.data[keep] / scale)
        return ImuStream(s.t_log[keep] + shift_s, s.t_stamp[keep] + shift_s, s.quat[keep], s.gyro[keep],
                         s.accel[keep])
    return {k: cut(v) for k, v in data.imus.items()}, cut(data.pressures)


def edited(dst: Path, old: str, new: str, src: Path = MACHINE) -> Path:
    text = src.read_text()
    assert old in text, old
    dst.write_text(text.replace(old, new))
    return dst


def make_files(cycles_data: bags.BagData, d: Path) -> dict[str, Path]:
    """In folder d, by name: the first EXCERPT_S of the cycles bag as mcap, sqlite3, with an extra topic,
    in bar (also sqlite3 with extra topics, shifted by 30 s), damaged four ways (truncated, a corrupt
    chunk, message index or summary), a bag of a foreign topic only, and machine files in bar, with a
    wrong type, a missing key, of another machine."""
    imus, pressures = excerpt(cycles_data)
    string = bags.TYPESTORE.types['std_msgs/msg/String']
    extra = [('/chatter', 'std_msgs/msg/String', T0 + 30.0 + 0.1 * k, string(data=f'x{k}')) for k in range(100)]
    out = {
        'plain': write_bag(d / 'plain', imus, pressures),
        'sqlite3': write_bag(d / 'sqlite', imus, pressures, storage='sqlite3'),
        'extra topics': write_bag(d / 'extra', imus, pressures,
                                  extra=[(t, m, ts - 30.0, msg) for t, m, ts, msg in extra]),
        'bar': write_bag(d / 'bar', *excerpt(cycles_data, 1.0e5)),
        'bar sqlite3 extra topics': write_bag(d / 'bar_sqlite_extra', *excerpt(cycles_data, 1.0e5, 30.0),
                                              storage='sqlite3', extra=extra),
        'foreign': d / 'chatter',
        'bar machine': edited(d / 'bar_machine.yaml', 'pressure_scale: 1.0 ', 'pressure_scale: 1.0e5 '),
        'wrong type': edited(d / 'wrong_type.yaml', 'boom:   {length: 4.60}', 'boom:   {length: "long"}'),
        'missing key': edited(d / 'missing_key.yaml', 'bucket: {length: 1.40, mass_empty: 750.0}',
                               'bucket: {length: 1.40}'),
        'other machine': edited(d / 'other_machine.yaml', 'name: generic-14t', 'name: generic-9t'),
    }
    with Writer(out['foreign'], version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection('/chatter', 'std_msgs/msg/String', typestore=bags.TYPESTORE)
        for t, _, ts, msg in extra:
            writer.write(conn, int(ts * 1e9), bytes(bags.TYPESTORE.serialize_cdr(msg, 'std_msgs/msg/String')))
    mcap = next(out['plain'].glob('*.mcap'))
    chunk = _second_chunk_middle(mcap.read_bytes())
    index = _a_message_index(mcap.read_bytes())
    for name, damage in (('truncated', lambda b: b[:len(b) // 2]),
                         ('corrupt chunk', lambda b: b[:chunk] + bytes(64) + b[chunk + 64:]),
                         ('corrupt message index', lambda b: b[:index] + bytes(16) + b[index + 16:]),
                         ('corrupt summary', lambda b: b[:-3000] + bytes(64) + b[-2936:])):
        dst = d / name.replace(' ', '_')
        shutil.copytree(out['plain'], dst)
        (dst / mcap.name).write_bytes(damage(mcap.read_bytes()))
        out[name] = dst
    return out


def _records(b: bytes, opcode: int) -> list[tuple[int, int]]:
    """(offset, length) of the MCAP records of one opcode (0x06 chunk, 0x07 message index)."""
    pos, out = 8, []
    while pos + 9 <= len(b):
        op, length = b[pos], struct.unpack_from('<Q', b, pos + 1)[0]
        if op == opcode:
            out.append((pos, length))
        pos += 9 + length
    return out


def _second_chunk_middle(b: bytes) -> int:
    """The offset of the middle of the second MCAP chunk record (its compressed messages)."""
    start, length = _records(b, 0x06)[1]
    return start + length // 2


def _a_message_index(b: bytes) -> int:
    """The offset of the body of a message index record after the first chunk."""
    start, _ = _records(b, 0x07)[1]
    return start + 9
