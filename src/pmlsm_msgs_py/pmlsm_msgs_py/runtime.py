"""Shared ROS glue of the bench's nodes: parameter declaration, spinning, main().

Nothing here knows the control maths; it only turns dataclass configs into declared,
validated parameters and runs nodes the Jazzy way.
"""
from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Callable, Iterable, Sequence

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.task import Future

try:  # EventsExecutor is much faster in one process; it needs finite spin timeouts (design.md).
    from rclpy.experimental import EventsExecutor
except ImportError:  # pragma: no cover
    EventsExecutor = None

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
    return node.declare_parameter(name, default, desc).value


def declare_config(node: Node, prefix: str, config: object, descriptions: dict[str, str] | None = None,
                   ranges: dict[str, tuple[float, float]] | None = None, read_only: bool = False,
                   skip: Iterable[str] = ()) -> dict[str, object]:
    """Declare every scalar field of a dataclass config as ``prefix.field``; return the values."""
    descriptions, ranges = descriptions or {}, ranges or {}
    values = {}
    for f in dataclasses.fields(config):
        if f.name in skip:
            continue
        default = getattr(config, f.name)
        if isinstance(default, tuple):
            continue
        name = f'{prefix}.{f.name}' if prefix else f.name
        low, high = ranges.get(f.name, (None, None))
        values[f.name] = declare(node, name, default, descriptions.get(f.name, f'{type(config).__name__}.{f.name}'),
                                 read_only=read_only, low=low, high=high)
    return values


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


def make_executor(kind: str = 'events'):
    """An executor: ``events`` (rclpy.experimental.EventsExecutor) or ``single``."""
    if kind == 'events' and EventsExecutor is not None:
        return EventsExecutor()
    return SingleThreadedExecutor()


def spin_until(executor, done: Callable[[], bool], timeout_sec: float = 0.05) -> None:
    """Spin until ``done()`` is true or rclpy shuts down.

    The executor runs in slices of ``timeout_sec`` (a finite timeout: EventsExecutor ignores
    signals and other processes without one); within a slice it dispatches events without
    returning to Python, which is much cheaper than one spin_once() per event.
    """
    never = Future()
    while rclpy.ok() and not done():
        executor.spin_until_future_complete(never, timeout_sec=timeout_sec)


def run_nodes(factories: Sequence[Callable[[], Node]], args: list[str] | None = None, executor_kind: str = 'events',
              done: Callable[[Sequence[Node]], bool] | None = None) -> int:
    """The Jazzy main(): init, build the nodes, spin, and always shut down cleanly."""
    rclpy.init(args=args)
    nodes: list[Node] = []
    status = 0
    try:
        nodes = [make() for make in factories]
        executor = make_executor(executor_kind)
        for node in nodes:
            executor.add_node(node)
        spin_until(executor, (lambda: done(nodes)) if done else (lambda: False))
        status = max((getattr(n, 'exit_status', 0) for n in nodes), default=0)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as exc:   # a bad parameter at start-up: say which and stop
        print(f'error: {exc}', file=sys.stderr)
        status = 2
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    return status
