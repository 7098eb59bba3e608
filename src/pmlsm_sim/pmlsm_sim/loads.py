"""Load disturbances F_L of the paper and a few more, any of them on any axis.

The paper's cases: no load; a spring of 10 N/mm (10 000 N/m) pulling the mover back to its
zero point; and a random force with mean 0 and variance 2 (N^2) from seed 1 (its Fig. 9).
A spring is linear in position and therefore part of :class:`~pmlsm_sim.plant.DrivePlant`'s
model; every other load is a force per position sample computed here.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .errors import SimConfigError


@dataclass(frozen=True)
class SpringLoad:
    """F_L = stiffness * (x - zero): stiffness N/m (paper: 10 N/mm = 1e4 N/m), zero m."""

    stiffness_Npm: float
    zero_m: float = 0.0


@dataclass(frozen=True)
class RandomLoad:
    """Gaussian force, new value every position sample: mean N, variance N^2, seed."""

    mean_N: float = 0.0
    variance_N2: float = 2.0
    seed: int = 1


@dataclass(frozen=True)
class StepLoad:
    """Constant force ``force_N`` (N) applied from ``time_s`` (s) on; for ``duration_s`` (s)
    only if that is > 0 (a pulse: a collision, a tool load), for ever otherwise."""

    time_s: float
    force_N: float
    duration_s: float = 0.0


@dataclass(frozen=True)
class MassChange:
    """Mover mass becomes ``mass_kg`` at ``time_s`` (a payload picked up or dropped)."""

    time_s: float
    mass_kg: float


Load = SpringLoad | RandomLoad | StepLoad | MassChange


class LoadSchedule:
    """The force (N) each axis feels at each position sample, except the spring's.

    Random loads are drawn once for the whole run from their seed, so a run is repeatable and
    independent of how it is stepped. Each axis with a random load gets its own stream:
    ``numpy.random.default_rng([seed, axis])``.

    Args:
        loads: per axis, the loads on that axis.
        n_samples: run length in position samples.
        sample_time_s: position sample time, s.
    """

    def __init__(self, loads: Sequence[Sequence[Load]], n_samples: int, sample_time_s: float) -> None:
        self.n_axes = len(loads)
        self.sample_time_s = sample_time_s
        self._force = np.zeros((n_samples, self.n_axes))
        self.mass_changes: list[tuple[int, int, float]] = []   # (sample, axis, kg)
        self.spring_stiffness_Npm = np.zeros(self.n_axes)
        self.spring_zero_m = np.zeros(self.n_axes)
        spring_moment = np.zeros(self.n_axes)          # sum of k x0 over an axis's springs, N
        t = np.arange(n_samples) * sample_time_s
        for axis, axis_loads in enumerate(loads):
            for load in axis_loads:
                if isinstance(load, SpringLoad):
                    if not (math.isfinite(load.stiffness_Npm) and load.stiffness_Npm >= 0):
                        raise SimConfigError(f'spring stiffness_Npm = {load.stiffness_Npm!r} must be >= 0')
                    self.spring_stiffness_Npm[axis] += load.stiffness_Npm
                    spring_moment[axis] += load.stiffness_Npm * load.zero_m
                elif isinstance(load, RandomLoad):
                    if not (math.isfinite(load.variance_N2) and load.variance_N2 >= 0):
                        raise SimConfigError(f'random variance_N2 = {load.variance_N2!r} must be >= 0')
                    rng = np.random.default_rng([int(load.seed), axis])
                    self._force[:, axis] += rng.normal(load.mean_N, math.sqrt(load.variance_N2), n_samples)
                elif isinstance(load, StepLoad):
                    on = t >= load.time_s - 1e-12
                    if load.duration_s > 0:
                        on &= t < load.time_s + load.duration_s - 1e-12
                    self._force[on, axis] += load.force_N
                elif isinstance(load, MassChange):
                    sample = int(round(load.time_s / sample_time_s))
                    self.mass_changes.append((sample, axis, float(load.mass_kg)))
                else:
                    raise SimConfigError(f'unknown load {load!r}')
        # Springs in parallel act as one of stiffness sum(k) about the point sum(k x0) / sum(k).
        springy = self.spring_stiffness_Npm > 0
        self.spring_zero_m[springy] = spring_moment[springy] / self.spring_stiffness_Npm[springy]
        self.mass_changes.sort()

    def force_N(self, sample: int) -> np.ndarray:
        """Load force per axis at position sample ``sample`` (spring excluded), N."""
        return self._force[sample]
