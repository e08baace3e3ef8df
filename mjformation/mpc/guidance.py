"""Guidance round boxes: the cost-to-go that keeps a vehicle from being trapped.

The MIQP is exact over its 1.4 s horizon, but its cost only sees that horizon: when a box lies
between the vehicle and its target, pressing against the box face is the horizon's optimum and
the vehicle stalls there (a local trap, worse in symmetric swaps where every vehicle blocks
another). In the spirit of Bellingham, Richards & How (2002), whose receding-horizon MILP ends
in a cost-to-go from a shortest path round the obstacles, the commit problem here tracks a
reference re-drawn along the shortest path round the boxes: a visibility graph over the box
corners, searched by A* (Dijkstra's shortest path, found sooner). The path only shapes the
cost; every constraint stays in the MIQP, so safety never depends on it.

Symmetric set-ups have equal-length paths on both sides; every path node not to the right of
the direct line (seen from above along the direction of travel) costs
:data:`KEEP_RIGHT_PENALTY` more, so vehicles meeting head-on both keep right and pass.
Frames: world, metres.
"""

from __future__ import annotations

import heapq
from collections.abc import Sequence

import numpy as np
from numba import types as nt
from numpy.typing import NDArray

from mjformation.compiled import jit

Array = NDArray[np.float64]

CORNER_CLEARANCE = 0.05
"""Distance (m) outside each box at which the path's corner nodes lie."""
KEEP_RIGHT_PENALTY = 0.05
"""Extra length (m) of a path through a corner on the left of the direct line."""
SWEEP_BOXES = 3
"""Boxes covering a moving box's future path in the guidance: a few, each the bounding box of
consecutive sweep segments (coarser than the rest point's groups: the path only shapes the
cost, and the visibility search's cost grows with the square of the box count)."""
_EPS = 1e-9
_READ2 = nt.Array(nt.float64, 2, "A", readonly=True)
_READ3 = nt.Array(nt.float64, 3, "A", readonly=True)


def blocked(start: Array, goal: Array, lowers: Array, uppers: Array) -> NDArray[np.bool_]:
    """Which boxes ``[lowers, uppers]`` (b, 3) each segment ``start -> goal`` crosses: for
    ``goal`` (m, 3) (or (3,)) the result is (m, b) (or (b,)); ``start`` is (3,), or (m, 1, 3)
    for one start per segment. Slab test on the open boxes."""
    d = np.asarray(goal)[..., None, :] - start  # (m, b, 3) or (b, 3)
    moving = np.abs(d) > _EPS
    safe = np.where(moving, d, 1.0)
    t1 = (lowers - start) / safe
    t2 = (uppers - start) / safe
    inside = (start > lowers) & (start < uppers)
    lo = np.where(moving, np.minimum(t1, t2), np.where(inside, -np.inf, np.inf))
    hi = np.where(moving, np.maximum(t1, t2), np.inf)
    enter = np.max(lo, axis=-1)
    leave = np.min(hi, axis=-1)
    return np.asarray((enter < leave - _EPS) & (leave > _EPS) & (enter < 1.0 - _EPS))


def way_blocked(way: Array, lowers: Array, uppers: Array) -> bool:
    """Whether the polyline ``way`` (k + 1, 3) crosses a box: ``lowers`` and ``uppers`` are
    (b, 3), the same boxes for every segment, or (k, b, 3), each segment's own (where a
    neighbour is at that segment's step). The slab test of :func:`blocked`, compiled, stopping
    at the first crossing."""
    points = np.asarray(way, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"way_blocked: way must be (k + 1, 3) points, got {points.shape}")
    low, high = np.asarray(lowers, dtype=float), np.asarray(uppers, dtype=float)
    segments = points.shape[0] - 1
    if low.ndim == 2:
        low, high = low[None], high[None]
    if (
        low.ndim != 3
        or low.shape != high.shape
        or low.shape[0] not in (1, segments)
        or low.shape[2] != 3
    ):
        raise ValueError(
            f"way_blocked: lowers and uppers must be (b, 3) or ({segments}, b, 3) alike, got "
            f"{np.shape(lowers)} and {np.shape(uppers)}"
        )
    return bool(_way_crosses(points, low, high))


@jit(_READ2, _READ3, _READ3)
def _way_crosses(way: Array, lowers: Array, uppers: Array) -> bool:
    """Whether segment i of ``way`` crosses a box of ``lowers[i], uppers[i]`` (b, 3) (or of
    the only ones, ``lowers[0]``): :func:`blocked`'s operations per segment, box and axis."""
    shared = lowers.shape[0] == 1
    for i in range(way.shape[0] - 1):
        own = 0 if shared else i
        for j in range(lowers.shape[1]):
            enter, leave = -np.inf, np.inf
            for k in range(3):
                start, low, high = way[i, k], lowers[own, j, k], uppers[own, j, k]
                d = way[i + 1, k] - start
                if abs(d) > _EPS:
                    t1, t2 = (low - start) / d, (high - start) / d
                    if t1 != t1 or t2 != t2:  # nan through NumPy's min and max: no crossing
                        enter = np.inf
                        break
                    enter, leave = max(enter, min(t1, t2)), min(leave, max(t1, t2))
                elif not low < start < high:
                    enter = np.inf
            if enter < leave - _EPS and leave > _EPS and enter < 1.0 - _EPS:
                return True
    return False


def sweep_cover(lowers: Array, uppers: Array, goal: Array, grow: float) -> tuple[Array, Array]:
    """(k, 3) lower and upper corners of at most :data:`SWEEP_BOXES` boxes, each the bounding
    box of consecutive segments ``[lowers, uppers]`` (s, 3) of a moving box's swept path,
    grown by ``grow`` (m). A box holding ``goal`` is left out: the goal lies on the path and
    can be held only once the box has passed, so the vehicle heads for it and the MIQP keeps
    it off the path meanwhile."""
    if lowers.shape[0] == 0:
        return lowers, uppers
    starts = np.linspace(0, lowers.shape[0], min(SWEEP_BOXES, lowers.shape[0]), endpoint=False)
    cuts = np.unique(starts.astype(np.int64))
    lo = np.minimum.reduceat(lowers, cuts, axis=0) - grow
    hi = np.maximum.reduceat(uppers, cuts, axis=0) + grow
    keep = ~np.all((goal > lo) & (goal < hi), axis=1)
    return lo[keep], hi[keep]


def shortest_path(
    start: Array,
    goal: Array,
    lowers: Array,
    uppers: Array,
    arena: tuple[Array, Array] | None = None,
    groups: NDArray[np.int64] | None = None,
) -> Array | None:
    """Corner and edge points (m) of the shortest path ``start -> goal`` round the boxes, start and
    goal included, or None when there is none. A box that contains ``start`` is shrunk to
    leave it outside (the vehicle may sit on a box face, within the solver's tolerance); a
    goal inside a box (a target passing through an obstacle) is moved to the nearest point
    outside it, so the vehicle shadows its target round the box instead of waiting at the
    face it first met; a goal that stays inside (overlapping boxes) has no path. With
    ``arena = (r_min, r_max)`` the path's corners lie inside it (the arena is convex, so the
    whole path does when start and goal do): a way under a box through the floor is none.
    ``groups`` (b,) labels the boxes: those of a group ``g >= 0`` (a moving box's
    :func:`sweep_cover`) count only when one of them crosses the straight segment
    ``start -> goal`` (the search's cost grows with the square of the box count); ``-1``
    always counts."""
    crossed = blocked(start, goal, lowers, uppers)
    if groups is not None:
        keep = (groups < 0) | np.isin(groups, groups[crossed & (groups >= 0)])
        lowers, uppers, crossed = lowers[keep], uppers[keep], crossed[keep]
    shrunk = bool(_contains(lowers, uppers, start).any())
    if shrunk:
        lowers, uppers = _excluding(lowers, uppers, start)
    pushed = _pushed_out(goal, lowers, uppers, arena)
    if _contains(lowers, uppers, pushed).any():
        return None  # still inside overlapping boxes: no segment reaches it
    if shrunk or not np.array_equal(pushed, goal):
        crossed = blocked(start, pushed, lowers, uppers)  # the straight way has changed
    goal = pushed
    if not crossed.any():
        return np.vstack([start, goal])
    corners = _corners(lowers - CORNER_CLEARANCE, uppers + CORNER_CLEARANCE)
    keep = ~_inside_any(corners, lowers, uppers)
    if arena is not None:
        keep &= np.all((corners >= arena[0]) & (corners <= arena[1]), axis=1)
    nodes = np.vstack([start, goal, corners[keep]])
    penalty = _left_penalty(start, goal, nodes)
    order = _a_star(nodes, penalty, lowers, uppers)
    return None if order is None else nodes[order]


def along(path: Array, distances: Array) -> Array:
    """Points (len(distances), 3) at arc lengths ``distances`` (m) along ``path``, clipped to
    its end."""
    seg = np.diff(path, axis=0)
    length = np.linalg.norm(seg, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(length)])
    s = np.clip(distances, 0.0, cum[-1])
    i = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    w = np.where(length[i] > 0, (s - cum[i]) / np.where(length[i] > 0, length[i], 1.0), 0.0)
    return np.asarray(path[i] + w[:, None] * seg[i])


def _contains(lowers: Array, uppers: Array, p: Array) -> NDArray[np.bool_]:
    return np.all((p > lowers) & (p < uppers), axis=1)


def _excluding(lowers: Array, uppers: Array, p: Array) -> tuple[Array, Array]:
    """The boxes, each one containing ``p`` shrunk along its shallowest axis so that ``p``
    lies :data:`CORNER_CLEARANCE` outside."""
    lowers, uppers = lowers.copy(), uppers.copy()
    for b in np.flatnonzero(_contains(lowers, uppers, p)):
        depth = np.concatenate([p - lowers[b], uppers[b] - p])
        face = int(np.argmin(depth))
        if face < 3:
            lowers[b, face] = p[face] + CORNER_CLEARANCE
        else:
            uppers[b, face - 3] = p[face - 3] - CORNER_CLEARANCE
    return lowers, uppers


def _pushed_out(
    p: Array, lowers: Array, uppers: Array, arena: tuple[Array, Array] | None = None
) -> Array:
    """``p`` moved out of every box containing it, through the nearest face, to
    :data:`CORNER_CLEARANCE` outside (a few passes for overlapping boxes); with an
    ``arena``, only through faces whose exit point lies inside it."""
    p = p.copy()
    for _ in range(3):
        inside = np.flatnonzero(_contains(lowers, uppers, p))
        if inside.size == 0:
            break
        b = inside[0]
        depth = np.concatenate([p - lowers[b], uppers[b] - p])
        if arena is not None:
            exits = np.concatenate([lowers[b] - CORNER_CLEARANCE, uppers[b] + CORNER_CLEARANCE])
            outside = (exits < np.tile(arena[0], 2)) | (exits > np.tile(arena[1], 2))
            if outside.all():
                break
            depth = np.where(outside, np.inf, depth)
        face = int(np.argmin(depth))
        if face < 3:
            p[face] = lowers[b, face] - CORNER_CLEARANCE
        else:
            p[face - 3] = uppers[b, face - 3] + CORNER_CLEARANCE
    return p


def _inside_any(points: Array, lowers: Array, uppers: Array) -> NDArray[np.bool_]:
    p = points[:, None, :]
    return np.any(np.all((p > lowers[None]) & (p < uppers[None]), axis=2), axis=1)


def _corners(lowers: Array, uppers: Array) -> Array:
    """The 8 corners and 12 edge midpoints of every box, (20 b, 3): a path round a box's side
    passes an edge, and the midpoints keep it level when it need not climb."""
    pick = np.array([[(c >> a) & 1 for a in range(3)] for c in range(8)], dtype=float)
    points = []
    for lo, hi in zip(lowers, uppers, strict=True):
        corners = lo + pick * (hi - lo)
        mids = [corners[pick[:, a] == 0] + (hi[a] - lo[a]) / 2 * np.eye(3)[a] for a in range(3)]
        points.append(np.vstack([corners, *mids]))
    return np.vstack(points)


def _left_penalty(start: Array, goal: Array, nodes: Array) -> Array:
    """Keep-right tie-break: :data:`KEEP_RIGHT_PENALTY` for nodes not right of the direct
    line seen from above (on it, e.g. straight over or under a box, counts as not right)."""
    d = goal - start
    side = d[0] * (nodes[:, 1] - start[1]) - d[1] * (nodes[:, 0] - start[0])
    return np.where(side > -1e-6, KEEP_RIGHT_PENALTY, 0.0)


def _a_star(nodes: Array, penalty: Array, lowers: Array, uppers: Array) -> Sequence[int] | None:
    """Node indices of the shortest path from node 0 to node 1 on the visibility graph.

    A* search: the straight-line distance to node 1 is a consistent lower bound of the
    remaining cost (edges are segment lengths plus a penalty >= 0), so a node's cost is final
    when it is popped and the path is Dijkstra's shortest one, found after popping only the
    nodes whose lower bound beats it. Visibility is tested lazily, from each popped node."""
    count = len(nodes)
    to_goal = np.linalg.norm(nodes - nodes[1], axis=1)
    dist = np.full(count, np.inf)
    prev = np.full(count, -1)
    dist[0] = 0.0
    heap = [(float(to_goal[0]), 0)]
    done = np.zeros(count, dtype=bool)
    while heap:
        _, a = heapq.heappop(heap)
        if done[a]:
            continue
        done[a] = True
        if a == 1:
            break
        todo = np.flatnonzero(~done)
        seen = todo[_visible(nodes[a], nodes[todo], lowers, uppers)]
        cost = dist[a] + np.linalg.norm(nodes[seen] - nodes[a], axis=1) + penalty[seen]
        better = cost < dist[seen]
        seen, cost = seen[better], cost[better]
        dist[seen], prev[seen] = cost, a
        for b, f in zip(seen.tolist(), (cost + to_goal[seen]).tolist(), strict=True):
            heapq.heappush(heap, (f, b))
    if not np.isfinite(dist[1]):
        return None
    order = [1]
    while order[-1] != 0:
        order.append(int(prev[order[-1]]))
    return order[::-1]


def _visible(a: Array, others: Array, lowers: Array, uppers: Array) -> NDArray[np.bool_]:
    """Which of ``others`` (m, 3) the segment from ``a`` reaches without crossing a box."""
    if len(lowers) == 0:
        return np.ones(len(others), dtype=bool)
    return np.asarray(~blocked(a, others, lowers, uppers).any(axis=1))
