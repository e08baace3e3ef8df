"""Node relaxations by a dense active-set solve (DAQP), warm-started from the parent.

For the condensed MPC QP (15 variables, hundreds of rows, many of them nearly parallel) ADMM
needs thousands of iterations per node, while a dual active-set method ends in a few
iterations on an exact KKT point. :class:`DenseNodeQP` has :class:`~mjformation.miqp.node_qp.
NodeQP`'s interface: one DAQP workspace per solve, factored once; the parent's active set
(signs of its multipliers) seeds the child's working set.

Early termination: DAQP is a dual method, so the objective of its working set's subproblem
rises from iteration to iteration and is, by weak duality, a lower bound on the node's
optimum. Given the search's cutoff (the incumbent's objective less the gap tolerance), DAQP
stops once that bound passes it (its ``fval_bound``, on ``J + 1/2 q'P^-1 q``, set above the
cutoff by a margin that covers the rounding of the shift ``1/2 q'P^-1 q``, so a cut never
drops a node the cutoff would keep; cuts are off under proximal-point iterations, which DAQP
runs when ``P`` is not well conditioned, :func:`~mjformation.miqp.exact_qp.proximal_eps`, the
only case where that rounding could approach the margin): the node is CUT, closed just above
the cutoff without its optimum. DAQP reports a cut with its infeasibility flag; either way no
point of the node beats the cutoff. Both tests are proofs only at a dual-feasible working set,
which a cold start keeps throughout; a warm start need not be one. On a big-M MIQP (facility
rows ``x_c <= M b``, ``M = 201``) a child fixing a binary, warm from its parent, was cut at
every cutoff from -0.88 to -17, while its optimum is -17.66: the search returned -0.88 as
optimal. So only cold solves get the cutoff; a warm solve runs to its optimum. Measured
against confirming each warm cut cold: the same answers, on obstacle-on-path's 1009 commits
3741 DAQP iterations against 5467; on twelve random MIQPs (7 binaries) 1775, the count with
no cuts at all (trusting warm cuts, unsound, gave 1302).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import daqp
import numpy as np
import scipy.linalg as la
from numpy.typing import NDArray

from mjformation.miqp.exact_qp import (
    EQ_REDUCTION,
    LOOSE_PRIMAL_TOL,
    PRIMAL_TOL,
    ExactSolution,
    ExactSolveError,
    proximal_eps,
    solve_exact,
)
from mjformation.miqp.factor_memo import upper_cholesky
from mjformation.miqp.kernels import daqp_bounds
from mjformation.miqp.lp_feasibility import rows_feasible
from mjformation.miqp.node_qp import NodeSolution, NodeStatus

_DAQP_INF = 1e30
#: Relative margin (of ``max(1, |cutoff|, 1/2 q'P^-1 q)``) above the cutoff for DAQP's bound.
#: Cuts run only without proximal-point iterations, so with ``rcond(R) >= 1e-5`` (``P = R'R``,
#: :data:`~mjformation.miqp.exact_qp.PROX_RCOND`): the shift's relative rounding error, about
#: ``2 eps cond(R) <= 4.4e-11``, is then below a twentieth of the margin.
CUTOFF_MARGIN = 1e-9
#: DAQP constraint flags: active, lower bound active, equality (active and immutable).
_ACTIVE, _LOWER, _EQUALITY = 1, 2, 5
#: DAQP's exit flag for a working set of equalities it calls inconsistent (overdetermined):
#: on rows with coefficients of 1e-12 to 1e-9 beside ones of order 1 it said so of a leaf that
#: it solves at a looser tolerance, so with ``confirm_infeasible`` HiGHS decides it too.
_OVERDETERMINED = -6
#: DAQP's exit flag for an unbounded QP (a semidefinite cost under proximal iterations).
_UNBOUNDED = -3


class DenseNodeQP:
    """Dense ``min 1/2 x'Px + q'x  s.t.  l <= A x <= u`` with varying ``l, u``.

    One DAQP workspace (:class:`daqp.Model`) is set up per branch-and-bound solve: ``P`` is
    factored and ``A`` transformed once, a node only updates bounds and the warm working set
    (about 15x cheaper than a fresh ``daqp.solve`` at 100 variables). Rows without a finite
    bound get DAQP's infinity and never enter the working set.

    Args:
        P: (n, n) positive semidefinite cost matrix (proximal-point iterations where it is
            not well conditioned, :func:`~mjformation.miqp.exact_qp.proximal_eps`).
        q: (n,) linear cost.
        A: (m, n) constraint matrix.
        eliminate_equalities: DAQP eliminates equality rows (a node's fixed binaries) before
            it iterates (:data:`~mjformation.miqp.exact_qp.EQ_REDUCTION`; see
            :func:`~mjformation.miqp.binary_space.big_m_rows` for when).
        confirm_infeasible: a node DAQP calls infeasible (or its equalities inconsistent) is
            closed only when HiGHS proves its rows infeasible
            (:mod:`~mjformation.miqp.lp_feasibility`); otherwise it is re-solved at DAQP's
            default primal tolerance, and FAILED if that fails too. Cuts are then off:
            DAQP's "bound passed" is its infeasibility flag, which is not trusted. For MIQPs
            of unknown scaling (:class:`~mjformation.miqp.binary_space.BinarySpace`).
    """

    def __init__(
        self,
        P: NDArray[np.float64],
        q: NDArray[np.float64],
        A: NDArray[np.float64],
        eliminate_equalities: bool = False,
        confirm_infeasible: bool = False,
    ) -> None:
        self.n = q.size
        self._confirm = confirm_infeasible
        self.m = A.shape[0]
        # Private copies: DAQP keeps references to its arrays, and :meth:`serves` compares
        # later matrices with these.
        self._p = np.array(P, dtype=float, order="C")
        self._a = np.array(A, dtype=float, order="C")
        self._q = np.array(q, dtype=float, order="C")
        self._model = daqp.Model()
        eps = proximal_eps(self._p)
        self._proximal = eps is not None
        if eps is not None:  # set before the set-up, which factors P + eps I
            settings = self._model.settings
            settings["eps_prox"] = eps
            self._model.settings = settings
        self._model.setup(
            self._p,
            self._q,
            self._a,
            np.full(self.m, _DAQP_INF),
            np.full(self.m, -_DAQP_INF),
            np.zeros(self.m, dtype=np.int32),
        )
        settings = self._model.settings
        settings["primal_tol"] = PRIMAL_TOL
        settings["iter_limit"] = 100000
        if eliminate_equalities:
            settings["eq_reduction"] = EQ_REDUCTION
        self._model.settings = settings
        self._fval_bound = _DAQP_INF  # DAQP's objective bound, set per solve
        self._shift: float | None = None  # 1/2 q'P^-1 q, at the first finite cutoff
        self._cut_bound = -np.inf  # the node bound a cut proves at the current cutoff

    def serves(self, P: NDArray[np.float64], A: NDArray[np.float64]) -> bool:
        """Whether this workspace was set up with bitwise these ``P`` and ``A`` and runs no
        proximal-point iterations (then :meth:`recost` makes it the workspace of their QP
        with another linear cost). DAQP's proximal iterations start from where its last
        solve ended, so a re-costed proximal workspace would not repeat a new one's bits."""
        return not self._proximal and same_bits(self._p, P) and same_bits(self._a, A)

    def recost(self, q: NDArray[np.float64]) -> None:
        """Make this the workspace of the same ``P`` and ``A`` with linear cost ``q``: DAQP
        recomputes the parts of its transformed problem that depend on ``q``
        (``R^-T q``) and keeps the factor of ``P`` and the transformed rows, the numbers a
        new set-up computes, bit for bit (``tests/miqp/test_node_dense.py``). Every solve
        sets its own bounds, working set and objective bound (from the shift
        ``1/2 q'P^-1 q``, recomputed for the new ``q``), so nothing else carries over."""
        self._q = np.array(q, dtype=float, order="C")
        self._model.update(f=self._q)
        self._shift = None

    def solve(
        self,
        l: NDArray[np.float64],
        u: NDArray[np.float64],
        x0: NDArray[np.float64] | None,
        y0: NDArray[np.float64] | None,
        prunes: Callable[[NDArray[np.float64]], bool] | None = None,
        cutoff: float = np.inf,
    ) -> NodeSolution:
        """Solve with bounds ``l, u``; the parent's multipliers ``y0`` seed the working set.
        With a finite ``cutoff`` the solve may end CUT (see the module docstring; ``prunes``
        is OSQP's test and unused here).

        A cold solve may end CUT below a finite ``cutoff``, a warm one is solved to its
        optimum (see the module docstring). An infeasibility found from a warm working set is
        confirmed by a cold solve (by HiGHS with ``confirm_infeasible``).
        """
        self._set_cutoff(cutoff if y0 is None else np.inf)
        sol = self._solve(l, u, y0)
        if sol.status is NodeStatus.INFEASIBLE and y0 is not None and not self._confirm:
            cold = self._solve(l, u, None)
            return replace(cold, iterations=sol.iterations + cold.iterations, exact=True)
        return sol

    def exact(self, l: NDArray[np.float64], u: NDArray[np.float64]) -> ExactSolution | None:
        """Cold exact solve (a leaf); None when infeasible.

        Raises:
            ExactSolveError: when DAQP stops without an answer (its exit flag named).
        """
        self._set_cutoff(np.inf)
        sol = self._solve(l, u, None)
        if sol.status is NodeStatus.INFEASIBLE:
            return None
        if sol.status is not NodeStatus.SOLVED:
            raise ExactSolveError(f"exact QP solve: DAQP exit flag {sol.flag} (1 = optimal)")
        x = sol.x
        objective = float(0.5 * x @ (self._p @ x) + self._q @ x)
        return ExactSolution(x, sol.y, objective, sol.iterations)

    def _cuts_sound(self) -> bool:
        """Whether cuts are on: not under proximal-point iterations, whose objective bounds a
        subproblem only (see :data:`CUTOFF_MARGIN`), nor when infeasibility needs HiGHS's
        confirmation (a cut is DAQP's infeasibility flag); the shift is computed once."""
        if self._proximal or self._confirm:
            return False
        if self._shift is None:
            factor = upper_cholesky(self._p)  # P = R'R, so 1/2 q'P^-1 q = 1/2 |R^-T q|^2
            assert factor is not None  # not proximal: rcond(R) >= PROX_RCOND
            v, _ = la.lapack.dtrtrs(factor, self._q, lower=0, trans=1)  # R' v = q
            self._shift = 0.5 * float(v @ v)
        return True

    def _set_cutoff(self, cutoff: float) -> None:
        """DAQP's objective bound for ``cutoff`` (none when it is infinite)."""
        bound = _DAQP_INF
        if np.isfinite(cutoff) and self._cuts_sound():
            assert self._shift is not None
            scale = max(1.0, abs(cutoff), self._shift)
            bound = cutoff + self._shift + CUTOFF_MARGIN * scale
            # What a cut proves: the optimum exceeds DAQP's bound less the shift, up to
            # rounding far below the margin; half the margin above the cutoff is safe.
            self._cut_bound = cutoff + 0.5 * CUTOFF_MARGIN * scale
        if bound != self._fval_bound:
            settings = self._model.settings
            settings["fval_bound"] = bound
            self._model.settings = settings
            self._fval_bound = bound

    def _solve(
        self, l: NDArray[np.float64], u: NDArray[np.float64], y0: NDArray[np.float64] | None
    ) -> NodeSolution:
        """One DAQP solve on the workspace, warm when ``y0`` is given."""
        warm = l if y0 is None else y0  # read only when y0 is given
        lo, hi, sense = daqp_bounds(
            l, u, warm, y0 is not None, _DAQP_INF, _ACTIVE, _LOWER, _EQUALITY
        )
        self._model.update(bupper=hi, blower=lo, sense=sense)
        x, _, flag, info = self._model.solve()
        iters = int(info["iterations"])
        if flag in (-1, _OVERDETERMINED) and self._confirm:
            if rows_feasible(self._a, lo, hi, _DAQP_INF):
                return self._loose(lo, hi, iters)
            zeros = np.zeros(self.m)  # proven by HiGHS
            return NodeSolution(NodeStatus.INFEASIBLE, np.zeros(self.n), zeros, iters, True)
        if flag == -1:  # DAQP leaves no certificate: y is zero, the proof is the active set's
            # With an objective bound, -1 is also DAQP's "bound passed": either way nothing
            # in the node beats the cutoff.
            zeros = np.zeros(self.m)
            if self._fval_bound == _DAQP_INF:
                return NodeSolution(NodeStatus.INFEASIBLE, np.zeros(self.n), zeros, iters, True)
            return NodeSolution(
                NodeStatus.CUT, np.zeros(self.n), zeros, iters, True, bound=self._cut_bound
            )
        if flag == _UNBOUNDED:
            zeros = np.zeros(self.m)
            return NodeSolution(NodeStatus.UNBOUNDED, np.zeros(self.n), zeros, iters)
        if flag != 1:
            zeros = np.zeros(self.m)
            return NodeSolution(NodeStatus.FAILED, np.zeros(self.n), zeros, iters, flag=int(flag))
        lam = np.array(info["lam"], dtype=float)
        return NodeSolution(NodeStatus.SOLVED, np.array(x, dtype=float), lam, iters, exact=True)

    def _loose(self, lo: NDArray[np.float64], hi: NDArray[np.float64], spent: int) -> NodeSolution:
        """Re-solve of a node HiGHS finds feasible: a fresh DAQP solve
        (:func:`~mjformation.miqp.exact_qp.solve_exact` at
        :data:`~mjformation.miqp.exact_qp.LOOSE_PRIMAL_TOL`, no workspace state), SOLVED but
        not exact, or FAILED when DAQP still gives no optimum. On a MIQP with ``P`` a
        millionth of ``q``'s scale the workspace kept failing where a fresh solve ended in 2
        iterations."""
        zeros = np.zeros(self.m)
        try:
            sol = solve_exact(self._p, self._q, self._a, lo, hi, LOOSE_PRIMAL_TOL)
        except ExactSolveError:
            sol = None
        if sol is None:
            return NodeSolution(NodeStatus.FAILED, np.zeros(self.n), zeros, spent, flag=-1)
        return NodeSolution(NodeStatus.SOLVED, sol.x, sol.y, spent + sol.iterations)


def same_bits(a: NDArray[np.float64], b: NDArray[np.float64]) -> bool:
    """Whether ``b`` has ``a``'s shape and, as float64, bitwise its values (``-0.0`` and
    ``0.0`` differ; ``a`` is C-contiguous float64)."""
    b = np.ascontiguousarray(b, dtype=float)
    return a.shape == b.shape and np.array_equal(a.view(np.int64), b.view(np.int64))
