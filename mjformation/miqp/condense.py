"""Projecting the binaries out of a big-M disjunctive MIQP (the paper's MPC structure).

A MIQP whose binaries all belong to :class:`~mjformation.miqp.problem.Disjunction` hints, each
face a one-sided row ``a'x_c + M b >= l`` (or ``<= u``) that big-M relaxes when ``b = 1``, and
whose remaining binary rows (cardinality ``sum b <= K - 1``, bounds) admit exactly the
patterns with at least one face enforced, is equivalent to a continuous QP over the
disjunction "for every group, at least one face holds":

    feasible (x_c, b)  <=>  every relaxed row holds (b = 1) and, per group, some face row holds.

:func:`condense` checks that structure and returns the continuous QP data; a node of the
face search enforces the chosen faces' rows and the relaxed rows of all others (the exact
projection of ``b in {0, 1}``, since ``b = 0`` implies the relaxed row). A face-complete point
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
        P, q: condensed cost over ``x[cont]``.
        A: (m_c, n_c) rows: first the rows without binaries, then one row per face.
        l_base, u_base: (m_c,) bounds with every face relaxed (``b = 1``).
        face_row: (F,) row of each face in ``A``.
        face_l, face_u: (F,) bounds of each face when enforced (``b = 0``).
        table: (D, K) face ids of each disjunction, -1 padded.
        face_binary: (F,) MIQP index of each face's binary.
    """

    cont: NDArray[np.int64]
    P: sp.csc_matrix
    q: NDArray[np.float64]
    A: sp.csc_matrix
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
    owner = np.full(prob.n, -1)
    face_of_binary = np.full(prob.n, -1)
    face_binary: list[int] = []
    face_rows_miqp: list[int] = []
    table = np.full((len(prob.disjunctions), max(d.binaries.size for d in prob.disjunctions)), -1)
    for k, dis in enumerate(prob.disjunctions):
        for p, (b, r) in enumerate(zip(dis.binaries, dis.rows, strict=True)):
            if owner[b] >= 0:
                raise NotCondensable(f"binary {b} belongs to two disjunctions ({owner[b]}, {k})")
            owner[b] = k
            face_of_binary[b] = len(face_binary)
            table[k, p] = len(face_binary)
            face_binary.append(int(b))
            face_rows_miqp.append(int(r))
    if np.any(owner[binary] < 0):
        raise NotCondensable(f"binary {int(binary[owner[binary] < 0][0])} is in no disjunction")
    if len(set(face_rows_miqp)) != len(face_rows_miqp):
        raise NotCondensable("a row is the face of two binaries")
    p_csc = prob.P.tocsc()
    if p_csc[:, binary].nnz or np.any(prob.q[binary] != 0.0):
        raise NotCondensable("binaries carry cost (P or q entries)")
    cont = np.setdiff1d(np.arange(prob.n), binary)
    if cont.size == 0:
        raise NotCondensable("no continuous variables")
    a_csr = prob.A.tocsr()
    a_bin = a_csr[:, binary].tocsr()
    a_cont = a_csr[:, cont].tocsr()
    is_face = np.zeros(prob.m, dtype=bool)
    is_face[face_rows_miqp] = True
    bin_row_nnz = np.diff(a_bin.indptr)
    plain_rows = np.flatnonzero((bin_row_nnz == 0) & ~is_face)
    face_l = np.empty(len(face_binary))
    face_u = np.empty(len(face_binary))
    relax_l = np.empty(len(face_binary))
    relax_u = np.empty(len(face_binary))
    for f, (b, r) in enumerate(zip(face_binary, face_rows_miqp, strict=True)):
        cols = binary[a_bin.indices[a_bin.indptr[r] : a_bin.indptr[r + 1]]]
        if cols.size != 1 or cols[0] != b:
            raise NotCondensable(f"face row {r} must hold exactly its own binary {b}")
        big_m = float(a_csr[r, b])
        lo, hi = prob.l[r], prob.u[r]
        face_l[f], face_u[f] = lo, hi
        if np.isinf(hi) and big_m > 0.0:
            relax_l[f], relax_u[f] = lo - big_m, hi
        elif np.isinf(lo) and big_m < 0.0:
            relax_l[f], relax_u[f] = lo, hi - big_m
        else:
            raise NotCondensable(f"face row {r} is not a one-sided row relaxed by its big-M")
    guarded: set[int] = set()
    for r in np.flatnonzero((bin_row_nnz > 0) & ~is_face):
        k, rejects_none = _check_pattern_row(prob, a_csr, a_cont, owner, table, face_binary, int(r))
        if rejects_none:
            guarded.add(k)
    unguarded = sorted(set(range(len(prob.disjunctions))) - guarded)
    if unguarded:
        raise NotCondensable(
            f"disjunction {unguarded[0]} has no row forbidding all faces relaxed "
            "(add the cardinality row sum b <= K - 1)"
        )
    n_plain = plain_rows.size
    A = sp.vstack([a_cont[plain_rows], a_cont[face_rows_miqp]], format="csc")
    return Condensation(
        cont=cont,
        P=p_csc[cont][:, cont].tocsc(),
        q=prob.q[cont].copy(),
        A=A,
        l_base=np.concatenate([prob.l[plain_rows], relax_l]),
        u_base=np.concatenate([prob.u[plain_rows], relax_u]),
        face_row=n_plain + np.arange(len(face_binary)),
        face_l=face_l,
        face_u=face_u,
        table=table,
        face_binary=np.asarray(face_binary, dtype=np.int64),
    )


def _check_pattern_row(
    prob: MIQP,
    a_csr: sp.csr_matrix,
    a_cont: sp.csr_matrix,
    owner: NDArray[np.int64],
    table: NDArray[np.int64],
    face_binary: list[int],
    r: int,
) -> tuple[int, bool]:
    """Check a binary-only row: it must accept every single-face pattern.

    Returns:
        (disjunction of the row, whether the row rejects the all-relaxed pattern).
    """
    if a_cont[r].nnz:
        raise NotCondensable(f"row {r} mixes continuous variables and non-face binaries")
    row = a_csr[r].toarray().ravel()
    groups = np.unique(owner[np.flatnonzero(row)])
    if groups.size != 1:
        raise NotCondensable(f"row {r} couples binaries of several disjunctions")
    k = int(groups[0])
    bins = np.asarray(face_binary)[table[k][table[k] >= 0]]
    ones = float(np.sum(row[bins]))
    for b in bins:
        value = ones - row[b]
        if value < prob.l[r] - _PATTERN_TOL or value > prob.u[r] + _PATTERN_TOL:
            raise NotCondensable(f"row {r} forbids enforcing a single face of disjunction {k}")
    return k, bool(ones < prob.l[r] - _PATTERN_TOL or ones > prob.u[r] + _PATTERN_TOL)
