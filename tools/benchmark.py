"""Benchmarks of the bench, printed as figures (not timed tests).

    python tools/benchmark.py            engine real-time factor (3, 12, 48 axes), a 20-draw
                                         sweep serial and on a local Dask cluster, a small
                                         tuning run, and the fuzzy schedule's per-sample cost
                                         beside scikit-fuzzy's
    python tools/benchmark.py --ros      also the lockstep real-time factor of the ROS graph:
                                         one process per node, --composed (control topics handed
                                         over in-process), --composed --no-intra-process (through
                                         DDS) and the engine, measured side by side in one run
    python tools/benchmark.py --scale 3 6 12 24 48
                                         lockstep real-time factor against the number of axes,
                                         the same four side by side
    python tools/benchmark.py --realtime [--duration 60] [--callbacks] [--only processes|composed|composed-dds]
                                         real-time mode (1 kHz wall clock), one process per node,
                                         --composed and --composed through DDS: deadline misses,
                                         state-to-command latency, control-period jitter; with
                                         --callbacks the nodes also time every callback
                                         (profile_callbacks) and the table of their per-call cost
                                         follows
    python tools/benchmark.py --memory [--minutes 10] [--only composed|composed-dds]
                                         resident set size (VmRSS) of every node process shortly
                                         after motion starts and at the end of a long real-time run
                                         (one process per node, or the composed process)
    python tools/benchmark.py --view [--duration 10] [--repeats 3]
                                         composed real time without a viewer and with one and a
                                         Foxglove client subscribed to every channel, alternately:
                                         deadline misses side by side
    python tools/benchmark.py --rt-figures [--duration 10] [--repeats 5] [--cases quiet hogs ...]
                                         composed real time quiet, beside two CPU hogs, recorded,
                                         viewed, with DDS readers of every topic, at 12 axes, and one
                                         process per node, alternating (tools/realtime_figures.py)
    python tools/benchmark.py --record [--duration 10]
                                         each graph unrecorded and recorded side by side: composed
                                         real time (in-process recorder) quiet and beside two CPU
                                         hogs, composed and one-process-per-node lockstep: deadline
                                         misses, steady-state max |e|, real-time factor, and whether
                                         the bag holds exactly what the nodes published
    --watchdog 200 --coordinator-timeout 100
                                         with --realtime / --memory: the fault suite's relaxed
                                         supervision (the 5-sample watchdog stops a process graph
                                         on this machine within 0.5 s); --keep DIR keeps the runs

Real-time factor = simulated seconds per wall-clock second. Every ROS run uses its own
ROS_DOMAIN_ID and localhost-only discovery.
"""
from __future__ import annotations

import argparse
import json
import os
import threading
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from pmlsm_coordinator.fuzzy import MamdaniGainSchedule, rule_list
from pmlsm_sim.bench.engine import Engine
from pmlsm_sim.bench.scenario import load_scenario


def engine_rtf(name: str, axes: int, duration_s: float, compiled: bool = True) -> float:
    sc = load_scenario(name, {'axes': axes, 'duration_s': duration_s})
    result = Engine(sc).run(compiled=compiled)
    return sc.duration_s / result.wall_s


def engine_rows(duration_s: float) -> None:
    """The engine's cost per sample at 3, 12 and 48 axes, compiled loop beside the Python loop
    (``compiled=False``: every sample through the pieces' methods, the engine as it was
    before the loop was compiled) in the same run, and the compiled loop's share of samples."""
    print(f'\n## engine, paper-noload-vgacc, {duration_s:g} s (20 kHz current loop inside): '
          'compiled loop | Python loop, same run')
    engine_rtf('paper-noload-vgacc', 3, 0.5)       # load every numba kernel (compiled once, cached on disk)
    for axes in (3, 12, 48):
        fast = engine_rtf('paper-noload-vgacc', axes, duration_s)
        slow = engine_rtf('paper-noload-vgacc', axes, duration_s, compiled=False)
        print(f'  {axes:3d} axes: {fast:6.1f} | {slow:5.1f} x real time;  {1e3 / fast:5.1f} | {1e3 / slow:5.1f} us per '
              f'1 ms sample;  {1e3 / fast / axes:4.2f} | {1e3 / slow / axes:4.1f} us per axis-sample;  '
              f'{fast / slow:4.1f} x faster', flush=True)


def scenario_rows() -> None:
    """Every shipped scenario at its own length, warm (its kernels loaded by a short run
    first): the compiled loop beside the Python loop (``compiled=False``) in the same run,
    the compiled loop's cost per axis-sample and its share of the samples, and the fixed
    cost of a run around the loop (building the scenario and the engine, the metrics, and
    writing ``metrics.json``), ms."""
    from pmlsm_sim.bench.results import write_run
    from pmlsm_sim.bench.scenario import builtin_scenarios
    print('\n## engine, every shipped scenario, warm: compiled loop | Python loop, same run')
    print('  scenario                      s    compiled | Python loop, x real time   us per axis-sample   '
          'speed-up   compiled share   fixed cost, ms')
    with tempfile.TemporaryDirectory() as tmp:
        for name in sorted(builtin_scenarios()):
            Engine(load_scenario(name, {'duration_s': 0.5})).run()
            start = time.perf_counter()
            sc = load_scenario(name)
            engine = Engine(sc)
            result = engine.run()
            write_run(result, Path(tmp) / name, plots=False)
            fixed_s = time.perf_counter() - start - result.wall_s
            slow = Engine(sc).run(compiled=False).wall_s
            samples = len(result.trace.t)
            share = result.extra['compiled_samples'] / samples
            print(f'  {name:28s} {sc.duration_s:4.0f}  {sc.duration_s / result.wall_s:7.1f} | '
                  f'{sc.duration_s / slow:5.1f}              {1e6 * result.wall_s / samples / sc.axes:5.2f} | '
                  f'{1e6 * slow / samples / sc.axes:5.1f}       {slow / result.wall_s:5.1f} x   {share:7.1%}'
                  f'          {1e3 * fixed_s:6.1f}', flush=True)


def piece_rows(calls: int = 20000) -> None:
    """The per-sample call of each piece from Python (what its node runs each sample), on
    the paper scenario's 3 axes mid-run: the mean of ``calls`` calls, us."""
    engine = Engine(load_scenario('paper-noload-vgacc', {'duration_s': 2.0}))
    engine.run(compiled=False)                      # every kernel loaded; the objects mid-run
    axes, coordinator, identifier = engine.axes, engine.coordinator, engine.identifier
    drives = engine.scenario.cabinet().drives(10 * calls + 10, 1e-3)
    y, comp, force, zero = np.array([0.03, 0.0301, 0.0299]), np.zeros(3), np.array([1.0, 2.0, 3.0]), np.zeros(3)

    def drives_sample() -> None:
        drives.measure()
        drives.apply(zero)
    pieces = {'AxisController.update': lambda: axes.update(0.0, 1e-3, y, 0.03, 0.0, 0.0, comp),
              'Coordinator.update': lambda: coordinator.update(0.0, 1e-3, 0.03, y, identifier.mass_kg,
                                                               identifier.friction_Nspm, identifier.converged),
              'MoverIdentifier.update': lambda: identifier.update(0.0, 1e-3, y, force),
              'SimulatedDrives.measure + apply': drives_sample}
    print(f'\n## each piece\'s sample from Python, 3 axes, mean of {calls} calls')
    for name, call in pieces.items():
        call()
        start = time.perf_counter()
        for _ in range(calls):
            call()
        print(f'  {name:32s} {(time.perf_counter() - start) / calls * 1e6:7.2f} us', flush=True)


BLAS_PROBE = """
import sys, time
if sys.argv[1] == 'ours':
    import pmlsm_sim.plant                       # any pmlsm package first: one BLAS thread
import numpy as np, scipy.linalg
a = np.zeros((7, 7)); a[:4, :4] = np.diag([-40.0, -40.0, 0.0, -0.1]) * 5e-5; a[2, 3] = 5e-5; a[3, 1] = 8e-3
scipy.linalg.expm(a)
times = []
for _ in range(5):
    start = time.perf_counter()
    scipy.linalg.expm(a)
    times.append(time.perf_counter() - start)
print(min(times) * 1e6)
"""


def blas_rows(processes: int = 8) -> None:
    """scipy's expm of a 7x7 matrix (the plant's sub-step; the fastest of 5 calls) in fresh
    processes: OpenBLAS's default threads against the one thread the packages ask for
    (:mod:`pmlsm_msgs_py`, "One BLAS thread"), alternating; min / median / max, us."""
    env = {k: v for k, v in os.environ.items() if k != 'OPENBLAS_NUM_THREADS'}
    got: dict[str, list[float]] = {'default': [], 'ours': []}
    for _ in range(processes):
        for side in got:
            out = subprocess.run([sys.executable, '-c', BLAS_PROBE, side], env=env, capture_output=True, text=True,
                                 timeout=120, check=True)
            got[side].append(float(out.stdout))
    print(f'\n## BLAS threads: expm of a 7x7 matrix, fastest of 5 calls, {processes} fresh processes each')
    for side, label in (('default', "OpenBLAS's default threads"), ('ours', 'one thread (import pmlsm_*)')):
        v = sorted(got[side])
        print(f'  {label:30s} min {v[0]:8.0f}   median {v[len(v) // 2]:8.0f}   max {v[-1]:8.0f} us')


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
    rules = [ctrl.Rule(inputs[name][in_set], out[out_set]) for name, in_set, out_set in rule_list()]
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


# The graphs compared: (composed, intra_process) of each label.
GRAPHS = {'one process per node': (False, False), 'composed': (True, True), 'composed, through DDS': (True, False)}


def ros_rtfs(name: str, duration_s: float, axes: int | None = None) -> dict[str, float]:
    """Lockstep real-time factor of each graph in GRAPHS and of the engine, one after the other
    (None for a graph that did not finish within the launcher's time limit)."""
    from pmlsm_sim.commands.launch import Launcher, LaunchError
    out: dict[str, float | None] = {}
    for label, (composed, intra_process) in GRAPHS.items():
        sc = load_scenario(name, {'duration_s': duration_s, 'axes': axes})
        with tempfile.TemporaryDirectory() as tmp:     # the launcher claims a free domain
            try:
                result = Launcher(sc, Path(tmp), 'lockstep', composed, intra_process=intra_process).run()
            except LaunchError as exc:
                print(f'  ({label}, {len(sc.axis_names)} axes: {exc})',
                      flush=True)
                out[label] = None
                continue
        out[label] = result.metrics['realtime_factor']
    out['engine'] = engine_rtf(name, axes or 3, duration_s)
    return out


def profile_override(path: Path, names: list[str]) -> Path:
    """A parameter file that turns ``profile_callbacks`` on in every node."""
    import yaml
    path.write_text(yaml.safe_dump({n: {'ros__parameters': {'profile_callbacks': True}} for n in names}))
    return path


def realtime_run(name: str, duration_s: float, composed: bool, callbacks: bool, out: Path,
                 on_start: Callable[[object], None] | None = None, supervision: dict | None = None,
                 intra_process: bool = True) -> dict:
    """One real-time launch; returns its metrics' "realtime" block, every node's callback
    figures (if ``callbacks``) and the launcher's wall time. ``on_start(launcher)`` runs in a
    thread once the node processes exist (the memory sampler)."""
    from pmlsm_sim.commands.launch import Launcher
    sc = load_scenario(name, {'duration_s': duration_s, **({'supervision': supervision} if supervision else {})})
    names = ['sim', *sc.axis_names, 'identifier', 'coordinator']
    override = profile_override(out / 'profile.yaml', names) if callbacks else None
    launcher = Launcher(sc, out, 'realtime', composed, params_override=override,   # claims a free domain
                        intra_process=intra_process)
    thread = None
    if on_start is not None:
        thread = threading.Thread(target=on_start, args=(launcher,), daemon=True)
        thread.start()
    start = time.monotonic()
    result = launcher.run()
    wall = time.monotonic() - start
    if thread is not None:
        thread.join(timeout=30)
    doc = {'realtime': result.metrics.get('realtime', {}), 'wall_s': wall,
           'faults': result.metrics.get('faults', []), 'callbacks': {}}
    for node in names:
        try:
            summary = json.loads((out / f'{node}_summary.json').read_text())
        except (OSError, ValueError):
            continue
        if 'callback_us' in summary:
            doc['callbacks'][node] = summary['callback_us']
    return doc


def print_realtime(runs: dict[str, dict]) -> None:
    print('  what                                 ' + ''.join(f'{k:>22s}' for k in runs))
    rows = [('ticks', lambda r: f"{r['ticks']:d}"),
            ('deadline misses', lambda r: f"{r['deadline_misses']:d}"),
            ('deadline miss ratio (target < 1 %)', lambda r: f"{100 * r['deadline_miss_ratio']:.2f} %"),
            ('most misses in a row (target 1)', lambda r: f"{r['max_misses_in_a_row']:d}"),
            ('state->command latency p50, us', lambda r: f"{r['latency_us']['p50']:.0f}"),
            ('state->command latency p99, us', lambda r: f"{r['latency_us']['p99']:.0f}"),
            ('state->command latency max, us', lambda r: f"{r['latency_us']['max']:.0f}"),
            ('control period p50, us', lambda r: f"{r['period_us']['p50']:.0f}"),
            ('control period p99, us', lambda r: f"{r['period_us']['p99']:.0f}"),
            ('control period min / max, us', lambda r: f"{r['period_us']['min']:.0f} / {r['period_us']['max']:.0f}"),
            ('period jitter |T - 1 ms| p50, us', lambda r: f"{r['period_jitter_us']['p50']:.0f}"),
            ('period jitter |T - 1 ms| p99, us', lambda r: f"{r['period_jitter_us']['p99']:.0f}"),
            ('period jitter |T - 1 ms| max, us', lambda r: f"{r['period_jitter_us']['max']:.0f}"),
            ('late commands applied', lambda r: f"{r['late_commands_applied']:d}"),
            ('oldest command held, samples', lambda r: f"{r['max_command_age_samples']:d}"),
            ('ticks coasting (command too old)', lambda r: f"{r['coasting_ticks']:d}")]
    for label, get in rows:
        cells = []
        for run in runs.values():
            try:
                cells.append(get(run['realtime']))
            except (KeyError, TypeError):
                cells.append('-')
        print(f'  {label:37s}' + ''.join(f'{c:>22s}' for c in cells))
    print('  launcher wall time, s                ' + ''.join(f"{r['wall_s']:>22.1f}" for r in runs.values()))
    print('  faults (first at sample)             ' + ''.join(
        f"{len(r['faults']):>14d} ({min(f.get('sample', -1) for f in r['faults']) if r['faults'] else '-':>5})"
        for r in runs.values()))
    for label, r in runs.items():
        print(f"  supervision ({label}): {r['supervision']}")
    if any(r['faults'] for r in runs.values()):
        print('  (a faulted drive is quick-stopped and no longer counted in the deadline misses: the figures '
              'of a run with faults cover the healthy axes only)')


def print_callbacks(runs: dict[str, dict]) -> None:
    print('  run                   node         callback             calls     p50 us   p99 us   max us')
    for label, run in runs.items():
        for node, cbs in run['callbacks'].items():
            for cb, f in cbs.items():
                if not f['calls']:
                    continue
                print(f"  {label:21s} {node:12s} {cb:18s} {f['calls']:8d} {f['p50']:9.1f} {f['p99']:8.1f} "
                      f"{f['max_ever']:8.0f}")


def node_pids(launcher) -> dict[str, list[int]]:
    """The pids in each node's process group (the node itself, and any ``ros2 run`` wrapper)."""
    groups = {n.popen.pid: n.name for n in launcher.nodes if n.popen is not None}
    out: dict[str, list[int]] = {name: [] for name in groups.values()}
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / 'stat').read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(')') + 2:].split()
        pgid = int(fields[2])
        if pgid in groups:
            out[groups[pgid]].append(int(entry.name))
    return out


def rss_kib(pid: int) -> int | None:
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def node_rss(launcher) -> dict[str, tuple[int, int]]:
    """Node -> (pid, VmRSS KiB) of the largest process of its group (the Python node)."""
    out = {}
    for name, pids in node_pids(launcher).items():
        sizes = [(rss_kib(p) or 0, p) for p in pids]
        if sizes:
            kib, pid = max(sizes)
            out[name] = (pid, kib)
    return out


class RssSampler:
    """Samples every node's VmRSS: ``settle_s`` after the sim says the graph is matched
    (motion has started) and then every ``every_s`` until the sim exits; the last full sample
    is the end figure."""

    def __init__(self, duration_s: float, settle_s: float = 10.0, every_s: float = 10.0) -> None:
        self.duration_s, self.settle_s, self.every_s = duration_s, settle_s, every_s
        self.samples: list[tuple[float, dict]] = []      # (s since motion started, node -> (pid, KiB))
        self.expected = 0

    def __call__(self, launcher) -> None:
        deadline = time.monotonic() + 120 + 2 * self.duration_s
        logs = [launcher.out / 'logs' / 'sim.log', launcher.out / 'logs' / 'composed.log']
        matched = None
        while time.monotonic() < deadline and matched is None:
            for log in logs:
                try:
                    if 'graph matched' in log.read_text(errors='replace'):
                        matched = time.monotonic()
                except OSError:
                    pass
            time.sleep(0.1)
        if matched is None:
            return
        self.expected = len(launcher.nodes)
        next_at = matched + self.settle_s
        while time.monotonic() < deadline:
            time.sleep(max(0.0, next_at - time.monotonic()))
            sim = next((n for n in launcher.nodes if n.name in ('sim', 'composed')), None)
            if sim is None or sim.popen.poll() is not None:
                return
            sample = node_rss(launcher)
            if len(sample) == self.expected and all(k > 0 for _, k in sample.values()):
                self.samples.append((time.monotonic() - matched, sample))
            next_at += self.every_s


def print_memory(sampler: RssSampler) -> None:
    if len(sampler.samples) < 2:
        print('  too few samples of the node processes')
        return
    (t0, first), (t1, last) = sampler.samples[0], sampler.samples[-1]
    print(f'  start: {t0:.0f} s after motion started; end: {t1:.0f} s (last sample before the sim finished); '
          f'{len(sampler.samples)} samples every {sampler.every_s:.0f} s')
    print('  node           pid     start MiB   end MiB   peak MiB   growth   (target < 5 %)')
    for name, (pid, kib0) in first.items():
        kib1 = last[name][1]
        peak = max(s[name][1] for _, s in sampler.samples if name in s)
        print(f'  {name:12s} {pid:7d}  {kib0 / 1024:10.1f} {kib1 / 1024:9.1f} {peak / 1024:10.1f}   '
              f'{100 * (kib1 - kib0) / kib0:+6.2f} %')
    total0 = sum(k for _, k in first.values())
    total1 = sum(v[1] for v in last.values())
    print(f'  {"all":12s} {"":7s}  {total0 / 1024:10.1f} {total1 / 1024:9.1f} {"":10s}   '
          f'{100 * (total1 - total0) / total0:+6.2f} %')


def first_run_rows() -> None:
    """A 1 s ``pmlsm run`` in a fresh process: with numba's cache empty (what a first run
    after install did before ``make`` filled it) and with the cache ``make`` fills."""
    import subprocess
    pmlsm = str(Path(sys.executable).with_name('pmlsm'))
    print('\n## first run in a fresh process: pmlsm run paper-noload-vgacc --duration 1')
    for label, cold in (('empty numba cache (compiles every kernel)', True), ('the cache make fills', False)):
        with tempfile.TemporaryDirectory(prefix='bench-first-') as tmp:
            env = dict(os.environ, **({'NUMBA_CACHE_DIR': tmp} if cold else {}))
            start = time.perf_counter()
            subprocess.run([pmlsm, 'run', 'paper-noload-vgacc', '--duration', '1', '--no-plots', '--out',
                            str(Path(tmp) / 'run')], env=env, check=True, capture_output=True)
            print(f'  {label:44s} {time.perf_counter() - start:6.1f} s')


def distributed_rows(draws: int = 20, duration_s: float = 5.0) -> None:
    """A sweep serial and on a local Dask cluster (one worker per core), and a small tuning
    run on Dask: wall times side by side in this run, and whether the sweeps agree."""
    from pmlsm_sim.commands.distributed import default_workers, run_jobs
    from pmlsm_sim.commands.sweep import sweep
    from pmlsm_sim.commands.tune import TuneSettings, tune
    workers = default_workers(draws)
    print(f'\n## {draws}-draw sweep of paper-noload-vgacc, {duration_s:g} s per run')
    start = time.perf_counter()
    serial = sweep('paper-noload-vgacc', draws, duration_s=duration_s, workers=1, progress=False)
    serial_s = time.perf_counter() - start
    start = time.perf_counter()
    on_dask = sweep('paper-noload-vgacc', draws, duration_s=duration_s, workers=workers, progress=False)
    dask_s = time.perf_counter() - start
    start = time.perf_counter()
    run_jobs(abs, [-1] * workers, workers=workers, progress=False)
    cluster_s = time.perf_counter() - start
    print(f'  serial, in this process:            {serial_s:6.1f} s')
    print(f'  local Dask cluster, {workers} workers:      {dask_s:6.1f} s  ({serial_s / dask_s:.2f} x; '
          f'cluster start-up included); same rows as serial: {on_dask == serial}')
    print(f'  (starting and stopping the cluster alone: {cluster_s:.1f} s; each worker also loads the compiled '
          'kernels once)')
    settings = TuneSettings('acc', trials=8, seeds=1, draws=1, duration_s=2.0, batch=4)
    start = time.perf_counter()
    result = tune(settings, workers=workers, progress=False)
    print(f'\n## pmlsm tune acc, {settings.trials} candidates x {len(result["cases"])} cases of '
          f'{settings.duration_s:g} s, {workers} Dask workers: {time.perf_counter() - start:.1f} s')


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--ros', action='store_true', help='also benchmark the ROS graph')
    parser.add_argument('--duration', type=float, default=None,
                        help='simulated seconds per run (default 5, with --realtime 60)')
    parser.add_argument('--realtime', action='store_true',
                        help='only the real-time mode figures (processes and composed)')
    parser.add_argument('--only', choices=('processes', 'composed', 'composed-dds'),
                        help='with --realtime: only this graph (composed-dds: composed, control topics through DDS)')
    parser.add_argument('--callbacks', action='store_true',
                        help='with --realtime: turn profile_callbacks on and print each callback\'s cost')
    parser.add_argument('--watchdog', type=int, metavar='SAMPLES',
                        help='with --realtime/--memory: the drives\' watchdog (default: the scenario\'s, 5)')
    parser.add_argument('--coordinator-timeout', type=int, metavar='SAMPLES',
                        help='with --realtime/--memory: the axes\' coordinator time-out (default: the scenario\'s, 3)')
    parser.add_argument('--memory', action='store_true',
                        help='only the resident size of every node process over a long real-time run')
    parser.add_argument('--minutes', type=float, default=10.0, help='with --memory: run length, min')
    parser.add_argument('--keep', type=Path, help='keep the run directories under this directory (with '
                        '--rt-figures: the runs that faulted or failed)')
    parser.add_argument('--view', action='store_true',
                        help='composed real time without and with a Foxglove viewer and a client subscribed to '
                             'everything, alternately (--repeats times)')
    parser.add_argument('--repeats', type=int, default=None,
                        help='with --view: runs of each (default 3); with --rt-figures (default 5)')
    parser.add_argument('--pieces', action='store_true',
                        help="only: each piece's per-sample call from Python (what its node runs)")
    parser.add_argument('--blas', action='store_true',
                        help="only: a small matrix function under OpenBLAS's default threads and under one")
    parser.add_argument('--rt-figures', action='store_true',
                        help='real time as it would drive motors (tools/realtime_figures.py): each case '
                             '--repeats runs (default 5) alternating, min / median / max')
    parser.add_argument('--cases', nargs='+', help='with --rt-figures: the cases (default all)')
    parser.add_argument('--record', action='store_true',
                        help='only the recorded-against-unrecorded rows (see the module docstring)')
    parser.add_argument('--scale', type=int, nargs='+', metavar='N',
                        help='only the lockstep real-time factor for these numbers of axes (ROS graph and engine)')
    args = parser.parse_args(argv)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    print(f'# benchmark, {time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}, '
          f'{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; '
          f'load average {" ".join(f"{x:.2f}" for x in os.getloadavg())}')
    if args.realtime or args.memory:
        return ros_realtime_main(args)
    if args.blas:
        blas_rows()
        return 0
    if args.pieces:
        piece_rows()
        return 0
    if args.rt_figures:
        from realtime_figures import CASES, main as rt_main      # tools/realtime_figures.py
        return rt_main(10.0 if args.duration is None else args.duration, 5 if args.repeats is None else args.repeats,
                       tuple(args.cases or CASES), args.keep)
    if args.record:
        return record_main(args)
    if args.view:
        return view_main(args)
    args.duration = 5.0 if args.duration is None else args.duration
    if args.scale:
        engine_rtf('paper-noload-vgacc', 3, 0.5)        # load the numba kernels first
        print(f'\n## lockstep real-time factor against N, paper-noload-vgacc, {args.duration:g} s')
        print('  N    one process per node   composed   composed, through DDS   engine')
        for n in args.scale:
            r = ros_rtfs('paper-noload-vgacc', args.duration, n)
            cell = {k: '-' if v is None else f'{v:.3f}' for k, v in r.items()}
            print(f"  {n:3d}  {cell['one process per node']:>10s}          {cell['composed']:>8s}   "
                  f"{cell['composed, through DDS']:>10s}            {r['engine']:7.2f}", flush=True)
        return 0
    engine_rows(args.duration)
    scenario_rows()
    piece_rows()
    first_run_rows()
    blas_rows()
    distributed_rows()
    ours, theirs, diff = fuzzy_costs()
    print('\n## fuzzy gain schedule, 3 axes per sample, same inputs and universe (201 points)')
    print(f'  pmlsm_coordinator.fuzzy: {ours:8.1f} us/sample')
    print(f'  scikit-fuzzy control:    {theirs:8.1f} us/sample')
    print(f'  ratio (scikit-fuzzy / ours): {theirs / ours:.0f}x;  largest output difference {diff:.2e}')
    if args.ros:
        print(f'\n## lockstep real-time factor of the ROS graph, paper-noload-vgacc, 3 axes, {args.duration:g} s')
        for label, rtf in ros_rtfs('paper-noload-vgacc', args.duration).items():
            print(f'  {label:22s} ' + ('did not finish' if rtf is None else f'{rtf:6.2f} x real time'))
    return 0


def recorded_run(mode: str, composed: bool, record: bool, duration_s: float, hogs: int = 0) -> dict:
    """One launch of paper-noload-vgacc; its figures (``hogs`` CPU hogs run beside it)."""
    import subprocess
    from pmlsm_sim.commands.launch import Launcher
    sc = load_scenario('paper-noload-vgacc', {'duration_s': duration_s})
    hog = [subprocess.Popen(['yes'], stdout=subprocess.DEVNULL) for _ in range(hogs)]   # killed below
    try:
        with tempfile.TemporaryDirectory(prefix='bench-record-') as tmp:
            result = Launcher(sc, Path(tmp), mode, composed, record=record).run()
            cpu = None
            log = Path(tmp) / 'logs' / 'recorder.log'
            if log.exists():
                for line in log.read_text().splitlines():
                    if 'us per message' in line:
                        cpu = float(line.split('CPU ')[1].split(' us')[0])
    finally:
        for h in hog:
            h.kill()
    m = result.metrics
    rt = m.get('realtime') or {}
    recording = m.get('recording') or {}
    return {'misses': rt.get('deadline_miss_ratio'), 'overruns': rt.get('overrun_periods'),
            'ss_max_e_um': max(a['ss_max_abs_e_um'] or 0.0 for a in m['axes']),
            'rtf': rt.get('realtime_factor') or m['realtime_factor'],
            'recorded': None if not record else sum(v['recorded'] for v in recording.get('topics', {}).values()),
            'complete': recording.get('complete') if record else None, 'recorder_cpu_us': cpu,
            'faults': len(m.get('faults') or [])}


def _foxglove_client(port: int, stop, counts: dict) -> None:
    """A Foxglove WebSocket client subscribed to every channel the viewer advertises; counts
    the messages (what a Foxglove app with every panel open would receive)."""
    import asyncio
    import struct
    import websockets

    async def run() -> None:
        while not stop.is_set():
            try:
                ws = await websockets.connect(f'ws://127.0.0.1:{port}', subprotocols=['foxglove.sdk.v1'],
                                              ping_interval=None)
                break
            except OSError:
                await asyncio.sleep(0.2)
        else:
            return
        subscribed = 0
        while not stop.is_set():
            try:
                frame = await asyncio.wait_for(ws.recv(), 0.2)
            except asyncio.TimeoutError:
                continue
            except websockets.exceptions.ConnectionClosed:
                break
            if isinstance(frame, bytes):
                struct.unpack_from('<IQ', frame, 1)
                counts['messages'] = counts.get('messages', 0) + 1
                continue
            doc = json.loads(frame)
            if doc['op'] == 'advertise':
                for channel in doc['channels']:
                    subscribed += 1
                    await ws.send(json.dumps({'op': 'subscribe',
                                              'subscriptions': [{'id': subscribed, 'channelId': channel['id']}]}))
        counts['channels'] = subscribed
    asyncio.run(run())


def viewed_run(view: bool, duration_s: float, rate_hz: float | None = None) -> dict:
    """A composed real-time launch of paper-noload-vgacc, with ``view`` streamed to Foxglove
    and a client subscribed to everything; its figures."""
    import socket
    import threading
    from pmlsm_sim.commands.launch import Launcher
    from pmlsm_sim.view.tap import DEFAULT_RATE_HZ
    sc = load_scenario('paper-noload-vgacc', {'duration_s': duration_s})
    counts: dict = {}
    stop = threading.Event()
    client = None
    options = None
    if view:
        with socket.socket() as s:
            s.bind(('127.0.0.1', 0))
            port = s.getsockname()[1]
        options = {'host': '127.0.0.1', 'port': port, 'rate_hz': DEFAULT_RATE_HZ if rate_hz is None else rate_hz}
        client = threading.Thread(target=_foxglove_client, args=(port, stop, counts), daemon=True)
        client.start()
    try:
        with tempfile.TemporaryDirectory(prefix='bench-view-') as tmp:
            result = Launcher(sc, Path(tmp), 'realtime', True, view=options).run()
    finally:
        stop.set()
        if client is not None:
            client.join(10.0)
    rt = result.metrics.get('realtime') or {}
    return {'misses': rt.get('deadline_miss_ratio'), 'messages': counts.get('messages', 0),
            'channels': counts.get('channels', 0), 'faults': len(result.metrics.get('faults') or [])}


def view_main(args) -> int:
    """Composed real time without a viewer and with one (and a client subscribed to every
    channel), alternately, ``--repeats`` times each: deadline misses side by side."""
    duration = 10.0 if args.duration is None else args.duration
    args.repeats = 3 if args.repeats is None else args.repeats
    print(f'\n## live view, composed real time, paper-noload-vgacc, 3 axes, {duration:g} s per run, '
          f'{args.repeats} runs each, alternately; without | with a viewer and a client subscribed to everything')
    rows = []
    for i in range(args.repeats):
        off = viewed_run(False, duration)
        on = viewed_run(True, duration)
        rows.append((off, on))
        print(f'  run {i + 1}: misses {100 * off["misses"]:.2f} % | {100 * on["misses"]:.2f} %;  '
              f'client received {on["messages"]} messages on {on["channels"]} channels'
              + (f';  faults {off["faults"]} | {on["faults"]}' if off['faults'] or on['faults'] else ''), flush=True)
    mean = [sum(r[j]['misses'] for r in rows) / len(rows) * 100 for j in (0, 1)]
    worst = [max(r[j]['misses'] for r in rows) * 100 for j in (0, 1)]
    print(f'  mean {mean[0]:.2f} % | {mean[1]:.2f} %;  worst {worst[0]:.2f} % | {worst[1]:.2f} %')
    return 0


def record_main(args) -> int:
    duration = 10.0 if args.duration is None else args.duration
    cases = [('composed, real time', 'realtime', True, 0), ('composed, real time, 2 CPU hogs', 'realtime', True, 2),
             ('composed, lockstep', 'lockstep', True, 0), ('one process per node, lockstep', 'lockstep', False, 0)]
    print(f'\n## recording, paper-noload-vgacc, 3 axes, {duration:g} s per run; unrecorded | recorded')
    print('  graph                               misses %          ss max |e| um     real-time factor   '
          'bag = published   recorder CPU/msg')
    for label, mode, composed, hogs in cases:
        off = recorded_run(mode, composed, False, duration, hogs)
        on = recorded_run(mode, composed, True, duration, hogs)

        def pair(key: str, fmt: str) -> str:
            cells = ['-' if r[key] is None else format(r[key] * (100 if key == 'misses' else 1), fmt)
                     for r in (off, on)]
            return f'{cells[0]:>7s} | {cells[1]:<7s}'
        print(f"  {label:34s} {pair('misses', '.2f')}   {pair('ss_max_e_um', '.1f')}   {pair('rtf', '.3f')}   "
              f"{str(on['complete']):>5s} ({on['recorded']})   "
              f"{'-' if on['recorder_cpu_us'] is None else format(on['recorder_cpu_us'], '.0f') + ' us'}"
              + (f"   faults {off['faults']} | {on['faults']}" if off['faults'] or on['faults'] else ''), flush=True)
    print('  (real time: a missed deadline is a sample without its command, or a period the sim\'s timer overran; '
          'composed --record records in-process, one process per node with a recorder process)')
    return 0


def run_dir(args, label: str):
    """A run directory: under --keep if given (kept), else a temporary one."""
    if args.keep:
        path = args.keep / label
        path.mkdir(parents=True, exist_ok=True)
        return _Kept(path)
    return tempfile.TemporaryDirectory(prefix=f'bench-{label}-')


class _Kept:
    def __init__(self, path: Path) -> None:
        self.path = path

    def __enter__(self) -> str:
        return str(self.path)

    def __exit__(self, *exc) -> None:
        return None


def ros_realtime_main(args) -> int:
    name = 'paper-noload-vgacc'
    supervision = {**({'watchdog_samples': args.watchdog} if args.watchdog else {}),
                   **({'coordinator_timeout_samples': args.coordinator_timeout} if args.coordinator_timeout else {})}
    label = ', '.join(f'{k} {v}' for k, v in supervision.items()) or 'scenario default'
    if args.memory:
        duration = args.minutes * 60.0
        sampler = RssSampler(duration)
        composed = args.only in ('composed', 'composed-dds')
        graph = {'composed': 'composed (in-process delivery)', 'composed-dds': 'composed through DDS'}.get(
            args.only, 'one process per node')
        print(f'\n## resident set size (VmRSS) of every node process, real time, {name}, 3 axes, '
              f'{graph}, {duration:g} s', flush=True)
        with run_dir(args, 'memory') as tmp:
            run = realtime_run(name, duration, composed, False, Path(tmp), on_start=sampler, supervision=supervision,
                               intra_process=args.only != 'composed-dds')
        print_memory(sampler)
        r = run['realtime']
        print(f"  (that run: {r.get('ticks')} ticks, "
              f"deadline miss ratio {100 * r.get('deadline_miss_ratio', 0):.2f} %, "
              f"{len(run['faults'])} faults, supervision: {label}, launcher wall {run['wall_s']:.0f} s)")
        return 0
    duration = 60.0 if args.duration is None else args.duration
    graphs = {'processes': (False, False), 'composed': (True, True), 'composed-dds': (True, False)}
    if args.only:
        graphs = {args.only: graphs[args.only]}
    runs = {}
    for graph, (composed, intra_process) in graphs.items():
        with run_dir(args, f'realtime-{graph}') as tmp:
            runs[graph] = realtime_run(name, duration, composed, args.callbacks, Path(tmp), supervision=supervision,
                                       intra_process=intra_process)
        runs[graph]['supervision'] = label
        print(f'  ({graph}: done in {runs[graph]["wall_s"]:.0f} s)', flush=True)
    what = ', callbacks timed (profile_callbacks)' if args.callbacks else ''
    print(f'\n## real-time mode, {name}, 3 axes, 1 kHz, {duration:g} s{what}')
    print_realtime(runs)
    if args.callbacks:
        print('\n## per-call wall time of each node callback (p50 / p99 over the last 65536 calls, max over all)')
        print_callbacks(runs)
    return 0


if __name__ == '__main__':
    sys.exit(main())
