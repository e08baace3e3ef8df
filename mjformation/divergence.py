"""How a diverged simulation is recognised (used after every physics step).

MuJoCo's own reaction to a blown-up state is to reset it silently (``mjDSBL_AUTORESET`` off,
the default); :class:`~mjformation.world.World` turns that off, and :func:`divergence` names
the first sign instead: a MuJoCo warning on bad state, control or full buffers, a non-finite
``qpos`` or ``qvel``, or a vehicle lost far outside the arena. Units: metres, world frame.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np
from numba import types as nt
from numpy.typing import ArrayLike, NDArray

from mjformation.compiled import jit

_READ1 = nt.Array(nt.float64, 1, "A", readonly=True)

if TYPE_CHECKING:
    from mjformation.world import World

LOST_MARGIN = 100.0
"""A vehicle whose CoM is this far outside the arena (m, on any axis) counts as lost: the
simulation has left the region it models (the floor, the MPC's arena rows)."""

DIVERGENCE_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADCTRL,
    mujoco.mjtWarning.mjWARN_CONTACTFULL,
    mujoco.mjtWarning.mjWARN_CNSTRFULL,
)
"""MuJoCo warnings after which the physics is no longer trusted (bad state, bad control
zeroed by MuJoCo, contact or constraint buffers full)."""


class DivergenceError(RuntimeError):
    """The physics diverged (see :func:`divergence`); the message names the cause."""


def divergence(
    world: World,
    arena_low: ArrayLike | None = None,
    arena_high: ArrayLike | None = None,
) -> str | None:
    """What shows that the physics of ``world`` diverged, or None when nothing does.

    Checks, in this order: MuJoCo's warnings on bad state, control or full buffers
    (:data:`DIVERGENCE_WARNINGS`, counted since the last reset), non-finite ``qpos`` or
    ``qvel``, and, when the arena is given, a vehicle CoM more than :data:`LOST_MARGIN`
    outside it.

    Args:
        world: the world, after a physics step.
        arena_low, arena_high: arena corners (3,) in the world frame (m), or None.

    Raises:
        ValueError: if the arena corners are not of shape (3,).
    """
    data = world.data
    adr = world.com_qpos_adr
    low, high = _NO_ARENA, _NO_ARENA
    if arena_low is not None and arena_high is not None:
        low, high = np.asarray(arena_low, dtype=float), np.asarray(arena_high, dtype=float)
        if low.shape != (3,) or high.shape != (3,):
            raise ValueError(
                f"divergence: arena_low and arena_high must be (3,) corners (m), got shapes "
                f"{low.shape} and {high.shape}"
            )
    sign, index, worst = first_sign(*watched(world), low, high)
    if sign == NONE:
        return None
    if sign == _WARNING:
        warning = mujoco.mjtWarning(index)
        text = mujoco.mju_warningText(warning, data.warning[warning].lastinfo)
        return f"MuJoCo {warning.name}: {text}"
    if sign in (_QPOS, _QVEL):
        return f"non-finite {'qpos' if sign == _QPOS else 'qvel'} at index {index}"
    com = data.qpos[adr[index] : adr[index] + 3].tolist()
    return (
        f"vehicle {world.vehicles[index].index} lost {worst:.1f} m outside the arena "
        f"(CoM {[round(c, 1) for c in com]} m; lost beyond {LOST_MARGIN:g} m)"
    )


NONE, _WARNING, _QPOS, _QVEL, _LOST = range(5)
"""The kinds of sign :func:`first_sign` returns; ``NONE``: no sign."""
_WATCHED = np.array([int(w) for w in DIVERGENCE_WARNINGS], dtype=np.int64)
_NO_ARENA = np.empty(0)


def watched(world: World) -> tuple[NDArray[Any], ...]:
    """:func:`first_sign`'s arguments before the arena: the warning counters, the watched
    warnings, ``qpos``, ``qvel`` and the vehicles' CoM addresses (views of ``world.data``, valid
    while it lives)."""
    data = world.data
    return data.warning.number, _WATCHED, data.qpos, data.qvel, world.com_qpos_adr


FIRST_SIGN_TYPES = (
    nt.int32[:],
    nt.int64[:],
    nt.float64[:],
    nt.float64[:],
    nt.int64[:],
    _READ1,
    _READ1,
)
"""The argument types of :func:`first_sign` (for the kernels that call it)."""


@jit(*FIRST_SIGN_TYPES)
def first_sign(
    counts: NDArray[np.int32],
    watched: NDArray[np.int64],
    qpos: NDArray[np.float64],
    qvel: NDArray[np.float64],
    com_adr: NDArray[np.int64],
    low: NDArray[np.float64],
    high: NDArray[np.float64],
) -> tuple[int, int, float]:
    """The first sign, in :func:`divergence`'s order: (kind, index, gap). A warning (its
    number), a non-finite qpos / qvel entry (its index), a vehicle CoM (at ``qpos[com_adr[i]]``)
    more than ``LOST_MARGIN`` outside ``[low, high]`` (the farthest: i and its gap, m); an
    empty arena is not checked."""
    for warning in watched:
        if counts[warning]:
            return _WARNING, warning, 0.0
    for kind, values in ((_QPOS, qpos), (_QVEL, qvel)):
        for k in range(values.size):
            if not math.isfinite(values[k]):
                return kind, k, 0.0
    worst, lost = LOST_MARGIN, -1
    if low.size:
        for i in range(com_adr.size):
            for k in range(3):
                x = qpos[com_adr[i] + k]
                gap = max(low[k] - x, x - high[k])
                if gap > worst:
                    worst, lost = gap, i
    if lost < 0:
        return NONE, 0, 0.0
    return _LOST, lost, worst
