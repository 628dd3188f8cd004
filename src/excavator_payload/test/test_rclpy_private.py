"""The private rclpy APIs behind nodes/rclpy_private.py still exist and behave as the nodes use them.

A new rclpy that renames or changes one of them fails here, by name, instead of slowing the
nodes down, losing a message or a parameter in a running pipeline. In-process, one private
ROS domain, localhost discovery.
"""
from __future__ import annotations

import time
from collections.abc import Iterator

import pytest
import rclpy
from rclpy.clock import ClockType
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64

from excavator_payload.live.processes import private_domain
from excavator_payload.nodes.qos import CLOCK_QOS, qos
from excavator_payload.nodes.rclpy_private import (parameter_overrides, take, time_source, wait_set,
                                                   wants_info)

pytestmark = pytest.mark.dds


@pytest.fixture()
def context(monkeypatch: pytest.MonkeyPatch) -> Iterator[Context]:
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    ctx = Context()
    rclpy.init(args=[], context=ctx, domain_id=private_domain(181))
    yield ctx
    rclpy.try_shutdown(context=ctx)


def _matched(pub, timeout_s: float = 10.0) -> None:
    end = time.monotonic() + timeout_s
    while pub.get_subscription_count() == 0:
        assert time.monotonic() < end, 'the subscription never matched the publisher'
        time.sleep(0.02)


def test_wait_set_and_take_as_the_lean_executor_uses_them(context: Context) -> None:
    node = rclpy.create_node('rclpy_private_wait', context=context)
    try:
        profile = qos(10, reliable=True)
        sub = node.create_subscription(Float64, 'rclpy_private_topic', lambda _m, _i: None, profile)
        raw = node.create_subscription(Float64, 'rclpy_private_topic', lambda _m: None, profile, raw=True)
        pub = node.create_publisher(Float64, 'rclpy_private_topic', profile)
        assert wants_info(sub) and not wants_info(raw)
        _matched(pub)
        ws = wait_set(2, context)
        with sub.handle, raw.handle:
            ws.clear_entities()
            ws.add_subscription(sub.handle)
            ws.add_subscription(raw.handle)
            ws.wait(0)
            assert ws.get_ready_entities('subscription') == []
            assert take(sub) is None
            pub.publish(Float64(data=2.5))
            ready: list = []
            end = time.monotonic() + 5.0
            while len(ready) < 2 and time.monotonic() < end:
                ws.clear_entities()
                ws.add_subscription(sub.handle)
                ws.add_subscription(raw.handle)
                ws.wait(int(0.5e9))
                ready = ws.get_ready_entities('subscription')
            assert sub.handle.pointer in ready and raw.handle.pointer in ready
            msg, info = take(sub)
            raw_msg, raw_info = take(raw)
            assert take(sub) is None
        assert isinstance(msg, Float64) and msg.data == 2.5
        assert isinstance(raw_msg, bytes) and len(raw_msg) == 12  # CDR header + a double
        for got in (info, raw_info):
            assert isinstance(got, dict)
            assert got['source_timestamp'] > 0 and got['received_timestamp'] >= got['source_timestamp']
    finally:
        node.destroy_node()


def test_parameter_overrides_are_the_dict_declarations_read(context: Context) -> None:
    node = Node('rclpy_private_params', context=context, parameter_overrides=[Parameter('given', value=7)],
                cli_args=['--ros-args', '-p', 'from_cli:=30000'])
    try:
        overrides = parameter_overrides(node)
        assert overrides is not None
        assert overrides['given'].value == 7 and overrides['from_cli'].value == 30000
        assert overrides['from_cli'].type_ == Parameter.Type.INTEGER
        overrides['from_cli'] = Parameter('from_cli', Parameter.Type.DOUBLE, 30000.0)
        value = node.declare_parameter('from_cli', 1.0).value
        assert isinstance(value, float) and value == 30000.0  # a change applies to later declarations
    finally:
        node.destroy_node()


def test_time_source_follows_clock_and_drives_other_nodes_clocks(context: Context) -> None:
    sim = [Parameter('use_sim_time', value=True)]
    first = Node('rclpy_private_first', context=context, parameter_overrides=sim)
    other = Node('rclpy_private_other', context=context, parameter_overrides=sim)
    feeder = rclpy.create_node('rclpy_private_clock', context=context)
    executor = SingleThreadedExecutor(context=context)
    try:
        source, own = time_source(first), time_source(other)
        assert source is not None and own is not None and source is not own
        assert source.ros_time_is_active and own.ros_time_is_active
        own.detach_node()
        source.attach_clock(other.get_clock())
        assert other.get_clock().clock_type == ClockType.ROS_TIME
        for node in (first, other, feeder):
            executor.add_node(node)
        pub = feeder.create_publisher(Clock, '/clock', CLOCK_QOS)
        _matched(pub)
        msg = Clock()
        msg.clock.sec = 1234
        end = time.monotonic() + 10.0
        while other.get_clock().now().nanoseconds != 1234 * 10**9:
            assert time.monotonic() < end, 'the other node\'s clock never followed /clock'
            pub.publish(msg)
            executor.spin_once(timeout_sec=0.05)
        assert first.get_clock().now().nanoseconds == 1234 * 10**9
        assert other.get_clock().now().nanoseconds == 1234 * 10**9
    finally:
        executor.shutdown(timeout_sec=0.1)
        for node in (first, other, feeder):
            node.destroy_node()


def test_no_private_attribute_reads_as_none() -> None:
    assert time_source(object()) is None  # type: ignore[arg-type]
    assert parameter_overrides(object()) is None  # type: ignore[arg-type]
