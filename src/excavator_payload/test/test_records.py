"""records.load_record: a bag's signals on the pressure-message time base, and the one-line
errors for what the user must fix (a bag that is too short, pressures in the wrong unit)."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from excavator_payload.bridging import BRIDGE_S
from excavator_payload.derivatives import SavitzkyGolay
from excavator_payload.errors import UserError
from excavator_payload.machine import load_machine
from excavator_payload.records import load_record

REPO = Path(__file__).resolve().parents[1]
MACHINE = load_machine(REPO / 'config' / 'machine.yaml')
BAGS = REPO / 'bags'


@pytest.fixture(scope='module')
def record():
    return load_record(MACHINE, BAGS / 'static_empty', SavitzkyGolay())


def test_one_sample_per_pressure_message_at_its_log_time_and_short_holes_bridged(record) -> None:
    pressures = record.bag.pressures
    t = record.signals.t
    assert len(record.signals) == record.raw.shape[0] >= len(pressures.t_log)
    assert np.all(np.isin(pressures.t_log, t))
    # the samples filled in lie in holes no longer than BRIDGE_S, at about the nominal period
    filled = ~np.isin(t, pressures.t_log)
    hole = np.searchsorted(pressures.t_log, t[filled])
    assert np.all(pressures.t_log[hole] - pressures.t_log[hole - 1] <= BRIDGE_S)
    at, spacing = np.flatnonzero(filled), np.diff(t)
    assert np.all(spacing[at - 1] < 1.5 / 200.0) and np.all(spacing[at] < 1.5 / 200.0)
    assert record.duration_s == pytest.approx(pressures.t_log[-1] - pressures.t_log[0])


def test_samples_valid_except_within_half_a_filter_window_of_the_ends(record) -> None:
    """The centred Savitzky–Golay filter has no full window there (the nodes' streaming filter
    starts as late), so those samples are invalid; a clean bag is valid everywhere else."""
    valid = record.signals.valid
    half = SavitzkyGolay().length // 2
    assert not valid[:half].any() and not valid[-half:].any()
    assert valid[half:-half].mean() > 0.999


def test_a_bag_shorter_than_the_filter_is_refused_naming_it(record) -> None:
    long_filter = SavitzkyGolay(window_s=2.0 * record.duration_s)
    with pytest.raises(UserError, match='too short'):
        load_record(MACHINE, BAGS / 'static_empty', long_filter)


def test_pressures_in_the_wrong_unit_are_refused_naming_the_key() -> None:
    in_bar = replace(MACHINE, pressure_scale=1.0e5)  # a Pa bag read as bar: 1e5 times too high
    with pytest.raises(UserError, match='pressure_scale'):
        load_record(in_bar, BAGS / 'static_empty', SavitzkyGolay())


def test_a_missing_bag_is_one_line() -> None:
    with pytest.raises(UserError) as err:
        load_record(MACHINE, BAGS / 'no_such_bag', SavitzkyGolay())
    assert 'no_such_bag' in str(err.value) and '\n' not in str(err.value)
