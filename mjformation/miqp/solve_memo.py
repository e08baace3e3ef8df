"""What a branch-and-bound keeps from one disjunctive solve for the next.

A controller hands its solver a problem every period whose matrices change less than its
vectors: the cost ``P`` never, the rows only when a neighbour or a box comes into range or a
row is pruned as unreachable. In the paper scenario, of 1006 commits (three vehicles, 20 s)
46 % had bitwise the rows of that vehicle's last commit, 90 % its class rows
(:mod:`mjformation.miqp.presolve`). So a solve takes over

* the row classes of its rows ``[A; F]`` when they are bitwise those of the last solve;
* the DAQP workspace (:class:`~mjformation.miqp.node_dense.DenseNodeQP`, the factor of ``P``
  and the transformed class rows) when ``P`` and the class rows are bitwise the last ones:
  re-costed with the new ``q``.

Each is what the same computation on the same bits gives, so a solve's numbers are the same
with or without the memo, bit for bit. A memo belongs to one :class:`~mjformation.miqp.
BranchAndBound`; like the workspace it holds, it is not for concurrent solves.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from mjformation.miqp.node_dense import DenseNodeQP, same_bits
from mjformation.miqp.presolve import RowClasses, row_classes_of


class SolveMemo:
    """The last solve's row classes (with its rows) and dense node workspace."""

    def __init__(self) -> None:
        self._rows: NDArray[np.float64] | None = None  # the last rows [A; F]
        self._classes: RowClasses | None = None
        self._workspace: DenseNodeQP | None = None

    def classes(self, A: NDArray[np.float64], F: NDArray[np.float64]) -> RowClasses:
        """The classes of the rows ``[A; F]`` (:func:`~mjformation.miqp.presolve.
        row_classes_of`), the last ones when the rows are bitwise the last rows."""
        m = A.shape[0]
        last = self._rows
        if (
            last is not None
            and self._classes is not None
            and last.shape == (m + F.shape[0], A.shape[1])
            and same_bits(last[:m], A)
            and same_bits(last[m:], F)
        ):
            return self._classes
        rows = np.vstack([A, F]).astype(float, copy=False)  # a new array: the memo's own
        classes = row_classes_of(rows)
        self._rows, self._classes = rows, classes
        return classes

    def workspace(
        self, P: NDArray[np.float64], q: NDArray[np.float64], D: NDArray[np.float64]
    ) -> DenseNodeQP:
        """The dense node workspace of ``P``, ``q`` and the class rows ``D``: the last one,
        re-costed, when it was set up with bitwise this ``P`` and ``D``, else a new one."""
        last = self._workspace
        if last is not None and last.serves(P, D):
            last.recost(q)
            return last
        self._workspace = DenseNodeQP(P, q, D)
        return self._workspace
