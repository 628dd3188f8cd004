"""`excavator-payload identify`: fit the empty-bucket model from bags and write PARAMS.yaml."""
from __future__ import annotations

import argparse

from excavator_payload.analytical import identify_analytical
from excavator_payload.commands.common import (
    Progress,
    existing_bag,
    machine_arg,
    writable_dir,
    writable_file,
)
from excavator_payload.derivatives import SavitzkyGolay
from excavator_payload.errors import UserError
from excavator_payload.identification import identify
from excavator_payload.records import load_record
from excavator_payload.report import write_identification_report
from excavator_payload.yamlio import write_parameter_file

EXAMPLE = """example:
  excavator-payload identify --machine config/machine.yaml \\
      --static bags/static_empty --dynamic bags/dynamic_empty -o params.yaml --report out/report
"""


def register(sub: argparse._SubParsersAction, help: str) -> None:
    p = sub.add_parser('identify', help=help,
                       description='Identify the decoupled arm model (static poses, free-space '
                       "motion, friction) and the second seed's analytical model from "
                       'empty-bucket rosbag2 bags and write both into one ROS 2 parameter file.',
                       epilog=EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--machine', required=True,
                   help='machine description YAML (contract section 3)')
    p.add_argument('--static', nargs='+', required=True, metavar='BAG',
                   help='bags with rest poses (each rest ≥ 1 s)')
    p.add_argument('--dynamic', nargs='+', required=True, metavar='BAG',
                   help='bags with free-space motion')
    p.add_argument('-o', '--output', required=True, metavar='PARAMS.yaml',
                   help='parameter file to write')
    p.add_argument('--report', metavar='DIR',
                   help='write a markdown report with tables and plots here')
    p.add_argument('--window', type=float, default=SavitzkyGolay().window_s,
                   help='derivative filter window [s]')
    p.add_argument('--order', type=int, default=SavitzkyGolay().order,
                   help='derivative filter polynomial order')
    p.add_argument('--quiet', action='store_true', help='no progress on stderr')
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    progress = Progress(args.quiet)
    machine = machine_arg(args.machine)
    filt = SavitzkyGolay(window_s=args.window, order=args.order)
    bags = [existing_bag(b) for b in args.static + args.dynamic]
    writable_file(args.output)
    if args.report:
        writable_dir(args.report)
    records = []
    for k, path in enumerate(bags, 1):
        progress(f'reading {path} ({k}/{len(bags)})')
        records.append(load_record(machine, path, filt))
    static, dynamic = records[:len(args.static)], records[len(args.static):]
    progress('fitting')
    result = identify(machine, static, dynamic, filt.window_s, filt.order, log=progress)
    params = result.model.to_parameters()
    progress("fitting the second seed's analytical model (recursive, outermost link first)")
    try:
        analytical, notes = identify_analytical(machine, static, dynamic, log=progress)
        params |= analytical.to_parameters()
        result.warnings.extend(f'analytical: {n}' for n in notes)
    except UserError as exc:
        result.warnings.append(f'analytical model not identified: {exc}')
        progress(f'warning: analytical model not identified: {exc}')
    try:
        write_parameter_file(args.output, params)
    except OSError as exc:
        raise UserError(f'{args.output}: cannot write ({exc.strerror})') from None
    progress(f'wrote {args.output}')
    if args.report:
        path = write_identification_report(args.report, machine, result, static, dynamic)
        progress(f'wrote {path}')
    return 0
