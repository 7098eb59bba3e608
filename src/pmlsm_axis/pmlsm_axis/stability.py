"""Does an axis's discrete loop settle at its sample time? A check by the loop itself (pure).

The position law's declared ranges are wide (``natural_frequency_radps`` up to 1e4 rad/s),
and whether a set of gains is stable depends on the sample time: the continuous law is
stable for any positive gains, the sampled one is not (issue 27: w T_s = 10 was accepted and
overshot 36 mm into following-error faults). So the axis node checks a set of gains before it
takes it (at start-up and for every live change) by running its own controller
(:class:`~pmlsm_axis.axis.AxisController`'s parameters and state, with the observer or the
velocity filter, the law, its limits, through the same compiled sample kernel, in a compiled
loop: bit-identical to calling ``update``, tested) on the nominal mover the law assumes,

    M dv/dt = F - B v,   the thrust held over each sample (zero-order hold, exact),

for a small reference step (:data:`STEP_M`, far inside the thrust limit, so the loop is
nearly the linear one the gains define). A stable loop has brought the error within
:data:`SETTLED_SHARE` of the step by the last quarter of :data:`HORIZON_S`, or (small gains)
is still creeping towards it without ringing; an unstable one grows, or (with the thrust
limit) rings at a constant amplitude. Either is refused with the figures. The mover's true
mass and loads do not enter (the law does not know them); a loop that settles on the
nominal model can still be detuned by them.
"""
from __future__ import annotations

import dataclasses
import math

import numba
import numpy as np

from .axis import AxisConfig, AxisController
from .kernels import (AxisConstants, AxisInputs, AxisOutputs, AxisParameters, AxisState, axis_sample_records,
                      constants_after_sample)
from .errors import AxisInputError

__all__ = ['GROWTH', 'HORIZON_S', 'RINGING_CROSSINGS', 'RINGING_SHRINK', 'SETTLED_SHARE', 'STEP_M', 'loop_problem',
           'verdict']

#: The reference step of the check, m.
STEP_M = 1e-4
#: How long the check runs the loop, s (the default gains settle in about 0.05 s).
HORIZON_S = 0.4
#: The largest |error| in the last quarter of the horizon, as a share of the step, below
#: which the loop has settled.
SETTLED_SHARE = 0.05
#: Above it, a loop whose error in the last quarter exceeds GROWTH times that of the second
#: grows; one whose error has not shrunk below RINGING_SHRINK times that of the second and
#: changes sign RINGING_CROSSINGS times or more in the second half rings. A slow loop (small
#: gains) that neither grows nor rings is stable. (A ring of constant amplitude, a limit
#: cycle at the thrust limit, has its last quarter's peak above or below the second's by
#: chance: w = 2000 rad/s gave 49 against 55 um here, 2026-12-23, where "does not shrink at
#: all" had passed it on another machine.)
GROWTH, RINGING_CROSSINGS, RINGING_SHRINK = 1.5, 4, 0.5


def _mover_step(mass: float, friction: float, dt: float) -> tuple[float, float, float, float]:
    """Exact ZOH of M dv/dt = F - B v over dt: x' = x + p v + q F, v' = a v + b F."""
    if friction > 0.0:
        tau = mass / friction
        a = math.exp(-dt / tau)
        return tau * (1.0 - a), (dt - tau * (1.0 - a)) / friction, a, (1.0 - a) / friction
    return dt, dt * dt / (2.0 * mass), 1.0, dt / mass


@numba.njit(cache=True)
def _step_response(samples: int, dt: float, step: float, mover: np.ndarray, constants: AxisConstants,
                   parameters: AxisParameters, state: AxisState, errors: np.ndarray) -> int:
    """The check's loop, compiled: ``samples`` samples of :func:`.kernels.axis_sample` (one
    axis, as :meth:`AxisController.update` runs it) on the nominal mover (``mover``: the ZOH
    coefficients p, q, a, b of x' = x + p v + q F, v' = a v + b F); the error of each sample
    into ``errors``. Returns the number of samples run (fewer: the kernel refused a sample,
    or the mover left +-1 m)."""
    position, reference, zero, held = np.zeros(1), np.full(1, step), np.zeros(1), np.zeros(1)
    force, target, iq = np.zeros(1), np.zeros(1), np.zeros(1)
    inputs, outputs = AxisInputs(position, reference, zero, zero, zero, held, reference), AxisOutputs(force, target, iq)
    kt = parameters.drive[0, 0]
    x = v = 0.0
    for k in range(samples):
        position[0] = x
        status = axis_sample_records(dt, inputs, constants, parameters, state, outputs)
        if status < 0:
            return k
        constants = constants_after_sample(constants)
        held[0] = kt * iq[0]
        x, v = x + mover[0] * v + mover[1] * force[0], mover[2] * v + mover[3] * force[0]
        errors[k] = step - x
        if not (abs(x) <= 1.0):
            return k + 1
    return samples


def loop_problem(config: AxisConfig, sample_time_s: float) -> str | None:
    """What is wrong with ``config``'s loop at ``sample_time_s`` (module docstring), or None.
    The loop is compiled (:func:`_step_response`): a check took 1.3-5.5 ms here (2026-12-21,
    the machine 2-3x slower than at its fastest; 11-24 ms as Python calls of
    :meth:`AxisController.update`), so a live change of gains in a real-time run costs a
    deadline or a few, not the drives' watchdog."""
    axis = dataclasses.replace(config, soft_limits=dataclasses.replace(config.soft_limits, min_m=-1.0, max_m=1.0),
                               following_error=dataclasses.replace(config.following_error, enabled=False))
    controller = AxisController([axis])
    dt = sample_time_s
    constants = controller.compiled_constants(dt)         # nothing has history yet
    samples = max(int(round(HORIZON_S / dt)), 8)
    errors = np.zeros(samples)
    mover = np.array(_mover_step(config.nominal_mass_kg, config.nominal_friction_Nspm, dt))
    ran = _step_response(samples, dt, STEP_M, mover, constants, controller.parameters, controller.state, errors)
    if ran < samples:
        return (f'the loop is unstable at T_s = {dt * 1e3:g} ms: a {STEP_M * 1e6:g} um step on the nominal mover '
                f'({config.nominal_mass_kg:g} kg) diverged within {ran} samples')
    return verdict(errors, dt, config.nominal_mass_kg)


def verdict(errors: np.ndarray, dt: float, mass_kg: float) -> str | None:
    """The check's judgement of a step response: ``errors`` (m) of the :data:`STEP_M` step,
    one per sample of ``dt`` s over :data:`HORIZON_S`, on a mover of ``mass_kg``: None
    (settled, or slow without growing or ringing) or what is wrong, with the figures."""
    samples = len(errors)
    if samples < 8:
        raise AxisInputError(f'verdict: {samples} samples; a step response of at least 8 is needed (quarters of 2)')
    quarter = samples // 4
    tail = float(np.abs(errors[-quarter:]).max())            # the last quarter
    mid = float(np.abs(errors[quarter:2 * quarter]).max())    # the second
    half = errors[samples // 2:]
    crossings = int(np.count_nonzero(np.signbit(half[1:]) != np.signbit(half[:-1])))
    if tail <= SETTLED_SHARE * STEP_M:
        return None
    if tail > GROWTH * mid or (tail >= RINGING_SHRINK * mid and crossings >= RINGING_CROSSINGS):
        what = 'grows' if tail > GROWTH * mid else f'rings ({crossings} sign changes in {HORIZON_S / 2:g} s)'
        return (f'the loop does not settle at T_s = {dt * 1e3:g} ms: after a {STEP_M * 1e6:g} um step on '
                f'the nominal mover ({mass_kg:g} kg) its error {what}, up to {tail * 1e6:.3g} um '
                f'after {0.75 * HORIZON_S:g} s against {mid * 1e6:.3g} um before')
    return None            # slow, but not growing and not ringing: stable
