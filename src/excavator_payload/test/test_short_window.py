"""The estimator's short-window mass (`payload_estimator.ShortWindow`) over blocks of samples equals
the least-squares mass of `estimation.lsq_mass` over the window ending at each sample."""
from __future__ import annotations

import numpy as np
import pytest

from excavator_payload.estimation import TAU23, LoadTerms, lsq_mass
from excavator_payload.nodes.payload_estimator import ShortWindow


@pytest.mark.parametrize('seed', [0, 1])
def test_block_masses_are_the_window_least_squares_at_each_sample(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n, total = 40, 300
    y = rng.normal(2.0, 0.5, size=total)
    dtau = 800.0 * y + rng.normal(0.0, 50.0, size=total)
    valid = rng.random(total) > 0.3
    valid[120:160] = False  # most of a window invalid: no mass
    dtau[~valid] = np.nan  # invalid samples may hold anything
    window = ShortWindow(n)
    got = []
    k = 0
    while k < total:
        m = int(rng.integers(1, 9))
        got.extend(window.push(dtau[k:k + m], y[k:k + m], valid[k:k + m]).tolist())
        k += m
    expected = []
    for i in range(total):
        lo = max(i - n + 1, 0)
        if 2 * int(valid[lo:i + 1].sum()) < n:
            expected.append(np.nan)
            continue
        rows = np.zeros((i + 1 - lo, 3))
        d, yy = rows.copy(), rows.copy()
        d[:, TAU23], yy[:, TAU23] = dtau[lo:i + 1], y[lo:i + 1]
        mass = lsq_mass(LoadTerms(d, yy, valid[lo:i + 1]), np.ones(i + 1 - lo, dtype=bool)).mass_kg
        expected.append(np.nan if mass is None else mass)
    np.testing.assert_allclose(got, expected, rtol=1e-10, equal_nan=True)
    assert np.isnan(got[:n // 2 - 1]).all() and np.isfinite(got[n:120]).all()
    assert np.isnan(got[150:160]).all()
    assert abs(np.nanmean(got) - 800.0) < 20.0


def test_clear_forgets_the_window() -> None:
    window = ShortWindow(4)
    ones = np.ones(8)
    masses = window.push(ones, ones, ones > 0)
    assert np.isnan(masses[0]) and np.allclose(masses[1:], 1.0), 'a mass once half the window is valid'
    window.clear()
    assert np.isnan(window.push(ones[:1], ones[:1], ones[:1] > 0)).all()
