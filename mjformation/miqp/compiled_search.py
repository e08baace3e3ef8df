"""Binary branch-and-bound compiled whole: depth-first dives over a dual active-set solver.

For a MIQP branched on single binaries whose (relaxed) cost is positive definite, the set-up
(dense matrices from the MIQP's CSC arrays, the applicability tests, the Cholesky factor and
its inverse through SciPy's LAPACK), the search, its node solves and limits, and the check of
the point in the MIQP's rows run in one compiled call (:func:`solve_compiled`), so a node costs
its active-set steps and a small MIQP little more than the call (Python around it was most of
the time below about 50 variables). A node's relaxation is the parent's, with one binary's box
row ``0 <= x_j <= 1`` tightened to ``x_j <= 0`` or ``x_j >= 1``; the parent's optimum is a
valid state of :func:`solve_from` for the child (its active
set and multipliers stay dual feasible), so the child continues from it by adding the violated
bound: usually a few steps. The nearer child continues in place; the other is kept open with
a copy of the parent's state. The next open node is the newest (depth-first) until there is an
incumbent, then the one of least bound while the slots leave room for a dive, as in the
general search (on one random MIQP depth-first alone took 353,000 nodes and 30 s where best
bound takes 700 and 0.1 s). A node closes when infeasible, when its objective reaches the cutoff
``ub - gap_tol max(1, |ub|)`` (already during its steps: every iterate's objective is a lower
bound), or as a leaf: every binary fixed, or every free one within ``int_tol`` of 0 or 1, whose
completion (the free ones fixed at their rounded values, solved on a copy) is an incumbent.
Every bound a closed node leaves is recorded, so a stopped search reports a true gap.

The problem is the one :class:`~mjformation.miqp.binary_space.BinarySpace` searches (the MIQP
rows and a box row per binary, ``P`` made definite on cost-free binaries by the exact ``eps``
term documented there), with rows scaled to unit norm; the incumbent is returned with its
binaries exactly 0 or 1 and is verified by the caller in the MIQP's own rows.

The node solver, :func:`solve_from`, is a dual active-set method (Goldfarb and Idnani 1983)
for ``min 1/2 x'Px + c'x  s.t.  lo <= A x <= hi`` with a positive definite ``P = L L'``. It
lives in this module because numba's on-disk cache of a function is invalidated by changes to
its own file only: a search compiled against a solver in another module kept running the old
solver after that module changed.
Constraint ``k`` is one side of row ``k // 2``: ``a'x >= lo`` (even ``k``, normal ``+a``) or
``-a'x >= -hi`` (odd ``k``, normal ``-a``). Rows are expected of unit norm, so slacks are
distances and :data:`FEAS_TOL` is one tolerance for all.

The state is the active set ``S`` (constraint ids and multipliers ``u >= 0``), the point ``x``
minimizing the objective on ``{n_k'x = b_k, k in S}``, and the factors ``J = L^-T Q`` and an
upper triangular ``R`` with ``J'N_S = [R; 0]``; ``JT`` holds ``J'`` (its rows are ``J``'s columns,
so every rotation runs along contiguous memory). From any such state (the unconstrained
minimizer with ``S`` empty, or a parent node's optimum after a bound was tightened) the method
adds the most violated constraint, taking partial steps that drop a constraint whose
multiplier would turn negative, until no constraint is violated by more than ``FEAS_TOL``
(optimal), a violated constraint has no step that keeps the multipliers feasible (the QP is
infeasible), or the objective reaches a cutoff.

Why the cutoff is safe: every iterate ``x`` is the minimizer of the Lagrangian with the current
multipliers (active ones and the partial multiplier ``u_p >= 0`` of the constraint being added,
whose slack is negative), so the Lagrangian's value, ``f(x) - u_p s_p``, is at least ``f(x)`` and
at most the QP's optimum (weak duality): ``f(x)`` is a lower bound on the optimum at every
iterate, and it increases monotonically.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numba
import numpy as np
from llvmlite import ir
from numba import types as nt
from numba.core import cgutils
from numba.extending import intrinsic
from numpy.typing import NDArray

from mjformation.compiled import (
    jit,
    link_scipy_lapack,
    perf_counter,
    raise_fetched,
    signal_raised,
)
from mjformation.miqp.exact_qp import PROX_RCOND
from mjformation.miqp.problem import MIQP
from mjformation.miqp.setup_kernels import csc_arrays

#: Slack (in the rows' unit-norm distance) below which a constraint counts as violated.
FEAS_TOL = 1e-9
#: A constraint is taken as linearly dependent on the active ones when the part of its normal
#: outside their span (in the metric of ``P^-1``: ``|d[q:]|`` against ``|d|``) is below this
#: fraction of the whole.
DEPENDENT = 1e-10
#: An active constraint's multiplier step ``r_j`` counts as positive (its multiplier would fall)
#: above this fraction of the largest ``|r|``.
POSITIVE_STEP = 1e-14
#: Outcomes of :func:`solve_from`.
OPTIMAL, INFEASIBLE, CUT, STALLED = 0, 1, 2, 3

#: Outcomes of :func:`_search`: the tree exhausted, a node or time limit reached, a node
#: solve that did not converge in its step budget (the caller falls back), or a Python signal
#: handler raised (Ctrl-C: :func:`solve_compiled` raises its exception).
EXHAUSTED, LIMIT, FAILED, INTERRUPTED = 0, 1, 2, 3
#: Further outcomes of :func:`solve_compiled`: the MIQP is not for the compiled search
#: (:func:`solve_compiled`), or the point found fails the MIQP's rows (the caller falls back).
NOT_APPLICABLE, POINT_FAILED = 4, 5
#: The search starts each node from the unconstrained minimizer ``x0 = -P^-1 c``: when it lies
#: this many times farther out (infinity norm) than every row's bound (``|l_i|, |u_i|`` over
#: ``|a_i|``, at least 1), the steps back to the rows cancel all but the last digits of ``x0``
#: and the MIQP is left to the general search. With ``P`` a millionth of ``q``'s scale
#: (``|x0| = 1.6e9``, bounds of 10) this search was 1.2e-6 (relative) above the optimum.
FAR_MINIMIZER = 1e6
#: Largest ``(p + 3) n^2`` (factor entries of a dive's open nodes) the compiled search takes
#: (32 MB for each of the two factors).
MAX_STACK = 4_000_000
#: Open nodes kept for best-bound selection: as many as fit ``MAX_STACK`` entries, at most
#: this many (at least a dive's ``p + 2``).
MAX_OPEN = 1024
#: Step budget of one node solve, per constraint and variable (far above the few steps a child
#: takes and the rows' count a root takes).
STEPS_PER_SIZE = 10

_F1, _F2, _F3 = nt.float64[::1], nt.float64[:, ::1], nt.float64[:, :, ::1]
_I1, _I2, _B1 = nt.int64[::1], nt.int64[:, ::1], nt.boolean[::1]

#: ``eps`` of the exact reformulation for cost-free binaries
#: (:mod:`mjformation.miqp.binary_space`), relative to ``max(1, max |P_ij|)``.
BINARY_EPS = 1e-3
#: A row is a big-M row when its largest binary coefficient is at least this many times its
#: largest continuous one (e.g. ``x <= M b`` with ``M >= 100``;
#: :func:`~mjformation.miqp.binary_space.big_m_rows`).
BIG_M_RATIO = 100.0


@jit(_F2, _F1, _I1)
def relaxed_on_binaries(
    P: NDArray[np.float64], q: NDArray[np.float64], binary: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`~mjformation.miqp.binary_space.definite_on_binaries` for a C-ordered ``P``
    (``binary``: distinct indices). Here, with the other kernels it shares: numba's cache of
    a caller is not invalidated by a callee's change in another file."""
    eps = BINARY_EPS * max(1.0, np.max(np.abs(P)) if P.size else 0.0)
    p_relax = P.copy()
    q_relax = q.copy()
    for j in binary:
        p_relax[j, j] += eps
        q_relax[j] -= 0.5 * eps
    return p_relax, q_relax


@jit(_F2, _B1)
def has_big_m_row(A: NDArray[np.float64], is_binary: NDArray[np.bool_]) -> bool:
    """:func:`~mjformation.miqp.binary_space.big_m_rows` on a C-ordered ``A`` and a mask of
    its binary columns (here for the reason :func:`relaxed_on_binaries` is)."""
    for i in range(A.shape[0]):
        lead, rest = 0.0, 0.0
        for j in range(A.shape[1]):
            if is_binary[j]:
                lead = max(lead, abs(A[i, j]))
            else:
                rest = max(rest, abs(A[i, j]))
        if rest > 0.0 and lead >= BIG_M_RATIO * rest:
            return True
    return False


@jit(_F2, _F2, _F1, _I1, _B1, _F1, _F1, nt.int64, nt.int64, nt.float64)
def _add(
    JT: NDArray[np.float64],
    R: NDArray[np.float64],
    u: NDArray[np.float64],
    act: NDArray[np.int64],
    active: NDArray[np.bool_],
    d: NDArray[np.float64],
    z: NDArray[np.float64],
    q: int,
    k: int,
    u_k: float,
) -> None:
    """Append constraint ``k`` (``d = J'n_k``, destroyed) with multiplier ``u_k`` to the ``q``
    active ones: a Householder reflection of ``J``'s columns ``q..n-1`` folds ``d[q:]`` into
    ``d[q]`` (``J'N`` keeps its form: the reflection is orthogonal), and ``d[:q + 1]`` becomes
    ``R``'s new column. ``z = JT[q:]' d[q:]`` (the step direction, destroyed) gives the
    reflection's ``JT[q:]' v`` without a product: ``v = d[q:] - alpha e_1``."""
    n = JT.shape[0]
    tail = d[q:]
    norm = math.sqrt(np.dot(tail, tail))
    if q + 1 < n and norm > 0.0:
        alpha = -norm if tail[0] >= 0.0 else norm  # H tail = alpha e_1, no cancellation
        tail[0] -= alpha  # tail is now the reflector v, with v'v = 2 norm (norm + |d_q|)
        beta = 1.0 / (norm * (norm + abs(tail[0] + alpha)))
        w = z  # JT[q:]' v = z - alpha JT[q]
        for j in range(n):
            w[j] -= alpha * JT[q, j]
        for i in range(q, n):
            scale = beta * tail[i - q]
            if scale != 0.0:
                for j in range(n):
                    JT[i, j] -= scale * w[j]
        tail[0] = alpha
    for i in range(q + 1):
        R[i, q] = d[i]
    act[q] = k
    u[q] = u_k
    active[k] = True


@jit(_F2, _F2, _F1, _I1, _B1, nt.int64, nt.int64)
def _drop(
    JT: NDArray[np.float64],
    R: NDArray[np.float64],
    u: NDArray[np.float64],
    act: NDArray[np.int64],
    active: NDArray[np.bool_],
    q: int,
    pos: int,
) -> None:
    """Remove the active constraint at position ``pos`` of the ``q`` active ones: ``R``'s
    column out, its triangle restored by Givens rotations applied to ``J``'s columns too."""
    n = JT.shape[0]
    active[act[pos]] = False
    for j in range(pos, q - 1):
        act[j] = act[j + 1]
        u[j] = u[j + 1]
        for i in range(j + 2):
            R[i, j] = R[i, j + 1]
    for i in range(q):
        R[i, q - 1] = 0.0
    for j in range(pos, q - 1):
        a, b = R[j, j], R[j + 1, j]
        if b == 0.0:
            continue
        h = math.hypot(a, b)
        c, s = a / h, b / h
        R[j, j] = h
        R[j + 1, j] = 0.0
        for col in range(j + 1, q - 1):
            x0, x1 = R[j, col], R[j + 1, col]
            R[j, col] = c * x0 + s * x1
            R[j + 1, col] = c * x1 - s * x0
        for i in range(n):
            x0, x1 = JT[j, i], JT[j + 1, i]
            JT[j, i] = c * x0 + s * x1
            JT[j + 1, i] = c * x1 - s * x0


@jit(_F2, _F1, _F1, _F1, nt.int64)
def _slack(
    A: NDArray[np.float64],
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
    x: NDArray[np.float64],
    k: int,
) -> float:
    """Slack ``n_k'x - b_k`` of constraint ``k`` at ``x``."""
    v = np.dot(A[k >> 1], x)
    return v - lo[k >> 1] if k & 1 == 0 else hi[k >> 1] - v


@jit(_F1)
def _unit_column(row: NDArray[np.float64]) -> int:
    """The column of a unit row ``e_j`` (a binary's box row), else -1."""
    j = -1
    for i in range(row.size):
        if row[i] != 0.0:
            if j >= 0 or row[i] != 1.0:
                return -1
            j = i
    return j


@jit(_F2, _F1, _F1, _F1, _B1)
def _most_violated(
    A: NDArray[np.float64],
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
    x: NDArray[np.float64],
    active: NDArray[np.bool_],
) -> int:
    """The inactive constraint of least slack at ``x``, -1 when none is violated by more than
    :data:`FEAS_TOL`."""
    best, worst = -1, -FEAS_TOL
    ax = A @ x
    for row in range(A.shape[0]):
        s = ax[row] - lo[row]
        if s < worst and not active[2 * row]:
            best, worst = 2 * row, s
        s = hi[row] - ax[row]
        if s < worst and not active[2 * row + 1]:
            best, worst = 2 * row + 1, s
    return best


@jit(_F2, _F1, _F1, _F2, _F2, _F1, _F1, _I1, _B1, _I1, _F1, _F2, nt.float64, nt.int64)
def solve_from(
    A: NDArray[np.float64],
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
    JT: NDArray[np.float64],
    R: NDArray[np.float64],
    x: NDArray[np.float64],
    u: NDArray[np.float64],
    act: NDArray[np.int64],
    active: NDArray[np.bool_],
    count: NDArray[np.int64],
    value: NDArray[np.float64],
    work: NDArray[np.float64],
    cutoff: float,
    max_iter: int,
) -> tuple[int, int]:
    """Iterate from the state (``JT, R, x, u, act, active``, ``count[0]`` active constraints,
    ``value[0] = f(x)``), updated in place, to :data:`OPTIMAL`, :data:`INFEASIBLE`, :data:`CUT`
    (``f(x) >= cutoff``: the node's optimum is too) or :data:`STALLED` (``max_iter`` steps);
    returns the outcome and the steps taken. ``work`` is (3, n) scratch."""
    n = x.size
    q = count[0]
    f = value[0]
    d, z, r = work[0], work[1], work[2]
    steps = 0
    outcome = OPTIMAL
    while True:
        k = _most_violated(A, lo, hi, x, active)
        if k < 0:
            break
        row = A[k >> 1]
        sign = 1.0 if k & 1 == 0 else -1.0
        unit = _unit_column(row)
        u_k = 0.0
        added = False
        while not added:
            steps += 1
            if steps > max_iter:
                outcome = STALLED
                break
            if unit >= 0:
                for i in range(n):
                    d[i] = sign * JT[i, unit]
            else:
                d[:] = JT @ row
                if sign < 0.0:
                    d *= -1.0
            zz = np.dot(d[q:], d[q:])
            z[:] = JT[q:].T @ d[q:]
            scale = 0.0
            for i in range(q - 1, -1, -1):
                acc = d[i]
                for j in range(i + 1, q):
                    acc -= R[i, j] * r[j]
                r[i] = acc / R[i, i]
                scale = max(scale, abs(r[i]))
            t1, pos = np.inf, -1
            for j in range(q):
                if r[j] > POSITIVE_STEP * scale and u[j] / r[j] < t1:
                    t1, pos = u[j] / r[j], j
            dd = zz + np.dot(d[:q], d[:q])
            t2 = np.inf if zz <= DEPENDENT * DEPENDENT * dd else -_slack(A, lo, hi, x, k) / zz
            t = min(t1, t2)
            if t == np.inf:
                outcome = INFEASIBLE
                break
            for j in range(q):
                u[j] -= t * r[j]
            u_k += t
            if t2 < np.inf:
                for i in range(n):
                    x[i] += t * z[i]
                f += t * zz * (0.5 * t + u_k - t)
            if t == t2:
                _add(JT, R, u, act, active, d, z, q, k, u_k)
                q += 1
                added = True
            else:
                u[pos] = 0.0
                _drop(JT, R, u, act, active, q, pos)
                q -= 1
            if f >= cutoff:
                outcome = CUT
                break
        if outcome != OPTIMAL:
            break
    count[0] = q
    value[0] = f
    return outcome, steps


@jit(_F2, _F1, _F1)
def _objective(P: NDArray[np.float64], c: NDArray[np.float64], x: NDArray[np.float64]) -> float:
    """``1/2 x'Px + c'x``."""
    return 0.5 * np.dot(x, P @ x) + np.dot(c, x)


@jit(_F1, _F1, _F1, _F1, _I1, _I1, _I1, _B1, nt.int64)
def _node_bounds(
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
    lo0: NDArray[np.float64],
    hi0: NDArray[np.float64],
    box_row: NDArray[np.int64],
    decisions: NDArray[np.int64],
    act: NDArray[np.int64],
    active: NDArray[np.bool_],
    q: int,
) -> None:
    """A restored node's row bounds (the root's, each decided binary's box row fixed at its
    value) and active flags (from its ``q`` active constraint ids)."""
    lo[:] = lo0
    hi[:] = hi0
    for j in range(decisions.size):
        if decisions[j] >= 0:
            lo[box_row[j]] = hi[box_row[j]] = float(decisions[j])
    active[:] = False
    for i in range(q):
        active[act[i]] = True


@jit(_F3, _F3, _F2, _I2, nt.int64, nt.int64, nt.int64)
def _copy_slot(
    s_JT: NDArray[np.float64],
    s_R: NDArray[np.float64],
    s_fs: NDArray[np.float64],
    s_ints: NDArray[np.int64],
    source: int,
    target: int,
    q: int,
) -> None:
    """Copy the solver state in slot ``source`` (factors with ``q`` active constraints; point,
    multipliers and objective; active ids, count and decisions) into slot ``target``."""
    s_JT[target] = s_JT[source]
    s_R[target, :q, :q] = s_R[source, :q, :q]
    s_fs[target] = s_fs[source]
    s_ints[target] = s_ints[source]


@jit(_F3, _F3, _F2, _I2, nt.int64)
def _state(
    s_JT: NDArray[np.float64],
    s_R: NDArray[np.float64],
    s_fs: NDArray[np.float64],
    s_ints: NDArray[np.int64],
    slot: int,
) -> tuple[NDArray[np.float64], ...]:
    """Views of slot ``slot``'s state: ``JT, R, x, u, f (1,), act, q (1,), decisions``."""
    n = s_JT.shape[1]
    fs, ints = s_fs[slot], s_ints[slot]
    return (
        s_JT[slot], s_R[slot], fs[:n], fs[n : 2 * n], fs[2 * n :],
        ints[:n], ints[n : n + 1], ints[n + 1 :],
    )  # fmt: skip


@numba.njit(
    [
        _F3(_F3, nt.int64, nt.int64),
        _F2(_F2, nt.int64, nt.int64),
        _I2(_I2, nt.int64, nt.int64),
    ],
    cache=True,
    nogil=True,
)
def _grown(stack: NDArray[Any], kept: int, slots: int) -> NDArray[Any]:
    """A pool array (slots along its first axis) for ``slots`` (``slots`` + 2 entries), its
    first ``kept`` + 1 copied."""
    grown = np.empty((slots + 2, *stack.shape[1:]), dtype=stack.dtype)
    grown[: kept + 1] = stack[: kept + 1]
    return grown


@jit(
    _F2, _F1, _F2, _F1, _F1, _I1, _F2, _F1, nt.float64, nt.float64, nt.float64, nt.int64,
    nt.float64, nt.float64, nt.int64, _F1, _F1, _I1, _I1, gil=True,
)  # fmt: skip
def _search(
    P: NDArray[np.float64],
    c: NDArray[np.float64],
    A: NDArray[np.float64],
    l: NDArray[np.float64],
    u: NDArray[np.float64],
    binary: NDArray[np.int64],
    J0: NDArray[np.float64],
    x_best: NDArray[np.float64],
    ub: float,
    gap_tol: float,
    int_tol: float,
    max_nodes: int,
    deadline: float,
    forecast: float,
    capacity: int,
    out: NDArray[np.float64],
    timing: NDArray[np.float64],
    counts: NDArray[np.int64],
    error: NDArray[np.int64],
) -> int:
    """Search ``min 1/2 x'Px + c'x, l <= A x <= u, x[binary] in {0, 1}`` (``J0``'s upper
    triangle is ``L^-T``, ``P = L L'``; below it anything) from the incumbent ``x_best`` of
    value ``ub`` (inf: none), overwritten by better ones. At most ``max_nodes`` node solves,
    each started only if it would end by ``deadline`` (a ``time.perf_counter`` value) taking
    as long as the slowest so far (initially ``forecast``, s). Open nodes are kept in
    ``capacity`` (>= p + 2) slots: depth-first until an incumbent, then best bound (ties: the
    newest) while a dive has room, else the newest. Writes ``out = [ub, bound]``
    (bound: the least over the nodes not closed by the incumbent), ``timing = [slowest
    node]`` and ``counts = [nodes, steps]``; returns EXHAUSTED, LIMIT, FAILED or INTERRUPTED
    (Python's signal handlers run before every node, holding the GIL; the exception one
    raised is left in ``error``, see :func:`~mjformation.compiled.signal_raised`)."""
    n, nb = c.size, binary.size
    # Rows: the finite ones scaled to unit norm, then one unit box row per binary.
    keep = np.isfinite(l) | np.isfinite(u)
    m = int(np.count_nonzero(keep))
    rows = np.zeros((m + nb, n))
    lo0, hi0 = np.zeros(m + nb), np.ones(m + nb)
    r = 0
    for i in range(l.size):
        if keep[i]:
            norm = np.sqrt(np.dot(A[i], A[i]))
            rows[r] = A[i] / norm
            lo0[r], hi0[r] = l[i] / norm, u[i] / norm
            r += 1
    box_row = m + np.arange(nb)
    for j in range(nb):
        rows[m + j, binary[j]] = 1.0
    max_iter = STEPS_PER_SIZE * (m + nb + n)
    # Node states live in a pool of slots: the open nodes (at most one per depth in a dive)
    # and the current one, ``slots`` + 1 of them, doubled when full (most searches use few;
    # at most ``capacity`` open), and a leaf completion's scratch (the last slot). A state is
    # the factors JT, R; fs = [x, u, f]; ints = [act, q, decisions].
    slots = min(capacity, nb + 2)
    s_JT, s_R = np.empty((slots + 2, n, n)), np.empty((slots + 2, n, n))
    s_fs = np.empty((slots + 2, 2 * n + 1))
    s_ints = np.empty((slots + 2, n + 1 + nb), dtype=np.int64)
    s_bound, s_order = np.empty(capacity + 1), np.empty(capacity + 1, dtype=np.int64)
    used = np.zeros(capacity + 1, dtype=np.bool_)  # open
    free = np.arange(capacity + 1)  # free[:n_free] are the unused allocated slots
    n_free, opened, pushes = slots, 0, 0
    cur = free[n_free]  # the current node's slot
    JT, R, x, mult, value, act, count, decisions = _state(s_JT, s_R, s_fs, s_ints, cur)
    JT[:, :] = 0.0
    for i in range(n):
        for j in range(i + 1):
            JT[i, j] = J0[j, i]
    x[:] = -(JT.T @ (JT @ c))
    mult[:] = 0.0
    value[0] = 0.5 * np.dot(c, x)
    count[0] = 0
    decisions[:] = -1
    active = np.zeros(2 * (m + nb), dtype=np.bool_)
    lo, hi = lo0.copy(), hi0.copy()
    work = np.zeros((3, n))
    pending, pending_bound = True, -np.inf  # the current node awaits its solve
    cutoff = ub - gap_tol * max(1.0, abs(ub)) if ub < np.inf else np.inf
    closed = np.inf
    slowest, started, nodes, steps = forecast, 0.0, 0, 0
    status = EXHAUSTED
    while True:
        if not pending:
            if opened == 0:
                break
            # Best bound once there is an incumbent and room for a dive, else the newest.
            best_first = ub < np.inf and opened + nb + 1 < capacity
            slot = -1
            for i in range(slots + 1):
                if used[i] and (
                    slot < 0
                    or (best_first and s_bound[i] < s_bound[slot])
                    or (
                        (not best_first or s_bound[i] == s_bound[slot])
                        and s_order[i] > s_order[slot]
                    )
                ):
                    slot = i
            used[slot] = False
            opened -= 1
            if s_bound[slot] >= cutoff:
                closed = min(closed, s_bound[slot])
                free[n_free] = slot
                n_free += 1
                continue
            free[n_free] = cur  # the finished node's
            n_free += 1
            cur = slot
            JT, R, x, mult, value, act, count, decisions = _state(s_JT, s_R, s_fs, s_ints, cur)
            _node_bounds(lo, hi, lo0, hi0, box_row, decisions, act, active, count[0])
            pending, pending_bound = True, s_bound[slot]
        now = perf_counter()
        if nodes > 0:  # the previous node, and this one's restore, since its start
            slowest = max(slowest, now - started)
        if nodes >= max_nodes or now + slowest > deadline:
            status = LIMIT
            break
        if signal_raised(error):
            status = INTERRUPTED
            break
        started = now
        nodes += 1
        pending = False
        outcome, taken = solve_from(
            rows, lo, hi, JT, R, x, mult, act, active, count, value, work, cutoff, max_iter
        )
        steps += taken
        if outcome == STALLED:
            status = FAILED
            break
        if outcome == INFEASIBLE:
            continue
        if outcome == CUT:
            closed = min(closed, value[0])
            continue
        bound = _objective(P, c, x)
        if bound >= cutoff:
            closed = min(closed, bound)
            continue
        branch, spread = -1, -1.0
        for j in range(nb):
            if decisions[j] < 0:
                v = min(max(x[binary[j]], 0.0), 1.0)
                if min(v, 1.0 - v) > spread:
                    branch, spread = j, min(v, 1.0 - v)
        if spread <= int_tol:
            # A leaf: the free binaries fixed at their rounded values, solved on a copy.
            q = count[0]
            _copy_slot(s_JT, s_R, s_fs, s_ints, cur, slots + 1, q)
            JT, R, x, mult, value, act, count, decisions = _state(
                s_JT, s_R, s_fs, s_ints, slots + 1
            )
            for j in range(nb):
                if decisions[j] < 0:
                    decisions[j] = 1 if x[binary[j]] > 0.5 else 0
            _node_bounds(lo, hi, lo0, hi0, box_row, decisions, act, active, q)
            outcome, taken = solve_from(
                rows, lo, hi, JT, R, x, mult, act, active, count, value, work, cutoff, max_iter
            )
            steps += taken
            if outcome == STALLED:
                status = FAILED
                break
            leaf = _objective(P, c, x) if outcome == OPTIMAL else np.inf
            if leaf < ub:
                ub = leaf
                cutoff = ub - gap_tol * max(1.0, abs(ub))
                x_best[:] = x
                for j in range(nb):
                    x_best[binary[j]] = float(decisions[j])
            JT, R, x, mult, value, act, count, decisions = _state(s_JT, s_R, s_fs, s_ints, cur)
            _node_bounds(lo, hi, lo0, hi0, box_row, decisions, act, active, q)
            if bound >= cutoff or spread <= FEAS_TOL:  # no free binary, or all integral
                closed = min(closed, bound)
                continue
        # Branch: the nearer value continues in place, the other is pushed.
        near = x[binary[branch]] > 0.5
        if n_free == 0 and slots < capacity:
            grown = min(capacity, 2 * slots)
            s_JT, s_R = _grown(s_JT, slots, grown), _grown(s_R, slots, grown)
            s_fs, s_ints = _grown(s_fs, slots, grown), _grown(s_ints, slots, grown)
            free[: grown - slots] = np.arange(slots + 1, grown + 1)
            n_free, slots = grown - slots, grown
            JT, R, x, mult, value, act, count, decisions = _state(s_JT, s_R, s_fs, s_ints, cur)
        if n_free == 0:  # not reached: a dive starts only with room for its depth
            status = FAILED
            break
        n_free -= 1
        slot = free[n_free]
        used[slot] = True
        opened += 1
        _copy_slot(s_JT, s_R, s_fs, s_ints, cur, slot, count[0])
        s_ints[slot, n + 1 + branch] = 0 if near else 1
        s_bound[slot], s_order[slot] = bound, pushes
        pushes += 1
        decisions[branch] = 1 if near else 0
        if near:
            lo[box_row[branch]] = 1.0
        else:
            hi[box_row[branch]] = 0.0
        pending, pending_bound = True, bound
    bound = min(closed, ub)
    if status == LIMIT:
        for i in range(slots + 1):
            if used[i]:
                bound = min(bound, s_bound[i])
        if pending:
            bound = min(bound, pending_bound)
    out[0], out[1] = ub, bound
    timing[0] = slowest
    counts[0], counts[1] = nodes, steps
    return status


@jit(_I1, _I1, _F1, nt.int64, nt.int64)
def _dense(
    indptr: NDArray[np.int64], indices: NDArray[np.int64], data: NDArray[np.float64], m: int, n: int
) -> NDArray[np.float64]:
    """The (m, n) C-ordered array of a CSC matrix (duplicate entries summed, as ``toarray``)."""
    dense = np.zeros((m, n))
    for j in range(n):
        for e in range(indptr[j], indptr[j + 1]):
            dense[indices[e], j] += data[e]
    return dense


_DPOTRF = link_scipy_lapack("dpotrf")
_DTRTRI = link_scipy_lapack("dtrtri")


@intrinsic
def _lapack_in_place(typingctx: Any, matrix: Any, invert: Any) -> tuple[Any, Any]:
    """SciPy's LAPACK on the square C-ordered ``matrix`` (n, n), in place, read by LAPACK as
    the Fortran-ordered transpose: ``dpotrf("U")`` (Cholesky), or with ``invert``
    ``dtrtri("L", "N")`` (triangular inverse); returns LAPACK's ``info``."""
    sig = nt.int32(matrix, invert)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        i8, i32, f64 = ir.IntType(8), ir.IntType(32), ir.DoubleType()
        array = context.make_array(signature.args[0])(context, builder, args[0])
        n = builder.trunc(cgutils.unpack_tuple(builder, array.shape, 2)[0], i32)
        n_p = cgutils.alloca_once_value(builder, n)
        info_p = cgutils.alloca_once_value(builder, ir.Constant(i32, 0))
        char_p = i8.as_pointer()
        tail = [n_p, array.data, n_p, info_p]
        tail_types = [i32.as_pointer(), f64.as_pointer(), i32.as_pointer(), i32.as_pointer()]
        with builder.if_else(args[1]) as (inverse, factor):
            with inverse:
                fn_type = ir.FunctionType(ir.VoidType(), [char_p, char_p, *tail_types])
                fn = cgutils.get_or_insert_function(builder.module, fn_type, _DTRTRI)
                lower = cgutils.alloca_once_value(builder, ir.Constant(i8, ord("L")))
                unit = cgutils.alloca_once_value(builder, ir.Constant(i8, ord("N")))
                builder.call(fn, [lower, unit, *tail])
            with factor:
                fn_type = ir.FunctionType(ir.VoidType(), [char_p, *tail_types])
                fn = cgutils.get_or_insert_function(builder.module, fn_type, _DPOTRF)
                upper = cgutils.alloca_once_value(builder, ir.Constant(i8, ord("U")))
                builder.call(fn, [upper, *tail])
        return builder.load(info_p)

    return sig, codegen


@jit(_F2)
def _upper_cholesky(P: NDArray[np.float64]) -> tuple[bool, NDArray[np.float64]]:
    """``(True, U)`` with ``P = U'U``, U upper triangular (below it: ``P``'s entries), when
    ``P`` (symmetric) is positive definite: LAPACK's ``dpotrf``, the bits of
    ``scipy.linalg.cho_factor(P)[0]``; ``(False, ...)`` otherwise."""
    work = P.copy()  # read as Fortran: P' = P; dpotrf("U") leaves U' in its lower triangle
    info: int = _lapack_in_place(work, False)  # type: ignore[call-arg]
    ok = info == 0 and math.isfinite(np.sum(work))
    return ok, work.T.copy()


@jit(_F2)
def _upper_inverse(U: NDArray[np.float64]) -> NDArray[np.float64]:
    """``U^-1`` in the upper triangle (below it: ``U``'s lower part) of an invertible upper
    triangular ``U`` (read as Fortran: ``L = U'`` in the lower triangle, inverted by
    ``dtrtri``; the bits of ``scipy.linalg.lapack.dtrtri(U.T, lower=1)[0].T``)."""
    inverse = U.copy()
    _lapack_in_place(inverse, True)  # type: ignore[call-arg]
    return inverse


@jit(_F2)
def _upper_one_norm(M: NDArray[np.float64]) -> float:
    """Largest absolute column sum of ``M``'s upper triangle."""
    norm = 0.0
    for j in range(M.shape[1]):
        column = 0.0
        for i in range(j + 1):
            column += abs(M[i, j])
        norm = max(norm, column)
    return norm


@jit(_F2, _F1, _F2, _F1, _F1, _I1)
def _prepare(
    P0: NDArray[np.float64],
    q0: NDArray[np.float64],
    A: NDArray[np.float64],
    l: NDArray[np.float64],
    u: NDArray[np.float64],
    binary: NDArray[np.int64],
) -> tuple[bool, NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``(applies, P, c, J0)`` for :func:`_search` (see :func:`solve_compiled`): the relaxed
    cost, made definite on the binaries when ``P0`` is not, and ``J0 = U^-1`` (``P = U'U``)."""
    ok, U = _upper_cholesky(P0)
    P, c = P0, q0
    if not ok and binary.size:
        P, c = relaxed_on_binaries(P0, q0, binary)
        ok, U = _upper_cholesky(P)
    if not ok:
        return False, P, c, U
    J0 = _upper_inverse(U)
    if 1.0 / (_upper_one_norm(U) * _upper_one_norm(J0)) < PROX_RCOND:
        return False, P, c, J0
    is_binary = np.zeros(A.shape[1], dtype=np.bool_)
    is_binary[binary] = True
    if has_big_m_row(A, is_binary):
        return False, P, c, J0
    reach = 1.0  # the farthest row bound from the origin
    for i in range(A.shape[0]):
        norm = np.sqrt(np.dot(A[i], A[i]))
        if (np.isfinite(l[i]) or np.isfinite(u[i])) and norm == 0.0:
            return False, P, c, J0
        for bound in (l[i], u[i]):
            if np.isfinite(bound):
                reach = max(reach, abs(bound) / norm)
    x0 = J0 @ (J0.T @ c)  # -x0, the unconstrained minimizer's negative: P^-1 = J0 J0'
    if np.max(np.abs(x0)) > FAR_MINIMIZER * reach:
        return False, P, c, J0
    return True, P, c, J0


@jit(_F2, _F1, _F1, _F2, _F1, _F1)
def _check(
    A: NDArray[np.float64],
    l: NDArray[np.float64],
    u: NDArray[np.float64],
    P0: NDArray[np.float64],
    q0: NDArray[np.float64],
    x: NDArray[np.float64],
) -> tuple[float, float]:
    """The largest violation of ``l <= A x <= u`` at ``x`` (inf when a row's value is nan) and
    ``1/2 x'P0 x + q0'x``."""
    ax = A @ x
    worst = 0.0
    for i in range(ax.size):
        below, above = l[i] - ax[i], ax[i] - u[i]
        if below != below or above != above:
            return np.inf, np.inf
        worst = max(worst, below, above)
    return worst, 0.5 * np.dot(x, P0 @ x) + np.dot(q0, x)


def _capacity(n: int, nb: int) -> int:
    """Open-node slots of a search of ``n`` variables and ``nb`` binaries (:data:`MAX_OPEN`)."""
    return max(nb + 2, min(MAX_OPEN, MAX_STACK // (n * n) - 1))


@jit(
    _I1, _I1, _F1, _F1, _I1, _I1, _F1, _F1, _F1, _I1, nt.float64, nt.float64, nt.float64,
    nt.int64, nt.float64, nt.float64, nt.int64, _F1, _F1, _I1, _I1, gil=True,
)  # fmt: skip
def _solve(
    p_indptr: NDArray[np.int64],
    p_indices: NDArray[np.int64],
    p_data: NDArray[np.float64],
    q0: NDArray[np.float64],
    a_indptr: NDArray[np.int64],
    a_indices: NDArray[np.int64],
    a_data: NDArray[np.float64],
    l: NDArray[np.float64],
    u: NDArray[np.float64],
    binary: NDArray[np.int64],
    gap_tol: float,
    int_tol: float,
    feas_tol: float,
    max_nodes: int,
    deadline: float,
    forecast: float,
    capacity: int,
    x_best: NDArray[np.float64],
    out: NDArray[np.float64],
    counts: NDArray[np.int64],
    error: NDArray[np.int64],
) -> int:
    """A MIQP given by its CSC arrays, prepared (:func:`_prepare`), searched (:func:`_search`
    from the incumbent ``x_best`` of value ``out[0]``) and its point checked (:func:`_check`),
    in one call. Writes ``out = [ub, bound, objective, slowest]`` and ``counts``; returns
    :func:`_search`'s outcome, NOT_APPLICABLE, or POINT_FAILED (a violation above
    ``feas_tol``)."""
    n, m = q0.size, l.size
    P0 = _dense(p_indptr, p_indices, p_data, n, n)
    A = _dense(a_indptr, a_indices, a_data, m, n)
    ok, P, c, J0 = _prepare(P0, q0, A, l, u, binary)
    if not ok:
        return NOT_APPLICABLE
    status = _search(
        P, c, A, l, u, binary, J0, x_best, out[0], gap_tol, int_tol, max_nodes, deadline,
        forecast, capacity, out[:2], out[3:], counts, error,
    )  # fmt: skip
    if out[0] < np.inf:
        violation, out[2] = _check(A, l, u, P0, q0, x_best)
        if not violation <= feas_tol:
            return POINT_FAILED
    return status


class CompiledOutcome(NamedTuple):
    """What a compiled search ended with.

    Attributes:
        status: EXHAUSTED (every node closed), LIMIT or FAILED (see :func:`_search`),
            NOT_APPLICABLE or POINT_FAILED.
        x: (n,) best point found, binaries exactly 0 or 1, or None.
        objective: the MIQP's objective at ``x`` (inf without one).
        bound: least lower bound over the nodes not closed by the incumbent.
        nodes: node solves; steps: active-set steps; slowest: longest node (s).
    """

    status: int
    x: NDArray[np.float64] | None
    objective: float
    bound: float
    nodes: int
    steps: int
    slowest: float


def solve_compiled(
    prob: MIQP,
    gap_tol: float,
    int_tol: float,
    feas_tol: float,
    incumbent: tuple[NDArray[np.float64], float] | None = None,
    max_nodes: int = 2**62,
    deadline: float = np.inf,
    forecast: float = 0.0,
    capacity: int | None = None,
) -> CompiledOutcome:
    """``prob`` searched compiled in one call (:func:`_solve`), from the optional
    ``(x, objective)`` incumbent (binaries 0 or 1, feasible), its point verified in the MIQP's
    rows to ``feas_tol``; ``max_nodes``, ``deadline`` and ``forecast`` as :func:`_search` takes
    them, with ``capacity`` open-node slots (at least p + 2; default: as many as
    :data:`MAX_STACK` allows, at most :data:`MAX_OPEN`).

    NOT_APPLICABLE unless: the relaxed cost
    (:func:`~mjformation.miqp.binary_space.definite_on_binaries` for cost-free binaries) is
    positive definite with a Cholesky factor well conditioned enough for plain dual
    active-set steps (reciprocal condition of the factor, in the 1-norm, at least
    :data:`~mjformation.miqp.exact_qp.PROX_RCOND`, where DAQP too needs its proximal
    iterations: without it this search was wrong on 16 of 263 of the hostile benchmark's
    ill-conditioned MIQPs, each at a reciprocal condition of at most 2.6e-6), there is no
    big-M row (:func:`~mjformation.miqp.binary_space.big_m_rows`), no bounded zero row
    (the rows are scaled to unit norm), the unconstrained minimizer is not
    :data:`FAR_MINIMIZER` times farther out than the rows' bounds, and the stacks fit
    :data:`MAX_STACK`.

    Raises:
        BaseException: what a Python signal handler raised during the search (Ctrl-C:
            KeyboardInterrupt).
    """
    n, nb = prob.n, prob.binary.size
    if (nb + 3) * n * n > MAX_STACK:
        return CompiledOutcome(NOT_APPLICABLE, None, np.inf, -np.inf, 0, 0, 0.0)
    x_best = np.zeros(n)
    out = np.empty(4)
    out[0], out[1], out[2], out[3] = np.inf, -np.inf, np.inf, 0.0
    if incumbent is not None:
        x_best[:], out[0] = incumbent
    counts, error = np.zeros(2, dtype=np.int64), np.zeros(3, dtype=np.int64)
    status = _solve(
        *csc_arrays(prob.P), prob.q, *csc_arrays(prob.A), prob.l, prob.u, prob.binary,
        gap_tol, int_tol, feas_tol, max_nodes, deadline, forecast,
        _capacity(n, nb) if capacity is None else capacity, x_best, out, counts, error,
    )  # fmt: skip
    return _outcome(status, x_best, out, counts, error)


def _outcome(
    status: int,
    x_best: NDArray[np.float64],
    out: NDArray[np.float64],
    counts: NDArray[np.int64],
    error: NDArray[np.int64],
) -> CompiledOutcome:
    """A search's outcome from its arrays (``out = [ub, bound, objective, slowest]``).

    Raises:
        BaseException: what a Python signal handler raised during the search.
    """
    if status == INTERRUPTED:
        raise_fetched(error)
    found = math.isfinite(out[0])
    return CompiledOutcome(
        status=int(status),
        x=x_best if found else None,
        objective=float(out[2]),
        bound=float(out[1]),
        nodes=int(counts[0]),
        steps=int(counts[1]),
        slowest=float(out[3]),
    )
