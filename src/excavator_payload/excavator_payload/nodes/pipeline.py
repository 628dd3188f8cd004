"""`payload_pipeline`: sensor_ingest, torque_computation and payload_estimator in one process.

The same three node classes, in one single-threaded executor
(`common.LeanExecutor`, a SingleThreadedExecutor with a lean data path): the
ingest takes what arrived every 20 ms (its tick) and hands the block to the
torque node, which hands its torques to the estimator, in process
(`nodes/chain.py`: no JointState per sample and hop; the intermediate topics
go out only while something else subscribes), so a tick's samples go through
the three in one numpy pass each. Why: the callbacks are GIL-bound Python, so a
MultiThreadedExecutor adds thread hand-offs and no throughput, and the cost
per numpy pass (call overhead, not arithmetic) dominates. Measured on the
2-vCPU reference VM, the cycles bag at 1x, CPU of this process: rclpy's
SingleThreadedExecutor 66-75 %, MultiThreadedExecutor 70-87 %, LeanExecutor
waking on each pressure message 41-47 %, ticking 29-35 %, ticking with the
DDS hops between the nodes 23 % (`make bench`; `benchmarks/live_stages.py` says
where it goes).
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
