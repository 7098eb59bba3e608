"""Cases of the graph's supervision: watchdog, lockstep time-out, following error,
a stalled or killed coordinator, a lost identifier, soft limits.
"""
from __future__ import annotations

import math
import signal
import time
from pathlib import Path

import numpy as np

from pmlsm_msgs_py.contract import topics
from pmlsm_msgs_py.contract.views import ERROR, WARN
from pmlsm_sim.bench.engine import Engine
from pmlsm_sim.bench.scenario import scenario_from_dict
from pmlsm_sim.faults.harness import (AXES, FAST_SQUARE, SHORT_SS, Graph, Probe, all_zero, case_row, derive,
                                      exit_says_status, load_json, sim_trace, time_to_rest, write_scenario)


def _drive_fault(out: Path, axis: str) -> tuple[dict, dict, dict, int | None, float, list]:
    """A run's first drive fault of ``axis``, read back: (the sim's summary, the fault event,
    the sim's trace, time to rest after it in ms, the distance to rest in m, the
    coordinator's holds)."""
    sim = load_json(out / 'sim_summary.json')
    event = next(e for e in sim['faults'] if e['axis'] == axis)
    trace = sim_trace(out)
    rest, distance = time_to_rest(trace, AXES.index(axis), event['sample'])
    return sim, event, trace, rest, distance, load_json(out / 'coordinator_summary.json').get('holds', [])


def case_watchdog(out: Path, domain: int, other: int) -> dict:
    """Real time: SIGSTOP axis2 (standing after a step); its drive's watchdog latches and
    quick-stops it, the coordinator holds the others; SIGCONT, reset the drive and the hold.

    The watchdog is 200 samples here, not the default 5: on a 2-core machine a healthy
    real-time graph with an axis in its own process holds commands up to 53 samples old
    (measured), so 5 trips in every run. A drive applies a stale command for hold_samples (5)
    samples and then coasts at zero current until the watchdog fires; coasting for 195 ms at
    2 m/s would be 390 mm, so the axis is stopped while it stands. The default (5) at speed is
    tested in-process (tests/integration/test_faults.py).
    """
    watchdog = 200
    # The coordinator time-out is relaxed as in the stall case (100 samples): a start-up stutter
    # of the separate axis process must not uncouple it before the case begins. 5 s: SIGSTOP
    # comes at about 0.65 s, the watchdog 0.2 s later; on a loaded machine the resumed process
    # has taken up to 1 s to answer steadily, and the run must go on well past the reset.
    sc = write_scenario(out, derive('paper-noload-vgacc', duration_s=5.0, reference=FAST_SQUARE, metrics=SHORT_SS,
                                    supervision={'watchdog_samples': watchdog, 'coordinator_timeout_samples': 100}))
    # On time: within half the watchdog (a healthy graph with axis2 in its own process answered
    # up to 53 samples late, see above).
    probe = Probe(domain, commands_of=('axis2',), on_time_samples=watchdog // 2)
    graph = Graph(out, domain, sc, mode='realtime', separate=('axis2',), monitors=1, paced=True)
    try:
        fired = probe.when(lambda p: p.sample > 650 and abs(p.velocity[1]) < 0.01,
                           lambda: graph.kill('axis2', signal.SIGSTOP))
        graph.wait_for_motion()
        probe.wait_until(lambda: fired, 30, 'axis2 standing after the step')
        probe.wait_until(lambda: probe.fault('sim', 'axis2', ERROR, 'watchdog'), 10, 'the watchdog fault')
        time.sleep(0.2)
        graph.kill('axis2', signal.SIGCONT)
        # Reset only once the axis process answers steadily again, as an operator would: a
        # process resumed from SIGSTOP on a loaded 2-core machine answers a burst and can stall
        # again for longer than the 200-sample watchdog (a CI run of 2026-12-23 reset after 10
        # answers, and the watchdog latched again). Steadily: every state of a stretch longer
        # than the watchdog found a command of axis2 on time.
        probe.wait_until(lambda: probe.answering_on_time('axis2', 2 * watchdog), 20,
                         f'axis2 answering on time for {2 * watchdog} samples after SIGCONT')
        reset_at = probe.sample
        reset = probe.call(topics.SIM_RESET_FAULTS)
        probe.wait_until(lambda: probe.fault('sim', 'axis2', 0), 5, 'the drive fault cleared')
        # axis2's own latch too, in the order pmlsm reset takes (drives, axes, coordinator): the
        # drive coasts at zero current from hold_samples to the watchdog, and a resumed axis2
        # that takes a queued state of that stretch sees the error grown and latches a
        # following error of its own (a fresh clone on 2026-12-25: |e| 10.3 mm at sample 722,
        # the coordinator's release then refused and every axis held to the end).
        axis_reset = probe.call(topics.axis_reset_faults_service('axis2'))
        time.sleep(0.2)
        release = probe.call(topics.COORDINATOR_RESET_FAULTS)
        rc = graph.wait(90)
    finally:
        probe.close()
        graph.close()
    sim, event, trace, rest, distance, holds = _drive_fault(out, 'axis2')
    launch = load_json(out / 'launch.json')
    axis2 = load_json(out / 'axis2_summary.json')
    after = [e for e in sim['faults'] if e['axis'] == 'axis2' and e['sample'] > event['sample']]
    figures = {'sigstop_at_sample': fired[0][1], 'speed_at_sigstop_mps': float(abs(fired[0][2][1])),
               'watchdog_samples': watchdog, 'detection_samples': event['detection_samples'],
               'speed_at_fault_mps': abs(event['velocity_mps']), 'time_to_rest_ms': rest,
               'stop_distance_mm': distance * 1e3,
               'ramp_distance_mm': event['velocity_mps'] ** 2 / (2 * 50.0) * 1e3,
               'hold_after_samples': holds[0]['sample'] - event['sample'] if holds else None,
               'reset': reset, 'axis2_reset': axis_reset, 'hold_released': release,
               'exit_codes': launch.get('exit_codes'),
               'axis2_answered': axis2.get('answered'), 'axis2_rejected': axis2.get('rejected_detail'),
               'watchdog_again_after_reset': len(after), 'faults_after_reset': after[:3],
               'reset_at_sample': reset_at, 'samples': sim.get('samples')}
    checks = {'detected after watchdog + 1 samples': event['detection_samples'] == watchdog + 1,
              'no fault before the SIGSTOP': event['last_valid_sample'] >= fired[0][1] - 5,
              'axis2 back under control after the reset (for 2 x the watchdog at least)': not after
              and reset_at + 2 * watchdog < int(sim.get('samples_run', 0)),
              'axis2 at rest within 200 ms': rest is not None and rest <= 200,
              'others held': bool(holds), 'reset accepted': reset[0] and axis_reset[0], 'hold released': release[0],
              'launcher exit says the run status': exit_says_status(out, rc),
              'every node exit 0': all_zero(launch.get('exit_codes', {}))}
    summary = (f"SIGSTOP axis2 (standing) at sample {fired[0][1]}; watchdog ({watchdog}) fired after "
               f"{event['detection_samples']} samples; quick stop from {figures['speed_at_fault_mps']:.2f} m/s to rest "
               f"in {rest} ms over {distance * 1e3:.1f} mm; others held {figures['hold_after_samples']} samples "
               f"later; resets + release ok: {reset[0] and axis_reset[0] and release[0]}")
    return case_row('watchdog', 'realtime', figures, checks, summary)


def case_lockstep_timeout(out: Path, domain: int, other: int) -> dict:
    """Lockstep: SIGSTOP axis2 while it moves; after lockstep_timeout_s the sim quick-stops
    it and goes on with the other axes (held by the coordinator) to the end of the run."""
    sc = write_scenario(out, derive('paper-noload-vgacc', duration_s=1.5, reference=FAST_SQUARE, metrics=SHORT_SS))
    probe = Probe(domain)
    graph = Graph(out, domain, sc, mode='lockstep', separate=('axis2',), monitors=1)
    try:
        fired = probe.when(lambda p: p.sample > 400 and abs(p.velocity[1]) > 0.5,
                           lambda: graph.kill('axis2', signal.SIGSTOP))
        graph.wait_for_motion()
        probe.wait_until(lambda: fired, 60, 'axis2 moving')
        probe.wait_until(lambda: probe.fault('sim', 'axis2', ERROR, 'lockstep_timeout'), 15, 'the time-out')
        rc = graph.wait(120)
    finally:
        probe.close()
        graph.close()
    sim, event, trace, rest, distance, holds = _drive_fault(out, 'axis2')
    others = trace['true_position'][:, [0, 2]]
    drift = float(np.abs(others[-1] - others[min(event['sample'] + 200, len(others) - 1)]).max()) if holds else None
    figures = {'timeout_s': sim['lockstep_timeout_s'], 'waited_s': event.get('waited_s'),
               'fault_sample': event['sample'], 'speed_at_fault_mps': abs(event['velocity_mps']),
               'time_to_rest_ms': rest, 'stop_distance_mm': distance * 1e3,
               'samples_run': sim['samples_run'], 'samples': sim['samples'],
               'hold_after_samples': holds[0]['sample'] - event['sample'] if holds else None,
               'others_drift_after_hold_um': drift * 1e6 if drift is not None else None}
    checks = {'time-out after lockstep_timeout_s': event.get('waited_s') is not None
              and sim['lockstep_timeout_s'] <= event['waited_s'] <= sim['lockstep_timeout_s'] + 2.0,
              'axis2 at rest within 200 ms': rest is not None and rest <= 200,
              'run completed without axis2': sim['samples_run'] == sim['samples'], 'others held': bool(holds),
              'launcher exit says the run status': exit_says_status(out, rc)}
    summary = (f"SIGSTOP axis2 at sample {event['sample']}; sim waited {event.get('waited_s', float('nan')):.2f} s "
               f"(time-out {sim['lockstep_timeout_s']} s), quick stop from {figures['speed_at_fault_mps']:.2f} m/s "
               f"to rest in {rest} ms; run went on to sample {sim['samples_run']} with axis1/3 held")
    return case_row('lockstep_timeout', 'lockstep', figures, checks, summary)


def collision_scenario() -> dict:
    return derive('paper-noload-vgacc', duration_s=1.0,
                  loads={'axis2': [{'kind': 'step', 'time_s': 0.4, 'force_N': 650.0, 'duration_s': 0.1}]})


def case_following_error(out: Path, domain: int, other: int) -> dict:
    """Lockstep: a 650 N, 0.1 s collision on axis2 (its peak thrust is 600 N) while it stands;
    the following-error window trips, axis2 quick-stops, the coordinator holds the others."""
    data = collision_scenario()
    sc = write_scenario(out, data)
    graph = Graph(out, domain, sc, mode='lockstep')
    try:
        rc = graph.wait(120)
    finally:
        graph.close()
    ax = load_json(out / 'axis2_summary.json')
    event = ax['faults'][0] if ax.get('faults') else {}
    engine = Engine(scenario_from_dict(data)).run()
    engine_fault = next((f for f in engine.extra['faults'] if f['axis'] == 'axis2'), {})
    holds = load_json(out / 'coordinator_summary.json').get('holds', [])
    trace = sim_trace(out)
    rest, _ = time_to_rest(trace, 1, event.get('sample', 0))
    figures = {'window_mm': 5.0, 'timeout_ms': 50, 'fault_sample': event.get('sample'),
               'engine_fault_sample': engine_fault.get('sample'),
               'outside_window_samples': event.get('outside_window_samples'),
               'peak_error_mm': event.get('peak_error_m', math.nan) * 1e3,
               'hold_after_samples': holds[0]['sample'] - event['sample'] if holds and event else None,
               'axis2_time_to_rest_ms': rest}
    checks = {'following_error on axis2': event.get('code') == 'following_error',
              'tripped after the 50 ms time-out': event.get('outside_window_samples') == 51,
              'same sample as the engine': event.get('sample') == engine_fault.get('sample'),
              'others held within 20 samples': bool(holds) and figures['hold_after_samples'] <= 20,
              'axis2 at rest': rest is not None, 'launcher exit says the run status': exit_says_status(out, rc)}
    summary = (f"|e| > 5 mm for {event.get('outside_window_samples')} samples -> following_error at sample "
               f"{event.get('sample')} (engine: {engine_fault.get('sample')}), peak |e| "
               f"{figures['peak_error_mm']:.1f} mm; "
               f"others held {figures['hold_after_samples']} samples later; axis2 at rest {rest} ms after")
    return case_row('following_error', 'lockstep', figures, checks, summary)


def _rearm_every_axis(probe: Probe, timeout_s: float) -> dict[str, tuple[bool, str]]:
    """Each axis's re-arm service called until it answers success or ``timeout_s`` passed."""
    rearms = {}
    for a in AXES:
        deadline = time.monotonic() + timeout_s
        while True:
            rearms[a] = probe.call(topics.axis_rearm_coupling_service(a))
            if rearms[a][0] or time.monotonic() > deadline:
                break
            time.sleep(0.1)
    return rearms


def _stalled_row(out: Path, data: dict, timeout: int, stop_sample: int, resumed_at: int,
                 before: dict[str, tuple[bool, str]], rearms: dict[str, tuple[bool, str]], rc: int) -> dict:
    """The figures and checks of :func:`case_coordinator_stalled` from its run directory."""
    summaries = {a: load_json(out / f'{a}_summary.json') for a in AXES}
    # The stall's detection is the first loss at or after the SIGSTOP (a heavily loaded
    # machine can make a healthy graph lag by more than the time-out before it; reported, and
    # re-armed before the stall).
    lost = {a: next((e for e in s.get('coordinator_lost', []) if e.get('sample', -1) >= stop_sample), {})
            for a, s in summaries.items()}
    early = {a: sum(1 for e in s.get('coordinator_lost', []) if e.get('sample', -1) < stop_sample)
             for a, s in summaries.items()}
    trace = sim_trace(out)
    level = scenario_from_dict(data).make_reference().target((resumed_at - 10) * 1e-3)
    err_um = float(np.abs(trace['position'][resumed_at - 10] - level).max() * 1e6)
    figures = {'sigstop_at_sample': stop_sample, 'timeout_samples': timeout,
               'detection_samples': {a: e.get('detection_samples') for a, e in lost.items()},
               'detected_at_sample': {a: e.get('sample') for a, e in lost.items()},
               'answered_uncoupled': {a: s.get('answered_uncoupled') for a, s in summaries.items()},
               'max_abs_e_uncoupled_um': err_um, 'rearm': rearms,
               'coupled_at_end': {a: s.get('coupled_at_end') for a, s in summaries.items()},
               'lost_before_the_stall': early, 'rearmed_before_the_stall': before,
               'lost_again_after_rearm': {a: len(s.get('coordinator_lost', [])) - 1 - early[a]
                                          for a, s in summaries.items()}}
    checks = {'every axis detected the stall': all(e.get('sample', -1) >= stop_sample for e in lost.values()),
              # The axis needs the time-out in samples and as many states answered without a
              # new setpoint: a sample the drives stepped without publishing (their timer
              # overran) delays the detection by one (protocol.CouplingWatch).
              'detection = time-out': all(timeout <= e.get('detection_samples', -1) <= timeout + 20
                                          for e in lost.values()),
              'tracked the step uncoupled (|e| < 20 um)': err_um < 20,
              're-armed': all(r[0] for r in rearms.values()),
              'launcher exit says the run status': exit_says_status(out, rc)}
    summary = (f"SIGSTOP coordinator at sample {stop_sample}; axes detected after "
               f"{sorted(set(figures['detection_samples'].values()))} samples (time-out {timeout}), answered "
               f"{min(figures['answered_uncoupled'].values())}+ samples uncoupled, |e| {err_um:.0f} um after the "
               f"uncoupled step; re-armed: {all(r[0] for r in rearms.values())} (uncoupled again later: "
               f"{sum(v > 0 for v in figures['lost_again_after_rearm'].values())} of 3)")
    return case_row('coordinator_stalled', 'realtime', figures, checks, summary)


def case_coordinator_stalled(out: Path, domain: int, other: int) -> dict:
    """Real time: SIGSTOP the coordinator; every axis detects it and goes on uncoupled on its
    own reference (a 60 mm step happens meanwhile); SIGCONT; re-arm every axis.

    The time-out is 100 samples here, not the default 3 (tested in-process): across processes
    on a loaded 2-core machine setpoints are late by more than 3 samples in every healthy
    run. After SIGCONT the coordinator works off its backlog of states; if it falls behind by
    more than the time-out again, the axes uncouple again (reported, not a failure).
    """
    timeout = 100
    # 5 s: after SIGCONT the probe re-arms the axes while they still run, even when the probe,
    # on a loaded machine, sees the graph's samples a second late (2 s was too short for that).
    # The following-error window is off here (it has its own case): the first 60 mm move
    # starts with the run, and a start-up stutter of the separate coordinator process on a
    # loaded machine left the axes holding old setpoints for tens of ms (|e| 19 mm, latched
    # at sample 72 once in a fresh-clone run), which spoils the case before the stall.
    data = derive('paper-noload-vgacc', duration_s=5.0, reference=FAST_SQUARE, metrics=SHORT_SS,
                  supervision={'coordinator_timeout_samples': timeout}, following_error={'enabled': False})
    sc = write_scenario(out, data)
    probe = Probe(domain)
    graph = Graph(out, domain, sc, mode='realtime', separate=('coordinator',), monitors=1, paced=True)
    try:
        graph.wait_for_motion()
        # A loaded machine can make the separate coordinator lag past the time-out during
        # start-up (every axis uncoupled before the stall, once under two CPU hogs): re-arm
        # every axis first (a coupled one answers "already coupled"), so the stall is what
        # they detect.
        probe.wait_until(lambda: probe.sample > 250, 30, 'sample 250')
        before = {a: probe.call(topics.axis_rearm_coupling_service(a)) for a in AXES}
        start = probe.sample
        fired = probe.when(lambda p: p.sample > max(300, start + 20),
                           lambda: graph.kill('coordinator', signal.SIGSTOP))
        probe.wait_until(lambda: fired, 30, 'the stall')
        probe.wait_until(lambda: all(probe.fault(a, a, WARN, 'coordinator_lost') for a in AXES), 10,
                         'every axis uncoupled')
        # A step done uncoupled: the first step of the square wave after the stall, settled
        # 350 samples later (the stall comes at about sample 300 on a quiet machine).
        half = int(round(0.5 / FAST_SQUARE['frequency_hz'] / 1e-3))
        settled = (fired[0][1] // half + 1) * half + 350
        probe.wait_until(lambda: probe.sample > settled, 30, f'sample {settled} (a step done uncoupled)')
        resumed_at = probe.sample
        graph.kill('coordinator', signal.SIGCONT)
        rearms = _rearm_every_axis(probe, 10.0)
        rc = graph.wait(90)
    finally:
        probe.close()
        graph.close()
    return _stalled_row(out, data, timeout, fired[0][1], resumed_at, before, rearms, rc)


def case_coordinator_killed(out: Path, domain: int, other: int) -> dict:
    """Lockstep: SIGKILL the coordinator; after coordinator_timeout_s every axis goes on
    uncoupled, the run completes, the launcher names the dead node (status 1)."""
    sc = write_scenario(out, derive('paper-noload-vgacc', duration_s=1.5, reference=FAST_SQUARE, metrics=SHORT_SS))
    probe = Probe(domain)
    graph = Graph(out, domain, sc, mode='lockstep', separate=('coordinator',), monitors=1)
    try:
        fired = probe.when(lambda p: p.sample > 300, lambda: graph.kill('coordinator', signal.SIGKILL))
        graph.wait_for_motion()
        probe.wait_until(lambda: fired, 60, 'sample 300')
        rc = graph.wait(120)
        err = graph.stderr()
    finally:
        probe.close()
        graph.close()
    summaries = {a: load_json(out / f'{a}_summary.json') for a in AXES}
    lost = {a: (s.get('coordinator_lost') or [{}])[0] for a, s in summaries.items()}
    sim = load_json(out / 'sim_summary.json')
    metrics = load_json(out / 'metrics.json')
    trace = sim_trace(out)
    final_um = float(np.abs(trace['position'][-1] - 0.03).max() * 1e6)   # the last segment heads for +30 mm
    figures = {'sigkill_at_sample': fired[0][1],
               'waited_s': {a: round(e.get('waited_s', math.nan), 3) for a, e in lost.items()},
               'detected_at_sample': {a: e.get('sample') for a, e in lost.items()},
               'samples_run': sim.get('samples_run'), 'final_abs_e_um': final_um,
               'coordinator_trace': metrics.get('coordinator_trace')}
    checks = {'every axis detected it': all('waited_s' in e for e in lost.values()),
              'after coordinator_timeout_s': all(2.0 <= e.get('waited_s', 0) <= 4.0 for e in lost.values()),
              'run completed uncoupled': sim.get('samples_run') == sim.get('samples'),
              # 0-1 um when the axes uncouple at sample 305-308, 21 um once at 304 (a fresh
              # clone, 2026-12-17): where the stall lands in the plateau decides the tail
              'axes reached the reference': final_um < 50,
              'launcher names it, status 1': rc == 1 and "'coordinator'" in err}
    summary = (f"SIGKILL coordinator at sample {figures['sigkill_at_sample']}; axes waited "
               f"{sorted(set(figures['waited_s'].values()))} s, then finished the run uncoupled (final |e| "
               f"{final_um:.0f} um); launcher exit {rc} naming the coordinator")
    return case_row('coordinator_killed', 'lockstep', figures, checks, summary)


def case_identifier_lost(out: Path, domain: int, other: int) -> dict:
    """Lockstep: SIGSTOP the identifier once every axis has converged; the coordinator waits
    estimates_timeout_s, then goes on with the last good estimates: the run is bit for bit
    the engine's (the frozen estimates do not change).

    The probe takes every drive state (reliable, up to 1000 queued), so on a loaded machine
    it can see sample 1600 up to about 1000 samples after the graph passed it; the run goes
    on 3400 samples past it so that the stop still lands mid-run (with 900, beside two CPU
    hogs on 2026-12-24, it landed after the identifier's last estimate)."""
    data = derive('paper-noload-vgacc', duration_s=5.0, reference=FAST_SQUARE, metrics=SHORT_SS)
    sc = write_scenario(out, data)
    probe = Probe(domain)
    graph = Graph(out, domain, sc, mode='lockstep', separate=('identifier',), monitors=1)
    try:
        fired = probe.when(lambda p: p.sample > 1600, lambda: graph.kill('identifier', signal.SIGSTOP))
        graph.wait_for_motion()
        probe.wait_until(lambda: fired, 60, 'sample 1600')
        rc = graph.wait(120)
    finally:
        probe.close()
        graph.close()
    coord = load_json(out / 'coordinator_summary.json')
    event = (coord.get('identifier_lost') or [{}])[0]
    engine = Engine(scenario_from_dict(data)).run()
    trace = sim_trace(out)
    same = bool(np.array_equal(trace['position'], engine.trace.position))
    metrics = load_json(out / 'metrics.json')
    ss = [a['ss_max_abs_e_um'] for a in metrics.get('axes', [])]
    ss_engine = [a['ss_max_abs_e_um'] for a in engine.metrics['axes']]
    figures = {'sigstop_at_sample': fired[0][1], 'lost_at_sample': event.get('lost_at_sample'),
               'waited_s': event.get('waited_s'), 'ss_max_abs_e_um': ss, 'engine_ss_max_abs_e_um': ss_engine,
               'positions_identical_to_engine': same}
    checks = {'identifier lost detected': 'waited_s' in event,
              'after estimates_timeout_s': 1.0 <= event.get('waited_s', 0) <= 3.0,
              'tracking unaffected (bit-identical to the engine)': same,
              'launcher exit says the run status': exit_says_status(out, rc)}
    summary = (f"SIGSTOP identifier at sample {fired[0][1]}; coordinator waited "
               f"{event.get('waited_s', math.nan):.2f} s, "
               f"then kept the last good estimates; positions bit-identical to the engine: {same} "
               f"(ss max |e| {[round(v) if v is not None else None for v in ss]} um)")
    return case_row('identifier_lost', 'lockstep', figures, checks, summary)


def case_soft_limits(out: Path, domain: int, other: int) -> dict:
    """Lockstep: the PID baseline (6.5 mm overshoot on 60 mm steps) with soft limits at
    +-31 mm: the graph brakes on the envelope and stays inside, bit for bit as the engine."""
    data = derive('pid-vs-smc', duration_s=1.0, reference=FAST_SQUARE, metrics=SHORT_SS,
                  soft_limits={'min_m': -0.031, 'max_m': 0.031})
    sc = write_scenario(out, data)
    graph = Graph(out, domain, sc, mode='lockstep')
    try:
        rc = graph.wait(120)
    finally:
        graph.close()
    engine = Engine(scenario_from_dict(data)).run()
    free = Engine(scenario_from_dict({k: v for k, v in data.items() if k != 'soft_limits'})).run()
    trace = sim_trace(out)
    same = bool(np.array_equal(trace['position'], engine.trace.position))
    peak = float(np.abs(trace['true_position']).max())
    braking = {a: load_json(out / f'{a}_summary.json').get('soft_limit_braking_samples') for a in AXES}
    figures = {'limit_mm': 31.0, 'peak_mm': peak * 1e3,
               'peak_without_limits_mm': float(np.abs(free.trace.true_position).max()) * 1e3,
               'braking_samples': braking, 'bit_identical_to_engine': same}
    checks = {'inside the limits (to 1 um)': peak <= 0.031 + 1e-6, 'braked': all(b for b in braking.values()),
              'same as the engine': same, 'launcher exit says the run status': exit_says_status(out, rc)}
    summary = (f"PID with limits +-31 mm: peak {peak * 1e3:.4f} mm (without limits "
               f"{figures['peak_without_limits_mm']:.1f} mm), braking samples {braking}, bit-identical to the "
               f"engine: {same}")
    return case_row('soft_limits', 'lockstep', figures, checks, summary)
