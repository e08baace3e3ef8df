"""Keeping CPython's full garbage-collector sweeps out of the control periods.

The collector's oldest generation is swept when enough objects have survived the younger
ones, and a sweep walks every tracked object the process holds: about 90 000 once a
simulation is built (modules, MuJoCo, SciPy, the scene), 20-150 ms here. It lands in whichever
period allocates the triggering container, as a deadline miss that no planning code causes.

:func:`frozen_heap` moves every object alive when it is entered into the collector's
permanent generation (``gc.freeze``), which sweeps skip, and back into the oldest generation
when it is left (``gc.unfreeze``): a sweep inside it walks only what was made inside it, and
outside it the collector behaves as before. Objects freed by reference counting are freed
as always; only reference cycles made of objects that were alive at entry wait for a sweep
outside it, which between back-to-back periods may not come before the run ends (the control
loop makes none: 0 cyclic garbage objects over 8 s of ``swap``). Both calls are constant
time. Only the outermost of nested uses freezes and unfreezes, and ``gc.unfreeze`` also
returns what a caller had frozen before (``gc.freeze`` before a fork, say) to the oldest
generation.
"""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager

_depth = 0


@contextmanager
def frozen_heap() -> Iterator[None]:
    """Within the block, collector sweeps skip every object alive when the outermost such
    block began."""
    global _depth
    if _depth == 0:
        gc.freeze()
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
        if _depth == 0:
            gc.unfreeze()
