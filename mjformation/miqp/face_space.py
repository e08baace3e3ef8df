"""Branching on which face of each big-M disjunction holds, over the condensed QP.

The node QP is the continuous QP of :mod:`mjformation.miqp.condense`: rows without binaries
always, the faces chosen by the node enforced, all other face rows dropped (their big-M
relaxed form only shrinks the relaxation; leaving it out keeps the node bound valid and the
solve small). Leaves keep the relaxed rows, so incumbents satisfy every MIQP row.
A disjunction whose faces the relaxed point already satisfies needs no decision: when that
holds for all undecided disjunctions the point is integer-feasible (binaries: chosen face 0,
others 1). Otherwise a violated disjunction is split into one child per face, the caller's
hinted face first. Each child inherits a bound raised by the one-row dual step
``delta^2 / (2 a'P^-1 a)`` (see :meth:`FaceSpace.branch`).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
from numpy.typing import NDArray

from mjformation.miqp.condense import Condensation
from mjformation.miqp.dual_bound import LagrangianBound
from mjformation.miqp.exact_qp import ExactSolution, ExactSolveError, solve_exact
from mjformation.miqp.node_dense import DenseNodeQP
from mjformation.miqp.node_qp import NodeQP
from mjformation.miqp.problem import MIQP
from mjformation.miqp.search_space import Decisions, Leaf


class FaceSpace:
    """Face branching for a condensable MIQP.

    Args:
        prob: the MIQP.
        cond: its condensation.
        face_hint: (D,) expected face per disjunction, -1 where unknown.
        sat_tol: row violation under which a relaxed point counts as satisfying a face.
        feas_tol: acceptance tolerance of leaves in the original MIQP rows.
        dense_nodes: solve node relaxations with the dense active-set solver instead of OSQP.
    """

    def __init__(
        self,
        prob: MIQP,
        cond: Condensation,
        face_hint: NDArray[np.int64],
        sat_tol: float,
        feas_tol: float,
        dense_nodes: bool,
    ) -> None:
        self._prob = prob
        self._c = cond
        self._hint = face_hint
        self._sat_tol = sat_tol
        self._feas_tol = feas_tol
        self._n_dis = cond.table.shape[0]
        self._valid = cond.table >= 0
        self._safe_table = np.where(self._valid, cond.table, 0)
        self._a_face = cond.A[cond.face_row]
        # Node relaxations drop the relaxed face rows (a weaker, still valid relaxation);
        # leaves keep them (``l_base``, ``u_base``).
        self._node_l = cond.l_base.copy()
        self._node_u = cond.u_base.copy()
        self._node_l[cond.face_row] = -np.inf
        self._node_u[cond.face_row] = np.inf
        self.qp: NodeQP | DenseNodeQP = (
            DenseNodeQP(cond.P, cond.q, cond.A)
            if dense_nodes
            else NodeQP(
                sp.csc_matrix(cond.P), cond.q, sp.csc_matrix(cond.A), self._node_l, self._node_u
            )
        )
        self.bound = LagrangianBound(
            cond.P, cond.q, cond.A, np.full(cond.q.size, -1, dtype=np.int64)
        )
        try:
            factor = la.cho_factor(cond.P)
        except la.LinAlgError:
            self._face_norm: NDArray[np.float64] | None = None  # no one-row dual steps
        else:
            p_inv = la.cho_solve(factor, np.eye(cond.q.size))
            self._face_norm = np.sum((self._a_face @ p_inv) * self._a_face, axis=1)

    def root(self) -> Decisions:
        """No face chosen."""
        return np.full(self._n_dis, -1, dtype=np.int64)

    def node_bounds(self, decisions: Decisions) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Rows without binaries and the chosen faces; other face rows dropped (free)."""
        return self._bounds(decisions, self._node_l, self._node_u)

    def _bounds(
        self, decisions: Decisions, l0: NDArray[np.float64], u0: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``l0, u0`` with the chosen faces' rows enforced."""
        c = self._c
        l = l0.copy()
        u = u0.copy()
        decided = np.flatnonzero(decisions >= 0)
        faces = c.table[decided, decisions[decided]]
        l[c.face_row[faces]] = c.face_l[faces]
        u[c.face_row[faces]] = c.face_u[faces]
        return l, u

    def is_complete(self, decisions: Decisions) -> bool:
        """Every disjunction has a chosen face."""
        return bool(np.all(decisions >= 0))

    def _violations(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """(D, K) violation of each face's enforced row at ``x``; inf on padding."""
        ax = self._a_face @ x
        viol = np.maximum(np.maximum(self._c.face_l - ax, ax - self._c.face_u), 0.0)
        return np.where(self._valid, viol[self._safe_table], np.inf)

    def candidate(self, x: NDArray[np.float64], decisions: Decisions) -> Decisions | None:
        """Satisfied faces for all undecided disjunctions (hinted face preferred), or None."""
        viol = self._violations(x)
        und = np.flatnonzero(decisions < 0)
        if und.size and np.max(np.min(viol[und], axis=1)) > self._sat_tol:
            return None
        complete = decisions.copy()
        complete[und] = np.argmin(viol[und], axis=1)
        hint = self._hint[und]
        has_hint = hint >= 0
        rows = und[has_hint]
        ok = viol[rows, hint[has_hint]] <= self._sat_tol
        complete[rows[ok]] = hint[has_hint][ok]
        return complete

    def rounded(self, x: NDArray[np.float64], decisions: Decisions) -> Decisions:
        """Per undecided disjunction: a face ``x`` satisfies (hinted one preferred), else the
        hinted face, else the least violated one."""
        viol = self._violations(x)
        und = np.flatnonzero(decisions < 0)
        complete = decisions.copy()
        complete[und] = np.argmin(viol[und], axis=1)
        hint = self._hint[und]
        satisfied = np.min(viol[und], axis=1) <= self._sat_tol
        hint_ok = viol[und, np.maximum(hint, 0)] <= self._sat_tol
        use_hint = (hint >= 0) & (hint_ok | ~satisfied)
        complete[und[use_hint]] = hint[use_hint]
        return complete

    def leaf(self, decisions: Decisions) -> Leaf | None:
        """Condensed QP with the faces fixed and the others' big-M rows relaxed (``b = 1``),
        solved exactly, mapped back and checked."""
        l, u = self._bounds(decisions, self._c.l_base, self._c.u_base)
        sol = solve_exact(self._c.P, self._c.q, self._c.A, l, u)
        if sol is None:
            return None
        x = self._c.full_x(self._prob, sol.x, decisions)
        violation = self._prob.max_violation(x)
        if violation > self._feas_tol:
            raise ExactSolveError(f"leaf point violates the MIQP rows by {violation:.3g}")
        return Leaf(x, self._prob.objective(x))

    def exact_node(self, decisions: Decisions) -> ExactSolution | None:
        """Dense exact solve of the node relaxation."""
        l, u = self.node_bounds(decisions)
        return solve_exact(self._c.P, self._c.q, self._c.A, l, u)

    def branch(self, x: NDArray[np.float64], decisions: Decisions) -> list[tuple[Decisions, float]]:
        """One child per face of the undecided disjunction whose best child gains most.

        Adding face row ``a'x >= b`` (violated by ``delta`` at the Lagrangian minimiser
        ``x = x(y)``) to the node raises the dual by ``max_t t delta - t^2 a'P^-1 a / 2
        = delta^2 / (2 a'P^-1 a)`` at ``(y, t)``: a valid bound for the child before it is
        solved. Children: hinted face first, then by increasing gain.
        """
        viol = self._violations(x)
        und = np.flatnonzero(decisions < 0)
        if self._face_norm is None:
            gain = np.where(self._valid, viol, np.inf)
        else:
            norm = self._face_norm[self._safe_table]
            gain = np.where(self._valid, viol**2 / (2.0 * np.maximum(norm, 1e-300)), np.inf)
        k = int(und[np.argmax(np.min(gain[und], axis=1))])
        order = [int(p) for p in np.argsort(gain[k], kind="stable") if self._valid[k, p]]
        hint = int(self._hint[k])
        if hint >= 0 and hint in order:
            order.remove(hint)
            order.insert(0, hint)
        children = []
        for p in order:
            child = decisions.copy()
            child[k] = p
            children.append((child, float(gain[k, p]) if self._face_norm is not None else 0.0))
        return children

    def decisions_of(self, x: NDArray[np.float64]) -> Decisions | None:
        """First face with binary 0 in each disjunction; None if a disjunction has none."""
        relaxed = np.where(self._valid, x[self._c.face_binary[self._safe_table]] > 0.5, True)
        if np.any(np.all(relaxed, axis=1)):
            return None
        return np.argmin(relaxed, axis=1).astype(np.int64)

    def hinted(self) -> Decisions | None:
        """The hint when it names a face for every disjunction."""
        if np.any(self._hint < 0):
            return None
        return self._hint.copy()
