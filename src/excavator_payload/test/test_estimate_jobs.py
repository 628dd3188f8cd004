"""`estimate --jobs N`: bags weighed in N processes give what one process gives, in the bags' order."""
from __future__ import annotations

import json
import subprocess
from pathlib import Path

from excavator_payload.live.processes import executable

ROOT = Path(__file__).resolve().parents[1]
MACHINE = ROOT / 'config' / 'machine.yaml'
BAGS = [ROOT / 'bags' / name for name in ('cycles', 'dynamic_loaded_800', 'static_empty', 'cycles')]


def estimate(params: Path, bags: list[Path], *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([executable('excavator-payload'), 'estimate', '--machine', str(MACHINE), '--params',
                           str(params), *map(str, bags), '--json', *extra], capture_output=True, text=True,
                          timeout=300)


def test_jobs_2_gives_the_json_of_jobs_1(params_yaml: Path) -> None:
    one, two = estimate(params_yaml, BAGS, '--jobs', '1'), estimate(params_yaml, BAGS, '--jobs', '2')
    assert one.returncode == two.returncode == 0, (one.stderr, two.stderr)
    assert two.stdout == one.stdout
    assert [entry['bag'] for entry in json.loads(two.stdout)['bags']] == [str(b) for b in BAGS]
    assert 'in 2 processes' in two.stderr and two.stderr.count('weighed ') == len(BAGS)


def test_a_bad_bag_among_many_is_one_line(params_yaml: Path, tmp_path: Path) -> None:
    empty = tmp_path / 'not_a_bag'
    empty.mkdir()
    r = estimate(params_yaml, [BAGS[0], empty, BAGS[1]], '--jobs', '2', '--quiet')
    assert r.returncode == 1 and r.stdout == ''
    assert r.stderr.count('\n') == 1 and str(empty) in r.stderr and 'Traceback' not in r.stderr
