"""Projecting the binaries out of a big-M disjunctive MIQP (the paper's MPC structure).

A MIQP whose binaries all belong to :class:`~mjformation.miqp.problem.Disjunction` hints, each
face a one-sided row ``a'x_c + c b <= u`` (or ``>= l``) that one value of ``b`` tightens (the
face holds) and the other relaxes by big-M, and whose remaining binary rows (cardinality
``sum b <= K - 1``, ``sum d >= 1``, bounds) admit every pattern with exactly one face held and
reject the pattern with none, is equivalent to a :class:`~mjformation.miqp.disjunctive.
DisjunctiveQP` over the continuous variables:

    feasible (x_c, b)  <=>  every face row holds at its relaxed bound and, per group, some face
                           row holds at its enforced bound.

(=>: some binary of each group takes its holding value, since the pattern with none is
rejected; every row is at least as loose at the relaxed value. <=: set the held face's binary
to its holding value and the others to the relaxing one: a single-face pattern, admitted.)
Binaries must carry no cost, so the objective is the same. :func:`condense` checks that
structure and returns the disjunctive QP with the map back to MIQP points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from mjformation.miqp.disjunctive import DisjunctiveQP
from mjformation.miqp.problem import MIQP, Disjunction

#: Row tolerance when checking that binary-only rows accept the single-face patterns.
_PATTERN_TOL = 1e-9


@dataclass(frozen=True)
class _CSR:
    """The arrays of a CSR matrix (rows in order, a row's entries by column), without
    scipy.sparse's construction checks, which cost more here than the work itself."""

    indptr: NDArray[np.int64]
    indices: NDArray[np.int64]
    data: NDArray[np.float64]

    @property
    def nnz(self) -> int:
        """Stored entries."""
        return int(self.data.size)

    def rows(self, rows: NDArray[np.int64]) -> _CSR:
        """Rows ``rows`` (sorted, unique), as ``matrix[rows]``."""
        counts = np.diff(self.indptr)
        picked = np.zeros(counts.size, dtype=bool)
        picked[rows] = True
        entries = np.repeat(picked, counts)
        indptr = np.concatenate([[0], np.cumsum(counts[rows])])
        return _CSR(indptr, self.indices[entries], self.data[entries])


class NotCondensable(ValueError):
    """The MIQP lacks the disjunctive structure; the message says which part fails."""


@dataclass(frozen=True)
class Condensation:
    """Disjunctive QP of a MIQP, binaries projected out, and the map back.

    Attributes:
        qp: the disjunctive QP over ``x[cont]``; group ``k`` is disjunction ``k``, its faces in
            the disjunction's order.
        cont: (n_c,) indices of the continuous variables in the MIQP.
        face_binary: (F,) MIQP index of each face's binary (faces in ``qp.F`` row order).
        holds_at: (F,) value (0 or 1) of that binary at which the face holds.
    """

    qp: DisjunctiveQP
    cont: NDArray[np.int64]
    face_binary: NDArray[np.int64]
    holds_at: NDArray[np.float64]

    def full_x(self, n: int, x_c: NDArray[np.float64], faces: NDArray[np.int64]) -> NDArray:
        """(n,) MIQP point from continuous ``x_c`` and one chosen face per disjunction."""
        x = np.zeros(n)
        x[self.cont] = x_c
        x[self.face_binary] = 1.0 - self.holds_at
        table = self.qp.table
        chosen = table[np.arange(table.shape[0]), faces]
        x[self.face_binary[chosen]] = self.holds_at[chosen]
        return x


def condense(prob: MIQP, disjunctions: tuple[Disjunction, ...] | None = None) -> Condensation:
    """Disjunctive QP of ``prob`` under ``disjunctions`` (default: the MIQP's hints).

    Raises:
        NotCondensable: naming the disjunction, row or variable that breaks the structure.
    """
    dis = prob.disjunctions if disjunctions is None else disjunctions
    if not dis:
        raise NotCondensable("MIQP has no disjunctions")
    binary = prob.binary
    sizes = np.array([d.binaries.size for d in dis])
    face_binary = np.concatenate([np.asarray(d.binaries) for d in dis]).astype(np.int64)
    face_rows = np.concatenate([np.asarray(d.rows) for d in dis]).astype(np.int64)
    group = np.repeat(np.arange(sizes.size), sizes)
    owner = np.full(prob.n, -1)
    if np.bincount(face_binary, minlength=prob.n).max() > 1:
        raise NotCondensable("a binary belongs to two disjunctions (or twice to one)")
    owner[face_binary] = group
    if np.any(owner[binary] < 0):
        raise NotCondensable(f"binary {int(binary[owner[binary] < 0][0])} is in no disjunction")
    if np.bincount(face_rows, minlength=prob.m).max() > 1:
        raise NotCondensable("a row is the face of two binaries")
    p_csc = prob.P.tocsc()
    if np.any(np.diff(p_csc.indptr)[binary]) or np.any(prob.q[binary] != 0.0):
        raise NotCondensable("binaries carry cost (P or q entries)")  # a stored entry counts
    is_binary = np.zeros(prob.n, dtype=bool)
    is_binary[binary] = True
    cont = np.flatnonzero(~is_binary)
    if cont.size == 0:
        raise NotCondensable("no continuous variables")
    a_bin, a_cont = _split_columns(prob, is_binary, cont)
    is_face = np.zeros(prob.m, dtype=bool)
    is_face[face_rows] = True
    bin_row_nnz = np.diff(a_bin.indptr)
    holds_at, face_l, face_u, relax_l, relax_u = _face_bounds(
        prob, a_bin, a_cont, face_rows, face_binary
    )
    pattern = np.flatnonzero((bin_row_nnz > 0) & ~is_face)
    relaxed_value = np.zeros(binary.size)  # binary is sorted: searchsorted is its position
    relaxed_value[np.searchsorted(binary, face_binary)] = 1.0 - holds_at
    _check_pattern_rows(prob, a_bin, a_cont, owner[binary], relaxed_value, sizes, pattern)
    plain_rows = np.flatnonzero((bin_row_nnz == 0) & ~is_face)
    qp = DisjunctiveQP.trusted(
        _columns(p_csc, cont).toarray()[cont],
        prob.q[cont],
        a_cont[plain_rows],
        prob.l[plain_rows],
        prob.u[plain_rows],
        a_cont[face_rows],
        face_l,
        face_u,
        group,
        relax_l,
        relax_u,
    )
    return Condensation(qp, cont, face_binary, holds_at)


def _face_bounds(
    prob: MIQP,
    a_bin: _CSR,
    a_cont: NDArray[np.float64],
    face_rows: NDArray[np.int64],
    face_binary: NDArray[np.int64],
) -> tuple[NDArray[np.float64], ...]:
    """Per face: the binary's holding value, the enforced and the relaxed bounds of its row
    on the continuous variables.

    Raises:
        NotCondensable: when a face row holds another binary, no continuous variable, or
            two bounds.
    """
    binary = prob.binary
    bin_row_nnz = np.diff(a_bin.indptr)
    bad = bin_row_nnz[face_rows] != 1
    first = a_bin.indptr[face_rows]
    col = binary[a_bin.indices[np.minimum(first, max(a_bin.nnz - 1, 0))]] if a_bin.nnz else first
    bad |= col != face_binary
    if np.any(bad):
        f = int(np.argmax(bad))
        raise NotCondensable(
            f"face row {face_rows[f]} must hold exactly its binary {face_binary[f]}"
        )
    if not np.all(np.any(a_cont[face_rows] != 0.0, axis=1)):
        raise NotCondensable("a face row holds no continuous variable")
    coef = a_bin.data[first]
    lo, hi = prob.l[face_rows], prob.u[face_rows]
    upper = np.isinf(lo) & np.isfinite(hi)
    lower = np.isfinite(lo) & np.isinf(hi)
    if not np.all(upper | lower):
        f = int(np.argmin(upper | lower))
        raise NotCondensable(f"face row {face_rows[f]} is not one-sided")
    # a'x <= u - c b is tightest at b = 1 when c > 0; a'x >= l - c b is tightest at b = 0.
    holds_at = np.where(upper, coef > 0.0, coef < 0.0).astype(float)
    shift_held, shift_relaxed = coef * holds_at, coef * (1.0 - holds_at)
    face_l = np.where(lower, lo - shift_held, -np.inf)
    face_u = np.where(upper, hi - shift_held, np.inf)
    relax_l = np.where(lower, lo - shift_relaxed, -np.inf)
    relax_u = np.where(upper, hi - shift_relaxed, np.inf)
    return holds_at, face_l, face_u, relax_l, relax_u


def _split_columns(
    prob: MIQP, is_binary: NDArray[np.bool_], cont: NDArray[np.int64]
) -> tuple[_CSR, NDArray[np.float64]]:
    """``A``'s binary columns (CSR, a column per binary in index order, no stored zeros) and
    its continuous columns (dense), read off ``A``'s CSR arrays in one pass.

    Sparse column slicing and format conversions cost more than the rest of a one-node solve
    of the paper's MIQPs. Duplicate entries are summed first (``sum_duplicates``); when ``A``
    has three or more duplicates of one entry their sum may round differently from a
    column-wise sum, the only case where the result is not bit-identical to slicing.
    """
    a = prob.A.tocsr()
    if not a.has_canonical_format:
        a.sum_duplicates()
    m, cols, data = prob.m, a.indices, a.data
    row = np.repeat(np.arange(m), np.diff(a.indptr))
    position = np.cumsum(is_binary) - 1  # column -> position among binaries (or continuous)
    position[~is_binary] = np.arange(cont.size)
    on_binary = is_binary[cols]
    keep = on_binary & (data != 0.0)  # rows sorted by column: positions sorted, no duplicates
    indptr = np.concatenate([[0], np.cumsum(np.bincount(row[keep], minlength=m))])
    a_bin = _CSR(indptr, position[cols[keep]], data[keep])
    a_cont = np.zeros((m, cont.size))
    a_cont[row[~on_binary], position[cols[~on_binary]]] = data[~on_binary]
    return a_bin, a_cont


def _columns(mat: sp.csc_matrix, idx: NDArray[np.int64]) -> sp.csc_matrix:
    """Columns ``idx`` of ``mat``; a slice when they are contiguous (much cheaper)."""
    if idx.size and idx[-1] - idx[0] == idx.size - 1:
        return mat[:, int(idx[0]) : int(idx[-1]) + 1]
    return mat[:, idx]


def _check_pattern_rows(
    prob: MIQP,
    a_bin: _CSR,
    a_cont: NDArray[np.float64],
    owner: NDArray[np.int64],
    relaxed_value: NDArray[np.float64],
    sizes: NDArray[np.int64],
    rows: NDArray[np.int64],
) -> None:
    """Binary-only rows must accept every single-face pattern (that face's binary at its
    holding value, the rest of its disjunction relaxing), and each disjunction needs one that
    rejects the pattern with every face relaxed.

    ``owner``, ``relaxed_value``: disjunction and relaxing value of each binary column.
    """
    if rows.size == 0:
        raise NotCondensable("no row forbidding all faces relaxed (add sum b <= K - 1 rows)")
    mixed = np.any(a_cont[rows] != 0.0, axis=1)
    if np.any(mixed):
        r = int(rows[np.argmax(mixed)])
        raise NotCondensable(f"row {r} mixes continuous variables and non-face binaries")
    sub = a_bin.rows(rows)
    starts = sub.indptr[:-1]
    groups = owner[sub.indices]
    g_min = np.minimum.reduceat(groups, starts)
    g_max = np.maximum.reduceat(groups, starts)
    if np.any(g_min != g_max):
        r = int(rows[np.argmax(g_min != g_max)])
        raise NotCondensable(f"row {r} couples binaries of several disjunctions")
    relaxed = np.add.reduceat(sub.data * relaxed_value[sub.indices], starts)
    # Holding one face moves the row by +-c (its binary flips); absent faces move it by 0.
    step = sub.data * (1.0 - 2.0 * relaxed_value[sub.indices])
    partial = np.diff(sub.indptr) < sizes[g_min]
    c_max = np.maximum(np.maximum.reduceat(step, starts), np.where(partial, 0.0, -np.inf))
    c_min = np.minimum(np.minimum.reduceat(step, starts), np.where(partial, 0.0, np.inf))
    lo, hi = prob.l[rows], prob.u[rows]
    bad = (relaxed + c_min < lo - _PATTERN_TOL) | (relaxed + c_max > hi + _PATTERN_TOL)
    if np.any(bad):
        r = int(rows[np.argmax(bad)])
        raise NotCondensable(f"row {r} forbids enforcing a single face of its disjunction")
    rejects = (relaxed < lo - _PATTERN_TOL) | (relaxed > hi + _PATTERN_TOL)
    guarded = np.zeros(sizes.size, dtype=bool)
    guarded[g_min[rejects]] = True
    if not np.all(guarded):
        raise NotCondensable(
            f"disjunction {int(np.argmin(guarded))} has no row forbidding all faces relaxed "
            "(add the cardinality row sum b <= K - 1)"
        )
