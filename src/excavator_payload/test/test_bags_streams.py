"""bags.streams: bag time <-> seconds, the stream types; the synthetic streams of the bag tests."""
from __future__ import annotations

import numpy as np
import pytest

from excavator_payload.bags import (BagData, ImuStream, PressureStream, ns_to_s, s_to_ns,
                                    stamp_seconds, stamp_to_s)

NAMES = ('cabin', 'boom', 'stick', 'bucket')


def make_streams(seed: int = 0, duration: float = 3.0,
                 t0: float = 1_700_000_123.25) -> tuple[dict[str, ImuStream], PressureStream]:
    """Four IMUs at jittered 200 Hz (logged 1-4 ms after the stamp), pressures on another phase."""
    rng = np.random.default_rng(seed)
    imus = {}
    for k, name in enumerate(NAMES):
        n = int(duration * 200)
        stamp = t0 + 0.0007 * k + np.arange(n) * 0.005 + rng.normal(0.0, 2e-4, n)
        stamp.sort()
        log = stamp + rng.uniform(0.001, 0.004, n)
        log.sort()
        q = rng.normal(size=(n, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        accel = rng.normal(0.0, 2.0, (n, 3)) + [0.0, 0.0, 9.81]
        imus[name] = ImuStream(log, stamp, q, rng.normal(0.0, 0.3, (n, 3)), accel)
    n = int(duration * 200) - 1
    t_p = t0 + 0.0031 + np.arange(n) * 0.005 + rng.uniform(0.0, 3e-4, n)
    pressures = PressureStream(t_p, rng.normal(12e6, 3e5, (n, 6)))
    return imus, pressures


def assert_same_data(a: BagData, b: BagData) -> None:
    """Bit-identical streams, bad counts and times."""
    for name in NAMES:
        for field in ('t_log', 't_stamp', 'quat', 'gyro', 'accel'):
            x, y = getattr(a.imus[name], field), getattr(b.imus[name], field)
            assert x.shape == y.shape and x.tobytes() == y.tobytes(), (name, field)
    assert a.pressures.t_log.tobytes() == b.pressures.t_log.tobytes()
    assert a.pressures.data.tobytes() == b.pressures.data.tobytes()
    assert a.bad == b.bad
    assert (a.start, a.end) == (b.start, b.end)


def assert_matches_input(data: BagData, imus: dict[str, ImuStream],
                         pressures: PressureStream) -> None:
    for name in NAMES:
        for field in ('t_log', 't_stamp', 'quat', 'gyro', 'accel'):
            got, want = getattr(data.imus[name], field), getattr(imus[name], field)
            np.testing.assert_array_equal(got, want, err_msg=f'{name}.{field}')
    np.testing.assert_array_equal(data.pressures.t_log, pressures.t_log)
    np.testing.assert_array_equal(data.pressures.data, pressures.data)


def test_seconds_nanoseconds_conversion() -> None:
    rng = np.random.default_rng(3)
    epoch = np.concatenate([1.7e9 + rng.uniform(0, 1e5, 2000), [2.0**23, 1.7e9]])
    assert np.array_equal(ns_to_s(s_to_ns(epoch)), epoch)  # epoch times come back bit-exact
    small = np.concatenate([rng.uniform(0, 100, 2000), [0.0, 1.0, 0.999999999, 0.9999999996]])
    ns = s_to_ns(small)
    assert np.all(np.abs(ns - small * 1e9) <= 0.5 + 1e-6)  # rounded to the nearest ns
    assert np.array_equal(s_to_ns(ns_to_s(ns)), ns)  # and that is stable
    assert s_to_ns([1_700_000_000.0])[0] == 1_700_000_000 * 10**9
    assert ns_to_s([1_500_000_001])[0] == 1.500000001
    with pytest.raises(ValueError, match='finite'):
        s_to_ns([1.0, np.nan])


def test_one_stamp_gives_the_float_of_the_array_conversions() -> None:
    """The nodes convert one stamp at a time, the reader whole arrays: the same floats exactly."""
    rng = np.random.default_rng(4)
    sec = rng.integers(0, 2**31, 5000)
    nsec = rng.integers(0, 10**9, 5000)
    arrays = stamp_to_s(sec, nsec)
    assert arrays.tobytes() == ns_to_s(sec * 10**9 + nsec).tobytes()
    one = np.array([stamp_seconds(int(s), int(n)) for s, n in zip(sec, nsec)])
    assert one.tobytes() == arrays.tobytes()


def test_stream_shapes_are_checked() -> None:
    imus, pressures = make_streams(duration=0.1)
    s = imus['cabin']
    with pytest.raises(ValueError, match='ImuStream.quat'):
        ImuStream(s.t_log, s.t_stamp, s.quat[:, :3], s.gyro, s.accel)
    with pytest.raises(ValueError, match='ImuStream.t_stamp'):
        ImuStream(s.t_log, s.t_stamp[1:], s.quat, s.gyro, s.accel)
    with pytest.raises(ValueError, match='PressureStream.data'):
        PressureStream(pressures.t_log, pressures.data[:, :5])
    assert len(s) == 20 and len(pressures) == 19
    assert ImuStream(list(s.t_log), s.t_stamp, s.quat, s.gyro, s.accel).t_log.dtype == np.float64
