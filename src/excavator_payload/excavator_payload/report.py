"""Markdown reports with the paper's tables, and PNG plots (matplotlib, no screen needed)."""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

import numpy as np

from excavator_payload.dynamics import PARAM_NAMES
from excavator_payload.estimation import no_load_torques
from excavator_payload.friction import FRICTION_NAMES
from excavator_payload.identification import TAU23_NAMES, Identification
from excavator_payload.machine import Machine
from excavator_payload.records import Record

PAPER_TABLE1 = dict(zip(('pi_s1', 'pi_s2', 'pi_s3', 'pi_s4', 'pi_s5', 'pi_s6'),
                        (189.85, 318.80, 2753.27, 132.33, 8297.89, 1156.44), strict=True))
PAPER_TABLE2 = (40.98, 10.25, 8.31)
PAPER_TABLE4 = (0.33, 0.35, 0.34)
PAPER_TABLE5 = dict(zip(TAU23_NAMES,
                        (28827.71, 298.04, 592.86, 8228.37, 2571.05, 8927.32, 1386.54),
                        strict=True))
PAPER_TABLE6 = (4.20, 5.24, 5.67, 3.85)


def pyplot() -> ModuleType:
    """matplotlib's pyplot on the Agg backend (no screen needed)."""
    # matplotlib (0.8 s) only when a plot is drawn: every verb's module is imported by the CLI
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    def cell(v: object) -> str:
        if isinstance(v, float):
            return '—' if not np.isfinite(v) else f'{v:.4g}' if abs(v) < 1e4 else f'{v:.0f}'
        return str(v)
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    lines += ['| ' + ' | '.join(cell(v) for v in row) + ' |' for row in rows]
    return '\n'.join(lines)


def plot_torque_fit(path: Path, machine: Machine, ident: Identification, record: Record) -> None:
    """Measured vs predicted no-load torques over one bag (the paper's Figure 4), with
    residuals."""
    plt = pyplot()
    sig = record.signals
    pred = no_load_torques(machine, ident.model, sig)
    t = sig.t - sig.t[0]
    fig, axes = plt.subplots(4, 1, figsize=(10, 10), sharex=True)
    for row, name in zip((2, 1, 0), ('τ23', 'τ34', 'τ4'), strict=True):
        ax = axes[(2, 1, 0).index(row)]
        ax.plot(t, sig.tau_dec[:, row] / 1e3, '-', lw=0.8, label='measured')
        ax.plot(t, pred[:, row] / 1e3, '--', lw=0.8, label='predicted')
        ax.set_ylabel(f'{name} [kN·m]')
        ax.legend(loc='upper right', fontsize=8)
    axes[3].plot(t, (sig.tau_dec - pred) / 1e3, lw=0.6)
    axes[3].legend(['τ4', 'τ34', 'τ23'], fontsize=8)
    axes[3].set_ylabel('residual [kN·m]')
    axes[3].set_xlabel('time [s]')
    fig.suptitle(f'Measured (−) and predicted (−−) no-load torques: {record.path.name}')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_identification_report(out: str | Path, machine: Machine, ident: Identification,
                                static: Sequence[Record], dynamic: Sequence[Record]) -> Path:
    """report.md with Tables 1, 2, 4, 5, 6 for this machine, the full model, and plots."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    m = ident.model
    parts = [f'# Identification report: {machine.name}', '',
             f'Static bags: {", ".join(str(r.path) for r in static)}  ',
             f'Dynamic bags: {", ".join(str(r.path) for r in dynamic)}', '']
    if ident.warnings:
        parts += ['## Warnings', ''] + [f'- {w}' for w in ident.warnings] + ['']
    parts += ['## Table 1: gravitational parameters from static poses (eq. 9–10)', '',
              markdown_table(('parameter', 'estimate [kg·m]', 'std. error', 'full model', 'paper'),
                             [(n, float(v), float(s), float(ident.full.value(n)), PAPER_TABLE1[n])
                              for n, v, s in zip(ident.static.names, ident.static.values,
                                                 ident.static.std, strict=True)]),
              '', f'{ident.static.samples} training poses; condition number '
                  f'{ident.static.condition:.3g}.', '',
              '## Table 2: no-load torque prediction on held-out static poses (MAPE)', '',
              markdown_table(('torque', 'MAPE [%]', 'paper [%]'),
                             [(n, float(v), p) for n, v, p in zip(('τ4', 'τ34', 'τ23'),
                                                                  ident.static_test_mape,
                                                                 PAPER_TABLE2, strict=True)]), '',
              '## Table 4: RMSE of estimated link rates against the gyros [deg/s]', '',
              markdown_table(('link rate', 'Savitzky–Golay (ours)',
                              'smoothing spline (paper)', 'paper'),
                             [(n, float(a), float(b), p) for n, a, b, p in
                              zip(('ε̇2', 'ε̇23', 'ε̇234'), ident.velocity_rmse['savitzky_golay'],
                                  ident.velocity_rmse['smoothing_spline'], PAPER_TABLE4,
                                  strict=True)]), '',
              '## Table 5: τ23 parameters from free-space motion (eq. 17–18)', '',
              markdown_table(('parameter', 'estimate', 'std. error', 'paper'),
                             [(n, float(v), float(s), PAPER_TABLE5[n])
                              for n, v, s in zip(ident.tau23.names, ident.tau23.values,
                                                 ident.tau23.std, strict=True)]), '',
              '## Table 6: τ23 no-load prediction on the other dynamic bags (MAPE)', '',
              markdown_table(('data set', 'MAPE [%]'),
                             [(Path(b).name, float(v)) for b, v in ident.tau23_test_mape]),
              '', f'Paper: {", ".join(f"{v:.2f} %" for v in PAPER_TABLE6)}.', '',
              "## The suite's model: all rows, slew terms and cylinder friction (eq. 14 extended)",
              '', markdown_table(('parameter', 'estimate', 'std. error'),
                             [(n, float(v), float(s)) for n, v, s in
                              zip(PARAM_NAMES + FRICTION_NAMES, np.concatenate([m.pi, m.friction]),
                                  np.concatenate([m.pi_std, m.friction_std]), strict=True)]), '',
              f'Residual RMS τ4 / τ34 / τ23: '
              f'{" / ".join(f"{v:.0f}" for v in ident.full.residual_rms)} N·m; '
              f'condition number {ident.full.condition:.3g}; {ident.full.samples} samples.  ',
              f'Held friction at rest (boom, stick, bucket): '
              f'{", ".join(f"{v:.0f} N" for v in m.rest_friction)}.  ',
              f'Bucket CoG (eq. 22–23): r4 = {m.r4:.3f} m, α4 = {np.rad2deg(m.alpha4):.2f} deg.',
              '']
    figure = out / 'torque_fit.png'
    plot_torque_fit(figure, machine, ident, dynamic[-1])
    parts += ['## Figure 4: measured and predicted torques', '',
              f'![torque fit]({figure.name})', '']
    path = out / 'report.md'
    path.write_text('\n'.join(parts))
    return path
