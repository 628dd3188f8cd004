"""`excavator-payload monitor`: a live terminal view of the weighing.

Subscribes `/excavator/payload/mass`, `lift`, `truck_total` (transient local:
the monitor sees the last lifts and total even when started late) and
`/diagnostics`. Shows the current mass, each lift as it is weighed, the
truck's total against its target (from the estimator's /diagnostics) with
the remaining loadable mass, and each node's status. The default view is
redrawn in place with ANSI escapes; `--lines` (or a stdout that is no
terminal) prints plain lines instead: one per lift and per total change, and
a status line every `--interval` seconds. It exits on Ctrl-C or after `--duration` seconds.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field
from typing import Any, TextIO

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.utilities import try_shutdown
from std_msgs.msg import Float64

from excavator_payload.errors import UserError
from excavator_payload.nodes.common import DIAGNOSTICS_TOPIC, checked_namespace, status_name
from excavator_payload.nodes.diagnostics import key_values, level_name
from excavator_payload.nodes.params import OUR_TOPICS
from excavator_payload.nodes.qos import DIAGNOSTICS_QOS, LIFT_QOS, MASS_QOS, TOTAL_QOS

ESTIMATOR_STATUS = 'excavator_payload/payload_estimator'
"""The estimator's status name in the root namespace (see `status_name`)."""
CLEAR = '\x1b[H\x1b[2J'


def _kg(value: float | None) -> str:
    return '—' if value is None or not math.isfinite(value) else f'{value:,.1f} kg'


def _number(text: str | None) -> float | None:
    try:
        return float(text) if text not in (None, '') else None
    except ValueError:
        return None


@dataclass
class MonitorState:
    """What the monitor knows, from the messages it received."""

    mass_kg: float | None = None
    mass_at: float | None = None
    lifts: list[float] = field(default_factory=list)
    truck_total_kg: float | None = None
    statuses: dict[str, tuple[str, str]] = field(default_factory=dict)
    estimator: dict[str, str] = field(default_factory=dict)
    events: list[str] = field(default_factory=list)
    namespace: str = '/'
    """Only the statuses of the suite under this namespace are shown ('/': every status)."""

    @property
    def target_kg(self) -> float | None:
        return _number(self.estimator.get('truck_target_kg'))

    @property
    def remaining_kg(self) -> float | None:
        target = self.target_kg
        if not target or self.truck_total_kg is None:
            return None
        return target - self.truck_total_kg

    def on_mass(self, kg: float, now: float) -> None:
        self.mass_kg, self.mass_at = kg, now

    def on_lift(self, kg: float) -> None:
        self.lifts.append(kg)
        self.events.append(f'lift {len(self.lifts)}: {_kg(kg)}')

    def on_total(self, kg: float) -> None:
        if self.truck_total_kg is not None and kg == 0.0 and self.truck_total_kg != 0.0:
            self.events.append(f'new truck (previous total {_kg(self.truck_total_kg)})')
        self.truck_total_kg = kg
        self.events.append(f'truck {self.truck_line()}')

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        estimator = status_name('payload_estimator', self.namespace)
        prefix = estimator.rsplit('/', 1)[0] + '/'
        for status in msg.status:
            if self.namespace != '/' and not status.name.startswith(prefix):
                continue
            self.statuses[status.name] = (level_name(status), status.message)
            if status.name == estimator:
                self.estimator = key_values(status)

    def truck_line(self) -> str:
        line = _kg(self.truck_total_kg)
        target = self.target_kg
        if target:
            remaining = self.remaining_kg
            line += f' of {_kg(target)}'
            if remaining is not None:
                line += (f', remaining {_kg(remaining)}' if remaining >= 0
                         else f', OVER by {_kg(-remaining)}')
        return line

    def status_line(self, now: float) -> str:
        fresh = self.mass_at is not None and now - self.mass_at < 1.0
        state = self.estimator.get('state', '?')
        health = ', '.join(f'{name.rsplit("/", 1)[-1]} {level}'
                           for name, (level, _) in sorted(self.statuses.items()))
        return (f'mass {_kg(self.mass_kg) if fresh else "—"} | {state} | lifts '
                f'{len(self.lifts)} | '
                f'truck {self.truck_line()} | {health or "no /diagnostics yet"}')

    def render(self, now: float) -> str:
        fresh = self.mass_at is not None and now - self.mass_at < 1.0
        lines = ['excavator_payload monitor (Ctrl-C to quit)', '',
                 f'  current mass   {_kg(self.mass_kg) if fresh else "— (no valid estimate)"}',
                 f'  estimator      {self.estimator.get("state", "?")}',
                 f'  truck total    {self.truck_line()}', '', '  lifts']
        lines += [f'    {k:3d}  {_kg(kg)}' for k, kg in enumerate(self.lifts[-15:],
                                                                  max(len(self.lifts) - 14, 1))]
        if not self.lifts:
            lines.append('    (none yet)')
        lines += ['', '  nodes']
        for name, (level, message) in sorted(self.statuses.items()):
            lines.append(f'    {name.rsplit("/", 1)[-1]:<20} {level:<6} {message}')
        if not self.statuses:
            lines.append('    (no /diagnostics yet)')
        return '\n'.join(lines)


class MonitorNode(Node):
    """Feeds a MonitorState from the suite's outputs."""

    def __init__(self, state: MonitorState | None = None, **kwargs: Any) -> None:
        """kwargs go to rclpy's Node (context, namespace, ...)."""
        super().__init__('excavator_payload_monitor', **kwargs)
        self.state = state if state is not None else MonitorState(namespace=self.get_namespace())
        self.create_subscription(Float64, OUR_TOPICS['topics.mass'], self._mass, MASS_QOS)
        self.create_subscription(Float64, OUR_TOPICS['topics.lift'], self._lift, LIFT_QOS)
        self.create_subscription(Float64, OUR_TOPICS['topics.truck_total'], self._total,
                                 TOTAL_QOS)
        self.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self.state.on_diagnostics,
                                 DIAGNOSTICS_QOS)

    def _mass(self, msg: Float64) -> None:
        self.state.on_mass(msg.data, time.monotonic())

    def _lift(self, msg: Float64) -> None:
        self.state.on_lift(msg.data)

    def _total(self, msg: Float64) -> None:
        self.state.on_total(msg.data)


class View:
    """Writes the state to a terminal: redrawn in place, or as lines."""

    def __init__(self, out: TextIO, lines: bool, interval: float) -> None:
        self.out, self.lines, self.interval = out, lines, interval
        self._next = 0.0
        self._shown = 0

    def update(self, state: MonitorState, now: float, force: bool = False) -> None:
        if self.lines:
            for event in state.events[self._shown:]:
                self.out.write(f'{time.strftime("%H:%M:%S")} {event}\n')
            self._shown = len(state.events)
            if now >= self._next or force:
                self.out.write(f'{time.strftime("%H:%M:%S")} {state.status_line(now)}\n')
                self._next = now + self.interval
            self.out.flush()
        elif now >= self._next or force:
            self.out.write(CLEAR + state.render(now) + '\n')
            self.out.flush()
            self._next = now + min(self.interval, 0.2)


def run_monitor(node: MonitorNode, executor, out: TextIO, lines: bool, duration: float | None,
                interval: float = 1.0, stop=None) -> MonitorState:
    """Spin `executor` (holding `node`) and show the view until duration, Ctrl-C or `stop()` is
    true."""
    view = View(out, lines, interval)
    end = None if duration is None else time.monotonic() + duration
    try:
        while (end is None or time.monotonic() < end) and not (stop is not None and stop()):
            executor.spin_once(timeout_sec=0.05)
            view.update(node.state, time.monotonic())
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    view.update(node.state, time.monotonic(), force=True)
    return node.state


EXAMPLE = """examples:
  excavator-payload monitor                      # in-place view while payload_pipeline runs
  excavator-payload monitor --lines --duration 60 > weighing.log
"""


def register(sub: argparse._SubParsersAction, help: str) -> None:
    p = sub.add_parser('monitor', help=help,
                       description='Live terminal view of the payload nodes: current mass, each '
                       'lift, the truck total against its target and the remaining mass, node '
                       'health. Ctrl-C quits.',
                       epilog=EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--lines', action='store_true',
                   help='plain lines instead of an in-place ANSI view')
    p.add_argument('--duration', type=float, default=None, metavar='S',
                   help='quit after S seconds')
    p.add_argument('--interval', type=float, default=1.0, metavar='S',
                   help='status line period in --lines mode')
    p.add_argument('--namespace', default='/', metavar='NS',
                   help='the namespace the nodes run under (default: the root namespace)')
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UserError('--duration must be a positive number of seconds', 2)
    if not (math.isfinite(args.interval) and args.interval > 0):
        raise UserError('--interval must be a positive number of seconds', 2)
    namespace = checked_namespace(args.namespace)
    context = Context()
    rclpy.init(args=[], context=context)
    executor = SingleThreadedExecutor(context=context)
    node = MonitorNode(context=context, namespace=namespace)
    executor.add_node(node)
    try:
        run_monitor(node, executor, sys.stdout, args.lines or not sys.stdout.isatty(),
                    args.duration, args.interval)
    finally:
        executor.shutdown(timeout_sec=0.1)
        node.destroy_node()
        try_shutdown(context=context)
    return 0
