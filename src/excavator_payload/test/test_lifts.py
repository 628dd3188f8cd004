"""Tests of excavator_payload.lifts: the streaming lift detector and the truck.

Synthetic block streams give each block the sums a mass M in free space
produces (Σy·Δτ = M·Σy² on both load rows); contact gives the τ34 and τ23 rows
different masses. One end-to-end run weighs the shipped cycles bag with
parameters identified from the shipped empty-bucket bags.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from excavator_payload.derivatives import SavitzkyGolay
from excavator_payload.identification import identify
from excavator_payload.lifts import BLOCK, Block, Lift, LiftConfig, LiftDetector, Truck, blocks, detect_lifts
from excavator_payload.machine import load_machine
from excavator_payload.model import load_model
from excavator_payload.records import load_record
from excavator_payload.weighing import weigh_record

ROOT = Path(__file__).resolve().parents[1]
BAGS = ROOT / 'bags'
DT = 1.0 / 200.0
BLOCK_S = BLOCK * DT
YY = np.array([2.0e3, 6.0e3])  # Σy² of one block for rows τ34, τ23


def stream(pieces, yy_noise: float = 0.0, seed: int = 0) -> list[Block]:
    """Blocks from (duration [s], mass on τ34, mass on τ23[, valid]) pieces; mass None = no lever (y = 0)."""
    rng = np.random.default_rng(seed)
    out: list[Block] = []
    k = 0
    for piece in pieces:
        duration, m34, m23, *valid = piece
        for _ in range(int(round(duration / BLOCK_S))):
            yy = YY * (1.0 + yy_noise * rng.uniform(-1, 1, 2))
            t0 = k * BLOCK_S
            out.append(Block(t0, t0 + (BLOCK - 1) * DT, np.array([m34, m23]) * yy, yy, valid[0] if valid else True,
                             wyd=m23 * yy[1], wyy=yy[1]))
            k += 1
    return out


def run(blocks_: list[Block], config: LiftConfig = LiftConfig()) -> tuple[list[Lift], LiftDetector, list[int]]:
    det = LiftDetector(config)
    lifts, when = [], []
    for i, b in enumerate(blocks_):
        lift = det.step(b)
        if lift is not None:
            lifts.append(lift)
            when.append(i)
    return lifts, det, when


def free(duration: float, mass: float) -> tuple[float, float, float]:
    return (duration, mass, mass)


def test_clean_lift_is_weighed_exactly_once():
    # empty 2 s, lift 800 kg for 6 s, dump and empty for 2 s; Σy² varies ±30 % per block
    blocks_ = stream([free(2.0, 0.0), free(6.0, 800.0), free(2.0, 0.0)], yy_noise=0.3)
    lifts, det, when = run(blocks_)
    assert len(lifts) == 1
    lift = lifts[0]
    assert lift.mass_kg == pytest.approx(800.0, rel=1e-12)
    # inside the loaded stretch, and most of it (the start guard and the dump guard are left out)
    assert 2.0 <= lift.start < 2.0 + 0.5 and 8.0 - 1.2 < lift.end <= 8.0
    # reported at the dump: once the 0.5 s mass fell below half the lift's, within 0.5 s
    assert 8.0 < blocks_[when[0]].t1 < 8.0 + 0.5
    assert det.state == 'empty' and not det.in_lift
    assert lift.as_json() == {'start': round(lift.start, 3), 'end': round(lift.end, 3), 'mass_kg': 800.0}


def test_detector_state_while_lifting():
    blocks_ = stream([free(1.0, 0.0), free(3.0, 500.0)])
    det = LiftDetector()
    states = []
    for b in blocks_:
        assert det.step(b) is None
        states.append(det.in_lift)
    # the lift is confirmed after the short-window mass stays above on_kg for confirm_s
    first = states.index(True)
    assert 1.0 + 1.0 <= blocks_[first].t1 < 1.0 + 1.0 + 0.5
    assert all(states[first:])
    assert det.mass_kg == pytest.approx(500.0)


def test_contact_never_starts_a_lift():
    # digging: the bucket pushed against the ground loads τ23 and τ34 very differently
    blocks_ = stream([free(1.0, 0.0), (6.0, 200.0, 2500.0), (2.0, 2400.0, 300.0), free(1.0, 0.0)])
    lifts, det, _ = run(blocks_)
    assert lifts == []
    det = LiftDetector()
    for b in blocks_[20 + 10:20 + 120]:  # well inside the first contact stretch
        det.step(b)
        assert det.contact and det.mass_kg is None and det.state == 'empty'


def test_dig_then_lift_weighs_only_the_free_space_part():
    blocks_ = stream([free(1.0, 0.0), (4.0, 300.0, 2000.0), free(5.0, 700.0), free(2.0, 0.0)])
    lifts, _, _ = run(blocks_)
    assert len(lifts) == 1
    assert lifts[0].mass_kg == pytest.approx(700.0, rel=1e-9)
    assert lifts[0].start >= 5.0  # no contact block inside the weighed stretch


def test_dip_below_the_dump_fraction_ends_the_lift_once():
    cfg = LiftConfig()
    # 800 kg for 5 s, then the load falls to 300 kg (below dump_fraction·800 = 400) and stays
    blocks_ = stream([free(1.0, 0.0), free(5.0, 800.0), free(4.0, 300.0)])
    lifts, det, when = run(blocks_)
    assert len(lifts) == 1 and lifts[0].mass_kg == pytest.approx(800.0, rel=1e-12)
    # the remaining 300 kg (above on_kg) starts a new lift, which is not closed before the data ends
    assert det.in_lift
    # a dip that stays above the dump fraction does not end it: one lift, reported at the real dump
    assert cfg.dump_fraction * 800.0 < 480.0
    blocks_ = stream([free(1.0, 0.0), free(4.0, 800.0), free(1.5, 480.0), free(4.0, 800.0), free(2.0, 0.0)])
    lifts, _, when = run(blocks_)
    assert len(lifts) == 1
    assert blocks_[when[0]].t1 > 10.5
    assert 480.0 < lifts[0].mass_kg < 800.0


def test_topping_up_the_bucket_weighs_the_load_that_is_dumped():
    # lift 800 kg, back to the ground to dig more (contact), lift 1200 kg, dump
    blocks_ = stream([free(1.0, 0.0), free(4.0, 800.0), (3.0, 300.0, 2500.0), free(4.0, 1200.0), free(2.0, 0.0)])
    lifts, _, _ = run(blocks_)
    truck = Truck()
    for lift in lifts:
        truck.add(lift)
    assert truck.total_kg == pytest.approx(1200.0, rel=0.01)  # what reached the truck
    assert lifts[-1].mass_kg == pytest.approx(1200.0, rel=0.01) and lifts[-1].start >= 8.0


def test_invalid_block_drops_the_lift_in_progress():
    pieces = [free(1.0, 0.0), free(3.0, 800.0), (BLOCK_S, 800.0, 800.0, False), free(1.0, 0.0)]
    lifts, det, _ = run(stream(pieces))
    assert lifts == []
    det2 = LiftDetector()
    seen_lift = False
    for b in stream(pieces):
        det2.step(b)
        seen_lift |= det2.in_lift
        if not b.valid:
            assert det2.state == 'empty' and det2.mass_kg is None and not det2.contact
    assert seen_lift  # the lift had started before the fault
    # after the fault the detector starts afresh: a new lift is weighed on its own samples only
    pieces = [free(1.0, 0.0), free(3.0, 1500.0), (BLOCK_S, 0.0, 0.0, False), free(4.0, 600.0), free(2.0, 0.0)]
    lifts, _, _ = run(stream(pieces))
    assert len(lifts) == 1 and lifts[0].mass_kg == pytest.approx(600.0, rel=1e-12)
    assert lifts[0].start > 4.0


def test_lift_shorter_than_min_lift_s_is_not_reported():
    # 1.5 s loaded: confirmed (1 s), but the weighed body after the guards is ~0.6 s < min_lift_s
    pieces = [free(1.0, 0.0), free(1.5, 800.0), free(2.0, 0.0)]
    lifts, det, _ = run(stream(pieces))
    assert lifts == [] and det.state == 'empty'
    # the same stream with a shorter minimum is reported, so it is min_lift_s that dropped it
    lifts, _, _ = run(stream(pieces), LiftConfig(min_lift_s=0.3))
    assert len(lifts) == 1 and lifts[0].mass_kg == pytest.approx(800.0)
    assert lifts[0].end - lifts[0].start < LiftConfig().min_lift_s
    # below on_kg nothing is ever a lift
    assert run(stream([free(1.0, 0.0), free(6.0, 100.0), free(1.0, 0.0)]))[0] == []


def test_blocks_cut_whole_blocks_and_skip_invalid_samples():
    n = 3 * BLOCK + 4
    t = np.arange(n) * DT
    y = np.tile([0.5, 2.0, 3.0], (n, 1))
    dtau = 400.0 * y
    valid = np.ones(n, dtype=bool)
    valid[BLOCK + 2] = False
    dtau[BLOCK + 2] = np.nan
    out = blocks(t, dtau, y, valid)
    assert len(out) == 3  # the trailing 4 samples wait for the next call
    assert [b.valid for b in out] == [True, False, True]
    np.testing.assert_allclose(out[0].yy, [BLOCK * 4.0, BLOCK * 9.0])
    np.testing.assert_allclose(out[0].yd, 400.0 * out[0].yy)
    np.testing.assert_allclose(out[1].yy, [(BLOCK - 1) * 4.0, (BLOCK - 1) * 9.0])
    assert np.all(np.isfinite(out[1].yd))
    assert out[2].t0 == t[2 * BLOCK] and out[2].t1 == t[3 * BLOCK - 1]
    assert blocks(t[:BLOCK - 1], dtau[:BLOCK - 1], y[:BLOCK - 1], valid[:BLOCK - 1]) == []


def test_detect_lifts_over_samples():
    t = np.arange(0, 10.0, DT)
    y = np.column_stack([np.ones_like(t), 0.5 + 0.2 * np.sin(t), 1.0 + 0.3 * np.cos(3 * t)]) * 50.0
    mass = np.where((t >= 2.0) & (t < 7.0), 750.0, 0.0)
    lifts = detect_lifts(t, mass[:, None] * y, y, np.ones(len(t), dtype=bool))
    assert len(lifts) == 1 and lifts[0].mass_kg == pytest.approx(750.0, rel=1e-12)
    assert 2.0 <= lifts[0].start and lifts[0].end <= 7.0


def test_lift_is_weighed_with_the_sample_weights():
    """Samples alternate (in pairs, so every block and short window looks alike) between 800 kg at weight 1
    and 900 kg at weight 0.1 (a cylinder holding friction): the lift weighs Σw·y·Δτ / Σw·y²."""
    t = np.arange(0, 10.0, DT)
    y = np.tile([0.0, 40.0, 60.0], (len(t), 1))
    pattern = (np.arange(len(t)) // 2) % 2 == 1
    mass = np.where((t >= 2.0) & (t < 7.0), np.where(pattern, 900.0, 800.0), 0.0)
    weight = np.where(pattern, 0.1, 1.0)
    valid = np.ones(len(t), dtype=bool)
    weighted = detect_lifts(t, mass[:, None] * y, y, valid, weight=weight)
    plain = detect_lifts(t, mass[:, None] * y, y, valid)
    assert len(weighted) == len(plain) == 1
    assert weighted[0].mass_kg == pytest.approx((800.0 + 0.1 * 900.0) / 1.1, rel=1e-9)
    assert plain[0].mass_kg == pytest.approx(850.0, rel=1e-9)
    assert (weighted[0].start, weighted[0].end) == (plain[0].start, plain[0].end)  # detection is unweighted


def test_truck():
    truck = Truck(target_kg=2000.0)
    assert truck.total_kg == 0.0 and truck.remaining_kg == 2000.0 and not truck.overloaded
    truck.add(Lift(0.0, 5.0, 800.0))
    truck.add(Lift(10.0, 15.0, 900.0))
    assert truck.total_kg == pytest.approx(1700.0) and truck.remaining_kg == pytest.approx(300.0)
    assert not truck.overloaded
    truck.add(Lift(20.0, 25.0, 300.0))
    assert truck.total_kg == pytest.approx(2000.0) and not truck.overloaded  # exactly full is not over
    truck.add(Lift(30.0, 35.0, 1.0))
    assert truck.overloaded and truck.remaining_kg == pytest.approx(-1.0)
    truck.reset()
    assert truck.lifts == [] and truck.total_kg == 0.0 and truck.remaining_kg == 2000.0 and not truck.overloaded
    untargeted = Truck()
    untargeted.add(Lift(0.0, 1.0, 5000.0))
    assert not untargeted.overloaded  # no target: never overloaded


# --- end to end on the shipped cycles bag ---------------------------------------------------------


def shipped_params(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Parameters identified in-process from bags/static_empty + bags/dynamic_empty, once per session
    (test_identification.py uses the same file)."""
    path = tmp_path_factory.getbasetemp() / 'shipped_params.yaml'
    if not path.exists():
        machine = load_machine(ROOT / 'config' / 'machine.yaml')
        filt = SavitzkyGolay()
        static = [load_record(machine, BAGS / 'static_empty', filt)]
        dynamic = [load_record(machine, BAGS / 'dynamic_empty', filt)]
        ident = identify(machine, static, dynamic, filt.window_s, filt.order, log=lambda _: None)
        ident.model.save(path)
    return path


@pytest.fixture(scope='session')
def cycles_result(tmp_path_factory):
    machine = load_machine(ROOT / 'config' / 'machine.yaml')
    model = load_model(shipped_params(tmp_path_factory), machine.name)
    record = load_record(machine, BAGS / 'cycles', model.filter)
    return record, weigh_record(machine, model, record)


def test_cycles_bag_every_lift_once_and_within_3_percent(cycles_result):
    record, result = cycles_result
    truth = json.loads((BAGS / 'cycles.truth.json').read_text())
    true_lifts = truth['lifts']
    assert len(true_lifts) >= 3

    def overlaps(a, b) -> bool:
        return a['start'] < b.end and b.start < a['end']

    for true in true_lifts:
        found = [l for l in result.lifts if overlaps(true, l)]
        assert len(found) == 1, (true, result.lifts)
        assert found[0].mass_kg == pytest.approx(true['mass_kg'], rel=0.03)
    for lift in result.lifts:  # no phantom lift
        assert any(overlaps(true, lift) for true in true_lifts), lift
    assert len(result.lifts) == len(true_lifts)
    # absolute log times, inside the bag
    t = record.signals.t
    for lift in result.lifts:
        assert t[0] <= lift.start < lift.end <= t[-1]
