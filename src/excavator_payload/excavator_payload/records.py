"""A bag made ready for the core: read, paired, turned into arm signals.

The offline commands (identify, estimate, demo, bench) all start here; the
nodes do the same steps per message (samples.LatestPairer, signals.raw_channels,
derivatives.StreamingSavitzkyGolay, signals.assemble).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from excavator_payload.bags import BagData, BagError, read_bag
from excavator_payload.bridging import bridge
from excavator_payload.derivatives import SavitzkyGolay
from excavator_payload.errors import UserError
from excavator_payload.machine import Machine
from excavator_payload.samples import (
    PRESSURE_MAX_PA,
    PRESSURE_MIN_PA,
    Samples,
    pair_latest,
    pressures_in_range,
)
from excavator_payload.signals import ArmSignals, arm_signals, raw_channels
from excavator_payload.topics import Topics


@dataclass(frozen=True)
class Record:
    """One bag's signals on the pressure-message time base."""

    path: Path
    bag: BagData
    signals: ArmSignals
    raw: np.ndarray

    @property
    def duration_s(self) -> float:
        t = self.signals.t
        return float(t[-1] - t[0]) if len(t) > 1 else 0.0


def load_record(machine: Machine, path: str | Path, filt: SavitzkyGolay,
                topics: Topics = Topics()) -> Record:
    """Read and process one bag; UserError (one line) for anything the user must fix."""
    try:
        bag = read_bag(path, topics)
    except BagError as exc:
        raise UserError(str(exc)) from None
    return record_of(machine, bag, filt)


def record_of(machine: Machine, bag: BagData, filt: SavitzkyGolay) -> Record:
    """The record of streams already in memory (a bag read, a simulation); UserError (one line)
    for anything the user must fix."""
    path = bag.path
    samples = _pressures_checked(machine, path, pair_latest(bag.imus, bag.pressures))
    if len(samples.t) < filt.length:
        raise UserError(f'{path}: too short: {len(samples.t)} paired samples, need at least '
                        f'{filt.length}')
    raw = raw_channels(machine, samples.quats, samples.gyros, samples.pressures)
    raw[~samples.valid] = np.nan
    t, raw, _ = bridge(samples.t, raw, filt.rate_hz)
    del samples  # the paired streams, as large as the bag's, are not needed by the filter
    return Record(path=Path(path), bag=bag, signals=arm_signals(machine, t, raw, filt), raw=raw)


PRESSURE_HELD_MIN_PA = 0.5e6
"""A bag whose highest chamber pressure stays below this [Pa] cannot hold the arm up: wrong
`pressure_scale`."""


def _pressures_checked(machine: Machine, path: str | Path, samples: Samples) -> Samples:
    """The samples whose pressures are physically possible (as the nodes skip the others);
    UserError when none are, or when the bag's pressures are all too low to hold the arm (a bag in
    bar read as Pa)."""
    scale = machine.pressure_scale
    hint = f'with pressure_scale {scale:g}; is machine.pressure_scale right for this bag?'
    ok = pressures_in_range(samples.pressures, scale)
    if ok.size and not ok.any():
        raise UserError(f'{path}: every pressure message is outside {PRESSURE_MIN_PA / 1e6:g}..'
                        f'{PRESSURE_MAX_PA / 1e6:g} MPa {hint}')
    if ok.size and float(np.max(samples.pressures[ok])) * scale < PRESSURE_HELD_MIN_PA:
        raise UserError(f'{path}: the highest chamber pressure is '
                        f'{float(np.max(samples.pressures[ok])) * scale:.3g} Pa {hint}')
    return samples if ok.all() else samples.select(ok)
