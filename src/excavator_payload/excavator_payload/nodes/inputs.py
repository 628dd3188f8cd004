"""Receive times and in-order draining of a node's input subscriptions.

The contract pairs the streams by receive time. A node takes its inputs
through an `InputMux`: whenever the executor hands it one message, it also
takes every message already waiting on its other subscriptions, orders them
all by their DDS reception timestamp (rmw `received_timestamp`, so the order
does not depend on which callback the executor runs first) and handles them
in that order; then `on_batch` runs once over what was collected. In sim
time the order is the publisher's (rmw `source_timestamp`): a replay is the
one source of the sensor topics and of /clock, and its publishing order is
the bag's log-time order, which reception timestamps taken by different
readers may invert by microseconds. When the
node keeps up, a batch is one sample; when it falls behind (a fast replay,
a busy machine), batches grow and the core's vectorised functions run over
several samples at once instead of one by one. Only the input that starts a
sample (the pressures for the ingest, the joint states downstream) wakes the
executor; the others are `polled`, in a callback group the executor never
waits on, and taken with it (and before each /diagnostics report), since each
wake-up of rclpy's executor costs far more than the message itself.

`ReceiveClock` puts reception timestamps on the node's ROS time base: the
system clock live, or, with `use_sim_time`, the `/clock` a replay publishes
(each message gets the latest clock value received before it), so a bag
replayed at any rate has the sample times it recorded, provided /clock comes
just before each pressure message: `ros2 bag play --clock-topics
/excavator/hydraulics/pressures` or `excavator-payload replay`. A timer clock
(`ros2 bag play --clock`, 40 Hz by default) gives most pressure messages no
time of their own; `ClockCheck` tells the two apart and the ingest refuses the
timer clock with an ERROR naming the fix (a clock that is not there at all too).
"""
from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from rclpy.callback_groups import CallbackGroup
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.subscription import Subscription
from rosgraph_msgs.msg import Clock

from excavator_payload.nodes.conversions import BadMessage, decode_clock
from excavator_payload.nodes.diagnostics import Health
from excavator_payload.nodes.rclpy_private import take

CLOCK_TOPIC = '/clock'
CLOCK_FIX = '--clock-topics /excavator/hydraulics/pressures'
"""How to play a bag for nodes in sim time (`ros2 bag play BAG --clock-topics ...`)."""
CLOCK_WINDOW = 200
"""Clocked messages (the pressures) over which `ClockCheck` judges the clock."""
TIMER_UNCLOCKED = 0.2
"""More than this fraction of them without a /clock of their own: a timer clock."""
TIMER_LAG_S = 0.002
"""A median wall time from the latest /clock to a clocked message above this: a timer clock
(a per-message clock is published immediately before its message, microseconds ahead)."""
CLOCK_SILENT_S = 2.0
"""`ClockCheck` forgets its verdict when no clocked message came for this long (nothing plays)."""
CLOCK_JUMP_S = 1.0
"""A /clock value this much older than the latest is a jump back of the clock, not a late
message."""


@dataclass
class ReceiveClock:
    """Reception timestamps [ns, system clock] to ROS time [s]: the system clock live, /clock in
    sim time.

    In sim time a message's receive time is the latest /clock value received before
    it, as the node's ROS clock would read on its arrival (`replay` publishes /clock
    just before every pressure message, so a sample's time is its recorded log time).
    """

    sim: bool
    _sim_last: float | None = None

    def on_clock(self, sim_s: float) -> None:
        """A /clock message with value sim_s. One older than the latest by less than CLOCK_JUMP_S
        came late (best effort, a busy moment) and is ignored; by more, the clock was set back (a
        bag looped)."""
        last = self._sim_last
        if last is not None and last - CLOCK_JUMP_S < sim_s < last:
            return
        self._sim_last = sim_s

    def time(self, wall_ns: int) -> float | None:
        """ROS time [s] of a reception at wall_ns, or None in sim time before any /clock."""
        if not self.sim:
            return wall_ns * 1e-9
        return self._sim_last


@dataclass
class ClockCheck:
    """In sim time, where the clock of the clocked messages comes from: 'per_message' (a /clock
    just before each, as `--clock-topics` publishes it), 'timer' (`ros2 bag play --clock`: most
    get none of their own, or the latest is milliseconds old), 'none' (nothing publishes
    /clock), 'unknown'.

    A timer whose ticks happen to fall less than TIMER_LAG_S before every message (100 Hz at rate
    0.5, phase-locked) passes for per-message: it then does give each message a time of its own,
    TIMER_LAG_S × rate early at most, and the samples weigh as they should."""

    window: int = CLOCK_WINDOW
    clocks: int = 0
    _seen: deque = field(default_factory=deque)
    _last_wall: float | None = None
    _before_wall: float | None = None
    _cached: tuple[float, str] = (-math.inf, 'unknown')

    def observe(self, own_clock: bool, lag_s: float) -> None:
        """A clocked message that had (or had not) a /clock of its own, lag_s after the latest."""
        self._seen.append((own_clock, lag_s))
        if len(self._seen) > self.window:
            self._seen.popleft()
        self._last_wall = time.monotonic()

    def before_clock(self) -> None:
        """A message came before any /clock."""
        self._before_wall = time.monotonic()

    def verdict(self) -> str:
        """The current verdict (worked out at most every 0.1 s)."""
        now = time.monotonic()
        if now - self._cached[0] > 0.1:
            self._cached = (now, self._judge(now))
        return self._cached[1]

    def _judge(self, now: float) -> str:
        if not self.clocks:
            recent = self._before_wall is not None and now - self._before_wall <= CLOCK_SILENT_S
            return 'none' if recent else 'unknown'
        silent = self._last_wall is None or now - self._last_wall > CLOCK_SILENT_S
        if silent or len(self._seen) < self.window // 4:
            return 'unknown'
        unclocked = sum(1 for own, _ in self._seen if not own) / len(self._seen)
        lags = sorted(lag for own, lag in self._seen if own)
        lag = lags[len(lags) // 2] if lags else math.inf
        return 'timer' if unclocked > TIMER_UNCLOCKED or lag > TIMER_LAG_S else 'per_message'

    def problem(self, topic: str) -> str | None:
        """The one line naming what is wrong with the clock and the fix, or None."""
        verdict = self.verdict()
        if verdict == 'timer':
            return (f'/clock comes from a timer (`ros2 bag play --clock`?), not before each '
                    f'message on {topic}: samples have no time of their own and are not weighed; '
                    f'play the bag with {CLOCK_FIX}')
        if verdict == 'none':
            return (f'use_sim_time is true but nothing publishes /clock: play the bag with '
                    f'{CLOCK_FIX}, or start the nodes without use_sim_time')
        return None


Handler = Callable[[Any, float], None]


class Polled(CallbackGroup):
    """Entities the executor never waits on or runs: their node takes their messages itself."""

    def can_execute(self, entity: Any) -> bool:
        return False

    def beginning_execution(self, entity: Any) -> bool:
        return False

    def ending_execution(self, entity: Any) -> None:
        pass


@dataclass
class _Input:
    name: str
    topic: str
    handler: Handler | None
    priority: int
    clocked: bool = False
    subscription: Any = None
    received: int = 0
    last_wall: float | None = None
    window_count: int = 0
    linked: bool = False
    """Handed over in process by the node before (no subscription: `InputMux.link`)."""


@dataclass
class InputMux:
    """A node's inputs, drained together and handled in reception order (see the module
    docstring)."""

    node: Node
    clock: ReceiveClock
    on_batch: Callable[[], None]
    health: Health
    inputs: list[_Input] = field(default_factory=list)
    _held: list[list] = field(default_factory=list)
    _polled: Polled = field(default_factory=Polled)
    before_clock: int = 0
    unclocked: int = 0
    """Clocked messages skipped under a timer clock (they have no time of their own)."""
    clock_check: ClockCheck = field(default_factory=ClockCheck)
    _clock_seq: int = 0
    _clocked_seq: int = 0
    _clock_src_ns: int = 0

    def add(self, name: str, msg_type: type, topic: str, qos: QoSProfile, handler: Handler,
            raw: bool, priority: int = 1, clocked: bool = False, wakes: bool = True) -> None:
        """Subscribe `topic`; handler(msg, t) gets each message with its receive time t [s]; it
        raises BadMessage to have the message counted under `<name>.<reason>` and skipped.

        Among equal timestamps lower priorities go first (IMUs before pressures). In sim time a
        `clocked` message (the pressures, before each of which a replay publishes /clock) that
        finds no /clock since the previous one waits for the next wake-up, once, so that a clock
        message not yet delivered to its reader still comes first. An input that does not
        `wake` the executor is taken when one that does delivers (see the module docstring).
        """
        self._subscribe(_Input(name, topic, handler, priority, clocked), msg_type, qos, raw, wakes)

    def add_clock(self, qos: QoSProfile) -> None:
        """Follow /clock for ReceiveClock (only with use_sim_time)."""
        self._subscribe(_Input('clock', CLOCK_TOPIC, None, -1), Clock, qos, True, False)

    def link(self, name: str, topic: str) -> None:
        """The input the node before this one in the pipeline hands over in process (it would
        publish it on `topic`): counted and watched for silence as a subscription is."""
        self.inputs.append(_Input(name, self.node.resolve_topic_name(topic), _no_handler, 1,
                                  linked=True))

    def linked_received(self, n: int) -> None:
        """n samples came on the linked input."""
        for entry in self.inputs:
            if entry.linked:
                entry.received += n
                entry.window_count += n
                entry.last_wall = time.monotonic()

    def _subscribe(self, entry: _Input, msg_type: type, qos: QoSProfile, raw: bool,
                   wakes: bool) -> None:
        index = len(self.inputs)
        self.inputs.append(entry)

        def callback(msg: Any, info: Any) -> None:
            self._wake(index, msg, info)

        group = None if wakes else self._polled
        entry.subscription = self.node.create_subscription(
            msg_type, entry.topic,
            callback,  # type: ignore[arg-type]  # rclpy's hint: (msg); Jazzy takes (msg, info) too
            qos, raw=raw, callback_group=group,
            event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))
        entry.topic = entry.subscription.topic_name

    def _wake(self, index: int, msg: Any, info: Any) -> None:
        self.health.guarded('input', self._handle, index, msg, info)

    def poll(self) -> None:
        """Take and handle whatever waits on every input (e.g. before a /diagnostics report)."""
        self.health.guarded('input', self._handle, None, None, None)

    def _handle(self, index: int | None, msg: Any, info: Any) -> None:
        sim = self.clock.sim
        key = 'source_timestamp' if sim else 'received_timestamp'
        now = time.monotonic()
        items = self._held
        self._held = []
        first = [] if index is None else [(index, msg, info)]
        for k, m, inf in first + [(k, m, inf) for k, e in enumerate(self.inputs)
                                  if not e.linked for m, inf in drain(e.subscription)]:
            entry = self.inputs[k]
            entry.received += 1
            entry.window_count += 1
            entry.last_wall = now
            items.append([_stamp(inf, key), entry.priority, k, m, False])
        if len(items) > 1:
            items.sort(key=lambda it: (it[0], it[1]))
        # a clocked message waits for a /clock still in flight only after the batch's last one:
        # with a /clock
        # after it, its own was lost (best effort, a busy moment), and holding it would hold all
        # that follows
        last_clock = max((i for i, it in enumerate(items) if self.inputs[it[2]].handler is None),
                         default=-1)
        for i, (wall_ns, _, k, m, held) in enumerate(items):
            entry = self.inputs[k]
            if entry.handler is None:
                self._clock_seq += 1
                self.clock_check.clocks += 1
                self._clock_src_ns = wall_ns
                try:
                    self.clock.on_clock(decode_clock(m))
                except BadMessage as exc:
                    self.health.count_bad(f'clock.{exc.reason}')
                continue
            if sim and entry.clocked:
                if (self._clocked_seq == self._clock_seq and self._clock_seq and not held
                    and i > last_clock):
                    self._held = [items[i][:4] + [True]] + items[i + 1:]
                    break
                own = self._clocked_seq != self._clock_seq
                self._clocked_seq = self._clock_seq
                if self._clock_seq:
                    self.clock_check.observe(own, (wall_ns - self._clock_src_ns) * 1e-9)
                    if not own and self.clock_check.verdict() == 'timer':
                        self.unclocked += 1
                        continue
            t = self.clock.time(wall_ns)
            if t is None:
                self.before_clock += 1
                self.clock_check.before_clock()
                continue
            try:
                entry.handler(m, t)
            except BadMessage as exc:
                self.health.count_bad(f'{entry.name}.{exc.reason}')
            except Exception as exc:  # noqa: BLE001 - a node never dies of its input
                self.health.count_error(entry.name, exc)
        self.on_batch()

    def data_inputs(self) -> list[_Input]:
        """The inputs other than /clock."""
        return [e for e in self.inputs if e.handler is not None]


def _no_handler(_msg: Any, _t: float) -> None:
    """The handler of a linked input: its blocks go to `PayloadNode.on_block` instead."""


def _stamp(info: Any, key: str) -> int:
    """A message's rmw timestamp `key` [ns, system clock]; now if the middleware gives none."""
    ns = info.get(key, 0) if isinstance(info, dict) else 0
    return int(ns) if ns else time.time_ns()


def drain(subscription: Subscription) -> list[tuple[Any, Any]]:
    """Take every message waiting on a subscription, with its message info, without the executor.

    rclpy has no public `take`; this is what its executor does for one message
    (`rclpy_private.take`). Messages the executor is about to hand out are taken here
    instead; it then finds nothing and skips the callback.
    """
    out: list[tuple[Any, Any]] = []
    with subscription.handle:
        while True:
            taken = take(subscription)
            if taken is None:
                return out
            out.append(taken)
