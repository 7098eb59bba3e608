"""The graph's nodes as managed nodes (pmlsm_msgs_py.runtime.lifecycle): what each state holds, the
start order, the refusals, and the lifecycle services across processes (what ``ros2
lifecycle get/set`` calls; ``pmlsm lifecycle`` here, where ros2cli is not installed)."""
from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import rclpy
from rclpy.context import Context
from rclpy.exceptions import InvalidParameterValueException
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from pmlsm_axis.axis_node import AxisNode
from pmlsm_coordinator.coordinator_node import CoordinatorNode
from pmlsm_identification.identifier_node import IdentifierNode
from pmlsm_msgs_py.runtime import lifecycle
from pmlsm_msgs_py.runtime.lifecycle import GraphNode, LifecycleManager, built_unconfigured, start_order
from pmlsm_sim.bench.params import dump_yaml, node_parameters
from pmlsm_sim.bench.scenario import load_scenario
from pmlsm_sim.sim_node import SimNode

SCENARIO = 'paper-noload-vgacc'
LIFECYCLE = str(Path(sys.executable).with_name('pmlsm-lifecycle'))


@pytest.fixture
def graph_context(tmp_path, ros_domain):
    """A Context with the scenario's parameter file, as a node process gets it."""
    params = tmp_path / 'params.yaml'
    params.write_text(dump_yaml(node_parameters(load_scenario(SCENARIO, {'duration_s': 0.2}), tmp_path, 'lockstep')))
    ctx = Context()
    rclpy.init(args=['--ros-args', '--params-file', str(params)], context=ctx, domain_id=ros_domain)
    yield ctx, params
    rclpy.shutdown(context=ctx)
    ctx.destroy()


def _build(ctx) -> list[GraphNode]:
    with built_unconfigured():
        return [SimNode('sim', context=ctx), AxisNode('axis1', context=ctx), AxisNode('axis2', context=ctx),
                AxisNode('axis3', context=ctx), IdentifierNode('identifier', context=ctx),
                CoordinatorNode('coordinator', context=ctx)]


def test_the_start_order_activates_whoever_starts_motion_last():
    assert start_order(['sim', 'axis1', 'identifier', 'coordinator'], [True, False, False, False]) == \
        ['axis1', 'identifier', 'coordinator', 'sim']
    assert start_order(['a', 'b'], [False, False]) == ['a', 'b']


def test_an_unconfigured_node_has_no_endpoints_and_configure_then_activate_start_it(graph_context):
    ctx, _ = graph_context
    nodes = _build(ctx)
    try:
        sim, axis1 = nodes[0], nodes[1]
        assert {n.state_label for n in nodes} == {'unconfigured'}
        assert not axis1.has_parameter('smc.damping')             # nothing declared yet
        assert not any(p.topic_name.startswith('/pmlsm/') for p in axis1.publishers)
        assert axis1.finished is False and sim.mode is None        # what a process loop reads, before configure
        activated: list[str] = []
        for node in nodes:
            original = node.activate_node
            node.activate_node = lambda node=node, original=original: (activated.append(node.get_name()),
                                                                        original())[1]
        assert sim.unmatched() == ['not configured']
        for node in nodes:
            lifecycle.configure(node)
        # Every endpoint's peers are in this one participant: all matched within a moment.
        deadline = time.monotonic() + 20
        while any(n.unmatched() for n in nodes) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert {n.get_name(): n.unmatched() for n in nodes} == {n.get_name(): [] for n in nodes}
        assert ('/pmlsm/drive/state readers', 5) in [(what, need) for what, _, need in sim.match_needs()]
        lifecycle.bring_up(nodes)
        assert activated == ['axis1', 'axis2', 'axis3', 'identifier', 'coordinator', 'sim']
        assert {n.state_label for n in nodes} == {'active'}
        assert axis1.has_parameter('smc.damping') and sim.start_timer is not None
        assert '/pmlsm/axis1/current_command' in [p.topic_name for p in axis1.publishers]
    finally:
        for node in nodes:
            node.destroy_node()


def test_a_refused_parameter_fails_configure_names_it_and_leaves_the_node_unconfigured(graph_context):
    ctx, _ = graph_context
    with built_unconfigured():
        axis = AxisNode('axis2', context=ctx, parameter_overrides=[Parameter('smc.damping', value=100.0)])
    try:
        assert axis.trigger_configure() == TransitionCallbackReturn.FAILURE
        assert axis.state_label == 'unconfigured' and not axis.configured
        assert 'smc.damping' in str(axis.refusal) and '10.0' in str(axis.refusal)
        assert axis.trigger_configure() == TransitionCallbackReturn.FAILURE     # not tried twice: restart it
        with pytest.raises(InvalidParameterValueException, match='smc.damping'):
            lifecycle.configure(axis)
    finally:
        axis.destroy_node()
    # Built with autostart (outside built_unconfigured), the constructor raises as before.
    with pytest.raises(InvalidParameterValueException, match='smc.damping'):
        AxisNode('axis2', context=ctx, parameter_overrides=[Parameter('smc.damping', value=100.0)])


def test_deactivated_an_axis_answers_nothing_and_the_running_sim_refuses_it(graph_context):
    ctx, _ = graph_context
    nodes = _build(ctx)
    try:
        lifecycle.bring_up(nodes)
        sim, axis1 = nodes[0], nodes[1]
        assert axis1.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
        assert axis1.state_label == 'inactive'
        axis1.on_state(JointState())
        assert axis1.rejected_detail['inactive'] == 1 and axis1.answered == 0
        assert axis1.trigger_activate() == TransitionCallbackReturn.SUCCESS
        axis1.on_state(JointState())                      # active again: refused for what it is (malformed)
        assert axis1.rejected_detail['inactive'] == 1 and axis1.rejected == 2
        assert axis1.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
        assert axis1.trigger_cleanup() == TransitionCallbackReturn.FAILURE          # configured once
        assert axis1.state_label == 'inactive'
        sim.started = True                               # as once the graph matched and sample 0 went out
        assert sim.trigger_deactivate() == TransitionCallbackReturn.FAILURE
        assert sim.state_label == 'active'
    finally:
        for node in nodes:
            node.destroy_node()


def test_a_transition_asked_by_id_alone_that_the_state_lacks_is_answered_no(graph_context):
    """rclpy's change_state handler raised out of the executor (ending the process) for a
    transition the state has not; asked by id alone (``unconfigured_shutdown`` of an active
    node) as well as by label, the node answers no and stays as it was."""
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    ctx, _ = graph_context
    nodes = _build(ctx)
    try:
        lifecycle.bring_up(nodes)
        axis = nodes[1]
        handler = axis._LifecycleNodeMixin__on_change_state
        for ask in ({'id': Transition.TRANSITION_UNCONFIGURED_SHUTDOWN}, {'label': 'cleanup'}):
            request = ChangeState.Request()
            for key, value in ask.items():
                setattr(request.transition, key, value)
            assert handler(request, ChangeState.Response()).success is False
            assert axis.state_label == 'active'
        request = ChangeState.Request()
        request.transition.label = 'deactivate'
        assert handler(request, ChangeState.Response()).success is True and axis.state_label == 'inactive'
    finally:
        for node in nodes:
            node.destroy_node()


@contextlib.contextmanager
def _managed_axis(params: Path, domain: int, log: Path, *overrides: str) -> Iterator[tuple[subprocess.Popen, dict]]:
    """An axis process under PMLSM_LIFECYCLE=managed on ``domain`` (killed at the end if it
    still runs), and the environment for the lifecycle command beside it."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PMLSM_LIFECYCLE='managed')
    extra = [a for o in overrides for a in ('-p', o)]
    with open(log, 'wb') as out:
        proc = subprocess.Popen([str(Path(sys.prefix) / 'lib' / 'pmlsm_axis' / 'axis_node'), '--ros-args',
                                 '--params-file', str(params), '-r', '__node:=axis1', *extra],
                                env=env, stdout=out, stderr=subprocess.STDOUT)
    try:
        yield proc, env
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _lifecycle(env: dict, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([LIFECYCLE, *args], env=env, capture_output=True, text=True, timeout=90)


@pytest.mark.timeout(120)
def test_a_managed_process_that_refuses_stays_unconfigured_says_why_and_ends_at_shutdown(graph_context, ros_domain,
                                                                                        tmp_path):
    _, params = graph_context
    with _managed_axis(params, ros_domain, tmp_path / 'axis1.log', 'smc.damping:=100.0') as (proc, env):
        start = time.monotonic()
        refused = _lifecycle(env, 'set', 'axis1', 'configure')
        assert refused.returncode == 1, refused.stdout + refused.stderr
        assert refused.stdout.startswith('configure: configure refused: ') and 'smc.damping' in refused.stdout
        assert refused.stdout.rstrip().endswith('now unconfigured')
        assert time.monotonic() - start < 60
        assert proc.poll() is None                   # still there, unconfigured, answering
        done = _lifecycle(env, 'set', 'axis1', 'shutdown')
        assert done.returncode == 0, done.stdout + done.stderr
        assert proc.wait(timeout=30) == 0            # every node shut down: it ends as on SIGINT
        log = (tmp_path / 'axis1.log').read_text()
        assert 'unknown parameter' not in log and 'Traceback' not in log, log


@pytest.mark.timeout(120)
def test_a_managed_process_stopped_before_its_configure_exits_zero_without_an_error(graph_context, ros_domain,
                                                                                    tmp_path):
    """A Ctrl-C of a start (or the launcher stopping a graph whose start failed) reaches
    processes still waiting: they end as on SIGINT (it said 'unknown parameter(s)' of every
    override and exited 2)."""
    import signal
    _, params = graph_context
    with _managed_axis(params, ros_domain, tmp_path / 'axis1.log') as (proc, env):
        got = _lifecycle(env, 'get', 'axis1')                 # it is up and waiting
        assert (got.returncode, got.stdout.strip()) == (0, 'unconfigured'), got.stderr
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0
        log = (tmp_path / 'axis1.log').read_text()
        assert 'error' not in log.lower(), log


@pytest.mark.timeout(120)
def test_a_managed_node_process_waits_unconfigured_and_the_lifecycle_command_drives_it(graph_context, ros_domain,
                                                                                      tmp_path):
    """An axis process under PMLSM_LIFECYCLE=managed (as pmlsm launch starts it) waits,
    unconfigured, serving its lifecycle services; ``pmlsm-lifecycle get/set`` (a process of
    its own) and a LifecycleManager in this process move it through configure, activate
    and shutdown, after which the process ends by itself with status 0."""
    _, params = graph_context
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PMLSM_LIFECYCLE='managed')
    executable = Path(sys.prefix) / 'lib' / 'pmlsm_axis' / 'axis_node'
    node_log = open(tmp_path / 'axis1.log', 'wb')
    proc = subprocess.Popen([str(executable), '--ros-args', '--params-file', str(params), '-r', '__node:=axis1'],
                            env=env, stdout=node_log, stderr=subprocess.STDOUT)
    node_log.close()
    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    manager_node = rclpy.create_node('lifecycle_test_manager', context=ctx)
    try:
        manager = LifecycleManager(manager_node)
        assert manager.wait_for(['axis1'], 60.0) == []

        def command(*args: str) -> subprocess.CompletedProcess:
            return subprocess.run([LIFECYCLE, *args], env=env, capture_output=True, text=True, timeout=60)

        got = command('get', 'axis1')
        assert (got.returncode, got.stdout.strip()) == (0, 'unconfigured'), got.stderr
        done = command('set', 'axis1', 'configure')
        assert done.returncode == 0 and done.stdout.strip() == 'configure: done; now inactive', done.stderr
        # Alone on the domain, its endpoints have no peers: the manager's wait names them.
        alone = (r'axis1: /pmlsm/axis1/current_command readers 0 of 1; /pmlsm/drive/state writers 0 of 1; '
                 r'/pmlsm/coordinator/setpoint writers 0 of 1')
        with pytest.raises(lifecycle.LifecycleError, match=alone):
            manager.wait_matched(['axis1'], 3.0)
        assert manager.get('axis1') == 'inactive'
        assert manager.set('axis1', 'activate') and manager.get('axis1') == 'active'
        refused = command('set', 'axis1', 'cleanup')
        assert refused.returncode == 1, refused.stdout + refused.stderr   # not from active: answered, no crash
        assert refused.stdout.strip() == ('cleanup: cleanup refused: not available in state active (available: '
                                          'deactivate, shutdown); now active')
        # Finalized, the process ends by itself at once: a get_state asked after the shutdown
        # can find it gone (a fresh clone's make test, 2026-12-24: no answer within 60 s).
        assert manager.set('axis1', 'shutdown')
        assert proc.wait(timeout=30) == 0, (tmp_path / 'axis1.log').read_text()
        missing = command('get', 'axis9')
        assert missing.returncode == 1 and 'axis9: no lifecycle services found' in missing.stderr
        bad = command('set', 'axis1', 'explode')
        assert bad.returncode == 2 and 'invalid choice' in bad.stderr
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        manager_node.destroy_node()
        rclpy.shutdown(context=ctx)
        ctx.destroy()


def test_the_launchers_process_list_ends_with_the_lifecycle_start_and_only_graph_nodes_wait_for_it(tmp_path):
    """The launcher's half: the lifecycle process is in the process list of both forms (one
    process per node, composed), the node processes get the managed environment, the
    lifecycle process the run's key only (its change_state requests are judged by caller),
    and the recorder and the viewer (late joiners, plain nodes) neither."""
    from pmlsm_msgs_py.core.graph_params import KEY_ENV
    from pmlsm_sim.commands.launch import LIFECYCLE as NAME
    from pmlsm_sim.commands.launch import Launcher
    sc = load_scenario(SCENARIO, {'duration_s': 0.2})
    for composed in (False, True):
        launcher = Launcher(sc, tmp_path / f'run{composed}', composed=composed, domain_id=1, record=True)
        procs = launcher.processes(tmp_path / 'params.yaml')
        names = [spec.name for spec, _ in procs]
        assert names[-1] == NAME
        start_args = procs[-1][1]
        assert start_args[:1] == ['up'] and start_args[-2:] == ['--starts-motion', 'sim']
        assert set(start_args[1:-2]) == {'sim', 'axis1', 'axis2', 'axis3', 'identifier', 'coordinator'}
        keys = set()
        for spec, _ in procs:
            managed = spec.name not in ('recorder', 'viewer', NAME)
            key = spec.env.get(KEY_ENV)
            expected = ({'PMLSM_LIFECYCLE': 'managed', KEY_ENV: key} if managed
                        else {KEY_ENV: key} if spec.name == NAME else {})
            assert spec.env == expected, spec.name
            if key is not None:
                assert len(bytes.fromhex(key)) == 32
                keys.add(key)
        assert len(keys) == 1                     # one key per run, in every node process and the manager only
        assert ('recorder' in names) is (not composed)
    # --force (beside another graph of the same node names): no handshake, whose services would
    # answer for both graphs; the nodes bring themselves up.
    forced = Launcher(sc, tmp_path / 'forced', domain_id=1, force=True).processes(tmp_path / 'params.yaml')
    assert NAME not in [spec.name for spec, _ in forced]
    assert all(set(spec.env) == {KEY_ENV} for spec, _ in forced if spec.name not in ('recorder', 'viewer'))
    assert len({spec.env[KEY_ENV] for spec, _ in forced}) == 1      # one key for the run's processes


def test_in_a_run_with_a_key_only_the_runs_processes_change_a_nodes_state(graph_context, ros_domain, tmp_path,
                                                                          monkeypatch):
    """Issue 27: an axis process of a run with a key (as pmlsm launch starts it) judges each
    change_state by its caller, as the resets are. A manager that is not one of the run's
    (a ``ros2 lifecycle set`` from a shell) is answered no, the reason in the node's log,
    and the node stays as it was; ``pmlsm-lifecycle set`` joins with the key the launcher
    leaves for its user and is obeyed, and so is a manager announced under the key; a
    ``get`` answers anyone."""
    import secrets

    from pmlsm_msgs_py.runtime import domains, writers
    from pmlsm_msgs_py.core.graph_params import KEY_ENV
    from pmlsm_msgs_py.runtime.writer_services import REFUSED
    from pmlsm_msgs_py.runtime.writers import RunWriters
    _, params = graph_context
    key = secrets.token_bytes(32)
    monkeypatch.setenv('PMLSM_DOMAIN_LOCK_DIR', str(tmp_path))
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PMLSM_LIFECYCLE='managed')
    executable = Path(sys.prefix) / 'lib' / 'pmlsm_axis' / 'axis_node'
    node_log = open(tmp_path / 'axis1.log', 'wb')
    proc = subprocess.Popen([str(executable), '--ros-args', '--params-file', str(params), '-r', '__node:=axis1'],
                            env={**env, KEY_ENV: key.hex()}, stdout=node_log, stderr=subprocess.STDOUT)
    node_log.close()
    contexts = []
    try:
        def manager_of(name: str, judge: RunWriters | None) -> LifecycleManager:
            ctx = Context()
            rclpy.init(context=ctx, domain_id=ros_domain)
            contexts.append(ctx)
            node = rclpy.create_node(name, context=ctx)
            if judge is not None:
                writers.join_run(node, judge)
            return LifecycleManager(node, timeout_s=20.0)

        stranger = manager_of('lifecycle_test_stranger', None)
        assert stranger.wait_for(['axis1'], 60.0) == []
        assert stranger.get('axis1') == 'unconfigured'
        assert not stranger.set('axis1', 'configure')
        why = stranger.why('axis1', 'configure', wait_s=10.0)
        assert why.startswith(f'change_state refused: {REFUSED}'), why
        assert stranger.get('axis1') == 'unconfigured'
        domains.write_run_key(ros_domain, key.hex())
        done = subprocess.run([LIFECYCLE, 'set', 'axis1', 'configure'], env=env, capture_output=True, text=True,
                              timeout=60)
        assert done.returncode == 0 and done.stdout.strip() == 'configure: done; now inactive', done.stderr
        own = manager_of('lifecycle_test_own', RunWriters(key))
        assert own.wait_for(['axis1'], 60.0) == []
        assert own.set('axis1', 'activate') and own.get('axis1') == 'active'
        assert not stranger.set('axis1', 'deactivate') and stranger.get('axis1') == 'active'
        assert own.set('axis1', 'shutdown')
        assert proc.wait(timeout=30) == 0, (tmp_path / 'axis1.log').read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        domains.remove_run_key(ros_domain, key.hex())
        for ctx in contexts:
            rclpy.shutdown(context=ctx)
            ctx.destroy()


def test_a_manager_of_the_run_waits_until_its_announcement_reached_every_node(ros_domain):
    """Before its first change_state, a manager that joined a run waits until its
    announcement has matched a reader on every node; alone on the domain it says how far it
    got, and a manager outside any run does not wait."""
    import secrets

    from pmlsm_msgs_py.runtime import writers
    from pmlsm_msgs_py.runtime.writers import RunWriters
    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    try:
        plain = LifecycleManager(rclpy.create_node('lifecycle_test_plain', context=ctx))
        started = time.monotonic()
        plain.wait_announced(3, 5.0)                     # no run: returns at once
        assert time.monotonic() - started < 1.0
        node = rclpy.create_node('lifecycle_test_joined', context=ctx)
        writers.join_run(node, RunWriters(secrets.token_bytes(32)))
        joined = LifecycleManager(node)
        with pytest.raises(lifecycle.LifecycleError, match="announcement reached 0 of 3 nodes within 0.5 s"):
            joined.wait_announced(3, 0.5)
        reader = rclpy.create_node('lifecycle_test_reader', context=ctx)
        writers.join_run(reader, RunWriters(secrets.token_bytes(32)))
        writers.read_announcements(reader)               # one node's reader of the announcements
        joined.wait_announced(1, 10.0)
    finally:
        rclpy.shutdown(context=ctx)
        ctx.destroy()
