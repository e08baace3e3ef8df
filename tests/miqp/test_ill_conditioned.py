"""Ill-conditioned costs (cond(P) 1e10-1e13): exact against Gurobi, where plain DAQP node and
leaf solves declared feasible problems infeasible and returned wrong optima."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from miqp_cases import assert_matches_gurobi

from mjformation.miqp import MIQP, BranchAndBound
from mjformation.miqp.exact_qp import proximal
from mjformation.miqp.node_dense import DenseNodeQP
from mjformation.miqp.node_qp import NodeStatus


def _ill_conditioned(seed: int) -> MIQP:
    """Up to 5 binaries among 6-19 variables, random rows, a box; the cost's eigenvalues
    logspaced from 1 down to 1e-(6..14), or all 1 but two tiny ones."""
    rng = np.random.default_rng(10000 + seed)
    n = int(rng.integers(6, 20))
    p = int(rng.integers(1, min(6, n)))
    m = int(rng.integers(3, 15))
    basis, _ = np.linalg.qr(rng.standard_normal((n, n)))
    decades = rng.uniform(6.0, 14.0)
    if rng.uniform() < 0.5:
        eigenvalues = np.logspace(0.0, -decades, n)
    else:
        eigenvalues = np.concatenate([np.ones(n - 2), [10.0**-decades] * 2])
    P = basis @ np.diag(eigenvalues) @ basis.T
    P = 0.5 * (P + P.T)
    q = rng.standard_normal(n)
    A = np.vstack([rng.standard_normal((m, n)), np.eye(n)])
    l = np.concatenate([-rng.uniform(0.5, 2.0, m), np.full(n, -5.0)])
    u = np.concatenate([rng.uniform(0.5, 2.0, m), np.full(n, 5.0)])
    return MIQP(P, q, sp.csc_matrix(A), l, u, binary=np.arange(p))


# Seeds on which plain DAQP failed (infeasible, no solution or a wrong optimum), and two on
# which it did not.
SEEDS = [94, 108, 112, 123, 172, 174, 236, 249, 262, 266, 0, 1]


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("node_solver", ["daqp", "osqp"])
def test_ill_conditioned_miqps_match_gurobi(seed: int, node_solver: str) -> None:
    assert_matches_gurobi(_ill_conditioned(seed), BranchAndBound(node_solver=node_solver))


def test_proximal_marks_ill_conditioned_costs_only() -> None:
    """The controller's Hessian class (cond 6e3) and the identity keep plain DAQP; cond 1e12
    and a singular cost take proximal-point iterations."""
    rng = np.random.default_rng(0)
    basis, _ = np.linalg.qr(rng.standard_normal((8, 8)))
    assert not proximal(np.eye(8))
    assert not proximal(basis @ np.diag(np.logspace(0, -3.8, 8)) @ basis.T)
    assert proximal(basis @ np.diag(np.logspace(0, -12, 8)) @ basis.T)
    assert proximal(np.diag([1.0, 0.0]))


def test_no_cut_on_proximal_iterations() -> None:
    """DAQP's objective under proximal-point iterations bounds a subproblem, not the node, so
    DAQP gets no objective bound (DAQP 0.11 ignores one there, a later version might not):
    re-solved under a cutoff 1 below its optimum, the node is solved, not cut."""
    prob = _ill_conditioned(94)
    P, A = prob.P.toarray(), prob.A.toarray()
    assert proximal(P)
    qp = DenseNodeQP(P, prob.q, A)
    root = qp.solve(prob.l, prob.u, None, None)
    assert root.status is NodeStatus.SOLVED
    low = float(0.5 * root.x @ P @ root.x + prob.q @ root.x)
    again = qp.solve(prob.l, prob.u, None, root.y, cutoff=low - 1.0)
    assert again.status is NodeStatus.SOLVED
    assert qp._model.settings["fval_bound"] >= 1e30
