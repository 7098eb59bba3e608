"""The layers hold: what each module pulls in when imported alone (a fresh interpreter).

* the plant (motors, plant, loads, drives) imports no controller package and no rclpy;
* the control maths, the estimator, the fuzzy system and the metrics import no rclpy;
* the engine and the scenario import no rclpy and no ROS message package (they run where
  no ROS is installed, e.g. on a Dask worker), and of the contract package only its pure
  layer (the field declarations, the supervision time-outs, the quick stop, the sample
  protocol's rules);
* the nodes import no bench code, and the sim no controller package.
"""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

CONTROLLERS = ('pmlsm_axis', 'pmlsm_coordinator', 'pmlsm_identification')
ROS = ('rclpy', 'sensor_msgs', 'geometry_msgs', 'trajectory_msgs', 'diagnostic_msgs', 'rosgraph_msgs', 'std_srvs')


def imported_by(module: str) -> set[str]:
    """The top-level packages (and pmlsm_sim.bench modules) importing ``module`` loads."""
    code = (f'import json, sys; import {module}; '
            'print(json.dumps(sorted({m if m.startswith("pmlsm_sim.bench") else m.split(".")[0] '
            'for m in sys.modules})))')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True, timeout=120)
    return set(json.loads(out.stdout))


@pytest.mark.parametrize('module', ['pmlsm_sim.motors', 'pmlsm_sim.plant', 'pmlsm_sim.loads', 'pmlsm_sim.drives',
                                    'pmlsm_sim.cabinet'])
def test_the_plant_imports_no_controller_and_no_ros(module):
    loaded = imported_by(module)
    assert not loaded & set(CONTROLLERS), sorted(loaded & set(CONTROLLERS))
    assert not loaded & set(ROS), sorted(loaded & set(ROS))


@pytest.mark.parametrize('module', ['pmlsm_axis.axis', 'pmlsm_coordinator.coupling', 'pmlsm_coordinator.fuzzy',
                                    'pmlsm_coordinator.metrics', 'pmlsm_identification.identifier',
                                    'pmlsm_msgs_py.protocol', 'pmlsm_msgs_py.quickstop'])
def test_the_pure_parts_import_no_ros(module):
    loaded = imported_by(module)
    assert not loaded & set(ROS), sorted(loaded & set(ROS))


#: The contract package's pure layer: declarations and rules every package shares, with no
#: rclpy and no message type. Its ROS layer (views, topics, runtime, intra, the bag) is not
#: for the engine, the scenario or the plant.
PURE_CONTRACT = {'pmlsm_msgs_py', 'pmlsm_msgs_py.spec', 'pmlsm_msgs_py.supervision', 'pmlsm_msgs_py.quickstop',
                 'pmlsm_msgs_py.protocol', 'pmlsm_msgs_py.graph_params',
                 'pmlsm_msgs_py.dds_profiles',     # the package's import names the profiles file (stdlib only)
                 'pmlsm_msgs_py.errors'}           # the one base of the project's errors (stdlib only)


def contract_modules(module: str) -> set[str]:
    """The pmlsm_msgs_py modules importing ``module`` loads (a fresh interpreter)."""
    code = (f'import json, sys; import {module}; '
            'print(json.dumps(sorted(m for m in sys.modules if m.split(".")[0] == "pmlsm_msgs_py")))')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True, timeout=120)
    return set(json.loads(out.stdout))


@pytest.mark.parametrize('module', ['pmlsm_sim.bench.engine', 'pmlsm_sim.bench.scenario', 'pmlsm_sim.drives',
                                    'pmlsm_sim.cabinet'])
def test_the_engine_the_scenario_and_the_plant_import_no_ros_and_only_the_pure_contract(module):
    loaded = imported_by(module)
    assert not loaded & set(ROS), sorted(loaded & set(ROS))
    assert contract_modules(module) <= PURE_CONTRACT, sorted(contract_modules(module) - PURE_CONTRACT)


@pytest.mark.parametrize('module', ['pmlsm_axis.axis_node', 'pmlsm_coordinator.coordinator_node',
                                    'pmlsm_identification.identifier_node'])
def test_the_nodes_import_no_bench_code(module):
    loaded = imported_by(module)
    assert not {m for m in loaded if m.startswith('pmlsm_sim')}, sorted(m for m in loaded if m.startswith('pmlsm_sim'))


def test_sim_node_imports_no_bench_code_and_no_controller():
    """The sim takes its cabinet as parameters (:mod:`pmlsm_sim.cabinet`), not the scenario."""
    loaded = imported_by('pmlsm_sim.sim_node')
    assert not {m for m in loaded if m.startswith('pmlsm_sim.bench')}, sorted(m for m in loaded
                                                                           if m.startswith('pmlsm_sim.bench'))
    assert not loaded & set(CONTROLLERS), sorted(loaded & set(CONTROLLERS))
