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
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from mjformation.miqp.problem import MIQP, Disjunction


def detect_disjunctions(prob: MIQP) -> tuple[Disjunction, ...]:
    """Disjunction hints read off ``prob``'s sparsity; () when the structure is absent."""
    binary = prob.binary
    if binary.size < 2:
        return ()
    a = prob.A.tocsr()
    a.eliminate_zeros()
    a_bin = a[:, binary].tocsr()
    n_bin_row = np.diff(a_bin.indptr)
    n_cont_row = np.diff(a.indptr) - n_bin_row
    one_sided = np.isfinite(prob.l) != np.isfinite(prob.u)
    face = (n_bin_row == 1) & (n_cont_row > 0) & one_sided
    if np.any((n_bin_row > 1) & (n_cont_row > 0)):
        return ()  # a row couples continuous variables with several binaries
    face_rows = np.flatnonzero(face)
    face_bin = a_bin.indices[a_bin.indptr[face_rows]]  # position in ``binary``
    if face_bin.size != binary.size or np.bincount(face_bin, minlength=binary.size).max() > 1:
        return ()  # some binary has no big-M row, or two
    pattern = a_bin[np.flatnonzero((n_bin_row > 1) & (n_cont_row == 0))]
    pattern.data[:] = 1.0
    adjacency = (pattern.T @ pattern).tocsr()
    n_groups, label = connected_components(adjacency + sp.eye(binary.size), directed=False)
    row_of = np.empty(binary.size, dtype=np.int64)
    row_of[face_bin] = face_rows
    groups = []
    for g in range(n_groups):
        members = np.flatnonzero(label == g)
        if members.size < 2:
            return ()  # a lone indicator: no covering row ties it to others
        groups.append(Disjunction(binary[members], row_of[members]))
    return tuple(groups)
