"""Result of a MIQP solve: status, solution, bound and counters; never a silent None."""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


class Status(enum.Enum):
    """Outcome of a branch-and-bound solve."""

    OPTIMAL = "optimal"  # incumbent proven optimal within gap_tol
    FEASIBLE = "feasible"  # a limit was hit, or a node stayed unresolved; true gap given
    INFEASIBLE = "infeasible"  # no integer-feasible point exists
    NO_SOLUTION = "no_solution"  # a limit was hit (or a node unresolved) before any incumbent
    UNBOUNDED = "unbounded"  # a binary point exists and the cost falls without bound from it


@dataclass(frozen=True)
class MIQPResult:
    """What :meth:`BranchAndBound.solve` returns.

    Attributes:
        status: see :class:`Status`.
        x: best integer-feasible point, or None when status is INFEASIBLE / NO_SOLUTION.
        objective: objective at ``x`` (inf when there is none).
        bound: proven lower bound on the optimum (-inf when none).
        gap: relative gap ``(objective - bound) / max(1, |objective|)``; at most the solver's
            ``gap_tol`` when optimal, inf without an incumbent.
        nodes: branch-and-bound nodes whose QP was solved.
        qp_iterations: iterations of the node relaxation solves, of the kind ``node_solver``
            names: DAQP active-set iterations (working-set changes), OSQP ADMM iterations, or
            Goldfarb-Idnani steps (a constraint added or dropped) of the compiled search.
        solve_time: wall time of the solve (s).
        node_solver: which solver ran the node relaxations: "daqp", "osqp", or
            "goldfarb-idnani" (the compiled binary search,
            :mod:`mjformation.miqp.compiled_search`, whose leaves are its own nodes).
        leaf_iterations: DAQP active-set iterations of the exact solves (leaf QPs, and node
            re-solves when OSQP's answer did not settle a node).
        faces: for face branching, (G,) face index that holds per disjunction at ``x`` (a
            position among the disjunction's faces), else None.
    """

    status: Status
    x: NDArray[np.float64] | None
    objective: float
    bound: float
    gap: float
    nodes: int
    qp_iterations: int
    solve_time: float
    node_solver: str = "daqp"
    leaf_iterations: int = 0
    faces: NDArray[np.int64] | None = None
