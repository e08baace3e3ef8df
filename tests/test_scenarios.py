"""Issue 5's done-when criteria on the built-in scenarios, in closed loop.

The runs are shortened where the criterion allows (durations below); what each test asserts
is still reached inside its window: the paper's take-off past the box and 2 s of formation
flight after ``settle_s``; the obstacle-on-path avoidance of every vehicle and the recovery
under the sustained push (the whole 30 s: the last vehicle passes the box at 24 s); the
swap's crossing at the centre.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from mjformation.config import Gusts, Scenario, load_scenario
from mjformation.sim import SimLog, Simulation

CLEARANCE_MIN = 0.05
"""Smallest acceptable geometric clearance (m)."""

PAPER_DURATION = 12.0
"""s: past settle_s = 10 s, so the formation error is scored on 2 s of flight."""

SWAP_DURATION = 15.0
"""s: the swap blends the offsets from t = 6 s to 14 s; the paths meet around t = 10 s."""

LOSSY_DURATION = 8.0
"""s: take-off past the box into formation with delayed, lossy messages."""

DETERMINISM_DURATION = 0.2
"""s: 10 periods, enough for message losses and gusts to act (checked by the test)."""

WALL_KEYS = ("wall_time_s", "real_time_factor")
"""Summary keys that depend on the machine's speed (with the planning's compute figures)."""


def _run(scenario: Scenario, duration: float) -> tuple[Simulation, dict[str, Any], SimLog]:
    sim = Simulation(scenario)
    log = sim.run(duration, progress=False)
    return sim, sim.summary(), log


def _assert_safe(summary: dict[str, Any]) -> None:
    assert summary["contacts"] == 0, summary["contact_events"]
    assert summary["min_clearance_obstacle_m"] > CLEARANCE_MIN
    assert summary["min_clearance_vehicles_m"] > CLEARANCE_MIN


def _assert_commands_within_limits(log: SimLog, scenario: Scenario) -> None:
    """Commanded tilt <= phi_max and thrust within [f_min, f_max] at every period."""
    mpc = scenario.mpc
    assert np.all(log.commanded_tilt_deg <= mpc.tilt_max_deg + 1e-6)
    assert np.all(log.commanded_thrust >= mpc.thrust_min - 1e-6)
    assert np.all(log.commanded_thrust <= mpc.thrust_max + 1e-6)


def test_paper_is_safe_within_limits_and_converges_to_the_formation() -> None:
    scenario = load_scenario("paper")
    _, summary, log = _run(scenario, PAPER_DURATION)
    _assert_safe(summary)
    _assert_commands_within_limits(log, scenario)
    assert summary["settle_s"] == 10.0
    assert summary["formation_rms_error_m"] < 0.05


def test_obstacle_on_path_every_vehicle_goes_around_and_rejects_the_push() -> None:
    scenario = load_scenario("obstacle-on-path")
    assert any(d.force[0] >= 1.0 for d in scenario.disturbances)  # the sustained >= 1 N push
    _, summary, log = _run(scenario, scenario.duration)
    _assert_safe(summary)
    _assert_commands_within_limits(log, scenario)
    box = scenario.obstacles[0]
    inside = np.all((log.target > box.lower) & (log.target < box.upper), axis=2)  # (K, n)
    # Every vehicle's target passes through the box: every vehicle must go around it.
    assert inside.any(axis=0).all()
    # The obstacle is passed when the formation has passed it: the last target leaves the
    # box. While one vehicle detours, its neighbours 1 m away make room (collision rows), so
    # their tracking error is not yet the steady one. After that, plus 3 s to converge, every
    # vehicle's error stays below 2 cm with the 1.5 N push still on: integral action.
    passed = log.time[inside.any(axis=1)].max()
    late = log.time > passed + 3.0
    assert late.sum() > 100
    assert np.all(np.linalg.norm(log.disturbance[late], axis=2) >= 1.0)
    assert log.tracking_error()[late].max() < 0.02


def test_swap_keeps_the_vehicles_apart() -> None:
    scenario = load_scenario("swap")
    _, summary, log = _run(scenario, SWAP_DURATION)
    _assert_safe(summary)
    # The vehicles did trade places: vehicle 0 went from x = -1.5 to the other side.
    assert log.position[0, 0, 0] < -1.0 and log.position[-1, 0, 0] > 1.0


def test_paper_triangle_has_no_contact_with_delay_and_loss() -> None:
    base = load_scenario("paper-triangle")
    comms = dataclasses.replace(base.comms, delay_periods=1, loss_probability=0.2)
    _, summary, _ = _run(base.replace(comms=comms), LOSSY_DURATION)
    assert summary["messages_lost"] > 0.1 * summary["messages_sent"]
    _assert_safe(summary)


def test_same_seed_gives_the_same_run_and_another_seed_does_not() -> None:
    base = load_scenario("paper-triangle")
    comms = dataclasses.replace(base.comms, delay_periods=1, loss_probability=0.2)
    gusts = Gusts(vehicles=(0, 1, 2), max_force=1.0, mean_interval=0.3, gust_duration=0.2)
    scenario = base.replace(comms=comms, disturbances=(gusts,))
    runs = [_run(scenario, DETERMINISM_DURATION) for _ in range(2)]
    (_, first, log_a), (_, second, log_b) = runs
    assert first["messages_lost"] > 0 and np.abs(log_a.disturbance).max() > 0.0
    for summary in (first, second):
        for key in WALL_KEYS:
            summary.pop(key)
        for key in ("compute_ms", "deadline_misses"):
            summary.pop(key), summary["planning"].pop(key)
        # the deadline note counts wall-clock misses too (it differs between runs under load)
        reasons = summary["status_reasons"]
        summary["status_reasons"] = [r for r in reasons if "missed its deadline" not in r]
    assert first == second
    for field in dataclasses.fields(SimLog):
        a, b = getattr(log_a, field.name), getattr(log_b, field.name)
        if isinstance(a, np.ndarray):
            assert np.array_equal(a, b, equal_nan=True), field.name
    other = Simulation(scenario, seed=1)
    log_c = other.run(DETERMINISM_DURATION, progress=False)
    assert not np.array_equal(log_a.position, log_c.position)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper", "paper-triangle", "swap"])
def test_full_length_runs_are_safe(name: str) -> None:
    scenario = load_scenario(name)
    _, summary, log = _run(scenario, scenario.duration)
    _assert_safe(summary)
    _assert_commands_within_limits(log, scenario)
