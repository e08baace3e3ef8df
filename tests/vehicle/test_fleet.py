"""The fleet inner loop (one call for all vehicles) equals the one-vehicle reference bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from mjformation.vehicle import InnerLoop, Mixer, axis_angle_to_dcm
from mjformation.world import World, build_world
from tests.vehicle import scalar_reference as ref

N = 5


def _random_state(world: World, rng: np.random.Generator, wild: bool) -> None:
    """Random attitudes (unnormalized quaternions) and body rates; ``wild``: far from hover."""
    for h in world.vehicles:
        q = rng.normal(size=4) if wild else np.array([1.0, 0, 0, 0]) + 0.003 * rng.normal(size=4)
        world.data.qpos[h.qpos_adr + 3 : h.qpos_adr + 7] = q * rng.uniform(0.5, 1.5)
        world.data.qvel[h.qvel_adr + 3 : h.qvel_adr + 6] = rng.normal(size=3) * (
            3.0 if wild else 0.01
        )


@pytest.mark.parametrize("first_deg", [None, 40.0])
def test_fleet_equals_one_vehicle_at_a_time_to_the_last_bit(first_deg: float | None) -> None:
    """Also with roll/pitch before thrust beyond 40 deg of tilt (``first_deg``), where the
    wild attitudes take both orders of the mixer."""
    world = build_world([(1.5 * i, 0.0, 1.0) for i in range(N)])
    loop = InnerLoop(world, roll_pitch_first_deg=first_deg)
    firsts = 0
    ctrl, mixer = loop.controller, loop.mixer
    inverse = np.linalg.inv(mixer.allocation)
    rng = np.random.default_rng(7)
    saturated = unsaturated = 0
    for trial in range(400):
        wild = trial % 2 == 1
        _random_state(world, rng, wild)
        thrust = rng.uniform(-2.0, 40.0, N) if wild else rng.uniform(5.0, 15.0, N)
        axes = rng.normal(size=(N, 3))
        angles = rng.uniform(0.0, 1.2 if wild else 0.002, N)
        r_des = np.stack(
            [axis_angle_to_dcm(a / np.linalg.norm(a), t) for a, t in zip(axes, angles, strict=True)]
        )
        fleet = loop.apply(thrust, r_des)
        np.testing.assert_array_equal(world.data.ctrl[loop._ctrl_idx], fleet)
        for i, h in enumerate(world.vehicles):
            rot = ref.rotation(world, i)
            np.testing.assert_array_equal(loop.rotations()[i], rot)
            omega = world.data.qvel[h.qvel_adr + 3 : h.qvel_adr + 6]
            tau = ref.torque(ctrl.kr[i], ctrl.kw[i], ctrl.inertia[i], rot, omega, r_des[i])
            lo, hi = float(mixer.thrust_min[i]), float(mixer.thrust_max[i])
            first = first_deg is not None and rot[2, 2] < np.cos(np.radians(first_deg))
            firsts += int(first)
            expected = ref.thrusts(inverse[i], lo, hi, float(thrust[i]), tau, first)
            np.testing.assert_array_equal(fleet[i], expected)
            exact = inverse[i] @ np.array([thrust[i], *tau])
            inside = np.all(exact >= lo) and np.all(exact <= hi)
            unsaturated += int(inside)
            saturated += int(not inside)
    assert saturated > 200 and unsaturated > 200  # both branches of the mixer exercised
    assert firsts > 200 if first_deg is not None else firsts == 0


def test_stacked_mixers_keep_each_vehicles_limits() -> None:
    world = build_world([(0.0, 0.0, 1.0), (2.0, 0.0, 1.0)])
    one = Mixer.from_world(world, 0)
    weak = Mixer(allocation=one.allocation, thrust_min=np.array([1.0]), thrust_max=[5.0])
    fleet = Mixer.stack([one, weak])
    torque = np.array([[0.1, 1.2, 0.02], [0.1, 1.2, 0.02]])
    both = fleet.thrusts(np.array([12.0, 12.0]), torque)
    np.testing.assert_array_equal(both[0], one.thrusts(np.array([12.0]), torque[:1])[0])
    np.testing.assert_array_equal(both[1], weak.thrusts(np.array([12.0]), torque[1:])[0])
    assert both[1].min() >= 1.0 and both[1].max() <= 5.0
    assert both[0].max() > 5.0  # the first vehicle is not held to the second one's limits


def test_bad_mixers_and_non_finite_commands_are_rejected() -> None:
    world = build_world([(0.0, 0.0, 1.0)])
    one = Mixer.from_world(world, 0)
    with pytest.raises(ValueError, match=r"allocation must be finite of shape \(n, 4, 4\)"):
        Mixer(allocation=one.allocation[0], thrust_min=0.0, thrust_max=8.0)
    with pytest.raises(ValueError, match="thrust_max"):
        Mixer(allocation=one.allocation, thrust_min=[8.0], thrust_max=[8.0])
    loop = InnerLoop(world)
    with pytest.raises(ValueError, match="not finite"):
        loop.apply(np.array([np.nan]), np.eye(3)[None])
    with pytest.raises(ValueError, match=r"thrust must be of shape \(1,\) and r_des \(1, 3, 3\)"):
        loop.apply(np.array([5.0, 5.0]), np.eye(3)[None])
    # Read-only commands (a broadcast attitude) are fine.
    loop.apply(np.array([5.0]), np.broadcast_to(np.eye(3), (1, 3, 3)))


def test_fleet_rotations_equal_the_worlds_to_the_last_bit() -> None:
    """``InnerLoop.rotations`` and ``World.rotation`` normalize the quaternion the same way
    (squares summed in order w, x, y, z, not BLAS's CPU-dependent dot): the same bits."""
    world = build_world([(1.5 * i, 0.0, 1.0) for i in range(N)])
    loop = InnerLoop(world)
    rng = np.random.default_rng(11)
    for trial in range(200):
        _random_state(world, rng, wild=trial % 2 == 1)
        rotations = loop.rotations()
        for i in range(N):
            np.testing.assert_array_equal(rotations[i], world.rotation(i))
