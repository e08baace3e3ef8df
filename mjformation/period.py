"""What one control period did: the report :meth:`~mjformation.sim.Simulation.step` returns,
and the running minima over the period's physics steps it is built from.

Units: seconds, newtons, degrees, metres (clearances on the collision geometry).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mjformation.folds import fold_min
from mjformation.mpc import MPCStep


@dataclass(frozen=True)
class PeriodReport:
    """What one control period did (returned by :meth:`~mjformation.sim.Simulation.step`).

    Attributes:
        t_start: time at the start of the period (s).
        t_end: time at its end (s).
        mpc: each vehicle's MPC output, or None where no MPC ran (attitude/rotor overrides).
        commanded_thrust: (n,) commanded thrust magnitude ``|f|`` (N).
        commanded_tilt_deg: (n,) inclination of the commanded thrust (deg); nan under rotor
            overrides.
        clearance_obstacle: (n,) smallest vehicle-obstacle clearance over the period (m).
        clearance_vehicles: (P,) smallest clearance of each vehicle pair over the period (m),
            pairs in :attr:`~mjformation.sim.Simulation.pairs` order.
        new_contacts: contact events that started in this period.
    """

    t_start: float
    t_end: float
    mpc: tuple[MPCStep | None, ...]
    commanded_thrust: NDArray[np.float64]
    commanded_tilt_deg: NDArray[np.float64]
    clearance_obstacle: NDArray[np.float64]
    clearance_vehicles: NDArray[np.float64]
    new_contacts: int


@dataclass
class PeriodMeasures:
    """Running minima over one period's physics steps, and its new contacts (added by the
    caller)."""

    obstacle: NDArray[np.float64]
    vehicles: NDArray[np.float64]
    new_contacts: int = 0

    @classmethod
    def start(cls, n: int, pairs: int) -> PeriodMeasures:
        """No step yet, for ``n`` vehicles and ``pairs`` vehicle pairs."""
        return cls(np.full(n, np.inf), np.full(pairs, np.inf))

    def add(self, obstacle: NDArray[np.float64], vehicles: NDArray[np.float64]) -> None:
        """Take k physics steps' clearances, (k, n) vehicle-obstacle and (k, P) pairs (m)."""
        fold_min(self.obstacle, obstacle)
        fold_min(self.vehicles, vehicles)
