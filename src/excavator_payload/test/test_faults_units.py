"""The fault checks themselves, in process: the input guards name each bad message, the receive clock
follows /clock, the health levels say what is wrong (the DDS fault run is test_faults_dds.py)."""
from __future__ import annotations

from dataclasses import dataclass

import pytest

from excavator_payload.nodes.conversions import BadMessage, ImuSample
from excavator_payload.nodes.diagnostics import WARN, Extra, Health, level_name
from excavator_payload.nodes.faults import ImuGuard, PressureGuard
from excavator_payload.nodes.inputs import ReceiveClock


def test_guards_name_each_bad_message() -> None:
    def imu(stamp: float, q=(0.0, 0.0, 0.0, 1.0), g=(0.1, 0.0, 0.0)) -> ImuSample:
        return ImuSample(stamp, q, g, (0.0, 0.0, 9.8))

    def reason(fn, *args) -> str | None:
        try:
            fn(*args)
        except BadMessage as exc:
            return exc.reason
        return None

    guard = ImuGuard(frozen_timeout_s=0.5)
    assert reason(guard.check, imu(10.0), 10.0) is None
    assert reason(guard.check, imu(10.0), 10.005) == 'duplicate_stamp'
    assert reason(guard.check, imu(9.99), 10.01) == 'out_of_order'
    assert reason(guard.check, imu(10.005, (0.0, 0.0, 0.0, 1.5)), 10.02) == 'non_unit_quaternion'
    assert reason(guard.check, imu(2.0), 10.03) == 'stamp_jump_back'  # the sensor's clock restarted
    assert reason(guard.check, imu(2.005), 10.035) is None
    for k in range(1, 101):  # the same values for 0.5 s: frozen from then on, until they change
        got = reason(guard.check, imu(2.005 + 0.005 * k), 10.035 + 0.005 * k)
    assert got == 'frozen'
    assert reason(guard.check, imu(2.6, g=(0.2, 0.0, 0.0)), 10.7) == 'stuck_orientation'  # only ω came back
    assert reason(guard.check, imu(2.605, (0.0, 0.0, 0.1, 0.995), (0.3, 0.0, 0.0)), 10.705) is None

    p = PressureGuard(scale=1.0e5, frozen_timeout_s=0.5)
    bar = [100.0, 20.0, 50.0, 30.0, 40.0, 15.0]
    assert reason(p.check, bar, 1.0) is None
    assert reason(p.check, bar[:5], 1.005) == 'length'
    assert reason(p.check, [*bar[:5], float('nan')], 1.005) == 'nonfinite'
    assert reason(p.check, [*bar[:5], -2.0], 1.005) == 'negative'
    assert reason(p.check, [*bar[:5], 601.0], 1.005) == 'absurd'
    assert reason(p.check, [*bar[:5], 16.0], 1.0) == 'duplicate_time'
    assert p.check([*bar[:5], 17.0], 0.5) == pytest.approx(0.5)  # time went back: reported, not skipped


def test_a_late_clock_is_ignored_a_clock_set_back_is_followed() -> None:
    clock = ReceiveClock(sim=True)
    clock.on_clock(100.0)
    clock.on_clock(99.995)
    assert clock.time(0) == 100.0
    clock.on_clock(12.0)
    assert clock.time(0) == 12.0


def test_health_levels_say_what_is_wrong() -> None:
    @dataclass
    class Input:
        topic: str
        last_wall: float | None
        received: int = 1
        window_count: int = 0

    now = 1000.0
    extra = Extra()
    health = Health('n', 'm', 0.5, inputs=[Input('/a', now), Input('/b', now - 2.0)], extra=lambda: extra)
    assert level_name(health.status(now)) == 'ERROR'  # one input dead, the other alive
    health.inputs = [Input('/a', now - 2.0), Input('/b', now - 2.0)]
    assert level_name(health.status(now)) == 'STALE'  # nothing plays
    extra = Extra(WARN, 'lift_dropped: no input')
    status = health.status(now)
    assert level_name(status) == 'ERROR' and 'lift_dropped' in status.message  # and it cost a lift
    extra = Extra()
    health.inputs = [Input('/a', now), Input('/b', now)]
    health.count_bad('b.frozen')
    health.count_bad('b.frozen')
    status = health.status(now)
    assert level_name(status) == 'WARN' and 'b.frozen 2' in status.message
    assert level_name(health.status(now)) == 'OK'
