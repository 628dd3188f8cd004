"""The machine description: the default file, nested/flat/round-trip loading, one-line errors."""
from __future__ import annotations

import array
import copy
import math
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest

from excavator_payload import yamlio
from excavator_payload.kinematics import rotate
from excavator_payload.machine import JointLimits, Machine, MachineError, load_machine, machine_from_parameters
from excavator_payload.yamlio import ParameterFileError, flatten, load_parameter_file, unflatten, write_parameter_file

DEFAULT = Path(__file__).resolve().parents[1] / 'config' / 'machine.yaml'


@pytest.fixture(scope='module')
def default_params() -> dict[str, Any]:
    return load_parameter_file(DEFAULT)


def test_default_file_loads() -> None:
    m = load_machine(DEFAULT)
    assert isinstance(m, Machine)
    assert m.name == 'generic-14t'
    assert (m.a2, m.a3, m.a4) == (4.60, 2.50, 1.40)
    assert m.gravity == 9.80665 and m.bucket_mass_empty == 750.0 and m.pressure_scale == 1.0
    assert set(m.cylinders) == {'boom', 'stick', 'bucket'} and set(m.imus) == {'cabin', 'boom', 'stick', 'bucket'}
    assert m.cylinders['stick'].base == (2.35, 0.55) and m.cylinders['bucket'].rod_link == 'rocker'
    assert m.linkage is not None and m.linkage.branch == -1 and isinstance(m.linkage.branch, int)
    assert m.imus['bucket'].link == 'rocker'
    np.testing.assert_allclose(np.degrees(m.limits.bucket), (-140.0, 35.0), atol=1e-4)


def test_nested_flat_and_round_trip(default_params: dict[str, Any], tmp_path: Path) -> None:
    m = load_machine(DEFAULT)
    assert machine_from_parameters(default_params) == m
    flat = flatten(default_params)
    assert flat['machine.boom.length'] == 4.6
    assert machine_from_parameters(flat) == m
    rclpy_style = {k: array.array('d', v) if isinstance(v, list) else v for k, v in flat.items()}
    rclpy_style['use_sim_time'] = False
    rclpy_style['topics.cabin'] = '/excavator/imu/cabin'
    assert machine_from_parameters(rclpy_style) == m
    mixed = {'machine': {'boom.length': 4.6, **{k: v for k, v in default_params['machine'].items() if k != 'boom'}},
             'other_node_setting': 3}
    assert machine_from_parameters(mixed) == m
    assert machine_from_parameters(m.to_parameters()) == m
    out = tmp_path / 'again.yaml'
    write_parameter_file(out, m.to_parameters())
    assert load_machine(out) == m
    assert load_parameter_file(out) == m.to_parameters()


def test_flatten_unflatten() -> None:
    nested = {'a': {'b': {'c': 1.5, 'd': [1.0, 2.0]}, 'e': 'x'}, 'f': True}
    flat = flatten(nested)
    assert flat == {'a.b.c': 1.5, 'a.b.d': [1.0, 2.0], 'a.e': 'x', 'f': True}
    assert unflatten(flat) == nested
    with pytest.raises(ValueError):
        unflatten({'a.b': 1, 'a.b.c': 2})
    with pytest.raises(ValueError):
        unflatten({'a.b.c': 2, 'a.b': 1})
    with pytest.raises(ValueError):
        flatten({'a': {'b': 1}, 'a.b': 2})


def test_ints_optional_gravity_and_limits(default_params: dict[str, Any]) -> None:
    p = copy.deepcopy(default_params)
    p['machine']['bucket']['mass_empty'] = 750
    p['machine']['cylinders']['boom']['base'] = [0, -0.8]
    del p['machine']['gravity']
    del p['machine']['limits']
    m = machine_from_parameters(p)
    assert m.bucket_mass_empty == 750.0 and isinstance(m.bucket_mass_empty, float)
    assert m.cylinders['boom'].base == (0.0, -0.8)
    assert m.gravity == 9.80665
    assert m.limits == JointLimits()
    np.testing.assert_allclose(np.degrees([m.limits.boom, m.limits.stick, m.limits.bucket]),
                               [[-45, 55], [-155, -35], [-140, 35]])
    p['machine']['limits'] = {'stick': [-2.5, -0.7]}
    m = machine_from_parameters(p)
    assert m.limits.stick == (-2.5, -0.7) and m.limits.boom == JointLimits().boom


def test_yaml_1_2_numbers(tmp_path: Path) -> None:
    text = DEFAULT.read_text()
    assert 'pressure_scale: 1.0 ' in text
    f = tmp_path / 'bar.yaml'
    f.write_text(text.replace('pressure_scale: 1.0 ', 'pressure_scale: 1.0e5 ').replace('mass_empty: 750.0', 'mass_empty: 7.5e2'))
    m = load_machine(f)
    assert m.pressure_scale == 1.0e5
    assert m.bucket_mass_empty == 750.0


def test_single_node_entry_and_writer_node(tmp_path: Path) -> None:
    f = tmp_path / 'node.yaml'
    write_parameter_file(f, {'a': 1.0, 'b': [1.0, 2.0]}, node='payload_estimator')
    assert load_parameter_file(f) == {'a': 1.0, 'b': [1.0, 2.0]}
    f.write_text('/ns:\n  node:\n    ros__parameters:\n      x: 1e5\n')
    assert load_parameter_file(f) == {'x': 1.0e5}
    f.write_text('a:\n  ros__parameters: {x: 1}\nb:\n  ros__parameters: {x: 2}\n/**:\n  ros__parameters: {x: 3}\n')
    assert load_parameter_file(f) == {'x': 3}


# --- malformed files -----------------------------------------------------------------

def _delete(path: str) -> Callable[[dict[str, Any]], None]:
    def edit(p: dict[str, Any]) -> None:
        *head, last = path.split('.')
        node = p
        for k in head:
            node = node[k]
        del node[last]
    return edit


def _set(path: str, value: Any) -> Callable[[dict[str, Any]], None]:
    def edit(p: dict[str, Any]) -> None:
        *head, last = path.split('.')
        node = p
        for k in head:
            node = node[k]
        node[last] = value
    return edit


def _coincident_boom_pins(p: dict[str, Any]) -> None:
    cyl = p['machine']['cylinders']['boom']
    cyl['base'] = [float(v) for v in rotate(0.3217, cyl['rod_end'])]


def _imu_on_rocker_without_linkage(p: dict[str, Any]) -> None:
    p['machine']['cylinders']['bucket'].update(rod_link='bucket', rod_end=[-0.05, 0.45])
    del p['machine']['linkage']


MALFORMED: list[tuple[str, Callable[[dict[str, Any]], None], str, str]] = [
    ('missing key', _delete('machine.boom.length'), 'machine.boom.length', 'missing'),
    ('missing section', _delete('machine.imus'), 'machine.imus', 'missing'),
    ('unknown key', _set('machine.cylinders.boom.stroke', 1.2), 'machine.cylinders.boom.stroke', 'unknown key'),
    ('unknown top key', _set('machine.colour', 'yellow'), 'machine.colour', 'unknown key'),
    ('number for a point', _set('machine.cylinders.stick.base', 0.5), 'machine.cylinders.stick.base', 'list of 2 numbers'),
    ('point of three', _set('machine.linkage.bucket_pin', [0.1, 0.2, 0.3]), 'machine.linkage.bucket_pin', 'list of 2'),
    ('list for a mapping', _set('machine.cylinders', [1, 2]), 'machine.cylinders', 'mapping'),
    ('string number', _set('machine.bucket.mass_empty', '750'), 'machine.bucket.mass_empty', 'must be a number'),
    ('string in a point', _set('machine.cylinders.boom.rod_end', [2.35, '-0.3']), 'machine.cylinders.boom.rod_end[1]',
     'must be a number'),
    ('bool number', _set('machine.slew_offset', True), 'machine.slew_offset', 'must be a number'),
    ('number for a name', _set('machine.name', 14), 'machine.name', 'string'),
    ('negative length', _set('machine.stick.length', -2.5), 'machine.stick.length', 'positive'),
    ('zero bore', _set('machine.cylinders.boom.bore', 0), 'machine.cylinders.boom.bore', 'positive'),
    ('rod >= bore', _set('machine.cylinders.stick.rod', 0.13), 'machine.cylinders.stick.rod',
     'must be smaller than bore (0.12 m), got 0.13'),
    ('unknown link', _set('machine.imus.bucket.link', 'shovel'), 'machine.imus.bucket.link', 'unknown link'),
    ('imu on the wrong link', _set('machine.imus.boom.link', 'stick'), 'machine.imus.boom.link', "'boom'"),
    ('wrong rod link', _set('machine.cylinders.stick.rod_link', 'bucket'), 'machine.cylinders.stick.rod_link', 'joins'),
    ('wrong base link', _set('machine.cylinders.bucket.base_link', 'boom'), 'machine.cylinders.bucket.base_link', 'joins'),
    ('unknown cylinder link', _set('machine.cylinders.boom.base_link', 'chassis'), 'machine.cylinders.boom.base_link',
     'unknown link'),
    ('branch 0', _set('machine.linkage.branch', 0), 'machine.linkage.branch', '1 or -1'),
    ('branch string', _set('machine.linkage.branch', 'up'), 'machine.linkage.branch', '1 or -1'),
    ('coincident pins', _coincident_boom_pins, 'machine.cylinders.boom', 'coincide'),
    ('linkage cannot close', _set('machine.linkage.link_length', 2.0), 'machine.linkage', 'cannot close'),
    ('linkage closes on part of the range', _set('machine.linkage.link_length', 0.30), 'machine.linkage', 'cannot close'),
    ('linkage missing', _delete('machine.linkage'), 'machine.linkage', "rod_link is 'rocker'"),
    ('linkage missing for the imu', _imu_on_rocker_without_linkage, 'machine.linkage', "IMU's link is 'rocker'"),
    ('pressure_scale 0', _set('machine.pressure_scale', 0.0), 'machine.pressure_scale', 'positive'),
    ('pressure_scale negative', _set('machine.pressure_scale', -1.0e5), 'machine.pressure_scale', 'positive'),
    ('gravity 0', _set('machine.gravity', 0), 'machine.gravity', 'positive'),
    ('NaN', _set('machine.cylinders.bucket.bore', float('nan')), 'machine.cylinders.bucket.bore', 'finite'),
    ('infinite', _set('machine.slew_offset', float('inf')), 'machine.slew_offset', 'finite'),
    ('limits lo >= hi', _set('machine.limits.stick', [-0.6, -2.7]), 'machine.limits.stick', 'below'),
    ('limits in degrees', _set('machine.limits.boom', [-45, 55]), 'machine.limits.boom', 'π'),
    ('no machine tree', _delete('machine'), 'machine', 'missing'),
]


@pytest.mark.parametrize('edit,key,reason', [m[1:] for m in MALFORMED], ids=[m[0] for m in MALFORMED])
def test_malformed_machine(default_params: dict[str, Any], tmp_path: Path, edit: Callable[[dict[str, Any]], None],
                           key: str, reason: str) -> None:
    params = copy.deepcopy(default_params)
    edit(params)
    f = tmp_path / 'machine.yaml'
    write_parameter_file(f, params)
    with pytest.raises(MachineError) as info:
        load_machine(f)
    msg = str(info.value)
    assert '\n' not in msg
    assert info.value.key == key
    assert msg.startswith(f'{f}: {key}: ')
    assert reason in msg
    with pytest.raises(MachineError) as again:
        machine_from_parameters(params)
    assert str(again.value) == f'{key}: {info.value.reason}'


def test_malformed_count() -> None:
    assert len({m[2] for m in MALFORMED}) >= 14


def _file_error(tmp_path: Path, text: str | None) -> tuple[Path, str]:
    f = tmp_path / 'bad.yaml'
    if text is not None:
        f.write_text(text)
    with pytest.raises(ParameterFileError) as info:
        load_machine(f)
    msg = str(info.value)
    assert '\n' not in msg and msg.startswith(f'{f}: ')
    assert isinstance(info.value, ValueError)
    return f, msg


def test_not_yaml(tmp_path: Path) -> None:
    _, msg = _file_error(tmp_path, DEFAULT.read_text().replace('boom:   {length: 4.60}', 'boom:   {length: [4.60}'))
    assert 'not valid YAML' in msg and 'line' in msg


def test_file_missing(tmp_path: Path) -> None:
    _, msg = _file_error(tmp_path, None)
    assert 'no such file' in msg


@pytest.mark.parametrize('text,reason', [
    ('machine:\n  name: x\n', "no ros__parameters under 'machine'"),
    ('', 'empty'),
    ('- 1\n- 2\n', 'not a ROS 2 parameter file'),
    ('a:\n  ros__parameters: {x: 1}\nb:\n  ros__parameters: {x: 2}\n', 'several node entries'),
    ('/**:\n  ros__parameters: [1, 2]\n', 'not a mapping'),
    ('/**:\n  ros__parameters: {x: 1}\n  ros__parameters: {x: 2}\n', 'not valid YAML'),
], ids=['no ros__parameters', 'empty', 'list', 'two nodes', 'parameters not a mapping', 'duplicate key'])
def test_not_a_parameter_file(tmp_path: Path, text: str, reason: str) -> None:
    _, msg = _file_error(tmp_path, text)
    assert reason in msg


def test_write_keeps_floats_and_atomic(tmp_path: Path) -> None:
    f = tmp_path / 'sub' / 'params.yaml'
    write_parameter_file(f, {'p': {'pi': np.float64(math.pi), 'n': np.int64(3), 'v': np.array([1.0, 2.5]),
                                   'tiny': 1e-10, 'big': 1e20, 'whole': 750.0}})
    back = load_parameter_file(f)['p']
    assert back == {'pi': math.pi, 'n': 3, 'v': [1.0, 2.5], 'tiny': 1e-10, 'big': 1e20, 'whole': 750.0}
    assert isinstance(back['whole'], float) and isinstance(back['n'], int)
    assert [p.name for p in f.parent.iterdir()] == ['params.yaml']
    with pytest.raises(TypeError):
        write_parameter_file(f, {'bad': object()})
    assert load_parameter_file(f)['p']['n'] == 3
    assert [p.name for p in f.parent.iterdir()] == ['params.yaml']
    assert yamlio.WILDCARD_NODE in f.read_text()
