"""rosbag2's own test bags, read from a snapshot of github:ros2/rosbag2 rather than shipped.

Files fetched from public repositories are not committed here; the bag tests copy the few
small bags they need out of a git snapshot (the search tool's `fetch`, or a clone) at
EXCAVATOR_PAYLOAD_ROSBAG2 (default /work/.mirror/ros2+rosbag2/repo), and skip without one.
"""
from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

SNAPSHOT = Path(os.environ.get('EXCAVATOR_PAYLOAD_ROSBAG2', '/work/.mirror/ros2+rosbag2/repo'))
RESOURCES = {
    'mcap/bag_with_topics_and_service_events': 'rosbag2_tests/resources/mcap/bag_with_topics_and_service_events',
    'sqlite3/bag_with_topics_and_service_events':
        'rosbag2_tests/resources/sqlite3/bag_with_topics_and_service_events',
    'mcap/wbag': 'rosbag2_py/test/resources/mcap/wbag',
    'sqlite3/talker': 'rosbag2_py/test/resources/sqlite3/talker',
    'mcap/wrong_rmw_test': 'rosbag2_tests/resources/mcap/wrong_rmw_test',
}
"""Our name → the bag directory in rosbag2 (two topics and two services' events in mcap and
sqlite3, eight topics split over five files, an old sqlite3 bag without definitions, a topic
that is not CDR)."""


def _git(*args: str) -> subprocess.CompletedProcess[bytes]:
    return subprocess.run(['git', '-C', str(SNAPSHOT), *args], capture_output=True, check=False)


def materialize(folder: Path) -> Path:
    """Copy every bag of RESOURCES under folder (skip the test when no snapshot is at hand)."""
    if _git('rev-parse', '--git-dir').returncode != 0:
        pytest.skip(f'no rosbag2 snapshot at {SNAPSHOT} (EXCAVATOR_PAYLOAD_ROSBAG2)')
    for name, source in RESOURCES.items():
        listed = _git('ls-tree', '-r', '--name-only', 'HEAD', source)
        files = listed.stdout.decode().split()
        if listed.returncode != 0 or not files:
            pytest.skip(f'{source} is not in the rosbag2 snapshot at {SNAPSHOT}')
        for file in files:
            target = folder / name / Path(file).relative_to(source)
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(_git('show', f'HEAD:{file}').stdout)
    return folder
