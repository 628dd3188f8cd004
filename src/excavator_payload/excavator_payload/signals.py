"""From paired sensor samples to the signals the model needs, one path for bags and nodes.

Per sample (no memory): the contract's kinematics give elevations, pitch φ,
roll ρ, slew rate ω_s and the gyro's in-plane rates; the cylinders give the
joint torques from the pressures. These raw channels then pass one
fixed-lag Savitzky–Golay filter (derivatives.py): its value smooths them,
its derivative gives the joint rates θ̇ (from the joint angles: unbiased)
and the accelerations ε̈ (from the gyro rates, whose bias drops out). The
joint rates then take the gyros' low noise: the link gyros' difference less
its bias, tracked against the angle rates (rates.py). The
links' in-plane rates are the cabin's own (gyro) rate plus the joint rates:
on a sloped machine the cabin's pitch φ changes as it slews without the cabin
turning about its pin axis, so dφ/dt is no rate of the arm. Offline the
filter runs over the whole array; a node runs it sample by sample with the
same taps, so both get the same numbers, the node `lag_s` later.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from excavator_payload import cylinders, kinematics
from excavator_payload.derivatives import SavitzkyGolay
from excavator_payload.dynamics import Motion, decouple
from excavator_payload.machine import Machine
from excavator_payload.rates import GyroBias, fused

EPS = slice(0, 3)
PHI, G_PLANE, OMEGA_S = 3, 4, 5
GYRO = slice(6, 9)
TAU = slice(9, 12)
CABIN_RATE = 12
N_CHANNELS = 13


def raw_channels(machine: Machine, quats: Mapping[str, np.ndarray],
                 gyros: Mapping[str, np.ndarray], pressures: np.ndarray) -> np.ndarray:
    """(N, N_CHANNELS) per-sample channels: ε2, ε23, ε234, φ, g·cos ρ, ω_s, gyro ε̇ (3), τ2, τ3,
    τ4, and the cabin's own in-plane gyro rate.

    Per sample, so formed RAW_AT_ONCE samples at a time: the kinematics' temporaries stay that
    size, whatever the record's length."""
    pressures = np.asarray(pressures, dtype=float)
    n = pressures.shape[0]
    if n <= RAW_AT_ONCE:
        return _raw_channels(machine, quats, gyros, pressures)
    out = np.empty((n, N_CHANNELS))
    for a in range(0, n, RAW_AT_ONCE):
        part = slice(a, min(n, a + RAW_AT_ONCE))
        out[part] = _raw_channels(machine, {k: np.asarray(v)[part] for k, v in quats.items()},
                                  {k: np.asarray(v)[part] for k, v in gyros.items()},
                                  pressures[part])
    return out


RAW_AT_ONCE = 1 << 16


def _raw_channels(machine: Machine, quats: Mapping[str, np.ndarray],
                  gyros: Mapping[str, np.ndarray], pressures: np.ndarray) -> np.ndarray:
    state = kinematics.arm_state(machine, quats, gyros)
    tau = cylinders.joint_torques(machine, state.theta, pressures)
    n = state.phi.shape[0]
    out = np.empty((n, N_CHANNELS))
    out[:, EPS] = state.eps
    out[:, PHI] = state.phi
    out[:, G_PLANE] = machine.gravity * np.cos(state.roll)
    out[:, OMEGA_S] = state.omega_s
    out[:, GYRO] = state.deps
    out[:, TAU] = tau
    out[:, CABIN_RATE] = state.deps[:, 0] - state.dtheta[:, 0]
    return out


@dataclass(frozen=True)
class ArmSignals:
    """Smoothed signals at the sample times t (arrays of length N)."""

    t: np.ndarray
    motion: Motion
    theta: np.ndarray
    dtheta: np.ndarray
    jac: np.ndarray
    ldot: np.ndarray
    tau: np.ndarray
    tau_dec: np.ndarray
    gyro_rates: np.ndarray
    valid: np.ndarray

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def take(self, index: np.ndarray | slice) -> ArmSignals:
        """The signals at the given indices or mask."""
        m = self.motion
        motion = Motion(eps=m.eps[index], deps=m.deps[index], ddeps=m.ddeps[index],
                        phi=m.phi[index], g_plane=m.g_plane[index], omega_s=m.omega_s[index])
        return ArmSignals(t=self.t[index], motion=motion, theta=self.theta[index],
                          dtheta=self.dtheta[index], jac=self.jac[index], ldot=self.ldot[index],
                          tau=self.tau[index], tau_dec=self.tau_dec[index],
                          gyro_rates=self.gyro_rates[index], valid=self.valid[index])

    def finite(self) -> ArmSignals:
        """Invalid samples replaced by a resting state (zero angles, rates, Jacobians and torques),
        so that vectorised formulas never see NaN; their results there are discarded by `valid`."""
        if np.all(self.valid):
            return self
        ok, m = self.valid, self.motion
        rows = ok[:, None]
        motion = Motion(eps=np.where(rows, m.eps, 0.0), deps=np.where(rows, m.deps, 0.0),
                        ddeps=np.where(rows, m.ddeps, 0.0), phi=np.where(ok, m.phi, 0.0),
                        g_plane=np.where(ok, m.g_plane, 0.0), omega_s=np.where(ok, m.omega_s, 0.0))
        return replace(self, motion=motion, dtheta=np.where(rows, self.dtheta, 0.0),
                       jac=np.where(rows, self.jac, 0.0),
                       ldot=np.where(rows, self.ldot, 0.0),
                       tau_dec=np.where(rows, self.tau_dec, 0.0))


def assemble(machine: Machine, t: np.ndarray, value: np.ndarray, rate: np.ndarray,
             bias: GyroBias | None = None) -> ArmSignals:
    """ArmSignals from the filtered channels (value) and their time derivative (rate), both (N,
    N_CHANNELS); with `bias` (state carried from the samples before), the joint rates fuse the
    gyros (rates.py)."""
    eps = value[:, EPS]
    phi = value[:, PHI]
    theta = _differences(phi, eps)
    dtheta = _differences(rate[:, PHI], rate[:, EPS])
    valid = np.isfinite(value).all(axis=1) & np.isfinite(rate).all(axis=1)
    if bias is not None:
        dtheta = fused(_differences(value[:, CABIN_RATE], value[:, GYRO]), dtheta, valid, bias)
    deps = value[:, CABIN_RATE][:, None] + np.cumsum(dtheta, axis=1)
    theta_ok = np.where(valid[:, None], theta, 0.0)
    jac = cylinders.length_jacobians(machine, theta_ok)
    valid &= np.all(np.isfinite(jac), axis=1)
    motion = Motion(eps=eps, deps=deps, ddeps=rate[:, GYRO], phi=phi, g_plane=value[:, G_PLANE],
                    omega_s=value[:, OMEGA_S])
    tau = value[:, TAU]
    return ArmSignals(t=np.asarray(t, dtype=float), motion=motion, theta=theta,
                      dtheta=dtheta, jac=jac, ldot=jac * dtheta, tau=tau, tau_dec=decouple(tau),
                      gyro_rates=value[:, GYRO], valid=valid)


def _differences(base: np.ndarray, links: np.ndarray) -> np.ndarray:
    """(N,3) the joints' differences [x1 − base, x2 − x1, x3 − x2] of three links' angles or rates
    (N,3) on a base (N,): from the cabin's, the joint angles θ or rates θ̇."""
    out = np.empty(links.shape)
    out[:, 0] = links[:, 0] - base
    np.subtract(links[:, 1:], links[:, :-1], out=out[:, 1:])
    return out


def arm_signals(machine: Machine, t: np.ndarray, raw: np.ndarray,
                filt: SavitzkyGolay) -> ArmSignals:
    """Offline: filter the raw channels of a whole record and assemble the signals."""
    value = filt.apply(t, raw, deriv=0)
    rate = filt.apply(t, raw, deriv=1)
    return assemble(machine, t, value, rate, GyroBias(rate_hz=filt.rate_hz))
