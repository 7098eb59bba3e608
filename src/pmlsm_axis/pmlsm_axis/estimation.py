"""Mover velocity from the encoder, as the position loop sees it (never the plant's true v)."""
from __future__ import annotations

import math

import numpy as np

from ._checks import check_dt
from .errors import AxisConfigError
from .kernels import velocity_step


class EncoderVelocityEstimator:
    """Backward difference of encoder positions through a first-order low-pass filter.

    One encoder increment per sample is a velocity step of resolution/T_s (1 mm/s for 1 um at
    1 kHz); the filter (cut-off ``cutoff_hz``) smooths it at the cost of a lag of about
    1/(2 pi f_c).

    Args:
        n_axes: number of axes.
        cutoff_hz: low-pass cut-off frequency, Hz.
    """

    def __init__(self, n_axes: int, cutoff_hz: float = 250.0) -> None:
        if not (math.isfinite(cutoff_hz) and 1.0 <= cutoff_hz <= 1e5):
            raise AxisConfigError(f'velocity cutoff_hz = {cutoff_hz!r} is outside [1, 100000]')
        self.cutoff_hz = float(cutoff_hz)
        self.velocity = np.zeros(n_axes)
        self.last_position_m = np.zeros(n_axes)
        self.started = False
        self._alpha, self._alpha_dt = 0.0, math.nan     # filter coefficient for the last dt

    def reset(self) -> None:
        """Forget the history; the next sample gives zero velocity."""
        self.velocity[:] = 0.0
        self.started = False

    def coefficient(self, dt: float) -> float:
        """The low-pass filter's coefficient for the sample time ``dt`` (s), 1 - exp(-2 pi f_c dt)."""
        if dt != self._alpha_dt:
            self._alpha = 1.0 - math.exp(-2.0 * math.pi * self.cutoff_hz * dt)
            self._alpha_dt = dt
        return self._alpha

    def update(self, t: float, dt: float, position_m: np.ndarray) -> np.ndarray:
        """Velocity estimate after the encoder sample ``position_m`` taken at ``t``, m/s.

        Test reference: production runs this step fused in :func:`pmlsm_axis.kernels.axis_sample`
        (``tests/unit/test_axis_fused.py`` checks the two agree bit for bit).
        """
        check_dt(dt)
        velocity_step(np.asarray(position_m, dtype=np.float64).reshape(-1), dt, self.coefficient(dt), self.started,
                      self.velocity, self.last_position_m)
        self.started = True
        return self.velocity
