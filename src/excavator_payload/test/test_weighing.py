"""weighing.weigh_record: the paper's four methods, the suite's single figure and the lifts of one
bag, as `estimate` reports them (contract section 6: a bag in which lifts were weighed has no
single figure)."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from excavator_payload.machine import load_machine
from excavator_payload.model import load_model
from excavator_payload.records import load_record
from excavator_payload.weighing import weigh_record

REPO = Path(__file__).resolve().parents[1]
MACHINE = load_machine(REPO / 'config' / 'machine.yaml')
BAGS = REPO / 'bags'

pytestmark = pytest.mark.slow


def _weigh(params_yaml: Path, bag: str):
    model = load_model(params_yaml)
    return weigh_record(MACHINE, model, load_record(MACHINE, BAGS / bag, model.filter))


def _truth(bag: str) -> dict:
    return json.loads((BAGS / f'{bag}.truth.json').read_text())


def test_a_constant_load_bag_has_one_figure_and_no_lift(params_yaml: Path) -> None:
    result = _weigh(params_yaml, 'dynamic_loaded_800')
    truth = _truth('dynamic_loaded_800')['payload_kg']
    assert result.lifts == []
    assert result.estimate_kg == pytest.approx(truth, rel=0.01)
    assert {'static', 'windowed', 'moving', 'all'} <= set(result.methods)


def test_a_cycles_bag_has_its_lifts_and_no_single_figure(params_yaml: Path) -> None:
    result = _weigh(params_yaml, 'cycles')
    truth = [lift['mass_kg'] for lift in _truth('cycles')['lifts']]
    assert result.estimate_kg is None
    assert [lift.mass_kg for lift in result.lifts] == pytest.approx(truth, rel=0.01)
    assert all(lift.sigma_kg > 0.0 for lift in result.lifts)
    out = result.as_json('cycles')
    assert out['estimate_kg'] is None and len(out['lifts']) == len(truth)
    assert [lift['mass_kg'] for lift in out['lifts']] == [
        round(lift.mass_kg, 2) for lift in result.lifts]
