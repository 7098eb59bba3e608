"""RecursiveLeastSquares (pmlsm_identification.rls) against the batch solution it claims.

After N updates with forgetting lam, prior theta0 and P(0) = r I, RLS (Eq. 14) must equal the
closed-form minimiser of

    sum_k lam^(N-k) (y_k - phi_k^T theta)^2 + lam^N (theta - theta0)^T (r I)^-1 (theta - theta0),

i.e. theta_N = (Phi^T W Phi + lam^N/r I)^-1 (Phi^T W y + lam^N/r theta0), W = diag(lam^(N-k)),
and P(N) = (Phi^T W Phi + lam^N/r I)^-1. Also: masked rows are untouched, the trace bound
caps trace(P), and bad settings raise IdentificationConfigError naming the field.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from pmlsm_identification.errors import IdentificationConfigError
from pmlsm_identification.rls import RecursiveLeastSquares


def _batch(phi: np.ndarray, y: np.ndarray, lam: float, r: float, theta0: np.ndarray):
    """Closed-form weighted least squares with the forgotten prior (one problem)."""
    n, p = phi.shape
    w = lam ** (n - 1 - np.arange(n))          # sample k (0-based) has weight lam^(N-1-k)
    info = (phi * w[:, None]).T @ phi + lam ** n / r * np.eye(p)
    rhs = (phi * w[:, None]).T @ y + lam ** n / r * theta0
    return np.linalg.solve(info, rhs), np.linalg.inv(info)


@pytest.mark.parametrize('lam', [0.999, 0.95, 1.0])
def test_equals_batch_weighted_least_squares(lam):
    rng = np.random.default_rng(7)
    n_problems, n_params, n_samples, r = 3, 4, 300, 50.0
    theta_true = rng.normal(size=(n_problems, n_params))
    theta0 = rng.normal(size=(n_problems, n_params))
    phi = rng.normal(size=(n_samples, n_problems, n_params))
    y = np.einsum('kni,ni->kn', phi, theta_true) + 0.3 * rng.normal(size=(n_samples, n_problems))
    rls = RecursiveLeastSquares(n_problems, n_params, lam, r, theta0=theta0)
    for k in range(n_samples):
        rls.update(phi[k], y[k])
    for i in range(n_problems):
        theta_b, p_b = _batch(phi[:, i], y[:, i], lam, r, theta0[i])
        np.testing.assert_allclose(rls.theta[i], theta_b, rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(rls.covariance[i], p_b, rtol=1e-7, atol=1e-12)
        # Noisy data: the estimate is not the truth, so the comparison is not trivial.
        assert np.abs(theta_b - theta_true[i]).max() > 1e-3


def test_short_run_is_dominated_by_the_prior():
    """After 2 updates of a 4-parameter problem the prior still matters (batch says how much)."""
    rng = np.random.default_rng(3)
    theta0 = np.array([1.0, -2.0, 0.5, 3.0])
    phi = rng.normal(size=(2, 1, 4))
    y = rng.normal(size=(2, 1))
    rls = RecursiveLeastSquares(1, 4, 0.95, 2.0, theta0=theta0)
    for k in range(2):
        rls.update(phi[k], y[k])
    theta_b, _ = _batch(phi[:, 0], y[:, 0], 0.95, 2.0, theta0)
    np.testing.assert_allclose(rls.theta[0], theta_b, rtol=1e-10)


def test_returns_a_priori_errors():
    rls = RecursiveLeastSquares(2, 2, 0.999, 10.0, theta0=np.array([[1.0, 2.0], [0.0, -1.0]]))
    phi = np.array([[1.0, 1.0], [2.0, 3.0]])
    err = rls.update(phi, np.array([10.0, 0.0]))
    np.testing.assert_allclose(err, [10.0 - 3.0, 0.0 - (-3.0)])


def test_masked_rows_untouched():
    rng = np.random.default_rng(11)
    rls = RecursiveLeastSquares(4, 4, 0.95, 10.0)
    for _ in range(20):
        rls.update(rng.normal(size=(4, 4)), rng.normal(size=4))
    theta_before, p_before = rls.theta.copy(), rls.covariance.copy()
    mask = np.array([True, False, True, False])
    for _ in range(50):
        rls.update(rng.normal(size=(4, 4)), rng.normal(size=4), mask)
    np.testing.assert_array_equal(rls.theta[~mask], theta_before[~mask])
    np.testing.assert_array_equal(rls.covariance[~mask], p_before[~mask])
    assert np.abs(rls.theta[mask] - theta_before[mask]).max() > 1e-3
    assert np.abs(rls.covariance[mask] - p_before[mask]).max() > 1e-6


def test_masked_update_equals_skipping_the_sample():
    """A problem masked out at sample k ends where a solo run without sample k ends."""
    rng = np.random.default_rng(5)
    phi = rng.normal(size=(40, 2, 4))
    y = rng.normal(size=(40, 2))
    both = RecursiveLeastSquares(2, 4, 0.97, 5.0)
    solo = RecursiveLeastSquares(1, 4, 0.97, 5.0)
    for k in range(40):
        use = k % 3 != 0
        both.update(phi[k], y[k], np.array([True, use]))
        if use:
            solo.update(phi[k, 1:], y[k, 1:])
    np.testing.assert_allclose(both.theta[1], solo.theta[0], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(both.covariance[1], solo.covariance[0], rtol=1e-12, atol=1e-14)


def test_trace_bound_caps_covariance():
    """No excitation (phi = 0): P grows by 1/lam per update until the bound holds it."""
    lam, r, bound = 0.95, 1.0, 40.0
    capped = RecursiveLeastSquares(1, 4, lam, r, max_trace=bound)
    free = RecursiveLeastSquares(1, 4, lam, r)
    zero = np.zeros((1, 4))
    traces = []
    for _ in range(200):
        capped.update(zero, np.zeros(1))
        free.update(zero, np.zeros(1))
        traces.append(np.trace(capped.covariance[0]))
    traces = np.array(traces)
    assert traces.max() <= bound * (1 + 1e-12)
    assert traces[-1] == pytest.approx(bound, rel=1e-12)
    # Uncapped, it winds up as 4 r / lam^k.
    assert np.trace(free.covariance[0]) == pytest.approx(4 * r / lam ** 200, rel=1e-9)
    # Before reaching the bound the two are identical (4 / 0.95^k < 40 for k <= 44).
    np.testing.assert_allclose(traces[:44], 4 * r / lam ** np.arange(1, 45), rtol=1e-12)
    # The bound scales P, it keeps it symmetric positive definite.
    p = capped.covariance[0]
    np.testing.assert_array_equal(p, p.T)
    assert np.all(np.linalg.eigvalsh(p) > 0)


def test_trace_bound_scales_only_rows_over_it():
    rls = RecursiveLeastSquares(2, 2, 0.5, 1.0, max_trace=3.0)
    phi = np.array([[0.0, 0.0], [10.0, 0.0]])
    rls.update(phi, np.zeros(2))
    # Row 0: P = I / 0.5, trace 4 > 3 -> scaled to trace 3.
    np.testing.assert_allclose(rls.covariance[0], 1.5 * np.eye(2))
    # Row 1: P = diag(1/(1 + 100/0.5)... ) computed by hand: K = [10/(100 + 0.5), 0];
    # P11 = (1 - 10 K1) / 0.5 = (0.5 / 100.5) / 0.5, P22 = 1 / 0.5 = 2; trace < 3, untouched.
    np.testing.assert_allclose(rls.covariance[1], np.diag([1.0 / 100.5, 2.0]), rtol=1e-12)


def test_reset_and_restart_covariance():
    rls = RecursiveLeastSquares(2, 3, 0.99, 7.0, theta0=np.array([1.0, 2.0, 3.0]))
    rng = np.random.default_rng(0)
    for _ in range(10):
        rls.update(rng.normal(size=(2, 3)), rng.normal(size=2))
    theta = rls.theta.copy()
    rls.restart_covariance(np.array([True, False]))
    np.testing.assert_array_equal(rls.covariance[0], 7.0 * np.eye(3))
    np.testing.assert_array_equal(rls.theta, theta)
    assert not np.allclose(rls.covariance[1], 7.0 * np.eye(3))
    rls.reset()
    np.testing.assert_array_equal(rls.theta, [[1.0, 2.0, 3.0]] * 2)
    np.testing.assert_array_equal(rls.covariance, [7.0 * np.eye(3)] * 2)


@pytest.mark.parametrize('bad', [0.0, 1.5, math.nan, -0.5, math.inf])
def test_bad_forgetting_raises(bad):
    with pytest.raises(IdentificationConfigError, match='forgetting'):
        RecursiveLeastSquares(1, 4, forgetting=bad)


@pytest.mark.parametrize('bad', [0.0, -1.0, math.nan, math.inf])
def test_bad_initial_covariance_raises(bad):
    with pytest.raises(IdentificationConfigError, match='initial_covariance'):
        RecursiveLeastSquares(1, 4, initial_covariance=bad)


@pytest.mark.parametrize('bad', [0.0, -1.0, math.nan])
def test_bad_max_trace_raises(bad):
    with pytest.raises(IdentificationConfigError, match='max_trace'):
        RecursiveLeastSquares(1, 4, max_trace=bad)
