"""The live part of the demo: a bag weighed by the real nodes over DDS, watched by the monitor.

`run_live_demo` starts `payload_pipeline` as a child process on a private ROS
domain (with `use_sim_time`), replays the bag through it in this process at
`rate` × its pace (with /clock, so the nodes see the recorded times), shows
the monitor's line view on `out`, waits until the pipeline has drained its
inputs, stops it and returns the lifts it published.

The pipeline's production log is the demo's own (`production_log`, the demo
command's `OUT/production.db`), made afresh for every run (the previous
run's file is removed first): the same bag replayed again would otherwise be
lifts the log holds already, which the estimator does not publish twice.
Without a path it is a temporary one, removed at the end.
"""
from __future__ import annotations

import os
import threading
import time
from pathlib import Path
from typing import TextIO

from excavator_payload.live.processes import NodeProcesses, private_domain
from excavator_payload.live.replay import BagReplay
from excavator_payload.live.session import Session
from excavator_payload.nodes.diagnostics import key_values, statuses
from excavator_payload.nodes.monitor import MonitorNode, View
from excavator_payload.nodes.params import OUR_TOPICS, absolute

SETTLE_S = 2.5
MAX_DRAIN_S = 60.0
START_TIMEOUT_S = 30.0


def _received(state_statuses: dict, node: str, topic: str) -> int | None:
    status = state_statuses.get(f'excavator_payload/{node}')
    if status is None:
        return None
    value = key_values(status).get(f'received {topic}')
    return int(value) if value is not None else None


def fresh_log(path: str | os.PathLike[str]) -> Path:
    """Remove a demo's production log of an earlier run (the file, its WAL, shared memory and
    lock), so that this run starts a new one at `path`."""
    for suffix in ('', '-wal', '-shm', '.lock'):
        Path(f'{os.fspath(path)}{suffix}').unlink(missing_ok=True)
    return Path(path)


def run_live_demo(machine_yaml: str | os.PathLike[str], params_yaml: str | os.PathLike[str],
                  bag: str | os.PathLike[str], rate: float, out: TextIO, pipeline: bool = True,
                  domain: int | None = None,
                  production_log: str | os.PathLike[str] | None = None) -> list[float]:
    """Weigh `bag` live through the node executables; returns the lift masses [kg] they
    published. `production_log`: the estimator's log, made afresh (None: a temporary one)."""
    domain = private_domain(11) if domain is None else domain
    log = fresh_log(production_log) if production_log is not None else None
    out.write(f'live: {"payload_pipeline" if pipeline else "three nodes"} on ROS domain {domain}, '
              f'replaying {Path(bag).name} at {rate:g}x\n')
    if log is not None:
        out.write(f'live: production log {log} (new for this run; `excavator-payload records '
                  f'list --log {log}`)\n')
    out.flush()
    session = Session(domain, 'excavator_payload_demo_replay')
    monitor = session.add(MonitorNode(context=session.context))
    session.listen_diagnostics()
    executor = session.executor
    nodes = NodeProcesses(machine_yaml, params_yaml, domain, pipeline=pipeline, sim_time=True,
                          production_log=log)
    try:
        nodes.start()
        replay = BagReplay(session.node, bag, rate)
        if not replay.wait_for_subscribers(START_TIMEOUT_S) or not nodes.alive():
            raise RuntimeError(f'the nodes did not come up:\n{nodes.output()}')
        view = View(out, lines=True, interval=max(1.0, 2.0 / rate))
        done = threading.Event()

        def play() -> None:
            replay.play()
            done.set()

        thread = threading.Thread(target=play, daemon=True)
        thread.start()
        while not done.is_set():
            executor.spin_once(timeout_sec=0.05)
            view.update(monitor.state, time.monotonic())
        _drain(executor, monitor, view, session.diagnostics)
        view.update(monitor.state, time.monotonic(), force=True)
        lifts = list(monitor.state.lifts)
        out.write(f'live: {len(lifts)} lifts, truck total {monitor.state.truck_line()}\n')
        out.flush()
        return lifts
    finally:
        nodes.close()
        session.close()


def _drain(executor, monitor, view, arrays: list) -> None:
    """Spin until the estimator has taken everything the torque node published (or nothing
    moves)."""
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
