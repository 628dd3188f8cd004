"""The production log: every truck and every lift, kept across key-off, crash and power cut.

Payload records settle disputes between a quarry and its haulers, and the
weigher's computer loses power at every key-off. The log is one sqlite file
in WAL mode with `synchronous=FULL`: a commit returns only once its WAL
frames are on disk (fsync), a torn write at the WAL's tail is discarded by
sqlite's frame checksums on the next open (losing only that transaction), and
readers (`excavator-payload records`) never block the writer. A plain
append-only file with checksums would handle the torn tail as well, but sqlite
gives atomic multi-record transactions (closing a truck and opening the next),
the natural-key lookup that refuses a lift offered twice, and a file any
sqlite tool can query (views `trucks` and `lifts`).

Every record (truck opened, target changed, truck closed, lift) is one row of
`record`, numbered by `seq` from 1, and carries the suite's version, the
sha256 of the parameter file it was weighed with, and a hash chained to the
record before it: sha256 of the previous hash, a newline, and the record's
canonical JSON (every column but `seq` and `hash`, sorted keys, exact
floats). `verify()` walks the chain and names the first record that was
edited, removed or moved. The chain proves the log consistent with itself;
anyone able to rewrite every hash from some record on, or to drop the last
records, can do so unseen unless the head hash reported by `verify()` was
noted elsewhere (a fleet system, a printed shift summary).

A lift's natural key is (truck, start and end sample time to the microsecond,
method): the same lift offered again after a restart (a replayed bag, a lift
published just before a crash) is not written twice.

Sqlite checks neither page contents nor the main file's pages on its own;
damage there (a storage that lied about fsync, a failing card) is found when
the log is opened (`PRAGMA quick_check`) or by `verify()`, and reported as a
`ProductionLogDamaged` error: the weigher then runs without a log, and
`salvage()` (`excavator-payload records salvage`) copies every readable
record into a new file, so that only the records on the damaged pages are
lost.
"""
from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import math
import os
import sqlite3
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar
from urllib.parse import quote

from excavator_payload import __version__

APPLICATION_ID = 0x45585059
"""sqlite `application_id` of a production log ('EXPY')."""
SCHEMA_VERSION = 1
GENESIS = '0' * 64
"""The `prev_hash` of the first record."""
BUSY_TIMEOUT_S = 5.0

T = TypeVar('T')

_COLUMNS: tuple[tuple[str, str], ...] = (
    ('kind', 'TEXT NOT NULL'),
    ('truck', 'INTEGER NOT NULL'),
    ('lift', 'INTEGER'),
    ('wall_time', 'REAL NOT NULL'),
    ('start_s', 'REAL'),
    ('end_s', 'REAL'),
    ('mass_kg', 'REAL'),
    ('gross_kg', 'REAL'),
    ('tare_kg', 'REAL'),
    ('sigma_kg', 'REAL'),
    ('method', 'TEXT'),
    ('partial', 'INTEGER'),
    ('flags', 'TEXT'),
    ('target_kg', 'REAL'),
    ('machine', 'TEXT'),
    ('version', 'TEXT NOT NULL'),
    ('params_sha256', 'TEXT NOT NULL'),
    ('prev_hash', 'TEXT NOT NULL'),
)
"""The hashed columns, in table order (`seq` comes first and `hash` last)."""
_NAMES = tuple(name for name, _ in _COLUMNS)
_TYPES = {name: decl.split()[0] for name, decl in _COLUMNS}
_SELECT = 'SELECT seq, ' + ', '.join(_NAMES) + ', hash FROM record'

_SCHEMA = (
    'CREATE TABLE record (seq INTEGER PRIMARY KEY, '
    + ', '.join(f'{n} {d}' for n, d in _COLUMNS) + ', hash TEXT NOT NULL)',
    "CREATE UNIQUE INDEX lift_key ON record (truck, CAST(round(start_s * 1e6) AS INTEGER), "
    "CAST(round(end_s * 1e6) AS INTEGER), method) WHERE kind = 'lift'",
    'CREATE INDEX record_truck ON record (truck, kind)',
    "CREATE VIEW lifts AS SELECT truck, lift, start_s, end_s, mass_kg, gross_kg, tare_kg, "
    "sigma_kg, method, partial, flags, wall_time AS written_at, version, params_sha256, seq "
    "FROM record WHERE kind = 'lift'",
    "CREATE VIEW trucks AS SELECT o.truck, o.wall_time AS opened_at, "
    "(SELECT c.wall_time FROM record c WHERE c.truck = o.truck AND c.kind = 'truck_close') "
    "AS closed_at, (SELECT t.target_kg FROM record t WHERE t.truck = o.truck AND t.kind IN "
    "('truck_open', 'truck_target') ORDER BY t.seq DESC LIMIT 1) AS target_kg, o.machine "
    "FROM record o WHERE o.kind = 'truck_open'",
)


class ProductionLogError(Exception):
    """The log cannot be opened or written; one line naming the file and the reason."""


class ProductionLogDamaged(ProductionLogError):
    """The file is a production log whose pages sqlite cannot read: salvage it."""


@dataclass(frozen=True, slots=True)
class LiftRecord:
    """One weighed bucketful as the log holds it; times of the weighed interval in s."""

    truck: int
    number: int
    start_s: float
    end_s: float
    mass_kg: float
    gross_kg: float | None
    tare_kg: float | None
    sigma_kg: float | None
    method: str
    partial: bool
    flags: tuple[str, ...]
    written_at: float
    version: str
    params_sha256: str
    seq: int
    hash: str


@dataclass(frozen=True, slots=True)
class TruckRecord:
    """One truck: opened and closed wall times [s since the epoch], its target and lifts."""

    number: int
    opened_at: float
    closed_at: float | None
    target_kg: float
    machine: str
    lifts: tuple[LiftRecord, ...] = ()

    @property
    def total_kg(self) -> float:
        return float(math.fsum(lift.mass_kg for lift in self.lifts))

    @property
    def remaining_kg(self) -> float | None:
        """Loadable mass left; None without a target."""
        return self.target_kg - self.total_kg if self.target_kg > 0 else None

    @property
    def overloaded(self) -> bool:
        return self.target_kg > 0 and self.total_kg > self.target_kg

    @property
    def in_progress(self) -> bool:
        return self.closed_at is None


@dataclass(frozen=True)
class Added:
    """What `add_lift` did: the lift as recorded, and whether this call wrote it."""

    lift: LiftRecord
    written: bool


@dataclass(frozen=True)
class Problem:
    """The first bad record of a log: its number, what it is, what is wrong (number 0: the
    file itself, damaged)."""

    seq: int
    what: str
    reason: str

    def __str__(self) -> str:
        if self.seq == 0:
            return f'{self.what}: {self.reason}'
        return f'record {self.seq}{f" ({self.what})" if self.what else ""}: {self.reason}'


@dataclass(frozen=True)
class Verification:
    """The result of walking the chain: records checked, head hash, the first problem."""

    records: int
    head: str
    problem: Problem | None = None

    @property
    def ok(self) -> bool:
        return self.problem is None


@dataclass(frozen=True)
class Salvage:
    """What `salvage` copied: the records written to the new file, the numbers of those it could
    not read, and whether more past those may be lost (the file's index damaged as well: how
    many is unknown, at most a page's worth, a few tens)."""

    copied: int
    lost: tuple[int, ...]
    lost_tail: bool
    out: Path


def default_log_path() -> Path:
    """`$ROS_HOME/excavator_payload/production.db`, `~/.ros/...` without ROS_HOME."""
    ros_home = os.environ.get('ROS_HOME')
    base = Path(ros_home).expanduser() if ros_home else Path.home() / '.ros'
    return base / 'excavator_payload' / 'production.db'


def file_sha256(path: str | Path) -> str:
    """The sha256 of a file (the parameter file a record was weighed with), hex."""
    digest = hashlib.sha256()
    with open(path, 'rb') as f:
        for chunk in iter(lambda: f.read(1 << 16), b''):
            digest.update(chunk)
    return digest.hexdigest()


def chain_hash(prev_hash: str, values: dict[str, object]) -> str:
    """sha256 over the previous hash and the record's canonical JSON (`values`: the hashed
    columns, `prev_hash` included)."""
    text = json.dumps(values, sort_keys=True, separators=(',', ':'), ensure_ascii=True,
                      allow_nan=False)
    return hashlib.sha256(f'{prev_hash}\n{text}'.encode()).hexdigest()


def _canonical(row: sqlite3.Row | dict[str, object]) -> dict[str, object]:
    """The hashed columns of a row, each as its declared type (ValueError for a foreign value)."""
    out: dict[str, object] = {}
    for name in _NAMES:
        value = row[name]
        kind = _TYPES[name]
        if value is None:
            out[name] = None
        elif kind == 'REAL':
            if not isinstance(value, (int, float)):
                raise ValueError(f'{name} is not a number')
            out[name] = float(value)
        elif kind == 'INTEGER':
            if not isinstance(value, int):
                raise ValueError(f'{name} is not an integer')
            out[name] = value
        else:
            if not isinstance(value, str):
                raise ValueError(f'{name} is not text')
            out[name] = value
    return out


def _describe(row: sqlite3.Row) -> str:
    """A record in words, for problem reports: 'lift 3 of truck 2, written 2026-05-09 10:00:01'."""
    try:
        when = time.strftime('%Y-%m-%d %H:%M:%S', time.localtime(float(row['wall_time'])))
    except (TypeError, ValueError, OverflowError, OSError):
        when = '?'
    kind = row['kind']
    truck = row['truck']
    if kind == 'lift':
        return f'lift {row["lift"]} of truck {truck}, written {when}'
    words = {'truck_open': 'truck {} opened', 'truck_target': 'target of truck {}',
             'truck_close': 'truck {} closed'}
    return f'{words.get(kind, str(kind) + " {}").format(truck)}, {when}'


def _lift_from_row(row: sqlite3.Row) -> LiftRecord:
    return LiftRecord(
        truck=int(row['truck']), number=int(row['lift']), start_s=float(row['start_s']),
        end_s=float(row['end_s']), mass_kg=float(row['mass_kg']),
        gross_kg=_opt_float(row['gross_kg']), tare_kg=_opt_float(row['tare_kg']),
        sigma_kg=_opt_float(row['sigma_kg']), method=str(row['method']),
        partial=bool(row['partial']), flags=tuple(json.loads(row['flags'] or '[]')),
        written_at=float(row['wall_time']), version=str(row['version']),
        params_sha256=str(row['params_sha256']), seq=int(row['seq']), hash=str(row['hash']))


def _opt_float(value: object) -> float | None:
    return None if value is None else float(value)  # type: ignore[arg-type]


def _connect(uri: str) -> sqlite3.Connection:
    db = sqlite3.connect(uri, uri=True, isolation_level=None, timeout=BUSY_TIMEOUT_S,
                         check_same_thread=False)
    db.row_factory = sqlite3.Row
    return db


def _reason(exc: BaseException) -> str:
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


def _is_damage(exc: sqlite3.DatabaseError) -> bool:
    text = str(exc)
    return 'malformed' in text or 'corrupt' in text or 'disk I/O error' in text


class ProductionReader:
    """Read access to a production log (the `records` verb): never creates or changes the file."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise ProductionLogError(f'{self.path}: no such production log')
        if self.path.is_dir():
            raise ProductionLogError(f'{self.path}: is a folder, not a production log')
        try:
            self._db = _connect(f'file:{quote(str(self.path.resolve()))}?mode=ro')
        except sqlite3.Error as exc:
            raise ProductionLogError(f'{self.path}: cannot open ({_reason(exc)})') from None
        try:
            self._check_marks(empty_ok=False)
        except BaseException:
            self._db.close()
            raise

    def _check_marks(self, empty_ok: bool) -> bool:
        """Raise unless the file is a production log; True when it is an empty sqlite file."""
        try:
            app_id = self._db.execute('PRAGMA application_id').fetchone()[0]
            version = self._db.execute('PRAGMA user_version').fetchone()[0]
            objects = self._db.execute('SELECT count(*) FROM sqlite_master').fetchone()[0]
        except sqlite3.DatabaseError as exc:
            if _is_damage(exc):
                raise self._damaged(exc) from None
            raise ProductionLogError(
                f'{self.path}: not a production log ({_reason(exc)})') from None
        if app_id == 0 and objects == 0:
            if empty_ok:
                return True
            raise ProductionLogError(f'{self.path}: not a production log (an empty file)')
        if app_id != APPLICATION_ID:
            raise ProductionLogError(
                f'{self.path}: not a production log (another sqlite database)')
        if version > SCHEMA_VERSION:
            raise ProductionLogError(f'{self.path}: written by a newer excavator_payload '
                                     f'(log format {version}, this one reads {SCHEMA_VERSION})')
        return False

    def _damaged(self, exc: BaseException | str) -> ProductionLogDamaged:
        reason = exc if isinstance(exc, str) else _reason(exc)
        return ProductionLogDamaged(
            f'{self.path}: damaged ({reason}); copy what is readable with '
            f'`excavator-payload records salvage --log {self.path} -o NEW.db`')

    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> ProductionReader:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    def trucks(self, numbers: Iterable[int] | None = None,
               between: tuple[float, float] | None = None) -> list[TruckRecord]:
        """Every truck, in order, each with all its lifts; only those numbered, and only those
        opened or loaded between two wall times [s since the epoch, end excluded], if given."""
        where: list[str] = []
        args: list[object] = []
        if numbers is not None:
            wanted = sorted({int(n) for n in numbers})
            if not wanted:
                return []
            where.append(f'truck IN ({",".join("?" * len(wanted))})')
            args += wanted
        if between is not None:
            where.append("truck IN (SELECT truck FROM record WHERE kind IN ('lift', 'truck_open') "
                         'AND wall_time >= ? AND wall_time < ?)')
            args += [float(between[0]), float(between[1])]
        query = f'{_SELECT} {"WHERE " + " AND ".join(where) if where else ""} ORDER BY seq'
        try:
            return _trucks_from_rows(self._db.execute(query, args))
        except sqlite3.DatabaseError as exc:
            if _is_damage(exc):
                raise self._damaged(exc) from None
            raise ProductionLogError(f'{self.path}: cannot read ({_reason(exc)})') from None
        except (TypeError, ValueError) as exc:
            raise ProductionLogError(f'{self.path}: a record holds a foreign value ({exc}); '
                                     'see `excavator-payload records verify`') from None

    def current_truck(self) -> TruckRecord:
        """The truck in progress (the last one opened)."""
        row = self._db.execute(
            "SELECT max(truck) FROM record WHERE kind = 'truck_open'").fetchone()
        if row[0] is None:
            raise ProductionLogError(f'{self.path}: holds no truck')
        (truck,) = self.trucks([row[0]])
        return truck

    def find_hash(self, digest: str) -> int | None:
        """The number of the record whose hash is `digest` (a head noted earlier), or None."""
        row = self._db.execute('SELECT seq FROM record WHERE hash = ?', (digest,)).fetchone()
        return None if row is None else int(row[0])

    def verify(self) -> Verification:
        """Check the file's pages (sqlite's quick_check), then walk the chain from the first
        record: the first one edited, removed or moved, or the damage found."""
        prev_hash, prev_seq, count = GENESIS, 0, 0
        try:
            check = self._db.execute('PRAGMA quick_check(1)').fetchone()[0]
        except sqlite3.DatabaseError as exc:
            check = _reason(exc)
        if check != 'ok':
            return Verification(0, GENESIS, Problem(0, 'the file', f'damaged '
                                f'({check.splitlines()[-1].strip()}): salvage it'))
        try:
            cursor = self._db.execute(f'{_SELECT} ORDER BY seq')
            for row in cursor:
                count += 1
                seq = row['seq']
                what = _describe(row)
                try:
                    values = _canonical(row)
                except ValueError as exc:
                    return Verification(count, prev_hash, Problem(seq, what, f'{exc}: edited'))
                if chain_hash(row['prev_hash'], values) != row['hash']:
                    return Verification(count, prev_hash, Problem(
                        seq, what, 'its content does not match its hash: edited'))
                if seq != prev_seq + 1:
                    also = f', and so are records up to {seq - 1}' if seq > prev_seq + 2 else ''
                    return Verification(count, prev_hash, Problem(
                        prev_seq + 1, '', f'removed{also} (record {seq} follows record '
                        f'{prev_seq})' if prev_seq else f'removed{also} (the log starts at '
                        f'record {seq})'))
                if row['prev_hash'] != prev_hash:
                    before = f'record {prev_seq}' if prev_seq else 'the start of the log'
                    return Verification(count, prev_hash, Problem(
                        seq, what, f'it was not written after {before}: moved, or records '
                        'before it removed'))
                prev_hash, prev_seq = row['hash'], seq
        except sqlite3.DatabaseError as exc:
            if _is_damage(exc):
                return Verification(count, prev_hash, Problem(
                    prev_seq + 1, 'unreadable',
                    f'the file is damaged ({_reason(exc)}): salvage it'))
            raise ProductionLogError(f'{self.path}: cannot read ({_reason(exc)})') from None
        return Verification(count, prev_hash)


def _trucks_from_rows(rows: Iterable[sqlite3.Row]) -> list[TruckRecord]:
    trucks: dict[int, dict[str, Any]] = {}
    for row in rows:
        n = int(row['truck'])
        t = trucks.setdefault(n, {'opened_at': None, 'closed_at': None, 'target_kg': 0.0,
                                  'machine': '', 'lifts': []})
        kind = row['kind']
        if kind == 'truck_open':
            t['opened_at'] = float(row['wall_time'])
            t['machine'] = str(row['machine'] or '')
            t['target_kg'] = float(row['target_kg'] or 0.0)
        elif kind == 'truck_target':
            t['target_kg'] = float(row['target_kg'] or 0.0)
        elif kind == 'truck_close':
            t['closed_at'] = float(row['wall_time'])
        elif kind == 'lift':
            t['lifts'].append(_lift_from_row(row))
    out = []
    for n in sorted(trucks):
        t = trucks[n]
        opened = t['opened_at']
        if opened is None:
            opened = t['lifts'][0].written_at if t['lifts'] else float('nan')
        out.append(TruckRecord(n, opened, t['closed_at'], t['target_kg'], t['machine'],
                               tuple(t['lifts'])))
    return out


class ProductionLog(ProductionReader):
    """The writer: one per log (a lock file beside it keeps a second one out).

    Opening creates the log (and its folder) when it is missing, with truck 1 in
    progress; `restore()` gives the truck in progress; `add_lift`, `set_target`
    and `close_truck` return only once their records are on disk.
    """

    _seq: int  # the last record's sequence number (0: none yet)
    _head: str  # the last record's hash (GENESIS: none yet)

    def __init__(self, path: str | Path, *, machine: str, params_sha256: str,
                 target_kg: float = 0.0, version: str = __version__,
                 clock: Callable[[], float] = time.time, check: bool = True) -> None:
        """`machine` names the machine of the trucks this writer opens, `params_sha256` is the
        parameter file's hash, `target_kg` the first truck's target (0 = none) when the log is
        new; `check` runs sqlite's quick_check on the file first (finds a damaged page)."""
        self.path = Path(path)
        self.machine = str(machine)
        self.params_sha256 = _check_sha256(params_sha256)
        self.version = str(version)
        self._clock = clock
        self._mutex = threading.Lock()
        _check_target(target_kg)
        self._lock_fd = self._lock()
        try:
            self._db = self._open_rw()
            try:
                self._start(float(target_kg), check)
            except BaseException:
                self._db.close()
                raise
        except BaseException:
            os.close(self._lock_fd)
            raise

    def _lock(self) -> int:
        if self.path.is_dir():
            raise ProductionLogError(f'{self.path}: is a folder, not a production log')
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(f'{self.path}.lock', os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            raise ProductionLogError(f'{self.path}: cannot write here '
                                     f'({exc.strerror or exc})') from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise ProductionLogError(f'{self.path}: in use by another writer') from None
        return fd

    def _open_rw(self) -> sqlite3.Connection:
        existed = self.path.exists()
        try:
            db = _connect(f'file:{quote(str(self.path.resolve()))}?mode=rwc')
        except sqlite3.Error as exc:
            raise ProductionLogError(f'{self.path}: cannot open ({_reason(exc)})') from None
        if not existed:
            _sync_dir(self.path.parent)
        return db

    def _start(self, target_kg: float, check: bool) -> None:
        try:
            empty = self._check_marks(empty_ok=True)
            mode = self._db.execute('PRAGMA journal_mode = WAL').fetchone()[0]
            if mode != 'wal':
                raise ProductionLogError(f'{self.path}: cannot keep a write-ahead log here '
                                         f'(journal mode {mode})')
            self._db.execute('PRAGMA synchronous = FULL')
            self._db.execute('PRAGMA cell_size_check = ON')
            if check and not empty:
                result = self._db.execute('PRAGMA quick_check(1)').fetchone()[0]
                if result != 'ok':
                    raise self._damaged(result.splitlines()[-1].strip() or result)
            self._db.execute('BEGIN IMMEDIATE')
            try:
                if empty:
                    for statement in _SCHEMA:
                        self._db.execute(statement)
                    self._db.execute(f'PRAGMA application_id = {APPLICATION_ID}')
                    self._db.execute(f'PRAGMA user_version = {SCHEMA_VERSION}')
                head = self._db.execute('SELECT seq, hash FROM record ORDER BY seq DESC LIMIT 1'
                                        ).fetchone()
                self._seq, self._head = (head[0], head[1]) if head else (0, GENESIS)
                if head is None:
                    self._insert({'kind': 'truck_open', 'truck': 1, 'target_kg': target_kg,
                                  'machine': self.machine})
                self._db.execute('COMMIT')
            except BaseException:
                self._rollback()
                raise
        except sqlite3.DatabaseError as exc:
            if _is_damage(exc):
                raise self._damaged(exc) from None
            raise ProductionLogError(f'{self.path}: cannot write the production log '
                                     f'({_reason(exc)})') from None
        self._truck = self.current_truck()

    def close(self) -> None:
        """Close the file (sqlite checkpoints the WAL into it), then release the lock."""
        try:
            self._db.close()
        finally:
            if self._lock_fd >= 0:
                os.close(self._lock_fd)
                self._lock_fd = -1

    def __enter__(self) -> ProductionLog:
        return self

    def restore(self) -> TruckRecord:
        """The truck in progress as the log holds it: number, lifts, target, total."""
        with self._mutex:
            self._truck = self.current_truck()
            return self._truck

    def add_lift(self, start_s: float, end_s: float, mass_kg: float, *,
                 gross_kg: float | None = None, tare_kg: float | None = None,
                 sigma_kg: float | None = None, method: str = 'least_squares',
                 partial: bool = False, flags: Iterable[str] = ()) -> Added:
        """Record a lift onto the truck in progress; returns once it is on disk.

        A lift already recorded on this truck with the same start, end (to the microsecond)
        and method is not written again: `written` is False and `lift` is the first record.
        """
        start, end = _finite('start_s', start_s), _finite('end_s', end_s)
        if end < start:
            raise ValueError(f'end_s {end!r} is before start_s {start!r}')
        values = {'kind': 'lift', 'truck': self._truck.number, 'start_s': start, 'end_s': end,
                  'mass_kg': _finite('mass_kg', mass_kg),
                  'gross_kg': _opt_finite('gross_kg', gross_kg),
                  'tare_kg': _opt_finite('tare_kg', tare_kg),
                  'sigma_kg': _opt_finite('sigma_kg', sigma_kg), 'method': _text('method', method),
                  'partial': 1 if partial else 0, 'flags': _flags(flags)}

        def write() -> tuple[LiftRecord, bool]:
            row = self._db.execute(
                f"{_SELECT} WHERE kind = 'lift' AND truck = ? AND method = ? AND "
                'CAST(round(start_s * 1e6) AS INTEGER) = CAST(round(? * 1e6) AS INTEGER) AND '
                'CAST(round(end_s * 1e6) AS INTEGER) = CAST(round(? * 1e6) AS INTEGER)',
                (values['truck'], values['method'], start, end)).fetchone()
            if row is not None:
                return _lift_from_row(row), False
            number = 1 + self._db.execute(
                "SELECT count(*) FROM record WHERE kind = 'lift' AND truck = ?",
                (values['truck'],)).fetchone()[0]
            return _lift_from_row(self._insert({**values, 'lift': number})), True

        lift, written = self._transaction(write)
        if written:
            self._truck = _with_lift(self._truck, lift)
        return Added(lift, written)

    def set_target(self, target_kg: float) -> TruckRecord:
        """Change the target of the truck in progress (0 = none); returns once on disk."""
        target = _check_target(target_kg)
        self._transaction(lambda: self._insert(
            {'kind': 'truck_target', 'truck': self._truck.number, 'target_kg': target}))
        self._truck = _replace_target(self._truck, target)
        return self._truck

    def close_truck(self) -> TruckRecord:
        """Close the truck in progress and open the next (same target, this writer's machine)
        in one transaction; returns the new truck once both records are on disk."""
        old = self._truck

        def write() -> sqlite3.Row:
            self._insert({'kind': 'truck_close', 'truck': old.number})
            return self._insert({'kind': 'truck_open', 'truck': old.number + 1,
                                 'target_kg': old.target_kg, 'machine': self.machine})

        row = self._transaction(write)
        self._truck = TruckRecord(old.number + 1, float(row['wall_time']), None, old.target_kg,
                                  self.machine)
        return self._truck

    def _transaction(self, work: Callable[[], T]) -> T:
        """Run `work` in one write transaction; durable on return (WAL, synchronous=FULL)."""
        with self._mutex:
            return self._transaction_locked(work)

    def _transaction_locked(self, work: Callable[[], T]) -> T:
        seq, head = self._seq, self._head
        try:
            self._db.execute('BEGIN IMMEDIATE')
            try:
                result = work()
                self._db.execute('COMMIT')
            except BaseException:
                self._seq, self._head = seq, head
                self._rollback()
                raise
        except sqlite3.DatabaseError as exc:
            if _is_damage(exc):
                raise self._damaged(exc) from None
            raise ProductionLogError(f'{self.path}: cannot write the production log '
                                     f'({_reason(exc)})') from None
        return result

    def _rollback(self) -> None:
        if self._db.in_transaction:
            with contextlib.suppress(sqlite3.Error):
                self._db.execute('ROLLBACK')

    def _insert(self, values: dict[str, object]) -> sqlite3.Row:
        """Append one chained record inside the open transaction; the row as stored."""
        full: dict[str, object] = dict.fromkeys(_NAMES)
        full.update(values)
        full.update(wall_time=float(self._clock()), version=self.version,
                    params_sha256=self.params_sha256, prev_hash=self._head)
        canonical = _canonical(full)
        digest = chain_hash(self._head, canonical)
        seq = self._seq + 1
        self._db.execute(f'INSERT INTO record (seq, {", ".join(_NAMES)}, hash) VALUES '
                         f'({", ".join("?" * (len(_NAMES) + 2))})',
                         (seq, *(canonical[n] for n in _NAMES), digest))
        self._seq, self._head = seq, digest
        stored: sqlite3.Row = self._db.execute(f'{_SELECT} WHERE seq = ?', (seq,)).fetchone()
        return stored


def _with_lift(truck: TruckRecord, lift: LiftRecord) -> TruckRecord:
    return TruckRecord(truck.number, truck.opened_at, truck.closed_at, truck.target_kg,
                       truck.machine, (*truck.lifts, lift))


def _replace_target(truck: TruckRecord, target_kg: float) -> TruckRecord:
    return TruckRecord(truck.number, truck.opened_at, truck.closed_at, target_kg, truck.machine,
                       truck.lifts)


def _sync_dir(folder: Path) -> None:
    """fsync a folder, so that a file just made in it survives a power cut."""
    try:
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _finite(name: str, value: object) -> float:
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f'{name}: not a number: {value!r}') from None
    if not math.isfinite(x):
        raise ValueError(f'{name}: not finite: {value!r}')
    return x


def _opt_finite(name: str, value: object) -> float | None:
    return None if value is None else _finite(name, value)


def _text(name: str, value: object) -> str:
    if not isinstance(value, str) or not value:
        raise ValueError(f'{name}: must be a non-empty string, not {value!r}')
    return value


def _flags(flags: Iterable[str]) -> str:
    if isinstance(flags, str):
        raise ValueError(f'flags: a list of strings, not the string {flags!r}')
    items = list(flags)
    for item in items:
        if not isinstance(item, str):
            raise ValueError(f'flags: {item!r} is not a string')
    return json.dumps(items, separators=(',', ':'), ensure_ascii=True)


def _check_target(target_kg: object) -> float:
    x = _finite('target_kg', target_kg)
    if x < 0:
        raise ValueError(f'target_kg: must be >= 0 (0 = none), not {x!r}')
    return x


def _check_sha256(text: object) -> str:
    if not isinstance(text, str) or len(text) != 64 or text.strip('0123456789abcdef'):
        raise ValueError(f'params_sha256: must be 64 lower-case hex digits, not {text!r}')
    return text


def salvage(path: str | Path, out: str | Path) -> Salvage:
    """Copy every record sqlite can still read from a damaged log into a new log at `out`.

    Records are copied as they are, hashes included, so `verify()` of the new log names the
    first lost record as removed; the writer carries on from the last record copied.
    """
    src, dst = Path(path), Path(out)
    if not src.is_file():
        raise ProductionLogError(f'{src}: no such production log')
    if dst.exists():
        raise ProductionLogError(f'{dst}: exists; name a new file for the salvaged log')
    try:
        db = _connect(f'file:{quote(str(src.resolve()))}?mode=ro')
    except sqlite3.Error as exc:
        raise ProductionLogError(f'{src}: cannot open ({_reason(exc)})') from None
    try:
        rows, lost, tail = _readable_rows(db, src)
    finally:
        db.close()
    if not rows:
        raise ProductionLogError(f'{src}: nothing can be salvaged (no record is readable)')
    try:
        new = _connect(f'file:{quote(str(dst.resolve()))}?mode=rwc')
    except sqlite3.Error as exc:
        raise ProductionLogError(f'{dst}: cannot write ({_reason(exc)})') from None
    try:
        new.execute('PRAGMA journal_mode = WAL')
        new.execute('PRAGMA synchronous = FULL')
        new.execute('BEGIN IMMEDIATE')
        for statement in _SCHEMA:
            new.execute(statement)
        new.execute(f'PRAGMA application_id = {APPLICATION_ID}')
        new.execute(f'PRAGMA user_version = {SCHEMA_VERSION}')
        new.executemany(f'INSERT OR IGNORE INTO record (seq, {", ".join(_NAMES)}, hash) VALUES '
                        f'({", ".join("?" * (len(_NAMES) + 2))})',
                        ([r['seq'], *(r[n] for n in _NAMES), r['hash']] for r in rows))
        new.execute('COMMIT')
    except sqlite3.Error as exc:
        raise ProductionLogError(f'{dst}: cannot write ({_reason(exc)})') from None
    finally:
        new.close()
    _sync_dir(dst.parent)
    return Salvage(len(rows), tuple(lost), tail, dst)


SALVAGE_PROBE = 512
"""Record numbers tried past the last readable one before salvage stops looking."""


def _readable_rows(db: sqlite3.Connection, src: Path) -> tuple[list[sqlite3.Row], list[int], bool]:
    """The rows of `record` that can be read one by one; the numbers of those that cannot (known
    from the truck index, which holds every record's number on pages of its own, or lying below
    the last readable one); and whether some past the last known one may be lost as well (the
    index unreadable too)."""
    try:
        app_id = db.execute('PRAGMA application_id').fetchone()[0]
    except sqlite3.DatabaseError as exc:
        raise ProductionLogError(f'{src}: nothing can be salvaged ({_reason(exc)})') from None
    if app_id != APPLICATION_ID:
        raise ProductionLogError(f'{src}: not a production log')
    try:
        indexed = {r[0] for r in db.execute(
            'SELECT seq FROM record INDEXED BY record_truck WHERE truck IS NOT NULL')}
    except sqlite3.DatabaseError:
        indexed = set()
    top = max(indexed, default=0)
    rows: list[sqlite3.Row] = []
    errors: list[int] = []
    seq = misses = 0
    while seq < top or misses < SALVAGE_PROBE:
        seq += 1
        try:
            row = db.execute(f'{_SELECT} WHERE seq = ?', (seq,)).fetchone()
        except sqlite3.DatabaseError:
            errors.append(seq)
            misses += 1
            continue
        if row is None:
            misses += 1
        else:
            rows.append(row)
            misses = 0
    last = max(top, rows[-1]['seq'] if rows else 0)
    read = {r['seq'] for r in rows}
    lost = sorted((indexed - read) | {s for s in errors if s <= last})
    return rows, lost, not indexed and any(s > last for s in errors)
