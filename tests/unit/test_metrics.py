"""Metrics of Tables 2 and 3 (pmlsm_coordinator.metrics) on synthetic trajectories.

The trajectories are built so that every figure has a closed form: per segment of a 0.2 Hz,
30 mm square wave, each axis ramps linearly to (1 + ov) times the move in t_r, then decays
exponentially (time constant tau) onto the target, offset by a constant per-axis bias b_i.
So: steady-state |e_i| = |b_i|, E_i = b_i - b_(i+1), overshoot = max over moves of
ov |d| - sign(d) b_i, and settling = the first sample after the decay enters the 20 um band,
t_r + tau ln(ov |d| / (band + sign(d) b_i)), rounded up to the sample grid.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from pmlsm_coordinator.metrics import MetricsConfig, axis_metrics, steady_state_mask
from pmlsm_coordinator.reference import Segment, SquareWave, Step

TS = 1e-3
T_R, OV, TAU = 0.1, 0.1, 0.05
BIAS = np.array([2e-6, -3e-6, 0.5e-6])       # m: reading = target - b_i in steady state
BAND = 20e-6


def _trajectory(duration=5.0, bias=BIAS, spike=None):
    sq = SquareWave(0.03, 0.2)
    t = np.arange(int(round(duration / TS))) * TS
    segments = sq.segments(duration)
    ref = np.array([sq.sample(x)[0] for x in t])
    y = np.zeros((t.size, bias.size))
    for seg in segments:
        inside = (t >= seg.start_s - 1e-9) & (t < seg.end_s - 1e-9)
        tp = t[inside] - seg.start_s
        u = np.where(tp < T_R, (1 + OV) * tp / T_R, 1 + OV * np.exp(-(tp - T_R) / TAU))
        d = seg.target_m - seg.from_m
        y[inside] = seg.from_m + d * u[:, None] - bias[None, :]
    if spike is not None:
        k, axis, size = spike
        y[k, axis] += size
    return t, ref, y, segments


def _expected_settling_ms(segments, b, band=BAND):
    worst = 0
    for seg in segments:
        d = seg.target_m - seg.from_m
        s_star = TAU * math.log(OV * abs(d) / (band + math.copysign(1.0, d) * b))
        edge = (T_R + s_star) / TS
        assert 0.05 < edge - math.floor(edge) < 0.95, 'keep the band crossing off the sample grid'
        worst = max(worst, math.ceil(edge))     # first sample index inside = settling in ms
    return float(worst)


def test_steady_state_and_transient_figures():
    t, ref, y, segments = _trajectory()
    rows = axis_metrics(t, ref, y, segments)
    assert len(rows) == 3
    sync_bias = BIAS - np.roll(BIAS, -1)         # E_i in steady state: b_i - b_(i+1)
    for i, row in enumerate(rows):
        b_um = BIAS[i] * 1e6
        assert row['ss_max_abs_e_um'] == pytest.approx(abs(b_um), abs=1e-6)
        assert row['ss_mean_abs_e_um'] == pytest.approx(abs(b_um), abs=1e-6)
        assert row['ss_rms_e_um'] == pytest.approx(abs(b_um), abs=1e-6)
        assert row['ss_max_abs_E_um'] == pytest.approx(abs(sync_bias[i]) * 1e6, abs=1e-6)
        assert row['ss_mean_abs_E_um'] == pytest.approx(abs(sync_bias[i]) * 1e6, abs=1e-6)
        # The transients are identical on every axis, so E is the bias difference throughout.
        assert row['peak_abs_E_um'] == pytest.approx(abs(sync_bias[i]) * 1e6, abs=1e-6)
        # Moves: +30 mm (overshoot 3000 um - b), then -60 mm (6000 um + b).
        expected_overshoot = max(OV * 0.03 * 1e6 - b_um, OV * 0.06 * 1e6 + b_um)
        assert row['overshoot_um'] == pytest.approx(expected_overshoot, abs=1e-6)
        assert row['settling_ms'] == pytest.approx(_expected_settling_ms(segments, BIAS[i]), abs=1e-9)
    # By hand for axis 1 (b = 2 um): second move, 0.1 + 0.05 ln(6000 / 18) = 0.39045 s -> 391 ms.
    assert rows[0]['settling_ms'] == pytest.approx(391.0, abs=1e-9)
    assert rows[0]['overshoot_um'] == pytest.approx(6002.0, abs=1e-6)


def test_peak_synergistic_error_sees_transients():
    """A 50 um glitch of axis 2 in mid-move shows in peak |E| but not in steady state."""
    t, ref, y, segments = _trajectory(spike=(50, 1, 50e-6))
    rows = axis_metrics(t, ref, y, segments)
    # y_2 up 50 um -> e_2 down 50 um -> E_1 = e_1 - e_2 up, E_2 = e_2 - e_3 down.
    assert rows[0]['peak_abs_E_um'] == pytest.approx(50.0 + 5.0, abs=1e-6)      # b1 - b2 = 5 um
    assert rows[1]['peak_abs_E_um'] == pytest.approx(50.0 + 3.5, abs=1e-6)      # |(b2 - b3) - 50| = 53.5
    assert rows[0]['ss_max_abs_E_um'] == pytest.approx(5.0, abs=1e-6)


def test_settling_none_when_never_inside_band():
    t, ref, y, segments = _trajectory()
    y[-1, 2] += 100e-6                              # axis 3's last sample leaves the band
    rows = axis_metrics(t, ref, y, segments)
    assert rows[2]['settling_ms'] is None
    assert rows[0]['settling_ms'] is not None
    assert rows[2]['ss_max_abs_e_um'] == pytest.approx(100.0 - 0.5, abs=1e-6)


def test_no_overshoot_is_zero():
    t = np.arange(3000) * TS
    segments = Step(0.01, 0.0).segments(3.0)
    ref = np.full(t.size, 0.01)
    y = (0.01 * (1 - np.exp(-t / 0.02)))[:, None]   # monotone approach from below
    rows = axis_metrics(t, ref, y, segments)
    assert rows[0]['overshoot_um'] == 0.0
    # |y - r| = 0.01 exp(-t/0.02) > 20 um until t = 0.02 ln(500) = 124.29 ms -> 125 ms.
    assert rows[0]['settling_ms'] == pytest.approx(125.0, abs=1e-9)
    assert rows[0]['ss_max_abs_e_um'] == pytest.approx(1e4 * math.exp(-2.0 / 0.02), abs=1e-9)


def test_settle_band_and_window_are_configurable():
    t, ref, y, segments = _trajectory()
    y[1700, 0] += 10e-6       # inside the default 1 s window ([1.5, 2.5)), outside a 0.5 s one
    assert axis_metrics(t, ref, y, segments)[0]['ss_max_abs_e_um'] == pytest.approx(8.0, abs=1e-6)  # |2 - 10|
    rows = axis_metrics(t, ref, y, segments, MetricsConfig(ss_window_s=0.5, settle_band_m=100e-6))
    # Axis 1, second move: 0.1 + 0.05 ln(6000 / 98) = 0.30572 s -> 306 ms (first move: 270 ms).
    assert rows[0]['settling_ms'] == pytest.approx(306.0, abs=1e-9)
    assert rows[0]['settling_ms'] == pytest.approx(_expected_settling_ms(segments, BIAS[0], 100e-6), abs=1e-9)
    # Window 0.5 s: steady state is [2.0, 2.5) and [4.5, 5.0); the tail there is < 1e-9 um.
    assert rows[0]['ss_max_abs_e_um'] == pytest.approx(2.0, abs=1e-6)


def test_steady_state_mask_selects_last_window_of_each_segment():
    t = np.arange(5000) * TS
    segments = SquareWave(0.03, 0.2).segments(5.0)
    mask = steady_state_mask(t, segments, 1.0)
    expected = ((t >= 1.5 - 1e-9) & (t < 2.5 - 1e-9)) | ((t >= 4.0 - 1e-9) & (t < 5.0 - 1e-9))
    np.testing.assert_array_equal(mask, expected)
    assert mask.sum() == 2000
    assert mask[1500] and not mask[1499] and mask[2499] and not mask[2500] and mask[4000] and mask[4999]


def test_steady_state_mask_skips_short_segments():
    t = np.arange(5000) * TS
    segments = [Segment(0.0, 0.5, 0.0, 0.0), Segment(0.5, 5.0, 0.0, 0.01)]
    mask = steady_state_mask(t, segments, 1.0)
    np.testing.assert_array_equal(np.flatnonzero(mask), np.arange(4000, 5000))
    # Exactly two windows long still counts; shorter does not.
    assert steady_state_mask(t, [Segment(0.0, 2.0, 0.0, 1.0)], 1.0).sum() == 1000
    assert steady_state_mask(t, [Segment(0.0, 1.99, 0.0, 1.0)], 1.0).sum() == 0


def test_no_steady_state_gives_none():
    t = np.arange(1500) * TS
    segments = SquareWave(0.03, 0.2).segments(1.5)     # one 1.5 s segment < 2 windows
    rows = axis_metrics(t, np.full(t.size, 0.03), np.full((t.size, 2), 0.03), segments)
    assert rows[0]['ss_max_abs_e_um'] is None and rows[0]['ss_max_abs_E_um'] is None
    assert rows[0]['peak_abs_E_um'] == 0.0


def test_segment_without_samples_at_the_end_is_skipped():
    """A run of 5.0001 s has a last segment [5.0, 5.0001) with no sample in it."""
    from pmlsm_coordinator.reference import SquareWave
    t = np.arange(5000) * 1e-3
    ref = SquareWave(0.03, 0.2)
    r = np.array([ref.sample(x)[0] for x in t])
    y = np.column_stack([r, r])
    rows = axis_metrics(t, r, y, ref.segments(5.0001))
    assert rows[0]['ss_max_abs_e_um'] == 0.0 and rows[0]['overshoot_um'] == 0.0
