"""Every dependency key of both package.xml files resolves as `rosdep install --from-paths src
--ignore-src` resolves it on Ubuntu 24.04 (noble) with ROS 2 Jazzy.

A key is a package of the workspace (src/, `--ignore-src`), a package released into Jazzy
(rosdistro's jazzy/distribution.yaml), or a system key of rosdistro's rosdep/base.yaml or
rosdep/python.yaml with a rule for ubuntu noble (a package list, or an installer such as pip).
The rosdistro files are read from a git snapshot of github:ros/rosdistro (the search tool's
`fetch`, or a clone) at EXCAVATOR_PAYLOAD_ROSDISTRO (default /work/.mirror/ros+rosdistro/repo),
not shipped; the check skips without one.
"""

from __future__ import annotations

import os
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
SRC = REPO.parent
SNAPSHOT = Path(os.environ.get('EXCAVATOR_PAYLOAD_ROSDISTRO', '/work/.mirror/ros+rosdistro/repo'))
RUN_TAGS = ('depend', 'exec_depend', 'build_depend', 'buildtool_depend', 'build_export_depend')
TEST_TAGS = ('test_depend',)
PIP_ONLY = {'python3-rosbags-pip': 'rosbags'}
"""Keys that resolve to pip on noble: rosdep's pip installer, which PEP 668 blocks on Ubuntu 24.04
unless PIP_BREAK_SYSTEM_PACKAGES=1 (docs/machine.md says so)."""


def _show(path: str) -> str:
    r = subprocess.run(
        ['git', '-C', str(SNAPSHOT), 'show', f'HEAD:{path}'], capture_output=True, check=False
    )
    if r.returncode != 0:
        pytest.skip(
            f'no rosdistro snapshot with {path} at {SNAPSHOT} (EXCAVATOR_PAYLOAD_ROSDISTRO)'
        )
    return r.stdout.decode()


@pytest.fixture(scope='module')
def rosdep_rules() -> dict:
    rules: dict = {}
    for name in ('rosdep/base.yaml', 'rosdep/python.yaml'):
        rules.update(yaml.safe_load(_show(name)))
    return rules


@pytest.fixture(scope='module')
def jazzy_packages() -> set[str]:
    distribution = yaml.safe_load(_show('jazzy/distribution.yaml'))
    names = set()
    for repo, entry in distribution['repositories'].items():
        release = entry.get('release')
        if release:
            names.update(release.get('packages', [repo]))
    return names


def _workspace_packages() -> dict[str, Path]:
    return {ET.parse(p).getroot().findtext('name'): p for p in SRC.glob('*/package.xml')}


def _keys(package_xml: Path, tags: tuple[str, ...]) -> list[str]:
    root = ET.parse(package_xml).getroot()
    return [e.text.strip() for tag in tags for e in root.findall(tag)]


def noble_rule(rules: dict, key: str) -> object:
    """What rosdep installs for `key` on ubuntu noble (apt packages, or an installer dict),
    None if it has no rule there."""
    ubuntu = (rules.get(key) or {}).get('ubuntu')
    if isinstance(ubuntu, dict) and not set(ubuntu) & {'pip', 'apt', 'source'}:
        ubuntu = ubuntu.get('noble', ubuntu.get('*'))
    return ubuntu or None


def _unresolved(keys: list[str], rules: dict, released: set[str]) -> list[str]:
    ours = set(_workspace_packages())
    return [
        k for k in keys if k not in ours and k not in released and noble_rule(rules, k) is None
    ]


def test_the_workspace_holds_both_packages() -> None:
    assert {'excavator_payload', 'excavator_payload_msgs'} <= set(_workspace_packages())


@pytest.mark.slow
@pytest.mark.parametrize('package', ['excavator_payload', 'excavator_payload_msgs'])
def test_every_run_and_build_key_resolves_on_noble(
    package: str, rosdep_rules: dict, jazzy_packages: set[str]
) -> None:
    """`rosdep install --from-paths src --ignore-src -t exec`, and the build keys of the msgs."""
    keys = _keys(_workspace_packages()[package], RUN_TAGS)
    assert keys
    assert _unresolved(keys, rosdep_rules, jazzy_packages) == []


@pytest.mark.slow
def test_every_test_key_resolves_on_noble(rosdep_rules: dict, jazzy_packages: set[str]) -> None:
    keys = _keys(_workspace_packages()['excavator_payload'], TEST_TAGS)
    assert keys and _unresolved(keys, rosdep_rules, jazzy_packages) == []


@pytest.mark.slow
def test_rosbags_resolves_to_pip_and_nothing_else_does(rosdep_rules: dict) -> None:
    """rosbags is on PyPI only: its key installs with pip; every other system key is apt's."""
    keys = _keys(_workspace_packages()['excavator_payload'], RUN_TAGS + TEST_TAGS)
    pip = {
        k: noble_rule(rosdep_rules, k)
        for k in keys
        if isinstance(noble_rule(rosdep_rules, k), dict)
    }
    assert set(pip) == set(PIP_ONLY), pip
    for key, package in PIP_ONLY.items():
        assert pip[key] == {'pip': {'packages': [package]}}


@pytest.mark.slow
def test_the_check_fails_for_a_key_that_does_not_exist(
    rosdep_rules: dict, jazzy_packages: set[str]
) -> None:
    assert _unresolved(
        ['python3-rosbags', 'python3-no-such-thing', 'rclpy'], rosdep_rules, jazzy_packages
    ) == ['python3-rosbags', 'python3-no-such-thing']
