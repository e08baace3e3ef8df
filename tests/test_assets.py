"""The quadrotor asset against Table 1, the OS4 moment coefficient, geometry and sensors."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from mjformation.world import LANDING_HEIGHT, QUADROTOR_XML

# Table 1 of the paper.
MASS = 1.0  # kg
INERTIA = np.array([1.71e-2, 1.71e-2, 2.86e-2])  # kg m^2
ARM = 0.2  # m
# Bouabdallah OS4: thrust factor b = 3.13e-5 N s^2, drag factor d = 7.5e-7 N m s^2.
MOMENT_COEFFICIENT = 7.5e-7 / 3.13e-5  # m (yaw moment per newton of thrust)


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(QUADROTOR_XML))


def _body_aabb(model: mujoco.MjModel, data: mujoco.MjData, g: int) -> np.ndarray:
    """(lower, upper) of geom g's bounding box in the vehicle body frame (upright at origin)."""
    rot = data.geom_xmat[g].reshape(3, 3)
    centre = data.geom_xpos[g] + rot @ model.geom_aabb[g, :3]
    half = np.abs(rot) @ model.geom_aabb[g, 3:]
    return np.stack([centre - half, centre + half])


def test_mass_and_inertia_equal_table_1(model: mujoco.MjModel) -> None:
    body = model.body("quadrotor").id
    assert abs(model.body_subtreemass[0] - MASS) / MASS < 1e-9
    assert abs(model.body_mass[body] - MASS) / MASS < 1e-9
    np.testing.assert_allclose(model.body_inertia[body], INERTIA, rtol=1e-9, atol=0)
    np.testing.assert_allclose(model.body_iquat[body], [1, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(model.body_ipos[body], 0.0, atol=1e-12)
    # Geoms carry no mass: the explicit inertial is the whole vehicle.
    assert np.all(model.geom_group[model.geom_contype == 0] == 2)


def test_rotor_sites_on_arm_tips(model: mujoco.MjModel) -> None:
    pos = np.array([model.site(f"rotor{j}").pos for j in range(4)])
    np.testing.assert_allclose(np.linalg.norm(pos[:, :2], axis=1), ARM, rtol=1e-12)
    # Plus layout: rotors 90 deg apart, starting at +x.
    np.testing.assert_allclose(np.arctan2(pos[:, 1], pos[:, 0]), np.radians([0, 90, 180, -90]))


def test_moment_coefficient_in_gear(model: mujoco.MjModel) -> None:
    gear = np.array([model.actuator(f"thrust{j}").gear for j in range(4)])
    np.testing.assert_allclose(gear[:, :5], [[0, 0, 1, 0, 0]] * 4, atol=0)
    np.testing.assert_allclose(np.abs(gear[:, 5]), MOMENT_COEFFICIENT, rtol=1e-9)
    assert list(np.sign(gear[:, 5])) == [1, -1, 1, -1]  # spin directions alternate
    # Physics: one rotor at 3 N gives a body yaw moment k * 3 N about the CoM.
    data = mujoco.MjData(model)
    for j in range(4):
        data.ctrl[:] = 0.0
        data.ctrl[j] = 3.0
        mujoco.mj_forward(model, data)
        yaw = data.qfrc_actuator[5]  # free joint: rotational dofs in the body frame
        assert yaw == pytest.approx(gear[j, 5] * 3.0, rel=1e-9)
        assert data.qfrc_actuator[2] == pytest.approx(3.0, rel=1e-12)


def test_rotor_limits_leave_attitude_margin_at_max_mpc_thrust(model: mujoco.MjModel) -> None:
    ranges = np.array([model.actuator(f"thrust{j}").ctrlrange for j in range(4)])
    np.testing.assert_array_equal(ranges, [[0.0, 8.0]] * 4)
    assert np.all(model.actuator_ctrllimited == 1)
    # At the MPC's 20 N each rotor gives 5 N, leaving 3 N for roll/pitch: 2 * 0.2 m * 3 N.
    assert 4 * ranges[0, 1] >= 1.5 * 20.0


def test_collision_geoms_enclose_visual_geoms(model: mujoco.MjModel) -> None:
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    collision = [g for g in range(model.ngeom) if model.geom_contype[g]]
    visual = [g for g in range(model.ngeom) if not model.geom_contype[g]]
    assert np.all(model.geom_group[collision] == 3) and np.all(model.geom_group[visual] == 2)
    assert np.all(model.geom_conaffinity[visual] == 0)
    boxes = [_body_aabb(model, data, g) for g in collision]
    for g in visual:
        lo, hi = _body_aabb(model, data, g)
        assert any(np.all(lo >= b[0] - 1e-12) and np.all(hi <= b[1] + 1e-12) for b in boxes), (
            model.geom(g).name
        )
    # Propeller discs: radius 0.1 m centred on each rotor site.
    for j in range(4):
        prop = model.geom(f"prop{j}_collision")
        assert prop.size[0] == pytest.approx(0.1)
        np.testing.assert_allclose(prop.pos, model.site(f"rotor{j}").pos)


def test_imu_sensors_at_hover(model: mujoco.MjModel) -> None:
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("hover").id)
    data.qvel[3:6] = [0.3, -0.2, 0.1]
    mujoco.mj_forward(model, data)
    assert model.sensor("gyro").type == mujoco.mjtSensor.mjSENS_GYRO
    assert model.sensor("accelerometer").type == mujoco.mjtSensor.mjSENS_ACCELEROMETER
    assert model.sensor("orientation").type == mujoco.mjtSensor.mjSENS_FRAMEQUAT
    np.testing.assert_allclose(data.sensor("gyro").data, [0.3, -0.2, 0.1], atol=1e-12)
    np.testing.assert_allclose(data.sensor("orientation").data, [1, 0, 0, 0], atol=1e-12)
    # Hover thrust balances gravity: specific force at the CoM is +g along body z.
    data.qvel[:] = 0.0
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.sensor("accelerometer").data, [0, 0, 9.81], atol=1e-9)


def test_hover_keyframe_balances_gravity(model: mujoco.MjModel) -> None:
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("hover").id)
    assert data.ctrl.sum() == pytest.approx(MASS * 9.81, rel=1e-12)
    z0 = data.qpos[2]
    while data.time < 1.0:
        mujoco.mj_step(model, data)
    assert abs(data.qpos[2] - z0) < 1e-9


def test_landing_height_is_the_lowest_collision_point() -> None:
    # The landing legs' capsules end at z = -0.1 m in the body frame, radius 8 mm.
    assert pytest.approx(0.108, abs=1e-12) == LANDING_HEIGHT
