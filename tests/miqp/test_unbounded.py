"""An unbounded relaxation is UNBOUNDED only with a binary point; HiGHS decides
(:mod:`mjformation.miqp.unbounded`). The cost ``-x_0`` on a free, cost-free ``x_0`` makes every
relaxation unbounded; ``2 (b_1 + b_2) = 1`` leaves no binary point."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from mjformation.miqp import MIQP, BranchAndBound, Status, bnb
from mjformation.miqp.lp_feasibility import binary_point
from mjformation.miqp.unbounded import descent_ray, unbounded_status

_INF = np.inf
COMPILED = "goldfarb-idnani"


def _prob(parity: bool, cap: float = _INF) -> MIQP:
    """Variables ``x_0`` (free, cost ``-x_0``), ``x_1`` (cost ``x_1^2``), binaries 2, 3."""
    P = np.diag([0.0, 2.0, 0.0, 0.0])
    q = np.array([-1.0, 0.0, 0.5, 0.5])
    rows = [[1.0, 1.0, 0.0, 0.0]]  # x_0 + x_1 <= cap
    lower, upper = [-_INF], [cap]
    if parity:
        rows.append([0.0, 0.0, 2.0, 2.0])
        lower.append(1.0)
        upper.append(1.0)
    return MIQP(P, q, np.array(rows), np.array(lower), np.array(upper), binary=[2, 3])


@pytest.mark.parametrize("node_solver", ["auto", "osqp"])
def test_no_binary_point_is_infeasible_not_unbounded(node_solver: str) -> None:
    """The search used to answer UNBOUNDED at the root (20 of 150 fuzzed such MIQPs)."""
    res = BranchAndBound(node_solver=node_solver).solve(_prob(parity=True))
    assert res.status is Status.INFEASIBLE, res
    assert res.x is None and res.bound == _INF


@pytest.mark.parametrize("node_solver", ["auto", "osqp"])
def test_a_ray_and_a_binary_point_is_unbounded(node_solver: str) -> None:
    res = BranchAndBound(node_solver=node_solver).solve(_prob(parity=False))
    assert res.status is Status.UNBOUNDED, res
    assert res.bound == -_INF


def test_a_blocked_ray_is_no_descent() -> None:
    """With ``x_0 + x_1 <= 3`` the cost is bounded: optimum ``x = (3.5, -0.5)``, binaries 0,
    ``-3.5 + 0.25 = -3.25``; no proof either way is claimed."""
    prob = _prob(parity=False, cap=3.0)
    assert unbounded_status(prob) is None
    res = BranchAndBound().solve(prob)
    assert res.status is Status.OPTIMAL
    assert res.objective == pytest.approx(-3.25, abs=1e-6)
    assert unbounded_status(_prob(parity=True)) is Status.INFEASIBLE
    assert unbounded_status(_prob(parity=False)) is Status.UNBOUNDED


def test_highs_checks_have_a_budget() -> None:
    """A HiGHS check stops at its budget and proves nothing (a 60-binary equality knapsack
    with coefficients of 1e5-1e6 is not settled in 2 s); the budget is what is left of the
    solver's time_limit, else ten times the solve so far and at least 1 s."""
    rng = np.random.default_rng(3)
    a = rng.integers(10**5, 10**6, 60).astype(float) * 2
    target = float(np.floor(a.sum() / 2)) + 1.0
    knapsack = MIQP(np.eye(60), np.zeros(60), a[None, :], [target], [target], binary=range(60))
    start = time.perf_counter()
    assert binary_point(knapsack, 0.05) is None
    assert time.perf_counter() - start < 1.0
    now = time.perf_counter()
    assert BranchAndBound()._check_budget(now) == 1.0
    assert BranchAndBound()._check_budget(now - 2.0) == pytest.approx(20.0, rel=1e-3)
    assert BranchAndBound(time_limit=0.5)._check_budget(now - 1.0) == 1e-3
    assert BranchAndBound(time_limit=5.0)._check_budget(now - 1.0) == pytest.approx(4.0, rel=1e-3)


def test_a_bounded_semidefinite_cost_runs_on_daqp() -> None:
    """Semicontinuous variables (``L b <= x <= U b``, 86 variables, 34 binaries) with a cost
    singular on continuous variables: no descent ray, so every node QP is bounded below and
    DAQP's proximal iterations solve it (0.2 s). On OSQP nodes the bound stayed -inf and the
    search ran over 60 s; Gurobi's optimum 381.02142531283647."""
    d = np.load(Path(__file__).parent.parent / "data" / "miqp" / "semicont_indicator.npz")
    prob = MIQP(d["P"], d["q"], d["A"], d["l"], d["u"], binary=d["b"])
    assert descent_ray(prob) is False
    res = BranchAndBound(time_limit=20.0).solve(prob)
    assert res.status is Status.OPTIMAL and res.node_solver == "daqp"
    assert res.objective == pytest.approx(381.02142531283647, rel=1e-9)
    assert res.x is not None and prob.max_violation(res.x) <= 1e-6
    assert descent_ray(_prob(parity=False)) is True


@pytest.mark.parametrize(("name", "solver"), [("intenc_s1", COMPILED), ("intenc_s8", "daqp")])
def test_a_search_without_a_point_asks_highs(name: str, solver: str) -> None:
    """Integers encoded in binaries with a row ``z0 - z1 = 0.5`` (no binary point; every
    relaxation feasible): both searches enumerated for over 60 s (Gurobi's presolve proves it
    at once). With no incumbent after PROBE_COMPILED / PROBE_GENERAL nodes, HiGHS's MILP
    proves it: INFEASIBLE."""
    d = np.load(Path(__file__).parent.parent / "data" / "miqp" / f"parity_{name}.npz")
    prob = MIQP(d["P"], d["q"], d["A"], d["l"], d["u"], binary=d["b"])
    res = BranchAndBound(time_limit=20.0).solve(prob)
    assert res.status is Status.INFEASIBLE and res.node_solver == solver, res
    assert res.nodes == (bnb.PROBE_COMPILED if solver == COMPILED else bnb.PROBE_GENERAL)
