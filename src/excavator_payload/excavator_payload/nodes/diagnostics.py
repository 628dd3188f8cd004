"""A node's health for /diagnostics: input rates, stale inputs, bad messages, internal errors.

Each node publishes one DiagnosticStatus (name `excavator_payload/<node>`,
hardware_id the machine name) every `diagnostics_period_s`. Its level is
ERROR when a callback raised since the last report (the exception is counted
and the node goes on) or when some inputs have had no message for
`stale_timeout_s` while others arrive (a dead sensor, a node down) or all
have and the node warns (it lost a lift to it), STALE when every input is
silent (nothing plays, or nothing yet; WARN instead while the node has a
notice for the operator, `Extra.notice`), WARN when bad messages
arrived since the last report (the message names their reasons) or the node
itself warns (an overloaded truck, a fault: see `faults`), else OK; a node may
also report an ERROR of its own (a timer clock, a sample rate that is not the
model's), which comes before everything but internal errors. Rates and
staleness use the monotonic wall clock of reception, never header stamps.
"""
from __future__ import annotations

import time
import traceback
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue


def _level(value: int | bytes) -> int:
    return value[0] if isinstance(value, (bytes, bytearray)) else int(value)


OK, WARN, ERROR, STALE = (_level(v) for v in (DiagnosticStatus.OK, DiagnosticStatus.WARN,
                                              DiagnosticStatus.ERROR, DiagnosticStatus.STALE))
LEVEL_NAMES = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR', STALE: 'STALE'}


@dataclass
class Extra:
    """What a node adds to its status: a level (OK, WARN or ERROR), a message and key/values."""

    level: int = OK
    message: str = ''
    values: list[tuple[str, str]] = field(default_factory=list)
    notice: bool = False
    """A WARN that tells the operator something (a truck restored from the production log), not
    a fault: with every input silent it is the status (WARN), not an ERROR."""


@dataclass
class Health:
    """Counters of one node, turned into a DiagnosticStatus by `status()`."""

    node: str
    hardware_id: str
    stale_timeout_s: float
    inputs: Sequence = ()
    extra: Callable[[], Extra] | None = None
    before_clock: Callable[[], int] | None = None
    bad: Counter = field(default_factory=Counter)
    published: Counter = field(default_factory=Counter)
    handed_over: Counter = field(default_factory=Counter)
    """Samples handed over in process per output topic (`payload_pipeline`)."""
    errors: int = 0
    last_error: str = ''
    _reported_bad: int = 0
    _reported_errors: int = 0
    _reported_reasons: Counter = field(default_factory=Counter)
    _last_report: float = field(default_factory=time.monotonic)

    def count_bad(self, reason: str) -> None:
        self.bad[reason] += 1

    def count_error(self, where: str, exc: BaseException) -> None:
        self.errors += 1
        frame = traceback.extract_tb(exc.__traceback__)[-1] if exc.__traceback__ else None
        at = f' at {frame.filename.rsplit("/", 1)[-1]}:{frame.lineno}' if frame else ''
        self.last_error = f'{where}: {type(exc).__name__}: {exc}{at}'

    def guarded(self, where: str, fn: Callable, *args: object) -> None:
        """Run fn(*args); an exception is counted and reported, never raised."""
        try:
            fn(*args)
        except Exception as exc:  # noqa: BLE001 - a node never dies of its input
            self.count_error(where, exc)

    def status(self, now: float | None = None) -> DiagnosticStatus:
        """The status for the period since the previous call."""
        now = time.monotonic() if now is None else now
        period = max(now - self._last_report, 1e-6)
        self._last_report = now
        values: list[tuple[str, str]] = []
        stale = []
        for entry in self.inputs:
            values.append((f'rate_hz {entry.topic}', f'{entry.window_count / period:.1f}'))
            values.append((f'received {entry.topic}', str(entry.received)))
            values.append((f'publishers {entry.topic}', str(_publishers(entry))))
            entry.window_count = 0
            if entry.last_wall is None or now - entry.last_wall > self.stale_timeout_s:
                stale.append(entry.topic)
        values.append(('stale', ', '.join(stale)))
        for topic, n in sorted(self.published.items()):
            values.append((f'published {topic}', str(n)))
        for topic, n in sorted(self.handed_over.items()):
            values.append((f'handed_over {topic}', str(n)))
        total_bad = sum(self.bad.values())
        values.append(('bad_messages', str(total_bad)))
        values.extend((f'bad {reason}', str(n)) for reason, n in sorted(self.bad.items()))
        values.append(('errors', str(self.errors)))
        if self.before_clock is not None:
            values.append(('before_first_clock', str(self.before_clock())))
        if self.last_error:
            values.append(('last_error', self.last_error))
        extra = self.extra() if self.extra is not None else Extra()
        values.extend(extra.values)
        new_bad = total_bad - self._reported_bad
        new_errors = self.errors - self._reported_errors
        new_reasons = ', '.join(f'{r} {n - self._reported_reasons[r]}'
                                for r, n in sorted(self.bad.items())
                                if n > self._reported_reasons[r])
        self._reported_bad, self._reported_errors = total_bad, self.errors
        self._reported_reasons = Counter(self.bad)
        if new_errors:
            level, message = ERROR, f'{new_errors} internal error(s): {self.last_error}'
        elif extra.level == ERROR:
            level, message = ERROR, extra.message
        elif stale and (len(stale) < len(self.inputs)
                        or (extra.level == WARN and not extra.notice)):
            level, message = (ERROR,
                              f'no input for {self.stale_timeout_s:g} s on {", ".join(stale)}')
        elif stale and extra.level == WARN:
            level, message = (WARN, f'{extra.message}; no input for {self.stale_timeout_s:g} s '
                                    f'on {", ".join(stale)}')
        elif stale:
            level, message = (STALE,
                              f'no input for {self.stale_timeout_s:g} s on {", ".join(stale)}')
        elif new_bad:
            level, message = WARN, f'{new_bad} bad message(s) skipped: {new_reasons}'
        else:
            level, message = extra.level, extra.message or 'running'
        if level != OK and extra.level == WARN and extra.message and extra.message not in message:
            message = f'{message}; {extra.message}'
        return DiagnosticStatus(level=bytes([level]), name=f'excavator_payload/{self.node}',
                                message=message, hardware_id=self.hardware_id,
                                values=[KeyValue(key=k, value=v) for k, v in values])


def _publishers(entry: object) -> int:
    """How many publishers the input's subscription has matched (-1 if unknown; 1 for an input
    handed over in process)."""
    if getattr(entry, 'linked', False):
        return 1
    try:
        return int(entry.subscription.get_publisher_count())  # type: ignore[attr-defined]
    except Exception:  # noqa: BLE001 - destroyed or not a subscription
        return -1


def key_values(status: DiagnosticStatus) -> dict[str, str]:
    """A status's key/values as a dict."""
    return {kv.key: kv.value for kv in status.values}


def level_name(status: DiagnosticStatus) -> str:
    return LEVEL_NAMES.get(_level(status.level), str(_level(status.level)))


def statuses(arrays: Iterable) -> dict[str, DiagnosticStatus]:
    """The latest status per name from DiagnosticArray messages in arrival order."""
    out: dict[str, DiagnosticStatus] = {}
    for array in arrays:
        for status in array.status:
            out[status.name] = status
    return out
