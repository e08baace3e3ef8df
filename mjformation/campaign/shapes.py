"""Formation shapes for the generator: n offsets ``rho_i`` (m), centred, in a horizontal plane.

Every shape keeps neighbours at least ``spacing`` apart horizontally; with the spacing above
``sqrt(2)`` times the safety distance, any two offsets are also outside each other's safety
box (``|dx| >= D`` or ``|dy| >= D``) however the shape is turned.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

SHAPES = ("line", "grid", "circle", "random")
LINE_MAX_LENGTH = 4.5
"""m: longer lines would not fit the arena with room to move."""


def formation_shape(
    rng: np.random.Generator, n: int, spacing: float, layer_height: float
) -> tuple[str, NDArray[np.float64]]:
    """A random shape kind and its (n, 3) offsets (m), turned by a random yaw.

    Args:
        rng: the draws.
        n: number of vehicles.
        spacing: smallest horizontal distance between two offsets (m).
        layer_height: ``random`` shapes get heights uniform in [-h, h] (m).
    """
    kinds = [k for k in SHAPES if k != "line" or (n - 1) * spacing <= LINE_MAX_LENGTH]
    kind = str(rng.choice(kinds))
    if kind == "line":
        xy = np.stack([(np.arange(n) - (n - 1) / 2) * spacing, np.zeros(n)], axis=1)
    elif kind == "grid":
        cols = math.ceil(math.sqrt(n))
        k = np.arange(n)
        xy = np.stack([k % cols, k // cols], axis=1) * spacing
    elif kind == "circle":
        radius = spacing / (2.0 * math.sin(math.pi / n)) if n > 1 else 0.0
        angle = 2.0 * math.pi * np.arange(n) / n
        xy = radius * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    else:
        xy = _scatter(rng, n, spacing)
    yaw = rng.uniform(0.0, 2.0 * math.pi)
    turn = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    xy = (xy - xy.mean(axis=0)) @ turn.T
    z = rng.uniform(-layer_height, layer_height, n) if kind == "random" else np.zeros(n)
    return kind, np.column_stack([xy, z])


def _scatter(rng: np.random.Generator, n: int, spacing: float) -> NDArray[np.float64]:
    """n points in a disc, pairwise >= ``spacing`` apart (dart throwing, disc grows on failure)."""
    radius = spacing * (0.5 * math.sqrt(n) + 0.3)
    while True:
        points: list[NDArray[np.float64]] = []
        for _ in range(200 * n):
            r = radius * math.sqrt(rng.uniform())
            a = rng.uniform(0.0, 2.0 * math.pi)
            p = np.array([r * math.cos(a), r * math.sin(a)])
            if all(np.linalg.norm(p - q) >= spacing for q in points):
                points.append(p)
                if len(points) == n:
                    return np.array(points)
        radius *= 1.1


def points_apart(
    rng: np.random.Generator,
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    n: int,
    spacing: float,
    near: NDArray[np.float64] | None = None,
    reach: float = math.inf,
) -> NDArray[np.float64] | None:
    """n points uniform in the box ``[lower, upper]`` (m), pairwise >= ``spacing`` apart
    horizontally; point i within ``reach`` of ``near[i]`` when given. None when the darts fail."""
    points: list[NDArray[np.float64]] = []
    for i in range(n):
        for _ in range(500):
            p = rng.uniform(lower, upper)
            if near is not None and np.linalg.norm(p - near[i]) > reach:
                continue
            if all(np.linalg.norm((p - q)[:2]) >= spacing for q in points):
                points.append(p)
                break
        else:
            return None
    return np.array(points)


def min_chebyshev(points: NDArray[np.float64]) -> float:
    """Smallest ``max(|dx|, |dy|, |dz|)`` over all pairs (m); inf for fewer than two points."""
    if len(points) < 2:
        return math.inf
    diff = np.abs(points[:, None, :] - points[None, :, :]).max(axis=2)
    return float(diff[np.triu_indices(len(points), 1)].min())
