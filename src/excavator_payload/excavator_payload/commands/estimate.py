"""`excavator-payload estimate`: weigh the load in bags offline, with the nodes' own code."""
from __future__ import annotations

import argparse
import json
import sys

from excavator_payload.commands.common import (
    Progress,
    analytical_arg,
    existing_bag,
    machine_arg,
    model_arg,
)
from excavator_payload.lifts import LiftConfig
from excavator_payload.records import load_record
from excavator_payload.weighing import weigh_record

EXAMPLE = """example:
  excavator-payload estimate --machine config/machine.yaml --params params.yaml \\
      bags/dynamic_loaded_800 bags/cycles --json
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
    results = []
    for k, path in enumerate(paths, 1):
        progress(f'weighing {path} ({k}/{len(paths)})')
        record = load_record(machine, path, model.filter)
        result = weigh_record(machine, model, record, config, analytical=analytical)
        results.append(result.as_json(str(path)))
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
