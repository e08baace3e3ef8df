"""A run's summary as typed records with a versioned JSON form.

:class:`RunSummary` is what :meth:`mjformation.sim.Simulation.record` returns, what the CLI
prints and writes (``as_dict()``, JSON-serializable, ``schema_version`` first), and what a
campaign row is built from. Units are in the field names (``_m``, ``_s``, ``_deg``, ``_n``,
``_ms``).
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from mjformation.mpc import SolveStats
from mjformation.progress import VehicleProgress
from mjformation.rules import RuleMargins

SCHEMA_VERSION = 2
"""Version of :meth:`RunSummary.as_dict`'s layout; bumped on every incompatible change."""


@dataclass(frozen=True)
class Percentiles:
    """p50, p99 and max of a sample (nan when empty)."""

    p50: float
    p99: float
    max: float

    @classmethod
    def of(cls, values: Sequence[float]) -> Percentiles:
        """The percentiles of ``values``."""
        a = np.asarray(values, dtype=float)
        if a.size == 0:
            return cls(float("nan"), float("nan"), float("nan"))
        return cls(float(np.percentile(a, 50)), float(np.percentile(a, 99)), float(a.max()))


@dataclass(frozen=True)
class PlanningStats:
    """Every vehicle's planning over the run (counts are vehicle-periods).

    Attributes:
        periods: vehicle-periods planned by an MPC.
        status_counts: solver status of the flown plan, by name.
        source_counts: where the command came from (committed, tube, tube-widened, brake).
        commit_counts: outcome of the commit slots (not-slot, committed, stale, ...).
        recovery_periods: vehicle-periods flown on a widened tube or braking.
        deadline_misses: vehicle-periods whose planning took longer than ``budget_s``.
        budget_s: the per-period compute budget (s).
        compute_ms: planning wall time per vehicle-period (ms).
        nodes_max: most branch-and-bound nodes in one period.
        max_tube_deviation_m: largest distance from the committed plan (m, per axis).
    """

    periods: int
    status_counts: dict[str, int]
    source_counts: dict[str, int]
    commit_counts: dict[str, int]
    recovery_periods: int
    deadline_misses: int
    budget_s: float
    compute_ms: Percentiles
    nodes_max: int
    max_tube_deviation_m: float

    @classmethod
    def of(cls, stats: Sequence[SolveStats], budget_s: float) -> PlanningStats:
        """The statistics of the per-period ``stats`` against the compute budget (s)."""
        times = [s.compute_time_s for s in stats]
        return cls(
            periods=len(stats),
            status_counts=dict(sorted(Counter(s.status.value for s in stats).items())),
            source_counts=dict(sorted(Counter(s.source.value for s in stats).items())),
            commit_counts=dict(sorted(Counter(s.commit.value for s in stats).items())),
            recovery_periods=sum(1 for s in stats if s.recovery),
            deadline_misses=sum(1 for t in times if t > budget_s),
            budget_s=budget_s,
            compute_ms=Percentiles.of([1e3 * t for t in times]),
            nodes_max=max((s.nodes for s in stats), default=0),
            max_tube_deviation_m=max((s.tube_deviation_m for s in stats), default=0.0),
        )


@dataclass(frozen=True)
class ContactRecord:
    """A contact event: vehicle ``vehicle`` touched ``other`` (a geom or vehicle name)."""

    time_s: float
    vehicle: int
    other: str


@dataclass(frozen=True)
class RunSummary:
    """What a run did. Clearances are capped at ``clearance_cap_m``; errors are RMS over
    vehicles and recorded states from ``settle_s`` on (None when nothing is after it).

    Attributes:
        scenario: scenario name.
        seed: seed of the random draws.
        duration_s: simulated time (s).
        control_steps: control periods simulated.
        n_vehicles: number of vehicles.
        physics_step_s: physics step (s).
        contacts: contact events (vehicle with anything but the floor at rest, see metrics).
        contact_events: the events.
        min_clearance_obstacle_m: smallest vehicle-obstacle clearance on the collision
            geometry (m).
        min_clearance_vehicles_m: smallest vehicle-vehicle clearance (m).
        clearance_cap_m: clearance cap (m).
        rules: smallest margins of the MPC's CoM rules.
        left_arena: vehicles whose CoM left the arena grown by the protection radius.
        max_tilt_deg: largest realized tilt of a body z axis (deg).
        max_commanded_tilt_deg: largest commanded tilt (deg).
        tilt_limit_deg: the MPC's tilt limit (deg).
        thrust_command_min_n: smallest commanded thrust magnitude (N).
        thrust_command_max_n: largest commanded thrust magnitude (N).
        realized_thrust_min_n: smallest realized total rotor thrust (N).
        realized_thrust_max_n: largest realized total rotor thrust (N).
        formation_rms_error_m: shape error RMS (m).
        tracking_rms_error_m: tracking error RMS (m).
        settle_s: start of the error scoring (s).
        vehicles: liveness per vehicle.
        planning: the MPCs' statistics.
        messages_sent: messages put on the bus.
        messages_lost: of which lost.
        wall_time_s: wall time of the periods, rendering excluded (s).
        real_time_factor: simulated s per wall s, or None.
    """

    scenario: str
    seed: int
    duration_s: float
    control_steps: int
    n_vehicles: int
    physics_step_s: float
    contacts: int
    contact_events: tuple[ContactRecord, ...]
    min_clearance_obstacle_m: float | None
    min_clearance_vehicles_m: float | None
    clearance_cap_m: float
    rules: RuleMargins
    left_arena: tuple[int, ...]
    max_tilt_deg: float | None
    max_commanded_tilt_deg: float | None
    tilt_limit_deg: float
    thrust_command_min_n: float | None
    thrust_command_max_n: float | None
    realized_thrust_min_n: float | None
    realized_thrust_max_n: float | None
    formation_rms_error_m: float | None
    tracking_rms_error_m: float | None
    settle_s: float
    vehicles: tuple[VehicleProgress, ...]
    planning: PlanningStats
    messages_sent: int
    messages_lost: int
    wall_time_s: float
    real_time_factor: float | None

    @property
    def reached(self) -> bool:
        """Whether every vehicle reached its final target."""
        return all(v.reached for v in self.vehicles)

    def as_dict(self) -> dict[str, Any]:
        """The JSON form: ``schema_version`` first, then every field (records as objects),
        plus the shortcuts ``deadline_misses``, ``recovery_periods`` and ``compute_ms``."""
        body = dataclasses.asdict(self)
        body["left_arena"] = list(self.left_arena)
        body["contact_events"] = list(body["contact_events"])
        body["vehicles"] = list(body["vehicles"])
        body["deadline_misses"] = self.planning.deadline_misses
        body["recovery_periods"] = self.planning.recovery_periods
        body["compute_ms"] = body["planning"]["compute_ms"]
        return {"schema_version": SCHEMA_VERSION, **body}
