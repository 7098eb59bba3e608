"""The drive cabinet's configuration as flat parameters, and back (pure, no rclpy).

The sim node is the drive cabinet: motors, drives, encoders and loads. It takes them as
ROS parameters that the launcher writes from the scenario, so it needs no scenario parser
(the bench's code) and a user can give a cabinet by hand with ``ros2 run ... -p`` or a
parameter file. The names, one entry per axis in the order of ``axes``::

    axes: [axis1, axis2, axis3]
    motors.mass_kg: [4.6, 5.2, 5.9]        # the simulated motors (the truth): every MotorParams field
    drive_models.mass_kg: [4.6, 5.2, 5.9]  # what each drive was commissioned with (k_t, quick stop)
    current_loop.rate_hz: 20000.0          # CurrentLoopParams, common to every drive
    encoder.resolution_m: 1.0e-6           # Encoder
    drive_limits.position_max_m: 0.6       # DriveLimits, common to every drive
    loads.axis3.kinds: [random, step]      # the loads on one axis, in the scenario's order
    loads.axis3.random.variance_N2: [2.0]  # one entry per load of that kind, in that order
    loads.axis3.random.seed: [1]
    loads.axis3.step.time_s: [4.0]

Every value is checked against its field's declaration (:mod:`pmlsm_msgs_py.core.spec`), and a
bad one raises :class:`CabinetError` naming the parameter (``motors.mass_kg[1]``) and the
allowed range. :func:`cabinet_parameters` and :func:`cabinet_from` are inverses: the
drives built from the parameters are the ones the scenario describes, bit for bit.
"""
from __future__ import annotations

import dataclasses
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from pmlsm_msgs_py.core.quickstop import QuickStopConfig
from pmlsm_msgs_py.core.spec import check_value, specs
from pmlsm_sim.drives import DriveLimits, SimulatedDrives
from pmlsm_sim.encoder import Encoder
from pmlsm_sim.errors import SimConfigError
from pmlsm_sim.loads import LOAD_KINDS, Load
from pmlsm_sim.motors import CurrentLoopParams, MotorParams, bench_motors

MOTOR_GROUPS = ('motors', 'drive_models')


class CabinetError(SimConfigError):
    """A cabinet parameter is missing, of the wrong length or outside its declared range."""


@dataclass(frozen=True)
class Cabinet:
    """What the sim node simulates: per axis a motor, its drive's model of it, its loads."""

    axes: tuple[str, ...]
    motors: tuple[MotorParams, ...]
    drive_models: tuple[MotorParams, ...]
    loads: tuple[tuple[Load, ...], ...]
    current_loop: CurrentLoopParams = CurrentLoopParams()
    encoder: Encoder = Encoder()
    drive_limits: DriveLimits = DriveLimits()

    def drives(self, n_samples: int, sample_time_s: float,
               quick_stop: QuickStopConfig | None = None) -> SimulatedDrives:
        """The simulated drives of this cabinet for a run of ``n_samples`` of ``sample_time_s``, s."""
        return SimulatedDrives(self.motors, self.loads, n_samples, sample_time_s, self.current_loop,
                               self.encoder.resolution_m, quick_stop, self.drive_models, self.drive_limits)


#: The cabinet's settings common to every drive: parameter prefix (= the Cabinet field) -> class.
COMMON_GROUPS = {'current_loop': CurrentLoopParams, 'encoder': Encoder, 'drive_limits': DriveLimits}


def _numeric_fields(cls: type) -> dict[str, tuple[object, object]]:
    """Field name -> (spec, type) of the numeric (per-element) fields of ``cls``."""
    return {name: item for name, item in specs(cls).items() if item[1] in (int, float)}


def cabinet_parameters(cabinet: Cabinet) -> dict[str, object]:
    """The cabinet as flat parameters (name -> value; see the module docstring). Only kinds
    an axis has are written: a ROS parameter file cannot hold an empty list."""
    out: dict[str, object] = {'axes': list(cabinet.axes)}
    for group, motors in (('motors', cabinet.motors), ('drive_models', cabinet.drive_models)):
        for name, (_, kind) in _numeric_fields(MotorParams).items():
            out[f'{group}.{name}'] = [kind(getattr(m, name)) for m in motors]
    for prefix, cls in COMMON_GROUPS.items():
        for name in _numeric_fields(cls):
            out[f'{prefix}.{name}'] = getattr(getattr(cabinet, prefix), name)
    kind_of = {cls: kind for kind, cls in LOAD_KINDS.items()}
    for axis, loads in zip(cabinet.axes, cabinet.loads):
        if not loads:
            continue
        kinds = [kind_of[type(load)] for load in loads]
        out[f'loads.{axis}.kinds'] = kinds
        for kind in dict.fromkeys(kinds):
            cls = LOAD_KINDS[kind]
            of_kind = [load for load in loads if type(load) is cls]
            for name, (_, ftype) in _numeric_fields(cls).items():
                out[f'loads.{axis}.{kind}.{name}'] = [ftype(getattr(load, name)) for load in of_kind]
    return out


def load_declarations(axis: str, kinds: Sequence[str]) -> dict[str, tuple[type, list | None, str]]:
    """Parameter name -> (element type, default or None if required, description) of the
    loads of ``kinds`` on ``axis`` (one element per load of that kind).

    Raises:
        CabinetError: a kind that is not a load kind.
    """
    out = {}
    for kind in dict.fromkeys(kinds):
        if kind not in LOAD_KINDS:
            raise CabinetError(f'loads.{axis}.kinds: {kind!r} is not a load kind; allowed: {", ".join(LOAD_KINDS)}')
        cls, count = LOAD_KINDS[kind], list(kinds).count(kind)
        defaults = {f.name: f.default for f in dataclasses.fields(cls)}
        for name, (spec, ftype) in _numeric_fields(cls).items():
            default = defaults[name]
            out[f'loads.{axis}.{kind}.{name}'] = (
                typing.cast(type, ftype), None if default is dataclasses.MISSING else [default] * count,
                f'per {kind} load on {axis}, in order: {spec.description} ({spec.range_text()})')
    return out


def declarations(axes: Sequence[str]) -> dict[str, tuple[object, str]]:
    """Parameter name -> (default, description) of every cabinet parameter but the loads:
    per-axis lists default to the paper bench's motors (``bench_motors``)."""
    bench = bench_motors(len(axes))
    out: dict[str, tuple[object, str]] = {}
    for group in MOTOR_GROUPS:
        what = ('the simulated motors (the truth)' if group == 'motors' else
                "each drive's model of its motor (its k_t and its quick stop's M and B)")
        for name, (spec, kind) in _numeric_fields(MotorParams).items():
            out[f'{group}.{name}'] = ([kind(getattr(m, name)) for m in bench],         # type: ignore[operator]
                                      f'{what}, one per axis: {spec.description} ({spec.range_text()})')
    for prefix, cls in COMMON_GROUPS.items():
        default = cls()
        for name, (spec, _) in _numeric_fields(cls).items():
            out[f'{prefix}.{name}'] = (getattr(default, name), f'{spec.description} ({spec.range_text()})')
    return out


def _element(cls: type, field: str, path: str, value: object) -> object:
    spec, kind = specs(cls)[field]
    return check_value(spec, kind, path, value, CabinetError)


def _items(values: Mapping[str, object], name: str, count: int, what: str, each: str) -> list:
    """The list parameter ``name``, which must hold ``count`` values (one per ``each``)."""
    if values.get(name) is None:
        raise CabinetError(f'{name}: missing; one value per {each} is required')
    items = list(values[name])                                       # type: ignore[call-overload]
    if len(items) != count:
        raise CabinetError(f'{name}: {len(items)} values for {count} {what}; expected one per {each}')
    return items


def cabinet_from(axes: Sequence[str], values: Mapping[str, object]) -> Cabinet:
    """The cabinet the parameters ``values`` describe (name -> value, as declared).

    Raises:
        CabinetError: naming the parameter and what is allowed.
    """
    axes = tuple(axes)
    if not axes or len(set(axes)) != len(axes) or not all(isinstance(a, str) and a for a in axes):
        raise CabinetError(f'axes = {list(axes)!r}: expected distinct, non-empty axis names')
    groups = {}
    for group in MOTOR_GROUPS:
        columns = {name: _items(values, f'{group}.{name}', len(axes), 'axes', 'axis')
                   for name in _numeric_fields(MotorParams)}
        groups[group] = tuple(
            MotorParams(axis, **{name: _element(MotorParams, name, f'{group}.{name}[{i}]', column[i])
                                 for name, column in columns.items()})
            for i, axis in enumerate(axes))
    common = {}
    for prefix, cls in COMMON_GROUPS.items():
        try:
            common[prefix] = cls(**{name: _element(cls, name, f'{prefix}.{name}', values[f'{prefix}.{name}'])
                                       for name in _numeric_fields(cls)})
        except SimConfigError as exc:       # a check across fields (its message names the group)
            raise CabinetError(str(exc)) from None
    loads = []
    for axis in axes:
        kinds = list(values.get(f'loads.{axis}.kinds') or [])            # type: ignore[call-overload]
        load_declarations(axis, kinds)                                    # refuses an unknown kind
        columns = {}
        for kind in dict.fromkeys(kinds):
            cls, count = LOAD_KINDS[kind], kinds.count(kind)
            columns[kind] = {name: _items(values, f'loads.{axis}.{kind}.{name}', count, f'{kind} load(s)',
                                          f'{kind} load')
                             for name in _numeric_fields(cls)}
        seen = dict.fromkeys(kinds, 0)
        axis_loads: list[Load] = []
        for kind in kinds:
            j = seen[kind]
            seen[kind] += 1
            cls = LOAD_KINDS[kind]
            axis_loads.append(cls(**{name: _element(cls, name, f'loads.{axis}.{kind}.{name}[{j}]', column[j])
                                     for name, column in columns[kind].items()}))
        loads.append(tuple(axis_loads))
    return Cabinet(axes, groups['motors'], groups['drive_models'], tuple(loads), **common)

