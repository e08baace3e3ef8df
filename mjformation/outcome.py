"""How a run ended: its status, the reasons for it, and the command's exit code.

:func:`assess` reads a run's summary (:meth:`mjformation.sim.Simulation.summary`, or the same
keys from its JSON form) and says whether the run completed safely. Checks whose keys are
missing from the summary are "not assessed", and the reasons say so, so that an old summary is
never called safe on checks it does not carry.

Exit codes of ``mjformation run`` (see :data:`EXIT_CODES`):

====  ==========================================================================
 0    completed: the whole duration simulated, no safety check failed, every
      vehicle at its target at the end
 2    usage: bad option or scenario, an output path that cannot be written
 3    unsafe: a contact, a centre-of-mass rule violated, a vehicle out of the
      arena, or the realized tilt above its limit
 7    unreached: safe, but a vehicle ended farther than
      :data:`mjformation.progress.REACHED_M` from its target (trapped, still
      converging, or lagging a moving target when the run ended)
 6    late: safe, but with the clock in force (``solver.deterministic = false``)
      a vehicle's planning missed the compute budget (with the deterministic
      node budget a miss is a note only, see :func:`assess`)
 4    diverged: the physics blew up (MuJoCo warning, non-finite state, a
      vehicle lost far outside the arena); the run stopped there
 5    output: the run ended but an output file could not be written
130   aborted: interrupted (Ctrl-C); the summary holds what was simulated
====  ==========================================================================
"""

from __future__ import annotations

import enum
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from mjformation.progress import REACHED_M


class RunStatus(enum.StrEnum):
    """How a run ended (the summary's ``"status"``), worst first in :data:`SEVERITY`."""

    COMPLETED = "completed"
    """Simulated to the end, no safety check failed (unchecked ones are named in reasons)."""
    LATE = "late"
    """Simulated safely, but with the clock in force a planning period missed its budget."""
    UNREACHED = "unreached"
    """Simulated safely, but a vehicle did not end at its target (a liveness failure)."""
    UNSAFE = "unsafe"
    """Simulated, but a contact, rule, arena or realized-limit check failed."""
    DIVERGED = "diverged"
    """The physics diverged; the run stopped at the first sign of it."""
    ABORTED = "aborted"
    """Interrupted by the user (Ctrl-C) before the end."""


TILT_TOLERANCE_DEG = 2.0
"""Realized tilt allowed above ``tilt_limit_deg`` (the MPC's limit on the commanded tilt)
before a run is unsafe: the attitude loop lags and overshoots the command slightly; the same
tolerance as the closed-loop safety tests (docs/safety.md)."""

EXIT_USAGE = 2
"""Exit code for bad input: options, scenario, output paths, no rendering backend."""

EXIT_OUTPUT = 5
"""Exit code when the run ended but an output file could not be written (e.g. disk full)."""

EXIT_CODES: dict[RunStatus, int] = {
    RunStatus.COMPLETED: 0,
    RunStatus.LATE: 6,
    RunStatus.UNREACHED: 7,
    RunStatus.UNSAFE: 3,
    RunStatus.DIVERGED: 4,
    RunStatus.ABORTED: 130,
}
"""Exit code of ``mjformation run`` for each status (130 = 128 + SIGINT, the shell's)."""


@dataclass(frozen=True)
class Outcome:
    """A run's status and the human-readable reasons behind it.

    Attributes:
        status: the status.
        reasons: one sentence per failed check, then one per check not assessed.
    """

    status: RunStatus
    reasons: tuple[str, ...]

    @property
    def exit_code(self) -> int:
        """The command's exit code for this status (:data:`EXIT_CODES`)."""
        return EXIT_CODES[self.status]

    def to_json(self) -> dict[str, Any]:
        """``{"status": ..., "status_reasons": [...]}``, the keys added to the summary."""
        return {"status": self.status.value, "status_reasons": list(self.reasons)}


def assess(summary: Mapping[str, Any], aborted: bool = False) -> Outcome:
    """The outcome of a run from its summary.

    Args:
        summary: the run's summary (JSON form); keys read: ``divergence``, ``duration_s``,
            ``contacts``, ``contact_events``, ``max_tilt_deg``, ``tilt_limit_deg``,
            ``rules``, ``left_arena``, ``deadline_misses``, ``planning.clock_enforced``,
            ``vehicles``.
        aborted: the run was interrupted before its end.

    Returns:
        The worst status that applies (aborted, then diverged, then unsafe, then unreached,
        then late, else completed) and the reasons: every failed check, the checks the
        summary does not allow, then notes that do not change the status. Missed planning
        deadlines make the run late when the clock was in force (the solves were told to stop
        at the budget and one period still overran it); with the deterministic node budget
        they are a note (the simulated flight never waits for this machine's wall clock, so
        counting them would make two identical runs differ). A vehicle that did not end at
        its target makes the run unreached (the run's own duration is the time it was given:
        a shortened run is judged on what it simulated); stalls on the way are notes.
    """
    failed: list[str] = []
    missing: list[tuple[str, str]] = []
    divergence = summary.get("divergence")
    for check in (_contacts, _tilt, _rules, _arena):
        problems, absent = check(summary)
        failed += problems
        missing += absent
    unsafe = bool(failed)
    misses, deadline_notes, absent = _deadlines(summary)
    missing += absent
    late = bool(misses)
    failed += misses
    unreached, absent = _unreached(summary)
    missing += absent
    failed += unreached
    unchecked = [f"{what}: not assessed (no {key!r} in the summary)" for what, key in missing]
    notes = deadline_notes + _stall_notes(summary.get("vehicles"))
    first = [f"aborted by the user at t = {_time(summary)}"] if aborted else []
    if divergence is not None:
        first.append(f"diverged: {divergence}")
    if aborted:
        status = RunStatus.ABORTED
    elif divergence is not None:
        status = RunStatus.DIVERGED
    else:
        status = (
            RunStatus.UNSAFE
            if unsafe
            else RunStatus.UNREACHED
            if unreached
            else RunStatus.LATE
            if late
            else RunStatus.COMPLETED
        )
    return Outcome(status, tuple(first + failed + unchecked + notes))


_Check = tuple[list[str], list[tuple[str, str]]]
"""A check's failures and its (what, missing key) pairs."""


def _time(summary: Mapping[str, Any]) -> str:
    duration = summary.get("duration_s")
    return "?" if duration is None else f"{float(duration):.2f} s"


def _contacts(summary: Mapping[str, Any]) -> _Check:
    count = summary.get("contacts")
    if count is None:
        return [], [("contacts", "contacts")]
    if not count:
        return [], []
    events: Sequence[Mapping[str, Any]] = summary.get("contact_events") or []
    first = ""
    if events:
        e = events[0]
        first = f" (first: vehicle {e['vehicle']} with {e['other']} at t = {e['time_s']:.2f} s)"
    return [f"{count} contact event{'s' if count != 1 else ''}{first}"], []


def _tilt(summary: Mapping[str, Any]) -> _Check:
    limit = summary.get("tilt_limit_deg")
    if limit is None:
        return [], [("realized tilt limit", "tilt_limit_deg")]
    tilt = summary.get("max_tilt_deg")
    if tilt is not None and tilt > limit + TILT_TOLERANCE_DEG:
        return [
            f"realized tilt {tilt:.1f} deg exceeds the limit {limit:.1f} deg "
            f"(+ {TILT_TOLERANCE_DEG:g} deg for the attitude loop's lag)"
        ], []
    return [], []


def _rules(summary: Mapping[str, Any]) -> _Check:
    rules = summary.get("rules")
    if rules is None:
        return [], [("centre-of-mass rules", "rules")]
    failed = []
    for key, what in (
        ("obstacle_margin_min_m", "obstacle rule (CoM outside the inflated box)"),
        ("separation_margin_min_m", "separation rule (CoMs outside each other's safety box)"),
    ):
        margin = rules.get(key)
        if margin is not None and margin < 0.0:
            failed.append(f"{what} violated by {-margin:.3f} m")
    return failed, []


def _arena(summary: Mapping[str, Any]) -> _Check:
    left = summary.get("left_arena")
    if left is None:
        return [], [("arena", "left_arena")]
    if left:
        return [f"vehicle{'s' if len(left) > 1 else ''} {_join(left)} left the arena"], []
    return [], []


def _deadlines(summary: Mapping[str, Any]) -> tuple[list[str], list[str], list[tuple[str, str]]]:
    """Missed planning deadlines: (failures that make the run late, notes, missing keys).

    The one place that reads ``planning.clock_enforced`` (``solver.deterministic`` off): with
    the clock in force a miss is a failure, else a note (see :func:`assess`).
    """
    misses = summary.get("deadline_misses")
    if misses is None:
        return [], [], [("control deadlines", "deadline_misses")]
    if not misses:
        return [], [], []
    plural = "s" if misses != 1 else ""
    if (summary.get("planning") or {}).get("clock_enforced"):
        return (
            [f"late: planning missed its deadline {misses} time{plural} with the clock in force"],
            [],
            [],
        )
    return [], [f"note: planning missed its deadline {misses} time{plural} on this machine"], []


def _unreached(summary: Mapping[str, Any]) -> _Check:
    """One failure per vehicle that did not end at its target (``reached`` false)."""
    vehicles = summary.get("vehicles")
    if vehicles is None:
        return [], [("targets reached", "vehicles")]
    failed = []
    for i, v in enumerate(vehicles):
        if v.get("reached") is False:
            error = v.get("final_error_m")
            tail = "" if error is None else f", {error:.3f} m away"
            failed.append(
                f"unreached: vehicle {i} did not end at its target (within {REACHED_M:g} m) "
                f"by t = {_time(summary)}{tail}"
            )
    return failed, []


def _stall_notes(vehicles: Sequence[Mapping[str, Any]] | None) -> list[str]:
    """Notes (no change of status) on vehicles that stalled on the way."""
    notes = []
    for i, v in enumerate(vehicles or ()):
        stalls = v.get("stall_events")
        if stalls:
            notes.append(f"note: vehicle {i} stalled {stalls} time{'s' if stalls != 1 else ''}")
    return notes


def _join(indices: Sequence[int]) -> str:
    return ", ".join(str(i) for i in indices)
