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
import time, sys, os
T0 = time.perf_counter()
import numba
from numba import njit
T_IMPORT = time.perf_counter() - T0
import numpy as np
from excavator_payload import dynamics as D
from excavator_payload.machine import load_machine
from excavator_payload.model import load_model
from excavator_payload.records import load_record
from excavator_payload import estimation as E

ROW = np.array(D._ROW); FM = np.array(D._FIRST_MOMENT); SM = np.array(D._SECOND_MOMENT); IN = np.array(D._INERTIA)

@njit(cache=True)
def kernel(eps, deps, ddeps, phi, g, omega_s, a2, a3, slew_offset, ROW, FM, SM, IN, P):
    n = eps.shape[0]
    y = np.zeros((n, 3, P))
    pin = (a2, a3)
    for i in range(n):
        ce = np.cos(eps[i]); se = np.sin(eps[i])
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
            x0 = slew_offset; x1 = x0 + a2 * cq[0]; x2 = x1 + a3 * cq[1]
            xp = (x0, x1, x2)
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

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', '..')
M = load_machine(os.path.join(ROOT, 'src/excavator_payload/config/machine.yaml'))
model = load_model(sys.argv[2])
rec = load_record(M, sys.argv[1], model.filter)
geom = E.geometry(M)
mo = rec.signals.finite().motion
def call(m):
    return kernel(np.ascontiguousarray(m.eps), np.ascontiguousarray(m.deps), np.ascontiguousarray(m.ddeps), m.phi, m.g_plane, m.omega_s, geom.a2, geom.a3, float(geom.slew_offset), ROW, FM, SM, IN, D.N_PARAMS)
t = time.perf_counter(); call(mo); T_FIRST = time.perf_counter() - t
ref = D.regressor(mo, geom); got = call(mo)
print(f'numba {numba.__version__}: import {T_IMPORT:.3f} s, first call (compile or cache load) {T_FIRST:.3f} s')
print('max |diff| / max|ref|', float(np.max(np.abs(got - ref)) / np.max(np.abs(ref))), 'bitwise equal', bool(np.array_equal(got, ref)))
import timeit
for n in (4, 40, 60000):
    sub = rec.signals.take(slice(1000, 1000 + n)).finite().motion
    r = 200 if n < 1000 else 3
    tn = min(timeit.repeat(lambda: D.regressor(sub, geom), number=r, repeat=5)) / r
    tb = min(timeit.repeat(lambda: call(sub), number=r, repeat=5)) / r
    print(f'N={n}: numpy {tn*1e6:.1f} µs, numba {tb*1e6:.1f} µs')
