"""Every private rclpy API the suite relies on, behind one small function each (Jazzy).

rclpy offers no public way to wait on a plain wait set, to take a message without the executor,
to read the parameter values a node was started with, or to share one node's /clock subscription
with others; the nodes do all four for speed or for one-line errors. Those accesses live here
only, so that a new rclpy breaks one module, and test_rclpy_private.py fails when one changes.
"""
from __future__ import annotations

from typing import Any

from rclpy.context import Context
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.subscription import Subscription


def wait_set(subscriptions: int, context: Context) -> Any:
    """rcl's wait set for `subscriptions` subscriptions (no timers, clients, services or events):
    `clear_entities()`, `add_subscription(handle)`, `wait(timeout_ns)`,
    `get_ready_entities('subscription')` (the ready handles' `pointer`s)."""
    return _rclpy.WaitSet(subscriptions, 0, 0, 0, 0, 0, context.handle)


def take(subscription: Subscription) -> tuple[Any, Any] | None:
    """One waiting message of `subscription` with its message info (a dict of rmw timestamps), as
    the executor takes it; None if nothing waits. The caller holds `subscription.handle`."""
    return subscription.handle.take_message(subscription.msg_type, subscription.raw)


def wants_info(subscription: Subscription) -> bool:
    """Whether the subscription's callback takes (message, message info), as rclpy decided from its
    signature."""
    kind = getattr(subscription, '_callback_type', None)
    return kind is Subscription.CallbackType.WithMessageInfo


def parameter_overrides(node: Node) -> dict[str, Any] | None:
    """The node's start-up parameter values (--params-file, -p, parameter_overrides) by name, as
    rclpy keeps them to declare parameters from: the dict itself (a change applies to parameters
    declared later), None if rclpy keeps none."""
    overrides = getattr(node, '_parameter_overrides', None)
    return overrides if isinstance(overrides, dict) else None


def time_source(node: Node) -> Any:
    """The node's rclpy TimeSource (`ros_time_is_active`, `detach_node()`, `attach_clock(clock)`),
    which follows /clock in sim time; None if the node has none."""
    return getattr(node, '_time_source', None)
