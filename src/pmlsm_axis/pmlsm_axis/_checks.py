"""Parameter checks shared by the axis controllers."""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pmlsm_msgs_py.core.spec import param, specs

from .errors import AxisConfigError


def per_axis(name: str, value: float | np.ndarray, n_axes: int, low: float, high: float) -> np.ndarray:
    """Broadcast a scalar or per-axis value to shape (n_axes,) and check its range."""
    arr = np.broadcast_to(np.asarray(value, dtype=float), (n_axes,)).copy()
    if not np.all(np.isfinite(arr)) or np.any(arr < low) or np.any(arr > high):
        raise AxisConfigError(f'{name} = {value!r} is outside the allowed range [{low}, {high}]')
    return arr


def declared_per_axis(cls: type, name: str, value: float | Sequence[float] | np.ndarray, n_axes: int) -> np.ndarray:
    """:func:`per_axis` with the range ``cls`` declares for its field ``name``
    (:mod:`pmlsm_msgs_py.core.spec`): the bounds are written once, on the field."""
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


def nominal_mass_field() -> float:
    """The declaration of a position law's nominal mover mass (AxisConfig's and
    :class:`NominalModel`'s, written once)."""
    return param(5.0, 'kg', 1e-3, 1e4, 'mover mass the law assumes')


def nominal_friction_field() -> float:
    """The declaration of a position law's nominal viscous friction (written once)."""
    return param(15.0, 'N*s/m', 0.0, 1e5, 'viscous friction the law assumes')


@dataclass(frozen=True)
class NominalModel:
    """The mover model a position law is built on, per axis (the ranges its constructor
    checks, from these declarations)."""

    nominal_mass_kg: float = nominal_mass_field()
    nominal_friction_Nspm: float = nominal_friction_field()
    force_limit_N: float = param(600.0, 'N', 1e-3, 1e6, 'largest thrust the drive delivers, k_t I_peak')


def nominal_model(mass_kg: float | np.ndarray, friction_Nspm: float | np.ndarray, force_limit_N: float | np.ndarray,
                  n_axes: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mass kg, friction N*s/m, thrust limit N), each of shape (n_axes,), checked against
    :class:`NominalModel`'s declarations; AxisConfigError names the one outside its range."""
    return (declared_per_axis(NominalModel, 'nominal_mass_kg', mass_kg, n_axes),
            declared_per_axis(NominalModel, 'nominal_friction_Nspm', friction_Nspm, n_axes),
            declared_per_axis(NominalModel, 'force_limit_N', force_limit_N, n_axes))
