"""The generator's references: the structure's path ``r_d(t)`` and the offsets over time.

Six labelled kinds (docs/campaign.md): the paper's climbing ``spiral``, a ``line``, a
``waypoints`` path, a ``formation_switch`` (hover, one shape blends into another with a random
assignment), a ``swap`` (hover, pairs of vehicles trade places) and ``point_to_point``
(online_dmpc's random transitions: every vehicle from a random start to a random goal).
Every target stays inside :class:`Arena`; speeds stay under ``reference.speed_max`` except
where a blend has no time left (its realized peak speed is labelled).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mjformation.campaign.ranges import Ranges
from mjformation.campaign.shapes import formation_shape, min_chebyshev, points_apart

Array = NDArray[np.float64]
Box = tuple[Array, Array]
Labels = dict[str, Any]
Generator = np.random.Generator

BLEND_PEAK = 1.875
"""Peak speed of a minimum-jerk blend over distance d and time T is ``1.875 d / T``."""


@dataclass(frozen=True)
class Arena:
    """Box every target stays in (m): the scenario's arena shrunk by the ranges' margin."""

    lower: NDArray[np.float64]
    upper: NDArray[np.float64]

    def centre_box(self, extent: NDArray[np.float64]) -> tuple[NDArray, NDArray] | None:
        """Where the structure may be so that offsets up to ``extent`` (3,) stay inside."""
        lo, hi = self.lower + extent, self.upper - extent
        return None if np.any(lo > hi) else (lo, hi)


@dataclass
class Plan:
    """One reference kind, drawn: the TOML tables and labels it contributes.

    Attributes:
        kind: reference kind label.
        reference: the ``[reference]`` table.
        offsets: (n, 3) offsets from t = 0 (m).
        switches: ``[[vehicles.offset_switch]]`` tables.
        labels: extra labels (shape, peak speed in m/s, ...).
    """

    kind: str
    reference: dict[str, Any]
    offsets: NDArray[np.float64]
    switches: list[dict[str, Any]] = field(default_factory=list)
    labels: dict[str, Any] = field(default_factory=dict)


def plan_reference(
    rng: np.random.Generator, kind: str, n: int, ranges: Ranges, arena: Arena, safety: float
) -> Plan:
    """Draw a reference of ``kind`` for ``n`` vehicles (see the module docstring).

    ``safety`` (m) is the separation two resting plans need
    (:func:`mjformation.mpc.config.rest_separation`): every offset set keeps its vehicles at
    least that far apart on some axis.
    """
    if kind == "point_to_point":
        return _point_to_point(rng, n, ranges, arena, safety)
    v = ranges.vehicles
    for _ in range(50):
        spacing = rng.uniform(*v.spacing)
        shape, offsets = formation_shape(rng, n, spacing, v.layer_height)
        if kind in ("formation_switch", "swap"):
            target_shape, target = _second_shape(rng, kind, shape, offsets, spacing, ranges)
            extent = np.maximum(np.abs(offsets).max(axis=0), np.abs(target).max(axis=0))
        else:
            target = offsets
            extent = np.abs(offsets).max(axis=0)
        box = arena.centre_box(extent)
        if box is None or min(min_chebyshev(offsets), min_chebyshev(target)) < safety:
            continue
        labels: dict[str, Any] = {"shape": shape, "spacing_m": spacing}
        if kind == "spiral":
            return _spiral(rng, ranges, box, extent, offsets, labels)
        if kind == "line":
            return _line(rng, ranges, box, offsets, labels)
        if kind == "waypoints":
            return _waypoints(rng, ranges, box, offsets, labels)
        labels["target_shape"] = target_shape
        point = rng.uniform(*_z_limited(box, ranges))
        ref = {"type": "hover", "point": point.tolist()}
        switch, peak = _blend(rng, offsets, target, ranges)
        return Plan(kind, ref, offsets, [switch], labels | {"peak_speed_mps": peak})
    raise RuntimeError(f"no {n}-vehicle shape fits the arena {arena}: widen it or lower spacing")


def _z_limited(box: tuple[NDArray, NDArray], ranges: Ranges) -> tuple[NDArray, NDArray]:
    """The centre box with its height limited to ``reference.z``."""
    lo, hi = box[0].copy(), box[1].copy()
    lo[2] = min(max(lo[2], ranges.reference.z[0]), hi[2])
    hi[2] = max(min(hi[2], ranges.reference.z[1]), lo[2])
    return lo, hi


def _spiral(
    rng: Generator, ranges: Ranges, box: Box, extent: Array, offsets: Array, labels: Labels
) -> Plan:
    r = ranges.reference
    lo, hi = _z_limited(box, ranges)
    half = 0.5 * (box[1][:2] - box[0][:2])
    radius = min(rng.uniform(*r.spiral_radius), float(half.min()))
    centre = rng.uniform(box[0][:2] + radius, box[1][:2] - radius)
    rate = min(rng.uniform(*r.spiral_rate), r.speed_max / max(radius, 1e-9))
    z0 = rng.uniform(lo[2], hi[2])
    climb_room = (box[1][2] - z0) / ranges.duration
    climb = min(rng.uniform(*r.spiral_climb), max(0.0, climb_room))
    ref = {
        "type": "spiral",
        "center": centre.tolist(),
        "radius": radius,
        "angular_rate": rate * float(rng.choice([-1.0, 1.0])),
        "phase": rng.uniform(0.0, 2.0 * math.pi),
        "z0": z0,
        "climb_rate": climb,
    }
    return Plan(
        "spiral",
        ref,
        offsets,
        labels={**labels, "peak_speed_mps": math.hypot(radius * rate, climb)},
    )


def _line(rng: Generator, ranges: Ranges, box: Box, offsets: Array, labels: Labels) -> Plan:
    r = ranges.reference
    lo, hi = _z_limited(box, ranges)
    start = rng.uniform(lo, hi)
    azimuth = rng.uniform(0.0, 2.0 * math.pi)
    elevation = rng.uniform(-0.35, 0.35)
    direction = np.array(
        [
            math.cos(azimuth) * math.cos(elevation),
            math.sin(azimuth) * math.cos(elevation),
            math.sin(elevation),
        ]
    )
    end = np.clip(start + direction * rng.uniform(*r.line_speed) * ranges.duration, *box)
    velocity = (end - start) / ranges.duration
    ref = {"type": "line", "start": start.tolist(), "velocity": velocity.tolist()}
    return Plan(
        "line", ref, offsets, labels={**labels, "peak_speed_mps": float(np.linalg.norm(velocity))}
    )


def _waypoints(rng: Generator, ranges: Ranges, box: Box, offsets: Array, labels: Labels) -> Plan:
    r = ranges.reference
    lo, hi = _z_limited(box, ranges)
    count = int(rng.integers(r.waypoints[0], r.waypoints[1] + 1))
    points = [rng.uniform(lo, hi)] + [rng.uniform(*box) for _ in range(count - 1)]
    first = rng.uniform(0.0, min(1.0, 0.2 * ranges.duration))
    available = ranges.duration - r.hold_end - first
    for _ in range(30):  # pull the points together until the path fits in time
        legs, gaps = _legs(points, r.speed_max, available)
        if sum(gaps) <= available:
            break
        scale = available / sum(gaps)
        for k in range(1, count):
            points[k] = points[k - 1] + scale * (points[k] - points[k - 1])
    legs, gaps = _legs(points, r.speed_max, available)
    gaps = [g * min(1.0, available / sum(gaps)) for g in gaps]
    times = np.cumsum([first, *gaps])
    peak = max(BLEND_PEAK * d / g for d, g in zip(legs, gaps, strict=True))
    ref = {"type": "waypoints", "points": [p.tolist() for p in points], "times": times.tolist()}
    return Plan("waypoints", ref, offsets, labels={**labels, "peak_speed_mps": peak})


def _legs(
    points: list[NDArray], speed_max: float, available: float
) -> tuple[list[float], list[float]]:
    """Length of every leg (m) and its time at ``speed_max`` peak speed (s), at least 1 s or
    an equal share of the ``available`` time if that is shorter."""
    floor = min(1.0, available / (len(points) - 1))
    legs = [float(np.linalg.norm(b - a)) for a, b in itertools.pairwise(points)]
    return legs, [max(floor, BLEND_PEAK * d / speed_max) for d in legs]


def _second_shape(
    rng: Generator, kind: str, shape: str, offsets: Array, spacing: float, ranges: Ranges
) -> tuple[str, Array]:
    """The shape a switch blends into: another random shape in a random order (switch), or
    the same shape with pairs exchanged (swap; a circle of even size may swap across it)."""
    n = len(offsets)
    if kind == "formation_switch":
        target_shape, target = formation_shape(rng, n, spacing, ranges.vehicles.layer_height)
        return target_shape, target[rng.permutation(n)]
    order = np.arange(n)
    if shape == "circle" and n % 2 == 0 and rng.uniform() < 0.5:
        half = n // 2
        order = np.concatenate([np.arange(half, n), np.arange(half)])
        return "antipodal", offsets[order]
    shuffled = rng.permutation(n)
    pairs = int(rng.integers(1, n // 2 + 1)) if n >= 2 else 0
    for k in range(pairs):
        a, b = shuffled[2 * k], shuffled[2 * k + 1]
        order[a], order[b] = b, a
    return f"{pairs}-pair", offsets[order]


def _blend(
    rng: Generator, offsets: Array, target: Array, ranges: Ranges
) -> tuple[dict[str, Any], float]:
    """The offset switch from ``offsets`` to ``target`` and its peak speed (m/s)."""
    r = ranges.reference
    distance = float(np.linalg.norm(target - offsets, axis=1).max())
    latest_end = ranges.duration - r.hold_end
    start = rng.uniform(*r.switch_start)
    duration = max(rng.uniform(*r.switch_duration), BLEND_PEAK * distance / r.speed_max)
    duration = min(duration, latest_end - r.switch_start[0])
    start = max(r.switch_start[0], min(start, latest_end - duration))
    switch = {"time": start, "duration": duration, "offsets": target.tolist()}
    return switch, BLEND_PEAK * distance / duration


def _point_to_point(rng: Generator, n: int, ranges: Ranges, arena: Arena, safety: float) -> Plan:
    """Random starts and goals in the arena (heights within ``reference.z``)."""
    r = ranges.reference
    lo, hi = arena.lower.copy(), arena.upper.copy()
    lo[2], hi[2] = max(lo[2], r.z[0]), min(hi[2], max(r.z[1], lo[2]))
    reach = r.speed_max * (ranges.duration - r.hold_end - r.switch_start[0]) / BLEND_PEAK
    spacing = max(ranges.vehicles.spacing[0], math.sqrt(2.0) * safety)
    starts, goals = _starts_and_goals(rng, lo, hi, n, spacing, reach)
    centre = 0.5 * (lo + hi)
    switch, peak = _blend(rng, starts - centre, goals - centre, ranges)
    ref = {"type": "hover", "point": centre.tolist()}
    labels = {"shape": "random", "spacing_m": spacing, "peak_speed_mps": peak}
    return Plan("point_to_point", ref, starts - centre, [switch], labels)


def _starts_and_goals(
    rng: Generator, lo: Array, hi: Array, n: int, spacing: float, reach: float
) -> tuple[Array, Array]:
    """n starts and n goals in ``[lo, hi]``, each set ``spacing`` apart, goal i within
    ``reach`` of start i (drawn again until the darts succeed)."""
    while True:
        starts = points_apart(rng, lo, hi, n, spacing)
        if starts is None:
            continue
        goals = points_apart(rng, lo, hi, n, spacing, starts, reach)
        if goals is not None:
            return starts, goals
