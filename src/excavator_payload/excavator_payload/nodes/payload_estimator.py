"""`payload_estimator`: the load in the bucket, live; one weight per lift; the truck's total.

Causality: the estimate for a sample uses that sample, the past, and at most
the derivative filter's fixed lag of future samples (`filter.lag_s` of the
model file, half the Savitzky–Golay window: 0.125 s for the default 0.25 s
window); nothing else looks ahead. Every published figure is therefore
`lag_s` (plus processing time) behind the sensors.

Filtered samples are processed `PROCESS_S` (20 ms) of samples at a time: one
numpy pass per few samples instead of one per message (as a node of its own,
the torque messages may come one by one), the newest sample's mass published
after it (see `topics.mass` below); in `payload_pipeline` the ingest's tick
(`sensor_ingest.TICK_S`, 20 ms) hands over a block at once and it is processed
as it comes. The lift detector steps
over whole blocks of `lifts.BLOCK` samples (50 ms). Measured at 1x, the
pipeline's latency pressure → mass: 24 ms mean, 49 ms p99 processing 50 ms at
a time; 10 ms mean, 20 ms p99 at 20 ms (`make bench`). When the input pauses,
the samples held for an unfinished block are processed `FLUSH_S` later, so the
last samples before a pause are weighed and published too.

Per joint-torque message: `conversions.raw_channels_from_joint_rows` rebuilds
the raw channels of `signals.raw_channels`; `derivatives.StreamingSavitzkyGolay`
(the model's filter, the offline taps) smooths and differentiates them, one
output row per input sample, `lag_s` later, invalid near the start and gaps
as offline; `signals.assemble` and `estimation.load_terms` give Δτ and y,
with the held-friction directions (`estimation.motion_directions`) carried
across samples. Published:

- `topics.mass` (Float64, kg): least-squares mass over the last
  `LiftConfig.short_s` of valid samples (τ23 row, `estimation.lsq_mass`), the
  current estimate: once per processed block (20 ms of samples, 50 Hz at 1×),
  that of its newest sample, when it is valid and the bucket not in contact.
  One message per block, not per sample: a publish costs more CPU here than a
  sample's whole weighing (45–95 µs measured), and every mass published still
  includes the newest pressure message;
- `topics.state` (excavator_payload_msgs/PayloadState): that mass, its 1σ,
  whether it is valid and the detector's phase (empty, digging, loaded,
  dumping), at `state_rate_hz` of sample time (a display's rate);
- `topics.lift` (Float64, transient local) and `topics.lift_report`
  (excavator_payload_msgs/Lift, transient local): once per lift, when its
  carry-back tare is weighed after the dump, as `lifts.LiftDetector` weighs it
  over blocks of `lifts.BLOCK` samples: the net mass (and in the report the
  gross, the tare, the 1σ, the lift and truck numbers, the flags);
- `topics.truck_total` (Float64, transient local) and `topics.truck_status`
  (excavator_payload_msgs/TruckStatus, transient local): the sum since the
  last reset, and the truck's number, lifts, 1σ, target, remaining, overload.

`std_srvs/Trigger` `/excavator/payload/reset_truck` starts a new truck (the
total goes to 0.0 and is published). `truck_target_kg` (≥ 0, 0 = none, may
change at run time) gives the remaining loadable mass and an overload WARN
on /diagnostics.

The production log (`production_log`, default
`$ROS_HOME/excavator_payload/production.db`, restart to change; see
`production.ProductionLog`): opened at start with the machine's name and the
sha256 of the model file (the last --params-file setting `payload_model`;
without one, of the model parameters' canonical JSON). The truck in progress
is restored from it: number, lifts (as `lifts.Lift`, the logged 1σ taken as
the random part, flagged `restored`) and target (the log's, unless
`truck_target_kg` was given at start: then that is written). With lifts
restored, a log line and a /diagnostics WARN `restored truck N, k lifts, X kg`
(`Extra.notice`: WARN even with no input yet) until the next lift or reset.
Every lift is written (`add_lift`, on disk on return) before it is published;
one the log holds already (same truck, times, method) is not published again,
a warning names it. `reset_truck` closes the truck in the log (the next
number is the log's), target changes are written. A log that cannot be opened
or written: /diagnostics ERROR naming the file and the reason until restart,
one log line; the node goes on weighing and publishing without it.

Faults (each a WARN on /diagnostics naming it, see `faults.Faults`): a stamp
equal to the previous one is skipped; one going back (a bag looped) restarts
the stream; samples missing in a hole of up to `bridging.BRIDGE_S` between two
valid samples (lost messages) are filled in by interpolation as offline
(`bridging.StreamingBridge`, counted as `samples_bridged`); a longer gap of
more than `GAP_FACTOR` periods restarts the filter and the short window;
samples whose mean interval over the filter window is off the model's rate
by more than `RATE_TOLERANCE` (a flood, a bag played at another rate without
sim time) are invalid, and while valid input keeps that rate the status is
ERROR naming the fix, with one log line; masses of samples over
`MAX_MASS_DELAY_S` behind the newest input (a backlog worked off at once) are
not published. A hole in the input times that the next samples fill (a stall
of the sender: a player or driver that sends in one burst what fell due
meanwhile) is not a gap: `timing.SampleTimes` spreads those samples over it.
A lift in progress when its samples turn invalid (any of these, or invalid
samples from upstream), or whose input stays silent for `LIFT_TIMEOUT_S`, is
taken by the fault rule of `lifts` (`LiftDetector.interrupt`): published once
flagged partial if its valid samples meet the stated uncertainty, else dropped,
not guessed: `lifts_dropped` and
`fault lift_dropped` (the reason) on /diagnostics and a warning in the log;
and no lift is taken up again until the bucket has read empty and digs.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import math
import sqlite3
import sys
import time
from collections import deque
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from excavator_payload import estimation, lifts, signals
from excavator_payload.analytical import analytical_load_terms
from excavator_payload.bridging import StreamingBridge
from excavator_payload.derivatives import GAP_FACTOR, StreamingSavitzkyGolay
from excavator_payload.estimation import LoadTerms
from excavator_payload.lifts import Uncertainty, model_uncertainty
from excavator_payload.model import ROOT as MODEL_ROOT
from excavator_payload.nodes.chain import JointBlock
from excavator_payload.nodes.common import RESET_SERVICE, PayloadNode, run_nodes
from excavator_payload.nodes.conversions import (
    JointRows,
    checked_rows,
    decode_joint_state,
    plain,
    raw_channels_from_joint_rows,
    rows_finite,
)
from excavator_payload.nodes.diagnostics import ERROR, WARN, Extra
from excavator_payload.nodes.faults import Faults
from excavator_payload.nodes.inputs import CLOCK_FIX
from excavator_payload.nodes.params import (
    ANALYTICAL_ROOT,
    StartupError,
    check_method,
    check_number,
    declare_analytical,
    declare_model,
    declare_number,
    declare_string,
    declare_topics,
    given_at_start,
    holds_section,
    parameter_files,
)
from excavator_payload.nodes.qos import LIFT_QOS, MASS_QOS, STREAM_QOS, TOTAL_QOS
from excavator_payload.nodes.timing import SampleTimes
from excavator_payload.production import (
    Added,
    LiftRecord,
    ProductionLog,
    ProductionLogError,
    default_log_path,
    file_sha256,
)
from excavator_payload.rates import GyroBias
from excavator_payload_msgs.msg import Lift as LiftReport
from excavator_payload_msgs.msg import PayloadState, TruckStatus

NAME = 'payload_estimator'
TARGET_MAX_KG = 1.0e6
LIFT_TIMEOUT_S = 5.0
"""A lift in progress whose input stays silent this long (wall clock) is dropped without waiting
for it."""
PROCESS_S = 0.02
"""Filtered samples are processed this much sample time at a time (see the module docstring)."""
FLUSH_S = 0.1
"""Filtered samples still held for their block when the input pauses are processed at the latest
this long (steady clock) after the last input, so the stream's last samples get their mass too."""
MAX_MASS_DELAY_S = 0.5
"""A sample this much (beyond the filter lag) older than the newest input, as when a backlog is
worked off at once (a node restarted, a busy moment), updates the estimate but is not published as
the current mass."""
RATE_ERROR_S = 2.0
"""The rate ERROR holds this long (wall clock) after the last valid sample at a wrong rate."""
RATE_PERSIST_S = 1.0
"""A wrong rate is an ERROR once valid input has kept it this long (wall clock); shorter spells (a
replay that starts late and catches up in a burst) only make their samples invalid."""
RATE_TOLERANCE = 0.25
"""Samples are invalid while their mean interval over the filter window is off the model's rate by
more than this fraction (a flood, a wrong rate): the filter's taps assume that rate."""
RESTORED = 'restored'
"""The flag of a lift taken back from the production log at start (it is in the truck, it was
published by an earlier run)."""
LOG_ERRORS = (ProductionLogError, sqlite3.Error, OSError, ValueError)
"""What opening or writing the production log may raise; the node goes on without the log."""


class ShortWindow:
    """The last n per-sample load terms (τ23 row), for the short-window mass."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.dtau = np.zeros(n)
        self.y = np.zeros(n)
        self.valid = np.zeros(n, dtype=bool)

    def push(self, dtau: np.ndarray, y: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """Add m samples' τ23 terms (m,): (m,) the least-squares mass M̂ = Σ y·Δτ / Σ y² over the
        window ending at each (`estimation.lsq_mass`), NaN with fewer than half of it valid."""
        n, m = self.n, valid.shape[0]
        d = np.concatenate((self.dtau, np.where(valid, dtau, 0.0)))
        yv = np.concatenate((self.y, np.where(valid, y, 0.0)))
        v = np.concatenate((self.valid, valid))
        self.dtau, self.y, self.valid = d[m:], yv[m:], v[m:]
        sums = np.cumsum(np.stack((yv * d, yv * yv, v)), axis=1)  # window k: sums[n+k] - sums[k]
        num, den, count = sums[:, n:] - sums[:, :m]
        enough = 2 * count >= n
        with np.errstate(invalid='ignore', divide='ignore'):
            return np.where(enough & (den > 0.0), num / den, np.nan)

    def clear(self) -> None:
        self.valid[:] = False


class PayloadEstimator(PayloadNode):
    """Joint torques → mass, lifts, truck total (see the module docstring)."""

    receive_times = False

    def __init__(self, chained: bool = False, **kwargs: Any) -> None:
        # the --params-file arguments of the process and of this node, for the model file's hash
        self._param_files = [*parameter_files(sys.argv),
                             *parameter_files(kwargs.get('cli_args') or [])]
        super().__init__(NAME, chained, **kwargs)

    def setup(self) -> None:
        self.model = declare_model(self, self.machine)
        self.analytical = declare_analytical(self, self.machine)
        self.method = self.declare_parameter('method', 'least_squares', ParameterDescriptor(
            name='method', type=ParameterType.PARAMETER_STRING,
            additional_constraints='least_squares | analytical',
            description='weighing method: least_squares (the paper, with friction) or '
                        'analytical (the second '
                        'seed; needs analytical_model); may change live')).value
        reason = check_method(self.method, self.analytical is not None)
        if reason is not None:
            raise StartupError(f'method: {reason}')
        self.topics = declare_topics(self, ['topics.joint_torques', 'topics.mass', 'topics.lift',
                                            'topics.truck_total', 'topics.lift_report',
                                            'topics.truck_status', 'topics.state'])
        self.truck = lifts.Truck(target_kg=declare_number(
            self, 'truck_target_kg', 0.0, 0.0, TARGET_MAX_KG,
            'load target of the current truck [kg]; 0 = none. Gives the remaining mass and an '
            'overload WARN'))
        self.state_period_s = 1.0 / declare_number(
            self, 'state_rate_hz', 20.0, 0.1, 200.0,
            'rate of the PayloadState messages, in sample time [Hz]')
        tare = self.declare_parameter('tare', True, ParameterDescriptor(
            name='tare', type=ParameterType.PARAMETER_BOOL,
            description='weigh the empty bucket after each dump and report the lift net of '
                        'its carry-back; '
                        'restart to change')).value
        if not isinstance(tare, bool):
            raise StartupError(f'tare: must be true or false, got {tare!r}')
        self.config = lifts.LiftConfig.for_machine(self.machine.bucket_mass_empty, tare=tare)
        self.filter = StreamingSavitzkyGolay(self.model.filter)
        self.bias = GyroBias(rate_hz=self.model.filter.rate_hz)
        self.truck_number = 1
        self._state_t = -np.inf  # sample time the next PayloadState is due
        self.lag = self.model.filter.half
        # chained, the ingest's tick hands over a whole block at once: it is processed as it comes
        self.process_every = 1 if self.chained else max(round(PROCESS_S *
                                                              self.model.filter.rate_hz), 1)
        self._times: deque[float] = deque(maxlen=self.lag + 1)
        self._nan_row = np.full((2, signals.N_CHANNELS), np.nan)
        self.directions = np.zeros(3)
        self.detector = lifts.LiftDetector(self.config, self._uncertainty())
        self.window = ShortWindow(max(round(self.config.short_s * self.model.filter.rate_hz), 1))
        self._block_t: list[float] = []
        self._block_terms: list[LoadTerms] = []
        self._ready_t: list[float] = []
        self._ready_x: list[np.ndarray] = []
        self._pending: list[JointRows] = []
        self.mass_kg: float | None = None
        self.last_lift: lifts.Lift | None = None
        self.n_lifts = 0
        self.invalid_inputs = 0
        self.faults = Faults()
        self.lifts_dropped = 0
        self.reason = ''
        self._last_stamp: float | None = None
        self.bridge = StreamingBridge(self.model.filter.rate_hz)
        self._stamps: deque[float] = deque(maxlen=self.model.filter.length)
        period = 1.0 / self.model.filter.rate_hz
        self.sample_times: SampleTimes[JointRows] = SampleTimes(period, GAP_FACTOR)
        self._rate_off: tuple[float, float, float] | None = None
        self._rate_logged = False
        self.production_path = Path(declare_string(
            self, 'production_log', str(default_log_path()),
            'the production log (sqlite) every lift and truck is written to before it is '
            'published; restart to change')).expanduser()
        self.production: ProductionLog | None = None
        self.production_error = ''
        self.params_sha256 = ''
        self.duplicates = 0
        self.restored_lifts = 0
        self.restored: str | None = None  # the restored-truck notice, while it holds
        self._open_production(given_at_start(self, 'truck_target_kg'))

    def _params_sha256(self) -> tuple[str, str]:
        """The sha256 of the model file (the last --params-file that sets payload_model, as
        `sha256sum` gives it) and its name; without one (the model given by -p or in process),
        that of the model parameters' canonical JSON (names sorted, as the node holds them)."""
        files = [f for f in self._param_files if holds_section(f, MODEL_ROOT)]
        if files:
            with contextlib.suppress(OSError):
                return file_sha256(files[-1]), files[-1]
        names = [f'{root}.{name}' for root in (MODEL_ROOT, ANALYTICAL_ROOT)
                 for name in self.get_parameters_by_prefix(root)]
        values = {name: plain(self.get_parameter(name).value) for name in names}
        text = json.dumps(values, sort_keys=True, separators=(',', ':'), default=str)
        return hashlib.sha256(text.encode()).hexdigest(), 'the model parameters'

    def _open_production(self, target_given: bool) -> None:
        """Open the production log and take up the truck in progress: its number, lifts and
        target (the log's, unless truck_target_kg was given at start: then that is written)."""
        self.params_sha256, source = self._params_sha256()
        try:
            log = ProductionLog(self.production_path, machine=self.machine.name,
                                params_sha256=self.params_sha256,
                                target_kg=self.truck.target_kg)
        except LOG_ERRORS as exc:
            self._production_failed(exc)
            return
        try:
            truck = log.restore()
            if target_given and truck.target_kg != self.truck.target_kg:
                truck = log.set_target(self.truck.target_kg)
        except LOG_ERRORS as exc:
            with contextlib.suppress(*LOG_ERRORS):
                log.close()
            self._production_failed(exc)
            return
        self.production = log
        self.truck_number = truck.number
        self.truck = lifts.Truck(target_kg=truck.target_kg,
                                 lifts=[restored_lift(r) for r in truck.lifts])
        if not target_given:
            self.set_parameters([Parameter('truck_target_kg', value=float(truck.target_kg))])
        self.restored_lifts = len(truck.lifts)
        self.get_logger().info(f'production log {self.production_path} (parameters sha256 '
                               f'{self.params_sha256[:12]}… of {source}): truck {truck.number} '
                               'in progress')
        if truck.lifts:
            self.restored = (f'restored truck {truck.number}, {len(truck.lifts)} lifts, '
                             f'{self.truck.total_kg:.1f} kg')
            self.get_logger().warning(f'{self.restored} from the production log '
                                      f'{self.production_path}')

    def _production_failed(self, exc: BaseException) -> None:
        """Go on without the production log: ERROR on /diagnostics naming the file and the
        reason (until restart), one log line."""
        log, self.production = self.production, None
        if log is not None:
            with contextlib.suppress(*LOG_ERRORS):
                log.close()
        if self.production_error:
            return
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        if str(self.production_path) not in reason:
            reason = f'{self.production_path}: {reason}'
        self.production_error = (f'production log {reason}; weighing without it (lifts are '
                                 'published, not recorded)')
        self.get_logger().error(self.production_error)

    def _record(self, lift: lifts.Lift) -> Added | None:
        """Write a lift to the production log (on disk on return); None without a log."""
        if self.production is None:
            return None
        sigma = lift.sigma_kg if math.isfinite(lift.sigma_kg) else None
        try:
            return self.production.add_lift(lift.start, lift.end, lift.mass_kg,
                                            gross_kg=lift.gross_kg, tare_kg=lift.tare_kg,
                                            sigma_kg=sigma, method=self.method,
                                            partial=lift.partial, flags=lift.flags)
        except LOG_ERRORS as exc:
            self._production_failed(exc)
            return None

    def destroy_node(self) -> None:
        log = getattr(self, 'production', None)
        self.production = None
        if log is not None:
            with contextlib.suppress(*LOG_ERRORS):
                log.close()
        super().destroy_node()

    def _uncertainty(self) -> Uncertainty:
        if self.method == 'analytical' and self.analytical is not None:
            return Uncertainty(None, self.analytical.noise_correlation_s)
        return model_uncertainty(self.model)

    def connect(self) -> None:
        if self.chained:
            self.mux.link('joint_torques', self.topics['joint_torques'])
        else:
            self.mux.add('joint_torques', JointState, self.topics['joint_torques'], STREAM_QOS,
                         self._on_torques, raw=True)
        self.mass_pub = self.publisher(Float64, self.topics['mass'], MASS_QOS)
        self.lift_pub = self.publisher(Float64, self.topics['lift'], LIFT_QOS)
        self.total_pub = self.publisher(Float64, self.topics['truck_total'], TOTAL_QOS)
        self.report_pub = self.publisher(LiftReport, self.topics['lift_report'], LIFT_QOS)
        self.status_pub = self.publisher(TruckStatus, self.topics['truck_status'], TOTAL_QOS)
        self.state_pub = self.publisher(PayloadState, self.topics['state'], MASS_QOS)
        self.reset_srv = self.create_service(Trigger, RESET_SERVICE, self._on_reset)
        self._inputs_seen = 0
        self._inputs_at_flush = 0
        self._flush_timer = self.create_timer(
            FLUSH_S, lambda: self.health.guarded('processing', self._flush_idle),
            clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._publish_total()

    def live_parameters(self):
        return {'truck_target_kg': (lambda v: check_number(v, 0.0, TARGET_MAX_KG),
                                    self._set_target),
                'method': (lambda v: check_method(v, self.analytical is not None),
                           self._set_method)}

    def _set_method(self, value: Any) -> None:
        """Switch the weighing method live: the short window starts afresh, a lift in progress is
        dropped."""
        if value == self.method:
            return
        self.method = str(value)
        if self.detector.in_lift:
            self._drop(f'weighing method changed to {self.method}')
        self._finish_tare()
        self.detector = lifts.LiftDetector(self.config, self._uncertainty())
        self.window.clear()
        self._block_t.clear()
        self._block_terms.clear()
        self.get_logger().info(f'weighing method: {self.method}')

    def _set_target(self, value: Any) -> None:
        if self.production is not None and float(value) != self.truck.target_kg:
            try:
                self.production.set_target(float(value))
            except LOG_ERRORS as exc:
                self._production_failed(exc)
        self.truck.target_kg = float(value)
        self._publish_total()

    def _on_torques(self, raw: bytes, _t: float) -> None:
        self._accept(checked_rows(decode_joint_state(raw), need_effort=True))

    def on_block(self, block: JointBlock) -> None:
        assert block.effort is not None
        for t, p, v, e in zip(block.t.tolist(), block.position.tolist(),
                              block.velocity.tolist(), block.effort.tolist(), strict=True):
            self._accept(JointRows(t, tuple(p), tuple(v), tuple(e)))

    def _accept(self, rows: JointRows) -> None:
        """One joint-torque sample, through `SampleTimes` into the pending ones."""
        if not rows_finite(rows):
            self.invalid_inputs += 1
        for t, held in self.sample_times.push(rows.stamp, rows):
            self._pending.append(held if t == held.stamp else replace(held, stamp=t))

    def on_batch(self) -> None:
        if not self._pending:
            return
        pending, self._pending = self._pending, []
        self._inputs_seen += 1
        raw = raw_channels_from_joint_rows(self.machine.gravity,
                                           np.array([p.position for p in pending]),
                                           np.array([p.velocity for p in pending]),
                                           np.array([p.effort[0:3] for p in pending]))
        times, outputs = self._ready_t, self._ready_x
        seg_t: list[float] = []
        seg_x: list[np.ndarray] = []
        for k, rows in enumerate(pending):
            self._take(self.bridge.push(rows.stamp, raw[k]), seg_t, seg_x)
        self._filter(seg_t, seg_x, times, outputs)
        if len(times) >= self.process_every:
            self._process(times, outputs)
            times.clear()
            outputs.clear()

    def _take(self, released: list[tuple[float, np.ndarray]], seg_t: list[float],
              seg_x: list[np.ndarray]) -> None:
        """Check the samples the bridge released and collect them for the filter."""
        times, outputs = self._ready_t, self._ready_x
        for t, raw in released:
            if self._last_stamp is not None and t < self._last_stamp:  # a restart: filter first
                self._filter(seg_t, seg_x, times, outputs)
            x = self._checked(t, raw, times, outputs)
            if x is not None:
                seg_t.append(t)
                seg_x.append(x)

    def _filter(self, seg_t: list[float], seg_x: list[np.ndarray], times: list,
                outputs: list) -> None:
        """Filter the checked samples collected (and empty the lists): each gives the filtered
        sample `lag` before it, NaN while the filter fills."""
        if not seg_t:
            return
        out, ready = self.filter.push_block(np.array(seg_t), np.stack(seg_x))
        for k, t in enumerate(seg_t):
            self._times.append(t)
            if len(self._times) > self.lag:
                times.append(self._times[0])
                outputs.append(out[k] if ready[k] else self._nan_row)
        seg_t.clear()
        seg_x.clear()

    def _flush_idle(self) -> None:
        """Process the samples held for a hole (the bridge) and for an unfinished block if no
        input came since the last tick."""
        if self._inputs_seen == self._inputs_at_flush:
            released = self.bridge.flush()
            if released:
                seg_t: list[float] = []
                seg_x: list[np.ndarray] = []
                self._take(released, seg_t, seg_x)
                self._filter(seg_t, seg_x, self._ready_t, self._ready_x)
            if self._ready_t:
                self._process(self._ready_t, self._ready_x)
                self._ready_t.clear()
                self._ready_x.clear()
        self._inputs_at_flush = self._inputs_seen

    def _checked(self, t: float, x: np.ndarray, times: list, outputs: list) -> np.ndarray | None:
        """The sample's raw channels, NaN if its timing is off; None to skip it (a duplicate
        stamp).

        A stamp going back (a bag looped, a sensor clock reset) ends the stream: what was
        collected is processed, then everything held is dropped (a lift in progress too).
        """
        rate = self.model.filter.rate_hz
        last = self._last_stamp
        valid_in = bool(np.all(np.isfinite(x)))
        if last is not None and t <= last:
            if t == last:
                self.health.count_bad('joint_torques.duplicate_stamp')
                return None
            self._process(times, outputs)
            times.clear()
            outputs.clear()
            self._restart(f'time jumped back {last - t:.3f} s (at {t:.2f} s)')
        elif last is not None and t - last > GAP_FACTOR / rate:
            self._stamps.clear()
            self.window.clear()  # the short-window mass never spans a gap
            gap = f'gap of {t - last:.3f} s in the input (at {t:.2f} s)'
            self._invalid(gap, 'gap', note=valid_in)
        self._last_stamp = t
        self._stamps.append(t)
        if len(self._stamps) == self._stamps.maxlen:
            mean_dt = (self._stamps[-1] - self._stamps[0]) / (len(self._stamps) - 1)
            if abs(mean_dt * rate - 1.0) > RATE_TOLERANCE:
                why = f'sample rate {1.0 / mean_dt:.0f} Hz, the model expects {rate:g} Hz'
                self._invalid(why, 'sample_rate', note=valid_in)
                if valid_in:
                    now, off = time.monotonic(), self._rate_off
                    since = off[0] if off is not None and now - off[1] <= RATE_ERROR_S else now
                    self._rate_off = (since, now, 1.0 / mean_dt)
                return np.full_like(x, np.nan)
            self._rate_off = None
        if not valid_in:
            self.reason = ('invalid samples from upstream (see sensor_ingest: stale or frozen '
                           'input, unknown angles)')
        return x

    def _invalid(self, reason: str, kind: str, note: bool = True) -> None:
        """Samples are invalid for `reason`: a fault of `kind` on /diagnostics, unless `note` is
        false (the samples were invalid from upstream already, which that node reports)."""
        self.reason = reason
        if note:
            self.faults.note(kind, reason)

    def _restart(self, reason: str) -> None:
        """Forget the stream (filter, windows, detector); a lift in progress is dropped and
        reported."""
        self._invalid(reason, 'time_backwards')
        self._interrupt(reason)
        self.filter.reset()
        self.bias.reset()
        self._times.clear()
        self._stamps.clear()
        self._block_t.clear()
        self._block_terms.clear()
        self.window.clear()
        self.directions = np.zeros(3)
        self.mass_kg = None
        self._state_t = -np.inf

    def _drop(self, reason: str) -> None:
        """A lift in progress is not weighed (and, the detector having forgotten the dig, no lift
        is taken up again before the next dig)."""
        self.lifts_dropped += 1
        self.faults.note('lift_dropped', reason)
        self.get_logger().warning(f'lift in progress dropped, not weighed: {reason}')

    def _finish_tare(self) -> None:
        """A lift weighed up to its dump and awaiting its tare is published with what the tare
        saw."""
        if self.detector.awaiting_tare:
            lift = self.detector.finish_tare()
            self._drops(self.reason or 'the input ended')
            if lift is not None:
                self._publish_lift(lift)

    def _process(self, times: list[float], outputs: list[np.ndarray]) -> None:
        if not outputs:
            return
        filtered = np.stack(outputs)
        with np.errstate(invalid='ignore', divide='ignore'):
            sig = signals.assemble(self.machine, np.array(times), filtered[:, 0],
                                   filtered[:, 1], self.bias)
            ldot = np.where(sig.valid[:, None], sig.ldot, 0.0)
            directions = estimation.motion_directions(ldot, self.model.friction_shape.v_stribeck,
                                                      self.directions)
            self.directions = directions[-1].copy()
            if self.method == 'analytical' and self.analytical is not None:
                terms = analytical_load_terms(self.machine, self.analytical, sig)
            else:
                terms = estimation.load_terms(self.machine, self.model, sig, directions)
        leftover = len(self._block_t)
        self._block_t.extend(times)
        self._block_terms.append(terms)
        whole = len(self._block_t) // lifts.BLOCK * lifts.BLOCK
        held = LoadTerms.join(self._block_terms)
        blocks = (lifts.blocks(np.array(self._block_t[:whole]), held.take(slice(0, whole)))
                  if whole else [])
        self._block_t = self._block_t[whole:]
        self._block_terms = [held.take(slice(whole, None))]
        masses = self.window.push(terms.dtau[:, estimation.TAU23], terms.y[:, estimation.TAU23],
                                  terms.valid)
        done, late = 0, False
        for k in range(len(times)):
            if done < len(blocks) and k == (done + 1) * lifts.BLOCK - leftover - 1:
                self._step_block(blocks[done])
                done += 1
            late = self._sample(times[k], bool(terms.valid[k]), float(masses[k]))
        if self.mass_kg is not None and not late:
            self.mass_pub.publish(Float64(data=float(self.mass_kg)))
            self.count_published(self.topics['mass'])

    def _sample(self, t: float, valid: bool, window_kg: float) -> bool:
        """A sample with its short-window mass (NaN: none); whether it comes too late for its mass
        to be published."""
        mass = window_kg if valid and not self.detector.contact and window_kg == window_kg \
            else None
        self.mass_kg = mass
        late = (self._last_stamp is not None
                and self._last_stamp - t > self.model.filter.lag_s + MAX_MASS_DELAY_S)
        if mass is not None and late:
            self.faults.note('late_samples',
                             f'masses of samples over {MAX_MASS_DELAY_S:g} s behind the newest '
                             'input not published (a backlog worked off)')
        due, period = self._state_t, self.state_period_s
        if not late and t >= due - 0.5 / self.model.filter.rate_hz:
            self._state_t = due + period if t - due < period else t + period
            self._publish_state(t)
        return late

    def _publish_state(self, t: float) -> None:
        msg = PayloadState()
        msg.header.stamp = _time(t)
        msg.header.frame_id = self.machine.name
        msg.valid = self.mass_kg is not None
        msg.mass_kg = float('nan') if self.mass_kg is None else float(self.mass_kg)
        sigma = self.detector.sigma_kg
        msg.sigma_kg = float('nan') if sigma is None or not msg.valid else float(sigma)
        msg.phase = lifts.PHASES.index(self.detector.phase)
        self.state_pub.publish(msg)
        self.count_published(self.topics['state'])

    def _step_block(self, block: lifts.Block) -> None:
        lift = self.detector.step(block)
        self._drops(self.reason or 'invalid samples')
        if lift is not None:
            self._publish_lift(lift)

    def _drops(self, why: str) -> None:
        """Report the lifts the detector dropped, hit by a fault (`why`)."""
        for drop in self.detector.take_drops():
            self._drop(f'{why} ({drop})')

    def _interrupt(self, reason: str) -> None:
        """The input stream ends here (time jumped back, input silent): the lift in progress by
        the fault rule, published without its tare; then the detector starts afresh."""
        t = self._last_stamp if self._last_stamp is not None else -np.inf
        lift = self.detector.interrupt(t, reason='the input ended')
        self._drops(reason)
        if lift is not None:
            self._publish_lift(lift)
        self._finish_tare()
        self.detector.reset()

    def _publish_lift(self, lift: lifts.Lift) -> None:
        """Write the lift to the production log, then publish it and the truck's total (a lift
        the log holds already, offered again, is not published again)."""
        number = len(self.truck.lifts) + 1
        added = self._record(lift)
        if added is not None and not added.written:
            self.duplicates += 1
            old = added.lift
            self.get_logger().warning(
                f'lift {lift.start:.2f}–{lift.end:.2f} s ({lift.mass_kg:.1f} kg) is already lift '
                f'{old.number} of truck {old.truck} in the production log ({old.mass_kg:.1f} kg, '
                f'written {time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(old.written_at))}): '
                'not published again')
            return
        if added is not None:
            number = added.lift.number
        self.restored = None
        self.truck.add(lift)
        self.last_lift = lift
        self.n_lifts += 1
        self.lift_pub.publish(Float64(data=float(lift.mass_kg)))
        self.count_published(self.topics['lift'])
        report = LiftReport()
        report.header.stamp = _time(lift.end)
        report.header.frame_id = self.machine.name
        report.lift_number = number
        report.truck_number = self.truck_number
        report.start, report.end = _time(lift.start), _time(lift.end)
        report.mass_kg, report.gross_kg, report.tare_kg = lift.mass_kg, lift.gross_kg, lift.tare_kg
        report.sigma_kg = lift.sigma_kg
        report.method = self.method
        report.partial, report.tared = lift.partial, lift.tared
        report.flags = list(lift.flags)
        self.report_pub.publish(report)
        self.count_published(self.topics['lift_report'])
        self._publish_total()
        self.get_logger().info(f'lift {self.n_lifts}: {lift.mass_kg:.1f} ± {lift.sigma_kg:.1f} kg '
                               f'({lift.start:.2f}–{lift.end:.2f} s, gross '
                               f'{lift.gross_kg:.1f}, tare '
                               f'{lift.tare_kg:.1f}{"" if lift.tared else " not subtracted"}), '
                               f'truck {self.truck.total_kg:.1f} kg')

    def _publish_total(self) -> None:
        truck = self.truck
        self.total_pub.publish(Float64(data=truck.total_kg))
        self.count_published(self.topics['truck_total'])
        status = TruckStatus()
        status.header.stamp = self.get_clock().now().to_msg()
        status.header.frame_id = self.machine.name
        status.truck_number = self.truck_number
        status.lifts = len(truck.lifts)
        status.total_kg, status.sigma_kg, status.target_kg = (truck.total_kg, truck.sigma_kg,
                                                              truck.target_kg)
        status.remaining_kg = truck.remaining_kg if truck.target_kg > 0 else 0.0
        status.overloaded = truck.overloaded
        self.status_pub.publish(status)
        self.count_published(self.topics['truck_status'])

    def _on_reset(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        was = self.truck.total_kg
        number = self.truck_number + 1
        if self.production is not None:
            try:
                number = self.production.close_truck().number
            except LOG_ERRORS as exc:
                self._production_failed(exc)
        self.truck.reset()
        self.truck_number = number
        self.restored = None
        self._publish_total()
        response.success = True
        response.message = f'new truck {number}: total 0.0 kg (was {was:.1f} kg)'
        self.get_logger().info(response.message)
        return response

    def _rate_problem(self) -> str | None:
        """The ERROR line while valid input comes at a rate that is not the model's (None
        otherwise), logged once when it starts."""
        off = self._rate_off
        if off is None or time.monotonic() - off[1] > RATE_ERROR_S:
            self._rate_logged = False
            return None
        if off[1] - off[0] < RATE_PERSIST_S:
            return None
        rate = self.model.filter.rate_hz
        if self.get_parameter('use_sim_time').value:
            hint = 'the input is not at the rate the model was identified at'
        else:
            hint = ('a bag played at another rate (`ros2 bag play -r`) without use_sim_time? '
                    f'Play it at rate 1, or with {CLOCK_FIX} and use_sim_time:=true')
        problem = (f'sample_rate: {off[2]:.0f} Hz in, the model expects {rate:g} Hz, nothing is '
                   f'weighed; {hint}')
        if not self._rate_logged:
            self.get_logger().error(problem)
            self._rate_logged = True
        return problem

    def _check_stale(self) -> None:
        """Run with every /diagnostics report: a lift in progress whose input is silent for
        stale_timeout_s is reported at risk; silent for LIFT_TIMEOUT_S it is dropped. (Input that
        comes back late but whole, a busy moment, loses nothing; input that comes back with a hole
        drops the lift then: a gap.) Samples held for a hole (`timing`) whose input went silent are
        processed as they came; a lift weighed up to its dump whose input went silent is published
        with the tare seen so far.
        """
        idle = self.sample_times.flush_idle()
        if idle:
            self._pending.extend(rows for _, rows in idle)
            self._batch()
        if not (self.detector.in_lift or self.detector.awaiting_tare):
            return
        last = [e.last_wall for e in self.health.inputs if e.last_wall is not None]
        silent = time.monotonic() - max(last) if last else float('inf')
        if self.detector.awaiting_tare and silent > self.stale_timeout_s:
            self._finish_tare()
            return
        if silent > self.stale_timeout_s:
            reason = f'no input for {silent:.1f} s on {self.topics["joint_torques"]}'
            self._invalid(reason, 'stale_input')
            if silent > LIFT_TIMEOUT_S:
                self._interrupt(reason)

    def extra_status(self) -> Extra:
        self._check_stale()
        truck = self.truck
        state = 'contact' if self.detector.contact else self.detector.state
        values = [
            ('state', state),
            ('valid', 'true' if self.mass_kg is not None else 'false'),
            ('mass_kg', '' if self.mass_kg is None else f'{self.mass_kg:.1f}'),
            ('lifts', str(self.n_lifts)),
            ('last_lift_kg', '' if self.last_lift is None else f'{self.last_lift.mass_kg:.1f}'),
            ('truck_total_kg', f'{truck.total_kg:.1f}'),
            ('truck_target_kg', f'{truck.target_kg:.1f}'),
            ('method', self.method),
            ('remaining_kg', f'{truck.remaining_kg:.1f}' if truck.target_kg > 0 else ''),
            ('lag_s', f'{self.model.filter.lag_s:.3f}'),
            ('invalid_samples_in', str(self.invalid_inputs)),
            ('lifts_dropped', str(self.lifts_dropped)),
            ('last_invalid_reason', self.reason),
        ]
        values += [('input_stalls_evened_out', str(self.sample_times.stalls)),
                   ('input_gaps', str(self.sample_times.gaps)),
                   ('samples_bridged', str(self.bridge.filled)),
                   ('truck_number', str(self.truck_number)),
                   ('production_log', str(self.production_path)),
                   ('production_log_open', 'true' if self.production is not None else 'false'),
                   ('production_log_error', self.production_error),
                   ('params_sha256', self.params_sha256),
                   ('restored_lifts', str(self.restored_lifts)),
                   ('lifts_already_logged', str(self.duplicates))]
        extra = self.faults.extra(
            values, f'{state}, '
                    f'{"estimate valid" if self.mass_kg is not None else "no valid estimate"}')
        rate_problem = self._rate_problem()
        if self.production_error:
            also = f'; {rate_problem}' if rate_problem is not None else ''
            return Extra(ERROR, f'{self.production_error}{also}', extra.values)
        if rate_problem is not None:
            return Extra(ERROR, rate_problem, extra.values)
        notice = f'{self.restored}; ' if self.restored is not None else ''
        if truck.overloaded:
            faults = f'; {extra.message}' if extra.level == WARN else ''
            return Extra(WARN,
                         f'{notice}truck overloaded: {truck.total_kg:.0f} kg > target '
                         f'{truck.target_kg:.0f} kg{faults}', extra.values)
        if self.restored is not None:
            if extra.level == WARN:
                return Extra(WARN, f'{notice}{extra.message}', extra.values)
            return Extra(WARN, self.restored, extra.values, notice=True)
        return extra


def restored_lift(record: LiftRecord) -> lifts.Lift:
    """A lift of the production log as the truck holds it: the log keeps one 1σ per lift, taken
    as its random part (so the truck's 1σ counts restored lifts as independent), flagged
    `restored`; tared when a tare was subtracted from the gross."""
    sigma = 0.0 if record.sigma_kg is None else record.sigma_kg
    gross = record.mass_kg if record.gross_kg is None else record.gross_kg
    tare = 0.0 if record.tare_kg is None else record.tare_kg
    tared = tare != 0.0 and math.isclose(record.mass_kg, gross - tare, rel_tol=0.0, abs_tol=1e-6)
    flags = record.flags if RESTORED in record.flags else (*record.flags, RESTORED)
    return lifts.Lift(start=record.start_s, end=record.end_s, mass_kg=record.mass_kg,
                      gross_kg=gross, tare_kg=tare, sigma_kg=sigma, sigma_random_kg=sigma,
                      sigma_systematic_kg=0.0, tared=tared, partial=record.partial, flags=flags)


def _time(t: float) -> Time:
    """builtin_interfaces/Time of t [s]."""
    sec = int(np.floor(t))
    return Time(sec=sec, nanosec=min(round((t - sec) * 1e9), 999_999_999))


def main(args: list[str] | None = None) -> int:
    return run_nodes(NAME, [PayloadEstimator], args)


if __name__ == '__main__':
    raise SystemExit(main())
