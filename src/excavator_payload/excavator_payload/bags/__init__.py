"""Contract bags: rosbag2 bags (mcap or sqlite3) of the five sensor topics, read and written.

| module | holds |
|---|---|
| `streams` | the streams as arrays (ImuStream, PressureStream, BagData), BagError, time |
| `codec` | the one CDR codec of Imu, Float64MultiArray, Clock (numpy or struct) |
| `typestore` | message definitions for rosbags: Jazzy's, or a bag's own for a contract type |
| `reader` | `read_bag`, through rosbags' rosbag2 Reader |
| `writer` | `write_bag` and `BagWriter`, through rosbags' rosbag2 Writer |

The topic names are `excavator_payload.topics` (re-exported here).
"""
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from excavator_payload.bags.codec import encode_clock, encode_imus, encode_pressures
from excavator_payload.bags.streams import (
    BagData,
    BagError,
    ImuStream,
    PressureStream,
    ns_to_s,
    s_to_ns,
    stamp_seconds,
    stamp_to_s,
)
from excavator_payload.topics import IMU_TYPE, PRESSURE_TYPE, Topics

if TYPE_CHECKING:
    from excavator_payload.bags.reader import read_bag
    from excavator_payload.bags.typestore import TYPESTORE
    from excavator_payload.bags.writer import (
        SENSOR_QOS,
        BagWriter,
        Compression,
        ExtraMessage,
        Storage,
        write_bag,
    )

_LAZY = {
    'read_bag': 'reader', 'TYPESTORE': 'typestore', 'SENSOR_QOS': 'writer', 'BagWriter': 'writer',
    'Compression': 'writer', 'ExtraMessage': 'writer', 'Storage': 'writer', 'write_bag': 'writer',
}
"""Names whose modules import rosbags: loaded on first use, so that the nodes, which only need
the codec and the topic names, start without rosbags and its compression libraries."""


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    value = getattr(importlib.import_module(f'{__name__}.{module}'), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_LAZY])


__all__ = [
    'IMU_TYPE', 'PRESSURE_TYPE', 'SENSOR_QOS', 'TYPESTORE', 'BagData', 'BagError', 'BagWriter',
    'Compression', 'ExtraMessage', 'ImuStream', 'PressureStream', 'Storage', 'Topics',
    'encode_clock', 'encode_imus', 'encode_pressures', 'ns_to_s', 'read_bag', 's_to_ns',
    'stamp_seconds', 'stamp_to_s', 'write_bag',
]
