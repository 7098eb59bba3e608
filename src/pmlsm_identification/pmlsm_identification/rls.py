"""Recursive least squares with forgetting factor (the paper's Eq. 14), for N problems at once.

    K(t)     = P(t-1) phi(t) / (phi(t)^T P(t-1) phi(t) + lambda)
    theta(t) = theta(t-1) + K(t) (y(t) - phi(t)^T theta(t-1))
    P(t)     = (I - K(t) phi(t)^T) P(t-1) / lambda,        0 < lambda <= 1

with theta(0) = theta_0 and P(0) = r I (Eq. 15). After t updates theta(t) is exactly the
minimiser of sum_k lambda^(t-k) (y_k - phi_k^T theta)^2 + lambda^t (theta - theta_0)^T
P(0)^-1 (theta - theta_0), which the tests check against a batch solution. Only the rows in
``mask`` are updated, so callers can skip samples without information (no forgetting then).
P is kept symmetric and its trace bounded, which stops the exponential wind-up that
forgetting causes in directions the data do not excite.
"""
from __future__ import annotations

import math

import numpy as np

from .errors import IdentificationConfigError
from .kernels import restart_covariance, rls_step


class RecursiveLeastSquares:
    """N independent RLS estimators of n parameters each.

    Args:
        n_problems: number of independent problems (one per axis).
        n_params: parameters per problem.
        forgetting: lambda in (0, 1] (the paper: 0.999).
        initial_covariance: r in P(0) = r I (> 0).
        max_trace: upper bound on trace(P) (wind-up guard); ``inf`` disables it.
        theta0: initial estimates, shape (n_params,) or (n_problems, n_params); default 0.
    """

    def __init__(self, n_problems: int, n_params: int, forgetting: float = 0.999,
                 initial_covariance: float = 1e3, max_trace: float = math.inf,
                 theta0: np.ndarray | None = None) -> None:
        if not (math.isfinite(forgetting) and 0.0 < forgetting <= 1.0):
            raise IdentificationConfigError(f'forgetting = {forgetting!r} is outside the allowed range (0, 1]')
        if not (math.isfinite(initial_covariance) and initial_covariance > 0):
            raise IdentificationConfigError(f'initial_covariance = {initial_covariance!r} must be > 0')
        if not (max_trace > 0):
            raise IdentificationConfigError(f'max_trace = {max_trace!r} must be > 0')
        self.n_problems, self.n_params = n_problems, n_params
        self.forgetting = float(forgetting)
        self.initial_covariance = float(initial_covariance)
        self.max_trace = float(max_trace)
        self._theta0 = np.zeros((n_problems, n_params)) if theta0 is None else \
            np.broadcast_to(np.asarray(theta0, dtype=float), (n_problems, n_params)).copy()
        self.theta = self._theta0.copy()
        self.covariance = np.zeros((n_problems, n_params, n_params))
        self.reset()

    def reset(self, rows: np.ndarray | None = None) -> None:
        """theta = theta_0 and P = r I, for every problem or the given rows."""
        which: slice | np.ndarray = slice(None) if rows is None else rows
        self.theta[which] = self._theta0[which]
        self.covariance[which] = self.initial_covariance * np.eye(self.n_params)

    def restart_covariance(self, rows: np.ndarray) -> None:
        """P = r I for the given rows (a mask or indices), keeping theta (re-arm after a
        change; the identifier's re-arm runs the same kernel)."""
        mask = np.zeros(self.n_problems, dtype=np.bool_)
        mask[rows] = True
        restart_covariance(self.covariance, mask, self.initial_covariance)

    def prediction(self, phi: np.ndarray) -> np.ndarray:
        """A-priori prediction phi^T theta per problem."""
        return np.einsum('ni,ni->n', phi, self.theta)

    def update(self, phi: np.ndarray, y: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """One step of Eq. 14 for the problems in ``mask``; returns the a-priori errors.

        Args:
            phi: regressors, shape (n_problems, n_params).
            y: observations, shape (n_problems,).
            mask: which problems to update (default all).
        """
        phi = np.ascontiguousarray(phi, dtype=np.float64)
        y = np.ascontiguousarray(y, dtype=np.float64)
        rows = np.ones(self.n_problems, dtype=np.bool_) if mask is None else np.asarray(mask, dtype=np.bool_)
        error = np.empty(self.n_problems)
        rls_step(phi, y, rows, self.forgetting, self.max_trace, self.theta, self.covariance, error)
        return error
