"""OSQP node solves in the whitened cost: the same QP in ``z = R x`` (``P = R'R``), so the
same optimum, the same multipliers and a weak-duality bound as tight as the exact solve's."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from mjformation.miqp import node_qp
from mjformation.miqp.dual_bound import LagrangianBound
from mjformation.miqp.node_dense import DenseNodeQP
from mjformation.miqp.node_qp import NodeQP, NodeStatus


def _qp(seed: int, n: int = 12, m: int = 30) -> tuple[np.ndarray, ...]:
    """A QP whose cost has condition number 1e6 (as badly conditioned as the condensed MPC
    Hessian), random rows with ``-1 <= A x <= 1``."""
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
