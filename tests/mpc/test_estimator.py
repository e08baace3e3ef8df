"""The Kalman filter noisy sensors feed the MPC through: its error against its own covariance
on the model it assumes, and how its bound enters the promise and the scenario."""

from __future__ import annotations

import numpy as np
import pytest

from mjformation.config import load_scenario
from mjformation.mpc import MPCConfig, MPCController
from mjformation.mpc.estimator import (
    BOUND_SIGMAS,
    DISTURBANCE_JERK_PSD,
    KalmanEstimator,
    estimation_margin,
)
from mjformation.scenario.settings import SensorSettings

TS = 0.02
PERIODS = 20_000
SIGMA_TOL = 0.05
"""Relative tolerance of an empirical standard deviation over 3 x 20 000 correlated samples."""


def _jerk_covariance(T: float) -> np.ndarray:
    """(3, 3) covariance of (p, v, d) gained over a period from white jerk, by quadrature of
    ``int_0^T g(t) g(t)' dt`` with ``g(t) = (t^2 / 2, t, 1)`` (the response to a jerk impulse)."""
    t = np.linspace(0.0, T, 20001)
    g = np.vstack([t**2 / 2, t, np.ones_like(t)])
    return DISTURBANCE_JERK_PSD * np.trapezoid(g[:, None, :] * g[None, :, :], t, axis=2)


def _fly_model(estimator: KalmanEstimator, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(PERIODS, 2, 3) true and estimated position and velocity on the filter's own model: a
    double integrator driven by a random applied acceleration plus a disturbance whose jerk is
    white with :data:`DISTURBANCE_JERK_PSD`, measured with the estimator's noise."""
    rng = np.random.default_rng(seed)
    T = TS
    jerk = np.linalg.cholesky(_jerk_covariance(T))
    truth = np.zeros((3, 3))
    state = estimator.start(truth[0], truth[1])
    true_pv, est_pv = [], []
    for _ in range(PERIODS):
        applied = rng.normal(0.0, 2.0, 3)
        p, v, d = truth
        accel = applied + d
        truth = np.vstack([p + T * v + 0.5 * T * T * accel, v + T * accel, d])
        truth = truth + jerk @ rng.normal(size=(3, 3))
        measured_p = truth[0] + rng.normal(0.0, estimator.position_noise, 3)
        measured_v = truth[1] + rng.normal(0.0, estimator.velocity_noise, 3)
        state = estimator.update(state, applied, measured_p, measured_v)
        true_pv.append(truth[:2])
        est_pv.append(state[:2])
    return np.array(true_pv)[100:], np.array(est_pv)[100:]  # past the start transient


@pytest.mark.parametrize(("position_noise", "velocity_noise"), [(0.02, 0.05), (0.1, 0.1)])
def test_filter_error_matches_its_covariance(position_noise: float, velocity_noise: float) -> None:
    est = KalmanEstimator(TS, position_noise, velocity_noise)
    truth, estimate = _fly_model(est, seed=3)
    error = estimate - truth
    sigma_p, sigma_v = np.sqrt(est.covariance[0, 0]), np.sqrt(est.covariance[1, 1])
    assert np.std(error[:, 0]) == pytest.approx(sigma_p, rel=SIGMA_TOL)
    assert np.std(error[:, 1]) == pytest.approx(sigma_v, rel=SIGMA_TOL)
    assert est.position_sigma < position_noise / 3  # far better than the raw measurement
    assert np.max(np.abs(error[:, 0])) <= est.position_bound  # 5 sigma: 6e-7 per sample
    assert est.position_bound == pytest.approx(BOUND_SIGMAS * sigma_p, rel=1e-12)


def test_gain_is_the_limit_of_the_riccati_recursion() -> None:
    est = KalmanEstimator(TS, 0.02, 0.05)
    F = np.array([[1.0, TS, TS**2 / 2], [0.0, 1.0, TS], [0.0, 0.0, 1.0]])
    H, R = np.eye(2, 3), np.diag([0.02**2, 0.05**2])
    Q = _jerk_covariance(TS)
    P = np.eye(3)
    for _ in range(5000):  # posterior -> prior -> posterior, to convergence
        prior = F @ P @ F.T + Q
        gain = prior @ H.T @ np.linalg.inv(H @ prior @ H.T + R)
        P = (np.eye(3) - gain @ H) @ prior
    np.testing.assert_allclose(est.gain, gain, rtol=1e-6)
    np.testing.assert_allclose(est.covariance, P, rtol=1e-6)


def test_exact_sensors_run_no_filter_and_add_no_margin() -> None:
    config = MPCConfig()
    age = np.arange(0, 30)
    assert config.estimation_margin == 0.0 == estimation_margin(TS, 0.0, 0.0)
    np.testing.assert_array_equal(config.promise(age), config.tube(age))
    assert MPCController(config, [], 0).estimator is None


def test_sensor_noise_reaches_every_vehicle_and_its_promise() -> None:
    base = load_scenario("four-swap")
    noisy = base.replace(sensors=SensorSettings(position_noise=0.02, velocity_noise=0.05))
    config = noisy.mpc_config(2, mass=1.0)
    assert (config.position_noise, config.velocity_noise) == (0.02, 0.05)
    margin = KalmanEstimator(config.Ts, 0.02, 0.05).position_bound
    assert config.estimation_margin == margin > 0.0
    age = np.arange(0, 30)
    np.testing.assert_allclose(config.promise(age) - config.tube(age), margin, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(config.tube(age), base.mpc.tube(age))
    assert config.promise_radius == config.tube_radius + margin
    controller = MPCController(config, [], 2)
    assert controller.estimator is not None
    assert controller.estimator.position_noise == 0.02
