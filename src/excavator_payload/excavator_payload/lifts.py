"""Dig → lift and swing → dump: one weight per bucketful, and the truck's total.

A streaming state machine over blocks of samples (BLOCK samples, 50 ms at
200 Hz), fed the per-sample load terms Δτ and y (estimation.py). It runs the
same way over a whole bag offline and block by block in the payload
estimator node.

- Contact (digging, the bucket on the ground): the τ23 and τ34 rows, each
  solved for the load over a short window, disagree — a force at the tip
  loads the two joints in different proportions than a mass in the bucket.
- Lift: free space, with the short-window mass above `on_kg` for `confirm_s`.
  Its samples accumulate from the start of that run. When the lift is closed, its ends are trimmed to where the
  short-window mass has settled within `settle_fraction` of the lift's
  median (the tail of the dig and the start of the dump are not weighed),
  and weighed with the samples' weights (estimation.sample_weights: a
  cylinder holding friction at rest makes a sample less trustworthy).
- Top-up: contact during a lift (digging again) starts its weighing afresh:
  the load that is dumped is the one weighed.
- Dump: the short-window mass falls below `dump_fraction` of the lift's own
  estimate. The lift is weighed by least squares over
  its samples up to `guard_s` before the fall began, and reported once.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

BLOCK = 10


@dataclass(frozen=True)
class LiftConfig:
    """Thresholds of the detector (SI units)."""

    on_kg: float = 120.0
    confirm_s: float = 1.0
    dump_fraction: float = 0.5
    contact_kg: float = 500.0
    short_s: float = 0.5
    start_guard_s: float = 0.25
    settle_fraction: float = 0.03
    settle_kg: float = 25.0
    guard_s: float = 0.4
    min_lift_s: float = 1.0
    block_s: float = BLOCK / 200.0


@dataclass(frozen=True)
class Lift:
    """One weighed bucketful: start and end log times [s] and its mass [kg]."""

    start: float
    end: float
    mass_kg: float

    def as_json(self) -> dict:
        return {'start': round(self.start, 3), 'end': round(self.end, 3), 'mass_kg': round(self.mass_kg, 2)}


@dataclass(frozen=True)
class Block:
    """Sums over one block of samples, all valid or not.

    yd, yy: Σy·Δτ and Σy² for rows τ34 and τ23 (detection); wyd, wyy: the same
    for τ23 with the samples' weights (weighing).
    """

    t0: float
    t1: float
    yd: np.ndarray
    yy: np.ndarray
    valid: bool
    wyd: float = 0.0
    wyy: float = 0.0


def blocks(t: np.ndarray, dtau: np.ndarray, y: np.ndarray, valid: np.ndarray,
           weight: np.ndarray | None = None) -> list[Block]:
    """Cut per-sample terms into whole blocks (a trailing part block is left for later)."""
    n = (len(t) // BLOCK) * BLOCK
    if n == 0:
        return []
    ok = valid[:n].reshape(-1, BLOCK)
    d = np.where(valid[:n, None], dtau[:n, 1:], 0.0).reshape(-1, BLOCK, 2)
    yy = np.where(valid[:n, None], y[:n, 1:], 0.0).reshape(-1, BLOCK, 2)
    w = (np.ones(n) if weight is None else np.where(valid[:n], weight[:n], 0.0)).reshape(-1, BLOCK)
    yd_s = np.sum(d * yy, axis=1)
    yy_s = np.sum(yy * yy, axis=1)
    wyd = np.sum(w * d[:, :, 1] * yy[:, :, 1], axis=1)
    wyy = np.sum(w * yy[:, :, 1] ** 2, axis=1)
    tt = t[:n].reshape(-1, BLOCK)
    allok = ok.all(axis=1)
    return [Block(float(tt[k, 0]), float(tt[k, -1]), yd_s[k], yy_s[k], bool(allok[k]), float(wyd[k]), float(wyy[k]))
            for k in range(len(tt))]


@dataclass
class LiftDetector:
    """The streaming detector; `step(block)` returns a Lift when one completes."""

    config: LiftConfig = field(default_factory=LiftConfig)
    state: str = 'empty'
    mass_kg: float | None = None
    contact: bool = False
    _short: deque = field(default_factory=deque, repr=False)
    _lift: list = field(default_factory=list, repr=False)
    _lift_sums: np.ndarray = field(default_factory=lambda: np.zeros(2), repr=False)
    _above_since: float | None = field(default=None, repr=False)
    _pending: list = field(default_factory=list, repr=False)

    def reset(self) -> None:
        """Forget everything (a fault or a gap): a lift in progress is dropped."""
        self.state = 'empty'
        self.mass_kg = None
        self.contact = False
        self._short.clear()
        self._lift.clear()
        self._lift_sums = np.zeros(2)
        self._pending.clear()
        self._above_since = None

    @property
    def in_lift(self) -> bool:
        return self.state == 'lift'

    def step(self, block: Block) -> Lift | None:
        cfg = self.config
        if not block.valid:
            self.reset()
            return None
        n_short = max(int(round(cfg.short_s / cfg.block_s)), 1)
        self._short.append(block)
        while len(self._short) > n_short:
            self._short.popleft()
        yd = sum(b.yd for b in self._short)
        yy = sum(b.yy for b in self._short)
        m34 = yd[0] / yy[0] if yy[0] > 0 else np.nan
        m23 = yd[1] / yy[1] if yy[1] > 0 else np.nan
        self.contact = bool(np.isfinite(m34) and np.isfinite(m23) and abs(m23 - m34) > cfg.contact_kg)
        self.mass_kg = None if self.contact or not np.isfinite(m23) else float(m23)
        if self.state == 'empty':
            return self._step_empty(block)
        return self._step_lift(block)

    def _step_empty(self, block: Block) -> None:
        cfg = self.config
        if self.mass_kg is not None and self.mass_kg > cfg.on_kg:
            if self._above_since is None:
                self._above_since = block.t0
                self._pending.clear()
            self._pending.append(block)
            if block.t1 - self._above_since >= cfg.confirm_s:
                self.state = 'lift'
                self._lift = list(self._pending)
                self._lift_sums = np.array([sum(b.yd[1] for b in self._lift), sum(b.yy[1] for b in self._lift)])
                self._pending.clear()
        else:
            self._above_since = None
            self._pending.clear()
        return None

    def _step_lift(self, block: Block) -> Lift | None:
        cfg = self.config
        if self.contact:
            self._lift.clear()
            self._lift_sums = np.zeros(2)
            return None
        self._lift.append(block)
        self._lift_sums += (block.yd[1], block.yy[1])
        yd, yy = self._lift_sums
        current = yd / yy if yy > 0 else 0.0
        if self.mass_kg is not None and self.mass_kg >= cfg.dump_fraction * current:
            return None
        lift = self._close()
        self.state = 'empty'
        self._above_since = None
        self._lift.clear()
        self._lift_sums = np.zeros(2)
        return lift

    def _close(self) -> Lift | None:
        """Weigh the finished lift, leaving out the dump and the unsettled end of the dig."""
        cfg = self.config
        n_short = max(int(round(cfg.short_s / cfg.block_s)), 1)
        n_guard = int(round(cfg.guard_s / cfg.block_s))
        n_start = int(round(cfg.start_guard_s / cfg.block_s))
        body = self._lift[n_start:max(len(self._lift) - n_short - n_guard, 0)]
        if len(body) < n_short:
            return None
        yd = np.cumsum([0.0] + [b.yd[1] for b in body])
        yy = np.cumsum([0.0] + [b.yy[1] for b in body])
        short = (yd[n_short:] - yd[:-n_short]) / np.maximum(yy[n_short:] - yy[:-n_short], 1e-12)
        ref = float(np.median(short))
        settled = np.flatnonzero(np.abs(short - ref) <= max(cfg.settle_fraction * abs(ref), cfg.settle_kg))
        if settled.size == 0:
            return None
        body = body[settled[0]:settled[-1] + n_short]
        if body[-1].t1 - body[0].t0 < cfg.min_lift_s:
            return None
        num = sum(b.wyd for b in body)
        den = sum(b.wyy for b in body)
        if den <= 0:
            num, den = sum(b.yd[1] for b in body), sum(b.yy[1] for b in body)
        return Lift(start=body[0].t0, end=body[-1].t1, mass_kg=float(num / den))


def detect_lifts(t: np.ndarray, dtau: np.ndarray, y: np.ndarray, valid: np.ndarray,
                 config: LiftConfig = LiftConfig(), weight: np.ndarray | None = None) -> list[Lift]:
    """Offline: run the detector over a whole record."""
    det = LiftDetector(config)
    out = []
    for b in blocks(t, dtau, y, valid, weight):
        lift = det.step(b)
        if lift is not None:
            out.append(lift)
    return out


@dataclass
class Truck:
    """The lifts loaded onto the current truck, against its target."""

    target_kg: float = 0.0
    lifts: list[Lift] = field(default_factory=list)

    @property
    def total_kg(self) -> float:
        return float(sum(l.mass_kg for l in self.lifts))

    @property
    def remaining_kg(self) -> float:
        return self.target_kg - self.total_kg

    @property
    def overloaded(self) -> bool:
        return self.target_kg > 0 and self.total_kg > self.target_kg

    def add(self, lift: Lift) -> None:
        self.lifts.append(lift)

    def reset(self) -> None:
        self.lifts.clear()
