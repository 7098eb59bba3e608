"""``pmlsm faults``: the fault scenarios of the bench, each through the real ROS 2 graph.

NOT SAFETY-RATED. These are the bench's software reactions to faults, for a simulator;
a real machine needs certified safety functions (STO, safe limits, brakes) in hardware.

Every case starts ``pmlsm launch`` as a subprocess (its own ROS_DOMAIN_ID, localhost-only
discovery, logs in its run directory), injects the fault with signals (SIGSTOP, SIGKILL,
SIGINT, SIGTERM), loads or messages, watches the graph through a small probe node of its
own (drive state, /pmlsm/faults, the Trigger services) and reads the figures from the run
directory (``sim_summary.json``, ``<node>_summary.json``, ``sim_trace.npz``,
``launch.json``, ``metrics.json``). Each case returns its figures and the checks they
pass; :func:`table` prints them. tests/integration/test_faults.py runs the same cases.

All waits are bounded, and every process a case starts is killed when it ends (by its run
directory), whatever happens.
"""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from pmlsm_msgs_py.domains import claim_domain

from .engine import Engine
from .procs import node_pid, reap, wait_for_motion
from .scenario import load_scenario, scenario_from_dict

PMLSM = str(Path(sys.executable).with_name('pmlsm'))
AXES = ('axis1', 'axis2', 'axis3')
FAST_SQUARE = {'kind': 'square', 'amplitude_m': 0.03, 'frequency_hz': 1.0}   # a 60 mm step every 0.5 s
SHORT_SS = {'ss_window_s': 0.2}


# -- plumbing -----------------------------------------------------------------------------

def derive(base: str, **changes: object) -> dict:
    """A scenario mapping: the shipped ``base`` with top-level ``changes``, and without its
    loads unless ``changes`` gives some: a stopped axis (zero current, no brake) is then
    really at rest, which is what the checks look for, instead of pushed about by the
    bench's random force."""
    data = dict(load_scenario(base).source)
    data['loads'] = {}
    data.update(changes)
    data['name'] = str(changes.get('name', f'{base}-fault'))
    return data


def write_scenario(out: Path, data: dict) -> Path:
    scenario_from_dict(data)                        # refuse a broken case here, not in the graph
    path = out / 'case-scenario.yaml'
    out.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


class Graph:
    """``pmlsm launch`` as a subprocess in its own session, with bounded waits."""

    def __init__(self, out: Path, domain_id: int, scenario: str | Path, mode: str = 'lockstep', composed: bool = True,
                 separate: tuple[str, ...] = (), extra: tuple[str, ...] = (), monitors: int = 0,
                 paced: bool = False) -> None:
        self.out = out
        out.mkdir(parents=True, exist_ok=True)
        cmd = [PMLSM, 'launch', str(scenario), '--out', str(out), '--domain-id', str(domain_id), '--mode', mode]
        if paced:
            # The sim's plant waits for its timer: a graph with processes of its own cannot keep
            # 1 kHz on a 2-core machine (41 % of the slots missed with a separate coordinator,
            # 2026-12-17), and these cases test the supervision's reactions, not the timing.
            params = out / 'paced.yaml'
            params.write_text(yaml.safe_dump({'sim': {'ros__parameters': {'realtime_clock': 'paced'}}}))
            cmd += ['--params-file', str(params)]
        if monitors:
            cmd += ['--monitors', str(monitors)]
        if composed:
            cmd.append('--composed')
        if separate:
            cmd += ['--separate', *separate]
        cmd += list(extra)
        env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_LOG_DIR=str(out / 'ros_log'),
                   ROS_HOME=str(out / 'ros_home'))
        self._stdout = open(out / 'launcher.out', 'wb')
        self._stderr = open(out / 'launcher.err', 'wb')
        self.popen = subprocess.Popen(cmd, stdout=self._stdout, stderr=self._stderr, stdin=subprocess.DEVNULL,
                                      env=env, start_new_session=True)
        self.started = time.monotonic()

    def wait_for_motion(self, timeout: float = 60.0) -> None:
        try:
            wait_for_motion(self.out, timeout, alive=lambda: self.popen.poll() is None)
        except RuntimeError as exc:
            if self.popen.poll() is not None:
                raise RuntimeError(f'the launcher exited with {self.popen.returncode}: {self.stderr()}') from None
            raise exc

    def pid(self, node: str, timeout: float = 10.0) -> int:
        return node_pid(self.out, node, timeout)

    def kill(self, node: str, sig: int) -> None:
        os.kill(self.pid(node), sig)

    def signal_launcher(self, sig: int) -> None:
        os.killpg(self.popen.pid, sig)

    def wait(self, timeout: float) -> int:
        try:
            return self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise RuntimeError(f'the launcher did not exit within {timeout:.0f} s') from None

    def stderr(self) -> str:
        self._stderr.flush()
        return (self.out / 'launcher.err').read_text(errors='replace')

    def close(self) -> None:
        if self.popen.poll() is None:
            try:
                os.killpg(self.popen.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.popen.wait(timeout=10)
        reap(self.out)
        self._stdout.close()
        self._stderr.close()


class Probe:
    """A small node in its own rclpy Context on the graph's domain, spun in a thread: the
    newest drive state, every fault report, one-shot triggers on the drive state, message
    injection and Trigger service calls."""

    def __init__(self, domain_id: int, name: str = 'fault_probe', watch: bool = True,
                 commands_of: tuple[str, ...] = ()) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import Vector3Stamped
        from sensor_msgs.msg import JointState

        from pmlsm_msgs_py import topics
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id, args=['--ros-args', '--disable-rosout-logs'])
        self.node = rclpy.create_node(name, context=self.context)
        self.sample = -1
        self.position = np.zeros(len(AXES))
        self.velocity = np.zeros(len(AXES))
        self.reports: list[tuple[float, object]] = []
        self._triggers: list[list] = []
        self._lock = threading.Lock()
        if watch:     # every state (reliable): a trigger must not miss the 40 ms of a move
            self.node.create_subscription(JointState, topics.DRIVE_STATE, self._on_state, topics.CONTROL_QOS)
            self.node.create_subscription(DiagnosticArray, topics.FAULTS, self._on_faults, topics.FAULTS_QOS)
        self.commands = {axis: 0 for axis in commands_of}      # current commands seen per axis
        for axis in commands_of:     # to see an axis process alive (it answers even while its drive is faulted)
            self.node.create_subscription(Vector3Stamped, topics.current_command_topic(axis),
                                          lambda msg, axis=axis: self._on_command(axis), topics.REALTIME_QOS)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._running = True
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while self._running:
            try:
                self.executor.spin_once(timeout_sec=0.02)
            except Exception:        # the context went down under us at close
                if self._running:
                    raise
                return

    def _on_state(self, msg) -> None:
        from pmlsm_msgs_py.views import ContractError, DriveState
        try:                                   # our own injected garbage comes back to us too
            state = DriveState.from_msg(msg)
        except ContractError:
            return
        if list(state.names) != list(AXES) or state.stamp_ns // 1_000_000 <= self.sample:
            return
        self.sample = state.stamp_ns // 1_000_000
        self.position = state.position_m
        self.velocity = state.velocity_mps
        with self._lock:
            fire = [t for t in self._triggers if not t[2] and t[0](self)]
            for t in fire:
                t[2] = True
        for predicate, action, _, box in fire:
            box.append((time.monotonic(), self.sample, self.velocity.copy()))
            action()

    def _on_command(self, axis: str) -> None:
        with self._lock:
            self.commands[axis] += 1

    def _on_faults(self, msg) -> None:
        from pmlsm_msgs_py.views import ContractError, FaultReport
        try:
            report = FaultReport.from_msg(msg)
        except ContractError:
            return
        with self._lock:
            self.reports.append((time.monotonic(), report))

    def when(self, predicate: Callable[['Probe'], bool], action: Callable[[], None]) -> list:
        """Run ``action`` once, on the first drive state for which ``predicate(probe)`` holds;
        the returned list receives (wall time, sample, velocities) when it fires."""
        box: list = []
        with self._lock:
            self._triggers.append([predicate, action, False, box])
        return box

    def fault(self, source: str, axis: str, level: int | None = None, code: str | None = None) -> object | None:
        """The first report of ``source`` about ``axis`` with that level and code, if any."""
        with self._lock:
            for _, report in self.reports:
                if report.source != source:
                    continue
                for a in report.axes:
                    if a.axis == axis and (level is None or a.level == level) and (code is None or a.code == code):
                        return a
        return None

    def reported(self, text: str) -> bool:
        """Whether some fault report's message holds ``text``."""
        with self._lock:
            return any(text in a.message for _, report in self.reports for a in report.axes)

    def wait_until(self, condition: Callable[[], bool], timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if condition():
                return
            time.sleep(0.02)
        raise RuntimeError(f'timed out after {timeout:.0f} s waiting for {what}')

    def call(self, service: str, timeout: float = 5.0) -> tuple[bool, str]:
        """Call a std_srvs/Trigger service; (success, message)."""
        from std_srvs.srv import Trigger
        client = self.node.create_client(Trigger, service)
        try:
            if not client.wait_for_service(timeout_sec=timeout):
                return False, f'{service}: no such service within {timeout} s'
            done = threading.Event()
            future = client.call_async(Trigger.Request())
            future.add_done_callback(lambda _: done.set())
            if not done.wait(timeout):
                return False, f'{service}: no answer within {timeout} s'
            result = future.result()
            return bool(result.success), str(result.message)
        finally:
            self.node.destroy_client(client)

    def close(self) -> None:
        import rclpy
        self._running = False
        self.thread.join(timeout=5)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def load_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def time_to_rest(trace: dict, axis: int, start: int, rest_mps: float = 2e-3, hold: int = 20) -> tuple[int | None, float]:
    """Samples from ``start`` until the true velocity has stayed below ``rest_mps`` for
    ``hold`` samples (the first such moment), and the distance travelled meanwhile (m)."""
    v = np.abs(trace['true_velocity'][:, axis])
    x = trace['true_position'][:, axis]
    end = int(trace['samples_run'])
    still = 0
    for k in range(start, end):
        still = still + 1 if v[k] <= rest_mps else 0
        if still >= hold:
            rest = k - hold + 1
            return rest - start, float(abs(x[rest] - x[start]))
    return None, float(abs(x[end - 1] - x[start]))


def sim_trace(out: Path) -> dict:
    data = dict(np.load(out / 'sim_trace.npz'))
    data['samples_run'] = load_json(out / 'sim_summary.json').get('samples_run', data['position'].shape[0])
    return data


def all_zero(codes: dict) -> bool:
    return bool(codes) and all(c == 0 for c in codes.values())


@dataclass
class Case:
    name: str
    mode: str
    description: str
    run: Callable[[Path, int, int], dict]     # (run directory, domain, second domain) -> row


def _row(name: str, mode: str, figures: dict, checks: dict, summary: str) -> dict:
    return {'case': name, 'mode': mode, 'figures': figures, 'checks': checks, 'passed': all(checks.values()),
            'summary': summary}


# -- the cases ----------------------------------------------------------------------------

def case_watchdog(out: Path, domain: int, other: int) -> dict:
    """Real time: SIGSTOP axis2 (standing after a step); its drive's watchdog latches and
    quick-stops it, the coordinator holds the others; SIGCONT, reset the drive and the hold.

    The watchdog is 200 samples here, not the default 5: on this 2-core machine a healthy
    real-time graph with an axis in its own process holds commands up to 53 samples old
    (measured), so 5 trips in every run. A drive applies a stale command for hold_samples (5)
    samples and then coasts at zero current until the watchdog fires; coasting for 195 ms at
    2 m/s would be 390 mm, so the axis is stopped while it stands. The default (5) at speed is
    tested in-process (tests/integration/test_faults.py).
    """
    from pmlsm_msgs_py import topics
    from pmlsm_msgs_py.views import ERROR
    watchdog = 200
    # The coordinator time-out is relaxed as in the stall case (100 samples): a start-up stutter
    # of the separate axis process must not uncouple it before the case begins. 3 s, not 1.8 s:
    # SIGSTOP comes at about 0.65 s, the watchdog 0.2 s later, and on a loaded machine the
    # resumed process once took longer than the 1.8 s run had left (a fresh-clone suite run).
    sc = write_scenario(out, derive('paper-noload-vgacc', duration_s=3.0, reference=FAST_SQUARE, metrics=SHORT_SS,
                                    supervision={'watchdog_samples': watchdog, 'coordinator_timeout_samples': 100}))
    probe = Probe(domain, commands_of=('axis2',))
    graph = Graph(out, domain, sc, mode='realtime', separate=('axis2',), monitors=1, paced=True)
    try:
        fired = probe.when(lambda p: p.sample > 650 and abs(p.velocity[1]) < 0.01,
                           lambda: graph.kill('axis2', signal.SIGSTOP))
        graph.wait_for_motion()
        probe.wait_until(lambda: fired, 30, 'axis2 standing after the step')
        probe.wait_until(lambda: probe.fault('sim', 'axis2', ERROR, 'watchdog'), 10, 'the watchdog fault')
        time.sleep(0.2)
        graph.kill('axis2', signal.SIGCONT)
        # Reset only once the axis process answers again, as an operator would: a process
        # resumed from SIGSTOP on a loaded 2-core machine can take longer than the 200-sample
        # watchdog to catch up, and a reset before that only latches the watchdog again.
        stopped_at = probe.commands['axis2']
        probe.wait_until(lambda: probe.commands['axis2'] > stopped_at + 10, 10, 'axis2 answering after SIGCONT')
        reset = probe.call(topics.SIM_RESET_FAULTS)
        probe.wait_until(lambda: probe.fault('sim', 'axis2', 0), 5, 'the drive fault cleared')
        time.sleep(0.2)
        release = probe.call(topics.COORDINATOR_RESET_FAULTS)
        rc = graph.wait(90)
    finally:
        probe.close()
        graph.close()
    sim = load_json(out / 'sim_summary.json')
    event = next(e for e in sim['faults'] if e['axis'] == 'axis2')
    trace = sim_trace(out)
    rest, distance = time_to_rest(trace, 1, event['sample'])
    holds = load_json(out / 'coordinator_summary.json').get('holds', [])
    launch = load_json(out / 'launch.json')
    axis2 = load_json(out / 'axis2_summary.json')
    after = [e for e in sim['faults'] if e['axis'] == 'axis2' and e['sample'] > event['sample']]
    figures = {'sigstop_at_sample': fired[0][1], 'speed_at_sigstop_mps': float(abs(fired[0][2][1])),
               'watchdog_samples': watchdog, 'detection_samples': event['detection_samples'],
               'speed_at_fault_mps': abs(event['velocity_mps']), 'time_to_rest_ms': rest,
               'stop_distance_mm': distance * 1e3,
               'ramp_distance_mm': event['velocity_mps'] ** 2 / (2 * 50.0) * 1e3,
               'hold_after_samples': holds[0]['sample'] - event['sample'] if holds else None,
               'reset': reset, 'hold_released': release, 'exit_codes': launch.get('exit_codes'),
               'axis2_answered': axis2.get('answered'), 'axis2_rejected': axis2.get('rejected_detail'),
               'watchdog_again_after_reset': len(after)}
    checks = {'detected after watchdog + 1 samples': event['detection_samples'] == watchdog + 1,
              'no fault before the SIGSTOP': event['last_valid_sample'] >= fired[0][1] - 5,
              'axis2 back under control after the reset': not after,
              'axis2 at rest within 200 ms': rest is not None and rest <= 200,
              'others held': bool(holds), 'reset accepted': reset[0], 'hold released': release[0],
              'launcher exit 0': rc == 0, 'every node exit 0': all_zero(launch.get('exit_codes', {}))}
    summary = (f"SIGSTOP axis2 (standing) at sample {fired[0][1]}; watchdog ({watchdog}) fired after "
               f"{event['detection_samples']} samples; quick stop from {figures['speed_at_fault_mps']:.2f} m/s to rest "
               f"in {rest} ms over {distance * 1e3:.1f} mm; others held {figures['hold_after_samples']} samples "
               f"later; reset + release ok: {reset[0] and release[0]}")
    return _row('watchdog', 'realtime', figures, checks, summary)


def case_lockstep_timeout(out: Path, domain: int, other: int) -> dict:
    """Lockstep: SIGSTOP axis2 while it moves; after lockstep_timeout_s the sim quick-stops
    it and goes on with the other axes (held by the coordinator) to the end of the run."""
    from pmlsm_msgs_py.views import ERROR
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
    sim = load_json(out / 'sim_summary.json')
    event = next(e for e in sim['faults'] if e['axis'] == 'axis2')
    trace = sim_trace(out)
    rest, distance = time_to_rest(trace, 1, event['sample'])
    holds = load_json(out / 'coordinator_summary.json').get('holds', [])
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
              'launcher exit 0': rc == 0}
    summary = (f"SIGSTOP axis2 at sample {event['sample']}; sim waited {event.get('waited_s', float('nan')):.2f} s "
               f"(time-out {sim['lockstep_timeout_s']} s), quick stop from {figures['speed_at_fault_mps']:.2f} m/s "
               f"to rest in {rest} ms; run went on to sample {sim['samples_run']} with axis1/3 held")
    return _row('lockstep_timeout', 'lockstep', figures, checks, summary)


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
              'axis2 at rest': rest is not None, 'launcher exit 0': rc == 0}
    summary = (f"|e| > 5 mm for {event.get('outside_window_samples')} samples -> following_error at sample "
               f"{event.get('sample')} (engine: {engine_fault.get('sample')}), peak |e| {figures['peak_error_mm']:.1f} mm; "
               f"others held {figures['hold_after_samples']} samples later; axis2 at rest {rest} ms after")
    return _row('following_error', 'lockstep', figures, checks, summary)


def case_coordinator_stalled(out: Path, domain: int, other: int) -> dict:
    """Real time: SIGSTOP the coordinator; every axis detects it and goes on uncoupled on its
    own reference (a 60 mm step happens meanwhile); SIGCONT; re-arm every axis.

    The time-out is 100 samples here, not the default 3 (tested in-process): across processes
    on this loaded 2-core machine setpoints are late by more than 3 samples in every healthy
    run. After SIGCONT the coordinator works off its backlog of states; if it falls behind by
    more than the time-out again, the axes uncouple again (reported, not a failure).
    """
    from pmlsm_msgs_py import topics
    from pmlsm_msgs_py.views import WARN
    timeout = 100
    # 5 s: after SIGCONT the probe re-arms the axes while they still run, even when the probe,
    # on a loaded machine, sees the graph's samples a second late (2 s was too short for that).
    # The following-error window is off here (it has its own case): the first 60 mm move
    # starts with the run, and a start-up stutter of the separate coordinator process on a
    # loaded machine left the axes holding old setpoints for tens of ms (|e| 19 mm, latched
    # at sample 72 once in a fresh-clone run), which spoils the case before the stall.
    sc = write_scenario(out, derive('paper-noload-vgacc', duration_s=5.0, reference=FAST_SQUARE, metrics=SHORT_SS,
                                    supervision={'coordinator_timeout_samples': timeout},
                                    following_error={'enabled': False}))
    probe = Probe(domain)
    graph = Graph(out, domain, sc, mode='realtime', separate=('coordinator',), monitors=1, paced=True)
    try:
        fired = probe.when(lambda p: p.sample > 300, lambda: graph.kill('coordinator', signal.SIGSTOP))
        graph.wait_for_motion()
        probe.wait_until(lambda: fired, 30, 'sample 300')
        probe.wait_until(lambda: all(probe.fault(a, a, WARN, 'coordinator_lost') for a in AXES), 10,
                         'every axis uncoupled')
        probe.wait_until(lambda: probe.sample > 850, 30, 'sample 850 (a step done uncoupled)')
        resumed_at = probe.sample
        graph.kill('coordinator', signal.SIGCONT)
        rearms = {}
        for a in AXES:
            deadline = time.monotonic() + 10
            while True:
                rearms[a] = probe.call(topics.axis_rearm_coupling_service(a))
                if rearms[a][0] or time.monotonic() > deadline:
                    break
                time.sleep(0.1)
        rc = graph.wait(90)
    finally:
        probe.close()
        graph.close()
    summaries = {a: load_json(out / f'{a}_summary.json') for a in AXES}
    stop_sample = fired[0][1]
    # The stall's detection is the first loss at or after the SIGSTOP (a heavily loaded
    # machine can make a healthy graph lag by more than the time-out before it; reported).
    lost = {a: next((e for e in s.get('coordinator_lost', []) if e.get('sample', -1) >= stop_sample), {})
            for a, s in summaries.items()}
    early = {a: sum(1 for e in s.get('coordinator_lost', []) if e.get('sample', -1) < stop_sample)
             for a, s in summaries.items()}
    trace = sim_trace(out)
    err_um = float(np.abs(trace['position'][resumed_at - 10] - (-0.03)).max() * 1e6)
    figures = {'sigstop_at_sample': stop_sample, 'timeout_samples': timeout,
               'detection_samples': {a: e.get('detection_samples') for a, e in lost.items()},
               'detected_at_sample': {a: e.get('sample') for a, e in lost.items()},
               'answered_uncoupled': {a: s.get('answered_uncoupled') for a, s in summaries.items()},
               'max_abs_e_uncoupled_um': err_um, 'rearm': rearms,
               'coupled_at_end': {a: s.get('coupled_at_end') for a, s in summaries.items()},
               'lost_before_the_stall': early,
               'lost_again_after_rearm': {a: len(s.get('coordinator_lost', [])) - 1 - early[a]
                                          for a, s in summaries.items()}}
    checks = {'every axis detected the stall': all(e.get('sample', -1) >= stop_sample for e in lost.values()),
              'detection = time-out': all(e.get('detection_samples') == timeout for e in lost.values()),
              'tracked the step uncoupled (|e| < 20 um)': err_um < 20,
              're-armed': all(r[0] for r in rearms.values()),
              'launcher exit 0': rc == 0}
    summary = (f"SIGSTOP coordinator at sample {stop_sample}; axes detected after "
               f"{sorted(set(figures['detection_samples'].values()))} samples (time-out {timeout}), answered "
               f"{min(figures['answered_uncoupled'].values())}+ samples uncoupled, |e| {err_um:.0f} um after the "
               f"uncoupled step; re-armed: {all(r[0] for r in rearms.values())} (uncoupled again later: "
               f"{sum(v > 0 for v in figures['lost_again_after_rearm'].values())} of 3)")
    return _row('coordinator_stalled', 'realtime', figures, checks, summary)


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
    return _row('coordinator_killed', 'lockstep', figures, checks, summary)


def case_identifier_lost(out: Path, domain: int, other: int) -> dict:
    """Lockstep: SIGSTOP the identifier once every axis has converged; the coordinator waits
    estimates_timeout_s, then goes on with the last good estimates: the run is bit for bit
    the engine's (the frozen estimates do not change)."""
    data = derive('paper-noload-vgacc', duration_s=2.5, reference=FAST_SQUARE, metrics=SHORT_SS)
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
              'tracking unaffected (bit-identical to the engine)': same, 'launcher exit 0': rc == 0}
    summary = (f"SIGSTOP identifier at sample {fired[0][1]}; coordinator waited {event.get('waited_s', math.nan):.2f} s, "
               f"then kept the last good estimates; positions bit-identical to the engine: {same} "
               f"(ss max |e| {[round(v) if v is not None else None for v in ss]} um)")
    return _row('identifier_lost', 'lockstep', figures, checks, summary)


def run_id_of(out: Path) -> str:
    """The run id the launcher handed the nodes of the run in ``out`` (its params.yaml)."""
    params = yaml.safe_load((out / 'params.yaml').read_text())
    return params['sim']['ros__parameters']['run_id']


def _bad_messages(period_ns: int, now: int, names: list[str], run_id: str = '') -> dict[str, list]:
    """Malformed, non-finite, absurd, misnamed, stale and future messages for every input of
    the graph, carrying ``run_id`` (so that each is refused for its own defect, not as
    foreign); ``now`` is a recent sample (stale stamps are well before it)."""
    from geometry_msgs.msg import Vector3Stamped
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from pmlsm_msgs_py.views import ESTIMATE_FIELDS, frame_id, ns_to_stamp
    far = (now + 100_000) * period_ns
    old = max(now - 100, 0) * period_ns

    tag = frame_id('', run_id)

    def state(stamp: int, names_: list[str], pos: list[float], vel=None, eff=None) -> JointState:
        m = JointState()
        m.header.stamp = ns_to_stamp(stamp)
        m.header.frame_id = tag
        m.name, m.position = names_, pos
        m.velocity = vel if vel is not None else [0.0] * len(pos)
        m.effort = eff if eff is not None else [0.0] * len(pos)
        return m

    def command(stamp: int, axis: str, iq: float, thrust: float = 0.0) -> Vector3Stamped:
        m = Vector3Stamped()
        m.header.stamp = ns_to_stamp(stamp)
        m.header.frame_id = frame_id(axis, run_id)
        m.vector.y, m.vector.z = iq, thrust
        return m

    def setpoint(stamp: int, names_: list[str], pos: list[float], eff=None, n_points: int = 1) -> JointTrajectory:
        m = JointTrajectory()
        m.header.stamp = ns_to_stamp(stamp)
        m.header.frame_id = tag
        m.joint_names = names_
        for _ in range(n_points):
            p = JointTrajectoryPoint()
            p.positions = pos
            p.velocities = [0.0] * len(pos)
            p.accelerations = [0.0] * len(pos)
            p.effort = eff if eff is not None else [0.0] * len(pos)
            m.points.append(p)
        return m

    def estimates(stamp: int, names_: list[str], value: float) -> JointState:
        m = JointState()
        m.header.stamp = ns_to_stamp(stamp)
        m.header.frame_id = tag
        m.name = [f'{a}/{f}' for a in names_ for f in ESTIMATE_FIELDS]
        m.position = [value] * len(m.name)
        return m

    nan, inf = float('nan'), float('inf')
    odd = now * period_ns + 1                    # not a multiple of the sample time
    bad_stamp = state(old, names, [0.0] * 3)
    bad_stamp.header.stamp.nanosec = 1_500_000_000                   # nanoseconds out of range
    states = [state(old, names, [nan, 0.0, 0.0]), state(old, names, [inf, 0.0, 0.0]),
              state(old, names, [1e6, 0.0, 0.0]), state(old, names, [0.0, 0.0]),
              state(old, [], []), state(old, [names[0], names[0], names[2]], [0.0] * 3),
              state(old, ['x', 'y', 'z'], [0.0] * 3), state(odd, names, [0.0] * 3),
              state(far, names, [0.0] * 3), state(old, names, [0.0] * 3), bad_stamp]
    commands = []
    for a in names:
        commands += [command(now * period_ns, a, nan), command(now * period_ns, a, inf),
                     command(now * period_ns, a, 1e6), command(now * period_ns, 'not-' + a, 1.0),
                     command(odd, a, 1.0), command(far, a, 1.0), command(old, a, 1.0)]
    setpoints = [setpoint(old, names, [nan, 0.0, 0.0]), setpoint(old, names, [0.0, 0.0]),
                 setpoint(old, names, [0.0] * 3, n_points=2), setpoint(old, [names[0]] * 3, [0.0] * 3),
                 setpoint(old, ['x', 'y', 'z'], [0.0] * 3), setpoint(odd, names, [0.0] * 3),
                 setpoint(far, names, [0.0] * 3), setpoint(old, names, [0.0] * 3),
                 setpoint(old, names, [1e3, 0.0, 0.0]), setpoint(old, names, [0.0] * 3, eff=[5.0, 0.0, 0.0])]
    est = [estimates(old, names, nan), estimates(old, names, 1e12), estimates(odd, names, 5.0),
           estimates(far, names, 5.0), estimates(old, names[:2] + ['x'], 5.0)]
    bad_names = estimates(old, names, 5.0)
    bad_names.name[3] = 'axis1/oops'
    est.append(bad_names)
    return {'state': states, 'command': commands, 'setpoint': setpoints, 'estimates': est}


def _plausible_garbage(period_ns: int, now: int, names: list[str]) -> dict[str, list]:
    """Well-formed messages that *would* disturb the run if they reached it (the next
    samples' stamps, large but valid values): for the other domain."""
    from geometry_msgs.msg import Vector3Stamped
    from sensor_msgs.msg import JointState

    from pmlsm_msgs_py.views import ns_to_stamp
    states, commands = [], []
    for k in range(now, now + 40):
        m = JointState()
        m.header.stamp = ns_to_stamp(k * period_ns)
        m.name, m.position, m.velocity, m.effort = list(names), [0.05, -0.05, 0.02], [1.0, -1.0, 0.5], [100.0] * 3
        states.append(m)
        for a in names:
            c = Vector3Stamped()
            c.header.stamp = ns_to_stamp(k * period_ns)
            c.header.frame_id = a
            c.vector.y, c.vector.z = 11.0, 550.0
            commands.append(c)
    return {'state': states, 'command': commands}


def case_bad_messages(out: Path, domain: int, other: int) -> dict:
    """Lockstep: during the run, publish malformed, non-finite, absurd, misnamed, stale and
    future messages on every input in the graph's domain, and plausible garbage in another
    domain. Every bad one is refused and counted where it lands; none reaches a motor model
    (the run is bit-identical to the engine until the hold); the injector is named as a
    foreign writer and every axis held; nothing from the other domain arrives."""
    from geometry_msgs.msg import Vector3Stamped
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    from pmlsm_msgs_py import topics
    data = derive('paper-noload-vgacc', duration_s=1.5, reference=FAST_SQUARE, metrics=SHORT_SS)
    sc = write_scenario(out, data)
    probe = Probe(domain, 'injector')
    stranger = Probe(other, 'stranger', watch=False)
    graph = Graph(out, domain, sc, mode='lockstep', monitors=1, extra=('--duration', '2.5'))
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
        bad = _bad_messages(1_000_000, now, list(AXES), run_id_of(out))
        for kind in ('state', 'setpoint', 'estimates'):
            for m in bad[kind]:
                pubs[kind].publish(m)
                injected[kind] += 1
        for m in bad['command']:
            pubs[m.header.frame_id.split('@')[0].replace('not-', '')].publish(m)
            injected['command'] += 1
        garbage = _plausible_garbage(1_000_000, now + 5, list(AXES))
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
    named = any('injector' in e for e in _foreign_writer_events(out))
    expected = {'sim': injected['command'], 'identifier': injected['state'],
                'coordinator': injected['state'] + injected['estimates'],
                **{a: injected['state'] + injected['setpoint'] for a in AXES}}
    figures = {'injected': injected, 'foreign_injected': foreign, 'foreign_subscribers_matched': foreign_matched,
               'rejected': rejected, 'expected_rejected': expected, 'rejected_detail': metrics.get('rejected_detail'),
               'held_from_sample': hold.get('sample'), 'bit_identical_to_engine_until_hold': same,
               'foreign_writer_events': _foreign_writer_events(out)}
    checks = {'every bad message refused where it landed': rejected == expected,
              'no motor model reached (bit-identical to the engine until the hold)': same,
              'the injector named as a foreign writer': named,
              'every axis held for it': 'foreign_writer' in ' '.join(hold.get('because', [])),
              'nothing from the other domain arrived': foreign_matched == 0, 'launcher exit 0': rc == 0}
    summary = (f"injected {sum(injected.values())} bad messages ({injected}); refused {rejected}; the injector "
               f"named as a foreign writer, every axis held from sample {hold.get('sample')} (bit-identical to the "
               f"engine until then: {same}); {sum(foreign.values())} plausible messages in domain {other}: no "
               'subscriber matched')
    return _row('bad_messages_isolation', 'lockstep', figures, checks, summary)


def _foreign_writer_events(out: Path) -> list[str]:
    """Every foreign writer a node of the run in ``out`` named (its summary's foreign_writers)."""
    named = []
    for path in sorted(out.glob('*_summary.json')):
        for event in load_json(path).get('foreign_writers', []):
            named.append(f"{path.name.split('_summary')[0]}: {event['topic']}: {', '.join(event['endpoints'])}")
    return named


def _refused(out: Path, node: str, kind: str) -> int:
    """How many messages ``node`` of the run in ``out`` refused as ``kind``."""
    summary = load_json(out / f'{node}_summary.json')
    detail = summary.get('rejected_detail') or {}
    return int(detail.get(kind, 0))


def _injector(domain: int, name: str, msg_type: type, topic: str, readers: int):
    """A probe on ``domain`` with one reliable writer on ``topic``, matched to ``readers``."""
    from pmlsm_msgs_py import topics
    probe = Probe(domain, name, watch=False)
    try:
        pub = probe.node.create_publisher(msg_type, topic, topics.CONTROL_QOS)
        probe.wait_until(lambda: pub.get_subscription_count() >= readers, 20, f'{topic} matched {readers} readers')
    except BaseException:
        probe.close()
        raise
    return probe, pub


def _a_while_after(probe: 'Probe', samples: int) -> int:
    """Wait until the graph is ``samples`` further than now (the newest state the probe saw);
    that sample."""
    start = probe.sample
    probe.wait_until(lambda: probe.sample > start + samples, 60, f'sample {start + samples}')
    return probe.sample


AT_REST = {'kind': 'step', 'amplitude_m': 0.0, 'time_s': 0.0}
AHEAD = 300        # samples ahead of the probe's view of the graph that no message of the run can be


def _inject_in_realtime(out: Path, domain: int, reference: dict, name: str, msg_type: type, topic: str,
                        readers: int, after: int, send: Callable[[object, int, str], None]) -> tuple[int, int]:
    """A composed real-time run (paced, 4 s) into which a writer ``name`` on ``topic``
    (matched to ``readers``) sends, ``after`` samples once it has matched, what
    ``send(publisher, sample, run_id)`` publishes; (that sample, the launcher's exit status)."""
    sc = write_scenario(out, derive('paper-noload-vgacc', duration_s=4.0, reference=reference, metrics=SHORT_SS))
    probe = Probe(domain)
    graph = Graph(out, domain, sc, mode='realtime', paced=True)
    injector = None
    try:
        graph.wait_for_motion()
        injector, pub = _injector(domain, name, msg_type, topic, readers)
        now = _a_while_after(probe, after)
        send(pub, now, run_id_of(out))
        return now, graph.wait(120)
    finally:
        if injector is not None:
            injector.close()
        probe.close()
        graph.close()


def case_spoofed_setpoint(out: Path, domain: int, other: int) -> dict:
    """Real time, composed: a well-formed setpoint every axis to 0.2 m, once stamped 300 samples
    ahead with the run's id and once with none. Every axis refuses both (future, foreign),
    no axis leaves the +-30 mm reference, the writer is named and every axis held."""
    from trajectory_msgs.msg import JointTrajectory

    from pmlsm_msgs_py import topics
    from pmlsm_msgs_py.views import Setpoint

    def send(pub, now: int, run_id: str) -> None:
        # The probe sees the graph a few tens of samples late on a loaded machine: 'ahead' is
        # 300 here (the in-process test checks 50 exactly). An axis keeps only the newest
        # setpoint, so the two go 50 ms apart.
        for stamp, rid in ((now + AHEAD, run_id), (now + 1, '')):
            pub.publish(Setpoint(stamp * 1_000_000, list(AXES), 0.2, 0.0, 0.0, np.zeros(3), rid).to_msg())
            time.sleep(0.05)

    now, rc = _inject_in_realtime(out, domain, FAST_SQUARE, 'spoofer', JointTrajectory, topics.SETPOINT, 3, 100, send)
    trace = sim_trace(out)
    peak_mm = float(np.abs(trace['true_position']).max() * 1e3)
    metrics = load_json(out / 'metrics.json')
    future = {a: _refused(out, a, 'future') for a in AXES}
    foreign = {a: _refused(out, a, 'foreign') for a in AXES}
    named = [e for e in _foreign_writer_events(out) if 'spoofer' in e]
    figures = {'injected_at_sample': now, 'refused_future': future, 'refused_foreign': foreign,
               'peak_abs_position_mm': round(peak_mm, 3), 'foreign_writer_events': named,
               'holds': metrics.get('holds')}
    checks = {'every axis refused the one ahead (future)': all(v >= 1 for v in future.values()),
              'every axis refused the one without the run id (foreign)': all(v >= 1 for v in foreign.values()),
              'no axis left the +-30 mm reference': peak_mm < 31.0,
              'the spoofer named as a foreign writer': bool(named),
              'every axis held': bool(metrics.get('holds')), 'launcher exit 0': rc == 0}
    summary = (f"setpoint to 0.2 m at sample {now} + {AHEAD} (run id) and + 1 (none): refused future {future}, foreign "
               f"{foreign}; peak |y| {peak_mm:.2f} mm; spoofer named, axes held")
    return _row('spoofed_setpoint', 'realtime', figures, checks, summary)


def case_far_future_state(out: Path, domain: int, other: int) -> dict:
    """Real time, composed: drive states of the run stamped 10^9 and 300 samples ahead. Every
    consumer refuses what it receives of them as future; the identifier goes on taking the
    real states (no storm of stale refusals) and is never lost."""
    from sensor_msgs.msg import JointState

    from pmlsm_msgs_py import topics
    from pmlsm_msgs_py.views import DriveState

    def send(pub, now: int, run_id: str) -> None:
        for ahead in (10 ** 9, AHEAD):
            pub.publish(DriveState((now + ahead) * 1_000_000, list(AXES), np.full(3, 0.2), np.zeros(3), np.zeros(3),
                                   run_id).to_msg())
            time.sleep(0.05)

    now, rc = _inject_in_realtime(out, domain, FAST_SQUARE, 'time_traveller', JointState, topics.DRIVE_STATE, 5, 100,
                                  send)
    nodes = ('identifier', 'coordinator', *AXES)
    future = {n: _refused(out, n, 'future') for n in nodes}
    stale = _refused(out, 'identifier', 'stale')
    axes_stale = {a: _refused(out, a, 'stale') for a in AXES}
    coord = load_json(out / 'coordinator_summary.json')
    ident = load_json(out / 'identifier_summary.json')
    figures = {'injected_at_sample': now, 'refused_future': future, 'identifier_refused_stale': stale,
               'axes_refused_stale': axes_stale,
               'identifier_next_sample': ident.get('next_sample'), 'identifier_lost': coord.get('identifier_lost')}
    checks = {'the reliable readers refused both (future)': future['identifier'] == future['coordinator'] == 2,
              # an axis keeps only the newest state (the probe's reader sends the state through
              # DDS), so it may never see one of the two; had it taken one, every real state
              # after it would be stale
              'every axis refused what it saw of them, took none': all(
                  1 <= future[a] <= 2 and axes_stale[a] < 10 for a in AXES),
              'the identifier took the real states on (stale refusals < 10)': stale < 10,
              'the identifier was never lost': not coord.get('identifier_lost'), 'launcher exit 0': rc == 0}
    summary = (f"states 10^9 and {AHEAD} samples ahead at sample {now}: refused as future {future}; identifier stale "
               f"{stale}, lost {len(coord.get('identifier_lost') or [])}x")
    return _row('far_future_state', 'realtime', figures, checks, summary)


def case_nan_burst_at_rest(out: Path, domain: int, other: int) -> dict:
    """Real time, composed, axes at rest: 20 drive states of the run with NaN positions.
    Every consumer refuses what it receives of them (non_finite; the identifier and the
    coordinator read reliably and get all 20, an axis keeps only the newest state); no axis
    moves beyond its noise at rest."""
    from sensor_msgs.msg import JointState

    from pmlsm_msgs_py import topics
    from pmlsm_msgs_py.views import frame_id, ns_to_stamp

    def send(pub, now: int, run_id: str) -> None:
        for i in range(20):
            m = JointState()
            m.header.stamp = ns_to_stamp((now + 1 + i % 3) * 1_000_000)
            m.header.frame_id = frame_id('', run_id)
            m.name, m.position = list(AXES), [float('nan')] * 3
            m.velocity, m.effort = [0.0] * 3, [0.0] * 3
            pub.publish(m)

    now, rc = _inject_in_realtime(out, domain, AT_REST, 'nan_source', JointState, topics.DRIVE_STATE, 5, 300, send)
    trace = sim_trace(out)
    y = trace['true_position']
    before = y[300:now]
    centre = before.mean(axis=0)
    noise_um = np.abs(before - centre).max(axis=0) * 1e6
    after_um = np.abs(y[now:] - centre).max(axis=0) * 1e6
    refused = {n: _refused(out, n, 'non_finite') for n in ('identifier', 'coordinator', *AXES)}
    figures = {'burst_at_sample': now, 'refused_non_finite': refused,
               'noise_before_um': np.round(noise_um, 2).tolist(), 'max_dev_after_um': np.round(after_um, 2).tolist()}
    checks = {'the reliable readers refused all 20': refused['identifier'] == refused['coordinator'] == 20,
              'every axis refused what it received of them': all(1 <= refused[a] <= 20 for a in AXES),
              'no axis moved beyond its noise (+ 1 um)': bool((after_um <= noise_um + 1.0).all()),
              'launcher exit 0': rc == 0}
    summary = (f"20 NaN states at sample {now}: refused {refused}; |y - rest| after {np.round(after_um, 1).tolist()} um "
               f"against {np.round(noise_um, 1).tolist()} um before")
    return _row('nan_burst_at_rest', 'realtime', figures, checks, summary)


def case_second_run(out: Path, domain: int, other: int) -> dict:
    """Lockstep: a second ``pmlsm launch`` on the domain of a running graph is refused, naming
    the nodes it found, and the first run stays bit-identical to the engine; with --force
    both run, each refuses the other's messages and names its writers."""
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
    short = derive('paper-noload-vgacc', duration_s=2.0, reference=FAST_SQUARE, metrics=SHORT_SS)
    pair = [Graph(out / f'forced{i}', domain, write_scenario(out / f'forced{i}', short), mode='lockstep',
                  extra=('--force',)) for i in (1, 2)]
    try:
        rcs = [g.wait(180) for g in pair]
    finally:
        for g in pair:
            g.close()
    forced = []
    for i in (1, 2):
        run = out / f'forced{i}'
        rejected = load_json(run / 'metrics.json').get('rejected_detail') or {}
        foreign = sum(int((d or {}).get('foreign', 0)) for d in rejected.values())
        peak_mm = float(np.abs(sim_trace(run)['true_position']).max() * 1e3) if (run / 'sim_trace.npz').exists() else None
        forced.append({'foreign_refused': foreign, 'foreign_writers': len(_foreign_writer_events(run)),
                       'peak_abs_position_mm': peak_mm, 'holds': len(load_json(run / 'metrics.json').get('holds', []))})
    figures = {'second_exit': rc_second, 'refused_after_s': round(refused_s, 1), 'second_stderr': err.strip()[-300:],
               'first_exit': rc_first, 'first_bit_identical_to_engine': same, 'forced_exits': rcs, 'forced': forced}
    checks = {'the second run refused, naming the first': rc_second == 1 and 'in use by another run' in err
              and str(out / 'first') in err,
              'the first run undisturbed (bit-identical to the engine)': same and rc_first == 0,
              'with --force: each refused the other\'s messages': all(f['foreign_refused'] > 0 for f in forced),
              'with --force: each named the other\'s writers and held': all(
                  f['foreign_writers'] > 0 and f['holds'] > 0 for f in forced),
              'with --force: no axis left the reference': all(
                  f['peak_abs_position_mm'] is not None and f['peak_abs_position_mm'] < 31.0 for f in forced)}
    summary = (f"second launch refused after {refused_s:.1f} s (exit {rc_second}); first run bit-identical: {same}; "
               f"with --force both ran (exit {rcs}), refused {[f['foreign_refused'] for f in forced]} foreign "
               'messages, named each other\'s writers and held')
    return _row('second_run', 'lockstep', figures, checks, summary)


def case_foreign_publisher(out: Path, domain: int, other: int) -> dict:
    """Lockstep: a stray node writes setpoints (every axis to 0.2 m, no run id) mid-run. Every
    axis refuses them, the stray writer is named (ERROR foreign_writer) and every axis held;
    once it has gone the faults and the hold are reset and the run completes."""
    from trajectory_msgs.msg import JointTrajectory

    from pmlsm_msgs_py import topics
    from pmlsm_msgs_py.views import Setpoint
    data = derive('paper-noload-vgacc', duration_s=3.0, reference=FAST_SQUARE, metrics=SHORT_SS)
    sc = write_scenario(out, data)
    probe = Probe(domain)
    graph = Graph(out, domain, sc, mode='lockstep', monitors=1)
    stray = None
    resets: dict[str, tuple[bool, str]] = {}
    try:
        graph.wait_for_motion()
        probe.wait_until(lambda: probe.sample > 300, 60, 'sample 300')
        stray, pub = _injector(domain, 'stray_tool', JointTrajectory, topics.SETPOINT, 3)
        now = probe.sample
        for i in range(10):
            pub.publish(Setpoint((now + 1 + i) * 1_000_000, list(AXES), 0.2, 0.0, 0.0, np.zeros(3)).to_msg())
        probe.wait_until(lambda: probe.fault('axis1', 'axis1', code='foreign_writer') is not None, 20,
                         'the foreign writer reported')
        reported = probe.fault('axis1', 'axis1', code='foreign_writer')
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
    foreign = {a: _refused(out, a, 'foreign') for a in AXES}
    trace = sim_trace(out)
    peak_mm = float(np.abs(trace['true_position']).max() * 1e3)
    named = [e for e in _foreign_writer_events(out) if 'stray_tool' in e]
    figures = {'injected_at_sample': now, 'refused_foreign': foreign, 'first_report': getattr(reported, 'message', None),
               'named': named,
               'held_from_sample': hold.get('sample'), 'released_at_sample': hold.get('released_at_sample'),
               'resets': {k: v[1] for k, v in resets.items()}, 'peak_abs_position_mm': round(peak_mm, 3)}
    checks = {'every axis refused all 10 (foreign)': all(v == 10 for v in foreign.values()),
              'the stray writer named (ERROR foreign_writer, then by its node)': reported is not None and bool(named),
              'every axis held': 'foreign_writer' in ' '.join(hold.get('because', [])),
              'reset once it had gone, hold released': all(ok for ok, _ in resets.values())
              and hold.get('released_at_sample') is not None,
              'no axis left the reference': peak_mm < 31.0, 'launcher exit 0': rc == 0}
    summary = (f"stray setpoints at sample {now}: refused {foreign}; named ({named[0] if named else None}); "
               f"held from sample {hold.get('sample')}, released at {hold.get('released_at_sample')} after it left")
    return _row('foreign_publisher', 'lockstep', figures, checks, summary)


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
    return _row('startup_death', 'start-up', figures, checks, summary)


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
    figures = {'limit_mm': 31.0, 'peak_mm': peak * 1e3, 'peak_without_limits_mm': float(np.abs(free.trace.true_position).max()) * 1e3,
               'braking_samples': braking, 'bit_identical_to_engine': same}
    checks = {'inside the limits (to 1 um)': peak <= 0.031 + 1e-6, 'braked': all(b for b in braking.values()),
              'same as the engine': same, 'launcher exit 0': rc == 0}
    summary = (f"PID with limits +-31 mm: peak {peak * 1e3:.4f} mm (without limits "
               f"{figures['peak_without_limits_mm']:.1f} mm), braking samples {braking}, bit-identical to the engine: {same}")
    return _row('soft_limits', 'lockstep', figures, checks, summary)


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
                        f"{'named' if r['names_field'] else 'NOT named'} in {r['message'][r['message'].find('error:'):][:70]!r}"
                        for name, r in results.items())
    return _row('bad_parameters', 'start-up', results, checks, summary)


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
               'launcher_exit_s': round(elapsed, 2), 'nodes_stopped_s': round(launch.get('control_stop_s', math.nan), 2),
               'exit_codes': launch.get('exit_codes'), 'axes_time_to_rest_ms': stop.get('time_to_rest_s', math.nan) * 1e3,
               'speed_before_mps': stop.get('max_speed_before_mps'), 'speed_after_mps': stop.get('max_speed_after_mps')}
    checks = {'launcher exit 0': rc == 0, 'every node exit 0': all_zero(launch.get('exit_codes', {})),
              'within 5 s': elapsed < 5.0, 'every axis at rest': bool(stop.get('all_at_rest'))}
    summary = (f"{name} at {figures['speed_at_signal_mps']:.2f} m/s: every node exited 0 in {elapsed:.2f} s; axes "
               f"brought to rest in {figures['axes_time_to_rest_ms']:.0f} ms "
               f"({stop.get('max_speed_before_mps', math.nan):.2f} -> {stop.get('max_speed_after_mps', math.nan):.4f} m/s)")
    return _row(f'stop_{name.lower()}', f'{mode}{" composed" if composed else ""}', figures, checks, summary)


def case_sigterm(out: Path, domain: int, other: int) -> dict:
    """SIGTERM to the launcher of a lockstep graph (one process per node) while the axes move."""
    return _stop_case(out, domain, signal.SIGTERM, 'lockstep', composed=False)


def case_sigint(out: Path, domain: int, other: int) -> dict:
    """SIGINT (Ctrl-C) to the launcher of a real-time graph while the axes move."""
    return _stop_case(out, domain, signal.SIGINT, 'realtime', composed=True)


CASES: dict[str, Case] = {c.name: c for c in (
    Case('watchdog', 'realtime', case_watchdog.__doc__.split('\n')[0], case_watchdog),
    Case('lockstep_timeout', 'lockstep', case_lockstep_timeout.__doc__.split('\n')[0], case_lockstep_timeout),
    Case('following_error', 'lockstep', case_following_error.__doc__.split('\n')[0], case_following_error),
    Case('coordinator_stalled', 'realtime', case_coordinator_stalled.__doc__.split('\n')[0], case_coordinator_stalled),
    Case('coordinator_killed', 'lockstep', case_coordinator_killed.__doc__.split('\n')[0], case_coordinator_killed),
    Case('identifier_lost', 'lockstep', case_identifier_lost.__doc__.split('\n')[0], case_identifier_lost),
    Case('bad_messages_isolation', 'lockstep', case_bad_messages.__doc__.split('\n')[0], case_bad_messages),
    Case('spoofed_setpoint', 'realtime', case_spoofed_setpoint.__doc__.split('\n')[0], case_spoofed_setpoint),
    Case('far_future_state', 'realtime', case_far_future_state.__doc__.split('\n')[0], case_far_future_state),
    Case('nan_burst_at_rest', 'realtime', case_nan_burst_at_rest.__doc__.split('\n')[0], case_nan_burst_at_rest),
    Case('second_run', 'lockstep', case_second_run.__doc__.split('\n')[0], case_second_run),
    Case('foreign_publisher', 'lockstep', case_foreign_publisher.__doc__.split('\n')[0], case_foreign_publisher),
    Case('startup_death', 'start-up', case_startup_death.__doc__.split('\n')[0], case_startup_death),
    Case('soft_limits', 'lockstep', case_soft_limits.__doc__.split('\n')[0], case_soft_limits),
    Case('bad_parameters', 'start-up', case_bad_parameters.__doc__.split('\n')[0], case_bad_parameters),
    Case('stop_sigterm', 'lockstep', case_sigterm.__doc__.split('\n')[0], case_sigterm),
    Case('stop_sigint', 'realtime', case_sigint.__doc__.split('\n')[0], case_sigint),
)}


def run_case(name: str, out: Path, domain: int, other: int) -> dict:
    """Run one case in ``out`` on ``domain`` (and ``other``, a second free domain); never
    leaves a process behind."""
    try:
        return CASES[name].run(out, domain, other)
    except Exception as exc:           # a case that cannot even finish is a failed row, not a crash
        return _row(name, CASES[name].mode, {'error': repr(exc)}, {'ran to the end': False}, f'ERROR: {exc!r}')
    finally:
        reap(out)


def run_cases(names: list[str], out: Path, domain_base: int | None = None, progress: bool = False) -> list[dict]:
    """Run the named cases one after the other, each on its own two domains (1-99, claimed
    machine-wide while the case runs; ``domain_base``: where to start looking)."""
    for name in names:
        if name not in CASES:
            raise ValueError(f'case {name!r}: unknown; cases: {", ".join(CASES)}')
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('ROS_LOG_DIR', str(out / 'ros_log'))
    os.environ.setdefault('ROS_HOME', str(out / 'ros_home'))
    rows = []
    for i, name in enumerate(names):
        start = time.monotonic()
        # Two domains per case, held machine-wide while it runs (pmlsm_msgs_py.domains).
        first = None if domain_base is None else 1 + (domain_base - 1 + 2 * i) % 99
        with claim_domain(1, 99, first) as main, claim_domain(1, 99, first) as second:
            domain, other = main.domain_id, second.domain_id
            if progress:
                print(f'{name} (domain {domain}) ...', file=sys.stderr, flush=True)
            row = run_case(name, out / name, domain, other)
        row['seconds'] = round(time.monotonic() - start, 1)
        if progress:
            print(f'  {"ok" if row["passed"] else "FAILED"} in {row["seconds"]} s: {row["summary"]}', file=sys.stderr,
                  flush=True)
        rows.append(row)
    return rows


def table(rows: list[dict]) -> str:
    """Markdown table of the cases: what was done, the figures, the result."""
    lines = ['| case | mode | figures | result |', '|---|---|---|---|']
    for r in rows:
        failed = [k for k, ok in r['checks'].items() if not ok]
        result = 'pass' if r['passed'] else 'FAIL: ' + '; '.join(failed)
        cell = r['summary'].replace('|', '\\|')
        lines.append(f"| {r['case']} | {r['mode']} | {cell} | {result} |")
    lines.append('')
    lines.append('Not safety-rated: the bench\'s software reactions to faults, for a simulator.')
    return '\n'.join(lines)
