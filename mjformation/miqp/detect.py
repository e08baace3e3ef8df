"""Finding the disjunctions of a plain big-M MIQP, without hints.

A binary is a face indicator when exactly one row of ``A`` holds it together with continuous
variables (its big-M row, one-sided); indicators tied together by rows on binaries only (the
covering row ``sum a <= K - 1`` or ``sum d >= 1``, SOS-like rows such as ``sum d = 1``) form
one group. :func:`detect_disjunctions` proposes one :class:`~mjformation.miqp.problem.
Disjunction` per group; :func:`~mjformation.miqp.condense.condense` then checks that the
proposal is exact (every single-face pattern admitted, the all-relaxed pattern rejected) and
refuses it otherwise, so a wrong guess costs a fallback to binary branching, never a wrong
answer.
"""

from __future__ import annotations

import numpy as np

from mjformation.miqp.kernels import GROUPS_FOUND, disjunction_groups
from mjformation.miqp.problem import MIQP, Disjunction


def detect_disjunctions(prob: MIQP) -> tuple[Disjunction, ...]:
    """Disjunction hints read off ``prob``'s sparsity; () when the structure is absent.

    One compiled pass over ``A``'s CSC arrays (:func:`~mjformation.miqp.kernels.
    disjunction_groups`): no conversion, slicing or graph construction, which cost more than
    the rest of a one-node solve on the paper's MIQPs.
    """
    binary = prob.binary
    if binary.size < 2:
        return ()
    a = prob.A
    position = np.full(prob.n, -1, dtype=np.int64)  # position in ``binary``, -1: continuous
    position[binary] = np.arange(binary.size)
    one_sided = np.isfinite(prob.l) != np.isfinite(prob.u)
    outcome, label, row_of = disjunction_groups(
        a.indptr.astype(np.int64),
        a.indices.astype(np.int64),
        a.data,
        position,
        one_sided,
        prob.m,
    )
    if outcome != GROUPS_FOUND:
        return ()
    sizes = np.bincount(label)
    order = np.argsort(label, kind="stable")  # members of each group in increasing order
    return tuple(Disjunction(binary[m], row_of[m]) for m in np.split(order, np.cumsum(sizes)[:-1]))
