"""Tracking and synergistic errors of N axes in a ring, and the per-axis compensation.

Errors (Eq. 19, any N >= 2): e_i = r - y_i and E_i = e_i - e_(i+1), with axis N+1 = axis 1
(N = 3 gives the paper's E12, E23, E31).

Compensation. Axis i's position law drives the *coupled* error e_i + c_i to zero, i.e. it
tracks r + c_i (see :mod:`pmlsm_axis.axis`). Strategies:

* ``parallel``: c_i = 0; every axis follows r on its own.
* ``master-slave``: axis 1 follows r, every other axis follows the master's measured
  position: c_1 = 0, c_i = y_1 - r = -e_1.
* ``acc`` (fixed-gain adjacent cross coupling): one PID per synergistic error,
  P(E) = K_p E + K_i int(E) dt + K_d dE/dt (derivative low-pass filtered), and
  c_i = g_i (P(E_i) - P(E_(i-1))): an axis that lags both neighbours (e_i larger) is pushed
  on, one that leads is held back; g_i = 1.
* ``vgacc`` (variable-gain ACC): the same with g_i from the Mamdani schedule of
  :mod:`.fuzzy`, fed with the axis's distance to the reference position (the step's
  target, ``target_m``, where the moves are synchronised) and the identified M_i, B_i (the
  axis's nominal values until its estimate is marked converged): a small gain at rest,
  where coupling only trades the axes' encoder noise, a large one through a move.

The coupling integral holds while the reference accelerates (during a move), as the
SMC's does (:mod:`pmlsm_axis.smc`): during a move the axes' transient lags differ by a few
to hundreds of um, and integrating them released a compensation after the move that pushed
every axis past the target (VG-ACC with one axis 23 % heavier than its model: 385 um
overshoot without the hold, 201 um with it; ``pmlsm sweep``).

The coordinator sees the encoder positions of sample k and its compensation acts from sample
k + 1 on (one sample late), so the axes never wait for it; the engine models the same delay.

Estimates. The identifier's M_i and B_i are used only while they are finite, marked
converged and within :class:`EstimateBounds` of the nominal values; an axis whose estimate
fails that keeps its last good estimate (or the nominal values if it never had one), so a
lost identifier or a bad estimate leaves the gains where they were (``rejected_estimates``
counts the refusals).

Speed: a sample of ``acc`` / ``vgacc`` (errors, estimate guard, schedule, coupling PID) is
one numba call, :func:`.kernels.coordinate`, which chains the kernels the classes' own
methods run.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pmlsm_msgs_py.core.spec import check_fields, param

from . import kernels
from .kernels import CoordinatorKernel
from .errors import CoordinatorConfigError
from .fuzzy import FuzzyScheduleConfig, MamdaniGainSchedule, schedule_scaling
from .profile import SyncConfig, SynchronisedReference, sync_acceleration
from .reference import Reference
from .errors import CoordinatorInputError

STRATEGIES = ('parallel', 'master-slave', 'acc', 'vgacc')


def tracking_errors(reference_m: float | np.ndarray, position_m: np.ndarray) -> np.ndarray:
    """e_i = r - y_i, m."""
    return reference_m - position_m


def synergistic_errors(errors_m: np.ndarray) -> np.ndarray:
    """E_i = e_i - e_(i+1) around the ring (last axis coupled to the first), m."""
    out = np.empty_like(errors_m)
    np.subtract(errors_m[..., :-1], errors_m[..., 1:], out=out[..., :-1])
    np.subtract(errors_m[..., -1], errors_m[..., 0], out=out[..., -1])
    return out


@dataclass(frozen=True)
class CouplingPid:
    """PID on each synergistic error: K_p (m/m), K_i (1/s), K_d (s), derivative filter (Hz),
    and a bound on |c_i| (m) so a stuck axis cannot drag the others without limit."""

    kp: float = param(0.5, 'm/m', 0.0, 1e6, 'K_p of the PID on each synergistic error', live=True)
    ki: float = param(20.0, '1/s', 0.0, 1e6, 'K_i of the PID on each synergistic error', live=True)
    kd: float = param(0.0, 's', 0.0, 1e6, 'K_d of the PID on each synergistic error', live=True)
    derivative_cutoff_hz: float = param(100.0, 'Hz', 0.1, 1e5, 'low-pass cut-off of the derivative term')
    max_compensation_m: float = param(2e-3, 'm', 0.0, 1.0, 'bound on |c_i|, so a stuck axis cannot drag the '
                                      'others without limit', open_low=True)

    def __post_init__(self) -> None:
        check_fields(self, 'coupling', CoordinatorConfigError)


@dataclass(frozen=True)
class EstimateBounds:
    """Plausible identified values relative to the nominal ones: M_i in
    [mass_min_ratio, mass_max_ratio] x M_nominal, B_i in [friction_min_ratio,
    friction_max_ratio] x B_nominal (dimensionless ratios). Wide on purpose: a payload may
    multiply a mass, and the fuzzy schedule saturates its inputs at +-30 % (M) and +-50 % (B)
    anyway; the bounds keep out what no mover can be (zero, negative, 1000 x)."""

    mass_min_ratio: float = param(0.05, '', 0.0, 1e6, 'smallest plausible M_hat / M_nominal', open_low=True)
    mass_max_ratio: float = param(20.0, '', 0.0, 1e6, 'largest plausible M_hat / M_nominal', open_low=True)
    friction_min_ratio: float = param(0.01, '', 0.0, 1e6, 'smallest plausible B_hat / B_nominal', open_low=True)
    friction_max_ratio: float = param(100.0, '', 0.0, 1e6, 'largest plausible B_hat / B_nominal', open_low=True)

    def __post_init__(self) -> None:
        check_fields(self, 'estimate_bounds', CoordinatorConfigError)
        if not (self.mass_min_ratio < self.mass_max_ratio and self.friction_min_ratio < self.friction_max_ratio):
            raise CoordinatorConfigError('estimate_bounds: each min ratio must be below its max ratio')


@dataclass(frozen=True)
class CoordinatorConfig:
    """Strategy and tuning of the coordinator.

    Attributes:
        strategy: one of ``parallel``, ``master-slave``, ``acc``, ``vgacc``.
        coupling: the PID on the synergistic errors (``acc`` and ``vgacc``).
        fuzzy: the gain schedule (``vgacc``).
        estimate_bounds: which identified values are plausible.
        sync: synchronised moves (``acc``, ``vgacc``), see :mod:`.profile`.
    """

    strategy: str = 'vgacc'
    coupling: CouplingPid = field(default_factory=CouplingPid)
    fuzzy: FuzzyScheduleConfig = field(default_factory=FuzzyScheduleConfig)
    estimate_bounds: EstimateBounds = field(default_factory=EstimateBounds)
    sync: SyncConfig = field(default_factory=SyncConfig)

    def __post_init__(self) -> None:
        if self.strategy not in STRATEGIES:
            raise CoordinatorConfigError(f'strategy = {self.strategy!r}; allowed: {", ".join(STRATEGIES)}')


def synchronised(config: CoordinatorConfig) -> bool:
    """Whether the coordinator sends synchronised moves instead of the plain reference."""
    return config.strategy in ('acc', 'vgacc') and config.sync.enabled


def coordinated_reference(config: CoordinatorConfig, base: Reference, force_limit_N: np.ndarray,
                          mass_kg: np.ndarray, coordinator: 'Coordinator | None' = None
                          ) -> Reference | SynchronisedReference:
    """The reference the coordinator sends: ``base`` for ``parallel`` and ``master-slave``
    (and with ``sync.enabled`` false), otherwise its synchronised version, whose moves use
    ``sync.accel_fraction`` of the smallest k_t I_peak / M of the axes (limits in N, masses
    in kg: the nominal ones, or, given the ``coordinator``, the masses it knows when each
    move is planned: :meth:`Coordinator.sync_acceleration`)."""
    if not synchronised(config):
        return base
    source = coordinator.sync_acceleration if coordinator is not None else None
    return SynchronisedReference(base, sync_acceleration(force_limit_N, mass_kg, config.sync.accel_fraction),
                                 config.sync.jerk_time_s, source)


class Coordinator:
    """Per-axis compensation c_i (m) of N >= 2 axes in a ring.

    Args:
        config: strategy and tuning.
        nominal_mass_kg, nominal_friction_Nspm: per-axis nominal values, used by the fuzzy
            schedule until an axis's estimate is converged, and the values (or, with
            ``fuzzy.relative_to: mean``, the means of the values) the schedule compares the
            estimates with.
    """

    def __init__(self, config: CoordinatorConfig, nominal_mass_kg: np.ndarray,
                 nominal_friction_Nspm: np.ndarray, force_limit_N: np.ndarray | None = None) -> None:
        nominal_mass = np.asarray(nominal_mass_kg, dtype=float)
        nominal_friction = np.asarray(nominal_friction_Nspm, dtype=float)
        n = nominal_mass.size
        if n < 2 or nominal_friction.shape != (n,):
            raise CoordinatorConfigError(f'axes: need N >= 2 axes with one mass and friction each, got {n}')
        self.n_axes = n
        self.config = config
        self.schedule = MamdaniGainSchedule(config.fuzzy)
        b = config.estimate_bounds
        # The constant per-axis values as the rows of one matrix (rows: kernels.AXIS_ROWS);
        # the attributes are its rows.
        self.axis_parameters = np.array([
            nominal_mass, nominal_friction, *self._schedule_references(config.fuzzy, nominal_mass, nominal_friction),
            b.mass_min_ratio * nominal_mass, b.mass_max_ratio * nominal_mass,
            b.friction_min_ratio * nominal_friction, b.friction_max_ratio * nominal_friction])
        rows = self.axis_parameters
        self.nominal_mass, self.nominal_friction = rows[kernels.NOMINAL_MASS], rows[kernels.NOMINAL_FRICTION]
        self.mass_ref, self.friction_ref = rows[kernels.MASS_REF], rows[kernels.FRICTION_REF]
        self.settings = self._settings(config)     # what the kernel reads (kernels.SETTINGS)
        self.integral = np.zeros(n)        # int E_i dt, m*s
        self.derivative = np.zeros(n)      # filtered dE_i/dt, m/s
        self._last_sync = np.zeros(n)
        self._started = False
        self._alpha, self._alpha_dt = 0.0, math.nan     # derivative filter coefficient for the last dt
        self._record_key: tuple[Any, ...] = ()           # _record_fields' last (dt, started, alpha) and answer
        self._record_values: tuple[Any, ...] = ()
        self.gains = np.ones(n)
        self.compensation = np.zeros(n)
        self.errors = np.zeros(n)
        self.synergistic = np.zeros(n)
        self.good_mass = self.nominal_mass.copy()         # last good estimate per axis, kg
        self.good_friction = self.nominal_friction.copy()  # N*s/m
        self.good = np.zeros(n, dtype=bool)               # has a good estimate been seen
        self.rejected_estimates = 0                       # converged estimates refused (per axis sample)
        self.force_limit = None if force_limit_N is None else np.asarray(force_limit_N, dtype=float).copy()
        if self.force_limit is not None and self.force_limit.shape != (n,):
            raise CoordinatorConfigError(f'force_limit_N: need {n} values (one per axis), got {self.force_limit!r}')

    @staticmethod
    def _schedule_references(fuzzy: FuzzyScheduleConfig, nominal_mass: np.ndarray,
                             nominal_friction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The mass (kg) and friction (N*s/m) each axis's estimate is compared with by the
        schedule: its own nominal values (``relative_to: nominal``) or the means over the axes."""
        if fuzzy.relative_to == 'nominal':
            return nominal_mass.copy(), nominal_friction.copy()
        n = nominal_mass.size
        return np.full(n, nominal_mass.mean()), np.full(n, nominal_friction.mean())

    def sync_acceleration(self) -> float:
        """a_sync of a move planned now, m/s^2: ``sync.accel_fraction`` of the smallest
        k_t I_peak / M, with each axis's last good identified mass (``vgacc``, once accepted)
        or its catalogue mass."""
        if self.force_limit is None:
            raise CoordinatorConfigError('sync: the coordinator needs the force limits (force_limit_N)')
        return sync_acceleration(self.force_limit, self.good_mass, self.config.sync.accel_fraction)

    def accept_estimates(self, mass_kg: np.ndarray, friction_Nspm: np.ndarray,
                         converged: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(mass, friction, usable) per axis. Converged, finite, plausible estimates pass (and
        become the axis's last good one); a converged estimate that is not finite or not
        plausible is refused and the axis's last good one is used instead (if it has one);
        an axis not converged is not usable (the schedule takes the nominal values)."""
        mass = np.empty(self.n_axes)
        friction = np.empty(self.n_axes)
        use = np.empty(self.n_axes, dtype=np.bool_)
        self.rejected_estimates += kernels.accept_estimates(
            *self._estimates(mass_kg, friction_Nspm, converged), self.axis_parameters, self.good_mass,
            self.good_friction, self.good, mass, friction, use)
        return mass, friction, use

    def _estimates(self, mass_kg: np.ndarray | None, friction_Nspm: np.ndarray | None,
                   converged: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The identified values as float64 / bool vectors of one entry per axis (a missing
        one has shape (), and is refused with the others' shapes)."""
        values = (np.ascontiguousarray(mass_kg, dtype=np.float64),
                  np.ascontiguousarray(friction_Nspm, dtype=np.float64),
                  np.ascontiguousarray(converged, dtype=np.bool_))
        if values[0].shape != (self.n_axes,) or values[1].shape != (self.n_axes,) or \
                values[2].shape != (self.n_axes,):
            raise CoordinatorInputError(f'mass_kg, friction_Nspm, converged: expected {self.n_axes} values each, got '
                                        f'shapes {[v.shape for v in values]}')
        return values

    def reset(self) -> None:
        """Forget the PID states; compensation back to zero."""
        self.integral[:] = 0.0
        self.derivative[:] = 0.0
        self._started = False
        self.compensation[:] = 0.0
        self.gains[:] = 1.0

    def kernel_record(self, dt: float, errors: np.ndarray, synergistic: np.ndarray, gains: np.ndarray,
                      compensation: np.ndarray) -> CoordinatorKernel:
        """The coordinator as :func:`.kernels.coordinate` takes it for samples of ``dt`` s: its
        own arrays, which the kernel updates in place, and the output arrays given."""
        schedule = self.schedule
        return CoordinatorKernel(
            kernels.STRATEGY_CODES[self.config.strategy], self.derivative_coefficient(dt), self._started,
            self.settings, self.axis_parameters, self.good_mass, self.good_friction, self.good, schedule.conclusion,
            schedule.output_sets, schedule.area_weights, schedule.moment_weights, self.integral, self.derivative,
            self._last_sync, errors, synergistic, gains, compensation)

    def _record_fields(self, dt: float) -> tuple[Any, ...]:
        """The fields of :meth:`kernel_record` before its outputs, as :func:`.kernels.coordinate`
        takes them from Python (kernels, "Records"), made again only when the interval, the
        PID's history or the derivative filter's coefficient changed (a retune rewrites
        ``settings`` in place)."""
        key = (dt, self._started, self.derivative_coefficient(dt))
        if key != self._record_key:
            n = self.n_axes
            self._record_key = key
            self._record_values = tuple(self.kernel_record(dt, *(np.empty(n) for _ in range(4))))[:-4]
        return self._record_values

    def begin_compiled(self, dt: float) -> CoordinatorKernel:
        """Hand samples of ``dt`` s to the engine's compiled loop: :meth:`kernel_record` with
        fresh output arrays for the stretch (the gains start as the last sample's)."""
        n = self.n_axes
        return self.kernel_record(dt, np.zeros(n), np.zeros(n), self.gains.copy(), np.zeros(n))

    def end_compiled(self, record: CoordinatorKernel, reached: bool, rejected: int) -> None:
        """Take back a compiled stretch begun with ``record``: ``reached``, the loop ran this
        coordinator at least once (its outputs are the last sample's); ``rejected`` converged
        estimates it refused."""
        if reached:
            self._started = self._started or record.strategy >= kernels.ACC
            self.errors, self.synergistic, self.compensation = record.errors, record.synergistic, record.compensation
            self.gains = record.gains
        self.rejected_estimates += rejected

    def derivative_coefficient(self, dt: float) -> float:
        """Coefficient of the coupling derivative's low-pass for a sample of ``dt`` s."""
        if dt != self._alpha_dt:
            self._alpha = 1.0 - math.exp(-2.0 * math.pi * self.config.coupling.derivative_cutoff_hz * dt)
            self._alpha_dt = dt
        return self._alpha

    @staticmethod
    def _settings(config: CoordinatorConfig) -> np.ndarray:
        """The kernel's settings row (:data:`.kernels.SETTINGS`) of ``config``."""
        pid = config.coupling
        return np.array([*schedule_scaling(config.fuzzy), pid.kp, pid.ki, pid.kd, pid.max_compensation_m], dtype=float)

    def retune(self, coupling: CouplingPid) -> None:
        """Take the coupling PID ``coupling`` from the next :meth:`update` on, keeping every
        state (integral, filtered derivative, gains). The kernel reads :attr:`settings`,
        which is rewritten in place (a caller holding it sees the new gains too)."""
        if not isinstance(coupling, CouplingPid):
            raise CoordinatorConfigError(f'retune: a CouplingPid, got {type(coupling).__name__}')
        config = dataclasses.replace(self.config, coupling=coupling)
        self.settings[:] = self._settings(config)
        self.config = config
        self._alpha_dt = math.nan          # the derivative filter's coefficient is computed afresh

    def update(self, t: float, dt: float, reference_m: float, position_m: np.ndarray,
               mass_kg: np.ndarray | None = None, friction_Nspm: np.ndarray | None = None,
               converged: np.ndarray | None = None, target_m: float | None = None,
               reference_accel_mps2: float = 0.0, hold_integral: bool = False) -> np.ndarray:
        """Compensation for the next sample from the encoder positions of this one, m.

        Args:
            t: sample time, s.
            dt: time since the previous sample, s.
            reference_m: r at this sample, m.
            position_m: encoder positions y_i at this sample, m.
            mass_kg: identified masses M_i (``vgacc``), kg.
            friction_Nspm: identified viscous frictions B_i (``vgacc``), N*s/m.
            converged: which identified values may be used; others fall back to nominal.
            target_m: the position the axes are to come to rest at, m (the plain reference
                where ``reference_m`` is a synchronised move; default ``reference_m``): the
                schedule's "distance to the reference" input (``vgacc``).
            reference_accel_mps2: d2r/dt2 at this sample, m/s^2; the coupling integral
                holds while it is not 0 (during a move).
            hold_integral: hold the coupling integral whatever r does (an axis on its own
                way back after a hold, :class:`.profile.RejoinOffsets`).
        """
        if not (math.isfinite(dt) and dt > 0):
            raise CoordinatorConfigError(f'dt = {dt!r} must be a finite time > 0 s')
        strategy = self.config.strategy
        n = self.n_axes
        position = np.ascontiguousarray(position_m, dtype=np.float64)
        if position.shape != (n,):
            raise CoordinatorInputError(f'position_m: expected {n} values, got shape {position.shape}')
        errors, sync, gains, comp = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
        if strategy in ('parallel', 'master-slave'):
            kernels.compensate_plain(strategy == 'master-slave', float(reference_m), position, errors, sync, comp)
            self.errors, self.synergistic, self.compensation = errors, sync, comp
            return comp
        scheduled = strategy == 'vgacc'
        estimates = scheduled and mass_kg is not None and converged is not None
        if estimates:
            mass, friction, usable = self._estimates(mass_kg, friction_Nspm, converged)
        else:
            mass, friction, usable = self.nominal_mass, self.nominal_friction, self.good    # not read
        target = float(reference_m if target_m is None else target_m)
        integrate = reference_accel_mps2 == 0.0 and not hold_integral
        self.rejected_estimates += kernels.coordinate(
            float(reference_m), target, integrate, position, dt, self._started, estimates, mass, friction, usable,
            self._record_fields(dt) + (errors, sync, gains, comp))
        self._started = True
        self.errors, self.synergistic, self.gains, self.compensation = errors, sync, gains, comp
        return comp
