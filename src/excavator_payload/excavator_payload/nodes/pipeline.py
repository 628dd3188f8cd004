"""`payload_pipeline`: sensor_ingest, torque_computation and payload_estimator in one process.

The same three node classes, in one single-threaded executor
(`common.LeanExecutor`, a SingleThreadedExecutor with a lean data path), in
which the torque node and the estimator take their input right after the
node before them published it instead of waking the executor for it. Why:
the callbacks are GIL-bound Python, so a MultiThreadedExecutor adds thread
hand-offs and no throughput, and each executor wake-up is, after the core's
numpy work, the largest cost per sample. Measured on the 2-vCPU reference VM,
the cycles bag at 1x, CPU of this process: rclpy's SingleThreadedExecutor
66-75 %, MultiThreadedExecutor 70-87 %, LeanExecutor with the chain 41-47 %.
"""
from __future__ import annotations

from excavator_payload.nodes.common import run_nodes
from excavator_payload.nodes.payload_estimator import PayloadEstimator
from excavator_payload.nodes.sensor_ingest import SensorIngest
from excavator_payload.nodes.torque_computation import TorqueComputation

NAME = 'payload_pipeline'
NODE_CLASSES = (SensorIngest, TorqueComputation, PayloadEstimator)


def main(args: list[str] | None = None) -> int:
    return run_nodes(NAME, NODE_CLASSES, args, chained=True)


if __name__ == '__main__':
    raise SystemExit(main())
