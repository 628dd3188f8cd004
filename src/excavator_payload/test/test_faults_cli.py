"""File faults: the offline commands and the node start-up on damaged, foreign, mis-scaled bags and bad
machine or parameter files, all run at once: one line on stderr, exit 1 for bad data, 2 for a usage
mistake, and the bags that are good in any form weigh as the shipped cycles bag.

The files are fault_files.py's (an excerpt of the cycles bag holding its first lift). `replay` and the
nodes start on a private ROS domain: DDS, although nothing is exchanged.
"""
from __future__ import annotations

import json
import subprocess
import tempfile
from pathlib import Path

import pytest

from excavator_payload.live.processes import executable, private_domain, ros_env
from fault_files import MACHINE

pytestmark = [pytest.mark.dds, pytest.mark.slow]


def _cases(files: dict[str, Path], params: Path) -> dict[str, tuple[str, list[str], int, list[str]]]:
    """name: (executable, arguments, exit code, words of the one stderr line)."""

    def est(bag: object, machine: Path = MACHINE, model: Path = params) -> list[str]:
        return ['estimate', '--machine', str(machine), '--params', str(model), str(bag), '--quiet', '--json']

    def replay(bag: object, *more: str) -> list[str]:
        return ['replay', str(bag), '--rate', '50', '--wait', '0', '--quiet', *more]

    def node(machine: Path, model: Path = params) -> list[str]:
        return ['--ros-args', '--params-file', str(machine), '--params-file', str(model)]

    cli = 'excavator-payload'
    return {
        'estimate: mcap': (cli, est(files['plain']), 0, []),
        'estimate: extra topics': (cli, est(files['extra topics']), 0, []),
        'estimate: sqlite3': (cli, est(files['sqlite3']), 0, []),
        'estimate: bar bag, bar machine': (cli, est(files['bar'], files['bar machine']), 0, []),
        'estimate: bar sqlite3 extra topics': (cli, est(files['bar sqlite3 extra topics'], files['bar machine']), 0,
                                               []),
        'estimate: bar bag, machine in Pa': (cli, est(files['bar']), 1, ['highest chamber pressure',
                                                                          'pressure_scale']),
        'estimate: Pa bag, machine in bar': (cli, est(files['plain'], files['bar machine']), 1,
                                             ['60 MPa', 'pressure_scale']),
        'estimate: missing bag': (cli, est('/no/such/bag'), 1, ['no such bag']),
        'estimate: truncated mcap': (cli, est(files['truncated']), 1, ['cannot read bag']),
        'estimate: corrupt chunk': (cli, est(files['corrupt chunk']), 1, ['corrupt_chunk']),
        'estimate: corrupt message index': (cli, est(files['corrupt message index']), 0, []),  # data intact
        'estimate: corrupt summary': (cli, est(files['corrupt summary']), 1, ['cannot read bag']),
        'estimate: no contract topics': (cli, est(files['foreign']), 1, ['missing topic']),
        'estimate: machine with a wrong type': (cli, est(files['plain'], files['wrong type']), 1,
                                                ['machine.boom.length', 'number']),
        'estimate: machine with a missing key': (cli, est(files['plain'], files['missing key']), 1,
                                                 ['machine.bucket.mass_empty', 'missing']),
        'estimate: parameters of another machine': (cli, est(files['plain'], files['other machine']), 1,
                                                    ['machine_name', 'generic-9t']),
        'estimate: usage, no --params': (cli, ['estimate', '--machine', str(MACHINE), str(files['plain'])], 2,
                                         ['--params']),
        'identify: corrupt chunk': (cli, ['identify', '--machine', str(MACHINE), '--static', str(files['corrupt chunk']),
                                          '--dynamic', str(files['plain']), '-o', str(files['plain'].parent / 'p.yaml'),
                                          '--quiet'], 1, ['corrupt_chunk']),
        'identify: usage, no -o': (cli, ['identify', '--machine', str(MACHINE), '--static', str(files['plain']),
                                         '--dynamic', str(files['plain'])], 2, ['-o']),
        'replay: sqlite3 with extra topics': (cli, replay(files['bar sqlite3 extra topics']), 0, []),
        'replay: missing bag': (cli, replay('/no/such/bag'), 1, ['no such bag']),
        'replay: truncated mcap': (cli, replay(files['truncated']), 1, ['cannot read bag']),
        'replay: corrupt chunk': (cli, replay(files['corrupt chunk']), 1, ['corrupt_chunk']),
        'replay: corrupt message index': (cli, replay(files['corrupt message index']), 0, []),
        'replay: corrupt summary': (cli, replay(files['corrupt summary']), 1, ['cannot read bag']),
        'replay: no contract topics': (cli, replay(files['foreign']), 1, ['missing topic']),
        'replay: usage, bad --rate': (cli, replay(files['plain'], '--rate', 'fast'), 2, ['--rate']),
        'node: machine with a wrong type': ('payload_pipeline', node(files['wrong type']), 1,
                                            ['machine.boom.length', 'number']),
        'node: machine with a missing key': ('payload_pipeline', node(files['missing key']), 1,
                                             ['machine.bucket.mass_empty', 'missing']),
        'node: parameters of another machine': ('payload_pipeline', node(files['other machine']), 1,
                                                ['payload_model.machine_name', 'generic-9t']),
        'node: missing parameter file': ('payload_pipeline', node(MACHINE, files['plain'] / 'none.yaml'), 1,
                                         ['none.yaml']),
    }


@pytest.fixture(scope='module')
def offline(fault_files: dict[str, Path], params_yaml: Path) -> dict[str, subprocess.CompletedProcess]:
    """Every case at once (start-up dominates), output through files."""
    env = ros_env(private_domain(149))
    procs = {}
    for name, (exe, argv, _, _) in _cases(fault_files, params_yaml).items():
        out, err = tempfile.TemporaryFile('w+'), tempfile.TemporaryFile('w+')
        procs[name] = (subprocess.Popen([executable(exe), *argv], stdout=out, stderr=err, text=True, env=env),
                       out, err)
    results = {}
    for name, (proc, out, err) in procs.items():
        try:
            rc = proc.wait(timeout=180)
        except subprocess.TimeoutExpired:
            proc.kill()
            rc = proc.wait()
        out.seek(0)
        err.seek(0)
        results[name] = subprocess.CompletedProcess(proc.args, rc, out.read(), err.read())
        out.close()
        err.close()
    return results


CASE_NAMES = list(_cases({k: Path(k) for k in ('plain', 'extra topics', 'sqlite3', 'bar', 'bar sqlite3 extra topics',
                                               'bar machine', 'truncated', 'corrupt chunk', 'corrupt message index',
                                               'corrupt summary', 'foreign', 'wrong type', 'missing key',
                                               'other machine')}, Path('p.yaml')))


@pytest.mark.parametrize('case', CASE_NAMES)
def test_files_exit_codes_and_one_line(offline: dict[str, subprocess.CompletedProcess],
                                       fault_files: dict[str, Path], params_yaml: Path, case: str) -> None:
    exe, _, code, words = _cases(fault_files, params_yaml)[case]
    r = offline[case]
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert r.returncode == code, (r.returncode, r.stderr[-2000:])
    assert 'Traceback' not in r.stderr
    if code == 0:
        assert not lines, r.stderr
        return
    assert len(lines) == 1, r.stderr
    verb = r.args[1] if exe == 'excavator-payload' else ''
    assert lines[0].startswith(f'{exe} {verb}: error: ' if verb else f'{exe}: error: '), lines[0]
    for word in words:
        assert word in lines[0], lines[0]


def test_bags_in_any_form_weigh_the_same(offline: dict[str, subprocess.CompletedProcess],
                                         offline_lifts: list[float]) -> None:
    """mcap, sqlite3, with extra topics, in bar on a machine in bar, with a damaged message index (rosbags reads
    the chunks, not that index, and every message is there): the same lift as the full cycles bag."""
    lifts = {case: [lift['mass_kg'] for lift in json.loads(r.stdout)['bags'][0]['lifts']]
             for case, r in offline.items() if case.startswith('estimate:') and r.returncode == 0}
    assert len(lifts) == 6
    for case, masses in lifts.items():
        assert masses == [pytest.approx(offline_lifts[0], abs=0.05)], (case, masses)
