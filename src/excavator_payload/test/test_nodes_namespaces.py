"""Two suites under two namespaces on one ROS domain do not see each other's data.

The suite's default names are relative (contract section 5: under a namespace they move
with it), so `-r __ns:=/site_a` moves every input, output and the reset service; only
/diagnostics (and /clock) stay absolute, with status names that carry the namespace. Two
payload_pipeline processes (/site_a, /site_b) run at once on a private domain, without sim
time; the first 20 s of the cycles bag (a lift) is played into /site_a while 20 s of the
400 kg dynamic bag is played into /site_b, each by a rosbag2-like player remapping the bag's
topics as `ros2 bag play --remap` does. Each suite weighs its own bag only.
"""

from __future__ import annotations

import json
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from excavator_payload.bags import Topics
from excavator_payload.live.processes import NodeProcesses, executable, private_domain
from excavator_payload.live.session import Session
from excavator_payload.nodes.common import status_name
from excavator_payload.nodes.diagnostics import key_values
from excavator_payload.nodes.qos import DIAGNOSTICS_QOS, LIFT_QOS, MASS_QOS, TOTAL_QOS
from excavator_payload.nodes.sensor_ingest import TICK_S
from bag_cuts import first_seconds
from rosbag2_player import Rosbag2Player

pytestmark = pytest.mark.dds

REPO = Path(__file__).resolve().parents[1]
MACHINE = REPO / 'config' / 'machine.yaml'
BAGS = REPO / 'bags'
SITES = ('/site_a', '/site_b')
NODES = ('sensor_ingest', 'torque_computation', 'payload_estimator')
OUTPUTS = ('mass', 'lift', 'truck_total')


def _remap(namespace: str) -> dict[str, str]:
    return {topic: f'{namespace}{topic}' for _, topic, _ in Topics().streams()}


@pytest.fixture(scope='module')
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp('namespaces')
    return {
        '/site_a': first_seconds(BAGS / 'cycles', d / 'cycles', 23.0),
        '/site_b': first_seconds(BAGS / 'dynamic_loaded_400', d / 'loaded_400', 20.0),
    }


@pytest.fixture(scope='module')
def two_sites(bags: dict[str, Path], params_yaml: Path) -> dict:
    domain = private_domain(41)
    session = Session(domain, 'namespaces_listener')
    got: dict[str, dict[str, list]] = {ns: {o: [] for o in OUTPUTS} for ns in (*SITES, '/')}
    statuses: dict[str, object] = {}
    for ns in got:
        for output, qos in zip(OUTPUTS, (MASS_QOS, LIFT_QOS, TOTAL_QOS)):
            topic = f'{ns.rstrip("/")}/excavator/payload/{output}'
            session.node.create_subscription(
                Float64, topic, lambda m, ns=ns, o=output: got[ns][o].append(m.data), qos
            )

    def on_diagnostics(msg: DiagnosticArray) -> None:
        for status in msg.status:
            statuses[status.name] = status

    session.node.create_subscription(
        DiagnosticArray, '/diagnostics', on_diagnostics, DIAGNOSTICS_QOS
    )
    sites = {
        ns: NodeProcesses(
            MACHINE,
            params_yaml,
            domain,
            pipeline=True,
            sim_time=False,
            extra=['-r', f'__ns:={ns}'],
        )
        for ns in SITES
    }
    try:
        for nodes in sites.values():
            nodes.start()
        session.start()
        players = {ns: Rosbag2Player(session.node, bags[ns], remap=_remap(ns)) for ns in SITES}
        for ns, player in players.items():
            assert player.wait_for_subscribers(list(player.publishers), 60.0, settle_s=0.0), sites[
                ns
            ].output()
        end = time.monotonic() + 60.0
        wanted = {status_name(n, ns) for n in NODES for ns in SITES}
        while not wanted <= set(statuses) and time.monotonic() < end:
            time.sleep(0.1)
        time.sleep(1.0)
        threads = [threading.Thread(target=p.play) for p in players.values()]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        time.sleep(4.0)
        before_reset = {ns: list(got[ns]['truck_total']) for ns in SITES}
        client = session.node.create_client(Trigger, '/site_a/excavator/payload/reset_truck')
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(Trigger.Request())
        end = time.monotonic() + 10.0
        while not future.done() and time.monotonic() < end:
            time.sleep(0.05)
        time.sleep(1.5)
        alive = all(nodes.alive() for nodes in sites.values())
        result = dict(
            got=got,
            statuses=dict(statuses),
            sent={ns: dict(p.sent) for ns, p in players.items()},
            before_reset=before_reset,
            reset=future.result() if future.done() else None,
            alive=alive,
            output={ns: nodes.output() for ns, nodes in sites.items()},
        )
    finally:
        for nodes in sites.values():
            nodes.close()
        session.close()
    return result


@pytest.fixture(scope='module')
def offline_a(bags: dict[str, Path], params_yaml: Path) -> list[float]:
    r = subprocess.run(
        [
            executable('excavator-payload'),
            'estimate',
            '--machine',
            str(MACHINE),
            '--params',
            str(params_yaml),
            str(bags['/site_a']),
            '--json',
            '--quiet',
        ],
        capture_output=True,
        text=True,
        check=True,
        timeout=300,
    )
    return [lift['mass_kg'] for lift in json.loads(r.stdout)['bags'][0]['lifts']]


@pytest.mark.slow
def test_each_suite_received_only_what_was_played_into_its_namespace(two_sites: dict) -> None:
    assert two_sites['alive'], two_sites['output']
    for ns in SITES:
        values = key_values(two_sites['statuses'][status_name('sensor_ingest', ns)])
        for topic, n in two_sites['sent'][ns].items():
            assert values[f'received {ns}{topic}'] == str(n), (ns, topic, values)
            assert values[f'publishers {ns}{topic}'] == '1', (ns, topic, values)
        assert not any(k.startswith('received /excavator') for k in values), values


@pytest.mark.slow
def test_each_suite_weighs_its_own_bag(two_sites: dict, offline_a: list[float]) -> None:
    got = two_sites['got']
    assert len(got['/site_a']['lift']) == len(offline_a) == 1
    assert got['/site_a']['lift'][0] == pytest.approx(offline_a[0], rel=1e-3)
    masses_b = np.array(got['/site_b']['mass'])
    assert len(masses_b) > 1000 / (200.0 * TICK_S) and got['/site_b']['lift'] == []  # one per tick's block
    assert abs(np.median(masses_b) - 400.0) < 60.0, np.median(masses_b)
    assert (
        got['/']['mass'] == got['/']['lift'] == got['/']['truck_total'] == []
    )  # nothing in the root namespace


@pytest.mark.slow
def test_the_reset_service_moves_with_the_namespace(two_sites: dict) -> None:
    assert two_sites['reset'] is not None and two_sites['reset'].success
    got = two_sites['got']
    assert (
        two_sites['before_reset']['/site_a'][-1] > 0.0 and got['/site_a']['truck_total'][-1] == 0.0
    )
    assert (
        got['/site_b']['truck_total'] == two_sites['before_reset']['/site_b']
    )  # untouched: no new message


@pytest.mark.slow
def test_diagnostics_stay_absolute_with_the_namespace_in_the_status_name(two_sites: dict) -> None:
    names = set(two_sites['statuses'])
    for ns in SITES:
        for node in NODES:
            status = two_sites['statuses'][status_name(node, ns)]
            assert (
                status.name == f'excavator_payload{ns}/{node}'
                and status.hardware_id == 'generic-14t'
            )
    assert not {f'excavator_payload/{n}' for n in NODES} & names
    estimator = key_values(two_sites['statuses'][status_name('payload_estimator', '/site_a')])
    assert 'received /site_a/excavator/payload/joint_torques' in estimator
