"""What a contract bag holds as arrays (the five streams), and bag time <-> float seconds.

Times are float64 seconds; a bag stores integer nanoseconds and header stamps
(sec, nanosec). Float -> ns -> float is exact for epoch times (beyond 2^23 s a
float's step exceeds 1 ns); times near zero come back rounded to the ns. Every
conversion of a stamp to seconds, offline and in the nodes, is sec + nsec / 1e9,
so both see the very same floats.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from excavator_payload.samples import PRESSURE_COUNT

FloatArray = NDArray[np.float64]


class BagError(ValueError):
    """A bag that cannot be used: the message is one line naming the path and the reason."""


def ns_to_s(ns: ArrayLike) -> FloatArray:
    """Integer nanoseconds to float seconds: sec + nsec / 1e9 (as header stamps are converted)."""
    n = np.asarray(ns, dtype=np.int64)
    whole = (n // 1_000_000_000).astype(np.float64)
    return whole + (n % 1_000_000_000).astype(np.float64) / 1e9


def s_to_ns(s: ArrayLike) -> NDArray[np.int64]:
    """Float seconds to integer nanoseconds, the fraction rounded to the nearest ns.

    The exact inverse of ns_to_s for epoch times; computed without forming
    t * 1e9, which would lose 256 ns at 1.7e9 s.
    """
    t = np.asarray(s, dtype=np.float64)
    if not bool(np.all(np.isfinite(t))):
        raise ValueError('times must be finite')
    sec = np.floor(t)
    frac = np.rint((t - sec) * 1e9).astype(np.int64)
    return sec.astype(np.int64) * 1_000_000_000 + frac


def stamp_to_s(sec: ArrayLike, nsec: ArrayLike) -> FloatArray:
    """header.stamp (sec, nanosec) arrays to float seconds, the formula of ns_to_s."""
    whole = np.asarray(sec, dtype=np.int64).astype(np.float64)
    return whole + np.asarray(nsec, dtype=np.int64).astype(np.float64) / 1e9


def stamp_seconds(sec: int, nsec: int) -> float:
    """One header stamp to float seconds: stamp_to_s's float, without numpy's overhead."""
    return float(sec) + float(nsec) / 1e9


def _array(value: ArrayLike, shape: tuple[int, ...], what: str) -> FloatArray:
    a = np.ascontiguousarray(value, dtype=np.float64)
    if (a.ndim != len(shape)
        or any(want not in (-1, got) for want, got in zip(shape, a.shape, strict=True))):
        raise ValueError(f'{what}: expected shape {shape}, got {a.shape}')
    return a


@dataclass(frozen=True)
class ImuStream:
    """One IMU topic in log-time order.

    `t_log` (N,) log/receive time [s], `t_stamp` (N,) header.stamp [s], `quat`
    (N,4) orientation xyzw, `gyro` (N,3) angular velocity [rad/s], `accel` (N,3)
    specific force [m/s^2].
    """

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
    """The pressure topic in log-time order: `t_log` (N,) [s] and `data` (N,6) raw message values.

    The order is [boom_cap, boom_rod, stick_cap, stick_rod, bucket_cap, bucket_rod];
    times `pressure_scale` gives Pa.
    """

    t_log: FloatArray
    data: FloatArray

    def __post_init__(self) -> None:
        t = _array(self.t_log, (-1,), 'PressureStream.t_log')
        object.__setattr__(self, 't_log', t)
        data = _array(self.data, (t.shape[0], PRESSURE_COUNT), 'PressureStream.data')
        object.__setattr__(self, 'data', data)

    def __len__(self) -> int:
        return int(self.t_log.shape[0])


@dataclass(frozen=True)
class BagData:
    """A contract bag's five streams.

    `bad` counts skipped messages per reason, keyed '<stream>.<reason>' with
    reason 'length' (pressures not 6 values), 'nonfinite', 'undecodable' or
    'wrong_type'; `start`/`end` are the bag's first and last log time [s].
    """

    path: Path
    imus: dict[str, ImuStream]
    pressures: PressureStream
    bad: dict[str, int]
    start: float
    end: float


__all__ = ['BagData', 'BagError', 'FloatArray', 'ImuStream', 'PressureStream', 'ns_to_s',
           's_to_ns', 'stamp_seconds', 'stamp_to_s']
