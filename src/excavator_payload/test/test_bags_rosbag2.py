"""Bags rosbag2 itself recorded (its test resources, rosbag2_resources.py): none holds the
contract's topics, so each is one line saying so (or naming what stops it), never a failure on
what the suite does not use."""
from __future__ import annotations

from pathlib import Path

import pytest
from rosbags.rosbag2 import Reader

from excavator_payload import cli
from excavator_payload.bags import BagError, Topics, read_bag
from excavator_payload.derivatives import SavitzkyGolay
from excavator_payload.errors import UserError
from excavator_payload.machine import load_machine
from excavator_payload.records import load_record

from rosbag2_resources import materialize

ROOT = Path(__file__).resolve().parents[1]
SERVICE_EVENTS = ['mcap/bag_with_topics_and_service_events',
                  'sqlite3/bag_with_topics_and_service_events']
WITH_SERVICES = ['/events/write_split', '/test_service1/_service_event',
                 '/test_service2/_service_event', '/test_topic1', '/test_topic2']
TOPICS = {
    'mcap/bag_with_topics_and_service_events': WITH_SERVICES,
    'sqlite3/bag_with_topics_and_service_events': WITH_SERVICES,
    'mcap/wbag': ['AAA', 'BBB', 'CCC', 'DDD', 'EEE', 'FFF', 'GGG', 'HHH'],
    'sqlite3/talker': ['/parameter_events', '/rosout', '/topic'],
}


@pytest.fixture(scope='module')
def rosbag2(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return materialize(tmp_path_factory.mktemp('rosbag2'))


def _refuse(*args: object, **kwargs: object) -> None:
    raise AssertionError('a definition was parsed')


@pytest.mark.parametrize('name', sorted(TOPICS))
def test_no_contract_topics_in_one_line(name: str, monkeypatch, rosbag2: Path) -> None:
    monkeypatch.setattr('rosbags.typesys.get_types_from_msg', _refuse)
    monkeypatch.setattr('rosbags.typesys.get_types_from_idl', _refuse)
    path = rosbag2 / name
    with Reader(path) as reader:  # rosbags opens it: the bag is sound
        assert sorted(reader.topics) == TOPICS[name]
        assert reader.message_count > 0
    with pytest.raises(BagError) as err:
        read_bag(path)
    held = TOPICS[name]
    listed = ', '.join(held[:6]) + (f' and {len(held) - 6} more' if len(held) > 6 else '')
    assert str(err.value) == (f'{path}: no contract topics: missing topic /excavator/imu/cabin '
                              f'(sensor_msgs/msg/Imu) and the other 4; the bag holds {listed}')


@pytest.mark.parametrize('name', SERVICE_EVENTS)
def test_service_events_are_not_in_the_way(name: str, rosbag2: Path) -> None:
    """With the bag's own topics named as the contract's, the reader gets to the contract's checks:
    past the services' definitions (which rosbags cannot parse) to the type of the first topic."""
    path = rosbag2 / name
    topics = Topics(cabin='/test_topic1', boom='/test_topic2',
                    stick='/test_service1/_service_event', bucket='/test_service2/_service_event',
                    pressures='/events/write_split')
    with pytest.raises(BagError, match='topic /test_topic1 has type test_msgs/msg/Strings, '
                                       'expected sensor_msgs/msg/Imu$'):
        read_bag(path, topics)


def test_split_bag_is_read_over_all_its_files(rosbag2: Path) -> None:
    """wbag lists five storage files: opened whole, its topics (named the contract's) checked."""
    path = rosbag2 / 'mcap' / 'wbag'
    topics = Topics(cabin='HHH', boom='AAA', stick='BBB', bucket='CCC', pressures='DDD')
    with pytest.raises(BagError, match='topic HHH has type std_msgs/msg/String, expected '
                                       'sensor_msgs/msg/Imu$'):
        read_bag(path, topics)
    with Reader(path) as reader:
        assert len(reader.storage.storages) == 5  # type: ignore[attr-defined]


def test_a_topic_of_another_serialization_is_one_line(rosbag2: Path) -> None:
    path = rosbag2 / 'mcap' / 'wrong_rmw_test'
    with pytest.raises(BagError) as err:
        read_bag(path)
    assert str(err.value) == (f"{path}: cannot read bag: Serialization format {{'wrong_format'}} "
                              'is not supported.')


@pytest.mark.parametrize('name', SERVICE_EVENTS)
def test_offline_commands_say_it_in_one_line(name: str, rosbag2: Path) -> None:
    """What estimate and identify meet: a UserError (exit 1) of one line."""
    machine = load_machine(ROOT / 'config' / 'machine.yaml')
    with pytest.raises(UserError) as err:
        load_record(machine, rosbag2 / name, SavitzkyGolay())
    message = str(err.value)
    assert err.value.exit_code == 1 and 'no contract topics' in message and '\n' not in message


@pytest.mark.slow
def test_estimate_exits_1_with_one_line(rosbag2: Path, params_yaml: Path, capsys) -> None:
    bag = rosbag2 / 'mcap' / 'bag_with_topics_and_service_events'
    argv = ['estimate', '--machine', str(ROOT / 'config' / 'machine.yaml'), '--params', str(params_yaml),
            '--json', '--quiet', str(bag)]
    assert cli.main(argv) == 1
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and 'no contract topics' in err
    assert err.startswith('excavator-payload estimate: error:')
