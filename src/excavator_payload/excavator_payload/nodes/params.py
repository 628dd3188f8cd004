"""Declaring, validating and guarding the nodes' ROS parameters.

The `machine.*` tree is declared from `Machine.to_parameters()` of the shipped
default machine (every key the description can hold, with a description and
a FloatingPointRange where a number has a natural range) plus any `machine.*`
name the parameter files give; `payload_model.*` likewise from
`PayloadModel.to_parameters()`. Numbers are dynamically typed, since a ROS
file may write `750` for a double; the core's parsers (`machine_from_parameters`,
`model_from_parameters`) then validate the tree and name the bad key. A
node that cannot start raises StartupError, whose message is that one line.

At run time the machine, the model, the topic names and the production log's
path are fixed (a change needs a restart and is rejected with that reason);
`truck_target_kg`,
`stale_timeout_s` and `diagnostics_period_s` may change.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
from rcl_interfaces.msg import (
    FloatingPointRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterException,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from excavator_payload import analytical
from excavator_payload.analytical import AnalyticalParameters
from excavator_payload.derivatives import SavitzkyGolay
from excavator_payload.dynamics import PARAM_NAMES
from excavator_payload.errors import one_line
from excavator_payload.friction import FRICTION_NAMES
from excavator_payload.machine import Machine, MachineError, load_machine, machine_from_parameters
from excavator_payload.model import ROOT as MODEL_ROOT
from excavator_payload.model import STATIC_NAMES, ModelError, PayloadModel, model_from_parameters
from excavator_payload.nodes.conversions import plain
from excavator_payload.nodes.rclpy_private import parameter_overrides
from excavator_payload.topics import Topics
from excavator_payload.yamlio import ParameterFileError, flatten, load_parameter_file

PACKAGE = 'excavator_payload'
MACHINE_ROOT = 'machine'
ANALYTICAL_ROOT = 'analytical_model'
METHODS = ('least_squares', 'analytical')
RESTART = {
    MACHINE_ROOT: 'the machine description is read once at start; restart the node to change it',
    MODEL_ROOT: 'the payload model is read once at start; restart the node to change it',
    ANALYTICAL_ROOT: 'the analytical model is read once at start; restart the node to change it',
    'topics': 'topic names are fixed at start; restart the node (or remap) to change them',
    'production_log': 'the production log is opened once at start; restart the node to change '
                      'it',
}



def relative(name: str) -> str:
    """A ROS name without its leading '/': resolved in the node's namespace (contract sec. 5)."""
    return name.lstrip('/')


def absolute(name: str, namespace: str = '/') -> str:
    """The fully qualified name of a relative (or absolute) topic name under `namespace`."""
    if name.startswith('/'):
        return name
    return f'{namespace.rstrip("/")}/{name}'


INPUT_TOPICS: dict[str, str] = {f'topics.{n}': relative(getattr(Topics(), n))
                                for n in ('cabin', 'boom', 'stick', 'bucket', 'pressures')}
"""Default input names: the contract's, relative, so that a namespace moves them
(`excavator/imu/cabin` is /excavator/imu/cabin in the root namespace)."""
OUR_TOPICS: dict[str, str] = {
    'topics.joint_states': 'excavator/payload/joint_states',
    'topics.joint_torques': 'excavator/payload/joint_torques',
    'topics.mass': 'excavator/payload/mass',
    'topics.lift': 'excavator/payload/lift',
    'topics.truck_total': 'excavator/payload/truck_total',
    'topics.lift_report': 'excavator/payload/lift_report',
    'topics.truck_status': 'excavator/payload/truck_status',
    'topics.state': 'excavator/payload/state',
}
TOPIC_DESCRIPTIONS = {
    'topics.cabin': 'cabin IMU (sensor_msgs/Imu, contract section 2)',
    'topics.boom': 'boom IMU (sensor_msgs/Imu)',
    'topics.stick': 'stick IMU (sensor_msgs/Imu)',
    'topics.bucket': 'bucket or rocker IMU (sensor_msgs/Imu)',
    'topics.pressures': 'six chamber pressures (std_msgs/Float64MultiArray)',
    'topics.joint_states': 'arm state from sensor_ingest (sensor_msgs/JointState)',
    'topics.joint_torques': 'arm state and joint torques from torque_computation '
                            '(sensor_msgs/JointState)',
    'topics.mass': 'current load estimate [kg] (std_msgs/Float64)',
    'topics.lift': 'one weight per completed lift [kg] (std_msgs/Float64, transient local)',
    'topics.truck_total': 'sum of the lifts since the last reset [kg] (std_msgs/Float64, '
                          'transient local)',
    'topics.lift_report': 'one report per lift (excavator_payload_msgs/Lift, transient local)',
    'topics.truck_status': 'the truck being loaded (excavator_payload_msgs/TruckStatus, '
                           'transient local)',
    'topics.state': 'the live load for a display (excavator_payload_msgs/PayloadState)',
}

_UNITS = {
    'name': 'machine name (the hardware_id of /diagnostics)', 'gravity': 'gravity [m/s²]',
    'slew_offset': 'slew axis to boom foot pin, forward [m]', 'length': 'link length [m]',
    'mass_empty': 'empty bucket + coupler mass [kg]', 'pressure_scale': 'raw pressure unit in Pa',
    'base_link': 'link holding the cylinder base', 'rod_link': 'link holding the rod end',
    'base': 'base pin [x, z] in base_link [m]', 'rod_end': 'rod end pin [x, z] in rod_link [m]',
    'bore': 'equivalent bore diameter [m]', 'rod': 'equivalent rod diameter [m]',
    'rocker_pivot': 'rocker pivot [x, z] in the stick frame [m]',
    'rocker_length': 'rocker length [m]', 'link_length': 'link length [m]',
    'bucket_pin': "link's bucket pin [x, z] in the bucket frame [m]",
    'branch': 'four-bar closure, sign of (M - P) x (L - M): 1 or -1',
    'link': 'link the IMU is mounted on',
    'mount_angle': 'IMU x axis from the link x axis, counter-clockwise [rad]',
}
_RANGES = {
    'gravity': (0.0, 100.0), 'slew_offset': (-20.0, 20.0), 'length': (0.0, 100.0),
    'bore': (0.0, 10.0), 'rod': (0.0, 10.0), 'rocker_length': (0.0, 100.0),
    'link_length': (0.0, 100.0), 'mass_empty': (0.0, 1.0e6), 'pressure_scale': (0.0, 1.0e9),
    'mount_angle': (-2 * math.pi, 2 * math.pi),
}


class StartupError(Exception):
    """The one line a node prints when it cannot start (it names the parameter)."""


def default_machine_file() -> Path | None:
    """The installed (share/excavator_payload/config) or source-tree default machine.yaml, if
    any."""
    try:
        candidate = Path(get_package_share_directory(PACKAGE)) / 'config' / 'machine.yaml'
        if candidate.is_file():
            return candidate
    except (PackageNotFoundError, ValueError, KeyError, OSError):
        pass
    source = Path(__file__).resolve().parents[2] / 'config' / 'machine.yaml'
    return source if source.is_file() else None


def _template_machine() -> dict[str, Any]:
    path = default_machine_file()
    if path is None:
        return {}
    try:
        return flatten(load_machine(path).to_parameters())
    except (MachineError, ParameterFileError, OSError):
        return {}


def _template_model() -> dict[str, Any]:
    n, f = len(PARAM_NAMES), len(FRICTION_NAMES)
    model = PayloadModel(machine_name='-', pi=np.zeros(n), pi_std=np.zeros(n),
                         friction=np.zeros(f), friction_std=np.zeros(f), rest_friction=np.zeros(3),
                         static_pi_s=np.zeros(len(STATIC_NAMES)), r4=0.0, alpha4=0.0,
                         filter=SavitzkyGolay())
    tree = flatten(model.to_parameters())
    return {k: v for k, v in tree.items()
            if not k.startswith((f'{MODEL_ROOT}.quality', f'{MODEL_ROOT}.provenance'))}


def _overrides(node: Node) -> dict[str, Parameter]:
    """A copy of the --params-file and -p values the node was started with."""
    return dict(parameter_overrides(node) or {})


def _descriptor(name: str, example: Any) -> ParameterDescriptor:
    leaf = name.rsplit('.', 1)[-1]
    desc = ParameterDescriptor(name=name, read_only=False)
    what = _UNITS.get(leaf, '')
    if name.startswith(f'{MACHINE_ROOT}.limits.'):
        what = f'working range of the {leaf} joint [lo, hi] [rad]'
    if name.startswith(f'{MODEL_ROOT}.'):
        what = 'identified payload model (written by `excavator-payload identify`)'
    restart = 'restart to change' if name.split('.')[0] in RESTART else ''
    desc.description = f'{what}; {restart}'.strip('; ')
    if isinstance(example, str):
        desc.type = ParameterType.PARAMETER_STRING
    else:
        desc.dynamic_typing = True
        if isinstance(example, float) and leaf in _RANGES and name.startswith(f'{MACHINE_ROOT}.'):
            lo, hi = _RANGES[leaf]
            desc.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
            desc.additional_constraints = f'{lo:g} <= value <= {hi:g}'
    return desc


def _declare(node: Node, names: Mapping[str, Any]) -> dict[str, Any]:
    """Declare `names` (value from the parameter files, else unset); the values that are set."""
    values: dict[str, Any] = {}
    for name, example in names.items():
        desc = _descriptor(name, example)
        try:
            if desc.dynamic_typing:
                param = node.declare_parameter(name, None, desc)
            else:
                param = node.declare_parameter(name, Parameter.Type.STRING, desc)
        except (ParameterException, TypeError, ValueError) as exc:
            raise StartupError(f'{name}: {_reason(exc, node, name, desc)}') from None
        if param.type_ != Parameter.Type.NOT_SET:
            values[name] = plain(param.value)
    return values


def _reason(exc: Exception, node: Node, name: str, desc: ParameterDescriptor) -> str:
    """One line on why `name` was refused: its range or type if that was it, else rclpy's words."""
    given = _overrides(node).get(name)
    value = None if given is None else given.value
    if isinstance(exc, InvalidParameterValueException) and desc.floating_point_range:
        r = desc.floating_point_range[0]
        return f'must lie in [{r.from_value:g}, {r.to_value:g}], got {value!r}'
    if isinstance(exc, InvalidParameterTypeException):
        wanted = Parameter.Type(desc.type).name.lower() if desc.type else 'another type'
        return f'must be a {wanted}, got {type(value).__name__} {value!r}'
    return one_line(exc)


def declare_machine(node: Node) -> Machine:
    """Declare `machine.*` and parse it; StartupError naming the key if it is missing or
    invalid."""
    given = {k: p.value for k, p in _overrides(node).items() if k.startswith(f'{MACHINE_ROOT}.')}
    names = _template_machine() | given
    values = _declare(node, names)
    try:
        return machine_from_parameters(values)
    except MachineError as exc:
        raise StartupError(str(exc)) from None


def _declare_section(node: Node, machine: Machine, root: str, template: dict[str, Any],
                     parse: Callable[..., Any], required: bool) -> Any:
    """Declare the `root.*` tree from its template and the files' values, parse it, check its
    machine name; StartupError naming the key if it is missing or invalid; None if absent and not
    required."""
    given = {k: p.value for k, p in _overrides(node).items() if k.startswith(f'{root}.')}
    if not given and not required:
        return None
    values = _declare(node, template | given)
    try:
        section = parse(values, source='parameters')
    except ModelError as exc:
        raise StartupError(str(exc).removeprefix('parameters: ')) from None
    if section.machine_name != machine.name:
        raise StartupError(f'{root}.machine_name: identified on "{section.machine_name}", '
                           f'not on this machine "{machine.name}" (machine.name)')
    return section


def declare_model(node: Node, machine: Machine) -> PayloadModel:
    """Declare `payload_model.*` (the least-squares model) and parse it."""
    return _declare_section(node, machine, MODEL_ROOT, _template_model(),
                            model_from_parameters, required=True)


def declare_analytical(node: Node, machine: Machine) -> AnalyticalParameters | None:
    """Declare `analytical_model.*` when the parameter files hold it (the second seed's method);
    else None."""
    return _declare_section(node, machine, ANALYTICAL_ROOT, analytical.parameter_template(),
                            analytical.analytical_from_parameters, required=False)


def check_method(value: Any, available: bool) -> str | None:
    """None if value names a weighing method this node can run, else the reason."""
    if value not in METHODS:
        return f'must be one of {", ".join(METHODS)}, got {value!r}'
    if value == 'analytical' and not available:
        return 'the parameter files hold no analytical_model (run identify again)'
    return None


def declare_topics(node: Node, names: Iterable[str]) -> dict[str, str]:
    """Declare the given `topics.*` parameters (string, with defaults); their values."""
    out: dict[str, str] = {}
    defaults = INPUT_TOPICS | OUR_TOPICS
    for name in names:
        desc = ParameterDescriptor(name=name, type=ParameterType.PARAMETER_STRING,
                                   description=f'{TOPIC_DESCRIPTIONS[name]}; restart to change')
        try:
            value = node.declare_parameter(name, defaults[name], desc).value
        except ParameterException as exc:
            raise StartupError(f'{name}: {_reason(exc, node, name, desc)}') from None
        if not isinstance(value, str) or not value.strip():
            raise StartupError(f'{name}: must be a non-empty topic name, got {value!r}')
        out[name.split('.', 1)[1]] = value
    return out


def declare_number(node: Node, name: str, default: float, lo: float, hi: float,
                   description: str) -> float:
    """Declare a double in [lo, hi]; StartupError naming it if the files give something else.

    An integer given for it (`truck_target_kg:=30000`, `30000` in a file) is taken as that double,
    as people write numbers; rclpy alone would refuse it as the wrong type.
    """
    overrides = parameter_overrides(node)
    if isinstance(overrides, dict):
        given = overrides.get(name)
        if given is not None and given.type_ == Parameter.Type.INTEGER:
            overrides[name] = Parameter(name, Parameter.Type.DOUBLE, float(given.value))
    desc = ParameterDescriptor(name=name, type=ParameterType.PARAMETER_DOUBLE,
                               description=description,
                               floating_point_range=[FloatingPointRange(from_value=lo,
                                                                        to_value=hi,
                                                                        step=0.0)],
                               additional_constraints=f'{lo:g} <= value <= {hi:g}')
    try:
        value = node.declare_parameter(name, float(default), desc).value
    except ParameterException as exc:
        raise StartupError(f'{name}: {_reason(exc, node, name, desc)}') from None
    return float(value)


def declare_string(node: Node, name: str, default: str, description: str) -> str:
    """Declare a non-empty string; StartupError naming it if the files give something else."""
    desc = ParameterDescriptor(name=name, type=ParameterType.PARAMETER_STRING,
                               description=description)
    try:
        value = node.declare_parameter(name, default, desc).value
    except ParameterException as exc:
        raise StartupError(f'{name}: {_reason(exc, node, name, desc)}') from None
    if not isinstance(value, str) or not value.strip():
        raise StartupError(f'{name}: must be a non-empty string, got {value!r}')
    return value


def given_at_start(node: Node, name: str) -> bool:
    """Whether the parameter files or `-p` set `name` when the node started."""
    return name in _overrides(node)


def parameter_files(argv: Sequence[str]) -> list[str]:
    """The `--params-file` paths of a command line, in order."""
    args = list(argv)
    return [args[k + 1] for k, arg in enumerate(args[:-1]) if arg == '--params-file']


def holds_section(path: str, root: str) -> bool:
    """Whether the parameter file at `path` sets anything under `root` (False if unreadable)."""
    try:
        values = load_parameter_file(path)
    except ParameterFileError:
        return False
    return any(k == root or k.startswith(f'{root}.') for k in values)


def check_parameter_files(argv: Sequence[str]) -> None:
    """Read every --params-file of a command line as ROS will; StartupError (one line) if one
    cannot be.

    rcl would otherwise fail inside rclpy.init with two lines and a parser location.
    """
    args = list(argv)
    for k, arg in enumerate(args[:-1]):
        if arg == '--params-file':
            try:
                load_parameter_file(args[k + 1])
            except ParameterFileError as exc:
                raise StartupError(f'--params-file {exc}') from None


def check_number(value: Any, lo: float, hi: float) -> str | None:
    """None if value is a finite number in [lo, hi], else the reason."""
    if (isinstance(value, bool) or not isinstance(value, (int, float))
        or not math.isfinite(float(value))):
        return f'must be a finite number, got {value!r}'
    if not lo <= float(value) <= hi:
        return f'must lie in [{lo:g}, {hi:g}], got {float(value):g}'
    return None


Check = Callable[[Any], 'str | None']
Apply = Callable[[Any], None]


def guard_changes(node: Node, live: Mapping[str, tuple[Check, Apply]]) -> None:
    """Reject run-time changes of the machine, model and topics; check, then apply, the `live`
    ones.

    A check returns None to accept or the reason to reject; the setters run once every
    parameter of the request is accepted.
    """

    def integers_as_doubles(params: list[Parameter]) -> list[Parameter]:
        # `ros2 param set NODE truck_target_kg 30000` sends an INTEGER; the parameter is a double
        out = []
        for p in params:
            if p.type_ == Parameter.Type.INTEGER and node.has_parameter(p.name) and \
                    node.describe_parameter(p.name).type == ParameterType.PARAMETER_DOUBLE:
                p = Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
            out.append(p)
        return out

    def on_set(params: list[Parameter]) -> SetParametersResult:
        for p in params:
            root = p.name.split('.', 1)[0]
            if root in RESTART:
                return SetParametersResult(successful=False, reason=f'{p.name}: {RESTART[root]}')
            if p.name in live:
                reason = live[p.name][0](p.value)
                if reason is not None:
                    return SetParametersResult(successful=False, reason=f'{p.name}: {reason}')
        return SetParametersResult(successful=True)

    def after_set(params: list[Parameter]) -> None:
        for p in params:
            if p.name in live:
                live[p.name][1](p.value)

    node.add_pre_set_parameters_callback(integers_as_doubles)
    node.add_on_set_parameters_callback(on_set)
    node.add_post_set_parameters_callback(after_set)
