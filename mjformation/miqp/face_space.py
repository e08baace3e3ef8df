"""Branching on which face of each disjunction holds, over a presolved disjunctive QP.

The node QP has one row per class of parallel rows (:mod:`mjformation.miqp.presolve`): the
plain rows always, the faces chosen by the node intersected into their class, other faces
left out (their relaxed rows only shrink the relaxation; leaving them out keeps the node bound
valid and the solve small). Leaves add the relaxed rows that the presolve kept, so incumbents
satisfy every row of the problem. A disjunction whose faces the relaxed point already
satisfies needs no decision: when that holds for all undecided disjunctions the point is
feasible. Otherwise a violated disjunction is split into one child per face, the caller's
hinted face first. Each child inherits a bound raised by the one-row dual step
``delta^2 / (2 d'P^-1 d)`` (see :meth:`FaceSpace.branch`).

Leaves are checked in the problem as given: the disjunctive QP's own rows, or, for a MIQP that
was condensed, the MIQP's rows and integrality at the lifted point.
"""

from __future__ import annotations

import functools

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
from numpy.typing import NDArray

from mjformation.miqp.condense import Condensation
from mjformation.miqp.disjunctive import DisjunctiveQP
from mjformation.miqp.dual_bound import LagrangianBound
from mjformation.miqp.exact_qp import ExactSolution, ExactSolveError, solve_exact
from mjformation.miqp.factor_memo import upper_cholesky
from mjformation.miqp.kernels import (
    TOUCH_TOL,
    branching_group,
    chosen_bounds,
    face_violations,
    satisfied_faces,
)
from mjformation.miqp.node_dense import DenseNodeQP
from mjformation.miqp.node_qp import NodeQP
from mjformation.miqp.presolve import presolve
from mjformation.miqp.problem import MIQP
from mjformation.miqp.search_space import Children, Decisions, Leaf, Point
from mjformation.miqp.solve_memo import SolveMemo


class FaceSpace:
    """Face branching for a disjunctive QP (or a condensed MIQP).

    Args:
        qp: the disjunctive QP.
        face_hint: (G,) expected face index per group, -1 where unknown.
        sat_tol: row violation under which a relaxed point counts as satisfying a face.
        feas_tol: acceptance tolerance of leaves in the problem's rows.
        dense_nodes: solve node relaxations with DAQP (dense active set) instead of OSQP.
        lift: for a condensed MIQP, its condensation and the MIQP (leaves are MIQP points).
        memo: the solver's memo of its last solve (row classes, DAQP workspace), or None.
    """

    def __init__(
        self,
        qp: DisjunctiveQP,
        face_hint: NDArray[np.int64],
        sat_tol: float,
        feas_tol: float,
        dense_nodes: bool,
        lift: tuple[Condensation, MIQP] | None = None,
        memo: SolveMemo | None = None,
    ) -> None:
        self._qp = qp
        self._lift = lift
        self._sat_tol = sat_tol
        self._feas_tol = feas_tol
        pre = presolve(qp, None if memo is None else memo.classes(qp.A, qp.F))
        self._pre = pre
        self.proven_infeasible = pre.infeasible
        self.exact_iterations = 0
        self._hint = pre.decisions_of(face_hint)
        self._n_dis = pre.table.shape[0]
        self._valid = pre.table >= 0
        self._safe_table = np.where(self._valid, pre.table, 0)
        self._base_touching = np.flatnonzero(_touching(pre.base_l, pre.base_u))
        self._leaf_touching = np.flatnonzero(_touching(pre.leaf_l, pre.leaf_u))
        D = pre.D
        self.qp: NodeQP | DenseNodeQP
        if dense_nodes:
            self.qp = DenseNodeQP(qp.P, qp.q, D) if memo is None else memo.workspace(qp.P, qp.q, D)
        else:
            self.qp = NodeQP(  # free rows at set-up: every node sets its own bounds
                sp.csc_matrix(qp.P),
                qp.q,
                sp.csc_matrix(D),
                np.full(D.shape[0], -np.inf),
                np.full(D.shape[0], np.inf),
            )
        # The kept faces in table order (G', K); padding reads face 0 and is masked. No face
        # kept in a group means the presolve proved infeasibility: nothing is searched.
        any_face = pre.face_class.size > 0
        pad = self._safe_table
        self._class_table = pre.face_class[pad] if any_face else np.zeros_like(pad)
        self._l_table = pre.face_l[pad] if any_face else np.zeros(pad.shape)
        self._u_table = pre.face_u[pad] if any_face else np.zeros(pad.shape)
        self._dual_steps = False
        self._gain_scale: NDArray[np.float64] | None = None  # at the first branching

    @functools.cached_property
    def _root_bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The root relaxation's class bounds (every leaf's root check reads them)."""
        return self.node_bounds(self.root())

    @functools.cached_property
    def bound(self) -> LagrangianBound:
        """The weak-duality bound over the class rows, set up when a node first needs it (a
        solve whose seeded leaf closes the root never does)."""
        qp = self._qp
        return LagrangianBound(qp.P, qp.q, self._pre.D, np.full(qp.n, -1, dtype=np.int64))

    def _gains(self) -> tuple[bool, NDArray[np.float64]]:
        """Whether children get one-row dual steps, and ``2 d'P^-1 d`` per kept face (G', K).

        None without a Cholesky factor of ``P``: then a face's violation ranks it and children
        inherit the parent's bound. Computed when a node first branches (most solves of the
        paper's MIQPs end at the root)."""
        if self._gain_scale is None:
            factor = upper_cholesky(self._qp.P)
            self._dual_steps = factor is not None
            self._gain_scale = np.ones(self._safe_table.shape)
            if factor is not None:
                half = la.solve_triangular(
                    factor, self._pre.D.T, trans="T", lower=False, check_finite=False
                )
                norm = np.sum(half * half, axis=0)[self._class_table]  # d'P^-1 d per face
                self._gain_scale = 2.0 * np.maximum(norm, 1e-300)
        return self._dual_steps, self._gain_scale

    def root(self) -> Decisions:
        """No face chosen."""
        return np.full(self._n_dis, -1, dtype=np.int64)

    def node_bounds(self, decisions: Decisions) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Class bounds of the plain rows intersected with the chosen faces."""
        return self._bounds(decisions, self._pre.base_l, self._pre.base_u, self._base_touching)

    def _bounds(
        self,
        decisions: Decisions,
        l0: NDArray[np.float64],
        u0: NDArray[np.float64],
        touching0: NDArray[np.int64],
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``l0, u0`` intersected with the chosen faces' intervals; bounds that cross by
        round-off (:func:`_touching`) made equal. Only the chosen faces' classes and
        ``touching0`` (those of ``l0, u0`` itself) can cross."""
        pre = self._pre
        return chosen_bounds(
            decisions, pre.table, pre.face_class, pre.face_l, pre.face_u, l0, u0, touching0
        )

    def is_complete(self, decisions: Decisions) -> bool:
        """Every disjunction has a chosen face."""
        return bool(np.all(decisions >= 0))

    def _violations(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """(G', K) violation of each kept face's enforced interval at ``x``; inf on padding."""
        fx = self._pre.D @ x
        return face_violations(fx, self._class_table, self._l_table, self._u_table, self._valid)

    def candidate(self, x: NDArray[np.float64], decisions: Decisions) -> Decisions | None:
        """Satisfied faces for all undecided disjunctions (hinted face preferred), or None."""
        satisfied, complete = satisfied_faces(
            self._violations(x), decisions, self._hint, self._sat_tol
        )
        return complete if satisfied else None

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
        """The faces fixed, the kept relaxed rows added, solved exactly and checked in the
        problem as given (see the module docstring)."""
        pre = self._pre
        l, u = self._bounds(decisions, pre.leaf_l, pre.leaf_u, self._leaf_touching)
        if np.any(l > u):
            return None  # two parallel rows with disjoint intervals
        sol = self._exact(l, u)
        if sol is None:
            return None
        faces = pre.faces_of(decisions)
        if self._lift is None:
            x, objective = sol.x, self._qp.objective(sol.x)
            violation = self._qp.max_violation(x, faces)
        else:
            cond, prob = self._lift
            x = cond.full_x(prob.n, sol.x, faces)
            objective = prob.objective(x)
            violation = prob.max_violation(x)
        if violation > self._feas_tol:
            raise ExactSolveError(f"leaf point violates the problem's rows by {violation:.3g}")
        return Leaf(x, objective, faces, self._solves_root(sol.y, l, u))

    def _solves_root(
        self, y: NDArray[np.float64], l: NDArray[np.float64], u: NDArray[np.float64]
    ) -> bool:
        """Whether a leaf's exact KKT point with multipliers ``y`` (bounds ``l, u``) is one
        of the root relaxation: the same rows and stationarity, the leaf's bounds inside the
        root's, and every nonzero multiplier on a bound the root has too (an upper one for
        ``y > 0``, a lower one for ``y < 0``). The root's optimum is then the leaf's
        objective, the least of all."""
        root_l, root_u = self._root_bounds
        upper_ok = (y <= 0.0) | (u == root_u)
        lower_ok = (y >= 0.0) | (l == root_l)
        return bool(np.all(upper_ok & lower_ok))

    def exact_node(self, decisions: Decisions) -> ExactSolution | None:
        """Dense exact solve of the node relaxation (multipliers over all classes)."""
        l, u = self.node_bounds(decisions)
        return self._exact(l, u)

    def _exact(self, l: NDArray[np.float64], u: NDArray[np.float64]) -> ExactSolution | None:
        """Exact solve over the class rows (multipliers over all classes); on the node
        workspace when the nodes run on DAQP."""
        if isinstance(self.qp, DenseNodeQP):
            sol = self.qp.exact(l, u)
        else:
            rows = np.flatnonzero(np.isfinite(l) | np.isfinite(u))
            part = solve_exact(self._qp.P, self._qp.q, self._pre.D[rows], l[rows], u[rows])
            sol = None
            if part is not None:
                y = np.zeros(l.size)
                y[rows] = part.y
                sol = ExactSolution(part.x, y, part.objective, part.iterations)
        if sol is not None:
            self.exact_iterations += sol.iterations
        return sol

    def branch(self, x: Point, decisions: Decisions, select: Point | None = None) -> Children:
        """One child per face of the undecided disjunction whose best child gains most at
        ``select`` (default ``x``), in the order of their gains at ``x``.

        Adding face row ``d'x >= b`` (violated by ``delta`` at the Lagrangian minimiser
        ``x = x(y)``) to the node raises the dual by ``max_t t delta - t^2 d'P^-1 d / 2
        = delta^2 / (2 d'P^-1 d)`` at ``(y, t)``: a valid bound for the child before it is
        solved, whichever disjunction is split. Children: hinted face first, then by
        increasing gain.
        """
        squared, gain_scale = self._gains()
        viol = self._violations(x)
        chooser = viol if select is None else self._violations(select)
        k, gain_k = branching_group(chooser, viol, decisions, gain_scale, squared)
        by_gain = np.argsort(gain_k, kind="stable")
        order: list[int] = by_gain[self._valid[k, by_gain]].tolist()
        hint = int(self._hint[k])
        if hint >= 0 and hint in order:
            order.remove(hint)
            order.insert(0, hint)
        children = []
        for p in order:
            child = decisions.copy()
            child[k] = p
            children.append((child, float(gain_k[p]) if squared else 0.0))
        return children

    def decisions_of(self, x: NDArray[np.float64]) -> Decisions | None:
        """Decisions matching a full point: per group the first face whose binary is at its
        holding value (condensed MIQP) or the face of largest slack (disjunctive QP); None
        when a group has none."""
        if self._lift is None:
            faces = self._qp.best_faces(x)
            slack = self._qp.face_slack(x)[self._qp.table[np.arange(faces.size), faces]]
            if np.any(slack < -self._feas_tol):
                return None
        else:
            cond = self._lift[0]
            table = cond.qp.table
            held = np.abs(x[cond.face_binary] - cond.holds_at) < 0.5
            held_t = np.where(table >= 0, held[np.maximum(table, 0)], False)
            if not np.all(np.any(held_t, axis=1)):
                return None
            faces = np.argmax(held_t, axis=1)
        decisions = self._pre.decisions_of(faces.astype(np.int64))
        return None if np.any(decisions < 0) else decisions

    def hinted(self) -> Decisions | None:
        """The hint when it names a face for every disjunction."""
        if np.any(self._hint < 0):
            return None
        return self._hint.copy()


def _touching(l: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Where a lower bound exceeds its upper bound by round-off only (1e-12 relative)."""
    return (l > u) & (l <= u + TOUCH_TOL * np.maximum(1.0, np.abs(u)))
