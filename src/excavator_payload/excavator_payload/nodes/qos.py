"""Every QoS profile the suite uses on the ROS graph, in one place.

The nodes' subscriptions and publishers, the replay's publishers and the monitor all take their
profiles from here, so that a publisher and the subscriptions it feeds cannot drift apart.
"""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def qos(depth: int, reliable: bool, latched: bool = False) -> QoSProfile:
    """A keep-last profile: reliable or best effort, transient local (`latched`) or volatile."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                      else DurabilityPolicy.VOLATILE)


SENSOR_QOS = qos(2000, reliable=False)
"""High-rate inputs: the sensor-data profile (best effort, keep last), 2000 deep (2 s of a 5x
replay) to ride out a busy moment."""
STREAM_QOS = qos(2000, reliable=True)
"""Our per-sample outputs (joint states, joint torques)."""
MASS_QOS = qos(10, reliable=True)
LIFT_QOS = qos(20, reliable=True, latched=True)
TOTAL_QOS = qos(1, reliable=True, latched=True)
DIAGNOSTICS_QOS = qos(10, reliable=True)
CLOCK_QOS = qos(2000, reliable=False)
"""/clock as the nodes subscribe it in sim time: one message per pressure sample, as deep as the
inputs."""
PUBLISH_QOS = qos(1000, reliable=False)
"""The replay's sensor topics, as a sensor driver offers them (and `ros2 bag record` stores them):
best effort, keep last."""
CLOCK_PUBLISH_QOS = qos(100, reliable=False)
"""/clock as the replay publishes it (best effort: a late clock message is worth nothing)."""
