"""The scenario as the graph's ROS parameters: ``params.yaml`` for every node, and the
checks of a ``--params-file`` merged over it (one source: the config declarations,
:mod:`pmlsm_msgs_py.core.spec`, and the scenario's sections).
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import yaml

from pmlsm_axis.axis import AxisConfig
from pmlsm_axis.limits import SoftLimitConfig
from pmlsm_coordinator.coupling import CoordinatorConfig
from pmlsm_identification.identifier import IdentifierConfig
from pmlsm_msgs_py.core.spec import check_value, groups, specs
from pmlsm_msgs_py.core.supervision import Supervision
from pmlsm_sim.bench.engine import axis_configs
from pmlsm_sim.bench.errors import InputError, ScenarioError
from pmlsm_sim.bench.scenario import Scenario, check_soft_limits, scenario_from_dict
from pmlsm_sim.bench.yamlfile import read_yaml
from pmlsm_sim.cabinet import cabinet_parameters

class _NoAliasDumper(yaml.SafeDumper):
    """rcl's parameter file parser refuses YAML anchors and aliases, and types a plain scalar
    by its own rules (``0e5123``, a run id's hex digits, is the double 0.0 to it; so are
    ``Infinity`` and ``0x1p3``): every string value is written quoted, which both readers
    take as a string."""

    def ignore_aliases(self, data: object) -> bool:
        return True

    def represent_mapping(self, tag, mapping, flow_style=None):   # noqa: ANN001 - PyYAML's signature
        node = super().represent_mapping(tag, mapping, flow_style)
        for key, _ in node.value:                                   # keys stay plain: they are names
            if isinstance(key, yaml.ScalarNode) and key.tag == 'tag:yaml.org,2002:str':
                key.style = None
        return node


def _represent_str(dumper: yaml.SafeDumper, value: str) -> yaml.ScalarNode:
    return dumper.represent_scalar('tag:yaml.org,2002:str', value, style="'")


_NoAliasDumper.add_representer(str, _represent_str)


def dump_yaml(data: object) -> str:
    return yaml.dump(data, Dumper=_NoAliasDumper, sort_keys=False)


def _plain(value: object) -> object:
    if isinstance(value, tuple):
        return list(value)
    return value


def _section(config: object, skip: tuple[str, ...] = ()) -> dict:
    return {k: _plain(v) for k, v in dataclasses.asdict(config).items() if k not in skip and not isinstance(v, tuple)}


def _nested(flat: dict[str, object]) -> dict:
    """``{'a.b': 1}`` as ``{'a': {'b': 1}}`` (how a ROS parameter file groups dotted names)."""
    out: dict = {}
    for name, value in flat.items():
        *groups, leaf = name.split('.')
        node = out
        for g in groups:
            node = node.setdefault(g, {})
        node[leaf] = value
    return out


def sim_parameters(sc: Scenario) -> dict[str, object]:
    """The sim node's parameters that come from the scenario (flat names): the sample time,
    the run length and the drive cabinet (:mod:`pmlsm_sim.cabinet`)."""
    return {'sample_time_s': sc.sample_time_s, 'run_samples': int(round(sc.duration_s / sc.sample_time_s)),
            **cabinet_parameters(sc.cabinet())}


def recorded_topics(sc: Scenario) -> list[str]:
    """Every topic of the graph (what ``--record`` records)."""
    # deferred: the contract layer (rclpy's QoS): the library loads only the core
    from pmlsm_msgs_py.contract import topics
    return topics.graph_topics(sc.axis_names)


def node_parameters(sc: Scenario, out: Path, mode: str, record: bool = False,
                    monitors: int = 0, run_id: str = '') -> dict:
    """The ROS parameter file (as a dict) of every node of the graph for scenario ``sc``;
    with ``record`` the sim also waits for the recorder before moving, and for ``monitors``
    more subscribers of the drive state. ``run_id``: the id every node sends and requires
    in its messages (:mod:`pmlsm_msgs_py.core.protocol`)."""
    sim_time = mode == 'lockstep'
    names = sc.axis_names
    n_samples = int(round(sc.duration_s / sc.sample_time_s))
    nominal_mass = [m.mass_kg for m in sc.nominal_motors]
    nominal_friction = [m.viscous_friction_Nspm for m in sc.nominal_motors]
    sup = sc.supervision
    params = {'sim': {'ros__parameters': {'mode': mode, 'output_dir': str(out),
                                          'extra_subscribers': 1 if record else 0,
                                          'extra_state_subscribers': int(monitors),
                                          'watchdog_samples': sup.watchdog_samples,
                                          'lockstep_timeout_s': float(sup.lockstep_timeout_s),
                                          'quick_stop': _section(sc.quick_stop),
                                          **_nested(sim_parameters(sc))}}}
    ref = dict(sc.reference)
    reference = {k: (float(v) if k != 'kind' else v) for k, v in ref.items()}
    nested = ('smc', 'pid', 'soft_limits', 'following_error', 'quick_stop', 'observer')
    for name, cfg in zip(names, axis_configs(sc)):
        params[name] = {'ros__parameters': {
            'axis': name, 'mode': mode, 'sample_time_s': sc.sample_time_s, 'use_sim_time': sim_time,
            'output_dir': str(out), 'coordinator_timeout_samples': sup.coordinator_timeout_samples,
            'coordinator_timeout_s': float(sup.coordinator_timeout_s), 'reference': reference,
            **_section(cfg, nested), **{key: _section(getattr(cfg, key)) for key in nested}}}
    params['identifier'] = {'ros__parameters': {
        'axes': names, 'mode': mode, 'use_sim_time': sim_time, 'nominal_mass_kg': nominal_mass,
        'nominal_friction_Nspm': nominal_friction, 'identification': _section(sc.identification),
        'output_dir': str(out)}}
    params['coordinator'] = {'ros__parameters': {
        'axes': names, 'mode': mode, 'use_sim_time': sim_time, 'sample_time_s': sc.sample_time_s,
        'strategy': sc.strategy, 'run_samples': n_samples, 'output_dir': str(out),
        'nominal_mass_kg': nominal_mass, 'nominal_friction_Nspm': nominal_friction,
        'reference': reference, 'coupling': _section(sc.coupling), 'fuzzy': _section(sc.fuzzy),
        'estimate_bounds': _section(sc.estimate_bounds), 'sync': _section(sc.sync),
        'force_limit_N': [m.force_constant_NpA * m.peak_current_A for m in sc.nominal_motors],
        'estimates_timeout_samples': sup.estimates_timeout_samples,
        'estimates_timeout_s': float(sup.estimates_timeout_s)}}
    for node in params.values():
        node['ros__parameters']['run_id'] = run_id
    return params


def _parameter_groups() -> dict[str, type]:
    """The nodes' parameter groups that are one config dataclass each (``group.field``), as the
    nodes declare them: an axis's (``AxisConfig``'s, the sim's ``quick_stop`` among them), the
    coordinator's (``CoordinatorConfig``'s), and the identifier's ``identification``."""
    return {**groups(AxisConfig), **groups(CoordinatorConfig), 'identification': IdentifierConfig}


#: The parameters the launcher gives every node from its own options, the same for all:
#: a parameter file that changed them for one node would run a broken graph (another run's
#: id on one axis, the identifier's axes in another order, two modes, the sim's outputs
#: elsewhere: issue 27; an axis sampling at another period than the sim's, one node on
#: /clock in a real-time run). Name -> where it comes from.
LAUNCHER_OWNED = {'run_id': 'a new id per run', 'mode': '--mode', 'axes': "the scenario's axes",
                  'output_dir': '--out', 'sample_time_s': "the scenario's sample_time_s",
                  'use_sim_time': '--mode: lockstep runs on /clock, real time on the wall clock',
                  'run_samples': "the scenario's duration_s / sample_time_s (--duration)",
                  'axis': "the axis node's name"}
#: The same, for fields inside a group: (group, field) -> where it comes from.
LAUNCHER_OWNED_FIELDS = {('identification', 'sample_time_s'): "the scenario's sample_time_s"}


def read_parameter_file(path: Path, nodes: list[str] | None = None) -> dict:
    """A user's ROS parameter file, read and checked before anything starts.

    File-level faults (not UTF-8, not YAML, duplicate keys, too deep) and values outside the
    declared range of their field (:mod:`pmlsm_msgs_py.core.spec`: the ``smc.*``, ``coupling.*``,
    ... groups and the supervision time-outs) raise InputError naming the file and the
    parameter, and so do a node that is not in ``nodes``, a non-finite ``reference.*`` and a
    parameter the launcher sets for every node alike (:data:`LAUNCHER_OWNED`).
    An integer given for a declared float (``damping: 2``) is made a float, as ROS would
    refuse its type. Names the declarations do not cover are checked by the nodes at start-up.
    """
    data = read_yaml(path, 'parameter file')
    source = f'parameter file {path}'
    if not isinstance(data, dict):
        raise InputError(f'{source}: expected a mapping of node names to {{ros__parameters: {{...}}}}, got '
                         f'{type(data).__name__}')
    groups = _parameter_groups()
    for node, section in data.items():
        if nodes is not None and node not in nodes:
            raise InputError(f'{source}: {node!r}: no such node in this graph; nodes: {", ".join(nodes)}')
        if not (isinstance(section, dict) and isinstance(section.get('ros__parameters'), dict)):
            raise InputError(f'{source}: {node}: expected {{ros__parameters: {{...}}}}')
        parameters = section['ros__parameters']
        for key, value in parameters.items():
            if key in LAUNCHER_OWNED:
                raise InputError(f'{source}: {node}.{key}: set by pmlsm launch for every node alike '
                                 f'({LAUNCHER_OWNED[key]}); a parameter file cannot change it')
            if key in groups and isinstance(value, dict):
                declared = specs(groups[key])
                for name, item in value.items():
                    if (key, name) in LAUNCHER_OWNED_FIELDS:
                        raise InputError(f'{source}: {node}.{key}.{name}: set by pmlsm launch for every node alike '
                                         f'({LAUNCHER_OWNED_FIELDS[key, name]}); a parameter file cannot change it')
                    if name not in declared:
                        raise InputError(f'{source}: {node}.{key}.{name}: unknown parameter; allowed: '
                                         f'{", ".join(declared)}')
                    spec, kind = declared[name]
                    value[name] = _ros_typed(check_value(spec, kind, f'{source}: {node}.{key}.{name}', item,
                                                         InputError), kind)
            elif key == 'reference' and isinstance(value, dict):
                for name, item in value.items():
                    if name != 'kind' and not (isinstance(item, (int, float)) and not isinstance(item, bool)
                                               and math.isfinite(item)):
                        raise InputError(f'{source}: {node}.reference.{name} = {item!r}: expected a finite number')
            elif key in specs(Supervision):
                spec, kind = specs(Supervision)[key]
                parameters[key] = _ros_typed(check_value(spec, kind, f'{source}: {node}.{key}', value, InputError),
                                             kind)
    return data


def _ros_typed(value: object, kind: object) -> object:
    """A declared float as a float (ROS parameters keep their type: 2 would be an INTEGER)."""
    return float(value) if kind is float and isinstance(value, int) and not isinstance(value, bool) else value


def check_merged_parameters(params: dict, source: str, sc: Scenario | None = None) -> None:
    """The rules that tie a group's fields together (``fuzzy.gain_min <= gain_max``, ...),
    on the parameters as the nodes will get them, before any node starts; with the scenario
    ``sc``, an axis's soft limits against its drives and start position as well (the rule the
    scenario's own obey, :func:`.scenario.check_soft_limits`)."""
    groups = _parameter_groups()
    for node, section in params.items():
        for key, value in section['ros__parameters'].items():
            cls = groups.get(key)
            if cls is None or not isinstance(value, dict):
                continue
            fields = {f.name for f in dataclasses.fields(cls)}
            try:
                config = cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in value.items() if k in fields})
                if cls is SoftLimitConfig and sc is not None:
                    check_soft_limits(config, sc, f'{node}.{key}')
            except (ValueError, TypeError, ScenarioError) as exc:
                raise InputError(f'{source}: {node}.{key}: {exc}' if not str(exc).startswith(f'{node}.{key}')
                                 else f'{source}: {exc}') from None


def merge_parameters(params: dict, override: object, source: str) -> dict:
    """``params`` with a user's parameter file merged over it (node by node, key by key).

    The file must map node names of this graph to ``{ros__parameters: {...}}``; anything else
    raises InputError naming the place. The values themselves are checked by the nodes at
    start-up (range, type, unknown names), which stop with an error naming the field.
    """
    if not isinstance(override, dict):
        raise InputError(f'{source}: expected a mapping of node names, got {type(override).__name__}')
    out = {k: {'ros__parameters': dict(v['ros__parameters'])} for k, v in params.items()}

    def merge(into: dict, extra: dict, path: str) -> None:
        for key, value in extra.items():
            if not isinstance(key, str):
                raise InputError(f'{source}: {path}{key!r}: parameter names are strings')
            if isinstance(value, dict):
                if not isinstance(into.get(key, {}), dict):
                    raise InputError(f'{source}: {path}{key}: a parameter, not a group')
                into[key] = dict(into.get(key, {}))
                merge(into[key], value, f'{path}{key}.')
            else:
                into[key] = value

    for node, section in override.items():
        if node not in out:
            raise InputError(f'{source}: {node!r}: no such node in this graph; nodes: {", ".join(out)}')
        if not isinstance(section, dict) or set(section) != {'ros__parameters'} or \
                not isinstance(section['ros__parameters'], dict):
            raise InputError(f'{source}: {node}: expected {{ros__parameters: {{...}}}}')
        merge(out[node]['ros__parameters'], section['ros__parameters'], f'{node}.')
    return out


#: The groups of a ROS parameter file the in-process engine takes, per node kind, as the
#: scenario sections of the same name (``pmlsm run --params-file``). Not an axis's
#: ``quick_stop``: the engine's scenario section also sets the drives' stop, the graph's axis
#: parameter only the axis's, so the same file would mean two things.
ENGINE_GROUPS = {'coordinator': tuple(groups(CoordinatorConfig)), 'identifier': ('identification',),
                 'axis': tuple(g for g in groups(AxisConfig) if g != 'quick_stop')}


def scenario_with_parameters(sc: Scenario, path: Path, overrides: dict | None = None) -> Scenario:
    """Scenario ``sc`` with the gains of a ROS parameter file (the one ``pmlsm tune`` writes,
    or one for ``pmlsm launch --params-file``) merged over its sections, for the engine.

    The file is checked as for the launcher (:func:`read_parameter_file`). The engine runs
    one configuration for every axis, so an axis group must be given alike to every axis
    node; parameters the engine has no use for (a node's mode, the sim's cabinet) are
    refused by name, as is anything a scenario would refuse.

    Raises:
        InputError: naming the file and the parameter.
    """
    source = f'parameter file {path}'
    data = read_parameter_file(path, ['sim', 'identifier', 'coordinator', *sc.axis_names])
    merged = dict(sc.source)
    per_axis: dict[str, dict[str, object]] = {}
    for node, section in data.items():
        kind = 'axis' if node in sc.axis_names else node
        allowed = ENGINE_GROUPS.get(kind, ())
        for key, value in section['ros__parameters'].items():
            if key not in allowed or not isinstance(value, dict):
                takes = ', '.join(f'{node}.{g}.*' for g in allowed) or 'none of its parameters'
                raise InputError(f'{source}: {node}.{key}: not a setting of the in-process engine; of {node} it '
                                 f'takes {takes} (pmlsm launch --params-file takes every node parameter)')
            if kind == 'axis':
                per_axis.setdefault(key, {})[node] = value
            else:
                merged[key] = {**(merged.get(key) or {}), **value}
    for key, by_axis in per_axis.items():
        values = list(by_axis.values())
        if set(by_axis) != set(sc.axis_names) or any(v != values[0] for v in values):
            raise InputError(f'{source}: {key}.*: the engine runs one {key} for every axis; give it alike to '
                             f'every axis node ({", ".join(sc.axis_names)}), not only to {", ".join(by_axis)}')
        merged[key] = {**(merged.get(key) or {}), **values[0]}
    try:
        return scenario_from_dict(merged, overrides)
    except ValueError as exc:
        raise InputError(f'{source}: {exc}') from None
