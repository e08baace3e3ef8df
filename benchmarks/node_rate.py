"""How many branch-and-bound nodes fit in a control period's compute budget, on this machine.

The controller's deterministic mode needs a node budget that fits its deadline. This solves
the full-size MPC MIQPs of both scenes of :mod:`benchmarks.mpc_instances` (N = 70, as the
controller flies them, with its hints) under a wall-clock ``time_limit`` and reports the nodes
each solve completed within it: the low percentiles are the budget that fits on a slow period.

    .venv/bin/python -m benchmarks.node_rate [--budget-ms 15] [--periods 120]

It also reports the process CPU time of the set-up (a one-node solve) and of one more node
(from the unlimited solve), which a loaded machine inflates far less than wall time: on a
machine shared with other jobs the wall-clock count understates what a quiet core fits.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks.mpc_instances import SCENES, record
from mjformation.miqp import BranchAndBound, DisjunctiveQP, Status
from mjformation.mpc import MPCConfig


def main() -> None:
    """Command line entry: record, solve under the budget, print node-count percentiles."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budget-ms", type=float, default=15.0, help="time limit per solve")
    parser.add_argument("--periods", type=int, default=120, help="closed-loop periods per scene")
    args = parser.parse_args()
    budget = 1e-3 * args.budget_ms
    solver = BranchAndBound(time_limit=budget)
    limited, per_node, setup_cpu, node_cpu = [], [], [], []
    for scene in ("obstacle", "swap"):
        for prob in record(MPCConfig(), SCENES[scene], args.periods):
            qp, hint, incumbent = prob.disjunctive
            res = solver.solve(qp, incumbent=incumbent, face_hint=hint)
            if res.status in (Status.FEASIBLE, Status.NO_SOLUTION):  # stopped by the budget
                limited.append(res.nodes)
                per_node.append(res.solve_time / max(res.nodes, 1))
            one, full = _cpu(qp, hint, incumbent, 1), _cpu(qp, hint, incumbent, None)
            if full[1] > 1:
                setup_cpu.append(one[0])
                node_cpu.append((full[0] - one[0]) / (full[1] - 1))
    if setup_cpu:
        s, n = 1e3 * np.median(setup_cpu), 1e3 * np.median(node_cpu)
        print(
            f"CPU time: set-up + first node median {s:.2f} ms, p95 "
            f"{1e3 * np.percentile(setup_cpu, 95):.2f} ms; each further node median {n:.3f} ms, "
            f"p95 {1e3 * np.percentile(node_cpu, 95):.3f} ms: about "
            f"{(args.budget_ms - s) / n:.0f} nodes fit {args.budget_ms:g} ms of CPU"
        )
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


def _cpu(
    qp: DisjunctiveQP, hint: tuple[int, ...], incumbent: np.ndarray | None, limit: int | None
) -> tuple[float, int]:
    """Process CPU time (s) and nodes of one solve with node limit ``limit``."""
    start = time.process_time()
    res = BranchAndBound(node_limit=limit).solve(qp, incumbent=incumbent, face_hint=hint)
    return time.process_time() - start, res.nodes


if __name__ == "__main__":
    main()
