"""`make bench`: accuracy and speed on freshly simulated bags, beside the paper.

Nothing here is tuned to the shipped bags: every bag is simulated anew with
its own seed, for the default machine and a second one (config/generic-20t:
larger, pressures in bar, bucket IMU on the bucket). Per machine: identify
from empty static + dynamic bags, then weigh loaded dynamic bags (three
loads, several seeds), loaded static bags, and cycles bags (one level, one on
a 5° slope). Then the offline speed (benchmarks/offline_speed.py, each figure in
a process of its own, one core): estimate and identify throughput, estimate's
cost per bag second and peak RSS on 1, 10 and 60 min bags, `--jobs` 1 against
2, and a per-stage profile. Then the node suite over DDS: latency, CPU, loss, and the soak
(an hour of simulated cycles at 10× through payload_pipeline: memory growth,
lifts missed or duplicated). Prints one table and writes it to OUT/bench.md
and bench.json.

    python benchmarks/bench.py --out out/bench [--seeds 2] [--quick] [--soak-hours 1]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, overload

import numpy as np

import live_bench
import live_stages
import soak
from excavator_payload.analytical import identify_analytical
from excavator_payload.derivatives import SavitzkyGolay
from excavator_payload.estimation import METHODS
from excavator_payload.identification import identify
from excavator_payload.live.processes import executable
from excavator_payload.machine import Machine, load_machine
from excavator_payload.records import load_record
from excavator_payload.report import markdown_table
from excavator_payload.simulation.simulator import Options, simulate, write
from excavator_payload.weighing import weigh_record

ROOT = live_bench.PACKAGE
MACHINES = ('config/machine.yaml', 'config/generic-20t.yaml')
PAPER = {'static': (9.4, None, 'Table 3: 9.4–14 % MAPE'), 'windowed': (1.24, 4.62, 'Table 7'),
         'moving': (3.13, 9.86, 'Table 8'), 'all': (8.0, 17.39, 'Table 9')}
TARGETS = {'windowed': (1.0, 2.5), 'all': (3.0, None), 'static': (5.0, None), 'lifts': (3.0, None)}
DEG = np.pi / 180.0
SOAK_RATE = 10.0


def log(msg: str) -> None:
    sys.stderr.write(f'[bench] {msg}\n')
    sys.stderr.flush()


@dataclass
class MachineResult:
    """One machine's errors per method and its lift figures."""

    name: str
    errors: dict[str, list[float]] = field(default_factory=lambda: {m: [] for m in METHODS})
    lift_errors: list[float] = field(default_factory=list)
    analytical_errors: list[float] = field(default_factory=list)
    analytical_lift_errors: list[float] = field(default_factory=list)
    analytical_lifts_matched: int = 0
    lifts_true: int = 0
    lifts_found: int = 0
    lifts_matched: int = 0
    phantoms: int = 0
    rows: list[tuple] = field(default_factory=list)


def _bag(tmp: Path, machine: Machine, scenario: str, payload: float, seed: int, duration: float,
         pitch: float = 0.0, roll: float = 0.0) -> tuple[Path, dict]:
    result = simulate(machine, scenario, payload, seed,
                      Options(duration=duration, pitch=pitch * DEG, roll=roll * DEG))
    path = write(result, tmp / f'{machine.name}_{scenario}_{int(payload)}_{seed}', overwrite=True)
    return path, json.loads(path.with_name(path.name + '.truth.json').read_text())


@overload
def _pct(est: float, true: float) -> float: ...
@overload
def _pct(est: float | None, true: float) -> float | None: ...
def _pct(est: float | None, true: float) -> float | None:
    """The percentage error of an estimate, None for no estimate."""
    return None if est is None else 100.0 * (est - true) / true


def bench_machine(path: str, seeds: int, tmp: Path, quick: bool) -> MachineResult:
    machine = load_machine(ROOT / path)
    out = MachineResult(machine.name)
    filt = SavitzkyGolay()
    base = 1000 * (1 + MACHINES.index(path))
    log(f'{machine.name}: simulating identification bags')
    static_bag, _ = _bag(tmp, machine, 'static', 0.0, base + 1, 60.0 if quick else 90.0, 0.6, -0.3)
    dyn_bag, _ = _bag(tmp, machine, 'dynamic', 0.0, base + 2, 45.0 if quick else 60.0, -0.4, 0.5)
    id_static, id_dynamic = ([load_record(machine, static_bag, filt)],
                             [load_record(machine, dyn_bag, filt)])
    ident = identify(machine, id_static, id_dynamic, filt.window_s, filt.order, log=lambda m: None)
    analytical, _ = identify_analytical(machine, id_static, id_dynamic, log=lambda m: None)
    model = ident.model
    m_empty = machine.bucket_mass_empty
    loads = (0.4 * m_empty, 0.8 * m_empty, 1.2 * m_empty)
    cases: list[tuple[str, float, int, float, float, float]] = []
    for k in range(seeds):
        for j, load in enumerate(loads):
            cases.append(('dynamic', load, base + 10 + 10 * k + j, 45.0, 0.8 * (j - 1),
                          -0.5 * (k - 0.5)))
        cases.append(('static', loads[1 + k % 2], base + 50 + k, 60.0, 0.5, 0.3))
    cases.append(('cycles', loads[1], base + 70, 95.0, 0.0, 0.0))
    cases.append(('cycles', loads[2], base + 71, 95.0, 5.0, 0.0))
    if not quick:
        cases.append(('cycles', loads[1], base + 72, 95.0, -2.0, 3.0))
    for scenario, load, seed, duration, pitch, roll in cases:
        bag, truth = _bag(tmp, machine, scenario, round(load), seed, duration, pitch, roll)
        result = weigh_record(machine, model, load_record(machine, bag, model.filter),
                              analytical=analytical)
        second = result.analytical
        assert second is not None, 'weigh_record weighs with the analytical model when given it'
        slope = f'{pitch:+.1f}/{roll:+.1f}°'
        if scenario == 'cycles':
            true_lifts = truth['lifts']
            out.lifts_true += len(true_lifts)
            out.lifts_found += len(result.lifts)
            for lift in result.lifts:
                match = [t for t in true_lifts if lift.start < t['end'] and lift.end > t['start']]
                if not match:
                    out.phantoms += 1
                    continue
                out.lifts_matched += 1
                err = _pct(lift.mass_kg, match[0]['mass_kg'])
                out.lift_errors.append(abs(err))
                out.rows.append((machine.name, f'cycles {seed} ({slope})',
                                 round(match[0]['mass_kg'], 1), 'lift',
                                 round(lift.mass_kg, 1), round(err, 2)))
            for lift in second.lifts:
                match = [t for t in true_lifts if lift.start < t['end'] and lift.end > t['start']]
                if match:
                    out.analytical_lifts_matched += 1
                    out.analytical_lift_errors.append(abs(_pct(lift.mass_kg, match[0]['mass_kg'])))
            log(f'{machine.name}: cycles seed {seed}: {len(result.lifts)}/{len(true_lifts)} lifts')
            continue
        true = truth['payload_kg']
        if scenario == 'dynamic' and second.estimate_kg is not None:
            out.analytical_errors.append(abs(_pct(second.estimate_kg, true)))
        for m in METHODS:
            if ((scenario == 'static' and m != 'static')
                or (scenario == 'dynamic' and m == 'static')):
                continue
            mass = result.methods[m].mass_kg
            if mass is not None:
                err = _pct(mass, true)
                out.errors[m].append(abs(err))
                out.rows.append((machine.name, f'{scenario} {seed} ({slope})', true, m,
                                 round(mass, 1), round(err, 2)))
        log(f'{machine.name}: {scenario} {true:.0f} kg seed {seed}: suite '
            f'{result.estimate_kg:.1f} kg')
    return out


def bench_speed(tmp: Path, quick: bool) -> dict[str, Any]:
    """estimate throughput (bag seconds per CPU second) and identify seconds per 5 minutes, each
    pinned to one core in a process of its own with one BLAS thread, as the CLI runs
    (benchmarks/offline_speed.py)."""
    machine = load_machine(ROOT / MACHINES[0])
    duration = 120.0 if quick else 300.0
    bag, _ = _bag(tmp, machine, 'dynamic', 600.0, 9001, duration)
    st, _ = _bag(tmp, machine, 'static', 0.0, 9002, duration / 2)
    dy, _ = _bag(tmp, machine, 'dynamic', 0.0, 9003, duration / 2)
    params = tmp / 'speed_params.yaml'
    ident = _offline_speed('identify', '--machine', str(ROOT / MACHINES[0]), '--static', str(st),
                           '--dynamic', str(dy), '-o', str(params))
    t_identify = ident['wall_s']
    fig = _offline_speed('weigh', '--machine', str(ROOT / MACHINES[0]), '--params', str(params),
                         str(bag), '--repeat', '3')
    user = _as_a_user_runs_it(tmp)
    return {'estimate_x_realtime': duration / fig['cpu_s'], 'estimate_cpu_s': fig['cpu_s'],
            'estimate_wall_s': fig['wall_s'], 'bag_s': duration,
            'weigh_x_realtime': duration / fig['weigh_cpu_s'], 'weigh_cpu_s': fig['weigh_cpu_s'],
            'identify_s_per_5min': t_identify * 300.0 / duration, 'identify_s': t_identify,
            'identify_cpu_s': ident['cpu_s'], 'identify_records_s': ident['records_wall_s'],
            'identify_scipy_import_s': ident['scipy_optimize_import_s'],
            **user, **bench_offline(tmp, machine, tmp / 'user_params.yaml', quick)}


OFFLINE_SPEED = Path(__file__).resolve().parent / 'offline_speed.py'
SCALING_MIN = (1, 10, 60)
"""Bag lengths [min] of the offline scaling: a simulated minute of cycles, then 10 and 60 shifted
copies of it."""
JOBS_BAGS = 4


def _offline_speed(*argv: str) -> dict:
    """One run of benchmarks/offline_speed.py (one BLAS thread, as the CLI), its JSON."""
    env = {**os.environ, 'OPENBLAS_NUM_THREADS': '1', 'OMP_NUM_THREADS': '1'}
    r = subprocess.run([sys.executable, str(OFFLINE_SPEED), *argv], check=True,
                       capture_output=True, text=True, env=env)
    out: dict = json.loads(r.stdout)
    return out


def bench_offline(tmp: Path, machine: Machine, params: Path, quick: bool) -> dict:
    """estimate's cost on 1, 10 and 60 min bags (per bag second: linear if constant) and its peak
    RSS, the per-stage profile, and `estimate --jobs` 1 against 2 over JOBS_BAGS bags."""
    one, _ = _bag(tmp, machine, 'cycles', 800.0, 9005, 60.0)
    bags = {1: one}
    for minutes in SCALING_MIN[1:]:
        log(f'offline: a {minutes} min bag of {minutes} shifted copies of a simulated minute')
        out = tmp / f'offline_{minutes}min'
        bags[minutes] = out
        _offline_speed('repeat', str(one), str(out), '--times', str(minutes))
    scaling = {}
    for minutes, path in bags.items():
        log(f'offline: weighing the {minutes} min bag')
        argv = ['weigh', '--machine', str(ROOT / MACHINES[0]), '--params', str(params), str(path),
                '--repeat', '1' if minutes >= 60 or quick else '3']
        fig = _offline_speed(*argv, *(['--stages'] if minutes == 10 else []))
        fig['us_per_bag_s'] = 1e6 * fig['cpu_s'] / fig['bag_s']
        fig['x_realtime'] = fig['bag_s'] / fig['cpu_s']
        scaling[f'{minutes}min'] = fig
    exe = executable('excavator-payload')
    jobs = {}
    for n in (1, 2):
        argv = [exe, 'estimate', '--machine', str(ROOT / MACHINES[0]), '--params', str(params),
                *[str(bags[10])] * JOBS_BAGS, '--json', '--quiet', '--jobs', str(n)]
        t0 = time.perf_counter()
        subprocess.run(argv, check=True, capture_output=True)
        jobs[f'jobs_{n}_wall_s'] = time.perf_counter() - t0
    jobs['jobs_bags'] = JOBS_BAGS
    jobs['jobs_bag_s'] = scaling['10min']['bag_s']
    jobs['cores'] = len(os.sched_getaffinity(0))
    return {'offline_scaling': scaling, 'offline_jobs': jobs,
            'offline_stages_us_per_sample': scaling['10min'].pop('stages_us_per_sample')}


def _as_a_user_runs_it(tmp: Path) -> dict[str, float]:
    """Wall seconds of whole commands, start-up included (best of 5): `--help`, and `estimate` of
    the shipped cycles bag (108 s)."""
    exe = executable('excavator-payload')
    params = tmp / 'user_params.yaml'
    subprocess.run([exe, 'identify', '--machine', str(ROOT / MACHINES[0]), '--static',
                    str(ROOT / 'bags/static_empty'), '--dynamic', str(ROOT / 'bags/dynamic_empty'),
                    '-o', str(params), '--quiet'], check=True, capture_output=True)

    def best(argv: list[str]) -> float:
        times = []
        for _ in range(5):
            t0 = time.perf_counter()
            subprocess.run([exe, *argv], check=True, capture_output=True)
            times.append(time.perf_counter() - t0)
        return min(times)

    return {'help_wall_s': best(['--help']),
            'estimate_user_wall_s': best(['estimate', '--machine', str(ROOT / MACHINES[0]),
                                          '--params', str(params), str(ROOT / 'bags/cycles'),
                                          '--json', '--quiet']),
            'estimate_user_bag_s': 108.0}


def bench_live(params: Path, quick: bool) -> dict:
    """The node suite over real DDS: latency, CPU at 1×, loss at 5× (benchmarks/live_bench.py)."""
    machine_path = ROOT / MACHINES[0]
    seconds = 15.0 if quick else 30.0
    log('live: latency (payload_pipeline, 1x)')
    lat = live_bench.latency(machine_path, params, ROOT / 'bags/static_empty', duration_s=seconds)
    log('live: latency (payload_pipeline, 1x, its core shared with a busy process)')
    lat_shared = live_bench.latency(machine_path, params, ROOT / 'bags/static_empty',
                                    duration_s=seconds, shared_core=True)
    log('live: CPU at 1x (pipeline, then three nodes)')
    cpu_pipeline = live_bench.cpu(machine_path, params, ROOT / 'bags/cycles', pipeline=True,
                                  duration_s=seconds)
    cpu_nodes = live_bench.cpu(machine_path, params, ROOT / 'bags/cycles', pipeline=False,
                               duration_s=seconds)
    log('live: CPU at 1x of the floor (the pipeline taking the inputs, then pairing them; the '
        'three nodes passing on their messages), no physics')
    floor = {mode: live_bench.floor(machine_path, params, ROOT / 'bags/cycles', mode,
                                    duration_s=seconds) for mode in ('take', 'pair', 'hops')}
    log('live: latency and CPU at 10x (pipeline)')
    lat10 = live_bench.latency(machine_path, params, ROOT / 'bags/static_empty',
                               duration_s=seconds, rate=SOAK_RATE)
    cpu10 = live_bench.cpu(machine_path, params, ROOT / 'bags/cycles', pipeline=True,
                           duration_s=seconds, rate=SOAK_RATE)
    log('live: loss at 5x')
    lost = live_bench.loss(machine_path, params, ROOT / 'bags/cycles', rate=5.0)
    log('live: CPU per stage (the chained nodes in this process, blocks of 4 and 40 samples)')
    stages = {block: live_stages.profile(machine_path, params, ROOT / 'bags/cycles', block=block)
              for block in (4, 40)}
    return {'latency': lat, 'latency_shared_core': lat_shared, 'cpu_pipeline': cpu_pipeline,
            'cpu_three_nodes': cpu_nodes, 'cpu_floor': floor, 'latency_10x': lat10,
            'cpu_pipeline_10x': cpu10, 'loss_5x': lost, 'stages': stages}


def bench_soak(params: Path, hours: float) -> dict:
    """Simulated hours of cycles at 10× through payload_pipeline (benchmarks/soak.py)."""
    log(f'soak: {hours:g} h of cycles at {SOAK_RATE:g}x through payload_pipeline')
    fig = soak.soak(ROOT / MACHINES[0], params, hours=hours, rate=SOAK_RATE, log=log)
    log(soak.summary(fig))
    return fig


def fmt(v: float | None) -> float | str:
    """A figure rounded to 2 decimals, or — when there is none."""
    return '—' if v is None else round(float(v), 2)


def _soak_rows(fig: dict) -> list[tuple]:
    lifts, rss, err = fig['lifts'], fig['rss_mib'], fig['lifts']['error_percent']
    return [('simulated cycles replayed [h] at [× real time]',
             f"{fig['hours']:g} h at {fig['rate']:g}×", '1 h at 10×'),
            (f"payload_pipeline RSS growth after {rss['warmup_s']:g} s of bag [MiB]",
             f"{rss['growth']:+.2f} ({rss['after_warmup']:.1f} → {rss['end']:.1f})", '< 10'),
            ('lifts true / reported / matched',
             f"{lifts['true']} / {lifts['reported']} / {lifts['matched']}", '—'),
            ('lifts missed / duplicated / phantom',
             f"{lifts['missed']} / {lifts['duplicates']} / {lifts['phantoms']}", '0 / 0 / 0'),
            ('lift weight error, mean / max abs. [%]',
             f"{fmt(err['mean_abs'])} / {fmt(err['max_abs'])}", '< 3 mean'),
            ('truck total − sum of lifts published [kg]',
             fmt(None if fig['truck_total_kg'] is None
                 else fig['truck_total_kg'] - fig['sum_of_lifts_kg']), '0'),
            ('sensor messages sent / lost',
             f"{sum(m['sent'] for m in fig['messages'].values())} / "
             f"{fig['messages_lost']}", '— / 0'),
            ('payload_pipeline CPU [% of one core]',
             fmt(fig['cpu_percent_of_one_core']['payload_pipeline']), '—'),
            ('publisher: overall rate [× real time] / most behind the pace [s]',
             f"{fig['effective_rate']:.2f} / {fig['publisher_behind_max_s']:.3f}", '10 / —'),
            ('node errors, tracebacks, alive',
             f"{sum(int(e or 0) for e in fig['errors'].values())}, "
             f"{fig['tracebacks']}, {fig['alive']}", '0, 0, True')]


def _stat(values: list[float], f: Callable) -> float:
    return float(f(values)) if values else float('nan')


def _live_rows(live: dict) -> list[tuple]:
    lat, lost = live['latency'], live['loss_5x']
    return [('latency pressure → mass, mean [ms]', fmt(lat.get('mean_ms')), '—'),
            ('latency pressure → mass, p99 [ms]', fmt(lat.get('p99_ms')), '≤ 30'),
            ('pressure messages without a mass of their own',
             lat.get('pressures_without_mass'), '0'),
            ('latency pressure → mass, p99, its core shared with a busy process [ms]',
             fmt(live['latency_shared_core'].get('p99_ms')), '≤ 30'),
            ('payload_pipeline CPU at 1× [% of one core]',
             fmt(live['cpu_pipeline'].get('total_percent')), '≤ 10'),
            ('three nodes CPU at 1× [% of one core, sum]',
             fmt(live['cpu_three_nodes'].get('total_percent')), '≤ 15'),
            ("payload_pipeline's floor: the inputs taken and dropped, 1× [% of one core]",
             fmt(live['cpu_floor']['take'].get('total_percent')), '—'),
            ('its floor: the inputs taken, decoded, checked, paired, 1× [% of one core]',
             fmt(live['cpu_floor']['pair'].get('total_percent')), '—'),
            ("the three nodes' floor: their messages passed on, no physics, 1× [% of one core]",
             fmt(live['cpu_floor']['hops'].get('total_percent')), '—'),
            ('latency pressure → mass at 10×, p99 [ms]',
             fmt(live['latency_10x'].get('p99_ms')), '—'),
            ('payload_pipeline CPU at 10× [% of one core]',
             fmt(live['cpu_pipeline_10x'].get('total_percent')), '—'),
            ('messages lost at 5× replay', lost.get('lost_total'), '0')]


def _stage_rows(live: dict) -> list[tuple]:
    """µs per sample by stage at a 1× tick's block (4 samples) and a 10× one (40)."""
    small, large = live['stages'][4], live['stages'][40]
    rows = [(stage, fmt(us), fmt(large['us_per_sample'][stage]))
            for stage, us in small['us_per_sample'].items()]
    return rows + [('all', fmt(small['total_us_per_sample']), fmt(large['total_us_per_sample']))]


def _offline_rows(speed: dict) -> list[tuple]:
    """The weighing alone, the scaling over bag lengths, peak RSS and --jobs."""
    rows: list[tuple] = [('weigh_record alone, 300 s bag [× real time]',
                          round(speed['weigh_x_realtime'], 1), '≥ 2000')]
    for name, fig in speed.get('offline_scaling', {}).items():
        rows.append((f'estimate of a {name} bag [µs CPU per bag second; × real time]',
                     f"{fig['us_per_bag_s']:.0f}; {fig['x_realtime']:.0f}×",
                     'the same for every length (linear)'))
        rows.append((f'peak RSS, {name} bag [MiB]', round(fig['max_rss_mib']),
                     '< 1024' if name == '60min' else ''))
    jobs = speed.get('offline_jobs')
    if jobs:
        rows.append((f"estimate --jobs 1 / 2 of {jobs['jobs_bags']} × {jobs['jobs_bag_s']:.0f} s "
                     f"bags [s wall] ({jobs['cores']} cores)",
                     f"{jobs['jobs_1_wall_s']:.1f} / {jobs['jobs_2_wall_s']:.1f}",
                     '~2× faster with 2'))
    return rows


def summarize(results: list[MachineResult], speed: dict[str, Any], live: dict | None = None,
              soak: dict | None = None) -> tuple[str, dict]:
    rows = []
    figures: dict = {'machines': {}, 'speed': speed, 'live': live, 'soak': soak}
    for r in results:
        fig = {}
        for m in METHODS:
            mean, mx = _stat(r.errors[m], np.mean), _stat(r.errors[m], np.max)
            paper = PAPER[m]
            fig[m] = {'mean_abs_pct': mean, 'max_abs_pct': mx, 'bags': len(r.errors[m])}
            rows.append((r.name, m, len(r.errors[m]), round(mean, 2), round(mx, 2),
                         paper[2] + f' ({paper[0]} % mean)'))
        mean, mx = _stat(r.lift_errors, np.mean), _stat(r.lift_errors, np.max)
        fig['lifts'] = {'mean_abs_pct': mean, 'max_abs_pct': mx, 'true': r.lifts_true,
                        'found': r.lifts_found, 'matched': r.lifts_matched, 'phantom': r.phantoms,
                        'missed': r.lifts_true - r.lifts_matched}
        rows.append((r.name, 'lifts (cycles)', r.lifts_matched, round(mean, 2), round(mx, 2),
                     f'{r.lifts_matched}/{r.lifts_true} detected, {r.phantoms} phantom'))
        a_mean, a_max = _stat(r.analytical_errors, np.mean), _stat(r.analytical_errors, np.max)
        rows.append((r.name, 'analytical (dynamic)', len(r.analytical_errors), round(a_mean, 2),
                     round(a_max, 2), 'second seed: ~2.5 % one run'))
        l_mean, l_max = (_stat(r.analytical_lift_errors, np.mean),
                         _stat(r.analytical_lift_errors, np.max))
        rows.append((r.name, 'analytical lifts', r.analytical_lifts_matched, round(l_mean, 2),
                     round(l_max, 2),
                     f'{r.analytical_lifts_matched}/{r.lifts_true} detected; target < 5 % mean'))
        fig['analytical'] = {'mean_abs_pct': a_mean, 'max_abs_pct': a_max,
                             'lift_mean_abs_pct': l_mean, 'lift_max_abs_pct': l_max,
                             'lifts_matched': r.analytical_lifts_matched}
        figures['machines'][r.name] = fig
    text = ['# excavator_payload benchmark', '',
            'Freshly simulated bags (own seeds, not the shipped ones); errors are |estimate − '
            'truth| / truth.', '',
            '## Accuracy per method', '',
            markdown_table(('machine', 'method', 'bags', 'mean abs. error [%]',
                            'max abs. error [%]', 'paper'), rows), '',
            '## Speed (one core)', '',
            markdown_table(('figure', 'value', 'target'),
                           [('estimate throughput [× real time]',
                             round(speed['estimate_x_realtime'], 1), '≥ 2000'),
                            ('identify [s per 5 min of 200 Hz data]',
                             round(speed['identify_s_per_5min'], 2), '≤ 0.5'),
                            ('of which reading the bags into records [s per 5 min]',
                             round(speed['identify_records_s'] * 300.0 / speed['bag_s'], 2), '—'),
                            ('importing scipy.optimize once (for nnls), fresh process [s]',
                             round(speed['identify_scipy_import_s'], 2), '—'),
                            ('`excavator-payload --help` [s wall]',
                             round(speed['help_wall_s'], 3), '< 0.3'),
                            ('`estimate` of the 108 s cycles bag as a user runs it [s wall]',
                             round(speed['estimate_user_wall_s'], 2), '≤ 0.43 (0.4 per 100 s)'),
                            *_offline_rows(speed)]),
            '', '## Offline stages (10 min bag, one core) [µs per sample]', '',
            markdown_table(('stage', 'µs per sample'),
                           [(k, round(v, 2)) for k, v in
                            speed.get('offline_stages_us_per_sample', {}).items()]),
            '', '## Live, over DDS', '',
            markdown_table(('figure', 'value', 'target'), _live_rows(live)) if live
            else '(not run: --no-live)', '',
            '## Live CPU per stage [µs per sample] (benchmarks/live_stages.py)', '',
            markdown_table(('stage', 'block of 4 (1×)', 'block of 40 (10×)'), _stage_rows(live))
            if live else '(not run: --no-live)', '', '## Soak, over DDS', '',
            markdown_table(('figure', 'value', 'target'), _soak_rows(soak)) if soak
            else '(not run: --no-live or --soak-hours 0)', '', '## Every bag', '',
            markdown_table(('machine', 'bag', 'true [kg]', 'method', 'estimate [kg]', 'error [%]'),
                           [row for r in results for row in r.rows]), '']
    return '\n'.join(text), figures


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='python benchmarks/bench.py', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--out', default='out/bench')
    parser.add_argument('--seeds', type=int, default=2, help='seeds per loaded-bag condition')
    parser.add_argument('--quick', action='store_true', help='shorter bags, fewer cases')
    parser.add_argument('--no-live', action='store_true',
                        help='skip the DDS figures (and the soak)')
    parser.add_argument('--soak-hours', type=float, default=None, metavar='H',
                        help=f'simulated hours of the soak at {SOAK_RATE:g}x (default 1, 0.1 with '
                             f'--quick; 0 skips it)')
    args = parser.parse_args(argv)
    soak_hours = args.soak_hours if args.soak_hours is not None else (0.1 if args.quick else 1.0)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix='excavator-bench-') as tmp:
        results = [bench_machine(m, args.seeds, Path(tmp), args.quick) for m in MACHINES]
        log('speed')
        speed = bench_speed(Path(tmp), args.quick)
        params = None if args.no_live else live_bench.live_params(Path(tmp))
        live = None if params is None else bench_live(params, args.quick)
        soak = None if params is None or soak_hours <= 0 else bench_soak(params, soak_hours)
    text, figures = summarize(results, speed, live, soak)
    figures['wall_s'] = time.perf_counter() - t0
    (out / 'bench.md').write_text(text)
    (out / 'bench.json').write_text(json.dumps(figures, indent=2, default=str))
    print(text)
    log(f'wrote {out / "bench.md"} and {out / "bench.json"} in {figures["wall_s"]:.0f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
