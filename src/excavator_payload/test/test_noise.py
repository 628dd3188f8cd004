"""Tests of excavator_payload.noise: the residual model (independent noise, held forces, misfit)."""
from __future__ import annotations

import numpy as np
import pytest

from excavator_payload.noise import (
    COLUMNS_FROM,
    DECOUPLING,
    N_FEATURES,
    Levers,
    NoiseModel,
    correlation_time,
    features,
    fit,
)

RATE = 200.0


def _residuals(seed: int = 5):
    """Rows' residuals of a boom that slides and rests in turns: white noise while sliding
    (σ 200 N·m), one random held force per rest (σ 900 N over the boom's lever of 0.8 m)."""
    rng = np.random.default_rng(seed)
    n = 60000
    t = np.arange(n) / RATE
    ldot = np.zeros((n, 3))
    phase = (t // 2.0) % 2 == 0
    ldot[phase, 0] = 0.2 * np.sin(np.pi * (t[phase] % 2.0) / 2.0) + 0.05
    ldot[:, 1] = ldot[:, 0]  # the stick moves with the boom (both slide in τ23)
    jac = np.tile([0.8, -0.5, -0.3], (n, 1))
    hold = np.exp(-(ldot / 0.004) ** 2)
    rest = np.cumsum(np.r_[0, np.diff(phase.astype(int)) != 0])
    held_force = rng.normal(0.0, 900.0, rest.max() + 1)[rest]
    resid = np.zeros((n, 3))
    resid[:, 2] = held_force * hold[:, 0] * jac[:, 0] + rng.normal(0.0, 200.0, n)
    resid[:, :2] = rng.normal(0.0, 150.0, (n, 2))
    return resid, jac, ldot


def test_fit_separates_held_forces_from_noise():
    resid, jac, ldot = _residuals()
    model = fit(resid, jac, ldot, 1.0 / RATE, 0.004)
    c = model.coefficients
    d, s = model.parts(jac, ldot)
    np.testing.assert_allclose(model.variance(jac, ldot), d + np.sum(s * s, axis=2))
    held = ldot[:, 0] == 0.0
    fast = ldot[:, 0] > 0.1
    # what the rests and the slides really scatter by, whichever features carry it
    assert np.sqrt(np.mean(model.variance(jac, ldot)[fast, 2])) == pytest.approx(200.0, rel=0.15)
    assert np.sqrt(np.mean(model.variance(jac, ldot)[held, 2])) == pytest.approx(np.hypot(900.0 * 0.8, 200.0),
                                                                                  rel=0.25)
    # the held share is a random effect of the rests (boom and stick rest together here, so either
    # cylinder's feature may carry it), not independent noise
    assert np.mean(np.sum(s[held, 2, :3] ** 2, axis=1)) > 0.8 * (900.0 * 0.8) ** 2
    assert np.sqrt(c[0, 0]) == pytest.approx(150.0, rel=0.1) and np.sqrt(c[1, 0]) == pytest.approx(150.0, rel=0.1)
    np.testing.assert_allclose(s[held, 2, 0], np.sqrt(c[2, 1]) * 0.8)
    assert np.all(s[:, 0, 0] == 0.0)  # the boom's cylinder is not in the τ4 row
    assert model.correlation_s[2] == pytest.approx(1.0 / RATE, rel=0.5)  # white once the rests are out


def test_parts_are_the_same_per_block_and_at_once():
    """Columns of samples (many) and broadcasting (a node's few) give the same bits."""
    resid, jac, ldot = _residuals()
    jac = jac * np.random.default_rng(1).uniform(0.5, 1.5, jac.shape)
    model = fit(resid, jac, ldot, 1.0 / RATE, 0.004)
    n = 4 * COLUMNS_FROM
    d, s = model.parts(jac[:n], ldot[:n])
    blocks = [model.parts(jac[i:i + 4], ldot[i:i + 4]) for i in range(0, n, 4)]
    assert np.array_equal(d, np.concatenate([b[0] for b in blocks]))
    assert np.array_equal(s, np.concatenate([b[1] for b in blocks]))
    assert np.array_equal(model.variance(jac[:n], ldot[:n]), d + np.sum(s * s, axis=2))


def test_fit_variance_is_the_models():
    """fit's shortcut Levers.variance is the model's total variance (misfit forms zero)."""
    resid, jac, ldot = _residuals()
    jac = jac * np.random.default_rng(2).uniform(0.5, 1.5, jac.shape)
    model = fit(resid, jac, ldot, 1.0 / RATE, 0.004)
    plain = NoiseModel(model.coefficients, np.zeros(3), 0.004)
    np.testing.assert_allclose(Levers.of(jac, ldot, 0.004).variance(model.coefficients),
                               plain.variance(jac, ldot), rtol=1e-13)


def test_features_follow_the_decoupling():
    jac = np.array([[0.8, -0.5, -0.3]])
    f = features(jac, np.zeros((1, 3)), 0.004)
    assert f.shape == (1, 3, N_FEATURES)
    np.testing.assert_allclose(f[0, :, 1:4], (jac * DECOUPLING) ** 2)  # all resting: held, squared levers
    np.testing.assert_allclose(f[0, :, 4:], 0.0)


def test_a_bad_model_is_refused():
    with pytest.raises(ValueError):
        NoiseModel(-np.ones((3, N_FEATURES)), np.zeros(3))
    with pytest.raises(ValueError):
        NoiseModel(np.ones((3, N_FEATURES)), np.zeros(3), v_hold=0.0)


def test_correlation_time_of_white_noise_and_ar1():
    rng = np.random.default_rng(0)
    assert correlation_time(rng.normal(size=20000)) == pytest.approx(1.0, abs=0.1)
    x = np.zeros(40000)
    e = rng.normal(size=40000)
    for k in range(1, len(x)):
        x[k] = 0.8 * x[k - 1] + e[k]
    assert correlation_time(x) == pytest.approx((1 + 0.8) / (1 - 0.8), rel=0.1)
