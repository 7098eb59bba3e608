"""The fault suite's harness: a graph under test, a probe node, scenarios and readings.

Shared by the cases and by tests/integration/test_faults.py.
"""
from __future__ import annotations

import json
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
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from pmlsm_msgs_py.contract import topics
from pmlsm_msgs_py.contract.views import ContractError, DriveState, FaultReport
from pmlsm_msgs_py.runtime.writer_services import join_with_run_key
from pmlsm_sim.bench.results import EXIT_STATUS
from pmlsm_sim.bench.scenario import load_scenario, scenario_from_dict
from pmlsm_sim.commands.procs import node_pid, reap, wait_for_log, wait_for_motion
from pmlsm_sim.bench.errors import LaunchError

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


class Process:
    """A program in a session (process group) of its own, its output in ``NAME.out`` and
    ``NAME.err`` in ``out``; :meth:`close` kills the whole group. Used by :class:`Graph` and
    by the tests that run other programs (the recorder, ``pmlsm topic``)."""

    def __init__(self, args: list[str], env: dict, out: Path, name: str, cwd: Path | None = None) -> None:
        out.mkdir(parents=True, exist_ok=True)
        self.stdout_path, self.stderr_path = out / f'{name}.out', out / f'{name}.err'
        self._stdout = open(self.stdout_path, 'wb')
        self._stderr = open(self.stderr_path, 'wb')
        self.popen = subprocess.Popen(args, stdout=self._stdout, stderr=self._stderr, stdin=subprocess.DEVNULL,
                                      env=env, cwd=cwd, start_new_session=True)
        self.started = time.monotonic()

    def signal(self, sig: int) -> None:
        """Send ``sig`` to the whole process group."""
        os.killpg(self.popen.pid, sig)

    def wait(self, timeout: float) -> int:
        """The exit status; RuntimeError if it has not exited within ``timeout`` s."""
        try:
            return self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise LaunchError(f'{self.popen.args[0]} did not exit within {timeout:.0f} s') from None

    @property
    def stdout(self) -> str:
        self._stdout.flush()
        return self.stdout_path.read_text(errors='replace')

    @property
    def stderr(self) -> str:
        self._stderr.flush()
        return self.stderr_path.read_text(errors='replace')

    def close(self) -> None:
        """Kill the group if it still runs; close the output files."""
        if self.popen.poll() is None:
            try:
                os.killpg(self.popen.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.popen.wait(timeout=10)
        self._stdout.close()
        self._stderr.close()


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
        if mode == 'realtime' and composed:
            # Not pinned: the probes and injectors of these cases read and write the graph's
            # topics through DDS from other processes, and the graph's middleware threads
            # confined to the other CPU beside them fell behind (a probe 300 samples late).
            cmd += ['--cpus', 'all']
        if monitors:
            cmd += ['--monitors', str(monitors)]
        if composed:
            cmd.append('--composed')
        if separate:
            cmd += ['--separate', *separate]
        cmd += list(extra)
        env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_LOG_DIR=str(out / 'ros_log'),
                   ROS_HOME=str(out / 'ros_home'))
        self.process = Process(cmd, env, out, 'launcher')
        self.popen = self.process.popen
        self.started = self.process.started

    def wait_for_motion(self, timeout: float = 60.0) -> None:
        try:
            wait_for_motion(self.out, timeout, alive=lambda: self.popen.poll() is None)
        except RuntimeError as exc:
            if self.popen.poll() is not None:
                raise LaunchError(f'the launcher exited with {self.popen.returncode}: {self.stderr()}') from None
            raise exc

    def wait_for_log(self, text: str, timeout: float = 60.0) -> None:
        """Wait until a node of the run logs ``text`` (RuntimeError if the launcher exits or
        ``timeout`` s pass first)."""
        wait_for_log(self.out, text, timeout, alive=lambda: self.popen.poll() is None)

    def pid(self, node: str, timeout: float = 10.0) -> int:
        return node_pid(self.out, node, timeout)

    def kill(self, node: str, sig: int) -> None:
        os.kill(self.pid(node), sig)

    def signal_launcher(self, sig: int) -> None:
        self.process.signal(sig)

    def wait(self, timeout: float) -> int:
        return self.process.wait(timeout)

    def stderr(self) -> str:
        return self.process.stderr

    def close(self) -> None:
        self.process.close()
        reap(self.out)

class SpunNode:
    """A node in an rclpy Context of its own on ``domain_id``, spun in a thread: the base of
    the suite's probe and of the tests' publishers. Subclasses create their endpoints on
    ``self.node`` and then call :meth:`start`."""

    def __init__(self, domain_id: int, name: str, **node_kwargs: object) -> None:
        self.domain_id = domain_id
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id, args=['--ros-args', '--disable-rosout-logs'])
        self.node = rclpy.create_node(name, context=self.context, **node_kwargs)
        self._running = False

    def start(self) -> None:
        """Spin the node in a daemon thread until :meth:`close`."""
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

    def close(self) -> None:
        if self._running:
            self._running = False
            self.thread.join(timeout=5)
            self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


class Probe(SpunNode):
    """A small node on the graph's domain, spun in a thread: the newest drive state, every
    fault report, one-shot triggers on the drive state, message injection and Trigger
    service calls."""

    def __init__(self, domain_id: int, name: str = 'fault_probe', watch: bool = True,
                 commands_of: tuple[str, ...] = (), on_time_samples: int = 20) -> None:

        super().__init__(domain_id, name)
        self.sample = -1
        self.sample_sent_ns = 0          # when the newest state was published (its writer's clock, ns)
        self.position = np.zeros(len(AXES))
        self.velocity = np.zeros(len(AXES))
        self.reports: list[tuple[float, object]] = []
        self._triggers: list[list] = []
        self._lock = threading.Lock()
        if watch:     # every state (reliable): a trigger must not miss the 40 ms of a move
            self.node.create_subscription(JointState, topics.DRIVE_STATE, self._on_state, topics.CONTROL_QOS)
            self.node.create_subscription(DiagnosticArray, topics.FAULTS, self._on_faults, topics.FAULTS_QOS)
        self.commands = {axis: 0 for axis in commands_of}      # current commands seen per axis
        self.command_sample = {axis: -1 for axis in commands_of}    # the newest command's sample
        # A command at most this many samples behind the newest state taken is on time (the
        # probe takes both late on a loaded machine, about alike).
        self.on_time_samples = int(on_time_samples)
        self._on_time_from: dict[str, int | None] = {axis: None for axis in commands_of}
        for axis in commands_of:     # to see an axis process alive (it answers even while its drive is faulted)
            self.node.create_subscription(Vector3Stamped, topics.current_command_topic(axis),
                                          lambda msg, axis=axis: self._on_command(axis, msg), topics.REALTIME_QOS)
        self.start()

    def _on_state(self, msg, info) -> None:
        try:                                   # our own injected garbage comes back to us too
            state = DriveState.from_msg(msg)
        except ContractError:
            return
        k = state.stamp_ns // 1_000_000
        if list(state.names) != list(AXES) or k <= self.sample or (self.sample >= 0 and k > self.sample + MAX_JUMP):
            return                             # not newer, or an injected far-future state
        with self._lock:
            self.sample = k
            self.sample_sent_ns = int(info.get('source_timestamp') or time.time_ns())
            self.position = state.position_m
            self.velocity = state.velocity_mps
            for axis, answered in self.command_sample.items():
                if answered < k - self.on_time_samples:
                    self._on_time_from[axis] = None
                elif self._on_time_from[axis] is None:
                    self._on_time_from[axis] = k
            fire = [t for t in self._triggers if not t[2] and t[0](self)]
            for t in fire:
                t[2] = True
        for predicate, action, _, box in fire:
            box.append((time.monotonic(), self.sample, self.velocity.copy()))
            action()

    def graph_sample(self, period_ns: int = 1_000_000) -> int:
        """Real time: the sample the graph is at now, by the drives' wall clock. The newest
        state the probe took was published (its DDS source timestamp, the host's clock) that
        many periods ago: on a loaded machine the probe takes states hundreds of samples late,
        and a stamp meant as "300 ahead" of what it last took was then behind the graph.
        The source timestamp is the publishing host's clock: the probe and the graph share a
        host here (localhost only).

        :raises RuntimeError: no state taken yet."""
        with self._lock:
            sample, sent = self.sample, self.sample_sent_ns
        if sample < 0:
            raise LaunchError('the probe has taken no drive state yet: the graph\'s sample is not known')
        return sample + max(0, time.time_ns() - sent) // period_ns

    def _on_command(self, axis: str, msg) -> None:
        stamp = msg.header.stamp
        with self._lock:
            self.commands[axis] += 1
            self.command_sample[axis] = max(self.command_sample[axis],
                                            (stamp.sec * 1_000_000_000 + stamp.nanosec) // 1_000_000)

    def answering_on_time(self, axis: str, samples: int) -> bool:
        """Real time: every drive state of the last ``samples`` samples found a command of
        ``axis`` at most ``on_time_samples`` behind it (an axis process answering steadily,
        not only alive: one resumed from SIGSTOP answers a burst and can stall again)."""
        with self._lock:
            since = self._on_time_from[axis]
            return since is not None and self.sample - since >= samples

    def _on_faults(self, msg) -> None:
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
        raise LaunchError(f'timed out after {timeout:.0f} s waiting for {what}')

    def call(self, service: str, timeout: float = 5.0, join: bool = True) -> tuple[bool, str]:
        """Call a std_srvs/Trigger service; (success, message). The probe first joins the run
        with the key its launcher left, as ``pmlsm reset`` does (the resets answer only the
        run's processes), unless ``join`` is False (an outsider's call)."""
        if join:
            join_with_run_key(self.node, self.domain_id)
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


def load_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def time_to_rest(trace: dict, axis: int, start: int, rest_mps: float = 2e-3,
                 hold: int = 20) -> tuple[int | None, float]:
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


def exit_says_status(out: Path, rc: int | None) -> bool:
    """Whether ``pmlsm launch`` exited with the status its ``metrics.json`` gives the run
    (:data:`..results.EXIT_STATUS`: ok 0, degraded 3, held 4; a failed run 1): a case that
    makes a run hold or degrade checks that the launcher does not call it a success."""
    status = load_json(out / 'metrics.json').get('status')
    return rc is not None and rc == EXIT_STATUS.get(status, 1)


@dataclass
class Case:
    name: str
    mode: str
    description: str
    run: Callable[[Path, int, int], dict]     # (run directory, domain, second domain) -> row


def case_row(name: str, mode: str, figures: dict, checks: dict, summary: str) -> dict:
    return {'case': name, 'mode': mode, 'figures': figures, 'checks': checks, 'passed': all(checks.values()),
            'summary': summary}


# -- the cases ----------------------------------------------------------------------------

def run_id_of(out: Path) -> str:
    """The run id the launcher handed the nodes of the run in ``out`` (its params.yaml)."""
    params = yaml.safe_load((out / 'params.yaml').read_text())
    return params['sim']['ros__parameters']['run_id']


def foreign_writer_events_of(out: Path) -> list[str]:
    """Every foreign writer a node of the run in ``out`` named (its summary's foreign_writers)."""
    named = []
    for path in sorted(out.glob('*_summary.json')):
        for event in load_json(path).get('foreign_writers', []):
            named.append(f"{path.name.split('_summary')[0]}: {event['topic']}: {', '.join(event['endpoints'])}")
    return named


def refused_count(out: Path, node: str, kind: str) -> int:
    """How many messages ``node`` of the run in ``out`` refused as ``kind``."""
    summary = load_json(out / f'{node}_summary.json')
    detail = summary.get('rejected_detail') or {}
    return int(detail.get(kind, 0))


def matched_readers(node, pub, readers: tuple[str, ...]) -> bool:
    """Whether ``pub`` (a publisher of ``node``) has matched a reader of each of the nodes
    ``readers`` (by name) and every other reader discovered on its topic. A count alone is
    ambiguous: the probes read some of the graph's topics too."""
    infos = node.get_subscriptions_info_by_topic(pub.topic_name)
    return set(readers) <= {i.node_name for i in infos} and pub.get_subscription_count() >= len(infos)


def make_injector(domain: int, name: str, msg_type: type, topic: str, readers: tuple[str, ...]):
    """A probe on ``domain`` with one reliable writer on ``topic``, matched to the readers of
    the nodes ``readers`` (:func:`matched_readers`). A count was not enough: the case's own
    probe reads the drive state too, so "5 readers" could be reached with one axis not
    matched yet, and that axis then never got the injected messages (nan_burst_at_rest,
    2026-12-21)."""
    probe = Probe(domain, name, watch=False)
    try:
        pub = probe.node.create_publisher(msg_type, topic, topics.CONTROL_QOS)
        probe.wait_until(lambda: matched_readers(probe.node, pub, readers), 30,
                         f'{topic} matched the readers of {", ".join(readers)}')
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
#: pmlsm launch's option for a composed graph that takes its topics from other processes too.
TRUST = '--trust-outside-writers'
#: A drive state further ahead than this of the newest the probe took is not the graph's
#: (no case runs 1000 s; far_future_state injects one 10^9 samples ahead): the probe ignores it.
MAX_JUMP = 1_000_000
AHEAD = 300        # samples ahead of the graph (Probe.graph_sample) that no message of the run can be


def inject_in_realtime(out: Path, domain: int, reference: dict, name: str, msg_type: type, topic: str,
                        readers: tuple[str, ...], after: int,
                        send: Callable[[object, Callable[[], int], str], None]) -> tuple[int, int]:
    """A composed real-time run (paced, 8 s) into which a writer ``name`` on ``topic``
    (matched to the nodes ``readers``) sends, ``after`` samples once it has matched, what
    ``send(publisher, now, run_id)`` publishes, ``now()`` being the graph's sample at the
    time of asking (:meth:`Probe.graph_sample`); (the sample it started at, the launcher's
    exit status). The writer is made once motion has started and matching it to every reader
    took up to 3.9 s (a quiet fresh clone, 2026-12-24: with a 4 s run the case then waited
    for a sample past the run's end), hence 8 s."""
    sc = write_scenario(out, derive('paper-noload-vgacc', duration_s=8.0, reference=reference, metrics=SHORT_SS))
    probe = Probe(domain)
    # The nodes' own checks are what these cases test: the graph takes the injector's
    # messages (by default a composed graph refuses every message of its own topics that
    # comes from another process before any node sees it; case_outside_hijack tests that).
    graph = Graph(out, domain, sc, mode='realtime', paced=True, extra=(TRUST,))
    injector = None
    try:
        graph.wait_for_motion()
        injector, pub = make_injector(domain, name, msg_type, topic, readers)
        _a_while_after(probe, after)
        # The graph's clock, read once and then run on by the wall clock: the probe reads the
        # drive state too, so what is injected would otherwise move the probe's own view.
        now, start = probe.graph_sample(), time.monotonic_ns()
        send(pub, lambda: now + (time.monotonic_ns() - start) // 1_000_000, run_id_of(out))
        return now, graph.wait(120)
    finally:
        if injector is not None:
            injector.close()
        probe.close()
        graph.close()
