"""Safety and quality measures of a closed-loop run, taken on the compiled MuJoCo model.

Clearance is measured on the real collision geometry with ``mujoco.mj_geomDistance`` (signed
distance between two geoms, negative when they penetrate), contacts are read from
``data.contact``. Both use the kinematics currently stored in ``data`` (``geom_xpos``,
``geom_xmat``): after ``mj_step`` that is the configuration at the start of the step, after
``mj_forward`` the current one.

Clearances are capped at ``distmax`` (m): a pair further apart than ``distmax`` reports
``distmax``. Bounding volumes give lower bounds on the distance: spheres around vehicle geoms,
world-frame boxes around obstacle geoms (read once for obstacles that cannot move). With many
geom pairs (:data:`BLOCK_FILTER_ROWS`) a first level, one sphere per vehicle against the
obstacle boxes and the other vehicles' spheres, keeps only the near vehicle-obstacle and
vehicle-vehicle slots before the geom pairs are bounded. Pairs whose bound
exceeds the cap, or the best distance already found for their slot, never reach the narrow
phase, so the cost per physics step grows with the number of *near* pairs only, and the result
is the minimum over all geom pairs (exact).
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
            the geoms measured. Build the meter while ``world.data`` holds valid kinematics
            (as after ``World.reset``): the vehicle spheres and the boxes of obstacles that
            cannot move are taken from it once.
        distmax: cap and narrow-phase cutoff (m); must be positive.
    """

    def __init__(self, world: World, distmax: float = DEFAULT_DISTMAX) -> None:
        if not distmax > 0.0:
            raise ValueError(f"distmax must be positive (m), got {distmax}")
        model, data = world.model, world.data
        self._model, self._data = model, data
        self.distmax = float(distmax)
        n = self.n_vehicles = world.n_vehicles
        self.pairs: list[tuple[int, int]] = list(combinations(range(n), 2))
        geoms = [np.asarray(world.vehicle_geom_ids(i), dtype=int) for i in range(n)]
        self._obstacles = np.asarray(world.obstacle_geom_ids, dtype=int)
        n_obs = self._obstacles.size
        # One row per measured geom pair: (result slot, block, vehicle geom a, other geom b),
        # the obstacle rows first. Slot i < n is vehicle i against the obstacles, slot n + p is
        # vehicle pair p. Block i * n_obs + o is vehicle i against obstacle o (index o kept),
        # block n * n_obs + p is pair p.
        rows = [
            (i, i * n_obs + o, a, int(self._obstacles[o]), o)
            for i in range(n)
            for o in range(n_obs)
            for a in geoms[i]
        ]
        self._n_ob_rows = len(rows)
        rows += [
            (n + p, n * n_obs + p, a, b, -1)
            for p, (i, j) in enumerate(self.pairs)
            for a in geoms[i]
            for b in geoms[j]
        ]
        table = np.array(rows, dtype=int).reshape(-1, 5).T.copy()
        self._slot, self._block, self._a, self._b, self._box_of_row = table
        k = self._n_ob_rows
        rbound = model.geom_rbound
        self._radius = rbound[self._a]
        self._radius[k:] += rbound[self._b[k:]]
        self._pair_geoms = np.stack([self._slot, self._a, self._b], axis=1)  # (rows, 3)
        self._block_filter = self._slot.size > BLOCK_FILTER_ROWS
        self._bodies = np.array([h.body_id for h in world.vehicles], dtype=int)
        sphere = np.array([_vehicle_radius(world, i) for i in range(n)])
        pair_index = np.array(self.pairs, dtype=int).reshape(-1, 2).T
        self._pair_i, self._pair_j = pair_index
        self._sphere = sphere
        self._pair_radius = sphere[self._pair_i] + sphere[self._pair_j]
        self._moving = np.array([_can_move(model, g) for g in self._obstacles], dtype=bool)
        self._any_moving = bool(self._moving.any())
        self._box_centre, self._box_half = _world_boxes(model, data, self._obstacles)
        self._update_rows()

    def _update_rows(self) -> None:
        """Each obstacle row's box: world-frame centre and half size (m), (rows, 3) each."""
        boxes = self._box_of_row[: self._n_ob_rows]
        self._row_centre = self._box_centre[boxes]
        self._row_half = self._box_half[boxes]

    def _block_bounds(self, centre: NDArray[np.float64]) -> NDArray[np.float64]:
        """Lower bounds (m) of every block from one sphere per vehicle at ``centre`` (n, 3):
        (n * n_obs,) vehicle-obstacle blocks, then (P,) vehicle pairs."""
        q = np.abs(centre[:, None, :] - self._box_centre[None]) - self._box_half[None]
        obstacle = _box_signed_distance(q) - self._sphere[:, None]
        gap = centre[self._pair_i] - centre[self._pair_j]
        vehicles = np.sqrt(np.einsum("pk,pk->p", gap, gap)) - self._pair_radius
        return np.concatenate([obstacle.ravel(), vehicles])

    def _candidates(self) -> tuple[list[list[int]], list[float]]:
        """``[slot, geom a, geom b]`` and lower bound (m) of the geom pairs (of the near blocks,
        with many rows) whose bound is below the cap, in increasing lower bound."""
        data, cap = self._data, self.distmax
        if self._any_moving:
            centre, half = _world_boxes(self._model, data, self._obstacles[self._moving])
            self._box_centre[self._moving] = centre
            self._box_half[self._moving] = half
            self._update_rows()
        rows: slice | NDArray[np.intp] = slice(None)
        k = self._n_ob_rows
        if self._block_filter:
            near = self._block_bounds(data.xpos[self._bodies]) < cap
            rows = np.flatnonzero(near[self._block])
            k = int(np.searchsorted(rows, k))
        lower = self._lower_bounds(rows, k)
        keep = (lower < cap).nonzero()[0]
        order = keep[np.argsort(lower[keep], kind="stable")]
        chosen = order if isinstance(rows, slice) else rows[order]
        return self._pair_geoms[chosen].tolist(), lower[order].tolist()

    def _lower_bounds(self, rows: slice | NDArray[np.intp], k: int) -> NDArray[np.float64]:
        """Lower bounds (m) of the geom pairs ``rows`` (all of them: a slice), of which the
        first ``k`` are vehicle-obstacle rows (bounding box) and the rest vehicle pairs."""
        xpos = self._data.geom_xpos
        a = xpos[self._a[rows]]
        gap = a[k:] - xpos[self._b[rows][k:]]
        lower = np.sqrt(np.einsum("pk,pk->p", gap, gap))
        if k:
            ob = slice(0, k) if isinstance(rows, slice) else rows[:k]
            q = np.abs(a[:k] - self._row_centre[ob]) - self._row_half[ob]
            lower = np.concatenate([_box_signed_distance(q), lower])
        return np.asarray(lower - self._radius[rows])

    def measure(self, out: NDArray[np.float64] | None = None) -> Clearances:
        """Clearances of the configuration in ``data`` (see the module docstring).

        Candidate pairs (lower bound below the cap) are visited in increasing lower bound; a
        pair whose bound is not below its slot's best distance so far cannot change the
        result and is skipped, so the result equals the minimum over all pairs.

        Args:
            out: optional (n + P,) array to write the vehicle-obstacle then the pair
                clearances into (the result's arrays are then views of it).
        """
        best = [self.distmax] * (self.n_vehicles + len(self.pairs))
        model, data, cap = self._model, self._data, self.distmax
        for (slot, a, b), bound in zip(*self._candidates(), strict=True):
            if bound < best[slot]:
                dist = mujoco.mj_geomDistance(model, data, a, b, cap, None)
                if dist < best[slot]:
                    best[slot] = dist
        if out is None:
            out = np.array(best)
        else:
            out[:] = best
        return Clearances(obstacle=out[: self.n_vehicles], vehicles=out[self.n_vehicles :])


BLOCK_FILTER_ROWS = 1000
"""Above this many geom pairs the meter first bounds whole blocks (one sphere per vehicle);
below it one vectorized pass over all pairs costs less than the extra level (numpy's per-call
overhead dominates small arrays)."""

_SPHERE_MARGIN = 1e-9
"""Added to each vehicle's bounding radius (m) so that rounding in the bound can never skip a
slot whose true distance is below the cap."""


def _vehicle_radius(world: World, i: int) -> float:
    """Radius (m) of a sphere about vehicle i's body origin enclosing its collision geoms
    (their bounding spheres); inf when a geom is not rigidly attached to that body."""
    model, data = world.model, world.data
    body = world.vehicles[i].body_id
    radius = 0.0
    for g in world.vehicle_geom_ids(i):
        if model.body_weldid[model.geom_bodyid[g]] != model.body_weldid[body]:
            return math.inf
        offset = float(np.linalg.norm(data.geom_xpos[g] - data.xpos[body]))
        radius = max(radius, offset + float(model.geom_rbound[g]))
    return radius + _SPHERE_MARGIN


def _can_move(model: mujoco.MjModel, geom: int) -> bool:
    """Whether a geom can leave its initial pose: some body from its own to the world has a
    joint or is a mocap body."""
    body = int(model.geom_bodyid[geom])
    while body > 0:
        if model.body_jntnum[body] > 0 or model.body_mocapid[body] >= 0:
            return True
        body = int(model.body_parentid[body])
    return False


def _world_boxes(
    model: mujoco.MjModel, data: mujoco.MjData, geoms: NDArray[np.intp]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """World-frame axis-aligned boxes (centre, half size), (k, 3) each, around ``geoms``
    (from ``geom_aabb``; exact for axis-aligned boxes)."""
    rot = data.geom_xmat[geoms].reshape(-1, 3, 3)
    aabb = model.geom_aabb[geoms]  # (centre, half size) in the geom frame
    centre = data.geom_xpos[geoms] + np.einsum("kij,kj->ki", rot, aabb[:, :3])
    half = np.einsum("kij,kj->ki", np.abs(rot), aabb[:, 3:])
    return centre, half


def _box_signed_distance(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Signed distance of points to boxes (negative inside) from ``q = |p - c| - h`` (..., 3).

    Lower bounds hold for penetration too: separating the bounding volumes separates the
    geoms, so the signed distance of the geoms is at least that of their bounding volumes.
    """
    outside = np.maximum(q, 0.0)
    return np.sqrt(np.einsum("...k,...k->...", outside, outside)) + np.minimum(q.max(-1), 0.0)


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
