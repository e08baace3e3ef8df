"""Benchmark 1: random MIQPs like the miOSQP paper's problem set 1, ours vs reference solvers.

Problem ``(n, m, p)``: ``n`` variables of which the first ``p`` are binary, ``m`` rows;
``P = Pt Pt'`` with ``Pt`` (n x n) of density 0.7, ``q`` standard normal, ``A`` (m x n) of
density 0.7 with standard normal entries, ``l ~ U[-2, -1]``, ``u ~ U[2, 3]``. Ten instances per
size, seeded. Every instance is solved by our branch-and-bound (default ``node_solver="auto"``,
and forced "daqp" and "osqp" as columns), BnB-DAQP, Gurobi (Threads = 1, within its
200-variable licence) and CPLEX CE (within 1000 x 1000), the first three of each size by SCIP
(20 s limit); the table reports the objective agreement with each and the time ratio
ours (auto) / that solver (median and p95).

    .venv/bin/python -m benchmarks.random_miqp            # all sizes
    .venv/bin/python -m benchmarks.random_miqp --quick    # three sizes, three instances each
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import scipy.sparse as sp

from benchmarks.reference_solvers import (
    ours,
    solve_bnb_daqp,
    solve_cplex,
    solve_gurobi,
    solve_scip,
)
from benchmarks.report import Row, arguments, report
from mjformation.miqp import MIQP, BranchAndBound

SIZES: tuple[tuple[int, int, int], ...] = (
    (10, 5, 2),
    (30, 20, 5),
    (50, 50, 8),
    (80, 100, 10),
    (100, 150, 12),
    (120, 200, 15),
    (150, 300, 20),
)
QUICK_SIZES = (SIZES[0], SIZES[3], SIZES[-1])
GAP = 1e-6
TIME_LIMIT = 60.0
#: SCIP is orders of magnitude slower on these: it runs on the first instances of each size,
#: with its own time limit (a capped SCIP time only flatters SCIP in the ratio).
SCIP_INSTANCES = 3
SCIP_TIME_LIMIT = 20.0
RESULTS = Path(__file__).parent / "results" / "random_miqp.json"


def random_miqp(n: int, m: int, p: int, seed: int) -> MIQP:
    """One instance of size ``(n, m, p)``, reproducible from ``seed``."""
    rng = np.random.default_rng(seed)
    pt = sp.random(n, n, density=0.7, random_state=rng, data_rvs=rng.standard_normal)
    P = (pt @ pt.T).toarray()
    P = 0.5 * (P + P.T)
    q = rng.standard_normal(n)
    A = sp.random(m, n, density=0.7, random_state=rng, data_rvs=rng.standard_normal)
    l = rng.uniform(-2.0, -1.0, m)
    u = rng.uniform(2.0, 3.0, m)
    return MIQP(P, q, A, l, u, binary=np.arange(p))


def run(sizes: tuple[tuple[int, int, int], ...], instances: int) -> list[Row]:
    """Solve every instance with every solver; one :class:`Row` per instance."""
    rows = []
    solvers = {
        name: BranchAndBound(gap_tol=GAP, time_limit=TIME_LIMIT, node_solver=name)
        for name in ("auto", "daqp", "osqp")
    }
    for n, m, p in sizes:
        for k in range(instances):
            prob = random_miqp(n, m, p, seed=1000 * n + k)
            mine = solvers["auto"].solve(prob)
            refs = [ours(f"ours-{v}", solvers[v].solve(prob)) for v in ("daqp", "osqp")]
            refs += [
                solve_bnb_daqp(prob, GAP, TIME_LIMIT),
                solve_gurobi(prob, GAP, TIME_LIMIT),
                solve_cplex(prob, GAP, TIME_LIMIT),
            ]
            if k < SCIP_INSTANCES:
                refs.append(solve_scip(prob, GAP, SCIP_TIME_LIMIT))
            violation = prob.max_violation(mine.x) if mine.x is not None else np.inf
            rows.append(Row(f"({n},{m},{p})", k, mine, refs, violation))
            print(rows[-1].line(), flush=True)
    return rows


def main() -> None:
    """Command line entry: run, print the table, write the JSON results."""
    parser = arguments(__doc__, "three sizes, three instances", RESULTS)
    args = parser.parse_args()
    sizes, instances = (QUICK_SIZES, 3) if args.quick else (SIZES, 10)
    report(run(sizes, instances), args.out)


if __name__ == "__main__":
    main()
