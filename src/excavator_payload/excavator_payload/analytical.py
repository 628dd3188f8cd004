"""The second seed's method: payload from the torque equilibrium about the joints (CVT 2018).

The seed (shared/seeds/cvt2018-validation-analytical-payload-estimation.md)
weighs the load from the torque equilibrium about the revolute joints (its
eq. 1): measured joint torques, minus each link's weight moment, a lumped
viscous damping per joint, the links' inertia about their joints and the
centrifugal (slew) forces, leave the load's share. Its parameters are found
recursively from the link furthest from the base inwards (section 2.4): link
weight moments from static poses, then damping from constant-velocity
segments, then inertia from constant-acceleration segments.

The suite keeps the seed's assumptions and lumps, not its formulas:

- Kinematics: the torque equilibrium about joint j of everything outboard of
  j is written with the suite's derived regressor (`dynamics.regressor`,
  Pinocchio-tested), in joint rows τ_j = (T·Y)·π, restricted to the seed's
  parameters: per link the weight moment (π_s: first moment of the link plus
  the outboard masses at its outer pin), the inertia about its joint (π_d),
  and slew terms (π_w).
- Slew terms: the seed's eq. 1 treats every link as a point mass at its CoG
  (m_k ω² r_k z_k). So do we: π_w follow from the masses and first moments.
  The bucket mass is known (machine description); the stick's and boom's
  masses follow from their weight moments with the CoG at the link's
  geometric centre (half the pin distance), the seed's assumption. This is
  the one place where that assumption is not compensated for (the seed's
  section 2.4 argues it cancels in the weight moment, which holds for
  gravity but not for ω² terms); the masses can be edited in PARAMS.yaml.
- Friction: none but the seed's lumped viscous damping per joint, τ = b·θ̇
  (no Coulomb, no stiction). The true cylinder friction F(ℓ̇)·∂ℓ/∂θ maps to a
  pose-dependent joint damping c·(∂ℓ/∂θ)² plus Coulomb; b lumps both over
  the constant-velocity segments it is fitted on.
- Load point: the seed refers the load to the bucket joint (its eq. 1 uses
  the bucket joint's accelerations, as the load CoG is unknown). By default
  we use the empty bucket's CoG identified in step 1 (first moment / known
  bucket mass, as the first seed's eq. 22–23 do): a real load sits a few cm
  from it, while the bucket joint is ~0.6 m away, and the τ23 row's
  gravity term is the same for both, so only the (large, in a dig cycle)
  bucket rotation terms differ. `load_reference='bucket_joint'` gives the
  seed's choice.
- Weighing row: eq. 1's numerator is M_A − M_C, the boom-joint torque minus
  the stick-joint torque, i.e. the decoupled τ23 row. The rows τ4 and τ34
  are filled the same way, so `estimation.weigh_methods` (row τ23) and
  `lifts.detect_lifts` (τ34 vs τ23 for contact) run on the result unchanged.

Everything is SI: kg, m, s, rad, N·m; per-joint arrays in joint order
(boom θ2, stick θ3, bucket θ4), decoupled rows [τ4, τ34, τ23].
"""
from __future__ import annotations

import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from excavator_payload import __version__, segmentation
from excavator_payload.dynamics import (
    PARAM_NAMES,
    ArmGeometry,
    Motion,
    decouple,
    decoupled_torques,
    point_load_regressor,
    regressor,
)
from excavator_payload.errors import UserError
from excavator_payload.estimation import LoadTerms, geometry
from excavator_payload.machine import Machine
from excavator_payload.model import ModelError, Section
from excavator_payload.noise import correlation_time
from excavator_payload.signals import ArmSignals
from excavator_payload.yamlio import flatten, load_parameter_file, write_parameter_file

if TYPE_CHECKING:
    from excavator_payload.records import Record

Array = NDArray[np.float64]

ROOT = 'analytical_model'
FORMAT_VERSION = 2
JOINTS = ('boom', 'stick', 'bucket')
"""Joint order of every per-joint array: θ2, θ3, θ4 (the rows of ArmSignals.tau)."""
LOAD_REFERENCES = ('bucket_cog', 'bucket_joint')

_IX = {name: i for i, name in enumerate(PARAM_NAMES)}
# Per joint (boom, stick, bucket): regressor columns of its weight moment (x, z), its
# inertia about the joint, and its slew terms (∫(ξ²−ζ²) dm + outboard masses, ∫ξζ dm).
_MOMENT = ((_IX['pi_s5'], _IX['pi_s6']), (_IX['pi_s3'], _IX['pi_s4']),
           (_IX['pi_s1'], _IX['pi_s2']))
_INERTIA = (_IX['pi_d3'], _IX['pi_d2'], _IX['pi_d1'])
_SLEW = ((_IX['pi_w5'], _IX['pi_w6']), (_IX['pi_w3'], _IX['pi_w4']), (_IX['pi_w1'], _IX['pi_w2']))
# Decoupled rows [τ4, τ34, τ23] -> joint rows [τ2, τ3, τ4]: τ_j is the equilibrium of
# everything outboard of joint j.
_TO_JOINT = np.array([[1.0, 1.0, 1.0], [1.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
OUTERMOST_FIRST = (2, 1, 0)


@dataclass(frozen=True)
class SegmentConfig:
    """How the identification finds its segments (SI: rad/s, rad/s², rad/s³, s).

    Constant velocity for joint j: the link's acceleration |ε̈_j| below
    `cv_max_accel` (its unknown inertia term is then negligible) while the
    joint turns faster than `cv_min_rate` (the seed's "not very close to
    zero"), for at least `cv_min_s`. Constant acceleration: |ε̈_j| above
    `ca_min_accel` with |d ε̈_j/dt| below `ca_max_jerk`, for at least
    `ca_min_s`. A bag with fewer than `min_segments` of a kind is warned about.
    """

    cv_max_accel: float = 0.05
    cv_min_rate: float = np.deg2rad(4.0)
    cv_min_s: float = 0.3
    ca_min_accel: float = 0.15
    ca_max_jerk: float = 2.0
    ca_min_s: float = 0.15
    min_poses: int = 4
    min_segments: int = 3


@dataclass(frozen=True, eq=False)
class AnalyticalParameters:
    """The seed's parameters of one machine (SI), per joint in order boom, stick, bucket.

    weight_moments (3,2) [kg·m]: first moment (x, z) in the link's frame, about
    its joint, of the link plus the outboard masses at its outer pin: the
    suite's (π_s5, π_s6), (π_s3, π_s4), (π_s1, π_s2) (the seed's m_k·s_k,
    step 1). damping (3,) [N·m·s/rad]: lumped viscous damping per joint
    (step 2). inertia (3,) [kg·m²]: about each joint, outboard masses at the
    outer pin (π_d3, π_d2, π_d1; step 3). link_masses (3,) [kg]: the point
    masses of the slew terms (boom and stick from the geometric-centre
    assumption, bucket from the machine description). load_reference: where
    the load is taken to sit, 'bucket_cog' or 'bucket_joint'. noise_rms (3,)
    [N·m] and noise_correlation_s [s]: the residual of the empty-bucket model
    per row [τ4, τ34, τ23] on the identification bags and the τ23 row's
    correlation time, for the lifts' 1σ.
    """

    machine_name: str
    weight_moments: Array
    damping: Array
    inertia: Array
    link_masses: Array
    load_reference: str = 'bucket_cog'
    noise_rms: Array = field(default_factory=lambda: np.full(3, 300.0))
    noise_correlation_s: float = 0.0
    quality: Mapping[str, Any] = field(default_factory=dict)
    provenance: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        shapes = {'weight_moments': (3, 2), 'damping': (3,), 'inertia': (3,), 'link_masses': (3,),
                  'noise_rms': (3,)}
        for name, shape in shapes.items():
            arr = np.array(getattr(self, name), dtype=float)
            if arr.shape != shape:
                raise ValueError(f'{name}: expected shape {shape}, got {arr.shape}')
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if self.load_reference not in LOAD_REFERENCES:
            raise ValueError(f'load_reference: expected one of {", ".join(LOAD_REFERENCES)}, '
                             f'got {self.load_reference!r}')

    @property
    def bucket_cog(self) -> tuple[float, float]:
        """The empty bucket's CoG (x, z) in the bucket frame [m]: its weight moment over its
        mass."""
        return (float(self.weight_moments[2, 0] / self.link_masses[2]),
                float(self.weight_moments[2, 1] / self.link_masses[2]))

    @property
    def load_point(self) -> tuple[float, float]:
        """Where the load is taken to sit, (x, z) in the bucket frame [m]."""
        return self.bucket_cog if self.load_reference == 'bucket_cog' else (0.0, 0.0)

    def pi(self, geom: ArmGeometry) -> Array:
        """The suite's π (P,) of this model: the seed's parameters, slew terms from point
        masses."""
        return _regressor_parameters(geom, self.weight_moments, self.inertia, self.link_masses)

    def to_parameters(self) -> dict[str, Any]:
        """The nested `ros__parameters` content, under `analytical_model` (beside
        `payload_model`)."""
        r4 = float(np.hypot(*self.bucket_cog))
        alpha4 = float(np.arctan2(self.bucket_cog[1], self.bucket_cog[0]))
        return {ROOT: {
            'format_version': FORMAT_VERSION,
            'machine_name': self.machine_name,
            'method': 'cvt2018 torque equilibrium, recursive identification',
            'load_reference': self.load_reference,
            'joints': {name: {'weight_moment': [float(v) for v in self.weight_moments[k]],
                              'damping': float(self.damping[k]),
                              'inertia': float(self.inertia[k]),
                              'mass': float(self.link_masses[k])}
                       for k, name in enumerate(JOINTS)},
            'bucket_cog': {'r4': r4, 'alpha4': alpha4},
            'noise': {'rms': [float(v) for v in self.noise_rms],
                      'correlation_s': float(self.noise_correlation_s)},
            'quality': _ros_safe(self.quality),
            'provenance': _ros_safe(dict(self.provenance) | {'software_version': __version__}),
        }}

    def save(self, path: str | Path) -> None:
        """Write a parameter file holding only this model (identify writes it beside
        payload_model)."""
        write_parameter_file(path, self.to_parameters())


def _ros_safe(tree: Mapping[str, Any]) -> dict[str, Any]:
    """Drop empty lists and mappings, which a ROS 2 parameter file cannot type."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        if isinstance(value, Mapping):
            value = _ros_safe(value)
        if isinstance(value, (list, tuple, dict)) and not value:
            continue
        out[str(key)] = value
    return out


def _regressor_parameters(geom: ArmGeometry, moments: Array, inertia: Array,
                          masses: Array) -> Array:
    """π (P,) from per-joint weight moments, inertias and masses; π_w from point masses at the
    CoGs.

    A link's own first moment is its weight moment less the outboard masses at
    its outer pin (stick: m4·a3, boom: (m3 + m4)·a2); a point mass m at c has
    ∫(ξ²−ζ²) dm = (p_x² − p_z²)/m and ∫ξζ dm = p_x p_z/m (p = m c), and the
    outboard masses add their a² (dynamics.PARAM_NAMES).
    """
    pi = np.zeros(len(PARAM_NAMES))
    _, m3, m4 = (float(m) for m in masses)
    outboard = ((m3 + m4) * geom.a2, m4 * geom.a3, 0.0)
    outboard_sq = ((m3 + m4) * geom.a2 ** 2, m4 * geom.a3 ** 2, 0.0)
    for k in range(3):
        (cx, cz), d = _MOMENT[k], _INERTIA[k]
        pi[cx], pi[cz] = moments[k]
        pi[d] = inertia[k]
        px, pz = moments[k, 0] - outboard[k], moments[k, 1]
        m = float(masses[k])
        wd, wp = _SLEW[k]
        if m > 0.0:
            pi[wd] = (px * px - pz * pz) / m + outboard_sq[k]
            pi[wp] = px * pz / m
        else:
            pi[wd] = outboard_sq[k]
    return pi


def _geometric_centre_mass(own_moment: Array, length: float) -> float:
    """The seed's link mass: its own weight moment with the CoG at half the pin distance."""
    return float(np.hypot(*own_moment) / (0.5 * length))


# --- parameter files -----------------------------------------------------------------------------


def analytical_from_parameters(params: Mapping[str, Any],
                               source: str = 'parameters') -> AnalyticalParameters:
    """Parse the nested or rclpy-flat parameters; ModelError (one line naming the key) when bad."""
    section = Section(params, ROOT, source, 'identify writes it beside payload_model')
    get = section.get

    def number(key: str, positive: bool = False, nonnegative: bool = False) -> float:
        value = float(get(key, float))
        if not np.isfinite(value):
            raise ModelError(f'{source}: {ROOT}.{key}: must be finite')
        if positive and value <= 0.0:
            raise ModelError(f'{source}: {ROOT}.{key}: must be positive, got {value!r}')
        if nonnegative and value < 0.0:
            raise ModelError(f'{source}: {ROOT}.{key}: must be >= 0, got {value!r}')
        return value

    def pair(key: str) -> list[float]:
        raw = get(key, (list, tuple))
        if (len(raw) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in raw)):
            raise ModelError(f'{source}: {ROOT}.{key}: must hold 2 numbers [x, z]')
        if not all(np.isfinite(float(v)) for v in raw):
            raise ModelError(f'{source}: {ROOT}.{key}: must be finite')
        return [float(v) for v in raw]

    version = get('format_version', int)
    if version != FORMAT_VERSION:
        raise ModelError(f'{source}: {ROOT}.format_version: {version} is not supported '
                         f'(expected {FORMAT_VERSION}: run identify again)')
    reference = get('load_reference', str)
    if reference not in LOAD_REFERENCES:
        raise ModelError(f'{source}: {ROOT}.load_reference: must be one of '
                         f'{", ".join(LOAD_REFERENCES)}, '
                         f'got {reference!r}')
    moments = [pair(f'joints.{name}.weight_moment') for name in JOINTS]
    return AnalyticalParameters(
        machine_name=get('machine_name', str),
        weight_moments=np.array(moments),
        damping=np.array([number(f'joints.{name}.damping') for name in JOINTS]),
        inertia=np.array([number(f'joints.{name}.inertia', positive=True) for name in JOINTS]),
        link_masses=np.array([number(f'joints.{name}.mass', positive=name == 'bucket',
                                     nonnegative=True)
                              for name in JOINTS]),
        load_reference=reference,
        noise_rms=_positive_list(get('noise.rms', (list, tuple)),
                                 f'{source}: {ROOT}.noise.rms', 3),
        noise_correlation_s=number('noise.correlation_s', nonnegative=True),
        quality=section.mapping('quality'),
        provenance=section.mapping('provenance'),
    )


def _positive_list(raw: Sequence[Any], key: str, n: int) -> Array:
    try:
        arr = np.asarray(raw, dtype=float)
    except (TypeError, ValueError):
        raise ModelError(f'{key}: must be a list of numbers') from None
    if arr.shape != (n,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ModelError(f'{key}: must hold {n} positive numbers')
    return arr


def parameter_template() -> dict[str, Any]:
    """The flat `analytical_model.*` names a node declares, with example values of the right types
    (quality and provenance left out)."""
    example = AnalyticalParameters(machine_name='-', weight_moments=np.ones((3, 2)),
                                   damping=np.ones(3), inertia=np.ones(3), link_masses=np.ones(3))
    tree = flatten(example.to_parameters())
    return {k: v for k, v in tree.items()
            if not k.startswith((f'{ROOT}.quality', f'{ROOT}.provenance'))}


def load_analytical(path: str | Path, machine_name: str | None = None) -> AnalyticalParameters:
    """Read `analytical_model` from PARAMS.yaml; with machine_name, refuse another machine's
    file."""
    params = analytical_from_parameters(load_parameter_file(path), source=str(path))
    if machine_name is not None and params.machine_name != machine_name:
        raise ModelError(f'{path}: {ROOT}.machine_name: identified on "{params.machine_name}", '
                         f'not on this machine "{machine_name}"')
    return params


# --- weighing ------------------------------------------------------------------------------------


def no_load_torques(machine: Machine, params: AnalyticalParameters, sig: ArmSignals) -> Array:
    """(N,3) the seed's empty-bucket torques in decoupled rows: rigid body (eq. 1 without the load)
    + b·θ̇."""
    clean = sig.finite()
    geom = geometry(machine)
    tau = decoupled_torques(clean.motion, geom, params.pi(geom))
    total: Array = tau + decouple(clean.dtheta * params.damping)
    return total


def analytical_load_terms(machine: Machine, params: AnalyticalParameters,
                          sig: ArmSignals) -> LoadTerms:
    """Δτ = τ_measured − τ_no-load (N,3) and y = torque per kg of load (N,3), rows [τ4, τ34, τ23].

    The seed's eq. 1 solved for m_L is Δτ23 / y23 (numerator: M_A − M_C less
    the arm's own terms; denominator: the load's gravity, acceleration and
    centrifugal terms about the boom joint); `estimation.lsq_mass` takes its
    least-squares form over a set of samples.
    """
    clean = sig.finite()
    y = point_load_regressor(clean.motion, geometry(machine), params.load_point)
    dtau = clean.tau_dec - no_load_torques(machine, params, sig)
    valid = sig.valid & np.all(np.isfinite(dtau), axis=1) & np.all(np.isfinite(y), axis=1)
    var = np.broadcast_to(params.noise_rms ** 2, dtau.shape)
    return LoadTerms(dtau=dtau, y=y, valid=valid, var=var, weight_var=var[:, 2], noise=var[:, 2])


# --- identification ------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _Samples:
    """Stacked samples of several records: joint torques, joint rates, link accelerations,
    regressor in joint rows."""

    tau: Array
    dtheta: Array
    ddeps: Array
    yj: Array

    def known(self, pi: Array, k: int) -> Array:
        """Joint k's torque predicted by the parameters identified so far."""
        return self.yj[:, k, :] @ pi


def _joint_regressor(motion: Motion, geom: ArmGeometry) -> Array:
    """(N,3,P) regressor in joint rows [τ2, τ3, τ4]: the equilibrium of everything outboard of each
    joint (_TO_JOINT's sums of the decoupled rows by plain adds, in a third of np.einsum's
    time)."""
    y = regressor(motion, geom)
    outboard = y[:, 0] + y[:, 1]
    rows: Array = np.stack([outboard + y[:, 2], outboard, y[:, 0]], axis=1)
    return rows


def _stack(parts: list[_Samples]) -> _Samples:
    if not parts:
        z = np.zeros((0, 3))
        return _Samples(z, z, z, np.zeros((0, 3, len(PARAM_NAMES))))
    return _Samples(*(np.concatenate([getattr(p, f) for p in parts]) for f in ('tau', 'dtheta',
                                                                               'ddeps', 'yj')))


def _poses(records: Sequence[Record], geom: ArmGeometry) -> tuple[_Samples, list[int]]:
    """Every rest of 1 s or more, averaged into one sample (the seed's static poses, step 1)."""
    parts, counts = [], []
    for rec in records:
        s = rec.signals
        poses = segmentation.rest_poses(s.t, s.motion.deps, s.valid)
        counts.append(len(poses))
        if not poses:
            continue
        eps = np.array([s.motion.eps[p.start:p.stop].mean(axis=0) for p in poses])
        g = np.array([s.motion.g_plane[p.start:p.stop].mean() for p in poses])
        phi = np.array([s.motion.phi[p.start:p.stop].mean() for p in poses])
        tau = np.array([s.tau[p.start:p.stop].mean(axis=0) for p in poses])
        motion = Motion.static(eps, phi, g)
        z = np.zeros_like(tau)
        parts.append(_Samples(tau, z, z, _joint_regressor(motion, geom)))
    return _stack(parts), counts


def _runs_mask(t: Array, mask: NDArray[np.bool_], min_s: float) -> tuple[NDArray[np.bool_], int]:
    """The mask kept only on runs lasting min_s or more, and how many such runs."""
    out = np.zeros(len(mask), dtype=bool)
    n = 0
    for run in segmentation.runs(mask):
        if t[run.stop - 1] - t[run.start] >= min_s:
            out[run.start:run.stop] = True
            n += 1
    return out, n


def usable(sig: ArmSignals) -> NDArray[np.bool_]:
    """The samples valid and of finite joint torques."""
    tau = sig.tau
    ok: NDArray[np.bool_] = (sig.valid & np.isfinite(tau[:, 0]) & np.isfinite(tau[:, 1])
                             & np.isfinite(tau[:, 2]))
    return ok


def segment_mask(sig: ArmSignals, k: int, kind: str,
                 config: SegmentConfig = SegmentConfig(),
                 ok: NDArray[np.bool_] | None = None) -> tuple[NDArray[np.bool_], int]:
    """Samples of joint k's (0 boom, 1 stick, 2 bucket) constant-velocity (kind 'cv', step 2) or
    constant-acceleration ('ca', step 3) segments in one record, and how many segments. ok: the
    record's `usable` samples, when already known."""
    if kind not in ('cv', 'ca'):
        raise ValueError(f"kind: expected 'cv' or 'ca', got {kind!r}")
    ok = usable(sig) if ok is None else ok
    acc = np.nan_to_num(sig.motion.ddeps[:, k])
    if kind == 'cv':
        rate = np.nan_to_num(sig.dtheta[:, k])
        mask = ok & (np.abs(acc) < config.cv_max_accel) & (np.abs(rate) > config.cv_min_rate)
        return _runs_mask(sig.t, mask, config.cv_min_s)
    jerk = np.gradient(acc, sig.t) if len(sig.t) > 1 else np.zeros_like(acc)
    mask = ok & (np.abs(acc) > config.ca_min_accel) & (np.abs(jerk) < config.ca_max_jerk)
    return _runs_mask(sig.t, mask, config.ca_min_s)


def _segments(records: Sequence[Record], k: int, cfg: SegmentConfig, geom: ArmGeometry,
              kind: str,
              usable_samples: Sequence[NDArray[np.bool_]]) -> tuple[_Samples, list[int]]:
    """Stacked samples of joint k's segments of one kind over the records (each with its `usable`
    samples), and the per-bag counts; of the signals only what the steps use is taken."""
    parts, counts = [], []
    for rec, ok in zip(records, usable_samples, strict=True):
        sig = rec.signals
        keep, n = segment_mask(sig, k, kind, cfg, ok)
        counts.append(n)
        if not keep.any():
            continue
        m = sig.motion
        motion = Motion(eps=m.eps[keep], deps=m.deps[keep], ddeps=m.ddeps[keep], phi=m.phi[keep],
                        g_plane=m.g_plane[keep], omega_s=m.omega_s[keep])
        parts.append(_Samples(sig.tau[keep], sig.dtheta[keep], motion.ddeps,
                              _joint_regressor(motion, geom)))
    return _stack(parts), counts


def _lsq(a: Array, b: Array) -> tuple[Array, Array]:
    """Least squares x of a·x ≈ b (columns scaled), and the residual."""
    scale = np.linalg.norm(a, axis=0)
    scale[scale == 0.0] = 1.0
    x, *_ = np.linalg.lstsq(a / scale, b, rcond=None)
    x = x / scale
    return x, b - a @ x


def identify_analytical(machine: Machine, static_records: Sequence[Record],
                        dynamic_records: Sequence[Record],
                        log: Callable[[str], None] = lambda m: print(m, file=sys.stderr),
                        config: SegmentConfig = SegmentConfig(),
                        load_reference: str = 'bucket_cog') -> tuple[AnalyticalParameters,
                                                                     list[str]]:
    """The seed's recursive identification (section 2.4) from empty-bucket records.

    Per joint, bucket first, then stick, then boom, with everything outboard
    already known and subtracted through the joint-row regressor:
    (1) the weight moment (x, z) from the static poses (rests of 1 s or more);
    (2) the damping b from constant-velocity segments, where the link's own
        inertia term is negligible: τ_j − known = b·θ̇_j;
    (3) the inertia about the joint from constant-acceleration segments:
        τ_j − known − b·θ̇_j = J·ε̈_j.
    Segments are searched in every bag; a bag with too few poses (static
    bags) or segments (dynamic bags) is warned about. UserError when a step
    has nothing to fit.
    """
    warnings: list[str] = []

    def warn(message: str) -> None:
        warnings.append(message)
        log(f'warning: {message}')

    geom = geometry(machine)
    records = list(static_records) + list(dynamic_records)
    n_static = len(static_records)
    names = [str(r.path) for r in records]
    poses, pose_counts = _poses(static_records, geom)
    log(f'analytical: {len(poses.tau)} rest poses in {n_static} static bag(s)')
    for name, n in zip(names[:n_static], pose_counts, strict=True):
        if n < config.min_poses:
            warn(f'{name}: {n} rest poses of 1 s or more (want {config.min_poses}): '
                 'the weight moments rest on the other bags')
    if len(poses.tau) < config.min_poses:
        raise UserError(f'static bags hold {len(poses.tau)} rest poses of 1 s or more; '
                        f'need at least {config.min_poses}')

    pi = np.zeros(len(PARAM_NAMES))
    moments = np.zeros((3, 2))
    damping = np.zeros(3)
    inertia = np.zeros(3)
    masses = np.zeros(3)
    masses[2] = machine.bucket_mass_empty
    quality: dict[str, Any] = {}
    own_length = (machine.a2, machine.a3, machine.a4)
    ok = [usable(r.signals) for r in records]
    for k in OUTERMOST_FIRST:
        joint = JOINTS[k]
        # (1) weight moment from the static poses: τ_j − known = [Y_x, Y_z]·(P_x, P_z).
        cols = list(_MOMENT[k])
        a = poses.yj[:, k, cols]
        (px, pz), resid = _lsq(a, poses.tau[:, k] - poses.known(pi, k))
        cond = float(np.linalg.cond(a / np.maximum(np.linalg.norm(a, axis=0), 1e-12)))
        if cond > 1e3:
            warn(f'{joint}: the rest poses span too little of its range (condition {cond:.3g}): '
                 'weight moment unreliable')
        moments[k] = px, pz
        pi[cols[0]], pi[cols[1]] = px, pz
        if k < 2:
            # The seed's mass lump: the link's own moment with its CoG at the geometric centre.
            outboard = masses[k + 1:].sum() * own_length[k]
            masses[k] = _geometric_centre_mass(np.array([px - outboard, pz]), own_length[k])
            if masses[k] < 1.0:
                warn(f'{joint}: own weight moment is about zero: its slew terms are left out')
        pi = _regressor_parameters(geom, moments, inertia, masses)
        quality[f'{joint}_static_rms_nm'] = float(np.sqrt(np.mean(resid ** 2)))

        # (2) damping from constant-velocity segments (inertia of this link still unknown, ε̈ ≈ 0).
        cv, cv_counts = _segments(records, k, config, geom, 'cv', ok)
        _warn_counts(warn, names[n_static:], cv_counts[n_static:], config.min_segments, joint,
                     'constant-velocity')
        if len(cv.tau) == 0:
            raise UserError(f'no constant-velocity segments of the {joint} joint in the bags '
                            f'(|ε̈| < {config.cv_max_accel} rad/s² while |θ̇| > '
                            f'{np.rad2deg(config.cv_min_rate):.1f} deg/s for '
                            f'{config.cv_min_s} s): '
                            'cannot identify its damping')
        (b,), resid = _lsq(cv.dtheta[:, k:k + 1], cv.tau[:, k] - cv.known(pi, k))
        damping[k] = b
        if b < 0.0:
            warn(f'{joint}: identified damping is negative ({b:.3g} N·m·s/rad)')
        quality[f'{joint}_cv_segments'] = int(sum(cv_counts))
        quality[f'{joint}_cv_rms_nm'] = float(np.sqrt(np.mean(resid ** 2)))

        # (3) inertia about the joint from constant-acceleration segments.
        ca, ca_counts = _segments(records, k, config, geom, 'ca', ok)
        _warn_counts(warn, names[n_static:], ca_counts[n_static:], config.min_segments, joint,
                     'constant-acceleration')
        if len(ca.tau) == 0:
            raise UserError(f'no constant-acceleration segments of the {joint} joint in the bags '
                            f'(|ε̈| > {config.ca_min_accel} rad/s² for {config.ca_min_s} s): '
                            'cannot identify its inertia')
        column = ca.yj[:, k, _INERTIA[k]]
        target = ca.tau[:, k] - ca.known(pi, k) - b * ca.dtheta[:, k]
        (j,), resid = _lsq(column[:, None], target)
        if j <= 0.0:
            warn(f'{joint}: identified inertia is not positive ({j:.3g} kg·m²): held at 1 kg·m²')
            j = 1.0
        inertia[k] = j
        pi = _regressor_parameters(geom, moments, inertia, masses)
        quality[f'{joint}_ca_segments'] = int(sum(ca_counts))
        quality[f'{joint}_ca_rms_nm'] = float(np.sqrt(np.mean(resid ** 2)))
        log(f'analytical: {joint}: weight moment ({px:.1f}, {pz:.1f}) kg·m, damping '
            f'{b:.4g} N·m·s/rad '
            f'({sum(cv_counts)} segments), inertia {j:.4g} kg·m² ({sum(ca_counts)} segments)')

    quality['static_poses'] = len(poses.tau)
    quality['warnings'] = list(warnings)
    params = AnalyticalParameters(
        machine_name=machine.name, weight_moments=moments, damping=damping, inertia=inertia,
        link_masses=masses, load_reference=load_reference, quality=quality,
        provenance={'static_bags': names[:n_static], 'dynamic_bags': names[n_static:]})
    rms, corr = _residual_noise(machine, params, records)
    return replace(params, noise_rms=rms, noise_correlation_s=corr), warnings


def _residual_noise(machine: Machine, params: AnalyticalParameters,
                    records: Sequence[Record]) -> tuple[Array, float]:
    """RMS (3,) [N·m] of the empty-bucket residuals per row and the τ23 row's correlation time
    [s]."""
    parts, corr = [], []
    for rec in records:
        sig = rec.signals
        resid = (sig.tau_dec - no_load_torques(machine, params, sig))[sig.valid]
        if len(resid) > 10:
            parts.append(resid)
            dt = float(np.median(np.diff(sig.t))) if len(sig.t) > 1 else 0.005
            corr.append(correlation_time(resid[:, 2] / max(float(np.std(resid[:, 2])), 1e-9)) * dt)
    resid = np.concatenate(parts) if parts else np.full((1, 3), 300.0)
    return (np.maximum(np.sqrt(np.mean(resid ** 2, axis=0)), 1.0),
            float(np.mean(corr)) if corr else 0.0)


def _warn_counts(warn: Callable[[str], None], names: Sequence[str],
                 counts: Sequence[int], minimum: int, joint: str, kind: str) -> None:
    for name, n in zip(names, counts, strict=True):
        if n < minimum:
            warn(f'{name}: {n} {kind} segments of the {joint} joint (want {minimum})')
