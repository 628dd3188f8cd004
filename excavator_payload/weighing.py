"""One record weighed: the paper's four methods, the suite's figure, the lifts (contract section 6)."""
from __future__ import annotations

from dataclasses import dataclass

from excavator_payload.estimation import MethodResult, best_estimate, load_terms, weigh_methods
from excavator_payload.lifts import Lift, LiftConfig, detect_lifts
from excavator_payload.machine import Machine
from excavator_payload.model import PayloadModel
from excavator_payload.records import Record


@dataclass(frozen=True)
class WeighResult:
    methods: dict[str, MethodResult]
    estimate_kg: float | None
    lifts: list[Lift]

    def as_json(self, bag: str) -> dict:
        return {'bag': bag,
                'estimate_kg': None if self.estimate_kg is None else round(float(self.estimate_kg), 3),
                'methods': {k: v.as_json() for k, v in self.methods.items()},
                'lifts': [l.as_json() for l in self.lifts]}


def weigh_record(machine: Machine, model: PayloadModel, record: Record,
                 lift_config: LiftConfig = LiftConfig()) -> WeighResult:
    sig = record.signals
    terms = load_terms(machine, model, sig)
    methods = weigh_methods(sig, terms)
    lifts = detect_lifts(sig.t, terms.dtau, terms.y, terms.valid, lift_config, terms.weight)
    return WeighResult(methods=methods, estimate_kg=best_estimate(methods), lifts=lifts)
