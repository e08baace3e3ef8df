"""Axis-aligned box obstacles, shared by the world builder, the MPC and the metrics."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from mjformation.errors import FieldError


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
