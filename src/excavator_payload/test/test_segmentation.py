"""Tests of excavator_payload.segmentation: rests, moving samples and the paper's 5 s windows.

Rate profiles are built per sample at 200 Hz (or at 128 Hz where sample times
must be exact in binary, so that a window boundary falls exactly on a sample).
"""
from __future__ import annotations

import numpy as np
import pytest

from excavator_payload.segmentation import (MOVING_RATE, REST_RATE, Interval, link_speed, moving_mask,
                                            moving_windows, rest_poses, runs)

RATE = 200.0
DEG = np.pi / 180.0


def profile(pieces: list[tuple[float, int]], rate: float = RATE) -> tuple[np.ndarray, np.ndarray]:
    """t and deps (N,3) from (speed of the stick link [rad/s], number of samples) pieces."""
    speed = np.concatenate([np.full(n, s) for s, n in pieces])
    t = np.arange(speed.size) / rate
    deps = np.zeros((speed.size, 3))
    deps[:, 1] = speed
    return t, deps


def test_runs():
    assert runs(np.array([False, True, True, False, True])) == [Interval(1, 3), Interval(4, 5)]
    assert runs(np.ones(4, dtype=bool)) == [Interval(0, 4)]
    assert runs(np.zeros(4, dtype=bool)) == []
    assert runs(np.array([], dtype=bool)) == []
    assert runs(np.array([True])) == [Interval(0, 1)]
    assert [len(r) for r in runs(np.array([1, 1, 0, 1, 1, 1], dtype=bool))] == [2, 3]


def test_link_speed_and_moving_mask():
    deps = np.array([[0.0, 0.0, 0.0], [0.0, -3 * DEG, 0.0], [0.0, 0.0, 1.5 * DEG], [np.nan, 0.0, 0.0],
                     [2.5 * DEG, 0.0, -0.1], [0.0, 0.0, 3 * DEG]])
    np.testing.assert_allclose(link_speed(deps[[0, 1, 2, 4]]), [0.0, 3 * DEG, 1.5 * DEG, 0.1])
    valid = np.array([True, True, True, True, True, False])
    # |ε̇| above 2 deg/s on any link, valid, and a NaN rate never counts as moving
    np.testing.assert_array_equal(moving_mask(deps, valid), [False, True, False, False, True, False])
    # the threshold is strict
    assert not moving_mask(np.array([[MOVING_RATE, 0.0, 0.0]]), np.array([True]))[0]
    assert moving_mask(np.array([[np.nextafter(MOVING_RATE, 1.0), 0.0, 0.0]]), np.array([True]))[0]
    assert moving_mask(np.zeros((0, 3)), np.zeros(0, dtype=bool)).shape == (0,)


def test_rest_poses_are_one_second_or_more_and_trimmed():
    fast = 5 * DEG
    t, deps = profile([(fast, 100), (0.0, 400), (fast, 100), (0.0, 160), (fast, 100), (0.5 * DEG, 300)])
    valid = np.ones(len(t), dtype=bool)
    poses = rest_poses(t, deps, valid)
    # rest 1: samples 100..499 (2 s) trimmed by 0.25 s = 50 samples each side; rest 2 (0.8 s) too short;
    # rest 3 (samples 860..1159) at the very end of the data, 1.5 s under the 1 deg/s rest threshold
    assert poses == [Interval(150, 450), Interval(910, 1110)]
    for p in poses:
        assert link_speed(deps[p.start:p.stop]).max() < REST_RATE
        assert t[p.start] - t[p.start - 50] == pytest.approx(0.25)


def test_rest_poses_length_boundary_and_thresholds():
    fast = 5 * DEG
    # 200 samples span 0.995 s (too short); 201 span exactly 1 s
    t, deps = profile([(fast, 50), (0.0, 200), (fast, 50), (0.0, 201), (fast, 50)])
    poses = rest_poses(t, deps, np.ones(len(t), dtype=bool))
    assert poses == [Interval(300 + 50, 300 + 201 - 50)]
    # between the rest (1 deg/s) and moving (2 deg/s) thresholds: neither a rest nor moving
    t, deps = profile([(fast, 50), (1.5 * DEG, 400), (fast, 50)])
    assert rest_poses(t, deps, np.ones(len(t), dtype=bool)) == []
    assert not moving_mask(deps, np.ones(len(t), dtype=bool))[50:450].any()
    # a longer trim can swallow a short rest
    t, deps = profile([(fast, 50), (0.0, 300), (fast, 50)])
    assert rest_poses(t, deps, np.ones(len(t), dtype=bool), trim_s=0.8) == []
    assert rest_poses(t, deps, np.ones(len(t), dtype=bool), min_rest_s=2.0) == []


def test_invalid_or_nan_samples_split_a_rest():
    t, deps = profile([(0.0, 1000)])
    valid = np.ones(len(t), dtype=bool)
    valid[500] = False
    assert rest_poses(t, deps, valid) == [Interval(50, 450), Interval(551, 950)]
    deps_nan = deps.copy()
    deps_nan[300, 2] = np.nan
    assert rest_poses(t, deps_nan, np.ones(len(t), dtype=bool)) == [Interval(50, 250), Interval(351, 950)]
    assert rest_poses(t, deps, np.zeros(len(t), dtype=bool)) == []


def test_empty_input():
    t = np.zeros(0)
    deps = np.zeros((0, 3))
    valid = np.zeros(0, dtype=bool)
    assert rest_poses(t, deps, valid) == []
    assert moving_windows(t, moving_mask(deps, valid)) == []


def _check_windows(t, moving, windows, window_s=5.0):
    for a, b in zip(windows, windows[1:]):
        assert a.stop <= b.start  # ordered, non-overlapping
    dt = float(np.median(np.diff(t)))
    for w in windows:
        assert moving[w.start:w.stop].all()
        assert t[w.stop - 1] - t[w.start] + dt >= window_s - 1e-9  # the samples cover 5 s
        assert t[w.stop - 1] - t[w.start] < window_s  # and no more


def test_moving_windows_in_long_moving_runs():
    fast = 5 * DEG
    # 12 s moving, 1 s rest, 7 s moving, 3 s moving to the end of the data
    t, deps = profile([(fast, 2400), (0.0, 200), (fast, 1400), (0.0, 100), (fast, 2100)])
    moving = moving_mask(deps, np.ones(len(t), dtype=bool))
    windows = moving_windows(t, moving)
    _check_windows(t, moving, windows)
    # two in the 12 s run, one in the 7 s run, two in the 10.5 s run at the end of the data
    starts = [w.start for w in windows]
    assert len(windows) == 5
    assert starts[0] == 0 and starts[2] == 2600 and starts[3] == 4100
    assert windows[1].start == windows[0].stop  # consecutive within a run
    assert windows[4].start == windows[3].stop and windows[4].stop <= len(t)


def test_moving_windows_shorter_runs_and_invalid_samples():
    fast = 5 * DEG
    t, deps = profile([(fast, 999), (0.0, 10), (fast, 600)])
    valid = np.ones(len(t), dtype=bool)
    assert moving_windows(t, moving_mask(deps, valid)) == []  # no run of 5 s
    t, deps = profile([(fast, 3000)])
    valid = np.ones(len(t), dtype=bool)
    valid[1500] = False  # one bad sample cuts the 15 s run into two 7.5 s runs: one window each
    moving = moving_mask(deps, valid)
    windows = moving_windows(t, moving)
    _check_windows(t, moving, windows)
    assert [w.start for w in windows] == [0, 1501]


EXACT_RATE = 128.0  # sample times k/128 are exact in binary: a 5 s window is exactly 640 samples


def test_moving_window_exactly_filled_by_a_run_in_the_middle():
    fast = 5 * DEG
    t, deps = profile([(0.0, 64), (fast, 640), (0.0, 64)], rate=EXACT_RATE)
    windows = moving_windows(t, moving_mask(deps, np.ones(len(t), dtype=bool)))
    assert windows == [Interval(64, 704)]


def test_moving_window_exactly_filled_by_a_run_at_the_end_of_the_data():
    fast = 5 * DEG
    t, deps = profile([(0.0, 64), (fast, 640)], rate=EXACT_RATE)
    windows = moving_windows(t, moving_mask(deps, np.ones(len(t), dtype=bool)))
    assert windows == [Interval(64, 704)]
