"""Real-time figures of the graph (issue 25), printed as a table (not timed tests).

    python tools/benchmark.py --rt-figures [--duration 10] [--repeats 5] [--cases quiet hogs ...]

Each case is run ``--repeats`` times, the cases alternating (quiet, hogs, record, ..., then
again), so that a slow spell of the machine touches every case alike. Per case: missed
deadlines (%), state -> command latency p50 and p99 (us), the control thread's cost per
sample p50 (us, the composed control loop's own account), steady-state max |e| (um), each
as min / median / max over the runs, and the drive faults of all runs. Beside them the
lockstep figure of the same scenario: the engine's steady-state max |e| (the lockstep graph
is bit-identical to the engine, tested), so a real-time row can be read against it.

Cases: ``quiet`` composed; ``hogs`` composed beside two CPU hogs (``yes``); ``record``
composed with the in-process recorder; ``view`` composed with the viewer and a Foxglove
client subscribed to every channel; ``readers`` composed with a ``pmlsm topic hz`` process
on every graph topic (DDS readers: each topic is then written to DDS too); ``axes12``
composed at 12 axes; ``processes`` one process per node (reported, no target: two cores
cannot hold six Python processes at 1 kHz).
"""
from __future__ import annotations

import json
import os
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

CASES = ('quiet', 'hogs', 'record', 'view', 'readers', 'axes12', 'processes')


def _engine_ss_um(axes: int | None, duration_s: float) -> float:
    from pmlsm_sim.bench.engine import Engine
    from pmlsm_sim.bench.scenario import load_scenario
    sc = load_scenario('paper-noload-vgacc', {'duration_s': duration_s, 'axes': axes})
    return max(a['ss_max_abs_e_um'] or 0.0 for a in Engine(sc).run().metrics['axes'])


def one_run(case: str, duration_s: float, keep: Path | None = None) -> dict:
    """One launch of paper-noload-vgacc in real time as ``case`` says; its figures. ``keep``:
    a run that faulted, or that raised before its figures were read, is copied there (its
    logs, summaries and traces, and the side processes' logs) before its temporary
    directory goes."""
    from pmlsm_msgs_py.contract import topics
    from pmlsm_msgs_py.runtime.domains import claim_domain
    from pmlsm_sim.commands.launch import Launcher
    from pmlsm_sim.bench.scenario import load_scenario
    axes = 12 if case == 'axes12' else None
    sc = load_scenario('paper-noload-vgacc', {'duration_s': duration_s, 'axes': axes})
    side: list[subprocess.Popen] = []
    view = None
    stop = threading.Event()
    counts: dict = {}
    client = None
    with claim_domain(1, 99) as claim, tempfile.TemporaryDirectory(prefix=f'bench-rt-{case}-') as tmp:
        env = dict(os.environ, ROS_DOMAIN_ID=str(claim.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                   ROS_LOG_DIR=str(Path(tmp) / 'side_log'))
        try:
            if case == 'hogs':
                # `yes` itself (killed below), not under `timeout`: killing `timeout` leaves its child running
                side += [subprocess.Popen(['yes'], stdout=subprocess.DEVNULL) for _ in range(2)]
            if case == 'readers':
                pmlsm = str(Path(sys.executable).with_name('pmlsm'))
                side += [subprocess.Popen([pmlsm, 'topic', 'hz', t, '--duration', str(duration_s + 30)], env=env,
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                         for t in topics.graph_topics(sc.axis_names) if t != topics.CLOCK]
            if case == 'view':
                from benchmark import _foxglove_client      # tools/ is on the path when run as a script
                from pmlsm_sim.view.tap import DEFAULT_RATE_HZ
                with socket.socket() as s:
                    s.bind(('127.0.0.1', 0))
                    port = s.getsockname()[1]
                view = {'host': '127.0.0.1', 'port': port, 'rate_hz': DEFAULT_RATE_HZ}
                client = threading.Thread(target=_foxglove_client, args=(port, stop, counts), daemon=True)
                client.start()
            launcher = Launcher(sc, Path(tmp) / 'run', 'realtime', case != 'processes', claim.domain_id,
                                record=case == 'record', view=view, force=True)
            metrics: dict = {}
            metrics = launcher.run().metrics
            sim = json.loads((Path(tmp) / 'run' / 'sim_summary.json').read_text())
        finally:
            stop.set()
            for p in side:
                p.kill()
                p.wait()
            if client is not None:
                client.join(10.0)
            if keep is not None and (metrics.get('faults') or sys.exc_info()[0] is not None):
                # a faulted run, or one that did not end with its figures: everything of it (the
                # run directory and the side processes' logs) under a name of its own
                Path(keep).mkdir(parents=True, exist_ok=True)
                kept = tempfile.mkdtemp(prefix=f'{case}-{time.strftime("%H%M%S", time.gmtime())}Z-', dir=keep)
                shutil.copytree(tmp, kept, dirs_exist_ok=True)
                print(f'  (kept in {kept})', flush=True)
    rt = metrics.get('realtime') or {}
    loop = (sim.get('realtime') or {}).get('control_loop') or {}
    return {'misses_pct': 100 * rt.get('deadline_miss_ratio', float('nan')),
            'p50_us': rt['latency_us']['p50'], 'p99_us': rt['latency_us']['p99'],
            'cost_p50_us': (loop.get('sample_cost_us') or {}).get('p50'),
            'ss_um': max(a['ss_max_abs_e_um'] or 0.0 for a in metrics['axes']),
            'faults': len(metrics.get('faults') or []),
            'fault_codes': sorted({f"{f.get('axis', '?')}:{f.get('code', '?')}" for f in metrics.get('faults') or []}),
            'messages_viewed': counts.get('messages'),
            'policy': (rt.get('scheduling') or {}).get('policy')}


def _mmm(values: list) -> str:
    v = [x for x in values if x is not None]
    if not v:
        return 'n/a'
    return f'{min(v):.2f} / {statistics.median(v):.2f} / {max(v):.2f}' if max(v) < 10 else \
        f'{min(v):.0f} / {statistics.median(v):.0f} / {max(v):.0f}'


def calibration_s() -> float:
    """The machine's speed now: the wall time of a fixed Python loop (the sum of i*i for
    i < 3e6), s. Printed before and after the runs: this machine's speed drifts by 2-3x
    between sessions and once 1.8x within one benchmark run (2026-12-21)."""
    import time
    start = time.perf_counter()
    sum(i * i for i in range(3_000_000))
    return time.perf_counter() - start


def main(duration_s: float = 10.0, repeats: int = 5, cases: tuple[str, ...] = CASES, keep: Path | None = None) -> int:
    print(f'real-time figures, {time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}, paper-noload-vgacc, '
          f'{duration_s:g} s per run, {repeats} runs per case, cases alternating; '
          f'calibration loop {calibration_s():.3f} s', flush=True)
    runs: dict[str, list[dict]] = {c: [] for c in cases}
    for r in range(repeats):
        for case in cases:
            row = one_run(case, duration_s, keep)
            runs[case].append(row)
            print(f'  run {r + 1} {case}: {json.dumps(row)}', flush=True)
    lockstep = {None: _engine_ss_um(None, duration_s), 12: _engine_ss_um(12, duration_s)}
    print('\n| case | missed deadlines, % | latency p50, us | latency p99, us | control thread per sample '
          'p50, us | ss max \\|e\\|, um | lockstep ss max \\|e\\|, um | drive faults (all runs) |')
    print('|---|---|---|---|---|---|---|---|')
    for case, rows in runs.items():
        ref = lockstep[12 if case == 'axes12' else None]
        print(f"| {case} | {_mmm([r['misses_pct'] for r in rows])} | {_mmm([r['p50_us'] for r in rows])} | "
              f"{_mmm([r['p99_us'] for r in rows])} | {_mmm([r['cost_p50_us'] for r in rows])} | "
              f"{_mmm([r['ss_um'] for r in rows])} | {ref:.0f} | {sum(r['faults'] for r in rows)} |")
    print('\nmin / median / max over the runs; latency: the sim publishing a state to the last command '
          'for it; lockstep: the engine (bit-identical to the lockstep graph); calibration loop after the runs '
          f'{calibration_s():.3f} s')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
