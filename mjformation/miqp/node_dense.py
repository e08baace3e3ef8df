"""Node relaxations by a dense active-set solve (DAQP), warm-started from the parent.

For the condensed MPC QP (15 variables, hundreds of rows, many of them nearly parallel) ADMM
needs thousands of iterations per node, while a dual active-set method ends in a few
iterations on an exact KKT point. :class:`DenseNodeQP` has :class:`~mjformation.miqp.node_qp.
NodeQP`'s interface: ``P``'s factorisation is DAQP's (per call, cheap at this size); rows
without a finite bound are left out of the call; the parent's active set (signs of its
multipliers) seeds the child's working set.
"""

from __future__ import annotations

import daqp
import numpy as np
from numpy.typing import NDArray

from mjformation.miqp.exact_qp import PRIMAL_TOL
from mjformation.miqp.node_qp import NodeSolution, NodeStatus

_DAQP_INF = 1e30
#: DAQP constraint flags: active, lower bound active, equality (active and immutable).
_ACTIVE, _LOWER, _EQUALITY = 1, 2, 5


class DenseNodeQP:
    """Dense ``min 1/2 x'Px + q'x  s.t.  l <= A x <= u`` with varying ``l, u``.

    Args:
        P: (n, n) positive definite cost matrix.
        q: (n,) linear cost.
        A: (m, n) constraint matrix.
    """

    def __init__(
        self, P: NDArray[np.float64], q: NDArray[np.float64], A: NDArray[np.float64]
    ) -> None:
        self.n = q.size
        self.m = A.shape[0]
        self._P = np.ascontiguousarray(P, dtype=float)
        self._q = np.ascontiguousarray(q, dtype=float)
        self._A = np.ascontiguousarray(A, dtype=float)

    def solve(
        self,
        l: NDArray[np.float64],
        u: NDArray[np.float64],
        x0: NDArray[np.float64] | None,
        y0: NDArray[np.float64] | None,
    ) -> NodeSolution:
        """Solve with bounds ``l, u``; the parent's multipliers ``y0`` seed the working set.

        An infeasibility found from a warm working set is confirmed by a cold solve.
        """
        sol = self._solve(l, u, y0)
        if sol.status is NodeStatus.INFEASIBLE and y0 is not None:
            cold = self._solve(l, u, None)
            return NodeSolution(cold.status, cold.x, cold.y, sol.iterations + cold.iterations, True)
        return sol

    def _solve(
        self, l: NDArray[np.float64], u: NDArray[np.float64], y0: NDArray[np.float64] | None
    ) -> NodeSolution:
        """One DAQP call over the rows with a finite bound, warm when ``y0`` is given."""
        rows = np.flatnonzero(np.isfinite(l) | np.isfinite(u))
        lo, hi = l[rows], u[rows]
        sense = np.zeros(rows.size, dtype=np.int32)
        if y0 is not None:
            y_rows = y0[rows]
            sense[(y_rows > 0.0) & np.isfinite(hi)] = _ACTIVE
            sense[(y_rows < 0.0) & np.isfinite(lo)] = _ACTIVE | _LOWER
        sense[lo == hi] = _EQUALITY
        x, _, flag, info = daqp.solve(
            self._P,
            self._q,
            np.ascontiguousarray(self._A[rows]),
            np.minimum(hi, _DAQP_INF),
            np.maximum(lo, -_DAQP_INF),
            sense,
            primal_tol=PRIMAL_TOL,
            iter_limit=100000,
        )
        iters = int(info["iterations"])
        if flag == -1:  # DAQP leaves no certificate: y is zero, the proof is the active set's
            zeros = np.zeros(self.m)
            return NodeSolution(NodeStatus.INFEASIBLE, np.zeros(self.n), zeros, iters, exact=True)
        lam = np.zeros(self.m)
        lam[rows] = info["lam"]
        if flag != 1:
            return NodeSolution(NodeStatus.FAILED, np.zeros(self.n), np.zeros(self.m), iters)
        return NodeSolution(NodeStatus.SOLVED, np.array(x, dtype=float), lam, iters, exact=True)
