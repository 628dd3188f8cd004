"""The offline path's speed, measured in a process of its own (bench.py's speed section runs it).

    python benchmarks/offline_speed.py weigh --machine M --params P BAG [--repeat 3] [--stages]
    python benchmarks/offline_speed.py repeat BAG OUT --times K
    python benchmarks/offline_speed.py identify --machine M --static BAG.. --dynamic BAG.. [-o P]

`weigh`: one core (pinned; bench.py also sets OPENBLAS_NUM_THREADS=1, as the
CLI does); `load_record` + `weigh_record` of
the bag as `estimate` does them (the second seed's method too when PARAMS holds
it), best of --repeat: CPU and wall seconds, the CPU of `weigh_record` alone,
and this process's peak RSS (before that last step), so
the memory a bag needs is not hidden by what the bench itself holds. With
--stages, the CPU µs per paired sample of each stage (bag decode, kinematics,
torques, filter, load terms, lift detector). Prints one JSON object.

`identify`: wall and CPU seconds of identify's work (records, least squares,
analytical) on one core; -o writes the least-squares model.

`repeat`: a bag made of K copies of BAG, each shifted by the bag's span plus one
pressure period (a long bag without simulating it for as long: its cost is what
is measured, not its physics; the seams read as a jump of pose).
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from excavator_payload import cylinders, kinematics
from excavator_payload.analytical import identify_analytical, load_analytical
from excavator_payload.bags import BagData, ImuStream, PressureStream, read_bag, write_bag
from excavator_payload.derivatives import SavitzkyGolay
from excavator_payload.estimation import load_terms
from excavator_payload.identification import identify
from excavator_payload.lifts import LiftConfig, detect_lifts, model_uncertainty
from excavator_payload.machine import load_machine
from excavator_payload.model import load_model
from excavator_payload.records import load_record, record_of
from excavator_payload.samples import pair_latest
from excavator_payload.signals import arm_signals, raw_channels
from excavator_payload.weighing import weigh_record
from excavator_payload.yamlio import load_parameter_file

T = TypeVar('T')


def _cpu(f: Callable[[], T], repeat: int) -> tuple[float, float, T]:
    """Best CPU and wall seconds of `repeat` calls, and the last result."""
    cpu = wall = float('inf')
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        out = f()
        cpu, wall = min(cpu, time.process_time() - c0), min(wall, time.perf_counter() - t0)
    return cpu, wall, out


def weigh(args: argparse.Namespace) -> dict[str, Any]:
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    machine = load_machine(args.machine)
    model = load_model(args.params)
    held = load_parameter_file(args.params)
    analytical = (load_analytical(args.params)
                  if any(k.startswith('analytical_model') for k in held) else None)

    def run() -> tuple[int, float]:
        record = load_record(machine, args.bag, model.filter)
        weigh_record(machine, model, record, analytical=analytical)
        return len(record.signals.t), record.duration_s

    cpu, wall, (samples, duration) = _cpu(run, args.repeat)
    peak = _peak_rss_mib()
    record = load_record(machine, args.bag, model.filter)
    weigh_cpu, _, _ = _cpu(lambda: weigh_record(machine, model, record, analytical=analytical),
                           args.repeat)
    out: dict[str, Any] = {'bag': str(args.bag), 'bag_s': duration, 'samples': samples,
                           'cpu_s': cpu, 'wall_s': wall, 'weigh_cpu_s': weigh_cpu,
                           'max_rss_mib': peak}
    if args.stages:
        out['stages_us_per_sample'] = stages(machine, model, args.bag, samples)
    return out


def _peak_rss_mib() -> float:
    """This process's peak RSS (VmHWM: ru_maxrss would also count the RSS of the parent it was
    forked from)."""
    for line in Path('/proc/self/status').read_text().splitlines():
        if line.startswith('VmHWM:'):
            return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def identify_speed(args: argparse.Namespace) -> dict[str, Any]:
    """Wall and CPU seconds of identify's work on one core: the records, the least-squares and
    the analytical identification (as bench.py timed it in its own process before)."""
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    machine = load_machine(args.machine)
    filt = SavitzkyGolay()
    t0, c0 = time.perf_counter(), time.process_time()
    static = [load_record(machine, b, filt) for b in args.static]
    dynamic = [load_record(machine, b, filt) for b in args.dynamic]
    t1 = time.perf_counter()
    ident = identify(machine, static, dynamic, filt.window_s, filt.order, log=lambda m: None)
    identify_analytical(machine, static, dynamic, log=lambda m: None)
    out: dict[str, Any] = {'wall_s': time.perf_counter() - t0, 'cpu_s': time.process_time() - c0,
                           'records_wall_s': t1 - t0,
                           'data_s': sum(r.duration_s for r in static + dynamic)}
    if args.output:
        ident.model.save(args.output)
    out['scipy_optimize_import_s'] = _import_s('scipy.optimize')
    return out


def _import_s(module: str, repeat: int = 3) -> float:
    """Best wall seconds of importing `module` (after numpy) in a fresh interpreter on this core:
    identify's one-time cost of it (noise.fit_at imports it for nnls)."""
    import subprocess

    code = ('import time, numpy; t = time.perf_counter(); import ' + module
            + '; print(time.perf_counter() - t)')
    return min(float(subprocess.run([sys.executable, '-c', code], check=True, capture_output=True,
                                    text=True).stdout) for _ in range(repeat))


def stages(machine: Any, model: Any, bag: str, samples: int) -> dict[str, float]:
    """CPU µs per paired sample of each stage, best of three."""
    per = 1e6 / samples
    decode, _, data = _cpu(lambda: read_bag(bag), 3)
    s = pair_latest(data.imus, data.pressures)
    kin, _, state = _cpu(lambda: kinematics.arm_state(machine, s.quats, s.gyros), 3)
    torques, _, _ = _cpu(lambda: cylinders.joint_torques(machine, state.theta,
                                                         np.asarray(s.pressures, dtype=float)), 3)
    raw = raw_channels(machine, s.quats, s.gyros, s.pressures)
    filt, _, _ = _cpu(lambda: arm_signals(machine, s.t, raw, model.filter), 3)
    rec = record_of(machine, data, model.filter)
    terms_s, _, terms = _cpu(lambda: load_terms(machine, model, rec.signals), 3)
    config = LiftConfig.for_machine(machine.bucket_mass_empty)
    lifts, _, _ = _cpu(lambda: detect_lifts(rec.signals.t, terms, config,
                                            model_uncertainty(model)), 3)
    return {'bag decode': decode * per, 'kinematics': kin * per, 'torques': torques * per,
            'filter': filt * per, 'load terms': terms_s * per, 'lift detector': lifts * per}


def repeat(args: argparse.Namespace) -> dict[str, Any]:
    data = read_bag(args.bag)
    p = data.pressures
    period = float(np.median(np.diff(p.t_log)))
    span = data.end - data.start + period
    shifts = np.arange(args.times) * span

    def tiled(x: np.ndarray, shift: bool) -> np.ndarray:
        return (np.concatenate([x + d for d in shifts]) if shift
                else np.concatenate([x] * args.times))

    imus = {name: ImuStream(t_log=tiled(s.t_log, True), t_stamp=tiled(s.t_stamp, True),
                            quat=tiled(s.quat, False), gyro=tiled(s.gyro, False),
                            accel=tiled(s.accel, False)) for name, s in data.imus.items()}
    long = BagData(path=Path(args.out), imus=imus,
                   pressures=PressureStream(t_log=tiled(p.t_log, True), data=tiled(p.data, False)),
                   bad={}, start=data.start, end=data.end + float(shifts[-1]))
    t0 = time.perf_counter()
    write_bag(args.out, long.imus, long.pressures)
    return {'bag': str(args.out), 'bag_s': span * args.times, 'write_s': time.perf_counter() - t0}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='python benchmarks/offline_speed.py',
                                     description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest='what', required=True)
    w = sub.add_parser('weigh', help='weigh one bag as estimate does; CPU, wall, peak RSS')
    w.add_argument('--machine', required=True)
    w.add_argument('--params', required=True)
    w.add_argument('bag')
    w.add_argument('--repeat', type=int, default=3)
    w.add_argument('--stages', action='store_true', help='also the per-stage profile')
    r = sub.add_parser('repeat', help='write a bag of K shifted copies of BAG')
    r.add_argument('bag')
    r.add_argument('out')
    r.add_argument('--times', type=int, required=True)
    i = sub.add_parser('identify', help="identify's work from static and dynamic bags")
    i.add_argument('--machine', required=True)
    i.add_argument('--static', nargs='+', required=True)
    i.add_argument('--dynamic', nargs='+', required=True)
    i.add_argument('-o', '--output', help='write the least-squares model here')
    args = parser.parse_args(argv)
    out = {'weigh': weigh, 'repeat': repeat, 'identify': identify_speed}[args.what](args)
    json.dump(out, sys.stdout)
    sys.stdout.write('\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
