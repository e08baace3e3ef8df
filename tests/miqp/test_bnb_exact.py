"""Issue 4, criterion 1: exactness against brute-force enumeration (hypothesis)."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from miqp_cases import brute_force, random_miqp

from mjformation.miqp import BranchAndBound, Status

REL = 1e-6
FEAS = 1e-6

problems = st.builds(
    random_miqp,
    seed=st.integers(0, 2**31 - 1),
    n_bin=st.integers(1, 10),
    n_cont=st.integers(0, 5),
    m=st.integers(1, 8),
    equality_rows=st.integers(0, 1),
    infinite_bounds=st.booleans(),
    psd_only=st.booleans(),
)
SETTINGS = settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)


@SETTINGS
@given(problems)
def test_objective_equals_brute_force(prob) -> None:  # type: ignore[no-untyped-def]
    """OPTIMAL with the enumerated optimum to 1e-6 relative, or INFEASIBLE when it is; with
    every node solver (OSQP, DAQP, and "auto": the compiled Goldfarb-Idnani search where
    the cost is definite)."""
    best = brute_force(prob)
    for node_solver in ("osqp", "daqp", "auto"):
        _check_optimal(prob, best, BranchAndBound(node_solver=node_solver).solve(prob))


def _check_optimal(prob, best: float, res) -> None:  # type: ignore[no-untyped-def]
    """``res`` is the exact answer for ``prob`` whose enumerated optimum is ``best``."""
    if best == -np.inf:
        assert res.status is Status.UNBOUNDED and res.x is None
        return
    if np.isinf(best):
        assert res.status is Status.INFEASIBLE
        assert res.x is None and res.bound == np.inf
        return
    assert res.status is Status.OPTIMAL
    assert res.x is not None and prob.max_violation(res.x) <= FEAS
    assert abs(res.objective - best) <= REL * max(1.0, abs(best))
    assert abs(res.objective - prob.objective(res.x)) <= 1e-12 * max(1.0, abs(best))
    assert res.bound <= best + REL * max(1.0, abs(best))
    assert res.gap <= 1e-6


@SETTINGS
@given(problems, st.integers(1, 4))
def test_node_limit_returns_feasible_incumbent_and_true_gap(prob, limit: int) -> None:  # type: ignore[no-untyped-def]
    """A node limit yields a feasible incumbent whose gap brackets the true optimum."""
    best = brute_force(prob)
    for node_solver in ("osqp", "daqp", "auto"):
        _check_limited(
            prob, best, limit, BranchAndBound(node_limit=limit, node_solver=node_solver).solve(prob)
        )


def _check_limited(prob, best: float, limit: int, res) -> None:  # type: ignore[no-untyped-def]
    """``res`` (node limit ``limit``) is honest about ``prob`` whose optimum is ``best``."""
    assert res.nodes <= limit
    if best == -np.inf:
        assert res.status is Status.UNBOUNDED  # the root relaxation is unbounded too
        return
    if res.status is Status.INFEASIBLE:
        assert np.isinf(best)
        return
    assert res.bound <= best + REL * max(1.0, abs(best))  # a valid lower bound
    if res.status is Status.NO_SOLUTION:
        assert res.x is None and res.gap == np.inf
        return
    assert res.status in (Status.FEASIBLE, Status.OPTIMAL)
    assert res.x is not None and prob.max_violation(res.x) <= FEAS
    assert res.objective >= best - REL * max(1.0, abs(best))
    expected_gap = max(0.0, res.objective - res.bound) / max(1.0, abs(res.objective))
    assert abs(res.gap - expected_gap) <= 1e-12
    if res.status is Status.OPTIMAL:
        assert abs(res.objective - best) <= REL * max(1.0, abs(best))


def test_time_limit_returns_feasible_with_gap() -> None:
    """A time limit far below the solve time stops the search with an honest answer."""
    prob = random_miqp(7, n_bin=24, n_cont=20, m=30, infinite_bounds=False)
    full = BranchAndBound().solve(prob)
    assert full.status is Status.OPTIMAL
    res = BranchAndBound(time_limit=1e-3).solve(prob)
    assert res.status in (Status.FEASIBLE, Status.NO_SOLUTION, Status.OPTIMAL)
    assert res.bound <= full.objective + REL * max(1.0, abs(full.objective))
    if res.status is Status.FEASIBLE:
        assert res.x is not None and prob.max_violation(res.x) <= FEAS
        assert res.objective >= full.objective - REL * max(1.0, abs(full.objective))
        assert res.gap == max(0.0, res.objective - res.bound) / max(1.0, abs(res.objective))


def test_same_input_same_output() -> None:
    """Deterministic: identical node counts, iterations and solutions on repeat."""
    prob = random_miqp(3, n_bin=10, n_cont=5, m=8)
    a = BranchAndBound().solve(prob)
    b = BranchAndBound().solve(prob)
    assert (a.status, a.nodes, a.qp_iterations, a.objective) == (
        b.status,
        b.nodes,
        b.qp_iterations,
        b.objective,
    )
    assert a.x is not None and b.x is not None and np.array_equal(a.x, b.x)
