"""Scenario scripts: what the operator does, as smooth joint, slew, load and contact profiles.

- static: rest poses of 2–4 s joined by minimum-jerk moves; base poses spread
  over the working range (Latin hypercube), each visited twice, once after a
  pose offset one way and once after one offset the other way, so every
  joint reaches it from above and from below. No contact, constant load.
- dynamic: every joint (and the slew) wanders on its own through random
  targets at 5–30 deg/s peak (slew 10–30 deg/s), passing through via points
  without stopping or pausing briefly. No contact, constant load.
- cycles: dig (contact force at the bucket tip, load filling in), lift and
  swing loaded (slew up to 40 deg/s, or `Style.swing_rate`), dump (load leaves
  over 1–1.5 s, all of it or all but `Style.carry_back`), swing back empty;
  each bucketful ±25 % around the nominal payload. Operators (`Style.operator`):
  `steady` lifts, then swings; `topup` lifts a little, digs again and then
  swings; `swing_lift` swings while still lifting out of the dig; `mixed`
  draws one of the three per cycle.
- swing: the empty-bucket calibration swings: the arm held still at one reach
  (a fraction of the working range, `Style.reach`) while the cabin swings
  ±60–100° at up to 40–60 deg/s, then, with the cabin stopped, re-posed a
  little (±6 % of each joint's range) before the next swing.

`Style.slew` False keeps the cabin still in the static and dynamic scenarios:
the paper's identification procedure, which never swings.

Joint angles stay inside `working_range`: the machine's limits less a margin,
where every cylinder's lever ∂ℓ/∂θ keeps a good fraction of its best value (so
no trajectory drives a Jacobian through zero) and the four-bar is far from
its dead points.
"""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, TypeVar

import numpy as np
from numpy.typing import NDArray

from excavator_payload.cylinders import length_jacobians
from excavator_payload.kinematics import drocker_dbucket
from excavator_payload.simulation.trajectories import KnotBuilder, Profile, min_jerk_duration

if TYPE_CHECKING:
    from excavator_payload.machine import Machine

Array = NDArray[np.float64]
SCENARIOS = ('static', 'dynamic', 'cycles', 'swing')
DEFAULT_DURATION = {'static': 120.0, 'dynamic': 60.0, 'cycles': 110.0, 'swing': 40.0}
DEG = np.pi / 180.0
OPERATORS = ('steady', 'topup', 'swing_lift', 'mixed')

_T = TypeVar('_T')


def _three(items: Iterable[_T]) -> tuple[_T, _T, _T]:
    """Exactly three items (one per joint) as a tuple; ValueError for any other count."""
    a, b, c = items
    return a, b, c


@dataclass(frozen=True)
class Style:
    """How the operator runs a scenario (see the module docstring); angles in rad, rates in rad/s.

    slew: the cabin swings in static and dynamic bags; swing_rate: peak slew rate of the
    cycles' swings (None: 32–40 deg/s); operator: one of OPERATORS; carry_back: fraction
    of each bucketful left in the bucket by the dump; reach: the swing scenario's arm
    reach, 0 (tucked) … 1 (stretched); dig_scale: multiplies the dig force (15–35 kN).
    """

    slew: bool = True
    swing_rate: float | None = None
    operator: str = 'steady'
    carry_back: float = 0.0
    reach: float = 0.5
    dig_scale: float = 1.0

    def __post_init__(self) -> None:
        if self.operator not in OPERATORS:
            raise ValueError(f'operator: one of {", ".join(OPERATORS)}, got {self.operator!r}')
        if not 0.0 <= self.carry_back < 0.5:
            raise ValueError(f'carry_back: a fraction in [0, 0.5), got {self.carry_back!r}')
        if not 0.0 <= self.reach <= 1.0:
            raise ValueError(f'reach: a fraction in [0, 1], got {self.reach!r}')
        if self.swing_rate is not None and not 5 * DEG <= self.swing_rate <= 90 * DEG:
            raise ValueError(f'swing_rate: 5..90 deg/s, got '
                             f'{np.rad2deg(self.swing_rate):.1f} deg/s')


@dataclass(frozen=True)
class Rest:
    """A rest pose: from start to end [s], joint angles [rad], approach direction per joint (±1, 0
    unknown)."""

    start: float
    end: float
    theta: tuple[float, float, float]
    approach: tuple[int, int, int]


@dataclass(frozen=True)
class Lift:
    """One bucketful: from the bucket leaving the dig to the start of the dump [s], the mass it
    delivers to the truck [kg] and what the bucket carried (the delivered mass plus carry-back)."""

    start: float
    end: float
    mass_kg: float
    gross_kg: float
    operator: str = 'steady'


@dataclass(frozen=True)
class Script:
    """Everything the machine does, as profiles of time relative to the bag start [s]."""

    scenario: str
    duration: float
    joints: tuple[Profile, Profile, Profile]
    slew: Profile
    payload: Profile
    dig_force: Profile
    rests: list[Rest] = field(default_factory=list)
    lifts: list[Lift] = field(default_factory=list)

    def joint_motion(self, t: Array) -> tuple[Array, Array, Array]:
        """θ, θ̇, θ̈ (N,3) at times t."""
        parts = [p(t) for p in self.joints]
        return _three(np.stack([p[k] for p in parts], axis=1) for k in range(3))


def working_range(machine: Machine, margin: float = 4.0 * DEG,
                  lever_fraction: float = 0.2) -> Array:
    """(3,2) joint ranges [rad] the simulator may use (see module docstring)."""
    limits = np.array([machine.limits.boom, machine.limits.stick, machine.limits.bucket], float)
    out = np.empty((3, 2))
    mid = limits.mean(axis=1)
    for j in range(3):
        grid = np.linspace(limits[j, 0], limits[j, 1], 721)
        theta = np.tile(mid, (grid.size, 1))
        theta[:, j] = grid
        lever = length_jacobians(machine, theta)[:, j]
        ok = np.isfinite(lever)
        best = np.nanmax(np.abs(np.where(ok, lever, np.nan)))
        sign = np.sign(np.nanmedian(lever))
        ok &= (np.sign(lever) == sign) & (np.abs(lever) >= lever_fraction * best)
        if j == 2 and machine.linkage is not None:
            ratio = np.abs(drocker_dbucket(machine.linkage, machine.a3, grid))
            ok &= np.isfinite(ratio) & (ratio > 0.45) & (ratio < 4.0)
        if not ok.any():
            raise ValueError(f'no usable range for joint {j + 2}: cylinder lever '
                             f'vanishes everywhere')
        edges = np.flatnonzero(np.diff(np.concatenate(([0], ok.astype(int), [0]))))
        starts, ends = edges[0::2], edges[1::2] - 1
        k = int(np.argmax(grid[ends] - grid[starts]))
        lo, hi = grid[starts[k]] + margin, grid[ends[k]] - margin
        if hi - lo < 10 * DEG:
            raise ValueError(f'joint {j + 2}: usable range under 10 deg')
        out[j] = lo, hi
    return out


def _constant(value: float) -> Profile:
    return Profile.from_knots([0.0], [value])


def _finish(pens: list[KnotBuilder], duration: float) -> None:
    for pen in pens:
        pen.hold_until(duration)


# --- static -----------------------------------------------------------------------

def _nearest_neighbour_order(points: Array, start: Array) -> Array:
    """The points in a greedy nearest-neighbour tour from start (short moves between poses)."""
    left = list(range(len(points)))
    order = []
    here = start
    while left:
        k = min(left, key=lambda i: float(np.max(np.abs(points[i] - here))))
        order.append(k)
        left.remove(k)
        here = points[k]
    return points[order]


def static_script(machine: Machine, payload: float, duration: float, rng: np.random.Generator,
                  style: Style = Style()) -> Script:
    work = working_range(machine)
    lo, hi = work[:, 0], work[:, 1]
    pens = [KnotBuilder(float(m)) for m in work.mean(axis=1)]
    slew = KnotBuilder(0.0)
    rests: list[Rest] = []
    first = rng.uniform(2.0, 3.0)
    for p in pens:
        p.hold(first)
    slew.hold(first)
    rests.append(Rest(0.0, first, _three(float(p.value) for p in pens), (0, 0, 0)))
    step_max = 12.0 * DEG
    n_base = max(1, int(np.ceil((duration - first) / 15.0)))
    strata = np.stack([rng.permutation(n_base) for _ in range(3)], axis=1)
    span = hi - lo - 2 * step_max
    bases = lo + step_max + (strata + rng.uniform(0.1, 0.9, (n_base, 3))) / n_base * span
    bases = _nearest_neighbour_order(bases, np.array([p.value for p in pens]))
    done = False
    for base in bases:
        sign = rng.choice([-1.0, 1.0], 3)
        step_a = rng.uniform(5.0, 12.0, 3) * DEG
        step_b = rng.uniform(5.0, 12.0, 3) * DEG
        sequence = [base + sign * step_a, base, base - sign * step_b, base]
        for i, target in enumerate(sequence):
            current = np.array([p.value for p in pens])
            peak = rng.uniform(20.0, 28.0) if i == 0 else rng.uniform(12.0, 22.0)
            move = min_jerk_duration(np.max(np.abs(target - current)), peak * DEG, 1.2)
            slew_target = rng.uniform(-45.0, 45.0) * DEG if i == 0 else slew.value
            if not style.slew:
                slew_target = 0.0
            move = max(move, min_jerk_duration(slew_target - slew.value, 28.0 * DEG, 1.2))
            rest = rng.uniform(2.0, 3.5)
            if pens[0].end + move + rest > duration - 0.5:
                done = True
                break
            for p, q in zip(pens, target, strict=True):
                p.move(float(q), move)
            slew.move(slew_target, move)
            start = pens[0].end
            for p in pens:
                p.hold(rest)
            slew.hold(rest)
            rests.append(Rest(start, start + rest, _three(float(q) for q in target),
                              _three(int(s) for s in np.sign(target - current))))
        if done:
            break
    _finish(pens + [slew], duration)
    return Script('static', duration, _three(p.profile() for p in pens), slew.profile(),
                  _constant(payload), _constant(0.0), rests, [])


# --- dynamic ----------------------------------------------------------------------

def _wander(start: float, t0: float, end: float, lo: float, hi: float, rng: np.random.Generator,
            peak: tuple[float, float], pause_prob: float, pause: tuple[float, float],
            min_step: float, max_rate: float) -> Profile:
    """Random via-point motion of one coordinate between lo and hi from t0 until `end`, then rest.

    A via point keeps the mean of its neighbouring slopes where the motion goes on in
    the same direction without a pause (0 otherwise); any via point whose segment
    would leave [lo, hi] or exceed max_rate is made a stop instead.
    """
    moves: list[tuple[float, float, float]] = []
    t, q = t0, start
    while True:
        for _ in range(50):
            target = rng.uniform(lo, hi)
            if abs(target - q) >= min_step:
                break
        seconds = float(np.clip(1.875 * abs(target - q) / rng.uniform(*peak), 0.8, 12.0))
        hold = rng.uniform(*pause) if rng.uniform() < pause_prob else 0.0
        if t + seconds > end:
            break
        moves.append((seconds, target, hold))
        t += seconds + hold
        q = target
    values = np.array([start] + [m[1] for m in moves])
    slopes = np.diff(values) / np.array([m[0] for m in moves] or [1.0])[:len(values) - 1]
    velocity = np.zeros(len(moves))
    for i in range(len(moves) - 1):
        if moves[i][2] == 0.0 and np.sign(slopes[i]) == np.sign(slopes[i + 1]):
            velocity[i] = 0.5 * (slopes[i] + slopes[i + 1])
    arrivals = t0 + np.cumsum([m[0] + m[2] for m in moves]) - np.array([m[2] for m in moves]) \
        if moves else np.zeros(0)
    for _ in range(len(moves) + 2):
        pen = KnotBuilder(start, t0)
        for (seconds, target, hold), v in zip(moves, velocity, strict=True):
            pen.move(target, seconds, float(v))
            pen.hold(hold)
        profile = pen.profile()
        grid = np.arange(t0, profile.t[-1], 0.005)
        q_, v_, _ = profile(grid)
        bad = (q_ < lo - 1e-9) | (q_ > hi + 1e-9) | (np.abs(v_) > max_rate)
        if not bad.any():
            return profile
        i = int(np.searchsorted(arrivals, grid[np.argmax(bad)]))
        velocity[max(i - 1, 0):i + 1] = 0.0
    raise RuntimeError('could not build a trajectory inside the joint range')


def dynamic_script(machine: Machine, payload: float, duration: float, rng: np.random.Generator,
                   style: Style = Style()) -> Script:
    work = working_range(machine)
    start = work.mean(axis=1)
    t0 = rng.uniform(1.5, 2.5)
    end = duration - rng.uniform(1.5, 2.5)
    joints = []
    for j in range(3):
        profile = _wander(float(start[j]), t0, end, work[j, 0], work[j, 1], rng,
                          (6.0 * DEG, 28.0 * DEG), 0.2, (0.3, 1.0), 15.0 * DEG, 30.0 * DEG)
        joints.append(profile)
    slew = _wander(0.0, t0, end, -60.0 * DEG, 60.0 * DEG, rng, (10.0 * DEG, 28.0 * DEG),
                   0.5, (1.0, 4.0), 20.0 * DEG, 30.0 * DEG)
    if not style.slew:
        slew = _constant(0.0)
    rests = [Rest(0.0, t0, _three(float(s) for s in start), (0, 0, 0))]
    return Script('dynamic', duration, _three(joints), slew, _constant(payload),
                  _constant(0.0), rests, [])


# --- cycles -----------------------------------------------------------------------

# Poses as fractions of each joint's working range [boom, stick, bucket].
_DIG_START = np.array([0.22, 0.78, 0.60])
_DIG_END = np.array([0.28, 0.30, 0.12])
_CARRY = np.array([0.80, 0.45, 0.10])
_DUMP = np.array([0.80, 0.80, 0.65])
_APPROACH = np.array([0.45, 0.75, 0.65])
_PEAK_RATE = np.array([30.0, 40.0, 60.0]) * DEG


def cycles_script(machine: Machine, payload: float, duration: float, rng: np.random.Generator,
                  style: Style = Style()) -> Script:
    work = working_range(machine)
    lo, span = work[:, 0], work[:, 1] - work[:, 0]

    def pose(fraction: Array) -> Array:
        return lo + np.clip(fraction + rng.uniform(-0.05, 0.05, 3), 0.0, 1.0) * span

    def swing_peak(draw_deg: float, top_deg: float) -> float:
        """The drawn peak slew rate, or the style's rate scaled by the same draw."""
        if style.swing_rate is None:
            return draw_deg * DEG
        return style.swing_rate * draw_deg / top_deg

    pens = [KnotBuilder(float(q)) for q in pose(_APPROACH)]
    slew = KnotBuilder(0.0)
    mass = KnotBuilder(0.0)
    force = KnotBuilder(0.0)
    lead = rng.uniform(1.5, 2.5)
    for pen in pens + [slew, mass, force]:
        pen.hold(lead)
    lifts: list[Lift] = []
    rests = [Rest(0.0, lead, _three(float(p.value) for p in pens), (0, 0, 0))]

    def joints_to(target: Array, seconds: float) -> float:
        """Move all joints together, slower than asked where a joint would pass its peak rate."""
        current = np.array([pen.value for pen in pens])
        seconds = max(seconds, float(np.max(1.875 * np.abs(target - current) / _PEAK_RATE)))
        for pen, q in zip(pens, target, strict=True):
            pen.move(float(q), seconds)
        return seconds

    def hold_all(pens_: list[KnotBuilder], until: float) -> None:
        for pen in pens_:
            pen.hold_until(until)

    def dig(seconds: float, fill_to: float) -> None:
        """Stick in, bucket curls, a contact force at the tip, the load filling in."""
        peak = rng.uniform(15e3, 35e3) * style.dig_scale
        joints_to(pose(_DIG_END), seconds)
        slew.hold(seconds)
        mass.move(fill_to, seconds)
        force.move(peak, 0.25 * seconds)
        force.move(peak, 0.55 * seconds)
        force.move(0.0, 0.20 * seconds)

    cycle_length = 19.0
    while pens[0].end + cycle_length < duration - 1.0:
        dig_slew = rng.uniform(-10.0, 10.0) * DEG
        dump_slew = rng.uniform(75.0, 105.0) * DEG
        bucketful = payload * rng.uniform(0.75, 1.25)
        operator = style.operator
        if operator == 'mixed':
            operator = str(rng.choice(OPERATORS[:-1]))
        # lower into the dig (slew back finishing)
        lower = rng.uniform(1.5, 2.0)
        joints_to(pose(_DIG_START), lower)
        if abs(dig_slew - slew.value) > 1e-9:
            slew.move(dig_slew, max(lower, min_jerk_duration(dig_slew - slew.value, 20.0 * DEG)))
        t = max(pens[0].end, slew.end)
        hold_all(pens + [slew, mass, force], t)
        if operator == 'topup':
            # a first, short dig; lift a little; lower and dig the rest in
            carried = mass.value
            dig(rng.uniform(2.0, 2.5), carried + rng.uniform(0.55, 0.75) * (bucketful - carried))
            partway = 0.5 * (_DIG_END + _CARRY)
            joints_to(pose(partway), rng.uniform(1.2, 1.6))
            slew.hold_until(pens[0].end)
            hold_all(pens + [slew, mass, force], pens[0].end + rng.uniform(0.3, 0.8))
            joints_to(pose(_DIG_START), rng.uniform(1.2, 1.6))
            hold_all(pens + [slew, mass, force], pens[0].end)
            dig(rng.uniform(1.8, 2.4), bucketful)
        else:
            dig(rng.uniform(3.0, 4.0), bucketful)
        t_leave = pens[0].end
        # lift and swing loaded
        lift = rng.uniform(2.5, 3.2)
        joints_to(pose(_CARRY), lift)
        swing = min_jerk_duration(dump_slew - slew.value,
                                  swing_peak(rng.uniform(32.0, 40.0), 40.0), 2.0)
        if operator != 'swing_lift':
            slew.hold(0.4)
        slew.move(dump_slew, swing)
        t_dump = max(pens[0].end, slew.end) + rng.uniform(0.3, 0.8)
        hold_all(pens + [slew, mass, force], t_dump)
        # dump: bucket opens, stick out, the load slides out once the bucket has opened a little
        opening = joints_to(pose(_DUMP), 2.0)
        release = rng.uniform(1.0, 1.5)
        mass.hold(0.3 * opening)
        left = style.carry_back * bucketful
        mass.move(left, release)
        lifts.append(Lift(t_leave, t_dump, bucketful - left, bucketful, operator))
        hold_all(pens + [slew, mass, force], max(pens[0].end, mass.end) + rng.uniform(0.2, 0.5))
        # swing back empty, boom down toward the next dig
        back = rng.uniform(3.0, 4.0)
        joints_to(pose(_APPROACH), back)
        slew.move(0.0, max(back,
                           min_jerk_duration(slew.value,
                                             swing_peak(rng.uniform(30.0, 38.0), 40.0))))
        hold_all(pens + [slew, mass, force], max(pens[0].end, slew.end))
    t_end = pens[0].end
    _finish(pens + [slew, mass, force], duration)
    rests.append(Rest(t_end, duration, _three(float(p.value) for p in pens), (0, 0, 0)))
    return Script('cycles', duration, _three(p.profile() for p in pens), slew.profile(),
                  mass.profile(), force.profile(), rests, lifts)


# --- swing ------------------------------------------------------------------------

_REACH_TUCKED = np.array([0.60, 0.12, 0.30])
_REACH_STRETCHED = np.array([0.45, 0.85, 0.40])


def swing_script(machine: Machine, payload: float, duration: float, rng: np.random.Generator,
                 style: Style = Style()) -> Script:
    """Empty-bucket swings at one reach: the slew terms' calibration (see the module docstring)."""
    work = working_range(machine)
    lo, span = work[:, 0], work[:, 1] - work[:, 0]
    centre = _REACH_TUCKED + style.reach * (_REACH_STRETCHED - _REACH_TUCKED)

    def pose() -> Array:
        q: Array = lo + np.clip(centre + rng.uniform(-0.06, 0.06, 3), 0.0, 1.0) * span
        return q

    pens = [KnotBuilder(float(q)) for q in pose()]
    slew = KnotBuilder(0.0)
    lead = rng.uniform(1.5, 2.5)
    for pen in pens + [slew]:
        pen.hold(lead)
    rests = [Rest(0.0, lead, _three(float(p.value) for p in pens), (0, 0, 0))]
    side = float(rng.choice([-1.0, 1.0]))
    while True:
        target = side * rng.uniform(60.0, 100.0) * DEG
        peak = (rng.uniform(40.0, 60.0) * DEG if style.swing_rate is None else style.swing_rate
                * rng.uniform(0.8, 1.0))
        seconds = min_jerk_duration(target - slew.value, peak, 1.5)
        goal = pose()
        current = np.array([pen.value for pen in pens])
        repose = max(rng.uniform(0.8, 1.5),
                     float(np.max(1.875 * np.abs(goal - current) / _PEAK_RATE)))
        if slew.end + seconds + repose + 0.5 > duration - 1.0:
            break
        slew.move(target, seconds)
        for pen in pens:
            pen.hold_until(slew.end)
        # the cabin stops; the arm takes its next pose; then the next swing
        for pen, q in zip(pens, goal, strict=True):
            pen.move(float(q), repose)
        slew.hold_until(pens[0].end + 0.5)
        for pen in pens:
            pen.hold_until(slew.end)
        side = -side
    _finish(pens + [slew], duration)
    return Script('swing', duration, _three(p.profile() for p in pens), slew.profile(),
                  _constant(payload), _constant(0.0), rests, [])


BUILDERS = {'static': static_script, 'dynamic': dynamic_script, 'cycles': cycles_script,
            'swing': swing_script}


def build(scenario: str, machine: Machine, payload: float, duration: float | None,
          rng: np.random.Generator, style: Style = Style()) -> Script:
    if scenario not in BUILDERS:
        raise ValueError(f'unknown scenario {scenario!r}; choose one of {", ".join(SCENARIOS)}')
    length = DEFAULT_DURATION[scenario] if duration is None else duration
    return BUILDERS[scenario](machine, payload, length, rng, style)
