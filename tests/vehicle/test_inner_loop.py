"""Closed-loop inner loop in MuJoCo: hover, attitude steps, thrust-vector tracking, 20 ms RK4."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from mjformation.vehicle import InnerLoop, axis_angle_to_dcm, thrust_and_attitude
from mjformation.world import QUADROTOR_XML, World, build_world


def _run(world: World, loop: InnerLoop, thrust: float, r_des: np.ndarray, duration: float):
    """Step ``duration`` s; per step: time (s), body z axis (world), rotation vector, thrust sum."""
    times, z_axes, rotvecs, thrusts = [], [], [], []
    steps = round(duration / world.physics_step)
    for _ in range(steps):
        loop.apply(np.array([thrust]), r_des[None])
        mujoco.mj_step(world.model, world.data)
        rotvec = np.empty(3)
        mujoco.mju_quat2Vel(rotvec, world.quaternion(0), 1.0)
        times.append(world.data.time)
        z_axes.append(world.rotation(0)[:, 2])
        rotvecs.append(rotvec)
        thrusts.append(world.data.actuator_force[world.vehicles[0].actuator_ids].sum())
    return np.array(times), np.array(z_axes), np.array(rotvecs), np.array(thrusts)


def _tilt_deg(z_axes: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(z_axes[:, 2], -1.0, 1.0)))


def test_loop_reads_the_model() -> None:
    world = build_world([(0.0, 0.0, 1.0)])
    loop = InnerLoop(world)
    assert loop.mass[0] == world.mass(0)
    np.testing.assert_array_equal(loop.controller.inertia[0], world.inertia(0))
    assert loop.hover_thrust[0] == pytest.approx(9.81, rel=1e-12)


def test_hover_from_keyframe_holds_altitude_and_level() -> None:
    key = mujoco.MjModel.from_xml_path(str(QUADROTOR_XML)).key("hover")
    world = build_world([key.qpos[:3]])
    np.testing.assert_array_equal(world.data.ctrl, key.ctrl)
    loop = InnerLoop(world)
    z0 = world.position(0)[2]
    _, z_axes, _, _ = _run(world, loop, float(loop.hover_thrust[0]), np.eye(3), 5.0)
    assert world.data.time == pytest.approx(5.0)
    assert abs(world.position(0)[2] - z0) < 1e-3
    assert np.max(_tilt_deg(z_axes)) < 0.1


@pytest.mark.parametrize("axis", [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
def test_attitude_step_of_20_deg(axis: list[float]) -> None:
    world = build_world([(0.0, 0.0, 3.0)])
    loop = InnerLoop(world)
    target = math.radians(20.0)
    times, _, rotvecs, _ = _run(
        world, loop, float(loop.hover_thrust[0]), axis_angle_to_dcm(axis, target), 1.0
    )
    angle = rotvecs @ np.asarray(axis)
    outside = np.abs(angle - target) > 0.02 * target
    settling = times[np.nonzero(outside)[0][-1] + 1]
    assert settling < 0.3
    assert (angle.max() - target) / target < 0.10
    assert np.degrees(np.max(np.abs(rotvecs[:, 2]))) < 1.0  # yaw excursion


@pytest.mark.parametrize(
    ("thrust", "tilt_deg", "azimuth_deg"),
    [
        (9.81, 30.0, 0.0),
        (20.0, 30.0, 135.0),
        (12.0, 15.0, -60.0),
        (5.0, 25.0, 45.0),
        (2.0, 10.0, 200.0),
    ],
)
def test_thrust_vector_in_the_cone_is_tracked(
    thrust: float, tilt_deg: float, azimuth_deg: float
) -> None:
    tilt, azimuth = math.radians(tilt_deg), math.radians(azimuth_deg)
    direction = np.array(
        [math.sin(tilt) * math.cos(azimuth), math.sin(tilt) * math.sin(azimuth), math.cos(tilt)]
    )
    world = build_world([(0.0, 0.0, 5.0)])
    loop = InnerLoop(world)
    u = thrust * direction / loop.mass[0] - [0.0, 0.0, world.gravity]
    f_cmd, r_des = thrust_and_attitude(u, float(loop.mass[0]), world.gravity)
    assert f_cmd == pytest.approx(thrust, rel=1e-12)
    times, z_axes, _, thrusts = _run(world, loop, f_cmd, r_des, 1.0)
    settled = times >= 0.5
    error = np.degrees(np.arccos(np.clip(z_axes[settled] @ direction, -1.0, 1.0)))
    assert np.max(error) < 1.0
    assert np.max(np.abs(thrusts[settled] - f_cmd)) / f_cmd < 0.01


def test_papers_rk4_at_20_ms_is_stable() -> None:
    world = build_world([(0.0, 0.0, 2.0)], physics_step=0.02)
    assert world.steps_per_period == 1
    assert world.model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    world.data.qvel[3:6] = [1.0, -0.8, 0.5]  # rad/s kick, body frame
    loop = InnerLoop(world)
    _, z_axes, _, _ = _run(world, loop, float(loop.hover_thrust[0]), np.eye(3), 5.0)
    assert np.all(np.isfinite(z_axes))
    assert np.max(_tilt_deg(z_axes)) < 10.0
    assert _tilt_deg(z_axes)[-1] < 0.01
    assert np.linalg.norm(world.angular_velocity(0)) < 1e-4
    assert abs(world.position(0)[2] - 2.0) < 0.05


def test_small_step_shows_the_linear_design() -> None:
    # 2 deg: no rotor saturation, so the loop is omega_n = 30 rad/s, zeta = 0.9.
    world = build_world([(0.0, 0.0, 3.0)])
    loop = InnerLoop(world)
    target = math.radians(2.0)
    times, _, rotvecs, _ = _run(
        world, loop, float(loop.hover_thrust[0]), axis_angle_to_dcm([1.0, 0.0, 0.0], target), 0.5
    )
    angle = rotvecs[:, 0]
    outside = np.abs(angle - target) > 0.02 * target
    assert times[np.nonzero(outside)[0][-1] + 1] < 0.2  # linear model: 0.16 s
    assert (angle.max() - target) / target < 0.002  # zeta = 0.9: 0.15 % overshoot
