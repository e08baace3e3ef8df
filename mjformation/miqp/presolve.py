"""Exact presolve of a disjunctive QP: parallel rows merged, faces decided by bound tightening.

Every row of ``A`` and ``F`` is ``s d'x`` for a direction ``d`` (largest entry 1) and a scale
``s``; rows with the same direction form one *class*, whose bounds are the intersection of
its rows' bounds (in units of ``d'x``). In the MPC, the arena rows, the obstacle faces and
the neighbour faces of one prediction step and axis are all one class, so node and leaf QPs
have one row per class instead of one per face: fewer rows and no parallel duplicates (these
made DAQP cycle, exit flag -2, on symmetric scenes). Each reduction is exact:

* intersecting the bounds of parallel rows is the same feasible set;
* a face whose enforced interval misses its class's plain interval never holds: dropped from
  its group (a group left without faces makes the problem infeasible);
* a face whose enforced interval contains its class's plain interval always holds: its group
  is satisfied by every feasible point and is dropped (that face is reported as chosen);
* a relaxed (big-M) row whose interval contains its class's plain interval is implied by the
  plain rows: dropped. This is the big-M presolve: any M at least that large gives the same
  problem, so the user's M never enters a node or leaf solve.

Plain rows with a zero continuous part are constants: one that fails makes the problem
infeasible (face rows are nonzero, :class:`~mjformation.miqp.disjunctive.DisjunctiveQP` checks).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from mjformation.miqp.disjunctive import DisjunctiveQP
from mjformation.miqp.setup_kernels import (
    class_bounds,
    face_table,
    kept_positions,
    row_classes,
    row_directions,
)

#: Two rows are parallel when their normalised directions agree to this (max-abs entry 1).
_PARALLEL_TOL = 1e-12


@dataclass(frozen=True)
class Presolved:
    """The presolved disjunctive QP.

    Attributes:
        D: (C, n) class directions.
        base_l, base_u: (C,) plain bounds of each class (from the rows of ``A``).
        leaf_l, leaf_u: (C,) plain bounds intersected with every kept relaxed row.
        face_class: (f',) class of each kept face.
        face_l, face_u: (f',) enforced bounds of each kept face, in class units.
        table: (G', K') kept faces of each kept group, -1 padded.
        kept_group: (G',) original group of each kept group.
        face_pos: (f',) face index (position in its original group) of each kept face.
        fixed: (G,) face index that always holds, for dropped groups; -1 for kept groups.
        infeasible: whether the presolve proved the problem infeasible.
    """

    D: NDArray[np.float64]
    base_l: NDArray[np.float64]
    base_u: NDArray[np.float64]
    leaf_l: NDArray[np.float64]
    leaf_u: NDArray[np.float64]
    face_class: NDArray[np.int64]
    face_l: NDArray[np.float64]
    face_u: NDArray[np.float64]
    table: NDArray[np.int64]
    kept_group: NDArray[np.int64]
    face_pos: NDArray[np.int64]
    fixed: NDArray[np.int64]
    infeasible: bool

    def faces_of(self, decisions: NDArray[np.int64]) -> NDArray[np.int64]:
        """(G,) original face index per group from (G',) positions in the kept table."""
        faces = self.fixed.copy()
        chosen = self.table[np.arange(self.table.shape[0]), decisions]
        faces[self.kept_group] = self.face_pos[chosen]
        return faces

    def decisions_of(self, faces: NDArray[np.int64]) -> NDArray[np.int64]:
        """(G',) positions in the kept table of original face indices (-1 where the face is
        unknown or was dropped)."""
        faces = np.ascontiguousarray(faces, dtype=np.int64)
        if faces.shape != self.fixed.shape:
            raise ValueError(
                f"decisions_of: faces must have one entry per group, shape {self.fixed.shape}, "
                f"got {faces.shape}"
            )
        return kept_positions(faces, self.kept_group, self.table, self.face_pos)


class RowClasses(NamedTuple):
    """The classes of a stack of rows (each row ``s d``, :func:`row_classes_of`).

    Attributes:
        D: (C, n) class directions.
        cls: (k,) class of each row.
        scale: (k,) each row's scale ``s``.
    """

    D: NDArray[np.float64]
    cls: NDArray[np.int64]
    scale: NDArray[np.float64]


def presolve(qp: DisjunctiveQP, classes: RowClasses | None = None) -> Presolved:
    """Merge parallel rows and decide what bound tightening decides (see module docstring);
    the reductions run in one compiled pass (:func:`~mjformation.miqp.setup_kernels.
    class_bounds`). ``classes``: those of the rows ``[A; F]`` when already known
    (:class:`~mjformation.miqp.solve_memo.SolveMemo`), else computed."""
    m = qp.A.shape[0]
    D, cls, scale = row_classes_of(np.vstack([qp.A, qp.F])) if classes is None else classes
    base_l, base_u, leaf_l, leaf_u, face_l, face_u, fixed, keep_face, face_pos, infeasible = (
        class_bounds(
            cls,
            scale,
            np.concatenate([qp.l, qp.face_l]),
            np.concatenate([qp.u, qp.face_u]),
            qp.relax_l,
            qp.relax_u,
            D,
            m,
            qp.table,
            qp.group,
        )
    )
    kept_group = np.flatnonzero(fixed < 0)
    faces = np.flatnonzero(keep_face)
    new_group = np.searchsorted(kept_group, qp.group[faces])
    return Presolved(
        D=D,
        base_l=base_l,
        base_u=base_u,
        leaf_l=leaf_l,
        leaf_u=leaf_u,
        face_class=cls[m:][faces],
        face_l=face_l[faces],
        face_u=face_u[faces],
        table=face_table(new_group, kept_group.size),
        kept_group=kept_group,
        face_pos=face_pos[faces],
        fixed=fixed,
        infeasible=infeasible,
    )


def row_classes_of(rows: NDArray[np.float64]) -> RowClasses:
    """The classes of the (k, n) ``rows``: rows whose directions agree to
    :data:`_PARALLEL_TOL` share one."""
    if rows.shape[0] == 0:
        return RowClasses(np.zeros((0, rows.shape[1])), np.zeros(0, dtype=np.int64), np.ones(0))
    d, scale = row_directions(rows)
    first, cls = row_classes(d, np.round(d @ _weights(rows.shape[1]), 9), _PARALLEL_TOL)
    return RowClasses(d[first], cls, scale)


@functools.lru_cache(maxsize=8)
def _weights(n: int) -> NDArray[np.float64]:
    """Fixed projection weights that hash a direction to one number (seeded, so runs repeat)."""
    return np.random.default_rng(0).uniform(0.5, 1.5, n)
