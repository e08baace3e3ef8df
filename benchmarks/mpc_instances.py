"""MPC MIQP instances for the solver benchmarks: recorded along closed-loop runs.

Point-mass vehicles (exact double integrators, no MuJoCo) fly their MPCs
(:class:`mjformation.mpc.MPCController`, each committing every period) and exchange their
committed plans every period. Every period in which vehicle 0's solver runs, its commit problem
(:meth:`~mjformation.mpc.MPCController.problem` against the plans received) is recorded. Two scenes:

* ``obstacle``: three vehicles, one box on vehicle 0's straight path, vehicles 1 and 2 cross
  it (one obstacle and two neighbours);
* ``swap``: four vehicles swap places through a common centre at one height, no obstacle
  (three neighbours, the symmetric set-up of the four-vehicle swap);
* ``alone``: one vehicle past two boxes, the second off its straight path (no neighbours).

:func:`paper_miqp` writes a recorded problem as the paper's equations give it: one binary per
face and step, a single big-M, the covering rows ``sum a <= 5`` (19), (35), no hint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from mjformation.miqp import MIQP
from mjformation.mpc import MPCConfig, MPCController, MPCProblem
from mjformation.mpc.model import discrete_double_integrator, interleave
from mjformation.obstacles import Box


@dataclass(frozen=True)
class Scene:
    """Vehicles' (start, target) routes (m) and the obstacles."""

    routes: tuple[tuple[np.ndarray, np.ndarray], ...]
    obstacles: tuple[Box, ...]


_BOX = Box("obstacle", np.array([-0.5, -0.5, 1.0]), np.array([0.5, 0.5, 3.0]))
_CROSS = 1.5
SCENES = {
    "obstacle": Scene(
        (
            (np.array([-3.0, 0.1, 2.0]), np.array([3.0, 0.0, 2.0])),
            (np.array([1.5, -3.0, 2.2]), np.array([1.5, 3.0, 2.2])),
            (np.array([-1.5, 3.0, 1.8]), np.array([-1.5, -3.0, 1.8])),
        ),
        (_BOX,),
    ),
    "swap": Scene(
        tuple(
            (
                np.array([_CROSS * np.cos(a), _CROSS * np.sin(a), 2.0]),
                np.array([-_CROSS * np.cos(a), -_CROSS * np.sin(a), 2.0]),
            )
            for a in (0.0, 0.5 * np.pi, np.pi, 1.5 * np.pi)
        ),
        (),
    ),
    "alone": Scene(
        ((np.array([-3.0, 0.1, 2.0]), np.array([3.0, 0.0, 2.0])),),
        (_BOX, Box("second", np.array([1.2, -1.0, 1.0]), np.array([1.8, 0.3, 3.0]))),
    ),
}


def record(config: MPCConfig, scene: Scene, periods: int) -> list[MPCProblem]:
    """Vehicle 0's MPC problems along ``periods`` closed-loop periods of ``scene``."""
    Ad, Bd, _ = discrete_double_integrator(config.Ts)
    n = len(scene.routes)
    ctrls = [MPCController(config, list(scene.obstacles), i) for i in range(n)]
    states = [interleave(start, np.zeros(3)) for start, _ in scene.routes]
    for c, (start, _) in zip(ctrls, scene.routes, strict=True):
        c.reset(start, np.zeros(3))
    inbox = [c.broadcast(0.0) for c in ctrls]
    recorded = []
    for k in range(periods):
        t = k * config.Ts
        plans = []
        for i, c in enumerate(ctrls):
            p, v = states[i][0::2], states[i][1::2]
            ref = np.tile(scene.routes[i][1], (config.N, 1))
            others = [m for m in inbox if m.sender != i]
            prob = c.problem(t, p, v, ref, others) if i == 0 else None
            out = c.step(t, p, v, ref, others)
            if prob is not None and out.stats.solver_time_s > 0.0:  # the solver ran
                recorded.append(prob)
            states[i] = Ad @ states[i] + Bd @ out.u
            plans.append(c.broadcast(t))
        inbox = plans
    return recorded


def paper_miqp(prob: MPCProblem, big_m: float) -> MIQP:
    """The paper's big-M MIQP of ``prob`` over ``x = [dU; a]``.

    Rows: the plain rows (thrust pyramid, arena, the commit's terminal rows), then per
    exclusion box and step the six faces
    ``a_p' dU + M a_p >= lo_p`` ((17)-(18), (33)-(34), signs derived as the paper notes say)
    with one ``M`` for all, then ``sum_p a_p <= 5`` per box and step ((19), (35)). The cost is
    (65) without its constant; the binaries carry none, so ``P`` is only semidefinite.
    """
    a, lo = prob.groups.face_rows(prob.model, prob.free)
    g, n_c = a.shape[0], prob.lin.size
    nb = 6 * g
    plain = prob.rows.A
    n_plain = plain.shape[0]
    A = sp.vstack(
        [
            sp.hstack([sp.csr_matrix(plain), sp.csr_matrix((n_plain, nb))]),
            sp.hstack([sp.csr_matrix(a.reshape(nb, n_c)), big_m * sp.eye(nb)]),
            sp.hstack([sp.csr_matrix((g, n_c)), sp.kron(sp.eye(g), np.ones((1, 6)))]),
        ],
        format="csc",
    )
    l = np.concatenate([prob.rows.l, lo.reshape(-1), np.full(g, -np.inf)])
    u = np.concatenate([prob.rows.u, np.full(nb, np.inf), np.full(g, 5.0)])
    P = sp.block_diag([2.0 * prob.hessian, sp.csc_matrix((nb, nb))], format="csc")
    q = np.concatenate([2.0 * prob.lin, np.zeros(nb)])
    return MIQP(P, q, A, l, u, binary=n_c + np.arange(nb))
