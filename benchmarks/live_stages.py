"""Where the live pipeline's CPU goes: µs per sample and stage, the three nodes in this process.

The three node classes of `payload_pipeline` run in this process on a private ROS
domain, chained as the pipeline chains them (each hands its block to the next in
process; the intermediate topics have no listener, so nothing goes out on them); the
bag's raw messages are handed to the ingest's input handlers in log-time order, and
every `block` pressure messages the ingest processes what it holds and hands it on,
as one tick of the pipeline's executor does (4 samples at 1×, 20 ms of 200 Hz;
about 40 at 10×). The core functions each stage calls are wrapped with a timer; what
no stage holds (input multiplexing, per-sample loops, bookkeeping) is `node glue`.
DDS reception of the five inputs is not in it (`live_bench.cpu` measures the whole).

    python benchmarks/live_stages.py --params P.yaml [--block 4]
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

STAGES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ('decode', ('excavator_payload.nodes.sensor_ingest:decode_imu',
                'excavator_payload.nodes.sensor_ingest:decode_pressures',
                'excavator_payload.nodes.torque_computation:decode_pressures',
                'excavator_payload.nodes.torque_computation:decode_joint_state',
                'excavator_payload.nodes.payload_estimator:decode_joint_state')),
    ('checks and pairing', ('excavator_payload.nodes.faults:ImuGuard.check',
                            'excavator_payload.nodes.faults:PressureGuard.check',
                            'excavator_payload.nodes.torque_computation:pressure_reason',
                            'excavator_payload.samples:LatestPairer.keep',
                            'excavator_payload.samples:LatestPairer.row',
                            'excavator_payload.samples:LatestPairer.samples')),
    ('kinematics', ('excavator_payload.kinematics:arm_state',
                    'excavator_payload.nodes.sensor_ingest:joint_state_rows')),
    ('torques', ('excavator_payload.cylinders:joint_torques',)),
    ('filter', ('excavator_payload.nodes.payload_estimator:raw_channels_from_joint_rows',
                'excavator_payload.derivatives:StreamingSavitzkyGolay.push_block')),
    ('load terms', ('excavator_payload.signals:assemble',
                    'excavator_payload.estimation:motion_directions',
                    'excavator_payload.estimation:load_terms',
                    'excavator_payload.nodes.payload_estimator:analytical_load_terms')),
    ('short-window mass', ('excavator_payload.nodes.payload_estimator:ShortWindow.push',)),
    ('lift detector', ('excavator_payload.lifts:blocks',
                       'excavator_payload.lifts:LiftDetector.step')),
    ('encode and publish', ('excavator_payload.nodes.sensor_ingest:encode_joint_state',
                            'excavator_payload.nodes.torque_computation:encode_joint_state',
                            'rclpy.publisher:Publisher.publish')),
)
"""Each stage and the functions it holds (module:attribute, or module:Class.method), none called
from another's."""


def _wrap(timers: dict[str, float], stage: str, target: str) -> Callable[[], None]:
    """Time every call of `target` into timers[stage]; returns the undo."""
    import importlib

    module_name, attr = target.split(':')
    owner: Any = importlib.import_module(module_name)
    *path, name = attr.split('.')
    for part in path:
        owner = getattr(owner, part)
    original = owner.__dict__[name] if isinstance(owner, type) else getattr(owner, name)
    clock = time.perf_counter

    def timed(*args: Any, **kwargs: Any) -> Any:
        t0 = clock()
        try:
            return original(*args, **kwargs)
        finally:
            timers[stage] += clock() - t0

    setattr(owner, name, timed)
    return lambda: setattr(owner, name, original)


def profile(machine_yaml: str | os.PathLike[str], params_yaml: str | os.PathLike[str],
            bag: str | os.PathLike[str], block: int = 4,
            domain: int | None = None) -> dict[str, Any]:
    """µs of CPU per sample by stage (and in all), the bag through the chained nodes in blocks of
    `block` samples."""
    import rclpy
    from rclpy.context import Context
    from rclpy.utilities import try_shutdown
    from rosbags.rosbag2 import Reader

    from excavator_payload.live.processes import private_domain
    from excavator_payload.nodes.payload_estimator import PayloadEstimator
    from excavator_payload.nodes.sensor_ingest import SensorIngest
    from excavator_payload.nodes.torque_computation import TorqueComputation

    timers: dict[str, float] = defaultdict(float)
    context = Context()
    log = Path(tempfile.mkdtemp(prefix='excavator_payload_stages_')) / 'production.db'
    rclpy.init(args=['stages', '--ros-args', '--params-file', os.fspath(machine_yaml),
                     '--params-file', os.fspath(params_yaml), '-p', f'production_log:={log}'],
               context=context,
               domain_id=private_domain(61) if domain is None else domain)
    undo = [_wrap(timers, stage, t) for stage, targets in STAGES for t in targets]
    try:
        ingest = SensorIngest(context=context)
        torque = TorqueComputation(chained=True, context=context)
        estimator = PayloadEstimator(chained=True, context=context)
        ingest.downstream, torque.downstream = torque, estimator
        handlers = {e.topic: e.handler for e in ingest.mux.inputs if e.handler is not None}
        pressure_topic = next(e.topic for e in ingest.mux.inputs if e.name == 'pressures')
        messages: list[tuple[Callable[[Any, float], None], bytes, float, bool]] = []
        with Reader(Path(bag)) as reader:
            for conn, t_ns, raw in reader.messages():
                if conn.topic in handlers:
                    pressures = conn.topic == pressure_topic
                    messages.append((handlers[conn.topic], bytes(raw), t_ns * 1e-9, pressures))
        timers.clear()
        samples = 0
        c0 = time.process_time()
        for handler, raw, t, pressures in messages:
            handler(raw, t)
            if pressures:
                samples += 1
                if samples % block == 0:
                    ingest.on_batch()
        ingest.on_batch()
        total = time.process_time() - c0
        masses = estimator.health.published[estimator.resolve_topic_name(
            estimator.topics['mass'])]
        for node in (ingest, torque, estimator):
            node.destroy_node()
    finally:
        for u in undo:
            u()
        try_shutdown(context=context)
    per = {stage: 1e6 * timers[stage] / samples for stage, _ in STAGES}
    per['node glue'] = 1e6 * total / samples - sum(per.values())
    bag_s = (messages[-1][2] - messages[0][2]) if messages else 0.0
    return {'block': block, 'samples': samples, 'masses': int(masses), 'us_per_sample': per,
            'total_us_per_sample': 1e6 * total / samples,
            'cpu_percent_at_1x': 100.0 * total / bag_s if bag_s else None}


def main(argv: list[str] | None = None) -> int:
    import live_bench

    parser = argparse.ArgumentParser(prog='python benchmarks/live_stages.py',
                                     description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--params', required=True, metavar='P.yaml')
    parser.add_argument('--machine', default=str(live_bench.MACHINE))
    parser.add_argument('--bag', default=str(live_bench.BAGS / 'cycles'))
    parser.add_argument('--block', type=int, default=4)
    args = parser.parse_args(argv)
    fig = profile(args.machine, args.params, args.bag, args.block)
    for stage, us in fig['us_per_sample'].items():
        print(f'{stage:<20} {us:8.1f} µs/sample')
    print(f'{"all":<20} {fig["total_us_per_sample"]:8.1f} µs/sample (block {fig["block"]}, '
          f'{fig["samples"]} samples, {fig["masses"]} masses)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
