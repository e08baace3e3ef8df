"""A second opinion on infeasibility by HiGHS: the LP ``find x  s.t.  l <= A x <= u``, and the
same with binaries (a MILP).

DAQP's exit flag -1 ("infeasible") leaves no certificate, and on badly scaled rows it is not a
proof. On 31 fuzzed big-M MIQPs (facility rows ``x_c <= M b``, ``M`` up to 8e7) DAQP at our
primal tolerance called 176 nodes infeasible, at vertices where 20 or more rows meet in 12-19
dimensions; HiGHS (dual simplex, scaled, degeneracy handled) found a point in 172 of them,
violating no row by more than 2e-8 (most by under 1e-12). Closing those nodes returned
suboptimal points as optimal and feasible MIQPs as infeasible; MIQPs with ``P`` a millionth of
``q``'s scale did the same. So a node of a user's MIQP is closed infeasible only when HiGHS
agrees.

HiGHS (through SciPy, already a dependency) calls a problem feasible within its primal
tolerance (1e-7 on its scaled rows): a row set infeasible by less is kept open, which costs
nodes, never a wrong answer.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import Bounds, LinearConstraint, linprog, milp

from mjformation.miqp.problem import MIQP

#: SciPy's status for a solved LP or MILP, and for a proven infeasible one.
SOLVED, INFEASIBLE = 0, 2


def rows_feasible(
    A: NDArray[np.float64], l: NDArray[np.float64], u: NDArray[np.float64], big: float = 1e30
) -> bool:
    """Whether some ``x`` satisfies ``l <= A x <= u`` (bounds beyond ``+-big`` are absent):
    False only when HiGHS proves the rows infeasible; True when it finds a point or stops
    without a proof either way (the conservative answer for closing a node)."""
    A_ub, b_ub = upper_rows(A, l, u, big)
    result = linprog(
        np.zeros(A.shape[1]), A_ub=A_ub, b_ub=b_ub, bounds=(None, None), method="highs"
    )
    return bool(result.status != INFEASIBLE)


def upper_rows(
    A: NDArray[np.float64], l: NDArray[np.float64], u: NDArray[np.float64], big: float = 1e30
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``l <= A x <= u`` as ``A_ub x <= b_ub`` (linprog's form): the rows with a finite upper
    bound, then the negated rows with a finite lower one (bounds beyond ``+-big`` absent)."""
    upper = u < big
    lower = l > -big
    return np.vstack([A[upper], -A[lower]]), np.concatenate([u[upper], -l[lower]])


def binary_point(prob: MIQP, time_limit: float | None = None) -> bool | None:
    """Whether ``prob``'s rows hold at some point whose binaries are 0 or 1 (HiGHS's MILP
    feasibility solve, within ``time_limit`` s if given): True when it finds one, False
    when it proves there is none, None when it stops without either."""
    integrality = np.zeros(prob.n)
    integrality[prob.binary] = 1
    lower = np.full(prob.n, -np.inf)
    upper = np.full(prob.n, np.inf)
    lower[prob.binary] = 0.0
    upper[prob.binary] = 1.0
    rows = LinearConstraint(prob.A, prob.l, prob.u)
    found = milp(
        np.zeros(prob.n),
        integrality=integrality,
        bounds=Bounds(lower, upper),
        constraints=rows,
        options={} if time_limit is None else {"time_limit": time_limit},
    )
    if found.status == SOLVED:
        return True
    if found.status == INFEASIBLE:
        return False
    return None
