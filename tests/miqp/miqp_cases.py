"""Test problems and an independent exact reference for the MIQP tests.

The reference enumerates every binary assignment and solves each continuous QP with DAQP,
then *verifies* the KKT conditions of the answer (stationarity, primal and dual feasibility,
complementarity) to tight tolerances; infeasible leaves are confirmed by an LP (HiGHS). So the
brute-force optimum does not rest on trusting any solver's status.
"""

from __future__ import annotations

import itertools

import daqp
import numpy as np
import scipy.optimize as so

from benchmarks.reference_solvers import solve_gurobi
from mjformation.miqp import MIQP, BranchAndBound, Disjunction, Status

KKT_TOL = 1e-7


def random_miqp(
    seed: int,
    n_bin: int,
    n_cont: int,
    m: int,
    equality_rows: int = 0,
    infinite_bounds: bool = True,
    psd_only: bool = False,
) -> MIQP:
    """Random MIQP: binaries first; rows with random (possibly infinite) bounds."""
    rng = np.random.default_rng(seed)
    n = n_bin + n_cont
    L = rng.standard_normal((n, n))
    if psd_only:
        L[:, : max(1, n // 2)] = 0.0  # rank-deficient cost
    P = L @ L.T + (0.0 if psd_only else 0.1) * np.eye(n)
    q = rng.standard_normal(n) * 3.0
    A = rng.standard_normal((m + equality_rows, n)) * (rng.random((m + equality_rows, n)) < 0.7)
    center = A @ np.concatenate([rng.integers(0, 2, n_bin), rng.standard_normal(n_cont)])
    width = rng.uniform(-0.5, 2.0, m + equality_rows)
    l = center - width + rng.standard_normal(m + equality_rows)
    u = l + np.abs(rng.standard_normal(m + equality_rows)) * 2.0
    if infinite_bounds:
        l[rng.random(l.size) < 0.2] = -np.inf
        u[rng.random(u.size) < 0.2] = np.inf
    u[m:] = l[m:] = np.where(np.isfinite(l[m:]), l[m:], 0.0)
    return MIQP(P, q, A, l, u, binary=np.arange(n_bin))


def exact_qp(
    P: np.ndarray, q: np.ndarray, A: np.ndarray, l: np.ndarray, u: np.ndarray
) -> tuple[float, np.ndarray] | None:
    """Verified exact optimum of a convex QP (objective, x); None when infeasible (LP-proven)."""
    n = q.size
    if A.shape[0] == 0:
        A = np.zeros((0, n))
    if n == 0:
        return (0.0, np.zeros(0)) if np.all(l <= 1e-12) and np.all(u >= -1e-12) else None
    sense = np.where(l == u, 5, 0).astype(np.int32)
    # eps_prox < 0: DAQP regularises (proximal iterations, exact at convergence) only when P
    # is singular; the KKT checks below verify the answer either way.
    x, _, flag, info = daqp.solve(
        P, q, A, np.minimum(u, 1e30), np.maximum(l, -1e30), sense, primal_tol=1e-10, eps_prox=-1.0
    )
    if flag == -1:
        assert not lp_feasible(A, l, u), "DAQP says infeasible, the LP finds a point"
        return None
    if flag == -3:  # unbounded below (DAQP's verdict; the LP confirms the rows have a point)
        assert lp_feasible(A, l, u), "DAQP says unbounded, the LP finds no point"
        return -np.inf, np.full(n, np.nan)
    assert flag == 1, f"reference DAQP exit flag {flag}"
    lam = np.asarray(info["lam"])
    scale = 1.0 + np.max(np.abs(q), initial=0.0)
    ax = A @ x
    assert np.max(np.abs(P @ x + q + A.T @ lam), initial=0.0) <= KKT_TOL * scale
    assert np.all(ax >= l - 1e-8) and np.all(ax <= u + 1e-8)
    assert np.all(np.isfinite(u[lam > 0])) and np.all(np.isfinite(l[lam < 0]))
    assert np.all(np.abs(np.where(lam > 0, np.minimum(u, 1e30) - ax, 0.0) * lam) <= KKT_TOL * scale)
    assert np.all(
        np.abs(np.where(lam < 0, ax - np.maximum(l, -1e30), 0.0) * lam) <= KKT_TOL * scale
    )
    return float(0.5 * x @ P @ x + q @ x), x


def lp_feasible(A: np.ndarray, l: np.ndarray, u: np.ndarray) -> bool:
    """Whether ``l <= A x <= u`` has a point (HiGHS)."""
    hi, lo = np.isfinite(u), np.isfinite(l)
    a_ub = np.vstack([A[hi], -A[lo]])
    b_ub = np.concatenate([u[hi], -l[lo]])
    res = so.linprog(np.zeros(A.shape[1]), A_ub=a_ub, b_ub=b_ub, bounds=(None, None))
    return bool(res.status == 0)


def brute_force(prob: MIQP) -> float:
    """Optimum by enumeration of all binary assignments; inf when infeasible, -inf when
    unbounded."""
    P, A = prob.P.toarray(), prob.A.toarray()
    B = prob.binary
    C = np.setdiff1d(np.arange(prob.n), B)
    best = np.inf
    for bits in itertools.product((0.0, 1.0), repeat=B.size):
        b = np.array(bits)
        shift = A[:, B] @ b
        sol = exact_qp(
            P[np.ix_(C, C)],
            prob.q[C] + P[np.ix_(C, B)] @ b,
            A[:, C],
            prob.l - shift,
            prob.u - shift,
        )
        if sol is not None:
            best = min(best, sol[0] + 0.5 * b @ P[np.ix_(B, B)] @ b + prob.q[B] @ b)
    return best  # -inf when some assignment's QP is unbounded


def obstacle_miqp(seed: int, points: int, boxes: int, dim: int = 2, big_m: float = 20.0) -> MIQP:
    """Points in the plane (or space) pulled to targets, kept out of boxes by big-M rows.

    Per point and box a disjunction of ``2 dim`` faces ``x_d + M b >= U_d`` /
    ``x_d - M b <= L_d`` with the cardinality row ``sum b <= 2 dim - 1``, as the MPC builds
    them; points are coupled by a smoothness cost and kept in ``[-5, 5]``.
    """
    rng = np.random.default_rng(seed)
    n_c = points * dim
    n = n_c + boxes * points * 2 * dim
    target = rng.uniform(-3.0, 3.0, n_c)
    P = np.zeros((n, n))
    P[:n_c, :n_c] = 2.0 * np.eye(n_c)
    for t in range(points - 1):
        for d in range(dim):
            i, j = t * dim + d, (t + 1) * dim + d
            P[np.ix_([i, j], [i, j])] += np.array([[1.0, -1.0], [-1.0, 1.0]])
    q = np.zeros(n)
    q[:n_c] = -2.0 * target
    rows, lo, hi, disjunctions = [], [], [], []
    col = n_c
    for _ in range(boxes):
        c, h = rng.uniform(-2.0, 2.0, dim), rng.uniform(0.3, 1.0, dim)
        for t in range(points):
            bins, faces = [], []
            for d in range(dim):
                for sign, bound in ((1.0, c[d] + h[d]), (-1.0, c[d] - h[d])):
                    row = np.zeros(n)
                    row[t * dim + d] = 1.0
                    row[col] = sign * big_m
                    rows.append(row)
                    lo.append(bound if sign > 0 else -np.inf)
                    hi.append(np.inf if sign > 0 else bound)
                    bins.append(col)
                    faces.append(len(rows) - 1)
                    col += 1
            row = np.zeros(n)
            row[bins] = 1.0
            rows.append(row)
            lo.append(-np.inf)
            hi.append(len(bins) - 1.0)
            disjunctions.append(Disjunction(np.array(bins), np.array(faces)))
    for j in range(n_c):
        row = np.zeros(n)
        row[j] = 1.0
        rows.append(row)
        lo.append(-5.0)
        hi.append(5.0)
    return MIQP(
        P, q, np.array(rows), np.array(lo), np.array(hi), np.arange(n_c, n), tuple(disjunctions)
    )


#: Gurobi as an oracle: its tolerances at their tightest.
ORACLE = {"OptimalityTol": 1e-9, "FeasibilityTol": 1e-9, "BarConvTol": 1e-12}


def gurobi_optimum(prob: MIQP) -> float:
    """Gurobi's proven optimum (gap 1e-9, :data:`ORACLE` tolerances), inf when it proves
    the problem infeasible."""
    ref = solve_gurobi(prob, 1e-9, 60.0, ORACLE)
    if ref.infeasible:
        return np.inf
    assert ref.optimal, "Gurobi did not prove optimality"
    return ref.objective


def assert_matches_gurobi(prob: MIQP, solver: BranchAndBound) -> None:
    """``solver`` proves ``prob`` optimal at a point feasible to 1e-6 with Gurobi's optimum
    (1e-6 relative)."""
    best = gurobi_optimum(prob)
    res = solver.solve(prob)
    assert res.status is Status.OPTIMAL
    assert res.x is not None and prob.max_violation(res.x) <= 1e-6
    assert abs(res.objective - best) <= 1e-6 * max(1.0, abs(best))
