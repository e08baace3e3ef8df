"""Virtual structure: reference trajectories ``r_d(t)`` and per-vehicle formation offsets.

Every vehicle ``i`` tracks ``r_d(t) + rho_i(t) + s(t)``: the reference, its offset (constant,
or blended into new offsets by scheduled formation switches) and an optional shift ``s(t)`` of
the whole structure (how a user or the Gym environment moves the formation). World frame, z-up,
metres, seconds.
"""

from __future__ import annotations

import functools
import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mjformation.errors import FieldError

Vec3 = tuple[float, float, float]


def _vec3(value: ArrayLike, what: str) -> Vec3:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} must be 3 finite numbers (m), got {value!r}")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


def _times(times: ArrayLike) -> NDArray[np.float64]:
    t = np.asarray(times, dtype=float)
    if t.ndim != 1:
        raise ValueError(f"times must be a 1-D array (s), got shape {t.shape}")
    return t


def minimum_jerk(s: NDArray[np.float64]) -> NDArray[np.float64]:
    """Minimum-jerk blend ``10 s^3 - 15 s^4 + 6 s^5`` of a phase ``s`` clipped to [0, 1].

    Zero first and second derivative at both ends, so a blend starts and stops at rest.
    """
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10.0 + s * (-15.0 + 6.0 * s))


class Reference(ABC):
    """A reference trajectory ``r_d(t)`` of the virtual structure (world frame, m)."""

    @abstractmethod
    def positions(self, times: ArrayLike) -> NDArray[np.float64]:
        """Positions at ``times`` (K,) in seconds, as a (K, 3) array in metres."""

    def position(self, t: float) -> NDArray[np.float64]:
        """Position at time ``t`` (s), shape (3,) in metres."""
        return self.positions(np.array([t]))[0]


@dataclass(frozen=True)
class Spiral(Reference):
    """Climbing helix ``x = cx + R cos(w t + phase)``, ``y = cy + R sin(w t + phase)``,
    ``z = z0 + climb_rate t``.

    The paper's spiral ``x = 2 cos(0.2 t)``, ``y = -2 sin(0.2 t)``, ``z = 0.3 t + 1`` is the
    default: ``angular_rate = -0.2`` (clockwise seen from above).

    Attributes:
        center: (cx, cy) of the helix axis (m).
        radius: R (m), > 0.
        angular_rate: w (rad/s), signed; negative turns clockwise seen from above.
        phase: angle at t = 0 (rad).
        z0: height at t = 0 (m).
        climb_rate: vertical speed (m/s).
    """

    center: tuple[float, float] = (0.0, 0.0)
    radius: float = 2.0
    angular_rate: float = -0.2
    phase: float = 0.0
    z0: float = 1.0
    climb_rate: float = 0.3

    def __post_init__(self) -> None:
        values = (*self.center, self.radius, self.angular_rate, self.phase, self.z0)
        if not all(math.isfinite(v) for v in (*values, self.climb_rate)):
            raise ValueError(f"Spiral parameters must be finite, got {self}")
        if self.radius <= 0.0:
            raise FieldError("radius", f"Spiral radius must be > 0 m, got {self.radius}", "> 0 (m)")

    def positions(self, times: ArrayLike) -> NDArray[np.float64]:
        t = _times(times)
        angle = self.angular_rate * t + self.phase
        return np.column_stack(
            (
                self.center[0] + self.radius * np.cos(angle),
                self.center[1] + self.radius * np.sin(angle),
                self.z0 + self.climb_rate * t,
            )
        )


@dataclass(frozen=True)
class Line(Reference):
    """Straight line at constant velocity: ``r_d(t) = start + velocity t``.

    Attributes:
        start: position at t = 0 (m).
        velocity: constant velocity (m/s).
    """

    start: Vec3 = (0.0, 0.0, 1.0)
    velocity: Vec3 = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", _vec3(self.start, "Line start"))
        object.__setattr__(self, "velocity", _vec3(self.velocity, "Line velocity"))

    def positions(self, times: ArrayLike) -> NDArray[np.float64]:
        t = _times(times)
        return np.asarray(self.start) + t[:, None] * np.asarray(self.velocity)


@dataclass(frozen=True)
class Hover(Reference):
    """A fixed point: ``r_d(t) = point`` (m)."""

    point: Vec3 = (0.0, 0.0, 1.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "point", _vec3(self.point, "Hover point"))

    def positions(self, times: ArrayLike) -> NDArray[np.float64]:
        t = _times(times)
        return np.tile(np.asarray(self.point), (t.size, 1))


@dataclass(frozen=True)
class Waypoints(Reference):
    """Rest-to-rest minimum-jerk segments through waypoints.

    Holds ``points[0]`` before ``times[0]`` and ``points[-1]`` after ``times[-1]``; between
    ``times[k]`` and ``times[k+1]`` it blends ``points[k]`` into ``points[k+1]`` with
    :func:`minimum_jerk`, so velocity and acceleration are continuous and zero at every waypoint.
    The peak speed of a segment is ``1.875 |dp| / dt``.

    Attributes:
        points: (W, 3) waypoints (m), W >= 2.
        times: (W,) strictly increasing arrival times (s).
    """

    points: tuple[Vec3, ...]
    times: tuple[float, ...]

    def __post_init__(self) -> None:
        points = tuple(_vec3(p, f"Waypoints point {k}") for k, p in enumerate(self.points))
        times = tuple(float(t) for t in self.times)
        if len(points) < 2 or len(times) != len(points):
            raise FieldError(
                "points",
                f"Waypoints need >= 2 points and one time per point, got {len(points)} points "
                f"and {len(times)} times",
                "at least 2 points, one time each",
            )
        if not all(math.isfinite(t) for t in times) or np.any(np.diff(times) <= 0.0):
            raise FieldError(
                "times",
                f"Waypoints times must be finite and strictly increasing: {times}",
                "strictly increasing times (s)",
            )
        object.__setattr__(self, "points", points)
        if times[0] < 0.0:
            raise FieldError(
                "times",
                f"Waypoints times start at {times[0]} s, before the run does",
                "times >= 0 (s), strictly increasing",
            )
        object.__setattr__(self, "times", times)

    def positions(self, times: ArrayLike) -> NDArray[np.float64]:
        t = _times(times)
        knots = np.asarray(self.times)
        points = np.asarray(self.points)
        seg = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, len(knots) - 2)
        phase = (t - knots[seg]) / (knots[seg + 1] - knots[seg])
        blend = minimum_jerk(phase)[:, None]
        return points[seg] + blend * (points[seg + 1] - points[seg])


@dataclass(frozen=True)
class OffsetSwitch:
    """A scheduled change of formation shape.

    From ``time`` to ``time + duration`` every offset blends (minimum jerk) from the offsets in
    force before into ``offsets``; afterwards ``offsets`` hold.

    Attributes:
        time: start of the blend (s), >= 0.
        duration: blend length (s), > 0.
        offsets: (n, 3) new offsets (m), one row per vehicle.
    """

    time: float
    duration: float
    offsets: tuple[Vec3, ...]

    def __post_init__(self) -> None:
        if not (math.isfinite(self.time) and self.time >= 0.0):
            raise FieldError(
                "time", f"OffsetSwitch time must be finite and >= 0 s, got {self.time}", ">= 0 (s)"
            )
        if not (math.isfinite(self.duration) and self.duration > 0.0):
            raise FieldError(
                "duration", f"OffsetSwitch duration must be > 0 s, got {self.duration}", "> 0 (s)"
            )
        offsets = tuple(_vec3(o, f"OffsetSwitch offset {i}") for i, o in enumerate(self.offsets))
        object.__setattr__(self, "offsets", offsets)


@dataclass(frozen=True)
class StructureShift:
    """Rigid motion added to the whole virtual structure: ``s(t) = offset + velocity (t - t0)``.

    The Gym environment's ``formation`` control mode accumulates its actions into one of these;
    the zero shift (the default) flies the scenario's own reference.

    Attributes:
        offset: displacement at ``t0`` (m).
        velocity: drift velocity (m/s).
        t0: time at which the displacement equals ``offset`` (s).
    """

    offset: Vec3 = (0.0, 0.0, 0.0)
    velocity: Vec3 = (0.0, 0.0, 0.0)
    t0: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "offset", _vec3(self.offset, "StructureShift offset"))
        object.__setattr__(self, "velocity", _vec3(self.velocity, "StructureShift velocity"))
        if not math.isfinite(self.t0):
            raise ValueError(f"StructureShift t0 must be finite (s), got {self.t0}")

    def at(self, times: ArrayLike) -> NDArray[np.float64]:
        """Displacement at ``times`` (K,) s, as (K, 3) m."""
        t = _times(times)
        return np.asarray(self.offset) + (t - self.t0)[:, None] * np.asarray(self.velocity)


@dataclass(frozen=True)
class Formation:
    """Virtual structure: one reference, per-vehicle offsets, formation switches and a shift.

    Attributes:
        reference: the structure's trajectory ``r_d(t)``.
        offsets: (n, 3) offsets ``rho_i`` in force from t = 0 (m).
        switches: formation changes in time order (non-overlapping).
        shift: rigid displacement of the whole structure (zero by default).
    """

    reference: Reference
    offsets: tuple[Vec3, ...]
    switches: tuple[OffsetSwitch, ...] = ()
    shift: StructureShift = field(default_factory=StructureShift)

    def __post_init__(self) -> None:
        offsets = tuple(_vec3(o, f"Formation offset {i}") for i, o in enumerate(self.offsets))
        if not offsets:
            raise ValueError("Formation needs at least one vehicle offset")
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "switches", tuple(self.switches))
        for k, sw in enumerate(self.switches):
            if len(sw.offsets) != len(offsets):
                raise ValueError(
                    f"Formation switch {k} has {len(sw.offsets)} offsets, expected {len(offsets)}"
                )
            if k > 0:
                prev = self.switches[k - 1]
                if sw.time < prev.time + prev.duration:
                    raise FieldError(
                        f"switches[{k}].time",
                        f"Formation switch {k} starts at {sw.time} s, before switch {k - 1} "
                        f"ends at {prev.time + prev.duration} s: order them and do not overlap",
                        f">= {prev.time + prev.duration} s (time order, no overlap)",
                    )

    @property
    def n_vehicles(self) -> int:
        """Number of vehicles n."""
        return len(self.offsets)

    def offsets_at(self, i: int, times: ArrayLike) -> NDArray[np.float64]:
        """Offset ``rho_i`` of vehicle ``i`` at ``times`` (K,) s, as (K, 3) m."""
        if not 0 <= i < self.n_vehicles:
            raise IndexError(f"vehicle index {i} outside 0..{self.n_vehicles - 1}")
        return self._offsets(_times(times), slice(i, i + 1))[0]

    def _offsets(
        self, t: NDArray[np.float64], vehicles: slice = slice(None)
    ) -> NDArray[np.float64]:
        """(v, K, 3) the ``vehicles``' offsets at times ``t`` (K,) s (m): the initial offsets
        blended towards each switch's by its minimum-jerk profile, switch by switch."""
        initial, switched = self._offset_arrays
        rho = np.repeat(initial[vehicles, None, :], t.size, axis=1)
        for sw, offsets in zip(self.switches, switched, strict=True):
            blend = minimum_jerk((t - sw.time) / sw.duration)[None, :, None]
            rho = rho + blend * (offsets[vehicles, None, :] - rho)
        return rho

    @functools.cached_property
    def _offset_arrays(self) -> tuple[NDArray[np.float64], list[NDArray[np.float64]]]:
        """(n, 3) initial offsets and each switch's (n, 3) (m), as arrays once."""
        return np.array(self.offsets), [np.array(sw.offsets) for sw in self.switches]

    def target(self, i: int, times: ArrayLike) -> NDArray[np.float64]:
        """Desired CoM positions of vehicle ``i`` at ``times`` (K,) s, as (K, 3) m."""
        t = _times(times)
        return self.reference.positions(t) + self.offsets_at(i, t) + self.shift.at(t)

    def targets(self, times: ArrayLike) -> NDArray[np.float64]:
        """Desired CoM positions of every vehicle at ``times`` (K,) s, as (n, K, 3) m: each
        vehicle's :meth:`target`, the reference, the offsets and the shift evaluated once for
        all."""
        t = _times(times)
        return self.reference.positions(t) + self._offsets(t) + self.shift.at(t)

    def with_shift(self, shift: StructureShift) -> Formation:
        """The same formation moved by ``shift`` (replaces any previous shift)."""
        return Formation(self.reference, self.offsets, self.switches, shift)

    def offset_sets(self) -> Sequence[tuple[Vec3, ...]]:
        """Every offset set the formation holds at rest: the initial one and each switch's."""
        return [self.offsets, *(sw.offsets for sw in self.switches)]
