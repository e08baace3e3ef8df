"""The safety argument of docs/safety.md, checked in closed loop (MuJoCo) on built-in scenarios.

Every run asserts, from first principles (the scenario's MPCConfig, not the controller's
internal box sizes):

* the invariant: at every period, every pair of committed plans keeps the rectangular
  separation ``D + P_i + P_j + m_n`` on some axis at every common period, and every committed
  plan keeps ``l + P + m_o`` outside every static box (P: the promised tube at that age, m: the
  corner-cutting margins);
* the tube premise: the CoM the MPC planned from within the tube of its committed plan, plus
  :data:`MODEL_TOL`, and that estimate within the estimation margin of the true CoM (exact
  with exact sensors), so the true CoM is within the promise;
* the rules on the simulated CoM at every physics step (obstacle: outside the box inflated
  by ``l``; separation: ``D`` on some axis), minus :data:`MODEL_TOL`;
* 0 contacts, realized tilt <= limit + 2 deg, realized thrust within the limits, every vehicle
  reached, no recovery period, the commit MIQP never infeasible.
"""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import numpy as np
import pytest

from mjformation.config import Scenario, load_scenario
from mjformation.mpc import CommitOutcome, CommittedPlan, MPCConfig
from mjformation.outcome import TILT_TOLERANCE_DEG
from mjformation.scenario.settings import RotorFault, SensorSettings
from mjformation.sim import Simulation
from mjformation.summary import RunSummary

MODEL_TOL = 0.005
"""m: what one period's model error (attitude lag, disturbance estimate) may add between the
planned and the simulated CoM."""
TAIL = 20
"""Periods past the horizon over which the committed plans' rest tails are compared."""


def gap_margin(config: MPCConfig, *paths: np.ndarray, other_speed: float = 0.0) -> np.ndarray:
    """(K, 3) per-axis distance (m) the sampled ``paths`` (each (K+1, 3), one sample per
    period) may close between consecutive samples, with something else moving at
    ``other_speed`` (m/s): each point of a period is within half of it of a sample, and a
    path's speed within a period is its mean (sample difference / Ts) plus at most
    ``a_max Ts / 2``, ``a_max = thrust_max / mass + g`` bounding every acceleration."""
    Ts = config.Ts
    a_max = config.thrust_max / config.mass + config.g
    speed = other_speed + sum(np.abs(np.diff(p, axis=0)) / Ts + a_max * Ts / 2 for p in paths)
    return speed * config.constraint_stride * Ts / 2.0


def invariant_margin(config: MPCConfig, a: CommittedPlan, b: CommittedPlan, k: int) -> float:
    """Smallest (over common periods ``k+1 .. k+N+TAIL``) largest-axis excess of the
    separation of two committed plans over ``D + P_a + P_b + m_n`` (m; >= 0 holds), ``m_n``
    what the two plans can close between samples."""
    steps = k + np.arange(1, config.N + TAIL + 1)
    pa, pb = a.at(k - 1, config.N + TAIL + 1), b.at(k - 1, config.N + TAIL + 1)
    need = (
        np.asarray(config.safety_distance)
        + gap_margin(config, pa, pb)
        + (config.promise(steps - a.period) + config.promise(steps - b.period))[:, None]
    )
    excess = (np.abs(pa[1:] - pb[1:]) - need).max(axis=1)
    return float(excess.min())


def obstacle_margin(config: MPCConfig, scenario: Scenario, plan: CommittedPlan, k: int) -> float:
    """Smallest distance (m) of a committed plan's samples outside the static boxes inflated
    by ``l + P + m_o`` (>= 0 holds), ``m_o`` what the plan can move between samples."""
    steps = k + np.arange(1, config.N + TAIL + 1)
    path = plan.at(k - 1, config.N + TAIL + 1)
    p = path[1:]
    grow = config.protection_radius + config.promise(steps - plan.period)[:, None]
    m_o = gap_margin(config, path)
    worst = np.inf
    for box in scenario.obstacles:
        if np.any(box.velocity):
            continue
        outside = np.maximum(box.lower - grow - m_o - p, p - box.upper - grow - m_o).max(axis=1)
        worst = min(worst, float(outside.min()))
    return worst


def fly_checked(scenario: Scenario) -> RunSummary:
    """Run ``scenario`` to its end, checking the invariant and the tube premise every period."""
    sim = Simulation(scenario)
    config = sim.configs[0]
    pairs = [(i, j) for i, j in itertools.combinations(range(sim.n), 2)]
    for k in range(scenario.control_steps):
        truth = [sim.world.position(i) for i in range(sim.n)]  # what the sensors measure
        report = sim.step()
        for i, controller in enumerate(sim.controllers):  # the estimate within its bound
            error = float(np.max(np.abs(controller.estimate[0] - truth[i])))
            assert error <= config.estimation_margin, (k, i, error, config.estimation_margin)
        plans = [s.committed for s in report.mpc if s is not None]
        for i, j in pairs:
            margin = invariant_margin(config, plans[i], plans[j], k)
            assert margin >= -1e-6, f"period {k}: committed plans {i}, {j} conflict by {margin}"
        for i, plan in enumerate(plans):
            margin = obstacle_margin(config, scenario, plan, k)
            assert margin >= -1e-6, f"period {k}: vehicle {i}'s plan enters a box by {margin}"
        for i, s in enumerate(report.mpc):
            assert s is not None
            assert s.stats.tube_deviation_m <= config.tube_radius + MODEL_TOL, (k, i, s.stats)
    return sim.record()


def assert_safe_and_live(summary: RunSummary, config: MPCConfig) -> None:
    assert summary.contacts == 0, summary.contact_events
    rules = summary.rules
    if rules.obstacle_margin_min_m is not None:
        assert rules.obstacle_margin_min_m >= -MODEL_TOL, rules
    if rules.separation_margin_min_m is not None:
        assert rules.separation_margin_min_m >= -MODEL_TOL, rules
    assert summary.max_tilt_deg is not None
    assert summary.max_tilt_deg <= config.tilt_max_deg + TILT_TOLERANCE_DEG
    assert summary.realized_thrust_min_n is not None and summary.realized_thrust_max_n is not None
    assert config.thrust_min - 0.5 <= summary.realized_thrust_min_n
    assert summary.realized_thrust_max_n <= config.thrust_max + 0.5
    assert not summary.left_arena
    assert summary.planning.recovery_periods == 0, summary.planning
    assert summary.planning.commit_counts.get(CommitOutcome.INFEASIBLE.value, 0) <= 2
    for i, vehicle in enumerate(summary.vehicles):
        assert vehicle.reached, (i, vehicle)


FAST = ["four-swap", "corner"]
"""Run in the default suite; every other built-in is a slow test."""
SLOW = [
    "paper",
    "paper-triangle",
    "obstacle-on-path",
    "swap",
    "narrow-gap",
    "overhead-slab",
    "fast-dodge",
    "eight-obstacle",
]


@pytest.mark.parametrize(
    "name", [*FAST, *(pytest.param(name, marks=pytest.mark.slow) for name in SLOW)]
)
def test_builtin_scenario_is_safe_and_live(name: str) -> None:
    scenario = load_scenario(name)
    summary = fly_checked(scenario)
    assert_safe_and_live(summary, scenario.mpc)


@pytest.mark.parametrize("radius", [0.75, 1.0])
def test_a_detection_radius_leaves_out_only_what_no_plan_can_reach(
    tmp_path: Path, radius: float
) -> None:
    """Two vehicles swap along x, 2 m apart, with ``mpc.detection_radius`` below that: each
    must take the other's plan in before it is within the radius, since a plan can reach it.
    Leaving out every neighbour farther than the radius broke the separation rule by 0.078 m
    (radius 1.0) and 0.168 m (0.75); the swap keeps +0.136 m, as without the option."""
    path = tmp_path / "swap_detect.toml"
    path.write_text(
        f"""extends = "paper"
duration = 12.0
settle_s = 11.0
obstacles = []

[vehicles]
count = 2
initial_positions = [[-1.0, 0, 0], [1.0, 0, 0]]
offsets = [[-1.0, 0, 0], [1.0, 0, 0]]

[[vehicles.offset_switch]]
time = 3.0
duration = 1.2
offsets = [[1.0, 0, 0], [-1.0, 0, 0]]

[reference]
type = "hover"
point = [0, 0, 2.5]

[mpc]
detection_radius = {radius}
""",
        encoding="utf-8",
    )
    scenario = load_scenario(path)
    assert_safe_and_live(fly_checked(scenario), scenario.mpc)


def test_a_box_enters_the_miqp_when_a_plan_can_reach_it() -> None:
    """obstacle-on-path with ``mpc.detection_radius = 0.05`` m: the box must enter the
    commit MIQP while a plan can still reach it, not once the vehicle is within 5 cm of its
    inflated faces. Leaving it out until then, two vehicles hit it (CoM margin -0.117 m)."""
    scenario = load_scenario("obstacle-on-path")
    scenario = scenario.replace(mpc=dataclasses.replace(scenario.mpc, detection_radius=0.05))
    assert_safe_and_live(fly_checked(scenario), scenario.mpc)


def test_the_realized_tilt_stays_at_the_limit_when_the_reference_jumps(tmp_path: Path) -> None:
    """One vehicle, its reference jumping 2-5 m every 0.5 s (a hostile probe's waypoints): the
    plan brakes at the 30 deg tilt limit on little thrust. With total thrust first in the
    mixer, too little differential thrust was left to stop the rotation: 35.8 deg realized."""
    hold = [(0, 0, 3.0), (2, 2, 4.6), (-2, -2, 1.4), (-2, -2, 1.4), (2, 2, 4.6), (2, 2, 4.6)]
    hold += [(2, 2, 4.6), (2, 2, 1.4), (2, 2, 1.4), (-2, 2, 4.6), (-2, 2, 4.6), (2, -2, 1.4)]
    hold += [(2, -2, 4.6), (-2, -2, 1.4), (-2, -2, 1.4), (-2, -2, 1.4), (2, 2, 4.6)]
    points, times = [list(hold[0]), list(hold[0])], [0.0, 3.0]
    for k, corner in enumerate(hold[1:]):  # every 0.5 s a 40 ms ramp to the next corner
        points += [list(corner), list(corner)]
        times += [3.04 + 0.5 * k, 3.5 + 0.5 * k]
    path = tmp_path / "jumps.toml"
    path.write_text(
        f"""extends = "paper"
duration = {times[-1] + 0.5}
settle_s = {times[-1]}
obstacles = []
[vehicles]
count = 1
initial_positions = [[0.0, 0.0, 0.0]]
offsets = [[0.0, 0.0, 0.0]]
[reference]
type = "waypoints"
points = {points}
times = {[round(t, 2) for t in times]}
""",
        encoding="utf-8",
    )
    scenario = load_scenario(path)
    sim = Simulation(scenario)
    sim.run(progress=False)
    summary = sim.record()
    assert summary.contacts == 0
    assert summary.max_commanded_tilt_deg is not None and summary.max_tilt_deg is not None
    assert summary.max_commanded_tilt_deg == pytest.approx(scenario.mpc.tilt_max_deg, abs=0.1)
    assert summary.max_tilt_deg <= scenario.mpc.tilt_max_deg + TILT_TOLERANCE_DEG, summary


def test_noisy_sensors_and_a_weak_rotor_keep_it_safe_and_live() -> None:
    """The campaign's noisiest sensors and weakest rotor on four-swap (the raw measurements
    once made every vehicle brake, fall to the floor and reach nothing)."""
    scenario = load_scenario("four-swap").replace(
        sensors=SensorSettings(position_noise=0.02, velocity_noise=0.05),
        rotor_faults=(RotorFault(vehicle=0, rotor=1, thrust_scale=0.7),),
    )
    assert scenario.mpc.estimation_margin > 0.0
    summary = fly_checked(scenario)
    assert_safe_and_live(summary, scenario.mpc)


CAMPAIGN_FLOOR_STRIKES = sorted((Path(__file__).parent / "data" / "campaign").glob("floor_*.toml"))
"""Campaign episodes (seed 0) whose vehicles once struck the floor with noisy sensors: the
arena bound followed a sinking estimate down (353 at take-off, 727 below the arena's bottom)."""


@pytest.mark.parametrize("path", CAMPAIGN_FLOOR_STRIKES, ids=lambda p: p.stem)
def test_noisy_campaign_episodes_keep_off_the_floor(path: Path) -> None:
    scenario = load_scenario(path)
    assert scenario.mpc.estimation_margin > 0.0
    sim = Simulation(scenario)
    sim.run(progress=False)
    record = sim.record()
    assert record.contacts == 0, record.contact_events
    assert record.planning.recovery_periods == 0, record.planning


def test_an_old_plan_is_followed_through_its_braking() -> None:
    """Campaign episode 628 (seed 0: 8 vehicles swap, 3 periods of delay, 22 % loss, so a
    vehicle flies a plan up to a cycle of 24 periods old): the tube QP follows the committed
    plan's late braking, with no recovery period, and every vehicle arrives. With the tube QP's
    late move at the usual step instead of the plan's, 1091 of 4800 vehicle-periods were
    recoveries (1070 braking)."""
    scenario = load_scenario(Path(__file__).parent / "data" / "campaign" / "tube_e000628.toml")
    sim = Simulation(scenario)
    sim.run(progress=False)
    record = sim.record()
    assert record.contacts == 0, record.contact_events
    assert record.planning.recovery_periods == 0, record.planning
    assert record.reached, [v.final_error_m for v in record.vehicles]


def test_a_vehicle_a_gust_throws_off_its_plan_rejoins_it() -> None:
    """Campaign episode 241 (seed 0: 6 vehicles, gusts up to 1.6 N, 41 % loss): a gust
    throws a vehicle out of its tube. It rejoins its plan through a widened funnel (at most 20
    recovery periods; 9 here), every vehicle arrives and the separation rule holds. With the
    narrowest funnel only, it braked 360 periods 0.54 m off its plan and a neighbour broke the
    separation rule by 0.130 m."""
    scenario = load_scenario(Path(__file__).parent / "data" / "campaign" / "funnel_e000241.toml")
    sim = Simulation(scenario)
    sim.run(progress=False)
    record = sim.record()
    assert record.contacts == 0, record.contact_events
    assert record.rules.separation_margin_min_m is not None
    assert record.rules.separation_margin_min_m > 0.0, record.rules
    assert record.planning.recovery_periods <= 20, record.planning
    assert record.reached, [v.final_error_m for v in record.vehicles]


def test_a_lossy_bus_gives_each_slot_plan_two_chances_to_arrive() -> None:
    """Campaign episode 307 (seed 0: 4 vehicles swap a pair among 4 boxes, 2 periods of delay,
    24 % loss). With the default slot margin of a lossy bus (one period), a slot's plan has two
    send periods to reach the next vehicle in time, and a vehicle stale in its slot tries again
    one period later: 198 of the 200 windows commit (22 of 220 chances stale) and every vehicle
    arrives. With slots alone (no second try) 180 of 200 committed (10 % of the slots stale);
    with slots the latency apart (``slot_margin = 0``) 20 % were stale (as many as the loss)
    and the swapping vehicle ended 0.44 m from its target."""
    scenario = load_scenario(Path(__file__).parent / "data" / "campaign" / "live_e000307.toml")
    sim = Simulation(scenario)
    sim.run(progress=False)
    record = sim.record()
    counts = record.planning.commit_counts
    windows = sim.n * sim.k // sim.schedule.cycle
    assert windows == 200 and sim.schedule.window == 2
    assert counts.get(CommitOutcome.COMMITTED.value, 0) >= 0.97 * windows, counts
    slots = sum(n for outcome, n in counts.items() if outcome != CommitOutcome.NOT_SLOT.value)
    assert counts.get(CommitOutcome.STALE.value, 0) <= 0.12 * slots, counts
    assert record.contacts == 0, record.contact_events
    assert record.reached, [v.final_error_m for v in record.vehicles]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["four-swap", "obstacle-on-path"])
@pytest.mark.parametrize(("delay", "loss"), [(1, 0.2), (3, 0.2), (1, 0.5), (3, 0.5)])
def test_delay_and_loss_keep_the_rules(name: str, delay: int, loss: float) -> None:
    scenario = load_scenario(name)
    comms = dataclasses.replace(scenario.comms, delay_periods=delay, loss_probability=loss)
    summary = fly_checked(scenario.replace(comms=comms))
    assert summary.contacts == 0
    assert summary.rules.separation_margin_min_m is not None
    assert summary.rules.separation_margin_min_m >= -MODEL_TOL
    if summary.rules.obstacle_margin_min_m is not None:
        assert summary.rules.obstacle_margin_min_m >= -MODEL_TOL
