"""One BLAS thread in the node executables and the command line, unless the user set a count."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

from excavator_payload.threads import BLAS_THREADS

PROBE = ('import os, {module}; import numpy; '
         'print(",".join(os.environ.get(n, "") for n in {names!r}), len(os.listdir("/proc/self/task")))')


def _probe(module: str, **env: str) -> tuple[list[str], int]:
    clean = {k: v for k, v in os.environ.items() if k not in BLAS_THREADS}
    out = subprocess.run([sys.executable, '-c', PROBE.format(module=module, names=BLAS_THREADS)],
                         env=clean | env, capture_output=True, text=True, check=True, timeout=60).stdout
    values, threads = out.split()
    return values.split(','), int(threads)


@pytest.mark.parametrize('module', ['excavator_payload.nodes.pipeline', 'excavator_payload.nodes.sensor_ingest',
                                    'excavator_payload.nodes.payload_estimator'])
def test_a_node_module_loads_numpy_with_one_blas_thread(module: str) -> None:
    values, _ = _probe(module)
    assert values == ['1'] * len(BLAS_THREADS)


def test_the_users_thread_count_wins() -> None:
    values, _ = _probe('excavator_payload.nodes.pipeline', OPENBLAS_NUM_THREADS='2')
    assert values[0] == '2' and values[1:] == ['1'] * (len(BLAS_THREADS) - 1)


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason='OpenBLAS starts no thread of its own on one core')
def test_numpy_alone_would_start_blas_threads() -> None:
    """The probe can see the difference: numpy imported without the setting starts more threads."""
    _, alone = _probe('sys')
    _, single = _probe('sys', OPENBLAS_NUM_THREADS='1', OMP_NUM_THREADS='1')
    assert alone > single
