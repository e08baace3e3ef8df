"""How the package compiles its inner loops (numba): one signature each, at import, cached."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numba
from numba import types as nt


def jit(*signature: nt.Type) -> Callable[[Callable[..., Any]], Any]:
    """Compile at import for exactly ``signature``, cached on disk next to the module; other
    argument types are refused, so no compilation ever lands in a control period."""
    return numba.njit([signature], cache=True, nogil=True)
