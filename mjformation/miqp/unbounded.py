"""Whether a MIQP whose relaxation a node solver calls unbounded is unbounded, by HiGHS.

An unbounded relaxation is no proof that the MIQP is: OSQP's dual-infeasibility certificate
says the node QP is unbounded *or infeasible*, and the rows may admit no binary point at all.
On 150 fuzzed MIQPs with a cost-free free variable and a row ``2 sum b = 1`` (no binary point)
the search answered UNBOUNDED on 20, at the root. The MIQP is unbounded exactly when

* a recession direction ``d`` of its rows lowers the cost without limit: ``P d = 0``,
  ``q'd < 0``, ``A_i d <= 0`` where only ``u_i`` is finite, ``>= 0`` where only ``l_i`` is,
  ``= 0`` where both are, and ``d_j = 0`` on binaries (they are boxed); and
* some point with binary values satisfies the rows (then ``x + t d`` does for every ``t >= 0``,
  at cost ``f(x) + t q'd``).

The first is an LP over ``d = N z`` with ``N`` a basis of ``P``'s numerical null space
(eigenvalues up to 1e-12 of the largest, :func:`~mjformation.miqp.factor_memo.cost_inverse`),
``|z| <= 1``; the second a feasibility MILP. Both are solved by HiGHS through SciPy.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.optimize import linprog

from mjformation.miqp.factor_memo import cost_inverse
from mjformation.miqp.lp_feasibility import SOLVED, binary_point, upper_rows
from mjformation.miqp.problem import MIQP
from mjformation.miqp.result import Status

#: Least decrease ``-q'd`` (relative to ``max(1, |q|_inf)``, with ``|z|_inf <= 1``) that counts
#: as a descent direction: far above the LP's tolerances, far below any real descent.
DESCENT_TOL = 1e-7


def unbounded_status(prob: MIQP, time_limit: float | None = None) -> Status | None:
    """UNBOUNDED or INFEASIBLE when HiGHS proves it (see the module docstring), None when
    neither is proven (the relaxation is bounded after all, or HiGHS stops short, e.g. at
    ``time_limit`` s, which bounds each of its two solves)."""
    if descent_ray(prob, time_limit) is not True:
        return None
    found = binary_point(prob, time_limit)
    if found is None:
        return None
    return Status.UNBOUNDED if found else Status.INFEASIBLE


def _null_basis(prob: MIQP) -> NDArray[np.float64]:
    """(n, k) basis of ``P``'s numerical null space: the variables outside its support and
    the null space of its support block."""
    inverse = cost_inverse(prob.P.toarray())
    outside = np.setdiff1d(np.arange(prob.n), inverse.support)
    basis = np.zeros((prob.n, outside.size + inverse.null_basis.shape[1]))
    basis[outside, np.arange(outside.size)] = 1.0
    basis[inverse.support, outside.size :] = inverse.null_basis
    return basis


def descent_ray(prob: MIQP, time_limit: float | None = None) -> bool | None:
    """Whether a recession direction of the rows in ``P``'s null space lowers the cost: True
    or False as HiGHS proves it, None when it stops without an answer. Without one, every
    node QP of the MIQP (the same rows, binaries fixed) is bounded below."""
    basis = _null_basis(prob)
    if basis.shape[1] == 0:
        return False
    binary_rows = basis[prob.binary]
    recession, _ = upper_rows(np.asarray(sp.csr_matrix(prob.A) @ basis), prob.l, prob.u)
    a_ub = np.vstack([recession, binary_rows, -binary_rows])
    b_ub = np.zeros(a_ub.shape[0])
    cost = prob.q @ basis
    options = {} if time_limit is None else {"time_limit": time_limit}
    result = linprog(
        cost, A_ub=a_ub, b_ub=b_ub, bounds=(-1.0, 1.0), method="highs", options=options
    )
    if result.status != SOLVED:
        return None
    scale = max(1.0, float(np.max(np.abs(prob.q), initial=0.0)))
    return bool(result.fun < -DESCENT_TOL * scale)
