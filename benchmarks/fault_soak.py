"""Fault soak: an hour of cycles at 10x through `payload_pipeline`, a fault every 30-90 s of bag
and five kill -9 restarts; every lift as published and as logged, against the clean offline run.

`fault_soak(machine_yaml, params_yaml, hours=1.0, rate=10.0, seed=...)`:

1. simulates `hours` of the cycles scenario (one true machine, as `soak.py`) and weighs it offline
   with the same core (`weighing.weigh_record` on the clean streams): the clean run;
2. draws a fault every 30-90 s of bag time from `KINDS` (one pressure channel stuck, all pressures
   NaN, one IMU silent, one IMU's rates stuck, a 10x flood of repeated messages, IMU stamps jumping
   back) and writes it into the streams it publishes (the clean run never sees them);
3. starts `payload_pipeline` (use_sim_time, a private production log) and plays the streams at
   `rate` over DDS with /clock, calling `reset_truck` every `RESET_EVERY` lifts;
4. kills the pipeline with SIGKILL at `kills` random moments, one of them right after a lift was
   written (the kill lands within a few ms of the log's commit), and starts it again at once;
5. then compares: a lift no fault and no restart touched must be published once, logged once, and
   within 1 % of the clean run; a touched one is published flagged (partial, no_tare) or dropped
   by the lift rule, or lost while the pipeline was down; the log must hold exactly the lifts
   published (or, killed between write and publish, restored into the truck); after every restart
   the truck's total must be the log's; RSS growth of the last process after its warm-up.

    python benchmarks/fault_soak.py --out out/fault_soak [--hours 1] [--rate 10] [--seed 41]

writes OUT/fault_soak.json, OUT/production.db (the soak's log: `excavator-payload records`
summarises it) and prints a summary; `make bench` runs it.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import psutil
from rclpy.node import Node
from std_srvs.srv import Trigger

from excavator_payload.bags import BagData, encode_clock, s_to_ns
from excavator_payload.live.processes import NodeProcesses, executable, private_domain
from excavator_payload.live.replay import Pacer
from excavator_payload.machine import load_machine
from excavator_payload.model import load_model
from excavator_payload.nodes.common import RESET_SERVICE
from excavator_payload.nodes.diagnostics import key_values, level_name
from excavator_payload.nodes.params import OUR_TOPICS
from excavator_payload.nodes.qos import LIFT_QOS, TOTAL_QOS
from excavator_payload.production import ProductionReader
from excavator_payload.records import record_of
from excavator_payload.simulation.simulator import Options, simulate
from excavator_payload.weighing import weigh_record
from excavator_payload_msgs.msg import Lift as LiftReport
from excavator_payload_msgs.msg import TruckStatus
from live_bench import MACHINE, live_params
from soak import PAYLOAD_KG, WINDOW_S, _Session, _window, start_pipeline

KINDS = ('stuck_pressure', 'nan_pressures', 'dead_imu', 'stuck_rates', 'flood', 'stamp_jump')
DURATION_S = {'stuck_pressure': 3.0, 'nan_pressures': 0.5, 'dead_imu': 2.0, 'stuck_rates': 3.0,
              'flood': 1.0, 'stamp_jump': 1.0}
IMUS = ('cabin', 'boom', 'stick', 'bucket')
PRESSURE_CHANNELS = ('boom_cap', 'boom_rod', 'stick_cap', 'stick_rod', 'bucket_cap', 'bucket_rod')
FLOOD_COPIES = 10
STAMP_JUMP_S = 30.0
RESET_EVERY = 6
TOUCH_BEFORE_S = 8.0
"""A fault touches a lift from this long before the lift's start (its dig: a fault there flags the
lift partial)..."""
TOUCH_AFTER_S = 9.0
"""...to this long after its end (the dump, the wait and the carry-back tare)."""
DETECT_S = 1.5
"""A fault's effect lasts this long after its end (detection, the filter refilling)."""
DOWN_AFTER_S = 3.0
"""Bag seconds after the restarted pipeline's first output that still count as its restart."""
TRANSPORTS = 'UDPv4'
"""Fast DDS transports of the soak (both sides), as the README's machine procedure sets them for a
weigher a watchdog may kill: with the default shared-memory transport a subscriber restarted after
kill -9 can match its publishers and still receive nothing (eProsima/Fast-DDS#5053, #2811; seen
here once: after the fourth of five restarts no lift was weighed for the rest of the hour)."""
RSS_WARMUP_S = 300.0
RSS_EVERY_S = 2.0
MATCH_SLACK_S = 4.0
RESTORED_LINE = re.compile(r'restored truck (\d+), (\d+) lifts, (-?[\d.]+) kg')
"""The estimator's log line when it restores the truck in progress at start."""
START_LINE = re.compile(r'production log .* truck (\d+) in progress')
"""The estimator's log line at start, once its production log is open."""


def _log(msg: str) -> None:
    sys.stderr.write(f'[fault soak] {msg}\n')
    sys.stderr.flush()


@dataclass(frozen=True)
class Fault:
    """One injected fault over [a, b) s of bag time (relative to the first message)."""

    kind: str
    a: float
    b: float
    target: str = ''


def schedule(duration_s: float, rng: np.random.Generator) -> list[Fault]:
    """A fault every 30-90 s of bag, kinds and targets drawn at random."""
    faults, t = [], float(rng.uniform(30.0, 90.0))
    while t < duration_s - 30.0:
        kind = str(rng.choice(KINDS))
        target = (str(rng.choice(PRESSURE_CHANNELS)) if kind == 'stuck_pressure'
                  else str(rng.choice(IMUS)) if kind in ('dead_imu', 'stuck_rates') else '')
        faults.append(Fault(kind, t, t + DURATION_S[kind], target))
        t += float(rng.uniform(30.0, 90.0))
    return faults


def inject(bag: BagData, faults: list[Fault], t0: float) -> tuple[BagData, dict[str, np.ndarray]]:
    """The streams with the faults written in (copies), and per stream the times each message is
    sent (0: not sent, 1, or FLOOD_COPIES)."""
    imus = {n: replace(s, gyro=s.gyro.copy(), t_stamp=s.t_stamp.copy())
            for n, s in bag.imus.items()}
    pressures = replace(bag.pressures, data=bag.pressures.data.copy())
    copies = {n: np.ones(len(s.t_log), dtype=np.int64) for n, s in imus.items()}
    copies['pressures'] = np.ones(len(pressures.t_log), dtype=np.int64)

    def span(t_log: np.ndarray, f: Fault) -> slice:
        a, b = np.searchsorted(t_log, [t0 + f.a, t0 + f.b])
        return slice(int(a), int(b))

    for f in faults:
        if f.kind == 'stuck_pressure':
            i, ch = span(pressures.t_log, f), PRESSURE_CHANNELS.index(f.target)
            pressures.data[i, ch] = pressures.data[max(i.start - 1, 0), ch]
        elif f.kind == 'nan_pressures':
            pressures.data[span(pressures.t_log, f)] = np.nan
        elif f.kind == 'dead_imu':
            copies[f.target][span(imus[f.target].t_log, f)] = 0
        elif f.kind == 'stuck_rates':
            s = imus[f.target]
            i = span(s.t_log, f)
            s.gyro[i] = s.gyro[max(i.start - 1, 0)]
        elif f.kind == 'flood':
            for name, s in imus.items():
                copies[name][span(s.t_log, f)] = FLOOD_COPIES
            copies['pressures'][span(pressures.t_log, f)] = FLOOD_COPIES
        elif f.kind == 'stamp_jump':
            for s in imus.values():
                s.t_stamp[span(s.t_log, f)] -= STAMP_JUMP_S
    return replace(bag, imus=imus, pressures=pressures), copies


class _FaultSession(_Session):
    """The soak's session, with the lift reports, the truck status and a reset_truck client."""

    def __init__(self, domain: int) -> None:
        super().__init__(domain)
        self.reports: list[dict[str, Any]] = []
        self.statuses: list[tuple[float, int, int, float]] = []
        self.now_bag = 0.0
        node: Node = self.node
        node.create_subscription(LiftReport, OUR_TOPICS['topics.lift_report'], self._report,
                                 LIFT_QOS)
        node.create_subscription(TruckStatus, OUR_TOPICS['topics.truck_status'], self._status,
                                 TOTAL_QOS)
        self.reset = node.create_client(Trigger, RESET_SERVICE)

    def _report(self, m: LiftReport) -> None:
        self.reports.append({'wall': time.monotonic(), 'bag_s': self.now_bag,
                             'truck': m.truck_number, 'lift': m.lift_number,
                             'start': m.start.sec + m.start.nanosec * 1e-9,
                             'end': m.end.sec + m.end.nanosec * 1e-9, 'mass_kg': m.mass_kg,
                             'sigma_kg': m.sigma_kg, 'partial': m.partial,
                             'flags': list(m.flags)})

    def _status(self, m: TruckStatus) -> None:
        self.statuses.append((time.monotonic(), m.truck_number, m.lifts, m.total_kg))


def _touches(windows: list[tuple[float, float]], lift: dict[str, Any]) -> bool:
    a, b = lift['start'] - TOUCH_BEFORE_S, lift['end'] + TOUCH_AFTER_S
    return any(wa < b and wb > a for wa, wb in windows)


def _matches(reported: dict[str, Any], lift: dict[str, Any]) -> bool:
    return bool(reported['start'] <= lift['end'] + MATCH_SLACK_S
                and reported['end'] >= lift['start'])


def fault_soak(machine_yaml: str | os.PathLike[str], params_yaml: str | os.PathLike[str],
               out: Path, hours: float = 1.0, rate: float = 10.0, seed: int = 41, kills: int = 5,
               domain: int | None = None, kill_at: list[float] | None = None,
               log: Callable[[str], None] = _log) -> dict[str, Any]:
    """Run the fault soak (module docstring); the figures as a dict (JSON-ready)."""
    os.environ['FASTDDS_BUILTIN_TRANSPORTS'] = TRANSPORTS
    machine = load_machine(machine_yaml)
    model = load_model(Path(params_yaml), machine.name)
    duration = float(hours) * 3600.0
    rng = np.random.default_rng(seed)
    started = time.monotonic()
    log(f'simulating {duration:.0f} s of cycles (seed {seed})')
    result = simulate(machine, 'cycles', PAYLOAD_KG, seed, Options(duration=duration))
    t0 = float(min(min(s.t_log[0] for s in result.imus.values()), result.pressures.t_log[0]))
    t_end = float(max(max(s.t_log[-1] for s in result.imus.values()), result.pressures.t_log[-1]))
    clean_bag = BagData(Path('simulated'), dict(result.imus), result.pressures, {}, t0, t_end)
    log('weighing the clean run offline')
    clean = list(weigh_record(machine, model, record_of(machine, clean_bag, model.filter)).lifts)
    faults = schedule(duration, rng)
    faulty, copies = inject(clean_bag, faults, t0)
    streams = replace(result, imus=faulty.imus, pressures=faulty.pressures)
    drawn = sorted(float(x) for x in rng.uniform(120.0, duration - 120.0, kills))
    kill_at = drawn if kill_at is None else sorted(kill_at)
    after_write = kill_at[len(kill_at) // 2]
    log(f'{len(clean)} lifts in the clean run (in {time.monotonic() - started:.0f} s); '
        f'{len(faults)} faults; kill -9 at ' + ', '.join(f'{k:.0f}' for k in kill_at)
        + ' s of bag')
    out.mkdir(parents=True, exist_ok=True)
    db = out / 'production.db'
    for stale in (db, Path(f'{db}-wal'), Path(f'{db}-shm')):
        stale.unlink(missing_ok=True)
    domain = private_domain(171) if domain is None else domain
    session = _FaultSession(domain)
    nodes = NodeProcesses(machine_yaml, params_yaml, domain, pipeline=True, sim_time=True,
                          production_log=db, log_dir=out / 'logs')
    restarts: list[dict[str, Any]] = []
    rss: list[tuple[float, float, int]] = []
    resets = 0
    try:
        proc = start_pipeline(nodes, session)
        log(f'payload_pipeline up; playing at {rate:g}x')
        pacer = Pacer(rate, min_sleep_s=0.002)
        next_rss, pending, armed = 0.0, list(kill_at), -1
        reset_at = RESET_EVERY
        first_ns, end_ns = int(s_to_ns(np.array([t0]))[0]), int(s_to_ns(np.array([t_end]))[0])
        a = first_ns
        while a <= end_ns:
            b = a + int(WINDOW_S * 1e9)
            times, which, raws, counts = _window(streams, a, b, copies)
            for t, k, raw, n in zip(times.tolist(), which.tolist(), raws, counts.tolist(),
                                    strict=True):
                pacer.wait(t)
                if k == 4:
                    session.clock.publish(encode_clock(t))
                for _ in range(n):
                    session.pubs[k].publish(raw)
                if armed >= 0 and len(session.reports) > armed:
                    armed = -1
                    restarts.append(_restart(nodes, session, db, (t - first_ns) * 1e-9, True))
                    proc = psutil.Process(nodes.pids[0])
            bag_s = (b - first_ns) * 1e-9
            session.now_bag = bag_s
            if pending and bag_s >= pending[0]:
                if pending.pop(0) == after_write:
                    armed = len(session.reports)
                else:
                    restarts.append(_restart(nodes, session, db, bag_s, False))
                    proc = psutil.Process(nodes.pids[0])
            if len(session.reports) >= reset_at and session.reset.service_is_ready():
                session.reset.call_async(Trigger.Request())
                resets += 1
                reset_at = len(session.reports) + RESET_EVERY
            now = time.monotonic()
            if now >= next_rss:
                with contextlib.suppress(psutil.Error):
                    rss.append((bag_s, proc.memory_info().rss / 2**20, len(restarts)))
                next_rss = now + RSS_EVERY_S
            if int(bag_s) % 600 < WINDOW_S:
                log(f'{bag_s:5.0f} s of bag played; {len(session.reports)} lifts published, '
                    f'{len(restarts)} restarts')
            a = b
        played_s = time.monotonic() - started
        behind_max = pacer.behind_max_s
        latest = session.settled(settle_s=3.0)
        rss.append((duration, proc.memory_info().rss / 2**20, len(restarts)))
        alive, codes, output = nodes.finish()
    finally:
        nodes.close()
        session.close()
    return _figures(locals())


def _restart(nodes: NodeProcesses, session: _FaultSession, db: Path, bag_s: float,
             after_write: bool) -> dict[str, Any]:
    """kill -9 the pipeline, note what its log holds of the truck, start it again."""
    reports = len(session.reports)
    nodes.kill(0)
    with ProductionReader(db) as reader:
        truck = reader.current_truck()
    nodes.restart(0)
    when = ' right after a lift was written' if after_write else ''
    _log(f'kill -9 at {bag_s:.0f} s of bag{when}'
         f' (truck {truck.number}: {len(truck.lifts)} lifts, {truck.total_kg:.1f} kg in the log); '
         'restarted')
    return {'bag_s': bag_s, 'wall': time.monotonic(), 'after_write': after_write,
            'reports_before': reports, 'log_truck': truck.number,
            'log_lifts': len(truck.lifts), 'log_total_kg': truck.total_kg}


def _figures(v: dict[str, Any]) -> dict[str, Any]:
    session, restarts, faults = v['session'], v['restarts'], v['faults']
    t0, duration = v['t0'], v['duration']
    clean = [{'start': lift.start - t0, 'end': lift.end - t0, 'mass_kg': lift.mass_kg}
             for lift in v['clean']]
    reports = [{**r, 'start': r['start'] - t0, 'end': r['end'] - t0} for r in session.reports]
    restored = []
    for r, said in zip(restarts, _restored(v['output'])[1:], strict=False):
        r['restored'] = said
        restored.append(said['truck'] == r['log_truck'] and said['lifts'] == r['log_lifts']
                        and abs(said['total_kg'] - r['log_total_kg']) < 0.06)
    windows = [(f.a, f.b + DETECT_S) for f in faults]
    downs = [(r['bag_s'], r['bag_s'] + _down_s(session, r)) for r in restarts]
    counts = {'untouched': 0, 'touched_by_fault': 0, 'touched_by_restart': 0}
    outcome = {'published_once_within_1pct': 0, 'untouched_missed': 0, 'untouched_off_1pct': 0,
               'untouched_flagged': 0, 'published_flagged': 0, 'published_unflagged': 0,
               'not_published': 0, 'duplicated': 0}
    touched_errors: list[float] = []
    untouched_not_ok: list[dict[str, Any]] = []
    errors, used = [], set()
    for lift in clean:
        mine = [k for k, r in enumerate(reports) if _matches(r, lift)]
        used.update(mine)
        by_fault, by_restart = _touches(windows, lift), _touches(downs, lift)
        if by_restart:
            counts['touched_by_restart'] += 1
        elif by_fault:
            counts['touched_by_fault'] += 1
        else:
            counts['untouched'] += 1
        if len(mine) > 1:
            outcome['duplicated'] += 1
        touched = by_fault or by_restart
        if not mine:
            outcome['not_published' if touched else 'untouched_missed'] += 1
            if not touched:
                untouched_not_ok.append({**_rounded(lift), 'published': None})
            continue
        r = reports[mine[0]]
        flagged = r['partial'] or 'no_tare' in r['flags']
        err = 100.0 * (r['mass_kg'] - lift['mass_kg']) / lift['mass_kg']
        if touched:
            outcome['published_flagged' if flagged else 'published_unflagged'] += 1
            touched_errors.append(err)
            continue
        errors.append(err)
        if flagged or abs(err) > 1.0:
            outcome['untouched_flagged' if flagged else 'untouched_off_1pct'] += 1
            untouched_not_ok.append({**_rounded(lift), 'published': {
                'mass_kg': round(r['mass_kg'], 1), 'error_percent': round(err, 2),
                'partial': r['partial'], 'flags': r['flags']}})
        else:
            outcome['published_once_within_1pct'] += 1
    phantoms = [round(r['start'], 1) for k, r in enumerate(reports) if k not in used]
    timeline: list[tuple[Any, ...]] = []
    last: dict[str, tuple[str, str]] = {}
    for array in session.diagnostics:
        for st in array.status:
            name = st.name.rsplit('/', 1)[-1]
            now = (level_name(st), st.message)
            if last.get(name) != now:
                last[name] = now
                stamp = array.header.stamp.sec + array.header.stamp.nanosec * 1e-9
                timeline.append((round(stamp - t0, 1) if stamp > 0 else None, name, *now))
    for bad in untouched_not_ok:  # what the nodes said meanwhile (the status changes)
        a, b = bad['start'] - TOUCH_BEFORE_S, bad['end'] + TOUCH_AFTER_S
        bad['status'] = sorted({f'{name} {level}: {message}'[:160]
                                for t, name, level, message in timeline
                                if t is not None and a <= t <= b and level != 'OK'})
    log = _log_figures(v['db'], session.reports)
    starts = [0.0] + [r['bag_s'] for r in restarts]
    lives = [[m for t, m, k in v['rss'] if k == n and t >= starts[n] + RSS_WARMUP_S]
             for n in range(len(starts))]
    longest = max(range(len(lives)), key=lambda n: len(lives[n]))
    rss = lives[longest] or [m for _, m, k in v['rss'] if k == longest]
    est = v['output']
    return {
        'hours': duration / 3600.0, 'rate': v['rate'], 'seed': v['seed'],
        'wall_s': v['played_s'], 'publisher_behind_max_s': v['behind_max'],
        'fastdds_builtin_transports': TRANSPORTS,
        'load_average_1min': os.getloadavg()[0], 'faults': len(faults),
        'fault_kinds': {k: sum(1 for f in faults if f.kind == k) for k in KINDS},
        'kills': len(restarts), 'kills_after_a_write': sum(r['after_write'] for r in restarts),
        'restored_as_logged': sum(restored), 'restarts': restarts, 'truck_resets': v['resets'],
        'clean_lifts': len(clean), 'lifts': counts, 'outcome': outcome,
        'published': len(reports), 'phantoms': phantoms,
        'untouched_error_percent': _abs_stats(errors), 'untouched_not_ok': untouched_not_ok,
        'touched_published_error_percent': _abs_stats(touched_errors),
        'log': log, 'rss_mib': {'first': rss[0], 'end': rss[-1], 'growth': rss[-1] - rss[0],
                                'process': longest, 'warmup_s': RSS_WARMUP_S,
                                'series': [(round(t, 1), round(m, 2)) for t, m, k in v['rss']
                                           if k == longest]},
        'alive': v['alive'], 'exit_codes': v['codes'], 'tracebacks': est.count('Traceback'),
        'status_changes': timeline,
        'last_status': {name.rsplit('/', 1)[-1]: {'level': level_name(st), 'message': st.message,
                                                  **key_values(st)}
                        for name, st in v['latest'].items()},
    }


def _rounded(lift: dict[str, Any]) -> dict[str, Any]:
    """A clean lift's times [s of bag] and mass, rounded for the figures."""
    return {'start': round(lift['start'], 1), 'end': round(lift['end'], 1),
            'clean_kg': round(lift['mass_kg'], 1)}


def _restored(output: str) -> list[dict[str, Any]]:
    """Per start of the estimator, the truck it took up from the production log."""
    starts = list(START_LINE.finditer(output))
    ends = [m.start() for m in starts[1:]] + [len(output)]
    out = []
    for here, end in zip(starts, ends, strict=True):
        line = RESTORED_LINE.search(output, here.end(), end)
        out.append({'truck': int(here.group(1)),
                    'lifts': 0 if line is None else int(line.group(2)),
                    'total_kg': 0.0 if line is None else float(line.group(3))})
    return out


def _abs_stats(errors: list[float]) -> dict[str, float | None]:
    return {'mean_abs': float(np.mean(np.abs(errors))) if errors else None,
            'max_abs': float(np.max(np.abs(errors))) if errors else None}


def _down_s(session: _FaultSession, restart: dict[str, Any]) -> float:
    """Bag seconds from the kill until the restarted pipeline's first truck status, and some."""
    first = next((s for s in session.statuses if s[0] > restart['wall']), None)
    wall = 30.0 if first is None else first[0] - restart['wall']
    return wall * 10.0 + DOWN_AFTER_S


def _log_figures(db: Path, reports: list[dict[str, Any]]) -> dict[str, Any]:
    """The log against what was published: the lifts it holds, those published, duplicates."""
    with ProductionReader(db) as reader:
        trucks = reader.trucks()
        verified = reader.verify()
    logged = [(t.number, lift.number, round(lift.mass_kg, 3)) for t in trucks for lift in t.lifts]
    published = [(r['truck'], r['lift'], round(r['mass_kg'], 3)) for r in reports]
    keys = [(t.number, round(lift.start_s, 6), round(lift.end_s, 6)) for t in trucks
            for lift in t.lifts]
    return {'trucks': len(trucks), 'lifts': len(logged),
            'published_and_logged': len(set(logged) & set(published)),
            'published_not_logged': len(set(published) - set(logged)),
            'logged_not_published': len(set(logged) - set(published)),
            'duplicated': len(keys) - len(set(keys)),
            'verify_ok': verified.ok, 'records': verified.records, 'head': verified.head,
            'problem': None if verified.problem is None else str(verified.problem)}


def summary(fig: dict[str, Any]) -> str:
    lifts, out, log = fig['lifts'], fig['outcome'], fig['log']
    err = fig['untouched_error_percent']
    return '\n'.join([
        f"fault soak: {fig['hours']:g} h of cycles at {fig['rate']:g}x, {fig['faults']} faults "
        f"({', '.join(f'{k} {n}' for k, n in fig['fault_kinds'].items())}), "
        f"{fig['kills']} kill -9 "
        f"({fig['kills_after_a_write']} right after a write), {fig['truck_resets']} truck resets; "
        f"{fig['wall_s']:.0f} s wall (the publisher at most {fig['publisher_behind_max_s']:.2f} s "
        f"behind its pace; load average {fig['load_average_1min']:.1f})",
        f"  lifts: {fig['clean_lifts']} in the clean run: {lifts['untouched']} untouched, "
        f"{lifts['touched_by_fault']} touched by a fault, {lifts['touched_by_restart']} by a "
        f"restart; published {fig['published']}",
        f"  untouched: {out['published_once_within_1pct']} published once within 1 % "
        f"(mean |{err['mean_abs'] or 0:.2f}| %, max |{err['max_abs'] or 0:.2f}| %), "
        f"{out['untouched_missed']} missed, {out['untouched_off_1pct']} off by more, "
        f"{out['untouched_flagged']} flagged; touched: {out['published_flagged']} published "
        f"flagged, {out['published_unflagged']} unflagged (mean "
        f"|{fig['touched_published_error_percent']['mean_abs'] or 0:.2f}| %, max "
        f"|{fig['touched_published_error_percent']['max_abs'] or 0:.2f}| %), "
        f"{out['not_published']} not published; duplicated {out['duplicated']}, "
        f"phantoms {len(fig['phantoms'])}",
        f"  log: {log['lifts']} lifts in {log['trucks']} trucks, {log['published_and_logged']} "
        f"published and logged, {log['published_not_logged']} published not logged, "
        f"{log['logged_not_published']} logged not published, {log['duplicated']} duplicated; "
        f"verify {'ok' if log['verify_ok'] else log['problem']} ({log['records']} records)",
        f"  restarts: {fig['restored_as_logged']}/{fig['kills']} restored the truck as logged; "
        f"RSS of the longest-running process after {fig['rss_mib']['warmup_s']:g} s of bag "
        f"{fig['rss_mib']['first']:.1f} -> {fig['rss_mib']['end']:.1f} MiB "
        f"({fig['rss_mib']['growth']:+.2f}); tracebacks {fig['tracebacks']}",
        *(f"  untouched, not right: {b['start']:.1f}-{b['end']:.1f} s, {b['clean_kg']} kg: "
          + ('missed' if b['published'] is None else
             f"{b['published']['mass_kg']} kg ({b['published']['error_percent']:+.2f} %"
             f"{', partial' if b['published']['partial'] else ''}"
             f"{', ' + ', '.join(b['published']['flags']) if b['published']['flags'] else ''})")
          + (f"; meanwhile {'; '.join(b['status'][:3])}" if b['status'] else '')
          for b in fig['untouched_not_ok']),
    ])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog='python benchmarks/fault_soak.py',
        description='Fault soak: hours of cycles through payload_pipeline with faults and kill -9 '
                    'restarts; lifts published and logged against the clean offline run.',
        epilog='example: python benchmarks/fault_soak.py --out out/fault_soak --hours 1 --rate 10')
    parser.add_argument('--out', required=True, metavar='DIR')
    parser.add_argument('--machine', default=None, metavar='M.yaml')
    parser.add_argument('--params', default=None, metavar='P.yaml',
                        help='identified parameters (default: identified from the shipped bags)')
    parser.add_argument('--hours', type=float, default=1.0)
    parser.add_argument('--rate', type=float, default=10.0)
    parser.add_argument('--seed', type=int, default=41)
    parser.add_argument('--kills', type=int, default=5)
    args = parser.parse_args(argv)
    out = Path(args.out)
    machine = Path(args.machine) if args.machine else MACHINE
    params = Path(args.params) if args.params else live_params(out)
    fig = fault_soak(machine, params, out, args.hours, args.rate, args.seed, args.kills)
    fig['records'] = records_on(out / 'production.db', out)
    (out / 'fault_soak.json').write_text(json.dumps(fig, indent=2, default=str))
    text = '\n'.join([summary(fig), '', records_summary(fig['records'])])
    (out / 'fault_soak.md').write_text(text + '\n')
    print(text)
    return 0


def records_on(db: Path, out: Path) -> dict[str, Any]:
    """`excavator-payload records` on the soak's log, as a site manager runs it: the shift summary,
    the CSV export (read back with pandas, its columns against the documented ones) and verify."""
    import pandas as pd  # type: ignore[import-untyped]

    from excavator_payload.commands.records import CSV_COLUMNS

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([executable('excavator-payload'), 'records', *args, '--log',
                               os.fspath(db)], capture_output=True, text=True, timeout=120)

    csv = out / 'lifts.csv'
    summary_run, export, verify = run('summary'), run('export', '--csv', os.fspath(csv)), \
        run('verify')
    table = pd.read_csv(csv) if export.returncode == 0 else None
    return {'summary': summary_run.stdout, 'summary_exit': summary_run.returncode,
            'export_exit': export.returncode, 'csv': os.fspath(csv),
            'csv_rows': None if table is None else len(table),
            'csv_columns_as_documented': table is not None
            and tuple(table.columns) == tuple(CSV_COLUMNS),
            'csv_partial_rows': None if table is None else int(table['partial'].sum()),
            'verify_exit': verify.returncode, 'verify': (verify.stdout + verify.stderr).strip()}


def records_summary(rec: dict[str, Any]) -> str:
    return '\n'.join([
        f"records summary (exit {rec['summary_exit']}):", rec['summary'].rstrip(),
        f"records export: exit {rec['export_exit']}, {rec['csv_rows']} rows in pandas, columns "
        f"as documented: {rec['csv_columns_as_documented']}, partial rows "
        f"{rec['csv_partial_rows']}",
        f"records verify: exit {rec['verify_exit']}: {rec['verify']}"])


if __name__ == '__main__':
    sys.exit(main())
