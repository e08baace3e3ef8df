"""Settings of one vehicle's MPC: horizons, weights, limits, geometry and estimator options."""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mjformation.errors import FieldError
from mjformation.mpc.constraints import corner_margin
from mjformation.mpc.estimator import KalmanEstimator, sensor_filter
from mjformation.obstacles import SWEEP_STEP

Vec3 = tuple[float, float, float]

NODE_LIMIT = 40
"""Default branch-and-bound node budget per solve. The built-ins need at most 38 nodes; their
slowest commits here (set-up about 5 ms, 0.3-0.6 ms a node against neighbours and boxes) take
20-30 ms, so a few periods per run exceed 20 ms: ``deterministic = false`` holds the compute
budget by the clock instead."""


class MPCConfigError(FieldError):
    """An :class:`MPCConfig` field is out of range: ``field`` names it (for a rule across
    fields, the one the message starts with), the message names the fix."""


def _vec3(name: str, value: ArrayLike) -> Vec3:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise MPCConfigError(
            name, f"MPCConfig.{name} must be 3 finite numbers (x, y, z), got {np.asarray(value)!r}"
        )
    return (float(arr[0]), float(arr[1]), float(arr[2]))


def rest_gaps(
    safety_distance: ArrayLike, tube_radius: float, max_speed: float, Ts: float, stride: int = 1
) -> NDArray[np.float64]:
    """Per-axis distance (3,) (m) the commit MIQP asks between two vehicles whose committed
    plans both rest: ``D_n + 2 tube_radius`` plus the corner-cutting margin of two vehicles at
    ``max_speed`` over a segment of ``stride`` periods (``2 max_speed stride Ts / 2``; late in
    a horizon a vehicle's own reachable speed is ``max_speed``, and the last segment ends at
    the terminal step, at most ``constraint_stride`` periods after the one before). Targets
    closer than this on every axis cannot all be held at once."""
    return np.asarray(safety_distance, dtype=float) + 2.0 * tube_radius + max_speed * stride * Ts


def rest_separation(
    safety_distance: ArrayLike, tube_radius: float, max_speed: float, Ts: float, stride: int = 1
) -> float:
    """The largest of :func:`rest_gaps` (m): enough on any axis."""
    return float(np.max(rest_gaps(safety_distance, tube_radius, max_speed, Ts, stride)))


def obstacle_grow(
    protection_radius: float,
    promise: ArrayLike,
    speed: ArrayLike,
    box_velocity: ArrayLike,
    segment: ArrayLike,
) -> NDArray[np.float64]:
    """Per-axis inflation (m) of a box at a constrained step of the commit MIQP, before the
    tightening (:meth:`MPCConfig.tightening`): the protection radius, the plan's own promise
    (m) and the corner-cutting margin (:func:`~mjformation.mpc.constraints.corner_margin`) of
    a ``segment`` (s) flown at up to ``speed`` (m/s) past a box moving at ``box_velocity``
    (m/s). Arrays broadcast (one row per constrained step)."""
    return np.asarray(
        protection_radius
        + np.asarray(promise)
        + corner_margin(np.asarray(speed), np.asarray(box_velocity), np.asarray(segment))
    )


def rest_clearance(
    tube_radius: float, max_speed: float, Ts: float, stride: int, tightening: float
) -> float:
    """Upper bound (m) of what the commit MIQP adds to the protection radius round a static
    box at a resting plan, late in a horizon: :func:`obstacle_grow` beyond the protection
    radius with the full promise ``tube_radius``, at ``max_speed`` over a ``stride``-period
    segment, plus the tightening's full value ``tightening``. A start or target nearer a box
    than this cannot be a committed plan's rest point."""
    grow = obstacle_grow(0.0, tube_radius, max_speed, 0.0, stride * Ts)
    return float(grow) + tightening


@dataclass(frozen=True)
class MPCConfig:
    """Settings of one vehicle's MPC (world frame, SI units).

    Attributes:
        Ts: control period (s).
        N: prediction horizon (periods).
        M: control horizon (periods), ``1 <= M <= N``.
        brake_periods: periods before the horizon's end at which the plan gets one more
            input increment (a late move), so a plan that must end at rest can keep tracking
            a moving reference and brake at the end instead of decelerating from step M on;
            None = the paper's M moves only.
        eta: output weight, ``Q = eta I`` (1/m^2).
        rho: increment weight, ``R = rho I`` (s^4/m^2).
        mass: vehicle mass (kg).
        g: gravity (m/s^2).
        tilt_max_deg: tilt limit ``phi_max`` (deg), in (0, 90).
        thrust_min: thrust magnitude lower limit ``f_min`` (N).
        thrust_max: thrust magnitude upper limit ``f_max`` (N).
        pyramid_faces: faces ``K >= 3`` of the pyramid inscribed in the tilt cone.
        r_min: arena lower corner (m). A vehicle below it (e.g. on the floor before take-off)
            may not move further out: on that axis the bound is its current coordinate.
        r_max: arena upper corner (m), with the same rule.
        protection_radius: radius ``l`` of the sphere holding the vehicle (m); obstacles are
            inflated by it.
        safety_distance: ``D``, per-axis CoM separation from each neighbour (m), ``>= 2 l``.
        max_speed: per-axis speed bound (m/s) used for the corner-cutting margins between
            samples (see :func:`~mjformation.mpc.constraints.corner_margin`); the guarantee
            on the continuous path holds while the vehicle flies slower than this.
        disturbance_max: bound (m/s^2, per axis) on the disturbance the incremental model
            infers each period, ``(v(k) - v(k-1)) / Ts - u(k-1)``. The paper's model (None)
            takes it whole, so the attitude loop's lag during an abrupt manoeuvre reads as a
            large disturbance, the prediction overshoots and the MIQP can become infeasible;
            a bound above the sustained disturbances keeps the integral action for those.
        disturbance_filter_s: time constant (s) of a first-order low-pass on that inferred
            disturbance; 0 (default) = the paper's model. Unity gain at rest, so the integral
            action still removes a sustained disturbance.
        disturbance_from_thrust: infer the disturbance from the thrust the vehicle realized
            over the last period (its own rotor thrusts along its measured body z axis, passed
            to :meth:`MPCController.step` as ``realized_thrust``) instead of from the commanded
            ``u(k-1)``: ``(v(k) - v(k-1)) / Ts - (f_realized / m - g e3)``. The attitude
            loop's lag then no longer reads as a disturbance. False (default) = the paper's
            model; also used whenever no ``thrust`` is given.
        obstacle_tightening: extra inflation (m) of every obstacle at the later prediction
            steps, ramped linearly from 0 at step 1 to its full value at step
            ``tightening_steps + 1`` (0, default = the paper's problem). The plan then rides
            that far outside the inflated box, and the model errors of one period (attitude
            lag) eat into the ramp instead of making the first steps' rows bind, where a
            millimetre costs metres per second squared of input (see docs).
        tightening_steps: prediction steps over which the tightening ramps up (>= 1).
        detection_radius: static obstacles and neighbours farther than this (m) stay out
            of the MIQP when no position the thrust limits allow at a constrained step comes
            near them (so nothing a plan could hit is left out); a moving box always enters
            (its path may reach the plan's rest point from afar); None (default) = all, as
            in the paper.
        constraint_stride: avoidance rows only at every ``constraint_stride``-th prediction
            step (1 = every step, as in the paper); the margins grow with the gap.
        prune_unreachable: leave out disjunctions and arena rows that hold for every input
            the thrust limits allow (exact, on by default).
        tube_radius: per-axis distance (m) within which a vehicle promises to fly round its
            committed plan once the plan is ``tube_ramp_steps`` periods old; obstacles are
            inflated by the promise and neighbour boxes by both vehicles' promises at commits.
        tube_start: the promise (m) at the commit itself; it grows linearly to
            ``tube_radius`` over ``tube_ramp_steps`` periods. A fresh plan starts where the
            vehicle is, so only the one-period model error separates them; the room between
            the two promises is what lets the next commit start from a slightly deviated state.
        tube_ramp_steps: periods over which the promise grows (>= 1).
        max_du: bound (m/s^2 per period, per axis) on every input increment (the late move:
            ``LATE_MOVE_RAMP`` times it, realized later as a ramp), so the thrust direction the
            attitude loop tracks turns at a bounded rate (realized tilt stays near the
            commanded one); None = the paper's problem (no bound).
        guidance_speed: speed (m/s) of the reference re-drawn along the shortest path round
            the boxes when they block the way (:mod:`mjformation.mpc.guidance`); None = the
            paper's reference, unchanged.
        sweep_step: travel (m) of a moving box per segment of the path that a plan's rest
            point must avoid (:meth:`mjformation.obstacles.Box.sweep`): smaller hugs the path
            closer (less conservative), at one more disjunction per segment.
        node_limit: branch-and-bound node budget per solve (the deterministic budget; the
            default :data:`NODE_LIMIT` fits the 20 ms period here).
        compute_budget: wall-clock budget (s) of one period's planning; None = ``Ts``. Deadline
            misses are counted against it.
        deterministic: True: the solver stops at ``node_limit`` only, so runs are
            reproducible; False: it also stops when the compute budget is spent and the best
            incumbent (or the committed plan) is flown.
        node_solver: the branch-and-bound's node QP solver ("auto", "daqp" or "osqp").
        gap_tol: relative optimality gap at which the solver stops.
        position_noise: standard deviation (m, per axis) of the position the vehicle measures;
            set from the scenario's ``[sensors]``, not from ``[mpc]``. With either noise > 0
            the vehicle plans from a Kalman filter's estimate
            (:mod:`mjformation.mpc.estimator`) and its promise grows by the estimate's error
            bound (:attr:`estimation_margin`); both 0 (default) = the paper's exact state.
        velocity_noise: standard deviation (m/s, per axis) of the measured velocity; likewise.
    """

    Ts: float = 0.02
    N: int = 70
    M: int = 5
    brake_periods: int | None = 25
    eta: float = 1.0
    rho: float = 0.01
    mass: float = 1.0
    g: float = 9.81
    tilt_max_deg: float = 30.0
    thrust_min: float = 2.0
    thrust_max: float = 20.0
    pyramid_faces: int = 8
    r_min: Vec3 = (-4.0, -4.0, 0.0)
    r_max: Vec3 = (4.0, 4.0, 12.0)
    protection_radius: float = 0.35
    safety_distance: Vec3 = (0.7, 0.7, 0.7)
    max_speed: float = 5.0
    disturbance_max: float | None = None
    disturbance_filter_s: float = 0.0
    disturbance_from_thrust: bool = False
    obstacle_tightening: float = 0.0
    tightening_steps: int = 10
    detection_radius: float | None = None
    constraint_stride: int = 1
    prune_unreachable: bool = True
    tube_radius: float = 0.05
    tube_start: float = 0.01
    tube_ramp_steps: int = 10
    max_du: float | None = 1.0
    guidance_speed: float | None = 1.0
    sweep_step: float = SWEEP_STEP
    node_limit: int = NODE_LIMIT
    compute_budget: float | None = None
    deterministic: bool = True
    node_solver: str = "auto"
    gap_tol: float = 1e-6
    position_noise: float = 0.0
    velocity_noise: float = 0.0

    def __post_init__(self) -> None:
        for name in ("r_min", "r_max", "safety_distance"):
            object.__setattr__(self, name, _vec3(name, getattr(self, name)))
        self._check_numbers()
        self._check_horizons()
        self._check_thrust()
        self._check_geometry()
        self._check_optional()

    def _check_numbers(self) -> None:
        """Positive and non-negative reals, integers with their lower bounds."""
        positive = (
            "Ts",
            "eta",
            "mass",
            "g",
            "thrust_min",
            "thrust_max",
            "max_speed",
            "sweep_step",
            "gap_tol",
        )
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise MPCConfigError(
                    name, f"MPCConfig.{name} must be a finite number > 0, got {value!r}"
                )
        if not (isinstance(self.rho, int | float) and math.isfinite(self.rho) and self.rho >= 0):
            raise MPCConfigError(
                "rho", f"MPCConfig.rho must be a finite number >= 0, got {self.rho!r}"
            )
        integers = (("N", 1), ("M", 1), ("pyramid_faces", 3), ("constraint_stride", 1))
        for name, low in (*integers, ("tightening_steps", 1), ("tube_ramp_steps", 1)):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise MPCConfigError(
                    name, f"MPCConfig.{name} must be an integer >= {low}, got {value!r}"
                )

    def _check_horizons(self) -> None:
        """Control horizon within the prediction horizon, the late move, the node budget."""
        if self.M > self.N:
            raise MPCConfigError("M", f"MPCConfig.M = {self.M} must not exceed N = {self.N}")
        if self.brake_periods is not None and not 1 <= self.brake_periods <= self.N - self.M:
            raise MPCConfigError(
                "brake_periods",
                f"MPCConfig.brake_periods must be an integer in 1..N - M = {self.N - self.M} "
                f"or None, got {self.brake_periods!r}",
            )
        if not isinstance(self.node_limit, int) or self.node_limit < 1:
            raise MPCConfigError(
                "node_limit",
                f"MPCConfig.node_limit must be an integer >= 1, got {self.node_limit!r}",
            )

    def _check_thrust(self) -> None:
        """Tilt limit, a thrust range the tilted pyramid can use, and hover inside it."""
        if not 0.0 < self.tilt_max_deg < 90.0:
            raise MPCConfigError(
                "tilt_max_deg",
                f"MPCConfig.tilt_max_deg must lie in (0, 90) deg, got {self.tilt_max_deg!r}",
            )
        cap = self.thrust_max * math.cos(math.radians(self.tilt_max_deg))
        if self.thrust_min >= cap:
            raise MPCConfigError(
                "thrust_min",
                f"MPCConfig.thrust_min = {self.thrust_min} N must be below "
                f"thrust_max cos(tilt_max_deg) = {cap:.4g} N",
            )
        hover = self.mass * self.g
        if not self.thrust_min < hover < self.thrust_max:
            raise MPCConfigError(
                "mass",
                f"MPCConfig.mass: hover thrust m g = {hover:.4g} N must lie strictly between "
                f"thrust_min = {self.thrust_min} N and thrust_max = {self.thrust_max} N",
            )

    def _check_geometry(self) -> None:
        """Radii, tubes and time constants >= 0; the arena; the separation against the radius."""
        for name, unit in (
            ("protection_radius", "m"),
            ("tube_radius", "m"),
            ("tube_start", "m"),
            ("disturbance_filter_s", "s"),
            ("obstacle_tightening", "m"),
            ("position_noise", "m"),
            ("velocity_noise", "m/s"),
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise MPCConfigError(
                    name, f"MPCConfig.{name} must be a finite number >= 0 ({unit}), got {value!r}"
                )
        if np.any(np.asarray(self.r_max) <= np.asarray(self.r_min)):
            raise MPCConfigError(
                "r_max",
                f"MPCConfig.r_max {self.r_max} must exceed r_min {self.r_min} on every axis",
            )
        if self.tube_start > self.tube_radius:
            raise MPCConfigError(
                "tube_start",
                f"MPCConfig.tube_start = {self.tube_start} m must not exceed "
                f"tube_radius = {self.tube_radius} m",
            )
        if min(self.safety_distance) < 2.0 * self.protection_radius:
            raise MPCConfigError(
                "safety_distance",
                f"MPCConfig.safety_distance {self.safety_distance} must be >= 2 "
                f"protection_radius = {2.0 * self.protection_radius} m on every axis",
            )

    def _check_optional(self) -> None:
        """The settings that None switches off: a bound when given."""
        if self.disturbance_max is not None and not (
            math.isfinite(self.disturbance_max) and self.disturbance_max >= 0
        ):
            raise MPCConfigError(
                "disturbance_max",
                f"MPCConfig.disturbance_max must be a finite number >= 0 (m/s^2) or None, "
                f"got {self.disturbance_max!r}",
            )
        for name, unit in (
            ("detection_radius", "m"),
            ("max_du", "m/s^2 per period"),
            ("guidance_speed", "m/s"),
            ("compute_budget", "s"),
        ):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise MPCConfigError(
                    name, f"MPCConfig.{name} must be > 0 ({unit}) or None, got {value!r}"
                )

    @property
    def brake_step(self) -> int | None:
        """Prediction step of the late move, or None."""
        return None if self.brake_periods is None else self.N - self.brake_periods

    def tube(self, age: NDArray[np.int64]) -> NDArray[np.float64]:
        """Per-axis tube radius (m) round a committed plan within which the vehicle keeps its
        *estimated* position, ``age`` periods after the commit (array in, array out)."""
        grow = np.minimum(1.0, np.maximum(age, 0) / self.tube_ramp_steps)
        return self.tube_start + (self.tube_radius - self.tube_start) * grow

    def promise(self, age: NDArray[np.int64]) -> NDArray[np.float64]:
        """Per-axis distance (m) from a committed plan within which the vehicle's *true*
        position stays, ``age`` periods after the commit: the tube plus the estimation margin
        (array in, array out). Every obstacle and neighbour margin is sized with it."""
        return self.tube(age) + self.estimation_margin

    @functools.cached_property
    def estimator(self) -> KalmanEstimator | None:
        """The Kalman filter the configured sensor noise needs (solved once per config); None
        with exact sensors."""
        return sensor_filter(self.Ts, self.position_noise, self.velocity_noise)

    @property
    def estimation_margin(self) -> float:
        """Bound (m, per axis) on the estimated position's error with the configured sensor
        noise (:attr:`KalmanEstimator.position_bound`); 0 with exact sensors."""
        return 0.0 if self.estimator is None else self.estimator.position_bound

    @property
    def promise_radius(self) -> float:
        """The full promise (m): ``tube_radius`` plus the estimation margin."""
        return self.tube_radius + self.estimation_margin

    def tightening(self, steps: NDArray[np.int64]) -> NDArray[np.float64]:
        """Obstacle tightening (m) at prediction ``steps`` (array in, array out): 0 at step 1,
        rising linearly to ``obstacle_tightening`` at step ``tightening_steps + 1``, held on."""
        return self.obstacle_tightening * np.minimum(1.0, (steps - 1) / self.tightening_steps)

    @property
    def budget(self) -> float:
        """The compute budget of one period (s)."""
        return self.Ts if self.compute_budget is None else self.compute_budget


class AgeMemo:
    """Per-step values of a committed plan's tube or promise, by plan age, each computed once.

    ``values(age)`` is a function of the ages ``age + s`` of steps ``s`` in ``1 .. N`` alone,
    through :meth:`MPCConfig.tube` (whose growth is 0 at every age <= 0 and 1 at every age >=
    ``tube_ramp_steps``). So every age at or below ``-N`` gives the value of ``-N``, and every
    age at or beyond the ramp that of the ramp: ages are clamped to that range and the memo
    holds at most ``N + tube_ramp_steps + 1`` read-only arrays.
    """

    def __init__(self, config: MPCConfig, values: Callable[[int], NDArray[np.float64]]) -> None:
        self._low, self._high = -config.N, math.ceil(config.tube_ramp_steps)
        self._values = values
        self.memo: dict[int, NDArray[np.float64]] = {}

    def __call__(self, age: int) -> NDArray[np.float64]:
        """The values at plan age ``age`` (periods since the commit), read-only."""
        age = min(max(age, self._low), self._high)
        value = self.memo.get(age)
        if value is None:
            value = self._values(age)
            value.flags.writeable = False
            self.memo[age] = value
        return value
