"""The reader's MCAP scan: message indexes used when whole, every message read when they are not."""
from __future__ import annotations

from pathlib import Path

import pytest
from test_bags_streams import assert_matches_input, assert_same_data, make_streams

from excavator_payload.bags import read_bag, write_bag
from excavator_payload.bags import reader as bag_reader

UNKNOWN_OP = 0x7E
"""An opcode no reader knows: a record under it is skipped whole."""


def _records(raw: bytes) -> list[tuple[int, int, int]]:
    """(offset, opcode, length) of the data section's records, up to the data end."""
    out, pos = [], 8 + 9 + int.from_bytes(raw[9:17], 'little')
    while pos < len(raw) and raw[pos] != 0x0F:
        length = int.from_bytes(raw[pos + 1:pos + 9], 'little')
        out.append((pos, raw[pos], length))
        pos += 9 + length
    return out


def _hide_indexes(mcap: Path, channels: set[int] | None) -> int:
    """Turn the message index records (of `channels`, None: all) into unknown records; how many."""
    raw = bytearray(mcap.read_bytes())
    hidden = 0
    for pos, op, _ in _records(bytes(raw)):
        channel = int.from_bytes(raw[pos + 9:pos + 11], 'little')
        if op == 0x07 and (channels is None or channel in channels):
            raw[pos] = UNKNOWN_OP
            hidden += 1
    mcap.write_bytes(bytes(raw))
    return hidden


@pytest.mark.parametrize('hide', ['none', 'all', 'one channel'])
def test_every_message_is_read_whatever_the_indexes_hold(tmp_path: Path, hide: str,
                                                         monkeypatch) -> None:
    imus, pressures = make_streams(seed=5, duration=8.0)
    path = write_bag(tmp_path / 'bag', imus, pressures)
    reference = read_bag(path)
    chunks = sum(op == 0x06 for _, op, _ in _records((path / 'bag.mcap').read_bytes()))
    assert chunks >= 2
    if hide != 'none':
        hidden = _hide_indexes(path / 'bag.mcap', None if hide == 'all' else {2})
        assert hidden >= (chunks if hide == 'one channel' else 5 * chunks)
    walked: list[tuple[int, int]] = []
    walk = bag_reader._walk

    def spy(chunk: bytes, pos: int, stop: int) -> tuple[list[int], int]:
        walked.append((pos, stop))
        return walk(chunk, pos, stop)

    monkeypatch.setattr(bag_reader, '_walk', spy)
    data = read_bag(path)
    assert_matches_input(data, imus, pressures)
    assert_same_data(data, reference)
    longest = max((stop - pos for pos, stop in walked), default=0)
    if hide == 'all':  # every chunk walked whole
        assert len(walked) == chunks and longest > 100_000
    else:  # only what the indexes leave out: the schema and channel records, channel 2's messages
        assert walked and longest < 10_000
