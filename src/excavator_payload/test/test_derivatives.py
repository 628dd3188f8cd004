"""Tests of excavator_payload.derivatives: the fixed-lag Savitzky–Golay differentiator and the spline.

A least-squares polynomial fit of order p over a window reproduces every
polynomial of degree ≤ p exactly, so its value and derivative at the window
centre are exact there (up to rounding). The FIR form runs over whole arrays
(`apply`) and sample by sample (`StreamingSavitzkyGolay`) with the same taps.
"""
from __future__ import annotations

import numpy as np
import pytest

from excavator_payload.derivatives import (GAP_FACTOR, SavitzkyGolay, StreamingSavitzkyGolay, segments,
                                           smoothing_spline)

RATE = 200.0


def _poly(coeffs: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """p(t) and p'(t) for coefficients c0 + c1 t + c2 t² + …"""
    p = np.polynomial.Polynomial(coeffs)
    return p(t), p.deriv()(t)


@pytest.mark.parametrize('order', [2, 3, 4])
@pytest.mark.parametrize('window_s', [0.1, 0.25])
def test_apply_is_exact_on_polynomials_up_to_the_order(order, window_s):
    filt = SavitzkyGolay(rate_hz=RATE, window_s=window_s, order=order)
    t = np.arange(400) / RATE - 1.0  # centred: keeps the polynomial values O(1)
    rng = np.random.default_rng(order)
    h = filt.half
    for degree in range(order + 1):
        coeffs = rng.uniform(-3.0, 3.0, degree + 1)
        x, dx = _poly(coeffs, t)
        value = filt.apply(t, x, deriv=0)
        rate = filt.apply(t, x, deriv=1)
        inner = slice(h, len(t) - h)
        np.testing.assert_allclose(value[inner], x[inner], rtol=0, atol=1e-9 * max(1.0, np.abs(x).max()))
        np.testing.assert_allclose(rate[inner], dx[inner], rtol=0, atol=1e-9 * max(1.0, np.abs(dx).max()))


def test_apply_columns_and_a_polynomial_above_the_order():
    """(N,k) input: each column on its own; degree order+1 is not reproduced by the value (so the check bites)."""
    filt = SavitzkyGolay(rate_hz=RATE, window_s=0.25, order=3)
    t = np.arange(300) / RATE - 0.75
    x = np.column_stack([1.0 + 2.0 * t, t**3 - t, t**4])
    dx = np.column_stack([np.full_like(t, 2.0), 3 * t**2 - 1.0, 4 * t**3])
    value = filt.apply(t, x, 0)
    rate = filt.apply(t, x, 1)
    assert value.shape == rate.shape == x.shape
    inner = slice(filt.half, len(t) - filt.half)
    np.testing.assert_allclose(value[inner, :2], x[inner, :2], atol=1e-9)
    np.testing.assert_allclose(rate[inner, :2], dx[inner, :2], atol=1e-9)
    # t^4 through a cubic fit: the centre value is off by a fixed amount (the window's 4th moment), not 0
    assert np.min(np.abs(value[inner, 2] - x[inner, 2])) > 1e-6
    # a 1-D input comes back 1-D and equals its column
    np.testing.assert_array_equal(filt.apply(t, x[:, 1], 1), rate[:, 1])


def test_edges_are_nan_and_lag_is_half_the_window():
    filt = SavitzkyGolay(rate_hz=RATE, window_s=0.25, order=3)
    assert filt.half == 25 and filt.length == 51
    assert filt.lag_s == pytest.approx(0.125) == pytest.approx(filt.window_s / 2)
    assert SavitzkyGolay(rate_hz=100.0, window_s=0.1, order=2).lag_s == pytest.approx(0.05)
    # a window too short for the order still fits order+1 points or more
    tiny = SavitzkyGolay(rate_hz=RATE, window_s=0.001, order=3)
    assert tiny.length > tiny.order
    t = np.arange(200) / RATE
    out = filt.apply(t, np.sin(t), 1)
    assert np.all(np.isnan(out[:25])) and np.all(np.isnan(out[-25:]))
    assert np.all(np.isfinite(out[25:-25]))


def test_gaps_split_segments_and_give_nan():
    dt = 1.0 / RATE
    # 300 samples, a gap of 5 periods, 120 samples, a gap, 30 samples (shorter than the window)
    t = np.concatenate([np.arange(300) * dt, 1.6 + np.arange(120) * dt, 3.0 + np.arange(30) * dt])
    assert segments(t, RATE) == [(0, 300), (300, 420), (420, 450)]
    assert segments(np.array([]), RATE) == []
    # a spacing just under the gap factor does not split
    t_ok = np.concatenate([np.arange(10) * dt, 9 * dt + 0.99 * GAP_FACTOR * dt + np.arange(10) * dt])
    assert segments(t_ok, RATE) == [(0, 20)]
    filt = SavitzkyGolay(rate_hz=RATE, window_s=0.25, order=3)
    h = filt.half
    x = 2.0 + 0.5 * t  # a line: exact wherever the filter has a full window
    rate = filt.apply(t, x, 1)
    value = filt.apply(t, x, 0)
    finite = np.isfinite(rate)
    expected = np.zeros(len(t), dtype=bool)
    expected[h:300 - h] = True
    expected[300 + h:420 - h] = True
    np.testing.assert_array_equal(finite, expected)
    np.testing.assert_array_equal(np.isfinite(value), expected)
    np.testing.assert_allclose(rate[finite], 0.5, atol=1e-9)
    np.testing.assert_allclose(value[finite], x[finite], atol=1e-9)
    # the filter never reaches across the gap: a step in x across it changes nothing inside the segments
    stepped = x + np.where(np.arange(len(t)) >= 300, 100.0, 0.0)
    np.testing.assert_allclose(filt.apply(t, stepped, 1)[finite], 0.5, atol=1e-9)


def test_streaming_gives_apply_sample_by_sample_with_a_reset_at_a_gap():
    filt = SavitzkyGolay(rate_hz=RATE, window_s=0.1, order=3)
    h, n = filt.half, filt.length
    dt = 1.0 / RATE
    rng = np.random.default_rng(5)
    t = np.concatenate([np.arange(150) * dt, 2.0 + np.arange(90) * dt])
    x = np.column_stack([np.sin(3 * t), np.cos(2 * t) + 0.01 * rng.normal(size=len(t))])
    value, rate = filt.apply(t, x, 0), filt.apply(t, x, 1)
    stream = StreamingSavitzkyGolay(filt, derivs=(0, 1))
    got = {}
    for i, (ti, xi) in enumerate(zip(t, x)):
        out = stream.push(ti, xi)
        in_segment = i if i < 150 else i - 150
        if in_segment < n - 1:
            assert out is None, i  # filling (again, after the gap)
            continue
        assert out is not None and out.shape == (2, 2)
        got[i - h] = out
    assert sorted(got) == list(range(h, 150 - h)) + list(range(150 + h, 240 - h))
    for k, out in got.items():
        np.testing.assert_allclose(out[0], value[k], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(out[1], rate[k], rtol=1e-12, atol=1e-9)
    # every finite sample of apply was delivered by the stream, and no other
    assert sorted(got) == list(np.flatnonzero(np.isfinite(rate[:, 0])))
    # reset() forgets the buffer as a gap does
    stream.reset()
    assert stream.push(t[0], x[0]) is None


def test_streaming_single_derivative_uses_the_same_taps():
    filt = SavitzkyGolay(rate_hz=RATE, window_s=0.25, order=3)
    np.testing.assert_allclose(filt.coefficients(1).sum(), 0.0, atol=1e-9)  # a derivative ignores offsets
    np.testing.assert_allclose(filt.coefficients(0).sum(), 1.0, atol=1e-12)  # a smoother keeps them
    # taps oldest first: the derivative of a ramp k·dt over the window is exactly 1
    ramp = np.arange(filt.length) / RATE
    assert filt.coefficients(1) @ ramp == pytest.approx(1.0, rel=1e-9)
    stream = StreamingSavitzkyGolay(filt, derivs=(1,))
    outs = [stream.push(k / RATE, np.array([3.0 * k / RATE])) for k in range(filt.length + 3)]
    assert all(o is None for o in outs[:filt.length - 1])
    for o in outs[filt.length - 1:]:
        assert o.shape == (1, 1) and o[0, 0] == pytest.approx(3.0, rel=1e-9)


@pytest.mark.slow
def test_smoothing_spline_recovers_the_rate_of_a_noisy_sine():
    """0.5 rad at 0.3 Hz with 1 mrad noise at 200 Hz: a finite difference of the raw samples is
    σ√2·rate = 0.28 rad/s noisy, 30 % of the true peak rate (0.94 rad/s); the GCV spline must be
    within 2 % of the peak (RMS) and 5 % at worst away from the ends."""
    rng = np.random.default_rng(11)
    t = np.arange(0.0, 10.0, 1.0 / RATE)
    w = 2 * np.pi * 0.3
    sigma = 1e-3
    x = 0.5 * np.sin(w * t) + sigma * rng.normal(size=t.size)
    value, rate, accel = smoothing_spline(t, x)
    true_rate = 0.5 * w * np.cos(w * t)
    peak = 0.5 * w
    inner = (t > 0.5) & (t < 9.5)
    assert np.sqrt(np.mean((rate[inner] - true_rate[inner]) ** 2)) < 0.02 * peak
    assert np.max(np.abs(rate[inner] - true_rate[inner])) < 0.05 * peak
    assert np.sqrt(np.mean((value - 0.5 * np.sin(w * t)) ** 2)) < sigma  # smoothing reduces the noise
    np.testing.assert_allclose(np.sqrt(np.mean(accel[inner] ** 2)), 0.5 * w * w / np.sqrt(2), rtol=0.1)
    finite_difference = np.diff(x) * RATE
    assert np.std(finite_difference - 0.5 * w * np.cos(w * (t[:-1] + 0.5 / RATE))) > 10 * 0.02 * peak


def test_smoothing_spline_fits_each_segment_and_skips_short_ones():
    dt = 1.0 / RATE
    t = np.concatenate([np.arange(400) * dt, 5.0 + np.arange(8) * dt, 6.0 + np.arange(400) * dt])
    x = 1.0 + 0.2 * t
    value, rate, _ = smoothing_spline(t, x, lam=1e-6)
    assert np.all(np.isnan(rate[400:408]))  # fewer than 10 samples: not fitted
    ok = np.isfinite(rate)
    assert ok.sum() == 800
    np.testing.assert_allclose(rate[ok], 0.2, atol=1e-6)  # a line is in the spline's null space
    np.testing.assert_allclose(value[ok], x[ok], atol=1e-6)


@pytest.mark.parametrize('seed', [0, 3])
def test_a_block_at_once_gives_what_sample_by_sample_gives(seed: int) -> None:
    """push_block over blocks of random sizes (gaps and a NaN inside blocks and between them) equals
    push sample by sample: the node filters a block of samples in one numpy pass."""
    filt = SavitzkyGolay(rate_hz=RATE, window_s=0.25, order=3)
    rng = np.random.default_rng(seed)
    dt = 1.0 / RATE
    t = np.concatenate([np.arange(300) * dt, 5.0 + np.arange(40) * dt, 7.0 + np.arange(200) * dt])
    x = rng.normal(size=(len(t), 5))
    x[100, 2] = np.nan
    one = StreamingSavitzkyGolay(filt)
    expected = [one.push(ti, xi) for ti, xi in zip(t, x)]
    block = StreamingSavitzkyGolay(filt)
    got: list[np.ndarray | None] = []
    k = 0
    while k < len(t):
        m = int(rng.integers(1, 12))
        out, ready = block.push_block(t[k:k + m], x[k:k + m])
        assert out.shape == (len(t[k:k + m]), 2, 5)
        got += [out[i] if ready[i] else None for i in range(len(ready))]
        k += m
    assert [g is None for g in got] == [e is None for e in expected]
    assert sum(e is not None for e in expected) == (300 - 50) + 0 + (200 - 50)
    for g, e in zip(got, expected):
        if e is not None:
            np.testing.assert_allclose(g, e, rtol=1e-12, atol=1e-12)
    nan_rows = [i for i, e in enumerate(expected) if e is not None and np.isnan(e[:, 2]).any()]
    assert nan_rows == list(range(100, 151)), 'the NaN spoils exactly the windows that hold it'

