"""Running extrema folded in a block of physics steps at a time, with the bits of step by step.

``np.minimum``/``np.maximum`` are exact, so folding the block's own extremum into the running
one equals folding its rows in order, except for the sign of a zero (``min(0.0, -0.0)`` keeps
its first operand, and numpy's block reductions do not promise an order). A block whose
extremum is zero is therefore folded row by row.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def fold_min(running: NDArray[np.float64], rows: NDArray[np.float64]) -> None:
    """``running = minimum(running, row)`` for every row of ``rows`` (k, ...) in order, in place."""
    _fold(np.minimum, running, rows)


def fold_max(running: NDArray[np.float64], rows: NDArray[np.float64]) -> None:
    """``running = maximum(running, row)`` for every row of ``rows`` (k, ...) in order, in place."""
    _fold(np.maximum, running, rows)


def _fold(op: np.ufunc, running: NDArray[np.float64], rows: NDArray[np.float64]) -> None:
    if not len(rows):
        return
    block = op.reduce(rows, axis=0)
    if block.all():  # no zero (nan counts as non-zero and propagates either way)
        op(running, block, out=running)
        return
    for row in rows:
        op(running, row, out=running)
