"""Offline lift detection (window sums for all blocks at once) finds what the streaming detector does,
block by block, to the bit."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_lifts import dig, fault, free, stream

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


def test_a_bag_with_faults_gives_the_streaming_lifts(params_yaml: Path) -> None:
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
    assert detect_lifts(t, terms, config, unc) == want
