"""pmlsm sweep: draws are reproducible and inside their spreads; a short sweep runs."""
from __future__ import annotations

import numpy as np

from pmlsm_sim.commands.sweep import Spread, draws, sweep, sweep_table


def test_draws_are_reproducible_and_within_their_spreads():
    a = draws(50, 3, Spread(0.3, 0.5, 0.1), seed=4)
    b = draws(50, 3, Spread(0.3, 0.5, 0.1), seed=4)
    assert np.array_equal(a, b)
    assert a.shape == (50, 3, 3)
    for col, half in enumerate((0.3, 0.5, 0.1)):
        assert np.all(np.abs(a[..., col] - 1.0) <= half)
        assert np.ptp(a[..., col]) > half          # the draws do spread out


def test_short_sweep_reports_every_draw():
    rows = sweep('paper-noload-acc', n_draws=2, duration_s=3.0, workers=1)
    assert len(rows) == 2
    assert all(r['stable'] for r in rows), rows
    assert all(r['ss_max_abs_e_um'] <= 4.0 for r in rows)        # issue 5's steady-state bound
    table = sweep_table('paper-noload-acc', rows)
    assert '2 of 2 draws stable' in table
