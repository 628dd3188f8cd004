"""`sensor_ingest`: the four IMUs and the pressures paired into one arm state per pressure message.

Subscribes the contract's five topics (sensor-data QoS, taken serialized and
decoded in `conversions`), pairs them with `samples.LatestPairer` (each
pressure message is a sample, its receive time the sample time, each IMU's
latest message received before it), runs `kinematics.arm_state` and
publishes `sensor_msgs/JointState` on `topics.joint_states` (in `payload_pipeline`
it hands them to the torque node in process: `nodes/chain.py`) with
header.stamp = that receive time, names `conversions.JOINT_NAMES`, position
[θ2, θ3, θ4, φ, ρ, 0], velocity [θ̇2, θ̇3, θ̇4, ε̇_cabin, 0, ω_s] (gyro based),
no effort. Bad messages (NaN/inf, zero or non-unit quaternion, pressures not
six values or outside -0.1..60 MPa, duplicate, late or frozen messages, a
stuck pressure channel or IMU rates or orientation: see `faults`) are counted
per reason on /diagnostics and skipped (a stuck one also makes the status ERROR
naming it, logged once per onset); a sample whose latest message of some IMU
came more than `max_imu_age_s` before the previous sample (a silent IMU, or one
whose messages are skipped) is published invalid (NaN) and reported as the fault
`stale_imu`. The age is counted from the previous sample, not this one, and a
message that came after the sample before that is never too old, because an
interval between samples may be a stall of the sender rather than silence: in
sim time the IMU messages of a sample are stamped with the /clock of the sample
before it, a player that stalls (see `timing`) stretches just that interval, and
an IMU message delivered a little after its pressure message is paired one
sample late. A pressure message before every IMU has spoken, or whose angles the
kinematics cannot resolve, still gives a JointState, with NaN values (unknown):
downstream it is an invalid sample, so the online sample sequence is the
offline one exactly. In sim time under a timer clock (`inputs.ClockCheck`)
every sample is published invalid and the status is ERROR, naming the fix, with
one log line; likewise when nothing publishes /clock.
"""
from __future__ import annotations

from typing import Any

import numpy as np
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64MultiArray

from excavator_payload import kinematics
from excavator_payload.nodes.chain import JointBlock
from excavator_payload.nodes.common import PayloadNode, run_nodes
from excavator_payload.nodes.conversions import (
    decode_imu,
    decode_pressures,
    encode_joint_state,
    joint_state_rows,
)
from excavator_payload.nodes.diagnostics import ERROR, Extra
from excavator_payload.nodes.faults import Faults, ImuGuard, PressureGuard
from excavator_payload.nodes.params import declare_number, declare_topics
from excavator_payload.nodes.qos import SENSOR_QOS, STREAM_QOS
from excavator_payload.samples import IMU_NAMES, LatestPairer, PairedRow

NAME = 'sensor_ingest'
TICK_S = 0.02
"""The inputs are taken and processed this often (`LeanExecutor.ticking`): a block of about four
samples at 200 Hz per numpy pass, at most this much added to the latency."""


class SensorIngest(PayloadNode):
    """IMUs + pressures → JointState (see the module docstring)."""

    tick_s = TICK_S

    def __init__(self, chained: bool = False, **kwargs: Any) -> None:
        super().__init__(NAME, chained, **kwargs)

    def setup(self) -> None:
        self.topics = declare_topics(self,
                                     [f'topics.{n}' for n in (*IMU_NAMES, 'pressures',
                                                              'joint_states')])
        self.pairer = LatestPairer(IMU_NAMES)
        self.max_imu_age_s = declare_number(
            self, 'max_imu_age_s', 0.05, 0.001, 10.0,
            'a sample whose latest message of some IMU is older than this (or from its future) '
            'is invalid [s]')
        self.frozen_timeout_s = declare_number(
            self, 'frozen_timeout_s', 0.5, 0.0, 3600.0,
            'a sensor repeating exactly the same values this long is frozen: its messages are '
            'skipped [s]; 0 = never')
        self.imu_guards = {name: ImuGuard(self.frozen_timeout_s) for name in IMU_NAMES}
        self.pressure_guard = PressureGuard(self.machine.pressure_scale, self.frozen_timeout_s)
        self.faults = Faults()
        self._rows: list[PairedRow] = []
        self._invalid: list[bool] = []
        self.waiting = 0
        self.unknown = 0
        self.refused = 0
        self._previous_t: float | None = None
        self._pressures_seen = 0
        self._imu_at: dict[str, int] = {}
        self._clock_logged: str | None = None
        self._stuck_logged: tuple[str, ...] = ()

    def connect(self) -> None:
        for name in IMU_NAMES:
            self.mux.add(name, Imu, self.topics[name], SENSOR_QOS, self._imu_handler(name),
                         raw=True, priority=0, wakes=False)
        self.mux.add('pressures', Float64MultiArray, self.topics['pressures'], SENSOR_QOS,
                     self._on_pressure, raw=True, priority=1, clocked=True, wakes=False)
        self._pressure_topic = self.mux.inputs[-1].topic
        self.output = self.publisher(JointState, self.topics['joint_states'], STREAM_QOS)

    def _imu_handler(self, name: str):
        def handle(raw: bytes, t: float) -> None:
            s = decode_imu(raw)  # finite, or BadMessage
            self.imu_guards[name].check(s, t)
            self.pairer.keep(name, t, s.quat + s.gyro + s.accel)
            self._imu_at[name] = self._pressures_seen
        return handle

    def _on_pressure(self, raw: bytes, t: float) -> None:
        values = decode_pressures(raw)
        back = self.pressure_guard.check(values, t)
        if back > 0.0:
            self.faults.note('time_backwards', f'receive time jumped back {back:.3f} s')
        row = self.pairer.row(t, values)  # the guard has checked the values as on_pressure would
        if any(imu is None for imu in row[2]):
            self.waiting += 1
        previous, self._previous_t = self._previous_t, t
        since = t - previous if previous is not None and t - previous > 0.0 else 0.0
        self._pressures_seen += 1
        refused = self.mux.clock_check.verdict() == 'timer'
        self.refused += refused
        self._rows.append(row)
        self._invalid.append(self._stale_imu(row, since) or refused)

    def _stale_imu(self, row: PairedRow, since: float) -> bool:
        """Whether the sample holds an IMU message that came more than max_imu_age_s before the
        previous sample (`since` s before this one), or after this one."""
        late = []
        for name, imu in zip(IMU_NAMES, row[2], strict=True):
            if imu is None:
                continue
            age = imu[0]
            behind = self._pressures_seen - 1 - self._imu_at.get(name, -2)
            if age < 0.0 or (behind >= 2 and age - since > self.max_imu_age_s):
                late.append(f'{name} {age:.3f} s old')
        if not late:
            self.faults.active.pop('stale_imu', None)
            return False
        detail = ', '.join(late)
        self.faults.note('stale_imu', detail)
        self.faults.active['stale_imu'] = f'samples invalid: {detail}'
        return True

    def on_batch(self) -> None:
        if not self._rows:
            return
        rows, self._rows = self._rows, []
        invalid, self._invalid = self._invalid, []
        samples = self.pairer.samples(rows)
        with np.errstate(invalid='ignore', divide='ignore'):
            state = kinematics.arm_state(self.machine, samples.quats, samples.gyros)
            pos, vel = joint_state_rows(state, samples.gyros['cabin'])
        finite = np.isfinite(pos).all(axis=1) & np.isfinite(vel).all(axis=1)
        self.unknown += int(len(rows) - finite.sum())
        if any(invalid):
            pos[np.array(invalid)] = np.nan
            vel[np.array(invalid)] = np.nan
        topic = self.topics['joint_states']
        if self.listened(self.output):
            t, p, v = samples.t.tolist(), pos.tolist(), vel.tolist()
            for k in range(len(rows)):
                self.output.publish(encode_joint_state(t[k], p[k], v[k]))
            self.count_published(topic, len(rows))
        self.hand_over(topic, JointBlock(samples.t, pos, vel, pressures=samples.pressures))

    def extra_status(self) -> Extra:
        extra = self.faults.extra([('samples_before_all_imus', str(self.waiting)),
                                   ('samples_with_unknown_angles', str(self.unknown)),
                                   *self._clock_values()])
        sim = self.mux.clock.sim
        problem = self.mux.clock_check.problem(self._pressure_topic) if sim else None
        if problem != self._clock_logged and problem is not None:
            self.get_logger().error(problem)
        self._clock_logged = problem
        if problem is not None:
            return Extra(ERROR, problem, extra.values)
        stuck = tuple(f'pressure channel {c}' for c in self.pressure_guard.stuck_now)
        stuck += tuple(f'{name} IMU {c}' for name, guard in self.imu_guards.items()
                       for c in guard.stuck_now)
        if stuck:
            message = (f'{", ".join(stuck)} stuck (the same value for '
                       f'{self.frozen_timeout_s:g} s while the others change): '
                       'its samples are not weighed')
            if stuck != self._stuck_logged:
                self.get_logger().error(message)
            self._stuck_logged = stuck
            return Extra(ERROR, message, extra.values)
        self._stuck_logged = ()
        return extra

    def _clock_values(self) -> list[tuple[str, str]]:
        if not self.mux.clock.sim:
            return []
        return [('clock', self.mux.clock_check.verdict()),
                ('samples_refused_timer_clock', str(self.refused)),
                ('pressures_without_own_clock', str(self.mux.unclocked))]


def main(args: list[str] | None = None) -> int:
    return run_nodes(NAME, [SensorIngest], args)


if __name__ == '__main__':
    raise SystemExit(main())
