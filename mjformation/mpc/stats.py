"""What one period of a vehicle's MPC produced: where its command came from, what happened to
its commit slot, the planning statistics and the step's output."""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mjformation.miqp import Status
from mjformation.mpc.commitment import CommittedPlan

Array = NDArray[np.float64]


class PlanSource(enum.Enum):
    """Where the command of a period came from."""

    COMMITTED = "committed"
    """A new plan, committed this period."""
    TUBE = "tube"
    """The tube QP round the committed plan."""
    TUBE_WIDENED = "tube-widened"
    """The tube QP with a widened tube: the vehicle had left its tube (a recovery period)."""
    BRAKE = "brake"
    """No plan: braking within the thrust limits (a recovery period)."""


class CommitOutcome(enum.Enum):
    """What happened to the vehicle's chance to commit a new plan this period."""

    NOT_SLOT = "not-slot"
    COMMITTED = "committed"
    STALE = "stale"
    """A neighbour's latest message predates its last slot (a loss): no commit."""
    INFEASIBLE = "infeasible"
    NO_SOLUTION = "no-solution"
    """The solver stopped at its budget without a feasible point."""


@dataclass(frozen=True)
class SolveStats:
    """What one period's planning did.

    Attributes:
        status: status of the solve whose plan is flown (OPTIMAL also when the unconstrained
            minimizer was feasible; INFEASIBLE when braking).
        source: where the command came from.
        commit: the outcome of this period's commit slot.
        compute_time_s: wall time of the whole period's planning (s).
        solver_time_s: wall time inside the branch-and-bound (s), 0 when none ran.
        nodes: branch-and-bound nodes over the period's solves.
        qp_iterations: node QP iterations over the period's solves.
        objective: cost (65) of the flown plan (m^2).
        tube_deviation_m: largest per-axis distance of the measured position from the committed
            plan at this period (m).
    """

    status: Status
    source: PlanSource
    commit: CommitOutcome
    compute_time_s: float
    solver_time_s: float
    nodes: int
    qp_iterations: int
    objective: float
    tube_deviation_m: float

    @property
    def recovery(self) -> bool:
        """Whether the vehicle flew a recovery command (widened tube or braking)."""
        return self.source in (PlanSource.TUBE_WIDENED, PlanSource.BRAKE)


@dataclass(frozen=True)
class MPCStep:
    """One period's output.

    Attributes:
        u: commanded input ``u(k)`` (3,) (m/s^2), the paper's ``u = f/m - g e3``.
        thrust_vector: ``f = m (u + g e3)`` (3,) (N, world frame).
        predicted: (N+1, 3) the flown plan's positions at ``t + j Ts``, ``j = 0..N`` (m;
            read-only: on a commit it is the plan the neighbours are sent).
        committed: the committed plan after this period (what the vehicle broadcasts).
        stats: planning statistics.
        du: applied increment ``u(k) - u(k-1)`` (3,) (m/s^2).
    """

    u: Array
    thrust_vector: Array
    predicted: Array
    committed: CommittedPlan
    stats: SolveStats
    du: Array
