"""Big-M coefficients tightened to the variables' bounds: an exact reformulation of a MIQP.

A one-sided row with one binary ``b`` and continuous terms, in ``<=`` form

    a'x + c b <= u,   c < 0          (e.g. the facility row ``x_c - M b <= 0``),

holds at ``b = 1`` for every ``x`` when ``u - c`` exceeds the largest value ``a'x`` takes over
the variables' bounds (``maxact``; the bounds are the MIQP's own single-variable rows, so every
feasible point satisfies them). If moreover ``maxact > u`` (the row binds at ``b = 0``), the
coefficient ``c' = u - maxact`` (``c < c' < 0``) gives the same row at ``b = 0`` and a row
implied by the bounds at ``b = 1``: the binary-feasible points, hence the optimum, are those of
the MIQP as given, while the relaxation (``0 <= b <= 1``) is tighter. A ``>=`` row is the
``<=`` row of its negation (``c > 0``, the facility row ``x_c + M b >= 0``). Rows with both
bounds finite, more than one binary or an unbounded continuous term are left as they are.

On facility MIQPs (``|x_c| <= 10``, M = 1e4, 120 variables, 26 binaries) a search over the
rows as given explored thousands of nodes (over 120 s), the M of the relaxation letting every
binary sit near 0; tightened to M = 10 the rows are no longer big-M and the compiled search
applies.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from mjformation.miqp.problem import MIQP


def tighten_big_m(prob: MIQP) -> MIQP:
    """``prob`` with its single-binary one-sided rows tightened (see the module docstring);
    ``prob`` itself when no coefficient changes."""
    lower, upper = variable_bounds(prob)
    A = sp.csr_matrix(prob.A)
    is_binary = np.zeros(prob.n, dtype=bool)
    is_binary[prob.binary] = True
    data = A.data.copy()
    changed = False
    for i in range(prob.m):
        lo, hi = prob.l[i], prob.u[i]
        if np.isfinite(lo) == np.isfinite(hi):
            continue  # two-sided or free
        span = slice(A.indptr[i], A.indptr[i + 1])
        cols, vals = A.indices[span], data[span]
        binaries = np.flatnonzero(is_binary[cols])
        if binaries.size != 1 or vals.size < 2:
            continue
        k = span.start + int(binaries[0])
        rest = np.ones(vals.size, dtype=bool)
        rest[binaries[0]] = False
        sign = 1.0 if np.isfinite(hi) else -1.0  # the row as a'x + c b <= rhs
        a, rhs, c = sign * vals[rest], sign * (hi if sign > 0 else lo), sign * data[k]
        xl, xu = lower[cols[rest]], upper[cols[rest]]
        maxact = float(np.sum(np.where(a > 0.0, a * xu, a * xl)))
        if c < 0.0 and np.isfinite(maxact) and rhs < maxact < rhs - c:
            data[k] = sign * (rhs - maxact)
            changed = True
    if not changed:
        return prob
    tightened = sp.csr_matrix((data, A.indices, A.indptr), shape=A.shape)
    return MIQP(prob.P, prob.q, tightened, prob.l, prob.u, prob.binary, prob.disjunctions)


def variable_bounds(prob: MIQP) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(n,) lower and upper bounds of each variable from the MIQP's single-variable rows
    (``l_i <= a x_j <= u_i``) and ``[0, 1]`` on the binaries; infinite where none."""
    lower = np.full(prob.n, -np.inf)
    upper = np.full(prob.n, np.inf)
    lower[prob.binary] = 0.0
    upper[prob.binary] = 1.0
    A = sp.csr_matrix(prob.A)
    single = np.flatnonzero(np.diff(A.indptr) == 1)
    for i in single:
        j, a = A.indices[A.indptr[i]], A.data[A.indptr[i]]
        if a == 0.0:
            continue
        lo, hi = sorted((prob.l[i] / a, prob.u[i] / a))
        lower[j] = max(lower[j], lo)
        upper[j] = min(upper[j], hi)
    return lower, upper
