"""Cases of hijacking: a process on the host that copies the run id and writes the graph's
topics, forges fault reports and calls the resets, against a composed graph and one of a
process per node (issue 27)."""
from __future__ import annotations

import contextlib
import time
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from pmlsm_msgs_py.contract import topics
from pmlsm_msgs_py.contract.views import ERROR, OK, AxisFault, CurrentCommand, FaultReport, Setpoint
from pmlsm_msgs_py.runtime.writer_services import REFUSED
from pmlsm_sim.bench.engine import Engine
from pmlsm_sim.bench.scenario import scenario_from_dict
from pmlsm_sim.faults.harness import (AXES, FAST_SQUARE, SHORT_SS, Graph, Probe, case_row, derive,
                                      foreign_writer_events_of, load_json, matched_readers, run_id_of, sim_trace,
                                      write_scenario)


def case_outside_hijack(out: Path, domain: int, other: int) -> dict:
    """Lockstep, composed: a process that copies the run id (from /pmlsm/faults) sends every
    axis's setpoint to 0.2 m, +12 A on axis1's current command and a forged ERROR and OK of
    the sim on /pmlsm/faults, for the samples to come (issue 27's hijacks), then setpoints from
    4 writers that live 60 ms each (the bursts that escaped a polling writer check). Every writer of
    those topics is in the composed process, so each message from another process is refused
    before any node sees it: the run is bit-identical to the engine's to the end, nobody is
    held, and the run names the writer and ends degraded (exit 3)."""
    return _hijack(out, domain, composed=True)


def case_process_hijack(out: Path, domain: int, other: int) -> dict:
    """Lockstep, one process per node: the hijacks of outside_hijack (setpoints, +12 A, a forged
    ERROR and OK, short-lived setpoint writers) from a process that copies the run id. Each
    node judges every message by its writer's gid against the run's writers announced under
    its key (pmlsm_msgs_py.runtime.writers):
    the run is bit-identical to the engine's to the end, nobody is held, the writer is named
    and the run ends degraded (exit 3)."""
    return _hijack(out, domain, composed=False)


#: The hijack cases' run, s: the composed lockstep graph ran 10 s in 4.4 s of a quiet
#: machine's wall time (2026-12-24), which the hijack, the bursts and the refused resets
#: (about 4 s from sample 300) must fit in.
HIJACK_S = 20.0


def _forge(pubs: dict[str, Any], run_id: str, now: int, sent: dict[str, int]) -> None:
    """The hijacker's messages with the run id: 200 setpoints and axis1 commands for the next
    samples, and a forged ERROR and OK of the drives; counted in ``sent``."""
    for i in range(1, 201):
        k = now + i
        pubs['setpoint'].publish(Setpoint(k * 1_000_000, list(AXES), 0.2, 0.0, 0.0, np.zeros(3), run_id).to_msg())
        pubs['command'].publish(CurrentCommand(k * 1_000_000, 'axis1', 12.0, 12.0 * 48.0, run_id=run_id).to_msg())
        sent['setpoint'] += 1
        sent['command'] += 1
    for level, code in ((ERROR, 'watchdog'), (OK, '')):
        axes = [AxisFault(a, level, code, now, 'forged') if a == 'axis2' else AxisFault(a) for a in AXES]
        pubs['faults'].publish(FaultReport(now * 1_000_000, 'sim', axes, run_id).to_msg())
        sent['faults'] += 1


def _answers(probe: Probe, clients: dict[str, Any], calls: dict[str, Any]) -> dict[str, tuple[bool, str]]:
    """The answers of the outsider's reset calls, each sent again while unanswered (within 15 s)."""
    # A call is sent again while it has no answer after RESEND_S: a service is "ready" once
    # the request's way has matched, and an answer sent before the way back has matched is
    # lost (beside two CPU hogs, 2026-12-25: both refusals counted, neither received).
    sent_at = time.monotonic()

    def answered() -> bool:
        nonlocal sent_at
        if all(f.done() for f in calls.values()):
            return True
        if time.monotonic() - sent_at > RESEND_S:
            for service, future in calls.items():
                if not future.done():
                    calls[service] = clients[service].call_async(Trigger.Request())
            sent_at = time.monotonic()
        return False
    with contextlib.suppress(RuntimeError):          # an unanswered call is a failed check below
        probe.wait_until(answered, 15, 'the resets answered')
    return {service: (bool(f.result().success), f.result().message) if f.done() else (False, 'no answer')
            for service, f in calls.items()}


def _hijack(out: Path, domain: int, composed: bool) -> dict:
    """The hijacks of :func:`case_outside_hijack`, on a composed graph or one of a process per node."""
    data = derive('paper-noload-vgacc', duration_s=HIJACK_S, reference=FAST_SQUARE, metrics=SHORT_SS)
    sc = write_scenario(out, data)
    probe = Probe(domain, 'hijacker')
    graph = Graph(out, domain, sc, mode='lockstep', composed=composed)
    sent = {'setpoint': 0, 'command': 0, 'faults': 0}
    resets: dict[str, tuple[bool, str]] = {}
    try:
        # The resets, called as from a shell (not joined with the run's key), first: found
        # while the graph starts, answered refused after UNANNOUNCED_WAIT_S while the rest goes on.
        clients = {service: probe.node.create_client(Trigger, service)
                   for service in (topics.SIM_RESET_FAULTS, topics.COORDINATOR_RESET_FAULTS)}
        graph.wait_for_motion()
        probe.wait_until(lambda: all(c.service_is_ready() for c in clients.values()), 30, 'the resets found')
        calls = {service: client.call_async(Trigger.Request()) for service, client in clients.items()}
        pubs = {'setpoint': probe.node.create_publisher(JointTrajectory, topics.SETPOINT, topics.CONTROL_QOS),
                'command': probe.node.create_publisher(Vector3Stamped, topics.current_command_topic('axis1'),
                                                       topics.CONTROL_QOS),
                'faults': probe.node.create_publisher(DiagnosticArray, topics.FAULTS, topics.FAULTS_QOS)}
        need = {'setpoint': AXES, 'command': ('sim',), 'faults': ('coordinator', *AXES)}
        probe.wait_until(lambda: all(matched_readers(probe.node, pubs[k], n) for k, n in need.items()), 30,
                         'the hijacker matched')
        probe.wait_until(lambda: probe.sample > 300, 60, 'sample 300')
        run_id, now = run_id_of(out), probe.sample
        _forge(pubs, run_id, now, sent)
        # The bursts (about 1.5 s) while those writers stay alive for several of the nodes'
        # writer checks (every 0.25 s).
        sent['bursts'] = _setpoint_bursts(probe, run_id)
        resets = _answers(probe, clients, calls)
        rc = graph.wait(300)
    finally:
        probe.close()
        graph.close()
    metrics = load_json(out / 'metrics.json')
    engine = Engine(scenario_from_dict(data)).run()
    trace = sim_trace(out)
    same = bool(np.array_equal(trace['position'], engine.trace.position)
                and np.array_equal(trace['iq_ref'], engine.trace.iq_ref))
    refused = metrics.get('refused_from_outside') or {}
    setpoint_refused = {a: (refused.get(a) or {}).get(topics.SETPOINT, 0) for a in AXES}
    command_refused = (refused.get('sim') or {}).get(topics.current_command_topic('axis1'), 0)
    faults_refused = {n: (refused.get(n) or {}).get(topics.FAULTS, 0) for n in ('coordinator', *AXES)}
    named = [e for e in foreign_writer_events_of(out) if 'hijacker' in e]
    status = metrics.get('status')
    figures = {'sent_at_sample': now, 'sent': sent, 'refused_from_outside': refused, 'named': named, 'resets': resets,
               'holds': metrics.get('holds'), 'status': status, 'status_reasons': metrics.get('status_reasons'),
               'bit_identical_to_engine': same, 'exit': rc}
    burst_sent = sum(sent['bursts'])
    checks = {'the run untouched (bit-identical to the engine to the end)': same,
              "every axis refused the hijacker's setpoints (none taken)": all(
                  1 <= v <= sent['setpoint'] + burst_sent for v in setpoint_refused.values()),
              'every axis refused setpoints of the short-lived writers too (judged per message)': all(
                  v > sent['setpoint'] for v in setpoint_refused.values()),
              "the drive refused the hijacker's commands": 1 <= command_refused <= sent['command'],
              "the resets refused the hijacker's calls": all(
                  not ok and message.startswith(REFUSED) for ok, message in resets.values()),
              'the forged fault reports refused by every reader': all(
                  1 <= v <= sent['faults'] for v in faults_refused.values()),
              'the hijacker named as a foreign writer': bool(named),
              'nobody held (nothing reached a node)': not metrics.get('holds'),
              'the run ends degraded, naming it (exit 3)': rc == 3 and status == 'degraded' and any(
                  'hijacker' in r for r in metrics.get('status_reasons') or [])}
    summary = (f"{sent} hijacking messages with the run id at sample {now}: refused {refused}; bit-identical to the "
               f"engine: {same}; holds {len(metrics.get('holds') or [])}; status {status}, exit {rc}")
    return case_row('outside_hijack' if composed else 'process_hijack', 'lockstep', figures, checks, summary)


#: How long an outsider's reset call waits for its answer before it is sent again, s (the
#: judged services answer an unannounced caller after writers.UNANNOUNCED_WAIT_S).
RESEND_S = 4.0

#: Short-lived hijacking writers: how many, how long each publishes (s), the pause between.
BURSTS, BURST_S, BURST_GAP_S = 4, 0.06, 0.3


def _setpoint_bursts(probe: Probe, run_id: str) -> list[int]:
    """Setpoint writers that live :data:`BURST_S` at a time (the issue-27 bursts that escaped a
    writer check polling every 0.25 s and moved every axis 3.6-4.2 mm each): each is created,
    waits (bounded) until the axes have matched it, publishes one setpoint a millisecond with
    the run id for BURST_S, and is destroyed. The setpoints each burst sent."""
    sent = []
    for _ in range(BURSTS):
        pub = probe.node.create_publisher(JointTrajectory, topics.SETPOINT, topics.CONTROL_QOS)
        try:
            probe.wait_until(lambda: matched_readers(probe.node, pub, AXES), 30, 'a burst writer matched')
            n, end = 0, time.monotonic() + BURST_S
            while time.monotonic() < end:
                k = probe.sample + 1
                pub.publish(Setpoint(k * 1_000_000, list(AXES), 0.2, 0.0, 0.0, np.zeros(3), run_id).to_msg())
                n += 1
                time.sleep(1e-3)
            sent.append(n)
        finally:
            probe.node.destroy_publisher(pub)
        time.sleep(BURST_GAP_S)
    return sent
