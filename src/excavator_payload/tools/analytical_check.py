"""Benchmark the second seed's analytical method beside the least-squares method on fresh simulated
bags.

Simulates empty static + dynamic bags, identifies both parameter sets from
them, then simulates cycles bags (different seeds, one on a slope) and
loaded free-space bags, and weighs them with both methods: per lift the
detected mass against the true bucketful, per loaded bag the paper's
scenarios. Prints a markdown report (and --json for the figures).

    .venv/bin/python tools/analytical_check.py [--out DIR] [--friction-scale X] [--json FILE]
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from excavator_payload.analytical import analytical_load_terms, identify_analytical
from excavator_payload.derivatives import SavitzkyGolay
from excavator_payload.estimation import load_terms, weigh_methods
from excavator_payload.identification import identify
from excavator_payload.lifts import LiftConfig, Uncertainty, detect_lifts, model_uncertainty
from excavator_payload.machine import load_machine
from excavator_payload.records import load_record
from excavator_payload.simulation import load_truth
from excavator_payload.simulation.simulator import Options, simulate, write

ROOT = Path(__file__).resolve().parents[1]
DEG = math.pi / 180.0

# (name, scenario, payload kg, seed, duration s, pitch deg, roll deg)
IDENTIFICATION = (('static_empty', 'static', 0.0, 201, 90.0, 0.0, 0.0),
                  ('dynamic_empty', 'dynamic', 0.0, 202, 60.0, 0.0, 0.0))
CYCLES = (('cycles_a', 'cycles', 800.0, 211, 95.0, 0.0, 0.0),
          ('cycles_b', 'cycles', 600.0, 212, 95.0, 0.0, 0.0),
          ('cycles_slope', 'cycles', 1000.0, 213, 95.0, 5.0, 0.0),
          ('cycles_roll', 'cycles', 800.0, 214, 95.0, 2.0, -3.0))
LOADED = (('dynamic_400', 'dynamic', 400.0, 221, 45.0, 0.0, 0.0),
          ('dynamic_800', 'dynamic', 800.0, 222, 45.0, 3.0, 1.0))


def lift_errors(detected: list, truth_lifts: list[dict]) -> list[dict]:
    """Each true lift with the detected lift overlapping it most (None if none)."""
    out = []
    for tl in truth_lifts:
        best, overlap = None, 0.0
        for lift in detected:
            o = min(lift.end, tl['end']) - max(lift.start, tl['start'])
            if o > overlap:
                best, overlap = lift, o
        est = None if best is None else float(best.mass_kg)
        out.append({'true_kg': float(tl['mass_kg']), 'est_kg': est,
                    'error_pct': None if est is None else 100.0 * (est - tl['mass_kg'])
                    / tl['mass_kg']})
    return out


def run(out: Path, friction_scale: float) -> dict:
    machine = load_machine(ROOT / 'config' / 'machine.yaml')
    filt = SavitzkyGolay()
    t0 = time.perf_counter()

    def bag(spec: tuple) -> Path:
        name, scenario, payload, seed, duration, pitch, roll = spec
        result = simulate(machine, scenario, payload, seed,
                          Options(duration=duration, pitch=pitch * DEG, roll=roll * DEG,
                                  friction_scale=friction_scale))
        return write(result, out / name, overwrite=True)

    static, dynamic = (load_record(machine, bag(s), filt) for s in IDENTIFICATION)
    quiet = lambda m: None  # noqa: E731
    ls = identify(machine, [static], [dynamic], filt.window_s, filt.order, log=quiet).model
    an, warnings = identify_analytical(machine, [static], [dynamic], log=quiet)
    truth = load_truth(out / 'dynamic_empty')
    lift_config = LiftConfig.for_machine(machine.bucket_mass_empty)
    report: dict = {'friction_scale': friction_scale, 'analytical_warnings': warnings,
                    'analytical': an.to_parameters()['analytical_model'],
                    'truth_parameters': truth['parameters'], 'cycles': [], 'loaded': []}
    for spec in CYCLES:
        path = bag(spec)
        rec = load_record(machine, path, filt)
        sig = rec.signals
        tl = load_truth(path)['lifts']
        row = {'bag': spec[0], 'pitch_deg': spec[5], 'roll_deg': spec[6]}
        # each method's lifts as weighing.weigh_record detects them: the machine's lift
        # configuration, each model's own uncertainty
        for method, terms, unc in (
                ('least_squares', load_terms(machine, ls, sig), model_uncertainty(ls)),
                ('analytical', analytical_load_terms(machine, an, sig),
                 Uncertainty(None, an.noise_correlation_s))):
            lifts = detect_lifts(sig.t, terms, lift_config, unc)
            errs = lift_errors(lifts, tl)
            found = [e['error_pct'] for e in errs if e['error_pct'] is not None]
            row[method] = {'lifts': errs, 'detected': len(lifts),
                           'mean_abs_error_pct': float(np.mean(np.abs(found))) if found else None}
        report['cycles'].append(row)
    for spec in LOADED:
        path = bag(spec)
        rec = load_record(machine, path, filt)
        sig = rec.signals
        row = {'bag': spec[0], 'true_kg': spec[2]}
        for method, terms in (('least_squares', load_terms(machine, ls, sig)),
                              ('analytical', analytical_load_terms(machine, an, sig))):
            row[method] = {k: v.mass_kg for k, v in weigh_methods(sig, terms).items()}
        report['loaded'].append(row)
    report['seconds'] = time.perf_counter() - t0
    return report


def markdown(report: dict) -> str:
    lines = [f"friction scale {report['friction_scale']:g}; {report['seconds']:.0f} s", '',
             '| bag | lift | true kg | least squares kg (err %) | analytical kg (err %) |',
             '|---|---|---|---|---|']

    def cell(e: dict) -> str:
        return '—' if e['est_kg'] is None else f"{e['est_kg']:.1f} ({e['error_pct']:+.2f})"
    every: dict[str, list[float]] = {'least_squares': [], 'analytical': []}
    for row in report['cycles']:
        for i, (a, b) in enumerate(zip(row['least_squares']['lifts'],
                                       row['analytical']['lifts'], strict=False)):
            lines.append(f"| {row['bag']} | {i + 1} | {a['true_kg']:.1f} | {cell(a)} "
                         f"| {cell(b)} |")
        for m in every:
            every[m] += [abs(e['error_pct']) for e in row[m]['lifts']
                         if e['error_pct'] is not None]
        lines.append(f"| {row['bag']} | mean abs | | "
                     f"{row['least_squares']['mean_abs_error_pct']:.2f} % | "
                     f"{row['analytical']['mean_abs_error_pct']:.2f} % |")
    lines.append(f"| all | mean abs | | {np.mean(every['least_squares']):.2f} % | "
                 f"{np.mean(every['analytical']):.2f} % |")
    lines += ['', '| bag | true kg | method | static | windowed | moving | all |',
              '|---|---|---|---|---|---|---|']
    for row in report['loaded']:
        for m in ('least_squares', 'analytical'):
            v = row[m]
            cells = ' | '.join('—' if v[k] is None else f'{v[k]:.1f}'
                               for k in ('static', 'windowed', 'moving', 'all'))
            lines.append(f"| {row['bag']} | {row['true_kg']:.0f} | {m} | {cells} |")
    if report['analytical_warnings']:
        lines += ['', 'analytical warnings:'] + [f'- {w}' for w in report['analytical_warnings']]
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--out', help='keep the bags here (default: a temporary directory)')
    p.add_argument('--friction-scale', type=float, default=1.0)
    p.add_argument('--json', help='write the figures to this JSON file')
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.out) if args.out else Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        report = run(out, args.friction_scale)
    print(markdown(report))
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
