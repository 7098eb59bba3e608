"""Benchmarks of the bench, printed as figures (not timed tests).

    python tools/benchmark.py            engine real-time factor (3, 12, 48 axes) and the
                                         fuzzy schedule's per-sample cost beside scikit-fuzzy's
    python tools/benchmark.py --ros      also the lockstep real-time factor of the ROS graph:
                                         one process per node, --composed, and the engine,
                                         measured side by side in one run
    python tools/benchmark.py --scale 3 6 12 24 48
                                         lockstep real-time factor against the number of axes,
                                         processes / composed / engine side by side

Real-time factor = simulated seconds per wall-clock second. Every ROS run uses its own
ROS_DOMAIN_ID and localhost-only discovery.
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from pmlsm_coordinator.fuzzy import RULES, SETS, MamdaniGainSchedule
from pmlsm_sim.bench.engine import Engine
from pmlsm_sim.bench.scenario import load_scenario


def engine_rtf(name: str, axes: int, duration_s: float) -> float:
    sc = load_scenario(name, {'axes': axes, 'duration_s': duration_s})
    result = Engine(sc).run()
    return sc.duration_s / result.wall_s


def skfuzzy_system(resolution: int):
    import skfuzzy as fuzz
    from skfuzzy import control as ctrl
    universe = np.linspace(-1.0, 1.0, resolution)
    shapes = {'NB': [-1, -1, 0], 'Z0': [-1, 0, 1], 'PB': [0, 1, 1]}
    inputs = {}
    for name in ('error', 'mass', 'friction'):
        a = ctrl.Antecedent(universe, name)
        for s, abc in shapes.items():
            a[s] = fuzz.trimf(universe, abc)
        inputs[name] = a
    out = ctrl.Consequent(universe, 'gain', defuzzify_method='centroid')
    for s, abc in shapes.items():
        out[s] = fuzz.trimf(universe, abc)
    rules = [ctrl.Rule(inputs[name][SETS[j]], out[RULES[name][j]]) for name in RULES for j in range(3)]
    return ctrl.ControlSystemSimulation(ctrl.ControlSystem(rules))


def fuzzy_costs(n_axes: int = 3, samples: int = 300) -> tuple[float, float, float]:
    """(ours us/sample, scikit-fuzzy us/sample, largest |difference|) on the same inputs."""
    rng = np.random.default_rng(0)
    inputs = rng.uniform(-1, 1, (samples, n_axes, 3))
    schedule = MamdaniGainSchedule()
    schedule.infer(inputs[0])                      # load the numba kernel first
    start = time.perf_counter()
    ours = np.array([schedule.infer(x) for x in inputs])
    ours_us = (time.perf_counter() - start) / samples * 1e6
    sim = skfuzzy_system(schedule.config.resolution)
    theirs = np.zeros_like(ours)
    start = time.perf_counter()
    for k, x in enumerate(inputs):
        for i in range(n_axes):
            sim.input['error'], sim.input['mass'], sim.input['friction'] = x[i]
            sim.compute()
            theirs[k, i] = sim.output['gain']
    theirs_us = (time.perf_counter() - start) / samples * 1e6
    return ours_us, theirs_us, float(np.max(np.abs(ours - theirs)))


def ros_rtfs(name: str, duration_s: float, axes: int | None = None) -> dict[str, float]:
    from pmlsm_sim.bench.launch import Launcher
    out = {}
    for composed in (False, True):
        sc = load_scenario(name, {'duration_s': duration_s, 'axes': axes})
        with tempfile.TemporaryDirectory() as tmp:     # the launcher claims a free domain
            result = Launcher(sc, Path(tmp), 'lockstep', composed).run()
        out['composed' if composed else 'one process per node'] = result.metrics['realtime_factor']
    out['engine'] = engine_rtf(name, axes or 3, duration_s)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--ros', action='store_true', help='also benchmark the ROS graph')
    parser.add_argument('--duration', type=float, default=5.0, help='simulated seconds per run')
    parser.add_argument('--scale', type=int, nargs='+', metavar='N',
                        help='only the lockstep real-time factor for these numbers of axes (ROS graph and engine)')
    args = parser.parse_args(argv)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    print(f'# benchmark, {time.strftime("%Y-%m-%d")}, {platform.processor() or platform.machine()}, '
          f'{os.cpu_count()} cores, Python {platform.python_version()}')
    if args.scale:
        engine_rtf('paper-noload-vgacc', 3, 0.5)        # load the numba kernels first
        print(f'\n## lockstep real-time factor against N, paper-noload-vgacc, {args.duration:g} s')
        print('  N    one process per node   composed   engine')
        for n in args.scale:
            r = ros_rtfs('paper-noload-vgacc', args.duration, n)
            print(f"  {n:3d}  {r['one process per node']:10.3f}          {r['composed']:8.3f}   {r['engine']:7.2f}",
                  flush=True)
        return 0
    print('\n## engine real-time factor, paper-noload-vgacc (20 kHz current loop inside)')
    engine_rtf('paper-noload-vgacc', 3, 3.0)       # load every numba kernel (compiled once, cached on disk)
    for axes in (3, 12, 48):
        rtf = engine_rtf('paper-noload-vgacc', axes, args.duration)
        print(f'  {axes:3d} axes: {rtf:6.1f} x real time  ({1e3 / rtf:.0f} us wall per 1 ms sample)')
    ours, theirs, diff = fuzzy_costs()
    print('\n## fuzzy gain schedule, 3 axes per sample, same inputs and universe (201 points)')
    print(f'  pmlsm_coordinator.fuzzy: {ours:8.1f} us/sample')
    print(f'  scikit-fuzzy control:    {theirs:8.1f} us/sample')
    print(f'  ratio (scikit-fuzzy / ours): {theirs / ours:.0f}x;  largest output difference {diff:.2e}')
    if args.ros:
        print(f'\n## lockstep real-time factor of the ROS graph, paper-noload-vgacc, 3 axes, {args.duration:g} s')
        for label, rtf in ros_rtfs('paper-noload-vgacc', args.duration).items():
            print(f'  {label:22s} {rtf:6.2f} x real time')
    return 0


if __name__ == '__main__':
    sys.exit(main())
