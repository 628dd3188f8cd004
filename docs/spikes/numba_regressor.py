"""Spike, not shipped: dynamics.regressor (eq. 14-15 generalised) as one numba kernel.

The question it answers for the onboard budget (README, "Compute budget"):
what a compiled per-block kernel buys at the live path's block sizes, and
what it costs at start-up. numba is not a dependency of the package; run it
with numba installed beside the venv:

    pip install --target /tmp/nbt numba==0.68.1 llvmlite==0.50.0
    PYTHONPATH=/tmp/nbt NUMBA_CACHE_DIR=/tmp/nb_cache OPENBLAS_NUM_THREADS=1 \
        taskset -c 0 .venv/bin/python docs/spikes/numba_regressor.py BAG PARAMS.yaml

It prints numba's import time, the first call's (compile, then on a second
run the cache's load), whether the kernel equals dynamics.regressor to the
bit, and both per call at N = 4, 40 and 60000 samples. The loop body is
dynamics._terms written per sample, the same operations in the same order.
"""
from __future__ import annotations

import importlib
import os
import sys
import time
import timeit

import numpy as np

from excavator_payload import dynamics as D
from excavator_payload.estimation import geometry
from excavator_payload.machine import load_machine
from excavator_payload.model import load_model
from excavator_payload.records import load_record

ROW = np.array(D._ROW)
FM = np.array(D._FIRST_MOMENT)
SM = np.array(D._SECOND_MOMENT)
IN = np.array(D._INERTIA)


def kernel(eps, deps, ddeps, phi, g, omega_s, a2, a3, slew_offset, ROW, FM, SM, IN, P):
    """dynamics._terms per sample: Y (N, 3, P) of the (N, 3) eps, deps, ddeps and (N,) phi,
    g, omega_s."""
    n = eps.shape[0]
    y = np.zeros((n, 3, P))
    pin = (a2, a3)
    for i in range(n):
        ce = np.cos(eps[i])
        se = np.sin(eps[i])
        for link in range(3):
            y[i, ROW[link], IN[link]] += ddeps[i, link]
        for kk in range(3):
            k, j = ((0, 2), (1, 2), (0, 1))[kk]
            c = ce[j] * ce[k] + se[j] * se[k]
            s = se[j] * ce[k] - ce[j] * se[k]
            a = pin[k]
            px, pz = FM[j, 0], FM[j, 1]
            rk, rj = ROW[k], ROW[j]
            ddj, ddk = ddeps[i, j], ddeps[i, k]
            sqj, sqk = deps[i, j] * deps[i, j], deps[i, k] * deps[i, k]
            y[i, rk, px] += a * (c * ddj - s * sqj)
            y[i, rk, pz] += -a * (s * ddj + c * sqj)
            y[i, rj, px] += a * (c * ddk + s * sqk)
            y[i, rj, pz] += a * (c * sqk - s * ddk)
        for link in range(3):
            y[i, ROW[link], FM[link, 0]] += g[i] * ce[link]
            y[i, ROW[link], FM[link, 1]] += -g[i] * se[link]
        w2 = omega_s[i] * omega_s[i]
        if w2 != 0.0:
            cphi, sphi = np.cos(phi[i]), np.sin(phi[i])
            cq = ce * cphi + se * sphi
            sq_ = se * cphi - ce * sphi
            x1 = slew_offset + a2 * cq[0]
            xp = (slew_offset, x1, x1 + a3 * cq[1])
            for k in range(3):
                row = ROW[k]
                y[i, row, SM[k, 0]] += w2 * sq_[k] * cq[k]
                y[i, row, SM[k, 1]] += w2 * (cq[k] * cq[k] - sq_[k] * sq_[k])
                y[i, row, FM[k, 0]] += w2 * xp[k] * sq_[k]
                y[i, row, FM[k, 1]] += w2 * xp[k] * cq[k]
                for j in range(k + 1, 3):
                    lever = w2 * pin[k] * sq_[k]
                    y[i, row, FM[j, 0]] += lever * cq[j]
                    y[i, row, FM[j, 1]] += -lever * sq_[j]
    return y


def main() -> None:
    t0 = time.perf_counter()
    numba = importlib.import_module('numba')
    import_s = time.perf_counter() - t0
    compiled = numba.njit(cache=True)(kernel)
    root = os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', '..')
    machine = load_machine(os.path.join(root, 'src/excavator_payload/config/machine.yaml'))
    model = load_model(sys.argv[2])
    signals = load_record(machine, sys.argv[1], model.filter).signals
    geom = geometry(machine)

    def call(m: D.Motion) -> np.ndarray:
        c = np.ascontiguousarray
        y: np.ndarray = compiled(c(m.eps), c(m.deps), c(m.ddeps), m.phi, m.g_plane, m.omega_s,
                                 geom.a2, geom.a3, float(geom.slew_offset), ROW, FM, SM, IN,
                                 D.N_PARAMS)
        return y

    motion = signals.finite().motion
    t0 = time.perf_counter()
    got = call(motion)
    first_s = time.perf_counter() - t0
    ref = D.regressor(motion, geom)
    print(f'numba {numba.__version__}: import {import_s:.3f} s, first call (compile or cache '
          f'load) {first_s:.3f} s')
    print('bitwise equal', bool(np.array_equal(got, ref)),
          'max |diff| / max |Y|', float(np.max(np.abs(got - ref)) / np.max(np.abs(ref))))
    for n in (4, 40, 60000):
        sub = signals.take(slice(1000, 1000 + n)).finite().motion
        number = 200 if n < 1000 else 3
        t_numpy = min(timeit.repeat(lambda s=sub: D.regressor(s, geom), number=number,
                                    repeat=5)) / number
        t_numba = min(timeit.repeat(lambda s=sub: call(s), number=number, repeat=5)) / number
        print(f'N={n}: numpy {t_numpy * 1e6:.1f} µs, numba {t_numba * 1e6:.1f} µs')


if __name__ == '__main__':
    main()
