"""Running extrema folded in a block of physics steps at a time, with the bits of step by step.

One compiled pass folds the block's rows into the running extremum in order, each entry as
``np.minimum``/``np.maximum`` would (nan propagates; a tie gives the second operand, so a
zero's sign is that of folding row by row in NumPy).
"""

from __future__ import annotations

import numpy as np
from numba import types as nt
from numpy.typing import NDArray

from mjformation.compiled import jit, maximum, minimum


def fold_min(running: NDArray[np.float64], rows: NDArray[np.float64]) -> None:
    """``running = minimum(running, row)`` for every row of ``rows`` (k, m) in order, in place
    (``running`` (m,))."""
    _fold(running, _rows_of(running, rows), True)


def fold_max(running: NDArray[np.float64], rows: NDArray[np.float64]) -> None:
    """``running = maximum(running, row)`` for every row of ``rows`` (k, m) in order, in place
    (``running`` (m,))."""
    _fold(running, _rows_of(running, rows), False)


def _rows_of(running: NDArray[np.float64], rows: NDArray[np.float64]) -> NDArray[np.float64]:
    """``rows`` as the kernel takes them, checked against ``running``."""
    block = np.ascontiguousarray(rows, dtype=float)
    if running.ndim != 1 or block.ndim != 2 or block.shape[1] != running.size:
        raise ValueError(
            f"fold: rows must be (k, m) for a running (m,) extremum, got {block.shape} and "
            f"{running.shape}"
        )
    return block


@jit(nt.float64[::1], nt.Array(nt.float64, 2, "C", readonly=True), nt.boolean)
def _fold(running: NDArray[np.float64], rows: NDArray[np.float64], least: bool) -> None:
    for row in range(rows.shape[0]):
        for j in range(running.size):
            x = rows[row, j]
            running[j] = minimum(running[j], x) if least else maximum(running[j], x)
