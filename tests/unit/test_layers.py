"""The layers hold: what each module pulls in when imported alone (a fresh interpreter).

* the plant (motors, plant, loads, drives) imports no controller package and no rclpy;
* the control maths, the estimator, the fuzzy system and the metrics import no rclpy;
* the engine and the scenario import no rclpy and no ROS message package (they run where
  no ROS is installed, e.g. on a Dask worker), and of the contract package only its pure
  layer (the field declarations, the supervision time-outs, the quick stop, the sample
  protocol's rules);
* the nodes import no bench code, and the sim no controller package;
* the contract package's layers (core, contract, runtime, recording, cli) load only the
  layers before them; the bench library (``pmlsm_sim.bench``) loads no command, no fault
  case and no viewer; the commands load the fault suite only for ``pmlsm faults``, and the
  command line no ROS until a command needs it.

``tools/structure_lint.py`` checks the same on the source (every import, those inside
functions too); these tests check what an interpreter actually loads.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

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
                                    'pmlsm_msgs_py.core.protocol', 'pmlsm_msgs_py.core.quickstop'])
def test_the_pure_parts_import_no_ros(module):
    loaded = imported_by(module)
    assert not loaded & set(ROS), sorted(loaded & set(ROS))


#: The contract package's pure layer (``pmlsm_msgs_py.core``): declarations and rules every
#: package shares, with no rclpy and no message type. Its other layers (the contract's
#: messages, the node runtime, recording, the command line) are not for the engine, the
#: scenario or the plant.
def in_core(module: str) -> bool:
    return module in ('pmlsm_msgs_py', 'pmlsm_msgs_py.core') or module.startswith('pmlsm_msgs_py.core.')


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
    outside = sorted(m for m in contract_modules(module) if not in_core(m))
    assert not outside, outside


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


#: pmlsm_msgs_py by layer, in order (tools/structure_lint.py checks the source the same way):
#: a module loads its own layer and the layers before it, never a later one.
CONTRACT_LAYERS = ('core', 'contract', 'runtime', 'recording', 'cli')
SRC = Path(__file__).resolve().parents[2] / 'src'


def package_modules(package: str) -> list[str]:
    """The dotted names of every module of ``package`` (a subpackage too), from the source tree."""
    top = package.split('.')[0]
    base = SRC / top / Path(*package.split('.'))
    names = []
    for path in sorted(base.rglob('*.py')):
        parts = path.relative_to(SRC / top).with_suffix('').parts
        names.append('.'.join(parts[:-1] if parts[-1] == '__init__' else parts))
    return names


def layer_of(module: str) -> int:
    sub = module.split('.')[1] if '.' in module else 'core'
    return CONTRACT_LAYERS.index(sub) if sub in CONTRACT_LAYERS else 0


@pytest.mark.parametrize('module', package_modules('pmlsm_msgs_py'))
def test_each_layer_of_the_contract_package_loads_only_the_layers_before_it(module):
    later = sorted(m for m in contract_modules(module) if layer_of(m) > layer_of(module))
    assert not later, f'{module} (layer {CONTRACT_LAYERS[layer_of(module)]}) loads {later}'


def sim_modules(module: str) -> set[str]:
    """The pmlsm_sim modules importing ``module`` loads (a fresh interpreter)."""
    code = (f'import json, sys; import {module}; '
            'print(json.dumps(sorted(m for m in sys.modules if m.split(".")[0] == "pmlsm_sim")))')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True, timeout=120)
    return set(json.loads(out.stdout))


@pytest.mark.parametrize('module', package_modules('pmlsm_sim.bench'))
def test_the_bench_library_loads_no_command_no_fault_case_and_no_viewer(module):
    loaded = sim_modules(module)
    apart = sorted(m for m in loaded if m.split('.')[:2] in (['pmlsm_sim', 'commands'], ['pmlsm_sim', 'faults'],
                                                              ['pmlsm_sim', 'view']))
    assert not apart, apart


@pytest.mark.parametrize('module', ['pmlsm_sim.commands.cli', 'pmlsm_sim.commands.launch', 'pmlsm_sim.commands.api'])
def test_the_commands_load_the_fault_suite_only_for_pmlsm_faults(module):
    assert not [m for m in sim_modules(module) if m.startswith('pmlsm_sim.faults')]


def test_the_engine_commands_load_no_ros():
    """``pmlsm run``/``compare``/``sweep`` need no ROS: the command line loads rclpy only for a
    command that talks to a graph (an import deferred in the command's function)."""
    loaded = imported_by('pmlsm_sim.commands.cli')
    assert not loaded & set(ROS), sorted(loaded & set(ROS))


def test_drive_side_loads_no_simulation():
    """The drive side (:mod:`pmlsm_sim.drive_side`: its node, faults, deadlines and the
    ``Drives`` protocol) runs over any drives, so it loads none of the simulated cabinet and
    no controller: a bridge to real drives builds on it without the plant."""
    code = ('import json, sys; import pmlsm_sim.drive_side.node; '
            'print(json.dumps(sorted(m for m in sys.modules if m.startswith("pmlsm"))))')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True, timeout=120)
    loaded = set(json.loads(out.stdout))
    simulation = {f'pmlsm_sim.{m}' for m in ('plant', 'drives', 'cabinet', 'encoder', 'loads', 'motors', 'sim_node')}
    assert not loaded & simulation, sorted(loaded & simulation)
    assert not {m for m in loaded if m.split('.')[0] in CONTROLLERS or m.startswith('pmlsm_sim.bench')}
    assert 'pmlsm_sim.drive_side.node' in loaded      # the check saw the module itself
