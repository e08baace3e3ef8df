"""The closed loop against physics, through the low-level overrides (no MPC needed)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from mjformation import plots
from mjformation.config import Scenario, StepForce, load_scenario
from mjformation.formation import StructureShift
from mjformation.mpc import CommitOutcome, NeighbourPlan
from mjformation.overrides import (
    AttitudeCommands,
    FormationShift,
    OverrideError,
    Overrides,
    PositionTargets,
    RotorThrusts,
)
from mjformation.scenario.settings import RotorFault, SensorSettings
from mjformation.sim import Simulation
from mjformation.world import LANDING_HEIGHT

AIRBORNE = ((0.5, 0.5, 4.0), (-0.5, -0.5, 4.0), (1.5, 1.5, 4.5))
"""Initial CoM positions (m, world z) away from the floor, the box and each other."""


def _airborne(disturbances: tuple[StepForce, ...] = ()) -> Scenario:
    base = load_scenario("paper")
    vehicles = dataclasses.replace(base.vehicles, initial_positions=AIRBORNE, z_datum="world")
    return base.replace(vehicles=vehicles, disturbances=disturbances)


@pytest.fixture(scope="module")
def sim() -> Simulation:
    return Simulation(_airborne((StepForce(vehicles=(1,), force=(0.0, 0.5, 0.0), start=0.2),)))


def _hover_rotors(sim: Simulation) -> np.ndarray:
    return np.array([[sim.world.mass(i) * sim.world.gravity / 4.0] * 4 for i in range(sim.n)])


def test_rotor_hover_holds_and_a_step_force_accelerates_by_f_over_m(sim: Simulation) -> None:
    sim.reset()
    start = sim.world.data.qpos[sim._pos_idx].copy()
    hover = Overrides(RotorThrusts(_hover_rotors(sim)))
    for _ in range(50):  # 1 s
        report = sim.step(hover)
    assert report.t_end == pytest.approx(1.0)
    moved = sim.log.position[-1] - start
    # Vehicles 0 and 2 hover exactly; vehicle 1 is pushed by 0.5 N along +y from t = 0.2 s:
    # y = F / (2 m) (t - 0.2)^2 at the last recorded state, t = 1 - h.
    t_last = float(sim.log.time[-1])
    expected = 0.5 / (2.0 * sim.world.mass(1)) * (t_last - 0.2) ** 2
    assert np.abs(moved[[0, 2]]).max() < 1e-9
    assert moved[1, 1] == pytest.approx(expected, rel=1e-3)
    assert np.abs(moved[1, [0, 2]]).max() < 1e-9
    # The log holds the applied force at every physics step.
    pushed = sim.log.disturbance[:, 1, 1]
    assert np.all(pushed[sim.log.time >= 0.2 + 1e-9] == 0.5)
    assert np.all(pushed[sim.log.time < 0.2 - 1e-9] == 0.0)
    assert sim.summary()["contacts"] == 0


def test_attitude_command_gives_the_commanded_vertical_acceleration(sim: Simulation) -> None:
    sim.reset()
    accel = 1.0  # m/s^2 upwards, upright
    commands = [(sim.world.mass(i) * (sim.world.gravity + accel), np.eye(3)) for i in range(3)]
    for _ in range(25):  # 0.5 s
        sim.step(Overrides(AttitudeCommands(commands)))
    log = sim.log
    climb = log.position[:, 0, 2] - log.position[0, 0, 2]
    np.testing.assert_allclose(climb, 0.5 * accel * log.time**2, atol=1e-6)
    np.testing.assert_allclose(log.commanded_thrust[:, 0], commands[0][0], rtol=1e-12)
    assert np.all(log.commanded_tilt_deg == 0.0)
    assert np.abs(log.tilt_deg).max() < 1e-6


def test_log_is_one_row_per_physics_step(sim: Simulation) -> None:
    sim.reset()
    for _ in range(3):
        sim.step(Overrides(RotorThrusts(_hover_rotors(sim))))
    log = sim.log
    spp = sim.world.steps_per_period
    assert log.position.shape == (3 * spp, 3, 3)
    assert log.clearance_vehicles.shape == (3 * spp, 3)
    np.testing.assert_allclose(log.time, np.arange(3 * spp) * sim.world.physics_step, atol=1e-12)
    np.testing.assert_allclose(log.control_time, [0.0, 0.02, 0.04], atol=1e-12)
    # Rotor overrides command no attitude: the commanded tilt is undefined.
    assert np.all(np.isnan(log.commanded_tilt_deg))
    # The targets are the formation's at the logged times.
    formation = sim.formation
    np.testing.assert_allclose(log.target[:, 2], formation.target(2, log.time), atol=1e-12)


def test_free_fall_lands_on_the_floor_and_the_box_when_physics_says() -> None:
    sim = Simulation(_airborne())
    off = Overrides(RotorThrusts(np.zeros((3, 4))))
    for _ in range(50):  # 1 s with the rotors off
        sim.step(off)
    log = sim.log
    g, h = sim.world.gravity, sim.world.physics_step
    t_fall = log.time[log.time < 0.5]
    drop = log.position[0, 0, 2] - log.position[: t_fall.size, 0, 2]
    np.testing.assert_allclose(drop, 0.5 * g * t_fall**2, atol=1e-9)
    # Vehicles 0 and 1 hit the floor, vehicle 2 (above the box) its top face, each once, when
    # the lowest point of the legs (LANDING_HEIGHT below the CoM) reaches the surface.
    events = {e.vehicle: e for e in sim.contact_events}
    assert len(sim.contact_events) == sim.summary()["contacts"] == 3
    assert [events[i].other for i in range(3)] == ["floor", "floor", "obstacle"]
    surface = [0.0, 0.0, float(sim.scenario.obstacles[0].upper[2])]
    for i in range(3):
        height = AIRBORNE[i][2] - LANDING_HEIGHT - surface[i]
        assert events[i].time == pytest.approx(np.sqrt(2.0 * height / g), abs=2 * h)


def test_overrides_are_checked(sim: Simulation) -> None:
    sim.reset()
    # One command per period by construction; anything else is refused by name.
    with pytest.raises(OverrideError, match="command must be one of FormationShift"):
        sim.step(Overrides(np.zeros((3, 4))))  # type: ignore[arg-type]
    with pytest.raises(OverrideError, match="position_targets"):
        sim.step(Overrides(PositionTargets(np.full((3, 3), np.nan))))
    with pytest.raises(OverrideError, match="rotor_thrusts"):
        sim.step(Overrides(RotorThrusts(np.zeros((2, 4)))))
    with pytest.raises(OverrideError, match="F must be"):
        sim.step(Overrides(AttitudeCommands([(-1.0, np.eye(3))] * 3)))
    # F = 1e300 overflowed the attitude loop: F is bounded by the rotors' 4 x 8 N.
    for force in (1e300, 32.5):
        with pytest.raises(OverrideError, match=r"\[0\] F must be at most 32 N \(the sum of"):
            sim.step(Overrides(AttitudeCommands([(force, np.eye(3))] * 3)))
    with pytest.raises(OverrideError, match="forces"):
        sim.step(Overrides(FormationShift(StructureShift()), forces=np.zeros((3, 2))))
    assert sim.k == 0  # nothing was simulated


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ("abc", "overrides must be an Overrides or None"),
        (Overrides(PositionTargets("abc")), "position_targets must be finite numbers"),
        (Overrides(FormationShift("abc")), "formation_shift.shift must be a StructureShift"),  # type: ignore[arg-type]
        (Overrides(AttitudeCommands(None)), "attitude_commands must be a sequence"),  # type: ignore[arg-type]
        (Overrides(AttitudeCommands([1, 2, 3])), r"attitude_commands\[0\] must be a pair"),  # type: ignore[list-item]
        (Overrides(AttitudeCommands([("a", np.eye(3))] * 3)), r"\[0\] F must be a finite"),  # type: ignore[list-item]
        (Overrides(AttitudeCommands([(np.ones(2), np.eye(3))] * 3)), r"\[0\] F must be"),  # type: ignore[list-item]
        (Overrides(AttitudeCommands([(9.8, np.ones((3, 3)))] * 3)), "must be a rotation matrix"),
        (Overrides(AttitudeCommands([(9.8, -np.eye(3))] * 3)), "must be a rotation matrix"),
    ],
)
def test_garbage_overrides_are_refused_by_name(
    sim: Simulation, overrides: object, match: str
) -> None:
    """Garbage inside an override was a deep AttributeError, TypeError or numpy error, or
    (a matrix that is no rotation for R_des) flown silently."""
    sim.reset()
    with pytest.raises(OverrideError, match=match):
        sim.step(overrides)  # type: ignore[arg-type]
    assert sim.k == 0


@pytest.mark.parametrize("duration", [-1.0, float("nan"), float("inf"), 1e300, "1", True])
def test_run_refuses_a_duration_it_cannot_run(sim: Simulation, duration: object) -> None:
    """run(nan) / run(inf) raised a bare float-to-int error, run(1e300) never returned and
    run(-1) or run("1") passed silently."""
    sim.reset()
    with pytest.raises(ValueError, match=r"Simulation.run: duration must be a number of seconds"):
        sim.run(duration, progress=False)  # type: ignore[arg-type]
    assert sim.k == 0


@pytest.mark.parametrize("seed", [-1, "a", float("nan"), 1.5, True])
def test_simulation_refuses_a_bad_seed_or_scenario(sim: Simulation, seed: object) -> None:
    with pytest.raises(ValueError, match="Simulation: seed must be an integer >= 0"):
        sim.reset(seed=seed)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="Simulation: scenario must be a Scenario"):
        Simulation("paper")  # type: ignore[arg-type]


def test_figures_draw_the_log_and_the_limits(sim: Simulation, tmp_path: Path) -> None:
    sim.reset()
    commands = [(sim.world.mass(i) * 11.0, np.eye(3)) for i in range(3)]
    for _ in range(5):
        sim.step(Overrides(AttitudeCommands(commands)))
    log = sim.log
    limits = plots.Limits(tilt_max_deg=30.0, thrust_min=2.0, thrust_max=20.0)
    fig = plots.thrust(log, limits)
    for i, ax in enumerate(fig.axes):
        ys = [np.asarray(line.get_ydata()) for line in ax.lines]
        assert any(np.array_equal(y, [2.0, 2.0]) for y in ys)  # f_min
        assert any(np.array_equal(y, [20.0, 20.0]) for y in ys)  # f_max
        assert any(np.array_equal(y, log.commanded_thrust[:, i]) for y in ys)
    paths = plots.write_figures(log, sim.scenario.obstacles, tmp_path, limits)
    assert [p.name for p in paths] == [
        "fig7_trajectories_3d.png",
        "fig8_projections.png",
        "fig9_tilt.png",
        "fig10_thrust.png",
        "clearance.png",
    ]
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in paths)


def test_box_faces_close_the_box() -> None:
    lower, upper = np.array([1.4, 1.4, 1.4]), np.array([1.9, 2.5, 2.9])
    faces = plots._box_faces(lower, upper)
    assert len(faces) == 6
    planes = set()
    for face in faces:
        corners = np.array(face)
        # All four corners on one face plane, and consecutive corners along one edge.
        axis = [k for k in range(3) if np.all(corners[:, k] == corners[0, k])]
        assert len(axis) == 1 and corners[0, axis[0]] in (lower[axis[0]], upper[axis[0]])
        planes.add((axis[0], corners[0, axis[0]]))
        steps = np.abs(np.diff(np.vstack([corners, corners[:1]]), axis=0)) > 0
        assert np.all(steps.sum(axis=1) == 1)
    assert len(planes) == 6


def test_rotor_fault_delivers_its_share_and_the_attitude_loop_is_not_told() -> None:

    base = load_scenario("paper")
    sim = Simulation(base.replace(rotor_faults=(RotorFault(vehicle=1, rotor=2, thrust_scale=0.7),)))
    sim.run(0.2, progress=False)
    data, world = sim.world.data, sim.world
    acts = world.vehicles[1].actuator_ids
    np.testing.assert_allclose(
        data.actuator_force[acts], data.ctrl[acts] * np.array([1.0, 1.0, 0.7, 1.0]), rtol=1e-12
    )
    healthy = world.vehicles[0].actuator_ids
    np.testing.assert_allclose(data.actuator_force[healthy], data.ctrl[healthy], rtol=1e-12)


def test_sensor_noise_reaches_the_mpc_only_and_is_seeded() -> None:

    noisy = load_scenario("paper").replace(sensors=SensorSettings(0.01, 0.02))
    runs = [Simulation(noisy) for _ in range(2)]
    for sim in runs:
        sim.run(0.2, progress=False)
    clean = Simulation(load_scenario("paper"))
    clean.run(0.2, progress=False)
    a, b = (sim.log.position for sim in runs)
    assert np.array_equal(a, b)  # same seed, same noise
    assert not np.array_equal(a, clean.log.position)  # the MPC flew on noisy measurements


def test_missing_vehicle_0s_first_commit_makes_the_next_slot_stale() -> None:
    """The pre-flight rest plans are stamped before period 0, so when vehicle 0's period-0
    broadcast (its first commit) is lost, vehicle 1's slot in period 1 sees a stale view and
    does not commit against the rest plan it still holds."""
    sim = Simulation(load_scenario("paper").with_overrides(duration=0.1, settle_s=0.0))
    send = sim.bus.send

    def lose_first_of_0(plan: NeighbourPlan) -> None:
        if not (plan.sender == 0 and plan.stamp == 0.0):
            send(plan)

    sim.bus.send = lose_first_of_0  # type: ignore[method-assign]
    first = sim.step()
    assert first.mpc[0].stats.commit is CommitOutcome.COMMITTED
    assert sim.step().mpc[1].stats.commit is CommitOutcome.STALE


def test_liveness_figures_do_not_depend_on_the_logging_rate() -> None:
    """The library logs every physics step, the CLI one step per period: reached, time to
    reach, final error and stalls are the same (sampled at period starts and at the last
    step), so a campaign's record and `mjformation run` of its saved scenario agree."""
    scenario = dataclasses.replace(load_scenario("paper"), duration=3.0)
    figures = []
    for every in (1, Simulation(scenario).world.steps_per_period):
        sim = Simulation(scenario, log_every=every)
        sim.run(progress=False)
        figures.append(sim.summary()["vehicles"])
    assert figures[0] == figures[1]
    assert all(v["final_error_m"] > 0.0 for v in figures[0])
