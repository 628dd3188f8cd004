"""Live figures of the node suite over real DDS, for the bench: latency, CPU, message loss.

Each function starts the installed executables as child processes on a
private ROS domain, replays a bag through them from this process and returns
a dict of figures (the bench prints them):

- `latency`: from each pressure message to the next `/excavator/payload/mass`
  message (both their DDS reception times here), mean / p50 / p99 / max in
  ms, `payload_pipeline` at 1×, the replay a process of its own as
  `ros2 bag play` would be. By default with /clock and use_sim_time: live on
  the wall clock a replay (or a sensor) that stalls for more than three
  periods (15 ms) opens a gap in the time base, the derivative filter
  restarts and no mass comes for 0.25 s, which this figure would count as
  latency. Use a bag in which the estimate stays valid throughout (the
  shipped static_empty: rest poses and moves, no contact).
- `cpu`: CPU use of `payload_pipeline`, or of the three separate nodes,
  while the bag plays at 1× real time (psutil, % of one core), and this
  machine's load average meanwhile (other work on the machine inflates it).
- `loss`: the bag replayed at `rate` × (5 by default) into the pipeline with
  use_sim_time; per topic what the replay sent against what the nodes
  received (their /diagnostics key/values), and per internal hop what one
  node published against what the next received.

`live_params` identifies the model these runs (and the soak) start the nodes with.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import psutil
from std_msgs.msg import Float64, Float64MultiArray

from excavator_payload.analytical import identify_analytical
from excavator_payload.derivatives import SavitzkyGolay
from excavator_payload.identification import identify
from excavator_payload.live.processes import (
    NODE_EXECUTABLES,
    PIPELINE,
    NodeProcesses,
    executable,
    private_domain,
    ros_env,
)
from excavator_payload.live.replay import BagReplay
from excavator_payload.live.session import Session
from excavator_payload.machine import load_machine
from excavator_payload.nodes.diagnostics import key_values
from excavator_payload.nodes.params import INPUT_TOPICS, OUR_TOPICS, absolute
from excavator_payload.nodes.qos import MASS_QOS, SENSOR_QOS
from excavator_payload.records import load_record
from excavator_payload.yamlio import write_parameter_file

PACKAGE = Path(__file__).resolve().parents[1] / 'src' / 'excavator_payload'
"""The package's source tree: its shipped machine files and bags."""
MACHINE = PACKAGE / 'config' / 'machine.yaml'
BAGS = PACKAGE / 'bags'
START_TIMEOUT_S = 30.0
WARMUP_S = 3.0


def live_params(tmp: Path, machine_yaml: Path = MACHINE) -> Path:
    """PARAMS.yaml (both models) identified from the shipped empty-bucket bags, for the DDS
    figures."""
    machine = load_machine(machine_yaml)
    filt = SavitzkyGolay()
    static, dynamic = [load_record(machine, BAGS / 'static_empty', filt)], \
        [load_record(machine, BAGS / 'dynamic_empty', filt)]
    ident = identify(machine, static, dynamic, filt.window_s, filt.order, log=lambda m: None)
    analytical, _ = identify_analytical(machine, static, dynamic, log=lambda m: None)
    params = tmp / 'live_params.yaml'
    write_parameter_file(params, ident.model.to_parameters() | analytical.to_parameters())
    return params


def _replay(session: Session, bag: str | os.PathLike[str], rate: float, clock: bool,
            on_sent: Callable[[str, int], None] | None = None, nodes: NodeProcesses | None = None):
    replay = BagReplay(session.nodes[1], bag, rate, clock=clock)
    if (not replay.wait_for_subscribers(START_TIMEOUT_S)
        or (nodes is not None and not nodes.alive())):
        raise RuntimeError('the nodes did not come up'
                           + ('' if nodes is None else f':\n{nodes.output()}'))
    return replay


def latency(machine_yaml: str | os.PathLike[str], params_yaml: str | os.PathLike[str],
            bag: str | os.PathLike[str], duration_s: float | None = 30.0,
            domain: int | None = None, sim_time: bool = True, rate: float = 1.0,
            shared_core: bool = False) -> dict[str, Any]:
    """Pressure message → next mass message, with payload_pipeline and the replay (at `rate` ×,
    in sim time unless 1×) as child processes.

    Both ends are DDS reception times in this process (the rmw's received_timestamp,
    taken by its receive thread), of the pressure messages and of the mass messages.
    shared_core: the pipeline is pinned to one core together with a process that keeps it
    busy at the same priority, as on a kit computer whose other nodes share its core.
    """
    domain = private_domain(21) if domain is None else domain
    session = Session(domain, 'excavator_payload_bench_listener', 'excavator_payload_bench_replay')
    pressures: list[int] = []
    masses: list[int] = []

    def stamp(into: list[int]) -> Callable:
        return lambda _msg, info: into.append(int(info['received_timestamp']) or time.time_ns())

    session.node.create_subscription(Float64MultiArray, INPUT_TOPICS['topics.pressures'],
                                     stamp(pressures),
                                         SENSOR_QOS, raw=True)
    session.node.create_subscription(Float64, OUR_TOPICS['topics.mass'], stamp(masses), MASS_QOS)
    nodes = NodeProcesses(machine_yaml, params_yaml, domain, pipeline=True, sim_time=sim_time)
    replay = busy = None
    load0 = os.getloadavg()[0]
    try:
        nodes.start()
        if shared_core:
            busy = _share_core(nodes.pids)
        session.start()
        clock = [] if sim_time else ['--no-clock']
        replay = subprocess.Popen([executable('excavator-payload'), 'replay', os.fspath(bag),
                                   *clock, '--rate', str(rate), '--wait', str(START_TIMEOUT_S),
                                   '--quiet'],
                                  env=ros_env(domain), stdout=subprocess.DEVNULL,
                                  stderr=subprocess.PIPE, text=True)
        deadline = (time.monotonic() + START_TIMEOUT_S
                    + (duration_s if duration_s is not None else 1e9))
        want = None if duration_s is None else int(duration_s * 200 * rate)
        while (replay.poll() is None and time.monotonic() < deadline
               and (want is None or len(pressures) < want)):
            time.sleep(0.1)
        _stop(replay)
        # the nodes work off what the replay sent last: the estimator flushes a held block after
        # two FLUSH_S ticks of its timer, which the executor serves one callback per 0.1 s spin
        time.sleep(1.5)
    finally:
        if replay is not None:
            _stop(replay)
        if busy is not None:
            busy.kill()
            busy.wait()
        nodes.close()
        session.close()
    figures = _latency_figures(np.array(sorted(pressures), dtype=np.int64),
                               np.array(sorted(masses), dtype=np.int64))
    return figures | {'load_average': (load0 + os.getloadavg()[0]) / 2, 'cores': os.cpu_count(),
                      'sim_time': sim_time, 'rate': rate, 'shared_core': shared_core}


BUSY_LOOP = 'import os, sys\nos.sched_setaffinity(0, {int(sys.argv[1])})\nwhile True:\n    pass'


def _share_core(pids: list[int]) -> subprocess.Popen:
    """Pin these processes (every thread) to this process's last core and start a busy loop on
    it (the caller kills it)."""
    core = max(os.sched_getaffinity(0))
    for pid in pids:
        for task in Path(f'/proc/{pid}/task').iterdir():
            os.sched_setaffinity(int(task.name), {core})
    return subprocess.Popen([sys.executable, '-c', BUSY_LOOP, str(core)])


def _stop(replay: subprocess.Popen) -> None:
    """Interrupt the replay as Ctrl-C would, kill it if it does not end."""
    if replay.poll() is not None:
        return
    replay.send_signal(signal.SIGINT)
    try:
        replay.wait(timeout=5)
    except subprocess.TimeoutExpired:
        replay.kill()
        replay.wait()


def _latency_figures(sent: np.ndarray, received: np.ndarray) -> dict[str, Any]:
    """From each pressure message (sent, ns) to the next mass message (received, ns), in ms.

    Pressure messages before the first mass (the filter and the short window filling)
    are left out; `pressures_without_mass` counts those after it that no mass followed
    (the last ones before the input stopped, were they not flushed). A mass message
    comes once per processed block, so several pressure messages share the next one.
    """
    if received.size == 0 or sent.size == 0:
        return {'samples': 0, 'pressure_messages': int(sent.size),
                'mass_messages': int(received.size)}
    sent = sent[max(int(np.searchsorted(sent, received[0])) - 1, 0):]
    nxt = np.searchsorted(received, sent, side='right')
    has = nxt < received.size
    lat = (received[nxt[has]] - sent[has]) * 1e-6
    masses = int(received.size - np.searchsorted(received, sent[0]))
    return {'samples': int(lat.size), 'pressure_messages': int(sent.size), 'mass_messages': masses,
            'pressures_without_mass': int(np.count_nonzero(~has)),
            'mean_ms': float(np.mean(lat)) if lat.size else None,
            'p50_ms': float(np.percentile(lat, 50)) if lat.size else None,
            'p99_ms': float(np.percentile(lat, 99)) if lat.size else None,
            'max_ms': float(np.max(lat)) if lat.size else None}


def cpu(machine_yaml: str | os.PathLike[str], params_yaml: str | os.PathLike[str],
        bag: str | os.PathLike[str], pipeline: bool = True, duration_s: float = 30.0,
        domain: int | None = None, rate: float = 1.0) -> dict[str, Any]:
    """CPU use (% of one core) of the pipeline or the three nodes while the bag plays at `rate` ×
    (in sim time, with /clock, unless 1×), from WARMUP_S until the bag ends or duration_s."""
    domain = private_domain(31 if pipeline else 41) if domain is None else domain
    nodes = NodeProcesses(machine_yaml, params_yaml, domain, pipeline=pipeline,
                          sim_time=rate != 1.0)
    return _cpu_of(nodes, PIPELINE if pipeline else 'three nodes', bag, duration_s, domain, rate)


FLOOR = Path(__file__).resolve().parent / 'reception_floor.py'


def floor(machine_yaml: str | os.PathLike[str], params_yaml: str | os.PathLike[str],
          bag: str | os.PathLike[str], mode: str = 'take', duration_s: float = 30.0,
          domain: int | None = None) -> dict[str, Any]:
    """`cpu` of benchmarks/reception_floor.py `mode` at 1×: the pipeline's reception alone
    (`take`), with the decoding, checks and pairing (`pair`), or the three nodes' hops without
    their physics (`hops`), started as the nodes are."""
    domain = private_domain(36) if domain is None else domain
    hops = mode == 'hops'
    nodes = NodeProcesses(machine_yaml, params_yaml, domain, pipeline=not hops, sim_time=False)
    nodes.commands = [[sys.executable, str(FLOOR), mode, *([name] if hops else []), *cmd[1:]]
                      for name, cmd in zip(nodes.names, nodes.commands, strict=True)]
    return _cpu_of(nodes, f'reception floor ({mode})', bag, duration_s, domain, 1.0)


def _cpu_of(nodes: NodeProcesses, setup: str, bag: str | os.PathLike[str], duration_s: float,
            domain: int, rate: float) -> dict[str, Any]:
    session = Session(domain, 'excavator_payload_bench_listener', 'excavator_payload_bench_replay')
    sim = rate != 1.0
    figures: dict[str, Any] = {'setup': setup, 'rate': rate}
    try:
        nodes.start()
        session.start()
        replay = _replay(session, bag, rate, clock=sim, nodes=nodes)
        player = threading.Thread(target=replay.play, daemon=True)
        player.start()
        time.sleep(WARMUP_S)
        procs = [psutil.Process(pid) for pid in nodes.pids]
        before = [p.cpu_times() for p in procs]
        load0, t0 = os.getloadavg()[0], time.monotonic()
        player.join(timeout=duration_s)
        after = [p.cpu_times() for p in procs]
        elapsed = time.monotonic() - t0
        replay.stop.set()
        player.join(timeout=5.0)
        per = {name: 100.0 * ((b.user + b.system) - (a.user + a.system)) / elapsed
               for name, a, b in zip(nodes.names, before, after, strict=True)}
        figures.update(seconds=elapsed, cpu_percent=per, total_percent=sum(per.values()),
                       load_average=(load0 + os.getloadavg()[0]) / 2, cores=os.cpu_count())
    finally:
        nodes.close()
        session.close()
    return figures


def loss(machine_yaml: str | os.PathLike[str], params_yaml: str | os.PathLike[str],
         bag: str | os.PathLike[str], rate: float = 5.0, pipeline: bool = True,
         domain: int | None = None) -> dict[str, Any]:
    """Messages sent by the replay at `rate` vs received by the nodes (their /diagnostics)."""
    domain = private_domain(51) if domain is None else domain
    session = Session(domain, 'excavator_payload_bench_listener', 'excavator_payload_bench_replay')
    session.listen_diagnostics()
    nodes = NodeProcesses(machine_yaml, params_yaml, domain, pipeline=pipeline, sim_time=True)
    try:
        nodes.start()
        session.start()
        replay = _replay(session, bag, rate, clock=True, nodes=nodes)
        started = time.monotonic()
        sent = dict(replay.play())
        played_s = time.monotonic() - started
        latest = session.settled()
    finally:
        nodes.close()
        session.close()
    return _loss_figures(sent, latest, rate, played_s)


def _loss_figures(sent: dict[str, int], latest: dict, rate: float,
                  played_s: float) -> dict[str, Any]:
    kv = {name.rsplit('/', 1)[-1]: key_values(s) for name, s in latest.items()}
    ingest = kv.get('sensor_ingest', {})
    inputs = {}
    for topic, n in sorted(sent.items()):
        got = int(ingest.get(f'received {topic}', 0))
        inputs[topic] = {'sent': n, 'received': got, 'lost': n - got}
    hops = {}
    hop_names = (('topics.joint_states', 'sensor_ingest', 'torque_computation'),
                 ('topics.joint_torques', 'torque_computation', 'payload_estimator'))
    for name, src, dst in hop_names:
        topic = absolute(OUR_TOPICS[name])
        values = kv.get(src, {})
        pub = int(values.get(f'handed_over {topic}', values.get(f'published {topic}', 0)))
        got = int(kv.get(dst, {}).get(f'received {topic}', 0))
        hops[topic] = {'published': pub, 'received': got, 'lost': pub - got}
    pressures = absolute(INPUT_TOPICS['topics.pressures'])
    lost = sum(v['lost'] for v in inputs.values()) + sum(v['lost'] for v in hops.values())
    # the torque node takes the pressures itself when it runs alone (in the pipeline the ingest
    # hands them over with the joint states)
    taken = kv.get('torque_computation', {}).get(f'received {pressures}')
    torque_pressures = None if taken is None else int(taken)
    if torque_pressures is not None:
        lost += sent.get(pressures, 0) - torque_pressures
    return {'rate': rate, 'replay_s': played_s, 'inputs': inputs, 'hops': hops,
            'torque_pressures_received': torque_pressures, 'lost_total': lost,
            'bad': {name: {k: v for k, v in values.items() if k.startswith('bad ')}
                    for name, values in kv.items()},
            'lifts': int(kv.get('payload_estimator', {}).get('lifts', 0))}


__all__ = ['NODE_EXECUTABLES', 'cpu', 'latency', 'loss']
