"""How a diverged simulation is recognised (used after every physics step).

MuJoCo's own reaction to a blown-up state is to reset it silently (``mjDSBL_AUTORESET`` off,
the default); :class:`~mjformation.world.World` turns that off, and :func:`divergence` names
the first sign instead: a MuJoCo warning on bad state, control or full buffers, a non-finite
``qpos`` or ``qvel``, or a vehicle lost far outside the arena. Units: metres, world frame.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import mujoco
import numpy as np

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
    arena_low: Sequence[float] | None = None,
    arena_high: Sequence[float] | None = None,
) -> str | None:
    """What shows that the physics of ``world`` diverged, or None when nothing does.

    Checks, in this order: MuJoCo's warnings on bad state, control or full buffers
    (:data:`DIVERGENCE_WARNINGS`, counted since the last reset), non-finite ``qpos`` or
    ``qvel``, and, when the arena is given, a vehicle CoM more than :data:`LOST_MARGIN`
    outside it.

    Args:
        world: the world, after a physics step.
        arena_low, arena_high: arena corners (3,) in the world frame (m), or None.
    """
    data = world.data
    counts = data.warning.number.tolist()  # one read of MuJoCo's counters
    for warning in DIVERGENCE_WARNINGS:
        if counts[warning]:
            text = mujoco.mju_warningText(warning, data.warning[warning].lastinfo)
            return f"MuJoCo {warning.name}: {text}"
    q = data.qpos.tolist()  # plain floats: a few vehicles, checked after every step
    if not math.isfinite(sum(q) + sum(data.qvel.tolist())):  # nan and inf propagate
        for name, values in (("qpos", data.qpos), ("qvel", data.qvel)):
            finite = np.isfinite(values)
            if not finite.all():
                return f"non-finite {name} at index {int(np.argmin(finite))}"
    if arena_low is None or arena_high is None:
        return None
    worst, lost = LOST_MARGIN, None
    for handles in world.vehicles:
        for k in range(3):
            x = q[handles.qpos_adr + k]
            gap = max(arena_low[k] - x, x - arena_high[k])
            if gap > worst:
                worst, lost = gap, handles
    if lost is None:
        return None
    com = q[lost.qpos_adr : lost.qpos_adr + 3]
    return (
        f"vehicle {lost.index} lost {worst:.1f} m outside the arena "
        f"(CoM {[round(c, 1) for c in com]} m; lost beyond {LOST_MARGIN:g} m)"
    )
