"""(66)-(68) thrust/attitude command and the SO(3) PD law, against closed forms."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mjformation.vehicle import (
    AttitudeController,
    attitude_error,
    axis_angle_to_dcm,
    thrust_and_attitude,
)

G = 9.81
J = np.diag([1.71e-2, 1.71e-2, 2.86e-2])


def _heading_quaternion_z(r: np.ndarray) -> float:
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, r.ravel())
    return float(quat[3])


def test_hover_command_is_upright_with_weight() -> None:
    thrust, r_des = thrust_and_attitude(np.zeros(3), 1.0, G)
    assert thrust == pytest.approx(9.81, rel=1e-15)
    np.testing.assert_array_equal(r_des, np.eye(3))


def test_worked_example_tilt_about_y() -> None:
    thrust, r_des = thrust_and_attitude([1.0, 0.0, 0.0], 1.0, G)
    phi = math.atan2(1.0, G)
    assert thrust == pytest.approx(math.hypot(1.0, G), rel=1e-15)
    expected = np.array(
        [[math.cos(phi), 0, math.sin(phi)], [0, 1, 0], [-math.sin(phi), 0, math.cos(phi)]]
    )
    np.testing.assert_allclose(r_des, expected, atol=1e-15)


@settings(max_examples=200, deadline=None)
@given(st.floats(-8.0, 8.0), st.floats(-8.0, 8.0), st.floats(-5.0, 8.0), st.floats(0.5, 2.0))
def test_thrust_axis_magnitude_and_zero_heading(ux: float, uy: float, uz: float, m: float) -> None:
    u = np.array([ux, uy, uz])
    f = m * (u + np.array([0.0, 0.0, G]))
    thrust, r_des = thrust_and_attitude(u, m, G, tilt_limit=math.pi / 2)
    np.testing.assert_allclose(r_des.T @ r_des, np.eye(3), atol=1e-12)
    assert np.linalg.det(r_des) == pytest.approx(1.0, abs=1e-12)
    assert thrust == pytest.approx(np.linalg.norm(f), rel=1e-12)
    np.testing.assert_allclose(r_des[:, 2], f / np.linalg.norm(f), atol=1e-12)
    assert abs(_heading_quaternion_z(r_des)) < 1e-12  # rotation axis horizontal (68)


@pytest.mark.parametrize(
    "u", [[0, 0, -G], [0, 0, -2 * G], [0, 0, -G - 1e-300], [1e-17, 0, -G], [0, 0, -3.0]]
)
def test_degenerate_vertical_or_zero_thrust_is_upright(u: list[float]) -> None:
    thrust, r_des = thrust_and_attitude(u, 1.0, G)
    assert np.isfinite(thrust) and np.all(np.isfinite(r_des))
    np.testing.assert_allclose(r_des, np.eye(3), atol=1e-12)
    assert thrust == pytest.approx(max(u[2] + G, 0.0), abs=1e-12)


@pytest.mark.parametrize("u", [[3.0, 4.0, -G], [-1.0, 2.0, -20.0], [30.0, 0.0, 0.0]])
def test_tilt_beyond_the_limit_is_clamped(u: list[float]) -> None:
    limit = math.radians(60.0)
    f = np.asarray(u) + np.array([0.0, 0.0, G])
    thrust, r_des = thrust_and_attitude(u, 1.0, G, tilt_limit=limit)
    assert math.acos(r_des[2, 2]) == pytest.approx(limit, abs=1e-12)
    horizontal = f[:2] / np.linalg.norm(f[:2])
    np.testing.assert_allclose(r_des[:2, 2] / np.linalg.norm(r_des[:2, 2]), horizontal, atol=1e-12)
    assert thrust == pytest.approx(max(f @ r_des[:, 2], 0.0), abs=1e-12)
    assert thrust >= 0.0


@pytest.mark.parametrize("axis", [[1, 0, 0], [0, 1, 0], [0, 0, 1], [0.6, 0, 0.8]])
def test_attitude_error_is_sine_of_angle_about_axis(axis: list[float]) -> None:
    r_des = axis_angle_to_dcm([0.0, 0.6, 0.8], 0.7)
    theta = 0.4
    r = r_des @ axis_angle_to_dcm(axis, theta)  # body-frame rotation away from R_des
    np.testing.assert_allclose(
        attitude_error(r, r_des), math.sin(theta) * np.array(axis), atol=1e-15
    )


def test_gains_place_the_linearized_loop() -> None:
    ctrl = AttitudeController.from_inertia(J, natural_frequency=20.0, damping=0.9)
    np.testing.assert_allclose(ctrl.kr, np.diag(J) * 400.0, rtol=1e-15)
    np.testing.assert_allclose(ctrl.kw, np.diag(J) * 36.0, rtol=1e-15)
    omega = np.array([0.5, -1.0, 2.0])
    torque = ctrl.torque(np.eye(3), omega, np.eye(3))
    np.testing.assert_allclose(torque, -ctrl.kw * omega + np.cross(omega, J @ omega), atol=1e-15)
    # Linearized closed loop per axis: poles at omega_n (-zeta +- i sqrt(1 - zeta^2)).
    for a in range(3):
        poles = np.roots([J[a, a], ctrl.kw[a], ctrl.kr[a]])
        np.testing.assert_allclose(np.abs(poles), 20.0, rtol=1e-12)
        np.testing.assert_allclose(-poles.real / np.abs(poles), 0.9, rtol=1e-12)


def test_invalid_gains_are_rejected() -> None:
    with pytest.raises(ValueError, match="natural_frequency"):
        AttitudeController.from_inertia(J, natural_frequency=0.0)
    with pytest.raises(ValueError, match="kr"):
        AttitudeController(kr=np.array([1.0, -1.0, 1.0]), kw=np.ones(3), inertia=J)
