"""`excavator-payload records` as a site manager meets it.

A log of three trucks over two days (one overloaded, one in progress, a partial lift, a lift
without gross and tare) is written in-process with a fixed clock, and read with TZ=UTC:
`list` and its filters, `export --csv` read back with pandas in the documented columns,
`summary` against figures computed here, `verify` on the untouched log, a tampered copy and a
wrong head hash, `salvage` of a damaged copy, a log read while its writer holds it, and the
user mistakes, each one line on stderr with exit 2 (usage) or 1 (bad data), never a traceback.

The main cases run as subprocesses of the installed CLI, all at once; the others through
`cli.main` in this process, since the CLI's start-up (it imports every verb, scipy included)
costs seconds of CPU a run on this two-core machine.
"""
from __future__ import annotations

import datetime as dt
import io
import os
import shutil
import sqlite3
import subprocess
import sys
import tempfile
import time
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pandas as pd
import pytest

from excavator_payload import cli
from excavator_payload.commands import records
from excavator_payload.production import ProductionLog, ProductionReader

EXE = Path(sys.executable).with_name('excavator-payload')
SHA = 'ab' * 32
DAY1 = dt.datetime(2026, 5, 9, 6, 0, tzinfo=dt.timezone.utc).timestamp()
DAY2 = DAY1 + 86400.0
SUBCOMMANDS = ('list', 'export', 'summary', 'verify', 'salvage')
IN_SUBPROCESS = ('list', 'export', 'summary_day1', 'verify_tampered', 'missing', 'bad_day',
                 'live')


class Clock:
    """A wall clock that moves 90 s per record, or jumps when told."""

    def __init__(self, t: float) -> None:
        self.t = t

    def __call__(self) -> float:
        self.t += 90.0
        return self.t


def write_log(path: Path) -> None:
    """Truck 1 (day 1): 5 × 4200 kg against 20 t, overloaded. Truck 2 (day 1): target 30 t,
    4 lifts, one partial, one without gross and tare. Truck 3 (day 2): 3 lifts, in progress."""
    clock = Clock(DAY1)
    with ProductionLog(path, machine='generic-14t', params_sha256=SHA, target_kg=20000.0,
                       clock=clock) as log:
        for k in range(5):
            log.add_lift(1000.0 + 20 * k, 1004.5 + 20 * k, 4200.0, gross_kg=4280.0,
                         tare_kg=80.0, sigma_kg=6.0, flags=['tare_on'])
        log.close_truck()
        log.set_target(30000.0)
        for k, mass in enumerate((3900.5, 4100.25, 1200.0, 4000.0)):
            log.add_lift(2000.0 + 20 * k, 2004.0 + 20 * k, mass,
                         gross_kg=None if k == 3 else mass + 80.0,
                         tare_kg=None if k == 3 else 80.0, sigma_kg=5.5, partial=k == 2,
                         flags=['tare_on', 'partial'] if k == 2 else ['tare_on'])
        assert not log.add_lift(2000.0, 2004.0, 3900.5).written
        log.close_truck()
        clock.t = DAY2
        for k, mass in enumerate((5000.0, 5100.0, 4900.0)):
            log.add_lift(3000.0 + 20 * k, 3004.0 + 20 * k, mass, sigma_kg=7.0,
                         method='analytical' if k == 1 else 'least_squares')


class Run:
    def __init__(self, argv: list[str], rc: int, out: str, err: str) -> None:
        self.argv, self.rc, self.out, self.err = argv, rc, out, err

    def __repr__(self) -> str:
        return f'Run({" ".join(self.argv)!r}, rc={self.rc}, out={self.out[-800:]!r}, ' \
               f'err={self.err[-800:]!r})'


def run_all(cases: dict[str, list[str]], env: dict[str, str]) -> dict[str, Run]:
    """Start every case at once, then wait for all (output through files)."""
    procs = {}
    for name, argv in cases.items():
        out, err = tempfile.TemporaryFile('w+'), tempfile.TemporaryFile('w+')
        procs[name] = (argv, subprocess.Popen([str(EXE), *argv], stdout=out, stderr=err,
                                              text=True, env=env), out, err)
    results = {}
    for name, (argv, proc, out, err) in procs.items():
        rc = proc.wait(timeout=120)
        out.seek(0)
        err.seek(0)
        results[name] = Run(argv, rc, out.read(), err.read())
        out.close()
        err.close()
    return results


def call(argv: list[str]) -> Run:
    """`excavator-payload ARGV` through cli.main in this process."""
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        try:
            rc = cli.main(argv)
        except SystemExit as exc:
            rc = exc.code if isinstance(exc.code, int) else 1
    return Run(argv, rc, out.getvalue(), err.getvalue())


@pytest.fixture(scope='module')
def utc_env(tmp_path_factory: pytest.TempPathFactory):
    """TZ=UTC and a ROS_HOME of the test's own, in this process and its children."""
    saved = {k: os.environ.get(k) for k in ('TZ', 'ROS_HOME')}
    os.environ['TZ'] = 'UTC'
    os.environ['ROS_HOME'] = str(tmp_path_factory.mktemp('ros_home'))
    time.tzset()
    yield Path(os.environ['ROS_HOME'])
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v
    time.tzset()


@pytest.fixture(scope='module')
def runs(tmp_path_factory: pytest.TempPathFactory, utc_env: Path) -> dict[str, Run]:
    work = tmp_path_factory.mktemp('records')
    log = work / 'production.db'
    write_log(log)
    tampered = work / 'tampered.db'
    shutil.copy(log, tampered)
    db = sqlite3.connect(tampered)
    db.execute("UPDATE record SET mass_kg = 3000 WHERE kind = 'lift' AND truck = 2 AND lift = 2")
    db.commit()
    db.close()
    damaged = work / 'damaged.db'
    data = bytearray(log.read_bytes())
    data[-4096:] = bytes(4096)
    damaged.write_bytes(bytes(data))
    not_a_log = work / 'notes.txt'
    not_a_log.write_text('shift notes\n' * 100)
    (utc_env / 'excavator_payload').mkdir(parents=True)
    shutil.copy(log, utc_env / 'excavator_payload' / 'production.db')
    with ProductionReader(log) as r:
        head = r.verify().head
    L = ['--log', str(log)]
    cases = {
        'help': ['records', '--help'],
        **{f'help_{c}': ['records', c, '--help'] for c in SUBCOMMANDS},
        'list': ['records', 'list', *L],
        'list_default': ['records', 'list'],
        'list_truck': ['records', 'list', *L, '--truck', '2'],
        'list_day2': ['records', 'list', *L, '--day', '2026-05-10'],
        'export': ['records', 'export', *L, '--csv', str(work / 'lifts.csv')],
        'export_day1': ['records', 'export', *L, '--day', '2026-05-09', '--csv', '-'],
        'summary': ['records', 'summary', *L],
        'summary_day1': ['records', 'summary', *L, '--day', '2026-05-09'],
        'summary_empty': ['records', 'summary', *L, '--day', '2020-01-01'],
        'verify': ['records', 'verify', *L],
        'verify_head': ['records', 'verify', *L, '--head', head],
        'verify_other_head': ['records', 'verify', *L, '--head', 'cd' * 32],
        'verify_tampered': ['records', 'verify', '--log', str(tampered)],
        'salvage': ['records', 'salvage', '--log', str(damaged), '-o', str(work / 'new.db')],
        'missing': ['records', 'list', '--log', str(work / 'nope.db')],
        'not_a_log': ['records', 'summary', '--log', str(not_a_log)],
        'damaged': ['records', 'list', '--log', str(damaged)],
        'verify_damaged': ['records', 'verify', '--log', str(damaged)],
        'bad_day': ['records', 'list', *L, '--day', '2026-02-30'],
        'bad_day_format': ['records', 'summary', *L, '--day', '9.5.2026'],
        'bad_truck': ['records', 'list', *L, '--truck', 'two'],
        'no_csv': ['records', 'export', *L],
        'csv_in_missing_folder': ['records', 'export', *L, '--csv', str(work / 'no' / 'x.csv')],
        'no_subcommand': ['records'],
        'unknown_subcommand': ['records', 'delete', *L],
        'bad_head': ['records', 'verify', *L, '--head', 'xyz'],
        'live': ['records', 'export', '--log', str(work / 'live.db'), '--csv', '-'],
    }
    with ProductionLog(work / 'live.db', machine='generic-14t', params_sha256=SHA) as live:
        live.add_lift(10.0, 14.0, 777.0)
        results = run_all({k: v for k, v in cases.items() if k in IN_SUBPROCESS}, dict(os.environ))
        live.add_lift(20.0, 24.0, 778.0)
        assert live.verify().ok and len(live.restore().lifts) == 2
    results.update({k: call(v) for k, v in cases.items() if k not in IN_SUBPROCESS})
    results['_work'] = Run([str(work)], 0, '', '')
    return results


@pytest.mark.slow
def test_every_subcommand_documents_itself_with_an_example(runs: dict[str, Run]) -> None:
    assert runs['help'].rc == 0
    for c in SUBCOMMANDS:
        assert c in runs['help'].out
        r = runs[f'help_{c}']
        assert r.rc == 0 and 'example:\n  excavator-payload records ' + c in r.out, r
    for column in records.CSV_COLUMNS:
        assert column in runs['help_export'].out


def test_csv_columns_are_documented_in_the_module() -> None:
    documented = []
    for line in records.__doc__.split('in this order:\n\n', 1)[1].splitlines():
        if line.startswith('    '):
            documented += [w.strip() for w in line.strip().split('  ')[0].split(',')]
    assert tuple(documented) == records.CSV_COLUMNS


@pytest.mark.slow
def test_list_shows_trucks_and_lifts(runs: dict[str, Run]) -> None:
    r = runs['list']
    assert r.rc == 0 and r.err == '', r
    assert [line.split()[1] for line in r.out.splitlines() if line.startswith('truck ')] == \
        ['1', '2', '3']
    assert 'target 20000 kg' in r.out and 'target 30000 kg' in r.out
    assert '5 lifts 21000.0 kg  OVERLOADED' in r.out
    assert '4 lifts 13200.8 kg' in r.out and 'in progress' in r.out
    assert '1200.0' in r.out and 'tare_on, partial' in r.out and 'analytical' in r.out
    assert runs['list_default'].rc == 0 and runs['list_default'].out == r.out
    truck = runs['list_truck']
    assert truck.rc == 0 and 'truck 2 ' in truck.out and 'truck 1 ' not in truck.out
    day2 = runs['list_day2']
    assert day2.rc == 0 and [line.split()[1] for line in day2.out.splitlines()
                             if line.startswith('truck ')] == ['3'], day2


@pytest.mark.slow
def test_export_loads_in_pandas_with_the_documented_columns(runs: dict[str, Run]) -> None:
    r = runs['export']
    assert r.rc == 0 and 'wrote 12 lifts of 3 trucks' in r.err, r
    df = pd.read_csv(Path(runs['_work'].argv[0]) / 'lifts.csv')
    assert tuple(df.columns) == records.CSV_COLUMNS
    assert len(df) == 12
    assert df['truck'].tolist() == [1] * 5 + [2] * 4 + [3] * 3
    assert df['lift'].tolist() == [1, 2, 3, 4, 5, 1, 2, 3, 4, 1, 2, 3]
    assert df['mass_kg'].tolist() == [4200.0] * 5 + [3900.5, 4100.25, 1200.0, 4000.0,
                                                     5000.0, 5100.0, 4900.0]
    assert df['partial'].dtype == bool and df['partial'].tolist() == [False] * 7 + [True] + \
        [False] * 4
    assert df['gross_kg'].isna().tolist() == [False] * 8 + [True] * 4
    assert df['flags'].iloc[7] == 'tare_on;partial'
    assert df['method'].tolist()[-3:] == ['least_squares', 'analytical', 'least_squares']
    written = pd.to_datetime(df['written_at'], utc=True)
    assert (written.dt.date.astype(str).tolist() == ['2026-05-09'] * 9 + ['2026-05-10'] * 3)
    assert df['truck_closed_at'].isna().tolist() == [False] * 9 + [True] * 3
    assert df['truck_total_kg'].iloc[0] == 21000.0 and df['truck_target_kg'].iloc[5] == 30000.0
    assert (df['start_s'] < df['end_s']).all()
    assert set(df['params_sha256']) == {SHA} and df['hash'].str.len().eq(64).all()
    assert df['record'].is_monotonic_increasing
    day1 = runs['export_day1']
    assert day1.rc == 0
    assert day1.out.splitlines()[0] == ','.join(records.CSV_COLUMNS)
    assert len(day1.out.splitlines()) == 1 + 9


def summary_figures(text: str) -> dict[str, str]:
    """The figures of `records summary`: 'key  value' lines above the per-truck table."""
    out = {}
    for line in text.splitlines()[1:]:
        if line.split()[:2] == ['truck', 'lifts']:
            break
        out[line[:20].strip()] = line[20:].strip()
    return out


@pytest.mark.slow
def test_summary_figures(runs: dict[str, Run]) -> None:
    whole = summary_figures(runs['summary'].out)
    assert runs['summary'].rc == 0, runs['summary']
    masses = [4200.0] * 5 + [3900.5, 4100.25, 1200.0, 4000.0] + [5000.0, 5100.0, 4900.0]
    assert whole['trucks'] == '3 (1 in progress)'
    assert whole['lifts'] == '12 (1 partial)'
    assert whole['tonnes'] == f'{sum(masses) / 1000:.2f} t'
    assert whole['mean lift'] == f'{sum(masses) / len(masses):.0f} kg'
    assert whole['overloaded trucks'] == '1 (1)'
    assert 'OVERLOADED by 1000 kg' in runs['summary'].out
    day1 = summary_figures(runs['summary_day1'].out)
    assert day1['trucks'] == '2 (0 in progress)'
    assert day1['tonnes'] == f'{sum(masses[:9]) / 1000:.2f} t'
    assert day1['first lift'] == '2026-05-09 06:03:00'
    assert runs['summary_day1'].out.startswith('shift summary: 2026-05-09')
    empty = summary_figures(runs['summary_empty'].out)
    assert runs['summary_empty'].rc == 0 and empty['lifts'] == '0' and empty['mean lift'] == '—'


@pytest.mark.slow
def test_verify(runs: dict[str, Run]) -> None:
    ok = runs['verify']
    assert ok.rc == 0 and ok.out.startswith('OK: ') and len(ok.out.splitlines()) == 1, ok
    assert '18 records, chain intact' in ok.out
    assert runs['verify_head'].rc == 0 and 'passes through' in runs['verify_head'].out
    other = runs['verify_other_head']
    assert other.rc == 1 and 'no record has the head hash' in other.err, other
    bad = runs['verify_tampered']
    assert bad.rc == 1 and bad.out == '' and len(bad.err.splitlines()) == 1, bad
    assert 'record 11 (lift 2 of truck 2' in bad.err and 'edited' in bad.err


@pytest.mark.slow
def test_salvage_of_a_damaged_log(runs: dict[str, Run]) -> None:
    r = runs['salvage']
    assert r.rc == 0 and 'copied ' in r.out, r
    new = Path(runs['_work'].argv[0]) / 'new.db'
    with ProductionReader(new) as log:
        copied = log.verify().records
        assert copied >= 1 and log.trucks()[0].lifts[0].mass_kg == 4200.0
    assert str(copied) in r.out.split()[1]


USER_MISTAKES = {'missing': (1, 'no such production log'),
                 'not_a_log': (1, 'not a production log'),
                 'damaged': (1, 'records salvage'),
                 'verify_damaged': (1, 'the file: damaged'),
                 'bad_day': (2, 'not a date YYYY-MM-DD'),
                 'bad_day_format': (2, 'not a date YYYY-MM-DD'),
                 'bad_truck': (2, 'not a truck number'),
                 'no_csv': (2, '--csv'),
                 'csv_in_missing_folder': (1, 'does not exist'),
                 'no_subcommand': (2, 'required'),
                 'unknown_subcommand': (2, 'invalid choice'),
                 'bad_head': (2, 'not a record hash')}


@pytest.mark.slow
@pytest.mark.parametrize('case', sorted(USER_MISTAKES))
def test_user_mistakes_are_one_line(runs: dict[str, Run], case: str) -> None:
    rc, words = USER_MISTAKES[case]
    r = runs[case]
    assert r.rc == rc and words in r.err, r
    assert len(r.err.strip().splitlines()) == 1 and 'Traceback' not in r.err, r


@pytest.mark.slow
def test_reads_while_the_weigher_writes(runs: dict[str, Run]) -> None:
    """Another process reads the writer's last durable lift while the writer holds the log,
    and the writer goes on (the fixture adds a lift after the read)."""
    r = runs['live']
    assert r.rc == 0, r
    assert r.out.splitlines()[1].split(',')[5] == '777.0' and len(r.out.splitlines()) == 2
