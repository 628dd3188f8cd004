"""Rigid-body model of the planar boom–stick–bucket arm, linear in its parameters.

The paper (Ferlibas & Ghabcheloo) writes the arm's inverse dynamics in the
decoupled form  [τ4, τ34, τ23] = Y(θ, θ̇, θ̈)·π  (eq. 14–16), with the static
special case eq. 6/10. This module re-derives that model from the Lagrangian
(the sympy derivation is ``tools/derive_dynamics.py``; the printed equations
carry typos) and extends it to a pitched/rolled and slewing cabin.

Derivation, in short. Use the cabin-relative absolute angles u = q = (q2, q23,
q234) of boom, stick and bucket; the decoupled torques are their generalized
forces (τ2 δθ2 + τ3 δθ3 + τ4 δθ4 = τ23 δq2 + τ34 δq23 + τ4 δq234). The cabin
turns at a prescribed rate ω_s about its z axis, which lies `slew_offset` = d
behind the boom foot pin. For a link symmetric about the arm plane, a point's
inertial velocity in cabin axes is (ẋ − ω_s y, ω_s (x + d), ż); the cross terms
integrate to zero, so

    L = T_plane(q, q̇) + ½ ω_s² W(q) − V(ε),   W = Σ ∫ (x + d)² dm,
    V = g cos ρ · Σ ∫ (height in the arm plane) dm   (elevations ε = φ + q).

Neither ω̇_s nor the slew Coriolis forces (along y) reach the pins. Lagrange's
equations give three groups of columns:

* inertia (eq. 3/15): J_k q̈_k on the diagonal (π_d), and for every pair
  (k inboard, j outboard, ψ = q_j − q_k) the coupling a_k (P_x cos ψ − P_z sin ψ)
  with the first moment (P_x, P_z) = (π_s1, π_s2) of the bucket about its pin
  or (π_s3, π_s4) of stick + bucket mass about the stick pin;
* gravity (eq. 6/10): g cos ρ (P_x cos ε_k − P_z sin ε_k) per row;
* slew: −∂(½ ω_s² W)/∂q_k, where, up to a constant,
  ½ W = Σ_k [¼ D_k cos 2q_k − ½ E_k sin 2q_k + X_k (P_x,k cos q_k − P_z,k sin q_k)],
  X_k = d + Σ_{i<k} a_i cos q_i is the link's pin distance from the slew axis,
  D_k = ∫(ξ² − ζ²) dm about the pin plus the outboard masses at the next pin
  and E_k = ∫ ξ ζ dm (ξ, ζ: link-frame x, z): (D, E) = (π_w5, π_w6) for the
  boom, (π_w3, π_w4) for the stick, (π_w1, π_w2) for the bucket.

Rows are always [τ4, τ34, τ23]; columns follow `PARAM_NAMES`. Angles in rad,
torques in N·m (actuator torque needed, counter-clockwise positive, side view
from the right), SI throughout.
"""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

PARAM_NAMES: tuple[str, ...] = (
    'pi_d1', 'pi_d2', 'pi_d3',
    'pi_s1', 'pi_s2', 'pi_s3', 'pi_s4', 'pi_s5', 'pi_s6',
    'pi_w1', 'pi_w2', 'pi_w3', 'pi_w4', 'pi_w5', 'pi_w6',
)
"""Parameter names, in column order of the regressor.

pi_d1  J4 = bucket in-plane inertia about its pin                      [kg m²]
pi_d2  J3 + m4 a3² (stick about its pin, bucket mass at the bucket pin) [kg m²]
pi_d3  J2 + (m3 + m4) a2² (boom about the foot pin, outer masses at a2) [kg m²]
pi_s1  m4 cx4 = M_bu r4 cos α4                                          [kg m]
pi_s2  m4 cz4 = M_bu r4 sin α4                                          [kg m]
pi_s3  m4 a3 + m3 cx3                                                   [kg m]
pi_s4  m3 cz3                                                           [kg m]
pi_s5  (m3 + m4) a2 + m2 cx2                                            [kg m]
pi_s6  m2 cz2                                                           [kg m]
pi_w1  ∫_bucket (ξ² − ζ²) dm about the bucket pin                       [kg m²]
pi_w2  ∫_bucket ξ ζ dm about the bucket pin                             [kg m²]
pi_w3  ∫_stick (ξ² − ζ²) dm about the stick pin + m4 a3²                [kg m²]
pi_w4  ∫_stick ξ ζ dm about the stick pin                               [kg m²]
pi_w5  ∫_boom (ξ² − ζ²) dm about the foot pin + (m3 + m4) a2²           [kg m²]
pi_w6  ∫_boom ξ ζ dm about the foot pin                                 [kg m²]
"""

N_PARAMS = len(PARAM_NAMES)
_IX = {name: i for i, name in enumerate(PARAM_NAMES)}
D1, D2, D3 = _IX['pi_d1'], _IX['pi_d2'], _IX['pi_d3']
S1, S2, S3, S4, S5, S6 = (_IX[f'pi_s{i}'] for i in range(1, 7))
W1, W2, W3, W4, W5, W6 = (_IX[f'pi_w{i}'] for i in range(1, 7))

# Rows of the decoupled torque vector.
ROW_TAU4, ROW_TAU34, ROW_TAU23 = 0, 1, 2
# Row of each absolute angle's generalized force, indexed boom, stick, bucket
# (q2 -> τ23, q23 -> τ34, q234 -> τ4).
_ROW = (ROW_TAU23, ROW_TAU34, ROW_TAU4)
# Per link (boom, stick, bucket): its first-moment columns (P_x, P_z) and its
# slew columns (∫(ξ²−ζ²) + outer masses, ∫ξζ).
_FIRST_MOMENT = ((S5, S6), (S3, S4), (S1, S2))
_SECOND_MOMENT = ((W5, W6), (W3, W4), (W1, W2))
_INERTIA = (D3, D2, D1)


@dataclass(frozen=True)
class ArmGeometry:
    """Pin distances a2 (boom: foot → stick pin), a3 (stick: → bucket pin) and the
    slew offset (slew axis → boom foot pin, forward), all in m."""

    a2: float
    a3: float
    slew_offset: float

    def __post_init__(self) -> None:
        for name in ('a2', 'a3', 'slew_offset'):
            value = float(getattr(self, name))
            if not np.isfinite(value) or (name != 'slew_offset' and value <= 0.0):
                kind = 'finite' if name == 'slew_offset' else 'positive'
                raise ValueError(f'{name}: expected a {kind} length [m], got {value!r}')
            object.__setattr__(self, name, value)


def _as_samples(x: ArrayLike, name: str, n: int | None, width: int | None) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if width is None:
        if arr.ndim == 0 and n is not None:
            return np.full(n, float(arr))
        if arr.ndim != 1 or (n is not None and arr.shape[0] != n):
            raise ValueError(f'{name}: expected shape ({n if n is not None else "N"},), '
                             f'got {arr.shape}')
        return arr
    if arr.ndim == 1 and arr.shape == (width,):
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != width or (n is not None and arr.shape[0] != n):
        raise ValueError(f'{name}: expected shape ({n if n is not None else "N"}, {width}), '
                         f'got {arr.shape}')
    return arr


@dataclass(frozen=True, eq=False, init=False)
class Motion:
    """Arm state for N samples (eq. 14–15 inputs).

    eps: (N,3) elevations ε2, ε23, ε234 = φ + (θ2, θ2+θ3, θ2+θ3+θ4) [rad];
    deps, ddeps: (N,3) their in-plane inertial rates / accelerations [rad/s, rad/s²];
    phi: (N,) cabin pitch φ [rad]; g_plane: (N,) g·cos ρ [m/s²];
    omega_s: (N,) slew rate about the cabin z axis [rad/s].
    A single sample may be given as (3,) and scalars; they are normalised to
    (N,3) and (N,) arrays.
    """

    eps: np.ndarray
    deps: np.ndarray
    ddeps: np.ndarray
    phi: np.ndarray
    g_plane: np.ndarray
    omega_s: np.ndarray

    def __init__(self, eps: ArrayLike, deps: ArrayLike, ddeps: ArrayLike, phi: ArrayLike,
                 g_plane: ArrayLike, omega_s: ArrayLike) -> None:
        """The inputs as arrays or scalars, normalised (and checked) to the shapes above."""
        samples = _as_samples(eps, 'eps', None, 3)
        n = samples.shape[0]
        values = {
            'eps': samples,
            'deps': _as_samples(deps, 'deps', n, 3),
            'ddeps': _as_samples(ddeps, 'ddeps', n, 3),
            'phi': _as_samples(phi, 'phi', n, None),
            'g_plane': _as_samples(g_plane, 'g_plane', n, None),
            'omega_s': _as_samples(omega_s, 'omega_s', n, None),
        }
        for name, value in values.items():
            object.__setattr__(self, name, value)

    def __len__(self) -> int:
        return int(self.eps.shape[0])

    @staticmethod
    def static(eps: ArrayLike, phi: ArrayLike, g_plane: ArrayLike) -> Motion:
        """A resting arm (eq. 4–6): zero rates, accelerations and slew rate."""
        samples = _as_samples(eps, 'eps', None, 3)
        zeros = np.zeros_like(samples)
        return Motion(samples, zeros, zeros, phi, g_plane, np.zeros(samples.shape[0]))


@dataclass(frozen=True, eq=False)
class LinkInertia:
    """Mass [kg], CoG (cx, cz) in the link frame [m] and the 3x3 inertia tensor
    about the CoG in link axes [kg m²] (off-diagonals −∫xz dm etc.). The link
    must be symmetric about the arm plane: Ixy = Iyz = 0."""

    mass: float
    com: tuple[float, float]
    inertia: np.ndarray

    def __post_init__(self) -> None:
        inertia = np.asarray(self.inertia, dtype=float)
        if inertia.shape != (3, 3):
            raise ValueError(f'inertia: expected a 3x3 tensor, got shape {inertia.shape}')
        scale = max(1.0, float(np.abs(inertia).max()))
        if not np.allclose(inertia, inertia.T, rtol=0.0, atol=1e-12 * scale):
            raise ValueError('inertia: tensor is not symmetric')
        if abs(inertia[0, 1]) > 1e-12 * scale or abs(inertia[1, 2]) > 1e-12 * scale:
            raise ValueError('inertia: Ixy and Iyz must be 0 (link symmetric about the arm plane)')
        com = tuple(float(c) for c in self.com)
        if len(com) != 2:
            raise ValueError(f'com: expected (cx, cz), got {self.com!r}')
        object.__setattr__(self, 'inertia', inertia)
        object.__setattr__(self, 'com', com)
        object.__setattr__(self, 'mass', float(self.mass))

    def pin_moments(self) -> tuple[float, float, float, float, float]:
        """Moments about the link origin (pin): (m cx, m cz, J = ∫(ξ²+ζ²) dm,
        ∫(ξ²−ζ²) dm, ∫ξζ dm), with ξ, ζ the link-frame x, z of a mass element."""
        m, (cx, cz), inertia = self.mass, self.com, self.inertia
        j_pin = inertia[1, 1] + m * (cx * cx + cz * cz)
        diff = inertia[2, 2] - inertia[0, 0] + m * (cx * cx - cz * cz)
        prod = -inertia[0, 2] + m * cx * cz
        return m * cx, m * cz, j_pin, diff, prod


def parameters_from_links(geom: ArmGeometry, boom: LinkInertia, stick: LinkInertia,
                          bucket: LinkInertia) -> np.ndarray:
    """The parameter vector π (P,) of eq. 7/16 (plus π_w) from link inertias."""
    a2, a3 = geom.a2, geom.a3
    m3, m4 = stick.mass, bucket.mass
    mx2, mz2, j2, w2, e2 = boom.pin_moments()
    mx3, mz3, j3, w3, e3 = stick.pin_moments()
    mx4, mz4, j4, w4, e4 = bucket.pin_moments()
    pi = np.empty(N_PARAMS)
    pi[D1] = j4
    pi[D2] = j3 + m4 * a3**2
    pi[D3] = j2 + (m3 + m4) * a2**2
    pi[S1], pi[S2] = mx4, mz4
    pi[S3], pi[S4] = m4 * a3 + mx3, mz3
    pi[S5], pi[S6] = (m3 + m4) * a2 + mx2, mz2
    pi[W1], pi[W2] = w4, e4
    pi[W3], pi[W4] = w3 + m4 * a3**2, e3
    pi[W5], pi[W6] = w2 + (m3 + m4) * a2**2, e2
    return pi


def point_mass_delta(geom: ArmGeometry, point: tuple[float, float]) -> np.ndarray:
    """dπ/dM̂ (P,): change of π per kg of a point mass at `point` = (x, z) in the
    bucket frame (the paper's M_bu → M_bu + M̂ of eq. 11/19, at any point)."""
    x, z = (float(c) for c in point)
    a2, a3 = geom.a2, geom.a3
    d = np.zeros(N_PARAMS)
    d[D1] = x * x + z * z
    d[D2] = a3**2
    d[D3] = a2**2
    d[S1], d[S2] = x, z
    d[S3] = a3
    d[S5] = a2
    d[W1], d[W2] = x * x - z * z, x * z
    d[W3] = a3**2
    d[W5] = a2**2
    return d


def static_regressor(eps: np.ndarray, g_plane: np.ndarray | float) -> np.ndarray:
    """Y_s (N,3,6) over π_s1…π_s6, eq. 10 with elevations ε and g·cos ρ:
    τ4 = g(π_s1 cos ε234 − π_s2 sin ε234), τ34 likewise with ε23 and π_s3, π_s4,
    τ23 with ε2 and π_s5, π_s6."""
    eps = _as_samples(eps, 'eps', None, 3)
    g = _as_samples(g_plane, 'g_plane', eps.shape[0], None)
    c, s = np.cos(eps), np.sin(eps)
    y = np.zeros((eps.shape[0], 3, 6))
    for link in range(3):
        row = _ROW[link]
        cx, cz = (col - S1 for col in _FIRST_MOMENT[link])
        y[:, row, cx] = g * c[:, link]
        y[:, row, cz] = -g * s[:, link]
    return y


_CHUNK = 8192  # samples per evaluation block: keeps the temporaries in cache


def _terms(eps: np.ndarray, deps: np.ndarray, ddeps: np.ndarray, phi: np.ndarray, g: np.ndarray,
           omega_s: np.ndarray, geom: ArmGeometry) -> dict[tuple[int, int], np.ndarray]:
    """The nonzero regressor entries {(row, column): (n,) array}; eps, deps,
    ddeps as (3, n) (rows boom, stick, bucket), the rest (n,)."""
    terms: dict[tuple[int, int], np.ndarray] = {}

    def add(row: int, col: int, value: np.ndarray) -> None:
        terms[row, col] = terms[row, col] + value if (row, col) in terms else value

    dd, sq = ddeps, deps * deps
    ce, se = np.cos(eps), np.sin(eps)
    pin = (geom.a2, geom.a3)  # a_k: link k's length to the next pin (boom, stick)

    # Inertia: diagonal J_k q̈_k (π_d3, π_d2, π_d1 of eq. 16).
    for link in range(3):
        add(_ROW[link], _INERTIA[link], dd[link])

    # Inertial coupling between an inboard link k and an outboard link j
    # (eq. 15's y14, y15, y24, y25, y34 … y37): the mass-matrix entry
    # a_k (P_x cos ψ − P_z sin ψ), ψ = q_j − q_k (= θ34, θ4, θ3), and its
    # centrifugal terms.
    for k, j in ((0, 2), (1, 2), (0, 1)):
        c = ce[j] * ce[k] + se[j] * se[k]  # cos ψ
        s = se[j] * ce[k] - ce[j] * se[k]  # sin ψ
        a = pin[k]
        px, pz = _FIRST_MOMENT[j]
        rk, rj = _ROW[k], _ROW[j]
        add(rk, px, a * (c * dd[j] - s * sq[j]))
        add(rk, pz, -a * (s * dd[j] + c * sq[j]))
        add(rj, px, a * (c * dd[k] + s * sq[k]))
        add(rj, pz, a * (c * sq[k] - s * dd[k]))

    # Gravity in the arm plane (eq. 6/10 with elevations ε and g cos ρ).
    for link in range(3):
        px, pz = _FIRST_MOMENT[link]
        add(_ROW[link], px, g * ce[link])
        add(_ROW[link], pz, -g * se[link])

    # Slew: the centrifugal generalized force −∂(½ ω_s² W)/∂q_k, in cabin angles q = ε − φ.
    w2 = omega_s * omega_s
    if np.any(w2):
        cphi, sphi = np.cos(phi), np.sin(phi)
        cq = ce * cphi + se * sphi
        sq_ = se * cphi - ce * sphi
        # Horizontal distance of each link's pin from the slew axis (cabin frame).
        x_pin = [np.full(w2.shape, float(geom.slew_offset))]
        x_pin.append(x_pin[0] + geom.a2 * cq[0])
        x_pin.append(x_pin[1] + geom.a3 * cq[1])
        for k in range(3):
            row = _ROW[k]
            wd, wp = _SECOND_MOMENT[k]
            px, pz = _FIRST_MOMENT[k]
            add(row, wd, w2 * sq_[k] * cq[k])                   # ½ sin 2q_k
            add(row, wp, w2 * (cq[k] * cq[k] - sq_[k] * sq_[k]))  # cos 2q_k
            add(row, px, w2 * x_pin[k] * sq_[k])
            add(row, pz, w2 * x_pin[k] * cq[k])
            # Link k swings the outboard pins: lever a_k sin q_k on their first moments.
            for j in range(k + 1, 3):
                lever = w2 * pin[k] * sq_[k]
                pxj, pzj = _FIRST_MOMENT[j]
                add(row, pxj, lever * cq[j])
                add(row, pzj, -lever * sq_[j])
    return terms


def _blocks(motion: Motion,
            geom: ArmGeometry) -> Iterator[tuple[slice, dict[tuple[int, int], np.ndarray]]]:
    """Yield (slice, terms) over blocks of samples."""
    n = len(motion)
    for a in range(0, n, _CHUNK):
        b = min(n, a + _CHUNK)
        yield slice(a, b), _terms(motion.eps[a:b].T, motion.deps[a:b].T, motion.ddeps[a:b].T,
                                  motion.phi[a:b], motion.g_plane[a:b], motion.omega_s[a:b], geom)


def regressor(motion: Motion, geom: ArmGeometry) -> np.ndarray:
    """Y (N,3,P) with [τ4, τ34, τ23] = Y·π: eq. 14–15 generalised to a pitched,
    rolled (ε, g cos ρ) and slewing (ω_s, slew_offset) cabin.

    The result is a transposed view of a sample-last buffer (fast to fill);
    use np.ascontiguousarray if a C-contiguous array is needed."""
    y = np.zeros((3, N_PARAMS, len(motion)))
    for block, terms in _blocks(motion, geom):
        for (row, col), value in terms.items():
            y[row, col, block] = value
    return y.transpose(2, 0, 1)


def _weighted(motion: Motion, geom: ArmGeometry, weights: np.ndarray) -> np.ndarray:
    """Y·w (N,3) without forming Y."""
    sums: np.ndarray = weighted_sums(motion, geom, np.asarray(weights, dtype=float)[None, :])[0]
    return sums


def weighted_sums(motion: Motion, geom: ArmGeometry, weights: np.ndarray) -> np.ndarray:
    """Y·w_k (K,N,3) for the rows w_k of weights (K,P), from one evaluation of the regressor's
    terms (e.g. the no-load torques Y·π and the torque per kg Y·dπ of eq. 20 together)."""
    weights = np.asarray(weights, dtype=float)
    out = np.zeros((len(weights), len(motion), 3))
    for block, terms in _blocks(motion, geom):
        for row in range(3):
            cols = [c for r, c in terms if r == row]
            out[:, block, row] = weights[:, cols] @ np.array([terms[row, c] for c in cols])
    return out


def decoupled_torques(motion: Motion, geom: ArmGeometry, pi: np.ndarray) -> np.ndarray:
    """[τ4, τ34, τ23] (N,3) = Y·π (eq. 14)."""
    pi = np.asarray(pi, dtype=float)
    if pi.shape != (N_PARAMS,):
        raise ValueError(f'pi: expected shape ({N_PARAMS},), got {pi.shape}')
    return _weighted(motion, geom, pi)


def point_load_regressor(motion: Motion, geom: ArmGeometry,
                         point: tuple[float, float]) -> np.ndarray:
    """∂[τ4, τ34, τ23]/∂M̂ (N,3): torque per kg of load at `point` (x, z) in the
    bucket frame, = Y·dπ (eq. 20–21 generalised; the paper puts the load at the
    bucket CoG (r4, α4), where row 2 is eq. 21's denominator)."""
    return _weighted(motion, geom, point_mass_delta(geom, point))


def joint_torques_from_decoupled(tau_dec: np.ndarray) -> np.ndarray:
    """[τ4, τ34, τ23] (N,3) -> joint torques [τ2, τ3, τ4] (N,3)."""
    t = _as_samples(tau_dec, 'tau_dec', None, 3)
    tau4 = t[:, 0]
    tau3 = t[:, 1] + tau4
    tau2 = t[:, 2] + tau3
    return np.stack([tau2, tau3, tau4], axis=1)


def decouple(tau_joint: np.ndarray) -> np.ndarray:
    """Joint torques [τ2, τ3, τ4] (N,3) -> [τ4, τ34 = τ3 − τ4, τ23 = τ2 − τ3] (eq. 5)."""
    t = _as_samples(tau_joint, 'tau_joint', None, 3)
    return np.stack([t[:, 2], t[:, 1] - t[:, 2], t[:, 0] - t[:, 1]], axis=1)
