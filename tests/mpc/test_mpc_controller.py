"""The MPC on point-mass double integrators (no MuJoCo): closed form, obstacle, swaps under
the commit schedule, committed-plan safety, stale views, infeasible commits; and the
validation of :class:`MPCConfig`."""

from __future__ import annotations

import dataclasses
import itertools
from types import SimpleNamespace
from typing import cast

import numpy as np
import pytest

from mjformation.comms import MessageBus
from mjformation.formation import Spiral
from mjformation.miqp import Status
from mjformation.mpc import (
    CommitOutcome,
    CommitSchedule,
    MPCConfig,
    MPCConfigError,
    MPCController,
    MPCStep,
    NeighbourPlan,
    PlanSource,
)
from mjformation.mpc.assembly import NO_FACES, FaceMemory, PeriodState, ProblemAssembler
from mjformation.mpc.commitment import CommittedPlan
from mjformation.mpc.config import rest_clearance
from mjformation.mpc.constraints import ExclusionGroups, GroupKind, ThrustPolytope
from mjformation.mpc.model import PredictionModel, discrete_double_integrator, interleave
from mjformation.obstacles import Box

# An arena around the scene, a 0.3 m protection radius; the paper's N, M, weights and limits.
CONFIG = MPCConfig(
    r_min=(-2.0, -3.0, 0.0),
    r_max=(6.0, 3.0, 4.0),
    protection_radius=0.3,
    safety_distance=(0.6, 0.6, 0.6),
)
BOX = Box("obstacle", np.array([1.5, -0.4, 0.0]), np.array([2.5, 0.6, 2.0]))
TOL = 1e-9


class PointMass:
    """Exact double integrator ``r'' = u`` with zero-order hold over ``Ts`` (world frame)."""

    def __init__(self, position: np.ndarray, velocity: np.ndarray, Ts: float) -> None:
        self.p, self.v, self.Ts = position.astype(float), velocity.astype(float), Ts
        self.Ad, self.Bd, _ = discrete_double_integrator(Ts)

    def advance(self, u: np.ndarray) -> None:
        x = self.Ad @ interleave(self.p, self.v) + self.Bd @ u
        self.p, self.v = x[0::2].copy(), x[1::2].copy()


def segment_enters_box(
    p: np.ndarray, v: np.ndarray, a: np.ndarray, T: float, lower: np.ndarray, upper: np.ndarray
) -> bool:
    """Whether ``p + v s + a s^2/2``, ``0 <= s <= T``, meets the open box ``(lower, upper)``.

    Exact: between consecutive crossing times of the six face planes, membership is constant.
    """
    times = [0.0, T]
    for n in range(3):
        for level in (lower[n], upper[n]):
            for root in np.roots([0.5 * a[n], v[n], p[n] - level]):
                if abs(root.imag) < 1e-12 and 0.0 < root.real < T:
                    times.append(float(root.real))
    times.sort()
    probes = times + [0.5 * (s0 + s1) for s0, s1 in itertools.pairwise(times)]
    for s in probes:
        x = p + v * s + 0.5 * a * s**2
        if np.all(x > lower) and np.all(x < upper):
            return True
    return False


def assert_thrust_within_limits(out: MPCStep, config: MPCConfig) -> None:
    f = out.thrust_vector
    np.testing.assert_allclose(
        f, config.mass * (out.u + np.array([0.0, 0.0, config.g])), rtol=1e-15
    )
    magnitude = float(np.linalg.norm(f))
    tilt = np.degrees(np.arccos(f[2] / magnitude))
    assert tilt <= config.tilt_max_deg + 1e-9
    assert config.thrust_min - TOL <= magnitude <= config.thrust_max + TOL


def test_unconstrained_step_is_the_closed_form_minimizer() -> None:
    """A lone vehicle commits every period: cost (65) subject only to the terminal rest rows
    (the slew bound off, targets near) has the closed-form KKT solution."""
    config = dataclasses.replace(CONFIG, max_du=None)
    mpc = MPCController(config, [], 0)
    model = PredictionModel.build(config.Ts, config.N, config.M, config.brake_step)
    _, _, Cd = discrete_double_integrator(config.Ts)
    p, v = np.array([1.0, 0.5, 1.2]), np.array([0.1, -0.05, 0.0])
    mpc.reset(p, v)
    x_prev, u_prev = interleave(p - v * config.Ts, v), np.zeros(3)
    ref = np.tile([1.05, 0.45, 1.25], (config.N, 1))
    state = PointMass(p, v, config.Ts)
    n = model.n_inputs
    for k in range(3):
        x = interleave(state.p, state.v)
        xi = np.concatenate([x - x_prev, Cd @ x])
        F = model.Phi @ xi
        H = config.eta * model.G.T @ model.G + config.rho * np.eye(n)
        A = model.Gv[-3:]
        b = -model.free_velocity(xi, state.v)[-3:]
        kkt = np.block([[H, A.T], [A, np.zeros((3, 3))]])
        rhs = np.concatenate([-config.eta * model.G.T @ (F - ref.reshape(-1)), b])
        dU = np.linalg.solve(kkt, rhs)[:n]
        out = mpc.step(k * config.Ts, state.p, state.v, ref)
        assert out.stats.source is PlanSource.COMMITTED
        np.testing.assert_allclose(out.du, dU[:3], rtol=0, atol=1e-8)
        np.testing.assert_allclose(out.u, u_prev + dU[:3], rtol=0, atol=1e-8)
        # the committed plan ends at rest
        np.testing.assert_allclose(
            out.committed.positions[-1], out.committed.positions[-2], atol=1e-3
        )
        x_prev, u_prev = x, out.u
        state.advance(out.u)


def test_obstacle_on_the_path_to_a_step_target() -> None:
    config = CONFIG
    mpc = MPCController(config, [BOX], 0)
    start, target = np.array([0.0, 0.0, 1.0]), np.array([4.0, 0.0, 1.0])
    state = PointMass(start, np.zeros(3), config.Ts)
    mpc.reset(state.p, state.v)
    grown = BOX.inflated(config.protection_radius)
    ref = np.tile(target, (config.N, 1))
    steps = round(10.0 / config.Ts)
    u_prev = np.zeros(3)
    for k in range(steps):
        out = mpc.step(k * config.Ts, state.p, state.v, ref)
        assert out.stats.source is PlanSource.COMMITTED, (k, out.stats)
        assert_thrust_within_limits(out, config)
        assert np.max(np.abs(out.u - u_prev)) <= config.max_du + TOL  # slew bound
        assert not segment_enters_box(
            state.p, state.v, out.u, config.Ts, grown.lower, grown.upper
        ), f"period {k} cuts into the inflated box"
        assert np.max(np.abs(state.v)) <= config.max_speed
        u_prev = out.u
        state.advance(out.u)
    assert np.linalg.norm(state.p - target) <= 0.02


@pytest.mark.parametrize("faces", [4, 8, 16])
def test_thrust_polytope_is_inside_the_limits_and_tight_at_its_vertices(faces: int) -> None:
    config = dataclasses.replace(CONFIG, pyramid_faces=faces)
    poly = MPCController(config, [], 0).thrust
    gravity = np.array([0.0, 0.0, config.g])
    rng = np.random.default_rng(3)
    u = rng.uniform(poly.u_lower, poly.u_upper, size=(20000, 3))
    inside = u[np.all(u @ poly.H.T <= poly.h, axis=1)]
    assert len(inside) > 2000
    f = config.mass * (inside + gravity)
    magnitude = np.linalg.norm(f, axis=1)
    assert np.all(np.degrees(np.arccos(f[:, 2] / magnitude)) <= config.tilt_max_deg)
    assert np.all((magnitude >= config.thrust_min) & (magnitude <= config.thrust_max))
    # vertices on the true limits: full thrust at full tilt on an edge (azimuth 0), full
    # thrust straight up (both leave through a cap when scaled up), full tilt at f_z = f_min
    # (leaves through the floor when scaled down)
    tilt = np.radians(config.tilt_max_deg)
    for f_vertex, scale in (
        (config.thrust_max * np.array([np.sin(tilt), 0.0, np.cos(tilt)]), 1.0 + 1e-6),
        (np.array([0.0, 0.0, config.thrust_max]), 1.0 + 1e-6),
        (config.thrust_min * np.array([np.tan(tilt), 0.0, 1.0]), 1.0 - 1e-6),
    ):
        assert abs(poly.violation(f_vertex / config.mass - gravity)) <= 1e-12
        assert poly.violation(scale * f_vertex / config.mass - gravity) > 0.0


def fly(
    starts: list[np.ndarray],
    targets: list[np.ndarray],
    seconds: float,
    delay: int = 1,
    config: MPCConfig = CONFIG,
    loss: float = 0.0,
    seed: int = 0,
) -> tuple[list[PointMass], list[list[MPCStep]]]:
    """Point masses under their MPCs with a commit schedule, talking over a
    :class:`MessageBus`: plans reach the others ``delay`` periods after they are sent unless
    lost (``loss`` per receiver and message, drawn from ``seed``), the pre-flight rest plans
    at once. Asserts at every period the limits, the separation and that no vehicle flies a
    recovery command."""
    n = len(starts)
    schedule = CommitSchedule.for_bus(n, delay, loss)
    mpcs = [MPCController(config, [], i, schedule) for i in range(n)]
    states = [PointMass(s, np.zeros(3), config.Ts) for s in starts]
    bus = MessageBus(n, delay, loss, seed=seed, control_period=config.Ts)
    for mpc, state in zip(mpcs, states, strict=True):
        mpc.reset(state.p, state.v)
        bus.announce(mpc.broadcast(-config.Ts))
    history: list[list[MPCStep]] = []
    D = np.asarray(config.safety_distance)
    for k in range(round(seconds / config.Ts)):
        t = k * config.Ts
        ref = [np.tile(target, (config.N, 1)) for target in targets]
        outs = [
            mpcs[i].step(t, states[i].p, states[i].v, ref[i], bus.receive(i, t)) for i in range(n)
        ]
        for i in range(n):
            assert not outs[i].stats.recovery, (k, i, outs[i].stats)
            assert_thrust_within_limits(outs[i], config)
            states[i].advance(outs[i].u)
        for mpc in mpcs:
            bus.send(mpc.broadcast(t))
        history.append(outs)
        for i, j in itertools.combinations(range(n), 2):
            gap = np.abs(states[i].p - states[j].p)
            assert np.any(gap >= D), f"period {k}: {i}-{j} separation {gap} below D = {D}"
    return states, history


def test_head_on_swap_keeps_the_rectangular_separation() -> None:
    starts = [np.array([0.0, 0.0, 1.0]), np.array([3.0, 0.0, 1.0])]  # exactly head-on
    targets = [starts[1].copy(), starts[0].copy()]
    states, _ = fly(starts, targets, 5.0)
    for state, target in zip(states, targets, strict=True):
        assert np.linalg.norm(state.p - target) <= 0.05


def test_a_spent_compute_budget_cuts_the_commit_search_never_the_tube_qp() -> None:
    """``deterministic`` off and a budget spent before every period begins: each commit
    search stops before its first node (the seeded incumbent, else no commit), yet no period
    recovers (``fly`` asserts it) and every tube QP, the fallback, is solved to optimality
    (cut short, it would fly its incumbent, the shifted plan, or brake when there is none)."""
    config = dataclasses.replace(CONFIG, compute_budget=1e-6, deterministic=False)
    starts = [np.array([0.0, 0.0, 1.0]), np.array([3.0, 0.0, 1.0])]
    targets = [starts[1].copy(), starts[0].copy()]
    _, history = fly(starts, targets, 3.0, config=config)
    stats = [out.stats for outs in history for out in outs]
    committed = [s for s in stats if s.commit is CommitOutcome.COMMITTED]
    assert committed and all(s.nodes == 0 for s in committed), "a search outran its budget"
    tube = [s for s in stats if s.source is PlanSource.TUBE]
    assert len(tube) >= len(history)  # every period flies at least one vehicle's tube QP
    assert all(s.status is Status.OPTIMAL for s in tube), "a tube QP was cut short"


def test_four_way_swap_with_three_periods_of_delay() -> None:
    """Symmetric under a quarter turn, one height: safe (checked every period) and live."""
    r = 1.5
    starts = [np.array(p, dtype=float) for p in ([-r, 0, 1], [r, 0, 1], [0, -r, 1], [0, r, 1])]
    targets = [starts[1], starts[0], starts[3], starts[2]]
    states, history = fly(starts, targets, 10.0, delay=3)
    for state, target in zip(states, targets, strict=True):
        assert np.linalg.norm(state.p - target) <= 0.05
    commits = [out.stats.commit for outs in history for out in outs]
    assert commits.count(CommitOutcome.COMMITTED) > 0
    # one slot per vehicle every n * latency = 12 periods
    slots = [
        k for k, outs in enumerate(history) if outs[0].stats.commit is not CommitOutcome.NOT_SLOT
    ]
    assert slots[:3] == [0, 12, 24]


def assert_committed_plans_apart(history: list[list[MPCStep]]) -> None:
    """At every period every two committed plans, sampled on their common periods, keep the
    rectangular separation D plus both promises on some axis (the premise of docs/safety.md)."""
    D = np.asarray(CONFIG.safety_distance)
    for k, outs in enumerate(history):
        for i, j in itertools.combinations(range(len(outs)), 2):
            a, b = outs[i].committed, outs[j].committed
            pa, pb = a.at(k, CONFIG.N + 20), b.at(k, CONFIG.N + 20)
            steps = k + np.arange(1, CONFIG.N + 21)
            margin = (
                D
                + CONFIG.promise(steps - a.period)[:, None]
                + CONFIG.promise(steps - b.period)[:, None]
            )
            ok = np.any(np.abs(pa - pb) >= margin - 1e-6, axis=1)
            assert ok.all(), f"period {k}: plans {i}, {j} conflict at {np.flatnonzero(~ok)}"


def test_committed_plans_stay_safe_against_each_other() -> None:
    starts = [np.array([0.0, 0.0, 1.0]), np.array([3.0, 0.0, 1.0])]
    targets = [starts[1].copy(), starts[0].copy()]
    _, history = fly(starts, targets, 4.0)
    assert_committed_plans_apart(history)


def test_committed_plans_stay_safe_on_a_lossy_bus_with_second_tries() -> None:
    """A four-way swap at 40 % loss: vehicles stale in their slots commit one period later in
    their windows, and the committed plans stay apart at every period all the same."""
    r = 1.5
    starts = [np.array(p, dtype=float) for p in ([-r, 0, 1], [r, 0, 1], [0, -r, 1], [0, r, 1])]
    targets = [starts[1], starts[0], starts[3], starts[2]]
    _, history = fly(starts, targets, 6.0, delay=1, loss=0.4)
    assert_committed_plans_apart(history)
    schedule = CommitSchedule.for_bus(4, 1, 0.4)
    late = [
        (k, i)
        for k, outs in enumerate(history)
        for i, out in enumerate(outs)
        if out.stats.commit is CommitOutcome.COMMITTED and schedule.window_start(i, k) != k
    ]
    assert len(late) >= 10, late  # second tries happened (12)


def test_stale_view_of_a_neighbour_forbids_the_commit() -> None:
    config = CONFIG
    schedule = CommitSchedule(2)
    mpc = MPCController(config, [], 0, schedule)
    p = np.array([0.0, 0.0, 1.0])
    mpc.reset(p, np.zeros(3))
    ref = np.tile([1.0, 0.0, 1.0], (config.N, 1))
    far = np.array([[0.0, 3.0, 1.0]])
    # period 2 is vehicle 0's slot; vehicle 1's last slot was period 1: a message sent at
    # period 0 may predate its commit, one sent at period 1 does not.
    stale = NeighbourPlan(1, 0.0, far)
    fresh = NeighbourPlan(1, config.Ts, far)
    assert schedule.window_start(0, 2) == 2 and schedule.last_slot(1, 2) == 1
    out = mpc.step(2 * config.Ts, p, np.zeros(3), ref, [stale])
    assert out.stats.commit is CommitOutcome.STALE and out.stats.source is PlanSource.TUBE
    assert out.committed.period == -1  # the pre-flight plan (dated as its announcement) holds
    mpc.reset(p, np.zeros(3))
    out = mpc.step(2 * config.Ts, p, np.zeros(3), ref, [fresh])
    assert out.stats.commit is CommitOutcome.COMMITTED and out.committed.period == 2


def test_commit_schedule_slots() -> None:
    schedule = CommitSchedule.for_bus(3, delay_periods=2)
    assert schedule.cycle == 6
    assert [k for k in range(13) if schedule.window_start(1, k) == k] == [2, 8]
    assert schedule.last_slot(1, 2) == -1 and schedule.last_slot(1, 3) == 2
    assert schedule.last_slot(0, 7) == 6 and schedule.last_slot(2, 10) == 4
    assert CommitSchedule.for_bus(3, delay_periods=0).spacing == 1


def test_a_lossy_bus_spaces_slots_one_period_beyond_its_latency() -> None:
    """By default a lossy bus gets a slot margin of one period: a slot's plan has two send
    periods to arrive before the next slot, so the next vehicle is fresh with the message sent
    one period after its predecessor's slot. A lossless bus keeps slots the latency apart; an
    explicit margin overrides either."""
    lossy = CommitSchedule.for_bus(3, delay_periods=2, loss_probability=0.1)
    assert lossy.spacing == 3 and lossy.cycle == 9 and lossy.window == 2
    assert [k for k in range(20) if lossy.window_start(1, k) == k] == [3, 12]
    # vehicle 1's slot at 12 needs vehicle 0's message sent at or after 9: sent at 9 or 10,
    # each arrives (delay 2) by period 12
    assert lossy.last_slot(0, 12) == 9
    assert CommitSchedule.for_bus(3, delay_periods=2).spacing == 2
    assert CommitSchedule.for_bus(3, 0, loss_probability=0.5).spacing == 2
    assert CommitSchedule.for_bus(3, 2, loss_probability=0.1, slot_margin=0).spacing == 2
    assert CommitSchedule.for_bus(3, 2, slot_margin=2).spacing == 4
    with pytest.raises(ValueError, match="slot_margin"):
        CommitSchedule.for_bus(3, 1, slot_margin=-1)
    with pytest.raises(ValueError, match="spacing"):
        CommitSchedule(3, 0)
    with pytest.raises(ValueError, match="window"):
        CommitSchedule(3, 2, window=3)


def test_a_window_settles_a_neighbour_by_a_commit_in_it_or_by_its_close() -> None:
    """Windows of two periods, slots three apart (latency 2, margin 1): vehicle 1's window
    before period 12 is [3, 4]; a message settles it if sent at 4 or later, or sent at 3 with
    the plan committed at 3 (at most one commit per window). A lossless bus keeps windows of
    one period, where any message sent at or after the slot settles."""
    lossy = CommitSchedule.for_bus(3, delay_periods=2, loss_probability=0.1)
    assert [k for k in range(20) if lossy.window_start(1, k) is not None] == [3, 4, 12, 13]
    assert lossy.window_start(1, 13) == 12 and lossy.window_start(1, 14) is None
    assert lossy.settles(1, 9, sent=3, origin=3)  # committed in its window's first period
    assert not lossy.settles(1, 9, sent=3, origin=-1)  # may still commit in period 4
    assert lossy.settles(1, 9, sent=4, origin=-1)  # the window closed without a commit
    assert lossy.settles(1, 9, sent=5, origin=4)
    assert not lossy.settles(1, 9, sent=2, origin=2)  # before the window
    assert lossy.settles(1, 3, sent=-1, origin=-1)  # no window yet: the pre-flight plan
    lossless = CommitSchedule.for_bus(3, delay_periods=2)
    assert lossless.window == 1 and lossless.settles(1, 7, sent=2, origin=-1)


@pytest.mark.parametrize("relay", [True, False])
@pytest.mark.parametrize("margin", [None, 0, 1, 2])
@pytest.mark.parametrize(("n", "delay"), [(2, 0), (3, 1), (4, 2), (5, 3)])
def test_the_window_protocol_commits_alone_and_on_exact_plans(
    n: int, delay: int, margin: int | None, relay: bool
) -> None:
    """The schedule's rules (``may_commit``, ``settles``) over the real MessageBus at 40 %
    loss, every attempt failing (no solution) with probability 1/2, 300 periods: never two
    commits in one period, and whenever a vehicle may commit, every plan it holds is its
    sender's current one. Plans are tagged by their commit period."""
    Ts = CONFIG.Ts
    schedule = CommitSchedule.for_bus(n, delay, 0.4, margin)
    bus = MessageBus(n, delay, 0.4, seed=n + delay, control_period=Ts, relay=relay)
    rng = np.random.default_rng(7)
    committed = [-1] * n  # the pre-flight plans' date

    def message(i: int, t: float) -> NeighbourPlan:
        return NeighbourPlan(i, t, np.array([[float(committed[i]), 0.0, 0.0]]), committed[i] * Ts)

    for i in range(n):
        bus.announce(message(i, -Ts))
    commits = 0
    for k in range(300):
        t = k * Ts
        committers = []
        for i in range(n):
            plans = [p for p in bus.receive(i, t) if p.sender != i]
            if not schedule.may_commit(i, k, committed[i]):
                continue
            if all(
                schedule.settles(p.sender, k, round(p.stamp / Ts), round(p.start / Ts))
                for p in plans
            ):
                for p in plans:
                    assert p.positions[0, 0] == committed[p.sender], (k, i, p.sender)
                if rng.random() < 0.5:
                    committers.append(i)
        assert len(committers) <= 1, (k, committers)
        for i in committers:
            committed[i] = k
            commits += 1
        for i in range(n):
            bus.send(message(i, t))
    # live too: a window commits with probability 1/2 once its view settles (28-45 % here)
    assert commits >= 0.15 * (300 // schedule.spacing), commits


def test_a_vehicle_stale_in_its_slot_commits_later_in_its_window_once() -> None:
    """Latency 1 with a margin: slots two apart, windows of two periods. Vehicle 0's window
    [4, 5] follows vehicle 1's [2, 3]. Holding only vehicle 1's message of period 2, whose plan
    predates the window, vehicle 0 may not commit in 4 (vehicle 1 might commit in 3); with the
    message of period 3 it commits in 5. A vehicle that commits in its slot does not commit
    again in the window."""
    config = CONFIG
    schedule = CommitSchedule.for_bus(2, delay_periods=1, loss_probability=0.2)
    assert (schedule.spacing, schedule.window) == (2, 2)
    mpc = MPCController(config, [], 0, schedule)
    p = np.array([0.0, 0.0, 1.0])
    ref = np.tile([1.0, 0.0, 1.0], (config.N, 1))
    far = np.array([[0.0, 3.0, 1.0]])
    old = -config.Ts  # the pre-flight plan's date
    in_slot = NeighbourPlan(1, 2 * config.Ts, far, origin=old)
    at_close = NeighbourPlan(1, 3 * config.Ts, far, origin=old)
    mpc.reset(p, np.zeros(3))
    out = mpc.step(4 * config.Ts, p, np.zeros(3), ref, [in_slot])
    assert out.stats.commit is CommitOutcome.STALE and out.committed.period == -1
    out = mpc.step(5 * config.Ts, p, np.zeros(3), ref, [at_close])
    assert out.stats.commit is CommitOutcome.COMMITTED and out.committed.period == 5
    out = mpc.step(6 * config.Ts, p, np.zeros(3), ref, [at_close])
    assert out.stats.commit is CommitOutcome.NOT_SLOT  # outside the window
    mpc.reset(p, np.zeros(3))
    out = mpc.step(4 * config.Ts, p, np.zeros(3), ref, [at_close])
    assert out.stats.commit is CommitOutcome.COMMITTED and out.committed.period == 4
    out = mpc.step(5 * config.Ts, p, np.zeros(3), ref, [at_close])
    assert out.stats.commit is CommitOutcome.NOT_SLOT and out.committed.period == 4


def test_a_plan_that_must_end_at_rest_keeps_up_with_a_moving_reference() -> None:
    """Every commit ends at rest, yet a vehicle flying a 0.92 m/s circle keeps up with it: the
    late move (bounded by LATE_MOVE_RAMP max_du) does the braking at the horizon's end. With
    the late move bounded by max_du alone every plan decelerated from its first move and the
    vehicle trailed the reference by 0.129 m on average (0.019 m now)."""
    config = CONFIG
    circle = Spiral(center=(2.0, 0.0), radius=2.4, angular_rate=0.38, z0=1.5, climb_rate=0.0)
    mpc = MPCController(config, [], 0)
    state = PointMass(circle.positions([0.0])[0], np.zeros(3), config.Ts)
    mpc.reset(state.p, state.v)
    errors = []
    for k in range(600):
        t = k * config.Ts
        out = mpc.step(
            t, state.p, state.v, circle.positions(t + config.Ts * np.arange(1, config.N + 1))
        )
        assert out.stats.source is PlanSource.COMMITTED, (k, out.stats)
        state.advance(out.u)
        errors.append(np.linalg.norm(state.p - circle.positions([t + config.Ts])[0]))
    assert float(np.mean(errors[-200:])) <= 0.04, np.mean(errors[-200:])


def test_the_tube_qp_late_move_falls_where_the_committed_plans_does() -> None:
    """``age`` periods after a commit the committed plan's late move is ``brake_step - age``
    steps ahead, and the tube QP's is there too, until it would enter the first M steps (then
    the usual layout, late move at ``brake_step``)."""
    config = CONFIG
    assert config.brake_step is not None
    mpc = MPCController(config, [], 0, CommitSchedule(60))  # commits at 0, then at 60
    state = PointMass(np.array([0.0, 0.0, 1.0]), np.zeros(3), config.Ts)
    mpc.reset(state.p, state.v)
    ref = np.tile([3.0, 0.0, 1.0], (config.N, 1))
    assembler_for = mpc._tube_assembler
    seen: dict[int, int] = {}

    def spy(age: int) -> ProblemAssembler:
        assembler = assembler_for(age)
        seen[age] = int(assembler.model.moves[-1])
        return assembler

    mpc._tube_assembler = spy  # type: ignore[method-assign]
    for k in range(60):
        out = mpc.step(k * config.Ts, state.p, state.v, ref)
        assert out.committed.period == 0
        assert out.stats.source is (PlanSource.COMMITTED if k == 0 else PlanSource.TUBE)
        state.advance(out.u)
    ages = np.arange(1, 60)
    aligned = config.brake_step - ages
    assert list(seen) == ages.tolist()
    assert list(seen.values()) == np.where(aligned >= config.M, aligned, config.brake_step).tolist()


def test_a_vehicle_pushed_off_its_plan_rejoins_it_instead_of_braking_away() -> None:
    """A push (6 m/s^2 for 0.3 s, no commit slot for 2 s) throws the vehicle 0.11 m off its
    resting plan. The narrowest funnel demands closing at RETURN_SPEED from the first step,
    which the slew bound does not allow from rest; a wider one (FUNNEL_WIDENING) does, and the
    vehicle is back on its plan within 0.6 s of the push. Braking alone held it 0.116 m off
    the plan for the rest of the run."""
    config = CONFIG
    mpc = MPCController(config, [], 99, CommitSchedule(100))
    home = np.array([0.0, 0.0, 1.0])
    state = PointMass(home, np.zeros(3), config.Ts)
    mpc.reset(state.p, state.v)
    ref = np.tile(home, (config.N, 1))
    sources, off = set(), []
    for k in range(99):
        out = mpc.step(k * config.Ts, state.p, state.v, ref)
        assert_thrust_within_limits(out, config)
        assert out.stats.commit is not CommitOutcome.COMMITTED  # the rest plan holds
        sources.add(out.stats.source)
        push = np.array([6.0, 0.0, 0.0]) if 5 <= k < 20 else np.zeros(3)
        state.advance(out.u + push)
        off.append(float(np.max(np.abs(state.p - home))))
    assert max(off) >= 0.1  # the push did throw it out of its tube
    assert PlanSource.TUBE_WIDENED in sources
    assert max(off[50:]) <= config.tube_radius, max(off[50:])


def test_infeasible_commit_keeps_the_committed_plan_and_flies_its_tube() -> None:
    """Inside the inflated margin of a box no commit is feasible; the vehicle keeps its
    (safe) committed plan, every period has a command within the limits, none is braking."""
    config = CONFIG
    mpc = MPCController(config, [BOX], 0)
    state = PointMass(np.array([0.0, 0.0, 1.0]), np.zeros(3), config.Ts)
    mpc.reset(state.p, state.v)
    ref = np.tile([0.5, -1.0, 1.5], (config.N, 1))
    out = mpc.step(0.0, state.p, state.v, ref)
    state.advance(out.u)
    before = out.committed
    # A neighbour reported on top of us for the whole horizon: no plan clears it.
    intruder = NeighbourPlan(1, config.Ts, np.tile(state.p, (config.N + 1, 1)))
    out = mpc.step(config.Ts, state.p, state.v, ref, [intruder])
    assert out.stats.commit is CommitOutcome.INFEASIBLE
    assert out.stats.source is PlanSource.TUBE
    assert out.committed is before
    assert_thrust_within_limits(out, config)
    promised = before.at(1, config.N)
    radius = config.promise(1 + np.arange(1, config.N + 1) - before.period)
    assert np.all(np.abs(out.predicted[1:] - promised) <= radius[:, None] + TOL)


def config_min_ux(config: MPCConfig) -> float:
    """Most negative x acceleration the thrust polytope allows (m/s^2)."""
    poly = ThrustPolytope.build(
        config.mass,
        config.g,
        config.tilt_max_deg,
        config.thrust_min,
        config.thrust_max,
        config.pyramid_faces,
    )
    return float(poly.u_lower[0])


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"r_min": (0.0, 0.0)}, "r_min"),
        ({"safety_distance": (0.8, np.nan, 0.8)}, "safety_distance"),
        ({"N": 0}, "N"),
        ({"M": 80}, "M"),
        ({"Ts": -0.02}, "Ts"),
        ({"tilt_max_deg": 95.0}, "tilt_max_deg"),
        ({"thrust_min": 18.0}, "thrust_min"),
        ({"mass": 2.5}, "mass"),
        ({"pyramid_faces": 2}, "pyramid_faces"),
        ({"r_max": (-5.0, 4.0, 12.0)}, "r_max"),
        ({"safety_distance": (0.5, 0.8, 0.8)}, "safety_distance"),
        ({"constraint_stride": 0}, "constraint_stride"),
        ({"detection_radius": 0.0}, "detection_radius"),
        ({"node_limit": 0}, "node_limit"),
        ({"obstacle_tightening": -0.01}, "obstacle_tightening"),
        ({"tightening_steps": 0}, "tightening_steps"),
        ({"tube_start": 0.1}, "tube_start"),
        ({"tube_ramp_steps": 0}, "tube_ramp_steps"),
        ({"brake_periods": 70}, "brake_periods"),
        ({"max_du": 0.0}, "max_du"),
        ({"guidance_speed": -1.0}, "guidance_speed"),
        ({"sweep_step": 0.0}, "sweep_step"),
        ({"compute_budget": 0.0}, "compute_budget"),
    ],
)
def test_config_errors_name_the_field(changes: dict[str, object], field: str) -> None:
    with pytest.raises(MPCConfigError, match=rf"MPCConfig\.{field}\b") as info:
        dataclasses.replace(MPCConfig(), **changes)
    assert info.value.field == field


def test_config_vectors_are_stored_as_tuples() -> None:
    config = MPCConfig(r_min=np.array([-1.0, -2.0, 0.0]))
    assert config.r_min == (-1.0, -2.0, 0.0)
    assert config == MPCConfig(r_min=(-1, -2, 0))


def test_detection_radius_and_stride_select_the_constrained_boxes() -> None:
    p, v = np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])
    ref = np.tile([4.0, 0.0, 1.0], (CONFIG.N, 1))
    near = NeighbourPlan(1, 0.0, np.tile([0.0, 2.5, 1.0], (CONFIG.N + 1, 1)))
    far_away = NeighbourPlan(2, 0.0, np.tile([0.0, 40.0, 1.0], (CONFIG.N + 1, 1)))

    def groups(**changes: object) -> list[tuple[GroupKind, int, int]]:
        config = dataclasses.replace(CONFIG, prune_unreachable=False, **changes)
        mpc = MPCController(config, [BOX], 0)
        mpc.reset(p, v)
        key = mpc.problem(0.0, p, v, ref, [near, far_away]).groups.key
        return [(GroupKind(kind), int(source), int(step)) for kind, source, step in key]

    def sources(keys: list[tuple[GroupKind, int, int]]) -> set[tuple[GroupKind, int]]:
        return {(kind, source) for kind, source, _ in keys}

    box, neighbour, unreachable = (
        (GroupKind.OBSTACLE, 0),
        (GroupKind.NEIGHBOUR, 1),
        (
            GroupKind.NEIGHBOUR,
            2,
        ),
    )
    assert sources(groups()) == {box, neighbour, unreachable}
    # The box is 1.15 m away (inflated) and the neighbour 2.5 m, both within what a plan
    # reaches in the horizon: they enter whatever the radius (leaving the neighbour out broke
    # the separation rule, tests/test_safety.py). The one 40 m away no plan reaches: a radius
    # leaves it out.
    for radius in (2.0, 1.0, 0.1):
        assert sources(groups(detection_radius=radius)) == {box, neighbour}, radius
    strided = groups(constraint_stride=7)
    assert strided and all(step % 7 == 0 for _, _, step in strided)
    # a moving box far away still enters: its path may cross the plan's rest point
    far = Box("far", np.array([-1.9, 2.0, 0.5]), np.array([-1.5, 2.4, 1.5]), np.array([0.3, 0, 0]))
    mpc = MPCController(dataclasses.replace(CONFIG, detection_radius=1.0), [far], 0)
    mpc.reset(p, v)
    kinds = set(mpc.problem(0.0, p, v, ref).groups.key[:, 0].tolist())
    assert GroupKind.SWEEP in kinds or GroupKind.OBSTACLE in kinds


def test_disturbance_from_the_realized_thrust_is_the_true_one_despite_the_lag() -> None:
    config = dataclasses.replace(CONFIG, disturbance_from_thrust=True)
    mpc = MPCController(config, [], 0)
    p, v = np.array([0.0, 0.0, 1.0]), np.zeros(3)
    mpc.reset(p, v)
    ref = np.tile([1.0, 0.0, 1.0], (config.N, 1))
    out = mpc.step(0.0, p, v, ref)
    # The vehicle realized only part of the command (attitude lag), and a push acted.
    push = np.array([0.7, -0.2, 0.1])
    realized_u = 0.3 * out.u
    g = np.array([0.0, 0.0, config.g])
    thrust = config.mass * (realized_u + g)
    v_next = v + (realized_u + push) * config.Ts
    mpc.step(config.Ts, p + v_next * config.Ts, v_next, ref, realized_thrust=thrust)
    np.testing.assert_allclose(mpc._disturbance, push, atol=1e-12)
    # Without the key (the paper's model) the missing thrust reads as a disturbance.
    paper = MPCController(CONFIG, [], 0)
    paper.reset(p, v)
    paper.step(0.0, p, v, ref)
    paper.step(config.Ts, p + v_next * config.Ts, v_next, ref, realized_thrust=thrust)
    np.testing.assert_allclose(paper._disturbance, push - 0.7 * out.u, atol=1e-12)


def test_obstacle_tightening_ramps_from_the_first_step() -> None:
    p, v = np.array([0.0, 0.0, 1.0]), np.zeros(3)
    ref = np.tile([4.0, 0.0, 1.0], (CONFIG.N, 1))

    def lower_x(**changes: object) -> np.ndarray:
        config = dataclasses.replace(CONFIG, prune_unreachable=False, **changes)
        mpc = MPCController(config, [BOX], 0)
        mpc.reset(p, v)
        return mpc.problem(0.0, p, v, ref).groups.lower[:, 0]

    paper = lower_x()
    extra = paper - lower_x(obstacle_tightening=0.05, tightening_steps=4)
    np.testing.assert_allclose(extra[:6], [0.0, 0.0125, 0.025, 0.0375, 0.05, 0.05], atol=1e-12)
    np.testing.assert_allclose(extra[6:], 0.05, atol=1e-12)


@pytest.mark.parametrize(
    "changes",
    [{}, {"obstacle_tightening": 0.03}, {"constraint_stride": 2, "tube_radius": 0.08}],
)
def test_rest_clearance_is_what_the_assembler_adds_round_a_static_box_at_rest(
    changes: dict[str, object],
) -> None:
    """The bound the scenario checks and the campaign use is the MIQP's own inflation and
    tightening at the terminal step, at max_speed, once both ramps are full."""
    config = dataclasses.replace(CONFIG, **changes)
    assembler = MPCController(config, [BOX], 0).assembler
    speed = np.full((len(assembler._steps), 3), config.max_speed)
    state = cast(PeriodState, SimpleNamespace(segment_speed=speed))
    terminal = assembler._obstacle_grow(state, BOX)[-1] + assembler._tightening[-1]
    bound = rest_clearance(
        config.tube_radius,
        config.max_speed,
        config.Ts,
        config.constraint_stride,
        config.obstacle_tightening,
    )
    np.testing.assert_allclose(terminal - config.protection_radius, bound, rtol=0.0, atol=1e-12)


def test_moving_box_through_the_target_the_plan_rests_off_its_path() -> None:
    # A lone vehicle, started off the path of a box moving along +x (the premise of
    # docs/safety.md), is sent to a point on that path. Every committed plan must rest outside
    # everything the box sweeps from the plan's end on, the vehicle must never enter the box
    # inflated by the protection radius, and it must be at its target once the box has passed.
    config = CONFIG
    box = Box(
        "mover", np.array([-1.9, -0.3, 0.7]), np.array([-1.3, 0.3, 1.3]), np.array([0.4, 0, 0])
    )
    mpc = MPCController(config, [box], 0)
    target = np.array([2.0, 0.0, 1.0])
    state = PointMass(np.array([2.0, 1.0, 1.0]), np.zeros(3), config.Ts)
    mpc.reset(state.p, state.v)
    ref = np.tile(target, (config.N, 1))
    r = config.protection_radius
    r_min, r_max = np.asarray(config.r_min), np.asarray(config.r_max)
    for k in range(round(13.0 / config.Ts)):
        t = k * config.Ts
        out = mpc.step(t, state.p, state.v, ref)
        assert not out.stats.recovery, (k, out.stats)
        rest = out.committed.positions[-1]
        t_rest = (out.committed.period + len(out.committed.positions) - 1) * config.Ts
        _, lowers, uppers = box.sweep(t_rest, r_min - r, r_max + r, 0.05)
        assert not np.any(np.all((rest > lowers - r) & (rest < uppers + r), axis=1)), k
        for s in np.linspace(0.0, config.Ts, 5):  # the path within the period vs the box then
            p = state.p + state.v * s + 0.5 * out.u * s**2
            lo, hi = box.at(t + s)
            assert not np.all((p > lo - r) & (p < hi + r)), (k, s, p)
        state.advance(out.u)
    assert np.linalg.norm(state.p - target) <= 0.05


def test_guidance_passes_behind_a_moving_box_and_stays_in_the_arena() -> None:
    # A box as tall as the arena moves along +x towards the line from the vehicle to its
    # target without crossing it yet: the straight way is free now, but the plan could not
    # rest anywhere on the box's future path (the seed-0 campaign, episode 917: a vehicle
    # stalled 2.9 m short at that band's edge). Over or under the box leaves the arena. The
    # guided reference goes behind the box: towards -x, outside the band, inside the arena.
    config = CONFIG
    box = Box(
        "mover", np.array([-1.5, -1.0, -0.5]), np.array([-0.5, 1.0, 4.5]), np.array([0.3, 0, 0])
    )
    mpc = MPCController(config, [box], 0)
    start, target = np.array([2.0, -1.9, 1.0]), np.array([2.0, 1.9, 1.0])
    mpc.reset(start, np.zeros(3))
    state = mpc._estimate(0.0, start, np.zeros(3), None)
    ref = np.tile(target, (config.N, 1))
    guided = mpc.assembler.guided(state, ref, [])
    assert guided[-1][0] < start[0] - 0.5, guided[-1]
    r_min, r_max = np.asarray(config.r_min), np.asarray(config.r_max)
    assert np.all((guided >= r_min) & (guided <= r_max))
    grow = config.protection_radius
    _, lowers, uppers = box.sweep(config.N * config.Ts, r_min - grow, r_max + grow, 0.05)
    inside = np.all((guided[:, None] > lowers - grow) & (guided[:, None] < uppers + grow), axis=2)
    assert not inside.any()


def test_face_memory_finds_each_group_again_by_its_key() -> None:
    def groups(key: list[tuple[int, int, int]]) -> ExclusionGroups:
        g = len(key)
        return ExclusionGroups(
            steps=np.ones(g, dtype=np.int64),
            lower=np.zeros((g, 3)),
            upper=np.ones((g, 3)),
            big_m=np.ones((g, 6)),
            active=np.ones((g, 6), dtype=bool),
            satisfiable=np.ones(g, dtype=bool),
            key=np.array(key, dtype=np.int64).reshape(g, 3),
        )

    kinds = GroupKind.OBSTACLE, GroupKind.SWEEP, GroupKind.NEIGHBOUR
    old = groups([(kinds[0], 0, 12), (kinds[2], 3, 12), (kinds[2], 1, 12), (kinds[1], 0, -2)])
    memory = FaceMemory.of(old, np.array([4, 1, 5, 2]))
    # same labels under another kind or source, an unseen period, and the old groups reordered
    new = groups(
        [
            (kinds[2], 1, 12),
            (kinds[1], 0, 12),
            (kinds[2], 3, 13),
            (kinds[1], 0, -2),
            (kinds[0], 0, 12),
        ]
    )
    assert memory.lookup(new).tolist() == [5, -1, -1, 2, 4]
    assert NO_FACES.lookup(new).tolist() == [-1] * 5


def test_hostile_arguments_are_refused_by_name() -> None:
    """A NaN/inf/huge/text ``t``, garbage in ``neighbours``, a sender outside the schedule, a
    plan's NaN stamp, text for a state and a bad reset ``period`` were bare numpy/int errors,
    AttributeErrors deep in the assembly, or (sender 99, period -1 or 1.5) accepted."""
    ctrl = MPCController(CONFIG, [BOX], 0, CommitSchedule(3))
    ctrl.reset([0.0, 0.0, 1.0], [0.0, 0.0, 0.0])
    ref = np.tile([0.0, 0.0, 1.0], (CONFIG.N, 1))
    plan = NeighbourPlan(1, -CONFIG.Ts, np.tile([3.0, 2.0, 1.0], (CONFIG.N + 1, 1)))
    state = ([0.0, 0.0, 1.0], [0.0, 0.0, 0.0])
    for t in (float("nan"), float("inf"), 1e300, "0"):
        with pytest.raises(ValueError, match=r"MPCController\.step: t must be a finite time"):
            ctrl.step(t, *state, ref)  # type: ignore[arg-type]
    for neighbours, match in (
        (None, "neighbours must be a sequence of NeighbourPlan"),
        ("abc", "neighbours must be a sequence of NeighbourPlan"),
        ([plan, None], r"neighbours\[1\] must be a NeighbourPlan"),
        ([dataclasses.replace(plan, sender=99)], r"neighbours\[0\]\.sender must be a vehicle"),
        ([dataclasses.replace(plan, sender=-1)], r"neighbours\[0\]\.sender must be a vehicle"),
    ):
        with pytest.raises(ValueError, match=match):
            ctrl.step(0.0, *state, ref, neighbours)  # type: ignore[arg-type]
    for field, value in (("stamp", float("nan")), ("origin", float("inf")), ("sender", 1.5)):
        with pytest.raises(ValueError, match=rf"NeighbourPlan\.{field} must be"):
            dataclasses.replace(plan, **{field: value})
    with pytest.raises(ValueError, match="MPCController: position must be real numbers"):
        ctrl.step(0.0, "abc", state[1], ref)
    reading = MPCController(dataclasses.replace(CONFIG, disturbance_from_thrust=True), [BOX], 0)
    reading.reset(*state)  # a controller that reads the realized thrust
    for bad in (np.nan, np.inf, -np.inf):  # one non-finite entry anywhere is refused by name
        with pytest.raises(ValueError, match="MPCController: position must be 3 finite"):
            ctrl.step(0.0, [0.0, bad, 1.0], state[1], ref)
        with pytest.raises(ValueError, match="MPCController: velocity must be 3 finite"):
            ctrl.step(0.0, state[0], [0.0, 0.0, bad], ref)
        with pytest.raises(ValueError, match="MPCController: realized_thrust must be 3 finite"):
            reading.step(0.0, *state, ref, realized_thrust=[bad, 0.0, 9.8])
        broken = ref.copy()
        broken[CONFIG.N // 2, 1] = bad
        with pytest.raises(ValueError, match=r"MPCController\.step: reference must be a finite"):
            ctrl.step(0.0, *state, broken)
        with pytest.raises(ValueError, match=r"MPCController\.step: reference must be a finite"):
            ctrl.step(0.0, *state, np.asfortranarray(broken))  # any layout
    with pytest.raises(ValueError, match="MPCController: reference must be real numbers"):
        ctrl.step(0.0, *state, "abc")
    for period in (-1, 1.5, float("nan"), "a"):
        with pytest.raises(ValueError, match=r"MPCController\.reset: period must be an integer"):
            ctrl.reset(*state, period=period)  # type: ignore[arg-type]
    assert ctrl.step(0.0, *state, ref, [plan]).stats.commit is CommitOutcome.COMMITTED


def test_hostile_constructor_arguments_are_refused_by_name() -> None:
    """No config was an AttributeError; text for obstacles and an index outside the schedule
    (-1, 5 of 3 vehicles, text) were accepted silently."""
    for args, match in (
        ((None, [], 0), "config must be an MPCConfig"),
        ((CONFIG, ["abc"], 0), "obstacles must be a sequence of Box"),
        ((CONFIG, "abc", 0), "obstacles must be a sequence of Box"),
        ((CONFIG, [BOX], 0, "3"), "schedule must be a CommitSchedule or None"),
        ((CONFIG, [BOX], -1), r"index must be a vehicle index >= 0"),
    ):
        with pytest.raises(ValueError, match=rf"MPCController: {match}"):
            MPCController(*args)  # type: ignore[arg-type]
    for index in (-1, 5, 3, "a", 1.0, True):
        with pytest.raises(ValueError, match=r"index must be a vehicle index in 0\.\.2"):
            MPCController(CONFIG, [BOX], index, CommitSchedule(3))  # type: ignore[arg-type]
    assert MPCController(CONFIG, (BOX,), np.int64(2), CommitSchedule(3)).index == 2


def test_the_tube_radius_is_the_promise_at_every_plan_age_and_its_memo_bounded() -> None:
    """The memoized tube radius equals ``MPCConfig.tube`` at the plan's ages for offsets on
    both sides of the clamps (``-N`` and the ramp), and a vehicle that never commits again
    adds no entry after the ramp."""
    config = MPCConfig(N=12, M=3, brake_periods=None, tube_ramp_steps=4)
    ctrl = MPCController(config, [], 0)
    ctrl.reset([0.0, 0.0, 1.0], [0.0, 0.0, 0.0], period=0)
    period = ctrl._committed.period
    for k in range(period - config.N - 3, period + 400):
        expected = config.tube(k - period + np.arange(1, config.N + 1))
        np.testing.assert_array_equal(ctrl._tube_radius(k), expected)
    assert len(ctrl._tube_at.memo) <= config.N + config.tube_ramp_steps + 1


def test_a_committed_plans_position_is_its_one_step_slice() -> None:
    plan = CommittedPlan(7, np.arange(15.0).reshape(5, 3))
    for k in range(0, 20):
        np.testing.assert_array_equal(plan.position(k), plan.at(k - 1, 1)[0])


def test_a_committed_plan_at_is_its_positions_held_at_both_ends_and_a_copy() -> None:
    positions = np.arange(15.0).reshape(5, 3)
    plan = CommittedPlan(7, positions)
    for k in range(0, 16):  # before the plan, within it, across its end and after it
        for steps in (1, 2, 4, 5, 9):
            index = np.clip(k - 7 + np.arange(1, steps + 1), 0, 4)
            got = plan.at(k, steps)
            np.testing.assert_array_equal(got, positions[index])
            got[:] = -1.0  # the caller's own array
    np.testing.assert_array_equal(plan.positions, np.arange(15.0).reshape(5, 3))


def test_broadcast_is_the_committed_plan_checked_once_then_restamped(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    checks = []
    post_init = NeighbourPlan.__post_init__

    def counted(self: NeighbourPlan) -> None:
        checks.append(self.stamp)
        post_init(self)

    monkeypatch.setattr(NeighbourPlan, "__post_init__", counted)
    ctrl = MPCController(CONFIG, [BOX], 0, CommitSchedule(3))
    position = np.array([0.0, 0.0, 1.0])
    ctrl.reset(position, [0.0, 0.0, 0.0])
    position[1] = np.nan  # the caller's array: the plan holds its own copy
    np.testing.assert_array_equal(ctrl.broadcast(-CONFIG.Ts).positions, [[0.0, 0.0, 1.0]])
    del checks[:]  # the pre-flight plan's check
    ref = np.tile([1.0, 0.0, 1.0], (CONFIG.N, 1))
    first: dict[int, NeighbourPlan] = {}  # per commit, its first message
    for k in range(12):
        t = k * CONFIG.Ts
        ctrl.step(t, [0.0, 0.0, 1.0], [0.0, 0.0, 0.0], ref)
        sent = ctrl.broadcast(t)
        c = ctrl.committed
        assert (sent.sender, sent.stamp, sent.origin) == (0, t, c.period * CONFIG.Ts)
        np.testing.assert_array_equal(sent.positions, c.positions)
        assert not sent.positions.flags.writeable  # what was checked stays as it was
        first.setdefault(c.period, sent)
    assert len(first) >= 2  # a new commit is sent as the new plan, not the old one restamped
    assert len(checks) == len(first)  # each plan checked once, when first sent
    for stamp in (float("nan"), float("inf"), "0"):
        with pytest.raises(ValueError, match=r"NeighbourPlan\.stamp must be a finite time"):
            sent.restamped(stamp)  # type: ignore[arg-type]


@pytest.mark.parametrize("commit", [True, False])
def test_a_problems_cost_terms_and_minimizer_are_the_formulas(commit: bool) -> None:
    """The compiled pass of a period's QP (kernels.qp_terms): the linear term and constant of
    cost (65), its unconstrained minimizer through H's Cholesky factor and the plain rows'
    violation there, against the formulas in NumPy."""
    config = dataclasses.replace(CONFIG, eta=2.5)  # eta != 1, so a lost factor shows
    ctrl = MPCController(config, [BOX], 0)
    ctrl.reset([0.0, 0.0, 1.0], [0.3, -0.1, 0.2])
    ref = np.linspace([0.2, 0.1, 1.1], [1.0, 0.4, 1.6], config.N)
    for k in range(4):  # a committed plan to track, and a state off the rest
        ctrl.step(k * config.Ts, [0.01 * k, 0.0, 1.0], [0.3, -0.1, 0.2], ref)
    t = 4 * config.Ts
    prob = ctrl.problem(t, [0.05, -0.01, 1.02], [0.28, -0.1, 0.21], ref, commit=commit)
    # the commit tracks the guided reference: here the reference itself (the box is not in
    # its way); the tube QP tracks the committed plan
    tracked = ref if commit else ctrl.committed.at(4, config.N)
    err = prob.free - tracked.reshape(-1)
    G = prob.model.G
    np.testing.assert_allclose(prob.lin, config.eta * G.T @ err, rtol=1e-13, atol=1e-15)
    assert prob.cost_constant == pytest.approx(config.eta * err @ err, rel=1e-13)
    H = config.eta * G.T @ G + config.rho * np.eye(prob.lin.size)
    np.testing.assert_allclose(
        prob.unconstrained, -np.linalg.solve(H, prob.lin), rtol=1e-9, atol=1e-12
    )
    assert prob.unconstrained_violation == prob.rows.violation(prob.unconstrained)
    # the minimizer: the cost's gradient vanishes there, and the cost is (65)'s
    np.testing.assert_allclose(2 * (H @ prob.unconstrained + prob.lin), 0.0, atol=1e-9)
    x = prob.unconstrained
    value = x @ H @ x + 2 * prob.lin @ x + config.eta * err @ err
    assert prob.cost(x) == pytest.approx(value, rel=1e-12)


def test_a_commits_margins_and_promises_are_those_of_its_own_state() -> None:
    """The assembler computes a state's margins and its neighbours' promised positions once
    for the commit's guidance and groups: another state (another period, another speed) gets
    its own, for the same plan too (the problems equal a fresh assembler's)."""
    ctrl = MPCController(CONFIG, [BOX], 0)
    ctrl.reset([0.0, 0.0, 1.0], [0.2, 0.0, 0.0])
    ref = np.tile([3.5, 0.0, 1.0], (CONFIG.N, 1))
    plan = NeighbourPlan(1, 0.0, np.linspace([1.0, -1.0, 1.0], [1.0, 1.0, 1.0], CONFIG.N + 1))
    for k, v in enumerate(([0.2, 0.0, 0.0], [0.9, -0.4, 0.3], [0.9, -0.4, 0.3])):
        t = 7 * k * CONFIG.Ts
        used = ctrl.problem(t, [0.0, 0.0, 1.0], v, ref, [plan])
        fresh = MPCController(CONFIG, [BOX], 0)
        fresh.reset([0.0, 0.0, 1.0], [0.2, 0.0, 0.0])
        expected = fresh.problem(t, [0.0, 0.0, 1.0], v, ref, [plan])
        assert used.groups.count == expected.groups.count > 0
        np.testing.assert_array_equal(used.groups.lower, expected.groups.lower)
        np.testing.assert_array_equal(used.groups.upper, expected.groups.upper)
        np.testing.assert_array_equal(used.lin, expected.lin)


def test_the_assembler_takes_an_n_by_3_reference_or_its_flat_form_and_names_others() -> None:
    ctrl = MPCController(CONFIG, [BOX], 0)
    ctrl.reset([0.0, 0.0, 1.0], [0.0, 0.0, 0.0])
    ref = np.tile([0.5, 0.0, 1.2], (CONFIG.N, 1))
    prob = ctrl.problem(0.0, [0.0, 0.0, 1.0], [0.0, 0.0, 0.0], ref)
    state = ctrl._estimate(0.0, [0.0, 0.0, 1.0], [0.0, 0.0, 0.0], None)
    flat = ctrl.assembler.commit_problem(state, ref.reshape(-1), [], ctrl._warm)
    np.testing.assert_array_equal(flat.lin, prob.lin)
    for bad in (ref[:2], np.zeros(3 * CONFIG.N + 1)):
        with pytest.raises(ValueError, match="the reference must hold N = 70 positions"):
            ctrl.assembler.commit_problem(state, bad, [], ctrl._warm)


def test_a_strided_measurement_is_taken() -> None:
    """Positions and velocities may be views with strides (a column of a log)."""
    ctrl = MPCController(CONFIG, [BOX], 0)
    ctrl.reset([0.0, 0.0, 1.0], [0.0, 0.0, 0.0])
    log = np.array([[0.0, 0.1], [0.0, 0.0], [1.0, 0.2]])  # columns: position, velocity
    ref = np.tile([0.5, 0.0, 1.2], (CONFIG.N, 1))
    out = ctrl.step(0.0, log[:, 0], log[:, 1], ref)
    expected = MPCController(CONFIG, [BOX], 0)
    expected.reset([0.0, 0.0, 1.0], [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(
        out.u, expected.step(0.0, log[:, 0].copy(), log[:, 1].copy(), ref).u
    )
