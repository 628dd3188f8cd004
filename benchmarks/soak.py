"""Soak benchmark: an hour of simulated dig-lift-dump cycles through `payload_pipeline` over DDS.

`soak(machine_yaml, params_yaml, hours=1.0, rate=10.0, seed=...)`:

1. simulates `hours` of the cycles scenario in one run (`simulation.simulator.simulate`: one true
   machine, consistent increasing times; its truth holds every lift);
2. starts `payload_pipeline` as a child process on a private ROS domain with `use_sim_time`;
3. publishes the five contract topics from this process, in log-time order, at `rate` x their pace,
   with /clock before every pressure message (as `excavator-payload replay` does), the serialized
   messages encoded one second of bag at a time (no per-message Python encoding,
   no bag file in between);
4. samples the pipeline's resident memory (psutil RSS) as it goes;
5. returns the figures: RSS after `warmup_s` of bag vs at the end (growth), the lifts reported
   against the true ones (matched in time: misses, duplicates, phantoms, weight errors), messages
   sent vs received by the pipeline (its /diagnostics), what the nodes counted as bad or faulty,
   and whether the publisher kept the pace.

    python benchmarks/soak.py --out out/soak [--hours 1] [--rate 10] [--seed 31]

writes OUT/soak.json (and OUT/live_params.yaml when --params is not given: identified from the
shipped empty-bucket bags) and prints a summary. `make bench` runs it (`benchmarks/bench.py
--soak-hours`).
"""
from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import psutil
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu
from std_msgs.msg import Float64, Float64MultiArray

from excavator_payload.bags import encode_clock, encode_imus, encode_pressures, s_to_ns
from excavator_payload.live.processes import NodeProcesses, private_domain
from excavator_payload.live.replay import Pacer, wait_for_subscribers
from excavator_payload.live.session import Session
from excavator_payload.machine import load_machine
from excavator_payload.nodes.diagnostics import key_values, level_name
from excavator_payload.nodes.params import OUR_TOPICS
from excavator_payload.nodes.qos import CLOCK_PUBLISH_QOS, LIFT_QOS, PUBLISH_QOS, TOTAL_QOS
from excavator_payload.simulation.simulator import Options, simulate
from excavator_payload.topics import Topics
from live_bench import MACHINE, live_params

PAYLOAD_KG = 800.0
WINDOW_S = 1.0
"""Bag seconds encoded at a time (a few ms of work: the pace barely stalls)."""
RSS_EVERY_S = 2.0
"""Wall seconds between RSS samples."""
START_TIMEOUT_S = 45.0
LIFT_SLACK_S = 4.0
"""A reported lift (the interval the estimator weighed it over, from its log line) matches the true
lift it overlaps, allowing it to start up to this after the true end."""


def _log(msg: str) -> None:
    sys.stderr.write(f'[soak] {msg}\n')
    sys.stderr.flush()


class _Session(Session):
    """This process's rclpy side: publishers of the five topics and /clock; lifts, totals,
    diagnostics."""

    def __init__(self, domain: int) -> None:
        super().__init__(domain, 'excavator_payload_soak')
        topics = Topics()
        self.topics = ([topics.imu(n) for n in ('cabin', 'boom', 'stick', 'bucket')]
                       + [topics.pressures])
        self.pubs = [self.node.create_publisher(Imu, t, PUBLISH_QOS) for t in self.topics[:4]]
        self.pubs.append(self.node.create_publisher(Float64MultiArray,
                                                    self.topics[4], PUBLISH_QOS))
        self.clock = self.node.create_publisher(Clock, '/clock', CLOCK_PUBLISH_QOS)
        self.lifts: list[float] = []
        self.totals: list[float] = []

        def on_lift(msg: Float64) -> None:
            self.lifts.append(msg.data)

        def on_total(msg: Float64) -> None:
            self.totals.append(msg.data)

        self.node.create_subscription(Float64, OUR_TOPICS['topics.lift'], on_lift, LIFT_QOS)
        self.node.create_subscription(Float64, OUR_TOPICS['topics.truck_total'], on_total,
                                      TOTAL_QOS)
        self.listen_diagnostics()
        self.start()


def _window(result: Any, a_ns: int, b_ns: int, copies: dict[str, np.ndarray] | None = None
            ) -> tuple[np.ndarray, np.ndarray, list[bytes], np.ndarray]:
    """The messages with log time in [a, b): times [ns], topic index (0-3 IMUs, 4 pressures), CDR
    bytes, and how many times each is sent (`copies` per stream name, 'pressures' for the
    pressures; 1 without); in log-time order, IMUs before pressures at equal times (as
    bags.write_bag orders them)."""
    times, which, raws, counts = [], [], [], []
    streams = [(name, result.imus[name]) for name in ('cabin', 'boom', 'stick', 'bucket')]
    for k, (name, s) in enumerate([*streams, ('pressures', result.pressures)]):
        t = s_to_ns(s.t_log)
        i = slice(*np.searchsorted(t, [a_ns, b_ns]))
        times.append(t[i])
        which.append(np.full(t[i].shape, k))
        counts.append(np.ones(t[i].shape, dtype=np.int64) if copies is None else copies[name][i])
        raws += (encode_pressures(s.data[i]) if k == 4 else
                 encode_imus(s.t_stamp[i], s.quat[i], s.gyro[i], s.accel[i], f'imu_{name}'))
    times_a, which_a = np.concatenate(times), np.concatenate(which)
    order = np.lexsort((which_a, times_a))
    return times_a[order], which_a[order], [raws[k] for k in order], np.concatenate(counts)[order]


LIFT_LINE = re.compile(r'lift \d+: (-?[\d.]+) ± [\d.]+ kg \((-?[\d.]+)\S(-?[\d.]+) s[,)]')
"""The estimator's log line per lift: mass, start and end of the interval it was weighed over
[s]."""


def _match_lifts(truth: list[dict], reported: list[tuple[float, float, float]]) -> dict[str, Any]:
    """Reported lifts (start, end, kg: the intervals they were weighed over) against the true ones
    (start, end: from leaving the dig to the start of the dump), matched by overlap."""
    hits: list[list[float]] = [[] for _ in truth]
    phantoms = []
    starts = np.array([lift['start'] for lift in truth])
    for a, b, kg in reported:
        k = int(np.searchsorted(starts, b, side='right')) - 1
        if k >= 0 and a <= truth[k]['end'] + LIFT_SLACK_S and b >= truth[k]['start']:
            hits[k].append(kg)
        else:
            phantoms.append(round(a, 2))
    errors = [100.0 * (h[0] - lift['mass_kg']) / lift['mass_kg']
              for h, lift in zip(hits, truth, strict=True) if h]
    return {
        'true': len(truth), 'reported': len(reported),
        'matched': sum(1 for h in hits if h), 'missed': sum(1 for h in hits if not h),
        'duplicates': sum(len(h) - 1 for h in hits if len(h) > 1), 'phantoms': len(phantoms),
        'phantom_starts_s': phantoms[:20],
        'missed_starts_s': [round(lift['start'], 2)
                            for h, lift in zip(hits, truth, strict=True) if not h][:20],
        'error_percent': {'mean_abs': float(np.mean(np.abs(errors))) if errors else None,
                          'max_abs': float(np.max(np.abs(errors))) if errors else None,
                          'mean': float(np.mean(errors)) if errors else None},
    }


def soak(machine_yaml: str | os.PathLike[str], params_yaml: str | os.PathLike[str],
         hours: float = 1.0, rate: float = 10.0, seed: int = 31, warmup_s: float = 300.0,
         domain: int | None = None, log: Callable[[str], None] = _log) -> dict[str, Any]:
    """Run the soak (see the module docstring); the figures as a dict (JSON-ready)."""
    machine = load_machine(machine_yaml)
    duration = float(hours) * 3600.0
    started = time.monotonic()
    log(f'simulating {duration:.0f} s of cycles (seed {seed})')
    result = simulate(machine, 'cycles', PAYLOAD_KG, seed, Options(duration=duration))
    truth = result.record['lifts']
    sim_s = time.monotonic() - started
    log(f'{len(truth)} true lifts; simulated in {sim_s:.0f} s')
    logs = [s.t_log for s in result.imus.values()] + [result.pressures.t_log]
    t_first = int(min(s_to_ns(t[:1])[0] for t in logs))
    t_last = int(max(s_to_ns(t[-1:])[0] for t in logs))
    domain = private_domain(161) if domain is None else domain
    session = _Session(domain)
    nodes = NodeProcesses(machine_yaml, params_yaml, domain, pipeline=True, sim_time=True)
    sent = np.zeros(5, dtype=np.int64)
    rss: list[tuple[float, float]] = []
    try:
        proc = start_pipeline(nodes, session)
        log(f'payload_pipeline up (pid {proc.pid}); playing at {rate:g}x')
        me = psutil.Process()
        cpu0 = (proc.cpu_times(), me.cpu_times(), time.monotonic())
        clock_pub = session.clock
        pacer = Pacer(rate, min_sleep_s=0.002)
        wall0 = time.monotonic()
        next_rss = 0.0
        a = t_first
        while a <= t_last:
            b = a + int(WINDOW_S * 1e9)
            times, which, raws, _ = _window(result, a, b)
            pubs = session.pubs
            for t, k, raw in zip(times.tolist(), which.tolist(), raws, strict=True):
                pacer.wait(t)
                if k == 4:
                    clock_pub.publish(encode_clock(t))
                pubs[k].publish(raw)
                sent[k] += 1
            now = time.monotonic()
            if now >= next_rss:
                rss.append(((b - t_first) * 1e-9, proc.memory_info().rss / 2**20))
                next_rss = now + RSS_EVERY_S
            if int((b - t_first) * 1e-9) % 600 < WINDOW_S:
                log(f'{(b - t_first) * 1e-9:5.0f} s of bag played, RSS {rss[-1][1]:.1f} MiB')
            a = b
        played_s = time.monotonic() - wall0
        behind_max = pacer.behind_max_s
        cpu1 = (proc.cpu_times(), me.cpu_times(), time.monotonic())
        cpu = {name: 100.0 * (b.user + b.system - a.user - a.system) / (cpu1[2] - cpu0[2])
               for name, a, b in (('payload_pipeline', cpu0[0], cpu1[0]),
                                  ('publisher (this process)', cpu0[1],
                                     cpu1[1]))}
        load = os.getloadavg()[0]
        rss.append((duration, proc.memory_info().rss / 2**20))
        latest = session.settled(settle_s=3.0)
        rss.append((duration, proc.memory_info().rss / 2**20))
        alive, codes, output = nodes.finish()
    finally:
        nodes.close()
        session.close()
    return _figures(locals())


def start_pipeline(nodes: NodeProcesses, session: _Session) -> psutil.Process:
    """Start the pipeline and wait until it subscribes to every topic the session publishes."""
    nodes.start()
    if not wait_for_subscribers([*session.pubs, session.clock], START_TIMEOUT_S, nodes.alive,
                                settle_s=0.5):
        raise RuntimeError(f'payload_pipeline did not come up:\n{nodes.output()}')
    return psutil.Process(nodes.pids[0])


def _figures(v: dict[str, Any]) -> dict[str, Any]:
    session, rss, rate, duration, warmup_s = (v['session'], v['rss'], v['rate'],
                                              v['duration'], v['warmup_s'])
    kv = {name.rsplit('/', 1)[-1]: key_values(s) for name, s in v['latest'].items()}
    levels = {name.rsplit('/', 1)[-1]: level_name(s) for name, s in v['latest'].items()}
    ingest, est = kv.get('sensor_ingest', {}), kv.get('payload_estimator', {})
    topics = session.topics
    messages = {t: {'sent': int(n), 'received': int(ingest.get(f'received {t}', -1))}
                for t, n in zip(topics, v['sent'], strict=True)}
    lost = sum(m['sent'] - m['received'] for m in messages.values())
    after = [m for t, m in rss if t >= warmup_s] or [m for _, m in rss]
    logged = [(float(a), float(b), float(kg)) for kg, a, b in LIFT_LINE.findall(v['output'])]
    lifts = _match_lifts(v['truth'], logged)
    lifts['published'] = len(session.lifts)
    lifts['published_equal_logged'] = ([round(kg, 1) for kg in session.lifts]
                                       == [round(kg, 1) for _, _, kg in logged])
    total = session.totals[-1] if session.totals else None
    return {
        'hours': duration / 3600.0, 'rate': rate, 'seed': v['seed'], 'payload_kg': PAYLOAD_KG,
        'simulate_s': v['sim_s'], 'play_wall_s': v['played_s'], 'nominal_wall_s': duration / rate,
        'publisher_behind_max_s': v['behind_max'], 'effective_rate': duration / v['played_s'],
        'cpu_percent_of_one_core': v['cpu'], 'load_average_1min': v['load'],
        'cores': os.cpu_count(), 'rss_mib': {'after_warmup': after[0], 'end': after[-1],
                                             'growth': after[-1] - after[0],
                    'max': max(m for _, m in rss), 'warmup_s': warmup_s,
                    'series': [(round(t), round(m, 2)) for t, m in rss[::max(len(rss) // 60, 1)]]},
        'lifts': lifts,
        'truck_total_kg': total, 'sum_of_lifts_kg': float(sum(session.lifts)),
        'messages': messages, 'messages_lost': lost,
        'estimator': {k: est.get(k) for k in ('lifts', 'lifts_dropped', 'faults',
                                              'invalid_samples_in', 'errors', 'bad_messages')},
        'bad': {name: {k: x for k, x in values.items() if k.startswith('bad ')}
                for name, values in kv.items()},
        'faults': {name: values.get('faults', '') for name, values in kv.items()},
        'errors': {name: values.get('errors') for name, values in kv.items()},
        'levels': levels,
        'alive': v['alive'], 'exit_codes': v['codes'],
        'tracebacks': v['output'].count('Traceback'),
    }


def summary(fig: dict[str, Any]) -> str:
    lifts, rss = fig['lifts'], fig['rss_mib']
    err = lifts['error_percent']
    return '\n'.join([
        f"soak: {fig['hours']:g} h of cycles at {fig['rate']:g}x through payload_pipeline "
        f"({fig['play_wall_s']:.0f} s wall, nominal {fig['nominal_wall_s']:.0f} s; "
        f"publisher at most "
        f"{fig['publisher_behind_max_s']:.3f} s behind, {fig['effective_rate']:.2f}x overall); "
        f"CPU % of one core: "
        + ', '.join(f'{k} {c:.0f}' for k, c in fig['cpu_percent_of_one_core'].items())
        + f"; load average {fig['load_average_1min']:.1f} on {fig['cores']} cores",
        f"  RSS {rss['after_warmup']:.1f} MiB after {rss['warmup_s']:g} s of bag -> "
        f"{rss['end']:.1f} MiB at the end: "
        f"growth {rss['growth']:+.2f} MiB (max {rss['max']:.1f})",
        f"  lifts: {lifts['reported']} reported, {lifts['true']} true: "
        f"{lifts['matched']} matched, "
        f"{lifts['missed']} missed, {lifts['duplicates']} duplicated, "
        f"{lifts['phantoms']} phantom; "
        + (f"weight error mean |{err['mean_abs']:.2f}| %, max |{err['max_abs']:.2f}| %"
           if err['mean_abs'] is not None
           else 'no weights'),
        f"  messages: {sum(m['sent'] for m in fig['messages'].values())} sent, "
        f"{fig['messages_lost']} lost; "
        f"estimator faults: {fig['estimator'].get('faults') or 'none'}; dropped lifts "
        f"{fig['estimator'].get('lifts_dropped')}; errors {fig['errors']}",
    ])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='python benchmarks/soak.py',
                                     description='Soak: simulated hours of cycles through '
                                                 'payload_pipeline over DDS; '
                                     'memory growth and lifts reported vs true.',
                                     epilog='example: python benchmarks/soak.py --out '
                                            'out/soak --hours 1 '
                                     '--rate 10')
    parser.add_argument('--out', required=True, metavar='DIR')
    parser.add_argument('--machine', default=None, metavar='M.yaml',
                        help='default: the shipped machine')
    parser.add_argument('--params', default=None, metavar='PARAMS.yaml',
                        help='identified model (default: identify from the shipped '
                             'empty-bucket bags)')
    parser.add_argument('--hours', type=float, default=1.0)
    parser.add_argument('--rate', type=float, default=10.0)
    parser.add_argument('--seed', type=int, default=31)
    parser.add_argument('--warmup', type=float, default=300.0, metavar='S',
                        help='bag seconds before the RSS baseline')
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.params:
        params = Path(args.params)
    else:
        params = live_params(out)
    fig = soak(args.machine or MACHINE, params, args.hours, args.rate, args.seed, args.warmup)
    (out / 'soak.json').write_text(json.dumps(fig, indent=1) + '\n')
    print(summary(fig))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
