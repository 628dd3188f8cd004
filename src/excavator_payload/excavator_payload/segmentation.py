"""Which samples are at rest, which move, and the paper's 5 s windows.

Contract section 6: in a static bag every rest of 1 s or more is one pose.
Paper section 5.3: windows of 5 s where the links move faster than 2 deg/s
(Table 7), all moving samples (Table 8), all samples (Table 9). A sample
"moves" when any link's in-plane rate exceeds the threshold; it "rests" when
every link is below the rest threshold.
"""
from __future__ import annotations

import statistics
from dataclasses import dataclass

import numpy as np

MOVING_RATE = np.deg2rad(2.0)
REST_RATE = np.deg2rad(1.0)
MIN_REST_S = 1.0
WINDOW_S = 5.0


@dataclass(frozen=True)
class Interval:
    """[start, stop) sample indices."""

    start: int
    stop: int

    def __len__(self) -> int:
        return self.stop - self.start


def runs(mask: np.ndarray) -> list[Interval]:
    """Maximal runs of True in a boolean mask."""
    m = np.concatenate(([False], np.asarray(mask, dtype=bool), [False]))
    d = np.diff(m.astype(np.int8))
    starts = np.flatnonzero(d == 1)
    stops = np.flatnonzero(d == -1)
    return [Interval(int(a), int(b)) for a, b in zip(starts, stops, strict=True)]


def link_speed(deps: np.ndarray) -> np.ndarray:
    """Largest in-plane link rate |ε̇| of the three links (N,)."""
    speed: np.ndarray = np.max(np.abs(deps), axis=1)
    return speed


def moving_mask(deps: np.ndarray, valid: np.ndarray, threshold: float = MOVING_RATE) -> np.ndarray:
    return np.asarray(valid, dtype=bool) & (link_speed(np.nan_to_num(deps)) > threshold)


def rest_poses(t: np.ndarray, deps: np.ndarray, valid: np.ndarray, min_rest_s: float = MIN_REST_S,
               threshold: float = REST_RATE, trim_s: float = 0.25) -> list[Interval]:
    """Rests of min_rest_s or more (one pose each), trimmed by trim_s at both ends."""
    slow = link_speed(np.nan_to_num(deps, nan=np.inf)) < threshold
    still = np.asarray(valid, dtype=bool) & slow
    poses = []
    for run in runs(still):
        lo = int(np.searchsorted(t, t[run.start] + trim_s))
        hi = int(np.searchsorted(t, t[run.stop - 1] - trim_s, side='right'))
        if hi > lo and t[run.stop - 1] - t[run.start] >= min_rest_s:
            poses.append(Interval(lo, hi))
    return poses


def moving_windows(t: np.ndarray, moving: np.ndarray,
                   window_s: float = WINDOW_S) -> list[Interval]:
    """Consecutive, non-overlapping windows of window_s in which every sample moves (Table 7)."""
    windows = []
    dt = statistics.median(np.diff(t).tolist()) if len(t) > 1 else 0.0  # not np.median: numpy.ma
    for run in runs(moving):
        lo = run.start
        while lo < run.stop:
            hi = int(np.searchsorted(t, t[lo] + window_s, side='left'))
            complete = hi < len(t) or t[-1] - t[lo] + dt >= window_s - 1e-9
            if hi > run.stop or not complete:
                break
            windows.append(Interval(lo, hi))
            lo = hi
    return windows
