"""`excavator-payload estimate`: weigh the load in bags offline, with the nodes' own code."""
from __future__ import annotations

import argparse
import functools
import json
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from excavator_payload.analytical import AnalyticalParameters
from excavator_payload.commands.common import (
    Progress,
    analytical_arg,
    existing_bag,
    machine_arg,
    model_arg,
    positive_int,
)
from excavator_payload.errors import UserError
from excavator_payload.lifts import LiftConfig
from excavator_payload.machine import Machine
from excavator_payload.model import PayloadModel
from excavator_payload.records import load_record
from excavator_payload.weighing import weigh_record

if TYPE_CHECKING:
    from concurrent.futures import Future

EXAMPLE = """examples:
  excavator-payload estimate --machine config/machine.yaml --params params.yaml \\
      bags/dynamic_loaded_800 bags/cycles --json
  excavator-payload estimate --machine config/machine.yaml --params params.yaml \\
      --jobs 4 --json shift/*/   # many bags, one process per core
"""


def register(sub: argparse._SubParsersAction, help: str) -> None:
    p = sub.add_parser('estimate', help=help,
                       description="Weigh the load in each bag by the paper's methods (static, "
                       "windowed, moving, all) and the second seed's analytical method, and "
                       'detect lifts.',
                       epilog=EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--machine', required=True, help='machine description YAML')
    p.add_argument('--params', required=True, metavar='PARAMS.yaml',
                   help='parameters written by identify')
    p.add_argument('bags', nargs='+', metavar='BAG')
    p.add_argument('--json', action='store_true',
                   help='print one JSON object on stdout (contract section 6)')
    p.add_argument('--no-tare', action='store_true',
                   help="report lifts gross: no carry-back tare after the dump (the "
                        "node's tare:=false)")
    p.add_argument('--jobs', type=positive_int('a number of processes >= 1'), default=1,
                   metavar='N',
                   help='weigh N bags at a time, in N processes (default 1); the output keeps '
                        'the order of the bags')
    p.add_argument('--quiet', action='store_true', help='no progress on stderr')
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    progress = Progress(args.quiet or False)
    machine = machine_arg(args.machine)
    model = model_arg(args.params, machine)
    analytical = analytical_arg(args.params, machine)
    if analytical is None:
        progress(f'{args.params} holds no analytical_model: the analytical method is left out')
    paths = [existing_bag(b) for b in args.bags]
    config = LiftConfig.for_machine(machine.bucket_mass_empty, tare=not args.no_tare)
    job = _Job(machine, model, config, analytical)
    jobs = min(args.jobs, len(paths))
    if jobs == 1:
        results = []
        for k, path in enumerate(paths, 1):
            progress(f'weighing {path} ({k}/{len(paths)})')
            results.append(job.weigh(path))
    else:
        progress(f'weighing {len(paths)} bags in {jobs} processes')
        results = list(_in_pool(job, paths, jobs, progress))
    if args.json:
        json.dump({'bags': results}, sys.stdout)
        sys.stdout.write('\n')
    else:
        for r in results:
            est = r['estimate_kg']
            print(f"{r['bag']}: {'—' if est is None else f'{est:.1f} kg'}")
            for name, m in r['methods'].items():
                mass = '—' if m['mass_kg'] is None else f"{m['mass_kg']:.1f} kg"
                print(f'  {name:<9} {mass:>10}  ({m["samples"]} samples)')
            for lift in r['lifts']:
                print(f"  lift {lift['start']:.2f}–{lift['end']:.2f} s: {lift['mass_kg']:.1f} ± "
                      f"{lift['sigma_kg']:.1f} kg"
                      f" (gross {lift['gross_kg']:.1f}, tare {lift['tare_kg']:.1f})")
            for lift in r.get('analytical', {}).get('lifts', []):
                print(f"  analytical lift {lift['start']:.2f}–{lift['end']:.2f} s: "
                      f"{lift['mass_kg']:.1f} kg")
    return 0


@dataclass(frozen=True)
class _Job:
    """What weighs one bag: the machine, model, lift thresholds and second seed."""

    machine: Machine
    model: PayloadModel
    config: LiftConfig
    analytical: AnalyticalParameters | None

    def weigh(self, path: Path) -> dict[str, Any]:
        record = load_record(self.machine, path, self.model.filter)
        result = weigh_record(self.machine, self.model, record, self.config,
                              analytical=self.analytical)
        return result.as_json(str(path))


_WORKER: _Job | None = None


def _start_worker(job: _Job) -> None:
    global _WORKER
    _WORKER = job


def _weigh_in_worker(path: Path) -> dict[str, Any] | tuple[str, int]:
    """The bag's JSON, or a UserError's (message, exit code)."""
    assert _WORKER is not None, 'the pool starts its workers with the job'
    try:
        return _WORKER.weigh(path)
    except UserError as exc:
        return str(exc), exc.exit_code


def _in_pool(job: _Job, paths: Sequence[Path], jobs: int,
             progress: Progress) -> Iterator[dict[str, Any]]:
    """The bags weighed `jobs` at a time, in their order; a bag's UserError ends the run, as it
    does one bag at a time (the first in the bags' order)."""
    from concurrent.futures import ProcessPoolExecutor  # with --jobs only: 25 ms of imports

    with ProcessPoolExecutor(max_workers=jobs, initializer=_start_worker,
                             initargs=(job,)) as pool:
        futures = [pool.submit(_weigh_in_worker, path) for path in paths]
        done = [0]

        def report(path: Path, future: Future[dict[str, Any] | tuple[str, int]]) -> None:
            if not future.cancelled():
                done[0] += 1
                progress(f'weighed {path} ({done[0]}/{len(paths)})')

        for future, path in zip(futures, paths, strict=True):
            future.add_done_callback(functools.partial(report, path))
        try:
            for future in futures:
                result = future.result()
                if isinstance(result, tuple):
                    raise UserError(*result)
                yield result
        finally:
            for future in futures:
                future.cancel()
