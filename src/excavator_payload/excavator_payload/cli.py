"""The `excavator-payload` command line (contract section 6).

Each verb lives in the module that owns its work and exposes
`register(subparsers)`; this file only assembles them. User mistakes exit 2
(usage) or 1 (bad data) with one line on stderr, never a traceback.
"""
from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from typing import NoReturn

from excavator_payload.errors import UserError

VERBS: tuple[tuple[str, str], ...] = (
    ('simulate', 'excavator_payload.simulation.command'),
    ('identify', 'excavator_payload.commands.identify'),
    ('estimate', 'excavator_payload.commands.estimate'),
    ('replay', 'excavator_payload.live.replay'),
    ('monitor', 'excavator_payload.nodes.monitor'),
    ('demo', 'excavator_payload.commands.demo'),
    ('records', 'excavator_payload.commands.records'),
)


class _Parser(argparse.ArgumentParser):
    """argparse that reports usage mistakes in one line and exits 2."""

    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f'{self.prog}: error: {message}\n')
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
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
    for _, module in VERBS:
        try:
            importlib.import_module(module).register(sub)
        except ModuleNotFoundError as exc:
            if not module.startswith(exc.name or '\0'):
                raise
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except UserError as exc:
        sys.stderr.write(f'excavator-payload {args.verb}: error: {exc}\n')
        return exc.exit_code
    except KeyboardInterrupt:
        sys.stderr.write('interrupted\n')
        return 130


if __name__ == '__main__':
    sys.exit(main())
