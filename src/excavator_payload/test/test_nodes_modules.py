"""Layers: which modules each node process loads, read from the running process itself.

Each installed executable runs as a child process with PYTHONPROFILEIMPORTTIME=1, so Python
writes every module it imports to stderr as it imports it (at start and later, in a callback,
alike), nested by who imported it. The node is started in sim time and fed two seconds of a
bag with a per-message clock, so that its data path has run, then stopped. What it must not
load: any bag library (rosbags and the compression libraries its storage plugins use: mcap,
zstandard, lz4), matplotlib, scipy (the nodes' Savitzky–Golay taps are numpy's), pandas, the
test and tooling packages, and the offline layers of the suite (the bag reader and writer, the
verbs, identification, reports, the simulator; the production log's writer, which the estimator
uses, is the exception: excavator_payload.production and sqlite3). The loaded third-party
packages are printed, each with the chain of imports that first brought it in.
"""

from __future__ import annotations

import os
import signal
import subprocess
import tempfile
import time
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticArray

from bag_cuts import first_seconds
from excavator_payload.bags import Topics
from excavator_payload.live.processes import node_command, private_domain, ros_env
from excavator_payload.live.session import Session
from excavator_payload.nodes.qos import DIAGNOSTICS_QOS
from rosbag2_player import Rosbag2Player

pytestmark = pytest.mark.dds

REPO = Path(__file__).resolve().parents[1]
MACHINE = REPO / 'config' / 'machine.yaml'
EXECUTABLES = ('sensor_ingest', 'torque_computation', 'payload_estimator', 'payload_pipeline')
PRESSURES = Topics().pressures
FED = {
    'sensor_ingest': [t for _, t, _ in Topics().streams()],
    'torque_computation': [PRESSURES],
    'payload_estimator': [],
    'payload_pipeline': [t for _, t, _ in Topics().streams()],
}
"""The bag topics each executable subscribes (the estimator alone takes joint torques, which no bag
holds: its data path runs in payload_pipeline, the same modules)."""
FORBIDDEN_PACKAGES = (
    'rosbags',
    'mcap',
    'zstandard',
    'lz4',
    'matplotlib',
    'scipy',
    'pandas',
    'sympy',
    'pinocchio',
    'pytest',
    'psutil',
    'xmlschema',
    'colcon_core',
)
OFFLINE_MODULES = (
    'excavator_payload.bags.reader',
    'excavator_payload.bags.writer',
    'excavator_payload.bags.typestore',
    'excavator_payload.commands',
    'excavator_payload.cli',
    'excavator_payload.identification',
    'excavator_payload.report',
    'excavator_payload.simulation',
    'excavator_payload.records',
    'excavator_payload.security',
    'excavator_payload.live.replay',
    'excavator_payload.live',
    'excavator_payload.nodes.monitor',
)


def import_tree(stderr: str) -> tuple[list[str], dict[str, str]]:
    """Modules in import order and each one's importer, from `-X importtime` lines.

    A module is listed once its import finished, after the modules it imported (deeper indented).
    """
    order: list[str] = []
    parent: dict[str, str] = {}
    pending: list[tuple[int, str]] = []
    for line in stderr.splitlines():
        if not line.startswith('import time:'):
            continue
        field = line.split('|', 2)[2]
        name = field.strip()
        if not name or name == 'imported package':
            continue
        depth = len(field) - len(field.lstrip(' '))
        while pending and pending[-1][0] > depth:
            parent[pending.pop()[1]] = name
        pending.append((depth, name))
        order.append(name)
    return order, parent


def chain(module: str, parent: dict[str, str]) -> str:
    out = [module]
    while out[-1] in parent and len(out) < 30:
        out.append(parent[out[-1]])
    return ' <- '.join(out)


@pytest.fixture(scope='module')
def two_seconds(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return first_seconds(
        REPO / 'bags' / 'cycles', tmp_path_factory.mktemp('modules') / 'two_s', 2.0
    )


@pytest.fixture(scope='module')
def loaded(params_yaml: Path, two_seconds: Path) -> dict[str, tuple[list[str], dict[str, str]]]:
    """Per executable: the modules its process imported, started, fed and stopped."""
    out = {}
    for k, name in enumerate(EXECUTABLES):
        domain = private_domain(51 + k)
        env = ros_env(domain) | {'PYTHONPROFILEIMPORTTIME': '1'}
        env.pop('PYTHONDONTWRITEBYTECODE', None)
        session = Session(domain, 'modules_listener')
        seen: list[str] = []
        session.node.create_subscription(
            DiagnosticArray,
            '/diagnostics',
            lambda m: seen.extend(s.name for s in m.status),
            DIAGNOSTICS_QOS,
        )
        with tempfile.TemporaryFile('w+') as log:
            proc = subprocess.Popen(
                node_command(name, MACHINE, params_yaml, sim_time=True),
                env=env,
                stdout=subprocess.DEVNULL,
                stderr=log,
            )
            try:
                session.start()
                end = time.monotonic() + 60.0
                while not seen and time.monotonic() < end and proc.poll() is None:
                    time.sleep(0.1)
                player = Rosbag2Player(
                    session.node, two_seconds, rate=2.0, clock_topics=(Topics().pressures,)
                )
                assert player.wait_for_subscribers(FED[name], 30.0, settle_s=0.5)
                player.play()
                time.sleep(1.5)
                assert proc.poll() is None, 'the node stopped'
            finally:
                if proc.poll() is None:
                    proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(5)
                session.close()
            log.seek(0)
            text = log.read()
        assert seen, text[-2000:]
        out[name] = import_tree(text)
    return out


def _loaded(modules: list[str], package: str) -> list[str]:
    return [m for m in modules if m == package or m.startswith(package + '.')]


@pytest.mark.slow
@pytest.mark.parametrize('name', EXECUTABLES)
def test_no_bag_plot_or_scipy_library_is_loaded(loaded, name: str) -> None:
    modules, parent = loaded[name]
    assert (
        'excavator_payload.nodes.common' in modules and 'rclpy' in modules
    )  # the record is there
    found = {
        p: chain(_loaded(modules, p)[0], parent) for p in FORBIDDEN_PACKAGES if _loaded(modules, p)
    }
    assert not found, found


@pytest.mark.slow
@pytest.mark.parametrize('name', EXECUTABLES)
def test_no_offline_layer_is_loaded(loaded, name: str) -> None:
    modules, parent = loaded[name]
    found = {
        p: chain(_loaded(modules, p)[0], parent) for p in OFFLINE_MODULES if _loaded(modules, p)
    }
    assert not found, found
    ours = sorted(m for m in modules if m.startswith('excavator_payload'))
    assert 'excavator_payload.bags.codec' in ours  # the one CDR codec, without rosbags
    print(f'{name}: {len(ours)} modules of the suite: {", ".join(ours)}')


@pytest.mark.slow
def test_what_is_loaded_and_why(loaded) -> None:
    """Not a check: the third-party packages each node process loads, and what brought each in."""
    stdlib = set(getattr(__import__('sys'), 'stdlib_module_names', ()))
    for name, (modules, parent) in loaded.items():
        tops: dict[str, str] = {}
        for m in modules:
            top = m.split('.')[0]
            if (
                top not in stdlib
                and not top.startswith('_')
                and top != 'excavator_payload'
                and top not in tops
            ):
                tops[top] = chain(m, parent)
        print(
            f'--- {name}: {len(modules)} modules, third-party packages: {", ".join(sorted(tops))}'
        )
        for top, why in sorted(tops.items()):
            print(f'    {top}: {why}')
    assert (
        os.environ.get('PYTHONPROFILEIMPORTTIME') is None
    )  # the children had it, not this process
