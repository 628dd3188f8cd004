"""The live part of the demo: a bag weighed by the real nodes over DDS, watched by the monitor.

`run_live_demo` starts `payload_pipeline` as a child process on a private ROS
domain (with `use_sim_time`), replays the bag through it in this process at
`rate` × its pace (with /clock, so the nodes see the recorded times), shows
the monitor's line view on `out`, waits until the pipeline has drained its
inputs, stops it and returns the lifts it published.
"""
from __future__ import annotations

import os
import threading
import time
from pathlib import Path
from typing import TextIO

from excavator_payload.nodes.diagnostics import key_values, statuses
from excavator_payload.nodes.params import OUR_TOPICS, absolute
from excavator_payload.nodes.processes import NodeProcesses, private_domain

SETTLE_S = 2.5
MAX_DRAIN_S = 60.0
START_TIMEOUT_S = 30.0


def _received(state_statuses: dict, node: str, topic: str) -> int | None:
    status = state_statuses.get(f'excavator_payload/{node}')
    if status is None:
        return None
    value = key_values(status).get(f'received {topic}')
    return int(value) if value is not None else None


def run_live_demo(machine_yaml: str | os.PathLike[str], params_yaml: str | os.PathLike[str],
                  bag: str | os.PathLike[str], rate: float, out: TextIO, pipeline: bool = True,
                  domain: int | None = None) -> list[float]:
    """Weigh `bag` live through the node executables; returns the lift masses [kg] they published."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    from excavator_payload.nodes.common import DIAGNOSTICS_QOS, DIAGNOSTICS_TOPIC
    from excavator_payload.nodes.monitor import MonitorNode, View
    from excavator_payload.nodes.replay import BagReplay

    domain = private_domain(11) if domain is None else domain
    out.write(f'live: {"payload_pipeline" if pipeline else "three nodes"} on ROS domain {domain}, '
              f'replaying {Path(bag).name} at {rate:g}x\n')
    out.flush()
    context = Context()
    rclpy.init(args=[], context=context, domain_id=domain)
    executor = SingleThreadedExecutor(context=context)
    monitor = MonitorNode(context=context)
    replay_node = rclpy.create_node('excavator_payload_demo_replay', context=context)
    arrays: list = []
    monitor.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, arrays.append, DIAGNOSTICS_QOS)
    executor.add_node(monitor)
    nodes = NodeProcesses(machine_yaml, params_yaml, domain, pipeline=pipeline, sim_time=True)
    try:
        nodes.start()
        replay = BagReplay(replay_node, bag, rate)
        if not replay.wait_for_subscribers(START_TIMEOUT_S) or not nodes.alive():
            raise RuntimeError(f'the nodes did not come up:\n{nodes.output()}')
        view = View(out, lines=True, interval=max(1.0, 2.0 / rate))
        done = threading.Event()
        thread = threading.Thread(target=lambda: (replay.play(), done.set()), daemon=True)
        thread.start()
        while not done.is_set():
            executor.spin_once(timeout_sec=0.05)
            view.update(monitor.state, time.monotonic())
        _drain(executor, monitor, view, arrays)
        view.update(monitor.state, time.monotonic(), force=True)
        lifts = list(monitor.state.lifts)
        out.write(f'live: {len(lifts)} lifts, truck total {monitor.state.truck_line()}\n')
        out.flush()
        return lifts
    finally:
        nodes.close()
        executor.shutdown(timeout_sec=0.1)
        monitor.destroy_node()
        replay_node.destroy_node()
        rclpy.try_shutdown(context=context)


def _drain(executor, monitor, view, arrays: list) -> None:
    """Spin until the estimator has taken everything the torque node published (or nothing moves)."""
    end = time.monotonic() + MAX_DRAIN_S
    last, still_since = None, time.monotonic()
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
        view.update(monitor.state, time.monotonic())
        latest = statuses(arrays)
        got = _received(latest, 'payload_estimator', absolute(OUR_TOPICS['topics.joint_torques']))
        if got != last:
            last, still_since = got, time.monotonic()
        elif time.monotonic() - still_since > SETTLE_S and got is not None:
            return
