"""`excavator-payload replay BAG [--rate X]`: publish a bag's contract topics live, at its recorded
pace × X.

The five contract topics (section 2) are read with rosbags in log-time order
and published as the recorded serialized messages, so header stamps are kept
as recorded (the pressure message has none). The pace follows the log times:
message k goes out at start + (log_k − log_0) / X on the wall clock (`Pacer`; late
messages go out at once, as `ros2 bag play` sends them). Unless
`--no-clock`, `/clock` (rosgraph_msgs/Clock) carries the bag's log time: it
is published just before every pressure message (the sample instants) and at
least every `CLOCK_MAX_GAP_S` of bag time, so nodes started with
`use_sim_time:=true` receive each sample at the time the bag recorded,
whatever the rate or the load (as `ros2 bag play --clock` does, finer).
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.utilities import try_shutdown
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu
from std_msgs.msg import Float64MultiArray

from excavator_payload import bags
from excavator_payload.errors import UserError, one_line
from excavator_payload.nodes.common import DIAGNOSTICS_TOPIC, checked_namespace
from excavator_payload.nodes.inputs import drain
from excavator_payload.nodes.params import relative
from excavator_payload.nodes.qos import CLOCK_PUBLISH_QOS, DIAGNOSTICS_QOS, PUBLISH_QOS
from excavator_payload.topics import Topics

MSG_TYPES = {'sensor_msgs/msg/Imu': Imu, 'std_msgs/msg/Float64MultiArray': Float64MultiArray}
CLOCK_MAX_GAP_S = 0.05
SETTLE_S = 1.0
"""After the subscribers matched: a moment before the first message (the very first ones got lost
without)."""

EXAMPLE = """examples:
  excavator-payload replay bags/cycles
  excavator-payload replay bags/cycles --rate 5   # nodes with use_sim_time:=true keep bag times
"""


def wait_for_subscribers(publishers: Iterable[Any], timeout_s: float,
                         alive: Callable[[], bool] = lambda: True, settle_s: float = 0.0) -> bool:
    """Until every one of `publishers` has a subscriber (the nodes fed are up and discovered), then
    settle_s more for the matching to settle; False after timeout_s or once `alive()` is false."""
    publishers = list(publishers)
    end = time.monotonic() + timeout_s
    while not all(p.get_subscription_count() > 0 for p in publishers):
        if time.monotonic() > end or not alive():
            return False
        time.sleep(0.02)
    time.sleep(settle_s)
    return True


CATCH_UP = 2.0
"""Behind the pace, late messages go out at no more than this many times the pace (see Pacer)."""


class Pacer:
    """Wall-clock pacing of recorded messages at `rate` × their pace: `wait(t_ns)` before each one.

    Message k is due at start + (t_k − t_0) / rate. Behind the pace (a slow read, a busy moment)
    the late messages go out at no more than `catch_up` × the pace, never in one burst: hundreds of
    messages at once overflow a receiver's transport queues (~50 ms of traffic at 10×). Sleeps
    shorter than `min_sleep_s` are skipped. `behind_max_s`: the most a message went out after it
    was due.
    """

    def __init__(self, rate: float, catch_up: float = CATCH_UP, min_sleep_s: float = 0.0) -> None:
        self.rate, self.catch_up, self.min_sleep_s = rate, catch_up, min_sleep_s
        self.behind_max_s = 0.0
        self._t0: int | None = None
        self._wall0 = self._last_wall = 0.0
        self._last_t = 0

    def wait(self, t_ns: int) -> None:
        now = time.monotonic()
        if self._t0 is None:
            self._t0, self._last_t = t_ns, t_ns
            self._wall0 = self._last_wall = now
        due = self._wall0 + (t_ns - self._t0) * 1e-9 / self.rate
        target = max(due,
                     self._last_wall + (t_ns - self._last_t) * 1e-9 / (self.rate * self.catch_up))
        if target - now > self.min_sleep_s:
            time.sleep(target - now)
            now = target
        self.behind_max_s = max(self.behind_max_s, now - due)
        self._last_wall, self._last_t = max(target, now), t_ns


class BagReplay:
    """Publishes one bag through `node`; `play()` blocks until the end or `stop` is set."""

    def __init__(self, node: Node, bag: str | os.PathLike[str], rate: float = 1.0,
                 clock: bool = True, topics: Topics | None = None) -> None:
        if not (math.isfinite(rate) and rate > 0):
            raise UserError(f'--rate must be a positive number, got {rate}', 2)
        self.node = node
        self.path = Path(bag)
        if not self.path.exists():
            raise UserError(f'{bag}: no such bag')
        self.rate = rate
        self.topics = topics if topics is not None else Topics()
        self.sent: Counter[str] = Counter()
        self.stop = threading.Event()
        self.publishers: dict[str, Publisher] = {}
        for _, topic, msgtype in self.topics.streams():
            msg_type = MSG_TYPES[msgtype]
            self.publishers[topic] = node.create_publisher(msg_type, relative(topic), PUBLISH_QOS)
        self.published_names = {p.topic_name for p in self.publishers.values()}
        """The fully qualified names published on: the bag's topics under the node's namespace."""
        self.clock_pub = (node.create_publisher(Clock, '/clock', CLOCK_PUBLISH_QOS)
                          if clock else None)
        self.start_log: float | None = None
        self.end_log: float | None = None
        self.status_sub: Any = None

    def wait_for_subscribers(self, timeout_s: float, clock_s: float = 2.0) -> bool:
        """Wait up to timeout_s until every topic has a subscriber, up to clock_s more for one on
        /clock (nodes in sim time have one, others none), and, where this suite's nodes listen,
        until their /diagnostics say that their subscriptions matched this replay's publishers
        (best-effort data reaches a reader only once the reader knows the writer, which can lag
        behind)."""
        deadline = time.monotonic() + timeout_s
        if not wait_for_subscribers(self.publishers.values(), timeout_s,
                                    lambda: not self.stop.is_set()):
            return False
        clock_deadline = min(time.monotonic() + clock_s, deadline)
        while (self.clock_pub is not None and self.clock_pub.get_subscription_count() == 0
               and time.monotonic() < clock_deadline):
            time.sleep(0.02)
        self._wait_matched(deadline)
        time.sleep(SETTLE_S)
        return True

    def _wait_matched(self, deadline: float, first_status_s: float = 5.0) -> None:
        """Until every excavator_payload status seen lists >= 1 publisher on each replayed topic
        (at once if none appears within first_status_s: no node of this suite is listening).
        The /diagnostics subscription stays until the play ends: one graph for the whole replay."""
        seen: list = []
        sub = self.node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, seen.append,
                                            DIAGNOSTICS_QOS)
        self.status_sub = sub
        first, started = None, time.monotonic()
        while time.monotonic() < deadline and not self.stop.is_set():
            seen.extend(m for m, _ in drain(sub))
            statuses = {s.name: s for m in seen for s in m.status
                        if s.name.startswith('excavator_payload/')}
            if statuses and first is None:
                first = time.monotonic()
            if first is None and time.monotonic() - started > first_status_s:
                return
            if first is not None and time.monotonic() - first > 1.2:
                counts = [int(kv.value) for s in statuses.values() for kv in s.values
                          if kv.key.startswith('publishers ')
                          and kv.key.split(' ', 1)[1] in self.published_names]
                if all(c >= 1 for c in counts):
                    return
                seen[:] = seen[-10:]
            time.sleep(0.05)

    def play(self, progress: Callable[[float], None] | None = None,
             on_sent: Callable[[str, int], None] | None = None) -> Counter[str]:
        """Publish every contract message at its pace; returns the messages sent per topic.

        progress(fraction) is called every tenth of the bag; on_sent(topic, wall_ns) after each
        message, with the system time just before it was published.
        """
        # rosbags (0.1 s) only once a bag is played: the CLI imports this module for every verb
        from rosbags.rosbag2 import Reader

        try:
            reader = Reader(self.path)
            reader.open()
        except Exception as exc:  # noqa: BLE001 - any storage failure is one line for the user
            raise UserError(f'{self.path}: cannot read bag: {one_line(exc)}') from None
        try:
            wanted = {topic: msgtype for _, topic, msgtype in self.topics.streams()}
            conns = [c for c in reader.connections if wanted.get(c.topic) == c.msgtype]
            missing = sorted(set(wanted) - {c.topic for c in conns})
            if missing:
                raise UserError(f'{self.path}: missing topic {missing[0]} ({wanted[missing[0]]})')
            try:
                self._play(reader, conns, progress, on_sent)
            # a damaged bag found while playing is one line too
            except Exception as exc:  # noqa: BLE001
                raise UserError(f'{self.path}: cannot read bag after '
                                f'{sum(self.sent.values())} messages: '
                                f'{one_line(exc)}') from None
        finally:
            reader.close()
            if self.status_sub is not None:
                self.node.destroy_subscription(self.status_sub)
                self.status_sub = None
        return self.sent

    def _play(self, reader, conns, progress: Callable[[float], None] | None,
              on_sent: Callable[[str, int], None] | None) -> None:
        t0_log = reader.start_time
        span = max(reader.end_time - t0_log, 1)
        self.start_log = t0_log * 1e-9
        pacer = Pacer(self.rate, catch_up=math.inf)
        pressures = self.topics.pressures
        max_gap = int(CLOCK_MAX_GAP_S * 1e9)
        last_clock = t0_log - max_gap
        next_progress = 0.0
        for conn, t_ns, raw in reader.messages(connections=conns):
            if self.stop.is_set():
                break
            pacer.wait(t_ns)
            if (self.clock_pub is not None
                and (conn.topic == pressures or t_ns - last_clock >= max_gap)):
                clock = Clock()
                clock.clock.sec, clock.clock.nanosec = divmod(int(t_ns), 1_000_000_000)
                self.clock_pub.publish(clock)
                last_clock = t_ns
            sent_ns = time.time_ns()
            self.publishers[conn.topic].publish(bytes(raw))
            self.sent[conn.topic] += 1
            if on_sent is not None:
                on_sent(conn.topic, sent_ns)
            self.end_log = t_ns * 1e-9
            if progress is not None:
                fraction = (t_ns - t0_log) / span
                if fraction >= next_progress:
                    progress(fraction)
                    next_progress = fraction + 0.1


def register(sub: argparse._SubParsersAction, help: str) -> None:
    p = sub.add_parser('replay', help=help,
                       description='Publish the contract topics of a rosbag2 bag at the '
                                   'recorded pace times '
                       '--rate, keeping the recorded header stamps; /clock carries the bag '
                       'time for nodes '
                       'with use_sim_time:=true.', epilog=EXAMPLE,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('bag', metavar='BAG', help='rosbag2 bag (directory, .mcap or .db3)')
    p.add_argument('--rate', type=float, default=1.0, metavar='X',
                   help='speed factor (default 1.0)')
    p.add_argument('--no-clock', dest='clock', action='store_false',
                   help='do not publish /clock (nodes then stamp with their wall clock)')
    p.add_argument('--wait', type=float, default=2.0, metavar='S',
                   help='wait up to S seconds for a subscriber on every topic before '
                        'starting (default 2)')
    p.add_argument('--namespace', default='/', metavar='NS',
                   help='publish under this namespace, where the nodes run (default: root)')
    p.add_argument('--quiet', action='store_true', help='no summary on stderr')
    p.set_defaults(run=run)


def _check_bag(replay: BagReplay) -> None:
    """Read the bag as `estimate` does first: a damaged one (a chunk whose data no checksum guards,
    an index that does not match) is refused before any message goes out, not played as it
    decodes."""
    try:
        bags.read_bag(replay.path, replay.topics)
    except bags.BagError as exc:
        raise UserError(str(exc)) from None


def run(args: argparse.Namespace) -> int:
    namespace = checked_namespace(args.namespace)
    context = Context()
    rclpy.init(args=[], context=context)
    node = rclpy.create_node('excavator_payload_replay', context=context, namespace=namespace)
    try:
        replay = BagReplay(node, args.bag, args.rate, args.clock)
        _check_bag(replay)
        if args.wait > 0:
            replay.wait_for_subscribers(args.wait)
        started = time.monotonic()
        sent = replay.play()
        if not args.quiet:
            total = sum(sent.values())
            sys.stderr.write(f'replayed {args.bag}: {total} messages in '
                             f'{time.monotonic() - started:.1f} s '
                             f'at {args.rate:g}x '
                             f'({", ".join(f"{t} {n}" for t, n in sorted(sent.items()))})\n')
    except KeyboardInterrupt:
        sys.stderr.write('interrupted\n')
        return 130
    finally:
        node.destroy_node()
        try_shutdown(context=context)
    return 0
