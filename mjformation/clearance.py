"""Clearances vehicle-obstacle and vehicle-vehicle, on the compiled MuJoCo model.

Clearance is measured on the real collision geometry with ``mujoco.mj_geomDistance`` (signed
distance between two geoms, negative when they penetrate), on the kinematics stored in
``data`` (``geom_xpos``, ``geom_xmat``) or recorded from it after each physics step.

Clearances are capped at ``distmax`` (m): a pair further apart than ``distmax`` reports
``distmax``. Bounding volumes give lower bounds on the distance: spheres around vehicle geoms,
world-frame boxes around obstacle geoms (read once for obstacles that cannot move). With many
geom pairs (:data:`BLOCK_FILTER_ROWS`) a first level, one sphere per vehicle against the
obstacle boxes and the other vehicles' spheres, keeps only the near vehicle-obstacle and
vehicle-vehicle slots before the geom pairs are bounded. Pairs whose bound
exceeds the cap, or the best distance already found for their slot, never reach the narrow
phase, so the cost per physics step grows with the number of *near* pairs only, and the result
is the minimum over all geom pairs (exact). Without the first level the bounds of a whole
period's recorded steps are computed in one vectorized pass.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import combinations
from typing import TYPE_CHECKING

import mujoco
import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from mjformation.world import World

DEFAULT_DISTMAX = 1.0
"""Clearance cap (m): distances beyond it are reported as this value."""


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

    :meth:`measure` measures the configuration in ``data``; the closed loop instead
    :meth:`record` s the configuration after every physics step of a period and measures all
    of them at once with :meth:`measure_recorded` (the same numbers, bit for bit).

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
        # (n, g) geoms when every vehicle has g: the rows below are then a grid over it.
        same = len({g.size for g in geoms}) == 1
        self._grid = np.stack(geoms) if n and same else None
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
        # Recorded configurations: one row per physics step of a period, then measure()'s own
        # row, then the live poses kept while recorded ones are put back for the narrow phase.
        recorded = world.steps_per_period + 2
        self._xpos = np.empty((recorded, model.ngeom, 3))
        self._xmat = np.empty((recorded, model.ngeom, 9))
        self._centres = np.empty((recorded, n, 3))
        self._boxes = np.empty((recorded, 2, n_obs, 3))

    def record(self, s: int) -> None:
        """Keep the configuration in ``data`` (geom poses, vehicle origins, obstacle boxes) as
        recorded step ``s`` (0 <= s < ``world.steps_per_period``)."""
        data = self._data
        self._xpos[s] = data.geom_xpos
        self._xmat[s] = data.geom_xmat
        self._centres[s] = data.xpos[self._bodies]
        if self._any_moving:
            centre, half = _world_boxes(self._model, data, self._obstacles[self._moving])
            self._box_centre[self._moving] = centre
            self._box_half[self._moving] = half
            self._boxes[s] = self._box_centre, self._box_half

    def measure(self) -> Clearances:
        """Clearances of the configuration in ``data`` (see the module docstring)."""
        s = len(self._xpos) - 2
        self.record(s)
        result = self._measure_rows(s, s + 1, live=True)[0]
        return Clearances(obstacle=result[: self.n_vehicles], vehicles=result[self.n_vehicles :])

    def measure_recorded(self, k: int) -> NDArray[np.float64]:
        """(k, n + P) clearances (m) of recorded steps 0..k-1: per step, vehicle-obstacle then
        pairs. ``data`` is left as it was."""
        return self._measure_rows(0, k, live=False)

    def _measure_rows(self, start: int, stop: int, live: bool) -> NDArray[np.float64]:
        """(steps, slots) best distance per slot of recorded steps ``start..stop-1``; ``live``:
        the only step is the configuration in ``data``.

        Candidate pairs (lower bound below the cap) are visited in increasing lower bound; a
        pair whose bound is not below its slot's best distance so far cannot change the
        result and is skipped, so the result equals the minimum over all pairs.
        """
        cap = self.distmax
        if self._block_filter:  # the near rows differ per step
            parts = [self._near_candidates(s) for s in range(start, stop)]
            steps = np.repeat(np.arange(start, stop), [r.size for r, _ in parts])
            rows = np.concatenate([r for r, _ in parts])
            bounds = np.concatenate([lower for _, lower in parts])
        else:
            lower = (
                self._lower_bounds(start, stop, slice(None), self._n_ob_rows)
                if self._grid is None
                else self._grid_bounds(start, stop)
            )
            step, row = (lower < cap).nonzero()
            bound = lower[step, row]
            order = np.lexsort((bound, step))  # by step, then bound, ties in row order
            steps, rows, bounds = step[order] + start, row[order], bound[order]
        best = np.full((stop - start, self.n_vehicles + len(self.pairs)), cap)
        self._narrow(start, best, steps, rows, bounds, live)
        return best

    def _near_candidates(self, s: int) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
        """Rows of recorded step ``s`` whose lower bound is below the cap, by increasing bound
        (ties in row order), and their bounds; only rows of near blocks are bounded."""
        cap = self.distmax
        centre, half = self._step_boxes(s, s + 1)
        near = self._block_bounds(self._centres[s], centre[0], half[0]) < cap
        rows = np.flatnonzero(near[self._block])
        ob = int(np.searchsorted(rows, self._n_ob_rows))
        lower = self._lower_bounds(s, s + 1, rows, ob)[0]
        keep = (lower < cap).nonzero()[0]
        order = keep[np.argsort(lower[keep], kind="stable")]
        return rows[order], lower[order]

    def _narrow(
        self,
        start: int,
        best: NDArray[np.float64],
        steps: NDArray[np.intp],
        rows: NDArray[np.intp],
        bounds: NDArray[np.float64],
        live: bool,
    ) -> None:
        """``mj_geomDistance`` of the candidate ``rows`` of recorded ``steps`` (in order: by
        step, then increasing ``bounds``) into ``best`` (steps, slots), on each recorded step's
        poses (put back into ``data``, then the live ones restored).

        First the smallest-bound candidate of every (step, slot); then, in order, the others
        whose bound is below their slot's best: the pairs the one-pass rule (skip a pair whose
        bound is not below its slot's best so far) would measure, so the same calls and the
        same minima, without visiting the thousands of far candidates one by one.
        """
        model, data, cap = self._model, self._data, self.distmax
        slots = self._slot[rows]
        key = (steps - start) * best.shape[1] + slots
        first = np.zeros(key.size, dtype=bool)
        first[np.unique(key, return_index=True)[1]] = True
        keep, shown = len(self._xpos) - 1, -1
        for take in (first, None):
            if take is None:  # second pass: only what can still lower its slot's best
                take = ~first & (bounds < best[steps - start, slots])
            pick = np.flatnonzero(take)
            table = best.tolist()
            geoms = self._pair_geoms[rows[pick]].tolist()
            for s, (slot, a, b), bound in zip(
                steps[pick].tolist(), geoms, bounds[pick].tolist(), strict=True
            ):
                row = table[s - start]
                if not bound < row[slot]:
                    continue
                if s != shown and not live:
                    if shown < 0:
                        self._xpos[keep], self._xmat[keep] = data.geom_xpos, data.geom_xmat
                    data.geom_xpos[:], data.geom_xmat[:] = self._xpos[s], self._xmat[s]
                    shown = s
                dist = mujoco.mj_geomDistance(model, data, a, b, cap, None)
                if dist < row[slot]:
                    row[slot] = dist
            best[:] = table
        if shown >= 0:
            data.geom_xpos[:], data.geom_xmat[:] = self._xpos[keep], self._xmat[keep]

    def _step_boxes(self, start: int, stop: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Obstacle boxes (centre, half size), (k or 1, n_obs, 3) each, of recorded steps."""
        if not self._any_moving:
            return self._box_centre[None], self._box_half[None]
        boxes = self._boxes[start:stop]
        return boxes[:, 0], boxes[:, 1]

    def _block_bounds(
        self,
        centre: NDArray[np.float64],
        box_centre: NDArray[np.float64],
        box_half: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        """Lower bounds (m) of every block from one sphere per vehicle at ``centre`` (n, 3)
        and the obstacle boxes: (n * n_obs,) vehicle-obstacle blocks, then (P,) pairs."""
        q = np.abs(centre[:, None, :] - box_centre[None]) - box_half[None]
        obstacle = _box_signed_distance(q) - self._sphere[:, None]
        gap = centre[self._pair_i] - centre[self._pair_j]
        vehicles = np.sqrt(np.einsum("pk,pk->p", gap, gap)) - self._pair_radius
        return np.concatenate([obstacle.ravel(), vehicles])

    def _grid_bounds(self, start: int, stop: int) -> NDArray[np.float64]:
        """:meth:`_lower_bounds` of every row from one gather of the (n, g) vehicle geoms per
        step: the obstacle rows are (vehicle, box, geom) and the pair rows (pair, geom of i,
        geom of j) grids, broadcast instead of gathered row by row. The same numbers, except
        inf for obstacle rows that cannot be candidates (every vehicle sphere beyond the cap)."""
        assert self._grid is not None
        steps = stop - start
        g = self._xpos[start:stop][:, self._grid]  # (steps, n, g, 3)
        gap = g[:, self._pair_i, :, None] - g[:, self._pair_j, None, :]
        flat = gap.reshape(-1, 3)
        lower = np.sqrt(np.einsum("pk,pk->p", flat, flat)).reshape(steps, -1)
        if self._n_ob_rows:
            centre, half = self._step_boxes(start, stop)
            # Every vehicle sphere beyond the cap from every box (in every step) bounds every
            # obstacle row beyond it too: none is a candidate, so none is computed.
            c = self._centres[start:stop]
            spheres = np.abs(c[:, :, None] - centre[:, None]) - half[:, None]
            if np.any(_box_signed_distance(spheres) - self._sphere[:, None] < self.distmax):
                q = np.abs(g[:, :, None] - centre[:, None, :, None]) - half[:, None, :, None]
                box = _box_signed_distance(q.reshape(-1, 3)).reshape(steps, -1)
            else:
                box = np.full((steps, self._n_ob_rows), np.inf)
            lower = np.concatenate([box, lower], axis=1)
        return np.asarray(lower - self._radius)

    def _lower_bounds(
        self, start: int, stop: int, rows: slice | NDArray[np.intp], k: int
    ) -> NDArray[np.float64]:
        """(steps, rows) lower bounds (m) of the geom pairs ``rows`` (all of them: a slice) in
        recorded steps ``start..stop-1``; the first ``k`` rows are vehicle-obstacle rows
        (bounding box), the rest vehicle pairs."""
        xpos = self._xpos[start:stop]
        steps = stop - start
        a = xpos[:, self._a[rows]]
        gap = (a[:, k:] - xpos[:, self._b[rows][k:]]).reshape(-1, 3)
        lower = np.sqrt(np.einsum("pk,pk->p", gap, gap)).reshape(steps, -1)
        if k:
            boxes = self._box_of_row[:k] if isinstance(rows, slice) else self._box_of_row[rows[:k]]
            centre, half = self._step_boxes(start, stop)
            q = np.abs(a[:, :k] - centre[:, boxes]) - half[:, boxes]
            box = _box_signed_distance(q.reshape(-1, 3)).reshape(steps, -1)
            lower = np.concatenate([box, lower], axis=1)
        return np.asarray(lower - self._radius[rows])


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
