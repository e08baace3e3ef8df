"""The problems of one period of a vehicle's MPC, assembled from its state: the commit MIQP
(the paper's rows against the boxes and the neighbours' committed plans, the speed bound and
the terminal rest) and the tube QP round the committed plan; the guided reference round the
boxes (see docs/safety.md). World frame, SI units."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from mjformation.mpc import guidance
from mjformation.mpc.commitment import CommittedPlan
from mjformation.mpc.config import AgeMemo, MPCConfig, obstacle_grow
from mjformation.mpc.constraints import (
    ExclusionGroups,
    GroupKind,
    Rows,
    ThrustPolytope,
    corner_margin,
    exclusion_groups,
    slew_bounds,
    thrust_matrix,
)
from mjformation.mpc.kernels import qp_terms
from mjformation.mpc.messages import NeighbourPlan
from mjformation.mpc.model import PredictionModel
from mjformation.mpc.problem import MPCProblem, group_slack, read_only
from mjformation.obstacles import SWEEP_STEP, Box

Array = NDArray[np.float64]

_NO_GROUPS = ExclusionGroups(
    steps=np.zeros(0, dtype=np.int64),
    lower=np.zeros((0, 3)),
    upper=np.zeros((0, 3)),
    big_m=np.zeros((0, 6)),
    active=np.zeros((0, 6), dtype=bool),
    satisfiable=np.zeros(0, dtype=bool),
    key=np.zeros((0, 3), dtype=np.int64),
)
"""The tube QP's exclusion groups: none (built once, not every period)."""

_NO_GUESS = np.zeros(0, dtype=np.int64)
"""The face guesses of a problem without groups."""

_NO_TUBE = np.zeros((0, 3))
"""The tube positions of a commit: none."""


@dataclass(frozen=True)
class PeriodState:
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
    free_velocity: Array
    """(3N,) velocities ``v(k+1) .. v(k+N)`` without further input change (m/s)."""
    velocity_reach: tuple[Array, Array]
    """(N, 3) lower and upper bounds of those velocities over the thrust limits (m/s)."""
    segment_speed: Array
    """(S, 3) bound on this vehicle's per-axis speed over the segment ending at each
    constrained step (m/s): the plan's reachable speed, capped at ``max_speed``."""


@dataclass(frozen=True)
class Warm:
    """What the previous period leaves to this one's problems.

    Attributes:
        u_prev: the input ``u(k-1)`` (3,) (m/s^2).
        plan: the previous period's flown increments ``dU``, or None (after a reset or
            braking).
        faces: the face each exclusion group's plan satisfied, by group key.
    """

    u_prev: Array
    plan: Array | None
    faces: FaceMemory


@dataclass(frozen=True)
class FaceMemory:
    """The face each exclusion group of a period's plan satisfied, found again by group
    key (:attr:`~mjformation.mpc.constraints.ExclusionGroups.key`) in a later problem.

    Attributes:
        codes: (g,) sorted codes of the groups' keys (:func:`_key_codes`).
        faces: (g,) face (0..5) of each code.
    """

    codes: NDArray[np.int64]
    faces: NDArray[np.int64]

    @classmethod
    def of(cls, groups: ExclusionGroups, faces: NDArray[np.int64]) -> FaceMemory:
        """The ``faces`` (g,) of ``groups`` (keys are unique within a problem)."""
        codes = _key_codes(groups.key)
        order = np.argsort(codes, kind="stable")
        return cls(codes[order], np.asarray(faces, dtype=np.int64)[order])

    def lookup(self, groups: ExclusionGroups) -> NDArray[np.int64]:
        """(g,) remembered face of each of ``groups``, -1 where its key is new."""
        codes = _key_codes(groups.key)
        if self.codes.size == 0:
            return np.full(codes.size, -1, dtype=np.int64)
        at = np.minimum(np.searchsorted(self.codes, codes), self.codes.size - 1)
        return np.where(self.codes[at] == codes, self.faces[at], -1)


NO_FACES = FaceMemory(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
"""No face remembered (after a reset)."""

_LABEL_OFFSET = 1 << 39
"""Group labels (absolute periods, sweep segments) are coded in 40 bits, signed."""


def _group_key(kind: GroupKind, source: int, labels: NDArray[np.int64]) -> NDArray[np.int64]:
    """(len(labels), 3) keys ``(kind, source, label)`` of one box's or neighbour's groups."""
    key = np.empty((labels.size, 3), dtype=np.int64)
    key[:, 0], key[:, 1], key[:, 2] = int(kind), source, labels
    return key


def _key_codes(key: NDArray[np.int64]) -> NDArray[np.int64]:
    """One int64 per key row: kind (2 bits), source (20 bits), label (40 bits)."""
    return np.asarray((((key[:, 0] << 20) + key[:, 1]) << 40) + (key[:, 2] + _LABEL_OFFSET))


@dataclass
class _StateMemo:
    """What a period's problems of one ``state`` share (the state held, so no other takes its
    identity): every obstacle's margins ``grows`` and a neighbour's box half-size ``half``
    ((S, 3) m each), and each neighbour's promised positions by plan, ``id -> (plan, (N, 3))``
    (the plan held too). The arrays are read-only."""

    state: PeriodState
    grows: list[Array]
    half: Array
    promised: dict[int, tuple[NeighbourPlan, Array]]


class ProblemAssembler:
    """Builds vehicle ``index``'s problems against the boxes ``obstacles``.

    What does not change between periods is built once: the cost Hessian (65) and its
    Cholesky factor, the constrained steps, their sample gaps, the own promise and the
    obstacle tightening there, the thrust-polytope matrix and the slew rows.
    """

    def __init__(
        self,
        config: MPCConfig,
        obstacles: Sequence[Box],
        index: int,
        model: PredictionModel,
        thrust: ThrustPolytope,
    ) -> None:
        self.config = c = config
        self.obstacles = tuple(obstacles)
        self.index = index
        self.model = model
        self.thrust = thrust
        G = model.G
        self.hessian = c.eta * G.T @ G + c.rho * np.eye(model.n_inputs)  # (65) = dU'H dU + ...
        # H's Cholesky factor and eta G' (3M, 3N) of the linear cost term, both in Fortran
        # order: the factor as LAPACK takes it, eta G' as NumPy's product read G.T here (the
        # same BLAS routine, so the same bits).
        factor, lower = scipy.linalg.cho_factor(self.hessian)
        self._hessian_factor = np.asfortranarray(factor), lower
        self._eta_gt = np.asfortranarray(c.eta * G.T)
        self._max_speed = np.full(3, c.max_speed)  # a neighbour's per-axis speed bound (m/s)
        self._safety_distance = np.asarray(c.safety_distance)  # D (3,) (m)
        # (S, 1) a neighbour's promise at the constrained steps of its plan of each age
        self._promise_after = AgeMemo(c, lambda age: c.promise(age + self._steps)[:, None])
        # Avoidance rows every stride-th step, and always at the terminal (rest) step.
        self._steps = np.union1d(
            np.arange(c.constraint_stride, c.N + 1, c.constraint_stride, dtype=np.int64), c.N
        ).astype(np.int64)
        self._previous_steps = np.concatenate([[0], self._steps[:-1]]).astype(np.int64)
        self.segments = (self._previous_steps, self._steps)
        """The segments of the constrained steps: (S,) step at each one's start and end
        (steps ``0 .. N``; the end steps are those with avoidance rows)."""
        self._segments = ((self._steps - self._previous_steps) * c.Ts)[:, None]  # (S, 1) s
        self._own_promise = c.promise(self._steps)[:, None]  # a commit's own, at its steps
        self._tightening = c.tightening(self._steps)[:, None]
        self._thrust_matrix = thrust_matrix(thrust, model)
        self._thrust_H = np.ascontiguousarray(thrust.H, dtype=float)  # the kernels' layout
        self._thrust_h = np.ascontiguousarray(thrust.h, dtype=float)
        self._no_faces = _NO_GROUPS.face_rows(model, np.zeros(3 * c.N))
        self._slew = np.zeros(0) if c.max_du is None else slew_bounds(model, c.max_du)
        self._memo: _StateMemo | None = None  # the last state's margins and promises

    def guided(self, state: PeriodState, ref: Array, neighbours: Sequence[NeighbourPlan]) -> Array:
        """The reference re-drawn along the shortest path round the boxes when they block
        the way to its horizon-end point (see :mod:`mjformation.mpc.guidance`)."""
        c = self.config
        if c.guidance_speed is None:
            return ref
        t = state.k * c.Ts
        lowers, uppers, groups = [], [], []
        box_grows, neighbour_half = self._margins(state)
        for b, box in enumerate(self.obstacles):
            lo, hi = box.at(t)
            grow = float(np.max(box_grows[b]))
            lowers.append(lo - grow)
            uppers.append(hi + grow)
            groups.append(-1)
            if np.any(box.velocity):
                # The plan may not rest where the box will pass (its groups at the rest
                # point), so the path keeps off that too when it is in the way: it passes
                # behind the box.
                _, sweep_lo, sweep_hi = box.sweep(
                    t + c.N * c.Ts, state.r_min - grow, state.r_max + grow, SWEEP_STEP
                )
                sweep_lo, sweep_hi = guidance.sweep_cover(sweep_lo, sweep_hi, ref[-1], grow)
                lowers.extend(sweep_lo)
                uppers.extend(sweep_hi)
                groups.extend([b] * len(sweep_lo))
        n_boxes = len(lowers)
        half = np.max(neighbour_half, axis=0) + c.promise_radius  # end step's box
        flown = []  # (N, 3) each neighbour's promised positions at steps 1..N
        for plan in neighbours:
            if plan.sender != self.index:
                flown.append(self._promised(state, plan))
                lowers.append(flown[-1][-1] - half)
                uppers.append(flown[-1][-1] + half)
                groups.append(-1)
        if not lowers:
            return ref
        lower, upper = np.array(lowers), np.array(uppers)
        # Track the reference unless its own way (from here, step by step) crosses a box or
        # breaks the separation rule (D per axis) against where a neighbour promised to be
        # at that step. Not the straight chord to its end point against the neighbours'
        # rest boxes: on a curve the chord cuts inside, through the rest point of a
        # neighbour flying alongside, which is there only at the end; nor the rest box at
        # every step: a neighbour's plan held at that distance by this vehicle's own plan
        # grazes it. Either detour pulled the vehicle off its target.
        way = np.vstack([state.p, ref])
        beside = np.stack(flown, axis=1) if flown else np.zeros((c.N, 0, 3))
        rule = np.asarray(c.safety_distance)
        if not guidance.way_blocked(
            way, lower[:n_boxes], upper[:n_boxes]
        ) and not guidance.way_blocked(way, beside - rule, beside + rule):
            return ref
        arena = (state.r_min, state.r_max)
        path = guidance.shortest_path(state.p, ref[-1], lower, upper, arena, np.array(groups))
        if path is None or len(path) == 2:
            return ref
        return guidance.along(path, c.guidance_speed * c.Ts * np.arange(1.0, c.N + 1.0))

    def commit_problem(
        self, state: PeriodState, ref: Array, neighbours: Sequence[NeighbourPlan], warm: Warm
    ) -> MPCProblem:
        """The commit MIQP: paper's rows against obstacles and neighbours' committed plans,
        speed bound and terminal rest."""
        groups = self._groups(state, neighbours)
        return self._assembled(state, ref, None, groups, warm)

    def tube_problem(
        self, state: PeriodState, promised: Array, radius: Array, warm: Warm
    ) -> MPCProblem:
        """The tube QP: track the committed plan (cost (65) with it as the reference) within
        ``radius`` (N,) of its positions ``promised`` (N, 3) at this period's steps. No obstacle
        or neighbour rows: the committed plan keeps the box inflated by the protection radius
        plus the promise clear of every box, static or moving (its rest point outside a moving
        box's whole path), and of every neighbour."""
        return self._assembled(state, promised, (promised, radius), _NO_GROUPS, warm)

    def _assembled(
        self,
        state: PeriodState,
        ref: Array,
        tube: tuple[Array, Array] | None,
        groups: ExclusionGroups,
        warm: Warm,
    ) -> MPCProblem:
        """The problem for reference ``ref`` (N, 3) (m) with ``groups``: its plain rows (slew,
        thrust, arena, speed, then the tube ``(promised, radius)`` or, for a commit (``tube``
        None), the terminal rest), cost and unconstrained minimizer in one compiled pass
        (:func:`~mjformation.mpc.kernels.qp_terms`), the shifted plan and the face guess."""
        c, model = self.config, self.model
        ref = np.asarray(ref, dtype=float)
        if ref.size != 3 * c.N:
            raise ValueError(
                f"commit_problem / tube_problem: the reference must hold N = {c.N} positions "
                f"((N, 3) m), got shape {ref.shape}"
            )
        ref = ref.reshape(c.N, 3)
        promised, radius = (_NO_TUBE, np.zeros(0)) if tube is None else tube
        promised = np.ascontiguousarray(promised, dtype=float)
        radius = np.ascontiguousarray(radius, dtype=float)
        if tube is not None and (promised.shape != (c.N, 3) or radius.shape != (c.N,)):
            raise ValueError(
                f"tube_problem: promised must be ({c.N}, 3) and radius ({c.N},), got "
                f"{promised.shape} and {radius.shape}"
            )
        factor, lower = self._hessian_factor
        rows = (
            self._slew,
            self._thrust_matrix,
            self._thrust_H,
            self._thrust_h,
            np.ascontiguousarray(warm.u_prev, dtype=float),
            model.G,
            model.Gv,
            state.free,
            state.free_velocity,
            state.r_min,
            state.r_max,
            state.reach_lo,
            state.reach_hi,
            *state.velocity_reach,
            c.prune_unreachable,
            c.max_speed,
            promised,
            radius,
            tube is not None,
        )
        A, l, u, lin, constant, unconstrained, violation = qp_terms(
            rows, ref, self._eta_gt, c.eta, factor, not lower
        )
        shifted = None
        if warm.plan is not None:  # the M moves shifted; the late move kept
            m = 3 * c.M
            shifted = np.zeros(warm.plan.size)
            shifted[: m - 3] = warm.plan[3:m]
            shifted[m:] = warm.plan[m:]
        shifted_slack = None
        if groups.count == 0:  # the tube QP: nothing to look up or guess
            faces, guess = self._no_faces, _NO_GUESS
        else:
            faces = groups.face_rows(model, state.free)
            guess = warm.faces.lookup(groups)
        if shifted is not None:
            shifted_slack = group_slack(groups, faces, shifted)
            if groups.count:
                guess = np.where(guess < 0, np.argmax(shifted_slack, axis=1), guess)
        return MPCProblem(
            model=model,
            hessian=self.hessian,
            lin=lin,
            cost_constant=float(constant),
            xi=state.xi,
            free=state.free,
            rows=Rows(A, l, u),
            groups=groups,
            unconstrained=unconstrained,
            unconstrained_violation=float(violation),
            shifted=shifted,
            shifted_slack=shifted_slack,
            face_guess=guess,
            faces=faces,
        )

    def _groups(self, state: PeriodState, neighbours: Sequence[NeighbourPlan]) -> ExclusionGroups:
        """Exclusion boxes per obstacle and per neighbour's committed plan at the constrained
        steps; for a moving box also round its path after the horizon, at the rest point."""
        c = self.config
        steps = self._steps
        t = state.k * c.Ts
        times = t + steps * c.Ts
        radius = math.inf if c.detection_radius is None else c.detection_radius
        keys: list[NDArray[np.int64]] = []
        lowers: list[Array] = []
        uppers: list[Array] = []
        all_steps: list[NDArray[np.int64]] = []
        box_grows, half = self._margins(state)
        for o, box in enumerate(self.obstacles):
            grow = box_grows[o]
            lo0, hi0 = box.at(t)
            shift = np.outer(times, box.velocity)
            lower = box.lower + shift - grow - self._tightening
            upper = box.upper + shift + grow + self._tightening
            far = _box_distance(state.p, lo0 - grow.max(), hi0 + grow.max()) > radius
            # A moving box's path matters from afar; a static one when a plan can reach it.
            if far and not np.any(box.velocity) and not self._reachable(state, lower, upper):
                continue
            lowers.append(lower)
            uppers.append(upper)
            keys.append(_group_key(GroupKind.OBSTACLE, o, state.k + steps))
            all_steps.append(steps)
            if np.any(box.velocity):
                # The plan rests at its last point from step N on, forever: keep that point
                # outside everything the box will sweep through inside the arena.
                rest = grow[-1] + self._tightening[-1]
                ids, lo, hi = box.sweep(
                    t + c.N * c.Ts, state.r_min - rest, state.r_max + rest, c.sweep_step
                )
                lowers.append(lo - rest)
                uppers.append(hi + rest)
                keys.append(_group_key(GroupKind.SWEEP, o, ids))
                all_steps.append(np.full(ids.size, c.N, dtype=np.int64))
        for plan in neighbours:
            if plan.sender == self.index:
                continue
            promised = self._promised(state, plan)
            centre = promised[steps - 1]
            grow = half + self._promise_after(state.k - round(plan.start / c.Ts))
            far = float(np.linalg.norm(promised[0] - state.p)) > radius
            if far and not self._reachable(state, centre - grow, centre + grow):
                continue
            lowers.append(centre - grow)
            uppers.append(centre + grow)
            keys.append(_group_key(GroupKind.NEIGHBOUR, plan.sender, state.k + steps))
            all_steps.append(steps)
        return exclusion_groups(
            np.vstack(keys) if keys else np.zeros((0, 3), dtype=np.int64),
            np.concatenate(all_steps) if all_steps else np.zeros(0, dtype=np.int64),
            np.vstack(lowers) if lowers else np.zeros((0, 3)),
            np.vstack(uppers) if uppers else np.zeros((0, 3)),
            state.r_min,
            state.r_max,
            state.reach_lo,
            state.reach_hi,
            c.prune_unreachable,
        )

    def _reachable(self, state: PeriodState, lower: Array, upper: Array) -> bool:
        """Whether some position the thrust limits allow at a constrained step lies inside
        the box ``[lower, upper]`` (S, 3) of that step (m): a box or neighbour that is not
        may stay out of the MIQP, since no plan can come near it; one that is must enter,
        however far it is now (``detection_radius`` only leaves out what cannot matter)."""
        at = self._steps - 1
        lo, hi = state.reach_lo[at], state.reach_hi[at]
        return bool(np.any(np.all((lower < hi) & (upper > lo), axis=1)))

    def _margins(self, state: PeriodState) -> tuple[list[Array], Array]:
        """Every obstacle's inflation (:meth:`_obstacle_grow`) and a neighbour's box half-size
        (:meth:`_neighbour_half`) at ``state``'s constrained steps, (S, 3) each (m): computed
        once per state (a commit's guidance and its groups both read them)."""
        memo = self._state_memo(state)
        return memo.grows, memo.half

    def _promised(self, state: PeriodState, plan: NeighbourPlan) -> Array:
        """(N, 3) where ``plan``'s sender promised to be at ``state``'s steps 1..N (m): computed
        once per state and plan (a commit's guidance and its groups both read it)."""
        promised = self._state_memo(state).promised
        held = promised.get(id(plan))  # the entry holds its plan: no other has that id
        if held is None:
            origin = round(plan.start / self.config.Ts)
            at = CommittedPlan(origin, plan.positions).at(state.k, self.config.N)
            held = promised[id(plan)] = plan, read_only(at)
        return held[1]

    def _state_memo(self, state: PeriodState) -> _StateMemo:
        """The memo of ``state`` (a new one for a new state)."""
        if self._memo is None or self._memo.state is not state:
            grows = [read_only(self._obstacle_grow(state, box)) for box in self.obstacles]
            self._memo = _StateMemo(state, grows, read_only(self._neighbour_half(state)), {})
        return self._memo

    def _obstacle_grow(self, state: PeriodState, box: Box) -> Array:
        """(S, 3) inflation (m) of ``box`` at the constrained steps: protection radius, own
        promise and corner-cutting margin."""
        return obstacle_grow(
            self.config.protection_radius,
            self._own_promise,
            state.segment_speed,
            box.velocity,
            self._segments,
        )

    def _neighbour_half(self, state: PeriodState) -> Array:
        """(S, 3) half-size (m) of the box round a neighbour's committed position at the
        constrained steps, before the neighbour's promise: ``D``, own promise and the
        corner-cutting margin against a neighbour at ``max_speed``."""
        corner = corner_margin(state.segment_speed, self._max_speed, self._segments)
        return self._safety_distance + self._own_promise + corner


def _box_distance(p: Array, lower: Array, upper: Array) -> float:
    """Euclidean distance (m) from point ``p`` to the box ``[lower, upper]`` (0 inside)."""
    return float(np.linalg.norm(np.maximum(0.0, np.maximum(lower - p, p - upper))))
