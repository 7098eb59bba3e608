"""Scenario files: one YAML document describes one experiment on the bench.

Top-level fields (all optional except ``name``), SI units::

    name: paper-spring-vgacc
    description: free text
    duration_s: 10.0              # simulated time, s
    sample_time_s: 0.001          # position loop period, s (the paper: 1 kHz)
    axes: 3                       # N >= 2; motors are the bench's three, repeated
    seed: 1                       # default seed of every random load
    motors: [{mass_kg: 6.0}, {}, {}]      # per-axis changes to the *simulated* motor
    reference: {kind: square, amplitude_m: 0.03, frequency_hz: 0.2}   # or step, p2p
    controller: smc               # or pid
    smc: {natural_frequency_radps: 110, ...}      # pmlsm_axis.smc.SmcGains
    pid: {pole_radps: 70}                         # pmlsm_axis.pid.PidGains
    velocity_cutoff_hz: 250                       # used only with observer.enabled: false
    observer: {bandwidth_radps: 400}              # pmlsm_axis.observer.ObserverConfig
    strategy: vgacc               # parallel, master-slave, acc, vgacc
    sync: {accel_fraction: 0.9}                   # pmlsm_coordinator.profile.SyncConfig (acc, vgacc)
    coupling: {kp: 0.5, ki: 20, kd: 0}            # pmlsm_coordinator.coupling.CouplingPid
    fuzzy: {gain_min: 0.5, gain_max: 3.0}         # pmlsm_coordinator.fuzzy.FuzzyScheduleConfig
    identification: {forgetting: 0.999}           # pmlsm_identification.identifier.IdentifierConfig
    loads:                        # per axis name, or "all"
      all: [{kind: spring, stiffness_Npm: 10000}]
      axis3: [{kind: random, variance_N2: 2.0}, {kind: step, time_s: 4, force_N: 50},
              {kind: mass, time_s: 6, mass_kg: 7.0}]
    encoder: {resolution_m: 1.0e-6}
    current_loop: {rate_hz: 20000, bandwidth_hz: 1000}
    metrics: {ss_window_s: 1.0, settle_band_m: 2.0e-5}
    # Fault handling (not safety-rated), every axis alike:
    soft_limits: {min_m: -0.5, max_m: 0.5, decel_fraction: 0.7}   # pmlsm_axis.limits.SoftLimitConfig
    following_error: {window_m: 0.005, timeout_s: 0.05}            # pmlsm_axis.monitor.FollowingErrorConfig
    quick_stop: {decel_mps2: 50.0}                                 # pmlsm_msgs_py.core.quickstop.QuickStopConfig
    drive_limits: {position_min_m: -0.6, position_max_m: 0.6, max_velocity_mps: 3.0}    # pmlsm_sim.drives.DriveLimits
    supervision: {watchdog_samples: 5, lockstep_timeout_s: 4.0}    # pmlsm_msgs_py.core.supervision.Supervision
    estimate_bounds: {mass_min_ratio: 0.2}                         # pmlsm_coordinator.coupling.EstimateBounds

The controllers' nominal models are always the bench's catalogue motors; ``motors`` changes
only the simulated plant, which is how model errors are studied. Every field's type, unit and
range is declared once on its config dataclass (:mod:`pmlsm_msgs_py.core.spec`); the validation
here reads those declarations, and so does the generated ``doc/scenario-reference.md``. Every
error names the field (by its path in the file) and the allowed values.
"""
from __future__ import annotations

import dataclasses
import importlib.resources
from dataclasses import dataclass, field
from pathlib import Path

from pmlsm_axis.axis import CONTROLLERS
from pmlsm_axis.limits import SoftLimitConfig
from pmlsm_axis.monitor import FollowingErrorConfig
from pmlsm_axis.observer import ObserverConfig
from pmlsm_axis.pid import PidGains
from pmlsm_axis.smc import SmcGains
from pmlsm_coordinator.coupling import STRATEGIES, CouplingPid, EstimateBounds
from pmlsm_coordinator.fuzzy import FuzzyScheduleConfig
from pmlsm_coordinator.metrics import MetricsConfig
from pmlsm_coordinator.profile import SyncConfig
from pmlsm_coordinator.reference import REFERENCE_KINDS, SPECS as REFERENCE_SPECS
from pmlsm_identification.identifier import IdentifierConfig
from pmlsm_msgs_py.core.protocol import MAX_AXES
from pmlsm_msgs_py.core.quickstop import QuickStopConfig
from pmlsm_msgs_py.core.spec import check_value, param, specs
from pmlsm_msgs_py.core.supervision import Supervision
from pmlsm_sim.bench.errors import ScenarioError
from pmlsm_sim.bench.yamlfile import read_yaml
from pmlsm_sim.cabinet import Cabinet
from pmlsm_sim.drives import DriveLimits, limit_margin_m
from pmlsm_sim.encoder import Encoder
from pmlsm_sim.loads import LOAD_KINDS, Load
from pmlsm_sim.motors import CurrentLoopParams, MotorParams, bench_motors
from pmlsm_sim.plant import START_POSITION_M

__all__ = ['Scenario', 'ScenarioError', 'builtin_scenarios', 'load_scenario', 'scenario_from_dict']


#: Memory a run keeps per axis and sample (the engine's and the nodes' traces, the loads), bytes.
TRACE_BYTES_PER_AXIS_SAMPLE = 160
MAX_TRACE_GIB = 4.0             # a run that would need more is refused before it starts


@dataclass
class Scenario:
    """A validated scenario (see the module docstring for the file format)."""

    name: str = param(description='name of the experiment (the default run directory is runs/NAME)')
    description: str = param('', description='free text')
    duration_s: float = param(10.0, 's', 0.01, 86400.0, 'simulated time')
    sample_time_s: float = param(1e-3, 's', 1e-4, 0.01, 'position loop period (the paper: 1 ms)')
    axes: int = param(3, 'axes', 2, MAX_AXES, 'N; the motors are the bench\'s three, repeated')
    seed: int = param(1, '', 0, 2**32 - 1, 'default seed of every random load')
    motors: list[MotorParams] = field(default_factory=list)
    nominal_motors: list[MotorParams] = field(default_factory=list)
    reference: dict = field(default_factory=lambda: {'kind': 'square'})
    controller: str = param('smc', description='position controller of every axis', choices=CONTROLLERS)
    smc: SmcGains = field(default_factory=SmcGains)
    pid: PidGains = field(default_factory=PidGains)
    velocity_cutoff_hz: float = param(250.0, 'Hz', 1.0, 1e5, 'encoder velocity filter cut-off (used only with '
                                      'observer.enabled: false)')
    observer: ObserverConfig = field(default_factory=ObserverConfig)
    strategy: str = param('vgacc', description='coordination strategy', choices=STRATEGIES)
    coupling: CouplingPid = field(default_factory=CouplingPid)
    fuzzy: FuzzyScheduleConfig = field(default_factory=FuzzyScheduleConfig)
    identification: IdentifierConfig = field(default_factory=IdentifierConfig)
    loads: list[list[Load]] = field(default_factory=list)
    encoder: Encoder = field(default_factory=Encoder)
    current_loop: CurrentLoopParams = field(default_factory=CurrentLoopParams)
    metrics: MetricsConfig = field(default_factory=MetricsConfig)
    soft_limits: SoftLimitConfig = field(default_factory=SoftLimitConfig)
    following_error: FollowingErrorConfig = field(default_factory=FollowingErrorConfig)
    quick_stop: QuickStopConfig = field(default_factory=QuickStopConfig)
    drive_limits: DriveLimits = field(default_factory=DriveLimits)
    supervision: Supervision = field(default_factory=Supervision)
    estimate_bounds: EstimateBounds = field(default_factory=EstimateBounds)
    sync: SyncConfig = field(default_factory=SyncConfig)
    source: dict = field(default_factory=dict)

    @property
    def axis_names(self) -> list[str]:
        return [m.name for m in self.motors]

    def cabinet(self) -> Cabinet:
        """The drive cabinet this scenario simulates: motors, drive models, loads, encoder
        and current loop (what the sim node takes as parameters)."""
        return Cabinet(tuple(self.axis_names), tuple(self.motors), tuple(self.nominal_motors),
                       tuple(tuple(a) for a in self.loads), self.current_loop, self.encoder, self.drive_limits)

    def make_reference(self):
        """The reference object described by ``reference``."""
        data = dict(self.reference)
        kind = data.pop('kind', 'square')
        cls = REFERENCE_KINDS[kind]
        return cls(**data)


#: The scenario's sections that are one config dataclass each (file key -> class).
SECTIONS: dict[str, type] = {
    'smc': SmcGains, 'pid': PidGains, 'observer': ObserverConfig, 'sync': SyncConfig, 'coupling': CouplingPid,
    'fuzzy': FuzzyScheduleConfig, 'encoder': Encoder, 'current_loop': CurrentLoopParams, 'metrics': MetricsConfig,
    'soft_limits': SoftLimitConfig, 'following_error': FollowingErrorConfig, 'quick_stop': QuickStopConfig,
    'drive_limits': DriveLimits, 'supervision': Supervision, 'estimate_bounds': EstimateBounds}

_TOP_FIELDS = ('name', 'description', 'duration_s', 'sample_time_s', 'axes', 'seed', 'motors', 'reference',
               'controller', 'smc', 'pid', 'velocity_cutoff_hz', 'observer', 'strategy', 'sync', 'coupling', 'fuzzy',
               'identification', 'loads', 'encoder', 'current_loop', 'metrics', 'soft_limits', 'following_error',
               'quick_stop', 'drive_limits', 'supervision', 'estimate_bounds')


def _top(data: dict, key: str) -> object:
    """The checked value of the top-level scalar field ``key`` (its default if absent)."""
    spec, kind = specs(Scenario)[key]
    default = next(f.default for f in dataclasses.fields(Scenario) if f.name == key)
    return check_value(spec, kind, key, data.get(key, default), ScenarioError)


def _mapping(path: str, data: object) -> dict:
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ScenarioError(f'{path}: expected a mapping of fields, got {data!r}')
    return data


def _dataclass_from(path: str, cls: type, data: object, exclude: tuple[str, ...] = ()) -> object:
    """Build a frozen config dataclass from a mapping, checking each field against its
    declaration (:mod:`pmlsm_msgs_py.core.spec`) and naming the field by its path in the file."""
    data = _mapping(path, data)
    declared = specs(cls)
    allowed = [f.name for f in dataclasses.fields(cls) if f.name not in exclude]
    kwargs = {}
    for key, value in data.items():
        if key not in allowed:
            raise ScenarioError(f'{path}.{key}: unknown field; allowed: {", ".join(allowed)}')
        if key in declared:
            spec, kind = declared[key]
            kwargs[key] = check_value(spec, kind, f'{path}.{key}', value, ScenarioError)
        else:
            kwargs[key] = value
    try:
        return cls(**kwargs)
    except TypeError as exc:          # a required field is missing
        missing = [f.name for f in dataclasses.fields(cls) if f.name not in kwargs and f.name in allowed
                   and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
        raise ScenarioError(f'{path}: required field(s) missing: {", ".join(missing) or exc}') from None
    except ValueError as exc:                     # a check across fields; it names its section
        text = str(exc)
        raise ScenarioError(text if text.startswith(path) else f'{path}: {text}') from None


def _choice(path: str, value: object, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise ScenarioError(f'{path} = {value!r}; allowed: {", ".join(allowed)}')
    return value


def _loads(data: object, names: list[str], seed: int) -> list[list[Load]]:
    per_axis: list[list[Load]] = [[] for _ in names]
    if data is None:
        return per_axis
    if not isinstance(data, dict):
        raise ScenarioError(f'loads: expected a mapping of axis name (or "all") to a list of loads, got {data!r}')
    for key, items in data.items():
        if key != 'all' and key not in names:
            raise ScenarioError(f'loads.{key}: unknown axis; allowed: all, {", ".join(names)}')
        if not isinstance(items, list):
            raise ScenarioError(f'loads.{key}: expected a list of loads, got {items!r}')
        targets = range(len(names)) if key == 'all' else [names.index(key)]
        for j, item in enumerate(items):
            path = f'loads.{key}[{j}]'
            if not isinstance(item, dict) or 'kind' not in item:
                raise ScenarioError(f'{path}: expected a mapping with a "kind"; allowed kinds: {", ".join(LOAD_KINDS)}')
            fields = dict(item)
            kind = _choice(f'{path}.kind', fields.pop('kind'), tuple(LOAD_KINDS))
            if kind == 'random':
                fields.setdefault('seed', seed)
            load = _dataclass_from(path, LOAD_KINDS[kind], fields)
            for axis in targets:
                per_axis[axis].append(load)
    return per_axis


def scenario_from_dict(data: object, overrides: dict | None = None) -> Scenario:
    """Validate a scenario mapping (and command-line overrides: seed, axes, duration_s)."""
    if data is None:
        raise ScenarioError('the file holds no YAML document; expected a mapping with at least a name')
    if not isinstance(data, dict):
        raise ScenarioError(f'scenario: expected a mapping at the top level, got {type(data).__name__}')
    data = {**data, **{k: v for k, v in (overrides or {}).items() if v is not None}}
    for key in data:
        if key not in _TOP_FIELDS:
            raise ScenarioError(f'{key}: unknown field; allowed: {", ".join(_TOP_FIELDS)}')
    if not isinstance(data.get('name'), str) or not data['name'].strip():
        raise ScenarioError('name: a non-empty string is required')
    name = data['name']
    if len(name) > 200 or any(c in name for c in '/\\\0') or name in ('.', '..') or not name.isprintable():
        raise ScenarioError(f'name = {name!r}: at most 200 printable characters, no "/" or "\\" '
                            '(it names the run directory)')
    sc = Scenario(name=name, source=data)
    sc.description = _top(data, 'description')
    sc.duration_s = _top(data, 'duration_s')
    sc.sample_time_s = _top(data, 'sample_time_s')
    sc.axes = _top(data, 'axes')
    sc.seed = _top(data, 'seed')
    samples = int(round(sc.duration_s / sc.sample_time_s))
    trace_gib = samples * sc.axes * TRACE_BYTES_PER_AXIS_SAMPLE / 2**30
    if trace_gib > MAX_TRACE_GIB:
        raise ScenarioError(f'duration_s = {sc.duration_s:g} s at sample_time_s = {sc.sample_time_s:g} s with '
                            f'{sc.axes} axes: {samples} samples x {sc.axes} axes would need {trace_gib:.1f} GiB '
                            f'of trace; at most {MAX_TRACE_GIB:g} GiB (samples x axes <= '
                            f'{int(MAX_TRACE_GIB * 2**30 / TRACE_BYTES_PER_AXIS_SAMPLE)})')
    nominal = bench_motors(sc.axes)
    changes = data.get('motors')
    changes = [] if changes is None else changes
    if not isinstance(changes, list) or len(changes) > sc.axes:
        raise ScenarioError(f'motors: expected a list of at most {sc.axes} mappings, got {changes!r}')
    motors = list(nominal)
    motor_specs = {k: v for k, v in specs(MotorParams).items() if k != 'name'}
    for i, change in enumerate(changes):
        change = change or {}
        if not isinstance(change, dict):
            raise ScenarioError(f'motors[{i}]: expected a mapping, got {change!r}')
        checked = {}
        for key, value in change.items():
            if key not in motor_specs:
                raise ScenarioError(f'motors[{i}].{key}: unknown field; allowed: {", ".join(motor_specs)}')
            spec, kind = motor_specs[key]
            checked[key] = float(check_value(spec, kind, f'motors[{i}].{key}', value, ScenarioError))
        try:
            motors[i] = nominal[i].replace(**checked)
        except ValueError as exc:
            raise ScenarioError(f'motors[{i}]: {exc}') from None
    sc.motors, sc.nominal_motors = motors, nominal
    ref = _mapping('reference', data.get('reference')) or {'kind': 'square'}
    kind = _choice('reference.kind', ref.get('kind', 'square'), tuple(REFERENCE_KINDS))
    _check_reference(ref, kind)
    sc.reference = dict(ref, kind=kind)
    sc.controller = _top(data, 'controller')
    for key, cls in SECTIONS.items():           # every section that is one config dataclass
        setattr(sc, key, _dataclass_from(key, cls, data.get(key)))
    check_soft_limits(sc.soft_limits, sc)
    substeps = sc.current_loop.rate_hz * sc.sample_time_s
    if abs(substeps - round(substeps)) > 1e-9 * max(substeps, 1.0) or round(substeps) < 1:
        raise ScenarioError(f'current_loop.rate_hz = {sc.current_loop.rate_hz!r}: must be a whole multiple of the '
                            f'position rate 1 / sample_time_s = {1.0 / sc.sample_time_s:g} Hz')
    sc.velocity_cutoff_hz = _top(data, 'velocity_cutoff_hz')
    sc.strategy = _top(data, 'strategy')
    ident = dict(_mapping('identification', data.get('identification')))
    if 'sample_time_s' in ident:
        raise ScenarioError('identification.sample_time_s: set by the scenario\'s sample_time_s; remove it here')
    ident['sample_time_s'] = sc.sample_time_s
    sc.identification = _dataclass_from('identification', IdentifierConfig, ident)
    sc.loads = _loads(data.get('loads'), [m.name for m in motors], sc.seed)
    try:
        sc.make_reference()
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None
    return sc


def check_soft_limits(soft: SoftLimitConfig, sc: Scenario, where: str = 'soft_limits') -> None:
    """The soft limits' rules against the scenario's drives, for the scenario's own and for an
    axis's from a parameter file (``where`` names them): within the drives' position limits by
    the margin their look-ahead needs (:func:`..drives.limit_margin_m`), and around the movers'
    start position (:data:`..plant.START_POSITION_M`). Raises ScenarioError."""
    drive = sc.drive_limits
    margin = limit_margin_m(drive, sc.quick_stop, sc.nominal_motors, sc.sample_time_s)
    if soft.min_m < drive.position_min_m + margin or soft.max_m > drive.position_max_m - margin:
        raise ScenarioError(f'{where}: [{soft.min_m:g}, {soft.max_m:g}] m must lie within the drives\' position '
                            f'limits drive_limits: [{drive.position_min_m:g}, {drive.position_max_m:g}] m by at least '
                            f'{margin:.3g} m: the drives look ahead by a stop from drive_limits.max_velocity_mps = '
                            f'{drive.max_velocity_mps:g} m/s at quick_stop.decel_mps2 = {sc.quick_stop.decel_mps2:g} '
                            "m/s^2 (or 80 % of a drive's peak thrust, if less), starting 3 sample_time_s = "
                            f'{3 * sc.sample_time_s:g} s late')
    if not soft.min_m < START_POSITION_M < soft.max_m:
        raise ScenarioError(f'{where}: [{soft.min_m:g}, {soft.max_m:g}] m must contain the movers\' start '
                            f'position {START_POSITION_M:g} m (every mover starts there): a mover outside its soft '
                            'limits is braked from the first sample and cannot follow the reference')

def _check_reference(ref: dict, kind: str) -> None:
    """Check the fields of a reference of ``kind`` against their declarations."""
    allowed = REFERENCE_SPECS[kind]
    for key, value in ref.items():
        if key == 'kind':
            continue
        if key not in allowed:
            raise ScenarioError(f'reference.{key}: unknown field for kind {kind!r}; allowed: kind, '
                                f'{", ".join(allowed)}')
        check_value(allowed[key], float, f'reference.{key}', value, ScenarioError)


def builtin_scenarios() -> dict[str, Path]:
    """Scenario name -> path of every YAML file shipped with the package."""
    root = importlib.resources.files('pmlsm_sim') / 'scenarios'
    return {p.name[:-5]: Path(str(p)) for p in sorted(root.iterdir(), key=lambda p: p.name) if p.name.endswith('.yaml')}


def load_scenario(name_or_path: str, overrides: dict | None = None) -> Scenario:
    """Load a shipped scenario by name, or a YAML file by path."""
    known = builtin_scenarios()
    path = known.get(name_or_path) or Path(name_or_path)
    try:
        is_file = path.is_file()
    except OSError as exc:                       # e.g. a name longer than the filesystem allows
        raise ScenarioError(f'scenario {name_or_path!r}: {exc.strerror or exc}') from None
    if not is_file:
        what = 'not a regular file' if path.exists() else 'no such file or shipped scenario'
        raise ScenarioError(f'scenario {name_or_path!r}: {what}; shipped: {", ".join(known)}')
    data = read_yaml(path, 'scenario', ScenarioError)
    try:
        return scenario_from_dict(data, overrides)
    except ScenarioError as exc:
        raise ScenarioError(f'scenario {path}: {exc}') from None
