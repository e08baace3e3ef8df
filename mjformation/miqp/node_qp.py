"""Node relaxations on one OSQP workspace: set up and factored once, then bounds-only updates.

Every branch-and-bound node of a problem has the same ``P``, ``q`` and ``A``; only ``l`` and
``u`` change. OSQP's KKT factorisation therefore happens once in :class:`NodeQP`'s constructor;
each node updates the bounds, warm-starts from its parent's primal-dual pair and solves.

Whitened cost: when ``P = R'R`` is positive definite (and the problem small enough for dense
factors, :data:`WHITEN_MAX_VARS`; such a problem gets DAQP nodes unless OSQP's are asked for,
``node_solver="osqp"``), OSQP solves the same QP in ``z = R x``: cost
``1/2 |z|^2 + (R^-T q)'z``, rows ``A R^-1 z``. This is an exact change of variables (the same
feasible set and optimum, and the same multipliers ``y``, since the rows' values ``A x`` are
unchanged); ADMM's convergence depends on the conditioning of the cost, and the condensed MPC
Hessian is badly conditioned: on 337 recorded obstacle-on-path commit MIQPs the ADMM
iterations fell 3.5x (p99 369 -> 72 ms at 1e-6). The node tolerance is then
:data:`WHITENED_EPS`: a node's answer only steers the search (its bound is the weak-duality
bound of its dual iterate, valid at any accuracy, and leaves are solved exactly), so looser
nodes change the search's path, not its result, up to the gap tolerance and the node and time
limits (same 337 problems: p99 20 ms, every objective the DAQP path's to 6e-16).

The workspace carries one extra row ``0 = 0``: it keeps OSQP's polish active set non-empty
(OSQP 1.1 writes a line to stdout, whatever ``verbose`` says, when that set is empty), and it
is stripped from every returned dual. Settings are fixed (adaptive-rho interval fixed rather
than derived from the measured setup time, no OSQP time limit), so the same node sequence
gives the same iterates: results never depend on wall-clock time.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import osqp
import scipy.linalg as la
import scipy.sparse as sp
from numpy.typing import NDArray

from mjformation.miqp.factor_memo import upper_cholesky

#: OSQP settings of the node solves. ``adaptive_rho_interval`` is fixed: OSQP's default (0)
#: derives it from the measured setup time, which would make iterates machine-load dependent.
OSQP_SETTINGS: dict[str, float | int | bool] = {
    "verbose": False,
    "eps_abs": 1e-6,
    "eps_rel": 1e-6,
    "eps_prim_inf": 1e-6,
    "eps_dual_inf": 1e-6,
    "max_iter": 4000,
    "polishing": True,
    "polish_refine_iter": 5,
    "warm_starting": True,
    "adaptive_rho": True,
    "adaptive_rho_interval": 25,
    "check_termination": 5,
}


#: ADMM iterations between two early-termination checks of the node's dual bound.
PRUNE_CHECK_ITERATIONS = 50

#: Largest number of variables for the whitened cost (its rows ``A R^-1`` are dense, m x n);
#: below :data:`~mjformation.miqp.bnb.DENSE_MAX_VARS` only forced OSQP nodes use it.
WHITEN_MAX_VARS = 200

#: OSQP's absolute and relative tolerances on a whitened problem (see the module docstring).
WHITENED_EPS = 1e-3


class NodeStatus(enum.Enum):
    """What a node solve established."""

    SOLVED = "solved"  # x, y usable (possibly to a loose tolerance)
    INFEASIBLE = "infeasible"  # OSQP returned a primal infeasibility certificate in y
    CUT = "cut"  # DAQP's dual objective passed the cutoff: the optimum lies above it
    UNBOUNDED = "unbounded"  # OSQP returned a dual infeasibility certificate
    FAILED = "failed"  # iteration limit or numerical trouble; y still a valid dual guess


@dataclass(frozen=True)
class NodeSolution:
    """One node solve.

    Attributes:
        status: see :class:`NodeStatus`.
        x: (n,) primal iterate.
        y: (m,) dual iterate, or the infeasibility certificate when INFEASIBLE.
        iterations: solver iterations spent.
        exact: whether the answer is an exact KKT point (active-set solver): then its bound
            needs no refinement and INFEASIBLE is proven.
        flag: DAQP's exit flag when a DAQP solve FAILED (0 otherwise).
        bound: when CUT, the lower bound on the node's optimum that ended the solve.
    """

    status: NodeStatus
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    iterations: int
    exact: bool = False
    flag: int = 0
    bound: float = -np.inf


_SOLVED = {osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE}
_INFEASIBLE = {
    osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE,
    osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE,
}
_UNBOUNDED = {
    osqp.SolverStatus.OSQP_DUAL_INFEASIBLE,
    osqp.SolverStatus.OSQP_DUAL_INFEASIBLE_INACCURATE,
}


class NodeQP:
    """OSQP workspace for ``min 1/2 x'Px + q'x  s.t.  l <= A x <= u`` with varying ``l, u``.

    Args:
        P: (n, n) positive semidefinite cost matrix.
        q: (n,) linear cost.
        A: (m, n) constraint matrix.
        l, u: (m,) initial bounds (may hold +-inf).

    Attributes:
        whitened: whether OSQP runs in ``z = R x`` (see the module docstring).
    """

    def __init__(
        self,
        P: sp.csc_matrix,
        q: NDArray[np.float64],
        A: sp.csc_matrix,
        l: NDArray[np.float64],
        u: NDArray[np.float64],
    ) -> None:
        self.n = q.size
        self.m = l.size
        factor = upper_cholesky(P.toarray()) if self.n <= WHITEN_MAX_VARS else None
        self.whitened = factor is not None
        settings = dict(OSQP_SETTINGS)
        if factor is not None:
            self._r = np.triu(factor)  # cho_factor leaves the strict lower triangle unset
            q = la.solve_triangular(self._r, q, trans="T", check_finite=False)
            A = sp.csc_matrix(la.solve_triangular(self._r, A.toarray().T, trans="T").T)
            P = sp.identity(self.n, format="csc")
            settings.update(eps_abs=WHITENED_EPS, eps_rel=WHITENED_EPS)
        self._solver = osqp.OSQP()
        a_ext = sp.vstack([sp.csc_matrix(A), sp.csc_matrix((1, self.n))], format="csc")
        self._solver.setup(
            sp.triu(P, format="csc"), q, a_ext, self._ext(l), self._ext(u), **settings
        )

    @staticmethod
    def _ext(bounds: NDArray[np.float64]) -> NDArray[np.float64]:
        """Bounds with the ``0 = 0`` row appended."""
        return np.append(bounds, 0.0)

    def solve(
        self,
        l: NDArray[np.float64],
        u: NDArray[np.float64],
        x0: NDArray[np.float64] | None,
        y0: NDArray[np.float64] | None,
        prunes: Callable[[NDArray[np.float64]], bool] | None = None,
        cutoff: float = np.inf,
    ) -> NodeSolution:
        """Solve with bounds ``l, u``, warm-started from ``(x0, y0)`` when given (``cutoff``
        is for :class:`~mjformation.miqp.node_dense.DenseNodeQP`; ADMM's test is ``prunes``).

        With ``prunes`` (a test on a dual vector, e.g. "its weak-duality bound reaches the
        incumbent"), ADMM runs in chunks of :data:`PRUNE_CHECK_ITERATIONS` and stops as soon
        as the current dual iterate passes the test (early termination: the node is settled
        without converging); the answer is then FAILED with that dual, which is all the
        caller needs.
        """
        self._solver.update(l=self._ext(l), u=self._ext(u))
        if x0 is not None and y0 is not None:
            self._solver.warm_start(x=self._r @ x0 if self.whitened else x0, y=self._ext(y0))
        else:
            self._solver.warm_start(x=np.zeros(self.n), y=np.zeros(self.m + 1))
        if prunes is None:
            return self._answer(self._solver.solve(raise_error=False), 0)
        limit = int(OSQP_SETTINGS["max_iter"])
        iters = 0
        while True:
            chunk = min(PRUNE_CHECK_ITERATIONS, limit - iters)
            self._solver.update_settings(max_iter=chunk)
            res = self._solver.solve(raise_error=False)
            iters += int(res.info.iter)
            status = osqp.SolverStatus(res.info.status_val)
            if status != osqp.SolverStatus.OSQP_MAX_ITER_REACHED or iters >= limit:
                break
            if prunes(np.nan_to_num(np.array(res.y[: self.m], dtype=float))):
                break
            self._solver.warm_start(x=res.x, y=res.y)
        self._solver.update_settings(max_iter=limit)
        return self._answer(res, iters - int(res.info.iter))

    def _answer(self, res: Any, earlier: int) -> NodeSolution:
        """A :class:`NodeSolution` from OSQP's result; ``earlier``: iterations of previous
        chunks."""
        info = res.info
        status = osqp.SolverStatus(info.status_val)
        iters = earlier + int(info.iter)
        if status in _INFEASIBLE:
            return NodeSolution(
                NodeStatus.INFEASIBLE,
                np.zeros(self.n),
                np.array(res.prim_inf_cert[: self.m]),
                iters,
            )
        if status in _UNBOUNDED:  # P is only semidefinite: never whitened
            cert = np.array(res.dual_inf_cert)
            return NodeSolution(NodeStatus.UNBOUNDED, cert, np.zeros(self.m), iters)
        x = np.nan_to_num(np.array(res.x, dtype=float))
        if self.whitened:
            x = la.solve_triangular(self._r, x, check_finite=False)  # x = R^-1 z
        y = np.nan_to_num(np.array(res.y[: self.m], dtype=float))
        kind = NodeStatus.SOLVED if status in _SOLVED else NodeStatus.FAILED
        return NodeSolution(kind, x, y, iters)
