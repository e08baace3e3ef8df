"""Type tests for values that cross the public API: real and whole numbers, numpy's scalars
included, never a bool (``True`` is no time, index or count)."""

from __future__ import annotations

from typing import Any

import numpy as np


def is_real(value: Any) -> bool:
    """An int or float (numpy's too), not a bool; it may still be inf or NaN."""
    return not isinstance(value, bool) and isinstance(value, int | float | np.integer | np.floating)


def is_whole(value: Any) -> bool:
    """An int (numpy's too), not a bool."""
    return not isinstance(value, bool) and isinstance(value, int | np.integer)
