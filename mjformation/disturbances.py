"""External forces on the vehicles: constant, step and gust disturbances as force pulses.

World frame, newtons, seconds. A scenario's disturbances become one
:class:`DisturbanceSchedule` per run (:func:`build_schedule`); gusts are drawn from the seed.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from mjformation.errors import FieldError

Vec3 = tuple[float, float, float]

MAX_PULSES = 10_000
"""Most force pulses a schedule may hold. :meth:`DisturbanceSchedule.forces` weighs every
pulse at each physics step (about 50 us per 1000 pulses, measured on a loaded 2-core machine),
so 10 000 pulses add about 0.5 ms to every physics step; a gust schedule that needs more should
use longer gusts."""


def _finite(value: float, field: str, allowed: str, low: float, strict: bool) -> None:
    ok = math.isfinite(value) and (value > low if strict else value >= low)
    if not ok:
        raise FieldError(field, f"got {value}", allowed)


def _force(force: Vec3) -> None:
    if len(force) != 3 or not all(math.isfinite(f) for f in force):
        raise FieldError("force", f"got {force}", "3 finite numbers (N)")


def _vehicles(vehicles: tuple[int, ...]) -> None:
    if len(set(vehicles)) != len(vehicles) or any(v < 0 for v in vehicles):
        raise FieldError("vehicles", f"got {list(vehicles)}", "distinct vehicle indices >= 0")
    if not vehicles:
        raise FieldError(
            "vehicles",
            "an empty list: the force would act on no vehicle",
            "at least one vehicle index; leave the key out for every vehicle",
        )


@dataclass(frozen=True)
class ConstantForce:
    """A force applied during the whole run.

    Attributes:
        vehicles: indices of the vehicles it acts on.
        force: world-frame force on each (N).
    """

    vehicles: tuple[int, ...]
    force: Vec3

    def __post_init__(self) -> None:
        _vehicles(self.vehicles)
        _force(self.force)


@dataclass(frozen=True)
class StepForce:
    """A force switched on at ``start`` and off at ``end``.

    Attributes:
        vehicles: indices of the vehicles it acts on.
        force: world-frame force on each (N).
        start: switch-on time (s).
        end: switch-off time (s); None keeps it on to the end of the run.
    """

    vehicles: tuple[int, ...]
    force: Vec3
    start: float
    end: float | None = None

    def __post_init__(self) -> None:
        _vehicles(self.vehicles)
        _force(self.force)
        _finite(self.start, "start", "a number >= 0 (s)", 0.0, strict=False)
        if self.end is not None:
            _finite(self.end, "end", f"> start = {self.start} s", self.start, strict=True)


@dataclass(frozen=True)
class Gusts:
    """Random horizontal gusts, seeded from the scenario seed.

    Per vehicle, gust onsets after ``start`` are spaced by ``gust_duration`` plus an
    exponential gap of mean ``mean_interval`` and stop at ``end``; each gust has a uniform
    random horizontal direction, a peak uniform in ``[0, max_force]`` and a ``1 - cos`` profile
    lasting ``gust_duration``. At most ``(end - start) / gust_duration + 1`` gusts fit per
    vehicle, whatever the draws.

    Attributes:
        vehicles: indices of the vehicles it acts on.
        max_force: largest peak force (N).
        mean_interval: mean gap between one gust's end and the next onset (s).
        gust_duration: length of one gust (s).
        start: first possible onset (s).
        end: last possible onset (s); None = end of the run.
    """

    vehicles: tuple[int, ...]
    max_force: float
    mean_interval: float
    gust_duration: float
    start: float = 0.0
    end: float | None = None

    def __post_init__(self) -> None:
        _vehicles(self.vehicles)
        _finite(self.max_force, "max_force", "a number >= 0 (N)", 0.0, strict=False)
        _finite(self.mean_interval, "mean_interval", "a number > 0 (s)", 0.0, strict=True)
        _finite(self.gust_duration, "gust_duration", "a number > 0 (s)", 0.0, strict=True)
        _finite(self.start, "start", "a number >= 0 (s)", 0.0, strict=False)
        if self.end is not None:
            _finite(self.end, "end", f"> start = {self.start} s", self.start, strict=True)

    def max_pulses(self, duration: float) -> int:
        """Most gusts this can draw in a run of ``duration`` (s), over all its vehicles."""
        last = duration if self.end is None else self.end
        per_vehicle = max(0.0, last - self.start) / self.gust_duration + 1.0
        return math.ceil(per_vehicle) * len(self.vehicles)


Disturbance = ConstantForce | StepForce | Gusts


def max_pulses(disturbances: Sequence[Disturbance], duration: float) -> int:
    """Upper bound on the pulses of :func:`build_schedule` for a run of ``duration`` (s)."""
    return sum(
        d.max_pulses(duration) if isinstance(d, Gusts) else len(d.vehicles) for d in disturbances
    )


@dataclass(frozen=True, eq=False)
class DisturbanceSchedule:
    """Every disturbance of a run as force pulses, evaluated by :meth:`forces`.

    Attributes:
        n: number of vehicles.
        vehicle: (P,) vehicle of each pulse.
        start: (P,) onset (s).
        end: (P,) end (s), may be inf.
        force: (P, 3) world-frame force (N), the peak for a shaped pulse.
        shaped: (P,) True for a ``1 - cos`` gust profile, False for a constant pulse.
    """

    n: int
    vehicle: NDArray[np.int64]
    start: NDArray[np.float64]
    end: NDArray[np.float64]
    force: NDArray[np.float64]
    shaped: NDArray[np.bool_]
    _breaks: list[float] = field(init=False, repr=False, compare=False)
    _steady: dict[int, NDArray[np.float64] | None] = field(
        init=False, repr=False, compare=False, default_factory=dict
    )

    def __post_init__(self) -> None:
        # Between consecutive onsets and ends the active pulses do not change.
        breaks = sorted(set(self.start.tolist()) | set(self.end.tolist()))
        object.__setattr__(self, "_breaks", breaks)

    def forces(self, t: float) -> NDArray[np.float64]:
        """External world-frame force on every vehicle at time ``t`` (s), shape (n, 3) in N.

        Between two consecutive pulse onsets or ends without an active ``1 - cos`` gust the
        forces are constant: they are computed once per such interval and copied.
        """
        interval = bisect.bisect_right(self._breaks, t)
        if interval not in self._steady:
            active = (self.start <= t) & (t < self.end)
            steady = not np.any(active & self.shaped)
            self._steady[interval] = self._evaluate(t) if steady else None
        forces = self._steady[interval]
        return self._evaluate(t) if forces is None else forces.copy()

    def _evaluate(self, t: float) -> NDArray[np.float64]:
        """The forces at ``t`` (s), (n, 3) in N, from every pulse."""
        out = np.zeros((self.n, 3))
        active = (self.start <= t) & (t < self.end)
        if not np.any(active):
            return out
        weight = np.ones(self.start.shape)
        shaped = active & self.shaped
        span = self.end[shaped] - self.start[shaped]
        weight[shaped] = 0.5 * (1.0 - np.cos(2.0 * np.pi * (t - self.start[shaped]) / span))
        np.add.at(out, self.vehicle[active], self.force[active] * weight[active, None])
        return out


_Pulse = tuple[int, float, float, Vec3, bool]


def _gust_pulses(gusts: Gusts, duration: float, rng: np.random.Generator) -> list[_Pulse]:
    last = duration if gusts.end is None else gusts.end
    rows: list[_Pulse] = []
    for v in gusts.vehicles:
        onset = gusts.start + rng.exponential(gusts.mean_interval)
        while onset < last:
            angle = rng.uniform(0.0, 2.0 * np.pi)
            peak = rng.uniform(0.0, gusts.max_force)
            force = (peak * math.cos(angle), peak * math.sin(angle), 0.0)
            rows.append((v, onset, onset + gusts.gust_duration, force, True))
            onset += gusts.gust_duration + rng.exponential(gusts.mean_interval)
    return rows


def build_schedule(
    disturbances: Sequence[Disturbance], n: int, duration: float, seed: int
) -> DisturbanceSchedule:
    """The pulses of ``disturbances`` for ``n`` vehicles over ``duration`` (s).

    The k-th entry's gusts are drawn from ``numpy.random.default_rng([seed, 2, k])``.
    """
    rows: list[_Pulse] = []
    for k, dist in enumerate(disturbances):
        if isinstance(dist, ConstantForce):
            rows += [(v, -math.inf, math.inf, dist.force, False) for v in dist.vehicles]
        elif isinstance(dist, StepForce):
            end = math.inf if dist.end is None else dist.end
            rows += [(v, dist.start, end, dist.force, False) for v in dist.vehicles]
        else:
            rows += _gust_pulses(dist, duration, np.random.default_rng([seed, 2, k]))
    return DisturbanceSchedule(
        n=n,
        vehicle=np.array([r[0] for r in rows], dtype=np.int64),
        start=np.array([r[1] for r in rows], dtype=float),
        end=np.array([r[2] for r in rows], dtype=float),
        force=np.array([r[3] for r in rows], dtype=float).reshape(-1, 3),
        shaped=np.array([r[4] for r in rows], dtype=bool),
    )
