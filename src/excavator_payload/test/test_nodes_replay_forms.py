"""The nodes under every usual form of `ros2 bag play`, played by a rosbag2-like player.

`rosbag2_player.Rosbag2Player` plays a bag as rosbag2's player does (its clock is the
player's own time, so a late player's /clock is late too). payload_pipeline (the
installed executable, a child process on a private ROS domain) is fed the first 23 s of
the shipped cycles bag (one lift) in each form, and what it publishes is compared with
`excavator-payload estimate --json` of that same bag:

- `--clock-topics /excavator/hydraulics/pressures` with use_sim_time at rates 0.5, 1, 2, 4
  (and `--clock-topics-all` at 2, the three node executables at 2): the same lift, within 0.1 %;
- a plain play at 1x without sim time (receive-time pairing): the same lift, within 0.1 %;
- `--clock` (a 40 Hz timer at rate 1, a 100 Hz one at rate 0.5) with use_sim_time: refused,
  sensor_ingest ERROR on /diagnostics and one log line, each naming `--clock-topics ...`;
  no mass, no lift; no other node ERROR;
- use_sim_time with nothing publishing /clock: the same kind of refusal;
- `-r 2` without use_sim_time (the estimator sees 400 Hz): payload_estimator ERROR and one
  log line naming the rate and the fix; no mass, no lift.
"""

from __future__ import annotations

import json
import re
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Float64

from excavator_payload.bags import Topics
from excavator_payload.live.processes import NodeProcesses, executable, private_domain
from excavator_payload.live.session import Session
from excavator_payload.nodes.diagnostics import key_values, level_name
from excavator_payload.nodes.inputs import CLOCK_FIX
from excavator_payload.nodes.qos import DIAGNOSTICS_QOS, LIFT_QOS, MASS_QOS
from excavator_payload.nodes.sensor_ingest import TICK_S
from bag_cuts import first_seconds
from rosbag2_player import Rosbag2Player

pytestmark = pytest.mark.dds

REPO = Path(__file__).resolve().parents[1]
MACHINE = REPO / 'config' / 'machine.yaml'
CYCLES = REPO / 'bags' / 'cycles'
PRESSURES = Topics().pressures
NODES = ('sensor_ingest', 'torque_computation', 'payload_estimator')
TOLERANCE = 0.001


@pytest.fixture(scope='module')
def one_lift(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The cycles bag's first 23 s: its first lift, from the dig to its tare after the dump."""
    return first_seconds(CYCLES, tmp_path_factory.mktemp('forms') / 'one_lift', 23.0)


@pytest.fixture(scope='module')
def short(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """6 s of the cycles bag, for the forms that must refuse."""
    return first_seconds(CYCLES, tmp_path_factory.mktemp('forms') / 'short', 6.0)


@pytest.fixture(scope='module')
def offline(one_lift: Path, params_yaml: Path) -> list[float]:
    r = subprocess.run(
        [
            executable('excavator-payload'),
            'estimate',
            '--machine',
            str(MACHINE),
            '--params',
            str(params_yaml),
            str(one_lift),
            '--json',
            '--quiet',
        ],
        capture_output=True,
        text=True,
        check=True,
        timeout=300,
    )
    lifts = [lift['mass_kg'] for lift in json.loads(r.stdout)['bags'][0]['lifts']]
    assert len(lifts) == 1, lifts
    return lifts


@dataclass
class Played:
    """What the nodes published while one bag was played in one form."""

    lifts: list[float]
    masses: int
    statuses: dict[str, list]
    """Every status received, per node name, in order."""
    output: str
    sent: dict[str, int]
    lateness_ms: dict[str, float] = field(default_factory=dict)

    def latest(self, node: str):
        return self.statuses[f'excavator_payload/{node}'][-1]

    def levels(self, node: str) -> set[str]:
        return {level_name(s) for s in self.statuses.get(f'excavator_payload/{node}', [])}

    def errors(self, node: str) -> list[str]:
        return [
            s.message
            for s in self.statuses.get(f'excavator_payload/{node}', [])
            if level_name(s) == 'ERROR'
        ]

    def log_lines(self, words: str) -> list[str]:
        return [line for line in self.output.splitlines() if words in line]


def play(
    bag: Path, params_yaml: Path, salt: int, sim_time: bool, pipeline: bool = True, **options
) -> Played:
    """Start the nodes, play `bag` with the player `options`, wait until the nodes are done."""
    domain = private_domain(salt)
    session = Session(domain, 'replay_forms_listener')
    lifts: list[float] = []
    masses = [0]
    statuses: dict[str, list] = {}

    def on_diagnostics(msg: DiagnosticArray) -> None:
        for status in msg.status:
            statuses.setdefault(status.name, []).append(status)

    def on_mass(_msg: Float64) -> None:
        masses[0] += 1

    session.node.create_subscription(
        Float64, '/excavator/payload/lift', lambda m: lifts.append(m.data), LIFT_QOS
    )
    session.node.create_subscription(Float64, '/excavator/payload/mass', on_mass, MASS_QOS)
    session.node.create_subscription(
        DiagnosticArray, '/diagnostics', on_diagnostics, DIAGNOSTICS_QOS
    )
    nodes = NodeProcesses(MACHINE, params_yaml, domain, pipeline=pipeline, sim_time=sim_time)
    try:
        nodes.start()
        session.start()
        player = Rosbag2Player(session.node, bag, **options)
        assert player.wait_for_subscribers(list(player.publishers), 60.0), nodes.output()
        end = time.monotonic() + 60.0
        while (
            not all(f'excavator_payload/{n}' in statuses for n in NODES) and time.monotonic() < end
        ):
            time.sleep(0.1)
        sent = dict(player.play())
        _settle(statuses)
        assert nodes.alive(), nodes.output()
        late = np.array(player.lateness_ns) * 1e-6
        lateness = {
            'median': float(np.median(late)),
            'p99': float(np.percentile(late, 99)),
            'max': float(late.max()),
        }
    finally:
        nodes.stop()
        output = nodes.output()
        session.close()
        nodes.close()
    return Played(list(lifts), masses[0], statuses, output, sent, lateness)


def _settle(statuses: dict[str, list], quiet_s: float = 2.5, timeout_s: float = 90.0) -> None:
    """Until the estimator's count of joint torques received stopped changing for quiet_s."""
    end = time.monotonic() + timeout_s
    last, since = None, time.monotonic()
    while time.monotonic() < end:
        history = statuses.get('excavator_payload/payload_estimator', [])
        got = (
            key_values(history[-1]).get('received /excavator/payload/joint_torques')
            if history
            else None
        )
        if got != last:
            last, since = got, time.monotonic()
        elif time.monotonic() - since > quiet_s:
            return
        time.sleep(0.1)


def _assert_weighed_as_offline(run: Played, offline: list[float], rate: float) -> None:
    print(f'lifts {run.lifts} (offline {offline}), player lateness ms {run.lateness_ms}')
    for node in NODES:
        values = key_values(run.latest(node))
        print(
            node,
            {
                k: v
                for k, v in values.items()
                if k.startswith(('bad', 'received', 'fault', 'input_'))
            },
        )
    assert len(run.lifts) == len(offline), (run.lifts, offline, run.output[-3000:])
    for live, off in zip(run.lifts, offline):
        assert abs(live - off) <= TOLERANCE * off, (run.lifts, offline)
    assert run.masses > 1000 / max(1.0, 200.0 * rate * TICK_S)  # one mass per tick's block
    assert not run.log_lines(CLOCK_FIX), run.log_lines(CLOCK_FIX)
    for node in NODES:
        assert not [m for m in run.errors(node) if CLOCK_FIX in m or 'sample_rate' in m], (
            node,
            run.errors(node),
        )


PER_MESSAGE = {
    'rate 0.5': dict(rate=0.5),
    'rate 1': dict(rate=1.0),
    'rate 2': dict(rate=2.0),
    'rate 4': dict(rate=4.0),
    'rate 2, --clock-topics-all': dict(rate=2.0, clock_all=True),
    'rate 2, three node processes': dict(rate=2.0, pipeline=False),
}


@pytest.mark.slow
@pytest.mark.parametrize('form', list(PER_MESSAGE))
def test_per_message_clock_weighs_as_offline(
    form: str, one_lift: Path, params_yaml: Path, offline: list[float]
) -> None:
    """`ros2 bag play BAG --clock-topics /excavator/hydraulics/pressures [-r R]`, use_sim_time."""
    options = dict(PER_MESSAGE[form])
    pipeline = options.pop('pipeline', True)
    if not options.get('clock_all'):
        options['clock_topics'] = (PRESSURES,)
    run = play(
        one_lift,
        params_yaml,
        11 + list(PER_MESSAGE).index(form),
        sim_time=True,
        pipeline=pipeline,
        **options,
    )
    _assert_weighed_as_offline(run, offline, options['rate'])
    values = key_values(run.latest('sensor_ingest'))
    assert (
        values['clock'] in ('per_message', 'unknown')
        and values['samples_refused_timer_clock'] == '0'
    )


@pytest.mark.slow
def test_plain_play_without_sim_time_weighs_as_offline(
    one_lift: Path, params_yaml: Path, offline: list[float]
) -> None:
    """`ros2 bag play BAG` at 1x, nodes on the wall clock: receive-time pairing."""
    run = play(one_lift, params_yaml, 21, sim_time=False, rate=1.0)
    _assert_weighed_as_offline(run, offline, 1.0)


def _assert_refused(run: Played, node: str, words: list[str], others_quiet: bool = True) -> str:
    """`node`'s status ERROR naming the fix, one log line, nothing weighed; its last ERROR."""
    print({n: sorted(run.levels(n)) for n in NODES}, run.errors(node)[:1])
    errors = run.errors(node)
    assert errors and all(w in errors[-1] for w in words), (errors, run.output[-3000:])
    assert CLOCK_FIX in errors[-1]
    lines = run.log_lines(CLOCK_FIX)
    assert len(lines) == 1 and '[ERROR]' in lines[0] and f'[{node}]' in lines[0], lines
    assert run.lifts == [] and run.masses == 0, (run.lifts, run.masses)
    for other in NODES:
        if other != node:
            assert not [m for m in run.errors(other) if CLOCK_FIX in m], (other, run.errors(other))
            if others_quiet:  # but for the inputs going silent when the bag has ended
                assert not [m for m in run.errors(other) if not m.startswith('no input for')], (
                    other, run.errors(other))
    return errors[-1]


@pytest.mark.slow
@pytest.mark.parametrize('hz, rate', [(40.0, 1.0), (100.0, 0.5)])
def test_timer_clock_is_refused_naming_the_fix(
    hz: float, rate: float, short: Path, params_yaml: Path
) -> None:
    """`ros2 bag play BAG --clock [HZ] [-r R]`, use_sim_time:=true: no sample has its own time."""
    run = play(short, params_yaml, 31 if hz == 40.0 else 32, sim_time=True, rate=rate, clock_hz=hz)
    _assert_refused(run, 'sensor_ingest', ['timer', '--clock'])
    values = key_values(run.statuses['excavator_payload/sensor_ingest'][-1])
    assert int(values['samples_refused_timer_clock']) > 0


@pytest.mark.slow
def test_sim_time_without_any_clock_is_refused_naming_the_fix(
    short: Path, params_yaml: Path
) -> None:
    """`ros2 bag play BAG` (no clock at all) while the nodes run with use_sim_time:=true."""
    run = play(short, params_yaml, 33, sim_time=True, rate=1.0)
    # no sample can be stamped, so downstream nothing arrives: torque_computation reports its
    # joint-state input silent while the pressures arrive (ERROR too, but without the fix)
    _assert_refused(run, 'sensor_ingest', ['nothing publishes /clock'], others_quiet=False)


@pytest.mark.slow
def test_rate_without_sim_time_is_refused_naming_the_fix(short: Path, params_yaml: Path) -> None:
    """`ros2 bag play BAG -r 2` without use_sim_time: the estimator sees 400 Hz."""
    run = play(short, params_yaml, 34, sim_time=False, rate=2.0)
    message = _assert_refused(run, 'payload_estimator', ['sample_rate', 'expects 200 Hz', '-r'])
    seen_hz = float(re.search(r'sample_rate: (\d+) Hz in', message).group(1))
    assert 340.0 < seen_hz < 460.0, message
