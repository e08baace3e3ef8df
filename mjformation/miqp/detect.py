"""Finding the disjunctions of a plain big-M MIQP, without hints.

A binary is a face indicator when exactly one row of ``A`` holds it together with continuous
variables (its big-M row, one-sided); indicators tied together by rows on binaries only (the
covering row ``sum a <= K - 1`` or ``sum d >= 1``, SOS-like rows such as ``sum d = 1``) form
one group. :func:`detect_disjunctions` proposes one :class:`~mjformation.miqp.problem.
Disjunction` per group (:func:`detect_faces`: the same as arrays, what the solver uses);
:func:`~mjformation.miqp.condense.condense` then checks that the proposal is exact (every
single-face pattern admitted, the all-relaxed pattern rejected) and refuses it otherwise, so
a wrong guess costs a fallback to binary branching, never a wrong answer.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from mjformation.miqp.problem import MIQP, Disjunction
from mjformation.miqp.setup_kernels import GROUPS_FOUND, csc_arrays, disjunction_groups


def detect_disjunctions(prob: MIQP) -> tuple[Disjunction, ...]:
    """Disjunction hints read off ``prob``'s sparsity; () when the structure is absent."""
    faces = detect_faces(prob)
    if faces is None:
        return ()
    face_binary, face_rows, sizes = faces
    ends = np.cumsum(sizes)[:-1]
    return tuple(
        Disjunction(b, r)
        for b, r in zip(np.split(face_binary, ends), np.split(face_rows, ends), strict=True)
    )


def detect_faces(
    prob: MIQP,
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]] | None:
    """The disjunctions :func:`detect_disjunctions` finds, as arrays: each face's binary and
    row, the disjunctions one after the other (a disjunction's binaries in increasing order),
    and the number of faces of each; None when the structure is absent.

    One compiled pass over ``A``'s CSC arrays (:func:`~mjformation.miqp.kernels.
    disjunction_groups`): no conversion, slicing or graph construction, which cost more than
    the rest of a one-node solve on the paper's MIQPs.
    """
    binary = prob.binary
    if binary.size < 2:
        return None
    outcome, label, row_of = disjunction_groups(*csc_arrays(prob.A), binary, prob.l, prob.u, prob.n)
    if outcome != GROUPS_FOUND:
        return None
    order = np.argsort(label, kind="stable")  # members of each group in increasing order
    return binary[order].astype(np.int64), row_of[order], np.bincount(label)
