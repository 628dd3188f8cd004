"""The true machine behind a simulated bag: link inertias, load, friction, sensor mounts.

None of this is in the machine description, which is what a user would know;
the simulator keeps it to itself and writes it to the ground-truth file. The
link values are derived deterministically from the description (so every seed
of one machine shares one arm), the load's offset and the sensors' biases and
yaw offsets from the seed.

Derivation, per link frame (x along the pin line, z perpendicular in the arm
plane; a boxy slender body of length L, height h and width w, Ixy = Iyz = 0):
- boom: m = 290 kg/m·a2, CoG (0.42 a2, +0.07 a2) (above the pin line, the
  banana's bend), L = 1.05 a2, h = 0.13 a2, w = 0.10 a2, a slight Ixz from the bend;
- stick: m = 240 kg/m·a3, CoG (0.40 a3, +0.05 a3), L = 1.25 a3 (it overhangs
  the stick pin), h = 0.14 a3, w = 0.12 a3;
- bucket: m = bucket.mass_empty, CoG (0.40 a4, +0.22 a4) (inside the shell),
  L = a4, h = 0.7 a4, w = 0.65 a4.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from excavator_payload.dynamics import ArmGeometry, LinkInertia, parameters_from_links
from excavator_payload.simulation.friction import CylinderFriction

if TYPE_CHECKING:
    from excavator_payload.machine import Machine

CYLINDER_NAMES = ('boom', 'stick', 'bucket')


def _box_inertia(mass: float, length: float, height: float, width: float,
                 ixz: float = 0.0) -> np.ndarray:
    """Inertia tensor about the CoG of a box (x: length, y: width, z: height)."""
    ixx = mass * (width**2 + height**2) / 12.0
    iyy = mass * (length**2 + height**2) / 12.0
    izz = mass * (length**2 + width**2) / 12.0
    return np.array([[ixx, 0.0, ixz], [0.0, iyy, 0.0], [ixz, 0.0, izz]])


NOMINAL_SHAPE = {
    'boom_mass': 290.0, 'boom_cx': 0.42, 'boom_cz': 0.07, 'boom_h': 0.13, 'boom_ixz': -0.004,
    'stick_mass': 240.0, 'stick_cx': 0.40, 'stick_cz': 0.05, 'stick_h': 0.14,
    'bucket_cx': 0.40, 'bucket_cz': 0.22,
}
"""The nominal proportions (module docstring); masses per metre at a 4.6 m boom."""
SHAPE_RANGE = {
    'boom_mass': (240.0, 360.0), 'boom_cx': (0.36, 0.50), 'boom_cz': (0.03, 0.12),
    'boom_h': (0.10, 0.17), 'boom_ixz': (-0.010, 0.006), 'stick_mass': (190.0, 300.0),
    'stick_cx': (0.32, 0.48), 'stick_cz': (0.02, 0.09), 'stick_h': (0.11, 0.18),
    'bucket_cx': (0.32, 0.48), 'bucket_cz': (0.15, 0.30),
}
"""The ranges an arm_seed draws from: booms and sticks of other makers (heavier, bent more,
...)."""


def arm_shape(arm_seed: int | None) -> dict[str, float]:
    """The nominal proportions, or ones drawn uniformly within SHAPE_RANGE by arm_seed."""
    if arm_seed is None:
        return dict(NOMINAL_SHAPE)
    rng = np.random.default_rng(np.random.SeedSequence([int(arm_seed), 0xA3]))
    return {k: float(rng.uniform(*SHAPE_RANGE[k])) for k in NOMINAL_SHAPE}


def true_links(machine: Machine,
               arm_seed: int | None = None) -> tuple[LinkInertia, LinkInertia, LinkInertia]:
    """Boom, stick and bucket inertias of the simulated machine (see module docstring).

    Masses per metre grow with the square of the boom length (a 4.6 m boom is the
    reference): link masses then scale with the cube of the machine's size.
    """
    a2, a3, a4 = machine.a2, machine.a3, machine.a4
    k = arm_shape(arm_seed)
    size = (a2 / 4.6) ** 2
    m2 = k['boom_mass'] * a2 * size
    m3 = k['stick_mass'] * a3 * size
    m4 = float(machine.bucket_mass_empty)
    boom = LinkInertia(m2, (k['boom_cx'] * a2, k['boom_cz'] * a2),
                       _box_inertia(m2, 1.05 * a2, k['boom_h'] * a2, 0.10 * a2,
                                    ixz=k['boom_ixz'] * m2 * a2**2))
    stick = LinkInertia(m3, (k['stick_cx'] * a3, k['stick_cz'] * a3),
                        _box_inertia(m3, 1.25 * a3, k['stick_h'] * a3, 0.12 * a3))
    bucket = LinkInertia(m4, (k['bucket_cx'] * a4, k['bucket_cz'] * a4),
                         _box_inertia(m4, a4, 0.7 * a4, 0.65 * a4))
    return boom, stick, bucket


def geometry(machine: Machine) -> ArmGeometry:
    return ArmGeometry(machine.a2, machine.a3, machine.slew_offset)


def true_friction(machine: Machine, scale: float = 1.0) -> dict[str, CylinderFriction]:
    """Friction of each cylinder, growing with its bore (seal circumference).

    Coulomb 1.5 kN and viscous 20 kN·s/m at a 0.11 m bore, static 1.3× Coulomb;
    `scale` multiplies all three (0 switches friction off).
    """
    out = {}
    for name in CYLINDER_NAMES:
        size = machine.cylinders[name].bore / 0.11
        coulomb = 1500.0 * size
        out[name] = CylinderFriction(coulomb, 1.3 * coulomb, 20000.0 * size).scaled(scale)
    return out


def imu_positions(machine: Machine) -> dict[str, tuple[float, float]]:
    """Where each IMU sits on its link, (x, z) in the link frame [m] (for the accelerometers)."""
    positions = {
        'cabin': (-0.6, 1.2),
        'boom': (0.55 * machine.a2, 0.35),
        'stick': (0.35 * machine.a3, 0.25),
    }
    if machine.imus['bucket'].link == 'rocker' and machine.linkage is not None:
        positions['bucket'] = (0.5 * machine.linkage.rocker_length, 0.05)
    else:
        positions['bucket'] = (0.25 * machine.a4, 0.35 * machine.a4)
    return positions


@dataclass(frozen=True)
class TrueArm:
    """Everything the dynamics needs that a user would not know."""

    boom: LinkInertia
    stick: LinkInertia
    bucket: LinkInertia
    load_point: tuple[float, float]
    geometry: ArmGeometry

    @property
    def parameters(self) -> np.ndarray:
        return parameters_from_links(self.geometry, self.boom, self.stick, self.bucket)


def true_arm(machine: Machine, rng: np.random.Generator, load_offset: float | None = None,
             arm_seed: int | None = None) -> TrueArm:
    """The machine's true arm plus a load CoG 3–8 cm (or load_offset) from the empty bucket's CoG
    (per seed)."""
    boom, stick, bucket = true_links(machine, arm_seed)
    distance = rng.uniform(0.03, 0.08)
    if load_offset is not None:
        distance = float(load_offset)
    direction = rng.uniform(-np.pi, np.pi)
    cx, cz = bucket.com
    point = (cx + distance * np.cos(direction), cz + distance * np.sin(direction))
    return TrueArm(boom, stick, bucket, (float(point[0]), float(point[1])), geometry(machine))


def link_dict(link: LinkInertia) -> dict[str, object]:
    return {'mass': link.mass, 'com': list(link.com), 'inertia': np.asarray(link.inertia).tolist()}
