"""The simulated drive cabinet: N drives with motors, loads and encoders, one sample at a time.

This is what the sim node runs and what the engine runs; both call :meth:`measure` at
sample k, then :meth:`apply` with the current commands answering it.

Drive faults (not safety-rated). :meth:`SimulatedDrives.fault` latches a fault on some
drives (the sim node does so when an axis's commands stop: watchdog, lockstep time-out);
a faulted drive ignores its commands and quick-stops its mover on its own
(:class:`pmlsm_msgs_py.core.quickstop.QuickStop`, from the encoder velocity, on the drive's
commissioning model of the motor), then holds zero current until :meth:`reset_faults`.

Drive trips (physical faults, not numerical ones). After every sample each drive checks its
motor: a current beyond :data:`OVERCURRENT_RATIO` times its peak current (the drive's
overcurrent trip: the current loop keeps |i| near the peak, so only a load or a speed the
drive cannot hold gets there) or a state that is no longer finite latches a fault with code
``overcurrent`` or ``plant_nonfinite`` and the sample it happened in (:attr:`trips`). A
tripped drive switches its torque off and its carriage's holding brake holds the mover where
it was last finite (:meth:`DrivePlant.brake`), so no run goes on with a runaway or a NaN state.

The drive's own limits (:class:`DriveLimits`, not safety-rated), whatever commands reach it.
The current is held within the motor's peak current (as CiA 402's max torque 0x6072 limits
the torque: clamped, no fault). A mover heading out that could no longer stop inside the
software position limits (CiA 402's 0x607D: its stopping point lies outside them) or that
moves faster than the maximum velocity (as 0x6080 bounds the motor speed) latches a drive
fault, ``position_limit`` or ``overspeed``, and the drive quick-stops the mover on its own
ramp. The look-ahead counts on the ramp's deceleration or on 80 % of the drive's peak thrust
on its model of the mover, whichever is less (:func:`look_ahead_decel_mps2`), so an accepted
command cannot carry a mover past a position limit unless the mover is over 1.25 times
heavier than the drive's model of it or a load pushes it on (a hijacked +12 A command ends
in an ``overspeed`` stop a few centimetres on, tested). A mover outside the limits may
always be brought back: only moving further out trips.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from pmlsm_msgs_py.core.quickstop import QuickStop, QuickStopConfig
from pmlsm_msgs_py.core.spec import check_fields, param
from pmlsm_sim.encoder import IncrementalEncoder, read_encoders
from pmlsm_sim.errors import SimConfigError
from pmlsm_sim.loads import Load, LoadSchedule
from pmlsm_sim.motors import CurrentLoopParams, MotorParams
from pmlsm_sim.plant import I_D, I_Q, SATURATED, TRIPPED, V, X, DrivePlant, PlantKernel, apply_in_place


#: A drive trips when |i_d| or |i_q| exceeds this multiple of its peak current.
OVERCURRENT_RATIO = 2.0
TRIP_CODES = {1: 'plant_nonfinite', 2: 'overcurrent', 3: 'position_limit', 4: 'overspeed'}
#: The trips after which the drive quick-stops the mover (the others switch the torque off
#: and the brake holds it).
STOP_TRIPS = ('position_limit', 'overspeed')
#: How late the quick stop starts after the check, s, in sample times: the check runs after
#: the step, the ramp starts with the next one, from a velocity half a sample old.
STOP_LAG_SAMPLES = 3.0
#: The share of a drive's peak thrust its look-ahead counts on for the stop (module docstring).
STOP_FORCE_SHARE = 0.8


def look_ahead_decel_mps2(quick_stop: QuickStopConfig, model: MotorParams) -> float:
    """The deceleration a drive's position look-ahead counts on for its stop, m/s^2: the
    quick-stop ramp's, or what :data:`STOP_FORCE_SHARE` of the drive's peak thrust gives its
    model of the mover, whichever is less."""
    return min(quick_stop.decel_mps2, STOP_FORCE_SHARE * model.peak_force_N / model.mass_kg)


def limit_margin_m(limits: 'DriveLimits', quick_stop: QuickStopConfig, models: Sequence[MotorParams],
                   sample_time_s: float) -> float:
    """How far inside the drives' position limits a mover must be able to stop on its own
    (the controllers' soft limits) for the look-ahead never to trip at up to the maximum
    velocity: its stopping distance from there, with the lag, m."""
    v = limits.max_velocity_mps
    return max(v * v / (2.0 * look_ahead_decel_mps2(quick_stop, m)) + STOP_LAG_SAMPLES * sample_time_s * v
               for m in models)


@dataclass(frozen=True)
class DriveLimits:
    """The drives' own limits, the same for every drive (module docstring; not safety-rated).

    Attributes:
        position_min_m: lower software position limit, m (CiA 402 0x607D sub 1).
        position_max_m: upper software position limit, m (0x607D sub 2).
        max_velocity_mps: largest |v| before an overspeed fault, m/s (as 0x6080).
    """

    position_min_m: float = param(-0.6, 'm', -1e3, 1e3, "lower software position limit of every drive (CiA 402 "
                                  '0x607D): a mover that could no longer stop above it quick-stops with a '
                                  'position_limit fault')
    position_max_m: float = param(0.6, 'm', -1e3, 1e3, 'upper software position limit of every drive (0x607D): '
                                  'a mover that could no longer stop below it quick-stops with a position_limit fault')
    max_velocity_mps: float = param(3.0, 'm/s', 1e-3, 1e3, 'largest |v| of every mover (as 0x6080): beyond it the '
                                    'drive quick-stops with an overspeed fault')

    def __post_init__(self) -> None:
        check_fields(self, 'drive_limits', SimConfigError)
        if not self.position_min_m < self.position_max_m:
            raise SimConfigError(f'drive_limits: position_min_m = {self.position_min_m!r} must be below '
                                 f'position_max_m = {self.position_max_m!r}')


class DrivesKernel(NamedTuple):
    """What the engine's compiled loop reads and writes of the drives
    (:meth:`SimulatedDrives.begin_compiled`, read by field name): the drives' own arrays, so
    what the loop writes is theirs (the two that the Python path rebinds every sample, the
    velocity and the applied current, are made fresh when the stretch begins)."""

    zero_m: np.ndarray              # the encoders' zero, m
    resolution_m: float             # their increment, m
    last_reading: np.ndarray        # the previous encoder reading, m
    velocity_mps: np.ndarray        # the encoder velocity of the last measurement, m/s
    loads_N: np.ndarray             # every sample's load force per axis, N (LoadSchedule.forces_N)
    force_constant: np.ndarray      # k_t, N/A
    applied_iq_A: np.ndarray        # i_q* held over the last sample, A
    last_position: np.ndarray       # the positions before the last step, m
    trip_code: np.ndarray           # plant.trip_check's answer per axis
    trip_limits: np.ndarray         # what trip_check takes, a row per axis
    braked: np.ndarray              # tripped: torque off, the brake holds the mover (bool)
    brake_position_m: np.ndarray    # where it holds it, m
    plant: PlantKernel              # the motors' (DrivePlant.kernel_record)


class SimulatedDrives:
    """Drives, motors, loads and encoders of N axes.

    Args:
        motors: the simulated motors (the truth, not the controllers' nominal models).
        loads: per axis, its loads.
        n_samples: run length in samples (random loads are drawn for all of them).
        sample_time_s: position sample time, s.
        current_loop: current regulator settings.
        encoder_resolution_m: encoder increment, m.
        quick_stop: the drives' quick-stop ramp.
        drive_models: what each drive knows of its motor for the quick stop (its
            commissioning data: the catalogue motors); default ``motors``.
        limits: the drives' position and velocity limits (default :class:`DriveLimits`).
    """

    def __init__(self, motors: Sequence[MotorParams], loads: Sequence[Sequence[Load]], n_samples: int,
                 sample_time_s: float = 1e-3, current_loop: CurrentLoopParams | None = None,
                 encoder_resolution_m: float = 1e-6, quick_stop: QuickStopConfig | None = None,
                 drive_models: Sequence[MotorParams] | None = None, limits: DriveLimits | None = None) -> None:
        self.n_axes = len(motors)
        self.n_samples = n_samples
        self.sample_time_s = sample_time_s
        self.loads = LoadSchedule(loads, n_samples, sample_time_s)
        self.plant = DrivePlant(motors, sample_time_s, current_loop, self.loads.spring_stiffness_Npm,
                                self.loads.spring_zero_m)
        self.encoder = IncrementalEncoder(self.n_axes, encoder_resolution_m)
        self._mass_changes = list(self.loads.mass_changes)
        self._last_reading = np.zeros(self.n_axes)
        self.sample = 0
        models = self._drive_models = list(drive_models or motors)
        self.force_constant = np.array([m.force_constant_NpA for m in models])
        self.quick_stop = QuickStop(np.array([m.mass_kg for m in models]),
                                    np.array([m.viscous_friction_Nspm for m in models]),
                                    np.array([m.peak_force_N for m in models]), quick_stop)
        self.limits = limits = limits or DriveLimits()
        # What trip_check takes, a row per axis (plant.TRIP_* name the columns). The stop's
        # deceleration the look-ahead counts on: the ramp's, or what STOP_FORCE_SHARE of the
        # drive's peak thrust gives its model of the mover, whichever is less (a heavier
        # mover than the model, or a load against the stop, eats the rest).
        qs = self.quick_stop.config
        self.trip_limits = np.array([[OVERCURRENT_RATIO, limits.position_min_m, limits.position_max_m,
                                      limits.max_velocity_mps, look_ahead_decel_mps2(qs, m),
                                      STOP_LAG_SAMPLES * sample_time_s, qs.rest_velocity_mps] for m in models])
        self.faulted = np.zeros(self.n_axes, dtype=bool)
        self.velocity_mps = np.zeros(self.n_axes)       # encoder velocity of the last measurement, m/s
        self.applied_iq_A = np.zeros(self.n_axes)       # i_q* held over the last sample, within the limit, A
        self._measured_sample = -1
        self.braked = np.zeros(self.n_axes, dtype=bool)  # tripped: torque off, mover held by the brake
        self._brake_position = np.zeros(self.n_axes)
        self._last_position = np.zeros(self.n_axes)     # the positions before the last step, m
        self._trip_code = np.zeros(self.n_axes, dtype=np.int64)
        self._compiled_from: int | None = None         # begin_compiled's sample, until end_compiled
        self.trips: list[dict[str, Any]] = []                     # every trip: axis index, code, sample, message


    def warm_up(self) -> None:
        """Load every compiled kernel of a sample (measure, step, the voltage-limited step) on
        throwaway drives of the same motors, so the first real samples are not late by their
        loading time; these drives do not change."""
        warm = SimulatedDrives(self.plant.motors, [[] for _ in range(self.n_axes)], 4, self.sample_time_s,
                               self.plant.current_loop, self.encoder.resolution_m, self.quick_stop.config,
                               self._drive_models, self.limits)
        for _ in range(2):
            warm.measure()
            warm.apply(np.zeros(self.n_axes))
        warm.plant.compile_kernels()
    def measure(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Encoder positions (m), encoder backward-difference velocity (m/s) and measured
        thrust k_t i_q (N) at the current sample; applies mass changes due at this sample."""
        while self._mass_changes and self._mass_changes[0][0] <= self.sample:
            _, axis, mass = self._mass_changes.pop(0)
            self.plant.set_mass(axis, mass)
        n = self.n_axes
        y, velocity = np.empty(n), np.empty(n)
        read_encoders(self.sample == 0, self.sample_time_s, self.encoder.zero_m, self.encoder.resolution_m,
                      self.plant.position_m, self._last_reading, y, velocity)
        self.velocity_mps = velocity
        self._measured_sample = self.sample
        return y, velocity, self.plant.thrust_N

    @property
    def next_mass_change_sample(self) -> int | None:
        """The sample of the next mass change still to come (None: none is)."""
        return self._mass_changes[0][0] if self._mass_changes else None

    def begin_compiled(self, k: int) -> DrivesKernel | None:
        """Hand samples k.. to the compiled loop: the drives' arrays as it steps them (None if
        the drives are not at sample k). The arrays that :meth:`measure` and :meth:`apply`
        rebind every sample (``velocity_mps``, ``applied_iq_A``) are made fresh first, so none
        is shared with a caller's copy."""
        if self.sample != k:
            return None
        self._compiled_from = k
        self.velocity_mps = self.velocity_mps.copy()
        self.applied_iq_A = np.array(self.applied_iq_A, dtype=float)
        return DrivesKernel(self.encoder.zero_m, self.encoder.resolution_m, self._last_reading, self.velocity_mps,
                            self.loads.forces_N, self.force_constant, self.applied_iq_A, self._last_position,
                            self._trip_code, self.trip_limits, self.braked, self._brake_position,
                            self.plant.kernel_record())

    def end_compiled(self, stepped: int, measured: int, tripped: bool) -> None:
        """Take back what the compiled loop did from :meth:`begin_compiled`'s sample on: it
        stepped ``stepped`` samples and measured ``measured``; ``tripped``: a drive tripped in
        the sample after the stepped ones (its step done, the trip not yet latched)."""
        k = self._compiled_from
        if k is None:
            # builtin: a call out of order by the engine's own code
            raise RuntimeError('end_compiled without begin_compiled')
        self._compiled_from = None
        self.sample = k + stepped
        self._measured_sample = k + measured - 1
        if tripped:
            self._trip(self._last_position)
            self.sample += 1

    def fault(self, mask: np.ndarray) -> np.ndarray:
        """Latch a fault on the drives in ``mask``: they quick-stop from the last measured
        velocity and ignore commands until :meth:`reset_faults`. Returns the newly faulted."""
        new = np.asarray(mask, dtype=bool) & ~self.faulted
        self.faulted |= new
        self.quick_stop.engage(new, self.velocity_mps)
        return new

    def reset_faults(self, mask: np.ndarray | None = None) -> np.ndarray:
        """Clear the faults of ``mask`` (default all); return the drives that were faulted."""
        m = np.ones(self.n_axes, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        cleared = m & self.faulted
        self.faulted &= ~m
        self.braked &= ~m
        self.quick_stop.release(m)
        return cleared

    def apply(self, iq_ref_A: np.ndarray) -> None:
        """Hold the current commands over this sample; the drives move to the next sample.

        Faulted drives ignore their command and apply their quick-stop ramp instead
        (``applied_iq_A`` says what was applied)."""
        if self.sample >= self.n_samples:
            # builtin: a step past the run its owner made it for, as indexing past an array
            raise IndexError(f'sample {self.sample} is past the end of the run ({self.n_samples} samples)')
        self._step(iq_ref_A, self.loads.force_N(self.sample))
        self.sample += 1

    def _step(self, iq_ref_A: np.ndarray, load_N: np.ndarray) -> None:
        if np.count_nonzero(self.faulted):
            stop_iq = self.quick_stop.force(self.sample_time_s, self.velocity_mps) / self.force_constant
            iq_ref_A = np.where(self.faulted, stop_iq, iq_ref_A)
        # What the drive really applies: the command within its own current limit (which a
        # controller configured for a bigger drive may exceed); a braked drive none.
        n = self.n_axes
        iq_ref = np.ascontiguousarray(iq_ref_A, dtype=np.float64)
        load = np.ascontiguousarray(load_N, dtype=np.float64)
        if iq_ref.shape != (n,) or load.shape != (n,):
            iq_ref, load = (np.ascontiguousarray(np.broadcast_to(a, (n,))) for a in (iq_ref, load))
        self.applied_iq_A = np.empty(n)
        flags = apply_in_place(iq_ref, load, self.braked, self._brake_position, self.applied_iq_A,
                               self._last_position, self.trip_limits, self._trip_code, self.plant.kernel_fields)
        if flags & SATURATED:
            self.plant.saturated_samples += 1
        if flags & TRIPPED:
            self._trip(self._last_position)

    def _trip(self, last_position: np.ndarray) -> None:
        """Latch the drives whose motor just left its physical range or the drive's limits
        (see the module docstring)."""
        stopping = np.zeros(self.n_axes, dtype=bool)
        braking = np.zeros(self.n_axes, dtype=bool)
        for i in np.flatnonzero(self._trip_code):
            code = TRIP_CODES[int(self._trip_code[i])]
            x, v = self.plant.state[i, X], self.plant.state[i, V]
            if code in STOP_TRIPS:
                if self.faulted[i]:
                    continue              # stopping already (a fault of its own, a quick stop, the brake)
                stopping[i] = True
                lim = self.limits
                detail = (f'v = {v:.4g} m/s at x = {x:.6g} m: past the maximum velocity {lim.max_velocity_mps:g} m/s'
                          if code == 'overspeed' else
                          f'x = {x:.6g} m at v = {v:.4g} m/s could no longer stop inside the position limits '
                          f'[{lim.position_min_m:g}, {lim.position_max_m:g}] m')
                self.trips.append({'axis': int(i), 'code': code, 'sample': int(self.sample),
                                   'message': f'{detail} in sample {self.sample}: quick stop'})
                continue
            if self.braked[i]:
                continue
            braking[i] = True
            position = x if np.isfinite(x) else last_position[i]
            i_d, i_q = abs(self.plant.state[i, I_D]), abs(self.plant.state[i, I_Q])
            which, current = ('i_q', i_q) if i_q >= i_d else ('i_d', i_d)
            detail = (f'|{which}| = {current:.4g} A > {OVERCURRENT_RATIO:g} x peak {self.plant.peak_current[i]:g} A'
                      if code == 'overcurrent' else 'the simulated motor state is no longer finite')
            self._brake_position[i] = position
            self.trips.append({'axis': int(i), 'code': code, 'sample': int(self.sample),
                               'message': f'{detail} in sample {self.sample}: torque off, brake holds the mover '
                                          f'at {position:.6g} m'})
        self.faulted |= stopping | braking
        # A limit: the drive's own ramp from the velocity it measured last.
        self.quick_stop.engage(stopping, self.velocity_mps)
        if braking.any():
            self.braked |= braking
            self.quick_stop.engage(braking, np.zeros(self.n_axes))    # at rest at once: the brake holds it
            self.plant.brake(self.braked, self._brake_position)

    def bring_to_rest(self, max_s: float = 5.0) -> dict[str, Any]:
        """Quick-stop every axis and step the drives until all are at rest (zero current),
        at most ``max_s`` of simulated time; loads keep acting while there are samples.

        Returns figures: samples stepped, time to rest (s), largest distance travelled
        while stopping (m), largest |v| before and after (m/s), whether all are at rest.
        """
        start_position = self.plant.position_m.copy()
        start_speed = float(np.abs(self.plant.velocity_mps).max())
        self.fault(np.ones(self.n_axes, dtype=bool))
        steps = 0
        limit = int(round(max_s / self.sample_time_s))
        zero = np.zeros(self.n_axes)
        while not self.quick_stop.at_rest.all() and steps < limit:
            if self._measured_sample != self.sample:
                self.measure()
            load = self.loads.force_N(self.sample) if self.sample < self.n_samples else zero
            self._step(zero, load)
            self.sample += 1
            steps += 1
        return {'samples': steps, 'time_to_rest_s': steps * self.sample_time_s,
                'max_stop_distance_m': float(np.abs(self.plant.position_m - start_position).max()),
                'max_speed_before_mps': start_speed,
                'max_speed_after_mps': float(np.abs(self.plant.velocity_mps).max()),
                'all_at_rest': bool(self.quick_stop.at_rest.all())}
