"""Tests of excavator_payload.lifts: the streaming lift detector, its weighing and the truck.

Synthetic block streams give each block the sums a mass M in free space
produces (Σy·Δτ = M·Σy² on both load rows); contact (a dig) gives the τ34 and
τ23 rows different masses. The weighing (generalised least squares with the
held friction as random effects) is checked against closed forms. One
end-to-end run weighs the shipped cycles bag with parameters identified from
the shipped empty-bucket bags.
"""
from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from excavator_payload.derivatives import SavitzkyGolay
from excavator_payload.estimation import LoadTerms
from excavator_payload.identification import identify
from excavator_payload.lifts import (BLOCK, Block, Lift, LiftConfig, LiftDetector, Truck, Uncertainty, blocks,
                                     detect_lifts, weigh)
from excavator_payload.machine import load_machine
from excavator_payload.model import load_model
from excavator_payload.noise import N_EFFECTS
from excavator_payload.records import load_record
from excavator_payload.weighing import weigh_record

ROOT = Path(__file__).resolve().parents[1]
BAGS = ROOT / 'bags'
DT = 1.0 / 200.0
BLOCK_S = BLOCK * DT
YY = np.array([2.0e3, 6.0e3])  # Σy² of one block for rows τ34, τ23
NO_TARE = LiftConfig(tare=False)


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
                             a=m23 * yy[1], b=yy[1]))
            k += 1
    return out


def run(blocks_: list[Block], config: LiftConfig = NO_TARE) -> tuple[list[Lift], LiftDetector, list[int]]:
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


def dig(duration: float = 2.0, load: float = 400.0) -> tuple[float, float, float]:
    """The bucket pushed into the ground: τ23 and τ34 read very different masses."""
    return (duration, 200.0, load + 2500.0)


def test_clean_lift_after_a_dig_is_weighed_exactly_once():
    # empty 2 s, dig 2 s, lift 800 kg for 6 s, dump and empty for 2 s; Σy² varies ±30 % per block
    blocks_ = stream([free(2.0, 0.0), dig(), free(6.0, 800.0), free(2.0, 0.0)], yy_noise=0.3)
    lifts, det, when = run(blocks_)
    assert len(lifts) == 1
    lift = lifts[0]
    assert lift.mass_kg == pytest.approx(800.0, rel=1e-12) and lift.gross_kg == lift.mass_kg
    # inside the loaded stretch, and most of it (the start guard and the dump guard are left out)
    # (the dig's disagreement stays in the short window for its length after the dig)
    cfg = LiftConfig()
    assert 4.0 <= lift.start < 4.0 + cfg.short_s + cfg.contact_guard_s and 10.0 - 1.2 < lift.end <= 10.0
    # reported at the dump: once the 0.5 s mass fell below half the lift's, within 0.5 s
    assert 10.0 < blocks_[when[0]].t1 < 10.0 + 0.5
    assert det.phase == 'empty' and not det.in_lift
    assert lift.as_json() == {'start': round(lift.start, 3), 'end': round(lift.end, 3), 'mass_kg': 800.0,
                              'sigma_kg': 0.0, 'gross_kg': 800.0, 'tare_kg': 0.0, 'tared': False,
                              'partial': False, 'flags': []}


def test_phases_through_a_cycle():
    blocks_ = stream([free(1.0, 0.0), dig(), free(3.0, 500.0), free(2.0, 0.0)])
    det = LiftDetector(LiftConfig())
    phases = []
    for b in blocks_:
        det.step(b)
        phases.append(det.phase)
    assert phases[0] == 'empty'
    assert 'digging' in phases[20:60] and phases.index('loaded') > phases.index('digging')
    # the lift is confirmed once the short-window mass stays above on_kg for confirm_s after the dig
    first = phases.index('loaded')
    assert 3.0 + 1.0 <= blocks_[first].t1 < 3.0 + 1.0 + 0.6
    # after the dump the empty bucket is weighed for its carry-back before the lift is complete
    assert phases[-1] == 'dumping' and det.awaiting_tare


def test_one_load_throughout_is_never_a_lift():
    """A static or dynamic bag carries one load from start to end: no dig, so no lift, whatever the
    mass (the analytical method's lifts cut out of such bags nulled its single figure)."""
    for mass in (150.0, 800.0, 3000.0):
        assert run(stream([free(20.0, mass)]))[0] == []
        # nor when the load reads low for a while (a pose the model knows less well) and high again
        assert run(stream([free(5.0, mass), free(2.0, 0.3 * mass), free(5.0, mass)]))[0] == []


def test_a_biased_empty_return_swing_invents_nothing():
    """The empty bucket swinging back reads +250 kg for 3 s (a slew term the model gets wrong): no dig
    came before it, so it is no lift; the real lift after the next dig is weighed on its own."""
    pieces = [free(1.0, 0.0), dig(), free(5.0, 900.0), free(2.0, 0.0), free(3.0, 250.0), free(2.0, 0.0),
              dig(), free(5.0, 700.0), free(2.0, 0.0)]
    lifts, _, _ = run(stream(pieces))
    assert [round(l.mass_kg) for l in lifts] == [900, 700]
    # a bias that a dig does not precede, on its own, in a long stream
    assert run(stream([free(1.0, 0.0)] + [free(3.0, 250.0), free(3.0, 0.0)] * 6))[0] == []


def test_a_tip_force_fading_after_the_dig_does_not_lose_the_lift():
    """After the rows agree again the fading tip force still reads thousands of kg for a second
    (seen at the start of a simulated 20 t cycle): it passes for a lift that is dumped at once,
    too short to weigh. The dig keeps the detector armed: the carry that follows is the lift."""
    fade = [free(0.2, m) for m in (6000.0, 5500.0, 4500.0, 3000.0, 1500.0)]
    pieces = [free(1.0, 0.0), dig(), *fade, free(5.0, 750.0), free(2.0, 0.0)]
    lifts, det, _ = run(stream(pieces))
    assert [round(lift.mass_kg) for lift in lifts] == [750] and det.phase == 'empty'


def test_a_dig_without_a_load_arms_only_for_a_while():
    cfg = NO_TARE
    pieces = [free(1.0, 0.0), dig(), free(cfg.arm_s + 2.0, 0.0), free(4.0, 300.0), free(2.0, 0.0)]
    assert run(stream(pieces))[0] == []
    pieces = [free(1.0, 0.0), dig(), free(cfg.arm_s - 2.0, 0.0), free(4.0, 300.0), free(2.0, 0.0)]
    assert len(run(stream(pieces))[0]) == 1


def test_contact_never_starts_a_lift():
    blocks_ = stream([free(1.0, 0.0), (6.0, 200.0, 2500.0), (2.0, 2400.0, 300.0), free(1.0, 0.0)])
    lifts, det, _ = run(blocks_)
    assert lifts == []
    det = LiftDetector(NO_TARE)
    for b in blocks_[20 + 10:20 + 120]:  # well inside the first contact stretch
        det.step(b)
        assert det.contact and det.mass_kg is None and det.phase == 'digging'


def test_dig_then_lift_weighs_only_the_free_space_part():
    blocks_ = stream([free(1.0, 0.0), (4.0, 300.0, 2000.0), free(5.0, 700.0), free(2.0, 0.0)])
    lifts, _, _ = run(blocks_)
    assert len(lifts) == 1
    assert lifts[0].mass_kg == pytest.approx(700.0, rel=1e-9)
    assert lifts[0].start >= 5.0  # no contact block inside the weighed stretch


def test_dip_below_the_dump_fraction_ends_the_lift_once():
    cfg = NO_TARE
    # 800 kg for 5 s, then the load falls to 300 kg (below dump_fraction·800 = 400) and stays
    blocks_ = stream([free(1.0, 0.0), dig(), free(5.0, 800.0), free(4.0, 300.0)])
    lifts, det, _ = run(blocks_)
    assert len(lifts) == 1 and lifts[0].mass_kg == pytest.approx(800.0, rel=1e-12)
    # the 300 kg left (above on_kg) is no new lift: no dig came before it
    assert not det.in_lift
    # a dip that stays above the dump fraction does not end it: one lift, reported at the real dump
    assert cfg.dump_fraction * 800.0 < 480.0
    blocks_ = stream([free(1.0, 0.0), dig(), free(4.0, 800.0), free(1.5, 480.0), free(4.0, 800.0),
                      free(2.0, 0.0)])
    lifts, _, when = run(blocks_)
    assert len(lifts) == 1
    assert blocks_[when[0]].t1 > 12.5
    assert 480.0 < lifts[0].mass_kg < 800.0


def test_topping_up_the_bucket_weighs_the_load_that_is_dumped():
    # dig, lift 800 kg, back to the ground to dig more (contact), lift 1200 kg, dump
    blocks_ = stream([free(1.0, 0.0), dig(), free(4.0, 800.0), (3.0, 300.0, 2500.0), free(4.0, 1200.0),
                      free(2.0, 0.0)])
    lifts, _, _ = run(blocks_)
    assert len(lifts) == 1
    assert lifts[0].mass_kg == pytest.approx(1200.0, rel=0.01) and lifts[0].start >= 10.0
    assert lifts[0].flags == ('top_up',)


def fault(duration: float, mass: float = 800.0) -> tuple[float, float, float, bool]:
    """Invalid samples (a stuck or silent sensor, NaN): what they read is never used."""
    return (duration, mass, mass, False)


def test_a_fault_in_a_lift_weighs_it_once_from_before_the_fault_flagged_partial():
    # faulted at 9.0 s; after it the bucket reads 950 kg and the rows disagree for a moment (the
    # filter's edge reads as a dig): the remnant is never weighed as a lift of its own
    pieces = [free(1.0, 0.0), dig(), free(6.0, 800.0), fault(0.5), (0.3, 300.0, 2900.0), free(4.0, 950.0),
              free(3.0, 0.0)]
    lifts, det, _ = run(stream(pieces))
    assert len(lifts) == 1 and det.take_drops() == []
    lift = lifts[0]
    assert lift.partial and lift.mass_kg == pytest.approx(800.0, rel=1e-12)
    assert lift.end <= 9.0 - LiftConfig().fault_guard_s
    # the same lift without the fault: weighed in full, not partial
    clean, _, _ = run(stream([free(1.0, 0.0), dig(), free(10.0, 800.0), free(3.0, 0.0)]))
    assert len(clean) == 1 and not clean[0].partial and clean[0].end > lift.end + 3.0
    # with the tare: the partial gross waits for the dump, then the carry-back is weighed
    pieces = [free(1.0, 0.0), dig(), free(6.0, 800.0), fault(0.5), free(3.0, 800.0), free(8.0, 40.0)]
    lifts, _, _ = run(stream(pieces), LiftConfig())
    assert len(lifts) == 1 and lifts[0].partial and lifts[0].tared
    assert lifts[0].gross_kg == pytest.approx(800.0) and lifts[0].mass_kg == pytest.approx(760.0)


def test_a_fault_early_in_a_lift_drops_it_and_says_why():
    pieces = [free(1.0, 0.0), dig(), free(2.0, 800.0), fault(0.5), free(4.0, 800.0), free(2.0, 0.0),
              free(4.0, 800.0), free(2.0, 0.0)]
    det = LiftDetector(NO_TARE)
    seen_lift, found = False, []
    for b in stream(pieces):
        lift = det.step(b)
        seen_lift |= det.in_lift
        if lift is not None:
            found.append(lift)
    assert seen_lift and found == []  # the lift had started before the fault; nothing is guessed
    drops = det.take_drops()
    assert len(drops) == 1 and 'too few valid samples' in drops[0] and det.take_drops() == []
    # after it, a lift needs the bucket emptied and a new dig, and is weighed on its own samples only
    pieces = [free(1.0, 0.0), dig(), free(2.0, 1500.0), fault(0.5), free(4.0, 600.0), free(2.0, 0.0), dig(),
              free(4.0, 650.0), free(2.0, 0.0)]
    lifts, _, _ = run(stream(pieces))
    assert len(lifts) == 1 and lifts[0].mass_kg == pytest.approx(650.0, rel=1e-12) and not lifts[0].partial


def test_a_fault_at_the_start_of_a_lift_keeps_the_dig_and_flags_the_lift():
    for length in (1.0, 7.0):  # longer than arm_s too: the arming waits for the fault to end
        pieces = [free(1.0, 0.0), dig(), fault(length, 0.0), free(5.0, 800.0), free(2.0, 0.0)]
        lifts, det, _ = run(stream(pieces))
        assert len(lifts) == 1 and lifts[0].partial, length
        assert lifts[0].mass_kg == pytest.approx(800.0, rel=1e-12) and det.take_drops() == []
    # a fault on an empty bucket, no dig before it: nothing starts after it
    lifts, det, _ = run(stream([free(1.0, 0.0), fault(1.0, 0.0), free(5.0, 800.0), free(2.0, 0.0)]))
    assert lifts == [] and det.take_drops() == []
    # the dig goes on after the fault: a lift like any other
    lifts, _, _ = run(stream([free(1.0, 0.0), dig(), fault(0.5, 0.0), dig(1.0), free(5.0, 800.0),
                              free(2.0, 0.0)]))
    assert len(lifts) == 1 and not lifts[0].partial


def test_a_fault_at_the_end_of_a_lift_keeps_what_came_before_and_the_tare():
    # the dump happens during the fault: the bucket reads empty after it, the tare is weighed
    pieces = [free(1.0, 0.0), dig(), free(6.0, 800.0), fault(1.0, 400.0), free(8.0, 40.0)]
    lifts, det, _ = run(stream(pieces), LiftConfig())
    assert len(lifts) == 1 and lifts[0].partial and lifts[0].tared and det.take_drops() == []
    assert lifts[0].mass_kg == pytest.approx(760.0)
    # a dig before its dump was seen (a top-up): the partial lift is dropped and the next lift,
    # flagged top_up, weighs all that is then dumped (nothing counted twice)
    pieces = [free(1.0, 0.0), dig(), free(6.0, 800.0), fault(1.0), free(1.0, 800.0), dig(),
              free(5.0, 1100.0), free(8.0, 30.0)]
    lifts, det, _ = run(stream(pieces), LiftConfig())
    assert len(lifts) == 1 and not lifts[0].partial and lifts[0].flags == ('top_up',)
    assert lifts[0].mass_kg == pytest.approx(1070.0)
    drops = det.take_drops()
    assert len(drops) == 1 and 'dug again before its dump' in drops[0]
    # the input ending before its dump: the partial lift is dropped (nobody saw the load leave)
    pieces = [free(1.0, 0.0), dig(), free(6.0, 800.0), fault(1.0), free(3.0, 800.0)]
    det = LiftDetector(LiftConfig())
    assert [lift for b in stream(pieces) if (lift := det.step(b)) is not None] == []
    assert det.finish_tare() is None and 'input ended before its dump' in det.take_drops()[0]
    # a lift in progress over the whole record, its end the edge of the data: no lift
    t = np.arange(0, 12.0, DT)
    y = np.tile([0.0, 40.0, 60.0], (len(t), 1))
    dtau = 800.0 * y
    dtau[t < 0.5, 1] += 2500.0 * y[t < 0.5, 1]
    valid = t < 11.5
    assert detect_lifts(t, LoadTerms(dtau=dtau, y=y, valid=valid), LiftConfig()) == []


def test_a_partial_lift_is_published_only_within_its_stated_uncertainty():
    """Each block's noise gives a 1σ of √(W / (n Σy²)) over n blocks: 1 % of 800 kg is reached at
    about 28 blocks, so a lift faulted 1.3 s after its weighing began is dropped, one faulted 4.5 s
    after is published partial."""
    w0 = 7.2e10

    def noisy(pieces):
        return [replace(b, w0=w0) for b in stream(pieces)]

    short = noisy([free(1.0, 0.0), dig(), free(2.8, 800.0), fault(0.5), free(3.0, 800.0), free(3.0, 0.0)])
    lifts, det, _ = run(short)
    drops = det.take_drops()
    assert lifts == [] and len(drops) == 1 and '1σ' in drops[0], drops
    long = noisy([free(1.0, 0.0), dig(), free(6.0, 800.0), fault(0.5), free(3.0, 800.0), free(3.0, 0.0)])
    lifts, det, _ = run(long)
    assert len(lifts) == 1 and lifts[0].partial and det.take_drops() == []
    assert 0.0 < lifts[0].sigma_kg <= LiftConfig().partial_sigma_fraction * 800.0
    # the same short lift under a looser limit is published: it was the 1σ that dropped it
    lifts, _, _ = run(short, LiftConfig(tare=False, partial_sigma_fraction=0.02))
    assert len(lifts) == 1 and lifts[0].sigma_kg > 8.0


def test_lift_shorter_than_min_lift_s_is_not_reported():
    # 2.25 s loaded: the dig's tail in the short window (0.5 s), confirmed (1 s), but the weighed
    # body after the guards is ~0.6 s < min_lift_s
    pieces = [free(1.0, 0.0), dig(), free(2.25, 800.0), free(2.0, 0.0)]
    lifts, det, _ = run(stream(pieces))
    assert lifts == [] and det.phase == 'empty'
    # the same stream with a shorter minimum is reported, so it is min_lift_s that dropped it
    lifts, _, _ = run(stream(pieces), LiftConfig(min_lift_s=0.3, tare=False))
    assert len(lifts) == 1 and lifts[0].mass_kg == pytest.approx(800.0)
    assert lifts[0].end - lifts[0].start < LiftConfig().min_lift_s
    # below on_kg nothing is ever a lift
    assert run(stream([free(1.0, 0.0), dig(), free(6.0, 100.0), free(1.0, 0.0)]))[0] == []


def test_thresholds_scale_with_the_machine():
    small, default, large = (LiftConfig.for_machine(m) for m in (260.0, 750.0, 1650.0))
    assert default.on_kg == pytest.approx(120.0) and default.contact_kg == pytest.approx(500.0)
    assert small.on_kg == pytest.approx(120.0 * 260.0 / 750.0)
    assert large.contact_kg == pytest.approx(500.0 * 1650.0 / 750.0)
    # 100 kg after a dig is a lift on a midi excavator, not on a 36 t machine
    pieces = [free(1.0, 0.0), dig(), free(5.0, 100.0), free(2.0, 0.0)]
    assert len(run(stream(pieces), LiftConfig.for_machine(260.0, tare=False))[0]) == 1
    assert run(stream(pieces), LiftConfig.for_machine(1650.0, tare=False))[0] == []


def test_carry_back_tare_gives_the_net_mass():
    """After the dump 40 kg stay stuck in the bucket: the lift reports 800 − 40 kg, published once
    the empty bucket has been weighed; with the tare off, the gross."""
    pieces = [free(1.0, 0.0), dig(), free(5.0, 800.0), free(8.0, 40.0)]
    lifts, _, when = run(stream(pieces), LiftConfig())
    assert len(lifts) == 1
    lift = lifts[0]
    assert lift.gross_kg == pytest.approx(800.0) and lift.tare_kg == pytest.approx(40.0)
    assert lift.mass_kg == pytest.approx(760.0) and lift.tared and lift.flags == ()
    assert lifts == run(stream(pieces), LiftConfig())[0]
    plain, _, _ = run(stream(pieces))
    assert plain[0].mass_kg == pytest.approx(800.0) and not plain[0].tared
    # a dig before the empty bucket was weighed long enough: the gross, flagged
    pieces = [free(1.0, 0.0), dig(), free(5.0, 800.0), free(1.2, 0.0), dig(), free(3.0, 0.0)]
    lifts, _, _ = run(stream(pieces), LiftConfig())
    assert lifts[0].mass_kg == pytest.approx(800.0) and lifts[0].flags == ('no_tare',)
    # the input ending while the tare is weighed: offline the lift is reported with what was weighed
    t = np.arange(0, 12.0, DT)
    y = np.tile([0.0, 40.0, 60.0], (len(t), 1))
    mass = np.where(t < 3.0, 0.0, np.where(t < 8.5, 700.0, 25.0))
    dtau = mass[:, None] * y
    dtau[(t > 1.0) & (t < 3.0), 1] += 2500.0 * y[(t > 1.0) & (t < 3.0), 1]
    found = detect_lifts(t, LoadTerms(dtau=dtau, y=y, valid=np.ones(len(t), dtype=bool)), LiftConfig())
    assert len(found) == 1 and found[0].gross_kg == pytest.approx(700.0) and found[0].tare_kg == pytest.approx(25.0)


def test_invalid_input_while_the_tare_is_weighed_keeps_the_lift():
    pieces = [free(1.0, 0.0), dig(), free(5.0, 800.0), free(2.5, 30.0), (BLOCK_S, 0.0, 0.0, False)]
    lifts, _, _ = run(stream(pieces), LiftConfig())
    assert len(lifts) == 1 and lifts[0].mass_kg == pytest.approx(800.0)
    assert not lifts[0].tared and lifts[0].flags == ('no_tare',)


def _terms(n: int, y23: float, dtau23: np.ndarray, noise: float, held: np.ndarray | None = None,
           resting: np.ndarray | None = None) -> LoadTerms:
    y = np.tile([0.0, 0.0, y23], (n, 1))
    dtau = np.zeros((n, 3))
    dtau[:, 2] = dtau23
    effects = np.zeros((n, N_EFFECTS))
    if held is not None:
        effects[:, 0] = held
    return LoadTerms(dtau=dtau, y=y, valid=np.ones(n, dtype=bool), var=np.full((n, 3), noise),
                     weight_var=np.full(n, noise), noise=np.full(n, noise), effects=effects,
                     resting=np.zeros((n, 3)) if resting is None else resting,
                     g=np.zeros((n, 4)), h=np.zeros((n, 2)))


def test_weighing_counts_a_held_force_once():
    """A lift whose boom holds friction for its second half: that half reads 900 kg (the held force's
    error, shared by all its samples) and the sliding half 800 kg. With the held force a random effect
    of amplitude s, the generalised least squares leans on the sliding half, and the held half's
    error does not average away in the 1σ."""
    n, y23, noise, s = 400, 30.0, 300.0 ** 2, 3000.0
    mass = np.r_[np.full(n // 2, 800.0), np.full(n // 2, 900.0)]
    resting = np.zeros((n, 3))
    resting[n // 2:, 0] = 1.0
    held = np.where(resting[:, 0] > 0, s, 0.0)
    t = np.arange(n) * DT
    terms = _terms(n, y23, mass * y23, noise, held, resting)
    w = weigh(blocks(t, terms), Uncertainty(None, 0.0))
    assert w is not None
    # closed form: the random effect absorbs part of the held half's offset
    a, b = np.sum(y23 * mass * y23 / noise), n * y23 ** 2 / noise
    u = np.sum(held * y23 / noise)
    v = np.sum(held * mass * y23 / noise)
    g = np.sum(held * held / noise)
    expected = (a - u * v / (1 + g)) / (b - u * u / (1 + g))
    assert w.mass_kg == pytest.approx(expected, rel=1e-9)
    assert abs(w.mass_kg - 800.0) < 0.1 * abs(850.0 - 800.0)
    # without the random effect: the plain weighted mean, and a 1σ that shrinks with n
    plain = weigh(blocks(t, _terms(n, y23, mass * y23, noise)), Uncertainty(None, 0.0))
    assert plain.mass_kg == pytest.approx(850.0) and math.sqrt(plain.random_var) < math.sqrt(w.random_var)
    assert math.sqrt(plain.random_var) == pytest.approx(math.sqrt(noise / n) / y23, rel=1e-9)


def test_lift_sigma_adds_the_parameters_and_the_tare_share_them():
    """1σ from the parameters: G = Σ c g (per kg); a tare with the same sensitivity cancels it."""
    n, y23 = 200, 25.0
    t = np.arange(n) * DT
    terms = _terms(n, y23, np.full(n, 700.0 * y23), 1e-6)
    terms = LoadTerms(**{**terms.__dict__, 'g': np.tile([y23, 0.0, 0.0, 0.0], (n, 1))})
    cov = np.diag([4.0, 0.0, 0.0, 0.0])
    unc = Uncertainty(cov, 0.0)
    gross = weigh(blocks(t, terms), unc)
    assert gross is not None and gross.sensitivity == pytest.approx([1.0, 0.0, 0.0, 0.0])
    from excavator_payload.lifts import lift_from
    alone = lift_from(gross, None, LiftConfig(tare=False, load_offset_sigma_m=0.0), unc)
    assert alone.sigma_systematic_kg == pytest.approx(2.0) and alone.sigma_kg == pytest.approx(2.0, rel=1e-3)
    tare = weigh(blocks(t, LoadTerms(**{**terms.__dict__, 'dtau': np.zeros((n, 3))})), unc)
    net = lift_from(gross, tare, LiftConfig(load_offset_sigma_m=0.0), unc)
    assert net.mass_kg == pytest.approx(700.0) and net.sigma_systematic_kg == pytest.approx(0.0, abs=1e-9)


def test_blocks_cut_whole_blocks_and_skip_invalid_samples():
    n = 3 * BLOCK + 4
    t = np.arange(n) * DT
    y = np.tile([0.5, 2.0, 3.0], (n, 1))
    dtau = 400.0 * y
    valid = np.ones(n, dtype=bool)
    valid[BLOCK + 2] = False
    dtau[BLOCK + 2] = np.nan
    out = blocks(t, LoadTerms(dtau=dtau, y=y, valid=valid))
    assert len(out) == 3  # the trailing 4 samples wait for the next call
    assert [b.valid for b in out] == [True, False, True]
    np.testing.assert_allclose(out[0].yy, [BLOCK * 4.0, BLOCK * 9.0])
    np.testing.assert_allclose(out[0].yd, 400.0 * out[0].yy)
    np.testing.assert_allclose(out[1].yy, [(BLOCK - 1) * 4.0, (BLOCK - 1) * 9.0])
    assert np.all(np.isfinite(out[1].yd)) and np.isfinite(out[1].a)
    assert out[2].t0 == t[2 * BLOCK] and out[2].t1 == t[3 * BLOCK - 1]
    short = LoadTerms(dtau=dtau[:BLOCK - 1], y=y[:BLOCK - 1], valid=valid[:BLOCK - 1])
    assert blocks(t[:BLOCK - 1], short) == []


def test_detect_lifts_over_samples():
    t = np.arange(0, 10.0, DT)
    y = np.column_stack([np.ones_like(t), 0.5 + 0.2 * np.sin(t), 1.0 + 0.3 * np.cos(3 * t)]) * 50.0
    mass = np.where((t >= 2.0) & (t < 7.0), 750.0, 0.0)
    dtau = mass[:, None] * y
    digging = (t > 0.5) & (t < 2.0)
    dtau[digging, 2] += 3000.0 * y[digging, 2]
    lifts = detect_lifts(t, LoadTerms(dtau=dtau, y=y, valid=np.ones(len(t), dtype=bool)), NO_TARE)
    assert len(lifts) == 1 and lifts[0].mass_kg == pytest.approx(750.0, rel=1e-12)
    assert 2.0 <= lifts[0].start and lifts[0].end <= 7.0


def test_lift_is_weighed_with_the_sample_weights():
    """Samples alternate (in pairs, so every block and short window looks alike) between 800 kg at
    variance 1 and 900 kg at variance 10 (a noisier state): the lift weighs Σw·y·Δτ / Σw·y²."""
    t = np.arange(0, 10.0, DT)
    y = np.tile([0.0, 40.0, 60.0], (len(t), 1))
    pattern = (np.arange(len(t)) // 2) % 2 == 1
    mass = np.where((t >= 2.0) & (t < 7.0), np.where(pattern, 900.0, 800.0), 0.0)
    dtau = mass[:, None] * y
    dtau[(t > 0.5) & (t < 2.0), 2] += 3000.0 * 60.0
    variance = np.where(pattern, 10.0, 1.0)
    valid = np.ones(len(t), dtype=bool)
    weighted = detect_lifts(t, LoadTerms(dtau=dtau, y=y, valid=valid, weight_var=variance), NO_TARE)
    plain = detect_lifts(t, LoadTerms(dtau=dtau, y=y, valid=valid), NO_TARE)
    assert len(weighted) == len(plain) == 1
    body = (t >= weighted[0].start) & (t <= weighted[0].end)
    w = 1.0 / variance[body]
    assert weighted[0].mass_kg == pytest.approx(np.sum(w * mass[body]) / np.sum(w), rel=1e-9)
    assert abs(weighted[0].mass_kg - (800.0 + 0.1 * 900.0) / 1.1) < 0.5
    assert plain[0].mass_kg == pytest.approx(np.mean(mass[body]), rel=1e-9)
    assert (weighted[0].start, weighted[0].end) == (plain[0].start, plain[0].end)  # detection is unweighted


def test_truck():
    truck = Truck(target_kg=2000.0)
    assert truck.total_kg == 0.0 and truck.remaining_kg == 2000.0 and not truck.overloaded
    truck.add(Lift(0.0, 5.0, 800.0, 800.0, sigma_random_kg=3.0, sigma_systematic_kg=2.0))
    truck.add(Lift(10.0, 15.0, 900.0, 900.0, sigma_random_kg=4.0, sigma_systematic_kg=2.0))
    assert truck.total_kg == pytest.approx(1700.0) and truck.remaining_kg == pytest.approx(300.0)
    # random parts independent, the model's parts the same error in every lift
    assert truck.sigma_kg == pytest.approx(math.sqrt(3.0 ** 2 + 4.0 ** 2 + (2.0 + 2.0) ** 2))
    assert not truck.overloaded
    truck.add(Lift(20.0, 25.0, 300.0, 300.0))
    assert truck.total_kg == pytest.approx(2000.0) and not truck.overloaded  # exactly full is not over
    truck.add(Lift(30.0, 35.0, 1.0, 1.0))
    assert truck.overloaded and truck.remaining_kg == pytest.approx(-1.0)
    truck.reset()
    assert truck.lifts == [] and truck.total_kg == 0.0 and truck.remaining_kg == 2000.0 and not truck.overloaded
    untargeted = Truck()
    untargeted.add(Lift(0.0, 1.0, 5000.0, 5000.0))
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


@pytest.mark.slow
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
