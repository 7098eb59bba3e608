"""Engine runs on Dask (:mod:`pmlsm_sim.bench.distributed`): a local cluster of two worker
processes and a cluster that is already running give the serial run's results, bit for bit.

The clusters listen on 127.0.0.1 only and are closed by the test (a bounded wait each)."""
from __future__ import annotations

import hashlib
import sys

import cloudpickle
import numpy as np
import pytest

from pmlsm_sim.bench.distributed import run_jobs
from pmlsm_sim.bench.engine import Engine
from pmlsm_sim.bench.errors import InputError
from pmlsm_sim.bench.scenario import load_scenario
from pmlsm_sim.bench.sweep import sweep

# The workers cannot import this test module: send its functions by value.
cloudpickle.register_pickle_by_value(sys.modules[__name__])


def trace_digest(job: tuple[str, int]) -> tuple[str, str]:
    """SHA-256 of every array of the trace of scenario ``name`` with load seed ``seed``, 1 s."""
    name, seed = job
    trace = Engine(load_scenario(name, {'seed': seed, 'duration_s': 1.0})).run().trace
    digest = hashlib.sha256()
    for key in sorted(vars(trace)):
        digest.update(key.encode())
        digest.update(np.ascontiguousarray(getattr(trace, key)).tobytes())
    return name, digest.hexdigest()


JOBS = [('paper-random-vgacc', 1), ('paper-random-vgacc', 2), ('paper-spring-acc', 3)]


@pytest.mark.timeout(300)
def test_a_local_cluster_of_two_workers_gives_the_serial_traces_bit_for_bit():
    serial = run_jobs(trace_digest, JOBS, workers=1, progress=False)
    on_dask = run_jobs(trace_digest, JOBS, workers=2, progress=False)
    assert on_dask == serial
    assert len({d for _, d in serial}) == len(JOBS)          # the seeds really differ


@pytest.mark.timeout(300)
def test_a_sweep_on_a_running_cluster_equals_the_serial_sweep():
    from distributed import LocalCluster
    serial = sweep('paper-noload-vgacc', 3, duration_s=1.0, workers=1, progress=False)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host='127.0.0.1',
                      dashboard_address=None, silence_logs=40) as cluster:
        remote = sweep('paper-noload-vgacc', 3, duration_s=1.0, scheduler=cluster.scheduler_address, progress=False)
    assert remote == serial
    assert len({tuple(map(tuple, r['factors'])) for r in serial}) == 3


def test_progress_counts_every_run_and_ends_with_the_total(capsys):
    run_jobs(abs, [-1, -2, -3], workers=1, label='demo')
    err = capsys.readouterr().err
    assert 'demo [######              ] 1/3 runs' in err and 'demo [####################] 3/3 runs in' in err


@pytest.mark.timeout(60)
def test_an_unreachable_scheduler_is_a_clear_error():
    with pytest.raises(InputError, match=r'--scheduler tcp://127.0.0.1:9: cannot reach it'):
        run_jobs(abs, [1, 2], scheduler='tcp://127.0.0.1:9', progress=False)
