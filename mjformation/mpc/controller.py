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
  The committed plan, shifted, is a point of it (up to the late move's two-period ramp; the
  tube QP's late move falls where the plan's does), so there is no infeasible period while the
  vehicle stays in its tube; when a disturbance has pushed it out, a funnel closing back onto
  the tube replaces it (a recovery period, recorded), and braking is the last resort.

Exact shortcuts (they never change the optimum): the unconstrained minimizer is tried first;
rows and disjunctions that no input within the thrust limits can violate are left out
(``prune_unreachable``).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mjformation.compiled import all_finite
from mjformation.miqp import BranchAndBound, Status
from mjformation.mpc.assembly import NO_FACES, FaceMemory, PeriodState, ProblemAssembler, Warm
from mjformation.mpc.commitment import CommitSchedule, CommittedPlan
from mjformation.mpc.config import AgeMemo, MPCConfig
from mjformation.mpc.constraints import ThrustPolytope
from mjformation.mpc.estimator import KalmanEstimator
from mjformation.mpc.kernels import exact_disturbance, period_state, plan_numbers
from mjformation.mpc.messages import NeighbourPlan
from mjformation.mpc.model import PredictionModel
from mjformation.mpc.problem import MPCProblem, unconstrained_meets
from mjformation.mpc.stats import CommitOutcome, MPCStep, PlanSource, SolveStats
from mjformation.obstacles import Box
from mjformation.values import is_real, is_whole

log = logging.getLogger(__name__)

Array = NDArray[np.float64]


RETURN_SPEED = 0.5
"""Speed (m/s) at which a recovery period's funnel closes back onto the tube: its radius at
step ``j`` is ``max(promise, deviation + widening + tube_start - RETURN_SPEED j Ts)``."""

FUNNEL_WIDENING = (0.0, 0.1, 0.2, 0.4, 0.8)
"""Extra funnel width (m) tried in turn, narrowest first, before a recovery period brakes.
The narrowest funnel asks the vehicle to close on its plan at ``RETURN_SPEED`` from the first
step, which a vehicle at rest, or moving away, cannot do under the slew bound (it needs about
0.1 s to reach that speed); braking then holds it where it is, away from the plan its
neighbours trust, period after period (campaign episode 241: a vehicle braked 360 periods,
0.54 m off its resting plan, and a neighbour broke the separation rule by 0.13 m). A wider
funnel gives it the time to turn back, and it rejoins its plan."""

MAX_PERIOD_INDEX = 2.0**53
"""Bound on ``|t| / Ts`` (the period index, exact in a double) that :meth:`MPCController.step`
accepts."""

DEADLINE_MARGIN_S = 0.003
"""Time (s) a commit search leaves of the period's compute budget when ``deterministic`` is
off: the tube QP should the search find nothing (about 1 ms here), the period's book-keeping
(0.3 ms) and a node that outlasts the search's slowest so far (the solver starts a node only
if it would end in time at that pace, see ``BranchAndBound.time_limit``)."""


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

    Raises:
        ValueError: ``config`` not an MPCConfig, ``obstacles`` not a sequence of Box,
            ``schedule`` not a CommitSchedule, or ``index`` not an integer >= 0 (below the
            schedule's vehicle count when one is given).

    Call :meth:`reset` once with the initial state, announce ``broadcast(-Ts)`` (the rest plan,
    stamped before the first period) to the neighbours, then call :meth:`step` every ``Ts`` and
    send :meth:`broadcast` after it.
    """

    def __init__(
        self,
        config: MPCConfig,
        obstacles: Sequence[Box],
        index: int,
        schedule: CommitSchedule | None = None,
    ) -> None:
        _check_arguments(config, obstacles, index, schedule)
        self.config = c = config
        self.obstacles: tuple[Box, ...] = tuple(obstacles)
        self.index = index
        self.schedule = CommitSchedule(1) if schedule is None else schedule
        self._slot = 0 if schedule is None else index
        self._fleet = None if schedule is None else schedule.n  # senders 0..n-1 when known
        self.model = PredictionModel.build(c.Ts, c.N, c.M, c.brake_step)
        self.thrust = ThrustPolytope.build(
            c.mass, c.g, c.tilt_max_deg, c.thrust_min, c.thrust_max, c.pyramid_faces
        )
        self.assembler = ProblemAssembler(c, obstacles, index, self.model, self.thrust)
        self._arena = (np.asarray(c.r_min, dtype=float), np.asarray(c.r_max, dtype=float))
        self._gravity = np.array([0.0, 0.0, c.g])  # (3,) the model's g e3 (m/s^2)
        # (N,) the tube radius at steps 1..N of a plan of each age (_tube_radius)
        self._tube_at = AgeMemo(c, lambda age: c.tube(age + np.arange(1, c.N + 1)))
        self._aligned: dict[int, ProblemAssembler] = {}  # tube QPs' assemblers by late step
        self.solver = BranchAndBound(
            gap_tol=c.gap_tol, node_limit=c.node_limit, node_solver=c.node_solver
        )
        self.estimator: KalmanEstimator | None = c.estimator
        self._filter = np.zeros((3, 3))
        self._last_estimate = np.zeros((3, 3))
        self._ready = False
        self._prev_position = np.zeros(3)
        self._prev_velocity = np.zeros(3)
        self._u_prev = np.zeros(3)
        self._disturbance = np.zeros(3)
        self._plan: Array | None = None
        self._faces = NO_FACES
        self._committed = CommittedPlan.rest(0, np.zeros(3))
        self._sent: tuple[CommittedPlan, NeighbourPlan] | None = None  # and its first message

    # ------------------------------------------------------------------ lifecycle

    def reset(self, position: ArrayLike, velocity: ArrayLike, period: int = 0) -> None:
        """Start at control period ``period`` from ``position`` (m) and ``velocity`` (m/s),
        world frame, with ``u(k-1) = 0`` (hover thrust), the previous state consistent with it,
        and the pre-flight committed plan: rest at ``position``, dated one period before
        ``period`` like its announcement (so it is never taken for a commit in a window that
        starts at ``period``). With noisy sensors the
        filter starts there too (the pre-flight pad is known exactly)."""
        if not is_whole(period) or period < 0:
            raise ValueError(f"MPCController.reset: period must be an integer >= 0, got {period!r}")
        p = _state_vec("position", position)
        v = _state_vec("velocity", velocity)
        if self.estimator is not None:
            self._filter = self.estimator.start(p, v)
        self._prev_position = p - v * self.config.Ts
        self._prev_velocity = v
        self._u_prev = np.zeros(3)
        self._disturbance = np.zeros(3)
        self._plan = None
        self._faces = NO_FACES
        self._committed = CommittedPlan.rest(int(period) - 1, p)
        self._last_estimate = np.vstack([p, v, np.zeros(3)])
        self._ready = True

    @property
    def estimate(self) -> Array:
        """(3, 3) rows: the position (m), velocity (m/s) and disturbance acceleration (m/s^2),
        world, that the last period planned from (the measurement itself with exact sensors,
        else the Kalman filter's estimate); after :meth:`reset`, the reset state."""
        return self._last_estimate

    @property
    def committed(self) -> CommittedPlan:
        """The plan this vehicle has promised to fly within its tube."""
        return self._committed

    def broadcast(self, t: float) -> NeighbourPlan:
        """The message sent at time ``t`` (s): the committed plan (checked when first sent,
        then :meth:`NeighbourPlan.restamped`)."""
        c = self._committed
        if self._sent is not None and self._sent[0] is c:
            return self._sent[1].restamped(t)
        origin = c.period * self.config.Ts
        plan = NeighbourPlan(sender=self.index, stamp=t, positions=c.positions, origin=origin)
        self._sent = (c, plan)
        return plan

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
            commit: True: the commit MIQP (against ``neighbours``, tracking the guided
                reference, as :meth:`step` builds it); False: the tube QP.
        """
        neighbours = self._neighbours(neighbours)
        state = self._estimate(t, position, velocity, realized_thrust)
        ref = self._reference(reference)
        if commit:
            guided = self.assembler.guided(state, ref, neighbours)
            return self.assembler.commit_problem(state, guided, neighbours, self._warm)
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
        neighbours = self._neighbours(neighbours)
        state = self._estimate(t, position, velocity, realized_thrust)
        ref = self._reference(reference)
        commit = self._commit_chance(state.k, neighbours)
        dU: Array | None = None
        outcome = _Outcome(Status.INFEASIBLE)
        source = PlanSource.COMMITTED
        prob = None
        if commit is None:
            guided = self.assembler.guided(state, ref, neighbours)
            prob = self.assembler.commit_problem(state, guided, neighbours, self._warm)
            dU, outcome = self._solve(prob, start)
            commit = CommitOutcome.COMMITTED if dU is not None else _failed(outcome.status)
        deviation = self._deviation(state)
        if dU is None:
            dU, prob, source, outcome = self._fly_tube(state, deviation, outcome, start)
        assert prob is not None
        return self._finish(state, prob, dU, source, commit, outcome, deviation, start)

    def _fly_tube(
        self, state: PeriodState, deviation: float, outcome: _Outcome, start: float
    ) -> tuple[Array, MPCProblem, PlanSource, _Outcome]:
        """The tube QP's plan, else the narrowest funnel's back onto the tube, else braking."""
        tried = None
        for source, radius in self._tube_tries(state.k, deviation):
            if tried is not None and np.array_equal(radius, tried):
                continue  # the same QP as the last try (a funnel no wider than the tube)
            tried = radius
            prob = self._tube_problem(state, radius)
            dU, extra = self._solve(prob, start)
            outcome = outcome.plus(extra)
            if dU is not None:
                return dU, prob, source, outcome
        return self._brake(state), prob, PlanSource.BRAKE, outcome.plus(_Outcome(Status.INFEASIBLE))

    def _tube_tries(self, k: int, deviation: float) -> Iterator[tuple[PlanSource, Array]]:
        """The tube's radii (N,) at period ``k``, then the funnels' for ``deviation`` (m),
        narrowest first (each computed when the one before failed)."""
        c = self.config
        tube = self._tube_radius(k)
        yield PlanSource.TUBE, tube
        closing = deviation + c.tube_start - RETURN_SPEED * c.Ts * np.arange(1, c.N + 1)
        for widening in FUNNEL_WIDENING:
            yield PlanSource.TUBE_WIDENED, np.maximum(tube, closing + widening)

    def _tube_radius(self, k: int) -> Array:
        """(N,) the promised tube radius round the committed plan at periods ``k+1 .. k+N``
        (read-only, memoized by plan age: :class:`~mjformation.mpc.config.AgeMemo`)."""
        return self._tube_at(k - self._committed.period)

    def _finish(
        self,
        state: PeriodState,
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
        u, dU, predicted, objective = plan_numbers(
            self.thrust.H,
            self.thrust.h,
            self._u_prev,
            np.ascontiguousarray(dU, dtype=float),
            prob.model.G,
            prob.model.Phi,
            state.xi,
            prob.hessian,
            prob.lin,
            prob.cost_constant,
        )
        predicted.flags.writeable = False  # it may become the broadcast, checked once
        if source is PlanSource.COMMITTED:
            self._committed = CommittedPlan(state.k, predicted)
        self._faces = NO_FACES  # the tube QP has no groups
        if prob.groups.count:
            self._faces = FaceMemory.of(prob.groups, np.argmax(prob.slack(dU), axis=1))
        self._plan = None if source is PlanSource.BRAKE else dU
        du = u - self._u_prev
        self._disturbance = state.disturbance
        self._last_estimate = np.array((state.p, state.v, state.disturbance))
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
            objective=float(objective),
            tube_deviation_m=deviation,
        )
        if stats.recovery:
            log.info("vehicle %d, period %d: recovery (%s)", self.index, state.k, source.value)
        f = c.mass * (u + self._gravity)
        return MPCStep(u, f, predicted, self._committed, stats, du)

    # ------------------------------------------------------------------ pieces

    def _commit_chance(self, k: int, neighbours: Sequence[NeighbourPlan]) -> CommitOutcome | None:
        """None when this period may commit, else why not: outside this vehicle's windows or
        already committed in this one (NOT_SLOT), or a neighbour's plan not settled (STALE)."""
        schedule = self.schedule
        if not schedule.may_commit(self._slot, k, self._committed.period):
            return CommitOutcome.NOT_SLOT
        Ts = self.config.Ts
        for plan in neighbours:
            if plan.sender == self.index:
                continue
            sent, origin = round(plan.stamp / Ts), round(plan.start / Ts)
            if not schedule.settles(plan.sender, k, sent, origin):
                return CommitOutcome.STALE
        return None

    def _estimate(
        self, t: float, position: ArrayLike, velocity: ArrayLike, realized: ArrayLike | None
    ) -> PeriodState:
        """The period's state: measurement, incremental state, free response, reachable box
        and the arena (a vehicle outside it may not move further out)."""
        if not self._ready:
            raise RuntimeError("MPCController.step: call reset(position, velocity) first")
        c = self.config
        if not (type(t) is float or is_real(t)) or not abs(t) / c.Ts < MAX_PERIOD_INDEX:
            raise ValueError(
                f"MPCController.step: t must be a finite time (s) with |t| / Ts < "
                f"{MAX_PERIOD_INDEX:.3g}, got {t!r}"
            )
        p = _state_vec("position", position)
        v = _state_vec("velocity", velocity)
        applied = self._applied(realized)
        p_prev = self._prev_position
        if self.estimator is None:
            # The inferred (v(k) - v(k-1)) / Ts - applied, low-passed with time constant
            # disturbance_filter_s and bounded by disturbance_max.
            gain = c.Ts / (c.disturbance_filter_s + c.Ts)
            bound = math.inf if c.disturbance_max is None else c.disturbance_max
            disturbance = exact_disturbance(
                v, self._prev_velocity, applied, self._disturbance, c.Ts, gain, bound
            )
        else:
            self._filter = self.estimator.update(self._filter, applied, p, v)
            p, v, disturbance = self._filter
            disturbance = self._bounded(disturbance)
            # The last position step as the motion that the estimated velocity and
            # acceleration imply, not the difference of two estimates: a filter's correction
            # is no motion, and the incremental model would carry it on as a speed.
            p_prev = p - (v * c.Ts - 0.5 * (self._u_prev + disturbance) * c.Ts**2)
        # The previous velocity as the model sees it: its change over one period is u(k-1)
        # plus the disturbance estimate (the paper's model takes the measured change whole).
        v_prev = v - (self._u_prev + disturbance) * c.Ts
        xi, free, reach_lo, reach_hi, r_min, r_max, free_velocity, v_lo, v_hi, segment_speed = (
            period_state(
                p,
                v,
                p_prev,
                v_prev,
                self.model.Phi,
                self.model.reach_gain,
                self.thrust.u_lower,
                self.thrust.u_upper,
                self._u_prev,
                self._arena[0],
                self._arena[1],
                c.Ts,
                c.max_speed,
                *self.assembler.segments,
            )
        )
        return PeriodState(
            k=round(t / c.Ts),
            p=p,
            v=v,
            xi=xi,
            free=free,
            reach_lo=reach_lo,
            reach_hi=reach_hi,
            r_min=r_min,
            r_max=r_max,
            disturbance=disturbance,
            free_velocity=free_velocity,
            velocity_reach=(v_lo, v_hi),
            segment_speed=segment_speed,
        )

    def _neighbours(self, neighbours: Sequence[NeighbourPlan]) -> Sequence[NeighbourPlan]:
        """``neighbours`` checked: a sequence of plans from vehicle indices (those of the
        schedule when one was given)."""
        if not isinstance(neighbours, Sequence) or isinstance(neighbours, str):
            raise ValueError(
                f"MPCController.step: neighbours must be a sequence of NeighbourPlan, got "
                f"{neighbours!r}"
            )
        n = self._fleet
        for k, plan in enumerate(neighbours):
            if not isinstance(plan, NeighbourPlan):
                raise ValueError(
                    f"MPCController.step: neighbours[{k}] must be a NeighbourPlan, got {plan!r}"
                )
            if plan.sender < 0 or (n is not None and plan.sender >= n):
                allowed = ">= 0" if n is None else f"in 0..{n - 1} (the schedule's vehicles)"
                raise ValueError(
                    f"MPCController.step: neighbours[{k}].sender must be a vehicle index "
                    f"{allowed}, got {plan.sender}"
                )
        return neighbours

    def _reference(self, reference: ArrayLike) -> Array:
        c = self.config
        ref = _array("reference", reference)
        if ref.shape != (c.N, 3) or not all_finite(ref):
            raise ValueError(
                f"MPCController.step: reference must be a finite (N, 3) = ({c.N}, 3) array "
                f"of positions at t + j Ts, j = 1..N; got shape {ref.shape}"
            )
        return ref

    def _deviation(self, state: PeriodState) -> float:
        """Largest per-axis distance (m) of the measured position from the committed one."""
        gap = (state.p - self._committed.position(state.k)).tolist()
        return max(abs(gap[0]), abs(gap[1]), abs(gap[2]))  # both finite: np.max's value

    @property
    def _warm(self) -> Warm:
        return Warm(self._u_prev, self._plan, self._faces)

    def _tube_problem(self, state: PeriodState, radius: Array) -> MPCProblem:
        """The tube QP round the committed plan (see :meth:`ProblemAssembler.tube_problem`)."""
        promised = self._committed.at(state.k, self.config.N)
        if self.estimator is not None:
            # With a noisy estimate the arena reaches as far as the tube round the committed
            # plan (the plan obeyed the arena when committed), so the tube rows imply it: a
            # vehicle at the edge (on the floor) whose estimate points out is not asked to stop
            # within one slew-bounded period, and the bound cannot follow the estimate down.
            low = np.min(promised - radius[:, None], axis=0)
            high = np.max(promised + radius[:, None], axis=0)
            state = dataclasses.replace(
                state, r_min=np.minimum(state.r_min, low), r_max=np.maximum(state.r_max, high)
            )
        assembler = self._tube_assembler(state.k - self._committed.period)
        return assembler.tube_problem(state, promised, radius, self._warm)

    def _tube_assembler(self, age: int) -> ProblemAssembler:
        """The tube QP's assembler ``age`` periods after the commit: its late move falls where
        the committed plan's does (``brake_step - age`` steps ahead), so the tube QP can follow
        the plan's braking when it comes; with the late move at the usual step it could not,
        and an old plan's braking pushed the vehicle out of its tube (campaign episode 628, in
        ``tests/test_safety.py``: 1091 of 4800 vehicle-periods were recoveries, at plan ages
        5-40). Once the plan's late move is inside the first M steps, the early moves follow it
        and the usual assembler serves."""
        c = self.config
        if c.brake_step is None or age <= 0 or c.brake_step - age < c.M:
            return self.assembler
        step = c.brake_step - age
        if step not in self._aligned:
            model = PredictionModel.build(c.Ts, c.N, c.M, step)
            self._aligned[step] = ProblemAssembler(
                c, self.obstacles, self.index, model, self.thrust
            )
        return self._aligned[step]

    def _solve(self, prob: MPCProblem, start: float) -> tuple[Array | None, _Outcome]:
        """The best ``dU`` of ``prob`` within the budget (None when there is none)."""
        c = self.config
        if unconstrained_meets(prob):
            return prob.unconstrained, _Outcome(Status.OPTIMAL)
        if not prob.groups.satisfiable.all():
            return None, _Outcome(Status.INFEASIBLE)  # no reachable point clears a box
        self.solver.time_limit = None
        if not c.deterministic and prob.groups.count:
            # Only a search is cut short: a QP without disjunctions (the tube QP, the fallback
            # when a commit finds nothing in time) is one node and always solved.
            left = c.budget - DEADLINE_MARGIN_S - (time.perf_counter() - start)
            self.solver.time_limit = max(1e-4, left)
        qp, hint, incumbent = prob.disjunctive
        res = self.solver.solve(qp, incumbent=incumbent, face_hint=hint)
        outcome = _Outcome(res.status, res.nodes, res.qp_iterations, res.solve_time)
        if res.x is not None and res.status in (Status.OPTIMAL, Status.FEASIBLE):
            return res.x[: self.model.n_inputs], outcome
        return None, outcome

    def _brake(self, state: PeriodState) -> Array:
        """Brake as hard as the polytope allows without reversing within one period, against
        the estimated disturbance too; the plan then holds ``u``."""
        c = self.config
        brake = self.thrust.toward(np.zeros(3), -state.v / c.Ts - state.disturbance)
        step = brake - self._u_prev
        if c.max_du is not None:
            step = np.minimum(np.maximum(step, -c.max_du), c.max_du)
        dU = np.zeros(self.model.n_inputs)
        dU[:3] = step
        return dU

    def _applied(self, realized: ArrayLike | None) -> Array:
        """Acceleration (3,) (m/s^2, world, gravity removed) applied over the last period as
        the model sees it: ``u(k-1)``, or with ``disturbance_from_thrust`` and a ``realized``
        thrust f (N), ``f / m - g e3``."""
        c = self.config
        if c.disturbance_from_thrust and realized is not None:
            f = _state_vec("realized_thrust", realized)
            return f / c.mass - self._gravity
        return self._u_prev

    def _bounded(self, disturbance: Array) -> Array:
        """``disturbance`` (3,) clipped to ``disturbance_max`` per axis, when set."""
        bound = self.config.disturbance_max
        if bound is None:
            return disturbance
        return np.minimum(np.maximum(disturbance, -bound), bound)


def _check_arguments(
    config: MPCConfig, obstacles: Sequence[Box], index: int, schedule: CommitSchedule | None
) -> None:
    """The constructor's arguments checked, or a ValueError naming the bad one."""
    if not isinstance(config, MPCConfig):
        raise ValueError(f"MPCController: config must be an MPCConfig, got {config!r}")
    if (
        not isinstance(obstacles, Sequence)
        or isinstance(obstacles, str)
        or not all(isinstance(box, Box) for box in obstacles)
    ):
        raise ValueError(f"MPCController: obstacles must be a sequence of Box, got {obstacles!r}")
    if schedule is not None and not isinstance(schedule, CommitSchedule):
        raise ValueError(
            f"MPCController: schedule must be a CommitSchedule or None, got {schedule!r}"
        )
    n = None if schedule is None else schedule.n
    if not is_whole(index) or index < 0 or (n is not None and index >= n):
        allowed = ">= 0" if n is None else f"in 0..{n - 1} (the schedule's vehicles)"
        raise ValueError(f"MPCController: index must be a vehicle index {allowed}, got {index!r}")


def _failed(status: Status) -> CommitOutcome:
    return CommitOutcome.INFEASIBLE if status is Status.INFEASIBLE else CommitOutcome.NO_SOLUTION


def _array(name: str, value: ArrayLike) -> Array:
    """``value`` as a float array, or a ValueError naming the argument."""
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise ValueError(f"MPCController: {name} must be real numbers, got {value!r}") from err


def _state_vec(name: str, value: ArrayLike) -> Array:
    arr = _array(name, value).reshape(-1)
    if arr.shape != (3,) or not all_finite(arr):
        raise ValueError(f"MPCController: {name} must be 3 finite numbers, got {value!r}")
    return arr
