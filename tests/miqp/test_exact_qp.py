"""Exact solves with more equality rows than variables: DAQP solves consistent dependent sets
itself and refuses inconsistent ones (exit flag -6), which are then proven infeasible."""

from __future__ import annotations

import numpy as np
import pytest

from mjformation.miqp import BranchAndBound, DisjunctiveQP, Status
from mjformation.miqp.exact_qp import solve_exact

_ROWS = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])  # x = 1, y = 1 and x + y = c


def test_dependent_equalities_are_solved() -> None:
    """x = 1, y = 1, x + y = 2: consistent, one row implied (DAQP takes it); the point
    (1, 1)."""
    b = np.array([1.0, 1.0, 2.0])
    sol = solve_exact(np.eye(2), np.zeros(2), _ROWS, b, b)
    assert sol is not None
    assert np.allclose(sol.x, [1.0, 1.0], atol=1e-12)
    assert sol.objective == pytest.approx(1.0, abs=1e-12)


def test_inconsistent_equalities_are_infeasible() -> None:
    """x = 1, y = 1, x + y = 3: no point, so None (infeasible), not an error."""
    b = np.array([1.0, 1.0, 3.0])
    assert solve_exact(np.eye(2), np.zeros(2), _ROWS, b, b) is None


@pytest.mark.parametrize("node_solver", ["daqp", "osqp"])
def test_a_disjunctive_qp_whose_leaves_are_overdetermined_is_proven_infeasible(
    node_solver: str,
) -> None:
    """Plain rows x = 1, y = 1; one group of two equality faces, x + y = 3 or x - y = 1,
    neither of which meets them: every leaf is three equalities in two variables, and the
    search proves the problem infeasible on both node solvers (OSQP's leaves ended
    NO_SOLUTION on DAQP's exit flag -6)."""
    qp = DisjunctiveQP(
        np.eye(2),
        np.zeros(2),
        np.eye(2),
        np.ones(2),
        np.ones(2),
        np.array([[1.0, 1.0], [1.0, -1.0]]),
        np.array([3.0, 1.0]),
        np.array([3.0, 1.0]),
        np.zeros(2, dtype=np.int64),
    )
    assert BranchAndBound(node_solver=node_solver).solve(qp).status is Status.INFEASIBLE
