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

from .kernels import arx_rows, physical_rows
from .errors import IdentificationInputError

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
    arx_rows(np.ascontiguousarray(mass).reshape(-1), np.ascontiguousarray(friction).reshape(-1),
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
        raise IdentificationInputError(f'theta: expected shape (..., 4) of [a1, a2, b0, b1], got {theta.shape}')
    shape = theta.shape[:-1]
    rows = np.ascontiguousarray(theta).reshape(-1, 4)
    n = rows.shape[0]
    mass, friction, stiffness = np.empty(n), np.empty(n), np.empty(n)
    valid = np.empty(n, dtype=np.bool_)
    physical_rows(rows, float(ts), math.exp(max_unstable_rate_per_s * ts), mass, friction, stiffness, valid)
    # one mover: 0-d arrays, and a numpy bool for valid (as numpy's elementwise form gave)
    return mass.reshape(shape), friction.reshape(shape), stiffness.reshape(shape), valid.reshape(shape)[()]
