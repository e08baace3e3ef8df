"""The compiled numerics of a control period (mjformation/mpc/kernels.py) against their
definitions: the reachable boxes against inputs at the polytope's extremes and random ones
inside, the plain rows against the rows written out in NumPy, the polytope projection against
its boundary."""

from __future__ import annotations

import numpy as np
import pytest

from mjformation import compiled
from mjformation.mpc import kernels
from mjformation.mpc.config import MPCConfig
from mjformation.mpc.constraints import ThrustPolytope, slew_bounds, thrust_matrix
from mjformation.mpc.model import PredictionModel, incremental_state

Array = np.ndarray

MODEL = PredictionModel.build(0.02, 70, 5, 45)
POLY = ThrustPolytope.build(1.0, 9.81, 30.0, 2.0, 20.0, 8)
PREVIOUS = np.array([0, 3, 6, 9], dtype=np.int64)
STEPS = np.array([3, 6, 9, 70], dtype=np.int64)


def _state(seed: int, max_speed: float = 1.5) -> tuple[tuple[Array, ...], tuple[Array, ...]]:
    """Random arguments of period_state and its outputs."""
    rng = np.random.default_rng(seed)
    p, v = rng.uniform(-2, 2, 3), rng.uniform(-1, 1, 3)
    p_prev, v_prev = p - 0.02 * v + rng.normal(0, 1e-3, 3), v + rng.normal(0, 0.05, 3)
    u_prev = rng.uniform(0.3, 0.7) * (POLY.u_lower + POLY.u_upper)
    r_min, r_max = np.array([-1.5, -1.5, 0.2]), np.array([1.5, 1.5, 3.0])
    args = (p, v, p_prev, v_prev, MODEL.Phi, MODEL.reach_gain, POLY.u_lower, POLY.u_upper)
    more = (u_prev, r_min, r_max, 0.02, max_speed, PREVIOUS, STEPS)
    return args + more, kernels.period_state(*args, *more)


@pytest.mark.parametrize("seed", range(5))
def test_period_state_is_the_models_state(seed: int) -> None:
    args, out = _state(seed)
    p, v, p_prev, v_prev = args[:4]
    xi, free, _, _, r_min, r_max, free_velocity = out[:7]
    np.testing.assert_array_equal(xi, incremental_state(p, v, p_prev, v_prev))
    np.testing.assert_allclose(free, MODEL.Phi @ xi, rtol=0, atol=1e-14)
    # u held at u(k-1): v(k+j) = v + j dv(k), the model's free velocity
    steps = np.arange(1, MODEL.N + 1)[:, None]
    np.testing.assert_allclose(free_velocity, (v + steps * xi[1:6:2]).ravel(), rtol=0, atol=1e-14)
    np.testing.assert_array_equal(r_min, np.minimum([-1.5, -1.5, 0.2], p))
    np.testing.assert_array_equal(r_max, np.maximum([1.5, 1.5, 3.0], p))


@pytest.mark.parametrize("seed", range(5))
def test_reach_boxes_hold_every_input_in_the_thrust_box_and_are_attained(seed: int) -> None:
    """Positions and velocities of random inputs within the polytope's bounding box stay
    within the boxes; all inputs at the lower (upper) corner attain them."""
    args, out = _state(seed)
    u_prev = args[8]
    _, free, reach_lo, reach_hi, _, _, free_velocity, v_lo, v_hi, _ = out
    rng = np.random.default_rng(100 + seed)
    m = MODEL.moves.size
    for corner, lo_or_hi in ((POLY.u_lower, 0), (POLY.u_upper, 1)):
        dU = np.zeros(3 * m)
        dU[:3] = corner - u_prev  # every later input equal: the corner held
        y = (MODEL.G @ dU + free).reshape(-1, 3)
        vel = (MODEL.Gv @ dU + free_velocity).reshape(-1, 3)
        np.testing.assert_allclose(y, (reach_lo, reach_hi)[lo_or_hi], rtol=0, atol=1e-12)
        np.testing.assert_allclose(vel, (v_lo, v_hi)[lo_or_hi], rtol=0, atol=1e-12)
    for _ in range(50):
        U = rng.uniform(POLY.u_lower, POLY.u_upper, (m, 3))
        dU = np.diff(np.vstack([u_prev, U]), axis=0).ravel()
        y = (MODEL.G @ dU + free).reshape(-1, 3)
        vel = (MODEL.Gv @ dU + free_velocity).reshape(-1, 3)
        assert np.all(y >= reach_lo - 1e-12) and np.all(y <= reach_hi + 1e-12)
        assert np.all(vel >= v_lo - 1e-12) and np.all(vel <= v_hi + 1e-12)


@pytest.mark.parametrize("max_speed", [0.5, 1.5, 100.0])
def test_segment_speed_is_the_largest_bound_on_each_segment_both_ends_included(
    max_speed: float,
) -> None:
    args, out = _state(3, max_speed)
    v = args[1]
    v_lo, v_hi, segment = out[7], out[8], out[9]
    bound = np.minimum(np.vstack([np.abs(v), np.maximum(-v_lo, v_hi)]), max_speed)
    for s, (first, last) in enumerate(zip(PREVIOUS, STEPS, strict=True)):
        np.testing.assert_array_equal(segment[s], bound[first : last + 1].max(axis=0))


def _reference_rows(
    out: tuple[Array, ...], u_prev: Array, prune: bool, max_speed: float, tube: tuple | None
) -> tuple[Array, Array, Array]:
    """The plain rows written out block by block in NumPy (constraints.py's docstring)."""
    _, free, reach_lo, reach_hi, r_min, r_max, free_velocity, v_lo, v_hi, _ = out
    slew = slew_bounds(MODEL, 0.5)
    blocks = [(np.eye(slew.size), -slew, slew)]
    matrix = thrust_matrix(POLY, MODEL)
    room = np.tile(POLY.h - POLY.H @ u_prev, matrix.shape[0] // POLY.h.size)
    blocks.append((matrix, np.full(room.size, -np.inf), room))
    need = (reach_lo < r_min) | (reach_hi > r_max) if prune else np.ones_like(reach_lo, bool)
    idx = np.flatnonzero(need)
    blocks.append((MODEL.G[idx], r_min[idx % 3] - free[idx], r_max[idx % 3] - free[idx]))
    idx = np.flatnonzero((v_hi > max_speed) | (v_lo < -max_speed))
    F = free_velocity[idx]
    blocks.append((MODEL.Gv[idx], -max_speed - F, max_speed - F))
    if tube is None:
        F = free_velocity[-3:]
        blocks.append((MODEL.Gv[-3:], -F, -F))
    else:
        c, r = tube[0].ravel() - free, np.repeat(tube[1], 3)
        blocks.append((MODEL.G, c - r, c + r))
    return tuple(np.concatenate(part) for part in zip(*blocks, strict=True))  # type: ignore[return-value]


@pytest.mark.parametrize("prune", [True, False])
@pytest.mark.parametrize("is_tube", [True, False])
def test_plain_rows_are_the_documented_blocks(prune: bool, is_tube: bool) -> None:
    args, out = _state(1, 1.0)
    u_prev = args[8]
    rng = np.random.default_rng(4)
    promised = out[1].reshape(-1, 3) + rng.normal(0, 0.01, (MODEL.N, 3))
    radius = np.linspace(0.01, 0.05, MODEL.N)
    tube = (promised, radius) if is_tube else None
    A, lower, upper = kernels.plain_rows(
        slew_bounds(MODEL, 0.5),
        thrust_matrix(POLY, MODEL),
        POLY.H,
        POLY.h,
        u_prev,
        MODEL.G,
        MODEL.Gv,
        out[1],
        out[6],
        out[4],
        out[5],
        out[2],
        out[3],
        out[7],
        out[8],
        prune,
        1.0,
        promised if is_tube else np.zeros((0, 3)),
        radius if is_tube else np.zeros(0),
        is_tube,
    )
    ref_A, ref_l, ref_u = _reference_rows(out, u_prev, prune, 1.0, tube)
    np.testing.assert_array_equal(A, ref_A)
    np.testing.assert_allclose(lower, ref_l, rtol=1e-15, atol=1e-13)  # BLAS's H u: any order
    np.testing.assert_allclose(upper, ref_u, rtol=1e-15, atol=1e-13)
    if prune:  # some arena rows are left out, and only those that cannot bind
        assert A.shape[0] < _reference_rows(out, u_prev, False, 1.0, tube)[0].shape[0]


def test_row_violation_is_the_largest_and_nan_violates() -> None:
    rng = np.random.default_rng(2)
    A = rng.normal(size=(40, 15))
    x = rng.normal(size=15)
    ax = A @ x
    lower, upper = ax - rng.uniform(-0.1, 1, 40), ax + rng.uniform(-0.1, 1, 40)
    expected = max(0.0, float(np.max(np.maximum(lower - ax, ax - upper))))
    assert kernels.row_violation(A, lower, upper, x) == pytest.approx(expected, abs=1e-14)
    assert kernels.row_violation(A, ax - 1, ax + 1, x) == 0.0
    for bad in ("lower", "upper", "x"):  # a nan anywhere in a row violates it
        args = {"lower": lower.copy(), "upper": upper.copy(), "x": x.copy()}
        args[bad][3] = np.nan
        assert kernels.row_violation(A, args["lower"], args["upper"], args["x"]) == np.inf


def test_toward_keeps_inside_targets_and_stops_on_the_boundary() -> None:
    rng = np.random.default_rng(5)
    inside = np.zeros(3)
    for _ in range(200):
        target = rng.normal(0, 8, 3)
        out = POLY.toward(inside, target)
        worst = float(np.max(POLY.H @ target - POLY.h))
        if worst <= 0:
            np.testing.assert_array_equal(out, target)
        else:
            assert abs(float(np.max(POLY.H @ out - POLY.h))) < 1e-9
            s = out / target  # on the segment from 0: one common fraction
            np.testing.assert_allclose(s, s[0], rtol=1e-9)
            assert 0 <= s[0] < 1


def test_trajectory_starts_at_the_position_now_and_is_the_model_prediction() -> None:
    rng = np.random.default_rng(6)
    xi, dU = rng.normal(size=9), rng.normal(size=MODEL.n_inputs)
    path = MODEL.trajectory(xi, dU)
    assert path.shape == (MODEL.N + 1, 3)
    np.testing.assert_array_equal(path[0], xi[6:])
    np.testing.assert_allclose(path[1:].ravel(), MODEL.G @ dU + MODEL.Phi @ xi, atol=1e-14)
    ints = MODEL.trajectory(np.arange(9), np.zeros(MODEL.n_inputs, dtype=int))  # any dtype
    np.testing.assert_allclose(ints[1:].ravel(), MODEL.Phi @ np.arange(9.0), atol=1e-12)


def test_plan_numbers_are_the_projection_the_flown_increments_their_path_and_cost() -> None:
    rng = np.random.default_rng(8)
    n = MODEL.n_inputs
    root = rng.normal(size=(n, n))
    hessian = root @ root.T + np.eye(n)
    for scale in (0.1, 40.0):  # inside the polytope, and far beyond it (pulled back)
        u_prev, dU = rng.uniform(-1, 1, 3), rng.normal(0, scale, n)
        xi, lin, constant = rng.normal(size=9), rng.normal(size=n), float(rng.random())
        H, h = np.ascontiguousarray(POLY.H), np.ascontiguousarray(POLY.h)
        u, flown, path, cost = kernels.plan_numbers(
            H, h, u_prev, dU, MODEL.G, MODEL.Phi, xi, hessian, lin, constant
        )
        np.testing.assert_array_equal(u, POLY.toward(np.zeros(3), u_prev + dU[:3]))
        assert (scale > 1.0) == (not np.array_equal(u, u_prev + dU[:3]))
        np.testing.assert_array_equal(flown, np.concatenate([u - u_prev, dU[3:]]))
        np.testing.assert_array_equal(path, MODEL.trajectory(xi, flown))
        expected = flown @ hessian @ flown + 2.0 * lin @ flown + constant
        # bit-equal where NumPy's and SciPy's BLAS agree (here); 1e-14 holds on any BLAS
        assert cost == pytest.approx(expected, rel=1e-14, abs=1e-14)


def test_the_exact_sensor_disturbance_is_the_low_passed_bounded_inference() -> None:
    rng = np.random.default_rng(9)
    for bound in (np.inf, 0.5):
        v, v_prev, applied, previous = (rng.normal(0, 1, 3) for _ in range(4))
        gain = 0.02 / (0.1 + 0.02)
        inferred = (v - v_prev) / 0.02 - applied
        expected = np.minimum(np.maximum(previous + gain * (inferred - previous), -bound), bound)
        got = kernels.exact_disturbance(v, v_prev, applied, previous, 0.02, gain, bound)
        assert np.array_equal(got.view(np.int64), expected.view(np.int64))  # every bit
        assert bound == np.inf or np.abs(got).max() == bound  # the bound binds at 0.5
    v[1] = np.nan  # nan stays nan (np.maximum's), so a broken measurement shows
    assert np.isnan(kernels.exact_disturbance(v, v_prev, applied, previous, 0.02, 0.1, 0.5)[1])


def test_the_constrained_segments_are_int64_and_tile_the_horizon() -> None:
    """The segments the kernel takes: int64 (its signature), from step 0 to N, each starting
    where the last ended."""
    from mjformation.mpc.controller import MPCController

    ctrl = MPCController(MPCConfig(), [], 0)
    previous, steps = ctrl.assembler.segments
    assert previous.dtype == np.int64 and steps.dtype == np.int64
    assert steps[-1] == ctrl.config.N and previous[0] == 0
    np.testing.assert_array_equal(previous[1:], steps[:-1])


@pytest.mark.parametrize("prune", [True, False])
def test_exclusion_groups_are_the_documented_big_m_and_pruning(prune: bool) -> None:
    """Random boxes round the reachable boxes (some out of reach, some always held, some
    with unsatisfiable faces): the kept groups, big-M and active faces equal the NumPy
    write-out of the rule in ``constraints.exclusion_groups``'s docstring."""
    from mjformation.mpc.constraints import BIG_M_PAD, exclusion_groups

    rng = np.random.default_rng(8)
    n_steps, g = 20, 400
    reach_lo = rng.uniform(-1.0, 0.0, (n_steps, 3))
    reach_hi = reach_lo + rng.uniform(0.1, 1.5, (n_steps, 3))
    r_min, r_max = np.array([-0.8, -0.9, -0.5]), np.array([0.9, 0.7, 0.6])
    steps = rng.integers(1, n_steps + 1, g).astype(np.int64)
    centre = rng.uniform(-1.5, 1.5, (g, 3))
    half = rng.uniform(0.01, 1.2, (g, 3))
    lower, upper = centre - half, centre + half
    tie = np.arange(0, g, 10)  # faces exactly at the reach: satisfiable (ties count)
    lower[tie, 0] = np.maximum(r_min[0], reach_lo[steps[tie] - 1, 0])
    upper[tie, 1] = np.minimum(r_max[1], reach_hi[steps[tie] - 1, 1])
    key = rng.integers(0, 100, (g, 3)).astype(np.int64)
    got = exclusion_groups(key, steps, lower, upper, r_min, r_max, reach_lo, reach_hi, prune)
    lo = np.maximum(r_min, reach_lo[steps - 1])
    hi = np.minimum(r_max, reach_hi[steps - 1])
    need = np.concatenate([upper - lo, hi - lower], axis=1)
    possible = np.concatenate([hi >= upper, lo <= lower], axis=1)
    satisfiable = possible.any(axis=1)
    keep = np.all(need > 0.0, axis=1) if prune else np.ones(g, bool)
    active = np.where(satisfiable[:, None], possible, True) if prune else np.ones((g, 6), bool)
    assert 0 < keep.sum() < g or not prune  # the draw exercises the pruning
    assert (~satisfiable[keep]).any() and (~possible[keep]).any()
    np.testing.assert_array_equal(got.steps, steps[keep])
    np.testing.assert_array_equal(got.lower, lower[keep])
    np.testing.assert_array_equal(got.upper, upper[keep])
    np.testing.assert_array_equal(got.key, key[keep])
    np.testing.assert_array_equal(got.big_m, np.maximum(need[keep], 0.0) + BIG_M_PAD)
    np.testing.assert_array_equal(got.active, active[keep])
    np.testing.assert_array_equal(got.satisfiable, satisfiable[keep])


def test_a_neighbours_promise_is_the_configs_at_every_age() -> None:
    from mjformation.mpc.controller import MPCController

    ctrl = MPCController(MPCConfig(tube_ramp_steps=7), [], 0)
    assembler, config = ctrl.assembler, ctrl.config
    steps = assembler.segments[1]
    for age in range(-config.N - 4, 40):
        expected = config.promise(age + steps)[:, None]
        np.testing.assert_array_equal(assembler._promise_after(age), expected)
    assert len(assembler._promise_after.memo) <= config.N + config.tube_ramp_steps + 1


def test_disjunctive_parts_split_single_faces_from_disjunctions_and_place_the_hints() -> None:
    """Random active faces (one, several or all six per group) and guesses (unknown, an
    inactive face, an active one): the NumPy write-out of the split, face for face."""
    rng = np.random.default_rng(9)
    g, n, m = 300, 6, 11
    active = rng.random((g, 6)) < rng.choice([0.1, 0.5, 1.0], g)[:, None]
    active[~active.any(axis=1), rng.integers(0, 6)] = True
    guess = rng.integers(-1, 6, g).astype(np.int64)
    a, lo, big_m = rng.normal(size=(g, 6, n)), rng.normal(size=(g, 6)), rng.uniform(1, 5, (g, 6))
    A, lower, upper = rng.normal(size=(m, n)), rng.normal(size=m), rng.normal(size=m) + 3
    out = kernels.disjunctive_parts(A, lower, upper, active, a, lo, big_m, guess)
    plain, plain_l, plain_u, F, face_l, face_m, disjunction, group, face, hint = out
    count = active.sum(axis=1)
    one, multi = np.flatnonzero(count == 1), np.flatnonzero(count > 1)
    one_face = np.argmax(active[one], axis=1)
    mg, mf = np.nonzero(active[multi])
    assert one.size and multi.size and (count == 6).any()
    np.testing.assert_array_equal(plain, np.vstack([A, a[one, one_face]]))
    np.testing.assert_array_equal(plain_l, np.concatenate([lower, lo[one, one_face]]))
    np.testing.assert_array_equal(plain_u, np.concatenate([upper, np.full(one.size, np.inf)]))
    np.testing.assert_array_equal(F, a[multi[mg], mf])
    np.testing.assert_array_equal(face_l, lo[multi[mg], mf])
    np.testing.assert_array_equal(face_m, big_m[multi[mg], mf])
    np.testing.assert_array_equal(disjunction, mg)
    np.testing.assert_array_equal(group, multi[mg])
    np.testing.assert_array_equal(face, mf)
    for k, i in enumerate(multi):
        faces = np.flatnonzero(active[i]).tolist()
        assert hint[k] == (faces.index(guess[i]) if guess[i] in faces else -1)
    assert (hint >= 0).any() and (hint == -1).any()


def test_the_compiled_helpers_take_any_array_like_layout_and_name_bad_shapes() -> None:
    """Lists, Fortran-ordered and strided arrays give the NumPy write-out's answers; shapes
    that do not fit are refused by name (the kernels do not bounds-check)."""
    from mjformation.mpc.constraints import Rows

    rng = np.random.default_rng(10)
    fortran = ThrustPolytope(np.asfortranarray(POLY.H), POLY.h, POLY.u_lower, POLY.u_upper)
    for _ in range(50):
        target = rng.normal(0, 8, 3)
        rate = POLY.H @ target
        limits = POLY.h[rate > 0] / rate[rate > 0]
        s = min(1.0, float(np.min(limits, initial=1.0)))
        np.testing.assert_array_equal(fortran.toward([0, 0, 0], list(target)), max(s, 0.0) * target)
    A = np.asfortranarray(rng.normal(size=(20, 6)))
    x = np.arange(12.0)[::2]  # strided
    rows = Rows(A, list(np.full(20, -1.0)), np.full(20, 1.0))
    ax = np.ascontiguousarray(A) @ np.ascontiguousarray(x)
    expected = max(0.0, float(np.max(np.maximum(-1.0 - ax, ax - 1.0))))
    assert rows.violation(x) == pytest.approx(expected, abs=1e-12)
    with pytest.raises(ValueError, match=r"Rows\.violation: need A"):
        Rows(A, np.zeros(2), np.zeros(2)).violation(x)
    with pytest.raises(ValueError, match=r"Rows\.violation: need A"):
        rows.violation(x[:3])


def test_a_tube_problem_names_a_misshapen_tube() -> None:
    from mjformation.mpc.controller import MPCController

    ctrl = MPCController(MPCConfig(N=12, M=3, brake_periods=None), [], 0)
    ctrl.reset([0.0, 0.0, 1.0], [0.0, 0.0, 0.0])
    state = ctrl._estimate(0.0, [0.0, 0.0, 1.0], [0.0, 0.0, 0.0], None)
    promised = np.tile([0.0, 0.0, 1.0], (12, 1))
    ok = ctrl.assembler.tube_problem(state, promised, list(np.full(12, 0.01)), ctrl._warm)
    assert ok.rows.A.shape[0] > 36  # the tube's 3N rows and more
    with pytest.raises(ValueError, match=r"radius \(12,\)"):
        ctrl.assembler.tube_problem(state, promised, np.full(3, 0.01), ctrl._warm)


def test_exclusion_groups_refuse_steps_outside_the_horizon_by_name() -> None:
    from mjformation.mpc.constraints import exclusion_groups

    box = np.zeros((1, 3)), np.ones((1, 3))
    reach = -np.ones((4, 3)), np.ones((4, 3))
    arena = -np.full(3, 2.0), np.full(3, 2.0)
    for step in (0, 5):
        with pytest.raises(ValueError, match=r"steps must be prediction steps 1\.\.4"):
            exclusion_groups(np.zeros((1, 3)), [step], *box, *arena, *reach, True)
    groups = exclusion_groups([[0, 0, 1]], [4], *box, *arena, *reach, True)  # lists accepted
    assert groups.count == 1 and groups.steps.dtype == np.int64
    with pytest.raises(ValueError, match="key, lower and upper must be"):
        exclusion_groups(np.zeros((2, 3)), [1, 2], *box, *arena, *reach, True)
    with pytest.raises(ValueError, match="r_min and r_max must be"):
        exclusion_groups(np.zeros((1, 3)), [1], *box, np.zeros(1), np.ones(1), *reach, True)
    with pytest.raises(ValueError, match="reach_lo and reach_hi must be"):
        exclusion_groups(np.zeros((1, 3)), [1], *box, *arena, reach[0], reach[1][:2], True)


def test_the_kernels_min_and_max_are_numpys_on_ties_signed_zeros_and_nan() -> None:
    pairs = [(0.0, -0.0), (-0.0, 0.0), (np.nan, 1.0), (1.0, np.nan), (2.0, 3.0), (3.0, 2.0)]
    for a, b in pairs:
        for ours, theirs in ((compiled.maximum, np.maximum), (compiled.minimum, np.minimum)):
            got, want = ours(a, b), float(theirs(a, b))
            assert np.isnan(got) == np.isnan(want)
            if not np.isnan(want):
                assert got == want and np.signbit(got) == np.signbit(want)
