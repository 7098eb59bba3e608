"""Compile every numba kernel of the bench into numba's on-disk cache, once, at install.

``python -m pmlsm_sim.commands.precompile`` (run by ``make`` after installing the packages) runs
a few short engine runs that between them take every compiled path: the sliding-mode and
the PID laws, with and without the observer, every coordination strategy, the spring and
random loads, a voltage-limited current rise, the identifier and the fuzzy schedule. The
kernels are ``cache=True``: later processes (the engine, every node, a Dask worker) load
them from the cache instead of compiling them (a fresh clone's first 1 s run took 18 s
cold and 2 s warm). It prints how long it took.
"""
from __future__ import annotations

import sys
import time

from pmlsm_axis.stability import loop_problem
from pmlsm_sim.bench.engine import Engine, axis_configs
from pmlsm_sim.bench.scenario import load_scenario

#: (scenario, overrides) whose short runs take every compiled path between them.
RUNS = (('paper-noload-vgacc', {}), ('paper-spring-acc', {}), ('paper-random-vgacc', {}),
        ('paper-noload-parallel', {}), ('paper-noload-master-slave', {}), ('pid-vs-smc', {}),
        ('weak-drive-spring-vgacc', {}), ('payload-vgacc', {}))


def precompile(duration_s: float = 0.3) -> float:
    """Run every case of :data:`RUNS` for ``duration_s``; return the wall time, s."""
    start = time.perf_counter()
    for name, overrides in RUNS:
        sc = load_scenario(name, {'duration_s': duration_s, **overrides})
        engine = Engine(sc)
        engine.drives.plant.compile_kernels()          # the voltage-limited sub-steps
        engine.run()
        loop_problem(axis_configs(sc)[0], sc.sample_time_s)   # the axis nodes' gains check
    return time.perf_counter() - start


def main() -> int:
    seconds = precompile()
    print(f'pmlsm: compiled kernels ready in numba\'s cache ({seconds:.1f} s)', file=sys.stderr)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
