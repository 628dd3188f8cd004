"""Sensor models: clocks, IMU orientation/gyro/accelerometer, pressure transducers.

What the bag holds is what a real installation would deliver: 200 Hz samples
with a jittered stamp, logged 1–3 ms after it; each IMU its own phase and its
own arbitrary yaw; white noise, constant gyro and accelerometer biases; and
every value quantised to a power-of-two resolution, as real ADCs deliver them:

| output | resolution |
|---|---|
| quaternion components | 2^-21 |
| angular velocity | 2^-14 rad/s |
| linear acceleration | 2^-10 m/s² |
| pressure (raw units) | the power of two nearest 1024 Pa / pressure_scale (1024 Pa for Pa) |
| times | 1 ns (bag resolution) |

Orientation: world-from-IMU R = Rz(yaw_i) · T · Rz(ψ) · Ry(−(α + m)), with T
the undercarriage tilt Rx(roll)·Ry(−pitch), ψ the slew angle, α the link's
cabin-relative angle (0 cabin, θ2, θ2+θ3, θ2+θ3+θ4, or θ2+θ3+θr on the rocker)
and m the mount angle; the noise is a small random rotation in the IMU frame.
Gyro: ω = Ry(α+m)·(0, 0, ψ̇) + (0, −α̇, 0). Accelerometer: R_l^T (a_c + g·up_c),
a_c the IMU point's acceleration in cabin axes, slew terms included.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

Array = NDArray[np.float64]
PointTerm = tuple[complex, Array, Array, Array]
"""One term c·e^{iα} of a point of the arm plane: c, and α with its rate and acceleration (N,)."""

RATE_HZ = 200.0
QUAT_LSB = 2.0**-21
GYRO_LSB = 2.0**-14
ACCEL_LSB = 2.0**-10
PRESSURE_LSB_PA = 2.0**10


@dataclass(frozen=True)
class SensorNoise:
    """Noise levels (1-sigma unless a range), SI units; `scaled(0)` gives perfect sensors."""

    orientation: float = np.deg2rad(0.03)
    gyro: float = np.deg2rad(0.1)
    gyro_bias: tuple[float, float] = (np.deg2rad(0.05), np.deg2rad(0.2))
    accel: float = 0.02
    accel_bias: float = 0.05
    pressure: float = 0.03e6
    jitter: float = 0.2e-3
    latency: tuple[float, float] = (1.0e-3, 3.0e-3)

    def scaled(self, scale: float) -> SensorNoise:
        """All noise, biases and jitter times `scale`; the transport latency stays."""
        return SensorNoise(self.orientation * scale, self.gyro * scale,
                           (self.gyro_bias[0] * scale, self.gyro_bias[1] * scale),
                           self.accel * scale, self.accel_bias * scale, self.pressure * scale,
                           self.jitter * scale, self.latency)

    def as_dict(self) -> dict[str, object]:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}


def quantise(values: Array, lsb: float) -> Array:
    return np.round(np.asarray(values, float) / lsb) * lsb


def pressure_lsb(pressure_scale: float) -> float:
    """Pressure resolution in raw units: a power of two near 1024 Pa."""
    return float(2.0 ** np.round(np.log2(PRESSURE_LSB_PA / pressure_scale)))


@dataclass(frozen=True)
class Clock:
    """Sample times of one stream, relative to the bag's time origin [s]."""

    sample: Array
    log: Array


def sample_clock(duration: float, noise: SensorNoise, rng: np.random.Generator,
                 rate: float = RATE_HZ) -> Clock:
    """A 200 Hz clock with its own phase, Gaussian jitter (±3σ) and a 1–3 ms log latency.

    Times are rounded to whole nanoseconds so that the bag reproduces them exactly.
    """
    period = 1.0 / rate
    phase = rng.uniform(0.0, period)
    n = int(np.floor((duration - phase) * rate)) + 1
    jitter = np.clip(rng.normal(0.0, 1.0, n), -3.0, 3.0) * noise.jitter
    sample = phase + np.arange(n) * period + jitter
    log = sample + rng.uniform(noise.latency[0], noise.latency[1], n)
    return Clock(np.round(sample * 1e9) / 1e9, np.round(log * 1e9) / 1e9)


def _axis_rotation(axis: int, angle: ArrayLike) -> Rotation:
    """Rotations about a coordinate axis by angle(s) [rad]."""
    a = np.asarray(angle, float)
    vec = np.zeros(a.shape + (3,))
    vec[..., axis] = a
    return Rotation.from_rotvec(vec)


def tilt_rotation(pitch: float, roll: float) -> Rotation:
    """Undercarriage tilt T = Rx(roll)·Ry(−pitch): the cabin's pitch and roll at slew angle 0."""
    return _axis_rotation(0, roll) * _axis_rotation(1, -pitch)


def cabin_attitude(tilt: Rotation, slew: Array) -> tuple[Array, Array, Array]:
    """Cabin pitch φ, roll ρ and the world's up direction in cabin axes (N,3) at slew angles ψ.

    up_c = (cos ρ sin φ, sin ρ, cos ρ cos φ) (contract section 1).
    """
    cabin = tilt * _axis_rotation(2, np.atleast_1d(slew))
    up = cabin.inv().apply([0.0, 0.0, 1.0])
    up = np.atleast_2d(up)
    roll = np.arcsin(np.clip(up[:, 1], -1.0, 1.0))
    pitch = np.arctan2(up[:, 0], up[:, 2])
    return pitch, roll, up


def imu_orientation(tilt: Rotation, yaw: float, slew: Array, angle: Array,
                    noise: float, rng: np.random.Generator) -> Array:
    """Quaternions (N,4) xyzw, world from IMU, noisy and quantised (w ≥ 0)."""
    rot = (_axis_rotation(2, yaw) * tilt * _axis_rotation(2, slew)
           * _axis_rotation(1, -np.asarray(angle, float)))
    if noise > 0:
        rot = rot * Rotation.from_rotvec(rng.normal(0.0, noise, (len(rot), 3)))
    quat = rot.as_quat(canonical=True)
    return quantise(quat, QUAT_LSB)


def gyro_rates(angle: Array, rate: Array, slew_rate: Array, bias: Array, noise: float,
               rng: np.random.Generator) -> Array:
    """Angular velocity (N,3) in the IMU frame, with a constant bias and white noise.

    `angle` is the IMU's cabin-relative angle including its mount angle.
    """
    angle = np.asarray(angle, float)
    omega = np.stack([np.sin(angle) * slew_rate, -np.asarray(rate, float),
                      np.cos(angle) * slew_rate], axis=1)
    omega = omega + bias + rng.normal(0.0, 1.0, omega.shape) * noise
    return quantise(omega, GYRO_LSB)


def specific_force(angle: Array, accel_cabin: Array, up_cabin: Array, gravity: float,
                   bias: Array, noise: float, rng: np.random.Generator) -> Array:
    """Accelerometer reading (N,3) in the IMU frame: R_l^T (a_c + g·up_c), biased and noisy."""
    f_cabin = np.asarray(accel_cabin, float) + gravity * np.asarray(up_cabin, float)
    c, s = np.cos(angle), np.sin(angle)
    # R_l = Ry(-angle) maps IMU to cabin axes; R_l^T = Ry(angle).
    fx = c * f_cabin[:, 0] + s * f_cabin[:, 2]
    fz = -s * f_cabin[:, 0] + c * f_cabin[:, 2]
    f = np.stack([fx, f_cabin[:, 1], fz], axis=1)
    f = f + bias + rng.normal(0.0, 1.0, f.shape) * noise
    return quantise(f, ACCEL_LSB)


def point_acceleration(terms: list[PointTerm], slew_offset: float,
                       slew_rate: Array, slew_accel: Array) -> Array:
    """Acceleration (N,3) in cabin axes of a point z = Σ c·e^{iα} of the arm plane (x + iz).

    Each term is (c, α, α̇, α̈); the slew axis is slew_offset behind the frame
    origin. In-plane p̈ plus centrifugal −ψ̇²X along x and the Coriolis/Euler
    2ψ̇ẋ + ψ̈X along y, X the point's distance from the slew axis.
    """
    pos = sum(c * np.exp(1j * a) for c, a, _, _ in terms)
    vel = sum(c * 1j * da * np.exp(1j * a) for c, a, da, _ in terms)
    acc = sum(c * (1j * dda - da**2) * np.exp(1j * a) for c, a, da, dda in terms)
    x = np.real(pos) + slew_offset
    return np.stack([np.real(acc) - slew_rate**2 * x,
                     2.0 * slew_rate * np.real(vel) + slew_accel * x,
                     np.imag(acc)], axis=1)
