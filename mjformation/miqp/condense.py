"""Projecting the binaries out of a big-M disjunctive MIQP (the paper's MPC structure).

A MIQP whose binaries all belong to :class:`~mjformation.miqp.problem.Disjunction` hints, each
face a one-sided row ``a'x_c + M b >= l`` (or ``<= u``) that big-M relaxes when ``b = 1``, and
whose remaining binary rows (cardinality ``sum b <= K - 1``, bounds) admit exactly the
patterns with at least one face enforced, is equivalent to a continuous QP over the
disjunction "for every group, at least one face holds":

    feasible (x_c, b)  <=>  every relaxed row holds (b = 1) and, per group, some face row holds.

:func:`condense` checks that structure and returns the continuous QP data. With one face
chosen per disjunction, enforcing the chosen rows and the relaxed rows of all others is the
exact projection of ``b in {0, 1}`` (``b = 0`` implies the relaxed row). A face-complete point
maps back to binaries by "chosen face 0, others 1".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from mjformation.miqp.problem import MIQP

#: Row tolerance when checking that binary-only rows accept the single-face patterns.
_PATTERN_TOL = 1e-9


class NotCondensable(ValueError):
    """The MIQP lacks the disjunctive structure; the message says which part fails."""


@dataclass(frozen=True)
class Condensation:
    """Continuous QP of a disjunctive MIQP, binaries projected out.

    Attributes:
        cont: (n_c,) indices of the continuous variables in the MIQP.
        P, q: condensed cost over ``x[cont]`` (dense: condensed QPs are small).
        A: (m_c, n_c) dense rows: first the rows without binaries, then one row per face.
        l_base, u_base: (m_c,) bounds with every face relaxed (``b = 1``).
        face_row: (F,) row of each face in ``A``.
        face_l, face_u: (F,) bounds of each face when enforced (``b = 0``).
        table: (D, K) face ids of each disjunction, -1 padded.
        face_binary: (F,) MIQP index of each face's binary.
    """

    cont: NDArray[np.int64]
    P: NDArray[np.float64]
    q: NDArray[np.float64]
    A: NDArray[np.float64]
    l_base: NDArray[np.float64]
    u_base: NDArray[np.float64]
    face_row: NDArray[np.int64]
    face_l: NDArray[np.float64]
    face_u: NDArray[np.float64]
    table: NDArray[np.int64]
    face_binary: NDArray[np.int64]

    def full_x(self, prob: MIQP, x_c: NDArray[np.float64], faces: NDArray[np.int64]) -> NDArray:
        """MIQP point from continuous ``x_c`` and one chosen face per disjunction."""
        x = np.zeros(prob.n)
        x[self.cont] = x_c
        x[self.face_binary] = 1.0
        chosen = self.table[np.arange(self.table.shape[0]), faces]
        x[self.face_binary[chosen]] = 0.0
        return x


def condense(prob: MIQP) -> Condensation:
    """Condensed continuous QP of ``prob``.

    Raises:
        NotCondensable: naming the disjunction, row or variable that breaks the structure.
    """
    if not prob.disjunctions:
        raise NotCondensable("MIQP has no disjunctions")
    binary = prob.binary
    sizes = np.array([d.binaries.size for d in prob.disjunctions])
    face_binary = np.concatenate([np.asarray(d.binaries) for d in prob.disjunctions])
    face_rows = np.concatenate([np.asarray(d.rows) for d in prob.disjunctions])
    group = np.repeat(np.arange(sizes.size), sizes)
    table = np.full((sizes.size, int(sizes.max())), -1, dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    table[group, np.arange(face_binary.size) - starts[group]] = np.arange(face_binary.size)
    owner = np.full(prob.n, -1)
    if np.bincount(face_binary, minlength=prob.n).max() > 1:
        raise NotCondensable("a binary belongs to two disjunctions (or twice to one)")
    owner[face_binary] = group
    if np.any(owner[binary] < 0):
        raise NotCondensable(f"binary {int(binary[owner[binary] < 0][0])} is in no disjunction")
    if np.bincount(face_rows, minlength=prob.m).max() > 1:
        raise NotCondensable("a row is the face of two binaries")
    p_csc = prob.P.tocsc()
    if p_csc[:, binary].nnz or np.any(prob.q[binary] != 0.0):
        raise NotCondensable("binaries carry cost (P or q entries)")
    is_cont = np.ones(prob.n, dtype=bool)
    is_cont[binary] = False
    cont = np.flatnonzero(is_cont)
    if cont.size == 0:
        raise NotCondensable("no continuous variables")
    a_csc = prob.A.tocsc()
    a_bin = a_csc[:, binary].tocsr()
    a_bin.sum_duplicates()
    a_cont = a_csc[:, cont].toarray()
    is_face = np.zeros(prob.m, dtype=bool)
    is_face[face_rows] = True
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
    big_m = a_bin.data[first]
    face_l, face_u = prob.l[face_rows], prob.u[face_rows]
    geq = np.isinf(face_u) & (big_m > 0.0)
    leq = np.isinf(face_l) & (big_m < 0.0)
    if not np.all(geq | leq):
        f = int(np.argmin(geq | leq))
        raise NotCondensable(f"face row {face_rows[f]} is not one-sided and relaxed by its big-M")
    relax_l = np.where(geq, face_l - big_m, face_l)
    relax_u = np.where(leq, face_u - big_m, face_u)
    _check_pattern_rows(
        prob, a_bin, a_cont, owner[binary], sizes, np.flatnonzero((bin_row_nnz > 0) & ~is_face)
    )
    plain_rows = np.flatnonzero((bin_row_nnz == 0) & ~is_face)
    return Condensation(
        cont=cont,
        P=p_csc[:, cont].toarray()[cont],
        q=prob.q[cont].copy(),
        A=a_cont[np.concatenate([plain_rows, face_rows])],
        l_base=np.concatenate([prob.l[plain_rows], relax_l]),
        u_base=np.concatenate([prob.u[plain_rows], relax_u]),
        face_row=plain_rows.size + np.arange(face_binary.size),
        face_l=face_l,
        face_u=face_u,
        table=table,
        face_binary=face_binary.astype(np.int64),
    )


def _check_pattern_rows(
    prob: MIQP,
    a_bin: sp.csr_matrix,
    a_cont: NDArray[np.float64],
    owner: NDArray[np.int64],
    sizes: NDArray[np.int64],
    rows: NDArray[np.int64],
) -> None:
    """Binary-only rows must accept every single-face pattern (that face's binary 0, the
    rest of its disjunction 1), and each disjunction needs one that rejects "all 1".

    ``owner``: disjunction of each binary column of ``a_bin``.
    """
    if rows.size == 0:
        raise NotCondensable("no row forbidding all faces relaxed (add sum b <= K - 1 rows)")
    mixed = np.any(a_cont[rows] != 0.0, axis=1)
    if np.any(mixed):
        r = int(rows[np.argmax(mixed)])
        raise NotCondensable(f"row {r} mixes continuous variables and non-face binaries")
    sub = a_bin[rows]
    starts = sub.indptr[:-1]
    groups = owner[sub.indices]
    g_min = np.minimum.reduceat(groups, starts)
    g_max = np.maximum.reduceat(groups, starts)
    if np.any(g_min != g_max):
        r = int(rows[np.argmax(g_min != g_max)])
        raise NotCondensable(f"row {r} couples binaries of several disjunctions")
    ones = np.add.reduceat(sub.data, starts)  # row value with every face relaxed
    partial = np.diff(sub.indptr) < sizes[g_min]  # faces absent from the row: coefficient 0
    c_max = np.maximum(np.maximum.reduceat(sub.data, starts), np.where(partial, 0.0, -np.inf))
    c_min = np.minimum(np.minimum.reduceat(sub.data, starts), np.where(partial, 0.0, np.inf))
    lo, hi = prob.l[rows], prob.u[rows]
    bad = (ones - c_max < lo - _PATTERN_TOL) | (ones - c_min > hi + _PATTERN_TOL)
    if np.any(bad):
        r = int(rows[np.argmax(bad)])
        raise NotCondensable(f"row {r} forbids enforcing a single face of its disjunction")
    rejects = (ones < lo - _PATTERN_TOL) | (ones > hi + _PATTERN_TOL)
    guarded = np.zeros(sizes.size, dtype=bool)
    guarded[g_min[rejects]] = True
    if not np.all(guarded):
        raise NotCondensable(
            f"disjunction {int(np.argmin(guarded))} has no row forbidding all faces relaxed "
            "(add the cardinality row sum b <= K - 1)"
        )
