"""Following-error supervision of N axes (not safety-rated).

Following error e = target - y, with the target the (clamped) setpoint the axis tracks,
r + c_i. A fault is raised when |e| stays above ``window_m`` for longer than ``timeout_s``.

Steps. The paper's reference is a square wave: r jumps by 60 mm in one sample, and an axis
at its current limit needs about 50 ms to come within 5 mm of the new target (measured on
the bench: at most 51 samples for every shipped scenario), so |e| > 5 mm for 50 ms is
*normal* right after a step. The window is therefore armed only once the axis has settled:

* a step of the plain reference r by more than the window in one sample disarms it;
* it re-arms once |e| has stayed inside the window for ``settle_s`` (an overshoot that
  leaves the window again, as the PID baseline's 6.5 mm does, just delays arming);
* while disarmed, an axis that has not settled ``move_timeout_s`` after the step faults
  with ``move_timeout`` (so a stalled or blocked axis is caught during moves too).

Why not a "physically followable" shaped reference instead: its acceleration would have to
be the true one of the mover and of the saturated SMC; the payload scenario changes a mass
by 35 %, which moves such a reference by more than 5 mm from the real motion and would
trip the window in a healthy run. Settling needs no model. Smooth references (``p2p``)
never jump, so their window stays armed throughout the motion.

Faults latch until :meth:`FollowingErrorMonitor.reset`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import AxisConfigError
from pmlsm_msgs_py.core.spec import check_fields, param
from .kernels import WINDOW_LAST_REFERENCE, MonitorState, monitor_step

CODES = ('', 'following_error', 'move_timeout')


@dataclass(frozen=True)
class FollowingErrorConfig:
    """Following-error window of an axis.

    Attributes:
        enabled: supervise at all.
        window_m: largest allowed |e| once settled, m.
        timeout_s: how long |e| may stay above the window before the fault, s.
        settle_s: time inside the window after a step before the window arms, s.
        move_timeout_s: longest time from a reference step to settled, s.
    """

    enabled: bool = param(True, '', description='supervise the following error')
    window_m: float = param(5e-3, 'm', 1e-7, 10.0, 'largest allowed |e| once settled')
    timeout_s: float = param(0.05, 's', 0.0, 100.0, 'how long |e| may stay above the window before the fault')
    settle_s: float = param(0.02, 's', 0.0, 100.0, 'time inside the window after a step before the window arms')
    move_timeout_s: float = param(0.5, 's', 1e-3, 1e4, 'longest time from a reference step to settled')

    def __post_init__(self) -> None:
        check_fields(self, 'following_error', AxisConfigError)


class FollowingErrorMonitor:
    """Following-error windows of N axes (see the module docstring).

    Args:
        configs: one :class:`FollowingErrorConfig` per axis.
    """

    def __init__(self, configs: list[FollowingErrorConfig]) -> None:
        n = len(configs)
        self.n_axes = n
        self.enabled = np.array([c.enabled for c in configs], dtype=bool)
        # One matrix of the constant parameters (rows: kernels.MONITOR_ROWS); the attributes are its rows.
        self.parameters = np.array([[c.window_m for c in configs], [c.timeout_s for c in configs],
                                    [c.settle_s for c in configs], [c.move_timeout_s for c in configs]], dtype=float)
        self.window, self.timeout, self.settle, self.move_timeout = self.parameters
        # The state the kernel updates: three matrices (kernels.MonitorState); the named
        # attributes are views of their rows.
        self.state = MonitorState(np.zeros((2, n)), np.zeros((4, n), dtype=np.int64), np.zeros((3, n), dtype=bool))
        self.state.values[WINDOW_LAST_REFERENCE] = math.nan
        self.last_reference, self.peak_error_m = self.state.values    # m; largest |e| while armed (to a fault)
        # consecutive samples inside the window, outside it while armed, samples since the
        # last step while disarmed; the fault's index into CODES per axis
        self.inside_for, self.outside_for, self.since_step, self.code_index = self.state.counts
        self.armed, self.fault, self.new_fault = self.state.flags
        self.fault_sample = np.full(n, -1, dtype=np.int64)   # sample at which each fault latched
        self.samples = 0
        self._ref = np.zeros(1)
        self.no_faults = np.zeros(n, dtype=bool)        # what update returns when nothing latched (shared)

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Clear faults on ``mask`` (all axes by default); the window re-arms after settling."""
        m = np.ones(self.n_axes, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        self.fault[m] = False
        self.armed[m] = False
        self.since_step[m] = 0
        self.inside_for[m] = 0
        self.outside_for[m] = 0
        self.fault_sample[m] = -1
        self.code_index[m] = 0

    def disarm(self, mask: np.ndarray | None = None) -> None:
        """Disarm the window of ``mask`` (all axes by default) as a reference step would (the
        axis must settle again before it re-arms): for when the drive has taken the axis
        away from its target (a drive fault's quick stop)."""
        m = np.ones(self.n_axes, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        self.armed[m] = False
        self.since_step[m] = 0
        self.inside_for[m] = 0
        self.outside_for[m] = 0

    @property
    def code(self) -> list[str]:
        """Per axis: '' (no fault), 'following_error' or 'move_timeout'."""
        return [CODES[c] for c in self.code_index]

    def update(self, dt: float, reference_m: float | np.ndarray, target_m: np.ndarray,
               position_m: np.ndarray) -> np.ndarray:
        """Supervise one sample; return the axes whose fault latched at this sample.

        Test reference: production runs this step fused in :func:`pmlsm_axis.kernels.axis_sample`
        (``tests/unit/test_axis_fused.py`` checks the two agree bit for bit).

        Args:
            dt: sample time, s.
            reference_m: plain reference r (steps are detected on it), m (scalar or per axis).
            target_m: the target the axis tracks (r + c_i, clamped), m.
            position_m: encoder position, m.
        """
        k = self.samples
        self.samples += 1
        ref = self._ref
        if isinstance(reference_m, float):
            ref[0] = reference_m
        else:
            ref = np.asarray(reference_m, dtype=np.float64).reshape(-1)
        if monitor_step(dt, ref, np.asarray(target_m, dtype=np.float64), np.asarray(position_m, dtype=np.float64),
                        self.parameters, self.enabled, *self.state):
            self.fault_sample[self.new_fault] = k
            return self.new_fault.copy()
        return self.no_faults
