"""Checks of the nodes' inputs beyond decoding, and the faults they report on /diagnostics.

A weigher on a machine meets loose connectors, dead or frozen sensors, clock
jumps and replays in a loop. What the nodes check, per message:

- pressures: six finite values whose scaled value (× `pressure_scale`) lies in
  [`samples.PRESSURE_MIN_PA`, `samples.PRESSURE_MAX_PA`] (below vacuum or far
  above any relief valve is a broken sensor or a wrong `pressure_scale`);
  reasons 'negative', 'absurd';
- IMUs: a unit quaternion (|‖q‖ − 1| ≤ `UNIT_TOLERANCE`, 'non_unit_quaternion';
  a zero one is 'zero_quaternion' already when decoded); header stamps that
  move forward per IMU: an equal stamp is a 'duplicate_stamp', an older one
  'out_of_order', both skipped; a jump back by more than `TIME_JUMP_S` (a
  sensor restarted, a bag played in a loop) is 'stamp_jump_back': that one
  message is skipped and the IMU's stamps start afresh from it;
- frozen sensors: a stream repeating exactly the same values for
  `frozen_timeout_s` of receive time is 'frozen' from then on, until a value
  changes (real sensors always carry noise in their last bits);
- a stuck pressure channel: one of the six repeating exactly its value for
  `frozen_timeout_s` while another channel changed in that time (a transducer
  fails alone; at rest with every channel quantised to the same values nothing
  is stuck) is 'stuck_<channel>' (e.g. 'stuck_boom_cap') until it changes;
- a stuck IMU channel: its angular rates ω (a gyro fails alone) or its
  orientation q held exactly for `frozen_timeout_s` while another of its values
  changed is 'stuck_rates' or 'stuck_orientation' until it changes (a held
  specific force alone is not a fault: the weigher does not use it);
- receive times (pressures): an equal one is 'duplicate_time' (skipped); an
  earlier one (sim time jumping back: a bag looped) is a fault event, not a
  bad message: the nodes drop what they hold of the old timeline.

Skipped messages leave holes; a hole shorter than the derivative filter's gap
tolerance is harmless, a longer one (or a held IMU sample older than
`max_imu_age_s`) makes the samples invalid downstream, so no mass or lift is
published from them. `Faults` counts fault events by kind and detail and
turns them into /diagnostics key/values and a WARN while new.
"""
from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field

from excavator_payload.nodes.conversions import BadMessage, ImuSample
from excavator_payload.nodes.diagnostics import OK, WARN, Extra
from excavator_payload.samples import PRESSURE_MAX_PA, PRESSURE_MIN_PA, pressure_ok

UNIT_TOLERANCE = 0.01
"""Largest |‖q‖ − 1| of an orientation accepted as a unit quaternion."""
TIME_JUMP_S = 1.0
"""A header stamp this much older than the IMU's latest is a restart of its clock, not a late
message."""


def pressure_reason(values: Sequence[float], scale: float) -> str | None:
    """None if the pressure message is usable, else why: 'length', 'nonfinite', 'negative',
    'absurd'."""
    reason = pressure_ok(values)
    if reason is not None:
        return reason
    if min(values) * scale < PRESSURE_MIN_PA:
        return 'negative'
    if max(values) * scale > PRESSURE_MAX_PA:
        return 'absurd'
    return None


@dataclass
class StuckChannels:
    """Which channels of a multi-channel stream have held exactly their value for `timeout_s`
    while another one changed, and whether all of them have (the stream frozen) (0: never).

    A channel is a number or a vector (e.g. an IMU's ω), held while every component is."""

    timeout_s: float
    _last: tuple[object, ...] | None = None
    _since: list[float] = field(default_factory=list)
    _earliest: float = 0.0
    """min(_since)."""

    def stuck(self, values: Sequence[object], t: float) -> list[int]:
        """Feed one message (its channels' values, receive time t [s]); the indices of the stuck
        channels."""
        now = tuple(values)
        last, since = self._last, self._since
        self._last = now
        if last is None or len(now) != len(last) or t < self._earliest:
            self._since, self._earliest = [t] * len(now), t
            return []
        held = False
        for k, v in enumerate(now):
            if v != last[k]:
                since[k] = t
            else:
                held = True
        if not held:  # every channel changed: nothing is stuck (the common case, made cheap)
            self._earliest = t
            return []
        self._earliest = min(since)
        if self.timeout_s <= 0:
            return []
        latest = max(since)
        return [k for k, s in enumerate(since) if t - s >= self.timeout_s and latest > s]

    def all_held(self, t: float) -> bool:
        """Every channel has held its value for `timeout_s` up to t (call after `stuck`)."""
        return self.timeout_s > 0 and bool(self._since) and t - max(self._since) >= self.timeout_s

    def reset(self) -> None:
        self._last, self._since, self._earliest = None, [], 0.0


IMU_CHANNELS = ('orientation', 'rates', 'specific_force')
"""The values of an IMU message as channels of its stuck check: q (xyzw), ω [rad/s], f [m/s²]."""
IMU_STUCK_FAULTS = ('orientation', 'rates')
"""The IMU channels whose being stuck alone is a fault."""


@dataclass
class ImuGuard:
    """Per-IMU checks beyond decoding (see the module docstring); `check` raises BadMessage."""

    frozen_timeout_s: float
    last_stamp: float | None = None
    stuck: StuckChannels = field(init=False)
    """Per channel (`IMU_CHANNELS`) and for the whole message: how long the values have held."""
    stuck_now: tuple[str, ...] = ()
    """The channels (of `IMU_STUCK_FAULTS`) found stuck by the latest message checked this far."""

    def __post_init__(self) -> None:
        self.stuck = StuckChannels(self.frozen_timeout_s)

    def check(self, s: ImuSample, t: float) -> None:
        q = s.quat
        if abs(math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]) - 1.0) > \
                UNIT_TOLERANCE:
            raise BadMessage('non_unit_quaternion')
        last = self.last_stamp
        if last is not None and s.stamp <= last:
            if s.stamp == last:
                raise BadMessage('duplicate_stamp')
            if last - s.stamp < TIME_JUMP_S:
                raise BadMessage('out_of_order')
            self.last_stamp = s.stamp
            self.stuck.reset()
            raise BadMessage('stamp_jump_back')
        self.last_stamp = s.stamp
        stuck = self.stuck.stuck((s.quat, s.gyro, s.accel), t)
        if self.stuck.all_held(t):
            self.stuck_now = ()
            raise BadMessage('frozen')
        self.stuck_now = tuple(IMU_CHANNELS[k] for k in stuck
                               if IMU_CHANNELS[k] in IMU_STUCK_FAULTS)
        if self.stuck_now:
            raise BadMessage('stuck_' + self.stuck_now[0])


PRESSURE_CHANNELS = ('boom_cap', 'boom_rod', 'stick_cap', 'stick_rod', 'bucket_cap', 'bucket_rod')
"""The six values of a pressure message, in the contract's order (CONTRACT.md, section 2)."""


@dataclass
class PressureGuard:
    """Checks of the pressure stream (see the module docstring); `check` raises BadMessage and
    returns how far the receive time jumped back [s] (0.0 normally)."""

    scale: float
    frozen_timeout_s: float
    last_t: float | None = None
    stuck: StuckChannels = field(init=False)
    """Per channel and for the whole message: how long the values have held."""
    stuck_now: tuple[str, ...] = ()
    """The channels found stuck by the latest message checked this far."""

    def __post_init__(self) -> None:
        self.stuck = StuckChannels(self.frozen_timeout_s)

    def check(self, values: Sequence[float], t: float) -> float:
        reason = pressure_reason(values, self.scale)
        if reason is not None:
            raise BadMessage(reason)
        back = 0.0
        if self.last_t is not None:
            if t == self.last_t:
                raise BadMessage('duplicate_time')
            if t < self.last_t:
                back = self.last_t - t
                self.stuck.reset()
        self.last_t = t
        stuck = self.stuck.stuck(values, t)
        if self.stuck.all_held(t):
            self.stuck_now = ()
            raise BadMessage('frozen')
        self.stuck_now = tuple(PRESSURE_CHANNELS[k] for k in stuck)
        if self.stuck_now:
            raise BadMessage('stuck_' + self.stuck_now[0])
        return back


@dataclass
class Faults:
    """Fault events of one node by kind: counted, the latest detail kept, WARN on /diagnostics
    while new.

    `active` conditions (e.g. a stale IMU) keep the WARN for as long as they hold.
    """

    counts: Counter = field(default_factory=Counter)
    detail: dict[str, str] = field(default_factory=dict)
    active: dict[str, str] = field(default_factory=dict)
    _reported: Counter = field(default_factory=Counter)

    def note(self, kind: str, detail: str = '', n: int = 1) -> None:
        self.counts[kind] += n
        if detail:
            self.detail[kind] = detail

    def extra(self, values: list[tuple[str, str]], ok_message: str = '') -> Extra:
        """The node's Extra: its own `values` plus the faults; WARN naming what is new or
        active."""
        new = [k for k, n in self.counts.items() if n > self._reported[k]]
        self._reported = Counter(self.counts)
        out = list(values)
        out.append(('faults', ', '.join(f'{k} {n}' for k, n in sorted(self.counts.items()))))
        out.extend((f'fault {k}', self.detail.get(k, '')) for k in sorted(self.counts))
        out.append(('active_faults',
                    '; '.join(f'{k}: {v}' if v else k for k, v in sorted(self.active.items()))))
        parts = [f'{k}: {v}' if v else k for k, v in sorted(self.active.items())]
        parts += [f'{k}: {self.detail[k]}' if self.detail.get(k) else k for k in sorted(new)
                  if k not in self.active]
        if parts:
            return Extra(WARN, '; '.join(parts), out)
        return Extra(OK, ok_message, out)
