"""`excavator-payload records`: read a weigher's production log of trucks and lifts.

    records list     trucks and their lifts
    records export   one CSV row per lift (columns below)
    records summary  the shift summary: trucks, lifts, tonnes, mean lift, overloaded trucks
    records verify   walk the hash chain; exit 1 at the first record edited, removed or moved
    records salvage  copy what is readable of a damaged log into a new file

The log is `--log PATH`, by default `$ROS_HOME/excavator_payload/production.db`
(`~/.ros/...` without ROS_HOME). It is only read, never changed, and can be read while
the weigher writes it. Times of day are the computer's local time (TZ); `--day YYYY-MM-DD`
keeps the lifts written on that day (00:00 to 24:00 local) and the trucks they went onto.

CSV columns of `records export`, one row per lift, in this order:

    truck            truck number (1, 2, ... across the log)
    lift             lift number within its truck (1, 2, ...)
    written_at       wall time the lift was recorded, ISO 8601 with the UTC offset
    start_s, end_s   bounds of the weighed interval, bag/ROS time [s]
    mass_kg          net load of the lift [kg] (carry-back removed when the tare is on)
    gross_kg         gross load [kg], empty when not given
    tare_kg          carry-back tare [kg], empty when not given
    sigma_kg         1-sigma uncertainty [kg], empty when not given
    method           weighing method (least_squares, analytical)
    partial          true for a partial bucket, else false
    flags            the lift's flags, separated by ';'
    truck_target_kg  the truck's target [kg] (0 = none)
    truck_total_kg   the truck's total over all its lifts [kg]
    truck_opened_at  wall time the truck was opened, ISO 8601
    truck_closed_at  wall time the truck was closed, ISO 8601, empty while in progress
    machine          machine name of the truck
    version          excavator_payload version that weighed the lift
    params_sha256    sha256 of the parameter file it was weighed with
    record           the lift's record number in the log
    hash             the lift's chained record hash
"""
from __future__ import annotations

import argparse
import csv
import datetime as dt
import os
import re
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TextIO

from excavator_payload.commands.common import positive_int, writable_file
from excavator_payload.errors import UserError
from excavator_payload.production import (
    LiftRecord,
    ProductionLogError,
    ProductionReader,
    TruckRecord,
    default_log_path,
    salvage,
)

CSV_COLUMNS = ('truck', 'lift', 'written_at', 'start_s', 'end_s', 'mass_kg', 'gross_kg', 'tare_kg',
               'sigma_kg', 'method', 'partial', 'flags', 'truck_target_kg', 'truck_total_kg',
               'truck_opened_at', 'truck_closed_at', 'machine', 'version', 'params_sha256',
               'record', 'hash')

EXAMPLES = {
    'list': 'excavator-payload records list --day 2026-05-09\n'
            '  excavator-payload records list --log /data/production.db --truck 12',
    'export': 'excavator-payload records export --csv lifts.csv --day 2026-05-09\n'
              '  excavator-payload records export --csv - | head',
    'summary': 'excavator-payload records summary --day 2026-05-09',
    'verify': 'excavator-payload records verify --log production.db\n'
              '  excavator-payload records verify --head HASH  (a head noted on an earlier day)',
    'salvage': 'excavator-payload records salvage --log production.db -o salvaged.db\n'
               '  (then stop the weigher, keep production.db aside, put salvaged.db in its place)',
}


_Formatter = argparse.RawDescriptionHelpFormatter


def _day(text: str) -> dt.date:
    try:
        if re.fullmatch(r'\d{4}-\d{2}-\d{2}', text):
            return dt.date.fromisoformat(text)
    except ValueError:
        pass
    raise argparse.ArgumentTypeError(f'not a date YYYY-MM-DD: {text!r}')


def _sha(text: str) -> str:
    t = text.strip().lower()
    if len(t) != 64 or any(c not in '0123456789abcdef' for c in t):
        raise argparse.ArgumentTypeError(f'not a record hash (64 hex digits): {text!r}')
    return t


def register(sub: argparse._SubParsersAction, help: str) -> None:
    p = sub.add_parser('records', help=help,
                       description=__doc__.split('\n\n')[0] + '\n\n' + __doc__.split('\n\n')[1],
                       epilog='examples:\n  ' + '\n  '.join(e.splitlines()[0] for e in
                                                          EXAMPLES.values()),
                       formatter_class=_Formatter)
    log = argparse.ArgumentParser(add_help=False)
    log.add_argument('--log', metavar='PATH', help=f'the production log (default: {_default()})')
    day = argparse.ArgumentParser(add_help=False)
    day.add_argument('--day', type=_day, metavar='YYYY-MM-DD',
                     help='only the lifts written on that day (local time) and their trucks')
    truck = argparse.ArgumentParser(add_help=False)
    truck.add_argument('--truck', type=positive_int('a truck number (1, 2, ...)'), metavar='N',
                       help='only truck N')
    rs = p.add_subparsers(dest='records_command', metavar='COMMAND')
    rs.required = True

    def command(name: str, helptext: str, description: str, parents: Sequence,
                run: Callable[[argparse.Namespace], int]) -> argparse.ArgumentParser:
        c = rs.add_parser(name, help=helptext, description=description, parents=list(parents),
                          epilog='example:\n  ' + EXAMPLES[name], formatter_class=_Formatter)
        c.set_defaults(run=_piped(run))
        return c

    command('list', 'trucks and their lifts', 'Print each truck (opened, closed, target, '
            'machine) and its lifts (time, weighed interval, mass, 1-sigma, method, flags).',
            (log, day, truck), run_list)
    export = command('export', 'one CSV row per lift', 'Write one CSV row per lift, with a '
                     'header row. Columns:\n\n' + _columns_help(), (log, day, truck), run_export)
    export.add_argument('--csv', required=True, metavar='FILE', help="CSV file to write ('-': "
                        'standard output)')
    command('summary', 'the shift summary', 'Trucks loaded, lifts, tonnes, mean lift, overloaded '
            'trucks (total above a non-zero target), and one line per truck. With --day, the '
            "day's lifts; a truck is overloaded by its whole total.", (log, day), run_summary)
    verify = command('verify', 'check the hash chain', 'Walk the hash chain from the first '
                     'record. Exit 1 naming the first record edited, removed or moved; exit 0 '
                     'with one line (records, head hash) otherwise. The chain cannot show records '
                     'dropped from the end: note the head hash and check it later with --head.',
                     (log,), run_verify)
    verify.add_argument('--head', type=_sha, metavar='HASH',
                        help='a head hash noted earlier: its record must still be in the log')
    salv = command('salvage', 'copy a damaged log', 'Copy every record that can still be read '
                   'from a damaged log (one the weigher refuses to open) into a new file, '
                   'records and hashes unchanged, and name the records lost.', (log,),
                   run_salvage)
    salv.add_argument('-o', '--out', required=True, metavar='NEW.db', help='the new log to write')


def _piped(run: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """`run`, quiet when its reader goes away (`records export --csv - | head`)."""
    def wrapped(args: argparse.Namespace) -> int:
        try:
            return run(args)
        except BrokenPipeError:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            return 0
    return wrapped


def _columns_help() -> str:
    doc = __doc__.split('in this order:\n\n', 1)[1]
    return '\n'.join(line[4:] for line in doc.splitlines() if line.startswith('    '))


def _default() -> str:
    try:
        return str(default_log_path())
    except RuntimeError:
        return '$ROS_HOME/excavator_payload/production.db'


def _log_path(args: argparse.Namespace) -> Path:
    if args.log:
        return Path(args.log).expanduser()
    try:
        return default_log_path()
    except RuntimeError:
        raise UserError('no home folder to find the default log in: name it with --log',
                        exit_code=2) from None


def _reader(args: argparse.Namespace) -> ProductionReader:
    path = _log_path(args)
    try:
        return ProductionReader(path)
    except ProductionLogError as exc:
        hint = '' if args.log else ' (the default log; name another with --log)'
        raise UserError(f'{exc}{hint}') from None


def _trucks(args: argparse.Namespace) -> tuple[list[TruckRecord], dict[int, float]]:
    """The trucks the filters keep, each with only the lifts they keep, and each truck's total
    over all its lifts (what overloads it, whatever the day)."""
    day = getattr(args, 'day', None)
    lo, hi = _day_bounds(day) if day is not None else (0.0, 0.0)
    with _reader(args) as log:
        try:
            trucks = log.trucks([args.truck] if getattr(args, 'truck', None) else None,
                                (lo, hi) if day is not None else None)
        except ProductionLogError as exc:
            raise UserError(str(exc)) from None
    totals = {t.number: t.total_kg for t in trucks}
    if day is None:
        return trucks, totals
    out = []
    for t in trucks:
        lifts = tuple(lift for lift in t.lifts if lo <= lift.written_at < hi)
        if lifts or lo <= t.opened_at < hi:
            out.append(_with_lifts(t, lifts))
    return out, totals


def _with_lifts(t: TruckRecord, lifts: tuple[LiftRecord, ...]) -> TruckRecord:
    return TruckRecord(t.number, t.opened_at, t.closed_at, t.target_kg, t.machine, lifts)


def _day_bounds(day: dt.date) -> tuple[float, float]:
    """Local midnight to the next local midnight, as epoch seconds (right across DST)."""
    start = dt.datetime(day.year, day.month, day.day)
    return start.timestamp(), (start + dt.timedelta(days=1)).timestamp()


def _iso(t: float | None) -> str:
    if t is None:
        return ''
    return dt.datetime.fromtimestamp(t).astimezone().isoformat(timespec='seconds')


def _clock(t: float) -> str:
    return dt.datetime.fromtimestamp(t).strftime('%Y-%m-%d %H:%M:%S')


def _kg(x: float | None, digits: int = 1) -> str:
    return '' if x is None else f'{x:.{digits}f}'


def run_list(args: argparse.Namespace) -> int:
    trucks, totals = _trucks(args)
    if not trucks:
        sys.stdout.write('no trucks\n')
        return 0
    for t in trucks:
        closed = f'closed {_clock(t.closed_at)}' if t.closed_at is not None else 'in progress'
        target = f'target {t.target_kg:.0f} kg' if t.target_kg > 0 else 'no target'
        print(f'truck {t.number}  opened {_clock(t.opened_at)}  {closed}  {target}  '
              f'machine {t.machine}')
        if t.lifts:
            print(f'  {"lift":>4}  {"written":<19}  {"start [s]":>15}  {"end [s]":>15}  '
                  f'{"mass [kg]":>10}  {"1σ [kg]":>8}  method, flags')
        for lift in t.lifts:
            flags = ', '.join((*(('partial',) if lift.partial and 'partial' not in lift.flags
                                 else ()), *lift.flags))
            print(f'  {lift.number:>4}  {_clock(lift.written_at):<19}  {lift.start_s:>15.3f}  '
                  f'{lift.end_s:>15.3f}  {lift.mass_kg:>10.1f}  {_kg(lift.sigma_kg):>8}  '
                  f'{lift.method}{", " + flags if flags else ""}')
        total = totals[t.number]
        over = '  OVERLOADED' if t.target_kg > 0 and total > t.target_kg else ''
        shown = f'{len(t.lifts)} lifts {t.total_kg:.1f} kg'
        whole = f' (of {total:.1f} kg in all)' if abs(total - t.total_kg) > 1e-9 else ''
        remaining = (f', remaining {t.target_kg - total:.1f} kg' if t.target_kg > 0
                     and t.closed_at is None else '')
        print(f'  {shown}{whole}{remaining}{over}')
    return 0


def run_export(args: argparse.Namespace) -> int:
    if args.csv != '-':
        writable_file(args.csv)
    trucks, totals = _trucks(args)
    if args.csv == '-':
        n = _write_csv(sys.stdout, trucks, totals)
    else:
        try:
            with open(args.csv, 'w', newline='', encoding='utf-8') as f:
                n = _write_csv(f, trucks, totals)
        except OSError as exc:
            raise UserError(f'{args.csv}: cannot write ({exc.strerror})') from None
        sys.stderr.write(f'wrote {n} lifts of {len(trucks)} trucks to {args.csv}\n')
    return 0


def _write_csv(f: TextIO, trucks: list[TruckRecord], totals: dict[int, float]) -> int:
    w = csv.writer(f, lineterminator='\n')
    w.writerow(CSV_COLUMNS)
    n = 0
    for t in trucks:
        for lift in t.lifts:
            w.writerow((t.number, lift.number, _iso(lift.written_at), repr(lift.start_s),
                        repr(lift.end_s), repr(lift.mass_kg), _num(lift.gross_kg),
                        _num(lift.tare_kg), _num(lift.sigma_kg), lift.method,
                        'true' if lift.partial else 'false', ';'.join(lift.flags),
                        repr(t.target_kg), repr(totals[t.number]), _iso(t.opened_at),
                        _iso(t.closed_at), t.machine, lift.version, lift.params_sha256,
                        lift.seq, lift.hash))
            n += 1
    return n


def _num(x: float | None) -> str:
    return '' if x is None else repr(x)


def run_summary(args: argparse.Namespace) -> int:
    kept, totals = _trucks(args)
    trucks = [t for t in kept if t.lifts]
    lifts = [lift for t in trucks for lift in t.lifts]
    tonnes = sum(lift.mass_kg for lift in lifts) / 1000.0
    over = [t.number for t in trucks if t.target_kg > 0 and totals[t.number] > t.target_kg]
    overloaded = set(over)
    when = args.day.isoformat() if args.day else 'whole log'
    tz = dt.datetime.now().astimezone().strftime('%Z, UTC%z')
    tz = tz.split(',')[0] if tz.startswith('UTC,') else tz
    print(f'shift summary: {when} (local time {tz})')
    print(f'  trucks            {len(trucks)}'
          f'{f" ({sum(t.in_progress for t in trucks)} in progress)" if trucks else ""}')
    partial = sum(lift.partial for lift in lifts)
    print(f'  lifts             {len(lifts)}{f" ({partial} partial)" if partial else ""}')
    print(f'  tonnes            {tonnes:.2f} t')
    mean = f'{1000.0 * tonnes / len(lifts):.0f} kg' if lifts else '—'
    print(f'  mean lift         {mean}')
    print(f'  overloaded trucks {len(over)}'
          + (f' ({", ".join(str(n) for n in over)})' if over else ''))
    if lifts:
        first = min(lift.written_at for lift in lifts)
        last = max(lift.written_at for lift in lifts)
        print(f'  first lift        {_clock(first)}')
        print(f'  last lift         {_clock(last)}')
        print(f'  {"truck":>5}  {"lifts":>5}  {"tonnes":>8}  {"target t":>8}  status')
        for t in trucks:
            target = f'{t.target_kg / 1000.0:.2f}' if t.target_kg > 0 else '—'
            status = ['in progress' if t.in_progress else 'closed']
            if t.number in overloaded:
                status.append(f'OVERLOADED by {(totals[t.number] - t.target_kg):.0f} kg')
            print(f'  {t.number:>5}  {len(t.lifts):>5}  {t.total_kg / 1000.0:>8.2f}  '
                  f'{target:>8}  {", ".join(status)}')
    return 0


def run_verify(args: argparse.Namespace) -> int:
    with _reader(args) as log:
        result = log.verify()
        if result.problem is not None:
            raise UserError(f'{log.path}: {result.problem}', exit_code=1)
        if args.head is not None:
            seq = log.find_hash(args.head)
            if seq is None:
                raise UserError(f'{log.path}: no record has the head hash {args.head[:12]}… '
                                'noted earlier: records removed from the end, or the log '
                                'rewritten', exit_code=1)
        path = log.path
    anchor = f', passes through {args.head[:12]}… (record {seq})' if args.head else ''
    print(f'OK: {path}: {result.records} records, chain intact{anchor}; head {result.head}')
    return 0


def run_salvage(args: argparse.Namespace) -> int:
    try:
        result = salvage(_log_path(args), args.out)
    except ProductionLogError as exc:
        raise UserError(str(exc)) from None
    lost = _ranges(result.lost)
    more = '; records past these may be lost as well (the index is damaged too)' \
        if result.lost_tail else ''
    print(f'copied {result.copied} records to {result.out}; '
          f'{"lost: " + lost if lost else "none lost"}{more}')
    if result.lost:
        print(f'`records verify --log {result.out}` will name record {result.lost[0]} as removed; '
              'stop the weigher, keep the damaged file, put the new one in its place')
    return 0


def _ranges(numbers: Sequence[int]) -> str:
    out: list[str] = []
    for n in numbers:
        if out and out[-1].split('-')[-1] == str(n - 1):
            out[-1] = f'{out[-1].split("-")[0]}-{n}'
        else:
            out.append(str(n))
    return ', '.join(f'record{"s" if "-" in r else ""} {r}' for r in out)
