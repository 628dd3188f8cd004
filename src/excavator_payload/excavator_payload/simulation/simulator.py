"""The simulated machine: true dynamics, friction and sensors along a scenario script.

`simulate` returns the sensor streams a bag holds plus the truth behind them;
`write` puts the streams in a contract bag (`bags.write_bag`) and the truth in
`<bag>.truth.json` beside it.

Torques: [τ4, τ34, τ23] = Y(motion)·π + M(t)·Y·dπ/dM̂(load point) + contact
terms, with the dynamics module's regressor (tested against Pinocchio) and
elevations ε = φ + q from the cabin attitude at each instant (the slew axis
tilts with the undercarriage). Contact at the tip: τ_j = −(p_tip − p_j) × F.
At each cylinder F = τ_j / (∂ℓ/∂θj) + friction(ℓ̇); the pressure sensors see
F through the chamber pressures, with a back pressure of 1.5–3 MPa (drifting
slowly) on the unloaded side. The true joint torque is F·∂ℓ/∂θj.
"""
from __future__ import annotations

import json
import math
import shutil
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from excavator_payload import bags
from excavator_payload.cylinders import (
    CYLINDERS,
    PRESSURE_ORDER,
    chamber_pressures,
    cylinder_areas,
    length_jacobians,
)
from excavator_payload.dynamics import (
    PARAM_NAMES,
    Motion,
    joint_torques_from_decoupled,
    point_mass_delta,
    regressor,
)
from excavator_payload.kinematics import drocker_dbucket, rocker_angle_from_bucket
from excavator_payload.simulation import scenarios, sensors, truth, truth_path
from excavator_payload.simulation.friction import CylinderFriction
from excavator_payload.simulation.scenarios import Script
from excavator_payload.simulation.sensors import PointTerm, SensorNoise

if TYPE_CHECKING:
    from excavator_payload.machine import Machine

Array = NDArray[np.float64]
T0_NS = 1_700_000_000 * 1_000_000_000
"""Bag time origin: every simulated bag starts (relative time 0) at this log time [ns]."""
PRESSURE_LIMIT = 30.0e6
"""Dig forces are scaled down (per bag) so that no chamber exceeds this pressure [Pa]."""
IMU_NAMES = ('cabin', 'boom', 'stick', 'bucket')
_STREAMS = ('arm', 'script', 'friction', 'pressure_clock', 'pressure_noise', 'back_pressure',
            *(f'imu_{n}' for n in IMU_NAMES))


@dataclass(frozen=True)
class Options:
    """Simulation options; angles in rad, rates in rad/s, pressures in Pa, lengths in m.

    style: how the operator works (scenarios.Style: swing or not, swing rate, operator,
    carry-back, reach); load_offset: the load CoG's distance from the empty bucket's CoG
    (None: 3–8 cm, drawn per seed); arm_seed: draws the true arm's proportions within
    the ranges of truth.true_links (None: the nominal arm), the same for every bag of a
    machine that passes the same arm_seed.
    """

    duration: float | None = None
    pitch: float = 0.0
    roll: float = 0.0
    friction_scale: float = 1.0
    noise_scale: float = 1.0
    back_pressure: tuple[float, float] = (1.5e6, 3.0e6)
    style: scenarios.Style = scenarios.Style()
    load_offset: float | None = None
    arm_seed: int | None = None

    def as_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out['back_pressure'] = list(self.back_pressure)
        return out


@dataclass(frozen=True)
class Truth:
    """True signals at the pressure samples (relative time t [s]); joint quantities are [θ2, θ3,
    θ4] order."""

    t: Array
    theta: Array
    dtheta: Array
    ddtheta: Array
    theta_r: Array
    slew: Array
    slew_rate: Array
    phi: Array
    roll: Array
    payload: Array
    tip_force: Array
    tau_rigid: Array
    tau_friction: Array
    tau: Array
    force: Array
    friction_force: Array
    lever: Array
    pressures: Array
    dig_scale: float


@dataclass(frozen=True)
class Result:
    """A simulated run: its inputs, the true arm, the sensor streams and the truth."""

    machine: Machine
    scenario: str
    payload: float
    seed: int
    options: Options
    script: Script
    arm: truth.TrueArm
    imus: dict[str, bags.ImuStream]
    pressures: bags.PressureStream
    truth: Truth
    record: dict[str, Any] = field(repr=False)

    def absolute(self, t: ArrayLike) -> Array:
        """Relative simulation time [s] to bag log time [s]."""
        return _abs(t)


def _rngs(seed: int) -> dict[str, np.random.Generator]:
    children = np.random.SeedSequence(int(seed)).spawn(len(_STREAMS))
    return {name: np.random.default_rng(child) for name, child in zip(_STREAMS,
                                                                      children, strict=True)}


def _log(message: str) -> None:
    sys.stderr.write(message + '\n')


def _cumulative(x: Array) -> Array:
    return np.cumsum(x, axis=1)


def _tip_force(machine: Machine, script: Script, t: Array, q: Array,
               dq: Array) -> tuple[Array, Array]:
    """Planar contact force (N,2) at the tip [N] and the decoupled torques (N,3) it takes."""
    magnitude = script.dig_force(t)[0]
    if not np.any(magnitude):
        return np.zeros((t.size, 2)), np.zeros((t.size, 3))
    links = np.array([machine.a2, machine.a3, machine.a4])
    e = np.exp(1j * q)
    pins = np.concatenate([np.zeros((t.size, 1)), np.cumsum(links * e, axis=1)], axis=1)
    v_tip = np.sum(links * 1j * dq * e, axis=1)
    direction = -v_tip / np.sqrt(np.abs(v_tip) ** 2 + 0.05**2)
    f = magnitude * direction
    force = np.stack([f.real, f.imag], axis=1)

    def torque(lever: np.ndarray) -> Array:
        tau: Array = -(lever.real * force[:, 1] - lever.imag * force[:, 0])
        return tau

    tip, j4, j3 = pins[:, 3], pins[:, 2], pins[:, 1]
    tau_dec = np.stack([torque(tip - j4), torque(j4 - j3), torque(j3 - pins[:, 0])], axis=1)
    return force, tau_dec


def _back_pressure(options: Options, t: Array, rng: np.random.Generator) -> Array:
    lo, hi = options.back_pressure
    base = rng.uniform(lo + 0.15 * (hi - lo), hi - 0.15 * (hi - lo), 3)
    amp = 0.15 * (hi - lo) * rng.uniform(0.3, 1.0, 3)
    freq = rng.uniform(0.05, 0.2, 3)
    phase = rng.uniform(0, 2 * np.pi, 3)
    return base + amp * np.sin(2 * np.pi * freq * t[:, None] + phase)


def _dig_scale(machine: Machine, f_other: Array, f_contact: Array, back: Array) -> float:
    """Largest factor ≤ 1 on the contact forces that keeps both chambers under PRESSURE_LIMIT."""
    cap, rod = cylinder_areas(machine)
    hi = PRESSURE_LIMIT * cap - back * rod
    lo = back * cap - PRESSURE_LIMIT * rod
    with np.errstate(divide='ignore', invalid='ignore'):
        room = np.where(f_contact > 0, (hi - f_other) / f_contact, (lo - f_other) / f_contact)
    room = room[np.abs(f_contact) > 1.0]
    return float(np.clip(np.min(room), 0.0, 1.0)) if room.size else 1.0


def _pressure_truth(machine: Machine, script: Script, arm: truth.TrueArm,
                    friction: dict[str, CylinderFriction], options: Options, t: Array,
                    tilt: Rotation, rngs: dict[str, np.random.Generator]) -> Truth:
    theta, dtheta, ddtheta = script.joint_motion(t)
    slew, slew_rate, _ = script.slew(t)
    phi, roll, _ = sensors.cabin_attitude(tilt, slew)
    q, dq, ddq = _cumulative(theta), _cumulative(dtheta), _cumulative(ddtheta)
    motion = Motion(phi[:, None] + q, dq, ddq, phi, machine.gravity * np.cos(roll), slew_rate)
    y = regressor(motion, arm.geometry)
    payload = script.payload(t)[0]
    tau_arm = (y @ arm.parameters + payload[:, None]
               * (y @ point_mass_delta(arm.geometry, arm.load_point)))
    tip_force, tau_contact = _tip_force(machine, script, t, q, dq)
    lever = length_jacobians(machine, theta)
    back = _back_pressure(options, t, rngs['back_pressure'])
    ldot = lever * dtheta
    f_friction = np.stack([friction[name].force(ldot[:, k], rngs['friction'])
                           for k, name in enumerate(CYLINDERS)], axis=1)
    f_arm = joint_torques_from_decoupled(tau_arm) / lever
    f_contact = joint_torques_from_decoupled(tau_contact) / lever
    scale = (_dig_scale(machine, f_arm + f_friction, f_contact, back)
             if np.any(tau_contact) else 1.0)
    tip_force, f_contact = tip_force * scale, f_contact * scale
    force = f_arm + f_contact + f_friction
    raw = chamber_pressures(machine, force, back)
    return Truth(t=t, theta=theta, dtheta=dtheta, ddtheta=ddtheta,
                 theta_r=(rocker_angle_from_bucket(machine.linkage, machine.a3, theta[:, 2])
                          if machine.linkage is not None else np.full(t.size, np.nan)),
                 slew=slew, slew_rate=slew_rate, phi=phi, roll=roll, payload=payload,
                 tip_force=tip_force, tau_rigid=(f_arm + f_contact) * lever,
                 tau_friction=f_friction * lever, tau=force * lever, force=force,
                 friction_force=f_friction, lever=lever, pressures=raw, dig_scale=scale)


def _link_terms(machine: Machine, name: str, theta: Array, dtheta: Array, ddtheta: Array,
                position: tuple[float, float]) -> tuple[list[PointTerm], Array, Array]:
    """Point terms (for the accelerometer) and the IMU's cabin-relative angle and rate."""
    q, dq, ddq = _cumulative(theta), _cumulative(dtheta), _cumulative(ddtheta)
    r = complex(position[0], position[1])
    n = theta.shape[0]
    zero = np.zeros(n)
    boom_pin = (complex(machine.a2), q[:, 0], dq[:, 0], ddq[:, 0])
    stick_pin = (complex(machine.a3), q[:, 1], dq[:, 1], ddq[:, 1])
    if name == 'cabin':
        return [(r, zero, zero, zero)], zero, zero
    if name == 'boom':
        return [(r, q[:, 0], dq[:, 0], ddq[:, 0])], q[:, 0], dq[:, 0]
    if name == 'stick':
        return [boom_pin, (r, q[:, 1], dq[:, 1], ddq[:, 1])], q[:, 1], dq[:, 1]
    if machine.imus['bucket'].link == 'rocker':
        link = machine.linkage
        if link is None:
            raise ValueError('the bucket IMU is on the rocker but the machine has no linkage')
        th_r = rocker_angle_from_bucket(link, machine.a3, theta[:, 2])
        ratio = drocker_dbucket(link, machine.a3, theta[:, 2])
        h = 1e-5
        dratio = (drocker_dbucket(link, machine.a3, theta[:, 2] + h)
                  - drocker_dbucket(link, machine.a3, theta[:, 2] - h)) / (2 * h)
        d_r = ratio * dtheta[:, 2]
        dd_r = dratio * dtheta[:, 2] ** 2 + ratio * ddtheta[:, 2]
        angle, rate, accel = q[:, 1] + th_r, dq[:, 1] + d_r, ddq[:, 1] + dd_r
        pivot = complex(*link.rocker_pivot)
        return ([boom_pin, (pivot, q[:, 1], dq[:, 1], ddq[:, 1]), (r, angle, rate, accel)], angle,
                rate)
    return [boom_pin, stick_pin, (r, q[:, 2], dq[:, 2], ddq[:, 2])], q[:, 2], dq[:, 2]


@dataclass(frozen=True)
class _ImuTruth:
    yaw: float
    gyro_bias: Array
    accel_bias: Array


def _imu_stream(machine: Machine, name: str, script: Script, options: Options,
                noise: SensorNoise, tilt: Rotation, duration: float,
                rng: np.random.Generator) -> tuple[bags.ImuStream, _ImuTruth]:
    yaw = float(rng.uniform(-np.pi, np.pi))
    lo, hi = noise.gyro_bias
    gyro_bias = rng.uniform(lo, hi, 3) * rng.choice([-1.0, 1.0], 3)
    accel_bias = rng.uniform(-1.0, 1.0, 3) * noise.accel_bias
    clock = sensors.sample_clock(duration, noise, rng)
    t = clock.sample
    theta, dtheta, ddtheta = script.joint_motion(t)
    slew, slew_rate, slew_accel = script.slew(t)
    _, _, up = sensors.cabin_attitude(tilt, slew)
    terms, angle, rate = _link_terms(machine, name, theta, dtheta, ddtheta,
                                     truth.imu_positions(machine)[name])
    mounted = angle + machine.imus[name].mount_angle
    quat = sensors.imu_orientation(tilt, yaw, slew, mounted, noise.orientation, rng)
    gyro = sensors.gyro_rates(mounted, rate, slew_rate, gyro_bias, noise.gyro, rng)
    accel_cabin = sensors.point_acceleration(terms, machine.slew_offset, slew_rate, slew_accel)
    accel = sensors.specific_force(mounted, accel_cabin, up, machine.gravity, accel_bias,
                                   noise.accel, rng)
    stream = bags.ImuStream(t_log=_abs(clock.log), t_stamp=_abs(clock.sample), quat=quat,
                            gyro=gyro, accel=accel)
    return stream, _ImuTruth(yaw, gyro_bias, accel_bias)


def _abs(t: ArrayLike) -> Array:
    return bags.ns_to_s(T0_NS + np.round(np.asarray(t) * 1e9).astype(np.int64))


def simulate(machine: Machine, scenario: str, payload: float, seed: int,
             options: Options = Options()) -> Result:
    """Simulate one bag's worth of the machine (see module docstring)."""
    rngs = _rngs(seed)
    arm = truth.true_arm(machine, rngs['arm'], options.load_offset, options.arm_seed)
    script = scenarios.build(scenario, machine, float(payload), options.duration,
                             rngs['script'], options.style)
    duration = script.duration
    noise = SensorNoise().scaled(options.noise_scale)
    friction = truth.true_friction(machine, options.friction_scale)
    tilt = sensors.tilt_rotation(options.pitch, options.roll)
    _log(f'simulate: {scenario}, {duration:.0f} s, payload {payload:g} kg, seed {seed}')
    clock = sensors.sample_clock(duration, noise, rngs['pressure_clock'])
    real = _pressure_truth(machine, script, arm, friction, options, clock.sample, tilt, rngs)
    lsb = sensors.pressure_lsb(machine.pressure_scale)
    measured = real.pressures + rngs['pressure_noise'].normal(0.0, 1.0, real.pressures.shape) * (
        noise.pressure / machine.pressure_scale)
    measured = sensors.quantise(np.clip(measured, 0.0, None), lsb)
    pressures = bags.PressureStream(t_log=_abs(clock.log), data=measured)
    imus, imu_truth = {}, {}
    for name in IMU_NAMES:
        imus[name], imu_truth[name] = _imu_stream(machine, name, script, options,
                                                  noise, tilt, duration, rngs[f'imu_{name}'])
    record = _record(machine, scenario, payload, seed, options, script, arm, friction, noise,
                     imu_truth, real)
    return Result(machine, scenario, float(payload), int(seed), options, script, arm, imus,
                  pressures, real, record)


def _record(machine: Machine, scenario: str, payload: float, seed: int,
            options: Options, script: Script, arm: truth.TrueArm,
            friction: dict[str, CylinderFriction], noise: SensorNoise,
            imu_truth: dict[str, _ImuTruth], real: Truth) -> dict[str, Any]:
    """The ground-truth file's content (see the package docstring)."""
    t10 = np.arange(0.0, script.duration + 1e-9, 0.1)
    boom, stick, bucket = arm.boom, arm.stick, arm.bucket
    pressure_mpa = real.pressures * machine.pressure_scale / 1e6
    return {
        'format': 'excavator_payload simulation truth v1',
        'machine': machine.name,
        'scenario': scenario,
        'seed': int(seed),
        'payload_kg': float(payload),
        'options': options.as_dict(),
        'time_origin': float(_abs(0.0)),
        'duration': float(script.duration),
        'payload': {'t': [round(float(x), 6) for x in _abs(t10)],
                    'mass_kg': [round(float(m), 4) for m in script.payload(t10)[0]]},
        'lifts': [{'start': float(_abs(lift.start)), 'end': float(_abs(lift.end)),
                   'mass_kg': float(lift.mass_kg), 'gross_kg': float(lift.gross_kg),
                   'operator': lift.operator} for lift in script.lifts],
        'rests': [{'start': float(_abs(r.start)), 'end': float(_abs(r.end)),
                   'theta': list(r.theta), 'approach': list(r.approach)} for r in script.rests],
        'load_cog': list(arm.load_point),
        'load_cog_offset': float(math.dist(arm.load_point, bucket.com)),
        'links': {'boom': truth.link_dict(boom), 'stick': truth.link_dict(stick),
                  'bucket': truth.link_dict(bucket)},
        'parameters': dict(zip(PARAM_NAMES, (float(v) for v in arm.parameters), strict=True)),
        'friction': {name: f.as_dict() for name, f in friction.items()},
        'sensors': {
            'noise': noise.as_dict(),
            'resolution': {'quaternion': sensors.QUAT_LSB, 'angular_velocity': sensors.GYRO_LSB,
                           'linear_acceleration': sensors.ACCEL_LSB,
                           'pressure_raw': sensors.pressure_lsb(machine.pressure_scale)},
            'imus': {name: {'position': list(truth.imu_positions(machine)[name]), 'yaw': it.yaw,
                            'gyro_bias': it.gyro_bias.tolist(),
                            'accel_bias': it.accel_bias.tolist()}
                     for name, it in imu_truth.items()},
        },
        'pressure_range_mpa': [float(pressure_mpa.min()), float(pressure_mpa.max())],
        'tip_force_max_n': float(np.hypot(*real.tip_force.T).max()),
        'dig_force_scale': real.dig_scale,
        'pressure_order': list(PRESSURE_ORDER),
    }


def write(result: Result, path: str | Path, overwrite: bool = False) -> Path:
    """Write the bag (mcap) and its ground truth `<bag>.truth.json` beside it; returns the bag
    path."""
    path = Path(path)
    if overwrite and path.exists():
        shutil.rmtree(path)
    bags.write_bag(path, result.imus, result.pressures)
    truth_path(path).write_text(json.dumps(result.record, indent=1) + '\n')
    return path
