"""Cases of stopping: SIGTERM and SIGINT to the launcher."""
from __future__ import annotations

import math
import signal
import time
from pathlib import Path

import numpy as np

from pmlsm_sim.faults.harness import (FAST_SQUARE, SHORT_SS, Graph, Probe, all_zero, case_row, derive, load_json,
                                      write_scenario)


def _stop_case(out: Path, domain: int, sig: int, mode: str, composed: bool) -> dict:
    # The case is about the stop: a 100-sample watchdog, since the drives keep the wall clock
    # and on a loaded 2-core machine a real-time graph misses more than 5 samples in a row.
    sc = write_scenario(out, derive('paper-noload-vgacc', duration_s=30.0, reference=FAST_SQUARE, metrics=SHORT_SS,
                                    supervision={'watchdog_samples': 100, 'coordinator_timeout_samples': 100}))
    probe = Probe(domain)
    graph = Graph(out, domain, sc, mode=mode, composed=composed, monitors=1)
    box: list = []
    try:
        fired = probe.when(lambda p: p.sample > 400 and np.abs(p.velocity).max() > 0.5,
                           lambda: (box.append(time.monotonic()), graph.signal_launcher(sig)))
        graph.wait_for_motion()
        probe.wait_until(lambda: fired, 60, 'an axis moving')
        rc = graph.wait(30)
        elapsed = time.monotonic() - box[0]
    finally:
        probe.close()
        graph.close()
    sim = load_json(out / 'sim_summary.json')
    stop = sim.get('shutdown_stop', {})
    launch = load_json(out / 'launch.json')
    name = signal.Signals(sig).name
    figures = {'signal': name, 'at_sample': fired[0][1], 'speed_at_signal_mps': float(np.abs(fired[0][2]).max()),
               'launcher_exit_s': round(elapsed, 2),
               'nodes_stopped_s': round(launch.get('control_stop_s', math.nan), 2),
               'exit_codes': launch.get('exit_codes'),
               'axes_time_to_rest_ms': stop.get('time_to_rest_s', math.nan) * 1e3,
               'speed_before_mps': stop.get('max_speed_before_mps'), 'speed_after_mps': stop.get('max_speed_after_mps')}
    checks = {'launcher exit 0': rc == 0, 'every node exit 0': all_zero(launch.get('exit_codes', {})),
              'within 5 s': elapsed < 5.0, 'every axis at rest': bool(stop.get('all_at_rest'))}
    summary = (f"{name} at {figures['speed_at_signal_mps']:.2f} m/s: every node exited 0 in {elapsed:.2f} s; axes "
               f"brought to rest in {figures['axes_time_to_rest_ms']:.0f} ms "
               f"({stop.get('max_speed_before_mps', math.nan):.2f} -> "
               f"{stop.get('max_speed_after_mps', math.nan):.4f} m/s)")
    return case_row(f'stop_{name.lower()}', f'{mode}{" composed" if composed else ""}', figures, checks, summary)


def case_sigterm(out: Path, domain: int, other: int) -> dict:
    """SIGTERM to the launcher of a lockstep graph (one process per node) while the axes move."""
    return _stop_case(out, domain, signal.SIGTERM, 'lockstep', composed=False)


def case_sigint(out: Path, domain: int, other: int) -> dict:
    """SIGINT (Ctrl-C) to the launcher of a real-time graph while the axes move."""
    return _stop_case(out, domain, signal.SIGINT, 'realtime', composed=True)
