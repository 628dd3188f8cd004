"""The package builds the ament_python way with colcon and its executables run."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
EXECUTABLES = ('excavator-payload', 'sensor_ingest', 'torque_computation',
               'payload_estimator', 'payload_pipeline')


def _tracked_files() -> list[str]:
    out = subprocess.run(['git', 'ls-files', '-z'], cwd=REPO, capture_output=True, check=True)
    files = [f for f in out.stdout.decode().split('\0') if f]
    return [f for f in files if (REPO / f).is_file()]


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory: pytest.TempPathFactory) -> Path:
    colcon = Path(sys.executable).with_name('colcon')
    if not colcon.exists():
        pytest.fail(f'colcon is not installed next to {sys.executable}')
    ws = tmp_path_factory.mktemp('ws')
    src = ws / 'src' / 'excavator_payload'
    for rel in _tracked_files():
        dst = src / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / rel, dst)
    result = subprocess.run([str(colcon), 'build', '--base-paths', 'src'], cwd=ws,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    return ws / 'install' / 'excavator_payload'


def _installed_env(install: Path) -> dict[str, str]:
    site = next(install.glob('lib/python3*/site-packages'))
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(site), env.get('PYTHONPATH', '')])
    env['AMENT_PREFIX_PATH'] = str(install)
    return env


def test_colcon_installs_executables_and_share(colcon_install: Path) -> None:
    lib = colcon_install / 'lib' / 'excavator_payload'
    for name in EXECUTABLES:
        assert (lib / name).is_file(), f'{name} not installed to lib/excavator_payload'
    share = colcon_install / 'share' / 'excavator_payload'
    assert (share / 'package.xml').is_file()
    assert (share / 'config' / 'machine.yaml').is_file()
    marker = colcon_install / 'share' / 'ament_index' / 'resource_index' / 'packages'
    assert (marker / 'excavator_payload').is_file()


def test_installed_cli_runs_from_install_space(colcon_install: Path) -> None:
    exe = colcon_install / 'lib' / 'excavator_payload' / 'excavator-payload'
    env = _installed_env(colcon_install)
    result = subprocess.run([sys.executable, str(exe), '--help'], env=env, cwd=colcon_install,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert 'example:' in result.stdout
    where = subprocess.run([sys.executable, '-c', 'import excavator_payload; print(excavator_payload.__file__)'],
                           env=env, cwd=colcon_install, capture_output=True, text=True, timeout=60)
    assert str(colcon_install) in where.stdout, 'the installed copy was not the one imported'
