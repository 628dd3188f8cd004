"""What the offline verbs share: loading the machine and model, progress on stderr."""
from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

from excavator_payload.analytical import AnalyticalParameters, load_analytical
from excavator_payload.errors import UserError
from excavator_payload.machine import Machine, MachineError, load_machine
from excavator_payload.model import PayloadModel, load_model
from excavator_payload.yamlio import ParameterFileError, load_parameter_file


def positive_int(expected: str) -> Callable[[str], int]:
    """An argparse type: an integer ≥ 1; anything else is a usage error naming `expected`."""
    def parse(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            n = 0
        if n < 1:
            raise argparse.ArgumentTypeError(f'not {expected}: {text!r}')
        return n
    return parse


def machine_arg(path: str) -> Machine:
    try:
        return load_machine(path)
    except (MachineError, ParameterFileError) as exc:
        raise UserError(str(exc)) from None


def model_arg(path: str, machine: Machine) -> PayloadModel:
    try:
        return load_model(path, machine.name)
    except ParameterFileError as exc:
        raise UserError(str(exc)) from None


def analytical_arg(path: str, machine: Machine) -> AnalyticalParameters | None:
    """The second seed's parameters from PARAMS.yaml, or None when the file holds none."""
    try:
        tree = load_parameter_file(path)
        if ('analytical_model' not in tree
            and not any(k.startswith('analytical_model.') for k in tree)):
            return None
        return load_analytical(path, machine.name)
    except ParameterFileError as exc:
        raise UserError(str(exc)) from None


def writable_file(path: str) -> Path:
    """An output file path that can be written (checked before long work starts)."""
    p = Path(path)
    if p.is_dir():
        raise UserError(f'{path}: is a directory, not a file to write')
    if not p.parent.exists():
        raise UserError(f'{path}: its folder {p.parent} does not exist')
    if not os.access(p.parent, os.W_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise UserError(f'{path}: not writable')
    return p


def writable_dir(path: str) -> Path:
    """An output folder that exists or can be made."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UserError(f'{path}: exists and is not a folder')
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f'{path}: cannot make the folder ({exc.strerror})') from None
    return p


def existing_bag(path: str) -> Path:
    p = Path(path)
    if not p.exists():
        raise UserError(f'{path}: no such bag')
    return p


class Progress:
    """One line per step on stderr, with the time since start."""

    def __init__(self, quiet: bool = False) -> None:
        self.quiet = quiet
        self.t0 = time.perf_counter()

    def __call__(self, message: str) -> None:
        if not self.quiet:
            sys.stderr.write(f'[{time.perf_counter() - self.t0:6.1f} s] {message}\n')
            sys.stderr.flush()
