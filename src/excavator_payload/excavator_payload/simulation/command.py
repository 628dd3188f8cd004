"""The `simulate` verb: write a bag of a simulated machine and its ground truth beside it."""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from excavator_payload.errors import UserError
from excavator_payload.machine import load_machine
from excavator_payload.simulation import truth_path
from excavator_payload.simulation.scenarios import DEFAULT_DURATION, SCENARIOS

MIN_DURATION = {'static': 10.0, 'dynamic': 6.0, 'cycles': 25.0}

EPILOG = """\
example:
  excavator-payload simulate --machine config/machine.yaml --scenario cycles \\
      --payload 800 --seed 7 --pitch 2 --roll -1 -o out/cycles_slope

  perfect sensors and no friction (for tests):
  excavator-payload simulate --machine config/machine.yaml --scenario static \\
      --payload 0 --seed 1 --friction-scale 0 --noise-scale 0 -o out/ideal

The ground truth goes to BAG.truth.json beside the bag directory.
"""


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser], help: str) -> None:
    p = subparsers.add_parser(
        'simulate',
        help=help,
        description='Simulate the machine of M.yaml with a true arm, cylinder friction and noisy, '
        'biased, quantised sensors, and write a contract bag (rosbag2, mcap) plus BAG.truth.json.',
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--machine', required=True, metavar='M.yaml',
                   help='machine description (ROS 2 parameter file)')
    p.add_argument('--scenario', required=True, choices=SCENARIOS,
                   help='static: rest poses; dynamic: free-space motion; cycles: dig, '
                        'lift, swing, dump')
    p.add_argument('--payload', type=float, default=0.0, metavar='KG',
                   help='load in the bucket [kg] (cycles: the mean bucketful, ±25%%); default 0')
    p.add_argument('--seed', type=int, default=0, metavar='N',
                   help='random seed; same seed, same bag (default 0)')
    p.add_argument('-o', '--output', required=True, metavar='BAG', help='bag directory to create')
    p.add_argument('--duration', type=float, default=None, metavar='S',
                   help='length [s] (default: '
                   + ', '.join(f'{k} {v:g}' for k, v in DEFAULT_DURATION.items()) + ')')
    p.add_argument('--pitch', type=float, default=0.0, metavar='DEG',
                   help='undercarriage slope: cabin pitch at slew angle 0, nose up positive [deg]')
    p.add_argument('--roll', type=float, default=0.0, metavar='DEG',
                   help='undercarriage slope: cabin roll at slew angle 0, left side up '
                        'positive [deg]')
    p.add_argument('--friction-scale', type=float, default=1.0, metavar='X',
                   help='multiplies cylinder friction (Coulomb ~1.4-1.6 kN, static 1.3x, viscous '
                        '~20 kN s/m); 0 = none')
    p.add_argument('--noise-scale', type=float, default=1.0, metavar='X',
                   help='multiplies sensor noise, biases and stamp jitter; 0 = perfect '
                        '(still quantised)')
    p.add_argument('--overwrite', action='store_true',
                   help='replace BAG (and its truth file) if it exists')
    p.set_defaults(run=run)


def _check(args: argparse.Namespace) -> None:
    for name in ('payload', 'pitch', 'roll', 'friction_scale', 'noise_scale'):
        if not math.isfinite(getattr(args, name)):
            raise UserError(f'--{name.replace("_", "-")} must be a finite number', 2)
    if args.payload < 0:
        raise UserError('--payload must be >= 0 kg', 2)
    if args.friction_scale < 0 or args.noise_scale < 0:
        raise UserError('--friction-scale and --noise-scale must be >= 0', 2)
    if abs(args.pitch) > 20 or abs(args.roll) > 20:
        raise UserError('--pitch and --roll beyond 20 deg: no excavator works on such a slope', 2)
    if args.duration is not None:
        if not math.isfinite(args.duration) or args.duration < MIN_DURATION[args.scenario]:
            raise UserError(f'--duration of a {args.scenario} bag must be at least '
                            f'{MIN_DURATION[args.scenario]:g} s', 2)
        if args.duration > 3600:
            raise UserError('--duration over an hour: split it into several bags', 2)


def run(args: argparse.Namespace) -> int:
    # the simulator (0.4 s) only for `simulate`: the CLI imports every verb's module
    from excavator_payload.simulation.simulator import Options, simulate, write

    _check(args)
    out = Path(args.output)
    if not args.overwrite and (out.exists() or truth_path(out).exists()):
        raise UserError(f'{out}: exists already (use --overwrite to replace it)')
    if not out.parent.is_dir():
        raise UserError(f'{out.parent}: no such directory')
    try:
        machine = load_machine(args.machine)
    except (ValueError, OSError) as exc:  # MachineError, ParameterFileError, unreadable file
        raise UserError(str(exc)) from exc
    options = Options(duration=args.duration, pitch=math.radians(args.pitch),
                      roll=math.radians(args.roll), friction_scale=args.friction_scale,
                      noise_scale=args.noise_scale)
    try:
        result = simulate(machine, args.scenario, args.payload, args.seed, options)
    except ValueError as exc:
        raise UserError(f'{args.machine}: {exc}') from exc
    write(result, out, overwrite=args.overwrite)
    sys.stderr.write(f'wrote {out} and {truth_path(out)}\n')
    return 0
