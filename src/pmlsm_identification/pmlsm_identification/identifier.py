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
from typing import NamedTuple

import numba
import numpy as np

from pmlsm_msgs_py.spec import check_fields, param

from .errors import IdentificationConfigError
from .rls import RecursiveLeastSquares, rls_step
from .zoh import physical_rows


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


@numba.njit(cache=True, inline='always')
def _informative(i: int, y1: np.ndarray, y2: np.ndarray, force: np.ndarray, f1: np.ndarray, f2: np.ndarray,
                 min_step: float, max_force_step: float) -> bool:
    """Whether axis ``i``'s regression row carries information: it moved by >= min_step (m)
    between y_(k-2) and y_(k-1), and no thrust step in F_(k-3..k-1) exceeds max_force_step (N)."""
    return (abs(y1[i] - y2[i]) >= min_step and abs(force[i] - f1[i]) <= max_force_step
            and abs(f1[i] - f2[i]) <= max_force_step)


@numba.njit(cache=True)
def _regression_row(y: np.ndarray, force: np.ndarray, y1: np.ndarray, y2: np.ndarray, f1: np.ndarray,
                    f2: np.ndarray, ys: float, fs: float, min_step: float, max_force_step: float, phi: np.ndarray,
                    target: np.ndarray, moving: np.ndarray) -> None:
    """The scaled increment-form regression of every axis (module docstring) and which axes
    carry information: moving by >= min_step with no command step > max_force_step.
    ``force`` is F_(k-1), ``f1`` F_(k-2), ``f2`` F_(k-3)."""
    for i in range(y.shape[0]):
        phi[i, 0] = -y1[i] / ys
        phi[i, 1] = (y1[i] - y2[i]) / ys
        phi[i, 2] = force[i] / fs
        phi[i, 3] = f1[i] / fs
        target[i] = (y[i] - y1[i]) / ys
        moving[i] = _informative(i, y1, y2, force, f1, f2, min_step, max_force_step)


_NOT_FINITE = -1     # _take_sample: an input is NaN or infinite (nothing was updated)
_LEARNING = 1        # _take_sample: some axis takes this sample into its estimate
_FROZEN_MOVING = 2   # _take_sample: some converged axis moves (its prediction is watched)


@numba.njit(cache=True)
def _take_sample(y: np.ndarray, force: np.ndarray, history: np.ndarray, f1: np.ndarray, f2: np.ndarray,
                 regress: bool, ys: float, fs: float, min_step: float, max_force_step: float, converged: np.ndarray,
                 phi: np.ndarray, target: np.ndarray, moving: np.ndarray, learning: np.ndarray,
                 frozen_moving: np.ndarray) -> int:
    """The per-sample part of :meth:`MoverIdentifier.update` that every sample runs: check
    y_k (m) and F_(k-1) (N) are finite; with ``regress`` (two earlier samples exist), the
    regression row and the masks of the axes that learn from it (moving, not converged) and
    of the converged axes that move; then shift the history (``history`` = [y_(k-1),
    y_(k-2)], ``f1`` = F_(k-2), ``f2`` = F_(k-3)) by one sample. Returns
    :data:`_NOT_FINITE` (nothing updated) or the OR of :data:`_LEARNING`, :data:`_FROZEN_MOVING`."""
    n = y.shape[0]
    for i in range(n):
        if not (math.isfinite(y[i]) and math.isfinite(force[i])):
            return _NOT_FINITE
    flags = 0
    if regress:
        _regression_row(y, force, history[0], history[1], f1, f2, ys, fs, min_step, max_force_step, phi, target,
                        moving)
        for i in range(n):
            learning[i] = moving[i] and not converged[i]
            frozen_moving[i] = moving[i] and converged[i]
            flags |= (_LEARNING if learning[i] else 0) | (_FROZEN_MOVING if frozen_moving[i] else 0)
    else:
        learning[:] = False
        frozen_moving[:] = False
    for i in range(n):
        history[1, i] = history[0, i]
        history[0, i] = y[i]
        f2[i] = f1[i]
        f1[i] = force[i]
    return flags


@numba.njit(cache=True)
def _take_physical(rows: np.ndarray, mass: np.ndarray, friction: np.ndarray, stiffness: np.ndarray,
                   valid: np.ndarray, lo_m: float, hi_m: float, lo_b: float, hi_b: float, mass_kg: np.ndarray,
                   friction_Nspm: np.ndarray, stiffness_Npm: np.ndarray, has_estimate: np.ndarray,
                   ok: np.ndarray) -> None:
    """``ok``: the ``rows`` whose coefficients map to a plausible mover (M kg in [lo_m, hi_m],
    B N*s/m in [lo_b, hi_b]; NaN is not plausible); they take these physical values in place."""
    for i in range(rows.shape[0]):
        ok[i] = (rows[i] and valid[i] and mass[i] >= lo_m and mass[i] <= hi_m and friction[i] >= lo_b
                 and friction[i] <= hi_b)
        if ok[i]:
            mass_kg[i], friction_Nspm[i], stiffness_Npm[i] = mass[i], friction[i], stiffness[i]
            has_estimate[i] = True


@numba.njit(cache=True)
def _terminate_step(mass_before: np.ndarray, friction_before: np.ndarray, mass: np.ndarray,
                    friction: np.ndarray, learning: np.ndarray, physical: np.ndarray, mass_tolerance: float,
                    friction_tolerance: float, termination_samples: int, updates: np.ndarray, quiet: np.ndarray,
                    converged: np.ndarray) -> None:
    """Eq. 16 per axis, in place: an axis that learned this sample (``learning``) and whose
    M and B changed by less than ``mass_tolerance`` and ``friction_tolerance`` relative to
    their values before it, with a ``physical`` mapping, counts a calm update;
    ``termination_samples`` calm updates in a row freeze it (``converged``)."""
    for i in range(mass.shape[0]):
        if not learning[i]:
            continue
        calm = abs(mass[i] - mass_before[i]) < mass_tolerance * abs(mass_before[i])
        calm = calm and abs(friction[i] - friction_before[i]) < friction_tolerance * abs(friction_before[i])
        updates[i] += 1
        quiet[i] = quiet[i] + 1 if (calm and physical[i]) else 0
        if physical[i] and quiet[i] >= termination_samples:
            converged[i] = True


@numba.njit(cache=True)
def _watch_step(error_m: np.ndarray, frozen_moving: np.ndarray, rearm_error: float, rearm_samples: int,
                surprise: np.ndarray, quiet: np.ndarray, converged: np.ndarray, rearms: np.ndarray,
                rearm: np.ndarray) -> bool:
    """The re-arm watch per axis, in place: a converged axis that moves (``frozen_moving``)
    with an a-priori prediction error above ``rearm_error`` (m) for ``rearm_samples``
    samples in a row is un-frozen and marked in ``rearm`` (its covariance is the caller's to
    restart). Returns whether some axis re-armed."""
    any_rearm = False
    for i in range(error_m.shape[0]):
        rearm[i] = False
        if frozen_moving[i]:
            surprise[i] = surprise[i] + 1 if abs(error_m[i]) > rearm_error else 0
            if surprise[i] >= rearm_samples:
                rearm[i] = True
                any_rearm = True
                converged[i] = False
                rearms[i] += 1
                quiet[i] = 0
                surprise[i] = 0
    return any_rearm


class IdentifierConstants(NamedTuple):
    """The identifier's settings as its kernels read them, made once from
    :class:`IdentifierConfig` (:attr:`MoverIdentifier.constants`)."""

    position_scale_m: float       # Y, m
    force_scale_N: float          # F, N
    min_step_m: float             # smallest |y_(k-1) - y_(k-2)| of a used sample, m
    max_force_step_N: float       # largest thrust step in a used sample's regressor, N
    forgetting: float             # RLS lambda
    max_covariance_trace: float   # bound on trace(P)
    initial_covariance: float     # r in P = r I (a re-arm restarts P there)
    sample_time_s: float          # T, s
    on_circle: float              # exp(max_unstable_rate_per_s T): the largest |pole| taken as the integrator
    to_arx: float                 # Y / F: scaled b0, b1 -> b0, b1
    mass_low_kg: float            # mass_bounds_kg
    mass_high_kg: float
    friction_low_Nspm: float      # friction_bounds_Nspm
    friction_high_Nspm: float
    termination_tolerance: float  # xi of Eq. 16 for M
    friction_termination_tolerance: float   # xi for B
    termination_samples: int      # calm updates in a row that freeze an axis
    rearm_error_m: float          # a-priori error that re-arms a frozen axis, m
    rearm_samples: int            # moving samples in a row above it before re-arming


class IdentifierState(NamedTuple):
    """Every array a sample of the identifier reads or updates in place, in one record the
    identifier owns and hands to its kernels (:attr:`MoverIdentifier.state`): the engine's
    compiled loop runs the same kernels on the same arrays. They are the identifier's own
    arrays (no copies): its public attributes (``mass_kg``, ``converged``, ...) and the RLS
    object's ``theta`` and ``covariance`` are these."""

    samples: np.ndarray           # [samples taken since the history (re)started] (int64)
    history: np.ndarray           # y_(k-1), y_(k-2), m, shape (2, N)
    force_prev: np.ndarray        # F_(k-2), N
    force_prev2: np.ndarray       # F_(k-3), N
    theta: np.ndarray             # RLS estimates, scaled coordinates, (N, 4)
    covariance: np.ndarray        # RLS P, (N, 4, 4)
    mass_kg: np.ndarray           # the published estimates
    friction_Nspm: np.ndarray
    stiffness_Npm: np.ndarray
    has_estimate: np.ndarray      # (bool)
    converged: np.ndarray         # frozen by Eq. 16 (bool)
    updates: np.ndarray           # RLS updates per axis
    rearms: np.ndarray            # re-arms per axis
    quiet: np.ndarray             # consecutive calm updates
    surprise: np.ndarray          # consecutive large errors while frozen
    phi: np.ndarray               # the sample's regression rows, (N, 4)
    target: np.ndarray            # its targets
    moving: np.ndarray            # axes with information (bool)
    learning: np.ndarray          # moving and not converged (bool): the axes updated
    frozen_moving: np.ndarray     # moving and converged (bool): the axes watched
    rearm: np.ndarray             # re-armed at this sample (bool)
    error: np.ndarray             # a-priori errors, scaled
    arx: np.ndarray               # (a1, a2, b0, b1) of the learning sample, (N, 4)
    mass_before: np.ndarray       # M, B before the learning sample
    friction_before: np.ndarray
    mapped: np.ndarray            # M, B, K the coefficients map to (NaN where not physical), (3, N)
    valid: np.ndarray             # the map's validity (bool)
    physical: np.ndarray          # updated and mapped to a plausible mover (bool)


@numba.njit(cache=True)
def learn(flags: int, c: IdentifierConstants, s: IdentifierState) -> None:
    """The part of a sample that only learning samples run, after :func:`_take_sample`
    answered ``flags`` (> 0): the RLS update of the ``learning`` axes (Eq. 14), the map of
    their coefficients to a plausible mover if some axis learned, Eq. 16, and the re-arm
    watch of the frozen axes that move (a re-armed axis restarts at P = r I)."""
    n = s.mass_kg.shape[0]
    for i in range(n):
        s.mass_before[i] = s.mass_kg[i]
        s.friction_before[i] = s.friction_Nspm[i]
    rls_step(s.phi, s.target, s.learning, c.forgetting, c.max_covariance_trace, s.theta, s.covariance, s.error)
    if flags & _LEARNING:
        for i in range(n):
            s.arx[i, 1] = s.theta[i, 1]
            s.arx[i, 0] = s.theta[i, 0] - 1.0 - s.theta[i, 1]
            s.arx[i, 2] = s.theta[i, 2] * c.to_arx
            s.arx[i, 3] = s.theta[i, 3] * c.to_arx
        physical_rows(s.arx, c.sample_time_s, c.on_circle, s.mapped[0], s.mapped[1], s.mapped[2], s.valid)
        _take_physical(s.learning, s.mapped[0], s.mapped[1], s.mapped[2], s.valid, c.mass_low_kg, c.mass_high_kg,
                       c.friction_low_Nspm, c.friction_high_Nspm, s.mass_kg, s.friction_Nspm, s.stiffness_Npm,
                       s.has_estimate, s.physical)
        for i in range(n):
            s.physical[i] = s.physical[i] and s.learning[i]
    else:
        for i in range(n):
            s.physical[i] = s.learning[i]
    _terminate_step(s.mass_before, s.friction_before, s.mass_kg, s.friction_Nspm, s.learning, s.physical,
                    c.termination_tolerance, c.friction_termination_tolerance, c.termination_samples, s.updates,
                    s.quiet, s.converged)
    for i in range(n):
        s.error[i] *= c.position_scale_m
    if _watch_step(s.error, s.frozen_moving, c.rearm_error_m, c.rearm_samples, s.surprise, s.quiet, s.converged,
                   s.rearms, s.rearm):
        m = s.theta.shape[1]
        for i in range(n):
            if s.rearm[i]:
                for a in range(m):
                    for b in range(m):
                        s.covariance[i, a, b] = c.initial_covariance if a == b else 0.0


@numba.njit(cache=True)
def take_sample(y: np.ndarray, force: np.ndarray, c: IdentifierConstants, s: IdentifierState) -> int:
    """One sample of :meth:`MoverIdentifier.update` in one kernel (the engine's compiled
    loop): y_k (m) and F_(k-1) (N) taken, learned from where they inform; returns the flags
    of :func:`_take_sample` (:data:`_NOT_FINITE`: nothing was taken)."""
    flags = _take_sample(y, force, s.history, s.force_prev, s.force_prev2, s.samples[0] >= 2, c.position_scale_m,
                         c.force_scale_N, c.min_step_m, c.max_force_step_N, s.converged, s.phi, s.target, s.moving,
                         s.learning, s.frozen_moving)
    if flags == _NOT_FINITE:
        return flags
    s.samples[0] += 1
    if flags:
        learn(flags, c, s)
    return flags


class MoverIdentifier:
    """Identifies (a1, a2, b0, b1) and (M, B) of N movers from encoder positions and thrust.

    Args:
        n_axes: number of axes.
        config: settings.
        nominal_mass_kg, nominal_friction_Nspm: values reported until a first estimate
            exists (never used as estimates by the coordinator: see ``converged``).

    Its kernels' inputs are two named records: :attr:`constants` (the settings) and
    :attr:`state` (every array a sample updates, which the public attributes below are).
    A sample is :func:`_take_sample` and, where it informs some axis, :func:`learn`; the
    engine's compiled loop runs the same two through :func:`take_sample`.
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
            ys / fs, *map(float, cfg.mass_bounds_kg), *map(float, cfg.friction_bounds_Nspm),
            float(cfg.termination_tolerance), float(cfg.friction_termination_tolerance),
            int(cfg.termination_samples), float(cfg.rearm_error_m), int(cfg.rearm_samples))
        flags = (np.zeros(n, dtype=np.bool_) for _ in range(7))
        counts = (np.zeros(n, dtype=np.int64) for _ in range(4))
        self.state = st = IdentifierState(
            samples=np.zeros(1, dtype=np.int64), history=np.zeros((2, n)), force_prev=np.zeros(n),
            force_prev2=np.zeros(n), theta=self.rls.theta, covariance=self.rls.covariance,
            mass_kg=np.broadcast_to(np.asarray(nominal_mass_kg, dtype=float), (n,)).copy(),
            friction_Nspm=np.broadcast_to(np.asarray(nominal_friction_Nspm, dtype=float), (n,)).copy(),
            stiffness_Npm=np.zeros(n), has_estimate=next(flags), converged=next(flags), updates=next(counts),
            rearms=next(counts), quiet=next(counts), surprise=next(counts), phi=np.zeros((n, 4)),
            target=np.zeros(n), moving=next(flags), learning=next(flags), frozen_moving=next(flags),
            rearm=next(flags), error=np.zeros(n), arx=np.zeros((n, 4)), mass_before=np.zeros(n),
            friction_before=np.zeros(n), mapped=np.zeros((3, n)), valid=next(flags), physical=np.zeros(n, np.bool_))
        self.mass_kg, self.friction_Nspm, self.stiffness_Npm = st.mass_kg, st.friction_Nspm, st.stiffness_Npm
        self.has_estimate, self.converged = st.has_estimate, st.converged
        self.updates, self.rearms = st.updates, st.rearms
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
        th = self.rls.theta
        out = np.empty_like(th)
        out[:, 1] = th[:, 1]
        out[:, 0] = th[:, 0] - 1.0 - th[:, 1]
        out[:, 2:] = th[:, 2:] * self.constants.to_arx
        return out

    def update(self, t: float, dt: float, position_m: np.ndarray, force_N: np.ndarray) -> np.ndarray:
        """Take the sample y_k (encoder, m) and F_(k-1) (thrust command held since t - dt, N).

        Returns the mask of axes whose estimates were updated (a shared read-only array when
        none was).
        """
        cfg, c, s = self.config, self.constants, self.state
        if not (math.isfinite(dt) and abs(dt - cfg.sample_time_s) <= 1e-3 * cfg.sample_time_s):
            raise IdentificationConfigError(f'dt = {dt!r} s differs from sample_time_s = {cfg.sample_time_s} s')
        y = np.ascontiguousarray(position_m, dtype=np.float64)
        force = np.ascontiguousarray(force_N, dtype=np.float64)
        if y.shape != (self.n_axes,) or force.shape != (self.n_axes,):
            raise ValueError('position_m and force_N must be finite arrays of one value per axis')
        # take_sample's two steps, called apart: one record costs a call about 4 us more than
        # separate arrays, and most samples need only the first.
        flags = _take_sample(y, force, s.history, s.force_prev, s.force_prev2, s.samples[0] >= 2, c.position_scale_m,
                             c.force_scale_N, c.min_step_m, c.max_force_step_N, s.converged, s.phi, s.target,
                             s.moving, s.learning, s.frozen_moving)
        if flags == _NOT_FINITE:
            raise ValueError('position_m and force_N must be finite arrays of one value per axis')
        s.samples[0] += 1
        if not flags:
            return self._none_updated
        learn(flags, c, s)
        return s.learning.copy()
