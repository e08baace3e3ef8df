"""High-accuracy dense QP solves (DAQP, a dual active-set method) for leaves and bound checks.

ADMM answers to a tolerance; an active-set method ends on an exact KKT point of its final
working set (to round-off and ``primal_tol``). Branch-and-bound uses it where a decision must
be exact: the continuous QP of a leaf (binaries or faces fixed), whose solution becomes the
incumbent, and a node whose OSQP answer was not good enough to decide it.

Ill-conditioned costs: DAQP works in the transformed problem ``v = R x + R^-T q`` (``P = R'R``),
whose numbers grow with ``cond(R)``. On random MIQPs with ``cond(P)`` between 1e9 and 1e13
(300 instances, logspaced or clustered small eigenvalues) plain DAQP declared feasible nodes
infeasible and returned wrong optima: our search was wrong on 30 of them (BnB-DAQP, DAQP's own
branch-and-bound, on 45), every one with ``rcond(R) <= 3.5e-6``. When :func:`proximal_eps` says so,
DAQP runs proximal-point iterations instead (subproblems with ``P + eps I``, iterated to the
solution of the QP as given, so nothing is approximated): 0 of the 300 wrong, and the random
benchmark set, whose costs reach ``cond(P) = 1e10``, solves as fast as before.

Equality rows are eliminated by DAQP before it iterates (:data:`EQ_REDUCTION`). A binary fixed
by a node or leaf is such a row, and with a big-M row ``x <= M b`` the two active rows are
nearly parallel (angle about ``1/M``): plain DAQP then declared feasible problems infeasible.
On 60 random facility-type MIQPs (``x_c <= M b_j``, M from 10 to 1e6) plain DAQP was wrong on
20, from ``M`` about 5e3 (OSQP nodes, whose exact re-solves are DAQP's, on 14, from about 5e2);
with the reduction on 0 of 60 on both.
"""

from __future__ import annotations

from dataclasses import dataclass

import daqp
import numpy as np
import scipy.linalg as la
from numpy.typing import NDArray

from mjformation.miqp.factor_memo import cholesky_rcond
from mjformation.miqp.lp_feasibility import rows_feasible

#: DAQP's representation of an absent bound.
_DAQP_INF = 1e30
#: DAQP's exit flag for a working set of equalities it cannot take (overdetermined).
_OVERDETERMINED = -6
#: Primal feasibility tolerance of the exact solves (well inside the 1e-6 acceptance test).
PRIMAL_TOL = 1e-9
#: DAQP's own default primal tolerance, for a second solve of rows HiGHS finds feasible after
#: DAQP at :data:`PRIMAL_TOL` called them infeasible (seen on big-M rows with M up to 8e7 and
#: on coefficients of 1e-12 beside ones of order 1; the point is still checked in the rows).
LOOSE_PRIMAL_TOL = 1e-6
#: Reciprocal condition estimate of ``P``'s Cholesky factor below which DAQP runs proximal-point
#: iterations (three times the largest at which plain DAQP was seen to fail).
PROX_RCOND = 1e-5
#: DAQP's proximal regularization ``eps`` (its ``eps_prox``) relative to ``max |P_ij|``
#: (absolute when ``P = 0``): DAQP ends its outer iterations at a fixed-point tolerance, so an
#: absolute ``eps`` stopped early on a small ``P`` (5.6e-5 suboptimal with ``P`` scaled by
#: 1e-4; 1.9e-11 relative).
PROX_EPS = 1e-6
#: DAQP's ``eq_reduction``: equality rows eliminated before the iterations (module docstring).
EQ_REDUCTION = 1


class ExactSolveError(ArithmeticError):
    """The exact solver stopped without an answer, or its answer failed verification."""


@dataclass(frozen=True)
class ExactSolution:
    """An exact QP solve.

    Attributes:
        x: (n,) optimal point.
        y: (m,) multipliers (OSQP sign convention: positive on upper bounds).
        objective: ``1/2 x'Px + q'x``.
        iterations: active-set iterations.
    """

    x: NDArray[np.float64]
    y: NDArray[np.float64]
    objective: float
    iterations: int


def proximal_eps(P: NDArray[np.float64]) -> float | None:
    """DAQP's ``eps_prox`` for ``P`` (:data:`PROX_EPS`), or None when plain DAQP is enough:
    proximal-point iterations are needed when ``P`` is not numerically positive definite or
    its Cholesky factor's reciprocal condition estimate (LAPACK ``dtrcon``) is below
    :data:`PROX_RCOND` (see the module docstring)."""
    if cholesky_rcond(P) >= PROX_RCOND:
        return None
    scale = float(np.max(np.abs(P), initial=0.0))
    return PROX_EPS * scale if scale > 0.0 else PROX_EPS


def solve_exact(
    P: NDArray[np.float64],
    q: NDArray[np.float64],
    A: NDArray[np.float64],
    l: NDArray[np.float64],
    u: NDArray[np.float64],
    primal_tol: float = PRIMAL_TOL,
) -> ExactSolution | None:
    """Solve ``min 1/2 x'Px + q'x  s.t.  l <= A x <= u`` densely; None when infeasible
    (DAQP's word; ``primal_tol`` is its primal feasibility tolerance).

    Raises:
        ExactSolveError: when DAQP stops for another reason (iteration limit, unbounded);
            the message names DAQP's exit flag.
    """
    sense = np.where(l == u, 5, 0).astype(np.int32)
    eps = proximal_eps(P)
    prox = {} if eps is None else {"eps_prox": eps}
    x, _, flag, info = daqp.solve(
        np.ascontiguousarray(P, dtype=float),
        np.ascontiguousarray(q, dtype=float),
        np.ascontiguousarray(A, dtype=float),
        np.minimum(u, _DAQP_INF).astype(float),
        np.maximum(l, -_DAQP_INF).astype(float),
        sense,
        primal_tol=primal_tol,
        iter_limit=100000,
        eq_reduction=EQ_REDUCTION,
        **prox,
    )
    if flag == -1 or (flag == _OVERDETERMINED and not _equalities_consistent(A, l, u)):
        return None
    if flag != 1:
        raise ExactSolveError(f"exact QP solve: DAQP exit flag {flag} (expected 1 = optimal)")
    x = np.array(x, dtype=float)
    return ExactSolution(
        x=x,
        y=np.array(info["lam"], dtype=float),
        objective=float(0.5 * x @ (P @ x) + q @ x),
        iterations=int(info["iterations"]),
    )


def solve_confirmed(
    P: NDArray[np.float64],
    q: NDArray[np.float64],
    A: NDArray[np.float64],
    l: NDArray[np.float64],
    u: NDArray[np.float64],
) -> ExactSolution | None:
    """:func:`solve_exact`, None only when HiGHS proves the rows infeasible
    (:mod:`~mjformation.miqp.lp_feasibility`): DAQP's infeasibility is no proof on badly
    scaled rows, so rows HiGHS finds feasible are solved again at
    :data:`LOOSE_PRIMAL_TOL`.

    Raises:
        ExactSolveError: as :func:`solve_exact`, or when DAQP calls rows infeasible that
            HiGHS finds feasible at both tolerances.
    """
    sol = solve_exact(P, q, A, l, u)
    if sol is not None:
        return sol
    if not rows_feasible(A, l, u):
        return None
    sol = solve_exact(P, q, A, l, u, LOOSE_PRIMAL_TOL)
    if sol is None:
        raise ExactSolveError("exact QP solve: DAQP calls rows infeasible that HiGHS solves")
    return sol


def _equalities_consistent(
    A: NDArray[np.float64], l: NDArray[np.float64], u: NDArray[np.float64]
) -> bool:
    """Whether the equality rows ``A_E x = b`` (``l == u``) have a common point: their
    least-squares residual is at most :data:`PRIMAL_TOL` times ``max(1, |b|)``, DAQP's own
    tolerance. DAQP refuses an inconsistent set with exit flag -6 (an overdetermined working
    set) and solves consistent dependent ones itself."""
    rows = np.flatnonzero(l == u)
    E, b = A[rows], l[rows]
    solution, *_ = la.lstsq(E, b)
    scale = max(1.0, float(np.max(np.abs(b), initial=0.0)))
    return bool(np.max(np.abs(E @ solution - b), initial=0.0) <= PRIMAL_TOL * scale)
