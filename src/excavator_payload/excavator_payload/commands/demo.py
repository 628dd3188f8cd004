"""`excavator-payload demo`: the whole job on the shipped default machine and bags.

Identify from the empty-bucket bags, weigh every loaded bag by every method,
compare with the ground truth and the paper's figures, write a report with
plots, then (unless --offline) weigh the cycles bag live through the node
suite over DDS and show the operator's view.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np
from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

from excavator_payload.analytical import identify_analytical
from excavator_payload.commands.common import Progress, machine_arg
from excavator_payload.derivatives import SavitzkyGolay
from excavator_payload.errors import UserError
from excavator_payload.estimation import METHODS, load_terms
from excavator_payload.identification import identify
from excavator_payload.records import load_record
from excavator_payload.report import markdown_table, pyplot, write_identification_report
from excavator_payload.weighing import weigh_record
from excavator_payload.yamlio import write_parameter_file

EXAMPLE = """example:
  excavator-payload demo --out out/demo
  excavator-payload demo --offline            # skip the live DDS part
"""

IDENTIFY_STATIC = ('static_empty',)
IDENTIFY_DYNAMIC = ('dynamic_empty',)
WEIGH = ('static_loaded', 'dynamic_loaded_400', 'dynamic_loaded_800', 'cycles')
PAPER = {'static': '9.4–14 % (Table 3)', 'windowed': '1.24 % mean, 4.62 % max (Table 7)',
         'moving': '3.1 % mean (Table 8)', 'all': '8.0 % mean (Table 9)',
         'analytical': 'second seed: ~2.5 % on one run, < 5 % claimed'}


BAGS_ENV = 'EXCAVATOR_PAYLOAD_BAGS'
"""A folder holding the shipped bags (static_empty, ..., cycles), looked at first."""


def _bag_folders() -> list[tuple[Path, str]]:
    """Where the shipped bags may be, in order, with what each place is."""
    out = []
    if os.environ.get(BAGS_ENV):
        out.append((Path(os.environ[BAGS_ENV]), f'${BAGS_ENV}'))
    try:
        share = Path(get_package_share_directory('excavator_payload'))
        out.append((share / 'bags', 'the installed share'))
    except (PackageNotFoundError, OSError, ValueError, KeyError):
        pass
    out.append((Path(__file__).resolve().parents[2] / 'bags', 'the source tree'))
    out.append((Path.cwd() / 'src' / 'excavator_payload' / 'bags', 'the workspace here'))
    return out


def shipped_paths() -> tuple[Path, Path]:
    """The default machine file and the folder of the shipped bags.

    The bags are in the source tree, and in an installed share only when the package was built
    with EXCAVATOR_PAYLOAD_INSTALL_BAGS=1; UserError naming every place looked at otherwise.
    """
    looked = []
    for folder, what in _bag_folders():
        if all((folder / name).is_dir() for name in (*IDENTIFY_STATIC, *IDENTIFY_DYNAMIC, *WEIGH)):
            files = (folder.parent / 'config' / 'machine.yaml', *_installed_machine())
            machine = next((p for p in files if p.is_file()), None)
            if machine is not None:
                return machine, folder
        looked.append(f'{folder} ({what})')
    raise UserError(f'the shipped bags were not found; looked in {"; ".join(looked)}. Set '
                    f"{BAGS_ENV} to the source tree's src/excavator_payload/bags, run from the "
                    'workspace, or build with EXCAVATOR_PAYLOAD_INSTALL_BAGS=1 to install them')


def _installed_machine() -> list[Path]:
    try:
        return [Path(get_package_share_directory('excavator_payload')) / 'config' / 'machine.yaml']
    except Exception:  # noqa: BLE001 - no ament index: no installed machine file
        return []


def register(sub: argparse._SubParsersAction, help: str) -> None:
    p = sub.add_parser('demo', help=help,
                       description=__doc__, epilog=EXAMPLE,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--out', default='out/demo', help='folder for the parameters, report and plots')
    p.add_argument('--offline', action='store_true', help='skip the live part over DDS')
    p.add_argument('--rate', type=float, default=4.0,
                   help='replay speed of the live part (× real time)')
    p.set_defaults(run=run)


def _truth(bag: Path) -> dict:
    return json.loads(bag.with_name(bag.name + '.truth.json').read_text())


def _pct(est: float | None, true: float) -> float:
    return float('nan') if est is None or true == 0 else round(100.0 * (est - true) / true, 2)


def plot_cycles(path: Path, machine, model, record, result, truth: dict) -> None:
    """Short-window mass over the cycles bag, with the weighed lifts against the truth."""
    plt = pyplot()
    sig = record.signals
    terms = load_terms(machine, model, sig)
    w = 100
    ok = terms.valid
    num = np.convolve(np.where(ok, terms.y[:, 2] * terms.dtau[:, 2], 0.0), np.ones(w), 'same')
    den = np.convolve(np.where(ok, terms.y[:, 2] ** 2, 0.0), np.ones(w), 'same')
    t0 = sig.t[0]
    fig, ax = plt.subplots(figsize=(11, 4.5))
    ax.plot(sig.t - t0, np.where(den > 0, num / np.maximum(den, 1e-9), np.nan),
            lw=0.7, color='0.6', label='0.5 s estimate (τ23), incl. digging')
    tt = np.asarray(truth['payload']['t']) - t0
    ax.plot(tt, truth['payload']['mass_kg'], 'k--', lw=1, label='true load')
    for k, lift in enumerate(result.lifts):
        ax.hlines(lift.mass_kg, lift.start - t0, lift.end - t0, colors='C3', lw=3,
                  label='weighed lift' if k == 0 else '_nolegend_')
    ax.set_ylim(-300, 1.6 * max([1.0] + [lift['mass_kg'] for lift in truth['lifts']]))
    ax.set_xlabel('time [s]')
    ax.set_ylabel('load [kg]')
    ax.legend(loc='upper right', fontsize=8)
    ax.set_title('cycles: dig, lift and swing, dump, return')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    progress = Progress()
    machine_path, bags = shipped_paths()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    machine = machine_arg(str(machine_path))
    filt = SavitzkyGolay()
    progress(f'machine {machine.name} from {machine_path}; bags from {bags}')
    static = [load_record(machine, bags / n, filt) for n in IDENTIFY_STATIC]
    dynamic = [load_record(machine, bags / n, filt) for n in IDENTIFY_DYNAMIC]
    progress('identifying from the empty-bucket bags')
    ident = identify(machine, static, dynamic, filt.window_s, filt.order, log=progress)
    analytical, _ = identify_analytical(machine, static, dynamic, log=progress)
    params = out / 'params.yaml'
    write_parameter_file(params, ident.model.to_parameters() | analytical.to_parameters())
    write_identification_report(out / 'identification', machine, ident, static, dynamic)
    progress(f'wrote {params} and {out / "identification" / "report.md"}')

    methods = METHODS + ('analytical',)
    cycles_lifts: list = []
    rows: list[list[object]] = []
    lift_rows: list[tuple[object, ...]] = []
    errors: dict[str, list[float]] = {m: [] for m in methods}
    for name in WEIGH:
        bag = bags / name
        record = load_record(machine, bag, ident.model.filter)
        result = weigh_record(machine, ident.model, record, analytical=analytical)
        second = result.analytical
        assert second is not None, 'weigh_record was given the analytical parameters'
        truth = _truth(bag)
        if truth['lifts']:
            for k, (lift, true) in enumerate(zip(result.lifts, truth['lifts'], strict=False), 1):
                other = second.lifts[k - 1].mass_kg if k <= len(second.lifts) else None
                lift_rows.append((name, k, true['mass_kg'], lift.mass_kg, round(lift.sigma_kg, 1),
                                  _pct(lift.mass_kg, true['mass_kg']), round(lift.tare_kg, 1),
                                  float('nan') if other is None else other,
                                  _pct(other, true['mass_kg'])))
            lift_rows.append((name, 'lifts found', len(truth['lifts']),
                              len(result.lifts), float('nan'), float('nan'), float('nan'),
                              len(second.lifts), float('nan')))
            plot_cycles(out / 'cycles.png', machine, ident.model, record, result, truth)
            cycles_lifts = result.lifts
            continue
        true = truth['payload_kg']
        row = [name, true]
        found = ({m: result.methods[m].mass_kg for m in METHODS}
                 | {'analytical': second.estimate_kg})
        for m in methods:
            est = found[m]
            row += [float('nan') if est is None else est, _pct(est, true)]
            if est is not None:
                errors[m].append(abs(_pct(est, true)))
        rows.append(row)
        suite = '—' if result.estimate_kg is None else f'{result.estimate_kg:.1f}'
        progress(f'{name}: true {true:.0f} kg, suite {suite} kg')

    header = ['bag', 'true [kg]'] + [h for m in methods for h in (f'{m} [kg]', 'err [%]')]
    summary = [(m, round(float(np.mean(errors[m])), 2) if errors[m] else float('nan'),
                round(float(np.max(errors[m])), 2) if errors[m] else float('nan'), PAPER[m])
               for m in methods]
    text = ['# excavator_payload demo', '',
            f'Machine `{machine.name}`, parameters `{params}`.', '',
            '## Loaded bags: true vs estimated, per method', '', markdown_table(header, rows), '',
            '## Mean and max absolute error per method, beside the paper', '',
            markdown_table(('method', 'mean abs. error [%]', 'max abs. error [%]', 'paper'),
                           summary), '',
            '## Lifts in the cycles bag (dig, swing up to 40 deg/s, dump; on a slope)', '',
            markdown_table(('bag', 'lift', 'true [kg]', 'least squares [kg]', '1σ [kg]',
                            'err [%]', 'tare [kg]', 'analytical [kg]', 'err [%]'), lift_rows), '',
            '![cycles](cycles.png)', '']
    (out / 'demo.md').write_text('\n'.join(text))
    print('\n'.join(text[4:-2]))
    progress(f'wrote {out / "demo.md"}')
    if not args.offline:
        # rclpy and the live helpers only for the live part: `demo --offline` runs without DDS
        from excavator_payload.live.demo import run_live_demo
        live = run_live_demo(str(machine_path), str(params), str(bags / 'cycles'),
                             args.rate, sys.stdout, production_log=out / 'production.db')
        offline = [lift.mass_kg for lift in cycles_lifts]
        for k, (a, b) in enumerate(zip(live, offline, strict=False), 1):
            print(f'lift {k}: live {a:.1f} kg, offline {b:.1f} kg ({100 * (a - b) / b:+.2f} %)')
        if len(live) != len(offline):
            print(f'live saw {len(live)} lifts, offline {len(offline)}')
    return 0
