"""Offline lift detection (window sums for all blocks at once) finds what the streaming detector does,
block by block, to the bit."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_lifts import dig, fault, free, stream

from excavator_payload import lifts, weighing
from excavator_payload.estimation import load_terms
from excavator_payload.lifts import (Block, Lift, LiftConfig, LiftDetector, blocks, detect_in_blocks, detect_lifts,
                                     model_uncertainty, window_sums)
from excavator_payload.machine import load_machine
from excavator_payload.model import load_model
from excavator_payload.records import load_record

ROOT = Path(__file__).resolve().parents[1]


def streamed(body: list[Block], config: LiftConfig, det: LiftDetector | None = None) -> list[Lift]:
    """What the node does: step() block by block, then the tare at the end."""
    det = LiftDetector(config) if det is None else det
    out = [lift for lift in map(det.step, body) if lift is not None]
    last = det.finish_tare() if det.awaiting_tare else None
    return out if last is None else [*out, last]


PIECES = [
    [free(1.0, 0.0), dig(), free(6.0, 800.0), free(3.0, 0.0), dig(), free(5.0, 600.0), free(4.0, 30.0)],
    [free(1.0, 0.0), dig(), free(6.0, 800.0), fault(0.5), (0.3, 300.0, 2900.0), free(4.0, 950.0), free(3.0, 0.0)],
    [free(1.0, 0.0), dig(), fault(0.3), free(6.0, 700.0), free(8.0, 40.0), fault(1.0), dig(), free(5.0, 650.0),
     fault(0.2), free(2.0, 650.0), free(5.0, 0.0)],
]


@pytest.mark.parametrize('pieces', PIECES)
@pytest.mark.parametrize('tare', [True, False])
def test_offline_detection_is_the_streaming_detectors(pieces, tare: bool) -> None:
    body = stream(pieces, yy_noise=0.3, seed=7)
    config = LiftConfig(tare=tare)
    want = streamed(body, config)
    assert want, 'the stream holds lifts'
    assert detect_in_blocks(body, config) == want


def test_window_sums_are_the_steps_sums_to_the_bit() -> None:
    body = stream(PIECES[2], yy_noise=0.3, seed=3)
    det = LiftDetector(LiftConfig())
    yd, yy, sd = window_sums(body, det.short_blocks)
    seen = []
    advance = det._advance

    def spy(block: Block, *sums: np.ndarray) -> Lift | None:
        seen.append(sums)
        return advance(block, *sums)

    det._advance = spy  # type: ignore[method-assign]
    for b in body:
        det.step(b)
    valid = [k for k, b in enumerate(body) if b.valid]
    assert len(seen) == len(valid) < len(body)
    for k, (a, b, c) in zip(valid, seen, strict=True):
        assert a.tobytes() == yd[k].tobytes() and b.tobytes() == yy[k].tobytes()
        assert c.tobytes() == sd[k].tobytes()


@pytest.mark.parametrize('at_once', [lifts.BLOCKS_AT_ONCE, 7])
def test_a_bag_with_faults_gives_the_streaming_lifts(params_yaml: Path, at_once: int, monkeypatch) -> None:
    """Also when the blocks come a few at a time (a long record's), the windows reaching back over
    each part's start."""
    machine = load_machine(ROOT / 'config' / 'machine.yaml')
    model = load_model(params_yaml)
    record = load_record(machine, ROOT / 'bags' / 'cycles', model.filter)
    terms = load_terms(machine, model, record.signals)
    valid = terms.valid.copy()
    t = record.signals.t
    for start, stop in ((12.0, 12.4), (31.0, 31.05), (60.0, 62.0)):
        valid[(t >= t[0] + start) & (t < t[0] + stop)] = False
    terms = terms.take(slice(None))
    object.__setattr__(terms, 'valid', valid)
    config = LiftConfig.for_machine(machine.bucket_mass_empty)
    unc = model_uncertainty(model)
    want = streamed(blocks(t, terms), config, LiftDetector(config, unc))
    assert len(want) >= 2
    monkeypatch.setattr(lifts, 'BLOCKS_AT_ONCE', at_once)
    assert detect_lifts(t, terms, config, unc) == want


@pytest.mark.parametrize('part', [weighing.PART, 3000])
def test_weigh_record_in_parts_is_weigh_terms_of_the_whole_record(params_yaml: Path, part: int,
                                                                 monkeypatch) -> None:
    """weigh_record forms the load terms a part at a time (a few parts here, many in a long bag): the
    methods and lifts are those of the whole record's terms."""
    machine = load_machine(ROOT / 'config' / 'machine.yaml')
    model = load_model(params_yaml)
    record = load_record(machine, ROOT / 'bags' / 'cycles', model.filter)
    config = LiftConfig.for_machine(machine.bucket_mass_empty)
    whole = weighing.weigh_terms(record.signals, load_terms(machine, model, record.signals), config,
                                 model_uncertainty(model))
    monkeypatch.setattr(weighing, 'PART', part)
    parts = weighing.weigh_record(machine, model, record, config)
    assert len(record.signals) > 5 * 3000 and len(whole.lifts) >= 3
    assert parts.methods.keys() == whole.methods.keys()
    for name, m in whole.methods.items():
        assert parts.methods[name].samples == m.samples
        assert (parts.methods[name].mass_kg is None) == (m.mass_kg is None)
        if m.mass_kg is not None:
            assert parts.methods[name].mass_kg == pytest.approx(m.mass_kg, rel=1e-12)
    assert len(parts.lifts) == len(whole.lifts)
    for a, b in zip(parts.lifts, whole.lifts, strict=True):
        assert (a.start, a.end, a.flags, a.tared, a.partial) == (b.start, b.end, b.flags, b.tared, b.partial)
        assert a.mass_kg == pytest.approx(b.mass_kg, rel=1e-12)
        assert a.sigma_kg == pytest.approx(b.sigma_kg, rel=1e-10)
