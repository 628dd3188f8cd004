"""Smooth trajectories: piecewise quintic (position, rate, acceleration) knots.

A quintic Hermite segment between two knots matches position, velocity and
acceleration at both ends, so joint accelerations, and hence inverse-dynamics
torques, are continuous. A knot with zero rate and acceleration on both sides
gives a minimum-jerk point-to-point move.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def _hermite_coefficients(dt: Array, q0: Array, v0: Array, a0: Array,
                          q1: Array, v1: Array, a1: Array) -> Array:
    """Coefficients c0..c5 (K,6) of q(s) = sum c_i s^i on s in [0, dt]."""
    h = dt
    d = q1 - q0
    c3 = (20 * d - (8 * v1 + 12 * v0) * h - (3 * a0 - a1) * h**2) / (2 * h**3)
    c4 = (-30 * d + (14 * v1 + 16 * v0) * h + (3 * a0 - 2 * a1) * h**2) / (2 * h**4)
    c5 = (12 * d - 6 * (v1 + v0) * h - (a0 - a1) * h**2) / (2 * h**5)
    return np.stack([q0, v0, a0 / 2, c3, c4, c5], axis=-1)


@dataclass(frozen=True)
class Profile:
    """One scalar signal through knots (t, q, v, a); held constant outside them."""

    t: Array
    q: Array
    v: Array
    a: Array

    @staticmethod
    def from_knots(t: ArrayLike, q: ArrayLike, v: ArrayLike | None = None,
                   a: ArrayLike | None = None) -> Profile:
        """The profile through knot times t, values q and rates v, accelerations a (zero if
        not given)."""
        times = np.asarray(t, float)
        values = np.asarray(q, float)
        rates = np.zeros_like(values) if v is None else np.asarray(v, float)
        accels = np.zeros_like(values) if a is None else np.asarray(a, float)
        if times.ndim != 1 or times.size < 1 or np.any(np.diff(times) <= 0):
            raise ValueError('profile knot times must be strictly increasing')
        return Profile(times, values, rates, accels)

    def __call__(self, time: Array) -> tuple[Array, Array, Array]:
        """Value, first and second derivative at the given times."""
        time = np.asarray(time, float)
        value = np.full(time.shape, self.q[0])
        rate = np.zeros(time.shape)
        accel = np.zeros(time.shape)
        if self.t.size == 1:
            return value, rate, accel
        coef = _hermite_coefficients(np.diff(self.t), self.q[:-1], self.v[:-1], self.a[:-1],
                                     self.q[1:], self.v[1:], self.a[1:])
        seg = np.clip(np.searchsorted(self.t, time, side='right') - 1, 0, self.t.size - 2)
        s = np.clip(time - self.t[seg], 0.0, np.diff(self.t)[seg])
        c = coef[seg]
        value = (c[:, 0] + s
                 * (c[:, 1] + s * (c[:, 2] + s * (c[:, 3] + s * (c[:, 4] + s * c[:, 5])))))
        rate = (c[:, 1] + s
                * (2 * c[:, 2] + s * (3 * c[:, 3] + s * (4 * c[:, 4] + s * 5 * c[:, 5]))))
        accel = 2 * c[:, 2] + s * (6 * c[:, 3] + s * (12 * c[:, 4] + s * 20 * c[:, 5]))
        before = time < self.t[0]
        after = time > self.t[-1]
        value = np.where(before, self.q[0], np.where(after, self.q[-1], value))
        rate = np.where(before | after, 0.0, rate)
        accel = np.where(before | after, 0.0, accel)
        return value, rate, accel


class KnotBuilder:
    """Accumulates knots of one signal in time order (a scenario script's pen)."""

    def __init__(self, value: float, t: float = 0.0) -> None:
        self.t: list[float] = [t]
        self.q: list[float] = [value]
        self.v: list[float] = [0.0]
        self.a: list[float] = [0.0]

    @property
    def end(self) -> float:
        return self.t[-1]

    @property
    def value(self) -> float:
        return self.q[-1]

    def move(self, target: float, duration: float, rate: float = 0.0) -> None:
        """Reach target after duration, arriving with the given rate (0: stop there)."""
        if duration <= 0:
            raise ValueError('move duration must be positive')
        self.t.append(self.t[-1] + duration)
        self.q.append(float(target))
        self.v.append(float(rate))
        self.a.append(0.0)

    def hold(self, duration: float) -> None:
        """Stay at the current value (a rest), which requires zero rate."""
        if duration <= 0:
            return
        self.v[-1] = 0.0
        self.move(self.q[-1], duration)

    def hold_until(self, t: float) -> None:
        self.hold(t - self.t[-1])

    def profile(self) -> Profile:
        return Profile.from_knots(self.t, self.q, self.v, self.a)


def min_jerk_duration(distance: float, peak_rate: float, shortest: float = 0.5) -> float:
    """Duration of a minimum-jerk move whose peak rate is peak_rate (peak = 1.875 d/T)."""
    return max(shortest, 1.875 * abs(distance) / peak_rate)
