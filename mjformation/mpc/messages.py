"""What a vehicle's MPC broadcasts to its neighbours: its predicted CoM trajectory."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class NeighbourPlan:
    """What a vehicle broadcasts: its predicted CoM positions.

    Attributes:
        sender: index of the broadcasting vehicle.
        stamp: time (s) of ``positions[0]``.
        positions: (K, 3) predicted positions (m, world frame) at ``stamp + j Ts``.
    """

    sender: int
    stamp: float
    positions: Array

    def __post_init__(self) -> None:
        pos = np.asarray(self.positions, dtype=float)
        if pos.ndim != 2 or pos.shape[0] < 1 or pos.shape[1] != 3 or not np.all(np.isfinite(pos)):
            raise ValueError(
                f"NeighbourPlan.positions must be a finite (K >= 1, 3) array, got shape {pos.shape}"
            )
        object.__setattr__(self, "positions", pos)
