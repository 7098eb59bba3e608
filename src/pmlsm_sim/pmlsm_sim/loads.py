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

from pmlsm_msgs_py.core.spec import check_fields, param
from pmlsm_sim.errors import SimConfigError


@dataclass(frozen=True)
class SpringLoad:
    """F_L = stiffness * (x - zero): stiffness N/m (paper: 10 N/mm = 1e4 N/m), zero m."""

    stiffness_Npm: float = param(unit='N/m', low=0.0, high=1e7, description='spring rate (the paper: 10 N/mm '
                                 '= 1e4 N/m)')
    zero_m: float = param(0.0, 'm', -100.0, 100.0, 'where the spring is relaxed')

    def __post_init__(self) -> None:
        check_fields(self, 'spring', SimConfigError)


@dataclass(frozen=True)
class RandomLoad:
    """Gaussian force, new value every position sample: mean N, variance N^2, seed."""

    mean_N: float = param(0.0, 'N', -1e4, 1e4, 'mean of the Gaussian force')
    variance_N2: float = param(2.0, 'N^2', 0.0, 1e8, 'variance of the Gaussian force (the paper: 2)')
    seed: int = param(1, '', 0, 2**32 - 1, 'seed of its random stream (default: the scenario\'s seed)')

    def __post_init__(self) -> None:
        check_fields(self, 'random', SimConfigError)


@dataclass(frozen=True)
class StepLoad:
    """Constant force ``force_N`` (N) applied from ``time_s`` (s) on; for ``duration_s`` (s)
    only if that is > 0 (a pulse: a collision, a tool load), for ever otherwise."""

    time_s: float = param(unit='s', low=0.0, high=1e6, description='when the force starts')
    force_N: float = param(unit='N', low=-1e5, high=1e5, description='the constant force')
    duration_s: float = param(0.0, 's', 0.0, 1e6, 'how long it acts (0: for ever)')

    def __post_init__(self) -> None:
        check_fields(self, 'step', SimConfigError)


@dataclass(frozen=True)
class MassChange:
    """Mover mass becomes ``mass_kg`` at ``time_s`` (a payload picked up or dropped)."""

    time_s: float = param(unit='s', low=0.0, high=1e6, description='when the mass changes')
    mass_kg: float = param(unit='kg', low=0.05, high=1000.0, description='the new moving mass')

    def __post_init__(self) -> None:
        check_fields(self, 'mass', SimConfigError)


Load = SpringLoad | RandomLoad | StepLoad | MassChange

#: The loads by the ``kind`` a scenario file and the sim's parameters name them with.
LOAD_KINDS: dict[str, type] = {'spring': SpringLoad, 'random': RandomLoad, 'step': StepLoad, 'mass': MassChange}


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
                    self.spring_stiffness_Npm[axis] += load.stiffness_Npm
                    spring_moment[axis] += load.stiffness_Npm * load.zero_m
                elif isinstance(load, RandomLoad):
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

    @property
    def forces_N(self) -> np.ndarray:
        """Every sample's load force per axis (spring excluded), N, shape (samples, axes):
        the table the compiled loop indexes (the schedule's own; not to be written)."""
        return self._force
