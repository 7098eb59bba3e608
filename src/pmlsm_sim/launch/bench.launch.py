"""The bench's graph under ``ros2 launch`` (a full ROS 2 install), as ``pmlsm launch`` starts it.

    ros2 launch pmlsm_sim bench.launch.py scenario:=paper-noload-vgacc composed:=false
    ros2 launch pmlsm_sim bench.launch.py scenario:=my.yaml mode:=realtime record:=true out:=runs/x

Arguments: ``scenario`` (a shipped name or a YAML file), ``out`` (run directory; default
runs/<scenario name>-ros), ``mode`` (lockstep | realtime), ``composed`` (true: every node in
one process), ``record`` (true: an MCAP bag in <out>/bag, in-process when composed),
``duration`` / ``axes`` / ``seed`` (override the scenario's), ``params_file`` (merged over
the generated parameters). The scenario and the parameter file are validated as by
``pmlsm launch``: a refused one stops the launch with its one-line reason; so does a domain
on which another graph runs (the run lock and the look for other nodes of ``pmlsm launch``;
the lock is held until the launch ends). The nodes start by lifecycle handshake: the node
processes wait, unconfigured, for the ``lifecycle`` process (``pmlsm-lifecycle up``), which
configures every node, activates every node but the sim, then the sim (a node that refuses
its parameters ends the launch; its log says why). The nodes write
their traces and summaries into ``out``; ``pmlsm launch`` also merges them into metrics.json.
Discovery stays as the environment sets it: export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
and a ROS_DOMAIN_ID of your own.
"""
from __future__ import annotations

import atexit
import os
from pathlib import Path

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

ARGUMENTS = {'scenario': ('paper-noload-vgacc', 'shipped scenario name or YAML file'),
             'out': ('', 'run directory (default runs/<scenario name>-ros)'),
             'mode': ('lockstep', 'lockstep or realtime'),
             'composed': ('false', 'true: every node in one process'),
             'record': ('false', 'true: record every topic into <out>/bag'),
             'duration': ('', 'simulated duration, s (default: the scenario\'s)'),
             'axes': ('', 'number of axes (default: the scenario\'s)'),
             'seed': ('', 'seed of the random loads (default: the scenario\'s)'),
             'params_file': ('', 'ROS parameter file merged over the generated one')}


#: The launchers of this launch process (each holds its domain's run lock until the process ends).
_LAUNCHERS: list = []


def _graph(context, *args, **kwargs):
    from pmlsm_sim.commands.launch import LIFECYCLE, LaunchError, Launcher
    from pmlsm_sim.bench.outdir import default_out, prepare_out
    from pmlsm_sim.bench.scenario import load_scenario

    def value(name: str) -> str:
        return LaunchConfiguration(name).perform(context).strip()

    def number(name: str, kind: type):
        return kind(value(name)) if value(name) else None

    def flag(name: str) -> bool:
        return value(name).lower() in ('true', '1', 'yes', 'on')

    sc = load_scenario(value('scenario'), {'duration_s': number('duration', float), 'axes': number('axes', int),
                                           'seed': number('seed', int)})
    out = prepare_out(Path(value('out')) if value('out') else default_out(sc.name, '-ros'))
    launcher = Launcher(sc, out.resolve(), value('mode'), flag('composed'),
                        domain_id=int(os.environ.get('ROS_DOMAIN_ID') or 0), record=flag('record'),
                        params_override=Path(value('params_file')) if value('params_file') else None)
    try:
        params_file = launcher.begin()        # the run lock and the domain look, as pmlsm launch
    except LaunchError as exc:
        raise RuntimeError(str(exc)) from None
    _LAUNCHERS.append(launcher)               # its run lock lives as long as this launch
    atexit.register(launcher.release_domain)  # and the key it leaves for its user's tools goes with it
    actions = []
    for spec, extra in launcher.processes(params_file):
        if spec.name in ('sim', 'composed'):
            on_exit = Shutdown(reason=f'{spec.name} finished')
        elif spec.name == LIFECYCLE:          # the start: it exits 0 once the sim is active
            on_exit = _stop_if_the_start_failed
        else:
            on_exit = None
        actions.append(Node(package=spec.package, executable=spec.executable, arguments=extra, output='log',
                            additional_env=spec.env, on_exit=on_exit))
    return actions


def _stop_if_the_start_failed(event, context):
    """The lifecycle start refused (a node refused its parameters, or did not come): the
    launch ends, with the process's last line as the reason (its log has the node's)."""
    if event.returncode != 0:
        return [Shutdown(reason=f'the graph did not start (lifecycle exited with status {event.returncode}; '
                                'its log names the node and its reason)')]
    return None


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([*(DeclareLaunchArgument(name, default_value=default, description=text)
                                for name, (default, text) in ARGUMENTS.items()),
                              OpaqueFunction(function=_graph)])
