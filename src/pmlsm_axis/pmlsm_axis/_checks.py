"""Parameter checks shared by the axis controllers."""
from __future__ import annotations

import math

import numpy as np

from pmlsm_msgs_py.spec import specs

from .errors import AxisConfigError


def per_axis(name: str, value: float | np.ndarray, n_axes: int, low: float, high: float) -> np.ndarray:
    """Broadcast a scalar or per-axis value to shape (n_axes,) and check its range."""
    arr = np.broadcast_to(np.asarray(value, dtype=float), (n_axes,)).copy()
    if not np.all(np.isfinite(arr)) or np.any(arr < low) or np.any(arr > high):
        raise AxisConfigError(f'{name} = {value!r} is outside the allowed range [{low}, {high}]')
    return arr


def declared_per_axis(cls: type, name: str, value: float | np.ndarray, n_axes: int) -> np.ndarray:
    """:func:`per_axis` with the range ``cls`` declares for its field ``name``
    (:mod:`pmlsm_msgs_py.spec`): the bounds are written once, on the field."""
    spec = specs(cls)[name][0]
    low = -math.inf if spec.low is None else spec.low
    high = math.inf if spec.high is None else spec.high
    arr = per_axis(name, value, n_axes, low, high)
    if spec.open_low and np.any(arr == low):
        raise AxisConfigError(f'{name} = {value!r} must be above {low}')
    return arr


def check_dt(dt: float) -> None:
    """Refuse a non-positive or non-finite sample time."""
    if not (math.isfinite(dt) and dt > 0.0):
        raise AxisConfigError(f'dt = {dt!r} must be a finite time > 0 s')
