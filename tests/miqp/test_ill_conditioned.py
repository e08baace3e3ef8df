"""Ill-conditioned costs (cond(P) 1e10-1e13): exact against Gurobi, where plain DAQP node and
leaf solves declared feasible problems infeasible and returned wrong optima."""

from __future__ import annotations

import numpy as np
import pytest
from miqp_cases import assert_matches_gurobi

from benchmarks.hostile_miqp import ill_conditioned
from mjformation.miqp import BranchAndBound
from mjformation.miqp.exact_qp import proximal
from mjformation.miqp.node_dense import DenseNodeQP
from mjformation.miqp.node_qp import NodeStatus

# Seeds on which plain DAQP failed (infeasible, no solution or a wrong optimum), and two on
# which it did not.
SEEDS = [94, 108, 112, 123, 172, 174, 236, 249, 262, 266, 0, 1]


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("node_solver", ["daqp", "osqp"])
def test_ill_conditioned_miqps_match_gurobi(seed: int, node_solver: str) -> None:
    assert_matches_gurobi(ill_conditioned(seed), BranchAndBound(node_solver=node_solver))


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
    prob = ill_conditioned(94)
    P, A = prob.P.toarray(), prob.A.toarray()
    assert proximal(P)
    qp = DenseNodeQP(P, prob.q, A)
    root = qp.solve(prob.l, prob.u, None, None)
    assert root.status is NodeStatus.SOLVED
    low = float(0.5 * root.x @ P @ root.x + prob.q @ root.x)
    again = qp.solve(prob.l, prob.u, None, root.y, cutoff=low - 1.0)
    assert again.status is NodeStatus.SOLVED
    assert qp._model.settings["fval_bound"] >= 1e30
