"""The estimate panels' range and convergence marks (pmlsm_sim.bench.plots), by hand."""
from __future__ import annotations

import numpy as np

from pmlsm_sim.bench.plots import binned_envelope, convergence_times, estimate_range


def test_convergence_time_is_the_first_converged_sample_per_axis():
    t = np.arange(6) * 0.5
    converged = np.array([[0, 0], [0, 0], [1, 0], [0, 0], [1, 0], [1, 0]], dtype=bool)
    assert convergence_times(t, converged) == [1.0, None]


def test_the_range_covers_truth_and_converged_estimates_not_the_first_moves_excursions():
    values = np.array([[1000.0, 12.0], [1050.0, 14.0], [16.0, 19.0], [16.5, 18.9]])
    converged = np.array([[0, 0], [0, 0], [1, 1], [1, 1]], dtype=bool)
    low, high = estimate_range(values, converged, [15.0, 18.6])
    assert (low, high) == (0.0, 1.5 * 19.0)
    assert high < 1000.0                              # the unconverged 1000-1050 fall outside
    assert estimate_range(values, np.zeros_like(converged), [15.0, 18.6]) == (0.0, 1.5 * 18.6)
    assert estimate_range(np.zeros((2, 1)), np.zeros((2, 1), dtype=bool), [0.0]) == (0.0, 1.0)


def test_the_first_move_window_spans_the_first_change_of_the_reference_with_a_margin():
    from pmlsm_sim.bench.plots import first_move_window
    t = np.arange(20) * 0.1
    r = np.zeros(20)
    r[5:9] = [1.0, 2.0, 3.0, 3.0]         # moves between samples 4 and 7, then holds
    r[9:] = 3.0
    r[15:] = [4.0, 5.0, 5.0, 5.0, 5.0]    # a second move, not in the window
    start, end = first_move_window(t, r, margin=0.5)
    assert np.isclose(start, 0.4 - 0.5 * 0.3) and np.isclose(end, 0.7 + 0.5 * 0.3)
    assert first_move_window(t, np.ones(20)) is None


def test_the_detail_envelope_is_each_bins_min_mean_and_max():
    t = np.arange(7) * 1e-3
    x = np.array([1.0, -1.0, 0.0, 3.0, 2.0, 4.0, -5.0])
    centres, low, mean, high = binned_envelope(t, x, 3e-3)        # bins [0:3], [3:6], [6:7]
    assert np.allclose(centres, [1e-3, 4e-3, 6e-3])
    assert low.tolist() == [-1.0, 2.0, -5.0] and high.tolist() == [1.0, 4.0, -5.0]
    assert np.allclose(mean, [0.0, 3.0, -5.0])
