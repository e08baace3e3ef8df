"""Safety and quality measures of a closed-loop run, taken on the compiled MuJoCo model.

Clearance is measured on the real collision geometry with ``mujoco.mj_geomDistance`` (signed
distance between two geoms, negative when they penetrate), contacts are read from
``data.contact``. Both use the kinematics currently stored in ``data`` (``geom_xpos``,
``geom_xmat``): after ``mj_step`` that is the configuration at the start of the step, after
``mj_forward`` the current one.

Clearances are capped at ``distmax`` (m): a pair further apart than ``distmax`` reports
``distmax``. Bounding volumes (spheres around vehicle geoms, world-frame boxes around obstacle
geoms) give a lower bound per geom pair; pairs whose bound exceeds the cap, or the best
distance already found for their vehicle (pair), never reach the narrow phase, so the cost per
physics step grows with the number of *near* geom pairs only and the result is exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import combinations
from typing import TYPE_CHECKING

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from mjformation.world import World

DEFAULT_DISTMAX = 1.0
"""Clearance cap (m): distances beyond it are reported as this value."""

CONTACT_DEBOUNCE = 0.5
"""A touch within this time (s) of the same pair's last touch continues that contact event
(the bounces of one impact are one collision)."""

TAKEOFF_HEIGHT = 0.05
"""Climb above the starting CoM height (m) after which a vehicle counts as airborne."""


@dataclass(frozen=True)
class Clearances:
    """Clearances of one configuration (m), capped at the meter's ``distmax``.

    Attributes:
        obstacle: (n,) smallest signed distance from vehicle i's collision geoms to any
            obstacle geom (``distmax`` when there is no obstacle).
        vehicles: (P,) smallest signed distance between the collision geoms of each vehicle
            pair, in the order of :attr:`ClearanceMeter.pairs`.
    """

    obstacle: NDArray[np.float64]
    vehicles: NDArray[np.float64]


class ClearanceMeter:
    """Geometric clearances vehicle-obstacle and vehicle-vehicle on the collision geoms.

    Args:
        world: the built world; its ``vehicle_geom_ids(i)`` and ``obstacle_geom_ids`` name
            the geoms measured.
        distmax: cap and narrow-phase cutoff (m); must be positive.
    """

    def __init__(self, world: World, distmax: float = DEFAULT_DISTMAX) -> None:
        if not distmax > 0.0:
            raise ValueError(f"distmax must be positive (m), got {distmax}")
        self._model = world.model
        self._data = world.data
        self.distmax = float(distmax)
        self.n_vehicles = world.n_vehicles
        self.pairs: list[tuple[int, int]] = list(combinations(range(self.n_vehicles), 2))
        vehicle_geoms = [
            np.asarray(world.vehicle_geom_ids(i), dtype=int) for i in range(self.n_vehicles)
        ]
        obstacle_geoms = np.asarray(world.obstacle_geom_ids, dtype=int)
        # Every measured geom pair (a, b) with its result slot: slot i < n is vehicle i against
        # the obstacles, slot n + p is vehicle pair p. Obstacle pairs come first.
        obstacle_pairs = [
            (i, int(a), int(b))
            for i, geoms in enumerate(vehicle_geoms)
            for a in geoms
            for b in obstacle_geoms
        ]
        vehicle_pairs = [
            (self.n_vehicles + p, int(a), int(b))
            for p, (i, j) in enumerate(self.pairs)
            for a in vehicle_geoms[i]
            for b in vehicle_geoms[j]
        ]
        table = np.array(obstacle_pairs + vehicle_pairs, dtype=int).reshape(-1, 3)
        self._n_obstacle_pairs = len(obstacle_pairs)
        self._slots, self._geom_a, self._geom_b = table.T.copy()
        self._radius_a = self._model.geom_rbound[self._geom_a]
        self._radius_b = self._model.geom_rbound[self._geom_b]
        self._n_slots = self.n_vehicles + len(self.pairs)

    def _lower_bounds(self) -> NDArray[np.float64]:
        """A lower bound on the distance of every geom pair (m), from bounding volumes.

        Vehicle geoms are bounded by spheres (``geom_rbound``); obstacle geoms by their
        world-frame axis-aligned boxes (from ``geom_aabb``), which are exact for the
        axis-aligned obstacle boxes. The bounds hold for penetration too: separating the
        bounding volumes separates the geoms, so the signed distance of the geoms is at least
        the (signed) one of their bounding volumes.
        """
        data, model = self._data, self._model
        xpos = data.geom_xpos
        centre_a = xpos[self._geom_a]
        k = self._n_obstacle_pairs
        lower = np.empty(self._slots.size)
        if k:
            b = self._geom_b[:k]
            rot = data.geom_xmat[b].reshape(-1, 3, 3)
            aabb = model.geom_aabb[b]  # (centre, half size) in the geom frame
            centre_b = xpos[b] + np.einsum("kij,kj->ki", rot, aabb[:, :3])
            half_b = np.einsum("kij,kj->ki", np.abs(rot), aabb[:, 3:])
            # Signed distance of the sphere centre to the box (negative inside), minus radius.
            q = np.abs(centre_a[:k] - centre_b) - half_b
            signed = np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)
            lower[:k] = signed - self._radius_a[:k]
        if k < lower.size:
            gap = np.linalg.norm(centre_a[k:] - xpos[self._geom_b[k:]], axis=1)
            lower[k:] = gap - self._radius_a[k:] - self._radius_b[k:]
        return lower

    def measure(self) -> Clearances:
        """Clearances of the configuration in ``data`` (see the module docstring).

        Candidate pairs (lower bound below the cap) are visited in increasing lower bound; a
        pair whose bound is not below its slot's best distance so far cannot change the
        result and is skipped, so the result equals the minimum over all pairs.
        """
        best = [self.distmax] * self._n_slots
        if self._slots.size:
            lower = self._lower_bounds()
            candidates = np.flatnonzero(lower < self.distmax)
            order = candidates[np.argsort(lower[candidates], kind="stable")]
            model, data, cap = self._model, self._data, self.distmax
            for slot, a, b, bound in zip(
                self._slots[order].tolist(),
                self._geom_a[order].tolist(),
                self._geom_b[order].tolist(),
                lower[order].tolist(),
                strict=True,
            ):
                if bound < best[slot]:
                    dist = mujoco.mj_geomDistance(model, data, a, b, cap, None)
                    if dist < best[slot]:
                        best[slot] = dist
        result = np.array(best)
        return Clearances(obstacle=result[: self.n_vehicles], vehicles=result[self.n_vehicles :])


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
        if not self._airborne.all():
            climbed = data.qpos[self._z_idx] > self._start_z + TAKEOFF_HEIGHT
            self._airborne |= climbed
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


def tilt_deg(rotation: ArrayLike) -> float:
    """Angle between the body z axis and the world z axis (deg), from a body-to-world DCM."""
    r33 = float(np.asarray(rotation, dtype=float)[2, 2])
    return float(np.degrees(np.arccos(np.clip(r33, -1.0, 1.0))))


def quaternion_tilt_deg(quaternions: ArrayLike) -> NDArray[np.float64]:
    """Angle between body z and world z (deg) of quaternions (..., 4) in (w, x, y, z), any norm.

    Uses ``R33 = (w^2 - x^2 - y^2 + z^2) / |q|^2``, the (3, 3) entry of the body-to-world DCM.
    """
    q = np.asarray(quaternions, dtype=float)
    w, x, y, z = np.moveaxis(q, -1, 0)
    r33 = (w * w - x * x - y * y + z * z) / (w * w + x * x + y * y + z * z)
    return np.asarray(np.degrees(np.arccos(np.clip(r33, -1.0, 1.0))))


def thrust_tilt_deg(thrust_vector: ArrayLike) -> float:
    """Inclination ``phi = acos(f_z / |f|)`` of a thrust vector (deg), the paper's (2)."""
    f = np.asarray(thrust_vector, dtype=float)
    norm = float(np.linalg.norm(f))
    if norm == 0.0:
        return 0.0
    return float(np.degrees(np.arccos(np.clip(f[2] / norm, -1.0, 1.0))))


def rms(errors: NDArray[np.float64]) -> float:
    """Root mean square of error vectors (last axis = components) or scalars; nan if empty."""
    values = np.asarray(errors, dtype=float)
    if values.size == 0:
        return float("nan")
    squared = np.sum(values**2, axis=-1) if values.ndim > 1 else values**2
    return float(np.sqrt(np.mean(squared)))
