"""A test player that plays a bag the way rosbag2's player (`ros2 bag play`, Jazzy) does.

Written from rosbag2_transport's `player.cpp` and rosbag2_cpp's `TimeControllerClock`
(read, not copied), for the replay tests; not a command line. What it reproduces:

- **Pace.** A time controller maps bag time to the steady clock: at the start of playback it
  jumps to the bag's starting time; `now()` = start + rate × (steady elapsed); each message
  is published once `now()` has reached its log time (`sleep_until`), late ones at once.
- **`--clock [HZ]`** (`clock_hz`): a wall timer publishes `now()` on /clock every 1/HZ s
  (40 Hz by default in `ros2 bag play`), independent of the messages.
- **`--clock-topics T...`** (`clock_topics`) and **`--clock-topics-all`** (`clock_all`): just
  before a message of one of those topics (of any topic) is published, /clock carries `now()`
  as read at that moment, which is its log time plus the player's lateness times the rate.
- **`-r/--rate`** (`rate`) scales the pace; **`-d/--delay`** (`delay_s`) sleeps before playback;
  **`--remap FROM:=TO`** (`remap`) publishes a bag topic under another name.
- **QoS**: /clock as rclcpp's ClockQoS (best effort, keep last 1); each topic as recorded
  (the bag's offered profiles when all agree, keep last 10), else the system default.

Every topic of the bag is played (as `ros2 bag play` does), each message as its recorded
serialized bytes. `lateness_ns` keeps how late each message went out (wall ns after its due time).
"""

from __future__ import annotations

import importlib
import threading
import time
from collections import Counter
from pathlib import Path

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.rosbag2 import Reader
from rosgraph_msgs.msg import Clock

from excavator_payload.live.replay import wait_for_subscribers

CLOCK_TOPIC = '/clock'
CLOCK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
"""rclcpp::ClockQoS."""
DEFAULT_CLOCK_HZ = 40.0
"""`ros2 bag play --clock` without a value."""


def message_class(msgtype: str) -> type:
    """The rclpy message class of a ROS type name such as 'sensor_msgs/msg/Imu'."""
    package, _, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


def recorded_qos(offered: list) -> QoSProfile:
    """The profile rosbag2 offers for a topic: the recorded one if every recorded publisher
    agreed (keep last 10), else the default."""
    default = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10)
    if not offered:
        return default
    first = offered[0]
    if any(
        (q.reliability, q.durability) != (first.reliability, first.durability) for q in offered[1:]
    ):
        return default
    reliability = (
        ReliabilityPolicy.BEST_EFFORT
        if first.reliability.name.lower() == 'best_effort'
        else ReliabilityPolicy.RELIABLE
    )
    durability = (
        DurabilityPolicy.TRANSIENT_LOCAL
        if first.durability.name.lower() == 'transient_local'
        else DurabilityPolicy.VOLATILE
    )
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=10, reliability=reliability, durability=durability
    )


class TimeController:
    """Bag time [ns] against the steady clock at `rate` (rosbag2_cpp's TimeControllerClock,
    never paused)."""

    def __init__(self, start_ns: int, rate: float) -> None:
        self.rate = rate
        self._lock = threading.Lock()
        self.jump(start_ns)

    def jump(self, ros_ns: int) -> None:
        with self._lock:
            self._ros0, self._steady0 = ros_ns, time.monotonic_ns()

    def now(self) -> int:
        with self._lock:
            return self._ros0 + int((time.monotonic_ns() - self._steady0) * self.rate)

    def steady_due(self, ros_ns: int) -> int:
        """The steady time [ns] at which bag time ros_ns comes."""
        with self._lock:
            return self._steady0 + int((ros_ns - self._ros0) / self.rate)

    def sleep_until(self, ros_ns: int) -> int:
        """Sleep until bag time ros_ns; how late [wall ns] it was reached (0 if on time)."""
        due = self.steady_due(ros_ns)
        wait = due - time.monotonic_ns()
        if wait > 0:
            time.sleep(wait * 1e-9)
        return max(time.monotonic_ns() - due, 0)


class Rosbag2Player:
    """Plays `bag` through `node` as `ros2 bag play` would with these options (see the module)."""

    def __init__(
        self,
        node: Node,
        bag: str | Path,
        rate: float = 1.0,
        clock_hz: float = 0.0,
        clock_topics: tuple[str, ...] = (),
        clock_all: bool = False,
        delay_s: float = 0.0,
        remap: dict[str, str] | None = None,
    ) -> None:
        if sum((clock_hz > 0, bool(clock_topics), clock_all)) > 1:
            raise ValueError('--clock, --clock-topics and --clock-topics-all exclude each other')
        if not rate > 0:
            raise ValueError(f'rate must be > 0, got {rate}')
        self.node, self.bag, self.rate = node, Path(bag), rate
        self.clock_hz, self.clock_topics, self.clock_all = clock_hz, tuple(clock_topics), clock_all
        self.delay_s = delay_s
        self.sent: Counter[str] = Counter()
        self.clocks_sent = 0
        self.lateness_ns: list[int] = []
        self.stop = threading.Event()
        with Reader(self.bag) as reader:
            self.start_ns = reader.start_time
            self.connections = [
                (c.topic, c.msgtype, list(c.ext.offered_qos_profiles)) for c in reader.connections
            ]
        self.publishers = {}
        for topic, msgtype, offered in self.connections:
            if topic not in self.publishers:
                name = (remap or {}).get(topic, topic)
                self.publishers[topic] = node.create_publisher(
                    message_class(msgtype), name, recorded_qos(offered)
                )
        per_message = bool(clock_topics) or clock_all
        self.clock_pub = (
            node.create_publisher(Clock, CLOCK_TOPIC, CLOCK_QOS)
            if clock_hz > 0 or per_message
            else None
        )
        self.controller = TimeController(self.start_ns, rate)
        self._clock_lock = threading.Lock()

    def wait_for_subscribers(
        self, topics: list[str], timeout_s: float, settle_s: float = 1.0
    ) -> bool:
        """Until each of `topics` has a subscriber (a user starts the nodes, then plays), then
        settle_s more; False after timeout_s."""
        return wait_for_subscribers([self.publishers[t] for t in topics], timeout_s, settle_s=settle_s)

    def _publish_clock(self) -> None:
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(self.controller.now(), 1_000_000_000)
        with self._clock_lock:
            self.clock_pub.publish(msg)
            self.clocks_sent += 1

    def _timer(self) -> None:
        period_ns = int(1e9 / self.clock_hz)
        next_ns = time.monotonic_ns() + period_ns
        while not self.stop.is_set():
            wait = next_ns - time.monotonic_ns()
            if wait > 0:
                time.sleep(wait * 1e-9)
            self._publish_clock()
            next_ns += period_ns

    def play(self) -> Counter[str]:
        """Publish every message at its pace (blocks); the messages sent per topic."""
        timer = None
        if self.clock_hz > 0:
            timer = threading.Thread(target=self._timer, daemon=True)
            timer.start()
        try:
            if self.delay_s > 0:
                time.sleep(self.delay_s)
            self.controller.jump(self.start_ns)
            triggers = set(self.clock_topics)
            with Reader(self.bag) as reader:
                for conn, t_ns, raw in reader.messages():
                    if self.stop.is_set():
                        break
                    self.lateness_ns.append(self.controller.sleep_until(t_ns))
                    if self.clock_pub is not None and (self.clock_all or conn.topic in triggers):
                        self._publish_clock()
                    self.publishers[conn.topic].publish(bytes(raw))
                    self.sent[conn.topic] += 1
        finally:
            self.stop.set()
            if timer is not None:
                timer.join(timeout=1.0)
        return self.sent
