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

import cmath
import math

import numba
import numpy as np

_DEGENERATE = 1e-7  # |s1 - s2| * T below which the divided differences use the limit form

# Scalar kernels, one mover at a time (numba, complex arithmetic). The identifier maps its
# coefficients back to M, B, K on every learning sample; written with numpy arrays this cost
# 150-380 us a call (3 axes, 2026-12-24), most of a real-time sample. error_model='numpy': a
# division by zero gives inf or NaN, as numpy's did, instead of raising.


@numba.njit(cache=True, error_model='numpy')
def _expm1(z: complex) -> complex:
    """exp(z) - 1 without cancellation for small z (numpy's complex expm1 formula)."""
    a = math.sin(z.imag / 2.0)
    return complex(math.expm1(z.real) * math.cos(z.imag) - 2.0 * a * a, math.exp(z.real) * math.sin(z.imag))


@numba.njit(cache=True, error_model='numpy')
def _g(s: complex, ts: float) -> complex:
    """(e^(s ts) - 1) / s, and its limit ts + s ts^2 / 2 where |s ts| < 1e-12."""
    if abs(s * ts) < 1e-12:
        return ts + 0.5 * s * ts * ts
    return _expm1(s * ts) / s


@numba.njit(cache=True, error_model='numpy')
def _dg(s: complex, ts: float) -> complex:
    """d/ds of :func:`_g` (its series where |s ts| < 1e-5)."""
    if abs(s * ts) < 1e-5:
        return ts * ts / 2.0 + s * ts ** 3 / 3.0
    return (ts * cmath.exp(s * ts) * s - _expm1(s * ts)) / (s * s)


@numba.njit(cache=True, error_model='numpy')
def _unit_mass_zoh(rate_b: float, rate_k: float, ts: float) -> tuple[float, float, float, float]:
    """(a1, a2, b0*M, b1*M) of 1/(s^2 + rate_b s + rate_k) sampled with period ts (see the
    module docstring: f(A) = c0 I + c1 A by divided differences over the roots s1, s2)."""
    b = complex(rate_b, 0.0)
    root = cmath.sqrt(b * b - 4.0 * complex(rate_k, 0.0))
    s1, s2 = (-b + root) / 2.0, (-b - root) / 2.0
    diff = s1 - s2
    e1, e2 = cmath.exp(s1 * ts), cmath.exp(s2 * ts)
    g1, g2 = _g(s1, ts), _g(s2, ts)
    if abs(diff) < _DEGENERATE:
        mid = 0.5 * (s1 + s2)
        c1 = ts * cmath.exp(mid * ts)
        c0 = e1 - s1 * c1
        d1 = _dg(mid, ts)
        d0 = g1 - s1 * d1
    else:
        c1 = (e1 - e2) / diff
        c0 = (s1 * e2 - s2 * e1) / diff
        d1 = (g1 - g2) / diff
        d0 = (s1 * g2 - s2 * g1) / diff
    a1 = -(2.0 * c0 - b * c1)
    a2 = cmath.exp(-b * ts)
    return a1.real, a2.real, d1.real, (c1 * d0 - c0 * d1).real


@numba.njit(cache=True, error_model='numpy')
def _arx_rows(mass: np.ndarray, friction: np.ndarray, stiffness: np.ndarray, ts: float, out: np.ndarray) -> None:
    for i in range(mass.size):
        a1, a2, b0m, b1m = _unit_mass_zoh(friction[i] / mass[i], stiffness[i] / mass[i], ts)
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = a1, a2, b0m / mass[i], b1m / mass[i]


@numba.njit(cache=True, error_model='numpy')
def physical_rows(theta: np.ndarray, ts: float, on_circle: float, mass: np.ndarray, friction: np.ndarray,
                  stiffness: np.ndarray, valid: np.ndarray) -> None:
    """:func:`physical_from_arx` of the rows of ``theta`` (N, 4) into ``mass``, ``friction``,
    ``stiffness`` and ``valid``, in place; ``on_circle`` = exp(max_unstable_rate_per_s ts)."""
    nan = math.nan
    for i in range(theta.shape[0]):
        a1, a2, b0, b1 = theta[i, 0], theta[i, 1], theta[i, 2], theta[i, 3]
        root = cmath.sqrt(complex(a1 * a1 - 4.0 * a2, 0.0))
        p1, p2 = (-a1 + root) / 2.0, (-a1 - root) / 2.0
        real_negative = (abs(p1.imag) < 1e-15 and p1.real <= 0.0) or (abs(p2.imag) < 1e-15 and p2.real <= 0.0)
        ok = not real_negative and b0 + b1 > 0.0 and abs(p1) <= on_circle and abs(p2) <= on_circle
        m = rate_b = rate_k = nan
        if ok:
            s1, s2 = cmath.log(p1) / ts, cmath.log(p2) / ts
            rate_b, rate_k = -(s1 + s2).real, (s1 * s2).real
            _, _, b0m, b1m = _unit_mass_zoh(rate_b, rate_k, ts)
            m = (b0m + b1m) / (b0 + b1)
            ok = math.isfinite(m) and m > 0.0 and rate_b > 0.0
        valid[i] = ok
        mass[i] = m if ok else nan
        friction[i] = rate_b * m if ok else nan
        stiffness[i] = rate_k * m if ok else nan


def arx_from_physical(mass_kg: np.ndarray, friction_Nspm: np.ndarray, stiffness_Npm: np.ndarray | float,
                      ts: float) -> np.ndarray:
    """ARX coefficients [a1, a2, b0, b1] of the sampled mover, shape (..., 4).

    Args:
        mass_kg: mover mass M, kg (> 0).
        friction_Nspm: viscous friction B, N*s/m (>= 0).
        stiffness_Npm: stiffness K, N/m (>= 0; 0 without a spring).
        ts: sample time T, s.
    """
    mass, friction, stiffness = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64)
                                                      for v in (mass_kg, friction_Nspm, stiffness_Npm)))
    out = np.empty((mass.size, 4))
    _arx_rows(np.ascontiguousarray(mass).reshape(-1), np.ascontiguousarray(friction).reshape(-1),
              np.ascontiguousarray(stiffness).reshape(-1), float(ts), out)
    return out.reshape(mass.shape + (4,))


def physical_from_arx(theta: np.ndarray, ts: float,
                      max_unstable_rate_per_s: float = 1e-3) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Invert :func:`arx_from_physical`: (M kg, B N*s/m, K N/m, valid) from [a1, a2, b0, b1]
    (shape (..., 4); the results have shape (...)).

    ``valid`` is False where the coefficients cannot come from a sampled mover with M > 0
    and B > 0 (a pole on the negative real axis, b0 + b1 <= 0, or a pole outside the unit
    circle by more than ``max_unstable_rate_per_s``, see below); there M, B, K are NaN.

    A free mover has a pole exactly on the unit circle (z = 1, its integrator); estimates put
    it a hair either side. Poles up to |z| = exp(max_unstable_rate_per_s * T) count as that
    integrator, which then shows as a slightly negative K (about -M s B/M for an unstable
    continuous pole s, 1/s).
    """
    theta = np.asarray(theta, dtype=np.float64)
    if theta.ndim == 0 or theta.shape[-1] != 4:
        raise ValueError(f'theta: expected shape (..., 4) of [a1, a2, b0, b1], got {theta.shape}')
    shape = theta.shape[:-1]
    rows = np.ascontiguousarray(theta).reshape(-1, 4)
    n = rows.shape[0]
    mass, friction, stiffness = np.empty(n), np.empty(n), np.empty(n)
    valid = np.empty(n, dtype=np.bool_)
    physical_rows(rows, float(ts), math.exp(max_unstable_rate_per_s * ts), mass, friction, stiffness, valid)
    # one mover: 0-d arrays, and a numpy bool for valid (as numpy's elementwise form gave)
    return mass.reshape(shape), friction.reshape(shape), stiffness.reshape(shape), valid.reshape(shape)[()]
