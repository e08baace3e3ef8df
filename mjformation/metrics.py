"""Safety and quality measures of a closed-loop run, taken on the compiled MuJoCo model.

Contacts are read from ``data.contact`` after each step; tilts come from the attitudes.
Clearances (``mj_geomDistance`` on the collision geometry) are measured by
:class:`~mjformation.clearance.ClearanceMeter`, re-exported here with its result type.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from mjformation.clearance import DEFAULT_DISTMAX, ClearanceMeter, Clearances

if TYPE_CHECKING:
    from mjformation.world import World

__all__ = [
    "CONTACT_DEBOUNCE",
    "DEFAULT_DISTMAX",
    "TAKEOFF_HEIGHT",
    "ClearanceMeter",
    "Clearances",
    "ContactEvent",
    "ContactMonitor",
    "quaternion_tilt_deg",
    "rms",
    "thrust_tilt_deg",
]

CONTACT_DEBOUNCE = 0.5
"""A touch within this time (s) of the same pair's last touch continues that contact event
(the bounces of one impact are one collision)."""

TAKEOFF_HEIGHT = 0.05
"""Climb above the starting CoM height (m) after which a vehicle counts as airborne."""


@dataclass(frozen=True)
class ContactEvent:
    """The start of a contact between a vehicle and something else.

    Attributes:
        time: simulation time when the contact was first seen (s).
        vehicle: index of the vehicle.
        other: name of the other geom's vehicle ("quad{j}") or of the other geom.
    """

    time: float
    vehicle: int
    other: str


class ContactMonitor:
    """Counts contacts involving a vehicle, read from ``data.contact`` after each step.

    A contact event starts when two vehicles, or a vehicle and a non-vehicle geom, touch
    after not touching for :data:`CONTACT_DEBOUNCE`: a vehicle resting on a box for a
    second, or bouncing on it, is one event, not five hundred, and two vehicles touching is
    one event (recorded on the higher-index vehicle). Contacts between geoms of the same
    vehicle are ignored.

    A vehicle whose collision geometry starts within :data:`TAKEOFF_HEIGHT` of the floor geom
    is on the ground: its floor contacts are ignored until it is airborne, i.e. its CoM has
    climbed :data:`TAKEOFF_HEIGHT` above where it started. A vehicle starting higher is
    airborne from the start. Build the monitor while ``world.data`` holds the kinematics of
    the initial state (as after ``World.reset``).

    Args:
        world: the built world.
        floor_geom_id: id of the floor geom, or None when the scene has none.
    """

    def __init__(self, world: World, floor_geom_id: int | None) -> None:
        self._world = world
        self._floor = -1 if floor_geom_id is None else int(floor_geom_id)
        owner = np.full(world.model.ngeom, -1, dtype=int)
        for i in range(world.n_vehicles):
            owner[np.asarray(world.vehicle_geom_ids(i), dtype=int)] = i
        self._owner = owner
        self._z_idx = np.array([h.qpos_adr + 2 for h in world.vehicles], dtype=int)
        self._start_z = world.data.qpos[self._z_idx].copy()
        self._airborne = np.ones(world.n_vehicles, dtype=bool)
        if self._floor >= 0:
            for i in range(world.n_vehicles):
                height = min(
                    mujoco.mj_geomDistance(
                        world.model, world.data, int(g), self._floor, TAKEOFF_HEIGHT, None
                    )
                    for g in world.vehicle_geom_ids(i)
                )
                self._airborne[i] = height >= TAKEOFF_HEIGHT
        self._all_airborne = bool(self._airborne.all())
        self._last_touch: dict[tuple[int, int], float] = {}
        self.events: list[ContactEvent] = []

    @property
    def count(self) -> int:
        """Number of contact events so far."""
        return len(self.events)

    def update(self, time: float) -> int:
        """Reads the current contacts; returns how many new contact events started.

        Args:
            time: simulation time stamped on new events (s).
        """
        world = self._world
        data = world.data
        if not self._all_airborne:
            climbed = data.qpos[self._z_idx] > self._start_z + TAKEOFF_HEIGHT
            self._airborne |= climbed
            self._all_airborne = bool(self._airborne.all())
        if data.ncon == 0:
            return 0
        n = world.n_vehicles
        current: set[tuple[int, int]] = set()
        for c in range(data.ncon):
            g1 = int(data.contact.geom1[c])
            g2 = int(data.contact.geom2[c])
            for mine, theirs in ((g1, g2), (g2, g1)):
                i = self._owner[mine]
                if i < 0:
                    continue
                j = self._owner[theirs]
                if i <= j:  # same vehicle, or a vehicle pair (counted from its higher index)
                    continue
                if theirs == self._floor and not self._airborne[i]:
                    continue
                # Other vehicles are keyed by index, everything else by geom id (offset by n).
                current.add((int(i), int(j) if j >= 0 else n + theirs))
        new = sorted(
            pair
            for pair in current
            if time - self._last_touch.get(pair, -math.inf) > CONTACT_DEBOUNCE
        )
        for pair in current:
            self._last_touch[pair] = time
        for vehicle, key in new:
            other = f"quad{key}" if key < n else self._geom_name(key - n)
            self.events.append(ContactEvent(time=time, vehicle=vehicle, other=other))
        return len(new)

    def _geom_name(self, geom_id: int) -> str:
        name = mujoco.mj_id2name(self._world.model, mujoco.mjtObj.mjOBJ_GEOM, geom_id)
        return name if name else f"geom{geom_id}"


def quaternion_tilt_deg(quaternions: ArrayLike) -> NDArray[np.float64]:
    """Angle between body z and world z (deg) of quaternions (..., 4) in (w, x, y, z), any norm.

    Uses ``R33 = (w^2 - x^2 - y^2 + z^2) / |q|^2``, the (3, 3) entry of the body-to-world DCM.
    """
    sq = np.square(np.asarray(quaternions, dtype=float))  # the squares w^2, x^2, y^2, z^2
    w, x, y, z = sq[..., 0], sq[..., 1], sq[..., 2], sq[..., 3]
    r33 = (w - x - y + z) / (w + x + y + z)
    return np.asarray(np.degrees(np.arccos(np.minimum(np.maximum(r33, -1.0), 1.0))))


def thrust_tilt_deg(thrust_vector: ArrayLike) -> float:
    """Inclination ``phi = acos(f_z / |f|)`` of a thrust vector (deg), the paper's (2)."""
    f = np.asarray(thrust_vector, dtype=float)
    norm = float(np.linalg.norm(f))
    if norm == 0.0:
        return 0.0
    return float(np.degrees(np.arccos(np.minimum(np.maximum(f[2] / norm, -1.0), 1.0))))


def rms(errors: NDArray[np.float64]) -> float:
    """Root mean square of error vectors (last axis = components) or scalars; nan if empty."""
    values = np.asarray(errors, dtype=float)
    if values.size == 0:
        return float("nan")
    squared = np.sum(values**2, axis=-1) if values.ndim > 1 else values**2
    return float(np.sqrt(np.mean(squared)))
