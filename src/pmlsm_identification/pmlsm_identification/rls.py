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
        rows = slice(None) if rows is None else rows
        self.theta[rows] = self._theta0[rows]
        self.covariance[rows] = self.initial_covariance * np.eye(self.n_params)

    def restart_covariance(self, rows: np.ndarray) -> None:
        """P = r I for the given rows, keeping theta (re-arm after a change)."""
        self.covariance[rows] = self.initial_covariance * np.eye(self.n_params)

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
        p = self.covariance
        error = y - self.prediction(phi)
        p_phi = np.einsum('nij,nj->ni', p, phi)
        denom = np.einsum('ni,ni->n', phi, p_phi) + self.forgetting
        gain = p_phi / denom[:, None]
        new_theta = self.theta + gain * error[:, None]
        new_p = (p - gain[:, :, None] * p_phi[:, None, :]) / self.forgetting
        new_p = 0.5 * (new_p + np.swapaxes(new_p, 1, 2))
        trace = np.einsum('nii->n', new_p)
        over = trace > self.max_trace
        if over.any():
            new_p[over] *= (self.max_trace / trace[over])[:, None, None]
        if mask is None:
            self.theta, self.covariance = new_theta, new_p
        else:
            self.theta = np.where(mask[:, None], new_theta, self.theta)
            self.covariance = np.where(mask[:, None, None], new_p, p)
        return error
