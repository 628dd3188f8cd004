"""launch/payload.launch.py compiles and names only executables and files the package installs.

`launch` is not installable here, so its modules are replaced by recorders and the
description is generated against them.
"""
from __future__ import annotations

import ast
import os
import py_compile
import runpy
import sys
import types
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
LAUNCH = REPO / 'launch' / 'payload.launch.py'


class Recorded:
    """Stands for any launch class: remembers its arguments."""

    made: list['Recorded'] = []

    def __init__(self, *args, **kwargs) -> None:
        self.kind = type(self).__name__
        self.args, self.kwargs = args, kwargs
        Recorded.made.append(self)


def _stub_modules() -> dict[str, types.ModuleType]:
    names = {
        'launch': ['LaunchDescription'],
        'launch.actions': ['DeclareLaunchArgument'],
        'launch.conditions': ['IfCondition', 'UnlessCondition'],
        'launch.substitutions': ['LaunchConfiguration', 'PathJoinSubstitution'],
        'launch_ros': [],
        'launch_ros.actions': ['Node'],
        'launch_ros.substitutions': ['FindPackageShare'],
    }
    modules = {}
    for module, classes in names.items():
        m = types.ModuleType(module)
        for cls in classes:
            setattr(m, cls, type(cls, (Recorded,), {}))
        modules[module] = m
    return modules


def _setup_kwargs() -> dict:
    """The keyword arguments setup.py gives setuptools.setup (run against a recorder, in the repo)."""
    import setuptools
    captured: dict = {}
    original = setuptools.setup
    cwd = os.getcwd()
    setuptools.setup = lambda **kw: captured.update(kw)
    try:
        os.chdir(REPO)
        runpy.run_path(str(REPO / 'setup.py'))
    finally:
        setuptools.setup = original
        os.chdir(cwd)
    return captured


@pytest.fixture(scope='module')
def description():
    saved = {k: sys.modules.get(k) for k in _stub_modules()}
    sys.modules.update(_stub_modules())
    Recorded.made.clear()
    try:
        namespace = runpy.run_path(str(LAUNCH))
        ld = namespace['generate_launch_description']()
        return ld, list(Recorded.made)
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v


def test_launch_file_compiles(tmp_path: Path) -> None:
    py_compile.compile(str(LAUNCH), cfile=str(tmp_path / 'launch.pyc'), doraise=True)
    ast.parse(LAUNCH.read_text())


def test_every_executable_is_an_installed_console_script(description) -> None:
    _, made = description
    scripts = {entry.split('=')[0].strip() for entry in _setup_kwargs()['entry_points']['console_scripts']}
    nodes = [r for r in made if r.kind == 'Node']
    executables = {n.kwargs['executable'] for n in nodes}
    assert executables == {'payload_pipeline', 'sensor_ingest', 'torque_computation', 'payload_estimator'}
    assert executables <= scripts
    assert all(n.kwargs['package'] == 'excavator_payload' for n in nodes)
    assert all('name' not in n.kwargs for n in nodes)
    conditions = {n.kwargs['executable']: n.kwargs['condition'].kind for n in nodes}
    assert conditions.pop('payload_pipeline') == 'IfCondition'
    assert set(conditions.values()) == {'UnlessCondition'}


def test_every_file_it_names_is_installed(description) -> None:
    _, made = description
    kwargs = _setup_kwargs()
    installed = {os.path.join(dst, os.path.basename(f)) for dst, files in kwargs['data_files'] for f in files}
    joins = [r for r in made if r.kind == 'PathJoinSubstitution']
    assert joins
    for join in joins:
        share, *parts = join.args[0]
        assert share.kind == 'FindPackageShare' and share.args[0] == 'excavator_payload'
        assert os.path.join('share', 'excavator_payload', *parts) in installed
    assert os.path.join('share', 'excavator_payload', 'launch', 'payload.launch.py') in installed


def test_arguments_machine_params_pipeline(description) -> None:
    _, made = description
    declared = {r.args[0]: r.kwargs for r in made if r.kind == 'DeclareLaunchArgument'}
    assert {'machine', 'params', 'pipeline', 'use_sim_time', 'namespace'} <= set(declared)
    assert 'default_value' not in declared['params']
    assert declared['pipeline']['default_value'] == 'true'
    assert declared['namespace']['default_value'] == ''


def test_every_node_takes_the_namespace_argument(description) -> None:
    _, made = description
    nodes = [r for r in made if r.kind == 'Node']
    assert len(nodes) == 4
    for node in nodes:
        ns = node.kwargs['namespace']
        assert ns.kind == 'LaunchConfiguration' and ns.args == ('namespace',), node.kwargs
