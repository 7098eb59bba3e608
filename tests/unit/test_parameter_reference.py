"""doc/parameter-reference.md is what the nodes' declarations generate, and every
parameter a node declares comes from one declaration (no node writes a range of its own for
a field that a config dataclass declares)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def test_the_parameter_reference_is_not_stale():
    """Regenerate: python -m pmlsm_sim.commands.paramdoc > doc/parameter-reference.md"""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    out = subprocess.run([sys.executable, '-m', 'pmlsm_sim.commands.paramdoc'], capture_output=True, text=True,
                         env=env, timeout=300, check=True).stdout
    assert (ROOT / 'doc' / 'parameter-reference.md').read_text() == out


def test_the_nodes_declare_the_config_fields_from_their_declarations():
    """Every ``group.field`` row of the page has the description and range of its field's
    declaration, and is live exactly when the declaration says so."""
    from pmlsm_sim.bench.params import _parameter_groups
    from pmlsm_msgs_py.core import spec
    rows = {}
    for line in (ROOT / 'doc' / 'parameter-reference.md').read_text().splitlines():
        if line.startswith('| `'):
            cells = [c.strip() for c in line.strip('|').split(' | ')]
            rows.setdefault(cells[0].strip('`'), cells)
    checked = 0
    for group, cls in _parameter_groups().items():
        for name, (declared, _) in spec.specs(cls).items():
            row = rows.get(f'{group}.{name}')
            if row is None:
                continue
            checked += 1
            assert (row[4] == 'yes') == declared.live, (group, name)
            assert row[5].replace('\\|', '|') == spec.descriptions(cls)[name], (group, name)
    assert checked >= 40, checked


@pytest.mark.parametrize('text', ['0e5123456789', '1e3', '123', '1.5', '.inf', 'nan', 'true', 'on', 'no', '0x1f',
                                  '', 'axis1', 'r0e5123', 'lockstep'])
def test_params_yaml_keeps_every_string_a_string_for_rcl(tmp_path, text):
    """rcl's parameter file parser types plain scalars by its own rules: a run id of hex
    digits such as 0e5123456789 was the double 0.0 to it, and the sim refused to start."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    from pmlsm_msgs_py.runtime.domains import claim_domain
    from pmlsm_sim.bench.params import dump_yaml
    path = tmp_path / 'params.yaml'
    path.write_text(dump_yaml({'probe': {'ros__parameters': {'run_id': text, 'axes': [text, 'axis2']}}}))
    with claim_domain(1, 99) as claim:
        ctx = Context()
        rclpy.init(context=ctx, domain_id=claim.domain_id, args=['--ros-args', '--params-file', str(path)])
        try:
            node = Node('probe', context=ctx, automatically_declare_parameters_from_overrides=True)
            assert node.get_parameter('run_id').value == text
            assert list(node.get_parameter('axes').value) == [text, 'axis2']
            node.destroy_node()
        finally:
            rclpy.shutdown(context=ctx)


def test_a_nodes_parameter_groups_are_its_config_classes_own_config_fields():
    """The groups an axis and the coordinator declare (``smc.damping``) come from one list:
    the fields of AxisConfig / CoordinatorConfig that are configurations of their own
    (``spec.groups``), in declaration order; the launcher's checks and the engine take
    theirs from the same."""
    from pmlsm_axis.axis import AxisConfig
    from pmlsm_axis.limits import SoftLimitConfig
    from pmlsm_axis.monitor import FollowingErrorConfig
    from pmlsm_axis.observer import ObserverConfig
    from pmlsm_axis.pid import PidGains
    from pmlsm_axis.smc import SmcGains
    from pmlsm_coordinator.coupling import CoordinatorConfig, CouplingPid, EstimateBounds
    from pmlsm_coordinator.fuzzy import FuzzyScheduleConfig
    from pmlsm_coordinator.profile import SyncConfig
    from pmlsm_identification.identifier import IdentifierConfig
    from pmlsm_msgs_py.core import spec
    from pmlsm_msgs_py.core.quickstop import QuickStopConfig
    from pmlsm_sim.bench.params import ENGINE_GROUPS, _parameter_groups
    assert list(spec.groups(AxisConfig).items()) == [
        ('observer', ObserverConfig), ('smc', SmcGains), ('pid', PidGains), ('soft_limits', SoftLimitConfig),
        ('following_error', FollowingErrorConfig), ('quick_stop', QuickStopConfig)]
    assert list(spec.groups(CoordinatorConfig).items()) == [
        ('coupling', CouplingPid), ('fuzzy', FuzzyScheduleConfig), ('estimate_bounds', EstimateBounds),
        ('sync', SyncConfig)]
    assert spec.groups(SmcGains) == {}                       # a config of plain fields has none
    assert _parameter_groups() == {**spec.groups(AxisConfig), **spec.groups(CoordinatorConfig),
                                   'identification': IdentifierConfig}
    assert ENGINE_GROUPS['axis'] == ('observer', 'smc', 'pid', 'soft_limits', 'following_error')
    assert ENGINE_GROUPS['coordinator'] == ('coupling', 'fuzzy', 'estimate_bounds', 'sync')
