"""What the three nodes share: the base node and the process entry point (QoS: nodes/qos.py).

`PayloadNode` declares and validates the machine and the common parameters,
owns the node's `Health`, its `InputMux` (inputs drained in reception order)
and the /diagnostics timer (on the steady clock, so it ticks in sim time too),
and guards run-time parameter changes. `run_nodes` is every executable's
main: one `LeanExecutor` for the given node classes, one line on stderr and
exit 1 when a node cannot start, a quiet exit on Ctrl-C.
"""
from __future__ import annotations

import gc
import itertools
import re
import sys
import time
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rclpy.subscription import Subscription
from rclpy.utilities import try_shutdown

from excavator_payload.errors import UserError, one_line
from excavator_payload.machine import Machine
from excavator_payload.nodes.chain import JointBlock
from excavator_payload.nodes.diagnostics import Extra, Health
from excavator_payload.nodes.inputs import InputMux, ReceiveClock
from excavator_payload.nodes.params import (
    StartupError,
    check_number,
    check_parameter_files,
    declare_machine,
    declare_number,
    guard_changes,
)
from excavator_payload.nodes.qos import CLOCK_QOS, DIAGNOSTICS_QOS
from excavator_payload.nodes.rclpy_private import take, time_source, wait_set, wants_info

DIAGNOSTICS_TOPIC = '/diagnostics'
"""Absolute, as ROS tools (rqt_robot_monitor, the aggregator) expect it."""
RESET_SERVICE = 'excavator/payload/reset_truck'
"""Relative: /excavator/payload/reset_truck in the root namespace, moved by a namespace."""


_NAMESPACE = re.compile(r'^(/[A-Za-z_][A-Za-z0-9_]*)+$|^/$')


def checked_namespace(text: str) -> str:
    """A ROS namespace as a command line gives it ('site1' or '/site1/a'), fully qualified;
    UserError (usage) naming the rule if it is not one."""
    namespace = '/' + text.strip().strip('/') if text.strip() not in ('', '/') else '/'
    if not _NAMESPACE.match(namespace):
        raise UserError(f'--namespace: {text!r} is not a ROS namespace (names of letters, '
                        'digits and _ separated by /, none starting with a digit)', 2)
    return namespace


def status_name(node: str, namespace: str = '/') -> str:
    """The /diagnostics status name of one of the suite's nodes: `excavator_payload/<node>` in
    the root namespace, `excavator_payload/site1/<node>` under /site1 (/diagnostics is shared
    by every suite)."""
    inner = namespace.strip('/')
    return f'excavator_payload/{inner}/{node}' if inner else f'excavator_payload/{node}'


class PayloadNode(Node):
    """Base of the three nodes; subclasses declare parameters (`setup`) and inputs and outputs
    (`connect`).

    chained: the node takes its input from the node before it in the pipeline in process
    (`receive`, a `chain.JointBlock` per tick) instead of subscribing to that node's topic; a
    node with a `downstream` hands its output on (`hand_over`) and publishes it only while
    something else listens (`listened`). See `nodes/chain.py`.
    """

    def __init__(self, name: str, chained: bool = False, **kwargs: Any) -> None:
        overrides = [Parameter('start_type_description_service', value=False)] + list(
            kwargs.pop('parameter_overrides', None) or [])
        super().__init__(name, parameter_overrides=overrides, **kwargs)
        self.chained = chained
        self.downstream: PayloadNode | None = None
        self._resolved: dict[str, str] = {}
        try:
            self.machine: Machine = declare_machine(self)
            self.stale_timeout_s = declare_number(
                self, 'stale_timeout_s', 0.5, 0.001, 3600.0,
                'an input with no message for this long is reported stale on /diagnostics [s]')
            self.diagnostics_period_s = declare_number(
                self, 'diagnostics_period_s', 1.0, 0.01, 3600.0,
                'period of the /diagnostics status [s]')
            self.setup()
        except StartupError:
            self.destroy_node()
            raise
        sim = bool(self.get_parameter('use_sim_time').value)
        status = status_name(name, self.get_namespace()).removeprefix('excavator_payload/')
        self.health = Health(status, self.machine.name, self.stale_timeout_s,
                             extra=self.extra_status)
        self.mux = InputMux(self, ReceiveClock(sim and self.receive_times),
                            self._batch, self.health)
        if sim and self.receive_times and not chained:
            self.mux.add_clock(CLOCK_QOS)
            self.health.before_clock = lambda: self.mux.before_clock
        self.connect()
        self.health.inputs = self.mux.data_inputs()
        self._diagnostics = self.publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, DIAGNOSTICS_QOS)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._diag_timer = self.create_timer(self.diagnostics_period_s, self._publish_diagnostics,
                                             clock=self._steady)
        guard_changes(self, {
            'stale_timeout_s': (lambda v: check_number(v, 0.001, 3600.0), self._set_stale),
            'diagnostics_period_s': (lambda v: check_number(v, 0.01, 3600.0), self._set_period),
        } | self.live_parameters())

    receive_times = True
    """Whether the node stamps its inputs with their receive times (then, in sim time, it follows
    /clock)."""
    tick_s = 0.0
    """If positive, none of the node's inputs wakes the executor: it takes them every tick_s
    (`LeanExecutor.ticking`)."""

    def setup(self) -> None:
        """Declare the node's own parameters (may raise StartupError)."""

    def connect(self) -> None:
        """Create the node's subscriptions (through self.mux), publishers and services."""

    def on_batch(self) -> None:
        """Process what the input handlers collected."""

    def on_block(self, block: JointBlock) -> None:
        """Collect a block handed over by the node before this one (chained)."""
        raise NotImplementedError(f'{self.get_name()} takes no block')

    def receive(self, block: JointBlock) -> None:
        """A block from the node before this one in the pipeline: counted on the linked input,
        collected (`on_block`) and processed (`on_batch`)."""
        self.mux.linked_received(len(block))
        self.health.guarded('input', self.on_block, block)
        self._batch()

    def hand_over(self, topic: str, block: JointBlock) -> None:
        """Give this tick's output, which the node publishes on `topic` when `listened`, to the
        next node of the pipeline, if there is one."""
        if self.downstream is not None and len(block):
            self.count_published(topic, len(block), handed_over=True)
            self.downstream.receive(block)

    def listened(self, publisher: Any) -> bool:
        """Whether to publish on an intermediate topic: always, unless the output is handed over
        in process; then while some subscription outside this process listens."""
        return self.downstream is None or publisher.get_subscription_count() > 0

    def extra_status(self) -> Extra:
        return Extra()

    def live_parameters(self) -> dict[str,
                                      tuple[Callable[[Any], str | None], Callable[[Any], None]]]:
        return {}

    def publisher(self, msg_type: type, topic: str, qos: QoSProfile):
        """A publisher without rclpy's default QoS-event handlers: every waitable costs each
        executor wake-up."""
        return self.create_publisher(msg_type, topic, qos,
                                     event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))

    def count_published(self, topic: str, n: int = 1, handed_over: bool = False) -> None:
        """Count n messages published on `topic` (or samples handed over in process for it),
        under its fully qualified name."""
        name = self._resolved.get(topic)
        if name is None:
            name = self._resolved[topic] = self.resolve_topic_name(topic)
        (self.health.handed_over if handed_over else self.health.published)[name] += n

    def _batch(self) -> None:
        self.health.guarded('processing', self.on_batch)

    def _set_stale(self, value: Any) -> None:
        self.stale_timeout_s = float(value)
        self.health.stale_timeout_s = float(value)

    def _set_period(self, value: Any) -> None:
        self.diagnostics_period_s = float(value)
        self.destroy_timer(self._diag_timer)
        self._diag_timer = self.create_timer(float(value), self._publish_diagnostics,
                                             clock=self._steady)

    def _publish_diagnostics(self) -> None:
        self.health.guarded('diagnostics', self._diagnostics_now)

    def _diagnostics_now(self) -> None:
        self.mux.poll()
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [self.health.status()]
        self._diagnostics.publish(msg)


class LeanExecutor(SingleThreadedExecutor):
    """A SingleThreadedExecutor whose data path skips rclpy's per-wake-up bookkeeping.

    Measured here, rclpy's executor costs 0.33 ms of CPU per wake-up for one
    subscription and 0.7 ms for three nodes with their parameter services: more
    than a pressure sample's whole numpy work in some nodes. So subscriptions
    that wake the executor are waited on through one plain rcl wait set and their
    callbacks called directly; every `FULL_SPIN_S` one ordinary `spin_once` serves
    timers, services (parameters, reset) and everything else, so those answer within
    that period. `ticking`: nodes whose inputs wake nothing and are taken every
    `PayloadNode.tick_s` instead (the sensor ingest: a block of the samples that
    arrived meanwhile per pass, one wake-up per tick instead of one per pressure
    message).
    """

    FULL_SPIN_S = 0.1

    def __init__(self, ticking: Sequence[PayloadNode] = (), **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.ticking = list(ticking)
        self._next_full = 0.0
        self._next_tick = 0.0
        self._subs: list[Subscription] = []
        self._wait_set: Any = None

    def spin_once(self, timeout_sec: float | None = None) -> None:
        now = time.monotonic()
        if now >= self._next_full:
            self._next_full = now + self.FULL_SPIN_S
            super().spin_once(timeout_sec=0.0)
            self._subs = [s for node in self.get_nodes() for s in node.subscriptions
                          if self.can_execute(s)]
            self._wait_set = None
        elif not self.ticking or now < self._next_tick:
            due = min(self._next_full, self._next_tick) if self.ticking else self._next_full
            wait = due - now
            if timeout_sec is not None and timeout_sec >= 0:
                wait = min(wait, timeout_sec)
            self._wait_data(wait)
        if self.ticking and time.monotonic() >= self._next_tick:
            tick, now = min(node.tick_s for node in self.ticking), time.monotonic()
            self._next_tick += tick
            if self._next_tick <= now:  # the first tick, or one late by a whole period
                self._next_tick = now + tick
            for node in self.ticking:
                node.mux.poll()

    def _wait_data(self, wait_s: float) -> None:
        if not self._subs:
            time.sleep(wait_s)
            return
        if self._wait_set is None:
            self._wait_set = wait_set(len(self._subs), self.context)
        ws = self._wait_set
        with ExitStack() as stack:
            for sub in self._subs:
                stack.enter_context(sub.handle)
            ws.clear_entities()
            for sub in self._subs:
                ws.add_subscription(sub.handle)
            ws.wait(int(wait_s * 1e9))
            ready = ws.get_ready_entities('subscription')
            taken = []
            for sub in self._subs:
                if sub.handle.pointer in ready:
                    got = take(sub)
                    if got is not None:
                        taken.append((sub, got))
        for sub, (msg, info) in taken:
            if wants_info(sub):
                sub.callback(msg, info)
            else:
                sub.callback(msg)


NodeFactory = Callable[..., Node]


def run_nodes(prog: str, factories: Sequence[NodeFactory], args: Sequence[str] | None = None,
              chained: bool = False) -> int:
    """Start the nodes in one executor and spin; exit 1 with one line if one cannot start.

    chained: the nodes form a pipeline in this order, each handing its output to the next in
    process (see `PayloadNode`).
    """
    argv = list(sys.argv if args is None else args)
    try:
        check_parameter_files(argv)
    except StartupError as exc:
        sys.stderr.write(f'{prog}: error: {exc}\n')
        return 1
    try:
        rclpy.init(args=argv)
    except Exception as exc:  # noqa: BLE001 - rcl reports a bad --params-file here
        sys.stderr.write(f'{prog}: error: {one_line(exc)}\n')
        return 1
    nodes: list[Node] = []
    executor = LeanExecutor()
    try:
        for k, factory in enumerate(factories):
            nodes.append(factory(chained=chained and k > 0) if chained else factory())
        executor.ticking = [n for n in nodes if isinstance(n, PayloadNode) and n.tick_s > 0]
        if chained:
            for before, after in itertools.pairwise(nodes):
                if isinstance(before, PayloadNode) and isinstance(after, PayloadNode):
                    before.downstream = after
            _share_time_source(nodes[0], nodes[1:])
        for node in nodes:
            executor.add_node(node)
        gc.collect()
        gc.freeze()
        executor.spin()
    except StartupError as exc:
        sys.stderr.write(f'{prog}: error: {exc}\n')
        return 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown(timeout_sec=0.1)
        for node in nodes:
            node.destroy_node()
        try_shutdown()
    return 0


def _share_time_source(first: Node, others: Sequence[Node]) -> None:
    """In sim time, one /clock subscription for the nodes of one process, not one each.

    Every node's rclpy TimeSource follows /clock; in the pipeline that is three Python
    callbacks per clock message (one per pressure message of a replay). The others' clocks
    are driven by the first node's TimeSource instead.
    """
    source = time_source(first)
    if source is None or not source.ros_time_is_active:
        return
    for node in others:
        own = time_source(node)
        if own is not None and own.ros_time_is_active:
            own.detach_node()
            source.attach_clock(node.get_clock())
