"""Exact zero-order-hold map between a mover's physics and its ARX coefficients.

The mover with thrust F as input and position y as output is G(s) = 1 / (M s^2 + B s + K)
(K = 0 for the free mover of Eq. 5, K = k_s with the spring). Sampled through a zero-order
hold with period T it is exactly

    y_k + a1 y_(k-1) + a2 y_(k-2) = b0 F_(k-1) + b1 F_(k-2)

(Eqs. 11-12, with the unit delay every sampled strictly proper plant has). With s1, s2 the
roots of s^2 + (B/M) s + K/M and A = [[0, 1], [-K/M, -B/M]]:

    exp(A T)         = c0 I + c1 A,  c1 = (e^(s1 T) - e^(s2 T)) / (s1 - s2),
                                     c0 = (s1 e^(s2 T) - s2 e^(s1 T)) / (s1 - s2)
    int_0^T exp(A t) = d0 I + d1 A,  same with g(s) = (e^(s T) - 1) / s in place of e^(s T)
    a1 = -(2 c0 - (B/M) c1),  a2 = exp(-(B/M) T),
    b0 = d1 / M,              b1 = (c1 d0 - c0 d1) / M.

For K = 0 this reduces to a1 = -(1 + alpha), a2 = alpha, b0 = (T - (1 - alpha) M/B) / B,
b1 = ((1 - alpha) M/B - alpha T) / B with alpha = exp(-B T / M).

The paper's Eqs. 17-18 are not this map: Eq. 17 has a numerator in z only (no b1), and
Eq. 18's M = -b1 T / ln(a1 (2 - a2)) takes the logarithm of a negative number for the
paper's own Table 1 (a1 = -1.001, a2 = 0.001312). The inverse here goes back through the
poles: z^2 + a1 z + a2 = (z - p1)(z - p2), s_i = ln(p_i) / T, B/M = -(s1 + s2),
K/M = s1 s2, and 1/M from the numerator's sum b0 + b1 (the steady-state gain).
"""
from __future__ import annotations

import math

import numpy as np

_DEGENERATE = 1e-7  # |s1 - s2| * T below which the divided differences use the limit form


def _divided(f_of: callable, s1: np.ndarray, s2: np.ndarray, df_of: callable) -> tuple[np.ndarray, np.ndarray]:
    """(c0, c1) with f(A) = c0 I + c1 A for the 2x2 A with eigenvalues s1, s2."""
    f1, f2 = f_of(s1), f_of(s2)
    diff = s1 - s2
    close = np.abs(diff) < _DEGENERATE
    safe = np.where(close, 1.0, diff)
    c1 = np.where(close, df_of(0.5 * (s1 + s2)), (f1 - f2) / safe)
    c0 = np.where(close, f1 - s1 * c1, (s1 * f2 - s2 * f1) / safe)
    return c0, c1


def _unit_mass_zoh(rate_b: np.ndarray, rate_k: np.ndarray, ts: float) -> tuple[np.ndarray, ...]:
    """(a1, a2, b0*M, b1*M) of 1/(s^2 + rate_b s + rate_k) sampled with period ts."""
    rate_b = np.asarray(rate_b, dtype=complex)
    rate_k = np.asarray(rate_k, dtype=complex)
    root = np.sqrt(rate_b * rate_b - 4.0 * rate_k)
    s1, s2 = (-rate_b + root) / 2.0, (-rate_b - root) / 2.0

    def exp_t(s):
        return np.exp(s * ts)

    def dexp_t(s):
        return ts * np.exp(s * ts)

    def g(s):
        small = np.abs(s * ts) < 1e-12
        return np.where(small, ts + 0.5 * s * ts * ts, np.expm1(s * ts) / np.where(small, 1.0, s))

    def dg(s):
        small = np.abs(s * ts) < 1e-5
        safe = np.where(small, 1.0, s)
        exact = (ts * np.exp(s * ts) * safe - np.expm1(s * ts)) / (safe * safe)
        return np.where(small, ts * ts / 2.0 + s * ts ** 3 / 3.0, exact)

    c0, c1 = _divided(exp_t, s1, s2, dexp_t)
    d0, d1 = _divided(g, s1, s2, dg)
    a1 = -(2.0 * c0 - rate_b * c1)
    a2 = np.exp(-rate_b * ts)
    return a1.real, a2.real, d1.real, (c1 * d0 - c0 * d1).real


def arx_from_physical(mass_kg: np.ndarray, friction_Nspm: np.ndarray, stiffness_Npm: np.ndarray | float,
                      ts: float) -> np.ndarray:
    """ARX coefficients [a1, a2, b0, b1] of the sampled mover, shape (..., 4).

    Args:
        mass_kg: mover mass M, kg (> 0).
        friction_Nspm: viscous friction B, N*s/m (>= 0).
        stiffness_Npm: stiffness K, N/m (>= 0; 0 without a spring).
        ts: sample time T, s.
    """
    mass = np.asarray(mass_kg, dtype=float)
    a1, a2, b0m, b1m = _unit_mass_zoh(np.asarray(friction_Nspm) / mass, np.asarray(stiffness_Npm) / mass, ts)
    return np.stack([a1, a2, b0m / mass, b1m / mass], axis=-1)


def physical_from_arx(theta: np.ndarray, ts: float,
                      max_unstable_rate_per_s: float = 1e-3) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Invert :func:`arx_from_physical`: (M kg, B N*s/m, K N/m, valid) from [a1, a2, b0, b1].

    ``valid`` is False where the coefficients cannot come from a sampled mover with M > 0
    and B > 0 (a pole on the negative real axis, b0 + b1 <= 0, or a pole outside the unit
    circle by more than ``max_unstable_rate_per_s``, see below); there M, B, K are NaN.

    A free mover has a pole exactly on the unit circle (z = 1, its integrator); estimates put
    it a hair either side. Poles up to |z| = exp(max_unstable_rate_per_s * T) count as that
    integrator, which then shows as a slightly negative K (about -M s B/M for an unstable
    continuous pole s, 1/s).
    """
    theta = np.asarray(theta, dtype=float)
    a1, a2, b0, b1 = (theta[..., i] for i in range(4))
    disc = np.asarray(a1 * a1 - 4.0 * a2, dtype=complex)
    root = np.sqrt(disc)
    p1, p2 = (-a1 + root) / 2.0, (-a1 - root) / 2.0
    real_negative = ((np.abs(p1.imag) < 1e-15) & (p1.real <= 0)) | ((np.abs(p2.imag) < 1e-15) & (p2.real <= 0))
    with np.errstate(divide='ignore', invalid='ignore'):
        s1 = np.log(np.where(real_negative, 1.0, p1)) / ts
        s2 = np.log(np.where(real_negative, 1.0, p2)) / ts
        rate_b = -(s1 + s2).real
        rate_k = (s1 * s2).real
        _, _, b0m, b1m = _unit_mass_zoh(rate_b, rate_k, ts)
        mass = (b0m + b1m) / (b0 + b1)
    on_circle = math.exp(max_unstable_rate_per_s * ts)
    valid = (~real_negative) & (b0 + b1 > 0) & (np.abs(p1) <= on_circle) & (np.abs(p2) <= on_circle)
    valid &= np.isfinite(mass) & (mass > 0) & (rate_b > 0)
    nan = np.full(np.shape(a1), np.nan)
    mass = np.where(valid, mass, nan)
    return mass, np.where(valid, rate_b * mass, nan), np.where(valid, rate_k * mass, nan), valid
