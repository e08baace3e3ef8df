"""What branch-and-bound needs from a way of splitting a MIQP into nodes.

Two implementations: :class:`~mjformation.miqp.binary_space.BinarySpace` branches on single
binaries of the full MIQP; :class:`~mjformation.miqp.face_space.FaceSpace` branches on which
face of a big-M disjunction holds, over the condensed continuous QP. A node is described by an
integer ``decisions`` array (-1 = undecided); its relaxation is one QP on fixed matrices whose
row bounds change (DAQP or one OSQP bounds update).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from mjformation.miqp.dual_bound import LagrangianBound
from mjformation.miqp.exact_qp import ExactSolution
from mjformation.miqp.node_dense import DenseNodeQP
from mjformation.miqp.node_qp import NodeQP

Decisions = NDArray[np.int64]
#: A point of the searched problem (n,).
Point = NDArray[np.float64]
#: A node's children: each one's decisions and its bound increment.
Children = list[tuple[Decisions, float]]


@dataclass(frozen=True)
class Leaf:
    """An integer-feasible MIQP point, verified in the original rows.

    Attributes:
        x: (n,) point of the problem as given (a MIQP's continuous and binaries, or a
            disjunctive QP's x).
        objective: the problem's objective at ``x``.
        faces: (G,) chosen face index per disjunction (face branching), else None.
        root_optimal: whether the leaf's KKT point is also the root relaxation's (every row
            with a nonzero multiplier active at a bound the root has too), so that no point
            of the problem beats it.
    """

    x: NDArray[np.float64]
    objective: float
    faces: NDArray[np.int64] | None = None
    root_optimal: bool = False


class SearchSpace(Protocol):
    """Node relaxations, integer-feasibility detection, leaves and branching."""

    qp: NodeQP | DenseNodeQP
    proven_infeasible: bool  # the presolve proved that no point is feasible
    exact_iterations: int  # DAQP iterations of the exact leaf and node re-solves so far

    @property
    def bound(self) -> LagrangianBound:
        """The weak-duality bound of the node relaxations."""
        ...

    def root(self) -> Decisions:
        """Decisions of the root node (all undecided)."""
        ...

    def node_bounds(self, decisions: Decisions) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Row bounds ``l, u`` of the node's relaxation on ``qp``."""
        ...

    def is_complete(self, decisions: Decisions) -> bool:
        """Whether nothing is left undecided (the relaxation is the leaf QP)."""
        ...

    def candidate(self, x: NDArray[np.float64], decisions: Decisions) -> Decisions | None:
        """Complete decisions that the relaxed point ``x`` already satisfies, or None."""
        ...

    def rounded(self, x: NDArray[np.float64], decisions: Decisions) -> Decisions:
        """Complete decisions near the relaxed point ``x`` (rounding heuristic)."""
        ...

    def leaf(self, decisions: Decisions) -> Leaf | None:
        """Exact solve of the leaf QP of complete ``decisions``; None if it is infeasible.

        Raises:
            ExactSolveError: when the exact solve fails or its point is not feasible to the
                acceptance tolerance in the MIQP rows.
        """
        ...

    def exact_node(self, decisions: Decisions) -> ExactSolution | None:
        """High-accuracy solve of the node relaxation; None when it is infeasible.

        Raises:
            ExactSolveError: when the exact solver stops without an answer.
        """
        ...

    def branch(self, x: Point, decisions: Decisions, select: Point | None = None) -> Children:
        """Children covering the node, the one to dive into first, each with a valid bound
        increment over ``g(y)`` when ``x`` is the Lagrangian minimiser ``x(y)``; what is split
        is chosen at ``select`` (default ``x``): the node's primal point when the node solve was
        inexact, since ``x(y)`` of an inexact ``y`` can lie far from the node's optimum."""
        ...

    def decisions_of(self, x: NDArray[np.float64]) -> Decisions | None:
        """Complete decisions matching a full MIQP point, or None if it matches none."""
        ...

    def hinted(self) -> Decisions | None:
        """Complete decisions from the caller's face hint, or None when there is none."""
        ...
