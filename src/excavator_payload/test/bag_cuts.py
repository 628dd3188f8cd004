"""Short test bags cut from the shipped ones."""

from __future__ import annotations

from pathlib import Path

from excavator_payload.bags import ImuStream, PressureStream, read_bag, write_bag


def first_seconds(source: Path, target: Path, seconds: float) -> Path:
    """The first `seconds` of the contract bag `source`, written as a new bag at `target`."""
    data = read_bag(source)
    t0 = data.pressures.t_log[0]

    def cut(s):
        keep = s.t_log < t0 + seconds
        if isinstance(s, PressureStream):
            return PressureStream(s.t_log[keep], s.data[keep])
        return ImuStream(s.t_log[keep], s.t_stamp[keep], s.quat[keep], s.gyro[keep], s.accel[keep])

    return write_bag(target, {k: cut(v) for k, v in data.imus.items()}, cut(data.pressures))
