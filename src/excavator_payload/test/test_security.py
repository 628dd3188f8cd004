"""The DDS-Security policy against the running executables, and the keystore make_keystore makes.

The Fast DDS of the PyPI wheels has no security plugins, so nothing here enforces. What is
checked is what enforcement would decide: each installed executable runs on a private domain
(localhost discovery, sim time, its enclave given) while this process reads its publishers,
subscriptions, services and clients through rclpy's graph API; every one must be allowed, in its
direction, by the permissions generated from security/policy.xml for its enclave (evaluated as
the DDS-Security access-control plugin does), and the permissions must allow nothing that no
node uses, but the contract's topics not yet published. Then the check is shown to fail: the
policy without a rule a node uses, a node with an extra endpoint, the wrong namespace. Last,
tools/make_keystore's keystore: layout, signatures (openssl smime -verify against the permissions
CA) and identities (openssl verify against the identity CA).

Everything about the suite's names comes from the running nodes and from the policy file: a
change of topics needs a change of the policy only.
"""
from __future__ import annotations

import dataclasses
import os
import signal
import stat
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from datetime import datetime, timezone
from pathlib import Path

import pytest
import rclpy
import xmlschema
from rclpy.context import Context
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from excavator_payload import security
from excavator_payload.live.processes import executable, node_command, ros_env
from excavator_payload.nodes.qos import STREAM_QOS
from excavator_payload.nodes.sensor_ingest import SensorIngest
from excavator_payload.security import Endpoint, Policy

REPO = Path(__file__).resolve().parents[1]
MACHINE = REPO / 'config' / 'machine.yaml'
BAGS = REPO / 'bags'
SECURITY = REPO / 'security'
MAKE_KEYSTORE = REPO / 'tools' / 'make_keystore'
PREFIX = '/excavator_payload/'
PROBE = 'security_probe'
NAMESPACE = '/site1'
PLANNED = ('lift_report', 'truck_status', 'state')
"""Contract section 5's topics, allowed ahead of the estimator's code that will publish them."""

NodeId = tuple[str, str]
"""(namespace, node name) as the graph lists a node."""


def own_domain(salt: int) -> int:
    """A ROS domain id in 201..230, which processes.private_domain (1..200) never gives: the
    graph of a domain must hold this test's processes only, whatever else runs on the machine."""
    return 201 + (os.getpid() * 7 + salt) % 30


def planned(namespace: str) -> set[str]:
    """PLANNED as `unused` lines, under `namespace`."""
    base = namespace.rstrip('/')
    return {f'publish rt{base}/excavator/payload/{t}' for t in PLANNED}


# --- reading the graph --------------------------------------------------------------------------

class Graph:
    """A bare node of this process on `domain` that reads the graph (rmw keeps it current)."""

    def __init__(self, domain: int) -> None:
        self.domain = domain
        self.context = Context()
        rclpy.init(args=[], context=self.context, domain_id=domain)
        self.node = Node(PROBE, context=self.context, start_parameter_services=False,
                         enable_rosout=False)

    def enclaves(self) -> dict[NodeId, str]:
        """Every other node of the domain and the enclave its process was started with."""
        return {(ns, name): enclave for name, ns, enclave
                in self.node.get_node_names_and_namespaces_with_enclaves() if name != PROBE}

    def endpoints(self, node: NodeId) -> set[Endpoint]:
        ns, name = node
        n = self.node
        lists = (('publisher', n.get_publisher_names_and_types_by_node),
                 ('subscription', n.get_subscriber_names_and_types_by_node),
                 ('service', n.get_service_names_and_types_by_node),
                 ('client', n.get_client_names_and_types_by_node))
        try:
            return {Endpoint(kind, topic) for kind, get in lists for topic, _ in get(name, ns)}
        except Exception:  # noqa: BLE001 - the node left the graph between two calls
            return set()

    def observe(self, expected: set[NodeId], done: Callable[[], bool], timeout_s: float = 120.0,
                settle_s: float = 3.0) -> tuple[dict[NodeId, str], dict[NodeId, set[Endpoint]]]:
        """The enclaves and the union over time of the endpoints of every node seen, polled until
        the `expected` nodes are all there, `done()` holds and nothing new came for settle_s."""
        seen: dict[NodeId, str] = {}
        union: dict[NodeId, set[Endpoint]] = {}
        end = time.monotonic() + timeout_s
        changed = time.monotonic()
        while time.monotonic() < end:
            for node, enclave in self.enclaves().items():
                seen.setdefault(node, enclave)
                got = self.endpoints(node)
                if not got <= union.setdefault(node, set()):
                    union[node] |= got
                    changed = time.monotonic()
            if expected <= set(seen) and done() and time.monotonic() - changed > settle_s:
                return seen, union
            time.sleep(0.1)
        raise AssertionError(f'graph not complete after {timeout_s} s: expected '
                             f'{sorted(expected)}, saw {sorted(seen)}')

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


class Children:
    """Commands run as child processes on a domain; stopped (SIGINT, then SIGKILL) on close."""

    def __init__(self, domain: int, commands: dict[str, list[str]]) -> None:
        self.env = ros_env(domain)
        self.procs = {label: subprocess.Popen(cmd, env=self.env, stdout=subprocess.PIPE,
                                              stderr=subprocess.STDOUT, text=True)
                      for label, cmd in commands.items()}

    def exited(self, label: str) -> bool:
        return self.procs[label].poll() is not None

    def alive(self) -> list[str]:
        return [label for label, p in self.procs.items() if p.poll() is None]

    def close(self) -> dict[str, tuple[int | None, str]]:
        """Exit code and output of each child."""
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        out = {}
        for label, p in self.procs.items():
            try:
                text, _ = p.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                text, _ = p.communicate()
            out[label] = (p.returncode, text[-2000:])
        return out


@dataclasses.dataclass
class Run:
    """What one start of executables showed: per enclave the nodes seen and their endpoints."""
    namespace: str
    domain: int
    nodes: dict[str, set[NodeId]]
    endpoints: dict[str, set[Endpoint]]


def _run(domain: int, enclaved: Sequence[str], tools: dict[str, list[str]], policy: Policy,
         params_yaml: Path, namespace: str = '/', extra: Sequence[str] = (),
         done_when_exited: str | None = None) -> Run:
    """Start the `enclaved` node executables (each with --enclave PREFIX+name) and the `tools`
    (CLI verbs, which take no ROS arguments: told apart by their node names in the policy), and
    observe the graph. Every node seen must belong to one started enclave."""
    commands = {name: node_command(name, MACHINE, params_yaml, True,
                                   ['--enclave', PREFIX + name, *extra]) for name in enclaved}
    commands |= tools
    graph = Graph(domain)
    children = Children(domain, commands)
    try:
        expected = {node for label in commands for node in _profile_nodes(policy, PREFIX + label,
                                                                         namespace)}
        done = (lambda: children.exited(done_when_exited)) if done_when_exited else (lambda: True)
        seen, union = graph.observe(expected, done)
        alive = set(children.alive())
    finally:
        outputs = children.close()
        graph.close()
    assert alive >= set(commands) - {done_when_exited}, outputs
    if done_when_exited:
        assert outputs[done_when_exited][0] == 0, outputs[done_when_exited]
    nodes: dict[str, set[NodeId]] = {}
    for node, enclave in seen.items():
        if enclave == '/':
            owners = [PREFIX + t for t in tools
                      if node in _profile_nodes(policy, PREFIX + t, namespace)]
            assert len(owners) == 1, f'node {node} of no started enclave (enclave /): {owners}'
            enclave = owners[0]
        assert enclave in {PREFIX + label for label in commands}, (node, enclave)
        nodes.setdefault(enclave, set()).add(node)
    endpoints = {e: set().union(*(union[n] for n in ns)) for e, ns in nodes.items()}
    return Run(namespace, domain, nodes, endpoints)


def _profile_nodes(policy: Policy, enclave: str, namespace: str) -> set[NodeId]:
    return {(security.push_namespace(namespace, p.ns), p.node) for p in policy[enclave]}


def _grant(policy: Policy, enclave: str, namespace: str, domain: int) -> security.Grant:
    """The grant of `enclave` as its keystore permissions.xml will hold it."""
    document = security.permissions_xml(policy, enclave, namespace, domain)
    return security.read_grant(document, enclave)


# --- (a) the permissions against the running executables --------------------------------------

@pytest.fixture(scope='module')
def policy() -> Policy:
    return security.load_policy()


@pytest.fixture(scope='module')
def nodes_run(policy: Policy, params_yaml: Path) -> Run:
    """The three node executables, one process and enclave each."""
    return _run(own_domain(1), ('sensor_ingest', 'torque_computation', 'payload_estimator'),
                {}, policy, params_yaml)


@pytest.fixture(scope='module')
def pipeline_run(policy: Policy, params_yaml: Path) -> Run:
    """payload_pipeline with the monitor watching and a replay feeding it (to its end, so that
    the replay's /diagnostics subscription, held while it plays, is seen too)."""
    cli = executable('excavator-payload')
    tools = {'monitor': [cli, 'monitor', '--lines', '--duration', '300'],
             'replay': [cli, 'replay', str(BAGS / 'static_empty'), '--rate', '10', '--wait', '90']}
    return _run(own_domain(3), ('payload_pipeline',), tools, policy, params_yaml,
                done_when_exited='replay')


@pytest.fixture(scope='module')
def namespaced_run(policy: Policy, params_yaml: Path) -> Run:
    """payload_pipeline under NAMESPACE (its default names are relative: they move with it)."""
    return _run(own_domain(5), ('payload_pipeline',), {}, policy, params_yaml,
                namespace=NAMESPACE, extra=['-r', f'__ns:={NAMESPACE}'])


@pytest.fixture(params=['nodes', 'pipeline', 'namespaced'])
def run(request: pytest.FixtureRequest) -> Run:
    return request.getfixturevalue(f'{request.param}_run')


@pytest.mark.slow
@pytest.mark.dds
def test_every_enclave_of_the_policy_ran(nodes_run: Run, pipeline_run: Run,
                                         policy: Policy) -> None:
    assert set(nodes_run.nodes) | set(pipeline_run.nodes) == set(policy)


@pytest.mark.dds
def test_the_nodes_of_each_enclave_are_its_profiles(run: Run, policy: Policy) -> None:
    """An enclave is one process: its nodes in the graph are exactly its policy profiles."""
    for enclave, nodes in run.nodes.items():
        assert nodes == _profile_nodes(policy, enclave, run.namespace), enclave


@pytest.mark.dds
def test_every_endpoint_is_allowed_in_its_direction(run: Run, policy: Policy) -> None:
    for enclave, endpoints in run.endpoints.items():
        grant = _grant(policy, enclave, run.namespace, run.domain)
        assert len(endpoints) >= 8, (enclave, endpoints)
        assert security.violations(grant, run.domain, endpoints) == [], enclave


@pytest.mark.dds
def test_nothing_is_allowed_that_no_node_uses(run: Run, policy: Policy) -> None:
    """Least privilege: every allowed topic is used by the enclave's process, but the contract's
    topics still to come (PLANNED, moved by the namespace)."""
    for enclave, endpoints in run.endpoints.items():
        grant = _grant(policy, enclave, run.namespace, run.domain)
        left = set(security.unused(grant, run.domain, endpoints)) - planned(run.namespace)
        assert left == set(), enclave


@pytest.mark.slow
@pytest.mark.dds
def test_namespaced_nodes_are_denied_by_the_root_permissions(namespaced_run: Run,
                                                             policy: Policy) -> None:
    """The namespace matters: the same nodes checked against permissions made for '/' fail on
    every relative and private name (and only on those)."""
    endpoints = namespaced_run.endpoints[PREFIX + 'payload_pipeline']
    grant = _grant(policy, PREFIX + 'payload_pipeline', '/', namespaced_run.domain)
    denied = security.violations(grant, namespaced_run.domain, endpoints)
    moved = {e for e in endpoints if e.name.startswith(NAMESPACE + '/')}
    assert moved and len(denied) == sum(len(e.needs()) for e in moved)
    assert all(NAMESPACE + '/' in line for line in denied)


# --- (b) the check fails when a node uses what its permissions do not name ---------------------

@pytest.mark.dds
def test_without_any_one_used_rule_the_check_fails(run: Run, policy: Policy) -> None:
    """Drop each name of each enclave from the policy in turn (from every profile that resolves
    it alike): the running nodes are denied exactly that name, so every rule is needed and none
    is covered by another."""
    for enclave, endpoints in run.endpoints.items():
        names = {_resolved(run.namespace, p, e) for p in policy[enclave] for e in p.entries}
        assert len(names) >= 10, enclave
        for name in sorted(names):
            kind, action, full = name
            rules = security.dds_rules(security.Entry(kind, action, 'ALLOW', full), full)
            if {f'{r.action} {r.topic}' for r in rules} <= planned(run.namespace):
                continue
            reduced = {**policy, enclave: tuple(
                dataclasses.replace(p, entries=tuple(e for e in p.entries
                                                     if _resolved(run.namespace, p, e) != name))
                for p in policy[enclave])}
            denied = security.violations(_grant(reduced, enclave, run.namespace, run.domain),
                                         run.domain, endpoints)
            assert denied, (enclave, name)
            assert all(any(f' {r.action} {r.topic}:' in line for r in rules) for line in denied)


def _resolved(namespace: str, profile: security.Profile,
              entry: security.Entry) -> tuple[str, str, str]:
    full = security.resolve(entry.name, security.push_namespace(namespace, profile.ns),
                            profile.node)
    return entry.kind, entry.action, full


@pytest.mark.slow
@pytest.mark.dds
def test_a_policy_file_with_a_topic_removed_fails_the_check(nodes_run: Run,
                                                            tmp_path: Path) -> None:
    """The same, through the file: policy.xml without the joint_states publisher of
    sensor_ingest's enclave denies exactly that publisher."""
    text = (SECURITY / 'policy.xml').read_text()
    start = text.index('<enclave path="/excavator_payload/sensor_ingest">')
    line = '            <topic>excavator/payload/joint_states</topic>\n'
    at = text.index(line, start)
    (tmp_path / 'policy.xml').write_text(text[:at] + text[at + len(line):])
    reduced = security.load_policy(tmp_path / 'policy.xml')
    enclave = PREFIX + 'sensor_ingest'
    grant = _grant(reduced, enclave, '/', nodes_run.domain)
    assert security.violations(grant, nodes_run.domain, nodes_run.endpoints[enclave]) == [
        f'{enclave}: publisher /excavator/payload/joint_states needs publish '
        'rt/excavator/payload/joint_states: denied']


@pytest.mark.dds
def test_a_node_with_extra_endpoints_fails_the_check(policy: Policy) -> None:
    """sensor_ingest (its real class, in this process) passes; given an extra publisher, a
    subscription on its own output (allowed to publish, not to read) and a client of reset_truck
    (allowed to serve elsewhere, not to call), it is denied exactly those."""
    domain_id = own_domain(7)
    context = Context()
    rclpy.init(args=[], context=context, domain_id=domain_id)
    graph = Graph(domain_id)
    node = SensorIngest(context=context, cli_args=['--ros-args', '--params-file', str(MACHINE)])
    enclave, me = PREFIX + 'sensor_ingest', ('/', 'sensor_ingest')
    grant = _grant(policy, enclave, '/', domain_id)
    try:
        _, union = graph.observe({me}, lambda: True)
        assert security.violations(grant, domain_id, union[me]) == []
        node.create_publisher(Float64, '/excavator/payload/mass', 10)
        node.create_subscription(JointState, '/excavator/payload/joint_states', lambda m: None,
                                 STREAM_QOS)
        node.create_client(Trigger, '/excavator/payload/reset_truck')
        _, union = graph.observe({me}, lambda: len(graph.endpoints(me)) >= len(union[me]) + 3)
        denied = security.violations(grant, domain_id, union[me])
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        graph.close()
    assert denied == sorted([
        f'{enclave}: publisher /excavator/payload/mass needs publish rt/excavator/payload/mass: '
        'denied',
        f'{enclave}: subscription /excavator/payload/joint_states needs subscribe '
        'rt/excavator/payload/joint_states: denied',
        f'{enclave}: client /excavator/payload/reset_truck needs publish '
        'rq/excavator/payload/reset_truckRequest: denied',
        f'{enclave}: client /excavator/payload/reset_truck needs subscribe '
        'rr/excavator/payload/reset_truckReply: denied'])


# --- security.py on its own ----------------------------------------------------------------------

def test_names_resolve_as_rcl_resolves_them() -> None:
    assert security.resolve('/rosout', '/site1', 'n') == '/rosout'
    assert security.resolve('excavator/payload/mass', '/', 'n') == '/excavator/payload/mass'
    assert security.resolve('excavator/payload/mass', '/site1', 'n') == \
        '/site1/excavator/payload/mass'
    assert security.resolve('~/get_parameters', '/site1/a', 'n') == '/site1/a/n/get_parameters'
    assert security.push_namespace('/site1', '/') == '/site1'
    assert security.push_namespace('/site1', '/a') == '/site1/a'
    assert security.push_namespace('/', '/a') == '/a'
    for bad in ('a//b', 'a/', '1a', 'a-b', '*'):
        with pytest.raises(security.PolicyError, match='not a valid ROS name'):
            security.resolve(bad, '/', 'n')
    with pytest.raises(security.PolicyError, match='must be absolute'):
        security.check_namespace('site1')


def test_services_and_topics_map_to_rmw_dds_names(policy: Policy) -> None:
    rules = security.grant_rules(policy[PREFIX + 'payload_estimator'], NAMESPACE)
    allowed = {(r.action, r.topic) for r in rules if r.qualifier == 'ALLOW'}
    assert ('subscribe', 'rq/site1/excavator/payload/reset_truckRequest') in allowed
    assert ('publish', 'rr/site1/excavator/payload/reset_truckReply') in allowed
    assert ('publish', 'rr/site1/payload_estimator/get_parametersReply') in allowed
    assert ('subscribe', 'rq/site1/payload_estimator/get_parametersRequest') in allowed
    assert ('publish', 'rt/site1/excavator/payload/mass') in allowed
    assert ('publish', 'rt/rosout') in allowed and ('subscribe', 'rt/clock') in allowed
    assert ('subscribe', 'rt/site1/excavator/payload/mass') not in allowed
    assert ('publish', 'rq/site1/excavator/payload/reset_truckRequest') not in allowed
    client = Endpoint('client', '/s')
    assert client.needs() == [('publish', 'rq/sRequest'), ('subscribe', 'rr/sReply')]


SROS2 = Path(os.environ.get('EXCAVATOR_PAYLOAD_SROS2', '/work/.mirror/ros2+sros2/repo'))
"""A git snapshot of github:ros2/sros2 (the search tool's `fetch`): its schemas are read from it,
not committed here; the schema checks skip where no snapshot is at hand."""
SCHEMAS = {'policy': 'sros2/sros2/policy/schemas/policy.xsd',
           'permissions': 'sros2/sros2/policy/schemas/dds/permissions.xsd',
           'governance': 'sros2/sros2/policy/schemas/dds/governance.xsd'}


@pytest.fixture(scope='module')
def schemas(tmp_path_factory: pytest.TempPathFactory) -> dict[str, xmlschema.XMLSchema]:
    out = {}
    folder = tmp_path_factory.mktemp('sros2')
    for name, path in SCHEMAS.items():
        shown = subprocess.run(['git', '-C', str(SROS2), 'show', f'HEAD:{path}'], capture_output=True)
        if shown.returncode != 0:
            pytest.skip(f'no sros2 snapshot at {SROS2} (EXCAVATOR_PAYLOAD_SROS2) for the DDS-Security schemas')
        (folder / Path(path).name).write_bytes(shown.stdout)
        out[name] = xmlschema.XMLSchema(folder / Path(path).name)
    return out


def test_policy_is_a_valid_sros2_policy(schemas: dict[str, xmlschema.XMLSchema]) -> None:
    schemas['policy'].validate(SECURITY / 'policy.xml')


@pytest.mark.parametrize('namespace', ['/', NAMESPACE])
def test_generated_documents_are_valid_dds_security_documents(
        policy: Policy, namespace: str, schemas: dict[str, xmlschema.XMLSchema]) -> None:
    permissions = schemas['permissions']
    for enclave in policy:
        document = security.permissions_xml(policy, enclave, namespace, 42)
        permissions.validate(document.decode())
        grant = security.read_grant(document, enclave)
        assert grant.name == enclave and grant.default == 'DENY'
        assert grant.decide(42, 'publish', 'ros_discovery_info') == 'ALLOW'
        assert grant.decide(41, 'publish', 'rt/rosout') == 'DENY'
    governance = security.governance_xml(42)
    schemas['governance'].validate(governance.decode())
    assert b'<id>42</id>' in governance
    assert b'<allow_unauthenticated_participants>false' in governance
    assert governance.count(b'<data_protection_kind>ENCRYPT<') == 1


def test_a_deny_rule_comes_first_and_wins(tmp_path: Path) -> None:
    (tmp_path / 'p.xml').write_text(
        '<policy version="0.2.0"><enclaves><enclave path="/e"><profiles>'
        '<profile ns="/" node="n"><topics publish="DENY"><topic>x</topic></topics>'
        '<topics publish="ALLOW" subscribe="ALLOW"><topic>x</topic><topic>y</topic></topics>'
        '</profile></profiles></enclave></enclaves></policy>')
    grant = security.read_grant(security.permissions_xml(security.load_policy(tmp_path / 'p.xml'),
                                                         '/e', '/', 3), '/e')
    assert [r.qualifier for r in grant.rules] == ['DENY', 'ALLOW', 'ALLOW']
    assert grant.decide(3, 'publish', 'rt/x') == 'DENY'
    assert grant.decide(3, 'subscribe', 'rt/x') == 'ALLOW'
    assert grant.decide(3, 'publish', 'rt/y') == 'ALLOW'
    assert grant.decide(3, 'publish', 'rt/z') == 'DENY'
    assert 'publish rt/x' not in {f'{a} {t}' for a, t in grant.allowed(3)}


@pytest.mark.parametrize('body, message', [
    ('<profile ns="/" node="n"><topics publish="ALOW"><topic>x</topic></topics></profile>',
     "profile node='n': <topics publish='ALOW'>: not ALLOW or DENY"),
    ('<profile ns="/" node="n"><actions call="ALLOW"><action>a</action></actions></profile>',
     "<actions> is not supported"),
    ('<xi:include xmlns:xi="http://www.w3.org/2001/XInclude" href="n.xml"/>',
     'holds <xi:include>, expected <profile>'),
    ('<profile ns="/" node="n"><topics><topic>x</topic></topics></profile>',
     'allows nothing'),
    ('<profile ns="/" node="n"><topics publish="ALLOW"><topic>a//b</topic></topics></profile>',
     'not a valid ROS name'),
    ('<profile ns="site" node="n"><topics publish="ALLOW"><topic>x</topic></topics></profile>',
     'must be absolute'),
])
def test_a_bad_policy_is_one_line_naming_where(tmp_path: Path, body: str, message: str) -> None:
    path = tmp_path / 'p.xml'
    path.write_text(f'<policy version="0.2.0"><enclaves><enclave path="/e"><profiles>{body}'
                    '</profiles></enclave></enclaves></policy>')
    with pytest.raises(security.PolicyError) as info:
        security.load_policy(path)
    assert message in str(info.value) and "enclave '/e'" in str(info.value)
    r = _module('enclaves', '--policy', str(path))
    assert r.returncode == 1 and r.stderr.count('\n') == 1 and message in r.stderr, r.stderr


def test_module_command_line(tmp_path: Path, policy: Policy) -> None:
    r = _module('enclaves')
    assert r.returncode == 0 and r.stdout.split() == list(policy)
    r = _module('permissions', PREFIX + 'monitor', '--namespace', NAMESPACE, '--domain', '9',
                '--not-before', '2030-01-01T00:00:00', '--not-after', '2031-01-01T00:00:00',
                '-o', str(tmp_path / 'p.xml'))
    assert r.returncode == 0, r.stderr
    text = (tmp_path / 'p.xml').read_text()
    assert '<not_before>2030-01-01T00:00:00</not_before>' in text and '<id>9</id>' in text
    assert '<topic>rt/site1/excavator/payload/mass</topic>' in text
    for args, code, message in [
            (('permissions', '/nope'), 2, "enclave '/nope' is not in the policy"),
            (('permissions', PREFIX + 'monitor', '--namespace', 'site1'), 2, 'must be absolute'),
            (('permissions', PREFIX + 'monitor', '--domain', '300'), 2, 'not a ROS domain id'),
            (('permissions', PREFIX + 'monitor', '--not-before', 'soon'), 2, 'not an ISO time'),
            (('governance', '--bogus'), 2, 'unrecognized arguments'),
            (('enclaves', '--policy', str(tmp_path / 'none.xml')), 1, 'cannot read')]:
        r = _module(*args)
        assert r.returncode == code and message in r.stderr, (args, r.stderr)
        assert r.stderr.count('\n') == 1 and 'Traceback' not in r.stderr, r.stderr


def _module(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'excavator_payload.security', *args],
                          capture_output=True, text=True, timeout=60)


# --- (c) the keystore ---------------------------------------------------------------------------

DOMAIN = 17


def _make_keystore(*args: str, script: Path = MAKE_KEYSTORE) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHON=sys.executable)
    return subprocess.run(['bash', str(script), *args], capture_output=True, text=True, env=env,
                          timeout=120)


@pytest.fixture(scope='module')
def keystore(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp('keystore') / 'ks'
    r = _make_keystore('--domain', str(DOMAIN), '--with-replay', str(path))
    assert r.returncode == 0, r.stderr
    return path


@pytest.fixture(scope='module')
def other_keystore(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A keystore of another CA, made for one enclave."""
    path = tmp_path_factory.mktemp('other') / 'ks'
    r = _make_keystore('--enclave', PREFIX + 'monitor', str(path))
    assert r.returncode == 0, r.stderr
    return path


def _openssl(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(['openssl', *args], capture_output=True, timeout=60)


def _verify_signed(p7s: Path, ca: Path) -> bytes | None:
    """The content of a signed document if its signature verifies against `ca`, else None."""
    r = _openssl('smime', '-verify', '-in', str(p7s), '-CAfile', str(ca), '-text')
    return r.stdout.replace(b'\r\n', b'\n') if r.returncode == 0 else None


@pytest.mark.slow
def test_keystore_layout(keystore: Path, policy: Policy) -> None:
    for name in ('ca.cert.pem', 'identity_ca.cert.pem', 'permissions_ca.cert.pem'):
        assert (keystore / 'public' / name).is_file(), name
    for name in ('ca.key.pem', 'identity_ca.key.pem', 'permissions_ca.key.pem'):
        assert (keystore / 'private' / name).is_file(), name
    assert stat.S_IMODE((keystore / 'private').stat().st_mode) == 0o700
    assert stat.S_IMODE((keystore / 'private' / 'ca.key.pem').stat().st_mode) == 0o600
    for name in ('governance.xml', 'governance.p7s'):
        assert (keystore / 'enclaves' / name).is_file()
    for enclave in policy:
        folder = keystore / 'enclaves' / enclave.lstrip('/')
        for name in ('cert.pem', 'key.pem', 'identity_ca.cert.pem', 'permissions_ca.cert.pem',
                     'governance.p7s', 'permissions.xml', 'permissions.p7s'):
            assert (folder / name).is_file(), (enclave, name)
        assert stat.S_IMODE((folder / 'key.pem').stat().st_mode) == 0o600
        assert (folder / 'governance.p7s').resolve() == (keystore / 'enclaves' /
                                                          'governance.p7s').resolve()


@pytest.mark.slow
def test_signed_documents_verify_against_the_permissions_ca(keystore: Path, other_keystore: Path,
                                                            policy: Policy) -> None:
    """The governance and every permissions file, as each enclave's folder holds them (what
    rcl hands the DDS), verify against the permissions CA, and not against another CA."""
    ca = keystore / 'public' / 'permissions_ca.cert.pem'
    foreign = other_keystore / 'public' / 'permissions_ca.cert.pem'
    governance = (keystore / 'enclaves' / 'governance.xml').read_bytes()
    assert _verify_signed(keystore / 'enclaves' / 'governance.p7s', ca) == governance
    for enclave in policy:
        folder = keystore / 'enclaves' / enclave.lstrip('/')
        permissions = (folder / 'permissions.xml').read_bytes()
        for p7s, content in ((folder / 'governance.p7s', governance),
                             (folder / 'permissions.p7s', permissions)):
            assert _verify_signed(p7s, ca) == content, p7s
            assert _verify_signed(p7s, folder / 'permissions_ca.cert.pem') == content, p7s
            assert _verify_signed(p7s, foreign) is None, p7s


@pytest.mark.slow
def test_a_tampered_permissions_file_fails_verification(keystore: Path, tmp_path: Path) -> None:
    """Allowing oneself a topic in the signed file breaks its signature: the monitor's
    permission to publish /rosout turned into one to publish an IMU."""
    p7s = keystore / 'enclaves' / 'excavator_payload' / 'monitor' / 'permissions.p7s'
    ca = keystore / 'public' / 'permissions_ca.cert.pem'
    text = p7s.read_bytes()
    assert _verify_signed(p7s, ca) is not None and text.count(b'<topic>rt/rosout</topic>') == 1
    forged = tmp_path / 'forged.p7s'
    forged.write_bytes(text.replace(b'<topic>rt/rosout</topic>',
                                    b'<topic>rt/excavator/imu/cabin</topic>'))
    assert _verify_signed(forged, ca) is None


@pytest.mark.slow
def test_enclave_certificates_verify_against_the_identity_ca(keystore: Path, other_keystore: Path,
                                                             policy: Policy) -> None:
    ca = keystore / 'public' / 'identity_ca.cert.pem'
    foreign = other_keystore / 'public' / 'identity_ca.cert.pem'
    for enclave in policy:
        cert = keystore / 'enclaves' / enclave.lstrip('/') / 'cert.pem'
        r = _openssl('verify', '-CAfile', str(ca), str(cert))
        assert r.returncode == 0 and r.stdout.strip().endswith(b'OK'), r
        assert _openssl('verify', '-CAfile', str(foreign), str(cert)).returncode != 0
        r = _openssl('x509', '-in', str(cert), '-noout', '-subject', '-nameopt', 'RFC2253',
                     '-ext', 'basicConstraints')
        assert r.stdout.decode().splitlines()[0] == f'subject=CN={enclave}'
        assert 'CA:FALSE' in r.stdout.decode()
        grant = security.read_grant(cert.with_name('permissions.xml'), enclave)
        assert grant.subject == f'CN={enclave}'
        key = _openssl('pkey', '-in', str(cert.with_name('key.pem')), '-noout', '-text')
        assert b'prime256v1' in key.stdout or b'P-256' in key.stdout


@pytest.mark.slow
def test_keystore_permissions_are_the_policys(keystore: Path, policy: Policy) -> None:
    """Each permissions.xml is security.py's for the enclave, the domain and the certificate's
    validity; the governance is for the domain."""
    for enclave in policy:
        folder = keystore / 'enclaves' / enclave.lstrip('/')
        before, after = _cert_dates(folder / 'cert.pem')
        assert (folder / 'permissions.xml').read_bytes() == security.permissions_xml(
            policy, enclave, '/', DOMAIN, before, after)
    assert (keystore / 'enclaves' / 'governance.xml').read_bytes() == \
        security.governance_xml(DOMAIN)


def _cert_dates(cert: Path) -> tuple[datetime, ...]:
    out = _openssl('x509', '-in', str(cert), '-noout', '-startdate', '-enddate').stdout.decode()
    dates = dict(line.split('=', 1) for line in out.splitlines())
    return tuple(datetime.strptime(dates[k], '%b %d %H:%M:%S %Y %Z').replace(tzinfo=timezone.utc)
                 for k in ('notBefore', 'notAfter'))


@pytest.mark.slow
def test_rerun_keeps_the_keys_and_regenerates_the_permissions(tmp_path: Path) -> None:
    path = tmp_path / 'ks'
    assert _make_keystore('--domain', '3', '--with-replay', str(path)).returncode == 0
    monitor = path / 'enclaves' / 'excavator_payload' / 'monitor'
    ca, cert, key = ((path / 'public' / 'ca.cert.pem').read_bytes(),
                     (monitor / 'cert.pem').read_bytes(), (monitor / 'key.pem').read_bytes())
    r = _make_keystore('--domain', '4', '--namespace', NAMESPACE, str(path))
    assert r.returncode == 0, r.stderr
    assert (path / 'public' / 'ca.cert.pem').read_bytes() == ca
    assert (monitor / 'cert.pem').read_bytes() == cert
    assert (monitor / 'key.pem').read_bytes() == key
    content = _verify_signed(monitor / 'permissions.p7s',
                             path / 'public' / 'permissions_ca.cert.pem')
    assert content is not None and b'rt/site1/excavator/payload/mass' in content
    assert b'<id>4</id>' in content
    assert 'replay is in the keystore but was not renewed' in r.stderr


@pytest.mark.slow
def test_a_machine_keystore_has_no_replay_enclave(tmp_path: Path) -> None:
    r = _make_keystore(str(tmp_path / 'ks'))
    assert r.returncode == 0, r.stderr
    made = {p.parent.relative_to(tmp_path / 'ks' / 'enclaves').as_posix()
            for p in (tmp_path / 'ks' / 'enclaves').rglob('key.pem')}
    assert 'excavator_payload/replay' not in made and 'excavator_payload/monitor' in made
    assert len(made) == len(security.load_policy()) - 1


def test_installed_script_uses_the_installed_policy(tmp_path: Path) -> None:
    """setup.py installs make_keystore to lib/excavator_payload and security/ to share, where
    the script finds them."""
    r = subprocess.run([sys.executable, 'setup.py', '-q', 'install_data', '--install-dir',
                        str(tmp_path / 'install')], cwd=REPO, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    script = tmp_path / 'install' / 'lib' / 'excavator_payload' / 'make_keystore'
    assert os.access(script, os.X_OK)
    share = tmp_path / 'install' / 'share' / 'excavator_payload' / 'security'
    assert (share / 'policy.xml').read_bytes() == (SECURITY / 'policy.xml').read_bytes()
    r = _make_keystore('--enclave', PREFIX + 'monitor', str(tmp_path / 'ks'), script=script)
    assert r.returncode == 0, r.stderr


def test_make_keystore_help_and_usage_errors(tmp_path: Path) -> None:
    r = _make_keystore('--help')
    assert r.returncode == 0 and 'example:' in r.stdout and 'ROS_SECURITY_KEYSTORE' in r.stdout
    for args, message in [((), 'KEYSTORE missing'),
                          (('--bogus', 'ks'), 'unknown option --bogus'),
                          (('--domain', '999', 'ks'), 'not a ROS domain id'),
                          (('--days', '0', 'ks'), 'not a positive number'),
                          (('--enclave', '/nope', str(tmp_path / 'ks')), '/nope is not in'),
                          (('a', 'b'), 'one KEYSTORE expected')]:
        r = _make_keystore(*args)
        assert r.returncode == 2 and message in r.stderr, (args, r.stderr)
        assert r.stderr.count('\n') == 1, r.stderr
    r = _make_keystore('--policy', str(tmp_path / 'none.xml'), str(tmp_path / 'ks'))
    assert r.returncode == 1 and 'no such file' in r.stderr and r.stderr.count('\n') == 1
