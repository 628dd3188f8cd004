"""Hydraulic cylinder friction: Coulomb, viscous, Stribeck, and stiction at rest.

The returned force is what the hydraulics must supply on top of the rigid-body
force to keep the rod on its trajectory, so it has the sign of the rod velocity
ℓ̇ while moving. At rest a real seal holds whatever force it had when the rod
stopped, anywhere within ±F_static; here each rest holds u·F_static with the
sign of the motion that ended and u drawn per rest, so a pose reached from
above and from below reads different torques. All terms are smooth in ℓ̇ (tanh
through zero) and the held force fades in only as the rod comes to rest.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class CylinderFriction:
    """Friction of one cylinder [N, N, N·s/m, m/s, m/s]."""

    coulomb: float
    static: float
    viscous: float
    stribeck_velocity: float = 0.015
    smoothing_velocity: float = 0.003
    hold_min: float = 0.4

    def scaled(self, scale: float) -> CylinderFriction:
        return CylinderFriction(self.coulomb * scale, self.static * scale, self.viscous * scale,
                                self.stribeck_velocity, self.smoothing_velocity, self.hold_min)

    def as_dict(self) -> dict[str, float]:
        return asdict(self)

    def sliding(self, velocity: Array) -> Array:
        """Friction while sliding: Coulomb + Stribeck bump + viscous, smooth through zero."""
        v = np.asarray(velocity, float)
        stribeck = (self.static - self.coulomb) * np.exp(-(v / self.stribeck_velocity) ** 2)
        return (self.coulomb + stribeck) * np.tanh(v / self.smoothing_velocity) + self.viscous * v

    def force(self, velocity: Array, rng: np.random.Generator) -> Array:
        """Friction along a sampled trajectory (time order), stiction included.

        A rest begins each time |ℓ̇| falls below a switching speed well above the
        smoothing speed; the held force keeps the sign of the last motion and a
        magnitude in [hold_min, 1]·F_static drawn once per rest.
        """
        v = np.asarray(velocity, float)
        if self.static == 0.0 and self.coulomb == 0.0:
            return self.viscous * v
        switch = 5.0 * self.smoothing_velocity
        moving = np.abs(v) > switch
        direction = np.where(moving, np.sign(v), 0.0)
        last = np.maximum.accumulate(np.where(moving, np.arange(v.size), -1))
        held_sign = np.where(last >= 0, direction[np.maximum(last, 0)], 0.0)
        rest_start = np.flatnonzero(~moving & np.concatenate(([True], moving[:-1])))
        fraction = rng.uniform(self.hold_min, 1.0, size=rest_start.size)
        rest_index = np.searchsorted(rest_start, np.arange(v.size), side='right') - 1
        held = held_sign * np.where(rest_index >= 0, fraction[np.maximum(rest_index, 0)], 0.0)
        fade = 1.0 - np.abs(np.tanh(v / self.smoothing_velocity))
        force: Array = self.sliding(v) + fade * held * self.static
        return force
