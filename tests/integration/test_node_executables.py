"""The node executables as ``ros2 run`` starts them (``<prefix>/lib/<package>/<executable>``)."""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

LIB = Path(sys.prefix) / 'lib'
NODES = [('pmlsm_axis', 'axis_node', 'one motor\'s position loop'),
         ('pmlsm_sim', 'sim_node', 'the simulated drives and motors of a scenario'),
         ('pmlsm_sim', 'drive_bridge', 'the drive side of the graph over CiA 402 drives on CANopen'),
         ('pmlsm_coordinator', 'coordinator_node', 'reference, synergistic errors, compensation'),
         ('pmlsm_identification', 'identifier_node', 'online M and B of every mover')]


@pytest.mark.timeout(120)
@pytest.mark.parametrize('package,executable,what', NODES, ids=[n[1] for n in NODES])
def test_help_prints_the_usage_and_starts_nothing(package, executable, what, ros_domain):
    """Issue 29: ``ros2 run pmlsm_axis axis_node --help`` started the node, and ``sim_node
    --help`` exited 3 after 60 s waiting for a graph. Now it prints the usage, what the node
    is and where its parameters are described, and exits 0 at once (no ROS context)."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(ros_domain))
    path = LIB / package / executable
    assert path.is_file(), f'{path}: not installed'
    for args in (['--help'], ['-h', '--ros-args', '-p', 'axis:=axis2']):
        start = time.monotonic()
        done = subprocess.run([str(path), *args], env=env, capture_output=True, text=True, timeout=60)
        took = time.monotonic() - start
        assert done.returncode == 0, done.stderr
        assert done.stdout.startswith(f'usage: {executable} [-h] [--ros-args'), done.stdout
        assert what in done.stdout and 'doc/parameter-reference.md' in done.stdout, done.stdout
        assert done.stderr == '', done.stderr
        print(f'{executable} {" ".join(args)}: exit 0 after {took:.1f} s')
