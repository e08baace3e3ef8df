"""Branching on single binaries of the full MIQP (the generic search space).

The node QP holds ``[A; E_B]``: the MIQP rows and one row ``x_j`` per binary, whose bounds
``[0, 1]`` become ``[v, v]`` when the node fixes ``x_j = v``. The most fractional free binary is
branched on, rounding direction first.

When ``P`` is only semidefinite because binaries carry no (or too little) cost, the dense node
solver still applies to ``P + eps E_B'E_B`` and ``q - eps/2 E_B'1``: the added term
``eps/2 sum_j (x_j^2 - x_j)`` is 0 at every binary point and <= 0 on ``[0, 1]``, so each node
relaxation is a relaxation of the same MIQP (its bound stays valid) and leaves, solved with the
original cost at fixed binaries, are unchanged. This reformulation is exact. A cost that stays
semidefinite (on continuous variables) runs on DAQP's nodes too, with proximal-point
iterations, when HiGHS proves that no recession direction of the rows lowers it
(:func:`~mjformation.miqp.unbounded.descent_ray`: every node QP is then bounded below);
otherwise on OSQP's, whose certificate tells an unbounded node.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from mjformation.miqp.compiled_search import has_big_m_row, relaxed_on_binaries
from mjformation.miqp.dual_bound import LagrangianBound
from mjformation.miqp.exact_qp import ExactSolution, ExactSolveError, solve_confirmed
from mjformation.miqp.node_dense import DenseNodeQP
from mjformation.miqp.node_qp import NodeQP
from mjformation.miqp.problem import MIQP
from mjformation.miqp.search_space import Children, Decisions, Leaf, Point
from mjformation.miqp.unbounded import descent_ray


def definite_on_binaries(
    P: NDArray[np.float64], q: NDArray[np.float64], binary: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``P + eps E_B'E_B`` and ``q - eps/2 E_B'1`` (see the module docstring; ``eps`` is
    :data:`~mjformation.miqp.compiled_search.BINARY_EPS` relative to ``max(1, max |P_ij|)``)."""
    return relaxed_on_binaries(np.ascontiguousarray(P, dtype=float), q, binary)


def big_m_rows(A: NDArray[np.float64], binary: NDArray[np.int64]) -> bool:
    """Whether some row of ``A`` is a big-M row
    (:data:`~mjformation.miqp.compiled_search.BIG_M_RATIO`). A fixed binary's row
    and such a row are nearly parallel (angle about ``1/M``), and DAQP then declared feasible
    nodes infeasible: on 60 random facility-type MIQPs (``x_c <= M b_j``, M from 10 to 1e6)
    it was wrong on 20, from M about 5e3, so fixings are eliminated first
    (:data:`~mjformation.miqp.exact_qp.EQ_REDUCTION`; 0 of 60 wrong). Only then: the
    elimination costs each node a factorization (3-4x on the random benchmark set). A
    per-row test: a big M routed through an auxiliary continuous variable is not seen, and a
    binary column merely scaled up is taken for one (slower, not wrong); the elimination
    concerns fixed binaries, a free one at its bound keeps its two rows."""
    is_binary = np.zeros(A.shape[1], dtype=bool)
    is_binary[binary] = True
    return bool(has_big_m_row(np.ascontiguousarray(A, dtype=float), is_binary))


class BinarySpace:
    """Generic binary branching for ``prob``.

    Args:
        prob: the MIQP.
        int_tol: distance to 0/1 under which a relaxed binary counts as integral.
        feas_tol: acceptance tolerance of leaves in the original rows.
        dense_nodes: solve node relaxations with the dense active-set solver instead of OSQP
            (only used when ``P`` is positive definite).
    """

    def __init__(self, prob: MIQP, int_tol: float, feas_tol: float, dense_nodes: bool) -> None:
        self._prob = prob
        self._int_tol = int_tol
        self._feas_tol = feas_tol
        self._bin = prob.binary
        nb = self._bin.size
        m = prob.m
        self._m = m
        e_b = np.zeros((nb, prob.n))
        e_b[np.arange(nb), self._bin] = 1.0
        self._a_dense = np.vstack([prob.A.toarray(), e_b])
        self._p_dense = prob.P.toarray()
        self._l0 = np.concatenate([prob.l, np.zeros(nb)])
        self._u0 = np.concatenate([prob.u, np.ones(nb)])
        box_rows = np.full(prob.n, -1, dtype=np.int64)
        box_rows[self._bin] = m + np.arange(nb)
        self.proven_infeasible = False
        self.exact_iterations = 0
        self._p_relax, self._q_relax = self._p_dense, prob.q
        dense = None
        if dense_nodes:
            dense = LagrangianBound(self._p_dense, prob.q, self._a_dense, box_rows)
            if not dense.definite and nb:
                relax = definite_on_binaries(self._p_dense, prob.q, self._bin)
                self._p_relax, self._q_relax = relax
                dense = LagrangianBound(self._p_relax, self._q_relax, self._a_dense, box_rows)
        self.qp: NodeQP | DenseNodeQP
        # DAQP (proximal iterations) takes a semidefinite cost too when no node QP is
        # unbounded below; OSQP's certificate handles the rest.
        if dense is not None and (dense.definite or descent_ray(prob) is False):
            self.bound = dense
            eliminate = big_m_rows(self._a_dense[:m], self._bin)
            self.qp = DenseNodeQP(
                self._p_relax, self._q_relax, self._a_dense, eliminate, confirm_infeasible=True
            )
        else:
            self._p_relax, self._q_relax = self._p_dense, prob.q
            a_aug = sp.csc_matrix(self._a_dense)
            self.bound = LagrangianBound(prob.P, prob.q, a_aug, box_rows)
            self.qp = NodeQP(prob.P, prob.q, a_aug, self._l0, self._u0)
        self._cont = np.setdiff1d(np.arange(prob.n), self._bin)
        touches_cont = np.any(self._a_dense[:m, self._cont] != 0.0, axis=1)
        self._cont_rows = np.flatnonzero(touches_cont)
        self._fixed_rows = np.flatnonzero(~touches_cont)

    def root(self) -> Decisions:
        """All binaries free."""
        return np.full(self._bin.size, -1, dtype=np.int64)

    def node_bounds(self, decisions: Decisions) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Binary rows fixed where decided."""
        l = self._l0.copy()
        u = self._u0.copy()
        fixed = np.flatnonzero(decisions >= 0)
        l[self._m + fixed] = decisions[fixed]
        u[self._m + fixed] = decisions[fixed]
        return l, u

    def is_complete(self, decisions: Decisions) -> bool:
        """Every binary fixed."""
        return bool(np.all(decisions >= 0))

    def candidate(self, x: NDArray[np.float64], decisions: Decisions) -> Decisions | None:
        """Rounded binaries when every free one is within ``int_tol`` of 0 or 1."""
        xb = x[self._bin]
        rounded = np.clip(np.rint(xb), 0, 1).astype(np.int64)
        free = decisions < 0
        if np.any(np.abs(xb[free] - rounded[free]) > self._int_tol):
            return None
        return np.where(free, rounded, decisions)

    def rounded(self, x: NDArray[np.float64], decisions: Decisions) -> Decisions:
        """Free binaries rounded to the nearer of 0 and 1."""
        rounded = np.clip(np.rint(x[self._bin]), 0, 1).astype(np.int64)
        return np.where(decisions < 0, rounded, decisions)

    def leaf(self, decisions: Decisions) -> Leaf | None:
        """Continuous QP with the binaries fixed, solved exactly, checked in the MIQP rows."""
        prob = self._prob
        x = np.zeros(prob.n)
        x[self._bin] = decisions
        fixed_rows = self._fixed_rows
        ax = self._a_dense[fixed_rows] @ x
        if np.any(ax < prob.l[fixed_rows] - self._feas_tol) or np.any(
            ax > prob.u[fixed_rows] + self._feas_tol
        ):
            return None  # a row on binaries only is violated
        if isinstance(self.qp, DenseNodeQP):
            # The node workspace with every binary row fixed is the leaf QP: the eps term of
            # the reformulation is 0 at binary points.
            sol = self.qp.exact(*self.node_bounds(decisions))
            if sol is None:
                return None
            self.exact_iterations += sol.iterations
            x[self._cont] = sol.x[self._cont]
        elif self._cont.size:
            c = self._cont
            rows = self._cont_rows
            shift = self._a_dense[rows] @ x
            sol = solve_confirmed(
                self._p_dense[np.ix_(c, c)],
                prob.q[c] + self._p_dense[np.ix_(c, self._bin)] @ x[self._bin],
                self._a_dense[np.ix_(rows, c)],
                prob.l[rows] - shift,
                prob.u[rows] - shift,
            )
            if sol is None:
                return None
            self.exact_iterations += sol.iterations
            x[c] = sol.x
        violation = prob.max_violation(x)
        if violation > self._feas_tol:
            raise ExactSolveError(f"leaf point violates the MIQP rows by {violation:.3g}")
        return Leaf(x, prob.objective(x))

    def exact_node(self, decisions: Decisions) -> ExactSolution | None:
        """Dense exact solve of the node relaxation."""
        l, u = self.node_bounds(decisions)
        if isinstance(self.qp, DenseNodeQP):
            sol = self.qp.exact(l, u)
        else:
            sol = solve_confirmed(self._p_relax, self._q_relax, self._a_dense, l, u)
        if sol is not None:
            self.exact_iterations += sol.iterations
        return sol

    def branch(self, x: Point, decisions: Decisions, select: Point | None = None) -> Children:
        """Two children on the most fractional free binary at ``select`` (default ``x``), the
        nearer value first (no bound increment: the binary's box row already carries its
        multiplier)."""
        if select is not None:
            x = select
        free = np.flatnonzero(decisions < 0)
        xb = np.clip(x[self._bin[free]], 0.0, 1.0)
        j = int(free[np.argmax(np.minimum(xb, 1.0 - xb))])
        first = int(np.clip(np.rint(x[self._bin[j]]), 0, 1))
        children = []
        for value in (first, 1 - first):
            child = decisions.copy()
            child[j] = value
            children.append((child, 0.0))
        return children

    def decisions_of(self, x: NDArray[np.float64]) -> Decisions | None:
        """The point's binaries, rounded."""
        return np.clip(np.rint(x[self._bin]), 0, 1).astype(np.int64)

    def hinted(self) -> Decisions | None:
        """Face hints do not apply to binary branching."""
        return None
