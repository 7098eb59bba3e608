"""Engine runs on Dask (:mod:`pmlsm_sim.commands.distributed`): a local cluster of two worker
processes and a cluster that is already running give the serial run's results, bit for bit.

The clusters listen on 127.0.0.1 only and are closed by the test (a bounded wait each)."""
from __future__ import annotations

import hashlib
import sys

import cloudpickle
import numpy as np
import pytest

from pmlsm_sim.commands.distributed import run_jobs
from pmlsm_sim.bench.engine import Engine
from pmlsm_sim.bench.errors import InputError
from pmlsm_sim.bench.scenario import load_scenario
from pmlsm_sim.commands.sweep import sweep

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


def test_workers_with_a_scheduler_is_refused():
    with pytest.raises(InputError, match='--workers sets the local cluster'):
        run_jobs(abs, [1, 2], workers=2, scheduler='tcp://127.0.0.1:9', progress=False)


def test_a_drawn_scenario_keeps_the_files_own_motor_settings():
    """weak-drive-spring-vgacc gives axis 3 a 5 A drive; a model draw scales mass, friction
    and k_t of the file's motors and keeps that (before, the draw rebuilt the motors from the
    catalogue and the 5 A were lost)."""
    import numpy as np

    from pmlsm_sim.commands.sweep import drawn_scenario
    base = load_scenario('weak-drive-spring-vgacc')
    factors = np.array([[1.1, 0.9, 1.0], [1.0, 1.0, 1.0], [0.8, 1.2, 1.05]])
    sc = drawn_scenario(base.source, 1.0, factors)
    assert [m.peak_current_A for m in sc.motors] == [m.peak_current_A for m in base.motors]
    assert base.motors[2].peak_current_A == 5.0
    for m, b, f in zip(sc.motors, base.motors, factors):
        assert (m.mass_kg, m.viscous_friction_Nspm, m.force_constant_NpA) == (
            b.mass_kg * f[0], b.viscous_friction_Nspm * f[1], b.force_constant_NpA * f[2])
