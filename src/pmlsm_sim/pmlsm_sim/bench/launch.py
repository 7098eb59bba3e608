"""``pmlsm launch``: run a scenario through the ROS 2 graph, one OS process per node.

The launcher writes the scenario and a ROS parameter file into the run directory, starts
every node as its own process (``ros2 run <pkg> <exe>`` where a ``ros2`` command exists,
the installed executable otherwise), each in its own process group because ``ros2 run``
forwards no signals, on its own ROS_DOMAIN_ID with discovery limited to localhost and logs
under the run directory. The sim node holds all motion until every node is matched. When
the sim and the coordinator have finished their samples the launcher stops the other nodes
(SIGINT, then SIGTERM, then SIGKILL, each after a bounded wait), merges the nodes' traces
and writes the same ``metrics.json`` and plots as ``pmlsm run``, plus each node's log.

A node that dies stops the graph; the launcher then exits with status 1 and names it.
Ctrl-C stops the whole graph cleanly and exits 0.
"""
from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from .engine import RunResult, Trace, axis_configs, metrics_document
from .scenario import Scenario, load_scenario

MODES = ('lockstep', 'realtime')


class _NoAliasDumper(yaml.SafeDumper):
    """rcl's parameter file parser refuses YAML anchors and aliases."""

    def ignore_aliases(self, data: object) -> bool:
        return True


def _dump(data: object) -> str:
    return yaml.dump(data, Dumper=_NoAliasDumper, sort_keys=False)


class LaunchError(RuntimeError):
    """The graph could not be run to the end; the message names the node."""


@dataclass
class NodeProcess:
    name: str
    package: str
    executable: str
    popen: subprocess.Popen | None = None
    log_path: Path | None = None


def _plain(value: object) -> object:
    if isinstance(value, tuple):
        return list(value)
    return value


def _section(config: object, skip: tuple[str, ...] = ()) -> dict:
    return {k: _plain(v) for k, v in dataclasses.asdict(config).items() if k not in skip and not isinstance(v, tuple)}


def recorded_topics(sc: Scenario) -> list[str]:
    """Every topic of the graph (what ``--record`` records)."""
    from pmlsm_msgs_py import topics
    return [topics.CLOCK, topics.DRIVE_STATE, topics.SETPOINT, topics.COORDINATOR_STATUS, topics.ESTIMATES,
            *[topics.current_command_topic(a) for a in sc.axis_names]]


def node_parameters(sc: Scenario, scenario_file: Path, out: Path, mode: str, record: bool = False) -> dict:
    """The ROS parameter file (as a dict) of every node of the graph for scenario ``sc``;
    with ``record`` the sim also waits for the recorder before moving."""
    sim_time = mode == 'lockstep'
    names = sc.axis_names
    n_samples = int(round(sc.duration_s / sc.sample_time_s))
    nominal_mass = [m.mass_kg for m in sc.nominal_motors]
    nominal_friction = [m.viscous_friction_Nspm for m in sc.nominal_motors]
    params = {'sim': {'ros__parameters': {'scenario_file': str(scenario_file), 'mode': mode,
                                          'output_dir': str(out),
                                          'extra_subscribers': 1 if record else 0}}}
    for name, cfg in zip(names, axis_configs(sc)):
        params[name] = {'ros__parameters': {
            'axis': name, 'mode': mode, 'sample_time_s': sc.sample_time_s, 'use_sim_time': sim_time,
            **_section(cfg, ('smc', 'pid')), 'smc': _section(cfg.smc), 'pid': _section(cfg.pid)}}
    ref = dict(sc.reference)
    params['identifier'] = {'ros__parameters': {
        'axes': names, 'mode': mode, 'use_sim_time': sim_time, 'nominal_mass_kg': nominal_mass,
        'nominal_friction_Nspm': nominal_friction, 'identification': _section(sc.identification)}}
    params['coordinator'] = {'ros__parameters': {
        'axes': names, 'mode': mode, 'use_sim_time': sim_time, 'sample_time_s': sc.sample_time_s,
        'strategy': sc.strategy, 'run_samples': n_samples, 'output_dir': str(out),
        'nominal_mass_kg': nominal_mass, 'nominal_friction_Nspm': nominal_friction,
        'reference': {k: (float(v) if k != 'kind' else v) for k, v in ref.items()},
        'coupling': _section(sc.coupling), 'fuzzy': _section(sc.fuzzy)}}
    return params


def ros_environment(out: Path, domain_id: int) -> dict[str, str]:
    """Environment of every node: own domain, localhost-only discovery, logs in the run dir."""
    env = dict(os.environ)
    prefix = sys.prefix
    env.update({'ROS_DOMAIN_ID': str(domain_id), 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
                'ROS_LOG_DIR': str(out / 'ros_log'), 'ROS_HOME': str(out / 'ros_home'), 'PYTHONUNBUFFERED': '1'})
    paths = [p for p in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    if prefix not in paths:
        env['AMENT_PREFIX_PATH'] = os.pathsep.join([prefix, *paths])
    return env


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
        import ctypes
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(1, signal.SIGTERM)   # PR_SET_PDEATHSIG
    except OSError:
        pass


def default_domain_id() -> int:
    return 1 + os.getpid() % 99


class Launcher:
    """Starts, supervises and stops the graph of one scenario (see the module docstring)."""

    def __init__(self, scenario: Scenario, out: Path, mode: str = 'lockstep', composed: bool = False,
                 domain_id: int | None = None, record: bool = False, stop_timeout_s: float = 5.0) -> None:
        if mode not in MODES:
            raise LaunchError(f'mode = {mode!r}; allowed: {", ".join(MODES)}')
        self.scenario, self.out, self.mode, self.composed = scenario, out, mode, composed
        self.domain_id = default_domain_id() if domain_id is None else domain_id
        self.record = record
        self.stop_timeout_s = stop_timeout_s
        self.nodes: list[NodeProcess] = []

    def prepare(self) -> Path:
        out = self.out
        (out / 'logs').mkdir(parents=True, exist_ok=True)
        for stale in ('sim_trace.npz', 'coordinator_trace.npz', 'sim_summary.json'):
            (out / stale).unlink(missing_ok=True)
        scenario_file = out / 'scenario.yaml'
        scenario_file.write_text(_dump(self.scenario.source))
        params_file = out / 'params.yaml'
        params_file.write_text(_dump(node_parameters(self.scenario, scenario_file, out, self.mode, self.record)))
        return params_file

    def start(self, params_file: Path) -> None:
        env = ros_environment(self.out, self.domain_id)
        if self.composed:
            specs = [NodeProcess('composed', 'pmlsm_sim', 'composed')]
        else:
            specs = [NodeProcess('sim', 'pmlsm_sim', 'sim_node')]
            specs += [NodeProcess(a, 'pmlsm_axis', 'axis_node') for a in self.scenario.axis_names]
            specs += [NodeProcess('identifier', 'pmlsm_identification', 'identifier_node'),
                      NodeProcess('coordinator', 'pmlsm_coordinator', 'coordinator_node')]
        if self.record:
            specs.append(NodeProcess('recorder', 'pmlsm_msgs_py', 'recorder'))
        for spec in specs:
            if spec.name == 'composed':
                extra = ['--axes', *self.scenario.axis_names, '--ros-args', '--params-file', str(params_file)]
            elif spec.name == 'recorder':
                shutil.rmtree(self.out / 'bag', ignore_errors=True)
                extra = ['-o', str(self.out / 'bag'), *recorded_topics(self.scenario),
                         '--ros-args', '-r', '__node:=recorder']
            else:
                extra = ['--ros-args', '--params-file', str(params_file), '-r', f'__node:={spec.name}']
            spec.log_path = self.out / 'logs' / f'{spec.name}.log'
            log = open(spec.log_path, 'wb')
            spec.popen = subprocess.Popen(node_command(spec.package, spec.executable, extra), env=env,
                                          stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                          start_new_session=True, preexec_fn=_die_with_parent)
            log.close()
            self.nodes.append(spec)

    def _finishers(self) -> list[NodeProcess]:
        return [n for n in self.nodes if n.name in ('sim', 'coordinator', 'composed')]

    def supervise(self, timeout_s: float) -> None:
        """Wait for the finishing nodes; raise LaunchError if any node dies first."""
        deadline = time.monotonic() + timeout_s
        while True:
            finishers_done = True
            for node in self.nodes:
                rc = node.popen.poll()
                finisher = node in self._finishers()
                if rc is None:
                    finishers_done &= not finisher
                elif rc != 0 or not finisher:
                    raise LaunchError(f'node {node.name!r} exited with status {rc} (log: {node.log_path})')
            if finishers_done:
                return
            if time.monotonic() > deadline:
                raise LaunchError(f'the graph did not finish within {timeout_s:.0f} s '
                                  f'(logs in {self.out / "logs"})')
            time.sleep(0.05)

    def stop(self) -> dict[str, int | None]:
        """SIGINT every live node's process group, then SIGTERM, then SIGKILL (bounded waits);
        the recorder last, after two seconds for the last samples to reach it."""
        control = [n for n in self.nodes if n.name != 'recorder']
        recorder = [n for n in self.nodes if n.name == 'recorder']
        self._signal_down(control)
        if recorder:
            time.sleep(2.0)
            self._signal_down(recorder)
        return {n.name: n.popen.poll() for n in self.nodes if n.popen}

    def _signal_down(self, nodes: list[NodeProcess]) -> None:
        for sig, wait in ((signal.SIGINT, self.stop_timeout_s), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
            live = [n for n in nodes if n.popen and n.popen.poll() is None]
            if not live:
                break
            for node in live:
                try:
                    os.killpg(node.popen.pid, sig)
                except ProcessLookupError:
                    pass
            end = time.monotonic() + wait
            while time.monotonic() < end and any(n.popen.poll() is None for n in live):
                time.sleep(0.02)

    def collect(self, wall_s: float) -> RunResult:
        """Merge the nodes' traces into a Trace and compute the metrics document."""
        sc = self.scenario
        sim = np.load(self.out / 'sim_trace.npz')
        coord = np.load(self.out / 'coordinator_trace.npz')
        n_samples, n = sim['position'].shape
        trace = Trace.empty(n_samples, n)
        trace.t[:], trace.reference[:] = coord['t'], coord['reference']
        trace.position[:], trace.true_position[:] = sim['position'], sim['true_position']
        trace.iq_ref[:], trace.iq[:] = sim['iq_ref'], sim['iq']
        force_constant = np.array([m.force_constant_NpA for m in sc.nominal_motors])
        trace.force_cmd[:] = force_constant * trace.iq_ref
        trace.compensation[:], trace.gain[:] = coord['compensation'], coord['gain']
        trace.mass_hat[:], trace.friction_hat[:] = coord['mass_hat'], coord['friction_hat']
        trace.converged[:] = coord['converged'] > 0.5
        if not np.array_equal(coord['position'], sim['position']):
            raise LaunchError('coordinator and sim traces disagree on the positions: samples were lost')
        engine = 'ros-composed' if self.composed else 'ros'
        summary = json.loads((self.out / 'sim_summary.json').read_text())
        doc = metrics_document(sc, trace, engine, summary['wall_s'], trace.mass_hat[-1], trace.friction_hat[-1])
        doc['mode'] = self.mode
        if 'realtime' in summary:
            doc['realtime'] = summary['realtime']
        doc['rejected_commands'] = summary['rejected']
        return RunResult(sc, trace, doc, summary['wall_s'],
                         {'launcher_wall_s': wall_s, 'stiffness_hat_Npm': coord['stiffness_hat'].tolist()})

    def run(self) -> RunResult:
        params = self.prepare()
        start = time.monotonic()
        self.start(params)
        try:
            self.supervise(timeout_s=60.0 + 20.0 * self.scenario.duration_s)
        finally:
            codes = self.stop()
        bad = {k: v for k, v in codes.items() if v not in (0, None) and k not in ('sim', 'coordinator', 'composed')}
        if bad and any(v is None for v in codes.values()):
            raise LaunchError(f'nodes did not stop: {codes}')
        return self.collect(time.monotonic() - start)


def launch(name: str, out: Path, mode: str = 'lockstep', composed: bool = False, duration_s: float | None = None,
           axes: int | None = None, seed: int | None = None, domain_id: int | None = None,
           record: bool = False) -> RunResult:
    """Run scenario ``name`` through the graph; write metrics.json and plots into ``out``."""
    from .api import write_run
    sc = load_scenario(name, {'duration_s': duration_s, 'axes': axes, 'seed': seed})
    launcher = Launcher(sc, out, mode, composed, domain_id, record)
    print(f'{sc.name}: graph on ROS_DOMAIN_ID={launcher.domain_id} (localhost only), logs in {out / "logs"}',
          file=sys.stderr)
    result = launcher.run()
    write_run(result, out)
    return result
