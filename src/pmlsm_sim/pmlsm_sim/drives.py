"""The simulated drive cabinet: N drives with motors, loads and encoders, one sample at a time.

This is what the sim node runs and what the engine runs; both call :meth:`measure` at
sample k, then :meth:`apply` with the current commands answering it.

Drive faults (not safety-rated). :meth:`SimulatedDrives.fault` latches a fault on some
drives (the sim node does so when an axis's commands stop: watchdog, lockstep time-out);
a faulted drive ignores its commands and quick-stops its mover on its own
(:class:`pmlsm_msgs_py.quickstop.QuickStop`, from the encoder velocity, on the drive's
commissioning model of the motor), then holds zero current until :meth:`reset_faults`.

Drive trips (physical faults, not numerical ones). After every sample each drive checks its
motor: a current beyond :data:`OVERCURRENT_RATIO` times its peak current (the drive's
overcurrent trip: the current loop keeps |i| near the peak, so only a load or a speed the
drive cannot hold gets there) or a state that is no longer finite latches a fault with code
``overcurrent`` or ``plant_nonfinite`` and the sample it happened in (:attr:`trips`). A
tripped drive switches its torque off and its carriage's holding brake holds the mover where
it was last finite (:meth:`DrivePlant.brake`), so no run goes on with a runaway or a NaN state.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from pmlsm_msgs_py.quickstop import QuickStop, QuickStopConfig

from .encoder import IncrementalEncoder
from .loads import Load, LoadSchedule
from .motors import CurrentLoopParams, MotorParams
from .plant import I_D, I_Q, X, DrivePlant, trip_check

if TYPE_CHECKING:
    from .cabinet import Cabinet

#: A drive trips when |i_d| or |i_q| exceeds this multiple of its peak current.
OVERCURRENT_RATIO = 2.0
TRIP_CODES = {1: 'plant_nonfinite', 2: 'overcurrent'}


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
    """

    def __init__(self, motors: Sequence[MotorParams], loads: Sequence[Sequence[Load]], n_samples: int,
                 sample_time_s: float = 1e-3, current_loop: CurrentLoopParams | None = None,
                 encoder_resolution_m: float = 1e-6, quick_stop: QuickStopConfig | None = None,
                 drive_models: Sequence[MotorParams] | None = None) -> None:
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
        self.faulted = np.zeros(self.n_axes, dtype=bool)
        self.velocity_mps = np.zeros(self.n_axes)       # encoder velocity of the last measurement, m/s
        self.applied_iq_A = np.zeros(self.n_axes)       # i_q* held over the last sample, within the limit, A
        self._measured_sample = -1
        self.braked = np.zeros(self.n_axes, dtype=bool)  # tripped: torque off, mover held by the brake
        self._brake_position = np.zeros(self.n_axes)
        self._last_position = np.zeros(self.n_axes)     # the positions before the last step, m
        self._trip_code = np.zeros(self.n_axes, dtype=np.int64)
        self.trips: list[dict] = []                     # every trip: axis index, code, sample, message


    @classmethod
    def from_cabinet(cls, cabinet: Cabinet, n_samples: int, sample_time_s: float,
                     quick_stop: QuickStopConfig | None = None) -> SimulatedDrives:
        """The drives of ``cabinet`` (:mod:`pmlsm_sim.cabinet`) for a run of ``n_samples``."""
        return cls(cabinet.motors, cabinet.loads, n_samples, sample_time_s, cabinet.current_loop,
                   cabinet.encoder.resolution_m, quick_stop, cabinet.drive_models)

    def warm_up(self) -> None:
        """Load every compiled kernel of a sample (measure, step, the voltage-limited step) on
        throwaway drives of the same motors, so the first real samples are not late by their
        loading time; these drives do not change."""
        warm = SimulatedDrives(self.plant.motors, [[] for _ in range(self.n_axes)], 4, self.sample_time_s,
                               self.plant.current_loop, self.encoder.resolution_m, self.quick_stop.config,
                               self._drive_models)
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
        y = self.encoder.read(self.plant.position_m)
        velocity = (y - self._last_reading) / self.sample_time_s if self.sample else np.zeros(self.n_axes)
        self._last_reading = y
        self.velocity_mps = velocity
        self._measured_sample = self.sample
        return y, velocity, self.plant.thrust_N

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
            raise IndexError(f'sample {self.sample} is past the end of the run ({self.n_samples} samples)')
        self._step(iq_ref_A, self.loads.force_N(self.sample))
        self.sample += 1

    def _step(self, iq_ref_A: np.ndarray, load_N: np.ndarray) -> None:
        if np.count_nonzero(self.faulted):
            stop_iq = self.quick_stop.force(self.sample_time_s, self.velocity_mps) / self.force_constant
            iq_ref_A = np.where(self.faulted, stop_iq, iq_ref_A)
        # What the drive really applies: the command within its own current limit (which a
        # controller configured for a bigger drive may exceed).
        peak = self.plant.peak_current
        self.applied_iq_A = np.minimum(np.maximum(np.asarray(iq_ref_A, dtype=float), -peak), peak)
        braked = bool(self.braked.any())
        if braked:
            self.applied_iq_A[self.braked] = 0.0
        np.copyto(self._last_position, self.plant.position_m)     # where each mover was last finite
        self.plant.step(self.applied_iq_A, load_N)
        if braked:
            self.plant.brake(self.braked, self._brake_position)
        if trip_check(self.plant.state, peak, OVERCURRENT_RATIO, self._trip_code):
            self._trip(self._last_position)

    def _trip(self, last_position: np.ndarray) -> None:
        """Latch the drives whose motor just left its physical range (see the module docstring)."""
        new = (self._trip_code != 0) & ~self.braked
        for i in np.flatnonzero(new):
            code = TRIP_CODES[int(self._trip_code[i])]
            x = self.plant.state[i, X]
            position = x if np.isfinite(x) else last_position[i]
            i_d, i_q = abs(self.plant.state[i, I_D]), abs(self.plant.state[i, I_Q])
            which, current = ('i_q', i_q) if i_q >= i_d else ('i_d', i_d)
            detail = (f'|{which}| = {current:.4g} A > {OVERCURRENT_RATIO:g} x peak {self.plant.peak_current[i]:g} A'
                      if code == 'overcurrent' else 'the simulated motor state is no longer finite')
            self._brake_position[i] = position
            self.trips.append({'axis': int(i), 'code': code, 'sample': int(self.sample),
                               'message': f'{detail} in sample {self.sample}: torque off, brake holds the mover '
                                          f'at {position:.6g} m'})
        self.braked |= new
        self.faulted |= new
        self.quick_stop.engage(new, np.zeros(self.n_axes))    # at rest at once: the brake holds it
        self.plant.brake(self.braked, self._brake_position)

    def bring_to_rest(self, max_s: float = 5.0) -> dict:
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
