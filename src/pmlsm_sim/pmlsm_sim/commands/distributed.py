"""Many engine runs at once, on Dask (``dask.distributed``): sweeps, accuracy runs and tuning.

:func:`run_jobs` maps a function over jobs and returns the results in the jobs' order:

* ``workers=1`` and no scheduler: one after the other in this process (no Dask at all);
* otherwise, by default, on a local cluster of ``workers`` worker processes (one thread
  each, default: the machine's cores) that it starts and stops itself, listening on
  127.0.0.1 only, with no dashboard;
* ``scheduler='tcp://HOST:8786'``: on a cluster someone already runs. Start one with
  ``dask scheduler`` on one machine and ``dask worker tcp://HOST:8786 --nthreads 1`` on each
  (every worker needs this project installed: ``make`` in a clone, or the same wheels). The
  jobs are small (a scenario name and a few numbers) and so are the results (metrics).

Each run is deterministic (the engine draws its random loads from their seeds), so the
results are bit-identical to a serial run for the same seeds, wherever the runs went. While
they run a progress line on stderr counts completed runs of the total with an estimate of
the time left.
"""
from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from pmlsm_sim.bench.errors import InputError

T = TypeVar('T')


def default_workers(jobs: int) -> int:
    """The machine's cores, at most one per job."""
    return max(1, min(os.cpu_count() or 1, jobs))


def _eta(done: int, total: int, elapsed_s: float) -> str:
    if done == 0:
        return 'estimating'
    left = elapsed_s / done * (total - done)
    return f'{left:.0f} s left' if left < 120 else f'{left / 60:.1f} min left'


class Progress:
    """``label [######              ] 3/20 runs, 41 s left`` on one line of ``stream``,
    rewritten as runs complete."""

    WIDTH = 20                                  # characters of the bar

    def __init__(self, label: str, total: int, stream=None, enabled: bool = True) -> None:
        self.label, self.total, self.done = label, total, 0
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.start = time.monotonic()

    def step(self) -> None:
        self.done += 1
        if self.enabled:
            elapsed = time.monotonic() - self.start
            filled = self.WIDTH * self.done // max(self.total, 1)
            bar = '#' * filled + ' ' * (self.WIDTH - filled)
            print(f'\r{self.label} [{bar}] {self.done}/{self.total} runs, {_eta(self.done, self.total, elapsed)}   ',
                  end='', file=self.stream, flush=True)

    def close(self) -> None:
        if self.enabled:
            print(f'\r{self.label} [{"#" * self.WIDTH}] {self.done}/{self.total} runs in '
                  f'{time.monotonic() - self.start:.1f} s   ',
                  file=self.stream, flush=True)


class Runner:
    """Where jobs run: in this process, on a local cluster it starts, or on a running
    cluster (see the module docstring). A context manager; one cluster serves every
    :meth:`map` until the ``with`` block ends (a tuning run maps a batch at a time).

    Args:
        workers: local worker processes (default: the machine's cores, at most ``jobs``;
            1: in this process). Not with ``scheduler``: that cluster's workers run the jobs.
        scheduler: address of a running cluster's scheduler (``tcp://host:8786``).
        jobs: how many jobs there will be (bounds the default number of workers).

    Raises:
        InputError: ``workers`` below 1, both options, or a scheduler that cannot be
            reached or has no worker within :attr:`WORKER_WAIT_S`.
    """

    WORKER_WAIT_S = 30.0

    def __init__(self, workers: int | None = None, scheduler: str | None = None, jobs: int = 1 << 30) -> None:
        if workers is not None and workers < 1:
            raise InputError(f'--workers = {workers}: at least 1')
        if workers is not None and scheduler is not None:
            raise InputError('--workers sets the local cluster; with --scheduler the running cluster\'s own '
                             'workers run the jobs')
        self.scheduler = scheduler
        self.workers = 1 if scheduler is None and jobs <= 1 else (workers or default_workers(jobs))
        self.client = None
        self.cluster = None

    def __enter__(self) -> Runner:
        if self.scheduler is None and self.workers == 1:
            return self
        from distributed import Client, LocalCluster  # deferred: dask.distributed (0.5 s), only for a Dask run
        if self.scheduler is not None:
            try:
                self.client = Client(self.scheduler, timeout='10s')
            except (OSError, TimeoutError, ValueError) as exc:
                raise InputError(f'--scheduler {self.scheduler}: cannot reach it ({exc})') from None
            try:
                self.client.wait_for_workers(1, timeout=self.WORKER_WAIT_S)
            except TimeoutError:
                self.client.close()
                raise InputError(f'--scheduler {self.scheduler}: no worker joined it within '
                                 f'{self.WORKER_WAIT_S:.0f} s') from None
        else:
            self.cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                        host='127.0.0.1', dashboard_address=None, worker_dashboard_address=None,
                                        silence_logs=40)
            self.client = Client(self.cluster)
        return self

    def __exit__(self, *exc: object) -> None:
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()
        self.client = self.cluster = None

    def map(self, fn: Callable[[Any], T], jobs: Sequence[Any], label: str = 'runs', progress: bool = True) -> list[T]:
        """``[fn(job) for job in jobs]``, in the jobs' order, with a progress line."""
        jobs = list(jobs)
        bar = Progress(label, len(jobs), enabled=progress)
        if self.client is None:
            results = []
            for job in jobs:
                results.append(fn(job))
                bar.step()
            bar.close()
            return results
        from distributed import as_completed  # deferred: dask.distributed (0.5 s), only for a Dask run
        futures = self.client.map(fn, jobs, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        out: list[Any] = [None] * len(jobs)
        for future in as_completed(futures):
            out[index[future.key]] = future.result()
            bar.step()
        bar.close()
        return out


def run_jobs(fn: Callable[[Any], T], jobs: Sequence[Any], *, workers: int | None = None,
             scheduler: str | None = None, label: str = 'runs', progress: bool = True) -> list[T]:
    """``[fn(job) for job in jobs]``, serial or on Dask, on a :class:`Runner` of its own."""
    jobs = list(jobs)
    with Runner(workers, scheduler, len(jobs)) as runner:
        return runner.map(fn, jobs, label, progress)
