"""Fault injection: bad input, dead and frozen sensors, clock jumps, floods, bad files, a node killed.

Against the running nodes over DDS (the installed executables as child processes on a private
ROS_DOMAIN_ID, use_sim_time) and against the offline commands. This process plays the sensor
topics itself, built from the shipped cycles bag (`bags.read_bag`), with faults injected into
that stream, publishing /clock before every pressure message as `replay` does, at RATE x the
recorded pace, and listens to /excavator/payload/mass, /lift, /truck_total, /diagnostics and the
joint torques (whose stamps tell which sample the pipeline has reached).

Run A (`payload_pipeline`): three passes of the bag (0-88 s, 0-50 s, then the second pass
again from its start: a bag played in a loop) with a message fault in each slot of the
schedule `FAULTS` (times in s from the start of the pass). Asserted per fault: the node stays
up; the bad messages are counted per reason; /diagnostics goes WARN or ERROR naming the reason;
no mass is published for samples inside the fault (after its detection delay); the mass is back
within 1 s of good input returning; a lift in progress when the fault starts is taken by the
lift rule: published once flagged partial, or dropped and reported (key/value and a log line), and
what the bucket carries after the fault is never weighed as a lift. Run B (the
three nodes): torque_computation killed mid-lift and restarted. Run C: a pipeline on a machine
in bar fed a bag in Pa (all absurd), then a bar bag (sqlite3, with extra topics) by `BagReplay`.
The file faults (the offline commands and the node start-up on damaged, foreign, mis-scaled bags and
bad machine or parameter files) are test_faults_cli.py; the checks themselves, in process,
test_faults_units.py.

Times: "sample time" is the bags' log time (the nodes' sim time); the recovery bound of 1 s is
checked in sample time, except after an overload and a restarted node, where what the nodes must
work off first is wall-clock bound (checked in wall time).
"""
from __future__ import annotations

import math
import struct
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import psutil
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64, Float64MultiArray

from excavator_payload import bags
from excavator_payload.bags import Topics
from excavator_payload.derivatives import SavitzkyGolay
from excavator_payload.live.processes import NodeProcesses, private_domain
from excavator_payload.live.session import Session
from excavator_payload.nodes.diagnostics import key_values, level_name
from excavator_payload.nodes.qos import CLOCK_QOS, DIAGNOSTICS_QOS, LIFT_QOS, SENSOR_QOS, TOTAL_QOS, qos
from excavator_payload.nodes.sensor_ingest import TICK_S
from excavator_payload.live.replay import BagReplay, wait_for_subscribers
from excavator_payload_msgs.msg import Lift as LiftReport
from excavator_payload.samples import IMU_NAMES
from fault_files import EXCERPT_S, T0

REPO = Path(__file__).resolve().parents[1]
MACHINE = REPO / 'config' / 'machine.yaml'
RATE = 4.0
LAG_S = SavitzkyGolay().lag_s
TOPICS = Topics()
PRESSURES = TOPICS.pressures
IMU_TOPIC = {n: TOPICS.imu(n) for n in IMU_NAMES}
DROPPED_LOG = 'lift in progress dropped, not weighed'
RECOVERY_S = 1.0
MARGIN_S = 0.1
"""Slack for the sample a mass belongs to (estimated from the joint-torque stamps seen with it)."""
PLAUSIBLE_KG = 6000.0
CLOCK_CDR = struct.Struct('<4siI')
"""rosgraph_msgs/Clock serialized: CDR little-endian header, sec, nanosec."""

pytestmark = [pytest.mark.dds, pytest.mark.slow]


# --- the stream: the cycles bag as messages, faults injected ------------------------------------

@dataclass
class Ev:
    """One message to publish: receive time t [ns] (/clock before a pressure), topic, CDR bytes."""

    t: int
    topic: str
    raw: bytes
    wall: float = 0.0


@dataclass
class _Imu:
    t: np.ndarray
    stamp: np.ndarray
    quat: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    keep: np.ndarray
    raw: dict = field(default_factory=dict)


class Pass:
    """One pass of a bag as editable arrays, times moved by `offset_s` (bag-relative r = log time - T0)."""

    def __init__(self, data: bags.BagData, offset_s: float = 0.0, end_s: float | None = None) -> None:
        self.offset_s = offset_s
        off = int(round(offset_s * 1e9))
        self.imus: dict[str, _Imu] = {}
        for name, s in data.imus.items():
            self.imus[name] = _Imu(bags.s_to_ns(s.t_log) + off, s.t_stamp + offset_s, s.quat.copy(), s.gyro.copy(),
                                   s.accel.copy(), np.ones(len(s), dtype=bool))
        p = data.pressures
        self.p_t = bags.s_to_ns(p.t_log) + off
        self.p_data = p.data.copy()
        self.p_keep = np.ones(len(p), dtype=bool)
        self.p_raw: dict[int, bytes] = {}
        self.extra: list[Ev] = []
        if end_s is not None:
            self.drop(None, end_s, 1e9)

    def rel(self, t_ns: np.ndarray) -> np.ndarray:
        return t_ns * 1e-9 - T0 - self.offset_s

    def abs_s(self, r: float) -> float:
        return T0 + self.offset_s + r

    def imu_idx(self, name: str, a: float, b: float) -> np.ndarray:
        r = self.rel(self.imus[name].t)
        return np.flatnonzero((r >= a) & (r < b))

    def p_idx(self, a: float, b: float) -> np.ndarray:
        r = self.rel(self.p_t)
        return np.flatnonzero((r >= a) & (r < b))

    def drop(self, which: str | None, a: float, b: float) -> None:
        """Silence: an IMU, 'pressures', or everything (None) sends nothing in [a, b)."""
        for name in IMU_NAMES:
            if which in (None, name):
                self.imus[name].keep[self.imu_idx(name, a, b)] = False
        if which in (None, 'pressures'):
            self.p_keep[self.p_idx(a, b)] = False

    def pressure_raw(self, k: int, values) -> None:
        self.p_raw[k] = bags.encode_pressures(np.asarray(values, dtype=float).reshape(1, -1))[0]

    def flood(self, a: float, b: float, factor: int) -> None:
        """Every stream at `factor` x its rate in [a, b): messages interpolated between the recorded ones."""
        f = (np.arange(1, factor) / factor)[None, :]
        for name, s in self.imus.items():
            k = self.imu_idx(name, a, b)
            k = k[k + 1 < len(s.t)]
            lerp = lambda v: (v[k][:, None] + (v[k + 1] - v[k])[:, None] * f[..., None]).reshape(-1, v.shape[1])
            t = (s.t[k][:, None] + ((s.t[k + 1] - s.t[k])[:, None] * f).astype(np.int64)).reshape(-1)
            stamp = (s.stamp[k][:, None] + (s.stamp[k + 1] - s.stamp[k])[:, None] * f).reshape(-1)
            quat = lerp(s.quat)
            quat /= np.linalg.norm(quat, axis=1, keepdims=True)
            raws = bags.encode_imus(stamp, quat, lerp(s.gyro), lerp(s.accel), f'imu_{name}')
            self.extra += [Ev(int(ti), IMU_TOPIC[name], r) for ti, r in zip(t, raws)]
        k = self.p_idx(a, b)
        k = k[k + 1 < len(self.p_t)]
        t = (self.p_t[k][:, None] + ((self.p_t[k + 1] - self.p_t[k])[:, None] * f).astype(np.int64)).reshape(-1)
        data = (self.p_data[k][:, None] + (self.p_data[k + 1] - self.p_data[k])[:, None] * f[..., None]).reshape(-1, 6)
        self.extra += [Ev(int(ti), PRESSURES, r) for ti, r in zip(t, bags.encode_pressures(data))]

    def events(self) -> list[Ev]:
        out: list[tuple[int, int, Ev]] = []
        for name, s in self.imus.items():
            raws = bags.encode_imus(s.stamp, s.quat, s.gyro, s.accel, f'imu_{name}')
            for k in np.flatnonzero(s.keep):
                out.append((int(s.t[k]), 0, Ev(int(s.t[k]), IMU_TOPIC[name], s.raw.get(k, raws[k]))))
        raws = bags.encode_pressures(self.p_data)
        for k in np.flatnonzero(self.p_keep):
            out.append((int(self.p_t[k]), 1, Ev(int(self.p_t[k]), PRESSURES, self.p_raw.get(k, raws[k]))))
        out += [(e.t, 0 if e.topic != PRESSURES else 1, e) for e in self.extra]
        out.sort(key=lambda x: (x[0], x[1]))
        return [e for _, _, e in out]


def duplicate(events: list[Ev], a_ns: int, b_ns: int) -> list[Ev]:
    """Every message in [a, b) sent twice in a row."""
    out = []
    for e in events:
        out.append(e)
        if a_ns <= e.t < b_ns:
            out.append(Ev(e.t, e.topic, e.raw))
    return out


def swap_pairs(events: list[Ev], a_ns: int, b_ns: int, topic: str) -> int:
    """Messages of `topic` in [a, b) sent pairwise newer first; how many arrive late."""
    idx = [k for k, e in enumerate(events) if e.topic == topic and a_ns <= e.t < b_ns]
    for i, j in zip(idx[0::2], idx[1::2]):
        events[i], events[j] = events[j], events[i]
    return len(idx) // 2


def pace(events: list[Ev], rate: float, bursts: list[tuple[int, int, float]] = (),
         slow: list[tuple[int, int, float]] = ()) -> None:
    """Wall times at rate x the recorded pace (a jump back in time costs none); events [i, j) of a burst
    are held and go out together every burst_s of bag time; of a `slow` window at 1/factor that pace
    (factor 0: as fast as they can go)."""
    factor = np.ones(len(events))
    for i, j, f in slow:
        factor[i:j] = f
    wall = 0.0
    for k, e in enumerate(events):
        if k:
            wall += max(e.t - events[k - 1].t, 0) * 1e-9 / rate * factor[k]
        e.wall = wall
    for i, j, burst in bursts:
        base, t0 = events[i].wall, events[i].t
        for e in events[i:j]:
            e.wall = base + math.ceil((e.t - t0) * 1e-9 / burst) * burst / rate


# --- this process's side of DDS: publishers, and what the nodes publish -----------------------

@dataclass
class Got:
    """A received message: its source timestamp src [ns] and value; `Recorded.of` adds seq (the index of
    the last event this process had sent when the node published it), p (the stamp [s] of the latest
    joint torques published before it: the sample the pipeline had reached) and the epoch (backward steps
    of those stamps so far)."""

    seq: int
    src: int
    value: object
    p: float = float('nan')
    epoch: int = 0


class Harness(Session):
    """Publishes the sensor topics and /clock; keeps what the nodes publish, with its DDS source stamps."""

    def __init__(self, domain: int) -> None:
        super().__init__(domain, 'fault_injector')
        self.pubs = {t: self.node.create_publisher(Imu, t, SENSOR_QOS) for t in IMU_TOPIC.values()}
        self.pubs[PRESSURES] = self.node.create_publisher(Float64MultiArray, PRESSURES, SENSOR_QOS)
        self.clock = self.node.create_publisher(ClockMsg, '/clock', CLOCK_QOS)
        self.seq = -1
        self.stalls = 0
        self.torques: list[tuple[int, float]] = []
        self.masses: list[Got] = []
        self.lifts: list[Got] = []
        self.reports: list[Got] = []
        self.totals: list[Got] = []
        self.diagnostics: list[Got] = []
        n = self.node
        deep = qos(5000, reliable=True)
        n.create_subscription(Float64, '/excavator/payload/mass', lambda m, i: self._got(self.masses, m.data, i),
                              deep)  # MASS_QOS, deeper: after a backlog the estimator publishes a burst
        n.create_subscription(Float64, '/excavator/payload/lift', lambda m, i: self._got(self.lifts, m.data, i),
                              LIFT_QOS)
        n.create_subscription(LiftReport, '/excavator/payload/lift_report',
                              lambda m, i: self._got(self.reports, (m.mass_kg, m.partial, m.sigma_kg), i),
                              LIFT_QOS)
        n.create_subscription(Float64, '/excavator/payload/truck_total',
                              lambda m, i: self._got(self.totals, m.data, i), TOTAL_QOS)
        n.create_subscription(DiagnosticArray, '/diagnostics',
                              lambda m, i: [self._got(self.diagnostics, s, i) for s in m.status], DIAGNOSTICS_QOS)
        n.create_subscription(JointState, '/excavator/payload/joint_torques', self._torque,
                              qos(5000, reliable=False), raw=True)
        self.start()

    def _got(self, where: list, value: object, info) -> None:
        where.append(Got(self.seq, int(info['source_timestamp']), value))

    def _torque(self, raw: bytes, info) -> None:
        sec, nsec = struct.unpack_from('<iI', raw, 4)
        self.torques.append((int(info['source_timestamp']), sec + nsec * 1e-9))

    def wait_for_nodes(self, timeout: float = 45.0, alive: Callable[[], bool] = lambda: True) -> None:
        if not wait_for_subscribers([*self.pubs.values(), self.clock], timeout, alive, settle_s=0.5):
            raise AssertionError('the nodes did not come up')

    def play(self, events: list[Ev], hooks: dict[int, Callable[[], None]] | None = None) -> None:
        """Publish the events at their wall times; hooks[k]() runs just before event k."""
        hooks = hooks or {}
        self.sent_ns = np.zeros(len(events), dtype=np.int64)
        wall0 = time.monotonic()
        last_clock = None
        for k, e in enumerate(events):
            if k in hooks:
                hooks[k]()
                wall0 = time.monotonic() - e.wall
            ahead = wall0 + e.wall - time.monotonic()
            if ahead > 0:
                time.sleep(ahead)
            elif ahead < -0.05:
                wall0 -= ahead  # fell behind (a busy machine): go on at the pace, do not rush to catch up
                self.stalls += 1
            if e.topic == PRESSURES or last_clock is None or e.t - last_clock >= 50_000_000:
                self.clock.publish(CLOCK_CDR.pack(b'\x00\x01\x00\x00', *divmod(e.t, 1_000_000_000)))
                last_clock = e.t
            self.pubs[e.topic].publish(e.raw)
            self.sent_ns[k] = time.time_ns()
            self.seq = k

    def settle(self, quiet_s: float = 2.0, timeout: float = 30.0) -> None:
        """Until no joint torques arrive for quiet_s."""
        end = time.monotonic() + timeout
        last, since = len(self.torques), time.monotonic()
        while time.monotonic() < end:
            time.sleep(0.1)
            if len(self.torques) != last:
                last, since = len(self.torques), time.monotonic()
            elif time.monotonic() - since > quiet_s:
                return



# --- the fault schedule of run A ---------------------------------------------------------------

@dataclass
class Fault:
    """A fault in pass `pass_` over [a, b) s (bag-relative). detect_s: how long after `a` its samples are
    known bad; `node` says so on /diagnostics with `reason` in the message; hits: (pass, index within it) of
    the lift in progress when it starts; bad: messages it makes the ingest skip, per reason (exact, or at least for the reasons in `at_least`)."""

    name: str
    pass_: int
    a: float
    b: float
    node: str
    reason: str
    detect_s: float = 0.06
    hits: tuple[int, int] | None = None
    masses_continue: bool = False
    recovery: bool = True
    bad: dict[str, int] = field(default_factory=dict)
    at_least: tuple[str, ...] = ()
    seq_a: int = 0
    seq_b: int = 0
    abs_a: float = 0.0
    abs_b: float = 0.0


NAN_FIELDS = [('quat', i) for i in range(4)] + [('gyro', i) for i in range(3)] + [('accel', i) for i in range(3)]


def _nan_inf_imus(p: Pass, f: Fault) -> None:
    """Every field of every IMU message in turn: NaN, inf, -inf."""
    for name in IMU_NAMES:
        s = p.imus[name]
        k = p.imu_idx(name, f.a, f.b)
        for j, i in enumerate(k):
            what, col = NAN_FIELDS[j % len(NAN_FIELDS)]
            getattr(s, what)[i, col] = (np.nan, np.inf, -np.inf)[j % 3]
        f.bad[f'{name}.nonfinite'] = len(k)


def _nan_inf_pressures(p: Pass, f: Fault) -> None:
    k = p.p_idx(f.a, f.b)
    for j, i in enumerate(k):
        p.p_data[i, j % 6] = (np.nan, np.inf, -np.inf)[j % 3]
    f.bad['pressures.nonfinite'] = len(k)


def _zero_quaternion(p: Pass, f: Fault) -> None:
    k = p.imu_idx('boom', f.a, f.b)
    p.imus['boom'].quat[k] = 0.0
    f.bad['boom.zero_quaternion'] = len(k)


def _non_unit_quaternion(p: Pass, f: Fault) -> None:
    k = p.imu_idx('stick', f.a, f.b)
    p.imus['stick'].quat[k] *= 1.5
    f.bad['stick.non_unit_quaternion'] = len(k)


def _wrong_length(p: Pass, f: Fault) -> None:
    k = p.p_idx(f.a, f.b)
    for j, i in enumerate(k):
        p.pressure_raw(i, np.resize(p.p_data[i], (0, 5, 7, 12)[j % 4]))
    f.bad['pressures.length'] = len(k)


def _negative(p: Pass, f: Fault) -> None:
    k = p.p_idx(f.a, f.b)
    p.p_data[k, np.arange(len(k)) % 6] = -5.0e6
    f.bad['pressures.negative'] = len(k)


def _absurd(p: Pass, f: Fault) -> None:
    k = p.p_idx(f.a, f.b)
    p.p_data[k, np.arange(len(k)) % 6] = 80.0e6
    f.bad['pressures.absurd'] = len(k)


def _frozen_imu(p: Pass, f: Fault) -> None:
    """The bucket IMU repeats one message's values (its stamps still advance)."""
    s = p.imus['bucket']
    k = p.imu_idx('bucket', f.a, f.b)
    for arr in (s.quat, s.gyro, s.accel):
        arr[k] = arr[k[0]]
    f.bad['bucket.frozen'] = int(0.9 * (len(k) - 100))
    f.at_least = ('bucket.frozen',)


def _frozen_pressures(p: Pass, f: Fault) -> None:
    k = p.p_idx(f.a, f.b)
    p.p_data[k] = p.p_data[k[0]]
    f.bad['pressures.frozen'] = int(0.9 * (len(k) - 100))
    f.at_least = ('pressures.frozen',)


def _sporadic(p: Pass, f: Fault) -> None:
    """One bad pressure message and one bad boom IMU message every 0.2 s: each skipped, the lift kept."""
    k = p.p_idx(f.a, f.b)[::40]
    for j, i in enumerate(k):
        if j % 2:
            p.pressure_raw(i, p.p_data[i][:5])
        else:
            p.p_data[i, 2] = np.nan
    kb = p.imu_idx('boom', f.a, f.b)[::40]
    p.imus['boom'].gyro[kb, 1] = np.inf
    f.bad.update({'pressures.length': len(k) // 2, 'pressures.nonfinite': len(k) - len(k) // 2,
                  'boom.nonfinite': len(kb)})


FAULTS: list[tuple[Fault, Callable[[Pass, Fault], None] | str]] = [
    (Fault('pressures NaN and inf', 0, 1.0, 1.5, 'sensor_ingest', 'pressures.nonfinite', detect_s=0.0),
     _nan_inf_pressures),
    (Fault('sporadic bad messages in a lift', 0, 9.0, 14.0, 'sensor_ingest', 'pressures.length',
           masses_continue=True, recovery=False), _sporadic),
    (Fault('IMU NaN and inf in every field', 0, 16.0, 16.5, 'sensor_ingest', 'nonfinite'), _nan_inf_imus),
    (Fault('zero quaternion', 0, 18.5, 19.0, 'sensor_ingest', 'boom.zero_quaternion'), _zero_quaternion),
    (Fault('non-unit quaternion', 0, 21.0, 21.5, 'sensor_ingest', 'stick.non_unit_quaternion'),
     _non_unit_quaternion),
    (Fault('frozen IMU in a lift', 0, 30.0, 31.5, 'sensor_ingest', 'bucket.frozen', detect_s=0.56, hits=(0, 1)),
     _frozen_imu),
    (Fault('pressures of the wrong length', 0, 36.5, 37.0, 'sensor_ingest', 'pressures.length', detect_s=0.0),
     _wrong_length),
    (Fault('negative pressures', 0, 39.0, 39.5, 'sensor_ingest', 'pressures.negative', detect_s=0.0), _negative),
    (Fault('absurd pressures > 60 MPa', 0, 41.5, 42.0, 'sensor_ingest', 'pressures.absurd', detect_s=0.0), _absurd),
    (Fault('IMU silent in a lift', 0, 49.5, 52.5, 'sensor_ingest', 'stick', hits=(0, 2)), 'silent stick'),
    (Fault('pressures silent in a lift', 0, 68.0, 76.0, 'sensor_ingest', PRESSURES, detect_s=0.0, hits=(0, 3)),
     'silent pressures'),
    (Fault('10x flood', 0, 79.0, 80.0, 'payload_estimator', 'sample_rate', detect_s=0.08), 'flood'),
    (Fault('duplicated messages', 0, 82.0, 83.0, 'sensor_ingest', 'duplicate', masses_continue=True,
           recovery=False), 'duplicate'),
    (Fault('out-of-order IMU messages', 0, 85.0, 86.5, 'sensor_ingest', 'cabin.out_of_order', masses_continue=True,
           recovery=False), 'out of order'),
    (Fault('bursts', 1, 0.5, 15.5, 'sensor_ingest', '', masses_continue=True, recovery=False), 'bursts'),
    (Fault('frozen pressures', 1, 17.0, 18.5, 'sensor_ingest', 'pressures.frozen', detect_s=0.5),
     _frozen_pressures),
    (Fault('10x flood, as fast as it goes', 1, 21.0, 22.0, 'payload_estimator', 'sample_rate', detect_s=0.08,
           masses_continue=None), 'flood'),
    (Fault('pressures NaN in a lift', 1, 31.0, 31.3, 'sensor_ingest', 'pressures.nonfinite', detect_s=0.0,
           hits=(1, 1)), _nan_inf_pressures),
    (Fault('bag played in a loop: time jumps back in a lift', 2, 0.0, 0.0, 'payload_estimator', 'time jumped back',
           hits=(1, 2)), 'loop'),
]
NAMES = [f.name for f, _ in FAULTS]
FAST_FLOOD = '10x flood, as fast as it goes'
LOOP = NAMES[-1]
PASS_ENDS = (None, 50.0, None)
PASS_OFFSETS = (0.0, 89.0, 89.0)
"""Pass 1 starts 1 s after pass 0 ends (times go on) and stops at 50 s, in a lift; pass 2 replays pass 1's
times from the start: the loop."""


@dataclass
class Recorded:
    """What a Harness received (picklable)."""

    masses: list[Got]
    lifts: list[Got]
    totals: list[Got]
    diagnostics: list[Got]
    stalls: int
    sent_ns: np.ndarray
    torques: list[tuple[int, float]]
    reports: list[Got] = field(default_factory=list)
    """Lift reports: (mass_kg, partial, sigma_kg)."""

    @staticmethod
    def of(h: Harness) -> 'Recorded':
        torques = sorted(h.torques)
        src = np.array([s for s, _ in torques], dtype=np.int64)
        stamp = np.array([t for _, t in torques])
        epoch = np.concatenate([[0], np.cumsum(np.diff(stamp) < -1.0)]) if len(stamp) else np.zeros(0, dtype=int)
        sent = getattr(h, 'sent_ns', np.zeros(0, dtype=np.int64))
        for got in (*h.masses, *h.lifts, *h.totals, *h.diagnostics, *h.reports):
            k = int(np.searchsorted(src, got.src, side='right')) - 1
            if k >= 0:
                got.p, got.epoch = float(stamp[k]), int(epoch[k])
            if len(sent) and sent[-1]:
                got.seq = int(np.searchsorted(sent, got.src, side='right')) - 1
        return Recorded(list(h.masses), list(h.lifts), list(h.totals), list(h.diagnostics), h.stalls, sent,
                        torques, list(h.reports))


@dataclass
class RunA:
    faults: dict[str, Fault]
    h: Recorded
    output: str
    alive: bool
    codes: list
    seconds: float
    rss_mib: list[float]


def _schedule(data: bags.BagData) -> tuple[list[Ev], dict[str, Fault]]:
    passes = [Pass(data, off, end) for off, end in zip(PASS_OFFSETS, PASS_ENDS)]
    faults = {}
    for template, how in FAULTS:
        f = replace(template, bad={})
        faults[f.name] = f
        p = passes[f.pass_]
        if callable(how):
            how(p, f)
        elif how.startswith('silent'):
            p.drop(how.split()[1], f.a, f.b)
        elif how.startswith('flood'):
            p.flood(f.a, f.b, 10)
    segments = []
    for k, p in enumerate(passes):
        ev = p.events()
        for f in faults.values():
            a, b = int(round(p.abs_s(f.a) * 1e9)), int(round(p.abs_s(f.b) * 1e9))
            if f.pass_ == k and f.name == 'duplicated messages':
                ev = duplicate(ev, a, b)
                twice = lambda topic: sum(1 for e in ev if a <= e.t < b and e.topic == topic) // 2  # noqa: E731
                f.bad = {f'{n}.duplicate_stamp': twice(IMU_TOPIC[n]) for n in IMU_NAMES}
                f.bad['pressures.duplicate_time'] = twice(PRESSURES)
                f.at_least = ('pressures.duplicate_time',)  # a /clock lost in the flood makes a pressure one too
            elif f.pass_ == k and f.name == 'out-of-order IMU messages':
                f.bad = {'cabin.out_of_order': swap_pairs(ev, a, b, IMU_TOPIC['cabin'])}
        segments.append(ev)
    events = [e for seg in segments for e in seg]
    starts = np.cumsum([0] + [len(s) for s in segments])
    for f in faults.values():
        p = passes[f.pass_]
        f.abs_a, f.abs_b = p.abs_s(f.a), p.abs_s(f.b)
        lo, hi = starts[f.pass_], starts[f.pass_ + 1]
        ts = np.array([e.t for e in events[lo:hi]])
        f.seq_a = int(lo + np.searchsorted(ts, int(round(f.abs_a * 1e9))))
        f.seq_b = int(lo + np.searchsorted(ts, int(round(f.abs_b * 1e9))))
    bursts, flood, fast = faults['bursts'], faults['10x flood'], faults[FAST_FLOOD]
    pace(events, RATE, [(bursts.seq_a, bursts.seq_b, 0.1)], [(flood.seq_a, flood.seq_b, 10.0),
                                                             (fast.seq_a, fast.seq_b, 0.0)])
    return events, faults


@pytest.fixture(scope='module')
def run_a(params_yaml: Path, cycles_data: bags.BagData) -> RunA:
    events, faults = _schedule(cycles_data)
    domain = private_domain(141)
    h = Harness(domain)
    nodes = NodeProcesses(MACHINE, params_yaml, domain, pipeline=True, sim_time=True)
    try:
        nodes.start()
        h.wait_for_nodes(alive=nodes.alive)
        rss: list[float] = []
        proc = psutil.Process(nodes.pids[0])
        sample = lambda: rss.append(proc.memory_info().rss / 2**20)  # noqa: E731
        started = time.monotonic()
        h.play(events, hooks={faults['pressures NaN and inf'].seq_b: sample, faults[LOOP].seq_a: sample})
        seconds = time.monotonic() - started
        h.settle()
        sample()
        time.sleep(1.2)
        alive, codes, output = nodes.finish()
    finally:
        nodes.close()
        h.close()
    print(f'run A: {len(events)} messages in {seconds:.1f} s, publisher behind {h.stalls} times')
    return RunA(faults, Recorded.of(h), output, alive, codes, seconds, rss)


# --- checks --------------------------------------------------------------------------------------

def _statuses(h: Recorded, node: str) -> list[Got]:
    return [g for g in h.diagnostics if g.value.name == f'excavator_payload/{node}']


def _last_values(h: Recorded, node: str) -> dict[str, str]:
    return key_values(_statuses(h, node)[-1].value)


def _sample_masses(h: Recorded, epoch: int) -> list[tuple[float, float]]:
    """(sample time [s], mass) of the masses received in an epoch; the sample time is estimated as the
    latest joint-torque stamp seen minus the filter lag (never earlier than the true one)."""
    return [(g.p - LAG_S, g.value) for g in h.masses if g.epoch == epoch]


def _epoch(f: Fault) -> int:
    return 1 if f.pass_ == 2 else 0


def _no_mass_inside(h: Recorded, f: Fault, epoch: int) -> list:
    lo, hi = f.abs_a + f.detect_s + MARGIN_S, f.abs_b
    return [(round(s - T0, 3), round(m, 1)) for s, m in _sample_masses(h, epoch) if lo <= s <= hi]


def _recovery_s(h: Recorded, t_back: float, epoch: int) -> float:
    after = [s for s, _ in _sample_masses(h, epoch) if s > t_back]
    assert after, 'no mass after the fault'
    return after[0] - t_back


def _warned(h: Recorded, node: str, seq_a: int, seq_b: int, words: str) -> list[str]:
    """WARN/ERROR messages of `node` received with seq_a <= seq < seq_b that contain `words`."""
    return [g.value.message for g in _statuses(h, node) if seq_a <= g.seq < seq_b and
            level_name(g.value) in ('WARN', 'ERROR') and words in g.value.message]


REPORT_EVENTS = int(1000 * RATE * 1.6)
"""Messages sent in 1.6 s of wall time (a /diagnostics period and some)."""


# --- run A: message faults through payload_pipeline -------------------------------------------

def test_the_pipeline_survives_every_fault(run_a: RunA) -> None:
    assert run_a.alive, run_a.output[-3000:]
    assert run_a.codes == [0], run_a.output[-3000:]
    assert 'Traceback' not in run_a.output
    for node in ('sensor_ingest', 'torque_computation', 'payload_estimator'):
        values = _last_values(run_a.h, node)
        assert values['errors'] == '0', (node, values.get('last_error'))
    masses = np.array([g.value for g in run_a.h.masses])
    sent = run_a.h.sent_ns[run_a.h.sent_ns > 0]
    assert masses.size > 0.4 * (sent[-1] - sent[0]) * 1e-9 / TICK_S  # one per processed block
    assert np.all(np.isfinite(masses)) and np.all(np.abs(masses) < PLAUSIBLE_KG), masses[np.abs(masses) >= 6000]


def test_after_the_faults_memory_stays_flat(run_a: RunA) -> None:
    """payload_pipeline's resident memory at 1.5 s of bag, when the loop pass starts (every fault
    behind it) and at the end: that last pass, a whole clean bag of some 25 000 messages and four
    lifts, adds under 2 MiB, so nothing any fault left behind keeps growing.

    The faults themselves may raise the high-water mark once: a flood fills the 2000-deep DDS
    histories, and glibc keeps what it gave numpy. Fed in-process (no DDS) the same schedule
    leaves Python's traced heap within 2.3 MiB of its start, the test's own recordings included,
    while RSS grows by 8 MiB, so an RSS difference across the faults is no leak measure."""
    print(f'payload_pipeline RSS {", ".join(f"{m:.1f}" for m in run_a.rss_mib)} MiB')
    assert len(run_a.rss_mib) == 3
    assert run_a.rss_mib[2] - run_a.rss_mib[1] < 2.0, run_a.rss_mib


@pytest.mark.parametrize('name', [n for n in NAMES if n != 'bursts'])
def test_diagnostics_name_the_fault(run_a: RunA, name: str) -> None:
    f = run_a.faults[name]
    end = max(f.seq_b, f.seq_a) + REPORT_EVENTS
    assert _warned(run_a.h, f.node, f.seq_a, end, f.reason), (
        name, [(level_name(g.value), g.value.message) for g in _statuses(run_a.h, f.node) if f.seq_a <= g.seq < end])


@pytest.mark.parametrize('name', [f.name for f, _ in FAULTS if f.name not in ('bursts', LOOP) and
                                  not f.name.endswith('silent in a lift') and not f.name.startswith('10x flood')])
def test_bad_messages_are_counted_per_reason(run_a: RunA, name: str) -> None:
    f = run_a.faults[name]
    assert f.bad
    values = _last_values(run_a.h, 'sensor_ingest')
    for reason, n in f.bad.items():
        assert int(values.get(f'bad {reason}', 0)) >= n, (reason, n, values.get(f'bad {reason}'))


def test_every_bad_message_was_counted_once(run_a: RunA) -> None:
    """The ingest's counts per reason are exactly what the faults sent (frozen: from detection on)."""
    expected: dict[str, int] = {}
    for f in run_a.faults.values():
        for reason, n in f.bad.items():
            expected[reason] = expected.get(reason, 0) + n
    values = _last_values(run_a.h, 'sensor_ingest')
    got = {k.removeprefix('bad '): int(v) for k, v in values.items() if k.startswith('bad ')}
    frozen = {r for f in run_a.faults.values() for r in f.at_least}
    for reason in frozen:
        assert got.pop(reason, 0) >= expected.pop(reason)
    jumps = {f'{n}.stamp_jump_back' for n in IMU_NAMES}
    assert {k: v for k, v in got.items() if k in jumps} == {k: 1 for k in jumps}, got
    assert {k: v for k, v in got.items() if k not in jumps} == expected


@pytest.mark.parametrize('name', [f.name for f, _ in FAULTS if f.masses_continue is False and f.b > f.a])
def test_no_mass_from_bad_or_stale_samples(run_a: RunA, name: str) -> None:
    f = run_a.faults[name]
    inside = _no_mass_inside(run_a.h, f, _epoch(f))
    assert not inside, inside[:5]


@pytest.mark.parametrize('name', [f.name for f, _ in FAULTS if f.recovery and f.name != FAST_FLOOD])
def test_the_estimate_is_back_within_a_second(run_a: RunA, name: str) -> None:
    f = run_a.faults[name]
    back = _recovery_s(run_a.h, f.abs_b, _epoch(f))
    print(f'{name}: mass back {back:.2f} s (sample time) after good input')
    assert 0.0 < back <= RECOVERY_S, back


def _bins(h: Recorded, epoch: int, a: float, b: float, width: float = 0.25) -> set[int]:
    """The width-long stretches of [a, b) (sample time) for which some mass arrived."""
    return {int((s - a) // width) for s, _ in _sample_masses(h, epoch) if a <= s < b}


@pytest.mark.parametrize('name', [f.name for f, _ in FAULTS if f.masses_continue])
def test_messages_skipped_alone_do_not_stop_the_estimate(run_a: RunA, name: str) -> None:
    """Masses for every quarter second the clean last pass has them over the same stretch of the bag.
    (Not their count: the mass topic keeps 10 in its history, so a busy listener misses some.)"""
    f = run_a.faults[name]
    got = _bins(run_a.h, _epoch(f), f.abs_a, f.abs_b)
    clean = _bins(run_a.h, 1, T0 + PASS_OFFSETS[2] + f.a, T0 + PASS_OFFSETS[2] + f.b)
    assert len(clean) > 0.5 * 4 * (f.b - f.a)
    assert len(clean - got) <= 0.05 * len(clean), sorted(clean - got)


def test_after_an_overload_the_estimate_is_back_within_a_second_of_wall_time(run_a: RunA) -> None:
    """Flooded faster than it can take, the pipeline drains its 1000-deep input queues first: at RATE x
    replay that is RATE x longer in sample time, so the bound here is on the wall clock."""
    f = run_a.faults[FAST_FLOOD]
    first = next(g for g in run_a.h.masses if g.epoch == 0 and g.p - LAG_S > f.abs_b)
    wall = (first.src - run_a.h.sent_ns[f.seq_b]) * 1e-9
    print(f'{FAST_FLOOD}: mass back {wall:.2f} s of wall time ({first.p - LAG_S - f.abs_b:.2f} s of sample '
          f'time) after the flood')
    assert wall <= RECOVERY_S, wall


def test_masses_through_a_flood_are_the_clean_ones(run_a: RunA) -> None:
    """Flooded as fast as the publisher goes, the pipeline loses messages; what it still publishes
    agrees with the clean pass."""
    f = run_a.faults[FAST_FLOOD]
    clean = dict((round(s - T0 - PASS_OFFSETS[2], 2), m) for s, m in _sample_masses(run_a.h, 1))
    flooded = [(round(s - T0 - PASS_OFFSETS[1], 2), m) for s, m in _sample_masses(run_a.h, 0)
               if f.abs_a <= s < f.abs_b + 1.0]
    diffs = [abs(m - clean[r]) for r, m in flooded if r in clean]
    assert not diffs or max(diffs) < 50.0, max(diffs)


PASS_LIFTS = (4, 3, 4)
"""Lifts of the cycles bag in each pass (the second is cut at 50 s, in its third lift)."""
PARTIAL_RTOL = 0.02
"""A partial lift is published only with a 1σ of at most 1 % of its mass: within 2σ of the clean one."""


def _rule_outcomes(run_a: RunA, offline_lifts: list[float]) -> list[tuple[str, int, float | None]]:
    """Match the Lift reports, in order, to the passes' lifts: per lift (its fault or '', its index in
    its pass, the published mass or None). A lift no fault hit must be published, not partial; one a
    fault hit published partial, or not at all."""
    hit = {f.hits: f.name for f in run_a.faults.values() if f.hits is not None}
    reports = list(run_a.h.reports)
    out = []
    for pass_, n in enumerate(PASS_LIFTS):
        for k in range(n):
            name = hit.get((pass_, k), '')
            mass, partial, _sigma = reports[0].value if reports else (None, False, None)
            if name and not (partial and mass == pytest.approx(offline_lifts[k], rel=PARTIAL_RTOL)):
                out.append((name, k, None))  # dropped (the next report is another lift's)
                continue
            assert reports, (pass_, k, name)
            reports.pop(0)
            assert partial == bool(name), (pass_, k, name, mass, partial)
            out.append((name, k, mass))
    assert not reports, f'published beyond the passes\' lifts: {reports}'
    return out


@pytest.mark.parametrize('name', [f.name for f, _ in FAULTS if f.hits is not None])
def test_a_lift_a_fault_hits_is_published_partial_or_dropped_and_reported(run_a: RunA, name: str,
                                                                           offline_lifts: list[float]) -> None:
    """The lift rule (lifts.LiftDetector.interrupt): weighed from its valid samples before the fault and
    flagged partial, or dropped with a key/value and a log line; its remnant is never weighed."""
    f = run_a.faults[name]
    outcome = next(o for o in _rule_outcomes(run_a, offline_lifts) if o[0] == name)
    dropped = _warned(run_a.h, 'payload_estimator', f.seq_a, max(f.seq_b, f.seq_a) + REPORT_EVENTS,
                      'lift_dropped')
    if outcome[2] is None:
        assert dropped, name
    else:
        assert not dropped, name
        assert outcome[2] == pytest.approx(offline_lifts[outcome[1]], rel=PARTIAL_RTOL), outcome


def test_lifts_hit_by_a_fault_follow_the_rule_the_others_weigh_as_offline(run_a: RunA,
                                                                          offline_lifts: list[float]) -> None:
    """Of the 4 + 3 + 4 lifts of the three passes, the 5 hit by a fault are published partial or dropped
    (a key/value, one log line each), the others weighed as offline: no remnant weighed as a lift."""
    outcomes = _rule_outcomes(run_a, offline_lifts)
    print('lift rule:', outcomes)
    clean = [(k, m) for name, k, m in outcomes if not name]
    np.testing.assert_allclose(clean[0][1], offline_lifts[clean[0][0]], rtol=0.01)  # sporadic bad messages
    np.testing.assert_allclose([m for _, m in clean[1:]], [offline_lifts[k] for k, _ in clean[1:]], rtol=0.005)
    lifts = [g.value for g in run_a.h.lifts]
    assert lifts == [g.value[0] for g in run_a.h.reports]
    values = _last_values(run_a.h, 'payload_estimator')
    dropped = [name for name, _, m in outcomes if name and m is None]
    assert values['lifts_dropped'] == str(len(dropped)), values
    assert values['lifts'] == str(len(lifts))
    assert float(values['truck_total_kg']) == pytest.approx(sum(lifts), abs=0.1)
    assert run_a.h.totals[-1].value == pytest.approx(sum(lifts))
    logged = [line for line in run_a.output.splitlines() if DROPPED_LOG in line]
    assert len(logged) == len(dropped), logged


def test_bursts_change_nothing(run_a: RunA) -> None:
    f = run_a.faults['bursts']
    assert not _warned(run_a.h, 'sensor_ingest', f.seq_a + 5000, f.seq_b, '')


# --- run B: a node killed and restarted mid-stream (the three nodes) ----------------------------

B_RATE = 2.0
B_END_S = 38.0
KILL_AT_S = 10.0
"""In lift 1 (8.35-15.05 s of the bag); the torque node is back well before the dig of cycle 2 (24 s)."""


@dataclass
class RunB:
    h: Recorded
    kill_seq: int
    restart_ns: int
    output: str
    alive: bool
    codes: list


@pytest.fixture(scope='module')
def run_b(params_yaml: Path, cycles_data: bags.BagData, tmp_path_factory: pytest.TempPathFactory) -> RunB:
    p = Pass(cycles_data, 0.0, B_END_S)
    events = p.events()
    pace(events, B_RATE)
    kill_seq = next(k for k, e in enumerate(events) if e.t >= int(p.abs_s(KILL_AT_S) * 1e9))
    domain = private_domain(143)
    logs = tmp_path_factory.mktemp('faults_kill')
    h = Harness(domain)
    nodes = NodeProcesses(MACHINE, params_yaml, domain, pipeline=False, sim_time=True, log_dir=logs)
    restarted: list = []
    torque = nodes.names.index('torque_computation')

    def kill_and_restart() -> None:
        old = nodes.procs[torque]
        old.kill()
        old.wait(5)
        log = open(logs / 'torque_computation.restarted.log', 'w+')  # noqa: SIM115 - closed below
        restarted.append((log, time.time_ns()))
        nodes.procs[torque] = subprocess.Popen(nodes.commands[torque], env=nodes.env, stdout=log,
                                               stderr=subprocess.STDOUT)

    try:
        nodes.start()
        h.wait_for_nodes(alive=nodes.alive)
        h.play(events, hooks={kill_seq: kill_and_restart})
        h.settle()
        time.sleep(1.2)
        alive, codes, output = nodes.finish()
        output += ''.join(open(log.name).read() for log, _ in restarted)
    finally:
        nodes.close()
        h.close()
        for log, _ in restarted:
            log.close()
    return RunB(Recorded.of(h), kill_seq, restarted[0][1], output, alive, codes)


def test_a_killed_node_is_restarted_and_the_others_stay_up(run_b: RunB) -> None:
    assert run_b.alive and run_b.codes == [0, 0, 0], run_b.output[-3000:]
    assert 'Traceback' not in run_b.output


def test_the_lift_in_progress_when_a_node_dies_follows_the_lift_rule(run_b: RunB,
                                                                    offline_lifts: list[float]) -> None:
    """Killed 1.65 s into lift 1: that lift is published partial (weighed from before the gap) or
    dropped and reported, once; lift 2 weighs as offline."""
    reports = [g.value for g in run_b.h.reports]
    assert [g.value for g in run_b.h.lifts] == [r[0] for r in reports]
    assert reports and reports[-1][0] == pytest.approx(offline_lifts[1], rel=0.01) and not reports[-1][1], reports
    values = _last_values(run_b.h, 'payload_estimator')
    back = min(src for src, stamp in run_b.h.torques if stamp > T0 + KILL_AT_S)  # the new node's first
    back_seq = int(np.searchsorted(run_b.h.sent_ns, back))
    dropped = _warned(run_b.h, 'payload_estimator', run_b.kill_seq, back_seq + int(1000 * B_RATE * 1.6),
                      'lift_dropped')
    if len(reports) == 2:
        assert reports[0][1] and reports[0][0] == pytest.approx(offline_lifts[0], rel=PARTIAL_RTOL), reports
        assert values['lifts_dropped'] == '0' and not dropped and DROPPED_LOG not in run_b.output
    else:
        assert len(reports) == 1, reports
        assert values['lifts_dropped'] == '1' and ('gap' in values['fault lift_dropped'] or
                                                 'no input' in values['fault lift_dropped']), values
        assert dropped and run_b.output.count(DROPPED_LOG) == 1


def test_no_mass_while_a_node_is_down_and_back_within_a_second(run_b: RunB) -> None:
    """Nothing is published while torque_computation is down; once it is back the mass follows within 1 s
    of wall time. (Its DDS reader queues the joint states of its own start-up and it works them off at
    once, so the first masses come in a burst covering past samples: the ones older than 0.5 s are not
    published as current.)"""
    killed = T0 + KILL_AT_S
    src, first_torque = min(((src, stamp) for src, stamp in run_b.h.torques if stamp > killed),
                            key=lambda x: x[0])  # the new node's first
    late = [round((g.src - run_b.restart_ns) * 1e-9, 2) for g in run_b.h.masses
            if run_b.restart_ns + 1_000_000_000 < g.src < src]  # 1 s for what it had before the kill
    assert not late, late[:5]
    first = min((g for g in run_b.h.masses if g.src > src), key=lambda g: g.src)
    wall = (first.src - src) * 1e-9
    print(f'torque_computation killed at {KILL_AT_S:g} s of the bag and restarted: its first joint torques '
          f'{(src - run_b.restart_ns) * 1e-9:.1f} s later (wall) at {first_torque - T0:.2f} s of the bag; the mass '
          f'{wall:.3f} s (wall) after them')
    assert 0.0 < wall <= RECOVERY_S, wall



# --- run C: a machine in bar, fed a bag in Pa, then a bag in bar (sqlite3, extra topics) ---------

@dataclass
class RunC:
    h: Recorded
    switch_ns: int
    sent: dict
    pa_pressures: int
    output: str
    alive: bool
    codes: list


@pytest.fixture(scope='module')
def run_c(params_yaml: Path, cycles_data: bags.BagData, fault_files: dict[str, Path]) -> RunC:
    events = Pass(cycles_data, 0.0, EXCERPT_S).events()
    pace(events, RATE)
    domain = private_domain(147)
    h = Harness(domain)
    nodes = NodeProcesses(fault_files['bar machine'], params_yaml, domain, pipeline=True, sim_time=True)
    try:
        nodes.start()
        h.wait_for_nodes(alive=nodes.alive)
        h.play(events)
        time.sleep(1.5)
        switch_ns = time.time_ns()
        replay = BagReplay(h.node, fault_files['bar sqlite3 extra topics'], RATE)
        assert replay.wait_for_subscribers(10.0)
        sent = dict(replay.play())
        h.settle()
        time.sleep(1.2)
        alive, codes, output = nodes.finish()
    finally:
        nodes.close()
        h.close()
    return RunC(Recorded.of(h), switch_ns, sent, sum(1 for e in events if e.topic == PRESSURES), output, alive,
                codes)


def test_a_bag_in_pa_on_a_machine_in_bar_is_absurd_and_weighs_nothing(run_c: RunC) -> None:
    before = [g for g in run_c.h.diagnostics if g.src < run_c.switch_ns]
    ingest = [g for g in before if g.value.name.endswith('/sensor_ingest')]
    assert int(key_values(ingest[-1].value)['bad pressures.absurd']) == run_c.pa_pressures
    assert any(level_name(g.value) == 'WARN' and 'pressures.absurd' in g.value.message for g in ingest)
    assert not [g for g in run_c.h.masses if g.src < run_c.switch_ns]
    assert not [g for g in run_c.h.lifts if g.src < run_c.switch_ns]


def test_a_bar_bag_in_sqlite3_with_extra_topics_weighs_as_the_pa_bag(run_c: RunC, offline_lifts: list[float]) -> None:
    assert run_c.alive and run_c.codes == [0] and 'Traceback' not in run_c.output
    assert '/chatter' not in run_c.sent and run_c.sent[PRESSURES] == run_c.pa_pressures
    lifts = [g.value for g in run_c.h.lifts]
    assert lifts == [pytest.approx(offline_lifts[0], abs=0.05)], (lifts, offline_lifts)
    values = _last_values(run_c.h, 'payload_estimator')
    assert values['lifts_dropped'] == '0' and values['errors'] == '0'
