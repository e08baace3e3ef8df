"""The state a vehicle's MPC plans from when its sensors are noisy: a Kalman filter.

The incremental model of the paper differences consecutive measurements: the position step
``p(k) - p(k-1)`` and the disturbance ``(v(k) - v(k-1)) / Ts - u(k-1)``. Fed raw noisy
measurements, both are mostly noise (2 cm of position noise reads as 1.4 m/s of speed, 0.05 m/s
of velocity noise as 3.5 m/s^2 of disturbance), the predictions leave the tube and the vehicle
brakes every period. So with ``[sensors]`` noise each vehicle filters what it measures.

Per axis (all three alike), the state is position ``p`` (m), velocity ``v`` (m/s) and the
disturbance acceleration ``d`` (m/s^2, everything the applied acceleration does not explain),
over one control period ``Ts`` with the applied acceleration ``a`` held::

    p+ = p + Ts v + Ts^2 / 2 (a + d),   v+ = v + Ts (a + d),   d+ = d + w

``w`` is the change of ``d`` over a period, white jerk of spectral density
:data:`DISTURBANCE_JERK_PSD` (the discrete white-noise-jerk covariance); the measurements are
``p`` and ``v`` with the sensors' standard deviations. The gain is the steady-state one (the
discrete algebraic Riccati equation, solved once by SciPy), so a period costs a few products.

The error bound: the filter's steady-state position error is Gaussian with standard deviation
:attr:`KalmanEstimator.position_sigma`; :attr:`KalmanEstimator.position_bound` is
:data:`BOUND_SIGMAS` of those, the distance the MPC adds to its promise (see
:func:`estimation_margin`), so the rules hold for the true position whenever the estimate is
within it (per axis, a 5-sigma excess has probability 6e-7).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy import linalg as la

Array = NDArray[np.float64]

DISTURBANCE_JERK_PSD = 4.0
"""Spectral density (m^2/s^5) of the white jerk driving the disturbance model: a random walk
whose change over 0.1 s has 2 m/s^2 standard deviation (a 2 N gust on a 1 kg vehicle rising in
0.1 s, or the attitude loop's lag after an abrupt thrust change)."""

BOUND_SIGMAS = 5.0
"""Standard deviations of the steady-state position error the MPC adds to its promise."""

NOISE_FLOOR = 1e-6
"""Standard deviation (m, m/s) used for a noiseless sensor beside a noisy one, so the
measurement covariance stays invertible."""


@dataclass(frozen=True)
class KalmanEstimator:
    """Steady-state Kalman filter of CoM position, velocity and disturbance, axes alike.

    Attributes:
        Ts: control period (s).
        position_noise: standard deviation (m) of the measured position, per axis.
        velocity_noise: standard deviation (m/s) of the measured velocity, per axis.
    """

    Ts: float
    position_noise: float
    velocity_noise: float
    gain: Array = field(init=False, repr=False)
    covariance: Array = field(init=False, repr=False)

    def __post_init__(self) -> None:
        T = self.Ts
        F = np.array([[1.0, T, T * T / 2], [0.0, 1.0, T], [0.0, 0.0, 1.0]])
        H = np.eye(2, 3)
        Q = DISTURBANCE_JERK_PSD * np.array(
            [
                [T**5 / 20, T**4 / 8, T**3 / 6],
                [T**4 / 8, T**3 / 3, T**2 / 2],
                [T**3 / 6, T**2 / 2, T],
            ]
        )
        sigma = np.maximum([self.position_noise, self.velocity_noise], NOISE_FLOOR)
        R = np.diag(sigma**2)
        prior = la.solve_discrete_are(F.T, H.T, Q, R)
        gain = prior @ H.T @ np.linalg.inv(H @ prior @ H.T + R)
        object.__setattr__(self, "gain", gain)
        object.__setattr__(self, "covariance", (np.eye(3) - gain @ H) @ prior)

    @property
    def position_sigma(self) -> float:
        """Steady-state standard deviation (m) of the estimated position's error, per axis."""
        return float(np.sqrt(self.covariance[0, 0]))

    @property
    def position_bound(self) -> float:
        """:data:`BOUND_SIGMAS` standard deviations of the position error (m)."""
        return BOUND_SIGMAS * self.position_sigma

    def start(self, position: Array, velocity: Array) -> Array:
        """(3, 3) filter state ``[p, v, d]`` (rows) at a measured rest or hover, no disturbance."""
        return np.vstack([position, velocity, np.zeros(3)])

    def update(self, state: Array, applied: Array, position: Array, velocity: Array) -> Array:
        """The next filter state from the previous one ``state`` (3, 3), the acceleration
        ``applied`` (3,) (m/s^2, world, gravity removed) over the period and this period's
        measured ``position`` (3,) and ``velocity`` (3,)."""
        T = self.Ts
        p, v, d = state
        accel = applied + d
        prior = np.vstack([p + T * v + 0.5 * T * T * accel, v + T * accel, d])
        innovation = np.vstack([position - prior[0], velocity - prior[1]])
        return prior + self.gain @ innovation


def sensor_filter(
    Ts: float, position_noise: float, velocity_noise: float
) -> KalmanEstimator | None:
    """The filter sensors of these standard deviations need; None with exact sensors (the MPC
    then plans from the measurement itself)."""
    if position_noise == 0.0 and velocity_noise == 0.0:
        return None
    return KalmanEstimator(Ts, position_noise, velocity_noise)


def estimation_margin(Ts: float, position_noise: float, velocity_noise: float) -> float:
    """The distance (m) the MPC adds to its promise for the error of its estimated position:
    :attr:`KalmanEstimator.position_bound`, 0 with exact sensors (no filter then)."""
    f = sensor_filter(Ts, position_noise, velocity_noise)
    return 0.0 if f is None else f.position_bound
