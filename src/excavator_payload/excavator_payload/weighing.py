"""One record weighed: the paper's four methods, the suite's figure, the lifts (contract section
6)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from excavator_payload.analytical import AnalyticalParameters, analytical_load_terms
from excavator_payload.estimation import (
    LoadTerms,
    MethodResult,
    best_estimate,
    load_terms,
    weigh_methods,
)
from excavator_payload.lifts import Lift, LiftConfig, Uncertainty, detect_lifts, model_uncertainty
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


def weigh_record(machine: Machine, model: PayloadModel, record: Record,
                 lift_config: LiftConfig | None = None,
                 analytical: AnalyticalParameters | None = None) -> WeighResult:
    sig = record.signals
    config = (LiftConfig.for_machine(machine.bucket_mass_empty) if lift_config is None
              else lift_config)
    result = weigh_terms(sig, load_terms(machine, model, sig), config, model_uncertainty(model))
    if analytical is None:
        return result
    second = weigh_terms(sig, analytical_load_terms(machine, analytical, sig), config,
                         Uncertainty(None, analytical.noise_correlation_s))
    return WeighResult(result.methods, result.estimate_kg, result.lifts, second)
