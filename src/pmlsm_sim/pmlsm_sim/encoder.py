"""Incremental linear encoder: quantizes the mover position to its resolution."""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from pmlsm_msgs_py.core.spec import check_fields, param
from pmlsm_sim.errors import SimConfigError


@dataclass(frozen=True)
class Encoder:
    """Encoder of every axis: resolution, m."""

    resolution_m: float = param(1e-6, 'm', 1e-10, 1e-2, 'encoder increment of every axis')

    def __post_init__(self) -> None:
        check_fields(self, 'encoder', SimConfigError)


@numba.njit(cache=True)
def quantize(position: np.ndarray, zero: np.ndarray, resolution: float, scale: float, out: np.ndarray) -> None:
    """floor((x - zero) / resolution + 1e-9) * scale per axis: whole increments counted
    (``scale`` 1) or the reading, m (``scale`` = resolution)."""
    for i in range(position.shape[0]):
        out[i] = np.floor((position[i] - zero[i]) / resolution + 1e-9) * scale


@numba.njit(cache=True)
def read_encoders(first: bool, dt: float, zero: np.ndarray, resolution: float, position: np.ndarray,
                  last_reading: np.ndarray, reading: np.ndarray, velocity: np.ndarray) -> None:
    """One measurement of the drives (:meth:`pmlsm_sim.drives.SimulatedDrives.measure` and the
    engine's compiled loop): each encoder's ``reading`` of the true ``position`` (m,
    :func:`quantize`) and its backward-difference ``velocity`` over ``dt`` s from
    ``last_reading`` (m/s; 0 at the ``first`` sample), which then becomes this reading."""
    quantize(position, zero, resolution, resolution, reading)
    for i in range(reading.shape[0]):
        velocity[i] = 0.0 if first else (reading[i] - last_reading[i]) / dt
        last_reading[i] = reading[i]


class IncrementalEncoder:
    """Counts whole increments of ``resolution_m`` from a zero point set before motion.

    Like a real incremental encoder read by a counter, the reading is
    ``floor((x - zero) / resolution) * resolution``: it changes only when the mover crosses a
    graduation, so it lies 0 to 1 increment below the true position.

    Args:
        n_axes: number of encoders.
        resolution_m: length of one increment, m (the paper: 1 um).
    """

    def __init__(self, n_axes: int, resolution_m: float = 1e-6) -> None:
        if not (np.isfinite(resolution_m) and 1e-10 <= resolution_m <= 1e-2):
            raise SimConfigError(f'encoder resolution_m = {resolution_m!r} is outside [1e-10, 0.01]')
        self.resolution_m = float(resolution_m)
        self.zero_m = np.zeros(n_axes)

    def set_zero(self, position_m: np.ndarray) -> None:
        """Set the zero point (the paper sets it by hand before operation), m."""
        self.zero_m = np.array(position_m, dtype=float)

    def counts(self, position_m: np.ndarray) -> np.ndarray:
        """Whole increments counted from the zero point."""
        return self._quantized(position_m, 1.0)

    def read(self, position_m: np.ndarray) -> np.ndarray:
        """Measured positions, m."""
        return self._quantized(position_m, self.resolution_m)

    def _quantized(self, position_m: np.ndarray, scale: float) -> np.ndarray:
        """floor((x - zero) / resolution + 1e-9) * scale, in the broadcast shape of x and the zero."""
        position = np.asarray(position_m, dtype=np.float64)
        zero = self.zero_m
        if position.ndim == 1 and position.shape == zero.shape:
            out: np.ndarray = np.empty(position.shape[0])
            quantize(position, zero, self.resolution_m, scale, out)
            return out
        position, zero = (np.ascontiguousarray(a, dtype=np.float64) for a in np.broadcast_arrays(position, zero))
        out = np.empty(position.shape)
        quantize(position.reshape(-1), zero.reshape(-1), self.resolution_m, scale, out.reshape(-1))
        return out
