"""Benchmark 2: MIQPs recorded from the paper's MPC in closed loop, ours vs reference solvers.

Three point-mass vehicles (exact double integrators, no MuJoCo) fly their MPCs
(:class:`mjformation.mpc.MPCController`) through one box obstacle placed on vehicle 0's
straight path, exchanging predicted trajectories every period; vehicles 1 and 2 cross its
path, so vehicle 0's MIQP has one obstacle and two neighbours. Every period in which vehicle 0
needs the MIQP (its unconstrained optimum violates a constraint), the MIQP is recorded, with
the face hint and incumbent the controller passes.

Sizes (all disjunctions kept, ``prune_unreachable=False``, so 18 binaries per step):
``N = 10`` (195 variables: Gurobi's free licence), ``N = 30`` (CPLEX CE's 1000 x 1000),
``N = 70`` (the paper's full size, 1260 binaries; SCIP only), and the full size as the
controller flies it (unreachable faces pruned). Each instance is solved by ours (with the
controller's hint and incumbent, as in closed loop), Gurobi, SCIP and CPLEX where they fit.

    .venv/bin/python -m benchmarks.mpc_miqp            # all sizes
    .venv/bin/python -m benchmarks.mpc_miqp --quick    # fewer periods, SCIP on few instances
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from benchmarks.reference_solvers import Reference, solve_cplex, solve_gurobi, solve_scip
from benchmarks.report import Row, print_table, summarize
from mjformation.miqp import BranchAndBound
from mjformation.mpc import MPCConfig, MPCController, MPCProblem, NeighbourPlan
from mjformation.mpc.model import discrete_double_integrator, interleave
from mjformation.obstacles import Box

GAP = 1e-6
TIME_LIMIT = 60.0
SCIP_TIME_LIMIT = 30.0
RESULTS = Path(__file__).parent / "results" / "mpc_miqp.json"
OBSTACLE = Box("obstacle", np.array([-0.5, -0.5, 1.0]), np.array([0.5, 0.5, 3.0]))
#: (start, target) per vehicle (m): vehicle 0 through the box, 1 and 2 across its path.
ROUTES = (
    (np.array([-3.0, 0.1, 2.0]), np.array([3.0, 0.0, 2.0])),
    (np.array([1.5, -3.0, 2.2]), np.array([1.5, 3.0, 2.2])),
    (np.array([-1.5, 3.0, 1.8]), np.array([-1.5, -3.0, 1.8])),
)
#: name -> (horizon N, prune unreachable faces)
SIZES = {"N=10": (10, False), "N=30": (30, False), "N=70": (70, False), "N=70 pruned": (70, True)}


def record(config: MPCConfig, periods: int) -> list[MPCProblem]:
    """Vehicle 0's MIQPs along ``periods`` closed-loop periods of the three-vehicle scene."""
    Ad, Bd, _ = discrete_double_integrator(config.Ts)
    ctrls = [MPCController(config, [OBSTACLE], i) for i in range(3)]
    states = [interleave(start, np.zeros(3)) for start, _ in ROUTES]
    for c, (start, _) in zip(ctrls, ROUTES, strict=True):
        c.reset(start, np.zeros(3))
    inbox = [NeighbourPlan(i, 0.0, ROUTES[i][0][None, :]) for i in range(3)]
    recorded = []
    for k in range(periods):
        t = k * config.Ts
        plans = []
        for i, c in enumerate(ctrls):
            p, v = states[i][0::2], states[i][1::2]
            ref = np.tile(ROUTES[i][1], (config.N, 1))
            others = [m for m in inbox if m.sender != i]
            prob = c.problem(t, p, v, ref, others) if i == 0 else None
            out = c.step(t, p, v, ref, others)
            if prob is not None and out.stats.solver_time_s > 0.0:  # the MIQP was solved
                recorded.append(prob)
            states[i] = Ad @ states[i] + Bd @ out.u
            plans.append(NeighbourPlan(i, t, out.predicted))
        inbox = plans
    return recorded


def run(periods: int, scip_every: int) -> list[Row]:
    """Record each size's instances and solve them with every solver that accepts them."""
    rows = []
    for name, (horizon, prune) in SIZES.items():
        config = replace(MPCConfig(), N=horizon, prune_unreachable=prune, node_limit=100000)
        solver = BranchAndBound(gap_tol=GAP, node_limit=config.node_limit)
        for k, prob in enumerate(record(config, periods)):
            ours = solver.solve(prob.miqp, incumbent=prob.incumbent, face_hint=prob.face_hint)
            refs: list[Reference] = [
                solve_gurobi(prob.miqp, GAP, TIME_LIMIT),
                solve_cplex(prob.miqp, GAP, TIME_LIMIT),
            ]
            if k % scip_every == 0:
                refs.append(solve_scip(prob.miqp, GAP, SCIP_TIME_LIMIT))
            violation = prob.miqp.max_violation(ours.x) if ours.x is not None else np.inf
            rows.append(Row(name, k, ours, refs, violation))
            if k == 0:
                print(f"{name}: n = {prob.miqp.n}, m = {prob.miqp.m}", flush=True)
            print(rows[-1].line(), flush=True)
    return rows


def main() -> None:
    """Command line entry: record, solve, print the table, write the JSON results."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="60 periods, SCIP on every 10th")
    parser.add_argument("--periods", type=int, default=250, help="closed-loop periods")
    parser.add_argument("--out", type=Path, default=RESULTS, help="JSON results file")
    args = parser.parse_args()
    periods, scip_every = (60, 10) if args.quick else (args.periods, 5)
    rows = run(periods, scip_every)
    summary = summarize(rows)
    print_table(summary)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    records = {"summary": summary, "instances": [r.as_dict() for r in rows]}
    args.out.write_text(json.dumps(records, indent=1))
    print(f"results written to {args.out}")


if __name__ == "__main__":
    main()
