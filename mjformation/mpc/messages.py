"""What a vehicle's MPC broadcasts to its neighbours: its committed CoM trajectory."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mjformation.values import is_real, is_whole

Array = NDArray[np.float64]


@dataclass(frozen=True)
class NeighbourPlan:
    """What a vehicle broadcasts every period: its committed plan (see
    :mod:`mjformation.mpc.commitment`).

    Attributes:
        sender: index of the broadcasting vehicle.
        stamp: time (s) the message was sent.
        positions: (K, 3) committed positions (m, world frame) at ``origin + j Ts``; at rest
            from the last one on.
        origin: time (s) of ``positions[0]``; None = ``stamp``.
    """

    sender: int
    stamp: float
    positions: Array
    origin: float | None = None

    @property
    def start(self) -> float:
        """Time (s) of ``positions[0]``."""
        return self.stamp if self.origin is None else self.origin

    def restamped(self, stamp: float) -> NeighbourPlan:
        """This plan sent again at ``stamp`` (s): only the new time is checked (the rest was,
        when this plan was made), so a plan broadcast every period is checked once."""
        _check_time("stamp", stamp)
        plan = object.__new__(NeighbourPlan)
        for field in dataclasses.fields(self):
            object.__setattr__(plan, field.name, getattr(self, field.name))
        object.__setattr__(plan, "stamp", stamp)
        return plan

    def __post_init__(self) -> None:
        if not is_whole(self.sender):
            raise ValueError(f"NeighbourPlan.sender must be a vehicle index, got {self.sender!r}")
        _check_time("stamp", self.stamp)
        if self.origin is not None:
            _check_time("origin", self.origin)
        try:
            pos = np.asarray(self.positions, dtype=float)
        except (TypeError, ValueError) as err:
            raise ValueError(
                f"NeighbourPlan.positions must be a finite (K >= 1, 3) array, got "
                f"{self.positions!r}"
            ) from err
        if pos.ndim != 2 or pos.shape[0] < 1 or pos.shape[1] != 3 or not np.all(np.isfinite(pos)):
            raise ValueError(
                f"NeighbourPlan.positions must be a finite (K >= 1, 3) array, got shape {pos.shape}"
            )
        object.__setattr__(self, "positions", pos)


def _check_time(name: str, value: float) -> None:
    """A ValueError naming ``NeighbourPlan.<name>`` unless ``value`` is a finite time (s)."""
    if not is_real(value) or not np.isfinite(value):
        raise ValueError(f"NeighbourPlan.{name} must be a finite time (s), got {value!r}")
