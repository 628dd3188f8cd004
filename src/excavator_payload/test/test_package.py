"""Both packages build with colcon in one workspace (excavator_payload the ament_python way, its
interface package excavator_payload_msgs with ament_cmake against the venv's Jazzy wheels), the
executables run and the messages work from that install."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
MSGS_REPO = REPO.parent / 'excavator_payload_msgs'
EXECUTABLES = ('excavator-payload', 'sensor_ingest', 'torque_computation',
               'payload_estimator', 'payload_pipeline')


def _tracked_files(package: Path) -> list[str]:
    out = subprocess.run(['git', 'ls-files', '-z'], cwd=package, capture_output=True, check=True)
    files = [f for f in out.stdout.decode().split('\0') if f]
    return [f for f in files if (package / f).is_file()]


def _build_env() -> dict[str, str]:
    """The venv as the underlay, as the Makefile builds excavator_payload_msgs."""
    env = dict(os.environ)
    env['AMENT_PREFIX_PATH'] = sys.prefix
    env['CMAKE_PREFIX_PATH'] = sys.prefix
    return env


def _msgs_cmake_args(ws: Path) -> list[str]:
    """The Makefile's CMake variables for the msgs package (the venv's Python, the wheels' fix)."""
    hook = ws / 'src' / 'excavator_payload_msgs' / 'cmake' / 'jazzy_wheels.cmake'
    return [f'-DPython3_EXECUTABLE={sys.executable}', '-DCMAKE_BUILD_TYPE=Release',
            '-DBUILD_TESTING=OFF', f'-DCMAKE_PROJECT_INCLUDE={hook}']


@pytest.fixture(scope='module')
def colcon_workspace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    colcon = Path(sys.executable).with_name('colcon')
    if not colcon.exists():
        pytest.fail(f'colcon is not installed next to {sys.executable}')
    ws = tmp_path_factory.mktemp('ws')
    for package in (REPO, MSGS_REPO):
        for rel in _tracked_files(package):
            dst = ws / 'src' / package.name / rel
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(package / rel, dst)
    result = subprocess.run([str(colcon), 'build', '--base-paths', 'src',
                             '--cmake-args', *_msgs_cmake_args(ws)],
                            cwd=ws, env=_build_env(), capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    return ws / 'install'


@pytest.fixture(scope='module')
def colcon_install(colcon_workspace: Path) -> Path:
    return colcon_workspace / 'excavator_payload'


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


def test_the_installed_package_holds_the_product_only(colcon_install: Path) -> None:
    """No benchmark or test harness is installed, nothing installed imports a test dependency, and
    the live demo's helpers import from the install space alone."""
    package = next(colcon_install.glob('lib/python3*/site-packages')) / 'excavator_payload'
    modules = {p.relative_to(package).as_posix() for p in package.rglob('*.py')}
    assert {'live/processes.py', 'live/session.py', 'live/demo.py', 'nodes/qos.py'} <= modules
    harness = {'bench.py', 'nodes/soak.py', 'nodes/live_bench.py', 'nodes/session.py', 'nodes/processes.py',
               'nodes/demo_live.py'}
    assert not modules & harness, modules & harness
    test_deps = ('psutil', 'pytest', 'pandas', 'sympy', 'pinocchio')
    for rel in sorted(modules):
        text = (package / rel).read_text()
        assert not [d for d in test_deps if f'import {d}' in text or f'from {d} ' in text], rel
    r = subprocess.run([sys.executable, '-c', 'import excavator_payload.live.demo'], env=_installed_env(colcon_install),
                       cwd=colcon_install, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr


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


def test_colcon_installs_the_interface_package(colcon_workspace: Path) -> None:
    prefix = colcon_workspace / 'excavator_payload_msgs'
    share = prefix / 'share' / 'excavator_payload_msgs'
    for name in ('Lift', 'TruckStatus', 'PayloadState'):
        assert (share / 'msg' / f'{name}.msg').read_text() == \
            (MSGS_REPO / 'msg' / f'{name}.msg').read_text()
        assert (share / 'msg' / f'{name}.idl').is_file()
    for support in ('rosidl_typesupport_c', 'rosidl_typesupport_fastrtps_c',
                    'rosidl_typesupport_introspection_c', 'rosidl_typesupport_cpp',
                    'rosidl_generator_py'):
        assert (prefix / 'lib' / f'libexcavator_payload_msgs__{support}.so').is_file(), support
    index = prefix / 'share' / 'ament_index' / 'resource_index'
    assert (index / 'rosidl_interfaces' / 'excavator_payload_msgs').read_text().split() == [
        'msg/Lift.idl', 'msg/Lift.msg', 'msg/PayloadState.idl', 'msg/PayloadState.msg',
        'msg/TruckStatus.idl', 'msg/TruckStatus.msg']


def test_installed_messages_serialize_from_that_install(colcon_workspace: Path) -> None:
    """With the workspace's install on the paths as `source install/setup.bash` puts it (and
    the venv's own build of the package off them), the type support loads from there."""
    prefix = colcon_workspace / 'excavator_payload_msgs'
    venv_build = (Path(sysconfig.get_path('purelib')) / 'ros_excavator_payload_msgs.libs').resolve()
    env = dict(os.environ)
    env['PYTHONPATH'] = str(next(prefix.glob('lib/python3*/site-packages')))
    kept = [p for p in env.get('LD_LIBRARY_PATH', '').split(os.pathsep)
            if p and Path(p).resolve() != venv_build]
    env['LD_LIBRARY_PATH'] = os.pathsep.join([str(prefix / 'lib'), *kept])
    env['_ROS_WHEELS_BOOTSTRAP_COMPLETE'] = '1'
    code = (
        'import excavator_payload_msgs\n'
        'from excavator_payload_msgs.msg import Lift\n'
        'from rclpy.serialization import deserialize_message, serialize_message\n'
        'msg = Lift(lift_number=3, mass_kg=1782.25, flags=["top_up"])\n'
        'assert deserialize_message(serialize_message(msg), Lift) == msg\n'
        'maps = open("/proc/self/maps").read()\n'
        'print(excavator_payload_msgs.__file__)\n'
        'print([line.split()[-1] for line in maps.splitlines()\n'
        '       if "libexcavator_payload_msgs__rosidl_typesupport_fastrtps_c" in line][0])\n')
    result = subprocess.run([sys.executable, '-c', code], env=env, cwd=colcon_workspace,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    module, library = result.stdout.split()
    assert module.startswith(str(prefix)) and library.startswith(str(prefix)), result.stdout


def _sourced(ws_install: Path, command: str, cwd: Path) -> subprocess.CompletedProcess:
    """`command` in bash after sourcing the workspace (`source install/setup.bash`), as a ROS
    user runs it."""
    env = {
        k: v
        for k, v in os.environ.items()
        if not k.startswith(('AMENT_', 'COLCON_', 'CMAKE_PREFIX'))
    }
    env.pop('PYTHONPATH', None)
    env['PATH'] = os.pathsep.join(
        [
            str(Path(sys.executable).parent.parent / 'no-such-dir'),
            *[
                p
                for p in env.get('PATH', '').split(os.pathsep)
                if Path(p).resolve() != Path(sys.executable).parent.resolve()
            ],
        ]
    )
    # setup.bash where colcon-bash made one (colcon-common-extensions), else setup.sh
    setup = (
        ws_install / 'setup.bash'
        if (ws_install / 'setup.bash').is_file()
        else ws_install / 'setup.sh'
    )
    script = f'. {setup} && {command}'
    return subprocess.run(
        ['bash', '-c', script], env=env, cwd=cwd, capture_output=True, text=True, timeout=120
    )


def test_excavator_payload_is_on_path_after_sourcing(
    colcon_workspace: Path, tmp_path: Path
) -> None:
    """`source install/setup.bash` puts bin/excavator-payload on PATH (the venv's own bin
    taken off it)."""
    result = _sourced(
        colcon_workspace, 'command -v excavator-payload && excavator-payload --help', tmp_path
    )
    assert result.returncode == 0, result.stdout + result.stderr
    where, *help_text = result.stdout.splitlines()
    assert where == str(colcon_workspace / 'excavator_payload' / 'bin' / 'excavator-payload')
    assert any('example:' in line for line in help_text)


def test_ros2_run_finds_every_executable_through_the_ament_index(
    colcon_workspace: Path, tmp_path: Path
) -> None:
    """What `ros2 run excavator_payload NAME` does: <prefix of the package in the ament index>/lib/
    excavator_payload/NAME, executable; and `processes.executable`, which the tests use, finds
    the same.
    """
    code = (
        'import os, sys\n'
        'from ament_index_python.packages import get_package_prefix\n'
        'from excavator_payload.live.processes import executable\n'
        'lib = os.path.join(get_package_prefix("excavator_payload"), "lib", "excavator_payload")\n'
        'for name in sys.argv[1:]:\n'
        '    path = os.path.join(lib, name)\n'
        '    assert os.access(path, os.X_OK), path\n'
        '    assert executable(name) == path, (executable(name), path)\n'
        '    print(path)\n'
    )
    result = _sourced(
        colcon_workspace, f'{sys.executable} -c \'{code}\' {" ".join(EXECUTABLES)}', tmp_path
    )
    assert result.returncode == 0, result.stderr
    assert len(result.stdout.split()) == len(EXECUTABLES)
    run = _sourced(colcon_workspace, f'"{result.stdout.split()[0]}" estimate --help', tmp_path)
    assert run.returncode == 0 and 'BAG' in run.stdout, run.stderr


def test_bags_are_not_installed_unless_asked(colcon_install: Path, tmp_path: Path) -> None:
    share = colcon_install / 'share' / 'excavator_payload'
    assert (share / 'config' / 'machine.yaml').is_file() and not (share / 'bags').exists()
    import runpy
    import setuptools

    for value, expected in (('', False), ('1', True)):
        captured: dict = {}
        saved, cwd = setuptools.setup, os.getcwd()
        setuptools.setup = lambda **kw: captured.update(kw)
        os.environ['EXCAVATOR_PAYLOAD_INSTALL_BAGS'] = value
        try:
            os.chdir(REPO)
            runpy.run_path(str(REPO / 'setup.py'))
        finally:
            setuptools.setup = saved
            os.chdir(cwd)
            del os.environ['EXCAVATOR_PAYLOAD_INSTALL_BAGS']
        targets = {dst for dst, _ in captured['data_files']}
        assert ('share/excavator_payload/bags/cycles' in targets) == expected, targets


def test_demo_without_installed_bags_says_where_it_looked(
    colcon_workspace: Path, tmp_path: Path
) -> None:
    """From an install without the bags and outside the workspace: one line naming each place; with
    EXCAVATOR_PAYLOAD_BAGS it finds them (the check is `demo`'s own finder, not a whole demo)."""
    result = _sourced(colcon_workspace, 'excavator-payload demo --offline --out out', tmp_path)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 1 and len(lines) == 1, result.stderr
    for words in (
        'EXCAVATOR_PAYLOAD_BAGS',
        'share/excavator_payload/bags',
        'EXCAVATOR_PAYLOAD_INSTALL_BAGS',
        str(tmp_path / 'src' / 'excavator_payload' / 'bags'),
    ):
        assert words in lines[0], lines[0]
    code = 'from excavator_payload.commands.demo import shipped_paths; print(*shipped_paths())'
    found = _sourced(
        colcon_workspace,
        f'EXCAVATOR_PAYLOAD_BAGS={REPO / "bags"} {sys.executable} -c "{code}"',
        tmp_path,
    )
    assert found.returncode == 0, found.stderr
    machine, bags = found.stdout.split()
    assert bags == str(REPO / 'bags') and Path(machine).is_file()
