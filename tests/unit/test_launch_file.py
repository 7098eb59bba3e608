"""The ROS 2 launch file (src/pmlsm_sim/launch/bench.launch.py) without a ROS 2 install:
`launch` and `launch_ros` are not on PyPI, so the test gives the file stand-ins of the few
names it uses and runs its graph function as `ros2 launch` would. It starts the graph
`pmlsm launch` starts, and like it refuses a domain on which another graph runs."""
from __future__ import annotations

import importlib.util
import sys
import types
from pathlib import Path

import pytest

from pmlsm_msgs_py.runtime.domains import RunLock

LAUNCH_FILE = Path(__file__).resolve().parents[2] / 'src' / 'pmlsm_sim' / 'launch' / 'bench.launch.py'


class _Configuration:
    def __init__(self, name: str) -> None:
        self.name = name

    def perform(self, context) -> str:
        return context[self.name]


class _Recorded:
    def __init__(self, *args, **kwargs) -> None:
        self.args, self.kwargs = args, kwargs


@pytest.fixture
def launch_file(monkeypatch):
    """The launch file's module, imported with stand-ins for launch and launch_ros."""
    fakes = {'launch': types.ModuleType('launch'), 'launch.actions': types.ModuleType('launch.actions'),
             'launch.substitutions': types.ModuleType('launch.substitutions'),
             'launch_ros': types.ModuleType('launch_ros'), 'launch_ros.actions': types.ModuleType('launch_ros.actions')}
    fakes['launch'].LaunchDescription = _Recorded
    for name in ('DeclareLaunchArgument', 'OpaqueFunction', 'Shutdown'):
        setattr(fakes['launch.actions'], name, _Recorded)
    fakes['launch.substitutions'].LaunchConfiguration = _Configuration
    fakes['launch_ros.actions'].Node = _Recorded
    for name, module in fakes.items():
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location('bench_launch_under_test', LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    yield module
    for launcher in module._LAUNCHERS:
        launcher.release_domain()


def _context(out: Path, composed: str) -> dict:
    return {'scenario': 'paper-noload-vgacc', 'out': str(out), 'mode': 'lockstep', 'composed': composed,
            'record': 'false', 'duration': '0.5', 'axes': '', 'seed': '', 'params_file': ''}


def test_the_launch_file_starts_the_graph_of_pmlsm_launch_and_holds_the_run_lock(launch_file, tmp_path,
                                                                                   ros_domain, monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(ros_domain))
    actions = launch_file._graph(_context(tmp_path / 'run', 'true'))
    assert [a.kwargs['executable'] for a in actions] == ['composed', 'pmlsm-lifecycle']
    composed, start = actions
    env = composed.kwargs['additional_env']
    assert env == {'PMLSM_LIFECYCLE': 'managed', 'PMLSM_RUN_KEY': env['PMLSM_RUN_KEY']}   # nodes wait for the start
    assert len(bytes.fromhex(env['PMLSM_RUN_KEY'])) == 32          # and announce themselves under the run's key
    # the manager is one of the run's processes (the nodes judge change_state by caller)
    assert start.kwargs['additional_env'] == {'PMLSM_RUN_KEY': env['PMLSM_RUN_KEY']}
    assert start.kwargs['arguments'] == ['up', 'sim', 'axis1', 'axis2', 'axis3', 'identifier', 'coordinator',
                                         '--starts-motion', 'sim']
    stop_if_failed = start.kwargs['on_exit']
    assert stop_if_failed(types.SimpleNamespace(returncode=0), None) is None
    (shutdown,) = stop_if_failed(types.SimpleNamespace(returncode=1), None)
    assert 'did not start' in shutdown.kwargs['reason'] and 'status 1' in shutdown.kwargs['reason']
    assert (tmp_path / 'run' / 'params.yaml').exists()
    with pytest.raises(Exception, match=f'ROS_DOMAIN_ID={ros_domain} is in use by another run'):
        RunLock(ros_domain)                   # held while the launch runs


def test_the_launch_file_refuses_a_domain_another_graph_holds(launch_file, tmp_path, ros_domain, monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(ros_domain))
    other = RunLock(ros_domain, 'pmlsm launch of another graph')
    try:
        with pytest.raises(RuntimeError, match=f'ROS_DOMAIN_ID={ros_domain} is in use by another run '
                                               r'\(pid \d+, pmlsm launch of another graph'):
            launch_file._graph(_context(tmp_path / 'run', 'false'))
    finally:
        other.release()
    assert not (tmp_path / 'run' / 'params.yaml').exists()     # nothing written for a refused start
