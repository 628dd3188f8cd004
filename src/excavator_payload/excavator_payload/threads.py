"""One BLAS thread per process: the suite's matrices are small.

A lift's k×k random-effects solve, a 30-parameter fit, the regressors of a block of samples:
at these sizes BLAS threads cost more than they save, tens of ms a solve on a busy machine
(measured here: weighing the cycles bag takes 0.15 s of CPU on one thread and 1.5 s on two
while another process keeps a core busy), and the threads spin on the cores the nodes and the
machine's other software need. OpenBLAS reads its thread count once, when numpy loads it, so
`single_blas_thread` must run before anything imports numpy: the command line's `main` and
the node executables' package (`excavator_payload.nodes`) call it first. `estimate --jobs N`
runs N processes instead. Imports nothing.
"""
from __future__ import annotations

import os

BLAS_THREADS = ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS')


def single_blas_thread() -> None:
    """Set every BLAS thread count that is not set already to 1 (the user's setting wins)."""
    for name in BLAS_THREADS:
        os.environ.setdefault(name, '1')


__all__ = ['BLAS_THREADS', 'single_blas_thread']
