"""The floor under the live CPU budget: what moving the messages costs here, no physics.

The nodes started as the executables start them (run_nodes, their executor, their
parameter files), their work cut short:

- `take`: `payload_pipeline` with only its sensor_ingest node; every IMU and
  pressure message is taken from DDS and dropped (rclpy's take of the raw
  bytes, the executor's wait, Fast DDS's own threads);
- `pair`: the same, the messages also decoded, checked by the fault guards and
  paired as the ingest does, each tick dropping the paired samples instead of
  turning them into joint states;
- `hops NODE`: one of the three separate nodes with the contract's intermediate
  topics and no physics: sensor_ingest as `pair`, publishing one JointState a
  sample (zeros); torque_computation taking the pressures and those joint
  states as it does (decoded, checked, matched), publishing one JointState a
  sample with zero torques; payload_estimator taking and decoding them and
  dropping them at its tick.

What the pipeline (or the three nodes) cost beyond these is their processing:
kinematics, torques, filter, load terms, detector, publishing (`live_stages.py`
splits it). `live_bench.floor` runs these under a 1× replay and measures them as
`live_bench.cpu` measures the nodes.

    python benchmarks/reception_floor.py take|pair --ros-args --params-file MACHINE.yaml \
        --params-file PARAMS.yaml
    python benchmarks/reception_floor.py hops sensor_ingest --ros-args ...
"""
from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

from excavator_payload.nodes import payload_estimator, sensor_ingest, torque_computation
from excavator_payload.nodes.chain import JointBlock
from excavator_payload.nodes.common import run_nodes
from excavator_payload.nodes.conversions import encode_joint_state
from excavator_payload.nodes.pipeline import NAME
from excavator_payload.nodes.sensor_ingest import SensorIngest

MODES = ('take', 'pair', 'hops')
ZEROS = (0.0,) * 6


class TakeOnly(SensorIngest):
    """The ingest's subscriptions, every message dropped as it is taken."""

    def _imu_handler(self, name: str) -> Callable[[bytes, float], None]:
        return _drop

    def _on_pressure(self, raw: bytes, t: float) -> None:
        pass

    def on_batch(self) -> None:
        pass


class PairOnly(SensorIngest):
    """The ingest's reception, checks and pairing; the paired samples dropped at each tick."""

    def on_batch(self) -> None:
        self._rows.clear()
        self._invalid.clear()


class IngestHop(PairOnly):
    """`pair`, then one JointState (zeros) published a paired sample."""

    def on_batch(self) -> None:
        for row in self._rows:
            self.output.publish(encode_joint_state(row[0], ZEROS, ZEROS))
        self.count_published(self.topics['joint_states'], len(self._rows))
        super().on_batch()


class TorqueHop(torque_computation.TorqueComputation):
    """The torque node's reception and matching; zero torques published a sample."""

    def _torques(self, block: JointBlock) -> None:
        for t in block.t.tolist():
            self.output.publish(encode_joint_state(t, ZEROS, ZEROS, ZEROS))
        self.count_published(self.topics['joint_torques'], len(block))


class EstimatorTake(payload_estimator.PayloadEstimator):
    """The estimator's reception and decoding; the joint torques dropped at its tick."""

    def on_batch(self) -> None:
        self._pending.clear()


HOPS: dict[str, Any] = {sensor_ingest.NAME: IngestHop, torque_computation.NAME: TorqueHop,
                        payload_estimator.NAME: EstimatorTake}


def _drop(raw: bytes, t: float) -> None:
    pass


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] not in MODES or (args[0] == 'hops' and (len(args) < 2
                                                                   or args[1] not in HOPS)):
        sys.stderr.write(f'usage: reception_floor.py take|pair|hops {"|".join(HOPS)} '
                         '--ros-args ...\n')
        return 2
    if args[0] == 'hops':
        return run_nodes(args[1], (HOPS[args[1]],), [sys.argv[0], *args[2:]])
    node: Any = TakeOnly if args[0] == 'take' else PairOnly
    return run_nodes(NAME, (node,), [sys.argv[0], *args[1:]])


if __name__ == '__main__':
    raise SystemExit(main())
