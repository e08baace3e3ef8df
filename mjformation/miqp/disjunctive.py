"""The disjunctive QP type: a convex QP plus groups of face rows of which one must hold.

    min 1/2 x'Px + q'x   s.t.   l <= A x <= u,
                                for every group g: face_l[f] <= F[f] x <= face_u[f] for some f in g,
                                relax_l[f] <= F[f] x <= relax_u[f] for every face f not chosen.

This is the form an MPC with obstacle and collision boxes has before anyone writes binaries
(the condensed QP over the input increments, the thrust and arena rows, one group of box faces
per obstacle or neighbour and prediction step). :class:`~mjformation.miqp.BranchAndBound`
solves it directly by branching on which face holds; a big-M :class:`~mjformation.miqp.MIQP`
with that structure reduces to it (:mod:`mjformation.miqp.condense`).

The relaxed rows are optional: they are what the big-M rows of a MIQP still demand when their
binary relaxes them (``a'x >= l - M``). Leaves enforce them; node relaxations may leave them out
(a weaker relaxation, so every node bound stays valid).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mjformation.miqp.checks import as_matrix, as_vector, check_bounds, check_psd
from mjformation.miqp.setup_kernels import face_table


class DisjunctiveQP:
    """A QP with face disjunctions, checked when built (all data dense).

    Args:
        P: (n, n) symmetric positive semidefinite cost matrix (the condensed MPC Hessian is
            definite; a singular or ill-conditioned one gets DAQP's proximal-point
            iterations, :func:`~mjformation.miqp.exact_qp.proximal_eps`).
        q: (n,) linear cost.
        A: (m, n) plain rows, with bounds ``l`` (may hold -inf) and ``u`` (may hold +inf).
        F: (f, n) face rows, with bounds ``face_l, face_u`` when the face holds.
        group: (f,) group index of each face, in ``0 .. G-1``; every group has a face. The
            position of a face among the faces of its group (in row order) is its face index.
        relax_l, relax_u: (f,) bounds every face row meets when its face is not chosen
            (None: no bound, i.e. -inf / +inf).
    """

    def __init__(
        self,
        P: ArrayLike,
        q: ArrayLike,
        A: ArrayLike,
        l: ArrayLike,
        u: ArrayLike,
        F: ArrayLike,
        face_l: ArrayLike,
        face_u: ArrayLike,
        group: ArrayLike,
        relax_l: ArrayLike | None = None,
        relax_u: ArrayLike | None = None,
    ) -> None:
        self.q: NDArray[np.float64] = as_vector("DisjunctiveQP", "q", q, None)
        n = self.q.size
        if n < 1:
            raise ValueError("DisjunctiveQP: q is empty; a problem needs n >= 1 variables")
        self.P: NDArray[np.float64] = as_matrix("DisjunctiveQP", "P", P, (n, n))
        check_psd("DisjunctiveQP", self.P)
        self.A = as_matrix("DisjunctiveQP", "A", np.reshape(A, (-1, n)), None)
        m = self.A.shape[0]
        self.l = as_vector("DisjunctiveQP", "l", l, m, allow_inf=True)
        self.u = as_vector("DisjunctiveQP", "u", u, m, allow_inf=True)
        check_bounds("DisjunctiveQP", "l", "u", self.l, self.u)
        self.F = as_matrix("DisjunctiveQP", "F", np.reshape(F, (-1, n)), None)
        f = self.F.shape[0]
        self.face_l = as_vector("DisjunctiveQP", "face_l", face_l, f, allow_inf=True)
        self.face_u = as_vector("DisjunctiveQP", "face_u", face_u, f, allow_inf=True)
        check_bounds("DisjunctiveQP", "face_l", "face_u", self.face_l, self.face_u)
        zero = ~np.any(self.F != 0.0, axis=1)
        if np.any(zero):
            raise ValueError(
                f"DisjunctiveQP: face row F[{int(np.argmax(zero))}] is zero; a face must "
                "constrain x (a constant face always or never holds: decide it beforehand)"
            )
        self.relax_l = (
            np.full(f, -np.inf)
            if relax_l is None
            else as_vector("DisjunctiveQP", "relax_l", relax_l, f, allow_inf=True)
        )
        self.relax_u = (
            np.full(f, np.inf)
            if relax_u is None
            else as_vector("DisjunctiveQP", "relax_u", relax_u, f, allow_inf=True)
        )
        check_bounds("DisjunctiveQP", "relax_l", "relax_u", self.relax_l, self.relax_u)
        self.group: NDArray[np.int64] = _group_index(group, f)
        self.table: NDArray[np.int64] = _face_table(self.group)

    @classmethod
    def trusted(
        cls,
        P: NDArray[np.float64],
        q: NDArray[np.float64],
        A: NDArray[np.float64],
        l: NDArray[np.float64],
        u: NDArray[np.float64],
        F: NDArray[np.float64],
        face_l: NDArray[np.float64],
        face_u: NDArray[np.float64],
        group: NDArray[np.int64],
        relax_l: NDArray[np.float64],
        relax_u: NDArray[np.float64],
    ) -> DisjunctiveQP:
        """Built from data already checked (a validated MIQP's condensation): no copies,
        no checks. Library use only; callers get the checked constructor."""
        qp = cls.__new__(cls)
        qp.P, qp.q, qp.A, qp.l, qp.u = P, q, A, l, u
        qp.F, qp.face_l, qp.face_u, qp.relax_l, qp.relax_u = F, face_l, face_u, relax_l, relax_u
        qp.group = group
        qp.table = _face_table(group)
        return qp

    @property
    def n(self) -> int:
        """Number of variables."""
        return self.q.size

    @property
    def n_groups(self) -> int:
        """Number of disjunctions (face groups)."""
        return self.table.shape[0]

    def objective(self, x: NDArray[np.float64]) -> float:
        """``1/2 x'Px + q'x``."""
        return float(0.5 * x @ (self.P @ x) + self.q @ x)

    def face_slack(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """(f,) signed slack of each face's enforced bounds at ``x`` (>= 0 where it holds)."""
        fx = self.F @ x
        return np.minimum(fx - self.face_l, self.face_u - fx)

    def best_faces(self, x: NDArray[np.float64]) -> NDArray[np.int64]:
        """(G,) face index of largest slack per group at ``x``."""
        slack = np.where(self.table >= 0, self.face_slack(x)[np.maximum(self.table, 0)], -np.inf)
        return np.argmax(slack, axis=1).astype(np.int64)

    def face_violation(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """(f,) violation of each face's enforced bounds at ``x`` (0 where it holds)."""
        return self._face_violation_at(self.F @ x)

    def _face_violation_at(self, fx: NDArray[np.float64]) -> NDArray[np.float64]:
        """:meth:`face_violation` from the faces' values ``fx = F x`` (f,)."""
        return np.maximum(np.maximum(self.face_l - fx, fx - self.face_u), 0.0)

    def max_violation(self, x: NDArray[np.float64], faces: ArrayLike | None = None) -> float:
        """Largest violation at ``x`` of the plain rows and of the disjunctions: with
        ``faces`` (G,) the chosen face of every group (its enforced row, the others' relaxed
        rows); without, the least violated face of each group (relaxed rows unchecked)."""
        ax = self.A @ x
        worst = float(np.max(np.maximum(self.l - ax, ax - self.u), initial=0.0))
        if self.table.shape[0] == 0:
            return max(worst, 0.0)
        fx = self.F @ x
        viol = self._face_violation_at(fx)
        if faces is None:
            padded = np.where(self.table >= 0, viol[np.maximum(self.table, 0)], np.inf)
            return max(worst, float(np.max(np.min(padded, axis=1))), 0.0)
        chosen = self.table[np.arange(self.table.shape[0]), np.asarray(faces, dtype=np.int64)]
        relaxed = np.maximum(self.relax_l - fx, fx - self.relax_u)
        relaxed[chosen] = viol[chosen]
        return max(worst, float(np.max(relaxed, initial=0.0)), 0.0)


def _group_index(group: ArrayLike, f: int) -> NDArray[np.int64]:
    """Validated (f,) group indices covering ``0 .. G-1``."""
    raw = np.asarray(group).reshape(-1)
    if raw.shape != (f,):
        raise ValueError(f"DisjunctiveQP: group has {raw.size} entries, expected {f} (rows of F)")
    if raw.size and (not np.issubdtype(raw.dtype, np.integer) and not np.all(raw == np.round(raw))):
        raise ValueError("DisjunctiveQP: group entries must be integers (group of each face)")
    idx = raw.astype(np.int64)
    if idx.size and idx.min() < 0:
        raise ValueError("DisjunctiveQP: group entries must be >= 0")
    if idx.size and np.any(np.bincount(idx) == 0):
        missing = int(np.argmin(np.bincount(idx) > 0))
        raise ValueError(f"DisjunctiveQP: group {missing} has no face; number groups 0 .. G-1")
    return idx


def _face_table(group: NDArray[np.int64]) -> NDArray[np.int64]:
    """(G, K) faces of each group in row order, -1 padded; G from the largest group index."""
    return face_table(group, int(group.max(initial=-1)) + 1)
