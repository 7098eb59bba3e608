"""One declaration per configuration field: type, unit, range, description (pure, no rclpy).

Every configuration dataclass of the bench (the controllers' gains, the identifier, the
coordinator, the motors, the loads, the time-outs) declares each field once with
:func:`param`::

    @dataclass(frozen=True)
    class PidGains:
        pole_radps: float = param(70.0, 'rad/s', 0.1, 1e4, 'all three PID poles at -pole_radps')

        def __post_init__(self) -> None:
            check_fields(self, 'pid', AxisConfigError)

From that one declaration come the checks of a directly built config
(:func:`check_fields` in ``__post_init__``), the scenario file's validation
(:func:`check_value`, naming the file's path of the field), the ROS parameters' ranges
and descriptions (:func:`ranges`, :func:`descriptions`) and the generated scenario
reference in ``doc/`` (:func:`reference_rows`). It lives in the contract package because
every other package imports that one and nothing else in common.

A float field accepts a finite int or float inside [low, high] (``open_low``: low itself
excluded); an int field an integral number; a bool field only true or false; a str field
one of its ``choices``; a ``tuple[float, float]`` field a [low, high] pair inside the range.
Where a controller takes per-axis arrays for a scalar field, ``per_axis=True`` lets every
element be checked instead.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import typing
from collections.abc import Sequence
from dataclasses import dataclass

_KEY = 'pmlsm_spec'


@dataclass(frozen=True)
class Spec:
    """What one field allows.

    Attributes:
        unit: SI unit text ('' for a dimensionless number, a flag or a choice).
        low, high: inclusive bounds of a number (None: no bound on that side).
        description: what the field means, in plain words.
        open_low: ``low`` itself is not allowed (a strictly positive quantity).
        choices: the allowed strings of a str field.
        per_axis: a number or a sequence of numbers, one per axis, each inside the range.
        live: may change while a node runs (a ROS parameter that is not read-only).
    """

    unit: str = ''
    low: float | None = None
    high: float | None = None
    description: str = ''
    open_low: bool = False
    choices: tuple[str, ...] = ()
    per_axis: bool = False
    live: bool = False

    def range_text(self) -> str:
        """The allowed values as one reads them: ``[0.1, 10000] rad/s``, ``(0, 1]``."""
        if self.choices:
            return 'one of ' + ', '.join(self.choices)
        if self.low is None and self.high is None:
            return 'any finite value'
        low = '-inf' if self.low is None else _fmt(self.low)
        high = 'inf' if self.high is None else _fmt(self.high)
        text = f'{"(" if self.open_low else "["}{low}, {high}]'
        return f'{text} {self.unit}' if self.unit else text


def _fmt(value: float) -> str:
    if isinstance(value, int) or float(value).is_integer() and abs(value) < 1e7:
        return str(int(value))
    return f'{value:g}'


def param(default: object = dataclasses.MISSING, unit: str = '', low: float | None = None,
          high: float | None = None, description: str = '', *, open_low: bool = False,
          choices: Sequence[str] = (), per_axis: bool = False, live: bool = False,
          default_factory: typing.Callable[[], object] | None = None) -> typing.Any:
    """A dataclass field with its :class:`Spec` (see the module docstring)."""
    spec = Spec(unit, low, high, description, open_low, tuple(choices), per_axis, live)
    if default_factory is not None:
        return dataclasses.field(default_factory=default_factory, metadata={_KEY: spec})
    return dataclasses.field(default=default, metadata={_KEY: spec})


@functools.cache
def specs(cls: type) -> dict[str, tuple[Spec, object]]:
    """Field name -> (its spec, its type) of every declared field of ``cls``."""
    hints = typing.get_type_hints(cls)
    return {f.name: (f.metadata[_KEY], hints[f.name]) for f in dataclasses.fields(cls) if _KEY in f.metadata}


def groups(cls: type) -> dict[str, type]:
    """Field name -> config class of every field of ``cls`` that is a configuration of its
    own (``AxisConfig.smc`` -> ``SmcGains``), in declaration order: a node's parameter groups
    (``smc.damping``), declared, read and checked from this one list."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)
            if isinstance(hints[f.name], type) and dataclasses.is_dataclass(hints[f.name])}


def ranges(cls: type) -> dict[str, tuple[float, float]]:
    """Field name -> (low, high) of every bounded number of ``cls`` (for ROS parameter ranges)."""
    out = {}
    for name, (spec, _) in specs(cls).items():
        if spec.low is not None and spec.high is not None:
            out[name] = (spec.low, spec.high)
    return out


def descriptions(cls: type) -> dict[str, str]:
    """Field name -> description with unit and range (for ROS parameter descriptors)."""
    out = {}
    for name, (spec, kind) in specs(cls).items():
        bounded = spec.choices or (kind in (int, float) or typing.get_origin(kind) is tuple)
        out[name] = f'{spec.description} ({spec.range_text()})' if bounded else spec.description
    return out


def _is_number(value: object) -> bool:
    return not isinstance(value, bool) and isinstance(value, numbers.Real) and math.isfinite(value)


def _in_range(spec: Spec, value: float) -> bool:
    if spec.low is not None and (value < spec.low or (spec.open_low and value == spec.low)):
        return False
    return spec.high is None or value <= spec.high


def check_value(spec: Spec, kind: object, path: str, value: object, error: type[Exception],
                strict: bool = False) -> object:
    """``value`` as the field's type, or ``error`` naming ``path`` and what is allowed.

    An int field takes an integral float (``201.0`` from a file) unless ``strict``, as a
    config built in code must hold a real int."""
    if kind is bool:
        if not isinstance(value, bool):
            raise error(f'{path} = {value!r}: expected true or false')
        return value
    if kind is str:
        if not isinstance(value, str) or (spec.choices and value not in spec.choices):
            allowed = ('; allowed: ' + ', '.join(spec.choices)) if spec.choices else ': expected a string'
            raise error(f'{path} = {value!r}{allowed}')
        return value
    if typing.get_origin(kind) is tuple:
        if not (isinstance(value, (list, tuple)) and len(value) == 2 and all(_is_number(v) for v in value)):
            raise error(f'{path} = {value!r}: expected [low, high], two numbers in {spec.range_text()}')
        low, high = (float(v) for v in value)
        if not (_in_range(spec, low) and _in_range(spec, high) and low < high):
            raise error(f'{path} = {value!r}: expected low < high, both in {spec.range_text()}')
        return (low, high)
    integer = kind is int
    if spec.per_axis and not isinstance(value, (bool, int, float, str)):
        try:
            items = [float(v) for v in typing.cast('typing.Iterable[typing.SupportsFloat]', value)]
        except (TypeError, ValueError):
            items = None
        if not items or not all(math.isfinite(v) and _in_range(spec, v) for v in items):
            raise error(f'{path} = {value!r} is outside the allowed range {spec.range_text()}')
        return value
    number = typing.cast(float, value)          # a number if the first test passes
    if not _is_number(value) or (integer and not float(number).is_integer()) or (
            integer and strict and not isinstance(value, numbers.Integral)):
        what = 'an integer' if integer else 'a finite number'
        raise error(f'{path} = {value!r}: expected {what} in {spec.range_text()}')
    if not _in_range(spec, number):
        raise error(f'{path} = {value!r} is outside the allowed range {spec.range_text()}')
    return int(number) if integer else float(number)


def check_fields(config: object, prefix: str, error: type[Exception]) -> None:
    """Check every declared field of a config instance (call it from ``__post_init__``)."""
    cls: type = type(config)
    for name, (spec, kind) in specs(cls).items():
        check_value(spec, kind, f'{prefix}.{name}' if prefix else name, getattr(config, name), error, strict=True)


def reference_rows(cls: type) -> list[tuple[str, str, str, str]]:
    """(field, default, allowed values with unit, description) of every declared field."""
    rows = []
    kinds = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if _KEY not in f.metadata:
            continue
        spec, kind = f.metadata[_KEY], kinds[f.name]
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            default = '(required)'
        if isinstance(default, bool):
            text = 'true' if default else 'false'
        elif isinstance(default, float):
            text = _fmt(default)
        elif isinstance(default, tuple):
            text = '[' + ', '.join(_fmt(v) for v in default) + ']'
        else:
            text = str(default)
        allowed = spec.range_text()
        if kind is bool:
            allowed = 'true or false'
        elif kind is str and not spec.choices:
            allowed = 'text'
        elif typing.get_origin(kind) is tuple:
            allowed = f'[low, high], low < high, both in {allowed}'
        elif kind is int:
            allowed = f'integer in {allowed}'
        elif allowed == 'any finite value' and spec.unit:
            allowed = f'any finite value, {spec.unit}'
        if spec.live:
            allowed += ' (live)'
        rows.append((f.name, text, allowed, spec.description))
    return rows
