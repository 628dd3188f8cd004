"""The production log survives kill -9, torn writes and tampering (production.py).

- Kill -9: a forked writer child records a fixed plan of trucks, targets and lifts, and is
  killed 50 times at random moments; after each kill the log opens, holds exactly a prefix of
  the plan (nothing acknowledged lost, nothing duplicated), restores the truck in progress and
  verifies. The child re-offers its last lifts after each restart (a lift published just before
  a crash): none is written twice.
- Torn writes: the WAL's last transaction cut or garbled loses that one record; a checkpoint
  torn in the main file's last page loses nothing (the WAL still holds the page); a main file
  damaged after its WAL was reset is refused with a one-line `ProductionLogDamaged`, and
  `salvage` copies every readable record into a new log.
- Tampering with raw sqlite (an edited mass, a deleted row, two rows swapped) is named by
  `verify()` at the first bad record; an untouched log passes.
"""
from __future__ import annotations

import os
import random
import shutil
import signal
import sqlite3
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from excavator_payload import __version__
from excavator_payload.production import (
    GENESIS,
    ProductionLog,
    ProductionLogDamaged,
    ProductionLogError,
    ProductionReader,
    chain_hash,
    default_log_path,
    file_sha256,
    salvage,
)

SHA = 'c0ffee' + '0' * 58
MACHINE = 'generic-14t'
FIRST_TARGET_KG = 20000.0
KILLS = 50
PAGE = 4096


@dataclass(frozen=True)
class Event:
    """One step of the writer's plan: a lift onto `truck`, a new target, or closing it."""

    kind: str
    truck: int
    lift: int = 0
    start_s: float = 0.0
    end_s: float = 0.0
    mass_kg: float = 0.0
    target_kg: float = 0.0


def target_of(truck: int) -> float:
    """Each truck's target differs from the one before, so a restart can tell it was set."""
    return FIRST_TARGET_KG + 1000.0 * (truck % 7)


def build_plan(trucks: int) -> list[Event]:
    plan: list[Event] = []
    k = 0
    for truck in range(1, trucks + 1):
        if target_of(truck) != (FIRST_TARGET_KG if truck == 1 else target_of(truck - 1)):
            plan.append(Event('target', truck, target_kg=target_of(truck)))
        for lift in range(1, 3 + truck % 5):
            start = 1_700_000_000.0 + 31.0 * k + 0.005 * (k % 200)
            plan.append(Event('lift', truck, lift, start, start + 4.0 + 0.01 * lift,
                              400.0 + 0.37 * k + lift))
            k += 1
        plan.append(Event('close', truck))
    return plan


PLAN = build_plan(3000)


def expected_records(plan: list[Event]) -> tuple[list[tuple], list[int]]:
    """(kind, truck, lift, start_s, end_s, mass_kg, target_kg) of each record the plan writes,
    and after how many records each event of the plan is complete."""
    records: list[tuple] = [('truck_open', 1, None, None, None, None, FIRST_TARGET_KG)]
    done_after: list[int] = []
    target = FIRST_TARGET_KG
    for e in plan:
        if e.kind == 'target':
            target = e.target_kg
            records.append(('truck_target', e.truck, None, None, None, None, target))
        elif e.kind == 'lift':
            records.append(('lift', e.truck, e.lift, e.start_s, e.end_s, e.mass_kg, None))
        else:
            records.append(('truck_close', e.truck, None, None, None, None, None))
            records.append(('truck_open', e.truck + 1, None, None, None, None, target))
        done_after.append(len(records))
    return records, done_after


EXPECTED, DONE_AFTER = expected_records(PLAN)


def resume_at(truck_number: int, lifts_done: int, target_kg: float) -> int:
    """The plan index a restarted writer resumes at: the truck's target if it is not set yet,
    else two lifts before the first not recorded (those two are offered again)."""
    first = next(i for i, e in enumerate(PLAN) if e.truck == truck_number)
    if PLAN[first].kind == 'target' and target_kg != PLAN[first].target_kg:
        return first
    lifts = [i for i, e in enumerate(PLAN) if e.truck == truck_number and e.kind == 'lift']
    again = max(lifts_done - 2, 0)
    return lifts[again] if again < len(lifts) else lifts[-1] + 1


def writer(path: Path, fd: int) -> None:
    """The child: open, restore, say 'R', carry on with the plan; 'B k' before and 'E k' after
    event k, 'D k' when a lift offered again was refused as already recorded."""
    log = ProductionLog(path, machine=MACHINE, params_sha256=SHA, target_kg=FIRST_TARGET_KG)
    truck = log.restore()
    start = resume_at(truck.number, len(truck.lifts), truck.target_kg)
    os.write(fd, b'R\n')
    for k in range(start, len(PLAN)):
        e = PLAN[k]
        os.write(fd, f'B {k}\n'.encode())
        if e.kind == 'lift':
            added = log.add_lift(e.start_s, e.end_s, e.mass_kg, gross_kg=e.mass_kg + 80.0,
                                 tare_kg=80.0, sigma_kg=6.5, flags=('tare_on',))
            if not added.written:
                if e.lift > len(truck.lifts) or added.lift.number != e.lift:
                    os._exit(3)
                os.write(fd, f'D {k}\n'.encode())
        elif e.kind == 'target':
            log.set_target(e.target_kg)
        else:
            log.close_truck()
        os.write(fd, f'E {k}\n'.encode())
    os._exit(0)


def log_rows(path: Path) -> list[tuple]:
    db = sqlite3.connect(f'file:{path}?mode=ro', uri=True)
    try:
        return db.execute('SELECT kind, truck, lift, start_s, end_s, mass_kg, target_kg '
                          'FROM record ORDER BY seq').fetchall()
    finally:
        db.close()


def check_restore(log: ProductionLog, n_records: int) -> None:
    """The truck in progress equals what the first n expected records make of it."""
    rows = EXPECTED[:n_records]
    number = max(r[1] for r in rows if r[0] == 'truck_open')
    target = [r[6] for r in rows if r[1] == number and r[0] in ('truck_open', 'truck_target')][-1]
    masses = [r[5] for r in rows if r[1] == number and r[0] == 'lift']
    truck = log.restore()
    assert truck.number == number and truck.in_progress
    assert truck.target_kg == target
    assert [lift.mass_kg for lift in truck.lifts] == masses
    assert [lift.number for lift in truck.lifts] == list(range(1, len(masses) + 1))
    assert truck.total_kg == pytest.approx(sum(masses), abs=1e-9)


@pytest.mark.slow
def test_kill_9_loses_nothing_acknowledged_and_duplicates_nothing(tmp_path: Path) -> None:
    path = tmp_path / 'production.db'
    rng = random.Random(20260509)
    t0 = time.perf_counter()
    in_flight = in_flight_on_disk = refused = before_writing = 0
    n_before = 1
    for run in range(KILLS):
        # one kill in five counts from the fork, so that some land while the log is opened
        # and recovered; the others from the moment the child is ready to write
        read_fd, write_fd = os.pipe()
        pid = os.fork()
        if pid == 0:
            os.close(read_fd)
            try:
                writer(path, write_fd)
            finally:
                os._exit(4)
        os.close(write_fd)
        head = b''
        if run % 5:
            head = os.read(read_fd, 2)
        time.sleep(rng.uniform(0.003, 0.08))
        os.kill(pid, signal.SIGKILL)
        _, status = os.waitpid(pid, 0)
        with os.fdopen(read_fd) as pipe:
            text = head.decode() + pipe.read()
        markers = [line.split() for line in text.splitlines() if line != 'R']
        assert os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGKILL, \
            f'run {run}: the writer ended by itself ({status}) before the kill: {markers[-3:]}'
        refused += sum(1 for m in markers if m[0] == 'D')
        begun = [int(m[1]) for m in markers if m[0] == 'B']
        before_writing += not begun
        ended = [int(m[1]) for m in markers if m[0] == 'E']
        with ProductionLog(path, machine=MACHINE, params_sha256=SHA,
                           target_kg=FIRST_TARGET_KG) as log:
            rows = log_rows(path)
            n = len(rows)
            assert rows == EXPECTED[:n], f'run {run}: the log is not a prefix of the plan'
            assert n == 1 or n in DONE_AFTER, f'run {run}: an event half-written ({n} records)'
            acked = max(n_before, DONE_AFTER[ended[-1]] if ended else 0)
            pending = begun[-1] if begun and (not ended or begun[-1] > ended[-1]) else None
            if pending is not None and DONE_AFTER[pending] > acked:
                in_flight += 1
                assert n in (acked, DONE_AFTER[pending]), f'run {run}: {n} records, {acked} acked'
                in_flight_on_disk += n == DONE_AFTER[pending]
            else:
                assert n == acked, f'run {run}: {n} records, {acked} acknowledged'
            n_before = n
            check_restore(log, n)
            result = log.verify()
            assert result.ok, f'run {run}: {result.problem}'
            assert result.records == n
    elapsed = time.perf_counter() - t0
    lifts = sum(1 for r in log_rows(path) if r[0] == 'lift')
    print(f'\n{KILLS} kills in {elapsed:.1f} s: {lifts} lifts recorded, {in_flight} kills landed '
          f'inside a write ({in_flight_on_disk} of those after the commit reached the file, '
          f'before it returned), {before_writing} before the first write (opening, recovering), '
          f'{refused} lifts offered again refused')
    assert lifts > KILLS
    assert in_flight >= KILLS // 5, 'too few kills landed inside a write to test anything'
    assert refused > 0


def fill(path: Path, lifts: int, clock=time.time) -> ProductionLog:
    log = ProductionLog(path, machine=MACHINE, params_sha256=SHA, target_kg=FIRST_TARGET_KG,
                        clock=clock)
    for k in range(lifts):
        log.add_lift(100.0 + 10 * k, 104.0 + 10 * k, 500.0 + k, sigma_kg=5.0)
        if k % 4 == 3:
            log.close_truck()
    return log


def masses(path: Path) -> list[float]:
    with ProductionReader(path) as r:
        return [lift.mass_kg for truck in r.trucks() for lift in truck.lifts]


def copy_log(src_dir: Path, dst_dir: Path) -> Path:
    dst_dir.mkdir()
    for f in src_dir.iterdir():
        if f.name.startswith('production.db') and not f.name.endswith(('-shm', '.lock')):
            shutil.copy(f, dst_dir / f.name)
    return dst_dir / 'production.db'


def tear(path: Path, how: str, start: int, end: int, rng: random.Random) -> None:
    """Damage bytes start..end of a file: cut it at a point inside, or garble a stretch."""
    data = bytearray(path.read_bytes())
    if how == 'cut':
        del data[rng.randrange(start, end):]
    elif how == 'garble':
        a = rng.randrange(start, end - 16)
        data[a:a + 16] = bytes(rng.randrange(256) for _ in range(16))
    elif how == 'zero':
        data[start:end] = bytes(end - start)
    path.write_bytes(bytes(data))


def test_torn_wal_tail_loses_only_the_last_record(tmp_path: Path) -> None:
    live = tmp_path / 'live'
    log = fill(live / 'production.db', 20)
    wal = live / 'production.db-wal'
    before = wal.stat().st_size
    log.add_lift(9000.0, 9004.0, 777.0, sigma_kg=5.0)
    after = wal.stat().st_size
    assert after > before, 'the last lift is not in the WAL'
    snapshot = copy_log(live, tmp_path / 'snapshot')
    log.close()
    assert masses(snapshot)[-1] == 777.0 and len(masses(snapshot)) == 21
    rng = random.Random(7)
    cases = [('cut', before + 1, before + 2), ('cut', before + 24, after),
             ('cut', after - 1, after),
             ('garble', before + 32, after), ('garble', after - 200, after),
             ('zero', before, before + 24)]
    for k, (how, a, b) in enumerate(cases):
        path = copy_log(snapshot.parent, tmp_path / f'torn{k}')
        tear(path.with_name('production.db-wal'), how, a, b, rng)
        with ProductionLog(path, machine=MACHINE, params_sha256=SHA) as torn:
            assert torn.verify().ok
            truck = torn.restore()
            assert len(truck.lifts) == 0 and truck.number == 6, (how, a, b)
            again = torn.add_lift(9000.0, 9004.0, 777.0, sigma_kg=5.0)
            assert again.written and again.lift.number == 1
            assert torn.verify().ok
        assert masses(path) == masses(snapshot), (how, a, b)


def test_checkpoint_torn_in_the_main_file_loses_nothing(tmp_path: Path) -> None:
    """sqlite writes the main file only when it checkpoints, and resets the WAL only after
    the main file is synced: a checkpoint torn in the main file's last page is repaired from
    the WAL on the next open."""
    live = tmp_path / 'live'
    log = fill(live / 'production.db', 40)
    log._db.execute('PRAGMA wal_checkpoint(TRUNCATE)')
    for k in range(12):
        log.add_lift(5000.0 + 10 * k, 5004.0 + 10 * k, 900.0 + k, sigma_kg=5.0)
    snapshot = copy_log(live, tmp_path / 'snapshot')
    log._db.execute('PRAGMA wal_checkpoint(PASSIVE)')
    checkpointed = (live / 'production.db').read_bytes()
    log.close()
    assert len(checkpointed) % PAGE == 0
    expected = masses(snapshot)
    rng = random.Random(11)
    for k, how in enumerate(('cut', 'garble', 'zero')):
        path = copy_log(snapshot.parent, tmp_path / f'torn{k}')
        path.write_bytes(checkpointed)
        tear(path, how, len(checkpointed) - PAGE, len(checkpointed), rng)
        with ProductionLog(path, machine=MACHINE, params_sha256=SHA) as torn:
            assert torn.verify().ok
        assert masses(path) == expected, how


def test_damaged_main_file_is_refused_then_salvaged(tmp_path: Path) -> None:
    """After the WAL was reset (the log closed, or checkpointed and written on), only a
    storage that lied about fsync or failed can damage the main file. sqlite cannot repair
    that: opening gives one line naming salvage, which loses only the unreadable records."""
    live = tmp_path / 'live'
    fill(live / 'production.db', 60).close()
    assert not (live / 'production.db-wal').exists()
    with ProductionReader(live / 'production.db') as r:
        total = r.verify().records
    full = masses(live / 'production.db')
    size = (live / 'production.db').stat().st_size
    data = (live / 'production.db').read_bytes()
    leaves = [k for k in range(1, size // PAGE) if data[k * PAGE] == 0x0D]
    middle = leaves[len(leaves) // 2] * PAGE
    rng = random.Random(3)
    outcomes = []
    for k, (how, a, b) in enumerate([('cut', size - PAGE, size - 1), ('zero', size - PAGE, size),
                                     ('cut', size - PAGE // 2, size - 1),
                                     ('zero', middle, middle + PAGE)]):
        path = copy_log(live, tmp_path / f'damaged{k}')
        tear(path, how, a, b, rng)
        with pytest.raises(ProductionLogDamaged) as err:
            ProductionLog(path, machine=MACHINE, params_sha256=SHA)
        message = str(err.value)
        assert '\n' not in message and 'damaged' in message and 'records salvage' in message
        with ProductionReader(path) as r:
            problem = r.verify().problem
        assert problem is not None and 'damaged' in str(problem), (how, problem)
        out = path.with_name('salvaged.db')
        result = salvage(path, out)
        assert result.out == out and result.copied >= total - 16, (how, result)
        with ProductionReader(out) as r:
            copied = [row[0] for row in r._db.execute('SELECT seq FROM record ORDER BY seq')]
        assert result.lost_tail or sorted(copied + list(result.lost)) == list(range(1, total + 1))
        with ProductionLog(out, machine=MACHINE, params_sha256=SHA) as new:
            got = [lift.mass_kg for truck in new.trucks() for lift in truck.lifts]
            assert set(got) <= set(full)
            assert len(full) - len(got) <= 16
            outcomes.append((how, result.copied, len(result.lost), result.lost_tail))
            check = new.verify()
            if result.lost and result.lost[0] < max(copied):
                assert check.problem is not None and check.problem.seq == result.lost[0]
            else:
                assert check.ok, 'a lost tail is invisible to the chain: salvage reports it'
            assert max(copied) + len([s for s in result.lost if s > max(copied)]) == total \
                or result.lost_tail
            new.add_lift(1e6, 1e6 + 4.0, 1.0)
    print(f'\nsalvaged of {total} records (damage, copied, lost, maybe more lost):', outcomes)


def test_a_flipped_byte_sqlite_cannot_see_is_caught_by_verify(tmp_path: Path) -> None:
    path = tmp_path / 'production.db'
    fill(path, 30).close()
    data = bytearray(path.read_bytes())
    with ProductionReader(path) as r:
        target = r.trucks()[3].lifts[1]
    needle = target.params_sha256.encode()
    at = -1
    for k in range(len(data) // PAGE - 1, 0, -1):
        page = data[k * PAGE:(k + 1) * PAGE]
        if needle in page and b'lift' in page:
            at = k * PAGE + page.index(needle) + 10
            break
    assert at > 0
    data[at] = ord('f') if data[at] != ord('f') else ord('e')
    path.write_bytes(bytes(data))
    with ProductionLog(path, machine=MACHINE, params_sha256=SHA) as log:
        problem = log.verify().problem
    assert problem is not None and 'edited' in problem.reason


def raw(path: Path, *statements: str) -> None:
    db = sqlite3.connect(path, isolation_level=None)
    try:
        for s in statements:
            db.execute(s)
    finally:
        db.close()


@pytest.fixture()
def sample_log(tmp_path: Path) -> Path:
    path = tmp_path / 'production.db'
    log = fill(path, 10)
    log.set_target(31000.0)
    log.add_lift(2000.0, 2004.0, 850.0, gross_kg=930.0, tare_kg=80.0, sigma_kg=4.0,
                 flags=['tare_on', 'partial'], partial=True)
    log.close()
    return path


def test_untouched_log_verifies(sample_log: Path) -> None:
    with ProductionReader(sample_log) as r:
        result = r.verify()
        assert result.ok and result.problem is None
        assert result.records == 1 + 10 + 2 * 2 + 1 + 1
        rows = r._db.execute('SELECT hash FROM record ORDER BY seq DESC LIMIT 1').fetchone()
        assert result.head == rows[0]


def test_edited_mass_is_named(sample_log: Path) -> None:
    raw(sample_log, "UPDATE record SET mass_kg = mass_kg + 100 WHERE kind = 'lift' "
                    "AND truck = 2 AND lift = 2")
    with ProductionReader(sample_log) as r:
        seq = r._db.execute("SELECT seq FROM record WHERE truck = 2 AND lift = 2").fetchone()[0]
        problem = r.verify().problem
    assert problem is not None and problem.seq == seq
    assert 'lift 2 of truck 2' in str(problem) and 'edited' in str(problem)


def test_edited_hash_and_foreign_values_are_named(sample_log: Path) -> None:
    raw(sample_log, "UPDATE record SET flags = 'oops' WHERE seq = 4")
    with ProductionReader(sample_log) as r:
        assert r.verify().problem.seq == 4
    raw(sample_log, "UPDATE record SET mass_kg = 'heavy' WHERE seq = 3")
    with ProductionReader(sample_log) as r:
        problem = r.verify().problem
        assert problem.seq == 3 and 'mass_kg is not a number' in problem.reason
        with pytest.raises(ProductionLogError, match='records verify'):
            r.trucks()


def test_deleted_row_is_named(sample_log: Path) -> None:
    raw(sample_log, 'DELETE FROM record WHERE seq = 7')
    with ProductionReader(sample_log) as r:
        problem = r.verify().problem
    assert problem is not None and problem.seq == 7
    assert 'removed' in problem.reason and 'record 8 follows record 6' in problem.reason


def test_deleted_and_renumbered_rows_are_named(sample_log: Path) -> None:
    raw(sample_log, 'DELETE FROM record WHERE seq = 5',
        'UPDATE record SET seq = seq - 1 WHERE seq > 5')
    with ProductionReader(sample_log) as r:
        problem = r.verify().problem
    assert problem is not None and problem.seq == 5
    assert 'not written after record 4' in problem.reason


def test_swapped_rows_are_named(sample_log: Path) -> None:
    raw(sample_log, 'UPDATE record SET seq = -1 WHERE seq = 9',
        'UPDATE record SET seq = 9 WHERE seq = 10', 'UPDATE record SET seq = 10 WHERE seq = -1')
    with ProductionReader(sample_log) as r:
        problem = r.verify().problem
    assert problem is not None and problem.seq == 9 and 'moved' in problem.reason


def test_first_record_removed_is_named(sample_log: Path) -> None:
    raw(sample_log, 'DELETE FROM record WHERE seq = 1')
    with ProductionReader(sample_log) as r:
        problem = r.verify().problem
    assert problem.seq == 1 and 'removed' in problem.reason


def test_chain_hash_covers_every_column_and_the_previous_hash(sample_log: Path) -> None:
    with ProductionReader(sample_log) as r:
        row = r._db.execute('SELECT * FROM record WHERE seq = 1').fetchone()
    values = {k: row[k] for k in row.keys() if k not in ('seq', 'hash')}
    assert row['prev_hash'] == GENESIS
    assert chain_hash(GENESIS, values) == row['hash']
    for key in values:
        changed = dict(values)
        changed[key] = 'x' if not isinstance(values[key], str) else values[key] + 'x'
        assert chain_hash(GENESIS, changed) != row['hash'], key
    assert chain_hash('1' * 64, values) != row['hash']


def test_every_record_carries_version_and_parameter_hash(tmp_path: Path) -> None:
    params = tmp_path / 'params.yaml'
    params.write_text('/**:\n  ros__parameters: {}\n')
    sha = file_sha256(params)
    assert len(sha) == 64
    path = tmp_path / 'production.db'
    with ProductionLog(path, machine=MACHINE, params_sha256=sha) as log:
        log.add_lift(1.0, 5.0, 100.0)
        log.set_target(5.0)
        log.close_truck()
    db = sqlite3.connect(path)
    assert db.execute('SELECT DISTINCT version, params_sha256 FROM record').fetchall() == \
        [(__version__, sha)]
    assert db.execute('PRAGMA journal_mode').fetchone()[0] == 'wal'
    db.close()


def test_writer_is_durable_by_configuration(tmp_path: Path) -> None:
    with ProductionLog(tmp_path / 'production.db', machine=MACHINE, params_sha256=SHA) as log:
        assert log._db.execute('PRAGMA journal_mode').fetchone()[0] == 'wal'
        assert log._db.execute('PRAGMA synchronous').fetchone()[0] == 2
        t = time.perf_counter()
        for k in range(50):
            log.add_lift(10.0 * k, 10.0 * k + 4.0, 600.0)
        per_lift_ms = (time.perf_counter() - t) / 50 * 1e3
    print(f'\nadd_lift: {per_lift_ms:.2f} ms a lift, fsync included')


def test_same_lift_offered_again_is_not_written(tmp_path: Path) -> None:
    with ProductionLog(tmp_path / 'production.db', machine=MACHINE, params_sha256=SHA) as log:
        first = log.add_lift(1000.25, 1004.5, 812.0, sigma_kg=5.0)
        again = log.add_lift(1000.25 + 1e-9, 1004.5, 999.0)
        other_method = log.add_lift(1000.25, 1004.5, 805.0, method='analytical')
        assert first.written and not again.written and other_method.written
        assert again.lift == first.lift and again.lift.mass_kg == 812.0
        assert log.add_lift(1000.26, 1004.5, 812.0).written
        assert [lift.number for lift in log.restore().lifts] == [1, 2, 3]
        log.close_truck()
        assert log.add_lift(1000.25, 1004.5, 812.0).written, 'another truck, another lift'


def test_restore_after_reopen(tmp_path: Path) -> None:
    path = tmp_path / 'production.db'
    with fill(path, 6) as log:
        log.set_target(12345.0)
    with ProductionLog(path, machine='other', params_sha256=SHA, target_kg=1.0) as log:
        truck = log.restore()
        assert (truck.number, truck.target_kg, truck.machine) == (2, 12345.0, MACHINE)
        assert [lift.mass_kg for lift in truck.lifts] == [504.0, 505.0]
        assert truck.total_kg == 1009.0 and truck.remaining_kg == 12345.0 - 1009.0
        new = log.close_truck()
        assert (new.number, new.target_kg, new.machine, new.lifts) == (3, 12345.0, 'other', ())
        trucks = log.trucks()
        assert [t.number for t in trucks] == [1, 2, 3]
        assert trucks[1].closed_at is not None and trucks[2].closed_at is None


def test_overloaded_truck(tmp_path: Path) -> None:
    with ProductionLog(tmp_path / 'p.db', machine=MACHINE, params_sha256=SHA,
                       target_kg=1000.0) as log:
        log.add_lift(1.0, 5.0, 600.0)
        assert not log.restore().overloaded
        log.add_lift(11.0, 15.0, 600.0)
        assert log.restore().overloaded and log.restore().remaining_kg == -200.0
        log.set_target(0.0)
        assert not log.restore().overloaded and log.restore().remaining_kg is None


def test_bad_values_are_refused_without_a_record(tmp_path: Path) -> None:
    with ProductionLog(tmp_path / 'p.db', machine=MACHINE, params_sha256=SHA) as log:
        for kwargs, word in [({'mass_kg': float('nan')}, 'mass_kg'),
                             ({'end_s': 0.5}, 'end_s'), ({'method': ''}, 'method'),
                             ({'flags': 'tare_on'}, 'flags'), ({'sigma_kg': 'x'}, 'sigma_kg')]:
            args = {'start_s': 1.0, 'end_s': 5.0, 'mass_kg': 100.0, **kwargs}
            with pytest.raises(ValueError, match=word):
                log.add_lift(**args)
        with pytest.raises(ValueError, match='target_kg'):
            log.set_target(-1.0)
        assert log.verify().records == 1
    with pytest.raises(ValueError, match='params_sha256'):
        ProductionLog(tmp_path / 'q.db', machine=MACHINE, params_sha256='abc')


def test_open_errors_are_one_line(tmp_path: Path) -> None:
    text = tmp_path / 'notes.txt'
    text.write_text('not a database at all, but long enough to have a header' * 10)
    other = tmp_path / 'other.db'
    raw(other, 'CREATE TABLE t (x)')
    ro = tmp_path / 'ro'
    ro.mkdir()
    cases = {text: 'not a production log', other: 'another sqlite database',
             tmp_path: 'is a folder', ro / 'production.db': 'cannot'}
    os.chmod(ro, 0o555)
    try:
        for path, words in cases.items():
            if path.parent == ro and os.geteuid() == 0:
                continue
            with pytest.raises(ProductionLogError) as err:
                ProductionLog(path, machine=MACHINE, params_sha256=SHA)
            assert words in str(err.value) and '\n' not in str(err.value), path
    finally:
        os.chmod(ro, 0o755)
    with pytest.raises(ProductionLogError, match='no such production log'):
        ProductionReader(tmp_path / 'missing.db')
    empty = tmp_path / 'empty.db'
    empty.touch()
    with pytest.raises(ProductionLogError, match='an empty file'):
        ProductionReader(empty)
    blocker = tmp_path / 'file'
    blocker.write_text('x')
    unwritable = [blocker / 'sub' / 'production.db']
    if Path('/sys/kernel').is_dir():
        unwritable.append(Path('/sys/production.db'))
    for path in unwritable:
        with pytest.raises(ProductionLogError, match='cannot write here') as err:
            ProductionLog(path, machine=MACHINE, params_sha256=SHA)
        assert '\n' not in str(err.value)


def test_read_only_file_is_refused_at_open(tmp_path: Path) -> None:
    path = tmp_path / 'production.db'
    fill(path, 2).close()
    os.chmod(path, 0o444)
    if os.access(path, os.W_OK):
        pytest.skip('running as root: file modes do not stop writes')
    with pytest.raises(ProductionLogError, match='cannot'):
        ProductionLog(path, machine=MACHINE, params_sha256=SHA)


def test_second_writer_is_refused(tmp_path: Path) -> None:
    path = tmp_path / 'production.db'
    with ProductionLog(path, machine=MACHINE, params_sha256=SHA):
        with pytest.raises(ProductionLogError, match='in use by another writer'):
            ProductionLog(path, machine=MACHINE, params_sha256=SHA)
        with ProductionReader(path) as r:
            assert r.verify().ok
    with ProductionLog(path, machine=MACHINE, params_sha256=SHA) as log:
        assert log.restore().number == 1


def test_default_log_path(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv('ROS_HOME', str(tmp_path / 'roshome'))
    assert default_log_path() == tmp_path / 'roshome' / 'excavator_payload' / 'production.db'
    monkeypatch.delenv('ROS_HOME')
    monkeypatch.setenv('HOME', str(tmp_path / 'home'))
    assert default_log_path() == tmp_path / 'home' / '.ros' / 'excavator_payload' / 'production.db'
