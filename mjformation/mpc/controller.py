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

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from mjformation.miqp import BranchAndBound, Status
from mjformation.mpc.config import MPCConfig
from mjformation.mpc.constraints import (
    ExclusionGroups,
    ThrustPolytope,
    align_plan,
    arena_rows,
    corner_margin,
    exclusion_groups,
    reachable_box,
    thrust_rows,
)
from mjformation.mpc.messages import NeighbourPlan
from mjformation.mpc.model import PredictionModel, interleave
from mjformation.mpc.problem import MPCProblem, meets
from mjformation.obstacles import Box

log = logging.getLogger(__name__)

Array = NDArray[np.float64]
FALLBACK_SHIFTED = "shifted-plan"
FALLBACK_BRAKE = "brake"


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
        return meets(prob.thrust, prob.arena, slack, dU)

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
