"""Fixtures shared by the test modules: the model identified once per run, the offline lifts, the
fault tests' cycles bag and files; and a ROS_HOME of their own for every module and every test, so
that no test (nor a node it starts, in process or as a child) writes the production log, or
anything else, into the user's ROS home."""
from __future__ import annotations

import json
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from excavator_payload import bags
from excavator_payload.live.processes import executable
from fault_files import make_files

REPO = Path(__file__).resolve().parents[1]
MACHINE = REPO / 'config' / 'machine.yaml'
BAGS = REPO / 'bags'


@pytest.fixture(scope='module', autouse=True)
def module_ros_home(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """ROS_HOME for the module's own fixtures (nodes started once per module)."""
    home = tmp_path_factory.mktemp('ros_home')
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv('ROS_HOME', str(home))
        yield home


@pytest.fixture(autouse=True)
def test_ros_home(module_ros_home: Path, tmp_path_factory: pytest.TempPathFactory,
                  monkeypatch: pytest.MonkeyPatch) -> Path:
    """ROS_HOME for one test: the default production log of the nodes it starts is its own."""
    home = tmp_path_factory.mktemp('ros_home')
    monkeypatch.setenv('ROS_HOME', str(home))
    return home


@pytest.fixture(scope='session')
def params_yaml(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """PARAMS.yaml (both models) identified by `excavator-payload identify` from the shipped empty-bucket bags."""
    out = tmp_path_factory.mktemp('identify') / 'params.yaml'
    subprocess.run([executable('excavator-payload'), 'identify', '--machine', str(MACHINE),
                    '--static', str(BAGS / 'static_empty'), '--dynamic', str(BAGS / 'dynamic_empty'),
                    '-o', str(out), '--quiet'], check=True, timeout=300)
    return out


@pytest.fixture(scope='session')
def offline_lifts(params_yaml: Path) -> list[float]:
    """`excavator-payload estimate --json` lifts of the shipped cycles bag."""
    r = subprocess.run([executable('excavator-payload'), 'estimate', '--machine', str(MACHINE), '--params',
                        str(params_yaml), str(BAGS / 'cycles'), '--json', '--quiet'], capture_output=True, text=True,
                       check=True, timeout=300)
    return [lift['mass_kg'] for lift in json.loads(r.stdout)['bags'][0]['lifts']]


@pytest.fixture(scope='session')
def cycles_data() -> bags.BagData:
    """The shipped cycles bag, read once per run: the fault tests build their streams and files from it."""
    return bags.read_bag(BAGS / 'cycles')


@pytest.fixture(scope='session')
def fault_files(cycles_data: bags.BagData, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The fault tests' bags and machine files by name (fault_files.make_files)."""
    return make_files(cycles_data, tmp_path_factory.mktemp('fault_files'))
