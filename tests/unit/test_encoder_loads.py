"""IncrementalEncoder and LoadSchedule (pmlsm_sim.encoder, pmlsm_sim.loads) by hand values.

Encoder: reading = floor((x - zero) / resolution) * resolution, hand-evaluated for positive,
negative and exactly-on-graduation positions. Loads: the random load's sample mean and
variance over 1e5 samples against (0, 2) within 4 sigma of their sampling error, seeding
(same seed -> identical, axes -> independent streams), step timing on the sample grid, the
spring stiffness collected for the plant, mass changes placed on the right sample.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from pmlsm_sim.encoder import IncrementalEncoder
from pmlsm_sim.errors import SimConfigError
from pmlsm_sim.loads import LoadSchedule, MassChange, RandomLoad, SpringLoad, StepLoad

UM = 1e-6


def test_encoder_floor_quantization():
    enc = IncrementalEncoder(1)
    cases = {
        0.0: 0.0, 0.4e-6: 0.0, 0.999e-6: 0.0, 1.0e-6: 1e-6, 1.5e-6: 1e-6,
        -0.4e-6: -1e-6, -1.0e-6: -1e-6, -1.0001e-6: -2e-6, 0.03: 0.03, -0.03: -0.03,
        0.0300004: 0.03, -0.0300004: -0.030001,
    }
    for x, expected in cases.items():
        got = enc.read(np.array([x]))[0]
        assert got == pytest.approx(expected, abs=1e-15), (x, got)


def test_encoder_exact_graduations_are_not_lost_to_rounding():
    """k * 1e-6 / 1e-6 in floating point is sometimes a hair below k (123e-6 / 1e-6 =
    122.99999999999999, 1444 of these 100001 graduations): a plain floor would read one
    count low there."""
    enc = IncrementalEncoder(1)
    k = np.arange(-50_000, 50_001)
    x = k * 1e-6
    np.testing.assert_array_equal(enc.counts(x), k)
    assert math.floor(123 * 1e-6 / 1e-6) == 122     # the pitfall the encoder avoids
    assert np.count_nonzero(np.floor(x / 1e-6) != k) == 1444


def test_encoder_reads_0_to_1_increment_below_true_position():
    enc = IncrementalEncoder(3)
    x = np.random.default_rng(0).uniform(-0.05, 0.05, (1000, 3))
    reading = enc.read(x)
    assert np.all(reading <= x + 1e-15)
    assert np.all(x - reading < UM)


def test_encoder_zero_point_and_resolution():
    enc = IncrementalEncoder(2, resolution_m=5e-6)
    enc.set_zero(np.array([1e-3, -1e-3]))
    np.testing.assert_allclose(enc.read(np.array([1.012e-3, -1.012e-3])), [10e-6, -15e-6], atol=1e-15)
    np.testing.assert_array_equal(enc.counts(np.array([1e-3, -1e-3])), [0, 0])


@pytest.mark.parametrize('bad', [0.0, -1e-6, 0.1, float('nan')])
def test_encoder_bad_resolution(bad):
    with pytest.raises(SimConfigError, match='resolution_m'):
        IncrementalEncoder(1, bad)


def test_random_load_mean_and_variance():
    n = 100_000
    sched = LoadSchedule([[RandomLoad(0.0, 2.0, 1)]], n, 1e-3)
    f = sched._force[:, 0]
    # Sampling errors: sd(mean) = sqrt(2/n) = 0.0045; sd(var) = 2 sqrt(2/n) = 0.0089.
    assert abs(f.mean()) < 4 * math.sqrt(2.0 / n)
    assert abs(f.var() - 2.0) < 4 * 2.0 * math.sqrt(2.0 / n)
    assert np.array_equal(f, np.array([sched.force_N(k)[0] for k in range(n)]))


def test_random_load_mean_offset():
    n = 20_000
    f = LoadSchedule([[RandomLoad(3.0, 0.5, 9)]], n, 1e-3)._force[:, 0]
    assert abs(f.mean() - 3.0) < 4 * math.sqrt(0.5 / n)
    assert abs(f.var() - 0.5) < 4 * 0.5 * math.sqrt(2.0 / n)


def test_random_load_seeding():
    a = LoadSchedule([[RandomLoad(seed=1)], [RandomLoad(seed=1)]], 1000, 1e-3)._force
    b = LoadSchedule([[RandomLoad(seed=1)], [RandomLoad(seed=1)]], 1000, 1e-3)._force
    c = LoadSchedule([[RandomLoad(seed=2)], [RandomLoad(seed=2)]], 1000, 1e-3)._force
    np.testing.assert_array_equal(a, b)                      # same seed -> identical
    assert not np.allclose(a[:, 0], a[:, 1])                 # axes get their own streams
    assert abs(np.corrcoef(a[:, 0], a[:, 1])[0, 1]) < 0.15   # ... uncorrelated ones
    assert not np.allclose(a, c)                             # the seed matters
    # The documented stream: numpy.random.default_rng([seed, axis]).normal(mean, sd, n).
    np.testing.assert_array_equal(a[:, 1], np.random.default_rng([1, 1]).normal(0.0, math.sqrt(2.0), 1000))


def test_random_load_does_not_depend_on_run_length():
    short = LoadSchedule([[RandomLoad()]], 500, 1e-3)._force
    long = LoadSchedule([[RandomLoad()]], 5000, 1e-3)._force
    np.testing.assert_array_equal(short, long[:500])


@pytest.mark.parametrize('time_s,first', [(0.5, 500), (0.3, 300), (0.7, 700), (0.0, 0), (0.0005, 1), (0.0104, 11)])
def test_step_load_timing(time_s, first):
    sched = LoadSchedule([[StepLoad(time_s, 3.5)]], 1000, 1e-3)
    f = sched._force[:, 0]
    assert np.all(f[:first] == 0.0)
    assert np.all(f[first:] == 3.5)


def test_loads_add_up_per_axis():
    sched = LoadSchedule([[StepLoad(0.1, 2.0), StepLoad(0.2, -5.0)], []], 300, 1e-3)
    assert sched.force_N(50).tolist() == [0.0, 0.0]
    assert sched.force_N(150).tolist() == [2.0, 0.0]
    assert sched.force_N(250).tolist() == [-3.0, 0.0]


def test_spring_stiffness_collected():
    sched = LoadSchedule([[SpringLoad(1e4, 1e-3)], [], [SpringLoad(4e3), SpringLoad(6e3, -2e-3)]], 10, 1e-3)
    np.testing.assert_array_equal(sched.spring_stiffness_Npm, [1e4, 0.0, 1e4])
    # Springs in parallel: one spring of sum(k) about sum(k x0) / sum(k) (4e3 at 0, 6e3 at -2 mm).
    np.testing.assert_allclose(sched.spring_zero_m, [1e-3, 0.0, -1.2e-3], rtol=1e-12)
    assert np.all(sched._force == 0.0)                       # the spring is the plant's, not a force here


def test_mass_changes_placed_on_samples_and_sorted():
    sched = LoadSchedule([[MassChange(0.25, 7.0)], [MassChange(0.1, 3.0), MassChange(0.0004, 6.0)]], 500, 1e-3)
    assert sched.mass_changes == [(0, 1, 6.0), (100, 1, 3.0), (250, 0, 7.0)]


def test_bad_loads():
    with pytest.raises(SimConfigError, match='stiffness_Npm'):
        LoadSchedule([[SpringLoad(-1.0)]], 10, 1e-3)
    with pytest.raises(SimConfigError, match='variance_N2'):
        LoadSchedule([[RandomLoad(variance_N2=-2.0)]], 10, 1e-3)
    with pytest.raises(SimConfigError, match='unknown load'):
        LoadSchedule([['spring']], 10, 1e-3)
