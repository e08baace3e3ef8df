"""Input checks shared by the problem types: shapes, finiteness, magnitude, convexity.

Tolerances, stated once:

* :data:`PSD_TOL`: ``P`` counts as positive semidefinite when its smallest eigenvalue is at
  least ``-PSD_TOL * max(1, max |P_ij|)`` (checked by a Cholesky factorisation of
  ``P + PSD_TOL * max(1, max |P_ij|) I`` on the variables that carry cost; the eigenvalue is
  computed only to name it in the error).
* :data:`DATA_MAX`: finite entries of ``P, q, A, l, u`` must not exceed it in magnitude. The
  node and leaf solvers work in double precision with absolute tolerances down to 1e-9; data
  of 1e10 and more leaves no correct digit at those tolerances, and a solver would then report
  a feasible problem as infeasible. Such problems are rejected with a request to rescale.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

PSD_TOL = 1e-9
DATA_MAX = 1e10


def as_vector(
    owner: str, name: str, value: ArrayLike, size: int | None, allow_inf: bool = False
) -> NDArray[np.float64]:
    """``value`` as a float vector of ``size`` entries (any size when None), checked."""
    vec = np.asarray(value, dtype=float).reshape(-1).copy()
    if size is not None and vec.shape != (size,):
        raise ValueError(f"{owner}: {name} has shape {vec.shape}, expected ({size},)")
    if not allow_inf and not np.all(np.isfinite(vec)):
        raise ValueError(f"{owner}: {name} holds NaN or infinite entries")
    if np.any(np.isnan(vec)):
        raise ValueError(f"{owner}: {name} holds NaN; use +-inf for a missing bound")
    _check_magnitude(owner, name, vec[np.isfinite(vec)])
    return vec


def as_matrix(
    owner: str, name: str, value: ArrayLike, shape: tuple[int, int] | None
) -> NDArray[np.float64]:
    """``value`` as a dense float matrix of ``shape`` (any when None), finite, checked."""
    mat = np.array(value.toarray() if sp.issparse(value) else value, dtype=float, ndmin=2)  # type: ignore[union-attr]
    if shape is not None and mat.shape != shape:
        raise ValueError(f"{owner}: {name} has shape {mat.shape}, expected {shape}")
    if not np.all(np.isfinite(mat)):
        raise ValueError(f"{owner}: {name} holds NaN or infinite entries")
    _check_magnitude(owner, name, mat.reshape(-1))
    return mat


def check_sparse_data(owner: str, name: str, data: NDArray[np.float64]) -> None:
    """Finiteness and magnitude of a sparse matrix's stored entries."""
    if not np.all(np.isfinite(data)):
        raise ValueError(
            f"{owner}: {name} holds NaN or infinite entries; only l and u may be +-inf"
        )
    _check_magnitude(owner, name, data)


def _check_magnitude(owner: str, name: str, finite: NDArray[np.float64]) -> None:
    """Reject entries beyond :data:`DATA_MAX`."""
    big = float(np.max(np.abs(finite), initial=0.0))
    if big > DATA_MAX:
        raise ValueError(
            f"{owner}: {name} holds an entry of magnitude {big:.3g} > {DATA_MAX:.0e}; the "
            "solver works to absolute tolerances of 1e-9 in double precision: rescale the "
            "problem (units of the variables or of the cost)"
        )


def check_bounds(
    owner: str, l_name: str, u_name: str, l: NDArray[np.float64], u: NDArray[np.float64]
) -> None:
    """Lower bounds must not exceed upper bounds."""
    if np.any(l > u):
        row = int(np.argmax(l > u))
        raise ValueError(f"{owner}: {l_name}[{row}] = {l[row]} exceeds {u_name}[{row}] = {u[row]}")


def check_psd(owner: str, P: NDArray[np.float64] | sp.spmatrix) -> None:
    """``P`` symmetric and positive semidefinite within :data:`PSD_TOL`.

    Raises:
        ValueError: naming the asymmetry or the smallest eigenvalue.
    """
    if sp.issparse(P):
        csr = sp.csr_matrix(P)
        asym = float(abs(csr - csr.T).max()) if csr.nnz else 0.0
        scale = max(1.0, float(abs(csr).max()) if csr.nnz else 0.0)
        support = np.flatnonzero(np.diff(csr.indptr))
        sub = csr[support][:, support].toarray()
    else:
        asym = float(np.max(np.abs(P - P.T), initial=0.0))
        scale = max(1.0, float(np.max(np.abs(P), initial=0.0)))
        support = np.flatnonzero(np.any(P != 0.0, axis=1))
        sub = P[np.ix_(support, support)]
    if asym > 1e-9 * scale:
        raise ValueError(f"{owner}: P must be symmetric (pass (P + P.T) / 2)")
    if support.size == 0:
        return
    try:
        la.cholesky(sub + PSD_TOL * scale * np.eye(support.size), check_finite=False)
    except la.LinAlgError:
        smallest = float(la.eigvalsh(sub)[0])
        raise ValueError(
            f"{owner}: P is not positive semidefinite: smallest eigenvalue {smallest:.3g} < "
            f"-{PSD_TOL:.0e} x max(1, max|P_ij|) = {-PSD_TOL * scale:.3g}; the problem is not "
            "convex (check the sign of the cost, or add a small multiple of the identity)"
        ) from None


def check_indices(owner: str, name: str, value: ArrayLike, n: int) -> NDArray[np.int64]:
    """Sorted unique integer indices in ``[0, n)``.

    Raises:
        ValueError: when an index is not an integer or lies outside the range.
    """
    raw = np.asarray(value).reshape(-1)
    integral = raw.dtype.kind in "iu" or (raw.dtype.kind == "f" and np.all(raw == np.round(raw)))
    if raw.size and not integral:
        raise ValueError(f"{owner}: {name} indices must be integers, got {raw.tolist()}")
    idx = np.unique(raw.astype(np.int64))
    if idx.size and (idx.min() < 0 or idx.max() >= n):
        raise ValueError(f"{owner}: {name} indices must lie in [0, {n}), got {idx}")
    return idx
