"""The controller's two forms of one period's problem, the big-M MIQP and the disjunctive QP,
give the solver the same search and the same answer."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from mjformation.miqp import BranchAndBound, Status
from mjformation.mpc import MPCConfig, MPCController, NeighbourPlan
from mjformation.obstacles import Box


@pytest.mark.parametrize("x0", [-2.0, -1.6, -1.2])
def test_miqp_and_disjunctive_forms_agree(x0: float) -> None:
    """Vehicle heading through a box with a neighbour crossing: same status, node count and
    point (bitwise) from both forms, and the point meets the MIQP's rows."""
    config = replace(MPCConfig(), N=30)
    box = Box("obstacle", np.array([-0.5, -0.5, 1.0]), np.array([0.5, 0.5, 3.0]))
    ctrl = MPCController(config, [box], 0)
    start = np.array([x0, 0.1, 2.0])
    ctrl.reset(start, np.zeros(3))
    ref = np.tile([3.0, 0.0, 2.0], (config.N, 1))
    crossing = np.linspace([0.0, -2.0, 2.1], [0.0, 2.0, 2.1], config.N + 1)
    prob = ctrl.problem(0.0, start, np.zeros(3), ref, [NeighbourPlan(1, 0.0, crossing)])
    solver = BranchAndBound()
    big_m = solver.solve(prob.miqp, incumbent=prob.incumbent, face_hint=prob.face_hint)
    qp, hint, incumbent = prob.disjunctive
    direct = solver.solve(qp, incumbent=incumbent, face_hint=hint)
    assert big_m.status is Status.OPTIMAL and direct.status is Status.OPTIMAL
    assert big_m.x is not None and direct.x is not None
    assert direct.nodes == big_m.nodes
    assert np.array_equal(big_m.x[: qp.n], direct.x)
    assert direct.objective == pytest.approx(big_m.objective, rel=1e-13, abs=1e-13)
    assert prob.miqp.max_violation(big_m.x) <= 1e-6
    assert qp.max_violation(direct.x, direct.faces) <= 1e-6
