"""The MIQP type: ``min 1/2 x'Px + q'x  s.t.  l <= A x <= u,  x[binary] in {0, 1}``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from mjformation.miqp.checks import (
    as_vector,
    check_bounds,
    check_indices,
    check_psd,
    check_sparse_data,
)


@dataclass(frozen=True)
class Disjunction:
    """Structure hint: a big-M disjunction "at least one face holds".

    Face ``p`` is row ``rows[p]`` of ``A``: a one-sided row on the continuous variables and the
    one binary ``x[binaries[p]]``; the face holds (its row at the tighter bound) at one value of
    the binary and is relaxed by big-M at the other. The paper's rows ``r <= L + M a`` hold at
    ``a = 0``; rows ``a'x <= b + M (1 - d)`` hold at ``d = 1``. Rows on these binaries only (the
    cardinality row ``sum a <= K - 1``, or ``sum d >= 1``) make at least one face hold.
    Solvers may branch on which face holds instead of on single binaries; the MIQP is the same.
    :func:`mjformation.miqp.detect.detect_disjunctions` finds these hints in a plain MIQP.
    """

    binaries: NDArray[np.int64]
    rows: NDArray[np.int64]


def _as_csc(name: str, matrix: ArrayLike | sp.spmatrix, shape: tuple[int, int]) -> sp.csc_matrix:
    mat = sp.csc_matrix(matrix, dtype=float)
    if mat.shape != shape:
        raise ValueError(f"MIQP: {name} has shape {mat.shape}, expected {shape}")
    check_sparse_data("MIQP", name, mat.data)
    return mat


class MIQP:
    """A mixed-binary quadratic program, shapes checked when built.

    Args:
        P: (n, n) symmetric positive semidefinite cost matrix, dense or scipy.sparse.
        q: (n,) linear cost.
        A: (m, n) constraint matrix, dense or scipy.sparse.
        l: (m,) lower bounds, may hold -inf.
        u: (m,) upper bounds, may hold +inf.
        binary: indices of the variables restricted to {0, 1}.
        disjunctions: optional structure hints (see :class:`Disjunction`).
    """

    def __init__(
        self,
        P: ArrayLike | sp.spmatrix,
        q: ArrayLike,
        A: ArrayLike | sp.spmatrix,
        l: ArrayLike,
        u: ArrayLike,
        binary: ArrayLike = (),
        disjunctions: tuple[Disjunction, ...] = (),
    ) -> None:
        self.q: NDArray[np.float64] = as_vector("MIQP", "q", q, None)
        n = self.q.size
        if n < 1:
            raise ValueError("MIQP: q is empty; a problem needs n >= 1 variables")
        self.P: sp.csc_matrix = _as_csc("P", P, (n, n))
        check_psd("MIQP", self.P)
        A_in = sp.csc_matrix(A, dtype=float)
        if A_in.shape[1] != n:
            raise ValueError(f"MIQP: A has {A_in.shape[1]} columns, expected n = {n} (len(q))")
        m = A_in.shape[0]
        self.A: sp.csc_matrix = _as_csc("A", A_in, (m, n))
        self.l: NDArray[np.float64] = as_vector("MIQP", "l", l, m, allow_inf=True)
        self.u: NDArray[np.float64] = as_vector("MIQP", "u", u, m, allow_inf=True)
        check_bounds("MIQP", "l", "u", self.l, self.u)
        self.binary: NDArray[np.int64] = check_indices("MIQP", "binary", binary, n)
        for k, dis in enumerate(disjunctions):
            b = np.asarray(dis.binaries)
            r = np.asarray(dis.rows)
            if b.shape != r.shape or b.ndim != 1 or b.size < 2:
                raise ValueError(f"MIQP: disjunction {k} needs >= 2 faces, one row per binary")
            if not np.all(np.isin(b, self.binary)):
                raise ValueError(f"MIQP: disjunction {k} names variables that are not binary")
            if r.min() < 0 or r.max() >= m:
                raise ValueError(f"MIQP: disjunction {k} names rows outside [0, {m})")
        self.disjunctions: tuple[Disjunction, ...] = tuple(disjunctions)

    @property
    def n(self) -> int:
        """Number of variables."""
        return self.q.size

    @property
    def m(self) -> int:
        """Number of constraint rows."""
        return self.l.size

    def objective(self, x: NDArray[np.float64]) -> float:
        """``1/2 x'Px + q'x``."""
        return float(0.5 * x @ (self.P @ x) + self.q @ x)

    def max_violation(self, x: NDArray[np.float64]) -> float:
        """Largest violation of the rows and of binary integrality at ``x``."""
        ax = self.A @ x
        rows = np.maximum(self.l - ax, ax - self.u)
        worst = float(np.max(rows, initial=0.0))
        if self.binary.size:
            xb = x[self.binary]
            worst = max(worst, float(np.max(np.minimum(np.abs(xb), np.abs(xb - 1.0)))))
        return max(worst, 0.0)
