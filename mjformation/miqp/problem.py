"""The MIQP type: ``min 1/2 x'Px + q'x  s.t.  l <= A x <= u,  x[binary] in {0, 1}``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class Disjunction:
    """Structure hint: a big-M disjunction "at least one face holds".

    Face ``p`` is row ``rows[p]`` of ``A``; it holds (is enforced with its bounds) when binary
    ``x[binaries[p]] == 0`` and is relaxed by big-M when the binary is 1. A separate row of ``A``
    (the cardinality row ``sum x[binaries] <= len(binaries) - 1``) makes at least one face hold.
    Solvers may branch on which face holds instead of on single binaries; the MIQP is the same.
    """

    binaries: NDArray[np.int64]
    rows: NDArray[np.int64]


def _as_csc(name: str, matrix: ArrayLike | sp.spmatrix, shape: tuple[int, int]) -> sp.csc_matrix:
    mat = sp.csc_matrix(matrix, dtype=float)
    if mat.shape != shape:
        raise ValueError(f"MIQP: {name} has shape {mat.shape}, expected {shape}")
    if not np.all(np.isfinite(mat.data)):
        raise ValueError(f"MIQP: {name} holds NaN or infinite entries; only l and u may be +-inf")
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
        self.q: NDArray[np.float64] = np.asarray(q, dtype=float).reshape(-1)
        n = self.q.size
        if not np.all(np.isfinite(self.q)):
            raise ValueError("MIQP: q holds NaN or infinite entries")
        self.P: sp.csc_matrix = _as_csc("P", P, (n, n))
        if abs(self.P - self.P.T).max() > 1e-9 * max(1.0, abs(self.P).max()):
            raise ValueError("MIQP: P must be symmetric (pass (P + P.T) / 2)")
        A_in = sp.csc_matrix(A, dtype=float)
        if A_in.shape[1] != n:
            raise ValueError(f"MIQP: A has {A_in.shape[1]} columns, expected n = {n} (len(q))")
        m = A_in.shape[0]
        self.A: sp.csc_matrix = _as_csc("A", A_in, (m, n))
        self.l: NDArray[np.float64] = np.asarray(l, dtype=float).reshape(-1)
        self.u: NDArray[np.float64] = np.asarray(u, dtype=float).reshape(-1)
        for name, vec in (("l", self.l), ("u", self.u)):
            if vec.shape != (m,):
                raise ValueError(f"MIQP: {name} has shape {vec.shape}, expected ({m},) (rows of A)")
            if np.any(np.isnan(vec)):
                raise ValueError(f"MIQP: {name} holds NaN; use +-inf for a missing bound")
        if np.any(self.l > self.u):
            row = int(np.argmax(self.l > self.u))
            raise ValueError(f"MIQP: l[{row}] = {self.l[row]} exceeds u[{row}] = {self.u[row]}")
        self.binary: NDArray[np.int64] = np.unique(np.asarray(binary, dtype=np.int64).reshape(-1))
        if self.binary.size and (self.binary.min() < 0 or self.binary.max() >= n):
            raise ValueError(f"MIQP: binary indices must lie in [0, {n}), got {self.binary}")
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
