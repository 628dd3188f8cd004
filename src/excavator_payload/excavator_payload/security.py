"""DDS-Security documents of the suite from its one policy: permissions, governance, and checks.

`security/policy.xml` (sros2's policy format) says, enclave by enclave, what the nodes of one
process may publish, subscribe, serve and call, in ROS names. This module resolves those names
as rcl does, under a ROS namespace chosen when generating; writes each enclave's DDS permissions
document (ROS 2's DDS names: `rt/` topics, `rq/...Request` and `rr/...Reply` for services) and
the governance document for a domain; and evaluates a permissions document as a DDS-Security
access-control plugin does (rules in order, first match wins, else the default), so that the
endpoints of the running nodes can be held against what the keystore will enforce.

Standard library only (xml.etree, no ROS): tools/make_keystore runs it where the keystore is
made. `python -m excavator_payload.security --help` lists its commands.
"""
from __future__ import annotations

import argparse
import fnmatch
import os
import re
import sys
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import NoReturn

from excavator_payload.errors import UserError

XSI = 'http://www.w3.org/2001/XMLSchema-instance'
OMG = 'http://www.omg.org/spec/DDS-SECURITY/20170901/'
PERMISSIONS_XSD = OMG + 'omg_shared_ca_permissions.xsd'
XINCLUDE = '{http://www.w3.org/2001/XInclude}'
DISCOVERY_TOPIC = 'ros_discovery_info'
"""The rmw's graph topic (node names and enclaves): every participant reads and writes it."""
MAX_DOMAIN = 232
"""The largest ROS_DOMAIN_ID Fast DDS accepts."""
POLICY_VERSION = '0.2.0'
QUALIFIERS = ('ALLOW', 'DENY')
ACTIONS = ('publish', 'subscribe')
ENDPOINT_KINDS = ('publisher', 'subscription', 'service', 'client')
TIME_FORMAT = '%Y-%m-%dT%H:%M:%S'
_TOKEN = re.compile(r'[A-Za-z_][A-Za-z0-9_]*')

ET.register_namespace('xsi', XSI)


class PolicyError(UserError):
    """A policy, name or argument that cannot give permissions (exit 1 bad data, 2 usage)."""


def security_dir() -> Path:
    """The package's `security/` folder: in the source tree, else in the install's share folder."""
    here = Path(__file__).resolve()
    candidates = [here.parents[1] / 'security']
    if len(here.parents) > 4:
        candidates.append(here.parents[4] / 'share' / 'excavator_payload' / 'security')
    for candidate in candidates:
        if (candidate / 'policy.xml').is_file():
            return candidate
    raise PolicyError(f'no security/policy.xml beside {here.parent} nor in an install share '
                      'folder; pass --policy')


# --- ROS names -----------------------------------------------------------------------------------

def _check_tokens(name: str, what: str) -> None:
    tokens = name.strip('/').split('/') if name != '/' else []
    if '//' in name or (name != '/' and name.endswith('/')) or \
            not all(_TOKEN.fullmatch(t) for t in tokens):
        raise PolicyError(f'{what}: {name!r} is not a valid ROS name (tokens of letters, digits '
                          'and _, not starting with a digit, separated by single /)', 2)


def check_namespace(namespace: str, what: str = 'namespace', exit_code: int = 2) -> str:
    """`namespace` if it is an absolute ROS namespace ('/' or '/a/b'), else PolicyError."""
    if not namespace.startswith('/'):
        raise PolicyError(f'{what}: {namespace!r} must be absolute (start with /)', exit_code)
    try:
        _check_tokens(namespace, what)
    except PolicyError as exc:
        raise PolicyError(str(exc), exit_code) from None
    return namespace


def push_namespace(outer: str, inner: str) -> str:
    """`inner` (absolute) moved under `outer`, as a launch file's pushed namespace moves it."""
    check_namespace(outer)
    check_namespace(inner)
    if outer == '/':
        return inner
    return outer if inner == '/' else outer + inner


def resolve(name: str, namespace: str, node: str) -> str:
    """The fully qualified name rcl gives `name` used by `node` in `namespace`.

    Absolute names stay; `~/x` is private to the node (`<namespace>/<node>/x`); others are
    relative to the namespace. PolicyError for a name that is not a ROS name.
    """
    base = namespace.rstrip('/')
    if name.startswith('/'):
        full = name
    elif name == '~':
        full = f'{base}/{node}'
    elif name.startswith('~/'):
        full = f'{base}/{node}/{name[2:]}'
    else:
        full = f'{base}/{name}'
    _check_tokens(full, f'name {name!r}')
    return full


# --- the policy ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class Entry:
    """One name of a profile: `kind` topic or service, `action` (publish, subscribe, reply,
    request) and `qualifier` (ALLOW or DENY) as the policy writes them."""
    kind: str
    action: str
    qualifier: str
    name: str


@dataclass(frozen=True)
class Profile:
    """The names one node of an enclave uses, in the namespace `ns` (before any pushed one)."""
    ns: str
    node: str
    entries: tuple[Entry, ...]


Policy = dict[str, tuple[Profile, ...]]
"""Enclave path -> its profiles, in the policy's order."""

_LISTS = {'topics': ('topic', ('publish', 'subscribe')),
          'services': ('service', ('reply', 'request'))}


def load_policy(path: str | os.PathLike[str] | None = None) -> Policy:
    """The enclaves of an sros2-style policy file (the package's by default).

    PolicyError (exit 1), one line naming the enclave, profile and element, for anything this
    generator would not turn into exactly the permissions the file says: XInclude, actions,
    unknown elements or attributes, qualifiers other than ALLOW/DENY, invalid ROS names.
    """
    path = Path(path) if path is not None else security_dir() / 'policy.xml'
    try:
        root = ET.parse(path).getroot()
    except OSError as exc:
        raise PolicyError(f'{path}: cannot read: {exc.strerror or exc}') from None
    except ET.ParseError as exc:
        raise PolicyError(f'{path}: not well-formed XML: {exc}') from None
    if root.tag != 'policy':
        raise PolicyError(f'{path}: root element is <{root.tag}>, expected <policy>')
    if root.get('version') != POLICY_VERSION:
        raise PolicyError(f'{path}: policy version is {root.get("version")!r}, '
                          f'expected {POLICY_VERSION}')
    _only(root, {'enclaves'}, f'{path}: <policy>')
    for enclaves in root:
        _only(enclaves, {'enclave'}, f'{path}: <enclaves>')
    policy: Policy = {}
    for enclave in root.iterfind('enclaves/enclave'):
        where = f'{path}: enclave {enclave.get("path")!r}'
        enclave_path = check_namespace(enclave.get('path') or '', f'{where}: path', 1)
        if enclave_path in policy:
            raise PolicyError(f'{where}: listed twice')
        _only(enclave, {'profiles'}, where)
        profiles = [_profile(p, where)
                    for ps in enclave.iterfind('profiles') for p in _children(ps, where)]
        if not profiles:
            raise PolicyError(f'{where}: has no profile')
        policy[enclave_path] = tuple(profiles)
    if not policy:
        raise PolicyError(f'{path}: no <enclaves><enclave> in the policy')
    return policy


def _children(profiles: ET.Element, where: str) -> list[ET.Element]:
    out = []
    for child in profiles:
        if child.tag == 'metadata':
            continue
        if child.tag != 'profile':
            raise PolicyError(f'{where}: <profiles> holds <{_tag(child)}>, expected <profile>')
        out.append(child)
    return out


def _profile(element: ET.Element, where: str) -> Profile:
    node = element.get('node') or ''
    where = f'{where}, profile node={node!r}'
    if not _TOKEN.fullmatch(node):
        raise PolicyError(f'{where}: node must be a ROS node name')
    ns = check_namespace(element.get('ns') or '', f'{where}: ns', 1)
    entries: list[Entry] = []
    for child in element:
        if child.tag not in _LISTS:
            raise PolicyError(f'{where}: <{_tag(child)}> is not supported '
                              '(topics and services only)')
        item, actions = _LISTS[child.tag]
        extra = set(child.attrib) - set(actions)
        if extra:
            raise PolicyError(f'{where}: <{child.tag}> has attribute {sorted(extra)[0]!r}; '
                              f'expected {" or ".join(actions)}')
        given = [(a, q) for a in actions if (q := child.get(a)) is not None]
        if not given:
            raise PolicyError(f'{where}: <{child.tag}> allows nothing (no {" or ".join(actions)})')
        for action, qualifier in given:
            if qualifier not in QUALIFIERS:
                raise PolicyError(f'{where}: <{child.tag} {action}={qualifier!r}>: '
                                  'not ALLOW or DENY')
        for name_element in child:
            if name_element.tag != item:
                raise PolicyError(f'{where}: <{child.tag}> holds <{_tag(name_element)}>, '
                                  f'expected <{item}>')
            name = (name_element.text or '').strip()
            if not name:
                raise PolicyError(f'{where}: empty <{item}>')
            try:
                resolve(name, ns, node)
            except PolicyError as exc:
                raise PolicyError(f'{where}: {exc}') from None
            entries.extend(Entry(child.tag[:-1], a, q, name) for a, q in given)
    return Profile(ns, node, tuple(entries))


def _only(element: ET.Element, allowed: set[str], where: str) -> None:
    for child in element:
        if child.tag.startswith(XINCLUDE):
            raise PolicyError(f'{where}: xi:include is not supported; '
                              'write the policy out in one file')
        if child.tag not in allowed:
            raise PolicyError(f'{where}: unexpected <{_tag(child)}>')


def _tag(element: ET.Element) -> str:
    return 'xi:include' if element.tag.startswith(XINCLUDE) else str(element.tag)


def enclave_profiles(policy: Policy, enclave: str) -> tuple[Profile, ...]:
    """The profiles of `enclave`; PolicyError (usage) naming the known ones if it has none."""
    if enclave not in policy:
        raise PolicyError(f'enclave {enclave!r} is not in the policy '
                          f'(it has {", ".join(policy)})', 2)
    return policy[enclave]


# --- DDS names and rules -------------------------------------------------------------------------

@dataclass(frozen=True)
class Rule:
    """One permission: `qualifier` (ALLOW, DENY) to `action` (publish, subscribe) the DDS topic."""
    qualifier: str
    action: str
    topic: str


def dds_rules(entry: Entry, full_name: str) -> list[Rule]:
    """What one resolved policy entry grants on DDS: a topic is `rt<name>`; serving a service
    reads its `rq<name>Request` and writes its `rr<name>Reply`, calling it the other way round."""
    q = entry.qualifier
    if entry.kind == 'topic':
        return [Rule(q, entry.action, 'rt' + full_name)]
    request, reply = f'rq{full_name}Request', f'rr{full_name}Reply'
    if entry.action == 'reply':
        return [Rule(q, 'subscribe', request), Rule(q, 'publish', reply)]
    return [Rule(q, 'publish', request), Rule(q, 'subscribe', reply)]


def grant_rules(profiles: Iterable[Profile], namespace: str = '/') -> list[Rule]:
    """The DDS rules of an enclave's profiles under `namespace`, each once, in policy order."""
    check_namespace(namespace)
    rules: dict[Rule, None] = {}
    for profile in profiles:
        ns = push_namespace(namespace, profile.ns)
        for entry in profile.entries:
            for rule in dds_rules(entry, resolve(entry.name, ns, profile.node)):
                rules.setdefault(rule, None)
    return list(rules)


def default_validity(now: datetime | None = None, days: int = 3650) -> tuple[datetime, datetime]:
    """From a day ago (clocks of a machine network differ) to `days` from now, in UTC."""
    now = now or datetime.now(UTC)
    return now - timedelta(days=1), now + timedelta(days=days)


def _utc(t: datetime) -> datetime:
    """`t` in UTC; a time without a zone is taken as UTC."""
    return t.replace(tzinfo=UTC) if t.tzinfo is None else t.astimezone(UTC)


def _utc_text(t: datetime) -> str:
    return _utc(t).strftime(TIME_FORMAT)


def check_domain(domain: int) -> int:
    """`domain` if it is a ROS_DOMAIN_ID Fast DDS accepts (0..232), else PolicyError (usage)."""
    if not 0 <= domain <= MAX_DOMAIN:
        raise PolicyError(f'domain: {domain} is not a ROS domain id (0..{MAX_DOMAIN})', 2)
    return domain


def permissions_document(policy: Policy, enclave: str, namespace: str = '/', domain: int = 0,
                         not_before: datetime | None = None,
                         not_after: datetime | None = None) -> ET.Element:
    """The DDS permissions of one enclave: one grant for the subject `CN=<enclave>` (the enclave
    certificate's subject): its DENY rules, then its ALLOW rules, then the graph topic, else
    DENY."""
    profiles = enclave_profiles(policy, enclave)
    check_domain(domain)
    rules = grant_rules(profiles, namespace)
    before, after = default_validity()
    not_before = _utc(not_before) if not_before is not None else before
    not_after = _utc(not_after) if not_after is not None else after
    if not_after <= not_before:
        raise PolicyError(f'validity: not_after {_utc_text(not_after)} is not after not_before '
                          f'{_utc_text(not_before)}', 2)
    root = ET.Element('dds', {f'{{{XSI}}}noNamespaceSchemaLocation': PERMISSIONS_XSD})
    grant = ET.SubElement(ET.SubElement(root, 'permissions'), 'grant', name=enclave)
    ET.SubElement(grant, 'subject_name').text = f'CN={enclave}'
    validity = ET.SubElement(grant, 'validity')
    ET.SubElement(validity, 'not_before').text = _utc_text(not_before)
    ET.SubElement(validity, 'not_after').text = _utc_text(not_after)
    for qualifier in ('DENY', 'ALLOW'):
        chosen = [r for r in rules if r.qualifier == qualifier]
        if chosen:
            topics = {a: sorted(r.topic for r in chosen if r.action == a) for a in ACTIONS}
            _rule_element(grant, qualifier, domain, topics)
    _rule_element(grant, 'ALLOW', domain, {a: [DISCOVERY_TOPIC] for a in ACTIONS})
    ET.SubElement(grant, 'default').text = 'DENY'
    return root


def _rule_element(grant: ET.Element, qualifier: str, domain: int,
                  topics: dict[str, list[str]]) -> None:
    rule = ET.SubElement(grant, 'allow_rule' if qualifier == 'ALLOW' else 'deny_rule')
    ET.SubElement(ET.SubElement(rule, 'domains'), 'id').text = str(domain)
    for action in ACTIONS:
        if topics[action]:
            names = ET.SubElement(ET.SubElement(rule, action), 'topics')
            for topic in topics[action]:
                ET.SubElement(names, 'topic').text = topic


def to_bytes(root: ET.Element) -> bytes:
    """An XML document as the keystore holds it: UTF-8, declared, indented, newline-terminated."""
    tree = ET.ElementTree(root)
    ET.indent(tree, space='  ')
    text = ET.tostring(root, encoding='unicode')
    return f'<?xml version="1.0" encoding="UTF-8"?>\n{text}\n'.encode()


def permissions_xml(policy: Policy, enclave: str, namespace: str = '/', domain: int = 0,
                    not_before: datetime | None = None,
                    not_after: datetime | None = None) -> bytes:
    """`permissions_document` as the bytes of an enclave's permissions.xml."""
    return to_bytes(permissions_document(policy, enclave, namespace, domain, not_before,
                                         not_after))


def governance_xml(domain: int = 0, template: str | os.PathLike[str] | None = None) -> bytes:
    """The package's governance document (security/governance.xml) for `domain`."""
    check_domain(domain)
    path = Path(template) if template is not None else security_dir() / 'governance.xml'
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise PolicyError(f'{path}: cannot read the governance template: {exc}') from None
    rules = root.findall('domain_access_rules/domain_rule')
    if root.tag != 'dds' or not rules:
        raise PolicyError(f'{path}: no <dds><domain_access_rules><domain_rule> '
                          'in the governance template')
    for rule in rules:
        domains = rule.find('domains')
        if domains is None:
            raise PolicyError(f'{path}: a <domain_rule> has no <domains>')
        domains.clear()
        ET.SubElement(domains, 'id').text = str(domain)
    return to_bytes(root)


# --- checking endpoints against a permissions document -------------------------------------------

@dataclass(frozen=True)
class Endpoint:
    """A publisher, subscription, service (server) or client of a node, by its full ROS name."""
    kind: str
    name: str

    def needs(self) -> list[tuple[str, str]]:
        """The (action, DDS topic) pairs its DDS writers and readers need allowed."""
        if self.kind == 'publisher':
            return [('publish', 'rt' + self.name)]
        if self.kind == 'subscription':
            return [('subscribe', 'rt' + self.name)]
        request, reply = f'rq{self.name}Request', f'rr{self.name}Reply'
        if self.kind == 'service':
            return [('subscribe', request), ('publish', reply)]
        if self.kind == 'client':
            return [('publish', request), ('subscribe', reply)]
        raise ValueError(f'endpoint kind {self.kind!r} is not one of {", ".join(ENDPOINT_KINDS)}')


@dataclass(frozen=True)
class GrantRule:
    """An allow_rule or deny_rule of a grant: its domains and, per action, its topic patterns."""
    qualifier: str
    domains: tuple[tuple[int, int], ...]
    topics: dict[str, tuple[str, ...]]

    def covers(self, domain: int) -> bool:
        return any(lo <= domain <= hi for lo, hi in self.domains)


@dataclass(frozen=True)
class Grant:
    """One grant of a permissions document, as the access-control plugin evaluates it."""
    name: str
    subject: str
    rules: tuple[GrantRule, ...]
    default: str

    def decide(self, domain: int, action: str, topic: str) -> str:
        """ALLOW or DENY: the first rule (in document order) on `domain` whose `action` topic
        patterns match `topic` (fnmatch, as DDS-Security's topic expressions), else the default."""
        for rule in self.rules:
            if rule.covers(domain) and any(fnmatch.fnmatchcase(topic, p)
                                           for p in rule.topics[action]):
                return rule.qualifier
        return self.default

    def allowed(self, domain: int) -> list[tuple[str, str]]:
        """The (action, topic pattern) pairs that ALLOW rules on `domain` name and that no earlier
        DENY rule overrides."""
        out = []
        for rule in self.rules:
            if rule.qualifier == 'ALLOW' and rule.covers(domain):
                out += [(a, p) for a in ACTIONS for p in rule.topics[a]
                    if self.decide(domain, a, p) == 'ALLOW']
        return out


def read_grant(document: bytes | str | os.PathLike[str], enclave: str) -> Grant:
    """The grant for subject `CN=<enclave>` of a permissions document (bytes or a file)."""
    try:
        if isinstance(document, bytes):
            root = ET.fromstring(document)
        else:
            root = ET.parse(document).getroot()
    except (OSError, ET.ParseError) as exc:
        raise PolicyError(f'permissions: cannot read: {exc}') from None
    for grant in root.iterfind('permissions/grant'):
        subject = (grant.findtext('subject_name') or '').strip()
        if subject != f'CN={enclave}':
            continue
        rules = [GrantRule('ALLOW' if e.tag == 'allow_rule' else 'DENY',
                           _domains(e.find('domains')),
                           {a: tuple((t.text or '').strip()
                                     for t in e.iterfind(f'{a}/topics/topic'))
                            for a in ACTIONS})
                 for e in grant if e.tag in ('allow_rule', 'deny_rule')]
        default = (grant.findtext('default') or 'DENY').strip()
        return Grant(grant.get('name', ''), subject, tuple(rules), default)
    raise PolicyError(f'permissions: no grant for subject CN={enclave}')


def _domains(element: ET.Element | None) -> tuple[tuple[int, int], ...]:
    if element is None:
        return ()
    out = []
    for child in element:
        if child.tag == 'id':
            out.append((int(child.text or ''), int(child.text or '')))
        elif child.tag == 'id_range':
            lo, hi = child.findtext('min'), child.findtext('max')
            out.append((int(lo) if lo else 0, int(hi) if hi else MAX_DOMAIN))
    return tuple(out)


def violations(grant: Grant, domain: int, endpoints: Iterable[Endpoint]) -> list[str]:
    """One line per endpoint whose DDS reader or writer the grant would refuse on `domain`."""
    out = []
    for endpoint in endpoints:
        for action, topic in endpoint.needs():
            if grant.decide(domain, action, topic) != 'ALLOW':
                out.append(f'{grant.name}: {endpoint.kind} {endpoint.name} needs '
                           f'{action} {topic}: denied')
    return sorted(set(out))


def unused(grant: Grant, domain: int, endpoints: Iterable[Endpoint]) -> list[str]:
    """The allowed (action, topic pattern) pairs of the grant that none of `endpoints` needs,
    as `action topic` lines (the rmw's graph topic, which the graph API never lists, excepted)."""
    needed = [need for e in endpoints for need in e.needs()]
    out = []
    for action, pattern in grant.allowed(domain):
        if pattern == DISCOVERY_TOPIC:
            continue
        if not any(a == action and fnmatch.fnmatchcase(t, pattern) for a, t in needed):
            out.append(f'{action} {pattern}')
    return sorted(set(out))


# --- command line --------------------------------------------------------------------------------

EXAMPLE = """examples:
  python -m excavator_payload.security enclaves
  python -m excavator_payload.security permissions /excavator_payload/payload_pipeline \\
      --namespace /site1 --domain 7 -o permissions.xml
  python -m excavator_payload.security governance --domain 7 -o governance.xml
tools/make_keystore runs these and signs their output.
"""


class _Parser(argparse.ArgumentParser):
    """argparse that reports usage mistakes in one line and exits 2."""

    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f'{self.prog}: error: {message}\n')
        raise SystemExit(2)


def _time(text: str) -> datetime:
    try:
        t = datetime.fromisoformat(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f'{text!r} is not an ISO time like 2030-01-31T12:00:00') from None
    return t if t.tzinfo is not None else t.replace(tzinfo=UTC)


def _env_domain() -> int:
    text = os.environ.get('ROS_DOMAIN_ID', '').strip()
    if not text:
        return 0
    if not text.isdigit():
        raise PolicyError(f'ROS_DOMAIN_ID: {text!r} is not a number', 2)
    return int(text)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog='python -m excavator_payload.security',
                     description='DDS-Security documents of excavator_payload from its policy '
                     "(security/policy.xml): the enclaves, an enclave's permissions, the "
                     'governance.',
                     epilog=EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest='command', metavar='COMMAND', parser_class=_Parser)
    sub.required = True
    policy_help = "policy file (default: the package's security/policy.xml)"
    domain_help = 'ROS_DOMAIN_ID the documents are for (default: $ROS_DOMAIN_ID, else 0)'
    p = sub.add_parser('enclaves', help="list the policy's enclaves, one a line")
    p.add_argument('--policy', metavar='FILE', help=policy_help)
    p = sub.add_parser('permissions', help="write one enclave's permissions.xml")
    p.add_argument('enclave', metavar='ENCLAVE',
                   help='enclave path, e.g. /excavator_payload/payload_pipeline')
    p.add_argument('--policy', metavar='FILE', help=policy_help)
    p.add_argument('--namespace', default='/', metavar='NS',
                   help='ROS namespace the suite runs under (default /): relative and private '
                   'names move under it')
    p.add_argument('--domain', type=int, metavar='N', help=domain_help)
    p.add_argument('--not-before', type=_time, metavar='TIME',
                   help='start of validity, ISO, UTC unless a zone is given (default: a day ago)')
    p.add_argument('--not-after', type=_time, metavar='TIME',
                   help='end of validity (default: 3650 days from now); give the enclave '
                   "certificate's")
    p.add_argument('-o', '--output', metavar='FILE', help='write here instead of stdout')
    p = sub.add_parser('governance', help='write the governance.xml for a domain')
    p.add_argument('--domain', type=int, metavar='N', help=domain_help)
    p.add_argument('--template', metavar='FILE',
                   help="governance template (default: the package's security/governance.xml)")
    p.add_argument('-o', '--output', metavar='FILE', help='write here instead of stdout')
    return parser


def _write(data: bytes, output: str | None) -> None:
    if output is None:
        sys.stdout.buffer.write(data)
        return
    try:
        Path(output).write_bytes(data)
    except OSError as exc:
        raise PolicyError(f'{output}: cannot write: {exc.strerror or exc}') from None


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command == 'enclaves':
            sys.stdout.write(''.join(f'{e}\n' for e in load_policy(args.policy)))
            return 0
        domain = args.domain if args.domain is not None else _env_domain()
        if args.command == 'governance':
            _write(governance_xml(domain, args.template), args.output)
            return 0
        check_namespace(args.namespace)
        _write(permissions_xml(load_policy(args.policy), args.enclave, args.namespace, domain,
                               args.not_before, args.not_after), args.output)
        return 0
    except UserError as exc:
        sys.stderr.write(f'{build_parser().prog} {args.command}: error: {exc}\n')
        return exc.exit_code


if __name__ == '__main__':
    raise SystemExit(main())
