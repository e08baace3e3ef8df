"""The work round each physics step (StepBlock): the same numbers as the loop's parts one by
one, bit for bit, and nothing recorded past a sign of divergence."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from mjformation.clearance import ClearanceMeter
from mjformation.stepblock import StepBlock
from mjformation.vehicle import InnerLoop, axis_angle_to_dcm
from mjformation.world import World, build_world

ARENA = (np.array([-10.0, -10.0, 0.0]), np.array([10.0, 10.0, 10.0]))


def _rig() -> tuple[World, InnerLoop, ClearanceMeter, StepBlock]:
    world = build_world([(0.0, 0.0, 1.0), (1.5, 0.2, 1.2), (-1.0, 1.0, 0.8)])
    loop = InnerLoop(world)
    meter = ClearanceMeter(world)
    return world, loop, meter, StepBlock(world, world.steps_per_period, loop, meter, ARENA)


def _commands(loop: InnerLoop, tilt_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Hover thrust scaled a little per vehicle and a tilt about a different axis each."""
    n = loop.mass.size
    thrust = loop.hover_thrust * (1.0 + 0.05 * np.arange(n))
    axes = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.6, 0.8, 0.0]])[:n]
    r_des = np.stack([axis_angle_to_dcm(a, math.radians(tilt_deg)) for a in axes])
    return thrust, r_des


@pytest.mark.parametrize("tilt_deg", [5.0, 80.0])  # 80 deg saturates the rotors
def test_start_is_the_inner_loop_and_the_start_state(tilt_deg: float) -> None:
    world, loop, _, block = _rig()
    data = world.data
    for _ in range(7):  # off the initial rest, so every entry is its own number
        loop.apply(*_commands(loop, 20.0))
        mujoco.mj_step(world.model, data)
    thrust, r_des = _commands(loop, tilt_deg)
    expected = loop.apply(thrust, r_des)
    data.ctrl[:] = 0.0
    push = np.array([[0.5, -0.25, 1.0], [0.0, 0.0, 0.0], [-2.0, 1.0, 0.125]])
    data.xfrc_applied[:] = 7.0
    block.command(thrust, r_des)
    block.start(3, push)
    for i, h in enumerate(world.vehicles):
        np.testing.assert_array_equal(data.ctrl[list(h.actuator_ids)], expected[i])
        np.testing.assert_array_equal(data.xfrc_applied[h.body_id], [*push[i], 0.0, 0.0, 0.0])
        np.testing.assert_array_equal(block.pose[3, i], data.qpos[h.qpos_adr : h.qpos_adr + 7])
        np.testing.assert_array_equal(block.velocity[3, i], data.qvel[h.qvel_adr : h.qvel_adr + 3])
    np.testing.assert_array_equal(block.push[3], push)
    assert block.started == 4
    saturated = ~(loop.mixer.thrust_min[:, None] < expected).all(axis=1) | ~(
        expected < loop.mixer.thrust_max[:, None]
    ).all(axis=1)
    assert saturated.any() == (tilt_deg > 45.0)  # both paths are exercised


def test_start_without_the_inner_loop_leaves_ctrl() -> None:
    world, _, _, block = _rig()
    world.data.ctrl[:] = 0.375
    block.start(0, np.ones((3, 3)), inner_loop=False)
    np.testing.assert_array_equal(world.data.ctrl, 0.375)
    np.testing.assert_array_equal(block.push[0], 1.0)


def test_end_records_the_step() -> None:
    world, loop, meter, block = _rig()
    data = world.data
    block.command(*_commands(loop, 10.0))
    for s in range(4):
        block.start(s, np.zeros((3, 3)))
        mujoco.mj_step(world.model, data)
        assert block.end(s)
    assert block.ended == 4
    rows = meter.pose_rows()
    np.testing.assert_array_equal(rows[4][3], data.geom_xpos)
    np.testing.assert_array_equal(rows[5][3], data.geom_xmat)
    for i, h in enumerate(world.vehicles):
        np.testing.assert_array_equal(
            block.rotor_force[3, i], data.actuator_force[list(h.actuator_ids)]
        )
        np.testing.assert_array_equal(block.body_frame[3, i], data.xmat[h.body_id])
        np.testing.assert_array_equal(rows[6][3, i], data.xpos[h.body_id])
    # The meter measures what was recorded: the last recorded step is the live configuration.
    live = meter.measure()
    recorded = meter.measure_recorded(4)[3]
    np.testing.assert_array_equal(recorded, np.concatenate([live.obstacle, live.vehicles]))


@pytest.mark.parametrize("sign", ["qvel", "lost", "warning"])
def test_end_records_nothing_past_a_sign_of_divergence(sign: str) -> None:
    world, loop, meter, block = _rig()
    data = world.data
    block.command(*_commands(loop, 10.0))
    block.start(0, np.zeros((3, 3)))
    mujoco.mj_step(world.model, data)
    assert block.end(0)
    block.start(1, np.zeros((3, 3)))
    mujoco.mj_step(world.model, data)
    before = block.rotor_force[1].copy(), meter.pose_rows()[4][1].copy()
    if sign == "qvel":
        data.qvel[4] = math.nan
    elif sign == "lost":
        data.qpos[world.vehicles[2].qpos_adr + 1] = ARENA[1][1] + 100.5
    else:
        data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number += 1
    assert world.divergence(*ARENA) is not None
    assert not block.end(1)
    assert block.ended == 1
    np.testing.assert_array_equal(block.rotor_force[1], before[0])
    np.testing.assert_array_equal(meter.pose_rows()[4][1], before[1])


def test_misfit_arguments_are_refused_before_the_kernels() -> None:
    world, loop, meter, block = _rig()
    with pytest.raises(RuntimeError, match=r"StepBlock.start: give the commands first"):
        block.start(0, np.zeros((3, 3)))
    block.command(*_commands(loop, 10.0))
    for s in (-1, world.steps_per_period):
        with pytest.raises(ValueError, match="StepBlock: step s must be in"):
            block.start(s, np.zeros((3, 3)))
        with pytest.raises(ValueError, match="StepBlock: step s must be in"):
            block.end(s)
    for push in (np.zeros((1, 3)), np.zeros((3, 2)), np.zeros(9)):
        with pytest.raises(ValueError, match=r"StepBlock.start: push must be \(3, 3\)"):
            block.start(0, push)
    with pytest.raises(ValueError, match="StepBlock: lost_box must be two"):
        StepBlock(world, world.steps_per_period, loop, meter, (np.zeros(2), np.ones(3)))
    assert block.started == 0


def test_a_non_finite_thrust_writes_nothing_and_names_the_cause() -> None:
    world, loop, _, block = _rig()
    data = world.data
    thrust, r_des = _commands(loop, 10.0)
    thrust[1] = np.nan
    block.command(thrust, r_des)
    data.ctrl[:], data.xfrc_applied[:] = 0.25, 7.0
    block.push[0] = -1.0
    with pytest.raises(ValueError, match=r"(?s)rotor thrusts .* are not finite"):
        block.start(0, np.ones((3, 3)))
    np.testing.assert_array_equal(data.ctrl, 0.25)
    np.testing.assert_array_equal(data.xfrc_applied, 7.0)
    np.testing.assert_array_equal(block.push[0], -1.0)
    assert block.started == 0


def test_the_meter_refuses_a_step_outside_the_period() -> None:
    world, _, meter, _ = _rig()
    for s in (-1, world.steps_per_period, world.steps_per_period + 1):
        with pytest.raises(ValueError, match=r"record: s must be in 0\.\.9"):
            meter.record(s)
    meter.record(world.steps_per_period - 1)
    assert meter.measure().vehicles.shape == (3,)
