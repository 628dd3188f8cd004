"""Dig → lift → swing → dump → tare: one weight per bucketful, its uncertainty, and the truck's
total.

A streaming state machine over blocks of samples (BLOCK samples, 50 ms at
200 Hz), fed the per-sample load terms Δτ, y and their variances
(estimation.LoadTerms). It runs the same way over a whole bag offline and
block by block in the payload estimator node.

Phases (PayloadState's): `empty`, `digging`, `loaded`, `dumping`.

- Contact (digging, the bucket on the ground): the τ23 and τ34 rows, each
  solved for the load over a short window, disagree — a force at the tip
  loads the two joints in different proportions than a mass in the bucket —
  by more than `contact_kg` and by more than `contact_sigmas` times what the
  two rows' predicted uncertainty allows (a fast swing on slew terms known
  only from the priors widens it).
- A lift begins only after a dig: free space within `arm_s` of the contact,
  with the short-window mass above `on_kg` (and above 3σ) for `confirm_s`.
  A bag that carries one load throughout, and an empty bucket swinging back,
  never start one, whatever the model's bias. A dig during a lift (a top-up)
  starts its weighing afresh: the load that is dumped is the one weighed.
- Dump: the short-window mass falls below `dump_fraction` of the lift's own
  running estimate, over the blocks it is weighed on (from `contact_guard_s`
  after the dig's last contact: the dig's tail, still reading high, would make
  the settled reading pass for a dump). The lift is weighed over its samples
  up to `guard_s` before the fall and from `contact_guard_s` after the dig's last contact (the tip
  force fades over a fraction of a second after the rows stop disagreeing),
  its ends trimmed to where the short-window mass has settled within
  `settle_fraction` of the lift's median (not the tail of the dig nor the
  start of the dump), each sample weighted by the inverse variance of its
  no-load prediction.
- Carry-back tare (`tare`): material stuck in the bucket is not in the
  truck. After the dump, once the load has had `tare_wait_s` to leave, the
  empty bucket is weighed on its way back until the next dig begins (or for
  `tare_max_s`), each sample by its inverse variance, as the lift was, and
  subtracted: net = gross − tare, flagged `tared` (a model bias common to both
  swings cancels too). `tare_sigmas` > 0 subtracts only a tare beyond that
  many of its own 1σ (carry-back is never negative, and a short return swing
  on a held boom reads some kg of noise). With fewer than `tare_min_s` of
  empty samples before the next dig, the
  lift is reported gross and flagged `no_tare`. The lift itself is complete at
  the dump: invalid input while its tare is weighed ends the tare, not the lift
  (the lift is reported gross, `no_tare`: a tare cut short by a fault is no
  measurement of the carry-back).

A lift a fault hits (invalid samples: a stuck or silent sensor, NaN, a gap,
a stamp jump; `interrupt`), one rule: its valid samples up to `fault_guard_s`
before the fault (a stuck channel is seen only `frozen_timeout_s` after it
stuck) are weighed; if they span `min_lift_s` after the guards and their 1σ
is at most `partial_sigma_fraction` (1 %) of the mass, the lift is flagged
`partial` (its 1σ is that of the fewer samples) and is published once its dump
is seen, after its tare as any lift; a dig before that dump (a top-up: the
next lift weighs the whole load) or the input ending drops it; otherwise it is
dropped too. Every drop gives its reason in `drops`. Either way
what the bucket carries after the fault is never weighed again: no lift
starts until the bucket has read empty and a dig follows. A fault during the
dig, before a lift has started, keeps the dig's arming (for as long again as
the fault lasted): the lift that follows is weighed from its own valid samples
and flagged `partial`. A fault while the tare is weighed ends the tare, not the
lift (`no_tare`). A fault on an empty bucket changes nothing.

Every kg threshold scales with the machine: `LiftConfig.for_machine` takes
them as fractions of the empty bucket's mass (a 750 kg bucket gives 120 kg
on, 500 kg contact, 25 kg settle).

Weighing (`weigh`) is generalised least squares under the residual model
of noise.py: each sample weighs by the inverse of its independent variance
(sensor noise, sliding friction, and the parameters' part), and the friction
a cylinder holds at rest is one random force per rest, shared by all its
samples, so a long rest counts once and the held samples count for what they
are worth beside the sliding ones. A lift's 1σ (`sigma_kg`) adds three
parts: the random one (the independent noise, correlated in time as
noise.NoiseModel.correlation_s says, and the held forces); the posterior
covariance of the identified parameters, priors included, through the lift's
sensitivity G = Σ c g (common to the gross and the tare, so the net sees
G_gross − G_tare); and the load's CoG offset from the empty bucket's (1σ
`load_offset_sigma_m` per axis) through Σ c h.
"""
from __future__ import annotations

import math
import statistics
from collections import deque
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field, fields, replace
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray

from excavator_payload.estimation import TAU23, LoadTerms
from excavator_payload.model import PayloadModel
from excavator_payload.noise import N_EFFECTS, SLIDING

Array = NDArray[np.float64]
BLOCK = 10
PHASES = ('empty', 'digging', 'loaded', 'dumping')


@dataclass(frozen=True)
class LiftConfig:
    """Thresholds of the detector (SI units; kg thresholds as fractions of `load_scale_kg`)."""

    load_scale_kg: float = 750.0
    on_fraction: float = 0.16
    contact_fraction: float = 2.0 / 3.0
    settle_abs_fraction: float = 1.0 / 30.0
    contact_sigmas: float = 4.0
    confirm_s: float = 1.0
    arm_s: float = 6.0
    dump_fraction: float = 0.5
    short_s: float = 0.5
    start_guard_s: float = 0.25
    contact_guard_s: float = 0.75
    """The dig's tip force fades for longer than half a second: at 0.5 s the weighed interval's
    first block still read high, so where the 50 ms block grid fell (which sample a stream
    started on, one sample lost) moved four lifts of an hour by 0.5–1.5 %; at 0.75 s none by
    more than 0.36 % (the soak's hour, streams started on five phases of the grid; the
    generalisation matrix within 0.07 points of before)."""
    settle_fraction: float = 0.03
    guard_s: float = 0.4
    min_lift_s: float = 1.0
    tare: bool = True
    tare_wait_s: float = 1.0
    tare_min_s: float = 1.0
    tare_max_s: float = 6.0
    tare_sigmas: float = 0.0
    load_offset_sigma_m: float = 0.08
    fault_guard_s: float = 0.6
    partial_sigma_fraction: float = 0.01
    block_s: float = BLOCK / 200.0

    @staticmethod
    def for_machine(bucket_mass_empty: float, **changes: object) -> LiftConfig:
        """The default thresholds scaled to a machine's empty bucket mass [kg]."""
        return replace(LiftConfig(load_scale_kg=float(bucket_mass_empty)), **changes)  # type: ignore[arg-type]

    @cached_property
    def on_kg(self) -> float:
        return self.on_fraction * self.load_scale_kg

    @cached_property
    def contact_kg(self) -> float:
        return self.contact_fraction * self.load_scale_kg

    @property
    def settle_kg(self) -> float:
        return self.settle_abs_fraction * self.load_scale_kg

    def blocks_for(self, seconds: float) -> int:
        return round(seconds / self.block_s)


@dataclass(frozen=True)
class Uncertainty:
    """What a lift's 1σ needs beyond its samples: the parameters' covariance (over the columns of
    LoadTerms.g) and the residuals' correlation time of the τ23 row [s]."""

    covariance: Array | None = None
    correlation_s: float = 0.0


def model_uncertainty(model: PayloadModel) -> Uncertainty:
    """What a lift's 1σ needs of the identified model: its covariance and the τ23 residuals'
    correlation."""
    return Uncertainty(model.covariance, float(model.noise.correlation_s[TAU23]))


@dataclass(frozen=True)
class Lift:
    """One weighed bucketful: start and end log times [s] of the weighed interval, net and gross
    mass, the carry-back tare, and the net mass's 1σ, split into a random and a systematic part
    [kg]."""

    start: float
    end: float
    mass_kg: float
    gross_kg: float
    tare_kg: float = 0.0
    sigma_kg: float = 0.0
    sigma_random_kg: float = 0.0
    sigma_systematic_kg: float = 0.0
    tared: bool = False
    partial: bool = False
    flags: tuple[str, ...] = ()

    def as_json(self) -> dict[str, Any]:
        return {'start': round(self.start, 3), 'end': round(self.end, 3),
                'mass_kg': round(self.mass_kg, 2), 'sigma_kg': round(self.sigma_kg, 2),
                'gross_kg': round(self.gross_kg, 2), 'tare_kg': round(self.tare_kg, 2),
                'tared': self.tared, 'partial': self.partial, 'flags': list(self.flags)}


@dataclass(frozen=True)
class Block:
    """Sums over one block of samples, all valid or not.

    Detection (rows τ34 and τ23): yd, yy = Σ y·Δτ, Σ y²; sd = Σ |y|·σ with σ² the predicted
    variance (a conservative σ of the short-window mass is sd / yy).
    Weighing (row τ23), with q = 1/weight_var, e = √noise and s_k the random effects' amplitudes
    (estimation.LoadTerms.effects: held forces, then friction curves' misfit): a = Σ q y Δτ, b = Σ
    q y², u_k = Σ q s_k y, v_k = Σ q s_k Δτ, gram_kj = Σ q s_k s_j, r0 = Σ q y e, rk_k = Σ q s_k e,
    w0 = Σ (q y e)², w1_k = Σ (q y e)(q s_k e), w2_kj = Σ (q s_k e)(q s_j e) (the random part's
    squares, for the correlation within the block), gy = Σ q y g, gs_k = Σ q s_k g, hy = Σ q y h,
    hs_k = Σ q s_k h; slid_k: cylinder k slid in the block (its rest, if any, ended).
    """

    t0: float
    t1: float
    yd: Array
    yy: Array
    valid: bool
    sd: Array = field(default_factory=lambda: np.zeros(2))
    a: float = 0.0
    b: float = 0.0
    u: Array = field(default_factory=lambda: np.zeros(N_EFFECTS))
    v: Array = field(default_factory=lambda: np.zeros(N_EFFECTS))
    gram: Array = field(default_factory=lambda: np.zeros((N_EFFECTS, N_EFFECTS)))
    r0: float = 0.0
    rk: Array = field(default_factory=lambda: np.zeros(N_EFFECTS))
    w0: float = 0.0
    w1: Array = field(default_factory=lambda: np.zeros(N_EFFECTS))
    w2: Array = field(default_factory=lambda: np.zeros((N_EFFECTS, N_EFFECTS)))
    gy: Array | None = None
    gs: Array | None = None
    hy: Array = field(default_factory=lambda: np.zeros(2))
    hs: Array = field(default_factory=lambda: np.zeros((N_EFFECTS, 2)))
    slid: Array = field(default_factory=lambda: np.ones(3, dtype=bool))


BLOCKS_AT_ONCE = 2048
"""Blocks whose sums `blocks` forms at a time: its temporaries stay this size, whatever the
record's length."""


def blocks(t: Array, terms: LoadTerms) -> list[Block]:
    """Cut per-sample terms into whole blocks (a trailing part block is left for later)."""
    return [b for part in block_parts(t, terms) for b in part]


def block_parts(t: Array, terms: LoadTerms) -> Iterator[list[Block]]:
    """`blocks`, BLOCKS_AT_ONCE at a time (offline: a long record's blocks never all exist at
    once)."""
    n = (len(t) // BLOCK) * BLOCK
    step = BLOCKS_AT_ONCE * BLOCK
    for a in range(0, n, step):
        part = slice(a, min(n, a + step))
        yield _blocks(t[part], terms.take(part))


def _blocks(t: Array, terms: LoadTerms) -> list[Block]:
    """The blocks of whole blocks of samples: the sums of Block, each a reduction over the block's
    samples (the outer products' as one matrix product per block). Invalid samples count as zero
    (resting as 1); terms without random effects give their sums as zeros."""
    n = len(t)
    if n == 0:
        return []
    nb = n // BLOCK
    valid = terms.valid
    everywhere = bool(valid.all())

    def kept(x: Array, fill: float = 0.0) -> Array:
        """x at the valid samples, `fill` at the others; C-contiguous, as np.where makes it, so
        that the sums below run in the same order whichever it is."""
        if everywhere:
            return np.ascontiguousarray(x)
        return np.where(valid if x.ndim == 1 else valid[:, None], x, fill)

    def per_block(x: Array) -> Array:
        return x.reshape((nb, BLOCK) + x.shape[1:])

    d = per_block(kept(terms.dtau[:, 1:]))
    y = per_block(kept(terms.y[:, 1:]))
    yd = np.sum(d * y, axis=1)
    yy = np.sum(y * y, axis=1)
    sd = np.zeros_like(yd) if terms.var is None else np.sum(
        np.abs(y) * per_block(np.sqrt(kept(terms.var[:, 1:]))), axis=1)
    wv = terms.weight_var
    q = kept(1.0 / (np.ones(n) if wv is None else wv))
    e = np.sqrt(kept(terms.noise)) if terms.noise is not None else np.zeros(n)
    y23, d23 = y[:, :, 1].reshape(-1), d[:, :, 1].reshape(-1)
    qy = q * y23

    def total(x: Array) -> Array:
        sums: Array = per_block(x).sum(axis=1)
        return sums

    def outer(x: Array, z: Array) -> Array:
        """Σ x zᵀ per block: (nb, kx, kz)."""
        prod: Array = per_block(x).transpose(0, 2, 1) @ per_block(z)
        return prod

    a, b = total(qy * d23), total(qy * y23)
    qye = qy * e
    r0, w0 = total(qye), total(qye * qye)
    hp = None if terms.h is None else kept(terms.h)
    hy = np.zeros((nb, 2)) if hp is None else total(qy[:, None] * hp)
    if terms.effects is None:
        u, v, rk, w1 = (np.zeros((nb, N_EFFECTS)) for _ in range(4))
        gram, w2 = np.zeros((nb, N_EFFECTS, N_EFFECTS)), np.zeros((nb, N_EFFECTS, N_EFFECTS))
        hs = np.zeros((nb, N_EFFECTS, 2))
        qs = np.zeros((n, N_EFFECTS))
    else:
        sk = kept(terms.effects)
        qs = q[:, None] * sk
        u, v = total(qs * y23[:, None]), total(qs * d23[:, None])
        gram = outer(qs, sk)
        qse = qs * e[:, None]
        rk, w1, w2 = total(qse), total(qye[:, None] * qse), outer(qse, qse)
        hs = outer(qs, np.zeros((n, 2)) if hp is None else hp)
    if terms.g is None:
        gy = gs = None
    else:
        g = kept(terms.g)
        gy, gs = outer(qy[:, None], g)[:, 0, :], outer(qs, g)
    resting = np.zeros((n, 3)) if terms.resting is None else kept(terms.resting, 1.0)
    slid = per_block(resting).min(axis=1) < SLIDING
    tt = t.reshape(nb, BLOCK)
    allok: np.ndarray = np.all(valid.reshape(nb, BLOCK), axis=1)
    columns = (tt[:, 0].tolist(), tt[:, -1].tolist(), yd, yy, allok.tolist(), sd, a.tolist(),
               b.tolist(), u, v, gram, r0.tolist(), rk, w0.tolist(), w1, w2,
               [None] * nb if gy is None else gy, [None] * nb if gs is None else gs, hy, hs, slid)
    return [_block(values) for values in zip(*columns, strict=True)]


_BLOCK_FIELDS = tuple(f.name for f in fields(Block))


def _block(values: tuple[Any, ...]) -> Block:
    """Block(*values) without its frozen __init__ (one object.__setattr__ per field: most of the
    cost of cutting a long record into blocks)."""
    block = object.__new__(Block)
    block.__dict__.update(zip(_BLOCK_FIELDS, values, strict=True))
    return block


@dataclass(frozen=True)
class Weighing:
    """A least-squares mass over blocks and what its uncertainty needs."""

    mass_kg: float
    random_var: float
    sensitivity: Array | None
    load_moment: Array
    start: float
    end: float


def _effects(body: list[Block]) -> tuple[NDArray[np.int64], int]:
    """Per block, the index of each random effect (nb, N_EFFECTS): a cylinder's held force is a
    new one after every slide; its friction curve's misfit is one for the whole weighing. Numbered
    in the order they first appear, block by block."""
    nb = len(body)
    slid = np.array([b.slid for b in body], dtype=np.int64).reshape(nb, 3)
    rests = np.zeros((nb, N_EFFECTS), dtype=np.int64)
    rests[:, :3] = np.cumsum(slid, axis=0)
    key = (np.arange(N_EFFECTS) * (nb + 2))[None, :] + rests
    first, inverse = np.unique(key.reshape(-1), return_index=True, return_inverse=True)[1:]
    rank = np.empty(first.shape[0], dtype=np.int64)
    rank[np.argsort(first, kind='stable')] = np.arange(first.shape[0])
    ids: NDArray[np.int64] = rank[inverse].reshape(nb, N_EFFECTS)
    return ids, int(first.shape[0])


def _noise_var(body: list[Block], zs: Array, den: float, correlation_s: float) -> float:
    """Var(Σ c_i ε_i) of the independent noise ε (σ² = noise) with autocorrelation exp(−Δt / T), T
    half the correlation time: within a block from the sums and squares of c_i e_i, between blocks
    from their sums at the blocks' centres. zs (nb, N_EFFECTS): z at each block's effects."""
    r0 = np.array([blk.r0 for blk in body])
    w0 = np.array([blk.w0 for blk in body])
    rk, w1, w2 = (np.array([getattr(blk, f) for blk in body]) for f in ('rk', 'w1', 'w2'))
    sums = (r0 - np.sum(zs * rk, axis=1)) / den
    squares = (w0 - 2.0 * np.sum(zs * w1, axis=1)
               + np.einsum('bk,bkj,bj->b', zs, w2, zs)) / den ** 2
    if correlation_s <= 0.0:
        return float(np.sum(squares))
    scale = 0.5 * correlation_s
    n = BLOCK
    rho = np.exp(-((body[0].t1 - body[0].t0) / (n - 1)) / scale)
    lags = np.arange(1, n)
    pairs = n + 2.0 * np.sum((n - lags) * rho ** lags)
    c1 = (pairs - n) / (n * n - n)
    centre = np.array([0.5 * (blk.t0 + blk.t1) for blk in body])
    between = np.exp(-np.abs(centre[:, None] - centre[None, :]) / scale)
    np.fill_diagonal(between, 0.0)
    return float(np.sum(c1 * sums ** 2 + (1.0 - c1) * squares) + sums @ between @ sums)


def weigh(body: list[Block], unc: Uncertainty) -> Weighing | None:
    """The generalised least-squares mass over the blocks (module docstring), its random variance
    and its sensitivities to the parameters (G) and to the load point (H), per kg.

    The residual covariance is C = D + S Sᵀ: independent noise D (correlated as exp(−Δt / T), T
    half the correlation time, for the variance) and one random held-friction force per rest of
    each cylinder (columns of S). With Z = I + SᵀD⁻¹S, U = SᵀD⁻¹y and z = Z⁻¹U (Woodbury):
    M̂ = (yᵀD⁻¹Δτ − zᵀSᵀD⁻¹Δτ) / (yᵀD⁻¹y − zᵀU), i.e. M̂ = Σ c_i Δτ_i with c = D⁻¹(y − S z)/den.
    """
    ids, k = _effects(body)
    big_u, big_v, gram = np.zeros(k), np.zeros(k), np.zeros((k, k))
    a = sum(blk.a for blk in body)
    b = sum(blk.b for blk in body)
    flat = ids.reshape(-1)
    np.add.at(big_u, flat, np.array([blk.u for blk in body]).reshape(-1))
    np.add.at(big_v, flat, np.array([blk.v for blk in body]).reshape(-1))
    rows = np.repeat(ids, N_EFFECTS, axis=1).reshape(-1)
    cols = np.tile(ids, (1, N_EFFECTS)).reshape(-1)
    np.add.at(gram, (rows, cols), np.array([blk.gram for blk in body]).reshape(-1))
    z: np.ndarray = np.linalg.solve(np.eye(k) + gram, big_u) if k else np.zeros(0)
    den = b - float(big_u @ z)
    if den <= 0.0 or b <= 0.0:
        return None
    mass = (a - float(z @ big_v)) / den
    zs = z[ids]
    random_var = _noise_var(body, zs, den, unc.correlation_s)
    random_var += float(np.sum(((big_u - gram @ z) / den) ** 2))
    sensitivity = None
    gys = [blk.gy for blk in body if blk.gy is not None]
    gss = [blk.gs for blk in body if blk.gs is not None]
    if len(gys) == len(gss) == len(body):
        gy: Array = np.sum(gys, axis=0)
        gz = np.einsum('bk,bkp->p', zs, np.array(gss))
        sensitivity = (gy - gz) / den
    hy = np.sum([blk.hy for blk in body], axis=0)
    hz = np.einsum('bk,bkp->p', zs, np.array([blk.hs for blk in body])) if k else 0.0
    return Weighing(mass, random_var, sensitivity, (hy - hz) / den, body[0].t0, body[-1].t1)


def _systematic_var(sensitivity: Array | None, unc: Uncertainty) -> float:
    if sensitivity is None or unc.covariance is None:
        return 0.0
    return float(sensitivity @ unc.covariance @ sensitivity)


def lift_from(gross: Weighing, tare: Weighing | None, config: LiftConfig, unc: Uncertainty,
              flags: tuple[str, ...] = (), partial: bool = False) -> Lift:
    """The lift's net mass and 1σ from its gross weighing and, if any, its tare (module
    docstring)."""
    sens = gross.sensitivity
    random_var = gross.random_var
    tare_kg = 0.0 if tare is None else tare.mass_kg
    tared = False
    if tare is not None:
        tare_sigma = math.sqrt(tare.random_var + _systematic_var(tare.sensitivity, unc))
        tared = config.tare_sigmas <= 0.0 or tare.mass_kg > config.tare_sigmas * tare_sigma
    if tared and tare is not None:
        random_var += tare.random_var
        if sens is not None and tare.sensitivity is not None:
            sens = sens - tare.sensitivity
    elif tare is None and config.tare:
        flags = flags + ('no_tare',)
    load_var = ((gross.mass_kg * config.load_offset_sigma_m) ** 2
                * float(gross.load_moment @ gross.load_moment))
    systematic = math.sqrt(_systematic_var(sens, unc) + load_var)
    sigma_r = math.sqrt(random_var)
    return Lift(start=gross.start, end=gross.end,
                mass_kg=gross.mass_kg - (tare_kg if tared else 0.0), gross_kg=gross.mass_kg,
                tare_kg=tare_kg, sigma_kg=math.hypot(sigma_r, systematic), sigma_random_kg=sigma_r,
                sigma_systematic_kg=systematic, tared=tared, partial=partial, flags=flags)


@dataclass
class LiftDetector:
    """The streaming detector; `step(block)` returns a Lift when one completes (module
    docstring)."""

    config: LiftConfig = field(default_factory=LiftConfig)
    uncertainty: Uncertainty = field(default_factory=Uncertainty)
    phase: str = 'empty'
    mass_kg: float | None = None
    sigma_kg: float | None = None
    contact: bool = False
    _short: deque[Block] = field(default_factory=deque, repr=False)
    _lift: list[Block] = field(default_factory=list, repr=False)
    _lift_yd: float = field(default=0.0, repr=False)
    _lift_yy: float = field(default=0.0, repr=False)
    _above_since: float | None = field(default=None, repr=False)
    _pending: list[Block] = field(default_factory=list, repr=False)
    _armed_until: float = field(default=-math.inf, repr=False)
    _contact_at: float = field(default=-math.inf, repr=False)
    _topped_up: bool = field(default=False, repr=False)
    _rearmed: bool = field(default=False, repr=False)
    """Armed again by a lift too short to weigh while the bucket still read loaded
    (see _step_lift)."""
    _gross: Weighing | None = field(default=None, repr=False)
    _gross_flags: tuple[str, ...] = field(default=(), repr=False)
    _gross_partial: bool = field(default=False, repr=False)
    _partial: bool = field(default=False, repr=False)
    """A fault hit the dig or the start of the lift to come: it is flagged partial."""
    _remnant: bool = field(default=False, repr=False)
    """The lift was weighed at a fault; the bucket carries it on until its dump (then the tare)."""
    _carrying: bool = field(default=False, repr=False)
    """The bucket carries what is left of a lift a fault hit: no lift starts until it reads
    empty."""
    _fault_at: float | None = field(default=None, repr=False)
    drops: list[str] = field(default_factory=list, repr=False)
    """Why each lift hit by a fault was not weighed, since `take_drops` last emptied it."""
    _dumped_at: float = field(default=0.0, repr=False)
    _tare: list[Block] = field(default_factory=list, repr=False)

    def reset(self) -> None:
        """Forget everything (a fault or a gap): a lift in progress is dropped."""
        self.phase = 'empty'
        self.mass_kg = None
        self.sigma_kg = None
        self.contact = False
        self._short.clear()
        self._clear_lift()
        self._pending.clear()
        self._above_since = None
        self._armed_until = -math.inf
        self._rearmed = False
        self._contact_at = -math.inf
        self._gross = None
        self._tare.clear()
        self._partial = False
        self._remnant = False
        self._carrying = False
        self._fault_at = None

    @property
    def in_lift(self) -> bool:
        """A lift is in progress, not yet weighed: loaded, or digging again into a bucket that was
        (a top-up, or a fault the rows read as contact)."""
        return ((self.phase == 'loaded' and not self._remnant)
                or (self.phase == 'digging' and self._topped_up))

    def take_drops(self) -> list[str]:
        """The reasons of the lifts dropped since the last call."""
        drops, self.drops = self.drops, []
        return drops

    @property
    def state(self) -> str:
        """The phase (kept for callers that knew it as the state)."""
        return self.phase

    @property
    def awaiting_tare(self) -> bool:
        return self._gross is not None

    def _clear_lift(self) -> None:
        self._lift.clear()
        self._lift_yd = self._lift_yy = 0.0
        self._topped_up = False

    def step(self, block: Block) -> Lift | None:
        if not block.valid:
            return self._on_fault(block.t0)
        self._short.append(block)
        while len(self._short) > self.short_blocks:
            self._short.popleft()
        zero = np.zeros_like(block.yd)
        yd = sum((b.yd for b in self._short), zero)
        yy = sum((b.yy for b in self._short), zero)
        sd = sum((b.sd for b in self._short), zero)
        return self._advance(block, yd, yy, sd)

    @property
    def short_blocks(self) -> int:
        """Blocks in the short window."""
        return max(self.config.blocks_for(self.config.short_s), 1)

    def _advance(self, block: Block, yd: Array | Sequence[float], yy: Array | Sequence[float],
                 sd: Array | Sequence[float]) -> Lift | None:
        """`step` of a valid block, given the short window's sums of yd, yy and sd (the window:
        the block and the valid blocks before it since the last fault, `short_blocks` at most),
        as arrays or lists; worked in Python floats (the same IEEE operations as numpy's
        scalars, a tenth of their cost a block)."""
        cfg = self.config
        if self._fault_at is not None:
            if self.phase == 'digging':
                self._armed_until += block.t0 - self._fault_at
            self._fault_at = None
        yd34, yd23, yy34, yy23 = float(yd[0]), float(yd[1]), float(yy[0]), float(yy[1])
        m34 = yd34 / yy34 if yy34 > 0 else math.nan
        m23 = yd23 / yy23 if yy23 > 0 else math.nan
        s34 = float(sd[0]) / yy34 if yy34 > 0 else 0.0
        s23 = float(sd[1]) / yy23 if yy23 > 0 else 0.0
        allowed = max(cfg.contact_kg, cfg.contact_sigmas * math.hypot(s34, s23))
        self.contact = math.isfinite(m34) and math.isfinite(m23) and abs(m23 - m34) > allowed
        self.mass_kg = None if self.contact or not math.isfinite(m23) else m23
        self.sigma_kg = None if self.mass_kg is None else s23
        if self._carrying and self.mass_kg is not None and self.mass_kg < cfg.on_kg:
            self._carrying = False
        if self._remnant:
            return self._step_remnant(block)
        done = self._step_tare(block) if self._gross is not None else None
        if self.contact:
            if not self._carrying:
                self._on_contact(block)
            return done
        if self.phase == 'loaded':
            return self._step_lift(block) or done
        if self.phase != 'dumping':
            self._step_armed(block)
        return done

    def _on_fault(self, t: float) -> Lift | None:
        """Invalid input from `t`: the one rule for a lift a fault hits (module docstring)."""
        if self._fault_at is not None:
            return None
        done = None
        if self.in_lift:
            done = self.interrupt(t, reason=f'a fault at {t:.2f} s')
        elif self._remnant or self.phase == 'digging':
            self._short.clear()
            self.mass_kg = self.sigma_kg = None
            self.contact = False
            if not self._remnant:
                self._pending.clear()
                self._above_since = None
                self._partial = True
        else:
            done = self._finish(None) if self.awaiting_tare else None
            carrying = self._carrying
            self.reset()
            self._carrying = carrying
        self._fault_at = t
        return done

    def interrupt(self, t: float, reason: str = 'the input ended') -> Lift | None:
        """The lift in progress, interrupted at `t` (a fault, the input ending): weighed from its
        valid samples up to `fault_guard_s` before `t` and flagged partial if they meet the stated
        uncertainty (`partial_sigma_fraction` of its mass, `min_lift_s` long), else dropped (its
        reason in `drops`). Weighed, it waits for the bucket's dump and its tare as any lift
        (`finish_tare` ends that wait when the input ends); what the bucket carries after `t` is
        never weighed again: no lift starts until it has read empty and a dig follows."""
        cfg = self.config
        flags = ('top_up',) if self._topped_up else ()
        kept = [b for b in self._lift if b.t1 <= t - cfg.fault_guard_s]
        gross = self._close(kept, trim_end=False) if self.in_lift else None
        was = self.in_lift
        self.reset()
        if not was:
            return None
        self._carrying = True
        if gross is None:
            self.drops.append(f'{reason}: too few valid samples before it to weigh the lift')
            return None
        lift = lift_from(gross, None, replace(cfg, tare=False), self.uncertainty, flags, True)
        limit = cfg.partial_sigma_fraction * abs(lift.gross_kg)
        if lift.sigma_kg > limit:
            self.drops.append(f'{reason}: the lift weighed from its samples before it would be '
                              f'{lift.gross_kg:.0f} ± {lift.sigma_kg:.0f} kg, over the '
                              f'{limit:.0f} kg 1σ a partial lift may have')
            return None
        if not cfg.tare:
            return lift
        self.phase, self._remnant = 'loaded', True
        self._gross, self._gross_flags, self._gross_partial = gross, flags, True
        return None

    def _step_remnant(self, block: Block) -> Lift | None:
        """After a lift weighed at a fault: its dump starts the tare. A dig before the dump (a
        top-up) drops it: the load goes on with the next lift, which weighs all of it."""
        assert self._gross is not None
        if self.contact:
            self._drop_remnant('dug again before its dump: the load is weighed with the next lift')
            self._carrying = False
            self._on_contact(block)
            return None
        dump = self.config.dump_fraction * self._gross.mass_kg
        if self.mass_kg is not None and self.mass_kg < dump:
            self._remnant, self.phase = False, 'dumping'
            self._dumped_at = block.t1
            self._tare.clear()
        return None

    def _on_contact(self, block: Block) -> None:
        self._rearmed = False
        self._partial = False
        if self.phase == 'loaded':
            self._clear_lift()
            self._topped_up = True
        elif self.phase == 'empty':
            self._topped_up = False
        self.phase = 'digging'
        self._contact_at = block.t1
        self._armed_until = block.t1 + self.config.arm_s
        self._above_since = None
        self._pending.clear()

    def _step_armed(self, block: Block) -> None:
        """Empty or just dug: a lift starts when the mass stays above the threshold after a dig."""
        cfg = self.config
        armed = block.t0 <= self._armed_until
        heavy = self.mass_kg is not None and self.mass_kg > max(cfg.on_kg,
                                                                3.0 * (self.sigma_kg or 0.0))
        if not (armed and heavy):
            self._above_since = None
            self._pending.clear()
            if self._rearmed:
                self._armed_until, armed, self._rearmed = -math.inf, False, False
            if self.phase == 'digging' and not armed:
                self.phase = 'empty'
                self._topped_up = False
            return
        if self._above_since is None:
            self._above_since = block.t0
            self._pending.clear()
        self._pending.append(block)
        if block.t1 - self._above_since >= cfg.confirm_s:
            topped, partial = self._topped_up, self._partial
            self._clear_lift()
            self._topped_up, self._partial = topped, partial
            self.phase = 'loaded'
            self._lift = list(self._pending)
            weighed = [b for b in self._lift if self._past_contact(b)]
            self._lift_yd = sum((float(b.yd[1]) for b in weighed), 0.0)
            self._lift_yy = sum((float(b.yy[1]) for b in weighed), 0.0)
            self._pending.clear()

    def _past_contact(self, block: Block) -> bool:
        """Whether the block is `contact_guard_s` past the dig's last contact: the lift's running
        estimate, which the dump test compares with, counts only such blocks (those `_close`
        weighs), so that the tail of the dig, while its tip force fades, cannot pass for a load
        that the settled reading then seems to dump."""
        return block.t0 >= self._contact_at + self.config.contact_guard_s

    def _step_lift(self, block: Block) -> Lift | None:
        cfg = self.config
        self._lift.append(block)
        if self._past_contact(block):
            self._lift_yd += float(block.yd[1])
            self._lift_yy += float(block.yy[1])
        yd, yy = self._lift_yd, self._lift_yy
        current = yd / yy if yy > 0 else 0.0
        if self.mass_kg is not None and self.mass_kg >= cfg.dump_fraction * current:
            return None
        gross = self._close(self._lift)
        flags = ('top_up',) if self._topped_up else ()
        partial = self._partial
        self._clear_lift()
        self._above_since = None
        if gross is None:
            # too short to weigh: if the bucket still reads loaded, the reading settling after a
            # dig (its tip force fading) passed for a lift and its dump, and the dig keeps it armed
            loaded = self.mass_kg is not None and self.mass_kg > cfg.on_kg
            self._rearmed = loaded and block.t1 <= self._armed_until
            if not self._rearmed:
                self._armed_until = -math.inf
            self.phase = 'digging' if self._rearmed else 'empty'
            return None
        self._armed_until = -math.inf
        if not cfg.tare:
            self.phase = 'empty'
            return lift_from(gross, None, cfg, self.uncertainty, flags, partial)
        self.phase = 'dumping'
        self._gross, self._gross_flags, self._gross_partial = gross, flags, partial
        self._dumped_at = block.t1
        self._tare.clear()
        return None

    def _step_tare(self, block: Block) -> Lift | None:
        """After a dump: wait for the load to leave, then weigh the empty bucket (carry-back)."""
        cfg = self.config
        assert self._gross is not None
        if self.contact:
            return self.finish_tare(trim=True)
        if block.t0 - self._dumped_at < cfg.tare_wait_s:
            return None
        self._tare.append(block)
        if block.t1 - self._dumped_at < cfg.tare_max_s:
            return None
        return self._finish(weigh(self._tare, self.uncertainty))

    def _drop_remnant(self, why: str) -> None:
        self.drops.append(f'{why} (the lift weighed at a fault, {self._gross_mass():.0f} kg)')
        self._gross, self._remnant = None, False
        self._tare.clear()

    def _gross_mass(self) -> float:
        return 0.0 if self._gross is None else self._gross.mass_kg

    def finish_tare(self, trim: bool = False) -> Lift | None:
        """The lift awaiting its tare, with what was weighed of the tare so far (a dig began:
        `trim` leaves out the short window and guard before its contact was seen; or the input
        ended). None for a lift weighed at a fault whose dump was never seen: dropped, its reason
        in `drops` (nobody saw the load go to the truck)."""
        cfg = self.config
        if self._remnant:
            self._drop_remnant('the input ended before its dump')
            self.phase = 'empty'
            return None
        body = self._tare
        if trim:
            body = body[:max(len(body) - max(cfg.blocks_for(cfg.short_s), 1)
                             - cfg.blocks_for(cfg.guard_s), 0)]
        enough = bool(body) and body[-1].t1 - body[0].t0 >= cfg.tare_min_s
        return self._finish(weigh(body, self.uncertainty) if enough else None)

    def _finish(self, tare: Weighing | None) -> Lift:
        assert self._gross is not None
        lift = lift_from(self._gross, tare, self.config, self.uncertainty, self._gross_flags,
                         self._gross_partial)
        self._gross = None
        self._remnant = False
        self._tare.clear()
        if self.phase in ('dumping', 'loaded'):
            self.phase = 'empty'
        return lift

    def _close(self, lift: list[Block], trim_end: bool = True) -> Weighing | None:
        """Weigh the lift's blocks, leaving out the unsettled end of the dig and, `trim_end`, the
        dump."""
        cfg = self.config
        n_short = max(cfg.blocks_for(cfg.short_s), 1)
        end = len(lift) - (n_short + cfg.blocks_for(cfg.guard_s) if trim_end else 0)
        body = lift[cfg.blocks_for(cfg.start_guard_s):max(end, 0)]
        body = [b for b in body if self._past_contact(b)]
        if len(body) < n_short:
            return None
        yd = np.cumsum([0.0] + [b.yd[1] for b in body])
        yy = np.cumsum([0.0] + [b.yy[1] for b in body])
        short = (yd[n_short:] - yd[:-n_short]) / np.maximum(yy[n_short:] - yy[:-n_short], 1e-12)
        # not np.median: its first call imports numpy.ma, 11 ms on the estimator's thread
        ref = statistics.median(short.tolist()) if np.isfinite(short).all() else math.nan
        settled = np.flatnonzero(np.abs(short - ref) <= max(cfg.settle_fraction
                                                            * abs(ref), cfg.settle_kg))
        if settled.size == 0:
            return None
        body = body[settled[0]:settled[-1] + n_short]
        if body[-1].t1 - body[0].t0 < cfg.min_lift_s:
            return None
        return weigh(body, self.uncertainty)


def detect_lifts(t: Array, terms: LoadTerms, config: LiftConfig = LiftConfig(),
                 uncertainty: Uncertainty = Uncertainty()) -> list[Lift]:
    """Offline: run the detector over a whole record."""
    return detect_in_parts(block_parts(t, terms), config, uncertainty)


def detect_in_blocks(body: list[Block], config: LiftConfig = LiftConfig(),
                     uncertainty: Uncertainty = Uncertainty()) -> list[Lift]:
    """Offline: the lifts LiftDetector.step finds in the blocks one by one (and its tare at the
    end), the short window's sums formed for all blocks at once (window_sums)."""
    return detect_in_parts([body], config, uncertainty)


def detect_in_parts(parts: Iterable[list[Block]], config: LiftConfig = LiftConfig(),
                    uncertainty: Uncertainty = Uncertainty()) -> list[Lift]:
    """detect_in_blocks over consecutive lists of blocks: each list's window sums are formed with
    the blocks before it that its first windows reach."""
    det = LiftDetector(config, uncertainty)
    out = []
    before: list[Block] = []
    reach = det.short_blocks - 1
    for part in parts:
        body = before + part
        yd, yy, sd = (x.tolist() for x in window_sums(body, det.short_blocks))
        for k in range(len(before), len(body)):
            b = body[k]
            lift = det._advance(b, yd[k], yy[k], sd[k]) if b.valid else det.step(b)
            if lift is not None:
                out.append(lift)
        before = body[len(body) - reach:] if reach else []
    last = det.finish_tare() if det.awaiting_tare else None
    return out if last is None else [*out, last]


def window_sums(body: list[Block], length: int) -> tuple[Array, Array, Array]:
    """The short-window sums of yd, yy and sd (nb, 2) that LiftDetector.step forms at each valid
    block, for all blocks at once and added in the same order (so to the bit): a fault (an invalid
    block) empties the window."""
    nb = len(body)
    if nb == 0:
        empty = np.zeros((0, 2))
        return empty, empty, empty
    x = np.stack([np.array([b.yd for b in body]), np.array([b.yy for b in body]),
                  np.array([b.sd for b in body])], axis=1).reshape(nb, 3, -1)
    valid = np.array([b.valid for b in body], dtype=bool)
    index = np.arange(nb)
    run_start = np.maximum.accumulate(np.where(valid, -1, index)) + 1
    first = np.maximum(index - length + 1, run_start)
    acc = np.zeros_like(x)
    for j in range(length):
        at = first + j
        take = at <= index
        acc[take] += x[at[take]]
    return acc[:, 0], acc[:, 1], acc[:, 2]


@dataclass
class Truck:
    """The lifts loaded onto the current truck, against its target."""

    target_kg: float = 0.0
    lifts: list[Lift] = field(default_factory=list)

    @property
    def total_kg(self) -> float:
        return float(sum(lift.mass_kg for lift in self.lifts))

    @property
    def sigma_kg(self) -> float:
        """1σ of the total: random parts independent, systematic parts (the model's) fully
        correlated."""
        random = sum(lift.sigma_random_kg ** 2 for lift in self.lifts)
        systematic = sum(lift.sigma_systematic_kg for lift in self.lifts)
        return math.sqrt(random + systematic * systematic)

    @property
    def remaining_kg(self) -> float:
        return self.target_kg - self.total_kg

    @property
    def overloaded(self) -> bool:
        return self.target_kg > 0 and self.total_kg > self.target_kg

    def add(self, lift: Lift) -> None:
        self.lifts.append(lift)

    def reset(self) -> None:
        self.lifts.clear()
