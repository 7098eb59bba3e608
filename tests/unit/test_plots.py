"""The estimate panels' range and convergence marks (pmlsm_sim.bench.plots), by hand."""
from __future__ import annotations

import numpy as np

from pmlsm_sim.bench.plots import convergence_times, estimate_range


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
