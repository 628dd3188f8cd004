"""The `excavator-payload` command line as a user meets it (contract section 6), in subprocesses.

Each verb documents itself with an example; `identify` writes the parameter
file and the report with the paper's tables; `estimate --json` prints one JSON
object in the contract's schema on stdout, progress on stderr; user mistakes
exit 1 (bad data) or 2 (usage) with one line on stderr and no traceback.

The processes run concurrently (start-up dominates their cost); a few more
argparse mistakes and file errors are checked in-process through `cli.main`.
"""
from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from ruamel.yaml import YAML

from excavator_payload import bags, cli
from excavator_payload.cli import build_parser
from excavator_payload.derivatives import SavitzkyGolay
from excavator_payload.identification import identify
from excavator_payload.machine import load_machine
from excavator_payload.model import load_model
from excavator_payload.records import load_record
from excavator_payload.simulation import load_truth
from excavator_payload.yamlio import load_parameter_file, write_parameter_file

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
EXE = Path(sys.executable).with_name('excavator-payload')
MACHINE = ROOT / 'config' / 'machine.yaml'
BAGS = ROOT / 'bags'
CYCLES = BAGS / 'cycles'
LOADED = BAGS / 'dynamic_loaded_400'
METHOD_NAMES = {'static', 'windowed', 'moving', 'all'}


def verbs() -> list[str]:
    """The verbs this installation registers (a verb whose optional dependency is missing is left out)."""
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == 'verb')
    return sorted(sub.choices)


class Run:
    def __init__(self, argv: list[str], rc: int, out: str, err: str) -> None:
        self.argv, self.rc, self.out, self.err = argv, rc, out, err

    def __repr__(self) -> str:
        return f'Run({" ".join(self.argv)!r}, rc={self.rc}, err={self.err[-2000:]!r})'


def run_all(cases: dict[str, list[str]], timeout: float = 240.0) -> dict[str, Run]:
    """Start every case at once, wait for all; output through files (no pipe can fill up)."""
    procs = {}
    for name, argv in cases.items():
        out, err = tempfile.TemporaryFile('w+'), tempfile.TemporaryFile('w+')
        procs[name] = (argv, subprocess.Popen([str(EXE), *argv], stdout=out, stderr=err, text=True, cwd=ROOT),
                       out, err)
    results = {}
    for name, (argv, proc, out, err) in procs.items():
        rc = proc.wait(timeout=timeout)
        out.seek(0)
        err.seek(0)
        results[name] = Run(argv, rc, out.read(), err.read())
        out.close()
        err.close()
    return results


def write_foreign_bag(path: Path) -> Path:
    """A valid rosbag2 bag holding only a /chatter topic: none of the contract's five."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    msgtype = 'std_msgs/msg/String'
    string = bags.TYPESTORE.types[msgtype]
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection('/chatter', msgtype, typestore=bags.TYPESTORE)
        for k in range(50):
            writer.write(conn, 1_700_000_000_000_000_000 + k * 5_000_000,
                         bytes(bags.TYPESTORE.serialize_cdr(string(data=f'hello {k}'), msgtype)))
    return path


@pytest.fixture(scope='session')
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp('cli')


def shipped_params(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Parameters identified in-process from bags/static_empty + bags/dynamic_empty, once per session
    (test_identification.py and test_lifts.py use the same file)."""
    path = tmp_path_factory.getbasetemp() / 'shipped_params.yaml'
    if not path.exists():
        machine = load_machine(MACHINE)
        filt = SavitzkyGolay()
        static = [load_record(machine, BAGS / 'static_empty', filt)]
        dynamic = [load_record(machine, BAGS / 'dynamic_empty', filt)]
        ident = identify(machine, static, dynamic, filt.window_s, filt.order, log=lambda _: None)
        ident.model.save(path)
    return path


@pytest.fixture(scope='session')
def params(tmp_path_factory) -> Path:
    return shipped_params(tmp_path_factory)


@pytest.fixture(scope='session')
def bad_machine(work) -> Path:
    path = work / 'bad_machine.yaml'
    text = MACHINE.read_text().replace('boom:   {length: 4.60}', 'boom:   {length: -4.60}')
    assert text != MACHINE.read_text()
    path.write_text(text)
    return path


@pytest.fixture(scope='session')
def foreign_bag(work) -> Path:
    return write_foreign_bag(work / 'chatter')


@pytest.fixture(scope='session')
def runs(work, params, bad_machine, foreign_bag) -> dict[str, Run]:
    not_a_dir = work / 'a_file'
    not_a_dir.write_text('not a directory')
    other = work / 'other_machine.yaml'
    tree = load_parameter_file(params)
    tree['payload_model']['machine_name'] = 'generic-20t'
    write_parameter_file(other, tree)
    m = ['--machine', str(MACHINE)]
    est = ['estimate', *m, '--params', str(params)]
    cases = {f'help {verb}': [verb, '--help'] for verb in verbs()}
    cases.update({
        'help': ['--help'],
        'identify': ['identify', *m, '--static', str(BAGS / 'static_empty'), '--dynamic', str(BAGS / 'dynamic_empty'),
                     '-o', str(work / 'params.yaml'), '--report', str(work / 'report')],
        'estimate': [*est, str(CYCLES), str(LOADED), '--json'],
        'missing bag': [*est, str(LOADED), str(work / 'no_such_bag'), '--json', '--quiet'],
        'bad machine': ['estimate', '--machine', str(bad_machine), '--params', str(params), str(LOADED), '--json'],
        'bad option': [*est, '--frobnicate', str(LOADED)],
        'foreign bag': [*est, str(foreign_bag), '--json', '--quiet'],
        'other machine': ['estimate', *m, '--params', str(other), str(LOADED), '--json', '--quiet'],
        'unwritable outputs': ['identify', *m, '--static', str(BAGS / 'static_empty'), '--dynamic',
                               str(BAGS / 'dynamic_empty'), '-o', str(work), '--report', str(not_a_dir), '--quiet'],
    })
    return run_all(cases)


def test_help_with_an_example(runs):
    r = runs['help']
    assert r.rc == 0, r
    assert 'example' in r.out, r
    assert 'Traceback' not in r.err, r
    for verb in ('simulate', 'identify', 'estimate', 'demo'):
        assert verb in runs['help'].out


@pytest.mark.parametrize('verb', verbs())
def test_every_verb_has_help_with_an_example(runs, verb):
    r = runs[f'help {verb}']
    assert r.rc == 0, r
    assert 'example' in r.out and f'excavator-payload {verb}' in r.out, r
    assert 'Traceback' not in r.err, r


def test_identify_writes_parameters_and_the_report(runs, work, params):
    r = runs['identify']
    assert r.rc == 0, r
    assert r.out == ''  # progress and warnings go to stderr
    assert 'wrote' in r.err
    model = load_model(work / 'params.yaml', 'generic-14t')
    assert np.all(np.isfinite(model.pi)) and np.all(np.isfinite(model.friction))
    # the command runs the library's identify: the same numbers as in-process
    same = load_model(params)
    np.testing.assert_allclose(model.pi, same.pi, rtol=1e-9)
    np.testing.assert_allclose(model.friction, same.friction, rtol=1e-9, atol=1e-6)
    report = work / 'report' / 'report.md'
    text = report.read_text()
    for table in (1, 2, 4, 5, 6):
        assert f'## Table {table}:' in text, table
    for name in ('pi_s1', 'pi_s6', 'pi_d3', 'f_boom_coulomb'):
        assert f'| {name} |' in text, name
    pngs = sorted((work / 'report').glob('*.png'))
    assert pngs, 'no plot written'
    for png in pngs:
        assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and png.stat().st_size > 10_000
        assert f']({png.name})' in text  # the report shows it


def _bag_span(bag: Path) -> tuple[float, float]:
    meta = YAML(typ='safe', pure=True).load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    start = meta['starting_time']['nanoseconds_since_epoch'] * 1e-9
    return start, start + meta['duration']['nanoseconds'] * 1e-9


def _number_or_null(v) -> bool:
    return v is None or (isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v))


def test_estimate_json_follows_the_contract(runs):
    r = runs['estimate']
    assert r.rc == 0, r
    decoder = json.JSONDecoder()
    doc, end = decoder.raw_decode(r.out)
    assert r.out[end:].strip() == ''  # ONE object, nothing else on stdout
    assert r.out.count('\n') == 1
    assert 'weighing' in r.err  # progress on stderr
    assert set(doc) == {'bags'}
    assert [b['bag'] for b in doc['bags']] == [str(CYCLES), str(LOADED)]
    for entry in doc['bags']:
        # the contract's keys (the suite may add its own beside them)
        assert set(entry) >= {'bag', 'estimate_kg', 'methods', 'lifts'}
        assert _number_or_null(entry['estimate_kg'])
        assert set(entry['methods']) >= METHOD_NAMES
        for name in METHOD_NAMES:
            method = entry['methods'][name]
            assert set(method) == {'mass_kg', 'samples'}, name
            assert _number_or_null(method['mass_kg'])
            assert isinstance(method['samples'], int) and method['samples'] >= 0
            assert (method['mass_kg'] is None) == (method['samples'] == 0), (name, method)
        lo, hi = _bag_span(Path(entry['bag']))
        for lift in entry['lifts']:
            assert set(lift) == {'start', 'end', 'mass_kg', 'sigma_kg', 'gross_kg', 'tare_kg', 'tared', 'partial',
                                 'flags'}
            assert all(isinstance(lift[k], float) for k in ('start', 'end', 'mass_kg', 'sigma_kg', 'gross_kg'))
            assert lift['sigma_kg'] > 0.0 and isinstance(lift['tared'], bool) and isinstance(lift['flags'], list)
            assert lift['mass_kg'] == pytest.approx(lift['gross_kg'] - (lift['tare_kg'] if lift['tared'] else 0.0),
                                                    abs=0.02)
            # absolute log times inside the bag, not counted from its first message
            assert lo <= lift['start'] < lift['end'] <= hi, (lift, lo, hi)
    cycles, loaded = doc['bags']
    assert len(cycles['lifts']) == len(load_truth(CYCLES)['lifts'])
    assert cycles['estimate_kg'] is None  # several bucketfuls: no single load to report
    assert loaded['lifts'] == []  # free-space motion with one load: no dig, no dump
    truth = load_truth(LOADED)['payload_kg']
    assert loaded['estimate_kg'] == pytest.approx(truth, rel=0.05)  # a sanity check, not the benchmark
    assert loaded['estimate_kg'] == loaded['methods']['windowed']['mass_kg']


def _user_error(r: Run, rc: int, *words: str) -> None:
    assert r.rc == rc, r
    assert 'Traceback' not in r.err and 'Traceback' not in r.out, r
    lines = r.err.strip().splitlines()
    assert len(lines) == 1, r
    assert 'error' in lines[0]
    for word in words:
        assert word in lines[0], (word, r)


def test_missing_bag(runs, work):
    r = runs['missing bag']
    assert r.out == ''  # nothing is weighed before the bags are checked
    _user_error(r, 1, str(work / 'no_such_bag'))


def test_bad_machine_file(runs, work, capsys):
    _user_error(runs['bad machine'], 1, 'machine.boom.length')
    assert cli.main(['identify', '--machine', str(work / 'none.yaml'), '--static', str(BAGS / 'static_empty'),
                     '--dynamic', str(BAGS / 'dynamic_empty'), '-o', str(work / 'p.yaml')]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(work / 'none.yaml') in err[0]


def test_bad_options_exit_2(runs, params, capsys):
    _user_error(runs['bad option'], 2, '--frobnicate')
    for argv, word in ((['weigh-everything'], 'weigh-everything'),
                       (['estimate', '--machine', str(MACHINE), str(LOADED)], '--params'),
                       (['identify', '--machine', str(MACHINE), '--static', 'a', '--dynamic', 'b', '-o', 'c',
                         '--window', 'wide'], '--window')):
        with pytest.raises(SystemExit) as exc:
            cli.main(argv)
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and word in err[0], err


def test_bag_without_the_contract_topics(runs, foreign_bag, params, work, capsys):
    r = runs['foreign bag']
    _user_error(r, 1, str(foreign_bag), '/excavator/')
    assert r.out == ''
    empty = work / 'empty_dir'
    empty.mkdir(exist_ok=True)
    assert cli.main(['estimate', '--machine', str(MACHINE), '--params', str(params), str(empty), '--quiet']) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(empty) in err[0], err


def test_parameters_of_another_machine(runs):
    _user_error(runs['other machine'], 1, 'payload_model.machine_name', 'generic-20t')


def test_unwritable_outputs_are_a_user_error(runs, work):
    _user_error(runs['unwritable outputs'], 1, str(work))
