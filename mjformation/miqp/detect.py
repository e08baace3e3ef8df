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
    """Disjunction hints read off ``prob``'s sparsity; () when the structure is absent.

    Works on the CSR arrays of ``A`` (no sparse slicing or products: they cost more than the
    rest of a one-node solve on the paper's MIQPs); binaries tied by a binary-only row are
    joined by a chain of edges through that row's binaries, which has the components of the
    row's clique.
    """
    binary = prob.binary
    if binary.size < 2:
        return ()
    a = prob.A.tocsr()
    a.eliminate_zeros()
    position = np.full(prob.n, -1, dtype=np.int64)  # position in ``binary``, -1: continuous
    position[binary] = np.arange(binary.size)
    row = np.repeat(np.arange(prob.m), np.diff(a.indptr))
    entry_pos = position[a.indices]
    on_binary = entry_pos >= 0
    n_bin_row = np.bincount(row[on_binary], minlength=prob.m)
    n_cont_row = np.diff(a.indptr) - n_bin_row
    one_sided = np.isfinite(prob.l) != np.isfinite(prob.u)
    face = (n_bin_row == 1) & (n_cont_row > 0) & one_sided
    if np.any((n_bin_row > 1) & (n_cont_row > 0)):
        return ()  # a row couples continuous variables with several binaries
    face_entry = on_binary & face[row]
    face_rows, face_bin = row[face_entry], entry_pos[face_entry]  # rows in order, one each
    if face_bin.size != binary.size or np.bincount(face_bin, minlength=binary.size).max() > 1:
        return ()  # some binary has no big-M row, or two
    pattern = on_binary & ((n_bin_row > 1) & (n_cont_row == 0))[row]
    members, member_row = entry_pos[pattern], row[pattern]  # a row's binaries consecutive
    chained = member_row[1:] == member_row[:-1]
    edges = sp.csr_matrix(
        (np.ones(int(chained.sum())), (members[:-1][chained], members[1:][chained])),
        shape=(binary.size, binary.size),
    )
    n_groups, label = connected_components(edges, directed=False)
    row_of = np.empty(binary.size, dtype=np.int64)
    row_of[face_bin] = face_rows
    sizes = np.bincount(label, minlength=n_groups)
    if sizes.min() < 2:
        return ()  # a lone indicator: no covering row ties it to others
    order = np.argsort(label, kind="stable")  # members of each group in increasing order
    return tuple(Disjunction(binary[m], row_of[m]) for m in np.split(order, np.cumsum(sizes)[:-1]))
