"""Cases of isolation: bad, spoofed, far-future and NaN messages, a second run and a
foreign publisher on the domain, a node dying at start-up, bad parameters.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import yaml
from geometry_msgs.msg import Vector3Stamped
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from pmlsm_msgs_py.contract import topics
from pmlsm_msgs_py.contract.views import DriveState, Setpoint, frame_id, ns_to_stamp
from pmlsm_msgs_py.core import spec
from pmlsm_sim.bench.engine import Engine
from pmlsm_sim.bench.scenario import Scenario, scenario_from_dict
from pmlsm_sim.faults.harness import (AHEAD, AT_REST, AXES, FAST_SQUARE, PMLSM, SHORT_SS, TRUST, Graph, Probe, case_row,
                                      derive, exit_says_status, foreign_writer_events_of, inject_in_realtime, load_json,
                                      make_injector, refused_count, run_id_of, sim_trace, write_scenario)
from pmlsm_sim.faults.messages import bad_messages, plausible_garbage

STATE_READERS = ('identifier', 'coordinator', *AXES)     # the graph's nodes that read the drive state


def case_bad_messages(out: Path, domain: int, other: int) -> dict:
    """Lockstep: during the run, publish malformed, non-finite, absurd, misnamed, stale and
    future messages on every input in the graph's domain, and plausible garbage in another
    domain. Every bad one is refused and counted where it lands; none reaches a motor model
    (the run is bit-identical to the engine until the hold); the injector is named as a
    foreign writer and every axis held; nothing from the other domain arrives."""
    data = derive('paper-noload-vgacc', duration_s=1.5, reference=FAST_SQUARE, metrics=SHORT_SS)
    sc = write_scenario(out, data)
    probe = Probe(domain, 'injector')
    stranger = Probe(other, 'stranger', watch=False)
    graph = Graph(out, domain, sc, mode='lockstep', monitors=1, extra=('--duration', '2.5', TRUST))  # the nodes' checks
    injected = {'state': 0, 'command': 0, 'setpoint': 0, 'estimates': 0}
    foreign = {'state': 0, 'command': 0}
    try:
        graph.wait_for_motion()        # a writer that is there before the launch is refused by it
        pubs = {'state': probe.node.create_publisher(JointState, topics.DRIVE_STATE, topics.CONTROL_QOS),
                'setpoint': probe.node.create_publisher(JointTrajectory, topics.SETPOINT, topics.CONTROL_QOS),
                'estimates': probe.node.create_publisher(JointState, topics.ESTIMATES, topics.CONTROL_QOS),
                **{a: probe.node.create_publisher(Vector3Stamped, topics.current_command_topic(a), topics.CONTROL_QOS)
                   for a in AXES}}
        far = {'state': stranger.node.create_publisher(JointState, topics.DRIVE_STATE, topics.CONTROL_QOS),
               **{a: stranger.node.create_publisher(Vector3Stamped, topics.current_command_topic(a),
                                                    topics.CONTROL_QOS) for a in AXES}}
        # every receiver matched: 3 axes + identifier + coordinator (+ the probe) on the state, ...
        need = {'state': 5, 'setpoint': 3, 'estimates': 1, **{a: 1 for a in AXES}}
        probe.wait_until(lambda: all(pubs[k].get_subscription_count() >= n for k, n in need.items()), 20,
                         'the injector matched')
        probe.wait_until(lambda: probe.sample > 200, 60, 'sample 200')
        now = probe.sample
        bad = bad_messages(1_000_000, now, list(AXES), run_id_of(out))
        for kind in ('state', 'setpoint', 'estimates'):
            for m in bad[kind]:
                pubs[kind].publish(m)
                injected[kind] += 1
        for m in bad['command']:
            pubs[m.header.frame_id.split('@')[0].replace('not-', '')].publish(m)
            injected['command'] += 1
        garbage = plausible_garbage(1_000_000, now + 5, list(AXES))
        for m in garbage['state']:
            far['state'].publish(m)
            foreign['state'] += 1
        for m in garbage['command']:
            far[m.header.frame_id].publish(m)
            foreign['command'] += 1
        rc = graph.wait(120)
        foreign_matched = far['state'].get_subscription_count()
    finally:
        stranger.close()
        probe.close()
        graph.close()
    metrics = load_json(out / 'metrics.json')
    rejected = metrics.get('rejected', {})
    engine = Engine(scenario_from_dict(dict(data, duration_s=2.5))).run()
    trace = sim_trace(out)
    hold = (metrics.get('holds') or [{}])[0]
    held_at = hold.get('sample', len(trace['position']))
    same = bool(np.array_equal(trace['position'][:held_at + 1], engine.trace.position[:held_at + 1])
                and np.array_equal(trace['iq_ref'][:held_at], engine.trace.iq_ref[:held_at]))
    named = any('injector' in e for e in foreign_writer_events_of(out))
    expected = {'sim': injected['command'], 'identifier': injected['state'],
                'coordinator': injected['state'] + injected['estimates'],
                **{a: injected['state'] + injected['setpoint'] for a in AXES}}
    figures = {'injected': injected, 'foreign_injected': foreign, 'foreign_subscribers_matched': foreign_matched,
               'rejected': rejected, 'expected_rejected': expected, 'rejected_detail': metrics.get('rejected_detail'),
               'held_from_sample': hold.get('sample'), 'bit_identical_to_engine_until_hold': same,
               'foreign_writer_events': foreign_writer_events_of(out)}
    checks = {'every bad message refused where it landed': rejected == expected,
              'no motor model reached (bit-identical to the engine until the hold)': same,
              'the injector named as a foreign writer': named,
              'every axis held for it': 'foreign_writer' in ' '.join(hold.get('because', [])),
              'nothing from the other domain arrived': foreign_matched == 0,
              'launcher exit says the run status': exit_says_status(out, rc)}
    summary = (f"injected {sum(injected.values())} bad messages ({injected}); refused {rejected}; the injector "
               f"named as a foreign writer, every axis held from sample {hold.get('sample')} (bit-identical to the "
               f"engine until then: {same}); {sum(foreign.values())} plausible messages in domain {other}: no "
               'subscriber matched')
    return case_row('bad_messages_isolation', 'lockstep', figures, checks, summary)


def case_spoofed_setpoint(out: Path, domain: int, other: int) -> dict:
    """Real time, composed: a well-formed setpoint every axis to 0.2 m, once stamped 300 samples
    ahead with the run's id and once with none. Every axis refuses both (future, foreign),
    no axis leaves the +-30 mm reference, the writer is named and every axis held."""
    def send(pub, now, run_id: str) -> None:
        # 'ahead' is 300 samples of the graph's clock here (the in-process test checks 50
        # exactly). An axis keeps only the newest setpoint, so the two go 50 ms apart.
        for ahead, rid in ((AHEAD, run_id), (1, '')):
            stamp = now() + ahead
            pub.publish(Setpoint(stamp * 1_000_000, list(AXES), 0.2, 0.0, 0.0, np.zeros(3), rid).to_msg())
            time.sleep(0.05)

    now, rc = inject_in_realtime(out, domain, FAST_SQUARE, 'spoofer', JointTrajectory, topics.SETPOINT, AXES, 100,
                                  send)
    trace = sim_trace(out)
    peak_mm = float(np.abs(trace['true_position']).max() * 1e3)
    metrics = load_json(out / 'metrics.json')
    future = {a: refused_count(out, a, 'future') for a in AXES}
    foreign = {a: refused_count(out, a, 'foreign') for a in AXES}
    named = [e for e in foreign_writer_events_of(out) if 'spoofer' in e]
    figures = {'injected_at_sample': now, 'refused_future': future, 'refused_foreign': foreign,
               'peak_abs_position_mm': round(peak_mm, 3), 'foreign_writer_events': named,
               'holds': metrics.get('holds')}
    checks = {'every axis refused the one ahead (future)': all(v >= 1 for v in future.values()),
              'every axis refused the one without the run id (foreign)': all(v >= 1 for v in foreign.values()),
              'no axis left the +-30 mm reference': peak_mm < 31.0,
              'the spoofer named as a foreign writer': bool(named),
              'every axis held': bool(metrics.get('holds')),
              'launcher exit says the run status': exit_says_status(out, rc)}
    summary = (f"setpoint to 0.2 m at sample {now} + {AHEAD} (run id) and + 1 (none): refused future {future}, foreign "
               f"{foreign}; peak |y| {peak_mm:.2f} mm; spoofer named, axes held")
    return case_row('spoofed_setpoint', 'realtime', figures, checks, summary)


ROUNDS = 5          # far_future_state: times each future state is sent


def case_far_future_state(out: Path, domain: int, other: int) -> dict:
    """Real time, composed: drive states of the run stamped 10^9 and 300 samples ahead, five
    times each. Every consumer refuses what it receives of them as future; the identifier goes on taking the
    real states (no storm of stale refusals) and is never lost."""
    def send(pub, now, run_id: str) -> None:
        for _ in range(ROUNDS):                 # several rounds: an axis keeps only the newest state
            for ahead in (10 ** 9, AHEAD):
                pub.publish(DriveState((now() + ahead) * 1_000_000, list(AXES), np.full(3, 0.2), np.zeros(3),
                                       np.zeros(3), run_id).to_msg())
                time.sleep(0.02)

    now, rc = inject_in_realtime(out, domain, FAST_SQUARE, 'time_traveller', JointState, topics.DRIVE_STATE,
                                  STATE_READERS, 100, send)
    nodes = ('identifier', 'coordinator', *AXES)
    future = {n: refused_count(out, n, 'future') for n in nodes}
    stale = refused_count(out, 'identifier', 'stale')
    axes_stale = {a: refused_count(out, a, 'stale') for a in AXES}
    coord = load_json(out / 'coordinator_summary.json')
    ident = load_json(out / 'identifier_summary.json')
    figures = {'injected_at_sample': now, 'refused_future': future, 'identifier_refused_stale': stale,
               'axes_refused_stale': axes_stale,
               'identifier_next_sample': ident.get('next_sample'), 'identifier_lost': coord.get('identifier_lost')}
    sent = 2 * ROUNDS
    checks = {'the reliable readers refused every one (future)': future['identifier'] == future['coordinator'] == sent,
              # an axis keeps only the newest state (the probe's reader sends the state through
              # DDS), so a real state can displace an injected one before the axis takes it (on
              # a loaded machine an axis once saw none of two); had it taken one, every real
              # state after it would be stale
              'the axes refused what they saw of them (some did), took none': sum(future[a] for a in AXES) >= 1
              and all(future[a] <= sent and axes_stale[a] < 10 for a in AXES),
              'the identifier took the real states on (stale refusals < 10)': stale < 10,
              'the identifier was never lost': not coord.get('identifier_lost'),
              'launcher exit says the run status': exit_says_status(out, rc)}
    summary = (f"states 10^9 and {AHEAD} samples ahead at sample {now}: refused as future {future}; identifier stale "
               f"{stale}, lost {len(coord.get('identifier_lost') or [])}x")
    return case_row('far_future_state', 'realtime', figures, checks, summary)


def case_nan_burst_at_rest(out: Path, domain: int, other: int) -> dict:
    """Real time, composed, axes at rest: 20 drive states of the run with NaN positions.
    Every consumer refuses what it receives of them (non_finite; the identifier and the
    coordinator read reliably and get all 20, an axis keeps only the newest state); no axis
    moves beyond its noise at rest."""
    def send(pub, now, run_id: str) -> None:
        at = now()
        for i in range(20):
            m = JointState()
            m.header.stamp = ns_to_stamp((at + 1 + i % 3) * 1_000_000)
            m.header.frame_id = frame_id('', run_id)
            m.name, m.position = list(AXES), [float('nan')] * 3
            m.velocity, m.effort = [0.0] * 3, [0.0] * 3
            pub.publish(m)

    now, rc = inject_in_realtime(out, domain, AT_REST, 'nan_source', JointState, topics.DRIVE_STATE, STATE_READERS,
                                  300, send)
    trace = sim_trace(out)
    y = trace['true_position']
    before = y[300:now]
    centre = before.mean(axis=0)
    noise_um = np.abs(before - centre).max(axis=0) * 1e6
    after_um = np.abs(y[now:] - centre).max(axis=0) * 1e6
    refused = {n: refused_count(out, n, 'non_finite') for n in ('identifier', 'coordinator', *AXES)}
    figures = {'burst_at_sample': now, 'refused_non_finite': refused,
               'noise_before_um': np.round(noise_um, 2).tolist(), 'max_dev_after_um': np.round(after_um, 2).tolist()}
    checks = {'the reliable readers refused all 20': refused['identifier'] == refused['coordinator'] == 20,
              'every axis refused what it received of them': all(1 <= refused[a] <= 20 for a in AXES),
              'no axis moved beyond its noise (+ 1 um)': bool((after_um <= noise_um + 1.0).all()),
              'launcher exit says the run status': exit_says_status(out, rc)}
    summary = (f"20 NaN states at sample {now}: refused {refused}; |y - rest| after "
               f"{np.round(after_um, 1).tolist()} um "
               f"against {np.round(noise_um, 1).tolist()} um before")
    return case_row('nan_burst_at_rest', 'realtime', figures, checks, summary)


#: second_run: how long the forced pair runs on together once each has named the other, s.
OVERLAP_S = 2.0
#: The shortest scenario the engine runs (``duration_s``'s lower bound), s.
MIN_DURATION_S = spec.ranges(Scenario)['duration_s'][0]


def _forced_run_figures(run: Path, scenario: dict) -> dict:
    """What one of the two runs forced onto one domain did (:func:`case_second_run`), from its
    run directory."""
    # From the nodes' summaries: a run stopped by the user has no metrics of a run.
    summaries = {path.name.split('_summary')[0]: load_json(path) for path in sorted(run.glob('*_summary.json'))}
    foreign = sum(int((d.get('rejected_detail') or {}).get('foreign', 0)) for d in summaries.values())  # run id
    outside = sum(sum((d.get('refused_from_outside') or {}).values()) for d in summaries.values())
    holds = summaries.get('coordinator', {}).get('holds', [])
    metrics = load_json(run / 'metrics.json')
    traced = (run / 'sim_trace.npz').exists()
    # Each is stopped by SIGINT: its samples up to the stop are compared (the
    # engine's samples do not depend on the run's length).
    ran = int(summaries.get('sim', {}).get('samples_run', 0)) if traced else 0
    # (derive() leaves the random loads out, whose draws would depend on the length).
    sample_time_s = scenario_from_dict(scenario).sample_time_s
    prefix = dict(scenario, duration_s=max(ran + 1, round(MIN_DURATION_S / sample_time_s)) * sample_time_s)
    trace = sim_trace(run) if ran else None
    peak_mm = float(np.abs(trace['true_position'][:ran]).max() * 1e3) if ran else None
    alone = ran > 0 and bool(np.array_equal(trace['position'][:ran],
                                            Engine(scenario_from_dict(prefix)).run().trace.position[:ran]))
    return {'foreign_refused': foreign, 'refused_from_outside': outside,
            'foreign_writers': len(foreign_writer_events_of(run)), 'peak_abs_position_mm': peak_mm,
            'holds': len(holds), 'bit_identical_to_engine': alone,
            'status': metrics.get('status'), 'reason': metrics.get('reason')}


def case_second_run(out: Path, domain: int, other: int) -> dict:
    """Lockstep: a second ``pmlsm launch`` on the domain of a running graph is refused, naming
    the nodes it found, and the first run stays bit-identical to the engine; with --force
    both run until each has named the other's writers (then both are stopped by SIGINT, the
    second first), each refuses the other's messages (composed: before any node sees them,
    so each stays bit-identical to the engine)."""
    data = derive('paper-noload-vgacc', duration_s=10.0, reference=FAST_SQUARE, metrics=SHORT_SS)
    sc = write_scenario(out / 'first', data)
    first = Graph(out / 'first', domain, sc, mode='lockstep')
    second = None
    try:
        first.wait_for_motion()
        started = time.monotonic()
        second = Graph(out / 'second', domain, sc, mode='lockstep')
        rc_second = second.wait(60)
        refused_s = time.monotonic() - started
        err = second.stderr()
        rc_first = first.wait(120)
    finally:
        first.close()
        if second is not None:
            second.close()
    engine = Engine(scenario_from_dict(data)).run()
    same = bool(np.array_equal(sim_trace(out / 'first')['position'], engine.trace.position))
    # The forced pair must overlap and must have found each other. Both are long (600 s of
    # samples, minutes of wall time for this lockstep graph); the second starts once the
    # first moves, and both are stopped by SIGINT, the second first, once each has named the
    # other's writers (its log says so: the protocol state, not a wall-clock wait). (A second
    # run of 4 s of samples ended in 1.8 s in a CI run before DDS discovery between the two
    # processes had happened, and neither saw the other; Fast DDS re-announces a
    # participant every 3 s.) That the first still ran when the second ended is checked.
    longer = derive('paper-noload-vgacc', duration_s=600.0, reference=FAST_SQUARE, metrics=SHORT_SS)
    pair = [Graph(out / 'forced1', domain, write_scenario(out / 'forced1', longer), mode='lockstep',
                  extra=('--force',))]
    try:
        pair[0].wait_for_motion()
        pair.append(Graph(out / 'forced2', domain, write_scenario(out / 'forced2', longer), mode='lockstep',
                          extra=('--force',)))
        pair[1].wait_for_motion()
        for g in pair:
            g.wait_for_log('foreign writer on', timeout=60)
        # Each names the other's writers as soon as DDS has matched them, which can be before
        # the second's first sample (beside two CPU hogs it was stopped 6 samples in): both
        # run on together for a while, so that each has the other's messages to refuse.
        time.sleep(OVERLAP_S)
        pair[1].signal_launcher(signal.SIGINT)
        rc_forced2 = pair[1].wait(60)
        first_still_running = pair[0].popen.poll() is None
        if first_still_running:
            pair[0].signal_launcher(signal.SIGINT)
        rcs = [pair[0].wait(60), rc_forced2]
    finally:
        for g in pair:
            g.close()
    forced = [_forced_run_figures(out / f'forced{i}', longer) for i in (1, 2)]
    figures = {'second_exit': rc_second, 'refused_after_s': round(refused_s, 1), 'second_stderr': err.strip()[-300:],
               'first_exit': rc_first, 'first_bit_identical_to_engine': same, 'forced_exits': rcs,
               'forced1_running_when_forced2_ended': first_still_running, 'forced': forced}
    checks = {'the second run refused, naming the first': rc_second == 1 and 'in use by another run' in err
              and str(out / 'first') in err,
              'the first run undisturbed (bit-identical to the engine)': same and rc_first == 0,
              'with --force: the pair overlapped (the second ended while the first ran); each stopped '
              'cleanly (exit 0, "stopped by the user")':
                  first_still_running and rcs == [0, 0]
                  and all(f['reason'] == 'stopped by the user' for f in forced),
              'with --force: each refused the other\'s messages before its nodes (none by run id)': all(
                  f['refused_from_outside'] > 0 and f['foreign_refused'] == 0 for f in forced),
              'with --force: each named the other\'s writers, and neither was held for them': all(
                  f['foreign_writers'] > 0 and f['holds'] == 0 for f in forced),
              'with --force: each run bit-identical to the engine': all(f['bit_identical_to_engine'] for f in forced),
              'with --force: no axis left the reference': all(
                  f['peak_abs_position_mm'] is not None and f['peak_abs_position_mm'] < 31.0 for f in forced)}
    summary = (f"second launch refused after {refused_s:.1f} s (exit {rc_second}); first run bit-identical: {same}; "
               f"with --force both ran (exit {rcs}), refused {[f['refused_from_outside'] for f in forced]} messages "
               "of the other before any node, named each other's writers, bit-identical "
               f"{[f['bit_identical_to_engine'] for f in forced]}")
    return case_row('second_run', 'lockstep', figures, checks, summary)


def case_foreign_publisher(out: Path, domain: int, other: int) -> dict:
    """Lockstep: a stray node writes setpoints (every axis to 0.2 m, no run id) mid-run.
    Once every axis has reported it (ERROR foreign_writer, every axis held), it sends 10;
    every axis refuses them and the stray writer is named; once it has gone the faults and
    the hold are reset and the run completes."""
    # 30 s of samples, not 3 or 10: the stray writer must be discovered by the axes and the
    # resets made while the graph still runs, and the composed lockstep graph runs at about
    # 3 x real time: a fresh-clone suite run of 2026-12-21 saw the 3 s run end before the
    # writer matched, twice; one of 2026-12-25 saw the axes discover it 2 s after it had
    # matched their readers, and the 10 s run (3.2 s of wall time) ended before the resets.
    data = derive('paper-noload-vgacc', duration_s=30.0, reference=FAST_SQUARE, metrics=SHORT_SS)
    sc = write_scenario(out, data)
    probe = Probe(domain)
    graph = Graph(out, domain, sc, mode='lockstep', monitors=1, extra=(TRUST,))   # the writer check and its hold
    stray = None
    resets: dict[str, tuple[bool, str]] = {}
    try:
        graph.wait_for_motion()
        probe.wait_until(lambda: probe.sample > 300, 60, 'sample 300')
        stray, pub = make_injector(domain, 'stray_tool', JointTrajectory, topics.SETPOINT, AXES)
        # The writer's side matched the axes' readers; theirs match it once the axes'
        # participant has discovered it, which is also when the axes report it. Sent before
        # (2026-12-25, a fresh clone: the axes discovered it 2 s later), the 10 setpoints
        # reached no axis: a volatile topic keeps nothing for a reader that matches late.
        probe.wait_until(lambda: all(probe.fault(a, a, code='foreign_writer') is not None for a in AXES), 20,
                         'the foreign writer reported by every axis')
        reported = probe.fault('axis1', 'axis1', code='foreign_writer')
        now = probe.sample
        for i in range(10):
            pub.publish(Setpoint((now + 1 + i) * 1_000_000, list(AXES), 0.2, 0.0, 0.0, np.zeros(3)).to_msg())
        # Its node's name reaches the graph a little after the writer itself: reported again then.
        probe.wait_until(lambda: probe.reported('stray_tool'), 10, "the stray writer's node named")
        stray.close()
        stray = None
        deadline = time.monotonic() + 10
        for service in [topics.axis_reset_faults_service(a) for a in AXES] + [topics.COORDINATOR_RESET_FAULTS]:
            while True:
                resets[service] = probe.call(service)
                if resets[service][0] or time.monotonic() > deadline:
                    break
                time.sleep(0.2)
        rc = graph.wait(120)
    finally:
        if stray is not None:
            stray.close()
        probe.close()
        graph.close()
    metrics = load_json(out / 'metrics.json')
    hold = (metrics.get('holds') or [{}])[0]
    foreign = {a: refused_count(out, a, 'foreign') for a in AXES}
    trace = sim_trace(out)
    travel = np.abs(trace['true_position'])
    peak_mm = float(travel.max() * 1e3)
    peak_sample, peak_axis = np.unravel_index(int(travel.argmax()), travel.shape)
    named = [e for e in foreign_writer_events_of(out) if 'stray_tool' in e]
    figures = {'injected_at_sample': now, 'refused_foreign': foreign,
               'first_report': getattr(reported, 'message', None),
               'named': named,
               'held_from_sample': hold.get('sample'), 'released_at_sample': hold.get('released_at_sample'),
               'resets': {k: v[1] for k, v in resets.items()}, 'peak_abs_position_mm': round(peak_mm, 3),
               'peak_at': {'sample': int(peak_sample), 'axis': AXES[int(peak_axis)]},
               'holds': metrics.get('holds'), 'drive_faults': load_json(out / 'sim_summary.json').get('faults')}
    checks = {'every axis refused all 10 (foreign)': all(v == 10 for v in foreign.values()),
              'the stray writer named (ERROR foreign_writer, then by its node)': reported is not None and bool(named),
              'every axis held': 'foreign_writer' in ' '.join(hold.get('because', [])),
              'reset once it had gone, hold released': all(ok for ok, _ in resets.values())
              and hold.get('released_at_sample') is not None,
              'no axis left the reference': peak_mm < 31.0,
              'launcher exit says the run status': exit_says_status(out, rc)}
    summary = (f"stray setpoints at sample {now}: refused {foreign}; named ({named[0] if named else None}); "
               f"held from sample {hold.get('sample')}, released at {hold.get('released_at_sample')} after it left")
    return case_row('foreign_publisher', 'lockstep', figures, checks, summary)


def case_startup_death(out: Path, domain: int, other: int) -> dict:
    """Start-up: the coordinator dies before the graph matched. The launcher stops the graph at
    once naming it (not after the sim's 60 s start time-out), and the run directory, which
    held a previous run's metrics and plot, says the run failed."""
    sc = write_scenario(out, derive('paper-noload-vgacc', duration_s=1.0, metrics=SHORT_SS))
    (out / 'metrics.json').write_text(json.dumps({'status': 'ok', 'axes': []}) + '\n')    # a previous run's
    (out / 'tracking.png').write_bytes(b'previous run')
    graph = Graph(out, domain, sc, mode='lockstep', separate=('coordinator',))
    try:
        os.kill(graph.pid('coordinator', timeout=60), signal.SIGKILL)
        killed = time.monotonic()
        rc = graph.wait(60)
        stopped_s = time.monotonic() - killed
        err = graph.stderr()
    finally:
        graph.close()
    metrics = load_json(out / 'metrics.json')
    figures = {'exit': rc, 'stopped_after_s': round(stopped_s, 2), 'stderr': err.strip()[-300:],
               'metrics': metrics, 'previous_plot_left': (out / 'tracking.png').exists(),
               'motion_started': (out / 'motion_started').exists()}
    checks = {'stopped at once (< 10 s), naming the coordinator': rc == 1 and stopped_s < 10
              and "'coordinator'" in err and 'before motion' in err,
              'metrics.json says failed, with the reason': metrics.get('status') == 'failed' and 'coordinator' in
              metrics.get('reason', ''),
              "the previous run's plot removed": not (out / 'tracking.png').exists(),
              'nothing moved': not (out / 'motion_started').exists()}
    summary = (f"SIGKILL coordinator before the graph matched: launcher exit {rc} after {stopped_s:.1f} s naming it; "
               f"metrics.json status {metrics.get('status')!r}")
    return case_row('startup_death', 'start-up', figures, checks, summary)


def case_bad_parameters(out: Path, domain: int, other: int) -> dict:
    """Start-up with a bad parameter file (out of range, unknown field, wrong type) or a bad
    scenario: the launch stops with the field named and a non-zero status."""
    results = {}
    files = {'out_of_range': ({'axis2': {'ros__parameters': {'smc': {'damping': 50.0}}}}, 'smc.damping'),
             'unknown_field': ({'coordinator': {'ros__parameters': {'coupling': {'kpp': 1.0}}}}, 'coupling.kpp'),
             'wrong_type': ({'sim': {'ros__parameters': {'watchdog_samples': 'five'}}}, 'watchdog_samples')}
    for i, (name, (content, field)) in enumerate(files.items()):
        run = out / name
        run.mkdir(parents=True, exist_ok=True)
        params = run / 'bad-params.yaml'
        params.write_text(yaml.safe_dump(content))
        graph = Graph(run, domain, 'paper-noload-vgacc', extra=('--duration', '0.5', '--params-file', str(params)))
        start = time.monotonic()
        try:
            rc = graph.wait(60)
            err = graph.stderr()
        finally:
            graph.close()
        line = next((ln for ln in err.splitlines() if field in ln), '')
        results[name] = {'status': rc, 'names_field': field in err, 'seconds': round(time.monotonic() - start, 1),
                         'message': line.strip()[:200]}
    bad = out / 'bad-scenario.yaml'
    bad.write_text(yaml.safe_dump({**derive('paper-noload-vgacc'), 'following_error': {'window_m': -1.0}}))
    done = subprocess.run([PMLSM, 'launch', str(bad), '--out', str(out / 'scenario'), '--domain-id', str(domain)],
                          capture_output=True, text=True, timeout=60,
                          env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST'))
    results['bad_scenario'] = {'status': done.returncode, 'names_field': 'following_error.window_m' in done.stderr,
                               'message': done.stderr.strip().splitlines()[-1][:200] if done.stderr.strip() else ''}
    checks = {f'{name}: non-zero status naming the field': r['status'] not in (0, None) and r['names_field']
              for name, r in results.items()}
    fields = {**{name: field for name, (_, field) in files.items()}, 'bad_scenario': 'following_error.window_m'}
    summary = '; '.join(f"{name} ({fields[name]}): status {r['status']}, "
                        f"{'named' if r['names_field'] else 'NOT named'} in "
                        f"{r['message'][r['message'].find('error:'):][:70]!r}"
                        for name, r in results.items())
    return case_row('bad_parameters', 'start-up', results, checks, summary)
