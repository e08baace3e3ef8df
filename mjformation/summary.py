"""A run's summary as typed records with a versioned JSON form.

:class:`RunSummary` is what :meth:`mjformation.sim.Simulation.record` returns (built by
:func:`summarize`), what the CLI prints and writes (``as_dict()``, JSON-serializable,
``schema_version`` first), and what a campaign row is built from. Units are in the field
names (``_m``, ``_s``, ``_deg``, ``_n``, ``_ms``).
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from mjformation.metrics import rms
from mjformation.mpc import SolveStats
from mjformation.progress import VehicleProgress, period_progress
from mjformation.rules import RuleMargins

if TYPE_CHECKING:
    from mjformation.sim import Simulation

SCHEMA_VERSION = 2
"""Version of :meth:`RunSummary.as_dict`'s layout; bumped on every incompatible change."""


@dataclass(frozen=True)
class Percentiles:
    """p50, p99 and max of a sample (nan when empty)."""

    p50: float
    p99: float
    max: float

    @classmethod
    def of(cls, values: NDArray[np.float64]) -> Percentiles:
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
        clock_enforced: whether solves stopped at that budget (``solver.deterministic`` off):
            then the budget is a deadline the run was given, and a miss makes it late.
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
    clock_enforced: bool
    compute_ms: Percentiles
    nodes_max: int
    max_tube_deviation_m: float


class PlanningTally:
    """Running counts of every vehicle-period's planning: constant memory per period (one
    float for its compute time), the rest counters."""

    def __init__(self) -> None:
        self.status: Counter[str] = Counter()
        self.source: Counter[str] = Counter()
        self.commit: Counter[str] = Counter()
        self.recovery = 0
        self.nodes_max = 0
        self.tube_max = 0.0
        self._times = np.zeros(1024)
        self._count = 0

    def add(self, stats: SolveStats) -> None:
        """Count one vehicle-period."""
        self.status[stats.status.value] += 1
        self.source[stats.source.value] += 1
        self.commit[stats.commit.value] += 1
        self.recovery += int(stats.recovery)
        self.nodes_max = max(self.nodes_max, stats.nodes)
        self.tube_max = max(self.tube_max, stats.tube_deviation_m)
        if self._count == self._times.size:
            self._times = np.concatenate([self._times, np.zeros_like(self._times)])
        self._times[self._count] = stats.compute_time_s
        self._count += 1

    def stats(self, budget_s: float, clock_enforced: bool) -> PlanningStats:
        """The statistics so far against the compute budget ``budget_s`` (s), enforced by the
        clock or not."""
        times = self._times[: self._count]
        return PlanningStats(
            periods=self._count,
            status_counts=dict(sorted(self.status.items())),
            source_counts=dict(sorted(self.source.items())),
            commit_counts=dict(sorted(self.commit.items())),
            recovery_periods=self.recovery,
            deadline_misses=int(np.count_nonzero(times > budget_s)),
            budget_s=budget_s,
            clock_enforced=clock_enforced,
            compute_ms=Percentiles.of(1e3 * times),
            nodes_max=self.nodes_max,
            max_tube_deviation_m=self.tube_max,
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


def summarize(sim: Simulation) -> RunSummary:
    """The summary of ``sim``'s run so far.

    Errors are RMS over vehicles and recorded states from ``settle_s`` on:
    ``tracking_rms_error_m`` of ``|r_i - target_i|``, ``formation_rms_error_m`` of the
    shape error (:meth:`~mjformation.simlog.SimLog.formation_error`). ``real_time_factor`` is
    simulated seconds per wall second of :meth:`~mjformation.sim.Simulation.step` (frame
    callbacks, i.e. rendering, excluded).
    """
    log = sim.log
    settled = log.time >= sim.scenario.settle_s
    duration = sim.k * sim.scenario.control_period
    cfg = sim.configs[0]
    return RunSummary(
        scenario=sim.scenario.name,
        seed=sim.seed,
        duration_s=duration,
        control_steps=sim.k,
        n_vehicles=sim.n,
        physics_step_s=sim.world.physics_step,
        contacts=sim.contacts.count,
        contact_events=tuple(
            ContactRecord(e.time, e.vehicle, e.other) for e in sim.contacts.events
        ),
        min_clearance_obstacle_m=_min(sim.recorder.extrema.clearance_obstacle),
        min_clearance_vehicles_m=_min(sim.recorder.extrema.clearance_vehicles),
        clearance_cap_m=sim.clearance_meter.distmax,
        rules=sim.rules.margins(),
        left_arena=tuple(int(i) for i in np.flatnonzero(sim.left_arena)),
        max_tilt_deg=_max(sim.recorder.extrema.tilt_deg),
        max_commanded_tilt_deg=_max(log.commanded_tilt_deg),
        tilt_limit_deg=cfg.tilt_max_deg,
        thrust_command_min_n=_min(log.commanded_thrust),
        thrust_command_max_n=_max(log.commanded_thrust),
        realized_thrust_min_n=_min(sim.realized_thrust_range[0]),
        realized_thrust_max_n=_max(sim.realized_thrust_range[1]),
        formation_rms_error_m=_finite(rms(log.formation_error()[settled])),
        tracking_rms_error_m=_finite(rms(log.tracking_error()[settled])),
        settle_s=sim.scenario.settle_s,
        vehicles=period_progress(
            log.time,
            log.tracking_error(),
            sim.log_every,
            sim.world.steps_per_period,
            sim.recorder.final,
        ),
        planning=sim.planning.stats(cfg.budget, not cfg.deterministic),
        messages_sent=sim.bus.sent,
        messages_lost=sim.bus.lost,
        wall_time_s=sim.wall_time_s,
        real_time_factor=duration / sim.wall_time_s if sim.wall_time_s > 0 else None,
    )


def _finite(value: float) -> float | None:
    """``value``, or None (JSON null) when it is nan (e.g. no state after ``settle_s``)."""
    return value if np.isfinite(value) else None


def _min(values: NDArray[np.float64]) -> float | None:
    finite = values[np.isfinite(values)]
    return float(finite.min()) if finite.size else None


def _max(values: NDArray[np.float64]) -> float | None:
    finite = values[np.isfinite(values)]
    return float(finite.max()) if finite.size else None
