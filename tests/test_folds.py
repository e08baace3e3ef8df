"""Running extrema folded a block at a time: the numbers of folding row by row in NumPy."""

from __future__ import annotations

import numpy as np
import pytest

from mjformation.folds import fold_max, fold_min


@pytest.mark.parametrize(("fold", "op"), [(fold_min, np.minimum), (fold_max, np.maximum)])
def test_a_block_folds_as_its_rows_one_by_one_zeros_signs_and_nan_included(fold, op) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(3)
    values = np.array([0.0, -0.0, 1.0, -1.0, np.inf, -np.inf, np.nan, 2.5])
    for _ in range(200):
        rows = rng.choice(values, size=(rng.integers(0, 6), 4))
        running = rng.choice(values, size=4)
        expected = running.copy()
        for row in rows:
            op(expected, row, out=expected)
        fold(running, rows)
        assert np.array_equal(running.view(np.int64), expected.view(np.int64))  # every bit
    with pytest.raises(ValueError, match=r"fold: rows must be \(k, m\)"):
        fold(np.zeros(3), np.zeros((2, 4)))
