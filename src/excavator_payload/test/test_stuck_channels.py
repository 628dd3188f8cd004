"""One pressure transducer, or one IMU's angular rates or orientation, stuck while the rest lives
(issue 13): found within `frozen_timeout_s` by the ingest's guard, named, its samples not weighed;
nothing is stuck when every channel repeats (a machine at rest with quantised readings, or a
frozen IMU: 'frozen') or when none does."""
from __future__ import annotations

from pathlib import Path
from unittest import mock

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import Imu
from std_msgs.msg import Float64MultiArray

from excavator_payload.bags import TYPESTORE, BagData, ImuStream, Topics
from excavator_payload.live.processes import private_domain
from excavator_payload.nodes.conversions import BadMessage, ImuSample, decode_pressures
from excavator_payload.nodes.diagnostics import ERROR, key_values, level_name
from excavator_payload.nodes.faults import (
    PRESSURE_CHANNELS,
    ImuGuard,
    PressureGuard,
    StuckChannels,
)
from excavator_payload.samples import IMU_NAMES

REPO = Path(__file__).resolve().parents[1]
CYCLES = REPO / 'bags' / 'cycles'
TIMEOUT = 0.5


def _feed(stuck: StuckChannels, rows: np.ndarray, dt: float = 0.005) -> list[list[int]]:
    return [stuck.stuck(row.tolist(), k * dt) for k, row in enumerate(rows)]


def test_a_channel_holding_its_value_while_the_others_change_is_stuck() -> None:
    rng = np.random.default_rng(1)
    rows = 1e7 + rng.normal(0.0, 1e3, (400, 6))
    rows[100:, 2] = rows[100, 2]
    got = _feed(StuckChannels(TIMEOUT), rows)
    first = next(k for k, s in enumerate(got) if s)
    assert got[first] == [2] and (first - 100) * 0.005 == pytest.approx(TIMEOUT, abs=0.006)
    assert all(s == [2] for s in got[first:])


def test_every_channel_repeating_or_none_repeating_is_not_stuck() -> None:
    rng = np.random.default_rng(2)
    live = 1e7 + rng.normal(0.0, 1e3, (400, 6))
    assert not any(_feed(StuckChannels(TIMEOUT), live))
    still = np.repeat(live[:1], 400, axis=0)
    assert not any(_feed(StuckChannels(TIMEOUT), still))
    assert not any(_feed(StuckChannels(0.0), np.where(np.arange(6) == 3, 1e7, live)))


def test_a_stuck_channel_recovers_when_it_changes_and_time_going_back_starts_afresh() -> None:
    rng = np.random.default_rng(3)
    rows = 1e7 + rng.normal(0.0, 1e3, (400, 6))
    rows[50:250, 4] = rows[50, 4]
    got = _feed(StuckChannels(TIMEOUT), rows)
    assert got[249] == [4] and not any(got[250:])
    stuck = StuckChannels(TIMEOUT)
    _feed(stuck, rows[:249])
    assert stuck.stuck(rows[249].tolist(), 0.0) == []  # the receive time went back: a new stream


@pytest.mark.parametrize('channel', range(6))
def test_the_guard_names_the_stuck_channel(channel: int) -> None:
    guard = PressureGuard(scale=1.0, frozen_timeout_s=TIMEOUT)
    rng = np.random.default_rng(channel)
    rows = 1e7 + rng.normal(0.0, 1e3, (300, 6))
    rows[:, channel] = rows[0, channel]
    reasons = []
    for k, row in enumerate(rows):
        try:
            guard.check(row.tolist(), k * 0.005)
        except BadMessage as exc:
            reasons.append((k, exc.reason))
    assert reasons and {r for _, r in reasons} == {f'stuck_{PRESSURE_CHANNELS[channel]}'}
    assert reasons[0][0] * 0.005 == pytest.approx(TIMEOUT, abs=0.006)
    assert guard.stuck_now == (PRESSURE_CHANNELS[channel],)


HOLD_S = (28.0, 31.0)
"""When the tests hold an IMU's values, from the bag's start [s]: the arm moving, a lift in
progress."""


def _guard_reasons(s: ImuStream, start: float, held: tuple[str, ...]) -> tuple[
        list[tuple[float, str | None]], float, ImuGuard]:
    """The guard's verdict on each message of `s` (receive time, reason or None), the `held`
    fields ('quat', 'gyro', 'accel') repeating their values over HOLD_S; and when they began to."""
    rows = {name: getattr(s, name).copy() for name in ('quat', 'gyro', 'accel')}
    k = np.flatnonzero((s.t_log >= start + HOLD_S[0]) & (s.t_log < start + HOLD_S[1]))
    for name in held:
        rows[name][k] = rows[name][k[0]]
    guard = ImuGuard(frozen_timeout_s=TIMEOUT)
    out: list[tuple[float, str | None]] = []
    for j, t in enumerate(s.t_log.tolist()):
        sample = ImuSample(float(s.t_stamp[j]), *(tuple(rows[n][j].tolist())
                                                  for n in ('quat', 'gyro', 'accel')))
        try:
            guard.check(sample, t)
            out.append((t, None))
        except BadMessage as exc:
            out.append((t, exc.reason))
    return out, float(s.t_log[k[0]]), guard


@pytest.mark.parametrize('imu', IMU_NAMES)
def test_an_imus_rates_holding_while_its_orientation_moves_are_stuck(cycles_data: BagData,
                                                                       imu: str) -> None:
    """Each IMU of the cycles bag, its ω held for 3 s: 'stuck_rates' from frozen_timeout_s on
    (within a message period or so) until ω changes again; nothing before or after (the bag's own
    rates and orientations never hold)."""
    s = cycles_data.imus[imu]
    got, held_at, guard = _guard_reasons(s, cycles_data.start, ('gyro',))
    bad = [(t, r) for t, r in got if r is not None]
    assert bad and {r for _, r in bad} == {'stuck_rates'}
    period = float(np.median(np.diff(s.t_log)))
    assert bad[0][0] - held_at == pytest.approx(TIMEOUT, abs=1.5 * period)
    assert bad[-1][0] < cycles_data.start + HOLD_S[1]
    window = [r for t, r in got if held_at + TIMEOUT + period < t < cycles_data.start + HOLD_S[1]]
    assert window and all(r == 'stuck_rates' for r in window)
    assert guard.stuck_now == ()  # the rates moved again


@pytest.mark.parametrize('imu', IMU_NAMES)
def test_an_imus_orientation_holding_while_its_rates_move_is_stuck(cycles_data: BagData,
                                                                    imu: str) -> None:
    s = cycles_data.imus[imu]
    got, held_at, _ = _guard_reasons(s, cycles_data.start, ('quat',))
    bad = [(t, r) for t, r in got if r is not None]
    assert bad and {r for _, r in bad} == {'stuck_orientation'}
    assert bad[0][0] - held_at == pytest.approx(TIMEOUT, abs=1.5 * float(np.median(np.diff(s.t_log))))


def test_an_imu_holding_every_value_is_frozen_not_stuck(cycles_data: BagData) -> None:
    """The whole message held (a frozen IMU) stays 'frozen', as before the per-channel check;
    a held specific force alone is no fault (the weigher does not use it)."""
    s = cycles_data.imus['stick']
    got, _, guard = _guard_reasons(s, cycles_data.start, ('quat', 'gyro', 'accel'))
    assert {r for _, r in got if r is not None} == {'frozen'}
    got, _, guard = _guard_reasons(s, cycles_data.start, ('accel',))
    assert not any(r for _, r in got) and guard.stuck_now == ()


def test_the_imu_guard_reports_what_is_stuck_until_it_moves() -> None:
    guard = ImuGuard(frozen_timeout_s=TIMEOUT)
    rng = np.random.default_rng(4)
    q = rng.normal(0.0, 1e-3, (200, 4)) + [0.0, 0.0, 0.0, 1.0]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    for k in range(200):
        t = k * 0.005
        sample = ImuSample(t, tuple(q[k].tolist()), (0.1, 0.0, 0.0), (0.0, 0.0, 9.8))
        try:
            guard.check(sample, t)
        except BadMessage as exc:
            assert exc.reason == 'stuck_rates' and t >= TIMEOUT
    assert guard.stuck_now == ('rates',)
    guard.check(ImuSample(1.0, (0.0, 0.0, 0.0, 1.0), (0.2, 0.0, 0.0), (0.0, 0.0, 9.8)), 1.0)
    assert guard.stuck_now == ()
    assert not any(ImuGuard(0.0).stuck.stuck([(1.0,), (2.0,)], t) for t in (0.0, 1.0, 2.0))


def _messages() -> list[tuple[str, bytes, float]]:
    with AnyReader([CYCLES], default_typestore=TYPESTORE) as reader:
        return [(c.topic, bytes(raw), t * 1e-9) for c, t, raw in reader.messages()]


@pytest.mark.slow
@pytest.mark.parametrize('channel', [0, 3])
def test_in_the_pipeline_no_mass_while_one_channel_is_stuck(params_yaml: Path,
                                                             channel: int) -> None:
    """The cycles bag through the three nodes in process, channel `channel` stuck for 3 s from
    28 s (the arm moving, a lift in progress): from frozen_timeout_s (+ one block) after it
    sticks until it moves again no mass is published, the ingest counts the stuck messages and
    reports ERROR naming the channel; the masses come back after it."""
    from test_nodes_pipeline import InProcess

    msgs = _messages()
    t0 = msgs[0][2]
    a, b = t0 + 28.0, t0 + 31.0
    pressures = Topics().pressures
    held = None
    nodes = InProcess(params_yaml, private_domain(120 + channel))
    try:
        when: list[float] = []
        levels = []
        for topic, raw, t in msgs:
            if topic == pressures and a <= t < b:
                values = list(decode_pressures(raw))
                held = values[channel] if held is None else held
                values[channel] = held
                raw = bytes(serialize_message(Float64MultiArray(data=values)))
            before = len(nodes.masses)
            nodes.feed(topic, raw, t)
            when.extend([t] * (len(nodes.masses) - before))
            if topic == pressures and a + TIMEOUT + 0.1 < t < b:
                levels.append(nodes.ingest.extra_status())
        when_ = np.array(when)
        assert not np.any((when_ > a + TIMEOUT + 0.1) & (when_ < b)), when_[(when_ > a) & (when_ < b)]
        assert np.any(when_ > b + 1.0)
        name = PRESSURE_CHANNELS[channel]
        counts = key_values(nodes.ingest.health.status())
        assert int(counts[f'bad pressures.stuck_{name}']) > 0.8 * (3.0 - TIMEOUT) * 200
        assert levels and all(x.level == ERROR and name in x.message for x in levels)
    finally:
        nodes.close()


@pytest.mark.slow
@pytest.mark.parametrize('imu', ['boom', 'bucket'])
def test_in_the_pipeline_no_mass_while_one_imus_rates_are_stuck(params_yaml: Path,
                                                                imu: str) -> None:
    """The cycles bag through the three nodes in process, the `imu` IMU's angular_velocity held
    over HOLD_S while its orientation moves: found within frozen_timeout_s + 0.1 s, /diagnostics
    ERROR naming the IMU's rates (logged once), its messages counted as stuck_rates, no mass
    published from frozen_timeout_s + 0.1 s after it sticks until it moves; masses after it."""
    from test_nodes_pipeline import InProcess

    msgs = _messages()
    t0 = msgs[0][2]
    a, b = t0 + HOLD_S[0], t0 + HOLD_S[1]
    topic_of = Topics().imu(imu)
    held = None
    first_held = found = None
    nodes = InProcess(params_yaml, private_domain(130 + IMU_NAMES.index(imu)))
    logger = nodes.ingest.get_logger()
    logger.error = error = mock.Mock(wraps=logger.error)  # type: ignore[method-assign]
    try:
        when: list[float] = []
        statuses = []
        for topic, raw, t in msgs:
            if topic == topic_of and a <= t < b:
                msg = deserialize_message(raw, Imu)
                held = msg.angular_velocity if held is None else held
                first_held = t if first_held is None else first_held
                msg.angular_velocity = held
                raw = bytes(serialize_message(msg))
            before = len(nodes.masses)
            nodes.feed(topic, raw, t)
            when.extend([t] * (len(nodes.masses) - before))
            if found is None and 'rates' in nodes.ingest.imu_guards[imu].stuck_now:
                found = t
            if topic == Topics().pressures and a + TIMEOUT + 0.1 < t < b:
                statuses.append(nodes.ingest.health.status())
        when_ = np.array(when)
        assert not np.any((when_ > a + TIMEOUT + 0.1) & (when_ < b)), when_[(when_ > a) & (when_ < b)]
        assert np.any(when_ > b + 1.0)
        assert first_held is not None and found is not None
        last = when_[(when_ >= a) & (when_ < b)].max(initial=first_held)
        print(f'{imu} rates stuck found {found - first_held:.3f} s after they stuck, '
              f'last mass {last - first_held:.3f} s after')
        assert found - first_held <= TIMEOUT + 0.1
        counts = key_values(nodes.ingest.health.status())
        assert int(counts[f'bad {imu}.stuck_rates']) > 0.8 * (3.0 - TIMEOUT) * 200
        named = f'{imu} IMU rates'
        assert statuses and all(level_name(x) == 'ERROR' and named in x.message for x in statuses)
        assert len([c for c in error.call_args_list if named in c.args[0]]) == 1
    finally:
        nodes.close()
