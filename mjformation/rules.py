"""The MPC's own safety rules, measured on the simulated centres of mass.

The MPC promises two rules about every vehicle's centre of mass (CoM), on the continuous path:

* obstacle rule: outside every box inflated by the protection radius ``l``;
* separation rule: per-axis separation ``max_n |r_i,n - r_j,n| - D_n >= 0`` from every
  neighbour it hears (the paper's (33)-(35), on at least one axis).

:class:`RuleMeter` evaluates both at every physics step and keeps the smallest margin (m;
negative = violated) and when it happened. Frames: world, metres.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mjformation.obstacles import Box

Array = NDArray[np.float64]


@dataclass(frozen=True)
class RuleMargins:
    """Smallest margins of the CoM rules over a run (m; negative = violated; None = no
    obstacle or no neighbour pair).

    Attributes:
        obstacle_margin_min_m: smallest distance outside a box inflated by ``l`` (per-axis,
            the largest over axes: the face the CoM is beyond).
        obstacle_time_s: when it occurred (s).
        separation_margin_min_m: smallest ``max_n |r_i,n - r_j,n| - D_n`` over neighbour pairs.
        separation_time_s: when it occurred (s).
    """

    obstacle_margin_min_m: float | None
    obstacle_time_s: float | None
    separation_margin_min_m: float | None
    separation_time_s: float | None


class RuleMeter:
    """Running minima of the CoM rules.

    Args:
        obstacles: the boxes (static or moving).
        protection_radius: ``l`` (m).
        safety_distance: ``D`` (3,) per axis (m).
        pairs: the vehicle pairs (i, j) bound by the separation rule.
    """

    def __init__(
        self,
        obstacles: Sequence[Box],
        protection_radius: float,
        safety_distance: Sequence[float],
        pairs: Sequence[tuple[int, int]],
    ) -> None:
        self.obstacles = tuple(obstacles)
        self.radius = float(protection_radius)
        self.distance = np.asarray(safety_distance, dtype=float)
        self.pairs = np.array(pairs, dtype=np.int64).reshape(-1, 2)
        self._lower = np.array([box.lower for box in self.obstacles]).reshape(-1, 3)
        self._upper = np.array([box.upper for box in self.obstacles]).reshape(-1, 3)
        self._velocity = np.array([box.velocity for box in self.obstacles]).reshape(-1, 3)
        self._obstacle = (np.inf, np.nan)
        self._separation = (np.inf, np.nan)

    def update(self, times: Sequence[float], positions: Array) -> None:
        """Take the CoM ``positions`` (k, n, 3) (m) of k physics steps at ``times`` (k,) (s).

        Every step is measured (the margins of all k steps in one vectorized pass); the
        running minima and their times are those of taking the steps one by one.
        """
        if not len(times):
            return
        if self.obstacles:
            t = np.asarray(times, dtype=float)[:, None, None]
            shift = self._velocity * t  # Box.at(t) for every box and step: (k, boxes, 3)
            lowers = (self._lower + shift - self.radius)[:, None]
            uppers = (self._upper + shift + self.radius)[:, None]
            p = positions[:, :, None, :]
            outside = np.maximum(lowers - p, p - uppers).max(axis=3)
            self._obstacle = _first_min(self._obstacle, outside.min(axis=(1, 2)), times)
        if self.pairs.size:
            gap = np.abs(positions[:, self.pairs[:, 0]] - positions[:, self.pairs[:, 1]])
            worst = (gap - self.distance).max(axis=2).min(axis=1)
            self._separation = _first_min(self._separation, worst, times)

    def margins(self) -> RuleMargins:
        """The smallest margins so far."""

        def pick(value: tuple[float, float]) -> tuple[float | None, float | None]:
            return (None, None) if not np.isfinite(value[0]) else (value[0], value[1])

        obstacle, separation = pick(self._obstacle), pick(self._separation)
        return RuleMargins(*obstacle, *separation)


def _first_min(
    best: tuple[float, float], worst: Array, times: Sequence[float]
) -> tuple[float, float]:
    """The running minimum ``(margin, time)`` after the steps' ``worst`` margins, in order (a
    later equal margin keeps the earlier time)."""
    for value, t in zip(worst.tolist(), times, strict=True):
        if value < best[0]:
            best = (value, t)
    return best


def mutual_pairs(neighbours: Sequence[Sequence[int]]) -> list[tuple[int, int]]:
    """Pairs (i, j), i < j, that hear each other: the pairs the separation rule binds."""
    return [
        (i, j)
        for i in range(len(neighbours))
        for j in range(i + 1, len(neighbours))
        if j in neighbours[i] and i in neighbours[j]
    ]
