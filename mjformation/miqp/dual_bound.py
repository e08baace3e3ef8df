"""Weak-duality lower bounds for convex QPs from any dual vector.

For ``min 1/2 x'Px + q'x  s.t.  l <= A x <= u`` and any ``y`` (OSQP's sign convention:
``y_i > 0`` pushes on the upper bound, ``y_i < 0`` on the lower one) the Lagrangian dual

    g(y) = min_x 1/2 x'Px + (q + A'y)'x  -  sum_i (u_i max(y_i, 0) - l_i max(-y_i, 0))

is a lower bound on the QP's optimum (weak duality), whatever solver produced ``y`` and however
inaccurate it is. This is what lets branch-and-bound prune on OSQP's approximate answers and
stay exact. Components of ``y`` that push on an infinite bound are zeroed (any ``y`` is valid).

Variables whose rows and columns of ``P`` are zero and that have a one-entry "box row" (the
binaries' ``0 <= x_j <= 1`` rows) are minimised over their box in closed form. On the remaining
variables the inner minimum is ``-1/2 c'P^+ c`` when ``c = q + A'y`` lies in the range of
``P`` and ``-inf`` otherwise; for a singular ``P`` (or cost-free variables without a box) the
bound first moves ``y`` by the least-norm correction that puts ``c`` in that range, accepting a
residual of at most ``null_tol * (1 + |c|)`` (the one margin in this module, at round-off level).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from mjformation.miqp.factor_memo import cost_inverse
from mjformation.miqp.kernels import dual_support


class LagrangianBound:
    """Evaluates ``g(y)`` for one QP matrix set, factored once.

    Args:
        P: (n, n) symmetric positive semidefinite cost matrix.
        q: (n,) linear cost.
        A: (m, n) constraint matrix (the rows whose bounds change from node to node).
        box_rows: (n,) index of a row ``x_j`` (coefficient 1, no other entry) of ``A`` for
            variable ``j``, or -1. Used for cost-free variables only.
        null_tol: relative tolerance on the range-space residual (see module docstring).
    """

    def __init__(
        self,
        P: sp.spmatrix | NDArray[np.float64],
        q: NDArray[np.float64],
        A: sp.spmatrix | NDArray[np.float64],
        box_rows: NDArray[np.int64],
        null_tol: float = 1e-10,
    ) -> None:
        n = q.size
        self._q = q
        self._At = sp.csr_matrix(A.T) if sp.issparse(A) else np.ascontiguousarray(A.T)
        self._dense_at = None if sp.issparse(A) else np.asarray(self._At)
        self._null_tol = null_tol
        dense_p = np.asarray(P.toarray()) if sp.issparse(P) else np.asarray(P)  # type: ignore[union-attr]
        inverse = cost_inverse(dense_p)  # P_SS^-1 (Cholesky), else its pseudo-inverse (eigh)
        cost_free = np.ones(n, dtype=bool)
        cost_free[inverse.support] = False
        boxed = cost_free & (box_rows >= 0)
        self._box_vars = np.flatnonzero(boxed)
        self._box_rows = box_rows[self._box_vars]
        self._is_box_row = np.zeros(A.shape[0], dtype=bool)
        self._is_box_row[self._box_rows] = True
        self._support = inverse.support
        free_vars = np.flatnonzero(cost_free & (box_rows < 0))
        self._h: NDArray[np.float64] | None = inverse.h
        self._definite = inverse.definite
        null_basis = inverse.null_basis
        # K: directions along which c must vanish for the inner minimum to be finite.
        k_cols = null_basis.shape[1] + free_vars.size
        self._K = np.zeros((n, k_cols))
        self._correction: NDArray[np.float64] | None = None
        if k_cols:  # none for a positive definite P (the condensed MPC QP)
            self._K[np.ix_(self._support, np.arange(null_basis.shape[1]))] = null_basis
            self._K[free_vars, null_basis.shape[1] + np.arange(free_vars.size)] = 1.0
            kat = (A @ self._K).T  # (k, m)
            kat[:, self._box_rows] = 0.0
            self._correction = np.linalg.pinv(kat)  # (m, k)

    @property
    def definite(self) -> bool:
        """Whether ``P`` is positive definite on all variables (then ``x(y)`` exists)."""
        return self._definite and self._support.size == self._q.size

    def evaluate(
        self, y: NDArray[np.float64], l: NDArray[np.float64], u: NDArray[np.float64]
    ) -> float:
        """``g(y)`` for row bounds ``l, u``; ``-inf`` when no finite bound follows from ``y``."""
        return self.evaluate_with_minimizer(y, l, u)[0]

    def evaluate_with_minimizer(
        self, y: NDArray[np.float64], l: NDArray[np.float64], u: NDArray[np.float64]
    ) -> tuple[float, NDArray[np.float64] | None]:
        """``g(y)`` and the Lagrangian's minimiser ``x(y) = -P^-1 (q + A'y)``.

        The minimiser is returned only when ``P`` is positive definite on all variables
        (else None); it is what one-row dual steps from ``g(y)`` are measured at.
        """
        # Only the nonzero components matter (active-set duals are sparse); those pushing on
        # an infinite bound or on a folded box row are dropped.
        nz = dual_support(y, l, u, self._is_box_row)
        y_nz, l_nz, u_nz = y[nz], l[nz], u[nz]
        if self._dense_at is not None:
            c = self._q + self._dense_at[:, nz] @ y_nz
        else:
            y_full = np.zeros(y.size)
            y_full[nz] = y_nz
            c = self._q + self._At @ y_full
        if self._correction is not None:
            resid = self._K.T @ c
            scale = self._null_tol * (1.0 + float(np.max(np.abs(c))))
            if np.max(np.abs(resid)) > scale:
                y_full = np.zeros(y.size)
                y_full[nz] = y_nz
                y_full -= self._correction @ resid
                bad_sign = ((y_full > 0.0) & np.isinf(u)) | ((y_full < 0.0) & np.isinf(l))
                c = self._q + self._At @ y_full
                if np.any(bad_sign) or np.max(np.abs(self._K.T @ c)) > scale:
                    return -np.inf, None
                nz = np.flatnonzero(y_full)
                y_nz, l_nz, u_nz = y_full[nz], l[nz], u[nz]
        value = 0.0
        minimizer = None
        if self._support.size:
            c_s = c[self._support]
            assert self._h is not None
            h_c = self._h @ c_s
            value -= 0.5 * float(c_s @ h_c)
            if self.definite:
                minimizer = -h_c
        if self._box_vars.size:
            c_b = c[self._box_vars]
            lo = l[self._box_rows]
            hi = u[self._box_rows]
            if np.any((c_b > 0.0) & np.isinf(lo)) or np.any((c_b < 0.0) & np.isinf(hi)):
                return -np.inf, None
            value += float(np.sum(np.where(c_b > 0.0, c_b * lo, np.where(c_b < 0.0, c_b * hi, 0))))
        pos = y_nz > 0.0
        neg = y_nz < 0.0
        value -= float(np.add.reduce(u_nz[pos] * y_nz[pos]) + np.add.reduce(l_nz[neg] * y_nz[neg]))
        return value, minimizer

    def farkas(
        self, d: NDArray[np.float64], l: NDArray[np.float64], u: NDArray[np.float64]
    ) -> float:
        """Best bound along an (approximate) infeasibility certificate ``d``: ``max_t g(t d)``.

        ``g(t d)`` is concave in ``t``; it is sampled at ``t = 10^k`` until it decreases. Valid
        whatever ``d`` is: each sample is a weak-duality bound. Huge when ``d`` proves
        infeasibility, because ``g`` then grows linearly in ``t`` along it.
        """
        scale = float(np.max(np.abs(d), initial=0.0))
        if scale == 0.0:
            return -np.inf
        best = -np.inf
        for k in range(-3, 31):
            value = self.evaluate(d * (10.0**k / scale), l, u)
            if value < best:
                break
            best = value
        return best
