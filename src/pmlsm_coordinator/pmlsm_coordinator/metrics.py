"""The figures of the paper's Tables 2 and 3, defined once for every tool of the project.

Signals are the *measured* (encoder) positions, as on the paper's bench; e_i = r - y_i and
E_i = e_i - e_(i+1) around the ring.

Steady state: the last ``ss_window_s`` seconds (default 1.0 s) of every reference segment
(each half period of the square wave), i.e. from 1.5 s after each step in the paper's
0.2 Hz case, long after the 150 ms settling the axes are held to. Segments shorter than
twice the window are left out. Per axis:

* ``ss_max_abs_e_um``, ``ss_mean_abs_e_um``, ``ss_rms_e_um``: max, mean and RMS of |e_i| in
  steady state, um (the paper's "absolute steady-state tracking error" is the max);
* ``ss_max_abs_E_um``, ``ss_mean_abs_E_um``: same for the synergistic error E_i, um;
* ``peak_abs_E_um``: max |E_i| over the whole run, transients included, um;
* ``overshoot_um``: largest excursion past the new target in the direction of the move,
  over all moves, um (0 if none);
* ``settling_ms``: longest time from the start of a move until |y_i - target| stays
  within ``settle_band_m`` (default 20 um) to the end of the segment, ms (None if never).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pmlsm_msgs_py.core.spec import check_fields, param

from .coupling import synergistic_errors
from .errors import CoordinatorConfigError
from .reference import Segment

UM = 1e6


@dataclass(frozen=True)
class MetricsConfig:
    """Definition of steady state and settling (s, m)."""

    ss_window_s: float = param(1.0, 's', 0.0, 3600.0, 'steady state: the last this many seconds of every '
                               'reference segment at least twice as long', open_low=True)
    settle_band_m: float = param(20e-6, 'm', 0.0, 1.0, 'settled: |e| inside this band for good', open_low=True)

    def __post_init__(self) -> None:
        check_fields(self, 'metrics', CoordinatorConfigError)


def steady_state_mask(t: np.ndarray, segments: Sequence[Segment], window_s: float) -> np.ndarray:
    """True at the samples that lie in the steady-state window of some segment."""
    mask = np.zeros(t.shape, dtype=bool)
    for seg in segments:
        if seg.end_s - seg.start_s >= 2.0 * window_s - 1e-9:
            mask |= (t >= seg.end_s - window_s - 1e-9) & (t < seg.end_s - 1e-9)
    return mask


def axis_metrics(t: np.ndarray, reference_m: np.ndarray, position_m: np.ndarray,
                 segments: Sequence[Segment], config: MetricsConfig | None = None) -> list[dict[str, Any]]:
    """Per-axis figures (see the module docstring).

    Args:
        t: sample times, shape (T,), s.
        reference_m: r at each sample, shape (T,), m.
        position_m: encoder positions, shape (T, N), m.
        segments: the reference's segments.
        config: steady-state window and settling band.
    """
    cfg = config or MetricsConfig()
    e = reference_m[:, None] - position_m
    sync = synergistic_errors(e)
    ss = steady_state_mask(t, segments, cfg.ss_window_s)
    n = position_m.shape[1]
    out = []
    for i in range(n):
        row: dict[str, Any] = {}
        if ss.any():
            ei, Ei = np.abs(e[ss, i]), np.abs(sync[ss, i])
            row.update(ss_max_abs_e_um=float(ei.max() * UM), ss_mean_abs_e_um=float(ei.mean() * UM),
                       ss_rms_e_um=float(np.sqrt(np.mean(ei * ei)) * UM),
                       ss_max_abs_E_um=float(Ei.max() * UM), ss_mean_abs_E_um=float(Ei.mean() * UM))
        else:
            row.update(ss_max_abs_e_um=None, ss_mean_abs_e_um=None, ss_rms_e_um=None,
                       ss_max_abs_E_um=None, ss_mean_abs_E_um=None)
        row['peak_abs_E_um'] = float(np.abs(sync[:, i]).max() * UM)
        overshoot = 0.0
        settling: float | None = 0.0
        for seg in segments:
            move = seg.target_m - seg.from_m
            if move == 0.0:
                continue
            inside = (t >= seg.start_s - 1e-9) & (t < seg.end_s - 1e-9)
            ys = position_m[inside, i]
            ts = t[inside]
            if ys.size == 0:          # a segment that starts at the very end of the run
                continue
            overshoot = max(overshoot, float(np.max(np.sign(move) * (ys - seg.target_m)) * UM), 0.0)
            outside = np.flatnonzero(np.abs(ys - seg.target_m) > cfg.settle_band_m)
            if outside.size == 0:
                continue
            if outside[-1] == ys.size - 1:
                settling = None
                continue
            if settling is not None:
                settling = max(settling, float((ts[outside[-1] + 1] - seg.start_s) * 1e3))
        row['overshoot_um'] = overshoot
        row['settling_ms'] = settling
        # To 1e-6 um (1 pm) and 1e-6 ms: far below the encoder's 1 um and the 1 ms sample,
        # and it drops the rounding noise of metres -> um (3 um, not 2.9999999999995 um).
        out.append({k: (round(v, 6) if isinstance(v, float) else v) for k, v in row.items()})
    return out
