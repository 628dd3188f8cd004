"""signals.ArmSignals: take() and finite() keep every field aligned sample for sample; finite()
replaces only what is invalid (so vectorised formulas never see NaN) and leaves valid samples
bit-identical."""
from __future__ import annotations

from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from excavator_payload.derivatives import SavitzkyGolay
from excavator_payload.machine import load_machine
from excavator_payload.records import load_record
from excavator_payload.signals import ArmSignals

REPO = Path(__file__).resolve().parents[1]
MACHINE = load_machine(REPO / 'config' / 'machine.yaml')


@pytest.fixture(scope='module')
def sig() -> ArmSignals:
    return load_record(MACHINE, REPO / 'bags' / 'dynamic_empty', SavitzkyGolay()).signals


def _arrays(s: ArmSignals) -> dict[str, np.ndarray]:
    out = {f.name: getattr(s, f.name) for f in fields(s) if f.name != 'motion'}
    out |= {f'motion.{f.name}': getattr(s.motion, f.name) for f in fields(s.motion)}
    return out


def test_take_selects_the_same_samples_of_every_field(sig: ArmSignals) -> None:
    index = np.arange(100, 400, 7)
    part = sig.take(index)
    assert len(part) == index.size
    for name, whole in _arrays(sig).items():
        np.testing.assert_array_equal(_arrays(part)[name], whole[index], err_msg=name)


def test_finite_zeroes_the_invalid_samples_only(sig: ArmSignals) -> None:
    assert not sig.valid.all()  # the filter's edges
    assert not np.isfinite(sig.motion.deps[~sig.valid]).all()
    clean = sig.finite()
    for name, value in _arrays(clean).items():
        if name in ('t', 'valid', 'theta', 'tau', 'gyro_rates'):
            np.testing.assert_array_equal(value, _arrays(sig)[name], err_msg=name)
            continue
        assert np.isfinite(value).all(), name
        np.testing.assert_array_equal(value[sig.valid], _arrays(sig)[name][sig.valid],
                                      err_msg=name)
        assert not value[~sig.valid].any(), name


def test_finite_of_all_valid_signals_is_the_same_object(sig: ArmSignals) -> None:
    inner = sig.take(np.flatnonzero(sig.valid))
    assert inner.finite() is inner
