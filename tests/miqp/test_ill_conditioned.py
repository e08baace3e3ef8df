"""Ill-conditioned costs (cond(P) 1e10-1e13): exact against Gurobi, where plain DAQP node and
leaf solves declared feasible problems infeasible and returned wrong optima."""

from __future__ import annotations

import numpy as np
import pytest
from miqp_cases import assert_matches_gurobi, gurobi_optimum

from benchmarks.hostile_miqp import ill_conditioned
from mjformation.miqp import MIQP, BranchAndBound, DisjunctiveQP, Status
from mjformation.miqp.exact_qp import PROX_EPS, proximal_eps
from mjformation.miqp.node_dense import DenseNodeQP
from mjformation.miqp.node_qp import NodeStatus

# Seeds on which plain DAQP failed (infeasible, no solution or a wrong optimum), and two on
# which it did not.
SEEDS = [94, 108, 112, 123, 172, 174, 236, 249, 262, 266, 0, 1]


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("node_solver", ["daqp", "osqp", "auto"])
def test_ill_conditioned_miqps_match_gurobi(seed: int, node_solver: str) -> None:
    assert_matches_gurobi(ill_conditioned(seed), BranchAndBound(node_solver=node_solver))


def test_proximal_eps_marks_ill_conditioned_costs_only() -> None:
    """The controller's Hessian class (cond 6e3) and the identity keep plain DAQP; cond 1e12
    and a singular cost take proximal-point iterations, with ``eps`` relative to ``P``'s
    largest entry (absolute for ``P = 0``)."""
    rng = np.random.default_rng(0)
    basis, _ = np.linalg.qr(rng.standard_normal((8, 8)))
    assert proximal_eps(np.eye(8)) is None
    assert proximal_eps(basis @ np.diag(np.logspace(0, -3.8, 8)) @ basis.T) is None
    ill = basis @ np.diag(np.logspace(0, -12, 8)) @ basis.T
    assert proximal_eps(ill) == PROX_EPS * np.max(np.abs(ill))
    assert proximal_eps(1e-4 * ill) == PROX_EPS * np.max(np.abs(1e-4 * ill))
    assert proximal_eps(np.diag([1.0, 0.0])) == PROX_EPS
    assert proximal_eps(np.zeros((2, 2))) == PROX_EPS


@pytest.mark.parametrize("seed", [2, 9, 14, 21, 26])
def test_a_small_cost_is_solved_to_the_gap(seed: int) -> None:
    """The same MIQPs with ``P`` and ``q`` scaled by 1e-4 (the same minimiser, objectives near
    1e-3), solved with no gap: the optimum is Gurobi's to 1e-9 (the solver's gap is relative
    to ``max(1, |objective|)``, so absolute here; an absolute proximal ``eps`` of 1e-6 stopped
    DAQP early on seed 9, 3.4e-8 above it, proven "optimal")."""
    prob = ill_conditioned(seed)
    small = MIQP(1e-4 * prob.P, 1e-4 * prob.q, prob.A, prob.l, prob.u, binary=prob.binary)
    best = gurobi_optimum(small)
    res = BranchAndBound(gap_tol=0.0, node_solver="daqp").solve(small)
    assert res.status is Status.OPTIMAL
    assert abs(res.objective - best) <= 1e-9


def test_no_cut_on_proximal_iterations() -> None:
    """DAQP's objective under proximal-point iterations bounds a subproblem, not the node, so
    DAQP gets no objective bound (DAQP 0.11 ignores one there, a later version might not):
    re-solved under a cutoff just above its optimum, the node is solved, not cut."""
    prob = ill_conditioned(94)
    P, A = prob.P.toarray(), prob.A.toarray()
    assert proximal_eps(P) is not None
    qp = DenseNodeQP(P, prob.q, A)
    root = qp.solve(prob.l, prob.u, None, None)
    assert root.status is NodeStatus.SOLVED
    optimum = float(0.5 * root.x @ P @ root.x + prob.q @ root.x)
    again = qp.solve(prob.l, prob.u, None, root.y, cutoff=optimum + 1e-3)
    assert again.status is NodeStatus.SOLVED
    assert qp._model.settings["fval_bound"] >= 1e30


@pytest.mark.parametrize("node_solver", ["daqp", "osqp"])
def test_a_singular_cost_disjunctive_qp(node_solver: str) -> None:
    """``min 1/2 x^2 - x - y`` over ``[-5, 5]^2`` with ``x >= 2`` or ``y >= 2``: ``P`` is
    singular, the optimum ``-5.5`` at ``(1, 5)`` (``y`` at its bound, the second face)."""
    qp = DisjunctiveQP(
        np.diag([1.0, 0.0]),
        np.array([-1.0, -1.0]),
        np.eye(2),
        np.full(2, -5.0),
        np.full(2, 5.0),
        np.eye(2),
        np.full(2, 2.0),
        np.full(2, np.inf),
        np.zeros(2, dtype=np.int64),
    )
    res = BranchAndBound(node_solver=node_solver).solve(qp)
    assert res.status is Status.OPTIMAL
    assert res.objective == pytest.approx(-5.5, abs=1e-9)
    assert res.x is not None and np.allclose(res.x, [1.0, 5.0], atol=1e-7)
