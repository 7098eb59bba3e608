"""The simulated drive cabinet: N drives with motors, loads and encoders, one sample at a time.

This is what the sim node runs and what the engine runs; both call :meth:`measure` at
sample k, then :meth:`apply` with the current commands answering it.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .encoder import IncrementalEncoder
from .loads import Load, LoadSchedule
from .motors import CurrentLoopParams, MotorParams
from .plant import DrivePlant


class SimulatedDrives:
    """Drives, motors, loads and encoders of N axes.

    Args:
        motors: the simulated motors (the truth, not the controllers' nominal models).
        loads: per axis, its loads.
        n_samples: run length in samples (random loads are drawn for all of them).
        sample_time_s: position sample time, s.
        current_loop: current regulator settings.
        encoder_resolution_m: encoder increment, m.
    """

    def __init__(self, motors: Sequence[MotorParams], loads: Sequence[Sequence[Load]], n_samples: int,
                 sample_time_s: float = 1e-3, current_loop: CurrentLoopParams | None = None,
                 encoder_resolution_m: float = 1e-6) -> None:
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

    def measure(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Encoder positions (m), encoder backward-difference velocity (m/s) and measured
        thrust k_t i_q (N) at the current sample; applies mass changes due at this sample."""
        while self._mass_changes and self._mass_changes[0][0] <= self.sample:
            _, axis, mass = self._mass_changes.pop(0)
            self.plant.set_mass(axis, mass)
        y = self.encoder.read(self.plant.position_m)
        velocity = (y - self._last_reading) / self.sample_time_s if self.sample else np.zeros(self.n_axes)
        self._last_reading = y
        return y, velocity, self.plant.thrust_N

    def apply(self, iq_ref_A: np.ndarray) -> None:
        """Hold the current commands over this sample; the drives move to the next sample."""
        if self.sample >= self.n_samples:
            raise IndexError(f'sample {self.sample} is past the end of the run ({self.n_samples} samples)')
        self.plant.step(iq_ref_A, self.loads.force_N(self.sample))
        self.sample += 1
