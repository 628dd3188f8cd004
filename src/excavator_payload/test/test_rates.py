"""Tests of excavator_payload.rates: joint rates with the gyros' noise and the angles' lack of bias."""
from __future__ import annotations

import numpy as np
import pytest

from excavator_payload.rates import GyroBias, fused

RATE = 200.0


def _streams(seconds: float, seed: int = 1):
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, seconds, 1.0 / RATE)
    true = np.column_stack([0.3 * np.sin(0.7 * t), 0.2 * np.cos(1.1 * t), 0.5 * np.sin(0.3 * t + 1.0)])
    bias = np.deg2rad(np.array([0.15, -0.08, 0.2]))
    gyro = true + bias + rng.normal(0.0, np.deg2rad(0.02), true.shape)
    angle = true + rng.normal(0.0, np.deg2rad(0.2), true.shape)
    return t, true, gyro, angle, bias


def test_the_bias_is_tracked_and_the_fused_rate_has_the_gyros_noise():
    t, true, gyro, angle, bias = _streams(120.0)
    estimate = GyroBias(rate_hz=RATE)
    rates = fused(gyro, angle, np.ones(len(t), dtype=bool), estimate)
    late = t > 60.0
    error = rates[late] - true[late]
    assert np.all(np.abs(error.mean(axis=0)) < np.deg2rad(0.02))
    assert np.all(error.std(axis=0) < 0.25 * (angle[late] - true[late]).std(axis=0))


def test_streaming_equals_one_pass():
    t, _, gyro, angle, _ = _streams(30.0)
    valid = np.ones(len(t), dtype=bool)
    valid[1000:1300] = False
    whole = fused(gyro, angle, valid, GyroBias(rate_hz=RATE))
    streaming = GyroBias(rate_hz=RATE)
    parts = [fused(gyro[a:a + 37], angle[a:a + 37], valid[a:a + 37], streaming) for a in range(0, len(t), 37)]
    np.testing.assert_allclose(np.concatenate(parts), whole, rtol=1e-12, atol=1e-15)


def test_invalid_samples_are_skipped_and_nothing_is_known_before_the_first():
    bias = GyroBias(rate_hz=RATE)
    diff = np.array([[1.0, 1.0, 1.0], [np.nan, 0.0, 0.0], [3.0, 3.0, 3.0]])
    out = bias.update(diff, np.array([False, True, True]))
    assert np.all(np.isnan(out[:2]))  # the first is invalid, the second not finite
    assert out[2] == pytest.approx([3.0, 3.0, 3.0])  # the warm start weighs what it has seen
    out = bias.update(np.array([[1.0, 1.0, 1.0]]), np.array([False]))
    assert out[0] == pytest.approx([3.0, 3.0, 3.0])  # carried over an invalid sample
    bias.reset()
    assert np.all(np.isnan(bias.update(np.zeros((1, 3)), np.array([False]))))
