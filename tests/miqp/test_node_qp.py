"""OSQP node solves in the whitened cost: the same QP in ``z = R x`` (``P = R'R``), so the
same optimum, the same multipliers and a weak-duality bound as tight as the exact solve's;
after an inexact node solve the search splits at the node's point."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from mjformation.miqp import MIQP, BranchAndBound, DisjunctiveQP, Status, node_qp
from mjformation.miqp.binary_space import BinarySpace
from mjformation.miqp.dual_bound import LagrangianBound
from mjformation.miqp.face_space import FaceSpace
from mjformation.miqp.node_dense import DenseNodeQP
from mjformation.miqp.node_qp import NodeQP, NodeStatus
from mjformation.mpc import MPCConfig, MPCController, NeighbourPlan
from mjformation.obstacles import Box


def _qp(seed: int, n: int = 12, m: int = 30) -> tuple[np.ndarray, ...]:
    """A QP whose cost has condition number 1e6 (the condensed MPC Hessian's is about 6e3),
    random rows with ``-1 <= A x <= 1``."""
    rng = np.random.default_rng(seed)
    basis, _ = np.linalg.qr(rng.standard_normal((n, n)))
    P = basis @ np.diag(np.logspace(0.0, 6.0, n)) @ basis.T
    P = 0.5 * (P + P.T)
    return P, 10.0 * rng.standard_normal(n), rng.standard_normal((m, n)), -np.ones(m), np.ones(m)


def _node(P: np.ndarray, q: np.ndarray, A: np.ndarray, l: np.ndarray, u: np.ndarray) -> NodeQP:
    return NodeQP(sp.csc_matrix(P), q, sp.csc_matrix(A), l, u)


@pytest.mark.parametrize("seed", range(5))
def test_whitened_solve_gives_the_qp_s_optimum_and_multipliers(seed: int) -> None:
    """x within 1e-9 of DAQP's exact optimum (OSQP polishes its answer), and the dual bound
    of its y within 1e-9 of the optimum, never above it by more than rounding."""
    P, q, A, l, u = _qp(seed)
    exact = DenseNodeQP(P, q, A).exact(l, u)
    assert exact is not None
    qp = _node(P, q, A, l, u)
    assert qp.whitened
    sol = qp.solve(l, u, None, None)
    assert sol.status is NodeStatus.SOLVED
    assert np.max(np.abs(sol.x - exact.x)) <= 1e-9 * max(1.0, float(np.max(np.abs(exact.x))))
    bound = LagrangianBound(P, q, A, np.full(P.shape[0], -1, dtype=np.int64)).evaluate(sol.y, l, u)
    scale = max(1.0, abs(exact.objective))
    assert exact.objective - 1e-9 * scale <= bound <= exact.objective + 1e-11 * scale


@pytest.mark.parametrize("seed", range(3))
def test_a_warm_start_at_the_optimum_ends_at_the_first_check(seed: int) -> None:
    """The warm start is mapped into z: started at the optimum, OSQP stops at its first
    termination check (``check_termination`` iterations)."""
    P, q, A, l, u = _qp(seed)
    exact = DenseNodeQP(P, q, A).exact(l, u)
    assert exact is not None
    sol = _node(P, q, A, l, u).solve(l, u, exact.x, exact.y)
    assert sol.status is NodeStatus.SOLVED
    assert sol.iterations == node_qp.OSQP_SETTINGS["check_termination"]


def test_semidefinite_or_large_costs_are_solved_as_given() -> None:
    """No Cholesky factor (a variable without cost) or more than WHITEN_MAX_VARS variables:
    OSQP gets the QP as given, at its own tolerance."""
    P, q, A, l, u = _qp(0)
    P[0, :] = P[:, 0] = 0.0
    qp = _node(P, q, A, l, u)
    assert not qp.whitened
    sol = qp.solve(l, u, None, None)
    assert sol.status is NodeStatus.SOLVED
    assert np.max(A @ sol.x - u) <= 1e-5 and np.min(A @ sol.x - l) >= -1e-5
    n = node_qp.WHITEN_MAX_VARS + 1
    rng = np.random.default_rng(1)
    big = _node(np.eye(n), rng.standard_normal(n), np.eye(n)[:3], -np.ones(3), np.ones(3))
    assert not big.whitened
    sol = big.solve(-np.ones(3), np.ones(3), None, None)
    assert sol.status is NodeStatus.SOLVED


def _two_points_two_boxes() -> FaceSpace:
    """Two free points in the plane, one box each (groups 0 and 1, four faces each)."""
    F, fl, fu, group = [], [], [], []
    for g, centre in enumerate((np.array([0.0, 0.0]), np.array([5.0, 0.0]))):
        for d in range(2):
            row = np.zeros(4)
            row[2 * g + d] = 1.0
            F += [row, row]
            fl += [centre[d] + 1.0, -np.inf]
            fu += [np.inf, centre[d] - 1.0]
            group += [g, g]
    qp = DisjunctiveQP(
        np.eye(4), np.zeros(4), np.eye(4), np.full(4, -9.0), np.full(4, 9.0), F, fl, fu, group
    )
    return FaceSpace(qp, np.full(2, -1, dtype=np.int64), 1e-5, 1e-6, dense_nodes=True)


def test_face_branching_splits_at_select_with_the_increments_at_x() -> None:
    """x lies deep in box 0 and on box 1's edge, select the other way round: the split is
    box 1's group (deepest at select), each child's increment is its face's at x."""
    space = _two_points_two_boxes()
    x = np.array([0.0, 0.1, 5.9, 0.0])  # deep in box 0, 0.1 inside box 1
    select = np.array([0.9, 0.0, 5.0, 0.0])
    root = space.root()
    assert all(np.array_equal(np.flatnonzero(c >= 0), [0]) for c, _ in space.branch(x, root))
    children = space.branch(x, root, select)
    assert all(np.array_equal(np.flatnonzero(c >= 0), [1]) for c, _ in children)
    # Box 1's faces at x: x1 >= 6 violated by 0.1, x1 <= 4 by 1.9, y1 >= 1 and <= -1 by 1.
    # Increments delta^2 / (2 d'P^-1 d) with d'P^-1 d = 1: 0.005, 0.5, 0.5, 1.805.
    assert sorted(g for _, g in children) == pytest.approx([0.005, 0.5, 0.5, 1.805])


def test_binary_branching_splits_the_most_fractional_binary_at_select() -> None:
    """BinarySpace: the binary split is the most fractional at select, not at x."""
    prob = MIQP(sp.eye(3), np.zeros(3), sp.eye(3), -np.ones(3), np.ones(3), binary=[0, 1])
    space = BinarySpace(prob, 1e-6, 1e-6, dense_nodes=True)
    x, select = np.array([0.5, 0.9, 0.0]), np.array([0.9, 0.5, 0.0])
    assert [int(np.flatnonzero(c >= 0)[0]) for c, _ in space.branch(x, space.root())] == [0, 0]
    children = space.branch(x, space.root(), select)
    assert [int(np.flatnonzero(c >= 0)[0]) for c, _ in children] == [1, 1]
    assert [int(c[1]) for c, _ in children] == [0, 1]  # select's nearer value first (0.5 -> 0)


@pytest.mark.parametrize("x0", [-1.4, -1.2, -1.0])
def test_osqp_nodes_search_about_as_daqp_nodes_on_an_mpc_miqp(x0: float) -> None:
    """A full-size commit MIQP (N = 70, a box ahead and a neighbour crossing): on OSQP nodes
    the search splits at the node's point (its ``x(y)`` lies far from the node's optimum), so
    it is optimal with DAQP's objective in at most twice DAQP's nodes (5 against 5 at
    x0 = -1.0; choosing at ``x(y)`` took 51)."""
    box = Box("obstacle", np.array([-0.5, -0.5, 1.0]), np.array([0.5, 0.5, 3.0]))
    ctrl = MPCController(MPCConfig(), [box], 0)
    start = np.array([x0, 0.1, 2.0])
    ctrl.reset(start, np.zeros(3))
    ref = np.tile([3.0, 0.0, 2.0], (ctrl.config.N, 1))
    crossing = np.linspace([0.0, -2.0, 2.1], [0.0, 2.0, 2.1], ctrl.config.N + 1)
    prob = ctrl.problem(0.0, start, np.zeros(3), ref, [NeighbourPlan(1, 0.0, crossing)])
    qp, hint, incumbent = prob.disjunctive
    runs = {
        v: BranchAndBound(node_solver=v).solve(qp, incumbent=incumbent, face_hint=hint)
        for v in ("daqp", "osqp")
    }
    assert runs["daqp"].status is runs["osqp"].status is Status.OPTIMAL
    assert runs["osqp"].node_solver == "osqp"
    assert runs["osqp"].objective == pytest.approx(runs["daqp"].objective, rel=1e-9)
    assert runs["osqp"].nodes <= 2 * runs["daqp"].nodes
