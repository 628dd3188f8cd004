"""Joint rates with the gyros' low noise and the angles' lack of bias.

Two measurements of each joint rate θ̇: the derivative of the joint angle
(from the IMUs' orientations; unbiased, but its noise, about 0.2 deg/s after
the derivative filter, is a few mm/s of rod speed) and the difference of the
two link gyros' in-plane rates about the shared pin axis (exact kinematics,
ten times less noise, but each gyro carries a bias of a few 0.1 deg/s). The
friction a cylinder holds or slides with turns on a few mm/s of rod speed,
so the suite takes the gyro difference less its bias, and estimates the bias
as a causal exponential mean of (gyro − angle) rate over `tau_s`: the angle
rate's noise averages away, the bias, which drifts over minutes, stays.

The mean counts only valid samples and is bias-corrected at the start (the
weight of the mean is tracked along with it), so the first seconds fall back
smoothly on what has been seen. Offline and online run the same first-order
recursion, in closed form over stretches of at most STRETCH samples with the
state carried between calls, so a node gets the numbers an offline run gets
(to rounding) and no node loads scipy for it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
STRETCH = 2048
"""Samples per closed-form step of the recursion ((1 − α)^−k stays near 1 over it)."""


def exponential_mean(x: Array, state: Array, alpha: float) -> tuple[Array, Array]:
    """y_n = (1 − α) y_{n−1} + α x_n over the rows of x (m, k) from y_0 = state (k,); also the last
    y."""
    out = np.empty_like(x)
    for lo in range(0, len(x), STRETCH):
        part = x[lo:lo + STRETCH]
        decay = (1.0 - alpha) ** np.arange(1, len(part) + 1)[:, None]
        out[lo:lo + STRETCH] = decay * (state + alpha * np.cumsum(part / decay, axis=0))
        state = out[lo + len(part) - 1]
    return out, state


@dataclass
class GyroBias:
    """The streaming bias estimate of the three joints' gyro rates [rad/s]."""

    tau_s: float = 30.0
    rate_hz: float = 200.0
    _state: Array = field(default_factory=lambda: np.zeros(4), repr=False)
    _last: Array = field(default_factory=lambda: np.full(3, np.nan), repr=False)

    @property
    def alpha(self) -> float:
        return 1.0 - float(np.exp(-1.0 / (self.tau_s * self.rate_hz)))

    def reset(self) -> None:
        self._state = np.zeros(4)
        self._last = np.full(3, np.nan)

    def update(self, difference: Array, valid: Array) -> Array:
        """The bias (N,3) after each sample, from gyro − angle joint rates (N,3) of valid samples;
        NaN until the first valid one."""
        difference = np.asarray(difference, dtype=float)
        valid = np.asarray(valid, dtype=bool) & np.all(np.isfinite(difference), axis=1)
        out = np.empty(difference.shape)
        x = np.empty((int(np.count_nonzero(valid)), 4))
        x[:, :3] = difference[valid]
        x[:, 3] = 1.0
        if len(x):
            y, self._state = exponential_mean(x, self._state, self.alpha)
            means = y[:, :3] / y[:, 3:4]
        else:
            means = np.zeros((0, 3))
        seen = np.cumsum(valid)
        carried = np.vstack([self._last[None, :], means])
        out[:] = carried[seen]
        if len(means):
            self._last = means[-1]
        return out


def fused(gyro_joint: Array, angle_joint: Array, valid: Array, bias: GyroBias) -> Array:
    """Joint rates (N,3): the gyro difference less its bias, where a bias is known; the angle rate
    before."""
    b = bias.update(np.asarray(gyro_joint) - np.asarray(angle_joint), valid)
    return np.where(np.isfinite(b), gyro_joint - b, angle_joint)
