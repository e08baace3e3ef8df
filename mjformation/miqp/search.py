"""The state of one branch-and-bound search: open nodes, incumbent, and how a node is processed.

:class:`Search` holds what :class:`~mjformation.miqp.bnb.BranchAndBound` needs between nodes
(incumbent, heap of open nodes, closed bounds, counters); :meth:`Search.process` solves one
node's relaxation and closes it, improves the incumbent or branches (see the algorithm in
:mod:`mjformation.miqp.bnb`).
"""

from __future__ import annotations

import heapq
import logging
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mjformation.miqp.exact_qp import ExactSolution, ExactSolveError
from mjformation.miqp.node_qp import NodeStatus
from mjformation.miqp.search_space import Decisions, Leaf, SearchSpace

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Node:
    """An open node: its decisions, a valid lower bound and the parent's iterate."""

    bound: float
    depth: int
    decisions: Decisions
    warm_x: NDArray[np.float64] | None
    warm_y: NDArray[np.float64] | None


@dataclass(frozen=True)
class _Dual:
    """A node's dual vector ``y``, its weak-duality bound ``g(y)`` and the Lagrangian's
    minimiser (None unless ``P`` is definite), evaluated once per node."""

    y: NDArray[np.float64]
    value: float
    minimizer: NDArray[np.float64] | None


class Search:
    """Mutable state of one solve: incumbent, open nodes, bookkeeping of closed bounds."""

    def __init__(self, space: SearchSpace, gap_tol: float) -> None:
        self.space = space
        self.gap_tol = gap_tol
        self.ub = np.inf
        self.tol = 0.0  # absolute pruning tolerance gap_tol * max(1, |ub|), 0 while ub = inf
        self.cutoff = np.inf  # ub - tol: a bound at or above it prunes
        self.x_best: NDArray[np.float64] | None = None
        self.faces_best: NDArray[np.int64] | None = None
        self.closed_min = np.inf  # min valid bound over nodes closed so far
        self.unresolved_min = np.inf  # nodes neither solved nor proven infeasible
        self.nodes = 0
        self.iterations = 0
        self.unbounded = False
        self.root_closed = False  # a seeded leaf solves the root relaxation (seed_leaf)
        self._heap: list[tuple[float, int, int, Node]] = []
        self._leaves: dict[bytes, Leaf | None] = {}  # exact leaf solves by decisions
        self._seq = 0
        self.dive: Node | None = None

    def offer(self, leaf: Leaf | None) -> None:
        """Take ``leaf`` as incumbent if it improves on the current one."""
        if leaf is not None and leaf.objective < self.ub:
            self.ub = leaf.objective
            self.tol = self.gap_tol * max(1.0, abs(self.ub)) if np.isfinite(self.ub) else 0.0
            self.cutoff = self.ub - self.tol
            self.x_best = leaf.x
            self.faces_best = leaf.faces

    def close(self, bound: float) -> None:
        """Record a node closed with valid lower bound ``bound``."""
        self.closed_min = min(self.closed_min, bound)

    def push(self, node: Node) -> None:
        """Queue ``node`` for best-bound selection."""
        self._seq += 1
        heapq.heappush(self._heap, (node.bound, -node.depth, self._seq, node))

    def pop(self) -> Node | None:
        """Next node: the dive child if any, else the best bound; None when none is left."""
        if self.dive is not None:
            node, self.dive = self.dive, None
            return node
        if not self._heap:
            return None
        return heapq.heappop(self._heap)[3]

    def open_min(self) -> float:
        """Smallest bound among open nodes."""
        bounds = [entry[0] for entry in self._heap]
        if self.dive is not None:
            bounds.append(self.dive.bound)
        return min(bounds, default=np.inf)

    def process(self, node: Node) -> None:
        """Solve ``node``'s relaxation; close it, improve the incumbent or branch."""
        space = self.space
        if node.bound >= self.cutoff:
            self.close(node.bound)
            return
        l, u = space.node_bounds(node.decisions)
        if np.any(l > u):
            return  # infeasible: parallel rows with disjoint intervals
        cutoff = self.cutoff
        prunes = None
        if np.isfinite(cutoff):
            prunes = lambda y: space.bound.evaluate(y, l, u) >= cutoff  # noqa: E731
        sol = space.qp.solve(l, u, node.warm_x, node.warm_y, prunes, cutoff)
        self.nodes += 1
        self.iterations += sol.iterations
        if sol.status is NodeStatus.CUT:  # its optimum lies above the cutoff
            self.close(max(node.bound, sol.bound))
            return
        x, y = sol.x, sol.y
        if sol.status is NodeStatus.UNBOUNDED:
            self.unbounded = True
            return
        dual: _Dual | None = None  # g(y) and the Lagrangian's minimiser, for branching
        if sol.status is NodeStatus.INFEASIBLE:
            lb = max(node.bound, space.bound.farkas(sol.y, l, u))
        else:
            dual = _Dual(y, *space.bound.evaluate_with_minimizer(y, l, u))
            lb = max(node.bound, dual.value)
        if lb >= self.cutoff:  # settled by the bound, however inexact the solve
            self.close(lb)
            return
        if sol.status is NodeStatus.INFEASIBLE and sol.exact:
            return  # infeasible, proven by the active-set node solve
        if sol.status is not NodeStatus.SOLVED:
            resolved, exact = self._exact(node.decisions)
            if resolved and exact is None:
                return  # infeasible, proven by the active-set solve
            if exact is not None:
                x, y = exact.x, exact.y
                lb = max(lb, space.bound.evaluate(y, l, u))
        if lb >= self.cutoff:
            self.close(lb)
            return
        if space.is_complete(node.decisions):
            self._close_complete(node.decisions, lb)
            return
        settled, x, lb = self._candidate(node, x, lb, l, u, sol.exact)
        if not settled:
            if dual is None or dual.y is not y:
                dual = _Dual(y, *space.bound.evaluate_with_minimizer(y, l, u))
            self._branch(node, x, dual, lb, sol.exact)

    def _candidate(
        self,
        node: Node,
        x: NDArray[np.float64],
        lb: float,
        l: NDArray[np.float64],
        u: NDArray[np.float64],
        exact_node: bool,
    ) -> tuple[bool, NDArray[np.float64], float]:
        """Leaf of the complete decisions the relaxed point ``x`` satisfies (rounding at the
        root without incumbent): (whether it settles the node, point and bound to branch on).
        An inexact node is re-solved exactly before it is given up on."""
        space = self.space
        cand = space.candidate(x, node.decisions)
        if cand is None:
            if np.isinf(self.ub) and node.depth == 0:
                self._leaf(space.rounded(x, node.decisions))  # rounding heuristic
            return False, x, lb
        leaf = self._leaf(cand)
        if self._settled(lb, leaf):
            return True, x, lb
        if exact_node:
            return False, x, lb
        resolved, exact = self._exact(node.decisions)
        if resolved and exact is None:
            return True, x, lb  # infeasible
        if exact is None:
            return False, x, lb
        lb = max(lb, space.bound.evaluate(exact.y, l, u))
        cand_exact = space.candidate(exact.x, node.decisions)
        if cand_exact is not None and not np.array_equal(cand_exact, cand):
            leaf = self._leaf(cand_exact)
        return self._settled(lb, leaf), exact.x, lb

    def _exact(self, decisions: Decisions) -> tuple[bool, ExactSolution | None]:
        """Exact node solve: (True, solution or None if infeasible), (False, None) if failed."""
        try:
            return True, self.space.exact_node(decisions)
        except ExactSolveError as err:
            logger.info("exact node solve failed: %s", err)
            return False, None

    def seed_leaf(self, decisions: Decisions) -> None:
        """Offer the exact leaf of complete ``decisions`` (from a hint or the caller); one
        whose point solves the root relaxation too (:attr:`Leaf.root_optimal`) closes the
        root with its objective (:attr:`root_closed`): no point beats it."""
        leaf = self._leaf(decisions)
        if leaf is not None and leaf.root_optimal:
            self.root_closed = True
            self.close(leaf.objective)

    def _leaf(self, decisions: Decisions) -> Leaf | None:
        """Exact leaf solve (once per decisions) offered as incumbent; None when infeasible
        or unresolved."""
        key = decisions.tobytes()
        if key in self._leaves:
            return self._leaves[key]
        try:
            leaf = self.space.leaf(decisions)
        except ExactSolveError as err:
            logger.info("candidate leaf rejected: %s", err)
            leaf = None
        self._leaves[key] = leaf
        self.offer(leaf)
        return leaf

    def _settled(self, lb: float, leaf: Leaf | None) -> bool:
        """Close the node if ``lb`` prunes it or ``leaf`` attains it."""
        if lb >= self.cutoff or (leaf is not None and leaf.objective <= lb + self.tol):
            self.close(lb)
            return True
        return False

    def _close_complete(self, decisions: Decisions, lb: float) -> None:
        """A node with nothing undecided: its relaxation is the leaf QP, solved exactly."""
        try:
            leaf = self.space.leaf(decisions)
        except ExactSolveError as err:
            logger.warning("leaf QP unresolved (%s); its bound %.6g stays open", err, lb)
            self.unresolved_min = min(self.unresolved_min, lb)
            return
        if leaf is not None:
            self.offer(leaf)
            self.close(leaf.objective)

    def _branch(
        self, node: Node, x: NDArray[np.float64], dual: _Dual, lb: float, exact_node: bool
    ) -> None:
        """Queue the children (pruning those whose raised bound already exceeds the incumbent);
        dive into the first while there is no incumbent. After an inexact node solve the split
        is chosen at the node's point ``x``, the increments at ``x(y)``: with the condensed MPC
        Hessian an ADMM dual iterate's ``x(y)`` can violate faces that the node's optimum
        satisfies (on 1009 recorded obstacle-on-path MIQPs on OSQP nodes: 2562 -> 2106 nodes,
        8 -> 0 solves stopped at the 40-node budget)."""
        g, x_dual = dual.value, dual.minimizer
        select = None if exact_node or x_dual is None else x
        children = self.space.branch(x if x_dual is None else x_dual, node.decisions, select)
        nodes = []
        for dec, gain in children:
            bound = lb if x_dual is None else max(lb, g + gain)
            if bound >= self.cutoff:
                self.close(bound)
                continue
            nodes.append(Node(bound, node.depth + 1, dec, x, dual.y))
        if nodes and np.isinf(self.ub):
            self.dive = nodes[0]
            nodes = nodes[1:]
        for child in nodes:
            self.push(child)
