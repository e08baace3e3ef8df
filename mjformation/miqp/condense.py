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
from numpy.typing import NDArray

from mjformation.miqp.disjunctive import DisjunctiveQP
from mjformation.miqp.problem import MIQP, Disjunction
from mjformation.miqp.setup_kernels import (
    BINARY_COSTED,
    BINARY_TWICE,
    BINARY_UNOWNED,
    FACE_CONTINUOUS,
    FACE_NO_CONTINUOUS,
    FACE_NOT_ITS_BINARY,
    FACE_TWO_SIDED,
    FACES_OK,
    NO_CONTINUOUS,
    OWNERS_OK,
    PATTERN_COUPLED,
    PATTERN_FORBIDS_FACE,
    PATTERN_MIXED,
    PATTERN_NONE,
    ROW_TWICE,
    csc_arrays,
    dense_block,
    face_owners,
    face_rows_check,
    split_columns,
)

#: What each :func:`~mjformation.miqp.setup_kernels.face_owners` outcome means ({} the binary).
_OWNER_BREAKS = {
    BINARY_TWICE: "a binary belongs to two disjunctions (or twice to one)",
    BINARY_UNOWNED: "binary {} is in no disjunction",
    ROW_TWICE: "a row is the face of two binaries",
    BINARY_COSTED: "binaries carry cost (P or q entries)",  # a stored entry counts
    NO_CONTINUOUS: "no continuous variables",
    FACE_CONTINUOUS: "variable {} of a face is not binary",
}

#: Row tolerance when checking that binary-only rows accept the single-face patterns.
_PATTERN_TOL = 1e-9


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
    return condense_faces(prob, *hint_faces(dis))


def hint_faces(
    disjunctions: tuple[Disjunction, ...],
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """Disjunctions as :func:`condense_faces` takes them: each face's binary and row, and
    each disjunction's number of faces."""
    return (
        np.concatenate([np.asarray(d.binaries) for d in disjunctions]).astype(np.int64),
        np.concatenate([np.asarray(d.rows) for d in disjunctions]).astype(np.int64),
        np.array([d.binaries.size for d in disjunctions], dtype=np.int64),
    )


def condense_faces(
    prob: MIQP,
    face_binary: NDArray[np.int64],
    face_rows: NDArray[np.int64],
    sizes: NDArray[np.int64],
) -> Condensation:
    """:func:`condense` for disjunctions given as arrays: each face's binary and row, the
    disjunctions' faces one after the other (``sizes`` of them each), as
    :func:`mjformation.miqp.detect.detect_faces` returns them.

    Raises:
        NotCondensable: naming the disjunction, row or variable that breaks the structure.
        ValueError: when the arrays do not describe faces of ``prob`` (the compiled passes
            index with them unchecked).
    """
    n_faces = face_binary.size
    if not (
        face_rows.size == n_faces == int(sizes.sum())
        and np.all(sizes >= 0)
        and (n_faces == 0 or 0 <= face_binary.min() <= face_binary.max() < prob.n)
        and (n_faces == 0 or 0 <= face_rows.min() <= face_rows.max() < prob.m)
    ):
        raise ValueError(
            "condense_faces: face_binary and face_rows need one entry per face (sizes.sum()), "
            f"variables in [0, {prob.n}) and rows in [0, {prob.m})"
        )
    binary = prob.binary
    p_arrays = csc_arrays(prob.P)
    outcome, where, group, owner, is_binary, position = face_owners(
        face_binary, face_rows, sizes, binary, p_arrays[0], prob.q, prob.m
    )
    if outcome != OWNERS_OK:
        raise NotCondensable(_OWNER_BREAKS[outcome].format(where))
    cont = np.flatnonzero(~is_binary)
    # A's binary columns as CSR arrays and its continuous ones dense, in one compiled pass:
    # sparse slicing and format conversions cost more than a one-node solve of the paper's MIQPs
    a_cont, bin_indptr, bin_indices, bin_data = split_columns(
        *csc_arrays(prob.A),
        is_binary,
        position,
        prob.m,
        cont.size,
    )
    outcome, where, holds_at, face_bounds, relax_bounds = face_rows_check(
        bin_indptr,
        bin_indices,
        bin_data,
        a_cont,
        face_rows,
        position[face_binary],
        owner,
        sizes,
        prob.l,
        prob.u,
        _PATTERN_TOL,
    )
    if outcome != FACES_OK:
        raise NotCondensable(_broken(outcome, where, face_rows, face_binary))
    is_face = np.zeros(prob.m, dtype=bool)
    is_face[face_rows] = True
    bin_row_nnz = np.diff(bin_indptr)
    plain_rows = np.flatnonzero((bin_row_nnz == 0) & ~is_face)
    p_cont = dense_block(*p_arrays, ~is_binary, position, cont.size)
    qp = DisjunctiveQP.trusted(
        p_cont,
        prob.q[cont],
        a_cont[plain_rows],
        prob.l[plain_rows],
        prob.u[plain_rows],
        a_cont[face_rows],
        face_bounds[0],
        face_bounds[1],
        group,
        relax_bounds[0],
        relax_bounds[1],
    )
    return Condensation(qp, cont, face_binary, holds_at)


def _broken(
    outcome: int, where: int, face_rows: NDArray[np.int64], face_binary: NDArray[np.int64]
) -> str:
    """What :func:`~mjformation.miqp.setup_kernels.face_rows_check` found broken, in words."""
    if outcome in (FACE_NOT_ITS_BINARY, FACE_NO_CONTINUOUS, FACE_TWO_SIDED):
        face = f"face row {face_rows[where]}"
        return {
            FACE_NOT_ITS_BINARY: f"{face} must hold exactly its binary {face_binary[where]}",
            FACE_NO_CONTINUOUS: f"{face} holds no continuous variable",
            FACE_TWO_SIDED: f"{face} is not one-sided",
        }[outcome]
    return {
        PATTERN_NONE: "no row forbidding all faces relaxed (add sum b <= K - 1 rows)",
        PATTERN_MIXED: f"row {where} mixes continuous variables and non-face binaries",
        PATTERN_COUPLED: f"row {where} couples binaries of several disjunctions",
        PATTERN_FORBIDS_FACE: f"row {where} forbids enforcing a single face of its disjunction",
    }.get(
        outcome,
        f"disjunction {where} has no row forbidding all faces relaxed "
        "(add the cardinality row sum b <= K - 1)",
    )
