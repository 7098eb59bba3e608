"""``pmlsm launch``: run a scenario through the ROS 2 graph, one OS process per node.

The launcher writes the scenario and a ROS parameter file into the run directory, starts
every node as its own process (``ros2 run <pkg> <exe>`` where a ``ros2`` command exists,
the installed executable otherwise), each in its own process group because ``ros2 run``
forwards no signals, on its own ROS_DOMAIN_ID with discovery limited to localhost and logs
under the run directory. The sim node holds all motion until every node is matched. When
the sim and the coordinator have finished their samples the launcher stops the other nodes
(SIGINT, then SIGTERM, then SIGKILL, each after a bounded wait), merges the nodes' traces
and writes the same ``metrics.json`` and plots as ``pmlsm run``, plus each node's log.

A sim or axis node that dies stops the graph; the launcher then exits with status 1 and
names it. The coordinator and the identifier may die without stopping it: the axes go on
uncoupled, the coordinator on the last good estimates; the run is completed, its metrics
written, and the launcher then exits with status 1 naming the node that died.
A node that cannot start (a bad parameter file: out-of-range, wrong type or unknown field)
stops the launch with its error line, which names the field. Ctrl-C (SIGINT) or SIGTERM
stops the whole graph cleanly: every node gets SIGINT (and SIGCONT, in case it was
stopped), the sim brings every axis to rest, and the launcher exits 0 if every node exited
0 (``launch.json`` holds each node's exit status and the stop time).

Faults (not safety-rated) are reported, not fatal: the run goes on with the faulted axes
stopped and the others held, and ``metrics.json`` lists them (``faults``, ``rejected`` per
node). If the coordinator cannot finish (stopped or lost samples), the metrics are computed
from the sim's trace and the scenario's reference (``coordinator_trace: false``).

The scenario's translation into the nodes' parameters is :mod:`.params`; merging the nodes'
outputs into the run's result is :mod:`.results`; this module starts, supervises and stops
the processes.
"""
from __future__ import annotations

import ctypes
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from pmlsm_msgs_py.core import dds_profiles
from pmlsm_msgs_py.core.graph_params import KEY_ENV, MANAGED_ENV, new_run_key
from pmlsm_msgs_py.runtime.domains import DomainBusy, RunLock, claim_domain, remove_run_key, write_run_key
from pmlsm_msgs_py.runtime.scheduling import RealtimeRequest
from pmlsm_sim.bench import results
from pmlsm_sim.bench.engine import RunResult
from pmlsm_sim.bench.errors import LaunchError
from pmlsm_sim.canopen.params import checked_drives
from pmlsm_sim.bench.params import (check_merged_parameters, dump_yaml, merge_parameters, node_parameters,
                                    read_parameter_file, recorded_topics)
from pmlsm_sim.bench.scenario import Scenario, load_scenario

__all__ = ['LaunchError', 'Launcher', 'launch', 'node_command', 'ros_environment']

MODES = ('lockstep', 'realtime')
DEGRADABLE = ('coordinator', 'identifier', 'viewer')   # the graph goes on without these (uncoupled, last estimates)


#: The sim writes this file into the run directory when motion starts (the graph matched).
MOTION_STARTED = 'motion_started'
#: Files a run writes into its directory (besides <node>_summary.json, the plots, bag/, logs/).
RUN_OUTPUTS = ('metrics.json', 'tracking.png', 'drive.png', 'sim_trace.npz', 'coordinator_trace.npz', 'launch.json',
               'params.yaml', 'scenario.yaml', MOTION_STARTED)
DOMAIN_PROBE_S = 1.0        # discovery time of the domain check before a launch, s


@dataclass
class NodeProcess:
    name: str
    package: str
    executable: str
    popen: subprocess.Popen | None = None
    log_path: Path | None = None
    env: dict[str, str] = field(default_factory=dict)     # what this process's environment adds


#: The process that starts the graph: configure every node, activate every node but the sim,
#: then the sim (:mod:`pmlsm_msgs_py.runtime.lifecycle`); it exits 0 once the sim is active.
LIFECYCLE = 'lifecycle'
#: What the graph's node processes get in their environment: their nodes wait, unconfigured,
#: for the lifecycle process's transitions.
MANAGED = {MANAGED_ENV: 'managed'}


def ros_environment(out: Path, domain_id: int) -> dict[str, str]:
    """Environment of every node: own domain, localhost-only discovery, logs in the run dir,
    the graph's Fast DDS profile (loopback UDP, no shared memory)."""
    env = dict(os.environ)
    env.pop(KEY_ENV, None)           # a run's key reaches only the processes it is given to
    prefix = sys.prefix
    env.update({'ROS_DOMAIN_ID': str(domain_id), 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
                'ROS_LOG_DIR': str(out / 'ros_log'), 'ROS_HOME': str(out / 'ros_home'), 'PYTHONUNBUFFERED': '1'})
    paths = [p for p in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    if prefix not in paths:
        env['AMENT_PREFIX_PATH'] = os.pathsep.join([prefix, *paths])
    return dds_profiles.with_profile(env, keep=False)   # loopback UDP only (pmlsm_msgs_py.core.dds_profiles)


def node_command(package: str, executable: str, extra: list[str]) -> list[str]:
    """``ros2 run`` if there is a ros2 command, else the installed executable."""
    if shutil.which('ros2'):
        return ['ros2', 'run', package, executable, *extra]
    for candidate in (Path(sys.prefix) / 'lib' / package / executable, Path(sys.prefix) / 'bin' / executable):
        if candidate.exists():
            return [str(candidate), *extra]
    raise LaunchError(f'{package}/{executable}: executable not found (is the package installed?)')


def _die_with_parent() -> None:
    """In the child before exec: get SIGTERM if the launcher dies, so no node is orphaned."""
    try:
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(1, signal.SIGTERM)   # PR_SET_PDEATHSIG
    except OSError:
        pass


class _Terminated(KeyboardInterrupt):
    """SIGTERM to the launcher: stop the graph exactly as for Ctrl-C."""


def _on_sigterm(signum: int, frame: object) -> None:
    raise _Terminated()


class Launcher:
    """Starts, supervises and stops the graph of one scenario (see the module docstring).

    Args:
        scenario: what to run.
        out: run directory.
        mode: ``lockstep`` or ``realtime``.
        composed: run the nodes in one process (``separate`` ones excepted).
        domain_id: ROS_DOMAIN_ID of the graph (default: a free one, claimed machine-wide).
        record: also record every topic.
        stop_timeout_s: how long each node has to exit after SIGINT, s.
        params_override: a ROS parameter file merged over the generated one.
        separate: with ``composed``, nodes (sim, identifier, coordinator or an axis name) that
            run as processes of their own (so that one of them can be stopped or killed).
        coordinator_grace_s: once the sim has finished, how long the coordinator may take to
            finish before it is stopped and the metrics are computed without it, s.
        monitors: drive-state subscribers outside the graph the sim waits for before motion.
        intra_process: with ``composed``, hand the control topics from node to node in-process
            (False: through DDS, as between processes; for comparison).
        force: start even on a domain where other ROS nodes of a graph run
            (:meth:`check_domain`). The nodes then bring themselves up, without the lifecycle
            process: the lifecycle services of two graphs' nodes of the same names answer
            for each other (a second graph's manager would configure the first's nodes).
        trust_outside_writers: take the graph's topics from writers outside the run too (the
            fault suite's message cases inject so, to test the nodes' own checks). By default
            they are refused per message: in the composed process every writer of its topics is
            its own (:meth:`pmlsm_msgs_py.runtime.intra.IntraProcessBus.close_to_outside_writers`), and
            every node process is given the run's key (:data:`pmlsm_msgs_py.core.graph_params.KEY_ENV`),
            under which the run's writers announce themselves (:mod:`pmlsm_msgs_py.runtime.writers`);
            with this flag no key is given.
        view: stream the graph live to Foxglove (:mod:`pmlsm_sim.view`): ``host``, ``port``,
            ``rate_hz``. Composed with in-process delivery, from inside the graph's process
            (the tap); otherwise a ``viewer`` process of its own, which the graph does without
            if it dies.
    """

    def __init__(self, scenario: Scenario, out: Path, mode: str = 'lockstep', composed: bool = False,
                 domain_id: int | None = None, record: bool = False, stop_timeout_s: float = 5.0,
                 params_override: Path | None = None, separate: list[str] | None = None,
                 coordinator_grace_s: float = 10.0, monitors: int = 0, intra_process: bool = True,
                 force: bool = False, view: dict | None = None, realtime: RealtimeRequest | None = None,
                 trust_outside_writers: bool = False, drives: dict | None = None) -> None:
        if mode not in MODES:
            raise LaunchError(f'mode = {mode!r}; allowed: {", ".join(MODES)}')
        self.scenario, self.out, self.mode, self.composed = scenario, out, mode, composed
        # Real time: the composed process's control thread asks for this (default: SCHED_FIFO
        # 50, the last CPU); one process per node asks only when given one (six node processes
        # at SCHED_FIFO on 2 cores starved their middleware threads: 3.8 mm steady-state error).
        self.realtime, self.realtime_asked = realtime or RealtimeRequest(), realtime is not None
        # A bad parameter file stops the launch before any node (or domain) is taken.
        known = ['sim', 'identifier', 'coordinator', *scenario.axis_names]
        self._params_extra = read_parameter_file(Path(params_override), known) if params_override is not None else None
        # Without an explicit domain the launcher claims a free one machine-wide for its life.
        self._domain_claim = claim_domain(1, 99) if domain_id is None else None
        self.domain_id = self._domain_claim.domain_id if self._domain_claim else domain_id
        self.record = record
        # Composed, the graph records itself in-process (pmlsm_msgs_py.recording.tap): no topic leaves
        # the in-process path for a recorder. Nodes in processes of their own publish through
        # DDS anyway; then the recorder is a process of its own, an outside reader.
        self.record_in_process = record and composed and intra_process and not separate
        self.view = view
        self.view_in_process = view is not None and composed and intra_process and not separate
        self.stop_timeout_s = stop_timeout_s
        self.params_override = params_override
        self.separate = list(separate or [])
        known = ['sim', 'identifier', 'coordinator', *scenario.axis_names]
        for name in self.separate:
            if name not in known:
                raise LaunchError(f'--separate {name}: no such node; nodes: {", ".join(known)}')
        if self.separate and not composed:
            raise LaunchError('--separate needs --composed (without it every node is separate already)')
        self.coordinator_grace_s = coordinator_grace_s
        self.monitors = monitors
        self.intra_process = intra_process
        self.trust_outside_writers = trust_outside_writers
        # The drive side: None, the sim node; else the CANopen bridge's parameters, in the sim's place.
        self.drives = checked_drives(drives, len(scenario.axis_names), LaunchError) if drives else None
        self.force = force
        self._run_lock: RunLock | None = None
        self._run_key: str | None = None      # the key left for this user's tools (write_run_key)
        # Every message of this run carries it; the letter first keeps it a string for any
        # YAML reader (hex digits alone, as 0e5123..., read as a number).
        self.run_id = 'r' + uuid.uuid4().hex[:12]
        self.nodes: list[NodeProcess] = []
        self.stop_record: dict = {}
        self.died: dict[str, int] = {}          # non-essential nodes that died during the run

    def check_domain(self) -> None:
        """Refuse a domain on which another graph runs: one whose launcher holds its run lock
        (:class:`~pmlsm_msgs_py.runtime.domains.RunLock`, certain), or on which ROS nodes of a graph are
        discovered within ``DOMAIN_PROBE_S`` (writers of the bench's topics, or nodes named like
        the graph's; best effort: a loaded machine can take longer to discover them, and the
        nodes' writer check catches those at run time). Tools that only look do not count.
        Skipped with ``force``."""
        if self.force:
            return
        try:
            self._run_lock = RunLock(self.domain_id, f'pmlsm launch {self.scenario.name} --out {self.out}')
        except DomainBusy as exc:
            raise LaunchError(f'{exc}; choose another --domain-id, or --force to run beside it') from None
        # deferred: rclpy: the launcher process loads it only to look at the domain
        from pmlsm_msgs_py.runtime.domain_probe import clashes, run_probe
        env = ros_environment(self.out, self.domain_id)
        env['ROS_LOG_DIR'] = tempfile.gettempdir()      # the run directory is not cleared yet
        try:
            found = run_probe(env, wait_s=DOMAIN_PROBE_S)
        except (RuntimeError, subprocess.TimeoutExpired) as exc:
            raise LaunchError(f'ROS_DOMAIN_ID={self.domain_id}: could not look for other nodes: {exc}') from None
        busy = clashes(found, self.scenario.axis_names)
        if busy:
            raise LaunchError(f'ROS_DOMAIN_ID={self.domain_id} is in use by {len(busy)} node(s): {"; ".join(busy[:6])}'
                              f'{" ..." if len(busy) > 6 else ""}; choose another --domain-id, or --force to run '
                              "beside them (each run then refuses the other's messages and reports its writers "
                              'as foreign_writer faults)')

    def clear_outputs(self) -> None:
        """Remove everything a run writes into its directory (the previous run's traces,
        summaries, metrics, plots, bag and logs), so that it holds this run alone."""
        out = self.out
        for name in RUN_OUTPUTS:
            (out / name).unlink(missing_ok=True)
        for path in out.glob('*_summary.json'):
            path.unlink(missing_ok=True)
        for directory in ('bag', 'logs'):
            shutil.rmtree(out / directory, ignore_errors=True)

    def release_domain(self) -> None:
        """Give up the domain: its claim, its run lock and the key left for its tools (a run's
        end does it)."""
        if self._run_key is not None:
            remove_run_key(self.domain_id, self._run_key)
            self._run_key = None
        if self._domain_claim is not None:
            self._domain_claim.release()
        if self._run_lock is not None:
            self._run_lock.release()

    def begin(self) -> Path:
        """What every start of the graph does first (``pmlsm launch``, and ``ros2 launch
        pmlsm_sim bench.launch.py``): refuse a busy domain (:meth:`check_domain`: the run
        lock, held until this launcher stops or its process ends, and the look for other
        nodes), before anything of a previous run is cleared; then write the run's scenario
        and parameters (:meth:`prepare`). Returns the parameter file."""
        self.check_domain()
        return self.prepare()

    def prepare(self) -> Path:
        out = self.out
        out.mkdir(parents=True, exist_ok=True)
        self.clear_outputs()
        (out / 'logs').mkdir(parents=True, exist_ok=True)
        scenario_file = out / 'scenario.yaml'
        scenario_file.write_text(dump_yaml(self.scenario.source))
        outside_recorder = self.record and not self.record_in_process
        params = node_parameters(self.scenario, out, self.mode, outside_recorder, self.monitors,
                                 self.run_id)
        if self.drives:
            params['sim']['ros__parameters'].update(self.drives)
        if self._params_extra is not None:
            params = merge_parameters(params, self._params_extra, f'parameter file {self.params_override}')
            check_merged_parameters(params, f'parameter file {self.params_override}', self.scenario)
        params_file = out / 'params.yaml'
        params_file.write_text(dump_yaml(params))
        return params_file

    def processes(self, params_file: Path) -> list[tuple[NodeProcess, list[str]]]:
        """Every process of the graph and its arguments (what :meth:`start` runs, and what the
        ROS 2 launch file ``bench.launch.py`` starts)."""
        axes = self.scenario.axis_names
        if self.composed:
            specs = [NodeProcess('composed', 'pmlsm_sim', 'composed')]
            specs += [self._spec(name) for name in self.separate]
        else:
            specs = [self._spec(name) for name in ('sim', *axes, 'identifier', 'coordinator')]
        if self.record and not self.record_in_process:
            specs.append(NodeProcess('recorder', 'pmlsm_msgs_py', 'recorder'))
        view = self.view
        if view is not None and not self.view_in_process:
            specs.append(NodeProcess('viewer', 'pmlsm_sim', 'viewer'))
        # The run's writers announce themselves under its key (trust_outside_writers: none);
        # the key is left for this user's tools too (pmlsm reset: the judged resets answer them).
        key = {} if self.trust_outside_writers else {KEY_ENV: new_run_key()}
        if key and self._run_lock is not None:     # only a run that holds its domain (not --force)
            write_run_key(self.domain_id, key[KEY_ENV])
            self._run_key = key[KEY_ENV]
        for spec in specs:
            if spec.name not in ('recorder', 'viewer'):
                spec.env = {**(MANAGED if not self.force else {}), **key}   # force: the class docstring
        if not self.force:
            # The manager is one of the run's processes: its change_state requests are judged
            # by caller like the resets (pmlsm_msgs_py.runtime.lifecycle.GraphNode).
            specs.append(NodeProcess(LIFECYCLE, 'pmlsm_msgs_py', 'pmlsm-lifecycle', env=dict(key)))
        out = []
        for spec in specs:
            if spec.name == LIFECYCLE:
                extra = ['up', 'sim', *axes, 'identifier', 'coordinator', '--starts-motion', 'sim']
            elif spec.name == 'composed':
                extra = ['--axes', *axes, *(['--without', *self.separate] if self.separate else []),
                         '--coordinator-grace-s', str(self.coordinator_grace_s),
                         *([] if self.intra_process else ['--no-intra-process']),
                         *(['--trust-outside-writers'] if self.trust_outside_writers else []),
                         *(['--drive-bridge'] if self.drives else []),
                         *(['--record', str(self.out / 'bag')] if self.record_in_process else []),
                         *(['--view', f'{view["host"]}:{view["port"]}', '--view-rate', str(view['rate_hz'])]
                           if self.view_in_process else []),
                         '--ros-args', '--params-file', str(params_file)]
            elif spec.name == 'viewer':
                extra = ['--host', view['host'], '--port', str(view['port']), '--rate', str(view['rate_hz'])]
            elif spec.name == 'recorder':
                extra = ['-o', str(self.out / 'bag'), *recorded_topics(self.scenario),
                         '--ros-args', '-r', '__node:=recorder']
            else:
                extra = ['--ros-args', '--params-file', str(params_file), '-r', f'__node:={spec.name}']
            out.append((spec, extra))
        return out

    def start(self, params_file: Path) -> None:
        """Start every node process; a viewer process only once motion has started
        (:meth:`_start_deferred`): it has nothing to show before, and the graph's discovery
        and start-up stay what they are without it."""
        self._env = ros_environment(self.out, self.domain_id)
        self._deferred = []
        for spec, extra in self.processes(params_file):
            if spec.name == 'viewer':
                self._deferred.append((spec, extra))
            else:
                self._popen(spec, extra)

    def _popen(self, spec: NodeProcess, extra: list[str]) -> None:
        spec.log_path = self.out / 'logs' / f'{spec.name}.log'
        log = open(spec.log_path, 'wb')
        env = {**self._env, **spec.env}
        if spec.name == 'composed' or (not self.composed and self.realtime_asked):
            # The control thread's scheduling: the composed process's, or every node's when each
            # is a process of its own and it was asked for. A node split off a composed graph
            # (--separate) keeps the normal priority: at SCHED_FIFO beside the composed control
            # thread, an axis process on a 2-core machine fell behind its middleware.
            env = {**env, **self.realtime.environ()}
        outside_reader = (self.record and not self.record_in_process) or (self.view and not self.view_in_process)
        if outside_reader and spec.name not in ('recorder', 'viewer'):
            # Short heartbeats: the sim's ack waits, and a sample lost to a reader on a loaded
            # machine is sent again within 10 ms, not after the default 3 s (with a viewer
            # process, an axis's reader once waited so for its first setpoint).
            # deferred: rclpy, only where an outside recorder records
            from pmlsm_msgs_py.recording.recorder import recorded_writers_environment
            env = recorded_writers_environment(env)
        spec.popen = subprocess.Popen(node_command(spec.package, spec.executable, extra), env=env,
                                      stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                      start_new_session=True, preexec_fn=_die_with_parent)
        log.close()
        self.nodes.append(spec)

    def _start_deferred(self) -> None:
        """The processes :meth:`start` left for when motion has started (the viewer)."""
        if getattr(self, '_deferred', None) and (self.out / MOTION_STARTED).exists():
            for spec, extra in self._deferred:
                self._popen(spec, extra)
            self._deferred = []

    def _spec(self, name: str) -> NodeProcess:
        if name == 'sim':
            return NodeProcess('sim', 'pmlsm_sim', 'drive_bridge' if self.drives else 'sim_node')
        if name == 'identifier':
            return NodeProcess('identifier', 'pmlsm_identification', 'identifier_node')
        if name == 'coordinator':
            return NodeProcess('coordinator', 'pmlsm_coordinator', 'coordinator_node')
        return NodeProcess(name, 'pmlsm_axis', 'axis_node')

    def _error_line(self, node: NodeProcess) -> str:
        """The node's own account of why it stopped (its 'error:' line), if it gave one."""
        try:
            lines = node.log_path.read_text(errors='replace').splitlines()
        except OSError:
            return ''
        errors = [ln.strip() for ln in lines if ln.strip().startswith('error:') or 'Error:' in ln]
        return errors[-1] if errors else ''

    def _finished(self, name: str) -> bool:
        node = next((n for n in self.nodes if n.name == name), None)
        return node is not None and node.popen.poll() == 0

    def supervise(self, timeout_s: float) -> None:
        """Wait for the finishing nodes; raise LaunchError if an essential node (the sim, an
        axis, the composed process) dies first. The coordinator and the identifier are not
        essential: the graph is built to go on without them (the axes uncouple, the
        coordinator keeps the last good estimates), so their death is recorded in ``died``
        and the run goes on. The coordinator gets ``coordinator_grace_s`` after the sim."""
        deadline = time.monotonic() + timeout_s
        sim_done_at = None
        finishers = {'sim', 'coordinator', 'composed'}
        while True:
            self._start_deferred()
            pending = []
            for node in self.nodes:
                if node.name in self.died:
                    continue
                rc = node.popen.poll()
                if rc is None:
                    if node.name in finishers:
                        pending.append(node.name)
                elif rc == 0 and node.name in (*finishers, LIFECYCLE):
                    continue
                elif not (self.out / MOTION_STARTED).exists():
                    # Before motion nothing is degraded yet: the graph cannot start without it.
                    why = self._error_line(node)
                    raise LaunchError(f'node {node.name!r} exited with status {rc} before motion started'
                                      f'{": " + why if why else ""}; the graph was stopped (log: {node.log_path})')
                elif node.name in DEGRADABLE:
                    self.died[node.name] = rc
                    why = self._error_line(node)
                    print(f'pmlsm launch: node {node.name!r} exited with status {rc}{": " + why if why else ""}; '
                          'the graph goes on without it', file=sys.stderr)
                else:
                    why = self._error_line(node)
                    raise LaunchError(f'node {node.name!r} exited with status {rc}'
                                      f'{": " + why if why else ""} (log: {node.log_path})')
            if not pending:
                return
            if pending == ['coordinator'] and (self._finished('sim') or self._finished('composed')):
                sim_done_at = sim_done_at or time.monotonic()
                if time.monotonic() - sim_done_at > self.coordinator_grace_s:
                    self._dump_stacks(['coordinator'])
                    print(f'pmlsm launch: the coordinator did not finish within {self.coordinator_grace_s:.0f} s '
                          'of the sim; stopping it (its Python stack is at the end of its log)', file=sys.stderr)
                    return
            if time.monotonic() > deadline:
                self._dump_stacks(pending)
                raise LaunchError(f'the graph did not finish within {timeout_s:.0f} s: still running '
                                  f'{", ".join(pending)} (their Python stacks are at the end of their logs, '
                                  f'in {self.out / "logs"})')
            time.sleep(0.05)

    def _dump_stacks(self, names: list[str]) -> None:
        """Ask the named nodes' processes for their Python stacks (SIGUSR1, see
        :func:`pmlsm_msgs_py.runtime.main.run_nodes`) and give them a moment to write them. The
        signal goes to the node's process group: under ``ros2 run`` the wrapper ends on it
        (the graph is being given up anyway) and the node itself writes its stacks."""
        for node in self.nodes:
            if node.name in names and node.popen.poll() is None:
                try:
                    os.killpg(node.popen.pid, signal.SIGUSR1)
                except ProcessLookupError:
                    pass
        time.sleep(1.0)

    def stop(self) -> dict[str, int | None]:
        """SIGINT (and SIGCONT) every live node's process group, then SIGTERM, then SIGKILL
        (bounded waits); the recorder last, after two seconds for the last samples to reach
        it. Writes ``launch.json`` (exit status of every node, stop time)."""
        start = time.monotonic()
        if _main_thread():            # a second Ctrl-C or SIGTERM must not cut the stop short
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
        control = [n for n in self.nodes if n.name != 'recorder']
        recorder = [n for n in self.nodes if n.name == 'recorder']
        self._signal_down(control)
        control_s = time.monotonic() - start
        if recorder:
            time.sleep(2.0)
            self._signal_down(recorder)
        codes = {n.name: n.popen.poll() for n in self.nodes if n.popen}
        self.stop_record = {'exit_codes': codes, 'stop_s': time.monotonic() - start, 'control_stop_s': control_s,
                            'domain_id': self.domain_id}
        try:
            (self.out / 'launch.json').write_text(json.dumps(self.stop_record, indent=2) + '\n')
        except OSError:
            pass
        if _main_thread():
            signal.signal(signal.SIGINT, signal.default_int_handler)
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
        return codes

    def _signal_down(self, nodes: list[NodeProcess]) -> None:
        for sig, wait in ((signal.SIGINT, self.stop_timeout_s), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
            live = [n for n in nodes if n.popen and n.popen.poll() is None]
            if not live:
                break
            for node in live:
                for s in (sig, signal.SIGCONT):          # a stopped (SIGSTOP) node must run to exit
                    try:
                        os.killpg(node.popen.pid, s)
                    except ProcessLookupError:
                        pass
            end = time.monotonic() + wait
            while time.monotonic() < end and any(n.popen.poll() is None for n in live):
                time.sleep(0.02)

    def fault_report(self) -> dict:
        """Faults and refusals of every node, from their summaries."""
        return results.fault_report(self.out, self.scenario)

    def collect(self, wall_s: float) -> RunResult:
        """Merge the nodes' traces into a Trace and compute the metrics document."""
        return results.collect(self, wall_s)

    def recording_check(self) -> dict:
        """Per topic: published (the nodes' summaries) against recorded (the bag)."""
        return results.recording_check(self.out, self.scenario, self.record_in_process)

    def run(self) -> RunResult:
        start = time.monotonic()
        previous = signal.signal(signal.SIGTERM, _on_sigterm) if _main_thread() else None
        try:
            params = self.begin()
            self.start(params)
            try:
                self.supervise(timeout_s=60.0 + 20.0 * self.scenario.duration_s)
            finally:
                codes = self.stop()
        finally:
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)
            self.release_domain()
        bad = {k: v for k, v in codes.items()
               if v not in (0, None) and k not in ('sim', 'coordinator', 'composed', LIFECYCLE)}
        if bad and any(v is None for v in codes.values()):
            raise LaunchError(f'nodes did not stop: {codes}')
        result = self.collect(time.monotonic() - start)
        result.metrics['died'] = dict(self.died)
        return result


def write_failed(out: Path, scenario: str, reason: str) -> None:
    """A failed run's ``metrics.json``: its status and reason, no figures."""
    try:
        (out / 'metrics.json').write_text(json.dumps({'status': 'failed', 'scenario': scenario, 'reason': reason},
                                                     indent=2) + '\n')
    except OSError:
        pass


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def launch(name: str, out: Path, mode: str = 'lockstep', composed: bool = False, duration_s: float | None = None,
           axes: int | None = None, seed: int | None = None, domain_id: int | None = None,
           record: bool = False, params_override: Path | None = None, separate: list[str] | None = None,
           launcher_box: list | None = None, monitors: int = 0, intra_process: bool = True,
           force: bool = False, view: dict | None = None, realtime: RealtimeRequest | None = None,
           trust_outside_writers: bool = False, drives: dict | None = None) -> RunResult:
    """Run scenario ``name`` through the graph; write metrics.json and plots into ``out``.
    ``launcher_box``, if given, receives the Launcher (to read ``stop_record`` after Ctrl-C)."""
    sc = load_scenario(name, {'duration_s': duration_s, 'axes': axes, 'seed': seed})
    launcher = Launcher(sc, out, mode, composed, domain_id, record, params_override=params_override,
                        separate=separate, monitors=monitors, intra_process=intra_process, force=force,
                        view=view, realtime=realtime, trust_outside_writers=trust_outside_writers,
                        drives=drives)
    if launcher_box is not None:
        launcher_box.append(launcher)
    print(f'{sc.name}: graph on ROS_DOMAIN_ID={launcher.domain_id} (localhost only), logs in {out / "logs"}',
          file=sys.stderr)
    try:
        result = launcher.run()
    except LaunchError as exc:
        if (out / 'scenario.yaml').exists():          # the run had begun: say it failed, not a previous run
            write_failed(out, sc.name, str(exc))
        raise
    except KeyboardInterrupt:
        if (out / 'scenario.yaml').exists():
            write_failed(out, sc.name, 'stopped by the user')
        raise
    result.metrics['status'], result.metrics['status_reasons'] = results.run_status(result.metrics,
                                                                                     launcher.died)
    results.write_run(result, out)
    if launcher.died:
        raise LaunchError('the run went on without ' + ', '.join(f'{name!r} (exited with status {rc})'
                                                                  for name, rc in launcher.died.items())
                          + f'; metrics in {out / "metrics.json"}')
    return result
