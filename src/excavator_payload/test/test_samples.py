"""Pairing the five streams: pair_latest against a brute-force loop, LatestPairer against pair_latest."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from excavator_payload.samples import IMU_NAMES, LatestPairer, Samples, concat_samples, pair_latest


@dataclass(frozen=True)
class Imu:
    t_log: np.ndarray
    quat: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray


@dataclass(frozen=True)
class Pressures:
    t_log: np.ndarray
    data: np.ndarray


def make(seed: int, n: int = 400, t0: float = 1_700_000_000.0) -> tuple[dict[str, Imu], Pressures]:
    """IMUs at jittered 200 Hz on their own phases, starting at different times; exact ties included."""
    rng = np.random.default_rng(seed)
    imus = {}
    for k, name in enumerate(IMU_NAMES):
        m = n + 3 * k
        t = np.sort(t0 + 0.004 * k + np.arange(m) * 0.005 + rng.normal(0, 4e-4, m))
        imus[name] = Imu(t, rng.normal(size=(m, 4)), rng.normal(size=(m, 3)), rng.normal(size=(m, 3)))
    tp = np.sort(t0 + 0.0025 + np.arange(n) * 0.005 + rng.uniform(-1e-3, 1e-3, n))
    if n > 60:
        tp[50] = imus['boom'].t_log[40]  # equal times: the IMU sample counts as received before
        tp[51] = imus['stick'].t_log[41]
        tp.sort()
    return imus, Pressures(tp, rng.normal(1e7, 1e5, (n, 6)))


def brute_force(imus: dict[str, Imu], p: Pressures) -> dict[str, list]:
    """For each pressure time, scan every IMU sample for the last one at or before it."""
    rows: dict[str, list] = {'valid': []}
    for name in imus:
        rows[name] = []
    for t in p.t_log:
        ok = True
        for name, imu in imus.items():
            best = None
            for j, ti in enumerate(imu.t_log):
                if ti <= t:
                    best = j
            if best is None:
                ok = False
                rows[name].append(None)
            else:
                rows[name].append((imu.quat[best], imu.gyro[best], imu.accel[best], t - imu.t_log[best]))
        rows['valid'].append(ok)
    return rows


def assert_samples_equal(a: Samples, b: Samples) -> None:
    assert len(a) == len(b) and a.names == b.names
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.pressures, b.pressures)
    np.testing.assert_array_equal(a.valid, b.valid)
    for name in a.names:
        for field in ('quats', 'gyros', 'accels', 'imu_age'):
            np.testing.assert_array_equal(getattr(a, field)[name], getattr(b, field)[name], err_msg=f'{field}[{name}]')


@pytest.mark.parametrize('seed', [0, 1])
def test_pair_latest_equals_brute_force(seed: int) -> None:
    imus, p = make(seed, n=150)
    s = pair_latest(imus, p)
    ref = brute_force(imus, p)
    assert s.valid.tolist() == ref['valid']
    assert 0 < int(s.valid.sum()) < len(s)  # some samples come before the late IMUs' first message
    for name in IMU_NAMES:
        for i, row in enumerate(ref[name]):
            if row is None:
                assert np.isnan(s.quats[name][i]).all() and np.isnan(s.imu_age[name][i])
            else:
                q, g, a, age = row
                assert s.quats[name][i].tolist() == q.tolist()
                assert s.gyros[name][i].tolist() == g.tolist()
                assert s.accels[name][i].tolist() == a.tolist()
                assert s.imu_age[name][i] == age
    np.testing.assert_array_equal(s.pressures, p.data)
    np.testing.assert_array_equal(s.t, p.t_log)


def test_pairing_is_causal_and_ties_count_as_received() -> None:
    imus, p = make(2)
    s = pair_latest(imus, p)
    for name in IMU_NAMES:
        age = s.imu_age[name][s.valid]
        assert np.all(age >= 0.0) and np.all(age < 0.012)
    k = int(np.nonzero(p.t_log == imus['boom'].t_log[40])[0][0])
    assert s.imu_age['boom'][k] == 0.0 and s.quats['boom'][k].tolist() == imus['boom'].quat[40].tolist()


def test_pair_latest_rejects_unsorted_imu() -> None:
    imus, p = make(3, n=20)
    bad = dict(imus, cabin=Imu(imus['cabin'].t_log[::-1], imus['cabin'].quat, imus['cabin'].gyro, imus['cabin'].accel))
    with pytest.raises(ValueError, match='cabin'):
        pair_latest(bad, p)


def test_empty_imu_stream_makes_nothing_valid() -> None:
    imus, p = make(4, n=30)
    imus['bucket'] = Imu(np.zeros(0), np.zeros((0, 4)), np.zeros((0, 3)), np.zeros((0, 3)))
    s = pair_latest(imus, p)
    assert not s.valid.any() and np.isnan(s.quats['bucket']).all()


def feed(imus: dict[str, Imu], p: Pressures, pairer: LatestPairer) -> list[Samples]:
    """All messages in log-time order, IMUs before pressures at equal times, as a live node receives them."""
    events = [(t, 0, name, j) for name, imu in imus.items() for j, t in enumerate(imu.t_log)]
    events += [(t, 1, 'p', j) for j, t in enumerate(p.t_log)]
    events.sort(key=lambda e: (e[0], e[1]))
    rows = []
    for t, _, name, j in events:
        if name == 'p':
            row = pairer.on_pressure(t, p.data[j])
            if row is not None:
                rows.append(row)
        else:
            imu = imus[name]
            pairer.on_imu(name, t, imu.quat[j], imu.gyro[j], imu.accel[j])
    return rows


@pytest.mark.parametrize('seed', [0, 5])
def test_latest_pairer_equals_pair_latest(seed: int) -> None:
    imus, p = make(seed)
    rows = feed(imus, p, LatestPairer())
    assert all(len(r) == 1 for r in rows)
    assert_samples_equal(concat_samples(rows), pair_latest(imus, p))


@pytest.mark.parametrize('seed', [1, 7])
def test_a_block_of_paired_rows_is_the_rows_paired_one_by_one(seed: int) -> None:
    """The ingest pairs each pressure message as a plain row and builds one Samples per block:
    the same arrays as one Samples per message, concatenated."""
    imus, p = make(seed)
    one_by_one = feed(imus, p, LatestPairer())
    pairer = LatestPairer()
    events = sorted([(t, 0, name, j) for name, imu in imus.items() for j, t in enumerate(imu.t_log)]
                    + [(t, 1, 'p', j) for j, t in enumerate(p.t_log)], key=lambda e: (e[0], e[1]))
    rows = []
    for t, _, name, j in events:
        if name == 'p':
            rows.append(pairer.row(t, tuple(p.data[j].tolist())))
        else:
            imu = imus[name]
            pairer.keep(name, t, tuple(np.concatenate([imu.quat[j], imu.gyro[j], imu.accel[j]]).tolist()))
    cut = len(rows) // 3
    blocks = [pairer.samples(rows[:cut]), pairer.samples(rows[cut:cut + 1]), pairer.samples(rows[cut + 1:])]
    assert_samples_equal(concat_samples(blocks), concat_samples(one_by_one))
    assert not blocks[0].valid[0], 'the first pressure message comes before every IMU has spoken'


def test_latest_pairer_skips_bad_input_like_read_bag() -> None:
    pairer = LatestPairer()
    assert pairer.on_pressure(1.0, np.ones(6)) is not None  # no IMU yet: a row, but not valid
    for name in IMU_NAMES:
        pairer.on_imu(name, 1.1, [0, 0, 0, 1], [0, 0, 0], [0, 0, 9.8])
    pairer.on_imu('boom', 1.2, [np.nan, 0, 0, 1], [0, 0, 0], [0, 0, 9.8])  # skipped: boom keeps 1.1
    assert pairer.on_pressure(1.3, np.ones(5)) is None
    assert pairer.on_pressure(1.3, [1, 2, np.inf, 4, 5, 6]) is None
    row = pairer.on_pressure(1.4, np.arange(6.0))
    assert row is not None and row.valid.tolist() == [True]
    assert row.imu_age['boom'][0] == pytest.approx(0.3) and row.quats['boom'][0].tolist() == [0, 0, 0, 1]
    assert pairer.bad == {'boom.nonfinite': 1, 'pressures.length': 1, 'pressures.nonfinite': 1}
    with pytest.raises(KeyError):
        pairer.on_imu('rocker', 1.5, [0, 0, 0, 1], [0, 0, 0], [0, 0, 0])


def test_select_and_concat() -> None:
    imus, p = make(6, n=40)
    s = pair_latest(imus, p)
    assert_samples_equal(concat_samples([s.select(slice(0, 10)), s.select(np.arange(10, 40))]), s)
    assert len(s.select(s.valid)) == int(s.valid.sum())
    assert len(concat_samples([])) == 0


def test_offline_and_live_pairing_agree_on_a_bag(tmp_path: Path) -> None:
    """read_bag + pair_latest equals LatestPairer fed the bag's raw messages (bad ones included) in log order."""
    from excavator_payload.bags import PRESSURE_TYPE, TYPESTORE, ImuStream, PressureStream, Topics, encode_pressures, read_bag, write_bag

    rng = np.random.default_rng(9)
    imus = {}
    for k, name in enumerate(IMU_NAMES):
        n = 300
        stamp = 1_700_000_050.0 + 0.002 * k + np.arange(n) * 0.005
        imus[name] = ImuStream(stamp + 0.003, stamp, rng.normal(size=(n, 4)), rng.normal(size=(n, 3)), rng.normal(size=(n, 3)))
    tp = 1_700_000_050.001 + np.arange(290) * 0.005
    pressures = PressureStream(tp, rng.normal(1e7, 1e5, (290, 6)))
    extra = [(Topics().pressures, PRESSURE_TYPE, float(tp[20]) + 1e-4, encode_pressures(np.ones((1, 4)))[0]),
             (Topics().pressures, PRESSURE_TYPE, float(tp[30]) + 1e-4, encode_pressures([[np.nan] * 6])[0])]
    path = write_bag(tmp_path / 'bag', imus, pressures, extra=extra)
    data = read_bag(path)
    offline = pair_latest(data.imus, data.pressures)

    topics = Topics()
    name_of = {topics.imu(n): n for n in IMU_NAMES}
    pairer = LatestPairer()
    rows = []
    with AnyReader([path], default_typestore=TYPESTORE) as reader:
        for conn, t_ns, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            t = t_ns // 10**9 + (t_ns % 10**9) / 1e9
            if conn.topic == topics.pressures:
                row = pairer.on_pressure(t, msg.data)
                if row is not None:
                    rows.append(row)
            else:
                o, w, a = msg.orientation, msg.angular_velocity, msg.linear_acceleration
                pairer.on_imu(name_of[conn.topic], t, [o.x, o.y, o.z, o.w], [w.x, w.y, w.z], [a.x, a.y, a.z])
    assert_samples_equal(concat_samples(rows), offline)
    assert pairer.bad == data.bad == {'pressures.length': 1, 'pressures.nonfinite': 1}
    assert offline.valid[5:].all()
