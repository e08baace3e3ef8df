"""World composition: naming, warnings, obstacles, timing, state accessors, against MuJoCo."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from mjformation.divergence import LOST_MARGIN
from mjformation.obstacles import Box
from mjformation.vehicle import InnerLoop
from mjformation.world import (
    LANDING_HEIGHT,
    TimingError,
    build_world,
    depth_below_com,
    steps_per_period,
)

# Element types with a name in the compiled model, and their count fields.
NAMED_TYPES = {
    mujoco.mjtObj.mjOBJ_BODY: "nbody",
    mujoco.mjtObj.mjOBJ_JOINT: "njnt",
    mujoco.mjtObj.mjOBJ_GEOM: "ngeom",
    mujoco.mjtObj.mjOBJ_SITE: "nsite",
    mujoco.mjtObj.mjOBJ_CAMERA: "ncam",
    mujoco.mjtObj.mjOBJ_LIGHT: "nlight",
    mujoco.mjtObj.mjOBJ_FLEX: "nflex",
    mujoco.mjtObj.mjOBJ_MESH: "nmesh",
    mujoco.mjtObj.mjOBJ_SKIN: "nskin",
    mujoco.mjtObj.mjOBJ_HFIELD: "nhfield",
    mujoco.mjtObj.mjOBJ_TEXTURE: "ntex",
    mujoco.mjtObj.mjOBJ_MATERIAL: "nmat",
    mujoco.mjtObj.mjOBJ_PAIR: "npair",
    mujoco.mjtObj.mjOBJ_EXCLUDE: "nexclude",
    mujoco.mjtObj.mjOBJ_EQUALITY: "neq",
    mujoco.mjtObj.mjOBJ_TENDON: "ntendon",
    mujoco.mjtObj.mjOBJ_ACTUATOR: "nu",
    mujoco.mjtObj.mjOBJ_SENSOR: "nsensor",
    mujoco.mjtObj.mjOBJ_NUMERIC: "nnumeric",
    mujoco.mjtObj.mjOBJ_TEXT: "ntext",
    mujoco.mjtObj.mjOBJ_TUPLE: "ntuple",
    mujoco.mjtObj.mjOBJ_KEY: "nkey",
    mujoco.mjtObj.mjOBJ_PLUGIN: "nplugin",
}
# Not separately named: aliases (xbody = body, dof = joint), editing-only and sentinel types.
UNNAMED_TYPES = {"mjOBJ_UNKNOWN", "mjOBJ_XBODY", "mjOBJ_DOF", "mjNOBJECT", "mjOBJ_FRAME"}
UNNAMED_TYPES |= {"mjOBJ_DEFAULT", "mjOBJ_MODEL"}

PAPER_BOX = Box("obstacle", np.array([1.4, 1.4, 1.4]), np.array([1.9, 2.5, 2.9]))


def _grid(n: int, z: float = 1.0) -> list[tuple[float, float, float]]:
    return [(1.2 * (i % 3) - 1.2, 1.2 * (i // 3) - 1.2, z) for i in range(n)]


def test_every_object_type_is_checked() -> None:
    names = set(mujoco.mjtObj.__members__)
    assert names == {t.name for t in NAMED_TYPES} | UNNAMED_TYPES


@pytest.mark.parametrize("n", [1, 3, 8])
def test_scene_compiles_named_and_warning_free(n: int) -> None:
    world = build_world(_grid(n))
    model, data = world.model, world.data
    assert world.n_vehicles == n and model.nu == 4 * n
    for obj, count in NAMED_TYPES.items():
        for k in range(getattr(model, count)):
            assert mujoco.mj_id2name(model, obj, k), f"unnamed {obj.name} id {k}"
    rng = np.random.default_rng(n)
    low, high = world.rotor_limits(0)
    while data.time < 2.0:
        for i in range(n):
            world.set_rotor_thrusts(i, rng.uniform(low, high, 4))
        mujoco.mj_step(model, data)
    assert all(int(w.number) == 0 for w in data.warning), [w.number for w in data.warning]
    assert np.all(np.isfinite(data.qpos))


def test_vehicles_read_from_the_compiled_model() -> None:
    world = build_world(_grid(3))
    for i in range(3):
        assert abs(world.mass(i) - 1.0) < 1e-9
        np.testing.assert_allclose(
            np.diag(world.inertia(i)), [1.71e-2, 1.71e-2, 2.86e-2], rtol=1e-9
        )
        np.testing.assert_array_equal(world.position(i), _grid(3)[i])
        assert world.vehicles[i].prefix == f"quad{i}/"
        names = {world.model.geom(g).name for g in world.vehicle_geom_ids(i)}
        assert f"quad{i}/prop0_collision" in names and len(names) == 11
        assert all(name.endswith("_collision") for name in names)


def test_state_accessors_agree_with_the_imu() -> None:
    world = build_world([(0.3, -0.2, 2.0)])
    world.data.qvel[:] = [0.1, 0.2, -0.3, 0.4, -0.5, 0.6]
    for _ in range(50):
        mujoco.mj_step(world.model, world.data)
    mujoco.mj_forward(world.model, world.data)
    adr = world.vehicles[0].sensor_adr
    data = world.data
    np.testing.assert_allclose(world.angular_velocity(0), data.sensordata[adr["gyro"] :][:3])
    quat = data.sensordata[adr["orientation"] :][:4]
    np.testing.assert_allclose(world.quaternion(0), quat / np.linalg.norm(quat), atol=1e-12)
    np.testing.assert_allclose(
        world.rotation(0), data.xmat[world.vehicles[0].body_id].reshape(3, 3), atol=1e-12
    )
    np.testing.assert_allclose(world.position(0), data.xipos[world.vehicles[0].body_id], atol=1e-12)
    np.testing.assert_allclose(world.velocity(0), data.qvel[:3])


def test_default_obstacle_is_the_papers_box() -> None:
    world = build_world(_grid(1))
    assert [b.name for b in world.obstacles] == ["obstacle"]
    box = world.obstacles[0]
    np.testing.assert_allclose(box.lower, PAPER_BOX.lower, atol=1e-12)
    np.testing.assert_allclose(box.upper, PAPER_BOX.upper, atol=1e-12)
    g = world.obstacle_geom_ids[0]
    np.testing.assert_allclose(world.model.geom_size[g], box.half_size, atol=1e-12)
    np.testing.assert_allclose(world.data.geom_xpos[g], box.center, atol=1e-12)


def test_replacement_static_and_moving_obstacles() -> None:
    still = Box("wall", np.array([-1.0, 2.0, 0.0]), np.array([1.0, 2.2, 3.0]))
    moving = Box(
        "cart", np.array([2.0, -1.0, 0.5]), np.array([2.5, -0.5, 1.5]), np.array([-0.5, 0.2, 0.0])
    )
    world = build_world(_grid(2), obstacles=[still, moving])
    model, data = world.model, world.data
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "obstacle") == -1
    assert [model.geom(g).name for g in world.obstacle_geom_ids] == ["wall", "cart"]
    assert model.geom_bodyid[world.obstacle_geom_ids[0]] == 0  # static: a world geom
    assert model.nmocap == 1
    while data.time < 1.0 - 1e-12:
        world.move_obstacles()
        mujoco.mj_step(model, data)
    world.move_obstacles()
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(
        data.geom_xpos[world.obstacle_geom_ids[1]], moving.at(1.0)[0] + moving.half_size, atol=1e-9
    )
    world.reset()
    np.testing.assert_allclose(data.geom_xpos[world.obstacle_geom_ids[1]], moving.center)
    assert data.time == 0.0


@pytest.mark.parametrize(
    ("step", "expected"), [(0.002, 10), (0.02, 1), (0.02 / 3, 3), (0.0025, 8), (0.001, 20)]
)
def test_physics_steps_that_divide_the_period(step: float, expected: int) -> None:
    assert steps_per_period(step, 0.02) == expected


@pytest.mark.parametrize("step", [0.003, 0.03, 0.0021, 0.0, -0.002, float("nan")])
def test_timing_error_when_the_step_does_not_divide(step: float) -> None:
    with pytest.raises(TimingError, match="physics_step"):
        build_world(_grid(1), physics_step=step)


def test_integrator_choice_and_check() -> None:
    assert build_world(_grid(1)).model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    euler = build_world(_grid(1), integrator="Euler").model.opt.integrator
    assert euler == mujoco.mjtIntegrator.mjINT_EULER
    with pytest.raises(ValueError, match="integrator"):
        build_world(_grid(1), integrator="rk4")


def test_depth_below_the_com_at_a_tilt_is_the_landing_legs_reach() -> None:
    """Upright the legs' bottoms are the landing height (0.1 m below the CoM plus the 8 mm
    capsule radius); tilted about the axis across a leg's diagonal the foot at 0.09 sqrt 2 m
    out swings down by that times sin(tilt)."""
    assert depth_below_com(0.0) == pytest.approx(LANDING_HEIGHT, abs=1e-12)
    assert pytest.approx(0.108, abs=1e-9) == LANDING_HEIGHT
    for tilt in (10.0, 30.0, 32.0):
        rad = math.radians(tilt)
        foot = 0.1 * math.cos(rad) + 0.09 * math.sqrt(2.0) * math.sin(rad) + 0.008
        assert depth_below_com(tilt) == pytest.approx(foot, abs=1e-9), tilt


def test_vehicles_rest_at_the_landing_height() -> None:
    world = build_world([(0.5, 0.5, LANDING_HEIGHT), (-0.5, -0.5, LANDING_HEIGHT)])
    for i in range(2):
        world.set_rotor_thrusts(i, np.zeros(4))
    while world.data.time < 1.0:
        mujoco.mj_step(world.model, world.data)
    for i in range(2):
        assert abs(world.position(i)[2] - LANDING_HEIGHT) < 2e-3  # soft-contact penetration
        assert np.linalg.norm(world.velocity(i)) < 1e-3


def test_apply_force_accelerates_the_com() -> None:
    world = build_world([(0.0, 0.0, 2.0)])
    loop = InnerLoop(world)
    world.apply_force(0, [0.5, -0.25, 0.0])
    while world.data.time < 1.0 - 1e-12:
        loop.apply(loop.hover_thrust, np.eye(3)[None])
        mujoco.mj_step(world.model, world.data)
    # a = F / m for 1 s from rest, upright under the attitude loop.
    np.testing.assert_allclose(world.velocity(0), [0.5, -0.25, 0.0], atol=1e-9)
    np.testing.assert_allclose(world.position(0), [0.25, -0.125, 2.0], atol=1e-9)


def test_rotor_commands_are_checked() -> None:
    world = build_world(_grid(1))
    with pytest.raises(ValueError, match="thrusts"):
        world.set_rotor_thrusts(0, [1.0, 1.0, np.nan, 1.0])
    with pytest.raises(ValueError, match="force_world"):
        world.apply_force(0, [1.0, 0.0])


def test_follow_camera_tracks_the_formation() -> None:
    world = build_world([(0.5, 0.5, 1.0), (-0.5, -0.5, 1.0), (1.5, 1.5, 1.0)])
    model, data = world.model, world.data
    cam = model.camera("follow").id
    offset = data.cam_xpos[cam] - data.subtree_com[0]
    data.qpos[world.vehicles[0].qpos_adr + 2] += 4.0
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.cam_xpos[cam] - data.subtree_com[0], offset, atol=1e-12)
    # Looking at the formation CoM: it lies on the camera's -z axis.
    view = -data.cam_xmat[cam].reshape(3, 3)[:, 2]
    to_com = data.subtree_com[0] - data.cam_xpos[cam]
    assert np.degrees(np.arccos(view @ to_com / np.linalg.norm(to_com))) < 5.0
    assert model.cam_mode[model.camera("wide").id] == mujoco.mjtCamLight.mjCAMLIGHT_FIXED


# --------------------------------------------------------------------------- issue 11

ARENA = (np.array([-4.0, -4.0, 0.15]), np.array([4.0, 4.0, 12.0]))


def test_huge_force_is_reported_not_silently_reset() -> None:
    """1e12 N on a 1 kg vehicle for one 2 ms step: MuJoCo's bad-acceleration check fires.
    With the auto-reset off (set on every World) the state is kept, far from the start, and
    divergence() names the warning; MuJoCo's default would have put the vehicle back."""
    world = build_world([(0.0, 0.0, 1.0)])
    assert world.model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_AUTORESET
    assert world.divergence(*ARENA) is None
    world.apply_force(0, (1e12, 0.0, 0.0))
    mujoco.mj_step(world.model, world.data)
    cause = world.divergence(*ARENA)
    assert cause is not None and cause.startswith("MuJoCo mjWARN_BADQACC")
    assert world.position(0)[0] > 1e5  # measured 2e6 m: not reset to x = 0
    world.reset()  # clears MuJoCo's warning counters
    assert world.divergence(*ARENA) is None


def test_non_finite_and_lost_states_are_divergence() -> None:
    """A nan velocity, and a vehicle more than LOST_MARGIN outside the arena, are named; a
    vehicle 50 m outside is not lost (leaving the arena is the summary's concern)."""
    world = build_world([(0.0, 0.0, 1.0), (1.0, 0.0, 1.0)])
    world.data.qvel[world.vehicles[1].qvel_adr + 4] = np.nan
    assert world.divergence() == f"non-finite qvel at index {world.vehicles[1].qvel_adr + 4}"
    world.reset()
    adr = world.vehicles[1].qpos_adr
    world.data.qpos[adr] = 4.0 + 50.0
    assert world.divergence(*ARENA) is None
    world.data.qpos[adr] = 4.0 + LOST_MARGIN + 1.0
    assert world.divergence() is None  # no arena given: not checked
    cause = world.divergence(*ARENA)
    assert cause is not None and cause.startswith("vehicle 1 lost 101.0 m outside the arena")
    # Every axis, either side, and the farthest vehicle named: vehicle 0 below the floor.
    world.reset()
    world.data.qpos[world.vehicles[0].qpos_adr + 2] = 0.15 - LOST_MARGIN - 7.0
    world.data.qpos[adr + 1] = 4.0 + LOST_MARGIN + 2.0
    cause = world.divergence(*ARENA)
    assert cause is not None and cause.startswith("vehicle 0 lost 107.0 m outside the arena")
    low, high = (np.broadcast_to(c, (3,)) for c in ARENA)  # read-only corners are fine
    assert world.divergence(low, high) is not None
    with pytest.raises(ValueError, match=r"arena_low and arena_high must be \(3,\) corners"):
        world.divergence(ARENA[0][:2], ARENA[1][:2])
