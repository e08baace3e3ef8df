"""One vehicle's MPC (Section 3.5) flying committed plans.

Each period the controller predicts ``Y = G dU + F`` from the measured state and the previous
state and input, minimizes the cost (65) ``(Y - Rd)' Q (Y - Rd) + dU' R dU`` over the 3M
increments and applies ``u(k) = u(k-1) + du*(k)``. What constrains ``dU`` depends on the period
(see :mod:`mjformation.mpc.commitment` and docs/safety.md):

* in the vehicle's commit slot, with an up-to-date view of every neighbour: the paper's MIQP
  (thrust polytope, arena, one big-M disjunction per (obstacle, step) and per (neighbour, step)
  round the neighbours' *committed* plans) plus a speed bound and a terminal rest state; its
  solution becomes the new committed plan;
* otherwise, or when that MIQP has no solution within the budget: the tube QP, which tracks the
  committed plan itself (same weights) within the promised tube (and avoids moving obstacles).
  The committed plan, shifted, is a point of it, so there is no infeasible period while the
  vehicle stays in its tube; when a disturbance has pushed it out, a funnel closing back onto
  the tube replaces it (a recovery period, recorded), and braking is the last resort.

Exact shortcuts (they never change the optimum): the unconstrained minimizer is tried first;
rows and disjunctions that no input within the thrust limits can violate are left out
(``prune_unreachable``).
"""

from __future__ import annotations

import enum
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from mjformation.miqp import BranchAndBound, Status
from mjformation.mpc import guidance
from mjformation.mpc.commitment import CommitSchedule, CommittedPlan
from mjformation.mpc.config import MPCConfig
from mjformation.mpc.constraints import (
    ExclusionGroups,
    Rows,
    ThrustPolytope,
    arena_rows,
    corner_margin,
    exclusion_groups,
    reachable_box,
    slew_rows,
    speed_rows,
    terminal_rest_rows,
    thrust_rows,
    tube_rows,
    velocity_reach,
)
from mjformation.mpc.messages import NeighbourPlan
from mjformation.mpc.model import PredictionModel, interleave
from mjformation.mpc.problem import MPCProblem, meets
from mjformation.obstacles import SWEEP_STEP, Box

log = logging.getLogger(__name__)

Array = NDArray[np.float64]


RETURN_SPEED = 0.5
"""Speed (m/s) at which a recovery period's funnel closes back onto the tube: its radius at
step ``j`` is ``max(promise, deviation + tube_start - RETURN_SPEED j Ts)``."""


class PlanSource(enum.Enum):
    """Where the command of a period came from."""

    COMMITTED = "committed"
    """A new plan, committed this period."""
    TUBE = "tube"
    """The tube QP round the committed plan."""
    TUBE_WIDENED = "tube-widened"
    """The tube QP with a widened tube: the vehicle had left its tube (a recovery period)."""
    BRAKE = "brake"
    """No plan: braking within the thrust limits (a recovery period)."""


class CommitOutcome(enum.Enum):
    """What happened to the vehicle's chance to commit a new plan this period."""

    NOT_SLOT = "not-slot"
    COMMITTED = "committed"
    STALE = "stale"
    """A neighbour's latest message predates its last slot (a loss): no commit."""
    INFEASIBLE = "infeasible"
    NO_SOLUTION = "no-solution"
    """The solver stopped at its budget without a feasible point."""


@dataclass(frozen=True)
class SolveStats:
    """What one period's planning did.

    Attributes:
        status: status of the solve whose plan is flown (OPTIMAL also when the unconstrained
            minimizer was feasible; INFEASIBLE when braking).
        source: where the command came from.
        commit: the outcome of this period's commit slot.
        compute_time_s: wall time of the whole period's planning (s).
        solver_time_s: wall time inside the branch-and-bound (s), 0 when none ran.
        nodes: branch-and-bound nodes over the period's solves.
        qp_iterations: node QP iterations over the period's solves.
        objective: cost (65) of the flown plan (m^2).
        tube_deviation_m: largest per-axis distance of the measured position from the committed
            plan at this period (m).
    """

    status: Status
    source: PlanSource
    commit: CommitOutcome
    compute_time_s: float
    solver_time_s: float
    nodes: int
    qp_iterations: int
    objective: float
    tube_deviation_m: float

    @property
    def recovery(self) -> bool:
        """Whether the vehicle flew a recovery command (widened tube or braking)."""
        return self.source in (PlanSource.TUBE_WIDENED, PlanSource.BRAKE)


@dataclass(frozen=True)
class MPCStep:
    """One period's output.

    Attributes:
        u: commanded input ``u(k)`` (3,) (m/s^2), the paper's ``u = f/m - g e3``.
        thrust_vector: ``f = m (u + g e3)`` (3,) (N, world frame).
        predicted: (N+1, 3) the flown plan's positions at ``t + j Ts``, ``j = 0..N`` (m).
        committed: the committed plan after this period (what the vehicle broadcasts).
        stats: planning statistics.
        du: applied increment ``u(k) - u(k-1)`` (3,) (m/s^2).
    """

    u: Array
    thrust_vector: Array
    predicted: Array
    committed: CommittedPlan
    stats: SolveStats
    du: Array


@dataclass(frozen=True)
class _State:
    """This period's measurement and model state (world frame, m, m/s, m/s^2)."""

    k: int
    p: Array
    v: Array
    xi: Array
    free: Array
    reach_lo: Array
    reach_hi: Array
    r_min: Array
    r_max: Array
    disturbance: Array
    segment_speed: Array
    """(S, 3) bound on this vehicle's per-axis speed over the segment ending at each
    constrained step (m/s): the plan's reachable speed, capped at ``max_speed``."""


@dataclass(frozen=True)
class _Outcome:
    """What the solves of one period took (counters summed)."""

    status: Status
    nodes: int = 0
    qp_iterations: int = 0
    solver_time_s: float = 0.0

    def plus(self, other: _Outcome) -> _Outcome:
        """Counters of both, the status of ``other`` (the later solve)."""
        return _Outcome(
            other.status,
            self.nodes + other.nodes,
            self.qp_iterations + other.qp_iterations,
            self.solver_time_s + other.solver_time_s,
        )


class MPCController:
    """The MPC of vehicle ``index`` against static or moving box ``obstacles``.

    Args:
        config: the MPC settings.
        obstacles: the boxes to avoid.
        index: this vehicle's index (its commit slot in ``schedule``).
        schedule: the formation's commit schedule; None = a lone vehicle (every period).

    Call :meth:`reset` once with the initial state, announce :meth:`preflight_plan` to the
    neighbours (:meth:`broadcast` before the first period), then call :meth:`step` every
    ``Ts`` and send :meth:`broadcast` after it.
    """

    def __init__(
        self,
        config: MPCConfig,
        obstacles: Sequence[Box],
        index: int,
        schedule: CommitSchedule | None = None,
    ) -> None:
        self.config = c = config
        self.obstacles: tuple[Box, ...] = tuple(obstacles)
        self.index = index
        self.schedule = CommitSchedule(1) if schedule is None else schedule
        self._slot = 0 if schedule is None else index
        self.model = PredictionModel.build(c.Ts, c.N, c.M, c.brake_step)
        self.thrust = ThrustPolytope.build(
            c.mass, c.g, c.tilt_max_deg, c.thrust_min, c.thrust_max, c.pyramid_faces
        )
        self.solver = BranchAndBound(
            gap_tol=c.gap_tol, node_limit=c.node_limit, node_solver=c.node_solver
        )
        G = self.model.G
        self._hessian = c.eta * G.T @ G + c.rho * np.eye(
            self.model.n_inputs
        )  # (65) = dU'H dU + ...
        self._hessian_factor = scipy.linalg.cho_factor(self._hessian)
        # Avoidance rows every stride-th step, and always at the terminal (rest) step.
        self._steps = np.union1d(np.arange(c.constraint_stride, c.N + 1, c.constraint_stride), c.N)
        self._previous_steps = np.concatenate([[0], self._steps[:-1]])
        self._segments = ((self._steps - self._previous_steps) * c.Ts)[:, None]  # (S, 1) s
        self._own_promise = c.promise(self._steps)[:, None]  # a commit's own, at its steps
        ramp = np.minimum(1.0, (self._steps - 1) / c.tightening_steps)
        self._tightening = (c.obstacle_tightening * ramp)[:, None]
        self._ready = False
        self._prev_position = np.zeros(3)
        self._prev_velocity = np.zeros(3)
        self._u_prev = np.zeros(3)
        self._disturbance = np.zeros(3)
        self._plan: Array | None = None
        self._faces: dict[tuple[str, int, int], int] = {}
        self._committed = CommittedPlan.rest(0, np.zeros(3))

    # ------------------------------------------------------------------ lifecycle

    def reset(self, position: ArrayLike, velocity: ArrayLike, period: int = 0) -> None:
        """Start at control period ``period`` from ``position`` (m) and ``velocity`` (m/s),
        world frame, with ``u(k-1) = 0`` (hover thrust), the previous state consistent with it,
        and the pre-flight committed plan: rest at ``position``."""
        p = _state_vec("position", position)
        v = _state_vec("velocity", velocity)
        self._prev_position = p - v * self.config.Ts
        self._prev_velocity = v
        self._u_prev = np.zeros(3)
        self._disturbance = np.zeros(3)
        self._plan = None
        self._faces = {}
        self._committed = CommittedPlan.rest(period, p)
        self._ready = True

    @property
    def committed(self) -> CommittedPlan:
        """The plan this vehicle has promised to fly within its tube."""
        return self._committed

    def broadcast(self, t: float) -> NeighbourPlan:
        """The message sent at time ``t`` (s): the committed plan."""
        c = self._committed
        return NeighbourPlan(
            sender=self.index, stamp=t, positions=c.positions, origin=c.period * self.config.Ts
        )

    # ------------------------------------------------------------------ one period

    def problem(
        self,
        t: float,
        position: ArrayLike,
        velocity: ArrayLike,
        reference: ArrayLike,
        neighbours: Sequence[NeighbourPlan] = (),
        realized_thrust: ArrayLike | None = None,
        commit: bool = True,
    ) -> MPCProblem:
        """This period's problem without changing the controller's state.

        Args:
            t: current time (s).
            position: measured CoM position (3,) (m, world).
            velocity: measured CoM velocity (3,) (m/s, world).
            reference: (N, 3) desired positions at ``t + j Ts``, ``j = 1..N`` (m).
            neighbours: latest committed plans received from other vehicles.
            realized_thrust: thrust vector (3,) (N, world) the vehicle realized over the last
                period, averaged; used with ``disturbance_from_thrust`` (None: the commanded
                one).
            commit: True: the commit MIQP (against ``neighbours``); False: the tube QP.
        """
        state = self._estimate(t, position, velocity, realized_thrust)
        ref = self._reference(reference)
        if commit:
            return self._commit_problem(state, ref, neighbours)
        return self._tube_problem(state, self._tube_radius(state.k))

    def step(
        self,
        t: float,
        position: ArrayLike,
        velocity: ArrayLike,
        reference: ArrayLike,
        neighbours: Sequence[NeighbourPlan] = (),
        realized_thrust: ArrayLike | None = None,
    ) -> MPCStep:
        """One control period at time ``t`` (s); arguments as :meth:`problem`."""
        start = time.perf_counter()
        state = self._estimate(t, position, velocity, realized_thrust)
        ref = self._reference(reference)
        commit = self._commit_chance(state.k, neighbours)
        dU: Array | None = None
        outcome = _Outcome(Status.INFEASIBLE)
        source = PlanSource.COMMITTED
        prob = None
        if commit is None:
            prob = self._commit_problem(state, self._guided(state, ref, neighbours), neighbours)
            dU, outcome = self._solve(prob, start)
            commit = CommitOutcome.COMMITTED if dU is not None else _failed(outcome.status)
        deviation = self._deviation(state)
        if dU is None:
            dU, prob, source, outcome = self._fly_tube(state, deviation, outcome, start)
        assert prob is not None
        return self._finish(state, prob, dU, source, commit, outcome, deviation, start)

    def _fly_tube(
        self, state: _State, deviation: float, outcome: _Outcome, start: float
    ) -> tuple[Array, MPCProblem, PlanSource, _Outcome]:
        """The tube QP's plan, else a funnel's back onto the tube, else braking."""
        c = self.config
        tube = self._tube_radius(state.k)
        steps = np.arange(1, c.N + 1)
        funnel = np.maximum(tube, deviation + c.tube_start - RETURN_SPEED * c.Ts * steps)
        prob = self._tube_problem(state, tube)
        for source, radius in ((PlanSource.TUBE, tube), (PlanSource.TUBE_WIDENED, funnel)):
            if radius is funnel:
                prob = self._tube_problem(state, funnel)
            dU, extra = self._solve(prob, start)
            outcome = outcome.plus(extra)
            if dU is not None:
                return dU, prob, source, outcome
        return self._brake(state), prob, PlanSource.BRAKE, outcome.plus(_Outcome(Status.INFEASIBLE))

    def _tube_radius(self, k: int) -> Array:
        """(N,) the promised tube radius round the committed plan at periods ``k+1 .. k+N``."""
        age = k - self._committed.period + np.arange(1, self.config.N + 1)
        return self.config.promise(age)

    def _finish(
        self,
        state: _State,
        prob: MPCProblem,
        dU: Array,
        source: PlanSource,
        commit: CommitOutcome,
        outcome: _Outcome,
        deviation: float,
        start: float,
    ) -> MPCStep:
        """Apply ``dU``: new committed plan (on a commit), controller state, the step."""
        c = self.config
        # Solver tolerance may leave u a hair outside the polytope: pull it onto the boundary.
        u = self.thrust.toward(np.zeros(3), self._u_prev + dU[:3])
        dU = np.concatenate([u - self._u_prev, dU[3:]])
        predicted = np.vstack([state.p, self.model.positions(state.xi, dU)])
        if source is PlanSource.COMMITTED:
            self._committed = CommittedPlan(state.k, predicted)
        faces = np.argmax(prob.groups.slack(self.model, prob.free, dU), axis=1)
        self._faces = {key: int(f) for key, f in zip(prob.groups.keys, faces, strict=True)}
        self._plan = None if source is PlanSource.BRAKE else dU
        du = u - self._u_prev
        self._disturbance = state.disturbance
        self._u_prev = u
        self._prev_position, self._prev_velocity = state.p.copy(), state.v.copy()
        stats = SolveStats(
            status=outcome.status,
            source=source,
            commit=commit,
            compute_time_s=time.perf_counter() - start,
            solver_time_s=outcome.solver_time_s,
            nodes=outcome.nodes,
            qp_iterations=outcome.qp_iterations,
            objective=prob.cost(dU),
            tube_deviation_m=deviation,
        )
        if stats.recovery:
            log.info("vehicle %d, period %d: recovery (%s)", self.index, state.k, source.value)
        f = c.mass * (u + np.array([0.0, 0.0, c.g]))
        return MPCStep(u, f, predicted, self._committed, stats, du)

    # ------------------------------------------------------------------ pieces

    def _commit_chance(self, k: int, neighbours: Sequence[NeighbourPlan]) -> CommitOutcome | None:
        """None when this period may commit, else why not."""
        schedule = self.schedule
        if not schedule.is_slot(self._slot, k):
            return CommitOutcome.NOT_SLOT
        for plan in neighbours:
            if plan.sender == self.index:
                continue
            sent = round(plan.stamp / self.config.Ts)
            if sent < schedule.last_slot(plan.sender, k):
                return CommitOutcome.STALE
        return None

    def _estimate(
        self, t: float, position: ArrayLike, velocity: ArrayLike, realized: ArrayLike | None
    ) -> _State:
        """The period's state: measurement, incremental state, free response, reachable box
        and the arena (a vehicle outside it may not move further out)."""
        if not self._ready:
            raise RuntimeError("MPCController.step: call reset(position, velocity) first")
        c = self.config
        p = _state_vec("position", position)
        v = _state_vec("velocity", velocity)
        disturbance = self._disturbance_estimate(v, realized)
        # The previous velocity as the model sees it: its change over one period is u(k-1)
        # plus the disturbance estimate (the paper's model takes the measured change whole).
        v_prev = v - (self._u_prev + disturbance) * c.Ts
        xi = np.concatenate([interleave(p, v) - interleave(self._prev_position, v_prev), p])
        free = self.model.free_response(xi)
        reach_lo, reach_hi = reachable_box(self.model, self.thrust, free, self._u_prev)
        r_min = np.minimum(np.asarray(c.r_min), p)
        r_max = np.maximum(np.asarray(c.r_max), p)
        k = round(t / c.Ts)
        v_lo, v_hi = velocity_reach(self.model, self.thrust, xi, v, self._u_prev)
        speed = np.minimum(np.vstack([np.abs(v), np.maximum(-v_lo, v_hi)]), c.max_speed)
        # A segment's speed is the larger of its end samples' (the acceleration is constant
        # over each period, so the speed is monotone in between).
        segment = np.maximum(
            np.maximum.reduceat(speed, self._previous_steps, axis=0), speed[self._steps]
        )
        return _State(k, p, v, xi, free, reach_lo, reach_hi, r_min, r_max, disturbance, segment)

    def _reference(self, reference: ArrayLike) -> Array:
        c = self.config
        ref = np.asarray(reference, dtype=float)
        if ref.shape != (c.N, 3) or not np.all(np.isfinite(ref)):
            raise ValueError(
                f"MPCController.step: reference must be a finite (N, 3) = ({c.N}, 3) array "
                f"of positions at t + j Ts, j = 1..N; got shape {ref.shape}"
            )
        return ref

    def _deviation(self, state: _State) -> float:
        """Largest per-axis distance (m) of the measured position from the committed one."""
        promised = self._committed.at(state.k - 1, 1)[0]
        return float(np.max(np.abs(state.p - promised)))

    def _guided(self, state: _State, ref: Array, neighbours: Sequence[NeighbourPlan]) -> Array:
        """The reference re-drawn along the shortest path round the boxes when they block
        the way to its horizon-end point (see :mod:`mjformation.mpc.guidance`)."""
        c = self.config
        if c.guidance_speed is None:
            return ref
        t = state.k * c.Ts
        lowers, uppers = [], []
        for box in self.obstacles:
            lo, hi = box.at(t)
            grow = float(np.max(self._obstacle_grow(state, box)))
            lowers.append(lo - grow)
            uppers.append(hi + grow)
        half = np.max(self._neighbour_half(state), axis=0) + c.tube_radius  # the end step's box
        for plan in neighbours:
            if plan.sender != self.index:
                end = CommittedPlan(round(plan.start / c.Ts), plan.positions).at(state.k, c.N)[-1]
                lowers.append(end - half)
                uppers.append(end + half)
        if not lowers:
            return ref
        path = guidance.shortest_path(state.p, ref[-1], np.array(lowers), np.array(uppers))
        if path is None or len(path) == 2:
            return ref
        return guidance.along(path, c.guidance_speed * c.Ts * np.arange(1.0, c.N + 1.0))

    def _common_rows(self, state: _State) -> list[Rows]:
        c, model = self.config, self.model
        slew = [] if c.max_du is None else [slew_rows(model, c.max_du)]
        return [
            *slew,
            thrust_rows(self.thrust, model, self._u_prev),
            arena_rows(
                model,
                state.free,
                state.r_min,
                state.r_max,
                state.reach_lo,
                state.reach_hi,
                c.prune_unreachable,
            ),
            speed_rows(model, self.thrust, state.xi, state.v, self._u_prev, c.max_speed),
        ]

    def _commit_problem(
        self, state: _State, ref: Array, neighbours: Sequence[NeighbourPlan]
    ) -> MPCProblem:
        """The commit MIQP: paper's rows against obstacles and neighbours' committed plans,
        speed bound and terminal rest."""
        rows = Rows.stack(
            *self._common_rows(state), terminal_rest_rows(self.model, state.xi, state.v)
        )
        groups = self._groups(state, neighbours)
        return self._assembled(state, ref, rows, groups)

    def _tube_problem(self, state: _State, radius: Array) -> MPCProblem:
        """The tube QP: track the committed plan (cost (65) with it as the reference) within
        ``radius`` (N,) of it. No obstacle or neighbour rows: the committed plan keeps the box
        inflated by the protection radius plus the promise clear of every box, static or
        moving (its rest point outside a moving box's whole path), and of every neighbour."""
        promised = self._committed.at(state.k, self.config.N)
        rows = Rows.stack(
            *self._common_rows(state), tube_rows(self.model, state.free, promised, radius)
        )
        return self._assembled(state, promised, rows, self._no_groups(state))

    def _assembled(
        self, state: _State, ref: Array, rows: Rows, groups: ExclusionGroups
    ) -> MPCProblem:
        c, model = self.config, self.model
        err = state.free - ref.reshape(-1)
        lin = c.eta * model.G.T @ err  # (65) = dU'H dU + 2 lin'dU + const
        shifted = None
        if self._plan is not None:  # the M moves shifted; the late move kept
            m = 3 * c.M
            shifted = np.concatenate([self._plan[3:m], np.zeros(3), self._plan[m:]])
        guess = np.array([self._faces.get(key, -1) for key in groups.keys], dtype=np.int64)
        if shifted is not None:
            best = np.argmax(groups.slack(model, state.free, shifted), axis=1)
            guess = np.where(guess < 0, best, guess)
        return MPCProblem(
            model=model,
            hessian=self._hessian,
            lin=lin,
            cost_constant=float(c.eta * err @ err),
            xi=state.xi,
            free=state.free,
            rows=rows,
            groups=groups,
            unconstrained=-scipy.linalg.cho_solve(self._hessian_factor, lin),
            shifted=shifted,
            face_guess=guess,
        )

    def _solve(self, prob: MPCProblem, start: float) -> tuple[Array | None, _Outcome]:
        """The best ``dU`` of ``prob`` within the budget (None when there is none)."""
        c = self.config
        if meets(
            prob.rows,
            prob.groups.slack(self.model, prob.free, prob.unconstrained),
            prob.unconstrained,
        ):
            return prob.unconstrained, _Outcome(Status.OPTIMAL)
        if not prob.groups.satisfiable.all():
            return None, _Outcome(Status.INFEASIBLE)  # no reachable point clears a box
        self.solver.time_limit = None
        if not c.deterministic:
            self.solver.time_limit = max(1e-4, c.budget - (time.perf_counter() - start))
        qp, hint, incumbent = prob.disjunctive
        res = self.solver.solve(qp, incumbent=incumbent, face_hint=hint)
        outcome = _Outcome(res.status, res.nodes, res.qp_iterations, res.solve_time)
        if res.x is not None and res.status in (Status.OPTIMAL, Status.FEASIBLE):
            return res.x[: self.model.n_inputs], outcome
        return None, outcome

    def _brake(self, state: _State) -> Array:
        """Brake as hard as the polytope allows without reversing within one period, against
        the estimated disturbance too; the plan then holds ``u``."""
        c = self.config
        brake = self.thrust.toward(np.zeros(3), -state.v / c.Ts - state.disturbance)
        step = brake - self._u_prev
        if c.max_du is not None:
            step = np.clip(step, -c.max_du, c.max_du)
        dU = np.zeros(self.model.n_inputs)
        dU[:3] = step
        return dU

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

    def _groups(self, state: _State, neighbours: Sequence[NeighbourPlan]) -> ExclusionGroups:
        """Exclusion boxes per obstacle and per neighbour's committed plan at the constrained
        steps; for a moving box also round its path after the horizon, at the rest point."""
        c = self.config
        steps = self._steps
        t = state.k * c.Ts
        times = t + steps * c.Ts
        radius = math.inf if c.detection_radius is None else c.detection_radius
        keys: list[tuple[str, int, int]] = []
        lowers: list[Array] = []
        uppers: list[Array] = []
        all_steps: list[NDArray[np.int64]] = []
        for o, box in enumerate(self.obstacles):
            grow = self._obstacle_grow(state, box)
            lo0, hi0 = box.at(t)
            if _box_distance(state.p, lo0 - grow.max(), hi0 + grow.max()) > radius:
                continue
            shift = np.outer(times, box.velocity)
            lowers.append(box.lower + shift - grow - self._tightening)
            uppers.append(box.upper + shift + grow + self._tightening)
            keys += [("obstacle", o, state.k + int(j)) for j in steps]
            all_steps.append(steps)
            if np.any(box.velocity):
                # The plan rests at its last point from step N on, forever: keep that point
                # outside everything the box will sweep through inside the arena.
                rest = grow[-1] + self._tightening[-1]
                ids, lo, hi = box.sweep(
                    t + c.N * c.Ts, state.r_min - rest, state.r_max + rest, SWEEP_STEP
                )
                lowers.append(lo - rest)
                uppers.append(hi + rest)
                keys += [("obstacle-sweep", o, int(s)) for s in ids]
                all_steps.append(np.full(ids.size, c.N))
        for plan in neighbours:
            if plan.sender == self.index:
                continue
            origin = round(plan.start / c.Ts)
            promised = CommittedPlan(origin, plan.positions).at(state.k, c.N)
            if np.linalg.norm(promised[0] - state.p) > radius:
                continue
            centre = promised[steps - 1]
            grow = self._neighbour_half(state) + c.promise(state.k + steps - origin)[:, None]
            lowers.append(centre - grow)
            uppers.append(centre + grow)
            keys += [("neighbour", plan.sender, state.k + int(j)) for j in steps]
            all_steps.append(steps)
        return exclusion_groups(
            keys,
            np.concatenate(all_steps) if all_steps else np.zeros(0, dtype=np.int64),
            np.vstack(lowers) if lowers else np.zeros((0, 3)),
            np.vstack(uppers) if uppers else np.zeros((0, 3)),
            state.r_min,
            state.r_max,
            state.reach_lo,
            state.reach_hi,
            c.prune_unreachable,
        )

    def _obstacle_grow(self, state: _State, box: Box) -> Array:
        """(S, 3) inflation (m) of ``box`` at the constrained steps: protection radius, own
        promise and corner-cutting margin."""
        corner = corner_margin(state.segment_speed, box.velocity, self._segments)
        return self.config.protection_radius + self._own_promise + corner

    def _neighbour_half(self, state: _State) -> Array:
        """(S, 3) half-size (m) of the box round a neighbour's committed position at the
        constrained steps, before the neighbour's promise: ``D``, own promise and the
        corner-cutting margin against a neighbour at ``max_speed``."""
        c = self.config
        corner = corner_margin(state.segment_speed, np.full(3, c.max_speed), self._segments)
        return np.asarray(c.safety_distance) + self._own_promise + corner

    def _no_groups(self, state: _State) -> ExclusionGroups:
        """No exclusion groups (the tube QP)."""
        none = np.zeros((0, 3))
        return exclusion_groups(
            [],
            np.zeros(0, dtype=np.int64),
            none,
            none,
            state.r_min,
            state.r_max,
            state.reach_lo,
            state.reach_hi,
            self.config.prune_unreachable,
        )


def _failed(status: Status) -> CommitOutcome:
    return CommitOutcome.INFEASIBLE if status is Status.INFEASIBLE else CommitOutcome.NO_SOLUTION


def _state_vec(name: str, value: ArrayLike) -> Array:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"MPCController: {name} must be 3 finite numbers, got {value!r}")
    return arr


def _box_distance(p: Array, lower: Array, upper: Array) -> float:
    """Euclidean distance (m) from point ``p`` to the box ``[lower, upper]`` (0 inside)."""
    return float(np.linalg.norm(np.maximum(0.0, np.maximum(lower - p, p - upper))))
