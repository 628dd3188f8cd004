"""One record weighed: the paper's four methods, the suite's figure, the lifts (contract section
6)."""
from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from excavator_payload.analytical import AnalyticalParameters, analytical_load_terms
from excavator_payload.estimation import (
    CHUNK,
    LoadTerms,
    MethodResult,
    best_estimate,
    load_terms,
    record_directions,
    weigh_methods,
)
from excavator_payload.lifts import (
    BLOCK,
    Block,
    Lift,
    LiftConfig,
    Uncertainty,
    block_parts,
    detect_in_parts,
    detect_lifts,
    model_uncertainty,
)
from excavator_payload.machine import Machine
from excavator_payload.model import PayloadModel
from excavator_payload.records import Record
from excavator_payload.signals import ArmSignals


@dataclass(frozen=True)
class WeighResult:
    """The paper's methods, the suite's figure and the lifts; `analytical` the second seed's, if
    asked."""

    methods: dict[str, MethodResult]
    estimate_kg: float | None
    lifts: list[Lift]
    analytical: WeighResult | None = None

    def as_json(self, bag: str) -> dict[str, Any]:
        methods: dict[str, Any] = {k: v.as_json() for k, v in self.methods.items()}
        out: dict[str, Any] = {'bag': bag, 'estimate_kg': _round(self.estimate_kg),
                               'methods': methods,
                               'lifts': [lift.as_json() for lift in self.lifts]}
        if self.analytical is not None:
            a = self.analytical
            methods['analytical'] = {'mass_kg': _round(a.estimate_kg),
                                     'samples': max((m.samples for m in a.methods.values()),
                                                    default=0)}
            out['analytical'] = {'estimate_kg': _round(a.estimate_kg),
                                 'methods': {k: v.as_json() for k, v in a.methods.items()},
                                 'lifts': [lift.as_json() for lift in a.lifts]}
        return out


def _round(x: float | None) -> float | None:
    return None if x is None else round(float(x), 3)


def weigh_terms(sig: ArmSignals, terms: LoadTerms, lift_config: LiftConfig,
                uncertainty: Uncertainty = Uncertainty()) -> WeighResult:
    """The four methods and the lifts over one record's load terms, whichever model made them.

    A bag in which lifts were weighed does not carry one load throughout: its
    single figure is None (contract section 6).
    """
    methods = weigh_methods(sig, terms)
    lifts = detect_lifts(sig.t, terms, lift_config, uncertainty)
    single = best_estimate(methods) if not lifts else None
    return WeighResult(methods=methods, estimate_kg=single, lifts=lifts)


PART = 4 * math.lcm(CHUNK, BLOCK)
"""Samples whose load terms weigh_record forms at a time (a multiple of estimation.CHUNK and of
lifts.BLOCK, so the parts' terms and blocks are the whole record's)."""


def weigh_parts(sig: ArmSignals, terms_of: Callable[[slice], LoadTerms], lift_config: LiftConfig,
                uncertainty: Uncertainty = Uncertainty()) -> WeighResult:
    """weigh_terms of a record whose load terms `terms_of(part)` gives PART samples at a time: the
    lifts are detected as the parts come, and only Δτ, y and valid of the whole record are kept
    (memory: what a long record's signals need, not its terms' sensitivities)."""
    n = len(sig)
    kept: list[LoadTerms] = []

    def parts() -> Iterator[list[Block]]:
        for a in range(0, n, PART):
            part = slice(a, min(n, a + PART))
            terms = terms_of(part)
            kept.append(LoadTerms(terms.dtau, terms.y, terms.valid))
            yield from block_parts(sig.t[part], terms)

    lifts = detect_in_parts(parts(), lift_config, uncertainty)
    methods = weigh_methods(sig, LoadTerms.join(kept) if kept else terms_of(slice(0, 0)))
    single = best_estimate(methods) if not lifts else None
    return WeighResult(methods=methods, estimate_kg=single, lifts=lifts)


def weigh_record(machine: Machine, model: PayloadModel, record: Record,
                 lift_config: LiftConfig | None = None,
                 analytical: AnalyticalParameters | None = None) -> WeighResult:
    """weigh_terms of the record's load terms under the model (and, given `analytical`, under the
    second seed's), formed part by part (weigh_parts)."""
    sig = record.signals
    config = (LiftConfig.for_machine(machine.bucket_mass_empty) if lift_config is None
              else lift_config)
    directions = record_directions(sig, model.friction_shape.v_stribeck)
    result = weigh_parts(sig, lambda part: load_terms(machine, model, sig.take(part),
                                                      directions[part]),
                         config, model_uncertainty(model))
    if analytical is None:
        return result
    second = weigh_parts(sig, lambda part: analytical_load_terms(machine, analytical,
                                                                 sig.take(part)),
                         config, Uncertainty(None, analytical.noise_correlation_s))
    return WeighResult(result.methods, result.estimate_kg, result.lifts, second)
