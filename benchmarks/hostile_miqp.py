"""Benchmark 3: MIQPs written to be hard on a solver's numerics, ours against Gurobi.

Ten classes of small random MIQPs (4-48 variables), each meant to break something: costs with
condition numbers up to 1e14, big-M link rows ``x <= M b`` with M up to 1e9, no cost at all
(MILPs), low-rank costs, rows and columns scaled over eight decades, duplicated and equality
rows, cardinality-constrained portfolios, binary QPs and integer-infeasible problems. Every
instance is solved by ours (auto, and forced "osqp" as a column), BnB-DAQP and Gurobi
(integrality tolerance 1e-9); the table reports the objective agreement with each (1e-6
relative, over the instances both solved; those we prove infeasible are counted apart, each
reference's confirmations in the JSON summary, in the table where a class has only those) and
the time ratio ours / that solver. Seeded: every run solves the same instances.

    .venv/bin/python -m benchmarks.hostile_miqp            # 30 instances per class
    .venv/bin/python -m benchmarks.hostile_miqp --quick    # 8
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from benchmarks.reference_solvers import ours, solve_bnb_daqp, solve_gurobi
from benchmarks.report import Row, arguments, report
from mjformation.miqp import MIQP, BranchAndBound

GAP = 1e-6
TIME_LIMIT = 60.0
RESULTS = Path(__file__).parent / "results" / "hostile_miqp.json"


def _box(A: np.ndarray, l: np.ndarray, u: np.ndarray, width: float) -> tuple[np.ndarray, ...]:
    """The rows with ``-width <= x <= width`` appended."""
    n = A.shape[1]
    return np.vstack([A, np.eye(n)]), np.r_[l, np.full(n, -width)], np.r_[u, np.full(n, width)]


def _random_rows(rng: np.random.Generator, m: int, n: int) -> tuple[np.ndarray, ...]:
    """``m`` standard normal rows on ``n`` variables, ``-U[0.5, 2] <= A x <= U[0.5, 2]``."""
    return rng.standard_normal((m, n)), -rng.uniform(0.5, 2.0, m), rng.uniform(0.5, 2.0, m)


def ill_conditioned(seed: int) -> MIQP:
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
    A, l, u = _box(*_random_rows(rng, m, n), 5.0)
    return MIQP(P, q, sp.csc_matrix(A), l, u, binary=np.arange(p))


def facility(seed: int, decades: tuple[float, float] = (1.0, 6.0), stream: int = 631) -> MIQP:
    """1-7 binaries ``b`` (opening costs) among 5-19 variables; each continuous ``x_c`` (a
    profit ``1/2 d x_c^2 - r x_c``) is allowed only where its binary is open,
    ``x_c - M b_(c mod p) <= 0``, M = 10^U(decades); random rows and a box. ``stream`` keeps
    the instances of different ``decades`` apart."""
    rng = np.random.default_rng([stream, seed])
    n = int(rng.integers(5, 20))
    p = int(rng.integers(1, min(8, n)))
    m = int(rng.integers(2, 15))
    nc = n - p
    P = np.diag(np.concatenate([np.zeros(p), rng.uniform(0.1, 2.0, nc)]))
    q = np.concatenate([rng.uniform(0.5, 3.0, p), -rng.uniform(1.0, 5.0, nc)])
    big = 10.0 ** rng.uniform(*decades)
    link = np.zeros((nc, n))
    link[np.arange(nc), p + np.arange(nc)] = 1.0
    link[np.arange(nc), np.arange(nc) % p] = -big
    rows, lo, hi = _random_rows(rng, m, n)
    A, l, u = _box(
        np.vstack([rows, link]), np.r_[lo, np.full(nc, -np.inf)], np.r_[hi, np.zeros(nc)], 10.0
    )
    return MIQP(P, q, sp.csc_matrix(A), l, u, binary=np.arange(p))


def _generic(seed: int, kind: str) -> MIQP:
    """5-19 variables with 1-7 binaries, random rows and a box, and a cost or rows of
    ``kind``: "milp" (no cost), "low-rank" (rank n/3), "scaled" (rows and columns scaled by
    10^U(-4, 4) and 10^U(-2, 2)), "duplicates" (rows repeated, one an equality)."""
    rng = np.random.default_rng([sum(map(ord, kind)), seed])
    n = int(rng.integers(5, 20))
    p = int(rng.integers(1, min(8, n)))
    A, l, u = _random_rows(rng, int(rng.integers(2, 15)), n)
    q = rng.standard_normal(n)
    root = rng.standard_normal((n, n))
    P = root @ root.T / n
    if kind == "milp":
        P = np.zeros((n, n))
    elif kind == "low-rank":
        low = rng.standard_normal((n, max(1, n // 3)))
        P = low @ low.T
    elif kind == "scaled":
        P = P + 0.01 * np.eye(n)
        rows = 10.0 ** rng.uniform(-4.0, 4.0, A.shape[0])
        cols = 10.0 ** rng.uniform(-2.0, 2.0, n)
        A, l, u = A * rows[:, None] * cols[None, :], l * rows, u * rows
        P, q = P * np.outer(cols, cols), q * cols
    elif kind == "duplicates":
        k = int(rng.integers(1, 3))
        A, l, u = np.vstack([A, A[:k]]), np.r_[l, l[:k]], np.r_[u, u[:k]]
        e = int(rng.integers(0, A.shape[0]))
        l[e] = u[e] = 0.3 * rng.standard_normal()
    A, l, u = _box(A, l, u, 10.0)
    return MIQP(0.5 * (P + P.T), q, sp.csc_matrix(A), l, u, binary=np.arange(p))


def portfolio(seed: int) -> MIQP:
    """Cardinality-constrained mean-variance portfolio: weights ``x`` (5-24 assets) summing to
    1, at most ``k`` held (``x_i <= b_i``, a minimum buy-in ``x_i >= 0.02 b_i``), cost
    ``lambda x' S x - mu' x`` plus a small fee per asset held."""
    rng = np.random.default_rng([77, seed])
    n = int(rng.integers(5, 25))
    k = int(rng.integers(1, max(2, n // 2)))
    factors = 0.1 * rng.standard_normal((n, n))
    S = factors @ factors.T + np.diag(rng.uniform(0.001, 0.05, n))
    P = np.zeros((2 * n, 2 * n))
    P[:n, :n] = rng.uniform(0.1, 10.0) * S
    q = np.concatenate([-rng.uniform(0.0, 0.2, n), rng.uniform(0.0, 0.01, n)])
    eye = np.eye(n)
    A = np.vstack(
        [
            np.r_[np.ones(n), np.zeros(n)],
            np.r_[np.zeros(n), np.ones(n)],
            np.hstack([eye, -eye]),
            np.hstack([eye, -0.02 * eye]),
        ]
    )
    l = np.r_[1.0, -np.inf, np.full(n, -np.inf), np.zeros(n)]
    u = np.r_[1.0, k, np.zeros(n), np.full(n, np.inf)]
    return MIQP(0.5 * (P + P.T), q, sp.csc_matrix(A), l, u, binary=n + np.arange(n))


def binary_qp(seed: int) -> MIQP:
    """4-15 binaries only, a dense definite cost and 1-4 knapsack-like rows."""
    rng = np.random.default_rng([78, seed])
    n = int(rng.integers(4, 16))
    root = rng.standard_normal((n, n))
    m = int(rng.integers(1, 5))
    A = rng.standard_normal((m, n))
    P = root @ root.T
    l, u = np.full(m, -np.inf), rng.uniform(0.0, 2.0, m)
    return MIQP(0.5 * (P + P.T), 3.0 * rng.standard_normal(n), sp.csc_matrix(A), l, u, np.arange(n))


def integer_infeasible(seed: int) -> MIQP:
    """A feasible relaxation whose binaries must sum into (0.5, 0.7): no integer point."""
    rng = np.random.default_rng([79, seed])
    n = int(rng.integers(4, 12))
    p = int(rng.integers(2, n))
    root = rng.standard_normal((n, n))
    rows = np.vstack([np.r_[np.ones(p), np.zeros(n - p)], rng.standard_normal((3, n))])
    l, u = np.r_[0.5, np.full(3, -5.0)], np.r_[0.7, np.full(3, 5.0)]
    P = root @ root.T / n
    return MIQP(0.5 * (P + P.T), rng.standard_normal(n), sp.csc_matrix(rows), l, u, np.arange(p))


CLASSES: dict[str, Callable[[int], MIQP]] = {
    "ill-conditioned": ill_conditioned,
    "big-M 1e1-1e6": facility,
    "big-M 1e6-1e9": lambda seed: facility(seed, (6.0, 9.0), 632),
    "MILP": lambda seed: _generic(seed, "milp"),
    "low-rank cost": lambda seed: _generic(seed, "low-rank"),
    "scaled": lambda seed: _generic(seed, "scaled"),
    "duplicate rows": lambda seed: _generic(seed, "duplicates"),
    "portfolio": portfolio,
    "binary QP": binary_qp,
    "integer-infeasible": integer_infeasible,
}


def run(instances: int) -> list[Row]:
    """Solve every instance of every class with every solver; one :class:`Row` each."""
    rows = []
    mine = BranchAndBound(gap_tol=GAP, time_limit=TIME_LIMIT)
    osqp = BranchAndBound(gap_tol=GAP, time_limit=TIME_LIMIT, node_solver="osqp")
    for name, make in CLASSES.items():
        for k in range(instances):
            prob = make(k)
            res = mine.solve(prob)
            refs = [
                ours("ours-osqp", osqp.solve(prob)),
                solve_bnb_daqp(prob, GAP, TIME_LIMIT),
                solve_gurobi(prob, GAP, TIME_LIMIT),
            ]
            violation = prob.max_violation(res.x) if res.x is not None else np.inf
            rows.append(Row(name, k, res, refs, violation))
            print(rows[-1].line(), flush=True)
    return rows


def main() -> None:
    """Command line entry: run, print the table, write the JSON results."""
    parser = arguments(__doc__, "8 instances per class", RESULTS)
    args = parser.parse_args()
    report(run(8 if args.quick else 30), args.out)


if __name__ == "__main__":
    main()
