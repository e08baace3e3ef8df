"""Weak-duality bounds: valid for any dual vector, tight at the optimal one."""

from __future__ import annotations

import daqp
import numpy as np
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from miqp_cases import exact_qp

from mjformation.miqp.dual_bound import LagrangianBound

NO_BOX = np.full(4, -1, dtype=np.int64)


def _qp(seed: int, rank: int) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    L = rng.standard_normal((4, rank))
    P = L @ L.T
    q = rng.standard_normal(4)
    A = np.vstack([rng.standard_normal((5, 4)), np.eye(4)])  # variable bounds make it bounded
    x0 = rng.standard_normal(4)
    l = A @ x0 - rng.uniform(0.1, 1.0, 9)
    u = A @ x0 + rng.uniform(0.1, 1.0, 9)
    l[rng.random(9) < 0.3] = -np.inf
    l[5:] = np.where(np.isfinite(l[5:]), l[5:], -3.0)
    u[5:] = np.maximum(u[5:], 3.0)
    return P, q, A, l, u


@settings(max_examples=40, deadline=None, derandomize=True)
@given(st.integers(0, 10_000), st.integers(1, 4), st.floats(0.0, 2.0))
def test_bound_is_valid_for_any_dual_and_tight_at_the_optimum(
    seed: int, rank: int, noise: float
) -> None:
    """g(y*) equals the optimum (positive definite P) and g(y* + noise) never exceeds it,
    for singular P too (there against the objective of the regularised optimum, a feasible
    point, so an upper bound on the optimum)."""
    P, q, A, l, u = _qp(seed, rank)
    reg = 0.0 if rank == 4 else 1e-6
    sol = exact_qp(P + reg * np.eye(4), q, A, l, u)
    assert sol is not None
    opt = 0.5 * sol[1] @ P @ sol[1] + q @ sol[1]
    bound = LagrangianBound(sp.csc_matrix(P), q, sp.csc_matrix(A), NO_BOX)

    _, _, flag, info = daqp.solve(
        P + reg * np.eye(4),
        q,
        A,
        np.minimum(u, 1e30),
        np.maximum(l, -1e30),
        np.zeros(9, dtype=np.int32),
        primal_tol=1e-10,
    )
    assert flag == 1
    y = np.asarray(info["lam"])
    if rank == 4:
        assert abs(bound.evaluate(y, l, u) - opt) <= 1e-6 * max(1.0, abs(opt))
    rng = np.random.default_rng(seed + 1)
    perturbed = y + noise * rng.standard_normal(9)
    assert bound.evaluate(perturbed, l, u) <= opt + 1e-7 * max(1.0, abs(opt))


def test_cost_free_boxed_variables_are_minimised_over_their_box() -> None:
    """min -x1 + x0^2 s.t. 0 <= x1 <= 1 (box row), x0 free: optimum -1, and g(0) = -1 too."""
    P = sp.csc_matrix(np.diag([2.0, 0.0]))
    q = np.array([0.0, -1.0])
    A = sp.csc_matrix(np.array([[0.0, 1.0]]))
    bound = LagrangianBound(P, q, A, np.array([-1, 0]))
    assert bound.evaluate(np.zeros(1), np.array([0.0]), np.array([1.0])) == -1.0


def test_free_cost_free_variable_needs_a_zero_reduced_cost() -> None:
    """x1 has no cost and no box: the bound corrects y so that its reduced cost vanishes."""
    P = sp.csc_matrix(np.diag([2.0, 0.0]))
    q = np.array([0.0, 1.0])
    A = sp.csc_matrix(np.array([[0.0, 1.0], [1.0, 1.0]]))
    l, u = np.array([-2.0, -np.inf]), np.array([np.inf, np.inf])
    bound = LagrangianBound(P, q, A, np.array([-1, -1]))
    # optimum: x1 = -2 (lower bound, multiplier -1), x0 = 0: objective -2
    assert bound.evaluate(np.array([-1.0, 0.0]), l, u) == -2.0
    assert bound.evaluate(np.array([-0.5, 0.0]), l, u) <= -2.0


def test_farkas_bound_grows_on_infeasible_rows() -> None:
    """x0 >= 1 and x0 <= 0: along the certificate (-1, 1) the bound is huge."""
    P = sp.csc_matrix(np.eye(1))
    A = sp.csc_matrix(np.array([[1.0], [1.0]]))
    l, u = np.array([1.0, -np.inf]), np.array([np.inf, 0.0])
    bound = LagrangianBound(P, np.zeros(1), A, np.array([-1]))
    assert bound.farkas(np.array([-1.0, 1.0]), l, u) > 1e20
