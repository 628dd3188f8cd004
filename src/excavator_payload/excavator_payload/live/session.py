"""The other side of DDS: a private rclpy context with its nodes and their executor.

The live demo, a benchmark or a test drives the nodes under test from its own process: it
publishes their inputs and listens to their outputs while its main thread keeps the pace.
`Session` owns the context (on a given ROS_DOMAIN_ID, nothing global touched), its nodes, and the
executor, spun in a daemon thread from `start()` (or by the caller's own loop), and gathers
`/diagnostics` when asked.
"""
from __future__ import annotations

import threading
import time
from typing import Any, TypeVar

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.utilities import try_shutdown

from excavator_payload.nodes.common import DIAGNOSTICS_TOPIC
from excavator_payload.nodes.diagnostics import key_values, statuses
from excavator_payload.nodes.qos import DIAGNOSTICS_QOS

N = TypeVar('N', bound=Node)


class Session:
    """rclpy context on `domain` with one node per name (`self.nodes`; `self.node` is the first),
    spun by a SingleThreadedExecutor in a daemon thread from `start()` until `close()` (or by the
    caller, `self.executor.spin_once`, without `start()`)."""

    def __init__(self, domain: int, *names: str) -> None:
        self.context = Context()
        rclpy.init(args=[], context=self.context, domain_id=domain)
        self.nodes = [rclpy.create_node(name, context=self.context) for name in names]
        self.node = self.nodes[0]
        self.executor = SingleThreadedExecutor(context=self.context)
        for node in self.nodes:
            self.executor.add_node(node)
        self.diagnostics: list = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)

    def _spin(self) -> None:
        while not self._stop.is_set():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - shutdown races end the thread
                return

    def start(self) -> Session:
        self._thread.start()
        return self

    def add(self, node: N) -> N:
        """Spin `node` (created on `self.context`) with the others, and destroy it on `close()`."""
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def listen_diagnostics(self) -> None:
        """Keep every DiagnosticArray published on /diagnostics in `self.diagnostics`."""
        self.node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self.diagnostics.append,
                                      DIAGNOSTICS_QOS)

    def settled(self, settle_s: float = 2.5, timeout_s: float = 60.0) -> dict[str, Any]:
        """The latest status per node once the nodes' `received ...` counts stopped changing for
        settle_s."""
        end = time.monotonic() + timeout_s
        last, since = None, time.monotonic()
        while time.monotonic() < end:
            latest = statuses(list(self.diagnostics))
            counts = {name: {k: v for k, v in key_values(s).items() if k.startswith('received ')}
                      for name, s in latest.items()}
            if counts != last:
                last, since = counts, time.monotonic()
            elif time.monotonic() - since > settle_s and latest:
                return latest
            time.sleep(0.1)
        return statuses(list(self.diagnostics))

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self.executor.shutdown(timeout_sec=0.1)
        for node in self.nodes:
            node.destroy_node()
        try_shutdown(context=self.context)
