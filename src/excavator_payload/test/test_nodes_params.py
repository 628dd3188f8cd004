"""Node parameters: one-line startup errors naming the parameter, declarations, run-time changes."""
from __future__ import annotations

import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rcl_interfaces.msg import ParameterType
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from excavator_payload.derivatives import SavitzkyGolay
from excavator_payload.dynamics import PARAM_NAMES
from excavator_payload.friction import FRICTION_NAMES
from excavator_payload.live.processes import executable, private_domain, ros_env
from excavator_payload.model import STATIC_NAMES, PayloadModel
from excavator_payload.nodes.payload_estimator import PayloadEstimator
from excavator_payload.nodes.sensor_ingest import SensorIngest
from excavator_payload.yamlio import write_parameter_file

pytestmark = pytest.mark.dds

REPO = Path(__file__).resolve().parents[1]
MACHINE = REPO / 'config' / 'machine.yaml'


def _model(machine_name: str = 'generic-14t') -> PayloadModel:
    n, f = len(PARAM_NAMES), len(FRICTION_NAMES)
    return PayloadModel(machine_name=machine_name, pi=np.ones(n), pi_std=np.zeros(n), friction=np.zeros(f),
                        friction_std=np.zeros(f), rest_friction=np.zeros(3), static_pi_s=np.ones(len(STATIC_NAMES)),
                        r4=0.6, alpha4=0.5, filter=SavitzkyGolay())


def _edited(src: Path, dst: Path, old: str, new: str) -> Path:
    text = src.read_text()
    assert old in text
    dst.write_text(text.replace(old, new))
    return dst


@pytest.fixture(scope='module')
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp('node_params')
    model = d / 'params.yaml'
    _model().save(model)
    other = d / 'other.yaml'
    _model('generic-20t').save(other)
    tree = _model().to_parameters()
    tree['payload_model']['parameters'] = tree['payload_model']['parameters'][:-1]
    short = d / 'short.yaml'
    write_parameter_file(short, tree)
    broken = d / 'broken.yaml'
    broken.write_text('/**:\n  ros__parameters:\n    machine: [1, 2\n')
    return {
        'model': model, 'other': other, 'short': short, 'broken': broken,
        'no_stick': _edited(MACHINE, d / 'no_stick.yaml', 'stick:  {length: 2.50}', 'stick:  {lenght: 2.50}'),
        'negative': _edited(MACHINE, d / 'negative.yaml', 'boom:   {length: 4.60}', 'boom:   {length: -4.60}'),
        'rod_too_big': _edited(MACHINE, d / 'rod.yaml', 'bore: 0.115, rod: 0.080', 'bore: 0.115, rod: 0.2'),
        'int_mass': _edited(MACHINE, d / 'int_mass.yaml', 'mass_empty: 750.0', 'mass_empty: 750'),
    }


CASES = {
    # name: (executable, files, extra args, expected words in the one line)
    'no parameter file': ('sensor_ingest', [], [], ['machine', 'missing']),
    'misspelt key': ('torque_computation', ['no_stick'], [], ['machine.stick.lenght', 'unknown key']),
    'out of range': ('sensor_ingest', ['negative'], [], ['machine.boom.length', '-4.6']),
    'invalid geometry': ('payload_pipeline', ['rod_too_big', 'model'], [], ['machine.cylinders.boom.rod']),
    'no model': ('payload_estimator', [], [], ['payload_model', 'missing']),
    'model of another machine': ('payload_estimator', ['other'], [], ['payload_model.machine_name', 'generic-20t']),
    'model vector too short': ('payload_pipeline', ['short'], [], ['payload_model.parameters', '15']),
    'negative target': ('payload_estimator', ['model'], ['-p', 'truck_target_kg:=-5.0'], ['truck_target_kg']),
    'bad stale timeout': ('sensor_ingest', [], ['-p', 'stale_timeout_s:=0.0'], ['stale_timeout_s']),
    'unreadable file': ('payload_pipeline', ['broken', 'model'], [], ['--params-file', 'broken.yaml', 'YAML']),
}


@pytest.fixture(scope='module')
def startups(files: dict[str, Path]) -> dict[str, subprocess.CompletedProcess]:
    """Every case started at once (each in its own domain), each run to its exit."""
    procs = {}
    for k, (name, case) in enumerate(CASES.items()):
        exe, names, extra, _ = case
        cmd = [executable(exe), '--ros-args']
        for n in (['machine'] if names[:1] != ['no_stick'] and names[:1] not in (['negative'], ['rod_too_big'],
                                                                                ['broken']) else []) + names:
            cmd += ['--params-file', str(MACHINE if n == 'machine' else files[n])]
        cmd += extra
        if name == 'no parameter file':
            cmd = [executable(exe)]
        procs[name] = subprocess.Popen(cmd, env=ros_env(private_domain(100 + k)), stdout=subprocess.PIPE,
                                       stderr=subprocess.PIPE, text=True)
    out = {}
    for name, p in procs.items():
        try:
            stdout, stderr = p.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            p.kill()
            stdout, stderr = p.communicate()
        out[name] = subprocess.CompletedProcess(p.args, p.returncode, stdout, stderr)
    return out


@pytest.mark.parametrize('case', list(CASES))
def test_a_node_that_cannot_start_says_why_in_one_line(startups, case: str) -> None:
    result = startups[case]
    exe = CASES[case][0]
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 1, result
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith(f'{exe}: error: ')
    assert 'Traceback' not in result.stderr
    for word in CASES[case][3]:
        assert word in lines[0], lines[0]


def test_an_int_where_a_double_is_meant_is_accepted(files: dict[str, Path]) -> None:
    cmd = [executable('sensor_ingest'), '--ros-args', '--params-file', str(files['int_mass'])]
    p = subprocess.Popen(cmd, env=ros_env(private_domain(99)), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    try:
        time.sleep(4.0)
        assert p.poll() is None, p.communicate()
    finally:
        p.terminate()
        p.communicate(timeout=10)


@pytest.fixture()
def context():
    ctx = Context()
    rclpy.init(args=[], context=ctx, domain_id=private_domain(97))
    yield ctx
    rclpy.try_shutdown(context=ctx)


def _estimator(context: Context, model: Path) -> PayloadEstimator:
    return PayloadEstimator(context=context, cli_args=['--ros-args', '--params-file', str(MACHINE),
                                                       '--params-file', str(model)])


def test_declared_with_descriptors_and_ranges(context: Context, files: dict[str, Path]) -> None:
    node = _estimator(context, files['model'])
    try:
        names = set(node._parameters)
        assert {'machine.boom.length', 'machine.cylinders.bucket.rod_end', 'machine.linkage.branch',
                'payload_model.parameters', 'payload_model.filter.window_s', 'truck_target_kg', 'stale_timeout_s',
                'diagnostics_period_s', 'topics.mass', 'topics.joint_torques'} <= names
        (boom,) = node.describe_parameters(['machine.boom.length'])
        assert boom.dynamic_typing and boom.description
        assert boom.floating_point_range[0].from_value == 0.0
        (target,) = node.describe_parameters(['truck_target_kg'])
        assert target.type == ParameterType.PARAMETER_DOUBLE and target.floating_point_range
        assert node.get_parameter('machine.boom.length').value == 4.6
        assert node.machine.a2 == 4.6 and node.model.machine_name == 'generic-14t'
    finally:
        node.destroy_node()


def test_run_time_changes(context: Context, files: dict[str, Path]) -> None:
    node = _estimator(context, files['model'])
    try:
        ok = node.set_parameters([Parameter('truck_target_kg', value=12000.0)])[0]
        assert ok.successful and node.truck.target_kg == 12000.0
        bad = node.set_parameters([Parameter('truck_target_kg', value=-1.0)])[0]
        assert not bad.successful and 'truck_target_kg' in bad.reason
        assert node.truck.target_kg == 12000.0
        for name, value in (('machine.boom.length', 5.0), ('payload_model.bucket_cog.r4', 0.1), ('topics.mass', '/m')):
            result = node.set_parameters([Parameter(name, value=value)])[0]
            assert not result.successful and 'restart' in result.reason and name in result.reason
        assert node.set_parameters([Parameter('stale_timeout_s', value=2.0)])[0].successful
        assert node.health.stale_timeout_s == 2.0
        assert node.set_parameters([Parameter('diagnostics_period_s', value=0.5)])[0].successful
        assert not node.set_parameters([Parameter('diagnostics_period_s', value=0.0)])[0].successful
    finally:
        node.destroy_node()


def test_ingest_declares_only_the_machine(context: Context) -> None:
    node = SensorIngest(context=context, cli_args=['--ros-args', '--params-file', str(MACHINE)])
    try:
        assert not any(n.startswith('payload_model.') for n in node._parameters)
        pressures = node.topics['pressures']
        assert pressures == 'excavator/hydraulics/pressures'  # relative: moves with a namespace
        assert node.resolve_topic_name(pressures) == '/excavator/hydraulics/pressures'
    finally:
        node.destroy_node()


# --- integers where doubles are meant, as people write them ------------------------------------


def _call(executor, client, request, timeout: float = 10.0):
    future = client.call_async(request)
    end = time.monotonic() + timeout
    while not future.done() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    assert future.done(), 'no answer from the parameter service'
    return future.result()


@pytest.mark.dds
def test_integers_for_doubles_at_start_and_through_the_parameter_service(
    files: dict[str, Path], tmp_path: Path
) -> None:
    """`truck_target_kg:=30000` at start, then what `ros2 param set /payload_estimator
    truck_target_kg 12000` sends (an INTEGER) to the running node's set_parameters service:
    both taken as doubles."""
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterValue
    from rcl_interfaces.srv import GetParameters, SetParameters

    extra = tmp_path / 'integers.yaml'
    extra.write_text('/**:\n  ros__parameters:\n    stale_timeout_s: 2\n')
    domain = private_domain(98)
    cmd = [
        executable('payload_estimator'),
        '--ros-args',
        '--params-file',
        str(MACHINE),
        '--params-file',
        str(files['model']),
        '--params-file',
        str(extra),
        '-p',
        'truck_target_kg:=30000',
    ]
    p = subprocess.Popen(
        cmd, env=ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    ctx = Context()
    rclpy.init(args=[], context=ctx, domain_id=domain)
    node = rclpy.create_node('param_client', context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    try:
        get = node.create_client(GetParameters, '/payload_estimator/get_parameters')
        put = node.create_client(SetParameters, '/payload_estimator/set_parameters')
        assert get.wait_for_service(timeout_sec=30.0) and put.wait_for_service(timeout_sec=10.0), (
            p.poll() is None or p.communicate()
        )
        names = ['truck_target_kg', 'stale_timeout_s']
        started = _call(executor, get, GetParameters.Request(names=names)).values
        assert [v.type for v in started] == [ParameterType.PARAMETER_DOUBLE] * 2
        assert [v.double_value for v in started] == [30000.0, 2.0]

        def set_integer(value: int):
            request = SetParameters.Request(
                parameters=[
                    ParameterMsg(
                        name='truck_target_kg',
                        value=ParameterValue(
                            type=ParameterType.PARAMETER_INTEGER, integer_value=value
                        ),
                    )
                ]
            )
            return _call(executor, put, request).results[0]

        ok = set_integer(12000)
        assert ok.successful, ok.reason
        (now,) = _call(executor, get, GetParameters.Request(names=['truck_target_kg'])).values
        assert now.type == ParameterType.PARAMETER_DOUBLE and now.double_value == 12000.0
        bad = set_integer(-5)
        assert not bad.successful and 'truck_target_kg' in bad.reason
        (kept,) = _call(executor, get, GetParameters.Request(names=['truck_target_kg'])).values
        assert kept.double_value == 12000.0
        assert p.poll() is None
    finally:
        executor.shutdown(timeout_sec=0.1)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        p.terminate()
        p.communicate(timeout=10)
