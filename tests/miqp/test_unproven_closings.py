"""Nodes closed without proof: a warm DAQP cut, a node our compiled solver calls infeasible on
a badly scaled MIQP. Each instance is one that gave a wrong answer (a worse point called
OPTIMAL, or a feasible MIQP called INFEASIBLE); the reference optima are Gurobi's (tolerances
1e-9, NumericFocus 3), its points checked in the rows to 1e-14."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mjformation.miqp import MIQP, BranchAndBound, Status
from mjformation.miqp.binary_space import BinarySpace
from mjformation.miqp.bnb import PROOF_SLACK, _status
from mjformation.miqp.lp_feasibility import rows_feasible
from mjformation.miqp.node_dense import DenseNodeQP
from mjformation.miqp.node_qp import NodeStatus

_DATA = Path(__file__).parent.parent / "data" / "miqp"


def _instance(name: str) -> MIQP:
    d = np.load(_DATA / f"{name}.npz")
    return MIQP(d["P"], d["q"], d["A"], d["l"], d["u"], binary=d["b"])


def _assert_optimum(prob: MIQP, reference: float, node_solver: str = "auto") -> None:
    res = BranchAndBound(node_solver=node_solver).solve(prob)
    assert res.status is Status.OPTIMAL, res
    assert res.objective == pytest.approx(reference, rel=1e-6, abs=1e-6)
    assert res.x is not None and prob.max_violation(res.x) <= 1e-6


def test_a_warm_cut_is_confirmed_cold() -> None:
    """Facility rows ``x_c <= 201 b`` (15 variables, 9 binaries): the child fixing binary 2,
    warm from its parent's working set, was CUT at every cutoff from -0.88 to -17 though its
    optimum is -17.66, and the search returned -0.88 as optimal."""
    prob = _instance("warm_cut_bigm")
    space = BinarySpace(prob, 1e-5, 1e-6, True)
    assert isinstance(space.qp, DenseNodeQP)
    parent = np.array([0, 0, -1, -1, -1, -1, -1, -1, -1])
    child = parent.copy()
    child[2] = 1
    first = space.qp.solve(*space.node_bounds(parent), None, None)
    optimum = space.qp.solve(*space.node_bounds(child), None, None)
    assert first.status is optimum.status is NodeStatus.SOLVED
    best = prob.objective(optimum.x)
    assert best == pytest.approx(-17.66230061827856, rel=1e-9)
    for cutoff in (-0.876877, -10.0, -17.0):  # all above the child's optimum: no cut
        warm = space.qp.solve(*space.node_bounds(child), first.x, first.y, cutoff=cutoff)
        assert warm.status is NodeStatus.SOLVED, (cutoff, warm.status)
    _assert_optimum(prob, -17.66230061827856)


def test_a_closing_without_proof_is_not_optimal() -> None:
    """An exhausted search whose bound stays below its incumbent is FEASIBLE with that gap;
    within the cutoff's rounding it is OPTIMAL."""
    assert _status(2.668, -2.031, True, 1e-6) == (Status.FEASIBLE, -2.031)
    ub = 10.0
    assert _status(ub, ub - 10.0 * (1e-6 + 0.5 * PROOF_SLACK), True, 1e-6)[0] is Status.OPTIMAL
    assert _status(ub, ub - 10.0 * (1e-6 + 2.0 * PROOF_SLACK), True, 1e-6)[0] is Status.FEASIBLE
    assert _status(ub, ub - 10.0 * 1e-6, False, 1e-6)[0] is Status.OPTIMAL
    assert _status(np.inf, -1.0, True, 1e-6) == (Status.INFEASIBLE, np.inf)


def test_the_compiled_search_hands_over_a_closing_without_proof() -> None:
    """``P`` a millionth of ``q``'s scale (6 variables, 5 binaries): the compiled search closed
    a node on a false infeasibility and ended with 2.67 and a bound of -2.03 (the optimum),
    which it called OPTIMAL; the general search takes over and finds the optimum."""
    _assert_optimum(_instance("unproven_close_psmall"), -2.0314600580571054)


def test_a_root_the_compiled_search_calls_infeasible_is_confirmed() -> None:
    """Boxes of 1e6-1e9 and ``P`` scaled by 1e-6 (17 variables, 4 binaries): the compiled
    search called the root relaxation infeasible; DAQP's root solve, the second opinion,
    finds it feasible and the search the optimum."""
    _assert_optimum(_instance("root_infeasible_bigbounds"), -32.52693636607169)


@pytest.mark.parametrize(
    ("name", "reference"),
    [
        # x_c <= M b with M = 8.2e7 (19 variables, 10 binaries): 8 nodes called infeasible,
        # the search returned -6.06 as OPTIMAL.
        ("false_infeasible_bigm", -11.386248040384173),
        # M = 7.4e6 (28 variables, 9 binaries): the MIQP was called INFEASIBLE.
        ("infeasible_claim_bigm", -22.338553192598994),
        # P a millionth of q's scale (19 variables, 13 binaries): called INFEASIBLE; with
        # HiGHS's check but the re-solve on the node workspace a leaf stayed unresolved.
        ("workspace_fails_psmall", -11.545559675391694),
        # Coefficients of 1e-12 to 1e-9 beside ones of order 1 (15 variables, 11 binaries):
        # DAQP called a leaf's equalities inconsistent (exit flag -6): NO_SOLUTION.
        ("inconsistent_claim_tinycoef", 7.313045419664336),
    ],
)
def test_daqp_infeasibility_needs_highs_agreement(name: str, reference: float) -> None:
    """DAQP called feasible nodes infeasible (HiGHS found points violating no row by more
    than 1e-12); a node of a user's MIQP is closed infeasible only when HiGHS proves it."""
    _assert_optimum(_instance(name), reference)


def test_the_compiled_search_hands_over_any_infeasibility() -> None:
    """Bounds up to 2e8 (19 variables, 9 binaries): the compiled search declared every node
    infeasible after 11 nodes; the general search finds the optimum."""
    _assert_optimum(_instance("deep_infeasible_bigbounds"), -33.061238169037985)


def test_rows_feasible_is_highs_answer() -> None:
    """Feasible and infeasible interval rows, absent bounds beyond 1e30."""
    A = np.array([[1.0, 1.0], [1.0, -1.0]])
    assert rows_feasible(A, np.array([1.0, -1e30]), np.array([2.0, 0.0]))
    assert not rows_feasible(
        np.vstack([A, [[1.0, 0.0]]]), np.array([1.0, -1.0, 5.0]), np.array([2.0, 1.0, 1e30])
    )


def test_osqp_nodes_exact_resolves_need_highs_agreement() -> None:
    """With OSQP nodes, a node is re-solved exactly (DAQP) before it is closed infeasible: on
    the facility MIQP with M = 7.4e6 that solve called a feasible node infeasible and the
    search answered INFEASIBLE."""
    _assert_optimum(_instance("infeasible_claim_bigm"), -22.338553192598994, "osqp")


def test_a_far_unconstrained_minimizer_leaves_the_compiled_search() -> None:
    """``P`` a millionth of ``q``'s scale (8 variables, 5 binaries): the unconstrained
    minimizer is 1.6e9 out against bounds of 10, and the compiled search called a point
    1.2e-6 (relative) above the optimum OPTIMAL; the general search finds the optimum."""
    prob = _instance("far_minimizer_psmall")
    _assert_optimum(prob, -1.6230342940225162)
    assert BranchAndBound().solve(prob).node_solver == "daqp"
