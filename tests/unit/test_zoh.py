"""Exact ZOH map (pmlsm_identification.zoh) against independent discretisations.

Checked against:
* scipy.signal.cont2discrete(([1], [M, B, K]), T, method='zoh') and python-control's
  control.c2d(control.tf([1], [M, B, K]), T, 'zoh') (both: y_k + a1 y_(k-1) + a2 y_(k-2) =
  b0 F_(k-1) + b1 F_(k-2) after normalising the denominator);
* the hand-derived closed form for the free mover (K = 0);
* the round trip physical_from_arx(arx_from_physical(...)), example based and as a
  hypothesis property;
* rejection of coefficients no sampled mover can produce (valid=False, NaN);
* the paper's Eq. 18, which is undefined (log of a negative number) on its own Table 1.
"""
from __future__ import annotations

import math

import control
import numpy as np
import pytest
import scipy.signal
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from pmlsm_identification.zoh import arx_from_physical, physical_from_arx

T = 1e-3

# (M kg, B N*s/m, K N/m): the bench's motors, extremes of the range, K = 0 and K = 1e4
# (underdamped: B^2 < 4 M K), and a heavily overdamped spring case.
CASES = [
    (4.6, 12.0, 0.0),
    (5.2, 15.0, 0.0),
    (0.5, 500.0, 0.0),
    (5.2, 15.0, 1e4),      # underdamped, zeta = 15 / (2 sqrt(5.2e4)) = 0.033
    (0.5, 2.0, 1e4),       # strongly underdamped
    (0.5, 500.0, 1e5),     # overdamped spring
    (50.0, 20.0, 1e4),
]


def _scipy_arx(m: float, b: float, k: float, ts: float) -> np.ndarray:
    num, den, _ = scipy.signal.cont2discrete(([1.0], [m, b, k]), ts, method='zoh')
    num = np.ravel(num) / den[0]
    den = np.asarray(den, dtype=float) / den[0]
    assert abs(num[0]) < 1e-18, 'a ZOH-sampled strictly proper plant has a unit delay'
    return np.array([den[1], den[2], num[1], num[2]])


def _control_arx(m: float, b: float, k: float, ts: float) -> np.ndarray:
    sysd = control.c2d(control.tf([1.0], [m, b, k]), ts, 'zoh')
    num = np.asarray(sysd.num[0][0], dtype=float)
    den = np.asarray(sysd.den[0][0], dtype=float)
    num, den = num / den[0], den / den[0]
    assert den.shape == (3,) and num.shape == (2,)
    return np.array([den[1], den[2], num[0], num[1]])


@pytest.mark.parametrize('m,b,k', CASES)
def test_matches_scipy_cont2discrete(m, b, k):
    ours = arx_from_physical(m, b, k, T)
    ref = _scipy_arx(m, b, k, T)
    # a1, a2 are O(1); b0, b1 are O(T^2 / M): compare each relative to its own size.
    np.testing.assert_allclose(ours[:2], ref[:2], rtol=0, atol=1e-12)
    np.testing.assert_allclose(ours[2:], ref[2:], rtol=1e-6)


@pytest.mark.parametrize('m,b,k', CASES)
def test_matches_python_control_c2d(m, b, k):
    ours = arx_from_physical(m, b, k, T)
    ref = _control_arx(m, b, k, T)
    np.testing.assert_allclose(ours[:2], ref[:2], rtol=0, atol=1e-12)
    np.testing.assert_allclose(ours[2:], ref[2:], rtol=1e-6)


@pytest.mark.parametrize('m,b', [(4.6, 12.0), (5.9, 18.5), (0.5, 500.0), (50.0, 0.5), (1.0, 1e-3)])
def test_free_mover_closed_form(m, b):
    """K = 0 by hand: G(s) = 1/(s (M s + B)), alpha = exp(-B T / M).

    Partial fractions of G(s)/s and the ZOH formula (1 - z^-1) Z{G(s)/s} give
    a1 = -(1 + alpha), a2 = alpha,
    b0 = (T - (1 - alpha) M/B) / B, b1 = ((1 - alpha) M/B - alpha T) / B.
    """
    alpha = math.exp(-b * T / m)
    one_minus_alpha = -math.expm1(-b * T / m)     # no cancellation in 1 - alpha
    tau = m / b
    expected = np.array([-(1.0 + alpha), alpha,
                         (T - one_minus_alpha * tau) / b,
                         (one_minus_alpha * tau - alpha * T) / b])
    ours = arx_from_physical(m, b, 0.0, T)
    np.testing.assert_allclose(ours[:2], expected[:2], rtol=0, atol=1e-14)
    # b0 B = T - (1 - alpha) tau is a difference of nearly equal terms (~T^2 / (2 tau) out of T):
    # the closed form itself loses ~eps * 2 tau / T, i.e. 4e-10 relative at tau = 1000 s.
    np.testing.assert_allclose(ours[2:], expected[2:], rtol=1e-6)
    # The numerator's sum (the velocity's gain per sample) is b0 + b1 = (1 - alpha) T / B.
    assert ours[2] + ours[3] == pytest.approx(one_minus_alpha * T / b, rel=1e-9)


def test_vectorised_over_axes():
    m = np.array([4.6, 5.2, 5.9])
    b = np.array([12.0, 15.0, 18.5])
    k = np.array([0.0, 1e4, 1e4])
    theta = arx_from_physical(m, b, k, T)
    assert theta.shape == (3, 4)
    for i in range(3):
        np.testing.assert_array_equal(theta[i], arx_from_physical(m[i], b[i], k[i], T))


@pytest.mark.parametrize('m,b,k', CASES)
def test_round_trip_examples(m, b, k):
    mass, fric, stiff, valid = physical_from_arx(arx_from_physical(m, b, k, T), T)
    assert bool(valid)
    assert float(mass) == pytest.approx(m, rel=1e-6)
    assert float(fric) == pytest.approx(b, rel=1e-6)
    if k == 0.0:
        assert abs(float(stiff)) < 1e-3          # N/m; measured ~1e-9
    else:
        assert float(stiff) == pytest.approx(k, rel=1e-6)


def _check_round_trip(m: float, b: float, k: float) -> None:
    mass, fric, stiff, valid = physical_from_arx(arx_from_physical(m, b, k, T), T)
    assert bool(valid), f'rejected the ARX of M={m}, B={b}, K={k}'
    assert abs(float(mass) / m - 1.0) < 1e-6
    assert abs(float(fric) / b - 1.0) < 1e-6
    if k == 0.0:
        assert abs(float(stiff)) < 1e-3
    else:
        assert abs(float(stiff) / k - 1.0) < 1e-6


masses = st.floats(0.5, 50.0)
frictions = st.floats(0.5, 500.0)
stiffnesses = st.one_of(st.just(0.0), st.floats(100.0, 1e5))


@settings(deadline=None, derandomize=True, database=None, max_examples=300)
@given(m=masses, b=frictions, k=stiffnesses)
def test_round_trip_property_well_conditioned(m, b, k):
    """Whole brief domain except the free mover with a time constant M/B > 2 s (see below)."""
    assume(not (k == 0.0 and b / m < 0.5))
    _check_round_trip(m, b, k)


# Regression: long time constants (M/B > 6 s) put the integrator pole at 1 + 1e-11; accepted.
@settings(deadline=None, derandomize=True, database=None, max_examples=300)
@given(m=masses, b=frictions, k=stiffnesses)
@example(m=50.0, b=0.5, k=0.0)
def test_round_trip_property_full_domain(m, b, k):
    _check_round_trip(m, b, k)


def test_rejects_negative_real_pole():
    # z^2 - 0.5 z - 0.1: real roots 0.64 and -0.14 (a2 < 0): a negative real pole is the
    # ZOH image of no continuous-time pole.
    mass, fric, stiff, valid = physical_from_arx(np.array([-0.5, -0.1, 1e-7, 1e-7]), T)
    assert not bool(valid)
    assert np.isnan(mass) and np.isnan(fric) and np.isnan(stiff)


def test_rejects_non_positive_gain():
    theta = arx_from_physical(5.2, 15.0, 0.0, T)
    for b0, b1 in ((theta[2], -theta[2]), (-theta[2], -theta[3])):
        bad = np.array([theta[0], theta[1], b0, b1])
        mass, fric, stiff, valid = physical_from_arx(bad, T)
        assert not bool(valid)
        assert np.isnan(mass) and np.isnan(fric) and np.isnan(stiff)


def test_rejects_unstable_pole():
    # (z - 1.1)(z - 0.9): a pole outside the unit circle.
    mass, fric, _, valid = physical_from_arx(np.array([-2.0, 0.99, 1e-7, 1e-7]), T)
    assert not bool(valid) and np.isnan(mass) and np.isnan(fric)


def test_vectorised_validity_is_per_row():
    good = arx_from_physical(5.2, 15.0, 0.0, T)
    bad = np.array([-0.5, -0.1, 1e-7, 1e-7])
    mass, fric, _, valid = physical_from_arx(np.stack([good, bad, good]), T)
    np.testing.assert_array_equal(valid, [True, False, True])
    assert mass[0] == pytest.approx(5.2, rel=1e-6) and np.isnan(mass[1]) and mass[2] == mass[0]


def test_paper_eq18_is_undefined_on_paper_table1():
    """Eq. 18: M = -b1 T / ln(a1 (2 - a2)); Table 1, PMLSM1: a1 = -1.001, a2 = 0.001312."""
    a1, a2, b0, b1 = -1.001, 0.001312, 0.0003293, 3.280e-4
    argument = a1 * (2.0 - a2)
    assert argument == pytest.approx(-2.000686688, rel=1e-9)
    assert argument < 0
    with pytest.raises(ValueError):
        math.log(argument)
    with np.errstate(invalid='ignore'):
        assert np.isnan(-b1 * T / np.log(argument))
    # The second line of Eq. 18, B = b1 / (2 - a2), is defined but carries no mass: with Eq.
    # 17 (no b1 in its numerator) the table cannot come from G(z) at all. The exact inverse
    # here does accept the row (two positive real poles) but gives a mover of 0.2 g:
    mass, fric, stiff, valid = physical_from_arx(np.array([a1, a2, b0, b1]), T)
    assert bool(valid)
    assert float(mass) < 1e-3   # kg: nothing like a PMLSM mover


# -- the numpy form the compiled kernels replaced (2026-12-24), as an oracle -----------------
# One mover per element of arrays, numpy's complex sqrt, log, exp and expm1: the kernels
# agree with it to rounding and refuse exactly what it refused.

def _numpy_unit_mass_zoh(rate_b, rate_k, ts):
    rate_b = np.asarray(rate_b, dtype=complex)
    rate_k = np.asarray(rate_k, dtype=complex)
    root = np.sqrt(rate_b * rate_b - 4.0 * rate_k)
    s1, s2 = (-rate_b + root) / 2.0, (-rate_b - root) / 2.0

    def divided(f, df):
        f1, f2 = f(s1), f(s2)
        diff = s1 - s2
        close = np.abs(diff) < 1e-7
        safe = np.where(close, 1.0, diff)
        c1 = np.where(close, df(0.5 * (s1 + s2)), (f1 - f2) / safe)
        return np.where(close, f1 - s1 * c1, (s1 * f2 - s2 * f1) / safe), c1

    def g(s):
        small = np.abs(s * ts) < 1e-12
        return np.where(small, ts + 0.5 * s * ts * ts, np.expm1(s * ts) / np.where(small, 1.0, s))

    def dg(s):
        small = np.abs(s * ts) < 1e-5
        safe = np.where(small, 1.0, s)
        return np.where(small, ts * ts / 2.0 + s * ts ** 3 / 3.0,
                        (ts * np.exp(s * ts) * safe - np.expm1(s * ts)) / (safe * safe))

    c0, c1 = divided(lambda s: np.exp(s * ts), lambda s: ts * np.exp(s * ts))
    d0, d1 = divided(g, dg)
    return (-(2.0 * c0 - rate_b * c1)).real, np.exp(-rate_b * ts).real, d1.real, (c1 * d0 - c0 * d1).real


def _numpy_physical_from_arx(theta, ts, max_rate=1e-3):
    a1, a2, b0, b1 = (theta[..., i] for i in range(4))
    root = np.sqrt(np.asarray(a1 * a1 - 4.0 * a2, dtype=complex))
    p1, p2 = (-a1 + root) / 2.0, (-a1 - root) / 2.0
    real_negative = ((np.abs(p1.imag) < 1e-15) & (p1.real <= 0)) | ((np.abs(p2.imag) < 1e-15) & (p2.real <= 0))
    with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
        s1 = np.log(np.where(real_negative, 1.0, p1)) / ts
        s2 = np.log(np.where(real_negative, 1.0, p2)) / ts
        rate_b, rate_k = -(s1 + s2).real, (s1 * s2).real
        _, _, b0m, b1m = _numpy_unit_mass_zoh(rate_b, rate_k, ts)
        mass = (b0m + b1m) / (b0 + b1)
        on_circle = math.exp(max_rate * ts)
        valid = (~real_negative) & (b0 + b1 > 0) & (np.abs(p1) <= on_circle) & (np.abs(p2) <= on_circle)
        valid &= np.isfinite(mass) & (mass > 0) & (rate_b > 0)
        return np.where(valid, mass, np.nan), np.where(valid, rate_b * mass, np.nan), \
            np.where(valid, rate_k * mass, np.nan), valid


@settings(deadline=None, derandomize=True, database=None, max_examples=400)
@given(m=masses, b=frictions, k=stiffnesses)
def test_the_kernels_agree_with_the_numpy_form_they_replaced(m, b, k):
    """arx_from_physical and physical_from_arx (compiled, one mover at a time) against the
    vectorised numpy form they replaced: the same coefficients and estimates to rounding."""
    with np.errstate(all='ignore'):
        a1, a2, b0m, b1m = _numpy_unit_mass_zoh(b / m, k / m, T)
    expected = np.array([a1, a2, b0m / m, b1m / m])
    theta = arx_from_physical(m, b, k, T)
    np.testing.assert_allclose(theta, expected, rtol=1e-9, atol=1e-18)
    got, want = physical_from_arx(theta, T), _numpy_physical_from_arx(theta, T)
    assert bool(got[3]) == bool(want[3])
    for g, w in zip(got[:3], want[:3]):
        np.testing.assert_allclose(g, w, rtol=1e-7, atol=1e-9, equal_nan=True)


@settings(deadline=None, derandomize=True, database=None, max_examples=400)
@given(theta=st.lists(st.one_of(st.floats(-3.0, 3.0), st.floats(-1e-5, 1e-5), st.just(float('nan')),
                                st.sampled_from([-2.0, 1.0, 0.0, -1.0, 1e-7, -1e-7])), min_size=4, max_size=4))
def test_the_kernel_refuses_what_the_numpy_form_refused(theta):
    """Any coefficients (poles on the negative real axis, outside the unit circle, a gain
    b0 + b1 <= 0, NaN): valid exactly where the numpy form said so, NaN elsewhere."""
    theta = np.array(theta)
    got, want = physical_from_arx(theta, T), _numpy_physical_from_arx(theta, T)
    if bool(want[3]) != bool(got[3]):
        # Poles on the unit circle (a2 = 1): B/M = -2 ln|p| / T is rounding noise there
        # (e.g. [1, 1, 0, 1], B / M T = 9e-17 by numpy's log), and 'B > 0' falls either side.
        rate_b_ts = (want[1] / want[0] if want[3] else got[1] / got[0]) * T
        assert abs(rate_b_ts) < 1e-12, (theta, got, want)
        return
    if got[3]:
        for g, w in zip(got[:3], want[:3]):
            np.testing.assert_allclose(g, w, rtol=1e-6, atol=1e-9)
    else:
        assert all(np.isnan(v) for v in got[:3])
