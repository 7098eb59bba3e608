"""Online identification of N movers: ARX by RLS, mapped to mass M and friction B.

Regression. Eq. 11 with the sampled plant's unit delay, y_k + a1 y_(k-1) + a2 y_(k-2) =
b0 F_(k-1) + b1 F_(k-2), is badly conditioned as it stands: both poles sit next to z = 1,
so y_(k-1) and y_(k-2) are almost the same column, and positions (~1e-2 m) and thrusts
(~1e2 N) differ by four orders of magnitude. An exact linear change of coordinates fixes
both without changing the model:

    (y_k - y_(k-1)) / Y = -(1 + a1 + a2) y_(k-1) / Y + a2 (y_(k-1) - y_(k-2)) / Y
                          + (b0 F/Y) F_(k-1) / F + (b1 F/Y) F_(k-2) / F

with position scale Y (m) and force scale F (N). RLS (Eq. 14) runs on these coordinates;
(a1, a2, b0, b1) follow exactly and :func:`~.zoh.physical_from_arx` turns them into
(M, B, K). theta(0) = 0 in the paper's coordinates (Eq. 15).

Excitation. A square-wave reference leaves the axes standing still for most of each half
period; forgetting then inflates P in every direction (wind-up) and the next step throws the
estimates about. Samples are used only while the mover moves by at least ``min_step_m`` per
sample; otherwise nothing is updated or forgotten. trace(P) is bounded as a second guard.

Model validity. The ZOH model assumes the thrust equals its command over each sample. Right
after a large change of command the drive's current loop (about 0.16 ms time constant, and
voltage-limited for big steps) has not caught up, so the force really applied is smaller:
such samples bias M upwards (by about 4 % on the bench). Samples whose regressor contains a
command change larger than ``max_force_step_N`` are therefore left out.

Termination (Eq. 16). An axis is marked converged and frozen once the relative change per
update of the M and B its coefficients map to stays below ``termination_tolerance`` (M) and
``friction_termination_tolerance`` (B) for ``termination_samples`` consecutive updates, with
coefficients that map to a physical mover. Eq. 16 is applied to the physical values the
gain schedule uses rather than to (a1, a2, b0, b1): a2 alone can look calm while B, which
lives in 1 - a2 (about 3e-3), still moves, and under the bench's random load b0 and b1 jump
by more than 3e-3 per update long after M is settled to 0.3 %. B is known several times less
well than M (its information is the small velocity-proportional part of the thrust), so its
tolerance is wider (2e-2: with 3e-2 one axis of the bench froze with B 25 % high). A frozen
axis keeps checking its a-priori prediction error; if it exceeds ``rearm_error_m`` for
``rearm_samples`` consecutive moving samples (the plant has changed: a payload, a spring),
it re-arms: P = r I and estimation resumes.

Estimates stay physical: (M, B) are published only from coefficients that map to M > 0,
B > 0 within ``mass_bounds_kg`` and ``friction_bounds_Nspm``; otherwise the last good
values are kept.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pmlsm_msgs_py.core.spec import check_fields, param

from .errors import IdentificationConfigError
from .kernels import (NOT_FINITE, VEC_FRICTION, VEC_MASS, IdentifierBlocks, IdentifierConstants, arx_of, state_of,
                      take_sample)
from .rls import RecursiveLeastSquares
from .errors import IdentificationInputError


@dataclass(frozen=True)
class IdentifierConfig:
    """Settings of the online identifier (SI units).

    Attributes:
        sample_time_s: T_s of the ARX model, s.
        forgetting: RLS forgetting factor lambda (the paper: 0.999).
        initial_covariance: r in P(0) = r I, in the scaled coordinates.
        max_covariance_trace: bound on trace(P), scaled coordinates.
        position_scale_m: Y, m.
        force_scale_N: F, N.
        min_step_m: smallest |y_(k-1) - y_(k-2)| for a sample to be used, m.
        max_force_step_N: largest |F_(j) - F_(j-1)| in a used sample's regressor, N.
        termination_tolerance: xi of Eq. 16, for the relative change of M per update.
        friction_termination_tolerance: the same for B.
        termination_samples: consecutive updates below both before freezing.
        rearm_error_m: a-priori one-step prediction error that re-arms a frozen axis, m.
        rearm_samples: consecutive moving samples above it before re-arming.
        max_unstable_rate_per_s: how far outside the unit circle the free mover's integrator
            pole may be estimated and still count as physical, as a continuous rate, 1/s
            (3 /s: a time constant of 0.33 s, five times a 63 ms move, i.e. a stiffness of
            about -s (B + s M) = -110 N/m on the bench's heaviest axis, 1 % of the paper's
            spring. The noise of the closed loop leaves the pole up to +1.7 /s after two moves
            (VG-ACC, no load, seed 3) with M within 0.3 % and B within 9 %; at 1 /s that axis
            never converged in 10 s).
        mass_bounds_kg: physically plausible mass range, kg.
        friction_bounds_Nspm: physically plausible viscous friction range, N*s/m.
    """

    sample_time_s: float = param(1e-3, 's', 1e-5, 1.0, 'T_s of the ARX model (the scenario\'s sample time)')
    forgetting: float = param(0.999, '', 1e-6, 1.0, 'RLS forgetting factor lambda (the paper: 0.999)')
    initial_covariance: float = param(100.0, '', 1e-12, 1e12, 'r in P(0) = r I, in the scaled coordinates')
    max_covariance_trace: float = param(1e4, '', 1e-12, 1e30, 'bound on trace(P), scaled coordinates')
    position_scale_m: float = param(1e-3, 'm', 1e-12, 1e3, 'Y, the position scale of the regression')
    force_scale_N: float = param(1000.0, 'N', 1e-9, 1e9, 'F, the force scale of the regression')
    min_step_m: float = param(5e-6, 'm', 0.0, 1.0, 'smallest |y_(k-1) - y_(k-2)| for a sample to be used')
    max_force_step_N: float = param(50.0, 'N', 0.0, 1e9, 'largest |F_(j) - F_(j-1)| in a used sample\'s '
                                    'regressor')
    termination_tolerance: float = param(3e-3, '', 0.0, 1.0, 'xi of Eq. 16, for the relative change of M per '
                                         'update')
    friction_termination_tolerance: float = param(2e-2, '', 0.0, 1.0, 'xi of Eq. 16 for B')
    termination_samples: int = param(20, 'updates', 1, 10**9, 'consecutive updates below both tolerances '
                                     'before freezing')
    rearm_error_m: float = param(10e-6, 'm', 0.0, 1.0, 'a-priori prediction error that re-arms a frozen axis')
    rearm_samples: int = param(10, 'samples', 1, 10**9, 'consecutive moving samples above it before re-arming')
    max_unstable_rate_per_s: float = param(3.0, '1/s', 0.0, 100.0, 'how far outside the unit circle the free '
                                           'mover\'s integrator pole may be estimated and still count as '
                                           'physical')
    mass_bounds_kg: tuple[float, float] = param((0.1, 500.0), 'kg', 0.0, 1e6, 'physically plausible mass '
                                                'range [low, high]', open_low=True)
    friction_bounds_Nspm: tuple[float, float] = param((0.01, 5000.0), 'N*s/m', 0.0, 1e6, 'physically '
                                                      'plausible viscous friction range [low, high]',
                                                      open_low=True)

    def __post_init__(self) -> None:
        check_fields(self, 'identification', IdentificationConfigError)


class MoverIdentifier:
    """Identifies (a1, a2, b0, b1) and (M, B) of N movers from encoder positions and thrust.

    Args:
        n_axes: number of axes.
        config: settings.
        nominal_mass_kg, nominal_friction_Nspm: values reported until a first estimate
            exists (never used as estimates by the coordinator: see ``converged``).

    Its kernels' inputs are two named records: :attr:`constants` (the settings) and
    :attr:`state` (every array a sample updates, which the public attributes below are).
    A sample is :func:`.kernels.take_sample` (its regression row and, where it informs some
    axis, what it learns), which the engine's compiled loop runs too.
    """

    def __init__(self, n_axes: int, config: IdentifierConfig | None = None,
                 nominal_mass_kg: np.ndarray | float = np.nan,
                 nominal_friction_Nspm: np.ndarray | float = np.nan) -> None:
        self.config = cfg = config or IdentifierConfig()
        self.n_axes = n = n_axes
        ys, fs = cfg.position_scale_m, cfg.force_scale_N
        # theta(0) = 0 in (a1, a2, b0, b1) is [1 + 0 + 0, 0, 0, 0] in the scaled coordinates.
        self.rls = RecursiveLeastSquares(n, 4, cfg.forgetting, cfg.initial_covariance,
                                         cfg.max_covariance_trace, theta0=np.array([1.0, 0.0, 0.0, 0.0]))
        ts = float(cfg.sample_time_s)
        self.constants = IdentifierConstants(
            float(ys), float(fs), float(cfg.min_step_m), float(cfg.max_force_step_N), self.rls.forgetting,
            self.rls.max_trace, self.rls.initial_covariance, ts, math.exp(cfg.max_unstable_rate_per_s * ts),
            ys / fs, float(cfg.mass_bounds_kg[0]), float(cfg.mass_bounds_kg[1]), float(cfg.friction_bounds_Nspm[0]),
            float(cfg.friction_bounds_Nspm[1]),
            float(cfg.termination_tolerance), float(cfg.friction_termination_tolerance),
            int(cfg.termination_samples), float(cfg.rearm_error_m), int(cfg.rearm_samples))
        self.blocks = blocks = IdentifierBlocks(
            samples=np.zeros(1, dtype=np.int64), history=np.zeros((2, n)), theta=self.rls.theta,
            covariance=self.rls.covariance, phi=np.zeros((n, 4)), arx=np.zeros((n, 4)), mapped=np.zeros((3, n)),
            vectors=np.zeros((9, n)), flags=np.zeros((8, n), dtype=np.bool_), counts=np.zeros((4, n), dtype=np.int64))
        blocks.vectors[VEC_MASS] = np.broadcast_to(np.asarray(nominal_mass_kg, dtype=float), (n,))
        blocks.vectors[VEC_FRICTION] = np.broadcast_to(np.asarray(nominal_friction_Nspm, dtype=float), (n,))
        self.state = st = state_of(*blocks)          # the blocks' rows by name (views)
        self.mass_kg, self.friction_Nspm, self.stiffness_Npm = st.mass_kg, st.friction_Nspm, st.stiffness_Npm
        self.has_estimate, self.converged = st.has_estimate, st.converged
        self.updates, self.rearms = st.updates, st.rearms
        # The records as take_sample takes them from Python: plain tuples (kernels, "Records").
        self._constant_fields, self._block_fields = tuple(self.constants), tuple(blocks)
        self._none_updated = np.zeros(n, dtype=bool)         # update()'s answer on most samples
        self._none_updated.flags.writeable = False

    def restart_history(self) -> None:
        """Forget the samples before the next one: the ARX rows need y_(k-1), y_(k-2) and
        the thrusts of consecutive samples, so after a gap in the samples (a real-time stall,
        the drives stepping the passed slots) the estimates are not updated until two new
        consecutive samples are in. The estimates and the covariance stay as they are."""
        self.state.samples[0] = 0

    @property
    def samples(self) -> int:
        """Samples taken since the history (re)started (two are needed before a regression)."""
        return int(self.state.samples[0])

    @property
    def arx(self) -> np.ndarray:
        """Current (a1, a2, b0, b1) per axis, shape (N, 4)."""
        out = np.empty_like(self.rls.theta)
        arx_of(self.rls.theta, self.constants.to_arx, out)
        return out

    def update(self, t: float, dt: float, position_m: np.ndarray, force_N: np.ndarray) -> np.ndarray:
        """Take the sample y_k (encoder, m) and F_(k-1) (thrust command held since t - dt, N).

        Returns the mask of axes whose estimates were updated (a shared read-only array when
        none was).
        """
        cfg, s = self.config, self.state
        if not (math.isfinite(dt) and abs(dt - cfg.sample_time_s) <= 1e-3 * cfg.sample_time_s):
            raise IdentificationConfigError(f'dt = {dt!r} s differs from sample_time_s = {cfg.sample_time_s} s')
        y = np.ascontiguousarray(position_m, dtype=np.float64)
        force = np.ascontiguousarray(force_N, dtype=np.float64)
        if y.shape != (self.n_axes,) or force.shape != (self.n_axes,):
            raise IdentificationInputError('position_m and force_N must be finite arrays of one value per axis')
        flags = take_sample(y, force, self._constant_fields, self._block_fields)
        if flags == NOT_FINITE:
            raise IdentificationInputError('position_m and force_N must be finite arrays of one value per axis')
        if not flags:
            return self._none_updated
        return s.learning.copy()
