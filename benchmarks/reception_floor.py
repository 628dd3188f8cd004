"""The floor under the live CPU budget: what taking the five input streams costs here, no physics.

`payload_pipeline` started as it starts (run_nodes, its executor, its parameter
files) with only its sensor_ingest node, and that node's work cut short:

- `take`: every IMU and pressure message is taken from DDS and dropped (rclpy's
  take of the raw bytes, the executor's wait, Fast DDS's own threads);
- `pair`: the messages are also decoded, checked by the fault guards and paired
  as the ingest does, and each tick drops the paired samples instead of turning
  them into joint states.

What the whole pipeline costs beyond `pair` is its processing: kinematics,
torques, filter, load terms, detector, publishing (`live_stages.py` splits it).
`live_bench.floor` runs this under a 1× replay and measures it as `live_bench.cpu`
measures the pipeline.

    python benchmarks/reception_floor.py take|pair --ros-args --params-file MACHINE.yaml \
        --params-file PARAMS.yaml
"""
from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

from excavator_payload.nodes.common import run_nodes
from excavator_payload.nodes.pipeline import NAME
from excavator_payload.nodes.sensor_ingest import SensorIngest

MODES = ('take', 'pair')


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


def _drop(raw: bytes, t: float) -> None:
    pass


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] not in MODES:
        sys.stderr.write(f'usage: reception_floor.py {"|".join(MODES)} --ros-args ...\n')
        return 2
    node: Any = TakeOnly if args[0] == 'take' else PairOnly
    return run_nodes(NAME, (node,), [sys.argv[0], *args[1:]])


if __name__ == '__main__':
    raise SystemExit(main())
