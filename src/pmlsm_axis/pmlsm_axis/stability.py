"""Does an axis's discrete loop settle at its sample time? A check by the loop itself (pure).

The position law's declared ranges are wide (``natural_frequency_radps`` up to 1e4 rad/s),
and whether a set of gains is stable depends on the sample time: the continuous law is
stable for any positive gains, the sampled one is not (issue 27: w T_s = 10 was accepted and
overshot 36 mm into following-error faults). So the axis node checks a set of gains before it
takes it (at start-up and for every live change) by running its own controller
(:class:`~pmlsm_axis.axis.AxisController`, with the observer or the velocity filter, the law,
its limits) on the nominal mover the law assumes,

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

import numpy as np

from .axis import AxisConfig, AxisController

__all__ = ['GROWTH', 'HORIZON_S', 'RINGING_CROSSINGS', 'SETTLED_SHARE', 'STEP_M', 'loop_problem']

#: The reference step of the check, m.
STEP_M = 1e-4
#: How long the check runs the loop, s (the default gains settle in about 0.05 s).
HORIZON_S = 0.4
#: The largest |error| in the last quarter of the horizon, as a share of the step, below
#: which the loop has settled.
SETTLED_SHARE = 0.05
#: Above it, a loop whose error in the last quarter exceeds GROWTH times that of the second
#: grows; one whose error does not shrink and changes sign RINGING_CROSSINGS times or more in
#: the second half rings. A slow loop (small gains) that neither grows nor rings is stable.
GROWTH, RINGING_CROSSINGS = 1.5, 4


def _mover_step(mass: float, friction: float, dt: float) -> tuple[float, float, float, float]:
    """Exact ZOH of M dv/dt = F - B v over dt: x' = x + p v + q F, v' = a v + b F."""
    if friction > 0.0:
        tau = mass / friction
        a = math.exp(-dt / tau)
        return tau * (1.0 - a), (dt - tau * (1.0 - a)) / friction, a, (1.0 - a) / friction
    return dt, dt * dt / (2.0 * mass), 1.0, dt / mass


def loop_problem(config: AxisConfig, sample_time_s: float) -> str | None:
    """What is wrong with ``config``'s loop at ``sample_time_s`` (module docstring), or None."""
    axis = dataclasses.replace(config, soft_limits=dataclasses.replace(config.soft_limits, min_m=-1.0, max_m=1.0),
                               following_error=dataclasses.replace(config.following_error, enabled=False))
    controller = AxisController([axis])
    p, q, a, b = _mover_step(config.nominal_mass_kg, config.nominal_friction_Nspm, sample_time_s)
    samples = max(int(round(HORIZON_S / sample_time_s)), 8)
    x = v = 0.0
    errors = np.empty(samples)
    position = np.zeros(1)
    for k in range(samples):
        position[0] = x
        controller.update(k * sample_time_s, sample_time_s, position, STEP_M, 0.0, 0.0, 0.0, STEP_M)
        force = float(controller.force_N[0])
        x, v = x + p * v + q * force, a * v + b * force
        errors[k] = STEP_M - x
        if not math.isfinite(x) or abs(x) > 1.0:
            return (f'the loop is unstable at T_s = {sample_time_s * 1e3:g} ms: a {STEP_M * 1e6:g} um step on the '
                    f'nominal mover ({config.nominal_mass_kg:g} kg) diverged within {k + 1} samples')
    quarter = samples // 4
    tail = float(np.abs(errors[-quarter:]).max())            # the last quarter
    mid = float(np.abs(errors[quarter:2 * quarter]).max())    # the second
    half = errors[samples // 2:]
    crossings = int(np.count_nonzero(np.signbit(half[1:]) != np.signbit(half[:-1])))
    if tail <= SETTLED_SHARE * STEP_M:
        return None
    if tail > GROWTH * mid or (tail >= mid and crossings >= RINGING_CROSSINGS):
        what = 'grows' if tail > GROWTH * mid else f'rings ({crossings} sign changes in {HORIZON_S / 2:g} s)'
        return (f'the loop does not settle at T_s = {sample_time_s * 1e3:g} ms: after a {STEP_M * 1e6:g} um step on '
                f'the nominal mover ({config.nominal_mass_kg:g} kg) its error {what}, up to {tail * 1e6:.3g} um '
                f'after {0.75 * HORIZON_S:g} s against {mid * 1e6:.3g} um before')
    return None            # slow, but not growing and not ringing: stable
