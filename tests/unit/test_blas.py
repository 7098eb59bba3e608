"""One BLAS thread per process (pmlsm_msgs_py, "One BLAS thread"), checked in fresh
interpreters, since OpenBLAS reads its thread count when numpy loads it."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

PROBE = """
import json, sys
order = sys.argv[1]
if order == 'numpy-first':
    import numpy, scipy.linalg
import pmlsm_sim.plant
import numpy, scipy.linalg
from pmlsm_msgs_py.core.blas import threads
print(json.dumps(threads()))
"""


def _threads(order: str, **env: str) -> dict[str, int]:
    base = {k: v for k, v in os.environ.items() if k != 'OPENBLAS_NUM_THREADS'}
    out = subprocess.run([sys.executable, '-c', PROBE, order], env={**base, **env}, capture_output=True, text=True,
                         timeout=120, check=True)
    return json.loads(out.stdout)


@pytest.mark.parametrize('order', ['ours-first', 'numpy-first'])
def test_every_loaded_openblas_runs_one_thread(order):
    """Every OpenBLAS library loaded (numpy's and scipy's wheels bring one each) at one
    thread, whether a package of ours or numpy was imported first."""
    counts = _threads(order)
    assert counts, 'no OpenBLAS library found loaded'
    assert set(counts.values()) == {1}, counts


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason='OpenBLAS runs one thread on one CPU anyway')
def test_a_user_s_own_thread_count_is_kept():
    """``OPENBLAS_NUM_THREADS`` set by the user wins over the package's default."""
    counts = _threads('ours-first', OPENBLAS_NUM_THREADS='2')
    assert set(counts.values()) == {2}, counts
