"""The `excavator-payload` command line (contract section 6).

Each verb lives in the module that owns its work and exposes
`register(subparsers)`; this file only assembles them. User mistakes exit 2
(usage) or 1 (bad data) with one line on stderr, never a traceback.
"""
from __future__ import annotations

import argparse
import gc
import importlib
import sys
from collections.abc import Sequence
from typing import NoReturn

from excavator_payload.errors import UserError
from excavator_payload.threads import single_blas_thread

VERBS: tuple[tuple[str, str, str], ...] = (
    ('simulate', 'excavator_payload.simulation.command',
     'write a bag of a simulated machine (contract section 2) and its ground truth'),
    ('identify', 'excavator_payload.commands.identify',
     'fit the model from empty-bucket bags, write PARAMS.yaml'),
    ('estimate', 'excavator_payload.commands.estimate', 'weigh the load in each bag'),
    ('replay', 'excavator_payload.live.replay',
     'publish a bag live at its recorded pace (x --rate)'),
    ('monitor', 'excavator_payload.nodes.monitor',
     'live view: current mass, lifts, truck total vs target'),
    ('demo', 'excavator_payload.commands.demo', 'the whole job on the shipped machine and bags'),
    ('records', 'excavator_payload.commands.records',
     'the production log: list, export, summary, verify'),
)
"""(verb, module, one-line help): a verb's module (numpy, rclpy, ...) is imported only when that
verb runs or shows its own help, so `excavator-payload --help` starts in a few tens of ms."""


class _Parser(argparse.ArgumentParser):
    """argparse that reports usage mistakes in one line and exits 2."""

    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f'{self.prog}: error: {message}\n')
        raise SystemExit(2)


def build_parser(verb: str | None = None) -> argparse.ArgumentParser:
    """The parser with `verb`'s module registered in full (None: every verb's); the other verbs
    are listed by name and help only."""
    parser = _Parser(
        prog='excavator-payload',
        description='Onboard payload weighing for hydraulic excavators: simulate, identify, '
        'estimate, replay, monitor.',
        epilog='example: excavator-payload estimate --machine config/machine.yaml '
        '--params params.yaml bags/dynamic_loaded_800 --json',
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest='verb', metavar='VERB', parser_class=_Parser)
    sub.required = True
    for name, module, help in VERBS:
        if verb is not None and name != verb:
            sub.add_parser(name, help=help, add_help=False)
            continue
        try:
            importlib.import_module(module).register(sub, help)
        except ModuleNotFoundError as exc:
            if not module.startswith(exc.name or '\0'):
                raise
    return parser


def _verb(argv: Sequence[str]) -> str:
    """The verb the command line names: its first argument that is not an option ('' for none:
    the top-level help or a usage error)."""
    return next((a for a in argv if not a.startswith('-')), '')


def main(argv: Sequence[str] | None = None) -> int:
    """Run the verb `argv` names (None: the process's own command line).

    As the process's command, the garbage collector is off while the verb's modules are imported
    (they make no garbage worth collecting) and they are then frozen out of it, as they live as
    long as the process; the objects left when the verb is done are frozen too, so the
    interpreter's exit does not collect them. For estimate: 14 ms of collections while
    importing, 30 ms of its 40 ms exit.
    """
    as_command = argv is None
    argv = list(sys.argv[1:] if argv is None else argv)
    single_blas_thread()  # before any verb imports numpy
    if as_command:
        gc.disable()
    parser = build_parser(_verb(argv))
    if as_command:
        gc.freeze()
        gc.enable()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except UserError as exc:
        sys.stderr.write(f'excavator-payload {args.verb}: error: {exc}\n')
        return exc.exit_code
    except KeyboardInterrupt:
        sys.stderr.write('interrupted\n')
        return 130
    finally:
        if as_command:
            gc.freeze()


if __name__ == '__main__':
    sys.exit(main())
