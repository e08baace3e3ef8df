"""Factorizations of cost matrices, computed once per distinct matrix.

A controller hands the branch-and-bound the same Hessian every period (only the linear cost
and the rows change), so the solver's factorizations of it are memoized. The key is the
matrix's shape and exact bytes: a hit returns what the same computation on the same bits
returns, bit for bit. The arrays returned are read-only (shared between solves).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import scipy.linalg as la
from numpy.typing import NDArray

MEMO_SIZE = 32
"""Distinct matrices kept (least recently used dropped): one per vehicle and problem kind."""


@dataclass(frozen=True)
class CostInverse:
    """``P`` restricted to its support ``S`` (the variables with a nonzero row), inverted.

    Attributes:
        support: (s,) indices of ``S``.
        h: (s, s) ``P_SS^-1`` when ``P_SS`` is positive definite, else its pseudo-inverse;
            None when ``S`` is empty.
        definite: whether ``P_SS`` is numerically positive definite (Cholesky).
        null_basis: (s, k) orthonormal basis of ``P_SS``'s null space (k = 0 when definite).
    """

    support: NDArray[np.int64]
    h: NDArray[np.float64] | None
    definite: bool
    null_basis: NDArray[np.float64]


def cost_inverse(P: NDArray[np.float64]) -> CostInverse:
    """:class:`CostInverse` of the dense symmetric positive semidefinite ``P`` (n, n)."""
    p = np.ascontiguousarray(P, dtype=float)
    return _cost_inverse(p.tobytes(), p.shape[0])


def upper_cholesky(P: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """``scipy.linalg.cho_factor(P)[0]`` (upper, ``P = U'U``), None when ``P`` is not
    positive definite."""
    p = np.ascontiguousarray(P, dtype=float)
    return _upper_cholesky(p.tobytes(), p.shape[0])


def cholesky_rcond(P: NDArray[np.float64]) -> float:
    """LAPACK's ``dtrcon`` estimate (1-norm) of the reciprocal condition number of
    :func:`upper_cholesky`'s factor; 0 when ``P`` is not positive definite."""
    p = np.ascontiguousarray(P, dtype=float)
    return _cholesky_rcond(p.tobytes(), p.shape[0])


@functools.lru_cache(maxsize=MEMO_SIZE)
def _cholesky_rcond(key: bytes, n: int) -> float:
    factor = _upper_cholesky(key, n)
    if factor is None:
        return 0.0
    rcond, info = la.lapack.dtrcon(factor, norm="1", uplo="U")
    return float(rcond) if info == 0 else 0.0


@functools.lru_cache(maxsize=MEMO_SIZE)
def _cost_inverse(key: bytes, n: int) -> CostInverse:
    dense_p = np.frombuffer(key, dtype=float).reshape(n, n)
    support = np.flatnonzero(np.any(dense_p != 0.0, axis=0))
    p_ss = dense_p[np.ix_(support, support)]
    h = None
    definite = False
    null_basis = np.zeros((support.size, 0))
    if support.size:
        chol = _cholesky(p_ss)
        if chol is not None:
            h = la.cho_solve((chol, True), np.eye(support.size), check_finite=False)
            definite = True
        else:
            w, v = la.eigh(p_ss)
            keep = w > 1e-12 * max(1.0, float(np.max(np.abs(w))))
            h = (v[:, keep] / w[keep]) @ v[:, keep].T
            null_basis = v[:, ~keep]
    for array in (support, h, null_basis):
        if array is not None:
            array.flags.writeable = False
    return CostInverse(support, h, definite, null_basis)


@functools.lru_cache(maxsize=MEMO_SIZE)
def _upper_cholesky(key: bytes, n: int) -> NDArray[np.float64] | None:
    try:
        factor, _ = la.cho_factor(np.frombuffer(key, dtype=float).reshape(n, n))
    except la.LinAlgError:
        return None
    factor.flags.writeable = False
    return factor


def _cholesky(p: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Lower Cholesky factor of ``p`` when it is numerically positive definite, else None."""
    try:
        factor = la.cholesky(p, lower=True, check_finite=False)
    except la.LinAlgError:
        return None
    diag = np.abs(np.diag(factor))
    if np.min(diag) ** 2 <= 1e-12 * max(1.0, float(np.max(diag)) ** 2):
        return None
    return factor
