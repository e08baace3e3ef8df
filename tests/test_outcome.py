"""Run status from a summary: every check, missing keys named, precedence, exit codes."""

from __future__ import annotations

from typing import Any

import pytest

from mjformation.outcome import EXIT_CODES, EXIT_OUTPUT, EXIT_USAGE, RunStatus, assess

SAFE: dict[str, Any] = {
    "duration_s": 30.0,
    "divergence": None,
    "contacts": 0,
    "contact_events": [],
    "max_tilt_deg": 38.0,
    "tilt_limit_deg": 45.0,
    "rules": {"obstacle_margin_min_m": 0.02, "separation_margin_min_m": 0.3},
    "left_arena": [],
    "deadline_misses": 0,
    "vehicles": [{"reached": True, "time_to_reach_s": 4.0, "final_error_m": 0.01}],
}
"""A summary with every key the assessment reads, nothing wrong."""


def test_a_safe_run_with_every_key_is_completed_without_reasons() -> None:
    outcome = assess(SAFE)
    assert (outcome.status, outcome.reasons, outcome.exit_code) == ("completed", (), 0)
    assert outcome.to_json() == {"status": "completed", "status_reasons": []}


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        (
            {"contacts": 2, "contact_events": [{"vehicle": 1, "other": "floor", "time_s": 3.5}]},
            "2 contact events (first: vehicle 1 with floor at t = 3.50 s)",
        ),
        (
            {"max_tilt_deg": 47.2},
            "realized tilt 47.2 deg exceeds the limit 45.0 deg (+ 2 deg for the attitude "
            "loop's lag)",
        ),
        (
            {"rules": {"obstacle_margin_min_m": -0.012, "separation_margin_min_m": 0.3}},
            "obstacle rule (CoM outside the inflated box) violated by 0.012 m",
        ),
        (
            {"rules": {"obstacle_margin_min_m": None, "separation_margin_min_m": -0.5}},
            "separation rule (CoMs outside each other's safety box) violated by 0.500 m",
        ),
        ({"left_arena": [0, 2]}, "vehicles 0, 2 left the arena"),
    ],
)
def test_each_failed_check_makes_the_run_unsafe(change: dict[str, Any], reason: str) -> None:
    outcome = assess(SAFE | change)
    assert outcome.status == RunStatus.UNSAFE and outcome.exit_code == 3
    assert outcome.reasons == (reason,)


def test_missing_keys_are_not_assessed_and_say_so() -> None:
    """An old summary (only contacts): completed on what it has, the rest named unchecked."""
    outcome = assess({"contacts": 0, "max_tilt_deg": 80.0})
    assert outcome.status == RunStatus.COMPLETED
    assert outcome.reasons == (
        "realized tilt limit: not assessed (no 'tilt_limit_deg' in the summary)",
        "centre-of-mass rules: not assessed (no 'rules' in the summary)",
        "arena: not assessed (no 'left_arena' in the summary)",
        "control deadlines: not assessed (no 'deadline_misses' in the summary)",
        "targets reached: not assessed (no 'vehicles' in the summary)",
    )
    assert assess({}).reasons[0] == "contacts: not assessed (no 'contacts' in the summary)"


def test_precedence_aborted_then_diverged_then_unsafe() -> None:
    unsafe = SAFE | {"left_arena": [1]}
    diverged = unsafe | {"divergence": "t = 1.000 s: MuJoCo mjWARN_BADQACC: ..."}
    assert assess(diverged).status == RunStatus.DIVERGED
    assert assess(diverged).reasons == (
        "diverged: t = 1.000 s: MuJoCo mjWARN_BADQACC: ...",
        "vehicle 1 left the arena",
    )
    aborted = assess(diverged, aborted=True)
    assert aborted.status == RunStatus.ABORTED and aborted.exit_code == 130
    assert aborted.reasons[0] == "aborted by the user at t = 30.00 s"


def test_tilt_within_the_tolerance_is_not_unsafe() -> None:
    """The realized tilt may exceed the MPC's limit by TILT_TOLERANCE_DEG (2 deg)."""
    assert assess(SAFE | {"max_tilt_deg": 46.9}).status == RunStatus.COMPLETED
    assert assess(SAFE | {"max_tilt_deg": 47.1}).status == RunStatus.UNSAFE


def test_notes_do_not_change_the_status() -> None:
    """Missed deadlines (wall clock: they would make identical runs differ) and stalls of a
    vehicle that got there in the end: noted, still completed."""
    vehicles = [{"reached": True, "final_error_m": 0.04, "stall_events": 2}]
    outcome = assess(SAFE | {"vehicles": vehicles, "deadline_misses": 1})
    assert outcome.status == RunStatus.COMPLETED
    assert outcome.reasons == (
        "note: planning missed its deadline 1 time on this machine",
        "note: vehicle 0 stalled 2 times",
    )


def test_a_vehicle_short_of_its_target_makes_the_run_unreached() -> None:
    """Safe but not live (trapped, still converging, lagging): unreached, exit 7, one reason
    per vehicle; below unsafe, above late."""
    vehicles = [
        {"reached": True, "final_error_m": 0.02},
        {"reached": False, "final_error_m": 0.4, "stall_events": 1},
        {"reached": False, "final_error_m": 0.13},
    ]
    outcome = assess(SAFE | {"vehicles": vehicles})
    assert (outcome.status, outcome.exit_code) == (RunStatus.UNREACHED, 7)
    assert outcome.reasons == (
        "unreached: vehicle 1 did not end at its target (within 0.1 m) by t = 30.00 s, "
        "0.400 m away",
        "unreached: vehicle 2 did not end at its target (within 0.1 m) by t = 30.00 s, "
        "0.130 m away",
        "note: vehicle 1 stalled 1 time",
    )
    late = SAFE | {"vehicles": vehicles, "deadline_misses": 1, "planning": {"clock_enforced": 1}}
    assert assess(late).status == RunStatus.UNREACHED
    assert assess(late | {"contacts": 1}).status == RunStatus.UNSAFE


def test_a_missed_deadline_with_the_clock_in_force_makes_the_run_late() -> None:
    """With ``solver.deterministic`` off the solves were told to stop at the budget: a period
    over it is a failure (late, exit 6), below unsafe; a note only with the node budget."""
    clock = {"planning": {"clock_enforced": True}}
    late = assess(SAFE | clock | {"deadline_misses": 2})
    assert (late.status, late.exit_code) == (RunStatus.LATE, 6)
    assert late.reasons == ("late: planning missed its deadline 2 times with the clock in force",)
    assert assess(SAFE | clock).status == RunStatus.COMPLETED
    unsafe = assess(SAFE | clock | {"deadline_misses": 2, "contacts": 1})
    assert unsafe.status == RunStatus.UNSAFE
    assert assess(SAFE | {"deadline_misses": 2}).status == RunStatus.COMPLETED


def test_exit_codes_are_distinct() -> None:
    codes = [*EXIT_CODES.values(), EXIT_USAGE, EXIT_OUTPUT]
    assert sorted(codes) == [0, 2, 3, 4, 5, 6, 7, 130]
