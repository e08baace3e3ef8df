"""Criterion 4 of issue 3: on small MPC instances (at most 10 constrained steps) the optimum our
branch-and-bound finds equals an exact reference solver's (Gurobi, SCIP) to 1e-6 relative."""

from __future__ import annotations

import numpy as np
import pytest
from mpc_exact import solve_gurobi, solve_scip

from mjformation.miqp import Status
from mjformation.mpc import MPCConfig, MPCController, MPCProblem, NeighbourPlan
from mjformation.mpc.model import discrete_double_integrator, interleave
from mjformation.obstacles import Box

# 10 constrained steps: every 4th of a 40-step horizon.
CONFIG = MPCConfig(
    N=40,
    constraint_stride=4,
    r_min=(-2.0, -3.0, 0.0),
    r_max=(6.0, 3.0, 4.0),
    protection_radius=0.3,
    safety_distance=(0.6, 0.6, 0.6),
)
BOX = Box("obstacle", np.array([1.5, -0.4, 0.0]), np.array([2.5, 0.6, 2.0]))


def recorded_problems() -> list[MPCProblem]:
    """MIQPs met along a closed loop: vehicle 0 flies past the box toward (4, 0, 1) while a
    neighbour crosses its path on a straight line; every 6th period with binaries."""
    Ad, Bd, _ = discrete_double_integrator(CONFIG.Ts)
    mpc = MPCController(CONFIG, [BOX], 0)
    p, v = np.array([0.0, 0.0, 1.0]), np.zeros(3)
    mpc.reset(p, v)
    ref = np.tile([4.0, 0.0, 1.0], (CONFIG.N, 1))
    problems = []
    for k in range(120):
        t = k * CONFIG.Ts
        times = t + CONFIG.Ts * np.arange(CONFIG.N + 1)
        other = np.column_stack([3.2 - 1.2 * times, -1.0 + 0.6 * times, np.full(times.size, 1.1)])
        plans = [NeighbourPlan(1, t, other)]
        prob = mpc.problem(t, p, v, ref, plans)
        if k % 6 == 0 and prob.miqp.binary.size > 0:
            problems.append(prob)
        out = mpc.step(t, p, v, ref, plans)
        x = Ad @ interleave(p, v) + Bd @ out.u
        p, v = x[0::2].copy(), x[1::2].copy()
    return problems


PROBLEMS = recorded_problems()


def unconstrained_cost(prob: MPCProblem) -> float:
    x = np.concatenate([prob.unconstrained, np.zeros(prob.miqp.binary.size)])
    return prob.miqp.objective(x) + prob.cost_constant


def test_instances_are_small() -> None:
    assert len(PROBLEMS) >= 8
    for prob in PROBLEMS:
        assert 15 + prob.miqp.binary.size <= 200  # Gurobi's size-limited licence
        assert np.unique(prob.groups.steps).size <= 10


@pytest.mark.parametrize("index", range(len(PROBLEMS)))
def test_branch_and_bound_matches_gurobi(index: int) -> None:
    prob = PROBLEMS[index]
    mpc = MPCController(CONFIG, [BOX], 0)
    ours = mpc.solver.solve(prob.miqp, incumbent=prob.incumbent, face_hint=prob.face_hint)
    status, objective, _ = solve_gurobi(prob.miqp)
    assert status == "optimal"
    assert ours.status is Status.OPTIMAL
    assert objective + prob.cost_constant > unconstrained_cost(prob) + 1e-3  # rows bind
    assert ours.x is not None and prob.miqp.max_violation(ours.x) <= 1e-6
    assert abs(ours.objective - objective) <= 1e-6 * max(1.0, abs(objective))
    # the MIQP objective plus the constant of (65) is the cost (65) itself
    ref_cost = objective + prob.cost_constant
    our_cost = ours.objective + prob.cost_constant
    assert abs(our_cost - ref_cost) <= 1e-6 * max(1.0, abs(ref_cost))


@pytest.mark.slow  # SCIP's spatial branch-and-bound on the epigraph takes minutes per instance
@pytest.mark.parametrize("index", [0, len(PROBLEMS) // 2])
def test_branch_and_bound_matches_scip(index: int) -> None:
    prob = PROBLEMS[index]
    mpc = MPCController(CONFIG, [BOX], 0)
    ours = mpc.solver.solve(prob.miqp)
    status, objective, _ = solve_scip(prob.miqp)
    assert status == "optimal" and ours.status is Status.OPTIMAL
    assert abs(ours.objective - objective) <= 1e-6 * max(1.0, abs(objective))
    ref_cost = objective + prob.cost_constant
    our_cost = ours.objective + prob.cost_constant
    assert abs(our_cost - ref_cost) <= 1e-6 * max(1.0, abs(ref_cost))
