"""Benchmark 2: MPC MIQPs recorded in closed loop, ours vs the peers, two sets.

Instances come from :mod:`benchmarks.mpc_instances` (vehicle 0's problem every period it needs
the MIQP, along point-mass closed-loop runs).

* ``hinted``: the obstacle scene's MIQPs as the controller builds them, solved with the
  controller's face hint and incumbent. Sizes (all disjunctions kept, ``prune_unreachable=
  False``, 18 binaries per step): ``N = 10`` (198 variables: Gurobi's free licence),
  ``N = 30`` (CPLEX CE's 1000 x 1000), ``N = 70`` (the paper's full size, 1260 binaries), and
  the full size as the controller flies it (unreachable faces pruned).
* ``paper``: the same scenes' problems written as the paper's equations give them
  (:func:`~benchmarks.mpc_instances.paper_miqp`: six binaries per box and step, one big-M,
  ``sum a <= 5``, binaries without cost), ``N = 30`` with avoidance rows every 3rd step (the
  problem stays within Gurobi's licence), no hint, no incumbent; three scenes: ``obstacle``
  (one box, two neighbours), ``swap`` (four vehicles, three neighbours, no box) and ``alone``
  (one vehicle, two boxes, no neighbours).

Every instance is solved by ours (auto; daqp and osqp as columns), Gurobi and CPLEX where
their licences allow (CPLEX beyond 200 variables on every 5th only: it takes seconds there);
every 5th by BnB-DAQP (up to 600 variables: it works on the dense MIQP)
and SCIP, 10 s each (both often time out on these; a capped time only flatters them).

    .venv/bin/python -m benchmarks.mpc_miqp            # both sets, all sizes
    .venv/bin/python -m benchmarks.mpc_miqp --quick    # fewer periods and sizes
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from benchmarks.mpc_instances import SCENES, paper_miqp, record
from benchmarks.reference_solvers import (
    GUROBI_MAX_VARS,
    Reference,
    ours,
    solve_bnb_daqp,
    solve_cplex,
    solve_gurobi,
    solve_scip,
)
from benchmarks.report import Row, arguments, print_markdown, print_table, summarize
from mjformation.miqp import MIQP, BranchAndBound
from mjformation.mpc import MPCConfig

GAP = 1e-6
TIME_LIMIT = 60.0
#: BnB-DAQP and SCIP run on every 5th instance with this limit (s): both often time out here.
SAMPLED_TIME_LIMIT = 10.0
BNB_DAQP_MAX_VARS = 600
#: The paper's "arbitrary positive number larger than any distance" (m).
PAPER_BIG_M = 100.0
RESULTS = Path(__file__).parent / "results" / "mpc_miqp.json"
#: name -> (horizon N, prune unreachable faces)
SIZES = {"N=10": (10, False), "N=30": (30, False), "N=70": (70, False), "N=70 pruned": (70, True)}
QUICK_SIZES = ("N=10", "N=70 pruned")


def _peers(prob: MIQP, k: int, scip_every: int) -> list[Reference]:
    """The other solvers on ``prob`` (each checks its own licence limits)."""
    refs = [solve_gurobi(prob, GAP, TIME_LIMIT)]
    if prob.n <= GUROBI_MAX_VARS or k % scip_every == 0:  # CPLEX takes seconds beyond
        refs.append(solve_cplex(prob, GAP, TIME_LIMIT))
    if k % scip_every == 0:
        if prob.n <= BNB_DAQP_MAX_VARS:
            refs.insert(0, solve_bnb_daqp(prob, GAP, SAMPLED_TIME_LIMIT))
        refs.append(solve_scip(prob, GAP, SAMPLED_TIME_LIMIT))
    return refs


def _solve_all(
    group: str,
    k: int,
    prob: MIQP,
    scip_every: int,
    incumbent: np.ndarray | None = None,
    hint: tuple[int, ...] | None = None,
) -> Row:
    """Ours in the three node-solver modes, then the peers."""
    runs = {
        v: BranchAndBound(gap_tol=GAP, node_limit=100000, node_solver=v).solve(
            prob, incumbent=incumbent, face_hint=hint
        )
        for v in ("auto", "daqp", "osqp")
    }
    refs = [ours(f"ours-{v}", runs[v]) for v in ("daqp", "osqp")] + _peers(prob, k, scip_every)
    mine = runs["auto"]
    violation = prob.max_violation(mine.x) if mine.x is not None else np.inf
    return Row(group, k, mine, refs, violation)


def run_hinted(periods: int, scip_every: int, sizes: tuple[str, ...]) -> list[Row]:
    """The controller's MIQPs of the obstacle scene, with its hints, per size."""
    rows = []
    for name in sizes:
        horizon, prune = SIZES[name]
        base = MPCConfig()
        # The late move at most N - M periods before the end (N = 10 has no room for 25).
        brake = None if base.brake_periods is None else min(base.brake_periods, horizon - base.M)
        config = replace(
            base, N=horizon, brake_periods=brake, prune_unreachable=prune, node_limit=100000
        )
        for k, prob in enumerate(record(config, SCENES["obstacle"], periods)):
            rows.append(
                _solve_all(
                    f"hinted {name}", k, prob.miqp, scip_every, prob.incumbent, prob.face_hint
                )
            )
            if k == 0:
                print(f"hinted {name}: n = {prob.miqp.n}, m = {prob.miqp.m}", flush=True)
            print(rows[-1].line(), flush=True)
    return rows


def run_paper(periods: int, scip_every: int) -> list[Row]:
    """The paper's plain big-M MIQPs of both scenes, no hints."""
    config = replace(
        MPCConfig(), N=30, constraint_stride=3, prune_unreachable=False, node_limit=100000
    )
    rows = []
    for scene in SCENES:
        for k, prob in enumerate(record(config, SCENES[scene], periods)):
            rows.append(_solve_all(f"paper {scene}", k, paper_miqp(prob, PAPER_BIG_M), scip_every))
            print(rows[-1].line(), flush=True)
    return rows


def main() -> None:
    """Command line entry: record, solve, print the tables, write the JSON results."""
    parser = arguments(__doc__, "30 periods, two sizes", RESULTS)
    parser.add_argument("--periods", type=int, default=60, help="closed-loop periods per run")
    args = parser.parse_args()
    periods, sizes = (30, QUICK_SIZES) if args.quick else (args.periods, tuple(SIZES))
    rows = run_paper(periods, 5) + run_hinted(periods, 5, sizes)
    summary = summarize(rows)
    print_table(summary)
    print_markdown(summary)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    records = {"summary": summary, "instances": [r.as_dict() for r in rows]}
    args.out.write_text(json.dumps(records, indent=1))
    print(f"results written to {args.out}")


if __name__ == "__main__":
    main()
