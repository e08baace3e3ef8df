"""Axis-aligned box obstacles, shared by the world builder, the MPC and the metrics."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from mjformation.errors import FieldError

SWEEP_STEP = 0.25
"""Travel (m) of a moving box per segment of its path in :meth:`Box.sweep`: finer segments
hug the path closer, at one disjunction each in the MPC."""


@dataclass(frozen=True)
class Box:
    """An axis-aligned box ``[lower, upper]`` in the world frame (m), optionally moving.

    Attributes:
        name: MJCF name of the obstacle body/geom.
        lower: corner with the smallest coordinates at t = 0 (m).
        upper: corner with the largest coordinates at t = 0 (m).
        velocity: constant velocity of the whole box (m/s); zero for a static box.
    """

    name: str
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    velocity: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        for attr in ("lower", "upper", "velocity"):
            value = np.asarray(getattr(self, attr), dtype=float)
            if value.shape != (3,) or not np.all(np.isfinite(value)):
                raise FieldError(
                    attr, f"Box {self.name!r}: {attr} must be 3 finite numbers, got {value}"
                )
            object.__setattr__(self, attr, value)
        if np.any(self.upper <= self.lower):
            raise FieldError(
                "upper",
                f"Box {self.name!r}: upper {self.upper} must exceed lower {self.lower} "
                "on every axis; swap or correct the corners",
                "upper > lower on every axis (positive size)",
            )

    @property
    def center(self) -> NDArray[np.float64]:
        """Centre at t = 0 (m)."""
        return 0.5 * (self.lower + self.upper)

    @property
    def half_size(self) -> NDArray[np.float64]:
        """Half extents (m)."""
        return 0.5 * (self.upper - self.lower)

    def at(self, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Corners ``(lower, upper)`` at time ``t`` (s)."""
        shift = self.velocity * t
        return self.lower + shift, self.upper + shift

    def inflated(self, margin: float) -> Box:
        """The same box grown by ``margin`` (m) on every face."""
        return Box(self.name, self.lower - margin, self.upper + margin, self.velocity)

    @property
    def _speed(self) -> float:
        """|velocity| (m/s); 0 also when its square underflows."""
        return float(np.linalg.norm(self.velocity))

    def sweep(
        self, t_from: float, r_min: NDArray[np.float64], r_max: NDArray[np.float64], step: float
    ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
        """Boxes covering every place this box occupies from ``t_from`` (s) on, inside the
        arena ``[r_min, r_max]`` (m): ``(ids, lowers (s, 3), uppers (s, 3))``.

        The time axis is cut on a fixed grid (segment ``s`` spans ``[s dt, (s + 1) dt]`` with
        ``dt = step / |velocity|``, so ``ids`` name the same segment whatever ``t_from``), and
        each segment is covered by the bounding box of the box's two end positions: with
        constant velocity the box's path over the segment lies in it, so a point outside every
        one of them is never reached. Segments end when the box has left the arena on an axis
        it moves along (it cannot come back). A static box gives its own corners, once.
        """
        if self._speed == 0.0:
            return np.zeros(1, dtype=np.int64), self.lower[None, :], self.upper[None, :]
        first, end, dt, t_exit = self._segments(t_from, r_min, r_max, step)
        ids = np.arange(first, end, dtype=np.int64)
        if ids.size == 0:
            return np.zeros(0, dtype=np.int64), np.zeros((0, 3)), np.zeros((0, 3))
        starts = np.maximum(ids * dt, t_from)[:, None] * self.velocity
        ends = np.minimum((ids + 1) * dt, t_exit)[:, None] * self.velocity
        lowers = self.lower + np.minimum(starts, ends)
        uppers = self.upper + np.maximum(starts, ends)
        return ids, lowers, uppers

    def path_holds(
        self,
        points: NDArray[np.float64],
        t_from: float,
        r_min: NDArray[np.float64],
        r_max: NDArray[np.float64],
        step: float,
        margin: float,
    ) -> NDArray[np.bool_]:
        """(P,) whether each point (P, 3) (m) lies strictly within ``margin`` (m) of where the
        box goes from ``t_from`` (s) on, inside the arena ``[r_min, r_max]`` grown by
        ``margin`` (the :meth:`sweep` of ``step`` m of travel)."""
        _, lowers, uppers = self.sweep(t_from, r_min - margin, r_max + margin, step)
        near = points[:, None, :]
        inside = np.all((near > lowers - margin) & (near < uppers + margin), axis=-1)
        return np.any(inside, axis=1)

    def sweep_segments(
        self, t_from: float, r_min: NDArray[np.float64], r_max: NDArray[np.float64], step: float
    ) -> int:
        """How many boxes :meth:`sweep` gives (1 for a static box), without making them."""
        if self._speed == 0.0:
            return 1
        first, end, _, _ = self._segments(t_from, r_min, r_max, step)
        return end - first

    def _segments(
        self, t_from: float, r_min: NDArray[np.float64], r_max: NDArray[np.float64], step: float
    ) -> tuple[int, int, float, float]:
        """A moving box's segments from ``t_from`` on while it overlaps the arena: ids
        ``first .. end - 1``, the segment's duration ``dt`` (s) and the time it has left the
        arena (s). Before it enters (on the last of its moving axes to reach the arena) the
        box is outside it, as it is always when it misses the arena on an axis it does not
        move along: such segments hold no point of the arena and are left out."""
        moving = self.velocity != 0.0
        speed = np.abs(self.velocity[moving])
        ahead = np.where(self.velocity > 0, r_max - self.lower, self.upper - r_min)
        behind = np.where(self.velocity > 0, r_min - self.upper, self.lower - r_max)
        t_exit = float(np.min(ahead[moving] / speed))
        t_enter = float(np.max(behind[moving] / speed))
        misses = np.any(~moving & ((self.upper <= r_min) | (self.lower >= r_max)))
        dt = step / self._speed
        first = math.floor(max(t_from, t_enter) / dt)
        if misses or t_exit <= t_from or t_exit <= t_enter:
            return first, first, dt, t_exit
        return first, max(first, math.ceil(t_exit / dt)), dt, t_exit
