"""`torque_computation`: joint torques τ2, τ3, τ4 from the cylinder pressures, per arm state.

Subscribes `topics.joint_states` and the pressure topic. For each joint state
it takes the pressure message the ingest paired it with: the one whose
receive time (on the same ROS time base) is nearest the joint state's stamp,
i.e. the latest pressure message at that instant. `cylinders.joint_torques`
gives the torques; the JointState goes out on `topics.joint_torques` with the
same header, names, position and velocity and effort [τ2, τ3, τ4, 0, 0, 0]
(NaN where the angles are unknown: an invalid sample downstream). In
`payload_pipeline` the ingest hands it the joint states with the pressures each
was paired with, and it hands the torques to the estimator, in process
(`nodes/chain.py`).
"""
from __future__ import annotations

import bisect
from typing import Any

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from excavator_payload import cylinders
from excavator_payload.nodes.chain import JointBlock
from excavator_payload.nodes.common import PayloadNode, run_nodes
from excavator_payload.nodes.conversions import (
    BadMessage,
    JointRows,
    checked_rows,
    decode_joint_state,
    decode_pressures,
    encode_joint_state,
)
from excavator_payload.nodes.diagnostics import Extra
from excavator_payload.nodes.faults import Faults, pressure_reason
from excavator_payload.nodes.params import declare_topics
from excavator_payload.nodes.qos import SENSOR_QOS, STREAM_QOS

NAME = 'torque_computation'
HISTORY = 2000
MATCH_S = 0.05
"""A joint state takes the pressures received at most this far from its stamp [s] (else
'no_pressure')."""


class TorqueComputation(PayloadNode):
    """JointState + pressures → JointState with effort (see the module docstring)."""

    def __init__(self, chained: bool = False, **kwargs: Any) -> None:
        super().__init__(NAME, chained, **kwargs)

    def setup(self) -> None:
        self.topics = declare_topics(self,
                                     ['topics.pressures', 'topics.joint_states',
                                      'topics.joint_torques'])
        self._times: list[float] = []
        self._values: list[tuple[float, ...]] = []
        self._pending: list[tuple[JointRows, tuple[float, ...]]] = []
        self._blocks: list[JointBlock] = []
        self.faults = Faults()

    def connect(self) -> None:
        if self.chained:
            self.mux.link('joint_states', self.topics['joint_states'])
        else:
            self.mux.add('pressures', Float64MultiArray, self.topics['pressures'], SENSOR_QOS,
                         self._on_pressure, raw=True, priority=0, clocked=True, wakes=False)
            self.mux.add('joint_states', JointState, self.topics['joint_states'], STREAM_QOS,
                         self._on_joint_state, raw=True, priority=1)
        self.output = self.publisher(JointState, self.topics['joint_torques'], STREAM_QOS)

    def _on_pressure(self, raw: bytes, t: float) -> None:
        values = decode_pressures(raw)
        reason = pressure_reason(values, self.machine.pressure_scale)
        if reason is not None:
            raise BadMessage(reason)
        if self._times and t <= self._times[-1]:
            if t == self._times[-1]:
                raise BadMessage('duplicate_time')
            self.faults.note('time_backwards',
                             f'receive time jumped back {self._times[-1] - t:.3f} s')
            self._times.clear()
            self._values.clear()
        if len(self._times) >= 2 * HISTORY:
            del self._times[:HISTORY], self._values[:HISTORY]
        self._times.append(t)
        self._values.append(values)

    def _on_joint_state(self, raw: bytes, _t: float) -> None:
        rows = checked_rows(decode_joint_state(raw), need_effort=False)
        pressure = self._match(rows.stamp)
        if pressure is None:
            raise BadMessage('no_pressure')
        self._pending.append((rows, pressure))

    def _match(self, t: float) -> tuple[float, ...] | None:
        """The pressures received nearest t (the later one on a tie), if within MATCH_S (and
        stale_timeout_s)."""
        i = bisect.bisect_left(self._times, t)
        best, best_dt = None, min(self.stale_timeout_s, MATCH_S)
        for j in (i, i - 1):
            if 0 <= j < len(self._times):
                dt = abs(self._times[j] - t)
                if dt < best_dt or (best is None and dt <= best_dt):
                    best, best_dt = self._values[j], dt
        return best

    def on_block(self, block: JointBlock) -> None:
        self._blocks.append(block)

    def on_batch(self) -> None:
        if self._pending:
            pending, self._pending = self._pending, []
            self._blocks.append(JointBlock(
                np.array([rows.stamp for rows, _ in pending]),
                np.array([rows.position for rows, _ in pending]),
                np.array([rows.velocity for rows, _ in pending]),
                pressures=np.array([p for _, p in pending])))
        for block in self._blocks:
            self._torques(block)
        self._blocks.clear()

    def _torques(self, block: JointBlock) -> None:
        """τ2, τ3, τ4 of a block's samples, published (when `listened`) and handed on."""
        assert block.pressures is not None
        with np.errstate(invalid='ignore', divide='ignore'):
            tau = cylinders.joint_torques(self.machine, block.position[:, 0:3], block.pressures)
        effort = np.zeros_like(block.position)
        effort[:, 0:3] = tau
        topic = self.topics['joint_torques']
        if self.listened(self.output):
            t, p, v, e = (block.t.tolist(), block.position.tolist(), block.velocity.tolist(),
                          effort.tolist())
            for k in range(len(block)):
                self.output.publish(encode_joint_state(t[k], p[k], v[k], e[k]))
            self.count_published(topic, len(block))
        self.hand_over(topic, JointBlock(block.t, block.position, block.velocity, effort=effort))

    def extra_status(self) -> Extra:
        return self.faults.extra([])


def main(args: list[str] | None = None) -> int:
    return run_nodes(NAME, [TorqueComputation], args)


if __name__ == '__main__':
    raise SystemExit(main())
