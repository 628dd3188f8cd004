"""Physics priors on the arm's parameters, for what the identification bags do not excite.

Zero is never the right value of a physical parameter the data cannot see: the
paper's own procedure (static poses, free-space arm motion, no swing) leaves
the slew terms π_w unexcited, yet (m3 + m4)·a2² alone makes the boom's π_w5
tens of thousands of kg·m². Each prior here is a linear relation between
parameters with a stated 1σ, written from the arm's physics and the first
moments the static poses identify well; `identification.fit_full` adds them
as weighted rows to the data, so the data decide where they speak and the
priors where they do not.

Per link (ξ along the pin line, ζ across it in the arm plane, dynamics.py):

* Slender link: π_d − π_w = ∫(ξ²+ζ²) − ∫(ξ²−ζ²) = 2∫ζ² dm = 2 m (c_ζ² + k_ζ²),
  the link's CoG height c_ζ above its pin line and its spread k_ζ across it
  (section height and, for a banana boom, the bend). m·c_ζ is a first moment
  the statics identify (π_s2, π_s4, π_s6), so 2 m c_ζ² = 2 (m c_ζ)²/m needs
  only the link mass m: known for the bucket (machine description), and for
  stick and boom from their first moments along the link with the CoG at a
  stated fraction of the pin distance: m3 = (π_s3 − m4 a3)/(f3 a3),
  m2 = (π_s5 − (m3 + m4) a2)/(f2 a2).
* Product of inertia: π_w2, π_w4, π_w6 = ∫ξζ dm = m c_ξ c_ζ − I_ξζ, i.e. the
  CoG's ξ (the same fraction f) times the identified first moment m c_ζ,
  plus a bounded product of inertia about the CoG (exactly 0 for a symmetric
  banana bend, a few ‰ of m a² for an asymmetric one).
* Inertia about the pin (broad): J = m (c_ξ² + c_ζ² + k²), k² ≈ L²/12.
* Friction (broad): Coulomb and viscous friction grow with the seal, i.e.
  with the bore; Stribeck excess and friction held at rest are centred on 0.

Every parameter also gets an absolute prior, broad where the relations above
say nothing, so the prior alone is a proper distribution and each fitted
parameter's provenance (data, prior or both) can be told apart.

Ranges (uniform, turned into mean ± range/√12): CoG fraction along the stick
0.30–0.50 of a3, along the boom 0.34–0.52 of a2; k_ζ²/a² of the bucket
0.02–0.06 (shell height 0.5–0.85 a4), the stick 0.0005–0.004, the boom
0.0005–0.0065 (section 0.08–0.2 a2 and a bend up to 0.12 a2); products of
inertia about the CoG within ±0.006 m a² (stick, boom) and ±0.015 m a4² (bucket).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from excavator_payload.machine import Machine

Array = NDArray[np.float64]
SQRT12 = math.sqrt(12.0)


def _uniform(lo: float, hi: float) -> tuple[float, float]:
    """Mean and 1σ of a uniform distribution on [lo, hi]."""
    return 0.5 * (lo + hi), (hi - lo) / SQRT12


STICK_CX = _uniform(0.30, 0.50)
BOOM_CX = _uniform(0.34, 0.52)
BUCKET_KZ2 = _uniform(0.02, 0.06)
STICK_KZ2 = _uniform(0.0005, 0.004)
BOOM_KZ2 = _uniform(0.0005, 0.0065)
LINK_PRODUCT = 0.006 / math.sqrt(3.0)
BUCKET_PRODUCT = 0.015 / math.sqrt(3.0)
BROAD = 10.0
"""Relative 1σ of the absolute priors that only make the prior proper."""


@dataclass(frozen=True)
class Prior:
    """Rows a·θ = b with 1σ s over the parameters `names` (K rows, P parameters)."""

    names: tuple[str, ...]
    a: Array
    b: Array
    sigma: Array
    labels: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.b)

    def weighted(self, relax: float = 1.0) -> tuple[Array, Array]:
        """Rows and right-hand side divided by their σ (times relax)."""
        s = self.sigma * relax
        return self.a / s[:, None], self.b / s

    def information(self, relax: float = 1.0) -> Array:
        """The prior's Fisher information (P,P)."""
        a, _ = self.weighted(relax)
        return a.T @ a


class _Rows:
    def __init__(self, names: Sequence[str]) -> None:
        self.names = tuple(names)
        self.index = {n: i for i, n in enumerate(self.names)}
        self.rows: list[Array] = []
        self.b: list[float] = []
        self.s: list[float] = []
        self.labels: list[str] = []

    def add(self, coefficients: dict[str, float], value: float, sigma: float, label: str) -> None:
        if not all(n in self.index for n in coefficients):
            return
        row = np.zeros(len(self.names))
        for n, c in coefficients.items():
            row[self.index[n]] = c
        self.rows.append(row)
        self.b.append(float(value))
        self.s.append(max(float(sigma), 1e-9))
        self.labels.append(label)

    def prior(self) -> Prior:
        a = np.array(self.rows).reshape(-1, len(self.names))
        return Prior(self.names, a, np.array(self.b), np.array(self.s), tuple(self.labels))


def _link_mass(moment: float, fraction: float, length: float, floor: float) -> float:
    """A link's mass from its first moment along the link, its CoG at fraction × length."""
    return max(moment / (fraction * length), floor)


def arm_prior(machine: Machine, names: Sequence[str], estimate: dict[str, float]) -> Prior:
    """The priors of the module docstring over `names`, linearised about `estimate` (name → value).

    `estimate` must hold π_s1…π_s6 (from the static poses) and may hold π_d1…π_d3; the
    relations use them only through the first moments, which the statics identify well.
    """
    a2, a3, a4 = machine.a2, machine.a3, machine.a4
    m4 = machine.bucket_mass_empty
    e = {k: float(v) for k, v in estimate.items()}
    s1, s2, s3, s4, s5, s6 = (e[f'pi_s{i}'] for i in range(1, 7))
    m3 = _link_mass(s3 - m4 * a3, STICK_CX[0], a3, 0.1 * m4)
    m2 = _link_mass(s5 - (m3 + m4) * a2, BOOM_CX[0], a2, 0.3 * m4)
    rows = _Rows(names)

    # Slender links: π_d − π_w = 2 (m c_ζ)²/m + 2 m k_ζ² (bucket, stick, boom).
    for d, w, moment, mass, length, kz2, mass_rel, label in (
            ('pi_d1', 'pi_w1', s2, m4, a4, BUCKET_KZ2, 0.0, 'bucket slender'),
            ('pi_d2', 'pi_w3', s4, m3, a3, STICK_KZ2, STICK_CX[1] / STICK_CX[0], 'stick slender'),
            ('pi_d3', 'pi_w5', s6, m2, a2, BOOM_KZ2, BOOM_CX[1] / BOOM_CX[0], 'boom slender')):
        offset = moment * moment / mass
        spread = mass * kz2[0] * length**2
        sigma = 2.0 * math.hypot(offset * mass_rel, mass * kz2[1] * length**2, spread * mass_rel)
        rows.add({d: 1.0, w: -1.0}, 2.0 * (offset + spread), sigma, label)

    # Products of inertia: ∫ξζ = c_ξ · (m c_ζ) − I_ξζ.
    rows.add({'pi_w2': 1.0}, s1 * s2 / m4, BUCKET_PRODUCT * m4 * a4**2, 'bucket product')
    rows.add({'pi_w4': 1.0}, STICK_CX[0] * a3 * s4,
             math.hypot(STICK_CX[1] * a3 * s4, LINK_PRODUCT * m3 * a3**2), 'stick product')
    rows.add({'pi_w6': 1.0}, BOOM_CX[0] * a2 * s6,
             math.hypot(BOOM_CX[1] * a2 * s6, LINK_PRODUCT * m2 * a2**2), 'boom product')

    # Inertias about the pins (broad: the dynamic bags identify them).
    r4 = (s1 * s1 + s2 * s2) / m4
    j4 = r4 + m4 * a4**2 * (1.0 / 12.0 + BUCKET_KZ2[0])
    j3 = m4 * a3**2 + m3 * a3**2 * (STICK_CX[0] ** 2 + 1.25**2 / 12.0)
    j2 = (m3 + m4) * a2**2 + m2 * a2**2 * (BOOM_CX[0] ** 2 + 1.05**2 / 12.0)
    for name, value in (('pi_d1', j4), ('pi_d2', j3), ('pi_d3', j2)):
        rows.add({name: 1.0}, value, 0.5 * value, f'{name} broad')

    # Absolute broad priors: only to make the prior proper.
    inertia = {'pi_w1': j4, 'pi_w3': j3, 'pi_w5': j2}
    for name in names:
        if name.startswith('pi_s'):
            centre = e.get(name, 0.0)
            rows.add({name: 1.0}, centre, BROAD * (abs(centre) + m4 * a4), f'{name} broad')
        elif name.startswith('pi_w'):
            rows.add({name: 1.0}, 0.0, BROAD * (inertia.get(name, 0.0) + m4 * a4**2),
                     f'{name} broad')
    _friction_priors(machine, names, rows)
    return rows.prior()


def _friction_priors(machine: Machine, names: Sequence[str], rows: _Rows) -> None:
    """Broad priors on cylinder friction [N, N·s/m]: Coulomb and viscous grow with the bore."""
    for cylinder in ('boom', 'stick', 'bucket'):
        size = machine.cylinders[cylinder].bore / 0.11
        coulomb, viscous = 1.5e3 * size, 2.0e4 * size
        rows.add({f'f_{cylinder}_coulomb': 1.0}, coulomb, 2.0 * coulomb, 'friction broad')
        rows.add({f'f_{cylinder}_viscous': 1.0}, viscous, 2.0 * viscous, 'friction broad')
        rows.add({f'f_{cylinder}_stribeck': 1.0}, 0.0, 2.0 * coulomb, 'friction broad')
        rows.add({f'f_{cylinder}_broad': 1.0}, 0.0, 2.0 * coulomb, 'friction broad')
        rows.add({f'f_{cylinder}_held': 1.0}, 0.0, 2.0 * coulomb, 'friction broad')
