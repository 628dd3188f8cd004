"""excavator_payload_msgs as `make venv` builds it: the contract's fields and constants, CDR round
trips, one message of each type over DDS from another process, the examples in docs/messages.md.

Run as a script, `python test_msgs.py --yaml` prints the examples' `ros2 topic echo` YAML (the
blocks of docs/messages.md); `--publish` is the child process of the DDS test.
"""
from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml
from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message, serialize_message
from rosidl_parser.definition import IdlLocator, Message
from rosidl_parser.parser import parse_idl_file
from std_msgs.msg import Header

import excavator_payload_msgs
from excavator_payload.live.processes import private_domain, ros_env
from excavator_payload.live.session import Session
from excavator_payload.nodes.qos import qos
from excavator_payload_msgs.msg import Lift, PayloadState, TruckStatus

ROOT = Path(__file__).resolve().parents[3]
MSG_SOURCES = ROOT / 'src' / 'excavator_payload_msgs' / 'msg'
DOCS = ROOT / 'docs' / 'messages.md'
LATCHED = qos(1, reliable=True, latched=True)

FIELDS: dict[type, list[tuple[str, str]]] = {
    Lift: [('header', 'std_msgs/Header'), ('lift_number', 'uint32'), ('truck_number', 'uint32'),
           ('start', 'builtin_interfaces/Time'), ('end', 'builtin_interfaces/Time'),
           ('mass_kg', 'double'), ('gross_kg', 'double'), ('tare_kg', 'double'),
           ('sigma_kg', 'double'), ('method', 'string'), ('partial', 'boolean'),
           ('tared', 'boolean'), ('flags', 'sequence<string>')],
    TruckStatus: [('header', 'std_msgs/Header'), ('truck_number', 'uint32'), ('lifts', 'uint32'),
                  ('total_kg', 'double'), ('sigma_kg', 'double'), ('target_kg', 'double'),
                  ('remaining_kg', 'double'), ('overloaded', 'boolean')],
    PayloadState: [('header', 'std_msgs/Header'), ('mass_kg', 'double'), ('sigma_kg', 'double'),
                   ('valid', 'boolean'), ('phase', 'uint8')],
}
CONSTANTS: dict[type, dict[str, tuple[str, int]]] = {
    Lift: {},
    TruckStatus: {},
    PayloadState: {'PHASE_EMPTY': ('uint8', 0), 'PHASE_DIGGING': ('uint8', 1),
                   'PHASE_LOADED': ('uint8', 2), 'PHASE_DUMPING': ('uint8', 3)},
}
TOPICS: dict[type, str] = {
    Lift: '/excavator/payload/lift_report',
    TruckStatus: '/excavator/payload/truck_status',
    PayloadState: '/excavator/payload/state',
}


def examples() -> list[Any]:
    """A realistic message of each type: the third lift of truck 12, that truck, the live load."""
    machine = 'generic-14t'
    began = Time(sec=1760431215, nanosec=250000000)
    ended = Time(sec=1760431219, nanosec=750000000)
    lift = Lift(header=Header(stamp=ended, frame_id=machine), lift_number=3, truck_number=12,
                start=began, end=ended, mass_kg=1782.25, gross_kg=1843.5, tare_kg=61.25,
                sigma_kg=18.75, method='least_squares', partial=False, tared=True,
                flags=['top_up'])
    truck = TruckStatus(header=Header(stamp=ended, frame_id=machine), truck_number=12, lifts=3,
                        total_kg=5310.75, sigma_kg=32.5, target_kg=20000.0,
                        remaining_kg=14689.25, overloaded=False)
    state = PayloadState(header=Header(stamp=Time(sec=1760431218, nanosec=600000000),
                                       frame_id=machine),
                         mass_kg=1779.5, sigma_kg=24.0, valid=True,
                         phase=PayloadState.PHASE_LOADED)
    return [lift, truck, state]


def _plain(value: Any) -> Any:
    """A message as nested dicts and lists in field order, as `ros2 topic echo` converts it."""
    if hasattr(value, 'get_fields_and_field_types'):
        return {name: _plain(getattr(value, name)) for name in value.get_fields_and_field_types()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def echo_yaml(msg: Any) -> str:
    """`ros2 topic echo` output of one message: block-style YAML in field order, then `---`.

    Written here because rosidl_runtime_py (message_to_yaml) is not among the wheels; the dump
    options are the ones it uses (block style, unlimited width, unicode kept)."""
    return yaml.safe_dump(_plain(msg), sort_keys=False, allow_unicode=True, width=sys.maxsize,
                          default_flow_style=False) + '---\n'


def _constants(cls: type) -> dict[str, int]:
    """The constants of a generated message class: the properties of its metaclass."""
    return {name: getattr(cls, name) for name, attr in vars(type(cls)).items()
            if isinstance(attr, property)}


def _installed_share() -> Path:
    """share/excavator_payload_msgs of the install that the import found."""
    return Path(excavator_payload_msgs.__file__).resolve().parents[4] / 'share' / \
        'excavator_payload_msgs'


@pytest.mark.parametrize('cls', list(FIELDS), ids=lambda c: c.__name__)
def test_fields_are_the_contracts(cls: type) -> None:
    assert list(cls.get_fields_and_field_types().items()) == FIELDS[cls]


@pytest.mark.parametrize('cls', list(FIELDS), ids=lambda c: c.__name__)
def test_constants_are_the_contracts(cls: type) -> None:
    assert _constants(cls) == {name: value for name, (_, value) in CONSTANTS[cls].items()}
    idl = parse_idl_file(IdlLocator(_installed_share(), f'msg/{cls.__name__}.idl'))
    (message,) = idl.content.get_elements_of_type(Message)
    declared = {c.name: (c.type.typename, c.value) for c in message.constants}
    assert declared == CONSTANTS[cls]


@pytest.mark.parametrize('cls', list(FIELDS), ids=lambda c: c.__name__)
def test_installed_definition_is_the_source(cls: type) -> None:
    """`ros2 interface show` prints the installed .msg: a stale install/ fails here."""
    name = f'{cls.__name__}.msg'
    installed = (_installed_share() / 'msg' / name).read_text()
    assert installed == (MSG_SOURCES / name).read_text()
    assert installed.startswith('# ') and TOPICS[cls] in installed.splitlines()[0]


@pytest.mark.parametrize('msg', examples(), ids=lambda m: type(m).__name__)
def test_cdr_round_trip(msg: Any) -> None:
    raw = serialize_message(msg)
    back = deserialize_message(raw, type(msg))
    assert back == msg
    assert back is not msg and serialize_message(back) == raw


def test_cdr_round_trip_keeps_nan_mass() -> None:
    msg = PayloadState(mass_kg=math.nan, sigma_kg=math.inf, valid=False,
                       phase=PayloadState.PHASE_DIGGING)
    back = deserialize_message(serialize_message(msg), PayloadState)
    assert math.isnan(back.mass_kg) and back.sigma_kg == math.inf
    assert (back.valid, back.phase) == (False, PayloadState.PHASE_DIGGING)


def test_examples_differ_from_defaults() -> None:
    """The examples set every field, so the round trip and DDS tests compare real values."""
    for msg in examples():
        default = type(msg)()
        for name in msg.get_fields_and_field_types():
            if name not in ('partial', 'overloaded'):
                assert getattr(msg, name) != getattr(default, name), f'{type(msg).__name__}.{name}'


def publish_examples() -> None:
    """The DDS test's child process: publish each example once, latched, until stdin closes."""
    import rclpy

    rclpy.init()
    node = rclpy.create_node('msgs_example_publisher')
    publishers = []
    for msg in examples():
        publisher = node.create_publisher(type(msg), TOPICS[type(msg)], LATCHED)
        publisher.publish(msg)
        publishers.append(publisher)
    print('published', flush=True)
    sys.stdin.read()
    node.destroy_node()
    rclpy.shutdown()


def _bare_env(domain: int) -> dict[str, str]:
    """Nothing sourced: the domain, localhost discovery, HOME (for ROS logs) and this test's
    PYTHONPATH; no LD_LIBRARY_PATH nor AMENT_PREFIX_PATH: the venv alone finds the messages."""
    env = {k: v for k, v in ros_env(domain).items()
           if k.startswith('ROS_') or k in ('HOME', 'PYTHONPATH', 'PYTHONUNBUFFERED')}
    assert 'LD_LIBRARY_PATH' not in env and 'AMENT_PREFIX_PATH' not in env
    return env


@pytest.mark.dds
def test_each_type_crosses_dds_from_another_process(monkeypatch: pytest.MonkeyPatch) -> None:
    domain = private_domain(171)
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    child = subprocess.Popen([sys.executable, __file__, '--publish'], env=_bare_env(domain),
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    received: dict[type, list[Any]] = {cls: [] for cls in TOPICS}
    try:
        session = Session(domain, 'msgs_listener')
        try:
            for cls, topic in TOPICS.items():
                session.node.create_subscription(cls, topic, received[cls].append, LATCHED)
            session.start()
            end = time.monotonic() + 30.0
            while not all(received.values()) and time.monotonic() < end and child.poll() is None:
                time.sleep(0.05)
        finally:
            session.close()
    finally:
        try:
            out, err = child.communicate(input='', timeout=30)
        except subprocess.TimeoutExpired:
            child.kill()
            out, err = child.communicate()
    assert child.returncode == 0, err
    assert out.strip() == 'published'
    for msg in examples():
        got = received[type(msg)]
        assert got, f'no {type(msg).__name__} received on {TOPICS[type(msg)]}'
        assert got == [msg]


def test_docs_show_each_example() -> None:
    text = DOCS.read_text()
    for msg in examples():
        block = f'```yaml\n{echo_yaml(msg)}```'
        assert block in text, f'docs/messages.md lacks this {type(msg).__name__}:\n{block}'
    for cls in FIELDS:
        assert f'```\n{(MSG_SOURCES / f"{cls.__name__}.msg").read_text()}```' in text


if __name__ == '__main__':
    if sys.argv[1:] == ['--publish']:
        publish_examples()
    elif sys.argv[1:] == ['--yaml']:
        for example in examples():
            print(f'{TOPICS[type(example)]}: {type(example).__name__}\n{echo_yaml(example)}')
    else:
        sys.exit(f'usage: {sys.argv[0]} --yaml | --publish')
