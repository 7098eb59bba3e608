"""Parameters of the bench's nodes, declared from the dataclass configs: one
descriptor per field (its range and description from :mod:`pmlsm_msgs_py.core.spec`),
checked before a node takes them, the run id and the node's clock fixed at start."""
from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Callable, Iterable, Sequence

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.node import Node

from pmlsm_msgs_py.core import spec
from pmlsm_msgs_py.core.protocol import check_run_id
from pmlsm_msgs_py.core.graph_params import GraphParamsError

_TYPES = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
          float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}


def declare(node: Node, name: str, default: object, description: str, *, read_only: bool = False,
            low: float | None = None, high: float | None = None, array_type: int | None = None) -> object:
    """Declare one parameter with a descriptor (type, range, description, read-only); return its value."""
    desc = ParameterDescriptor(name=name, description=description, read_only=read_only)
    if array_type is not None:
        desc.type = array_type
    elif type(default) in _TYPES:
        desc.type = _TYPES[type(default)]
    if low is not None and high is not None:
        if isinstance(default, bool):
            pass
        elif isinstance(default, int):
            desc.integer_range = [IntegerRange(from_value=int(low), to_value=int(min(high, 2**62)), step=0)]
        elif isinstance(default, float):
            desc.floating_point_range = [FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]
    if isinstance(default, list) and not default and array_type is not None:
        # rclpy would take [] for a byte array and then refuse a given list of another type:
        # declare the type alone, which leaves the parameter unset unless it is given.
        value = node.declare_parameter(name, rclpy.parameter.Parameter.Type(array_type), desc).value
        return [] if value is None else value
    return node.declare_parameter(name, default, desc).value


def declare_config(node: Node, prefix: str, config: object, skip: Iterable[str] = ()) -> dict[str, object]:
    """Declare every scalar field of a dataclass config as ``prefix.field``; return the values.

    Everything comes from the fields' declarations (:mod:`pmlsm_msgs_py.core.spec`), written once:
    description (with unit and range), range, and read-only unless the field is ``live``."""
    declared = spec.specs(type(config))
    descriptions = spec.descriptions(type(config))
    ranges = spec.ranges(type(config))
    values = {}
    for f in dataclasses.fields(config):
        if f.name in skip:
            continue
        default = getattr(config, f.name)
        if isinstance(default, tuple):
            continue
        name = f'{prefix}.{f.name}' if prefix else f.name
        low, high = ranges.get(f.name, (None, None))
        live = f.name in declared and declared[f.name][0].live
        values[f.name] = declare(node, name, default, descriptions.get(f.name, f'{type(config).__name__}.{f.name}'),
                                 read_only=not live, low=low, high=high)
    return values


def declare_field(node: Node, cls: type, field: str, name: str | None = None) -> object:
    """Declare one field of the config dataclass ``cls`` as the parameter ``name`` (default:
    the field's name), from its declaration (default, description, range, live); return the
    value (for a node that takes a few fields of a shared config, e.g. the supervision)."""
    declared, kind = spec.specs(cls)[field]
    name = name or field
    value = declare(node, name, getattr(cls(), field), spec.descriptions(cls)[field],
                    read_only=not declared.live, low=declared.low, high=declared.high)
    # ROS checks a number's range; a string's choices are checked here (``mode: lockstp``).
    return spec.check_value(declared, kind, name, value, ValueError)


_AXIS_NAME = re.compile(r'[A-Za-z][A-Za-z0-9_]*')


def declare_axes(node: Node) -> list[str]:
    """Declare ``axes``, the graph's axis names in ring order (read-only); return them."""
    axes = list(declare(node, 'axes', ['axis1', 'axis2', 'axis3'], 'axis names, in ring order (the coupling '
                        'pairs each with the next, the last with the first)', read_only=True,
                        array_type=ParameterType.PARAMETER_STRING_ARRAY))
    if len(axes) < 2 or len(set(axes)) != len(axes) or not all(_AXIS_NAME.fullmatch(a) for a in axes):
        raise GraphParamsError(f'axes = {axes!r}: at least two distinct names, each a letter then letters, digits or _ '
                         '(they name topics and parameters)')
    return axes


#: The per-axis catalogue models the identifier and the coordinator are given alike.
NOMINAL_MODELS = {
    'nominal_mass_kg': (5.0, 'per axis, the catalogue (nominal) mover mass M_i: what the estimates are compared '
                        'with and what stands for them until a first one is accepted, kg'),
    'nominal_friction_Nspm': (15.0, 'per axis, the catalogue (nominal) viscous friction B_i: what the estimates '
                              'are compared with and what stands for them until a first one is accepted, N*s/m')}


def declare_nominal_models(node: Node, n_axes: int) -> tuple[list[float], list[float]]:
    """Declare ``nominal_mass_kg`` and ``nominal_friction_Nspm`` (one finite value > 0 per
    axis, read-only); return them. Raises ValueError naming the parameter."""
    out = []
    for name, (default, description) in NOMINAL_MODELS.items():
        values = [float(v) for v in declare(node, name, [default] * n_axes, description, read_only=True,
                                            array_type=ParameterType.PARAMETER_DOUBLE_ARRAY)]
        if len(values) != n_axes or not all(math.isfinite(v) and v > 0 for v in values):
            raise GraphParamsError(f'{name} = {values!r}: need {n_axes} finite values > 0, one per axis')
        out.append(values)
    return out[0], out[1]


def declare_fields(node: Node, prefix: str, fields: dict[str, tuple[object, str, float | None, float | None]],
                   read_only: bool = False) -> dict[str, object]:
    """Declare ``prefix.name`` for every ``name: (default, description, low, high)`` of
    ``fields`` (a group a pure module describes, e.g. the reference); return the values."""
    return {name: declare(node, f'{prefix}.{name}', default, description, read_only=read_only, low=low, high=high)
            for name, (default, description, low, high) in fields.items()}


def config_from_parameters(node: Node, prefix: str, cls: type, base: object | None = None,
                           overrides: dict[str, object] | None = None) -> object:
    """Build ``cls`` from the node's current ``prefix.*`` parameters (plus ``overrides``)."""
    base = base if base is not None else cls()
    kwargs = {}
    for f in dataclasses.fields(cls):
        name = f'{prefix}.{f.name}' if prefix else f.name
        if node.has_parameter(name):
            kwargs[f.name] = node.get_parameter(name).value
    kwargs.update(overrides or {})
    return dataclasses.replace(base, **kwargs)


def validating_callback(node: Node, apply: Callable[[dict[str, object]], None]) -> Callable:
    """An on-set-parameters callback that refuses non-finite numbers and any set ``apply``
    raises ValueError for (its message is the reason); the node stays as it was."""
    def callback(params: Sequence[rclpy.parameter.Parameter]) -> SetParametersResult:
        changes = {}
        for p in params:
            if isinstance(p.value, float) and not math.isfinite(p.value):
                return SetParametersResult(successful=False, reason=f'{p.name}: non-finite value {p.value}')
            changes[p.name] = p.value
        try:
            apply(changes)
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)
    node.add_on_set_parameters_callback(callback)
    return callback


def check_overrides(node: Node) -> None:
    """Refuse parameters given to ``node`` (parameter file, ``-p``) that it does not declare:
    a misspelt field would otherwise be ignored without a word. Raises ValueError naming them."""
    overrides = getattr(node, '_parameter_overrides', {}) or {}   # contract: rclpy's (no public accessor)
    unknown = sorted(name for name in overrides if not node.has_parameter(name))
    if unknown:
        raise GraphParamsError(f'{node.get_name()}: unknown parameter(s) {", ".join(unknown)}; declared: '
                         f'{", ".join(sorted(node.list_parameters([], 0).names))}')


def keep_clock_fixed(node: Node) -> None:
    """Refuse a change of rclpy's own ``use_sim_time`` while the node runs: the graph's time
    is fixed at start (lockstep: the samples' stamps; real time: the wall clock), and a
    switch to /clock in a real-time run froze the drives (as issue 27 reports: accepted on
    /sim, the launcher gave up after 180 s). A value given at start (a parameter file) still applies;
    everything else is left to the node's other callbacks."""
    def callback(params: Sequence[rclpy.parameter.Parameter]) -> SetParametersResult:
        for p in params:
            if p.name == 'use_sim_time' and p.value != node.get_parameter('use_sim_time').value:
                return SetParametersResult(successful=False, reason=(
                    'use_sim_time: fixed while the node runs (the graph keeps the clock it started with); '
                    'start the run again to change it'))
        return SetParametersResult(successful=True)
    node.add_on_set_parameters_callback(callback)


def declare_run_id(node: Node) -> str:
    """Declare ``run_id`` (read-only): the id of the run the node belongs to, which it sends in
    every message and requires of every message it takes (:mod:`pmlsm_msgs_py.core.protocol`)."""
    return check_run_id(declare(node, 'run_id', '', 'id of the run (handed out by the launcher): sent in every '
                                "message's frame_id and required of every message taken; empty: a node started by "
                                'hand, which takes only messages without one', read_only=True))
