"""One vehicle's MPC (Section 3.5): build the big-M MIQP each period, solve it, recede.

Each period the controller predicts ``Y = G dU + F`` from the measured state and the previous
state and input, minimizes the cost (65) ``(Y - Rd)' Q (Y - Rd) + dU' R dU`` over the 3M
increments subject to the thrust polytope, the arena box, and one big-M disjunction per
(obstacle, step) and per (neighbour, step), and applies ``u(k) = u(k-1) + du*(k)``.

Exact shortcuts (they never change the optimum):

* the unconstrained minimizer of (65) is tried first; when it satisfies every row (some face
  of every disjunction), it is the MIQP's optimum and no solver runs;
* with ``prune_unreachable`` (default) a disjunction or an arena row is left out when, for every
  input sequence the thrust limits allow, it holds anyway (the per-step reachable box lies
  beyond one face); the feasible set of ``dU``, hence the optimum, is unchanged.

When the MIQP is infeasible, or the solver stops at its node/time limit without a feasible
point, the controller commands the previous plan shifted by one step if it still respects the
thrust limits, the arena and every obstacle (its neighbours planned around exactly that plan,
which stays what it broadcasts), else a braking command within the thrust limits; the reason
is recorded in :attr:`SolveStats.fallback`, nothing is raised.
"""

from __future__ import annotations

import functools
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from mjformation.miqp import MIQP, BranchAndBound, Disjunction, Status
from mjformation.mpc.constraints import (
    ExclusionGroups,
    Rows,
    ThrustPolytope,
    align_plan,
    arena_rows,
    corner_margin,
    exclusion_groups,
    reachable_box,
    thrust_rows,
)
from mjformation.mpc.model import PredictionModel, interleave
from mjformation.obstacles import Box

log = logging.getLogger(__name__)

Array = NDArray[np.float64]
Vec3 = tuple[float, float, float]

VALID_TOL = 1e-9
"""Row violation (m, or m/s^2 for thrust rows) up to which a given ``dU`` counts as feasible."""

FALLBACK_SHIFTED = "shifted-plan"
FALLBACK_BRAKE = "brake"


class MPCConfigError(ValueError):
    """An :class:`MPCConfig` field is out of range; the message names the field and the fix."""


def _vec3(name: str, value: ArrayLike) -> Vec3:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise MPCConfigError(
            f"MPCConfig.{name} must be 3 finite numbers (x, y, z), got {np.asarray(value)!r}"
        )
    return (float(arr[0]), float(arr[1]), float(arr[2]))


@dataclass(frozen=True)
class MPCConfig:
    """Settings of one vehicle's MPC (world frame, SI units).

    Attributes:
        Ts: control period (s).
        N: prediction horizon (periods).
        M: control horizon (periods), ``1 <= M <= N``.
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
        detection_radius: only obstacles and neighbours closer than this (m) enter the MIQP;
            None (default) = all, as in the paper.
        constraint_stride: avoidance rows only at every ``constraint_stride``-th prediction
            step (1 = every step, as in the paper); the margins grow with the gap.
        prune_unreachable: leave out disjunctions and arena rows that hold for every input
            the thrust limits allow (exact, on by default).
        node_limit: branch-and-bound node budget per period (deterministic).
        time_limit: optional wall-clock limit per solve (s); None keeps runs deterministic.
        gap_tol: relative optimality gap at which the solver stops.
    """

    Ts: float = 0.02
    N: int = 70
    M: int = 5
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
    protection_radius: float = 0.4
    safety_distance: Vec3 = (0.8, 0.8, 0.8)
    max_speed: float = 5.0
    disturbance_max: float | None = None
    disturbance_filter_s: float = 0.0
    disturbance_from_thrust: bool = False
    obstacle_tightening: float = 0.0
    tightening_steps: int = 10
    detection_radius: float | None = None
    constraint_stride: int = 1
    prune_unreachable: bool = True
    node_limit: int = 2000
    time_limit: float | None = None
    gap_tol: float = 1e-6

    def __post_init__(self) -> None:
        for name in ("r_min", "r_max", "safety_distance"):
            object.__setattr__(self, name, _vec3(name, getattr(self, name)))
        positive = ("Ts", "eta", "mass", "g", "thrust_min", "thrust_max", "max_speed", "gap_tol")
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise MPCConfigError(f"MPCConfig.{name} must be a finite number > 0, got {value!r}")
        if not (isinstance(self.rho, int | float) and math.isfinite(self.rho) and self.rho >= 0):
            raise MPCConfigError(f"MPCConfig.rho must be a finite number >= 0, got {self.rho!r}")
        integers = (("N", 1), ("M", 1), ("pyramid_faces", 3), ("constraint_stride", 1))
        for name, low in (*integers, ("tightening_steps", 1)):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise MPCConfigError(f"MPCConfig.{name} must be an integer >= {low}, got {value!r}")
        if self.M > self.N:
            raise MPCConfigError(f"MPCConfig.M = {self.M} must not exceed N = {self.N}")
        if not isinstance(self.node_limit, int) or self.node_limit < 1:
            raise MPCConfigError(
                f"MPCConfig.node_limit must be an integer >= 1, got {self.node_limit!r}"
            )
        if not 0.0 < self.tilt_max_deg < 90.0:
            raise MPCConfigError(
                f"MPCConfig.tilt_max_deg must lie in (0, 90) deg, got {self.tilt_max_deg!r}"
            )
        cap = self.thrust_max * math.cos(math.radians(self.tilt_max_deg))
        if self.thrust_min >= cap:
            raise MPCConfigError(
                f"MPCConfig.thrust_min = {self.thrust_min} N must be below "
                f"thrust_max cos(tilt_max_deg) = {cap:.4g} N"
            )
        hover = self.mass * self.g
        if not self.thrust_min < hover < self.thrust_max:
            raise MPCConfigError(
                f"MPCConfig.mass: hover thrust m g = {hover:.4g} N must lie strictly between "
                f"thrust_min = {self.thrust_min} N and thrust_max = {self.thrust_max} N"
            )
        for name, unit in (
            ("protection_radius", "m"),
            ("disturbance_filter_s", "s"),
            ("obstacle_tightening", "m"),
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise MPCConfigError(
                    f"MPCConfig.{name} must be a finite number >= 0 ({unit}), got {value!r}"
                )
        if np.any(np.asarray(self.r_max) <= np.asarray(self.r_min)):
            raise MPCConfigError(
                f"MPCConfig.r_max {self.r_max} must exceed r_min {self.r_min} on every axis"
            )
        if min(self.safety_distance) < 2.0 * self.protection_radius:
            raise MPCConfigError(
                f"MPCConfig.safety_distance {self.safety_distance} must be >= 2 "
                f"protection_radius = {2.0 * self.protection_radius} m on every axis"
            )
        if self.disturbance_max is not None and not (
            math.isfinite(self.disturbance_max) and self.disturbance_max >= 0
        ):
            raise MPCConfigError(
                f"MPCConfig.disturbance_max must be a finite number >= 0 (m/s^2) or None, "
                f"got {self.disturbance_max!r}"
            )
        if self.detection_radius is not None and not self.detection_radius > 0:
            raise MPCConfigError(
                f"MPCConfig.detection_radius must be > 0 (m) or None, got {self.detection_radius!r}"
            )
        if self.time_limit is not None and not self.time_limit > 0:
            raise MPCConfigError(
                f"MPCConfig.time_limit must be > 0 (s) or None, got {self.time_limit!r}"
            )


@dataclass(frozen=True)
class NeighbourPlan:
    """What a vehicle broadcasts: its predicted CoM positions.

    Attributes:
        sender: index of the broadcasting vehicle.
        stamp: time (s) of ``positions[0]``.
        positions: (K, 3) predicted positions (m, world frame) at ``stamp + j Ts``.
    """

    sender: int
    stamp: float
    positions: Array

    def __post_init__(self) -> None:
        pos = np.asarray(self.positions, dtype=float)
        if pos.ndim != 2 or pos.shape[0] < 1 or pos.shape[1] != 3 or not np.all(np.isfinite(pos)):
            raise ValueError(
                f"NeighbourPlan.positions must be a finite (K >= 1, 3) array, got shape {pos.shape}"
            )
        object.__setattr__(self, "positions", pos)


@dataclass(frozen=True)
class SolveStats:
    """What one period's solve did.

    Attributes:
        status: "optimal", "feasible", "infeasible" or "no_solution" (the solver's status;
            "optimal" also when the unconstrained minimizer was feasible).
        solve_time_s: wall time of the whole period: building and solving (s).
        nodes: branch-and-bound nodes (0 when no solver ran).
        qp_iterations: ADMM iterations over all nodes.
        objective: cost (65) of the commanded plan (m^2).
        fallback: None, or ``"<status>/shifted-plan"`` / ``"<status>/brake"``.
        binaries: binary variables in the MIQP (6 per disjunction).
        rows: constraint rows in the MIQP.
        solver_time_s: wall time inside the MIQP solver (s), 0 when none ran.
    """

    status: str
    solve_time_s: float
    nodes: int
    qp_iterations: int
    objective: float
    fallback: str | None
    binaries: int = 0
    rows: int = 0
    solver_time_s: float = 0.0


@dataclass(frozen=True)
class MPCStep:
    """One period's output.

    Attributes:
        u: commanded input ``u(k)`` (3,) (m/s^2), the paper's ``u = f/m - g e3``.
        thrust_vector: ``f = m (u + g e3)`` (3,) (N, world frame).
        predicted: (N+1, 3) predicted positions at ``t + j Ts``, ``j = 0..N`` (m); broadcast.
        stats: solver statistics.
        du: applied increment ``u(k) - u(k-1)`` (3,) (m/s^2).
        inputs: (M, 3) planned inputs ``u(k) .. u(k+M-1)`` (m/s^2); held after ``M``.
    """

    u: Array
    thrust_vector: Array
    predicted: Array
    stats: SolveStats
    du: Array
    inputs: Array


@dataclass(frozen=True)
class MPCProblem:
    """One period's optimization problem; the MIQP itself is assembled on first access, so
    periods settled by the unconstrained minimizer never build it.

    Attributes:
        model: the prediction model.
        hessian: (3M, 3M) ``H`` with cost (65) ``= dU' H dU + 2 lin' dU + cost_constant``.
        lin: (3M,) linear term of the cost (m).
        cost_constant: ``(F - Rd)' Q (F - Rd)`` (m^2).
        xi: (9,) incremental state ``[x(k) - x(k-1); y(k)]``.
        free: (3N,) free response ``F = Phi xi`` (m).
        thrust: thrust-polytope rows on ``dU``.
        arena: arena rows on ``dU``.
        groups: exclusion boxes, one "at least one face" group each.
        obstacle_groups: mask (g,) of the groups that come from obstacles.
        unconstrained: (3M,) minimizer of (65) without constraints.
        shifted: (3M,) previous plan shifted by one step, or None after reset/braking.
        face_guess: (g,) face (0..5) expected to hold per group: the previous period's face at
            the same absolute step, else the face the shifted plan satisfies best, else -1.
    """

    model: PredictionModel
    hessian: Array
    lin: Array
    cost_constant: float
    xi: Array
    free: Array
    thrust: Rows
    arena: Rows
    groups: ExclusionGroups
    obstacle_groups: NDArray[np.bool_]
    unconstrained: Array
    shifted: Array | None
    face_guess: NDArray[np.int64]

    @functools.cached_property
    def _layout(self) -> tuple[MIQP, tuple[int, ...], Array | None]:
        return _assemble(self)

    @property
    def miqp(self) -> MIQP:
        """The MIQP over ``x = [dU (3M,); one binary per active face of each group with two
        or more active faces]``; groups with one active face are plain rows."""
        return self._layout[0]

    @property
    def face_hint(self) -> tuple[int, ...]:
        """Per disjunction of :attr:`miqp`, the position of the guessed face among its rows
        (-1 = unknown)."""
        return self._layout[1]

    @property
    def incumbent(self) -> Array | None:
        """The shifted plan as a full ``x`` when it satisfies every row, else None."""
        return self._layout[2]

    def cost(self, dU: Array) -> float:
        """Cost (65) of the increments ``dU`` (m^2)."""
        return float(dU @ self.hessian @ dU + 2.0 * self.lin @ dU + self.cost_constant)


def _assemble(prob: MPCProblem) -> tuple[MIQP, tuple[int, ...], Array | None]:
    """Rows ``[thrust; arena; single faces; disjunction faces; cardinality]`` over
    ``x = [dU; binaries]``, the face hints and the shifted plan as incumbent."""
    groups, thrust, arena = prob.groups, prob.thrust, prob.arena
    nc = prob.lin.size
    a, lo = groups.face_rows(prob.model, prob.free)
    n_active = groups.active.sum(axis=1)
    one = np.flatnonzero(n_active == 1)  # a single face left: a plain row, no binary
    one_face = np.argmax(groups.active[one], axis=1)
    multi = np.flatnonzero(n_active > 1)
    mg, mf = np.nonzero(groups.active[multi])  # binaries: (group in multi, face), sorted
    gi, nb, nd = multi[mg], mg.size, multi.size
    first_face = thrust.A.shape[0] + arena.A.shape[0] + one.size
    face_row = first_face + np.arange(nb)
    local_col = np.arange(nb)
    bin_part = sp.csc_matrix(
        (
            np.concatenate([groups.big_m[gi, mf], np.ones(nb)]),
            (np.concatenate([face_row, first_face + nb + mg]), np.tile(local_col, 2)),
        ),
        shape=(first_face + nb + nd, nb),
    )
    A_cont = np.vstack([thrust.A, arena.A, a[one, one_face], a[gi, mf], np.zeros((nd, nc))])
    A = sp.hstack([sp.csc_matrix(A_cont), bin_part], format="csc")
    lower = np.concatenate([thrust.l, arena.l, lo[one, one_face], lo[gi, mf], np.full(nd, -np.inf)])
    upper = np.concatenate(
        [thrust.u, arena.u, np.full(one.size + nb, np.inf), n_active[multi] - 1.0]
    )
    P = sp.block_diag([2.0 * prob.hessian, sp.csc_matrix((nb, nb))])
    q = np.concatenate([2.0 * prob.lin, np.zeros(nb)])
    bounds = np.searchsorted(mg, np.arange(nd + 1))  # binaries of disjunction k
    disjunctions = tuple(
        Disjunction(
            binaries=nc + local_col[bounds[k] : bounds[k + 1]],
            rows=face_row[bounds[k] : bounds[k + 1]],
        )
        for k in range(nd)
    )
    miqp = MIQP(P, q, A, lower, upper, binary=nc + local_col, disjunctions=disjunctions)
    guess = prob.face_guess
    hint = tuple(
        int(groups.active[g, : guess[g]].sum())
        if guess[g] >= 0 and groups.active[g, guess[g]]
        else -1
        for g in multi
    )
    incumbent = None
    if prob.shifted is not None:
        slack = groups.slack(prob.model, prob.free, prob.shifted)
        if _meets(thrust, arena, slack, prob.shifted):
            binaries = np.ones(nb)
            binaries[mf == np.argmax(slack, axis=1)[gi]] = 0.0
            incumbent = np.concatenate([prob.shifted, binaries])
    return miqp, hint, incumbent


@dataclass(frozen=True)
class _Outcome:
    """What the solves of one period took (summed over recovery levels)."""

    status: str
    nodes: int = 0
    qp_iterations: int = 0
    solver_time_s: float = 0.0
    binaries: int = 0
    rows: int = 0

    def plus(self, other: _Outcome) -> _Outcome:
        """Counters of both; the first status (the paper's problem) is kept."""
        return _Outcome(
            self.status,
            self.nodes + other.nodes,
            self.qp_iterations + other.qp_iterations,
            self.solver_time_s + other.solver_time_s,
            max(self.binaries, other.binaries),
            max(self.rows, other.rows),
        )


def _meets(thrust: Rows, arena: Rows, slack: Array, dU: Array) -> bool:
    """Whether ``dU`` meets the thrust and arena rows and, per group, the face with ``slack``
    (g, 6) >= 0, all to :data:`VALID_TOL`."""
    if max(thrust.violation(dU), arena.violation(dU)) > VALID_TOL:
        return False
    return bool(np.all(slack.max(axis=1, initial=-np.inf) >= -VALID_TOL))


class MPCController:
    """The MPC of vehicle ``index`` against static or moving box ``obstacles``.

    Call :meth:`reset` once with the initial state, then :meth:`step` every ``Ts``.
    """

    def __init__(self, config: MPCConfig, obstacles: Sequence[Box], index: int) -> None:
        self.config = config
        self.obstacles: tuple[Box, ...] = tuple(obstacles)
        self.index = index
        c = config
        self.model = PredictionModel.build(c.Ts, c.N, c.M)
        self.thrust = ThrustPolytope.build(
            c.mass, c.g, c.tilt_max_deg, c.thrust_min, c.thrust_max, c.pyramid_faces
        )
        self.solver = BranchAndBound(
            time_limit=c.time_limit, gap_tol=c.gap_tol, node_limit=c.node_limit
        )
        G = self.model.G
        self._hessian = c.eta * G.T @ G + c.rho * np.eye(3 * c.M)  # (65) = dU'H dU + ...
        self._hessian_factor = scipy.linalg.cho_factor(self._hessian)
        self._steps = np.arange(c.constraint_stride, c.N + 1, c.constraint_stride)
        segment = c.constraint_stride * c.Ts
        self._neighbour_halfsize = np.asarray(c.safety_distance) + corner_margin(
            c.max_speed, np.full(3, c.max_speed), segment
        )
        self._obstacle_inflation = [
            c.protection_radius + corner_margin(c.max_speed, box.velocity, segment)
            for box in self.obstacles
        ]
        ramp = np.minimum(1.0, (self._steps - 1) / c.tightening_steps)
        self._tightening = (c.obstacle_tightening * ramp)[:, None]
        self._ready = False
        self._prev_position = np.zeros(3)
        self._prev_velocity = np.zeros(3)
        self._u_prev = np.zeros(3)
        self._disturbance = np.zeros(3)
        self._plan: Array | None = None
        self._faces: dict[tuple[str, int, int], int] = {}

    def reset(self, position: ArrayLike, velocity: ArrayLike) -> None:
        """Start from ``position`` (m) and ``velocity`` (m/s), world frame, with
        ``u(k-1) = 0`` (hover thrust) and the previous state consistent with it."""
        p = _state_vec("position", position)
        v = _state_vec("velocity", velocity)
        self._prev_position = p - v * self.config.Ts
        self._prev_velocity = v
        self._u_prev = np.zeros(3)
        self._disturbance = np.zeros(3)
        self._plan = None
        self._faces = {}
        self._ready = True

    def problem(
        self,
        t: float,
        position: ArrayLike,
        velocity: ArrayLike,
        reference: ArrayLike,
        neighbours: Sequence[NeighbourPlan] = (),
        neighbour_horizon: int | None = None,
        recover: bool = False,
        realized_thrust: ArrayLike | None = None,
    ) -> MPCProblem:
        """Build this period's MIQP without changing the controller's state.

        Args:
            t: current time (s).
            position: measured CoM position (3,) (m, world).
            velocity: measured CoM velocity (3,) (m/s, world).
            reference: (N, 3) desired positions at ``t + j Ts``, ``j = 1..N`` (m).
            neighbours: latest plans received from other vehicles.
            neighbour_horizon: constrain neighbours only up to this prediction step
                (None = all N steps, the paper's problem). Used by the recovery levels.
            recover: shrink every exclusion box that no reachable point can clear just enough
                that its most reachable face can hold (recovery level, see :meth:`step`).
            realized_thrust: thrust vector (3,) (N, world) the vehicle realized over the last
                period, averaged; used with ``disturbance_from_thrust`` (None: the commanded
                one).
        """
        if not self._ready:
            raise RuntimeError("MPCController.step: call reset(position, velocity) first")
        c, model = self.config, self.model
        p = _state_vec("position", position)
        v = _state_vec("velocity", velocity)
        ref = np.asarray(reference, dtype=float)
        if ref.shape != (c.N, 3) or not np.all(np.isfinite(ref)):
            raise ValueError(
                f"MPCController.step: reference must be a finite (N, 3) = ({c.N}, 3) array "
                f"of positions at t + j Ts, j = 1..N; got shape {ref.shape}"
            )
        x = interleave(p, v)
        # The previous velocity as the model sees it: its change over one period is u(k-1)
        # plus the disturbance estimate (the paper's model takes the measured change whole).
        v_prev = v - (self._u_prev + self._disturbance_estimate(v, realized_thrust)) * c.Ts
        x_prev = interleave(self._prev_position, v_prev)
        xi = np.concatenate([x - x_prev, p])
        free = model.free_response(xi)
        reach_lo, reach_hi = reachable_box(model, self.thrust, free, self._u_prev)
        r_min = np.minimum(np.asarray(c.r_min), p)
        r_max = np.maximum(np.asarray(c.r_max), p)
        prune = c.prune_unreachable

        thrust = thrust_rows(self.thrust, model, self._u_prev)
        arena = arena_rows(model, free, r_min, r_max, reach_lo, reach_hi, prune)
        groups, is_obstacle = self._groups(
            t, p, neighbours, r_min, r_max, reach_lo, reach_hi, neighbour_horizon, recover
        )

        err = free - ref.reshape(-1)
        lin = c.eta * model.G.T @ err  # (65) = dU'H dU + 2 lin'dU + const
        cost_constant = float(c.eta * err @ err)
        unconstrained = -scipy.linalg.cho_solve(self._hessian_factor, lin)
        shifted = None
        if self._plan is not None:
            shifted = np.concatenate([self._plan[3:], np.zeros(3)])

        guess = np.array([self._faces.get(key, -1) for key in groups.keys], dtype=np.int64)
        if shifted is not None:
            best = np.argmax(groups.slack(model, free, shifted), axis=1)
            guess = np.where(guess < 0, best, guess)
        return MPCProblem(
            model=model,
            hessian=self._hessian,
            lin=lin,
            cost_constant=cost_constant,
            xi=xi,
            free=free,
            thrust=thrust,
            arena=arena,
            groups=groups,
            obstacle_groups=is_obstacle,
            unconstrained=unconstrained,
            shifted=shifted,
            face_guess=guess,
        )

    def step(
        self,
        t: float,
        position: ArrayLike,
        velocity: ArrayLike,
        reference: ArrayLike,
        neighbours: Sequence[NeighbourPlan] = (),
        realized_thrust: ArrayLike | None = None,
    ) -> MPCStep:
        """One control period at time ``t`` (s); arguments as :meth:`problem`.

        When the paper's MIQP is infeasible or the solver stops without a feasible point, the
        controller recovers in levels, each recorded in :attr:`SolveStats.fallback`:

        1. neighbours constrained over a shorter horizon (``N/2``, ``N/4``, ``N/8`` steps): far
           steps of a one-period-old neighbour plan are the least reliable and the neighbour
           replans them anyway;
        2. the shortest horizon with unclearable exclusion boxes shrunk to what the thrust
           limits can still clear (after a disturbance pushed the vehicle into a margin);
        3. the previous plan shifted by one step, if it still meets thrust, arena, obstacles;
        4. braking within the thrust limits.
        """
        start = time.perf_counter()
        prob = self.problem(
            t, position, velocity, reference, neighbours, realized_thrust=realized_thrust
        )
        p = _state_vec("position", position)
        v = _state_vec("velocity", velocity)
        nc = 3 * self.config.M
        fallback: str | None = None
        solved, outcome = self._solve(prob)
        status = outcome.status
        if solved is None:
            for horizon, recover in self._recovery_levels():
                retry = self.problem(
                    t, p, v, reference, neighbours, horizon, recover, realized_thrust
                )
                solved, extra = self._solve(retry)
                outcome = outcome.plus(extra)
                if solved is not None:
                    prob = retry
                    level = "recovered" if recover else "neighbour-horizon"
                    fallback = f"{status}/{level}-{horizon}"
                    break
        if solved is not None:
            dU = solved
        elif prob.shifted is not None and self._feasible(prob, prob.shifted, obstacles_only=True):
            dU, fallback = prob.shifted, f"{status}/{FALLBACK_SHIFTED}"
        else:
            # Brake as hard as the polytope allows without reversing within one period, against
            # the estimated disturbance too; the broadcast plan then hovers (u = 0).
            disturbance = self._disturbance_estimate(v, realized_thrust)
            brake = self.thrust.toward(np.zeros(3), -v / self.config.Ts - disturbance)
            dU = np.zeros(nc)
            dU[:3] = brake - self._u_prev
            if nc > 3:
                dU[3:6] = -brake
            fallback = f"{status}/{FALLBACK_BRAKE}"
        if fallback is not None:
            log.info("vehicle %d at t = %.3f s: fallback %s", self.index, t, fallback)
        # Solver tolerance may leave u a hair outside the polytope: pull it onto the boundary.
        u = self.thrust.toward(np.zeros(3), self._u_prev + dU[:3])
        dU = np.concatenate([u - self._u_prev, dU[3:]])
        predicted = np.vstack([p, self.model.positions(prob.xi, dU)])
        faces = np.argmax(prob.groups.slack(self.model, prob.free, dU), axis=1)
        self._faces = {key: int(f) for key, f in zip(prob.groups.keys, faces, strict=True)}
        self._plan = None if fallback is not None and fallback.endswith(FALLBACK_BRAKE) else dU
        du = u - self._u_prev
        inputs = self.model.inputs(self._u_prev, dU)
        self._disturbance = self._disturbance_estimate(v, realized_thrust)
        self._u_prev = u
        self._prev_position, self._prev_velocity = p.copy(), v.copy()
        stats = SolveStats(
            status=status,
            solve_time_s=time.perf_counter() - start,
            nodes=outcome.nodes,
            qp_iterations=outcome.qp_iterations,
            objective=prob.cost(dU),
            fallback=fallback,
            binaries=outcome.binaries,
            rows=outcome.rows,
            solver_time_s=outcome.solver_time_s,
        )
        f = self.config.mass * (u + np.array([0.0, 0.0, self.config.g]))
        return MPCStep(u=u, thrust_vector=f, predicted=predicted, stats=stats, du=du, inputs=inputs)

    def _disturbance_estimate(self, velocity: Array, realized: ArrayLike | None) -> Array:
        """Disturbance acceleration (3,) (m/s^2, world) the incremental model is given this
        period: the inferred ``(v(k) - v(k-1)) / Ts - u(k-1)`` (with ``disturbance_from_thrust``
        and a ``realized`` thrust f (N), ``u(k-1)`` replaced by ``f / m - g e3``), low-passed
        with time constant ``disturbance_filter_s`` and bounded by ``disturbance_max``."""
        c = self.config
        applied = self._u_prev
        if c.disturbance_from_thrust and realized is not None:
            f = _state_vec("realized_thrust", realized)
            applied = f / c.mass - np.array([0.0, 0.0, c.g])
        inferred = (velocity - self._prev_velocity) / c.Ts - applied
        gain = c.Ts / (c.disturbance_filter_s + c.Ts)
        estimate = self._disturbance + gain * (inferred - self._disturbance)
        if c.disturbance_max is not None:
            estimate = np.clip(estimate, -c.disturbance_max, c.disturbance_max)
        return estimate

    def _solve(self, prob: MPCProblem) -> tuple[Array | None, _Outcome]:
        """The optimal ``dU`` of ``prob`` (None when there is none) and what it took."""
        nc = 3 * self.config.M
        if self._feasible(prob, prob.unconstrained, obstacles_only=False):
            return prob.unconstrained, _Outcome(Status.OPTIMAL.value)
        if not prob.groups.satisfiable.all():
            # No reachable point clears one of the boxes.
            return None, _Outcome(Status.INFEASIBLE.value)
        res = self.solver.solve(prob.miqp, incumbent=prob.incumbent, face_hint=prob.face_hint)
        outcome = _Outcome(
            res.status.value,
            res.nodes,
            res.qp_iterations,
            res.solve_time,
            int(prob.miqp.binary.size),
            prob.miqp.m,
        )
        if res.x is not None and res.status in (Status.OPTIMAL, Status.FEASIBLE):
            return res.x[:nc], outcome
        return None, outcome

    def _recovery_levels(self) -> list[tuple[int, bool]]:
        """(neighbour horizon, recover) of each recovery level, shortest horizon >= M."""
        c = self.config
        horizons = sorted({max(c.N // d, c.M) for d in (2, 4, 8)}, reverse=True)
        return [(h, False) for h in horizons] + [(horizons[-1], True)]

    def _feasible(self, prob: MPCProblem, dU: Array, obstacles_only: bool) -> bool:
        """Whether ``dU`` meets the thrust and arena rows and some face of every (obstacle)
        group, to :data:`VALID_TOL`."""
        slack = prob.groups.slack(self.model, prob.free, dU)
        if obstacles_only:
            slack = slack[prob.obstacle_groups]
        return _meets(prob.thrust, prob.arena, slack, dU)

    def _groups(
        self,
        t: float,
        p: Array,
        neighbours: Sequence[NeighbourPlan],
        r_min: Array,
        r_max: Array,
        reach_lo: Array,
        reach_hi: Array,
        neighbour_horizon: int | None,
        recover: bool,
    ) -> tuple[ExclusionGroups, NDArray[np.bool_]]:
        """Exclusion boxes per obstacle and neighbour at the constrained steps (neighbours
        only up to ``neighbour_horizon``), shrunk when ``recover`` (see :meth:`problem`)."""
        c = self.config
        k0 = round(t / c.Ts)
        steps = self._steps
        times = t + steps * c.Ts
        radius = math.inf if c.detection_radius is None else c.detection_radius
        keys: list[tuple[str, int, int]] = []
        lowers: list[Array] = []
        uppers: list[Array] = []
        n_sets = 0
        for o, box in enumerate(self.obstacles):
            grow = self._obstacle_inflation[o]
            lo0, hi0 = box.at(t)
            if _box_distance(p, lo0 - grow, hi0 + grow) > radius:
                continue
            shift = np.outer(times, box.velocity)
            lowers.append(box.lower + shift - grow - self._tightening)
            uppers.append(box.upper + shift + grow + self._tightening)
            keys += [("obstacle", o, k0 + int(j)) for j in steps]
            n_sets += 1
        near = steps if neighbour_horizon is None else steps[steps <= neighbour_horizon]
        all_steps = [np.tile(steps, n_sets)]
        for plan in neighbours:
            if plan.sender == self.index:
                continue
            rhat = align_plan(plan.positions, plan.stamp, t, c.Ts, c.N)
            if np.linalg.norm(rhat[0] - p) > radius:
                continue
            centre = rhat[near - 1]
            lowers.append(centre - self._neighbour_halfsize)
            uppers.append(centre + self._neighbour_halfsize)
            keys += [("neighbour", plan.sender, k0 + int(j)) for j in near]
            all_steps.append(near)
        groups = exclusion_groups(
            keys,
            np.concatenate(all_steps),
            np.vstack(lowers) if lowers else np.zeros((0, 3)),
            np.vstack(uppers) if uppers else np.zeros((0, 3)),
            r_min,
            r_max,
            reach_lo,
            reach_hi,
            c.prune_unreachable,
            recover,
        )
        is_obstacle = np.array([key[0] == "obstacle" for key in groups.keys], dtype=bool)
        return groups, is_obstacle


def _state_vec(name: str, value: ArrayLike) -> Array:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"MPCController: {name} must be 3 finite numbers, got {value!r}")
    return arr


def _box_distance(p: Array, lower: Array, upper: Array) -> float:
    """Euclidean distance (m) from point ``p`` to the box ``[lower, upper]`` (0 inside)."""
    return float(np.linalg.norm(np.maximum(0.0, np.maximum(lower - p, p - upper))))
