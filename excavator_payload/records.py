"""A bag made ready for the core: read, paired, turned into arm signals.

The offline commands (identify, estimate, demo, bench) all start here; the
nodes do the same steps per message (samples.LatestPairer, signals.raw_channels,
derivatives.StreamingSavitzkyGolay, signals.assemble).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from excavator_payload.bags import BagData, BagError, Topics, read_bag
from excavator_payload.derivatives import SavitzkyGolay
from excavator_payload.errors import UserError
from excavator_payload.machine import Machine
from excavator_payload.samples import pair_latest
from excavator_payload.signals import ArmSignals, arm_signals, raw_channels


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


def load_record(machine: Machine, path: str | Path, filt: SavitzkyGolay, topics: Topics = Topics()) -> Record:
    """Read and process one bag; UserError (one line) for anything the user must fix."""
    try:
        bag = read_bag(path, topics)
    except BagError as exc:
        raise UserError(str(exc)) from None
    samples = pair_latest(bag.imus, bag.pressures)
    if len(samples.t) < filt.length:
        raise UserError(f'{path}: too short: {len(samples.t)} paired samples, need at least {filt.length}')
    raw = raw_channels(machine, samples.quats, samples.gyros, samples.pressures)
    raw[~samples.valid] = np.nan
    return Record(path=Path(path), bag=bag, signals=arm_signals(machine, samples.t, raw, filt), raw=raw)
