"""Exact, anytime branch-and-bound for mixed-binary QPs and disjunctive QPs.

Algorithm (see :class:`BranchAndBound`):

* Search space: a :class:`~mjformation.miqp.disjunctive.DisjunctiveQP` is searched by
  branching on which face of each group holds. A :class:`~mjformation.miqp.problem.MIQP` is
  reduced to one when its big-M structure allows (:mod:`mjformation.miqp.condense`), from the
  caller's :class:`~mjformation.miqp.problem.Disjunction` hints or, without hints, from the
  structure :mod:`mjformation.miqp.detect` finds; otherwise its single binaries are branched on,
  its big-M coefficients first tightened to the variables' bounds (exact,
  :mod:`mjformation.miqp.tighten`). Disjunctive QPs are presolved exactly first
  (:mod:`mjformation.miqp.presolve`).
* Compiled binary search: with ``node_solver="auto"``, a MIQP branched on single binaries
  whose (relaxed) cost is positive definite and well conditioned, without big-M rows, is
  solved whole in one compiled call (:mod:`mjformation.miqp.compiled_search`: its set-up from
  the sparse arrays, a search over our Goldfarb-Idnani dual active-set solver warm-started from
  the parent's factors, depth-first until an incumbent and best bound after, and the check of
  its point in the MIQP's rows), under the same limits and with the same statuses; if the
  check or a node solve fails the general search below takes over. A MIQP it does not apply
  to as given is tried again once tightened.
* Relaxations: node QPs keep their matrices and change row bounds only. Otherwise, by default
  (``node_solver="auto"``) they are solved by DAQP (dual active set, exact, warm-started from
  the parent's active set) when the searched QP has at most :data:`DENSE_MAX_VARS` variables
  and a positive definite Hessian (or, branching on binaries, a semidefinite one with no
  descent ray: proximal iterations), else by OSQP (one workspace per solve, factored once,
  bounds-only updates, warm starts; with ``node_solver="osqp"`` and a definite ``P = R'R`` of
  at most 200 variables also a whitened cost ``z = R x``: :mod:`mjformation.miqp.node_qp`).
  DAQP is the default because it is the cheaper per solve on every benchmark set (README,
  Solver, the ``ours-osqp`` columns). Forced OSQP nodes plan obstacle-on-path in closed loop
  at a p99 of 23 ms per vehicle-period, every solve optimal, against DAQP's 4 ms. Nodes are
  evaluated lazily (children inherit the parent's bound and are solved when popped).
* Bounds: weak duality from the node's dual vector (:mod:`mjformation.miqp.dual_bound`), valid
  whatever its accuracy; along OSQP's infeasibility certificate for infeasible nodes. A cold
  DAQP node solve stops once its dual objective passes the cutoff (early termination, see
  :mod:`mjformation.miqp.node_dense`), closing the node with that bound. An OSQP
  node whose bound does not settle it is re-solved exactly (DAQP) before it is declared
  infeasible or, when its relaxed point looks integer-feasible but the bound does not close
  it, to tighten the bound; after an OSQP node the split is chosen at its primal point.
* Infeasible nodes: in the generic binary space (a user's MIQP, of unknown scaling) a node
  DAQP calls infeasible is closed only when HiGHS proves its rows infeasible
  (:mod:`mjformation.miqp.lp_feasibility`), and an infeasibility the compiled search
  concludes stands only when HiGHS's MILP finds no binary point (else the general search
  takes over). The face space of the controller's QPs trusts DAQP.
  A MIQP whose relaxation a node calls unbounded is UNBOUNDED only when HiGHS finds a
  descent ray of its rows and a binary point, INFEASIBLE when it finds no binary point
  (:mod:`mjformation.miqp.unbounded`).
* Incumbents: the caller's point, the hinted faces, and rounding of the root's relaxed point.
  Every leaf QP (binaries or faces fixed) is solved exactly and the point is accepted only if
  it satisfies the problem's rows (and integrality) to ``feas_tol``.
* Node selection: depth-first dive (hinted face or rounding direction first) until the first
  incumbent, best-bound after that (ties: deeper first, then creation order).
* Limits: ``node_limit`` (deterministic) and ``time_limit`` (wall clock: a node starts only if
  it would end in time at the pace of the slowest node so far, so a solve overruns the limit
  only by how much one node outlasts all before it; the set-up (presolve, seeded leaves) is
  not interrupted).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mjformation.miqp.binary_space import BinarySpace
from mjformation.miqp.compiled_search import (
    EXHAUSTED,
    FAILED,
    LIMIT,
    NOT_APPLICABLE,
    POINT_FAILED,
    solve_compiled,
)
from mjformation.miqp.condense import NotCondensable, condense_faces, hint_faces
from mjformation.miqp.detect import detect_faces
from mjformation.miqp.disjunctive import DisjunctiveQP
from mjformation.miqp.face_space import FaceSpace
from mjformation.miqp.lp_feasibility import binary_point
from mjformation.miqp.node_dense import DenseNodeQP
from mjformation.miqp.problem import MIQP
from mjformation.miqp.result import MIQPResult, Status
from mjformation.miqp.search import Node, Search
from mjformation.miqp.search_space import Leaf, SearchSpace
from mjformation.miqp.setup_kernels import hint_fits
from mjformation.miqp.solve_memo import SolveMemo
from mjformation.miqp.tighten import tighten_big_m
from mjformation.miqp.unbounded import unbounded_status

logger = logging.getLogger(__name__)

#: Largest searched QP (variables) that "auto" hands to DAQP (and a MIQP to the compiled
#: search). Measured on a probe's MIQPs (one process, same answers): at 220 and 350 variables
#: DAQP's nodes took 0.4-0.7x OSQP's time and "auto" with the compiled search 0.1-0.4x (a
#: facility MIQP of 220 variables 0.26 s against 6.5 s); at 600 the two node solvers were
#: even (0.6-1.5x).
DENSE_MAX_VARS = 400
#: Relative gap beyond ``gap_tol`` that a search closing every node may show from rounding
#: alone (its cutoff ``ub - gap_tol * max(1, |ub|)`` is computed in floating point).
PROOF_SLACK = 1e-9
#: Nodes after which a search without an incumbent asks HiGHS's MILP whether any binary point
#: exists (integer-infeasible MIQPs whose relaxations stay feasible, e.g. ``z0 - z1 = 0.5``
#: for integers encoded in binaries, ran for minutes where presolve proves it at once): the
#: compiled search (tens of microseconds a node) and the general one (milliseconds).
PROBE_COMPILED = 20000
PROBE_GENERAL = 500
#: A HiGHS check without a ``time_limit`` may take this many times the solve's time so far.
CHECK_BUDGET_RATIO = 10.0
#: Accepted values of ``node_solver``.
NODE_SOLVERS = ("auto", "daqp", "osqp")


class BranchAndBound:
    """Exact branch-and-bound for MIQPs and disjunctive QPs (see the module docstring).

    Args:
        time_limit: wall-clock budget (s) or None. A node is started only if it would end
            within the budget taking as long as the slowest node of this solve so far, so a
            solve exceeds it only by how much a node outlasts all before it (the set-up
            before the first node, about 2 ms of CPU for a full-size MPC MIQP, is not
            interrupted). When hit, the best incumbent is returned as FEASIBLE with its true
            gap (NO_SOLUTION without one).
        gap_tol: relative optimality gap ``(ub - lb) / max(1, |ub|)`` at which nodes are pruned.
        node_limit: maximal number of node QP solves, or None (deterministic limit).
        int_tol: distance to 0/1 under which a relaxed binary counts as integral.
        sat_tol: row violation under which a relaxed point counts as satisfying a face.
        feas_tol: acceptance tolerance of incumbents in the original rows and integrality.
        use_disjunctions: branch on faces when a MIQP's hints or detected structure allow it.
        node_solver: node relaxations by "daqp" (dense dual active set, exact, warm-started
            from the parent's active set; a semidefinite Hessian takes proximal iterations,
            and in binary branching only when no node QP is unbounded, see
            :mod:`mjformation.miqp.binary_space`),
            "osqp" (ADMM, set up once, bounds updated, warm-started), or "auto" (the
            default): the compiled binary search where it applies (module docstring), else
            DAQP when the searched QP has at most :data:`DENSE_MAX_VARS` variables, OSQP
            otherwise.
    """

    def __init__(
        self,
        time_limit: float | None = None,
        gap_tol: float = 1e-6,
        node_limit: int | None = None,
        int_tol: float = 1e-5,
        sat_tol: float = 1e-5,
        feas_tol: float = 1e-6,
        use_disjunctions: bool = True,
        node_solver: str = "auto",
    ) -> None:
        if time_limit is not None and not time_limit > 0.0:
            raise ValueError(f"BranchAndBound: time_limit must be > 0 s or None, got {time_limit}")
        if node_limit is not None and node_limit < 1:
            raise ValueError(f"BranchAndBound: node_limit must be >= 1 or None, got {node_limit}")
        if not gap_tol >= 0.0:
            raise ValueError(f"BranchAndBound: gap_tol must be >= 0, got {gap_tol}")
        if node_solver not in NODE_SOLVERS:
            raise ValueError(
                f"BranchAndBound: node_solver must be one of {NODE_SOLVERS}, got {node_solver!r}"
            )
        self.time_limit = time_limit
        self.gap_tol = gap_tol
        self.node_limit = node_limit
        self.int_tol = int_tol
        self.sat_tol = sat_tol
        self.feas_tol = feas_tol
        self.use_disjunctions = use_disjunctions
        self.node_solver = node_solver
        self._memo = SolveMemo()  # what the next disjunctive solve may take over

    def _no_binary_point(self, prob: MIQP, start: float) -> bool:
        """Whether HiGHS's MILP proves ``prob`` has no binary point, within the check budget
        (logged when it does)."""
        proven = binary_point(prob, self._check_budget(start)) is False
        if proven:
            logger.info("no incumbent after the probe's nodes: HiGHS proves no binary point")
        return proven

    def _check_budget(self, start: float) -> float:
        """Seconds a HiGHS check may take in a solve started at ``start``: what is left of
        ``time_limit`` (at least 1 ms); without a limit, :data:`CHECK_BUDGET_RATIO` times
        the time spent so far, at least 1 s (a check that does not finish proves nothing,
        and the search goes on without it)."""
        spent = time.perf_counter() - start
        if self.time_limit is None:
            return max(1.0, CHECK_BUDGET_RATIO * spent)
        return max(1e-3, self.time_limit - spent)

    def _dense(self, n: int) -> bool:
        """Whether node QPs of ``n`` variables go to DAQP."""
        return self.node_solver == "daqp" or (self.node_solver == "auto" and n <= DENSE_MAX_VARS)

    def _space(
        self, prob: MIQP | DisjunctiveQP, face_hint: Sequence[int] | NDArray[np.int64] | None
    ) -> SearchSpace | None:
        """Face space for disjunctive structure, else binary space, or None for a MIQP to try
        the compiled search on first (``node_solver="auto"`` and at most
        :data:`DENSE_MAX_VARS` variables)."""
        if isinstance(prob, DisjunctiveQP):
            hint = _check_hint(prob.table, face_hint)
            dense = self._dense(prob.n)
            return FaceSpace(prob, hint, self.sat_tol, self.feas_tol, dense, memo=self._memo)
        given = None if face_hint is None else _check_hint(_hint_table(prob), face_hint)
        if self.use_disjunctions:
            faces = hint_faces(prob.disjunctions) if prob.disjunctions else detect_faces(prob)
            try:
                cond = condense_faces(prob, *faces) if faces is not None else None
            except NotCondensable as err:
                logger.info("binary branching: disjunctions not usable (%s)", err)
                cond = None
            if cond is not None:
                if given is None or not prob.disjunctions:
                    given = np.full(cond.qp.n_groups, -1, dtype=np.int64)
                dense = self._dense(cond.qp.n)
                return FaceSpace(
                    cond.qp,
                    given,
                    self.sat_tol,
                    self.feas_tol,
                    dense,
                    lift=(cond, prob),
                    memo=self._memo,
                )
        if self.node_solver == "auto" and prob.n <= DENSE_MAX_VARS:
            return None
        return BinarySpace(tighten_big_m(prob), self.int_tol, self.feas_tol, self._dense(prob.n))

    def solve(
        self,
        prob: MIQP | DisjunctiveQP,
        incumbent: ArrayLike | None = None,
        face_hint: Sequence[int] | NDArray[np.int64] | None = None,
    ) -> MIQPResult:
        """Solve ``prob``.

        Args:
            prob: a MIQP, or a disjunctive QP.
            incumbent: (n,) point believed feasible (a MIQP's full point, a disjunctive
                QP's x); used (after its leaf is re-solved exactly) when it passes the
                ``feas_tol`` check, ignored otherwise.
            face_hint: face expected to hold per disjunction (-1 = unknown), as a position
                among its faces: (len(prob.disjunctions),) for a MIQP, (G,) for a disjunctive
                QP. Orders the first dive and seeds an incumbent.

        Raises:
            ValueError: when ``incumbent`` or ``face_hint`` has the wrong shape or values.
        """
        start = time.perf_counter()
        space = self._space(prob, face_hint)
        spent = 0  # nodes of a compiled search that handed over: counted against node_limit
        if space is None:
            assert isinstance(prob, MIQP)
            result, spent = self._solve_compiled(prob, incumbent, start)
            tight = tighten_big_m(prob) if result is None and spent == 0 else prob
            if tight is not prob:  # not for the compiled search as given: perhaps tightened
                result, spent = self._solve_compiled(tight, incumbent, start)
            if result is not None:
                return result
            space = BinarySpace(tight, self.int_tol, self.feas_tol, dense_nodes=True)
        search = Search(space, self.gap_tol)
        search.nodes = spent
        if space.proven_infeasible:
            return _result(search, True, time.perf_counter() - start)
        if incumbent is not None:
            self._seed(search, prob, incumbent)
        hinted = space.hinted()
        if hinted is not None:
            search.seed_leaf(hinted)
        if not search.root_closed:
            search.dive = Node(-np.inf, 0, space.root(), None, None)
        exhausted = True
        proven: Status | None = None  # UNBOUNDED or INFEASIBLE, proven when a node is unbounded
        slowest = 0.0  # longest node processing of this solve (s): the next node's forecast
        while True:
            if self.node_limit is not None and search.nodes >= self.node_limit:
                exhausted = False
                break
            now = time.perf_counter()
            if self.time_limit is not None and now - start + slowest > self.time_limit:
                exhausted = False
                break
            node = search.pop()
            if node is None:
                break
            search.process(node)
            slowest = max(slowest, time.perf_counter() - now)
            # No point after PROBE_GENERAL nodes: HiGHS's MILP may prove there is none.
            probe = search.nodes - spent == PROBE_GENERAL and np.isinf(search.ub)
            if probe and isinstance(prob, MIQP) and self._no_binary_point(prob, start):
                proven = Status.INFEASIBLE
                break
            if search.unbounded:
                # A MIQP's unbounded relaxation is checked (its rows may hold no binary point).
                proven = (
                    unbounded_status(prob, self._check_budget(start))
                    if isinstance(prob, MIQP)
                    else Status.UNBOUNDED
                )
                if proven is not None:
                    break
                logger.warning("a relaxation was called unbounded, not confirmed: left open")
                search.unbounded = False
                search.unresolved_min = -np.inf
        return _result(search, exhausted, time.perf_counter() - start, proven)

    def _solve_compiled(
        self, prob: MIQP, incumbent: ArrayLike | None, start: float
    ) -> tuple[MIQPResult | None, int]:
        """Run the compiled search under this solver's limits (the same forecast as
        :meth:`solve`'s, kept inside the compiled loop); the result, or None when the search
        does not apply, a node solve failed or the point fails the ``feas_tol`` check, for the
        general search to take over, and the nodes it solved."""
        x = None if incumbent is None else self._feasible_point(prob, incumbent)
        seed = None
        if x is not None and self._round_binaries(prob, x):
            seed = (x, prob.objective(x))
        max_nodes = 2**62 if self.node_limit is None else self.node_limit
        deadline = np.inf if self.time_limit is None else start + self.time_limit
        probe = seed is None and max_nodes > PROBE_COMPILED
        out = solve_compiled(
            prob,
            self.gap_tol,
            self.int_tol,
            self.feas_tol,
            seed,
            max_nodes=PROBE_COMPILED if probe else max_nodes,
            deadline=deadline,
        )
        proven = False  # infeasible, proven by HiGHS's MILP
        if probe and out.status == LIMIT and out.nodes >= PROBE_COMPILED:
            # No point after PROBE_COMPILED nodes: HiGHS's MILP may prove there is none;
            # otherwise the search starts again with the rest of the node budget.
            proven = not math.isfinite(out.objective) and self._no_binary_point(prob, start)
            if not proven:
                probed = out.nodes
                out = solve_compiled(
                    prob,
                    self.gap_tol,
                    self.int_tol,
                    self.feas_tol,
                    None if out.x is None else (out.x, out.objective),
                    max_nodes=max_nodes - probed,
                    deadline=deadline,
                )
                out = out._replace(nodes=out.nodes + probed)
        if out.status == NOT_APPLICABLE:
            return None, 0
        if out.status == FAILED:
            logger.info("compiled search: a node solve did not converge; general search")
            return None, out.nodes
        if out.status == POINT_FAILED:
            logger.info("compiled search: its point violates the rows; general search")
            return None, out.nodes
        objective = out.objective
        bound = min(out.bound, objective)
        exhausted = out.status == EXHAUSTED
        if exhausted and math.isfinite(objective) and not _closed(objective, bound, self.gap_tol):
            # Every node closed, yet the bound is not the incumbent's: a node was closed on
            # a false infeasibility (:func:`_status`). DAQP's nodes may do better.
            logger.info("compiled search: a node closed without proof; general search")
            return None, out.nodes
        infeasible = exhausted and not math.isfinite(objective)
        if proven:
            exhausted = True
        elif infeasible and binary_point(prob, self._check_budget(start)) is not False:
            # Every node declared infeasible, which HiGHS's MILP does not confirm: on MIQPs
            # whose P is a millionth of q's scale (the unconstrained minimizer far out) our
            # solver's steps lose the digits its tolerances need, and it said so of feasible
            # ones (22 of 300 at the root, 1 of 300 after 11 nodes, with bounds of 2e8). The
            # general search, whose infeasible nodes HiGHS confirms, takes over.
            logger.info("compiled search: infeasible, not confirmed; general search")
            return None, out.nodes
        status, bound = _status(objective, bound, exhausted, self.gap_tol)
        return MIQPResult(
            status=status,
            x=out.x,
            objective=objective,
            bound=float(bound),
            gap=_gap(objective, bound),
            nodes=out.nodes,
            qp_iterations=out.steps,
            solve_time=time.perf_counter() - start,
            node_solver="goldfarb-idnani",
        ), out.nodes

    def _feasible_point(
        self, prob: MIQP | DisjunctiveQP, incumbent: ArrayLike
    ) -> NDArray[np.float64] | None:
        """A copy of the caller's point when it is finite and passes ``feas_tol``.

        Raises:
            ValueError: when it has the wrong shape.
        """
        x = np.asarray(incumbent, dtype=float).reshape(-1)
        if x.shape != (prob.n,):
            raise ValueError(f"solve: incumbent has shape {x.shape}, expected ({prob.n},)")
        if not np.all(np.isfinite(x)) or prob.max_violation(x) > self.feas_tol:
            logger.info("caller's incumbent is infeasible; ignored")
            return None
        return x.copy()

    def _round_binaries(self, prob: MIQP, x: NDArray[np.float64]) -> bool:
        """``x``'s binaries rounded in place; whether it then passes ``feas_tol``."""
        x[prob.binary] = np.rint(x[prob.binary])
        return prob.max_violation(x) <= self.feas_tol

    def _seed(self, search: Search, prob: MIQP | DisjunctiveQP, incumbent: ArrayLike) -> None:
        """Use the caller's point and the exact solve of its leaf as first incumbents."""
        x = self._feasible_point(prob, incumbent)
        if x is None:
            return
        if isinstance(prob, MIQP):
            if self._round_binaries(prob, x):
                search.offer(Leaf(x, prob.objective(x)))
        else:
            faces = prob.best_faces(x)
            if prob.max_violation(x, faces) <= self.feas_tol:
                search.offer(Leaf(x, prob.objective(x), faces))
        decisions = search.space.decisions_of(x)
        if decisions is not None:
            search.seed_leaf(decisions)


def _hint_table(prob: MIQP) -> NDArray[np.int64]:
    """(D, K) face table of a MIQP's disjunction hints (-1 padded), for hint checks."""
    sizes = np.array([d.binaries.size for d in prob.disjunctions], dtype=np.int64)
    pos = np.arange(max(int(sizes.max(initial=1)), 1))
    return np.where(pos < sizes[:, None], pos, -1)


def _check_hint(
    table: NDArray[np.int64], face_hint: Sequence[int] | NDArray[np.int64] | None
) -> NDArray[np.int64]:
    """Validated face hint against the (G, K) face table, all -1 when None."""
    n_dis = table.shape[0]
    if face_hint is None:
        return np.full(n_dis, -1, dtype=np.int64)
    hint = np.asarray(face_hint, dtype=np.int64).reshape(-1)
    if hint.shape != (n_dis,):
        raise ValueError(f"solve: face_hint has {hint.size} entries, expected {n_dis}")
    if not hint_fits(np.ascontiguousarray(table, dtype=np.int64), hint):
        raise ValueError("solve: face_hint entries must be -1 or a face index of the disjunction")
    return hint


def _result(
    search: Search, exhausted: bool, elapsed: float, proven: Status | None = None
) -> MIQPResult:
    """Status, bound and gap from the final search state, or the ``proven`` UNBOUNDED or
    INFEASIBLE (:func:`~mjformation.miqp.unbounded.unbounded_status`)."""
    ub = search.ub
    bound = min(search.closed_min, search.unresolved_min, search.open_min(), ub)
    resolved = exhausted and np.isinf(search.unresolved_min)
    if proven is Status.UNBOUNDED:
        status, bound = Status.UNBOUNDED, -np.inf
    elif proven is Status.INFEASIBLE:
        status, bound = Status.INFEASIBLE, np.inf
    else:
        status, bound = _status(ub, bound, resolved, search.gap_tol)
    space = search.space
    return MIQPResult(
        status=status,
        x=search.x_best if np.isfinite(ub) else None,
        objective=float(ub),
        bound=float(bound),
        gap=_gap(ub, bound),
        nodes=search.nodes,
        qp_iterations=search.iterations,
        solve_time=elapsed,
        node_solver="daqp" if isinstance(space.qp, DenseNodeQP) else "osqp",
        leaf_iterations=space.exact_iterations,
        faces=search.faces_best if np.isfinite(ub) else None,
    )


def _status(ub: float, bound: float, resolved: bool, gap_tol: float) -> tuple[Status, float]:
    """Status and bound from the incumbent's value ``ub`` (inf: none), the proven ``bound``
    and whether every node was resolved (INFEASIBLE: the bound becomes inf).

    OPTIMAL needs the gap closed. A search that resolved every node closed each at a bound
    within ``gap_tol`` of the incumbent (up to the rounding of the cutoff,
    :data:`PROOF_SLACK`), unless a node solve closed a node on a false infeasibility: then
    its bound stays further below, and the incumbent is FEASIBLE with that gap (seen on
    MIQPs with ``P`` a millionth of ``q``'s scale: OPTIMAL 2.67 with a bound of -2.03, the
    optimum)."""
    if math.isfinite(ub):
        optimal = _gap(ub, bound) <= gap_tol or (resolved and _closed(ub, bound, gap_tol))
        if resolved and not optimal:
            logger.warning(
                "search closed every node but its bound %.6g stays %.3g (relative) below "
                "the incumbent %.6g: a node was closed without proof; FEASIBLE",
                bound,
                _gap(ub, bound),
                ub,
            )
        return (Status.OPTIMAL if optimal else Status.FEASIBLE), bound
    if resolved:
        return Status.INFEASIBLE, np.inf
    return Status.NO_SOLUTION, bound


def _closed(ub: float, bound: float, gap_tol: float) -> bool:
    """Whether ``bound`` is within ``gap_tol`` of ``ub`` up to the cutoff's rounding
    (:data:`PROOF_SLACK`): what a search that resolved every node soundly leaves."""
    return _gap(ub, bound) <= gap_tol + PROOF_SLACK


def _gap(ub: float, bound: float) -> float:
    """Relative gap; inf without an incumbent or a finite bound."""
    if not (math.isfinite(ub) and math.isfinite(bound)):
        return np.inf
    return max(0.0, ub - bound) / max(1.0, abs(ub))
