"""How many branch-and-bound nodes fit in a control period's compute budget, on this machine.

The controller's deterministic mode needs a node budget that fits its deadline. This solves
the full-size MPC MIQPs of both scenes of :mod:`benchmarks.mpc_instances` (N = 70, as the
controller flies them, with its hints) under a wall-clock ``time_limit`` and reports the nodes
each solve completed within it: the low percentiles are the budget that fits on a slow period.

    .venv/bin/python -m benchmarks.node_rate [--budget-ms 15] [--periods 120]
"""

from __future__ import annotations

import argparse

import numpy as np

from benchmarks.mpc_instances import SCENES, record
from mjformation.miqp import BranchAndBound, Status
from mjformation.mpc import MPCConfig


def main() -> None:
    """Command line entry: record, solve under the budget, print node-count percentiles."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budget-ms", type=float, default=15.0, help="time limit per solve")
    parser.add_argument("--periods", type=int, default=120, help="closed-loop periods per scene")
    args = parser.parse_args()
    budget = 1e-3 * args.budget_ms
    solver = BranchAndBound(time_limit=budget)
    limited, per_node = [], []
    for scene in SCENES:
        for prob in record(MPCConfig(), SCENES[scene], args.periods):
            res = solver.solve(prob.miqp, incumbent=prob.incumbent, face_hint=prob.face_hint)
            if res.status in (Status.FEASIBLE, Status.NO_SOLUTION):  # stopped by the budget
                limited.append(res.nodes)
                per_node.append(res.solve_time / max(res.nodes, 1))
    if not limited:
        print(f"no solve needed more than {args.budget_ms} ms")
        return
    nodes = np.array(limited)
    print(
        f"{nodes.size} solves hit the {args.budget_ms:g} ms budget; nodes completed: "
        f"p5 {np.percentile(nodes, 5):.0f}, p25 {np.percentile(nodes, 25):.0f}, "
        f"median {np.median(nodes):.0f}, max {nodes.max()}; "
        f"time per node median {1e3 * np.median(per_node):.3f} ms"
    )


if __name__ == "__main__":
    main()
