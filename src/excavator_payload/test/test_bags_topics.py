"""excavator_payload.topics: the contract's topic names, importable without rosbags (the nodes)."""
from __future__ import annotations

import subprocess
import sys

import pytest

from excavator_payload import bags, topics
from excavator_payload.topics import IMU_TYPE, PRESSURE_TYPE, Topics


def test_contract_defaults_and_overrides() -> None:
    t = Topics()
    assert t.streams() == [
        ('cabin', '/excavator/imu/cabin', IMU_TYPE), ('boom', '/excavator/imu/boom', IMU_TYPE),
        ('stick', '/excavator/imu/stick', IMU_TYPE), ('bucket', '/excavator/imu/bucket', IMU_TYPE),
        ('pressures', '/excavator/hydraulics/pressures', PRESSURE_TYPE),
    ]
    assert Topics(bucket='/rocker/imu').imu('bucket') == '/rocker/imu'
    with pytest.raises(KeyError, match='unknown IMU'):
        t.imu('pressures')
    assert bags.Topics is Topics and bags.IMU_TYPE == topics.IMU_TYPE


def _modules_after(statement: str) -> set[str]:
    code = f'import sys\n{statement}\nprint(" ".join(sorted(sys.modules)))'
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True,
                         timeout=120)
    return set(out.stdout.split())


@pytest.mark.parametrize('module', ['excavator_payload.nodes.params', 'excavator_payload.topics',
                                    'excavator_payload.nodes.conversions',
                                    'excavator_payload.bags'])
def test_importing_does_not_import_rosbags(module: str) -> None:
    loaded = _modules_after(f'import {module}')
    assert module in loaded
    heavy = sorted(m for m in loaded if m.split('.')[0] in ('rosbags', 'lz4', 'zstd', 'apsw')
                   or m.startswith('backports.zstd'))
    assert heavy == []


def test_bag_functions_load_rosbags_when_used() -> None:
    loaded = _modules_after('from excavator_payload.bags import read_bag, write_bag, TYPESTORE')
    assert {'rosbags.rosbag2', 'excavator_payload.bags.reader',
            'excavator_payload.bags.writer'} <= loaded
    with pytest.raises(AttributeError, match='no attribute'):
        bags.not_a_name  # noqa: B018
    assert {'read_bag', 'write_bag', 'TYPESTORE'} <= set(dir(bags))
