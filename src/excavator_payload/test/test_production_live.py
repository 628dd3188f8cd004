"""The production log behind the live estimator: written before publishing, restored after kill -9.

- Over DDS (`payload_pipeline` as a child process on a private ROS_DOMAIN_ID, the cycles bag
  replayed at 2x with /clock): the first 45 s of the bag, the pipeline killed with SIGKILL right
  after its first lift report arrives; restarted on the same log it reports the truck restored
  (/diagnostics WARN) with the log's total; then the whole bag replayed: the lifts the log holds
  are not published again, the others are, and the log holds exactly the lifts published.
- 50 kills: the estimator's own code (`PayloadEstimator._publish_lift`, `_on_reset`, its
  restore at start) in a child process that offers synthetic lifts quickly, one truck closed every
  five lifts, killed with SIGKILL at random moments; a test hook in the child (not in the suite)
  sleeps inside each write transaction, after the record's INSERT and before its COMMIT, so that
  many kills land mid-write. What it does not cover: the signal path (the DDS test above does).
- In process: an unwritable log location is an ERROR naming the file, and the node still weighs.
"""
from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from bag_cuts import first_seconds
from excavator_payload.live.processes import NodeProcesses, private_domain
from excavator_payload.live.replay import BagReplay
from excavator_payload.bags import Topics
from excavator_payload.nodes.diagnostics import ERROR, key_values, level_name
from excavator_payload.production import ProductionReader
from test_nodes_pipeline import CYCLES, MACHINE, NODE_NAMES, InProcess, Listener

pytestmark = [pytest.mark.dds, pytest.mark.slow]

ESTIMATOR = 'excavator_payload/payload_estimator'
RATE = 2.0
"""Replay speed over DDS (4x drops a lift to an input gap now and then on a busy 2-core machine)."""


def log_lifts(path: Path) -> list:
    with ProductionReader(path) as reader:
        assert reader.verify().ok
        return [lift for truck in reader.trucks() for lift in truck.lifts]


def wait_for(predicate, timeout: float, step: float = 0.05) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(step)
    return False


# --- over DDS: the pipeline killed after a lift, restarted, the bag replayed ---------------------

@pytest.fixture(scope='module')
def killed_and_restarted(params_yaml: Path, tmp_path_factory: pytest.TempPathFactory) -> dict:
    work = tmp_path_factory.mktemp('production_live')
    log = work / 'production.db'
    first = first_seconds(CYCLES, work / 'first_45s', 45.0)
    domain = private_domain(131)
    out: dict = {'log': log}
    listener = Listener(domain)
    try:
        nodes = NodeProcesses(MACHINE, params_yaml, domain, pipeline=True, sim_time=True, production_log=log)
        try:
            nodes.start()
            assert listener.wait_for_nodes(NODE_NAMES), nodes.output()
            replay = BagReplay(listener.node, first, RATE)
            assert replay.wait_for_subscribers(30.0), nodes.output()
            player = threading.Thread(target=replay.play, daemon=True)
            player.start()
            got = wait_for(lambda: len(listener.reports) >= 1, 45.0 / RATE + 20.0, step=0.005)
            os.kill(nodes.pids[0], signal.SIGKILL)  # right after the first lift was published
            nodes.procs[0].wait(10)
            assert got, nodes.output()
            player.join(60.0)
            out['first_reports'] = list(listener.reports)
        finally:
            nodes.close()
        out['log_after_kill'] = log_lifts(log)
        listener.latest.clear()
        n_status = len(listener.statuses)
        nodes = NodeProcesses(MACHINE, params_yaml, domain, pipeline=True, sim_time=True, production_log=log)
        try:
            nodes.start()
            assert listener.wait_for_nodes(NODE_NAMES), nodes.output()
            assert wait_for(lambda: len(listener.statuses) > n_status, 10.0), nodes.output()
            out['restored_diagnostics'] = listener.latest[ESTIMATOR]
            out['restored_status'] = listener.statuses[-1]
            n_reports = len(listener.reports)
            replay = BagReplay(listener.node, CYCLES, RATE)
            assert replay.wait_for_subscribers(30.0), nodes.output()
            sent = replay.play()
            listener.wait_settled(sent[Topics().pressures])
            out['second_reports'] = list(listener.reports[n_reports:])
            out['final_status'] = listener.statuses[-1]
            out['final_diagnostics'] = listener.latest[ESTIMATOR]
            out['output'] = nodes.output()
        finally:
            nodes.close()
    finally:
        listener.close()
    out['log_final'] = log_lifts(log)
    return out


def test_lifts_published_are_the_lifts_logged(killed_and_restarted: dict, offline_lifts: list[float]) -> None:
    run = killed_and_restarted
    published = run['first_reports'] + run['second_reports']
    logged = run['log_final']
    assert 3 <= len(logged) <= len(offline_lifts) == 4
    assert [(r.truck_number, r.lift_number, r.mass_kg) for r in published] == \
        [(lift.truck, lift.number, lift.mass_kg) for lift in logged]
    for report, lift in zip(published, logged, strict=True):
        assert report.start.sec + report.start.nanosec * 1e-9 == pytest.approx(lift.start_s, abs=1e-6)
        assert lift.method == 'least_squares' and lift.params_sha256 != ''


def test_kill_9_after_a_lift_restores_the_truck(killed_and_restarted: dict) -> None:
    run = killed_and_restarted
    before = run['log_after_kill']
    k = len(before)
    assert k >= 1 and [lift.mass_kg for lift in before] == [r.mass_kg for r in run['first_reports']]
    status = run['restored_diagnostics']
    total = sum(lift.mass_kg for lift in before)
    assert level_name(status) == 'WARN', status.message
    assert f'restored truck 1, {k} lifts, {total:.1f} kg' in status.message
    assert key_values(status)['restored_lifts'] == str(k)
    truck = run['restored_status']
    assert truck.truck_number == 1 and truck.lifts == k
    assert truck.total_kg == pytest.approx(total, rel=1e-12)


def test_replayed_lifts_are_not_published_again(killed_and_restarted: dict) -> None:
    run = killed_and_restarted
    k = len(run['log_after_kill'])
    second = run['second_reports']
    assert second and [r.lift_number for r in second] == list(range(k + 1, k + 1 + len(second)))
    assert {r.mass_kg for r in second}.isdisjoint(lift.mass_kg for lift in run['log_after_kill'])
    again = int(key_values(run['final_diagnostics'])['lifts_already_logged'])
    assert again >= 1 and 'in the production log' in run['output'] and 'not published again' in run['output']
    final = run['final_status']
    assert final.lifts == len(run['log_final'])
    assert final.total_kg == pytest.approx(sum(lift.mass_kg for lift in run['log_final']), rel=1e-12)
    assert 'restored' not in run['final_diagnostics'].message


# --- 50 kills of the estimator's logging code at random moments ----------------------------------

LIFTS_PER_TRUCK = 5
KILLS = 50


def plan_lift(g: int) -> tuple[float, float, float]:
    """Start, end [s] and net mass [kg] of the plan's lift number g (0-based)."""
    start = 1_700_000_000.0 + 20.0 * g + 0.0125 * (g % 7)
    return start, start + 5.0 + 0.01 * (g % 3), 500.0 + 3.7 * g


def child(log: str, params: str, fd: int, seed: int) -> None:
    """The estimator in this process, its publishers writing markers to fd: 'R truck lifts total' once
    restored, 'W g' before lift g is handed to `_publish_lift`, 'P g truck lift' when it is published,
    'D g' when it was refused as logged already, 'C truck' after a reset. The hook sleeps 0-8 ms
    inside every write transaction (after the INSERT, before the COMMIT)."""
    import rclpy
    from rclpy.context import Context
    from std_srvs.srv import Trigger

    from excavator_payload import lifts, production
    from excavator_payload.nodes.payload_estimator import PayloadEstimator

    rng = random.Random(seed)
    insert = production.ProductionLog._insert

    def slow_insert(self, values):  # the test hook: a write transaction held open
        row = insert(self, values)
        time.sleep(rng.uniform(0.0, 0.008))
        return row

    production.ProductionLog._insert = slow_insert  # type: ignore[method-assign]
    say = lambda text: os.write(fd, f'{text}\n'.encode())  # noqa: E731
    context = Context()
    rclpy.init(args=[], context=context, domain_id=private_domain(141))
    node = PayloadEstimator(context=context, cli_args=['--ros-args', '--params-file', str(MACHINE),
                                                       '--params-file', params, '-p', f'production_log:={log}'])
    current: list[int] = [-1]
    node.lift_pub.publish = lambda _m: say(f'P {current[0]} {node.truck_number} {len(node.truck.lifts)}')
    truck = node.truck_number
    done = len(node.truck.lifts)
    say(f'R {truck} {done} {node.truck.total_kg!r}')
    g = (truck - 1) * LIFTS_PER_TRUCK + max(done - 2, 0)  # the last two offered again
    while True:
        if g >= truck * LIFTS_PER_TRUCK:
            node._on_reset(Trigger.Request(), Trigger.Response())
            truck = node.truck_number
            say(f'C {truck}')
            continue
        start, end, mass = plan_lift(g)
        current[0] = g
        dup = node.duplicates
        say(f'W {g}')
        node._publish_lift(lifts.Lift(start=start, end=end, mass_kg=mass, gross_kg=mass + 5.0, tare_kg=5.0,
                                      sigma_kg=4.0, sigma_random_kg=3.0, sigma_systematic_kg=2.6, tared=True))
        if node.duplicates > dup:
            say(f'D {g}')
        g += 1


def test_50_kills_lose_and_duplicate_no_lift(params_yaml: Path, tmp_path: Path) -> None:
    log = tmp_path / 'production.db'
    rng = random.Random(2026)
    published: dict[int, tuple[int, int]] = {}  # g -> (truck, lift number)
    mid_write = after_publish = refused = 0
    expected_restore: tuple[int, int, float] | None = None
    t0 = time.perf_counter()
    err = open(tmp_path / 'child.err', 'w')  # noqa: SIM115 - the children's stderr, for a failure
    for run in range(KILLS):
        read_fd, write_fd = os.pipe()
        p = subprocess.Popen([sys.executable, __file__, 'child', str(log), str(params_yaml), str(write_fd),
                              str(run)], pass_fds=(write_fd,), env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)),
                             stderr=err, stdout=subprocess.DEVNULL)
        os.close(write_fd)
        reader = os.fdopen(read_fd)
        first = reader.readline().split()
        assert first and first[0] == 'R', f'run {run}: the child did not start: {(tmp_path / "child.err").read_text()[-2000:]}'
        truck, done, total = int(first[1]), int(first[2]), float(first[3])
        if expected_restore is not None:
            assert (truck, done) == expected_restore[:2], f'run {run}: restored {first}, log {expected_restore}'
            assert total == pytest.approx(expected_restore[2], rel=1e-12)
        time.sleep(rng.uniform(0.0, 0.4))
        os.kill(p.pid, signal.SIGKILL)
        p.wait(10)
        markers = [line.split() for line in reader.read().splitlines()]
        reader.close()
        for m in markers:
            if m[0] == 'P':
                g = int(m[1])
                assert g not in published, f'run {run}: lift {g} published twice'
                published[g] = (int(m[2]), int(m[3]))
            refused += m[0] == 'D'
        in_flight = markers[-1][0] == 'W' if markers else False
        mid_write += in_flight
        after_publish += bool(markers) and markers[-1][0] == 'P'
        with ProductionReader(log) as r:
            result = r.verify()
            assert result.ok, f'run {run}: {result.problem}'
            trucks = r.trucks()
            current = r.current_truck()
        logged = {}
        for t in trucks:
            assert [lift.number for lift in t.lifts] == list(range(1, len(t.lifts) + 1)), f'run {run}'
            for lift in t.lifts:
                g = round((lift.start_s - 1_700_000_000.0) / 20.0)
                assert lift.mass_kg == plan_lift(g)[2] and g not in logged, f'run {run}: lift {g}'
                logged[g] = (t.number, lift.number)
        for g, where in published.items():
            assert logged.get(g) == where, f'run {run}: published lift {g} {where} is not in the log'
        unpublished = set(logged) - set(published)
        assert len(unpublished) <= 1, f'run {run}: logged, never published: {sorted(unpublished)}'
        if unpublished:  # written, killed before it was published: only the lift in flight
            assert in_flight and int(markers[-1][1]) in unpublished, f'run {run}'
            published.update({g: logged[g] for g in unpublished})  # it is in the truck from now on
        expected_restore = (current.number, len(current.lifts), current.total_kg)
    elapsed = time.perf_counter() - t0
    print(f'\n{KILLS} kills in {elapsed:.1f} s: {len(logged)} lifts logged on {len(trucks)} trucks, '
          f'{mid_write} kills while a lift was being written, {after_publish} right after a lift was '
          f'published, {refused} lifts offered again refused')
    assert len(logged) > KILLS
    assert mid_write >= 5 and refused > 0


# --- in process: no log, still weighing ------------------------------------------------------------

def test_unwritable_log_is_an_error_and_the_node_still_weighs(params_yaml: Path, tmp_path: Path) -> None:
    blocker = tmp_path / 'not_a_folder'
    blocker.write_text('a file where the log folder should be\n')
    path = blocker / 'production.db'
    bag = first_seconds(CYCLES, tmp_path / 'first_25s', 25.0)
    nodes = InProcess(params_yaml, private_domain(151), production_log=path)
    try:
        nodes.feed_bag(bag)
        extra = nodes.estimator.extra_status()
        assert extra.level == ERROR
        assert str(path) in extra.message and 'cannot write here' in extra.message
        assert key_values(nodes.estimator.health.status())['production_log_open'] == 'false'
        assert len(nodes.masses) > 1000 and len(nodes.lifts) == 1
        assert nodes.totals[-1] == pytest.approx(nodes.lifts[0])
    finally:
        nodes.close()


if __name__ == '__main__' and sys.argv[1:2] == ['child']:
    child(sys.argv[2], sys.argv[3], int(sys.argv[4]), int(sys.argv[5]))
