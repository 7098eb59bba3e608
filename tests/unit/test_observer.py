"""Extended state observer (pmlsm_axis.observer) against scipy and hand-derived values."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import cont2discrete

from pmlsm_axis.errors import AxisConfigError
from pmlsm_axis.observer import ExtendedStateObserver, ObserverConfig, discrete_model, observer_gain

M, B, T = 5.2, 15.0, 1e-3


def test_discrete_model_matches_scipy_zoh():
    """[x, v, F_L] with thrust input: scipy's ZOH of the same continuous system."""
    a = np.array([[0.0, 1.0, 0.0], [0.0, -B / M, -1.0 / M], [0.0, 0.0, 0.0]])
    b = np.array([[0.0], [1.0 / M], [0.0]])
    phi_ref, gamma_ref, *_ = cont2discrete((a, b, np.eye(3), np.zeros((3, 1))), T, method='zoh')
    phi, gamma = discrete_model(M, B, T)
    np.testing.assert_allclose(phi, phi_ref, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(gamma, gamma_ref[:, 0], rtol=1e-12, atol=1e-18)


def test_discrete_model_by_hand_without_friction():
    """B = 0: x gains T^2 / 2M per newton, v gains T / M; the load acts as a negative thrust."""
    phi, gamma = discrete_model(M, 0.0, T)
    assert gamma[0] == pytest.approx(T * T / (2 * M), rel=1e-12)
    assert gamma[1] == pytest.approx(T / M, rel=1e-12)
    assert phi[0, 1] == pytest.approx(T, rel=1e-12)
    assert phi[0, 2] == pytest.approx(-T * T / (2 * M), rel=1e-12)
    assert phi[1, 2] == pytest.approx(-T / M, rel=1e-12)


@pytest.mark.parametrize('bandwidth', [200.0, 2400.0])
def test_gain_places_every_error_pole(bandwidth):
    phi, _ = discrete_model(M, B, T)
    pole = math.exp(-bandwidth * T)
    gain = observer_gain(phi, pole)
    c = np.array([[1.0, 0.0, 0.0]])
    error_map = (np.eye(3) - gain[:, None] @ c) @ phi
    # A triple pole: the characteristic polynomial is (z - pole)^3.
    np.testing.assert_allclose(np.poly(error_map), np.poly([pole] * 3), atol=1e-9)


def test_estimates_a_constant_load_and_the_velocity_exactly_on_the_model():
    """Simulate the observer's own model (no noise) with a 20 N load and 50 N thrust: the
    estimate converges to the true state (errors decay with the placed poles)."""
    phi, gamma = discrete_model(M, B, T)
    true = np.array([0.0, 0.1, 20.0])
    obs = ExtendedStateObserver(np.array([M]), np.array([B]), 800.0)
    obs.update(T, true[:1], np.zeros(1))            # first sample: position only
    force = np.array([50.0])
    for _ in range(200):
        true = phi @ true + gamma * force[0]
        obs.update(T, true[:1], force)
    assert obs.velocity_mps[0] == pytest.approx(true[1], abs=1e-9)
    assert obs.load_force_N[0] == pytest.approx(20.0, abs=1e-6)
    assert obs.position_m[0] == pytest.approx(true[0], abs=1e-12)


def test_a_lost_sample_is_predicted_over_twice_the_interval():
    """dt = 2 T uses the model of 2 T (the drive held the thrust twice as long)."""
    obs = ExtendedStateObserver(np.array([M]), np.array([B]), 800.0)
    obs.update(T, np.zeros(1), np.zeros(1))
    obs.update(2 * T, np.zeros(1), np.zeros(1))
    assert sorted(obs._models) == [round(2 * T * 1e9)]
    phi2, _ = discrete_model(M, B, 2 * T)
    np.testing.assert_allclose(obs.model(2 * T)[0][0], phi2, rtol=1e-12)


def test_bad_settings_are_refused_by_name():
    with pytest.raises(AxisConfigError, match='observer.bandwidth_radps'):
        ObserverConfig(bandwidth_radps=0.0)
    with pytest.raises(AxisConfigError, match='observer.enabled'):
        ObserverConfig(enabled='yes')
    obs = ExtendedStateObserver(np.array([M]), np.array([B]))
    obs.update(T, np.zeros(1), np.zeros(1))
    with pytest.raises(AxisConfigError, match='dt'):
        obs.update(-T, np.zeros(1), np.zeros(1))
