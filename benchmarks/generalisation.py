"""The generalisation matrix: lifts on conditions the estimator was not designed around.

Four machines across the sizes people weigh with (an 8 t midi in bar with its
bucket IMU on the rocker, the 14 t default, a 20 t in bar with the IMU on the
bucket, a 36 t with twin boom cylinders written as one), each with arm
proportions drawn away from the simulator's nominal ones (`arm_seed`), and
IMUs mounted at an angle. Two calibrations per machine: (a) the paper's
procedure, empty-bucket static poses and free-space arm motion without any
swing; (b) the same plus two empty-bucket swing bags at a tucked and a
stretched reach. Cycles bags swung at 20, 40 and 60 deg/s peak, level and
on a 5°/3° slope, every operator style mixed in (steady, top-up, swinging
while still lifting), the load's CoG up to 15 cm from the empty bucket's,
carry-back left in the bucket on the sloped bags. Per cell: lifts true,
found, missed, invented, the mean and largest |error| of the net weight
against the mass delivered, and the share of lifts whose truth lies within
±2σ of the weight. Constant-load bags (dynamic and static) check that the
continuous `windowed` method stays good and that no lift is cut out of one
load (the analytical method must give a figure for each).

    .venv/bin/python benchmarks/generalisation.py --out out/bench [--quick]
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from excavator_payload.analytical import identify_analytical
from excavator_payload.derivatives import SavitzkyGolay
from excavator_payload.identification import identify
from excavator_payload.machine import Machine, load_machine
from excavator_payload.records import load_record
from excavator_payload.report import markdown_table
from excavator_payload.simulation.scenarios import Style
from excavator_payload.simulation.simulator import Options, simulate, write
from excavator_payload.weighing import weigh_record

CONFIG = Path(__file__).resolve().parents[1] / 'src' / 'excavator_payload' / 'config'
DEG = np.pi / 180.0


@dataclass(frozen=True)
class Case:
    """A machine of the matrix: its file, nominal bucketful [kg] and arm proportions' seed."""

    path: str
    payload: float
    arm_seed: int


CASES = (Case('generic-8t.yaml', 550.0, 801), Case('machine.yaml', 900.0, 1401),
         Case('generic-20t.yaml', 1300.0, 2001), Case('generic-36t.yaml', 3000.0, 3601))
RATES = (20.0, 40.0, 60.0)
TERRAINS = (('level', 0.0, 0.0, 0.0), ('slope 5°/3°', 5.0, 3.0, 0.04))
"""Name, pitch and roll [deg], carry-back fraction."""
CALIBRATIONS = ('paper, no swing', 'with two swings')
TARGETS = {'paper, no swing': (1.0, 2.5), 'with two swings': (0.5, 1.5)}


def log(msg: str) -> None:
    sys.stderr.write(f'[generalisation] {msg}\n')
    sys.stderr.flush()


@dataclass
class Cell:
    """Lift figures of one machine × calibration × swing rate × terrain."""

    true: int = 0
    found: int = 0
    missed: int = 0
    invented: int = 0
    errors: list[float] = field(default_factory=list)
    within: int = 0

    def add(self, other: Cell) -> None:
        self.true += other.true
        self.found += other.found
        self.missed += other.missed
        self.invented += other.invented
        self.errors += other.errors
        self.within += other.within

    def figures(self) -> dict:
        err = np.abs(self.errors)
        return {'true': self.true, 'found': self.found, 'missed': self.missed,
                'invented': self.invented, 'mean_abs_pct': float(err.mean()) if err.size else None,
                'max_abs_pct': float(err.max()) if err.size else None,
                'coverage_2sigma': self.within / len(self.errors) if self.errors else None}


def match(lifts: list, truth: list[dict]) -> Cell:
    """Detected lifts against the true ones (overlapping intervals): errors of the net weight."""
    cell = Cell(true=len(truth), found=len(lifts))
    used = set()
    for lift in lifts:
        hits = [k for k, t in enumerate(truth) if lift.start < t['end'] and lift.end > t['start']]
        if not hits or hits[0] in used:
            cell.invented += 1
            continue
        used.add(hits[0])
        true = truth[hits[0]]['mass_kg']
        cell.errors.append(100.0 * (lift.mass_kg - true) / true)
        cell.within += int(abs(lift.mass_kg - true) <= 2.0 * lift.sigma_kg)
    cell.missed = cell.true - len(used)
    return cell


class Simulator:
    """Bags of one simulated machine (`arm_seed`) written under `tmp`."""

    def __init__(self, tmp: Path, machine: Machine, arm_seed: int) -> None:
        self.tmp, self.machine, self.arm_seed = tmp, machine, arm_seed

    def bag(self, name: str, scenario: str, payload: float, seed: int, duration: float,
            pitch: float = 0.0, roll: float = 0.0, style: Style = Style(),
            load_offset: float | None = None) -> tuple[Path, dict]:
        options = Options(duration=duration, pitch=pitch * DEG, roll=roll * DEG, style=style,
                          load_offset=load_offset, arm_seed=self.arm_seed)
        result = simulate(self.machine, scenario, payload, seed, options)
        path = write(result, self.tmp / f'{self.machine.name}_{name}', overwrite=True)
        return path, json.loads(path.with_name(path.name + '.truth.json').read_text())


def bench_case(case: Case, tmp: Path, quick: bool, seed0: int) -> dict:
    machine = load_machine(CONFIG / case.path)
    sim = Simulator(tmp, machine, case.arm_seed)
    filt = SavitzkyGolay()
    rng = np.random.default_rng(seed0)
    log(f'{machine.name}: calibration bags')
    still = Style(slew=False)
    st, _ = sim.bag('static', 'static', 0.0, seed0 + 1, 60.0 if quick else 90.0, 0.6, -0.3, still)
    dy, _ = sim.bag('dynamic', 'dynamic', 0.0, seed0 + 2, 45.0 if quick else 60.0,
                    -0.4, 0.5, still)
    sw = [sim.bag(f'swing{k}', 'swing', 0.0, seed0 + 3 + k, 30.0 if quick else 40.0, 0.3, 0.2,
                  Style(reach=reach))[0] for k, reach in enumerate((0.2, 0.85))]
    static, dynamic = [load_record(machine, st, filt)], [load_record(machine, dy, filt)]
    swings = [load_record(machine, p, filt) for p in sw]
    def quiet(message: str) -> None:
        """identify's progress lines, not wanted here."""

    models = {CALIBRATIONS[0]: identify(machine, static, dynamic, filt.window_s, filt.order,
                                        log=quiet).model,
              CALIBRATIONS[1]: identify(machine, static, dynamic + swings, filt.window_s,
                                        filt.order, log=quiet).model}
    analytical, _ = identify_analytical(machine, static, dynamic, log=quiet)
    cells: dict[str, dict[str, Cell]] = {c: {} for c in CALIBRATIONS}
    for rate in RATES:
        for terrain, pitch, roll, carry in TERRAINS:
            seed = seed0 + 100 + int(rate) + (0 if pitch == 0 else 7)
            offset = float(rng.uniform(0.0, 0.15))
            style = Style(swing_rate=rate * DEG, operator='mixed', carry_back=carry,
                          dig_scale=machine.bucket_mass_empty / 750.0)
            bag, truth = sim.bag(f'cycles_{int(rate)}_{int(pitch)}', 'cycles', case.payload, seed,
                                 80.0 if quick else 110.0, pitch, roll, style, offset)
            record = load_record(machine, bag, filt)
            for calibration, model in models.items():
                cell = match(weigh_record(machine, model, record).lifts, truth['lifts'])
                cells[calibration][f'{rate:g} deg/s, {terrain}'] = cell
                log(f'{machine.name} {calibration}: {rate:g} deg/s {terrain}: {cell.figures()}')
    windowed_errors: list[float] = []
    constant: dict[str, Any] = {'windowed': windowed_errors, 'analytical_figures': 0, 'bags': 0,
                                'lifts_cut': 0, 'analytical_lifts_cut': 0}
    for k, (scenario, fraction) in enumerate((('dynamic', 0.5), ('dynamic', 1.0),
                                              ('static', 1.0))):
        load = round(fraction * case.payload)
        bag, truth = sim.bag(f'{scenario}_{load}', scenario, load, seed0 + 200 + k,
                             45.0 if scenario == 'dynamic'
                             else 60.0, 0.5 * (k - 1), -0.3, Style(),
                             float(rng.uniform(0.0, 0.15)))
        result = weigh_record(machine, models[CALIBRATIONS[0]], load_record(machine, bag, filt),
                              analytical=analytical)
        constant['bags'] += 1
        constant['lifts_cut'] += len(result.lifts)
        assert result.analytical is not None
        constant['analytical_lifts_cut'] += len(result.analytical.lifts)
        constant['analytical_figures'] += int(result.analytical.estimate_kg is not None)
        windowed = result.methods['windowed'].mass_kg
        if scenario == 'dynamic' and windowed is not None:
            windowed_errors.append(abs(100.0 * (windowed - load) / load))
    slew = {c: m.quality.get('slew_lift_error_kg', {}) for c, m in models.items()}
    provenance = {c: {k: v for k, v in m.quality.get('provenance', {}).items()
                      if k.startswith('pi_w')}
                  for c, m in models.items()}
    return {'machine': machine.name, 'cells': cells, 'constant': constant,
            'slew_lift_error_kg': slew, 'provenance': provenance}


def summarize(results: list[dict]) -> tuple[str, dict]:
    rows: list[tuple[object, ...]] = []
    figures: dict[str, Any] = {'machines': {}, 'totals': {}}
    totals = {c: Cell() for c in CALIBRATIONS}
    for res in results:
        fig: dict = {'cells': {}, 'constant': res['constant'],
                     'slew_lift_error_kg': res['slew_lift_error_kg'],
                     'provenance': res['provenance']}
        for calibration, cells in res['cells'].items():
            machine_total = Cell()
            for name, cell in cells.items():
                f = cell.figures()
                fig['cells'][f'{calibration} | {name}'] = f
                rows.append((res['machine'], calibration, name, f['true'], f['found'],
                             f['missed'], f['invented'], _fmt(f['mean_abs_pct']),
                             _fmt(f['max_abs_pct']), _fmt(f['coverage_2sigma'], 100)))
                machine_total.add(cell)
            totals[calibration].add(machine_total)
        figures['machines'][res['machine']] = fig
    total_rows = []
    for calibration, cell in totals.items():
        f = cell.figures()
        figures['totals'][calibration] = f
        mean, mx = TARGETS[calibration]
        total_rows.append((calibration, f['true'], f['found'], f['missed'], f['invented'],
                           _fmt(f['mean_abs_pct']), _fmt(f['max_abs_pct']),
                           _fmt(f['coverage_2sigma'], 100),
                           f'≤ {mean} / ≤ {mx} %, 0 missed, 0 invented, 85–99 % within 2σ'))
    windowed = [w for r in results for w in r['constant']['windowed']]
    constant_rows = [(r['machine'], r['constant']['bags'], r['constant']['lifts_cut'],
                      r['constant']['analytical_lifts_cut'], r['constant']['analytical_figures'],
                      _fmt(float(np.mean(r['constant']['windowed']))
                           if r['constant']['windowed'] else None))
                     for r in results]
    figures['windowed_mean_abs_pct'] = float(np.mean(windowed)) if windowed else None
    slew_rows = [(r['machine'], c,
                  *(_fmt(r['slew_lift_error_kg'][c].get(f'{rate:g}_deg_s'), 1, 1)
                    for rate in RATES),
                  ', '.join(f'{k}: {v}' for k, v in r['provenance'][c].items()))
                 for r in results for c in CALIBRATIONS]
    text = ['# Generalisation matrix', '',
            "Four machines with arm proportions away from the simulator's nominal ones, two "
            'calibrations, cycles at three swing rates, level and sloped (with carry-back), '
            'operators mixed, load CoG up to 15 cm off. Errors are of the net weight against the '
            'mass delivered to the truck.', '',
            '## Totals', '',
            markdown_table(('calibration', 'lifts', 'found', 'missed', 'invented',
                            'mean |err| [%]', 'max |err| [%]', 'within 2σ [%]', 'target'),
                           total_rows), '',
            '## Per cell', '',
            markdown_table(('machine', 'calibration', 'cycles', 'lifts', 'found',
                            'missed', 'invented', 'mean |err| [%]', 'max |err| [%]', 'within 2σ '
                                                                                     '[%]'), rows),
            '', '## Constant-load bags', '',
            markdown_table(('machine', 'bags', 'lifts cut (least squares)',
                            'lifts cut (analytical)', 'analytical figures',
                            'windowed mean |err| [%] (dynamic)'), constant_rows), '',
            f'Windowed mean |error| over every dynamic bag: '
            f'{_fmt(figures["windowed_mean_abs_pct"])} % '
            '(target ≤ 0.35 %).', '',
            "## What the slew terms' uncertainty costs (identify's own statement)", '',
            markdown_table(('machine', 'calibration', '1σ at 20 deg/s [kg]',
                            '40 deg/s', '60 deg/s', 'provenance of π_w'), slew_rows), '']
    return '\n'.join(text), figures


def _fmt(value: float | None, scale: float = 1.0, digits: int = 2) -> str:
    return '—' if value is None else f'{value * scale:.{digits}f}'


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='benchmarks/generalisation.py', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--out', default='out/bench',
                        help='folder for generalisation.md and .json')
    parser.add_argument('--quick', action='store_true', help='shorter bags')
    parser.add_argument('--machines', nargs='*', default=None,
                        help='machine files of the matrix to run')
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    cases = [c for c in CASES if args.machines is None or c.path in args.machines]
    with tempfile.TemporaryDirectory(prefix='excavator-generalisation-') as tmp:
        results = [bench_case(case, Path(tmp), args.quick, 10000 * (k + 1))
                   for k, case in enumerate(cases)]
    text, figures = summarize(results)
    figures['wall_s'] = time.perf_counter() - t0
    (out / 'generalisation.md').write_text(text)
    (out / 'generalisation.json').write_text(json.dumps(figures, indent=2))
    print(text)
    log(f'wrote {out / "generalisation.md"} in {figures["wall_s"]:.0f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
