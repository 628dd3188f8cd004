"""One time base for the five sensor streams: each pressure message paired with the latest IMU
samples.

The contract pairs the streams by receive time (live) or by the bag's log time
(offline); the pressures carry no stamp, so each pressure message defines a
sample and takes, for every IMU, the latest sample received at or before it
(zero-order hold, causal). `pair_latest` does this for whole arrays offline,
`LatestPairer` message by message live; fed the same messages in log-time
order they give identical samples. Both skip bad input by the same rule
(pressure length other than 6, non-finite values) and count it per reason.
Pure numpy, SI units (s, rad, rad/s, m/s^2; pressures raw, times
`pressure_scale` for Pa).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

IMU_NAMES: tuple[str, ...] = ('cabin', 'boom', 'stick', 'bucket')
"""The four IMU streams of the contract, in this order everywhere."""

PRESSURE_COUNT = 6
"""Values per pressure message: boom cap/rod, stick cap/rod, bucket cap/rod."""
PRESSURE_MIN_PA = -1.0e5
"""A chamber pressure below this [Pa, gauge] is below vacuum: a broken sensor."""
PRESSURE_MAX_PA = 60.0e6
"""A chamber pressure above this [Pa] is far above any excavator's relief pressure: a broken
sensor or a wrong `pressure_scale` (a bag in Pa read as bar)."""

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class ImuLike(Protocol):
    """What pairing needs of an IMU stream (`bags.ImuStream` is one): arrays in log-time order."""

    @property
    def t_log(self) -> FloatArray: ...  # (N,) receive / log time [s], non-decreasing
    @property
    def quat(self) -> FloatArray: ...  # (N, 4) xyzw
    @property
    def gyro(self) -> FloatArray: ...  # (N, 3) [rad/s]
    @property
    def accel(self) -> FloatArray: ...  # (N, 3) [m/s^2]


class PressureLike(Protocol):
    """What pairing needs of the pressure stream (`bags.PressureStream` is one)."""

    @property
    def t_log(self) -> FloatArray: ...  # (N,) [s], non-decreasing
    @property
    def data(self) -> FloatArray: ...  # (N, 6) raw values


@dataclass(frozen=True)
class Samples:
    """The five streams on the pressure messages' time base (N samples).

    `t` is the receive/log time of each pressure message [s]; for each IMU name,
    `quats` (N,4) xyzw, `gyros` (N,3) rad/s, `accels` (N,3) m/s^2 are its latest
    sample at or before `t`, and `imu_age` (N,) is `t` minus that sample's
    receive time [s] (staleness). `pressures` (N,6) are raw message values.
    `valid` is False where some IMU had no sample yet (its values are NaN there).
    """

    t: FloatArray
    quats: dict[str, FloatArray]
    gyros: dict[str, FloatArray]
    accels: dict[str, FloatArray]
    pressures: FloatArray
    imu_age: dict[str, FloatArray]
    valid: BoolArray

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def names(self) -> tuple[str, ...]:
        """The IMU names, in the order they were given."""
        return tuple(self.quats)

    def select(self, index: ArrayLike) -> Samples:
        """The samples at `index` (boolean mask, integer indices or slice), same names."""
        idx = index if isinstance(index, slice) else np.asarray(index)

        def pick(a: np.ndarray) -> np.ndarray:
            return np.ascontiguousarray(a[idx])

        return Samples(
            t=pick(self.t),
            quats={k: pick(v) for k, v in self.quats.items()},
            gyros={k: pick(v) for k, v in self.gyros.items()},
            accels={k: pick(v) for k, v in self.accels.items()},
            pressures=pick(self.pressures),
            imu_age={k: pick(v) for k, v in self.imu_age.items()},
            valid=pick(self.valid),
        )


def concat_samples(parts: Sequence[Samples], names: Sequence[str] = IMU_NAMES) -> Samples:
    """One `Samples` of all `parts` in order (e.g. the rows `LatestPairer` returned)."""
    if not parts:
        return _empty_samples(names)
    names = parts[0].names

    def cat(get: str, key: str | None = None) -> np.ndarray:
        arrays = [getattr(p, get) if key is None else getattr(p, get)[key] for p in parts]
        return np.concatenate(arrays, axis=0)

    return Samples(
        t=cat('t'),
        quats={k: cat('quats', k) for k in names},
        gyros={k: cat('gyros', k) for k in names},
        accels={k: cat('accels', k) for k in names},
        pressures=cat('pressures'),
        imu_age={k: cat('imu_age', k) for k in names},
        valid=cat('valid'),
    )


def _empty_samples(names: Sequence[str]) -> Samples:
    return Samples(
        t=np.zeros(0),
        quats={k: np.zeros((0, 4)) for k in names},
        gyros={k: np.zeros((0, 3)) for k in names},
        accels={k: np.zeros((0, 3)) for k in names},
        pressures=np.zeros((0, PRESSURE_COUNT)),
        imu_age={k: np.zeros(0) for k in names},
        valid=np.zeros(0, dtype=bool),
    )


def pair_latest(imus: Mapping[str, ImuLike], pressures: PressureLike) -> Samples:
    """Pair every pressure message with each IMU's latest sample received at or before it.

    Zero-order hold, causal: for pressure time t the IMU sample is the last one
    with t_log <= t (ties count as "before", so with equal times the IMU sample
    is used). Each IMU's `t_log` must be non-decreasing (log-time order, as
    `bags.read_bag` returns it). Samples before an IMU's first message are NaN
    and not `valid`.
    """
    t = np.asarray(pressures.t_log, dtype=np.float64).reshape(-1)
    data = np.asarray(pressures.data, dtype=np.float64).reshape(-1, PRESSURE_COUNT)
    if data.shape[0] != t.shape[0]:
        raise ValueError(f'pressures: {t.shape[0]} times but {data.shape[0]} rows of data')
    n = t.shape[0]
    valid = np.ones(n, dtype=bool)
    quats: dict[str, FloatArray] = {}
    gyros: dict[str, FloatArray] = {}
    accels: dict[str, FloatArray] = {}
    ages: dict[str, FloatArray] = {}
    for name, imu in imus.items():
        t_imu = np.asarray(imu.t_log, dtype=np.float64).reshape(-1)
        if t_imu.size > 1 and bool(np.any(np.diff(t_imu) < 0)):
            raise ValueError(f'IMU {name!r}: t_log is not in log-time order')
        idx = np.searchsorted(t_imu, t, side='right') - 1
        have = idx >= 0
        safe = np.where(have, idx, 0)
        valid &= have

        def held(values: ArrayLike, width: int, safe: np.ndarray = safe,
                 have: np.ndarray = have) -> FloatArray:
            v = np.asarray(values, dtype=np.float64).reshape(-1, width)
            if v.shape[0] == 0:
                return np.full((n, width), np.nan)
            # the same rows as v[safe]; np.take's row copy is ~7x faster than fancy indexing
            out: FloatArray = np.take(v, safe, axis=0) if v.flags.c_contiguous else v[safe]
            out[~have] = np.nan
            return out

        quats[name] = held(imu.quat, 4)
        gyros[name] = held(imu.gyro, 3)
        accels[name] = held(imu.accel, 3)
        age = np.full(n, np.nan)
        if t_imu.size:
            age[have] = t[have] - t_imu[idx[have]]
        ages[name] = age
    return Samples(
        t=t.copy(), quats=quats, gyros=gyros, accels=accels,
        pressures=data.copy(), imu_age=ages, valid=valid,
    )


def pressure_ok(data: ArrayLike) -> str | None:
    """None if `data` is a usable pressure message, else the reason ('length' or 'nonfinite')."""
    values = data if isinstance(data, tuple) else np.asarray(data, dtype=np.float64).reshape(
        -1).tolist()
    if len(values) != PRESSURE_COUNT:
        return 'length'
    if not all(map(math.isfinite, values)):
        return 'nonfinite'
    return None


def pressures_in_range(data: ArrayLike, scale: float) -> BoolArray:
    """(N,) whether each row of raw pressures (N, 6), times `scale` in Pa, lies within
    [PRESSURE_MIN_PA, PRESSURE_MAX_PA]."""
    pa = np.asarray(data, dtype=np.float64).reshape(-1, PRESSURE_COUNT) * scale
    ok: BoolArray = np.all((pa >= PRESSURE_MIN_PA) & (pa <= PRESSURE_MAX_PA), axis=1)
    return ok


class LatestPairer:
    """Streaming `pair_latest`: keeps the latest sample per IMU and pairs each pressure message.

    Used by the nodes with receive times; fed the messages of a bag in log-time
    order (IMU messages first among equal times) it returns exactly the rows of
    `pair_latest(read_bag(...).imus, read_bag(...).pressures)`. Bad input is
    skipped and counted in `bad` with the keys `read_bag` uses
    ('pressures.length', 'pressures.nonfinite', '<imu>.nonfinite').
    """

    def __init__(self, names: Sequence[str] = IMU_NAMES) -> None:
        self.names: tuple[str, ...] = tuple(names)
        self._latest: dict[str, tuple[float, tuple[float, ...]]] = {}
        self.bad: dict[str, int] = {}

    def _count(self, key: str) -> None:
        self.bad[key] = self.bad.get(key, 0) + 1

    def on_imu(self, name: str, t: float, quat: ArrayLike, gyro: ArrayLike,
               accel: ArrayLike) -> None:
        """Keep this IMU sample (receive time t [s]) as the latest of `name`; non-finite ones are
        skipped."""
        if name not in self.names:
            raise KeyError(f'unknown IMU {name!r}; expected one of {self.names}')
        values = _floats(quat, 4) + _floats(gyro, 3) + _floats(accel, 3)
        if not all(map(math.isfinite, values)):
            self._count(f'{name}.nonfinite')
            return
        self.keep(name, float(t), values)

    def keep(self, name: str, t: float, values: tuple[float, ...]) -> None:
        """Keep an IMU sample already known finite: `values` (q xyzw, ω, f) received at t [s]."""
        self._latest[name] = (t, values)

    def on_pressure(self, t: float, data: ArrayLike) -> Samples | None:
        """One-row `Samples` for this pressure message (receive time t [s]), or None if it is
        bad."""
        reason = pressure_ok(data)
        if reason is not None:
            self._count(f'pressures.{reason}')
            return None
        return self.pair(t, data)

    def pair(self, t: float, data: ArrayLike) -> Samples:
        """The one-row `Samples` of a pressure message already known good (see `on_pressure`)."""
        return self.samples([self.row(t, data)])

    def row(self, t: float, data: ArrayLike) -> PairedRow:
        """A pressure message already known good, paired (plain floats, for `samples`): its time,
        its six values and, per IMU, (age, q, ω, f) of its latest sample or None before any."""
        tt = float(t)
        latest = [self._latest.get(name) for name in self.names]
        return tt, _floats(data, PRESSURE_COUNT), tuple(
            None if r is None else (tt - r[0], *r[1]) for r in latest)

    def samples(self, rows: Sequence[PairedRow]) -> Samples:
        """The `Samples` of paired rows (`row`), in order: one numpy pass for a block of them."""
        nan = (math.nan,) * 11
        table = np.array([[nan if r is None else r for r in imus] for _, _, imus in rows],
                         dtype=np.float64).reshape(len(rows), len(self.names), 11)
        table = table.transpose(1, 0, 2)
        names = self.names
        return Samples(
            t=np.array([t for t, _, _ in rows], dtype=np.float64),
            quats={n: table[i, :, 1:5] for i, n in enumerate(names)},
            gyros={n: table[i, :, 5:8] for i, n in enumerate(names)},
            accels={n: table[i, :, 8:11] for i, n in enumerate(names)},
            pressures=np.array([p for _, p, _ in rows], dtype=np.float64).reshape(
                len(rows), PRESSURE_COUNT),
            imu_age={n: table[i, :, 0] for i, n in enumerate(names)},
            valid=np.array([all(r is not None for r in imus) for _, _, imus in rows], dtype=bool),
        )


PairedRow = tuple[float, tuple[float, ...], tuple[tuple[float, ...] | None, ...]]
"""A pressure message paired with the IMUs (`LatestPairer.row`)."""


def _floats(values: ArrayLike, n: int) -> tuple[float, ...]:
    """n floats from a tuple of them (as the nodes decode messages) or any array-like of n
    values."""
    if isinstance(values, tuple) and len(values) == n:
        return values
    return tuple(np.asarray(values, dtype=np.float64).reshape(n).tolist())
