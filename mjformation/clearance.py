"""Clearances vehicle-obstacle and vehicle-vehicle, on the compiled MuJoCo model.

Clearance is measured on the real collision geometry with ``mujoco.mj_geomDistance`` (signed
distance between two geoms, negative when they penetrate), on the kinematics stored in
``data`` (``geom_xpos``, ``geom_xmat``) or recorded from it after each physics step.

Clearances are capped at ``distmax`` (m): a pair further apart than ``distmax`` reports
``distmax``. Bounding volumes give lower bounds on the distance: spheres around vehicle geoms,
world-frame boxes around obstacle geoms (read once for obstacles that cannot move). A first
level, one sphere per vehicle against the obstacle boxes and the other vehicles' spheres,
keeps only the near vehicle-obstacle and vehicle-vehicle slots before their geom pairs are
bounded (one compiled pass over a period's recorded steps, :func:`_candidates`). Pairs whose
bound exceeds the cap, or the best distance already found for their slot, never reach the
narrow phase, so the cost per physics step grows with the number of *near* pairs only, and the
result is the minimum over all geom pairs (a skipped pair's distance is at least its bound, up
to the bound's rounding, about 1e-16 m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import combinations
from typing import TYPE_CHECKING, Any

import mujoco
import numba
import numpy as np
from llvmlite import ir
from numba import types as nt
from numba.core import cgutils
from numba.extending import intrinsic
from numpy.typing import NDArray

from mjformation.compiled import jit, link_mujoco

if TYPE_CHECKING:
    from mjformation.world import World

Array = NDArray[np.float64]
Index = NDArray[np.int64]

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
        table = np.array(rows, dtype=np.int64).reshape(-1, 5).T.copy()
        self._slot, self._block, self._a, self._b, self._box_of_row = table
        k = self._n_ob_rows
        rbound = model.geom_rbound
        self._radius = rbound[self._a]
        self._radius[k:] += rbound[self._b[k:]]
        self._bodies = np.array([h.body_id for h in world.vehicles], dtype=int)
        sphere = np.array([_vehicle_radius(world, i) for i in range(n)])
        pair_index = np.array(self.pairs, dtype=np.int64).reshape(-1, 2).T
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
        self._static_boxes = np.stack([self._box_centre, self._box_half])[None]  # (1, 2, o, 3)
        # Candidates of a measurement (step, row, lower bound, first of its step and slot).
        size = (recorded - 1) * self._slot.size
        self._found = (
            np.empty(size, dtype=np.int64),
            np.empty(size, dtype=np.int64),
            np.empty(size),
            np.empty(size, dtype=bool),
        )

    def record(self, s: int) -> None:
        """Keep the configuration in ``data`` (geom poses, vehicle origins, obstacle boxes) as
        recorded step ``s``.

        Raises:
            ValueError: unless ``0 <= s < world.steps_per_period`` (the kernel does not
                bounds-check).
        """
        if not 0 <= s < len(self._xpos) - 2:
            raise ValueError(
                f"record: s must be in 0..{len(self._xpos) - 3} (a period's steps), got {s}"
            )
        record_poses(s, *self.pose_rows())
        self.record_boxes(s)

    def pose_rows(self) -> tuple[Array, Array, Array, Index, Array, Array, Array]:
        """:func:`record_poses`'s arguments after the step: ``data``'s geom positions and
        frames and body positions, the vehicles' bodies, and the recorded rows (views, valid
        while the meter lives)."""
        data = self._data
        return (
            data.geom_xpos,
            data.geom_xmat,
            data.xpos,
            self._bodies,
            self._xpos,
            self._xmat,
            self._centres,
        )

    def record_boxes(self, s: int) -> None:
        """The moving obstacles' boxes in ``data`` as recorded step ``s`` (nothing without
        moving obstacles); :meth:`record` is :func:`record_poses` and this."""
        data = self._data
        if self._any_moving:
            centre, half = _world_boxes(self._model, data, self._obstacles[self._moving])
            self._box_centre[self._moving] = centre
            self._box_half[self._moving] = half
            self._boxes[s] = self._box_centre, self._box_half

    def measure(self) -> Clearances:
        """Clearances of the configuration in ``data`` (see the module docstring)."""
        s = len(self._xpos) - 2  # measure()'s own row, after the period's
        record_poses(s, *self.pose_rows())
        self.record_boxes(s)
        result = self._measure_rows(s, s + 1, live=True)[0]
        return Clearances(obstacle=result[: self.n_vehicles], vehicles=result[self.n_vehicles :])

    def measure_recorded(self, k: int) -> NDArray[np.float64]:
        """(k, n + P) clearances (m) of recorded steps 0..k-1: per step, vehicle-obstacle then
        pairs. ``data`` is left as it was.

        Raises:
            ValueError: unless ``0 <= k <= world.steps_per_period``.
        """
        if not 0 <= k <= len(self._xpos) - 2:
            raise ValueError(
                f"measure_recorded: k must be in 0..{len(self._xpos) - 2} (recorded steps of a "
                f"period), got {k}"
            )
        return self._measure_rows(0, k, live=False)

    def _measure_rows(self, start: int, stop: int, live: bool) -> NDArray[np.float64]:
        """(steps, slots) best distance per slot of recorded steps ``start..stop-1``; ``live``:
        the only step is the configuration in ``data``.

        Candidate pairs (lower bound below the cap, found by :func:`_candidates`) are visited
        least bound of each slot first; a pair whose bound is not below its slot's best
        distance so far cannot change the result and is skipped, so the result equals the
        minimum over all pairs, whatever order the rest are visited in.
        """
        boxes = self._boxes if self._any_moving else self._static_boxes
        count = _candidates(
            start,
            stop,
            self._any_moving,
            self._centres,
            boxes,
            self._sphere,
            self._pair_i,
            self._pair_j,
            self._pair_radius,
            self._xpos,
            self._block,
            self._slot,
            self._a,
            self._b,
            self._box_of_row,
            self._radius,
            self._n_ob_rows,
            self.distmax,
            *self._found,
        )
        steps, rows, bounds, first = self._found
        best = np.full((stop - start, self.n_vehicles + len(self.pairs)), self.distmax)
        self._narrow(start, best, steps[:count], rows[:count], bounds[:count], first[:count], live)
        return best

    def _narrow(
        self,
        start: int,
        best: NDArray[np.float64],
        steps: NDArray[np.intp],
        rows: NDArray[np.intp],
        bounds: NDArray[np.float64],
        first: NDArray[np.bool_],
        live: bool,
    ) -> None:
        """``mj_geomDistance`` of the candidate ``rows`` of recorded ``steps`` (by step, then
        row order; ``first`` marks the least bound of each step and slot) into ``best`` (steps,
        slots), on each recorded step's poses (put back into ``data``, then the live ones
        restored).

        First the least-bound candidate of every (step, slot), which is nearly always the
        closest pair; then, in row order, the others whose bound is below their slot's best so
        far (the rest cannot be closer). Sorting each step's candidates by bound measured
        slightly fewer pairs but cost more than it saved: 175 of 306 us per period of the
        broad phase of eight vehicles, whose minima are the same. One compiled pass
        (:func:`_narrow_phase`, calling MuJoCo's ``mj_geomDistance`` directly).
        """
        data = self._data
        _narrow_phase(
            self._model._address,
            data._address,
            data.geom_xpos,
            data.geom_xmat,
            self._xpos,
            self._xmat,
            start,
            best,
            steps,
            rows,
            bounds,
            first,
            self._slot,
            self._a,
            self._b,
            live,
            self.distmax,
        )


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


@numba.njit(cache=True, nogil=True)
def _box_signed_distance(qx: float, qy: float, qz: float) -> float:
    """Signed distance of a point to a box (negative inside) from ``q = |p - c| - h``.

    Lower bounds hold for penetration too: separating the bounding volumes separates the
    geoms, so the signed distance of the geoms is at least that of their bounding volumes.
    """
    ox, oy, oz = max(qx, 0.0), max(qy, 0.0), max(qz, 0.0)
    return math.sqrt(ox * ox + oy * oy + oz * oz) + min(max(qx, qy, qz), 0.0)


@numba.njit(cache=True, nogil=True)
def _box_bound(p: Array, box: Array, o: int) -> float:
    """Signed distance (m) of point ``p`` (3,) to box ``o`` of ``box`` (2, n_obs, 3)."""
    c, h = box[0, o], box[1, o]
    return _box_signed_distance(
        abs(p[0] - c[0]) - h[0], abs(p[1] - c[1]) - h[1], abs(p[2] - c[2]) - h[2]
    )


@numba.njit(cache=True, nogil=True)
def _distance(p: Array, q: Array) -> float:
    """Euclidean distance (m) of points ``p``, ``q`` (3,)."""
    dx, dy, dz = p[0] - q[0], p[1] - q[1], p[2] - q[2]
    return math.sqrt(dx * dx + dy * dy + dz * dz)


_I1, _F1 = nt.int64[:], nt.float64[:]
_F2, _F3 = nt.float64[:, :], nt.float64[:, :, :]


RECORD_POSES_TYPES = (nt.int64, _F2, _F2, _F2, _I1, _F3, _F3, _F3)
"""The argument types of :func:`record_poses` (for the kernels that call it)."""


@jit(*RECORD_POSES_TYPES)
def record_poses(
    s: int,
    geom_xpos: Array,
    geom_xmat: Array,
    body_xpos: Array,
    bodies: Index,
    xpos_rows: Array,
    xmat_rows: Array,
    centre_rows: Array,
) -> None:
    """Recorded step ``s``: every geom's position (3,) and frame (9,), and each vehicle
    body's position (3,) (m, world), copied from ``data``'s arrays into the rows."""
    xpos_rows[s] = geom_xpos
    xmat_rows[s] = geom_xmat
    for i in range(bodies.size):
        centre_rows[s, i] = body_xpos[bodies[i]]


@jit(
    nt.int64,
    nt.int64,
    nt.boolean,
    nt.float64[:, :, :],
    nt.float64[:, :, :, :],
    _F1,
    _I1,
    _I1,
    _F1,
    nt.float64[:, :, :],
    _I1,
    _I1,
    _I1,
    _I1,
    _I1,
    _F1,
    nt.int64,
    nt.float64,
    _I1,
    _I1,
    _F1,
    nt.boolean[:],
)
def _candidates(
    start: int,
    stop: int,
    moving: bool,
    centres: Array,
    boxes: Array,
    sphere: Array,
    pair_i: Index,
    pair_j: Index,
    pair_radius: Array,
    xpos: Array,
    block: Index,
    slot: Index,
    a: Index,
    b: Index,
    box_of_row: Index,
    radius: Array,
    n_ob_rows: int,
    cap: float,
    steps: Index,
    rows: Index,
    bounds: Array,
    first: NDArray[np.bool_],
) -> int:
    """The geom pairs of recorded steps ``start..stop-1`` whose lower bound is below ``cap``:
    written to ``steps``, ``rows``, ``bounds`` by step, then in row order, with ``first``
    marking the least bound of each (step, slot) (ties: the first row); returns their count.

    Two levels per step: a block (vehicle i against obstacle o, or a vehicle pair) is near when
    its bound from the vehicles' spheres (``centres``, ``sphere``, ``pair_radius``) is below
    the cap; only near blocks' rows are bounded, each from its geom's bounding sphere against
    the other geom's (``radius``: the sum) or against the obstacle's world box. ``boxes``
    (steps or 1, 2, n_obs, 3): each step's boxes (``moving``) or the fixed ones.
    """
    n, n_obs, n_rows = sphere.size, boxes.shape[2], block.size
    near = np.empty(n * n_obs + pair_i.size, dtype=np.bool_)
    n_slots = slot.max() + 1 if n_rows else 0
    seen = np.zeros(n_slots, dtype=np.int64)  # s + 1 where a slot has a candidate at step s
    least = np.zeros(n_slots, dtype=np.int64)  # its least-bound candidate there
    count = 0
    for s in range(start, stop):
        box = boxes[s if moving else 0]
        centre = centres[s]
        for i in range(n):
            for o in range(n_obs):
                near[i * n_obs + o] = _box_bound(centre[i], box, o) - sphere[i] < cap
        for p in range(pair_i.size):
            gap = _distance(centre[pair_i[p]], centre[pair_j[p]]) - pair_radius[p]
            near[n * n_obs + p] = gap < cap
        begin = count
        for r in range(n_rows):
            if not near[block[r]]:
                continue
            if r < n_ob_rows:
                lower = _box_bound(xpos[s, a[r]], box, box_of_row[r]) - radius[r]
            else:
                lower = _distance(xpos[s, a[r]], xpos[s, b[r]]) - radius[r]
            if lower < cap:
                rows[count], bounds[count] = r, lower
                count += 1
        for c in range(begin, count):  # the least bound of each slot, ties in row order
            steps[c] = s
            k = slot[rows[c]]
            if seen[k] != s + 1 or bounds[c] < bounds[least[k]]:
                least[k] = c
            seen[k] = s + 1
        for c in range(begin, count):
            first[c] = least[slot[rows[c]]] == c
    return count


link_mujoco("mj_geomDistance")


@intrinsic
def _geom_distance(
    typingctx: Any, model: Any, data: Any, a: Any, b: Any, distmax: Any
) -> tuple[Any, Any]:
    """``mj_geomDistance(model, data, a, b, distmax, NULL)``: the model's and data's struct
    addresses (``_address``), geom ids and the cap (m)."""
    sig = nt.float64(nt.int64, nt.int64, nt.int64, nt.int64, nt.float64)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        void_ptr, double, int32 = ir.IntType(8).as_pointer(), ir.DoubleType(), ir.IntType(32)
        fn_type = ir.FunctionType(
            double, [void_ptr, void_ptr, int32, int32, double, double.as_pointer()]
        )
        fn = cgutils.get_or_insert_function(builder.module, fn_type, "mj_geomDistance")
        m, d = builder.inttoptr(args[0], void_ptr), builder.inttoptr(args[1], void_ptr)
        g1, g2 = builder.trunc(args[2], int32), builder.trunc(args[3], int32)
        return builder.call(fn, [m, d, g1, g2, args[4], ir.Constant(double.as_pointer(), None)])

    return sig, codegen


@jit(
    nt.int64,
    nt.int64,
    nt.float64[:, ::1],
    nt.float64[:, ::1],
    nt.float64[:, :, :],
    nt.float64[:, :, :],
    nt.int64,
    nt.float64[:, :],
    _I1,
    _I1,
    _F1,
    nt.boolean[:],
    _I1,
    _I1,
    _I1,
    nt.boolean,
    nt.float64,
)
def _narrow_phase(
    model: int,
    data: int,
    geom_xpos: Array,
    geom_xmat: Array,
    recorded_xpos: Array,
    recorded_xmat: Array,
    start: int,
    best: Array,
    steps: Index,
    rows: Index,
    bounds: Array,
    first: NDArray[np.bool_],
    slot: Index,
    a: Index,
    b: Index,
    live: bool,
    cap: float,
) -> None:
    """The narrow phase of :meth:`ClearanceMeter._narrow`: ``mj_geomDistance`` of geoms
    ``a[r]``, ``b[r]`` of candidate rows ``rows`` into ``best[step - start, slot[r]]``, first
    the ``first`` (least-bound) candidate of each step and slot, then the others in order,
    each only while its bound is below its slot's best. Recorded poses go into ``data``'s
    ``geom_xpos`` and ``geom_xmat`` (the live ones kept in the recordings' last row and put
    back), unless ``live``. The C function is called without the bindings' wrapper: a MuJoCo
    error inside it (an invalid geom id, which the meter's own ids never are, or an exhausted
    ``mjData`` arena) would end the process instead of raising ``mujoco.FatalError``."""
    keep, shown = recorded_xpos.shape[0] - 1, -1
    for second in (False, True):
        for c in range(steps.size):
            if first[c] == second:
                continue
            s, r = steps[c], rows[c]
            k = slot[r]
            if not bounds[c] < best[s - start, k]:
                continue
            if s != shown and not live:
                if shown < 0:
                    recorded_xpos[keep] = geom_xpos
                    recorded_xmat[keep] = geom_xmat
                geom_xpos[:] = recorded_xpos[s]
                geom_xmat[:] = recorded_xmat[s]
                shown = s
            dist: float = _geom_distance(model, data, a[r], b[r], cap)  # type: ignore[call-arg]
            if dist < best[s - start, k]:
                best[s - start, k] = dist
    if shown >= 0:
        geom_xpos[:] = recorded_xpos[keep]
        geom_xmat[:] = recorded_xmat[keep]
