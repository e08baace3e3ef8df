"""Mixer: exact inverse unsaturated, prioritized saturation checked against a linear program."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from mjformation.vehicle import Mixer
from mjformation.world import build_world

ARM = 0.2
K = 7.5e-7 / 3.13e-5


class One:
    """One vehicle's view of a (1-vehicle) fleet mixer: scalar F, (3,) torque, (4,) thrusts."""

    def __init__(self, fleet: Mixer) -> None:
        assert fleet.allocation.shape == (1, 4, 4)
        self.fleet = fleet
        self.allocation = fleet.allocation[0]

    def thrusts(
        self, thrust: float, torque: np.ndarray, roll_pitch_first: bool = False
    ) -> np.ndarray:
        tau = np.asarray(torque, dtype=float)[None]
        return self.fleet.thrusts(np.array([thrust]), tau, roll_pitch_first)[0]

    def wrench(self, thrusts: np.ndarray) -> tuple[float, np.ndarray]:
        f, tau = self.fleet.wrench(np.asarray(thrusts)[None])
        return float(f[0]), tau[0]


@pytest.fixture(scope="module")
def mixer() -> One:
    return One(Mixer.from_world(build_world([(0.0, 0.0, 1.0)]), 0))


def test_allocation_is_the_plus_layout(mixer: One) -> None:
    expected = np.array(
        [[1, 1, 1, 1], [0, ARM, 0, -ARM], [-ARM, 0, ARM, 0], [K, -K, K, -K]], dtype=float
    )
    np.testing.assert_allclose(mixer.allocation, expected, atol=1e-15)
    assert (mixer.fleet.thrust_min.tolist(), mixer.fleet.thrust_max.tolist()) == ([0.0], [8.0])


def test_round_trip_is_exact_unsaturated(mixer: One) -> None:
    rng = np.random.default_rng(0)
    inv = np.linalg.inv(mixer.allocation)
    checked = 0
    for _ in range(2000):
        thrust = rng.uniform(2.0, 20.0)
        torque = rng.uniform(-1.0, 1.0, 3) * [0.8, 0.8, 0.1]
        exact = inv @ np.array([thrust, *torque])
        if np.any(exact < 0.0) or np.any(exact > 8.0):
            continue  # saturated: covered below
        t = mixer.thrusts(thrust, torque)
        f, tau = mixer.wrench(t)
        assert abs(f - thrust) <= 1e-12
        np.testing.assert_allclose(tau, torque, rtol=0, atol=1e-12)
        checked += 1
    assert checked > 1000
    thrusts = rng.uniform(0.0, 8.0, (500, 4))
    for t in thrusts:
        np.testing.assert_allclose(mixer.thrusts(*mixer.wrench(t)), t, rtol=0, atol=1e-12)


def test_yaw_gives_way_first(mixer: One) -> None:
    thrust, torque = 9.81, np.array([0.3, -0.2, 0.5])
    t = mixer.thrusts(thrust, torque)
    f, tau = mixer.wrench(t)
    assert np.all(t >= 0.0) and np.all(t <= 8.0)
    assert abs(f - thrust) <= 1e-12
    np.testing.assert_allclose(tau[:2], torque[:2], atol=1e-12)
    assert 0.0 < tau[2] < torque[2]
    # The largest yaw torque that keeps F and roll/pitch: some rotor sits at a limit.
    assert np.isclose(t, 0.0, atol=1e-12).any() or np.isclose(t, 8.0, atol=1e-12).any()
    best = linprog(
        c=[-1.0],
        A_ub=np.vstack([_yaw_col(mixer), -_yaw_col(mixer)]),
        b_ub=np.concatenate([8.0 - _base(mixer, thrust, torque), _base(mixer, thrust, torque)]),
        bounds=[(None, None)],
    )
    assert tau[2] == pytest.approx(best.x[0], abs=1e-9)


def _yaw_col(mixer: One) -> np.ndarray:
    return np.linalg.inv(mixer.allocation)[:, 3:4]


def _base(mixer: One, thrust: float, torque: np.ndarray) -> np.ndarray:
    return np.linalg.inv(mixer.allocation) @ np.array([thrust, torque[0], torque[1], 0.0])


@pytest.mark.parametrize(
    ("thrust", "torque"),
    [(9.81, [2.0, 1.0, 0.2]), (9.81, [0.0, -3.0, 0.0]), (20.0, [1.5, 1.5, -0.3]), (2.0, [1, 0, 0])],
)
def test_roll_pitch_scaled_keeping_thrust_and_direction(
    mixer: One, thrust: float, torque: list[float]
) -> None:
    tau_req = np.asarray(torque, dtype=float)
    t = mixer.thrusts(thrust, tau_req)
    f, tau = mixer.wrench(t)
    assert np.all(t >= 0.0) and np.all(t <= 8.0)
    assert abs(f - thrust) <= 1e-12
    scale = np.linalg.norm(tau[:2]) / np.linalg.norm(tau_req[:2])
    assert scale < 1.0
    np.testing.assert_allclose(tau[:2], scale * tau_req[:2], atol=1e-12)
    # The scale is the largest possible for any yaw torque: LP over (alpha, s), maximize alpha.
    inv = np.linalg.inv(mixer.allocation)
    base = inv[:, 0] * thrust
    cols = np.column_stack([inv[:, 1:3] @ tau_req[:2], inv[:, 3]])
    best = linprog(
        c=[-1.0, 0.0],
        A_ub=np.vstack([cols, -cols]),
        b_ub=np.concatenate([8.0 - base, base]),
        bounds=[(0, 1), (None, None)],
    )
    assert scale == pytest.approx(best.x[0], abs=1e-9)


def _nearest_fitting_thrust(mixer: One, thrust: float, torque: np.ndarray) -> float | None:
    """LP: the total thrust nearest ``thrust`` at which the full roll/pitch ``torque`` and some
    yaw torque keep every rotor in [0, 8] N; None when no thrust lets it fit."""
    inv = np.linalg.inv(mixer.allocation)
    rp = inv[:, 1:3] @ torque[:2]
    cols = np.column_stack([inv[:, 0], inv[:, 3], np.zeros(4)])  # over (f, s, d), d >= |f - F|
    rows = np.vstack([cols, -cols, [1.0, 0.0, -1.0], [-1.0, 0.0, -1.0]])
    bound = np.concatenate([8.0 - rp, rp, [thrust, -thrust]])
    best = linprog(c=[0.0, 0.0, 1.0], A_ub=rows, b_ub=bound, bounds=[(None, None)] * 3)
    return float(best.x[0]) if best.status == 0 else None


@pytest.mark.parametrize(
    ("thrust", "torque"),
    [(3.0, [0.6, 0.3, 0.2]), (2.0, [1, 0, 0]), (30.0, [1.0, -1.0, 0.0]), (40.0, [0.5, 0.5, 0.1])],
)
def test_roll_pitch_first_keeps_the_torque_whole_by_moving_the_thrust(
    mixer: One, thrust: float, torque: list[float]
) -> None:
    """Roll/pitch first: the thrust moves to the nearest value at which the rotors make the
    whole roll/pitch torque (an LP says which); thrust first scales the torque instead."""
    tau_req = np.asarray(torque, dtype=float)
    first = mixer.thrusts(thrust, tau_req, roll_pitch_first=True)
    f, tau = mixer.wrench(first)
    assert np.all(first >= 0.0) and np.all(first <= 8.0)
    np.testing.assert_allclose(tau[:2], tau_req[:2], atol=1e-12)
    nearest = _nearest_fitting_thrust(mixer, thrust, tau_req)
    assert nearest is not None and f == pytest.approx(nearest, abs=1e-9)
    _, scaled = mixer.wrench(mixer.thrusts(thrust, tau_req))
    assert np.linalg.norm(scaled[:2]) < np.linalg.norm(tau_req[:2]) - 1e-6


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-5.0, 40.0),
    st.lists(st.floats(-5.0, 5.0), min_size=3, max_size=3),
)
def test_roll_pitch_first_within_limits_at_the_nearest_thrust(
    mixer: One, thrust: float, torque: list[float]
) -> None:
    """Any wrench: the rotors stay within limits; when some thrust allows the whole roll/pitch
    torque, it is kept at the thrust nearest the request; else it is scaled, direction kept,
    by no less than thrust first would."""
    tau_req = np.asarray(torque)
    t = mixer.thrusts(thrust, tau_req, roll_pitch_first=True)
    assert np.all(np.isfinite(t)) and np.all(t >= 0.0) and np.all(t <= 8.0)
    f, tau = mixer.wrench(t)
    nearest = _nearest_fitting_thrust(mixer, thrust, tau_req)
    if nearest is not None:
        np.testing.assert_allclose(tau[:2], tau_req[:2], atol=1e-9)
        assert f == pytest.approx(nearest, abs=1e-9)
    elif np.linalg.norm(tau_req[:2]) > 0.0:
        _, plain = mixer.wrench(mixer.thrusts(thrust, tau_req))
        assert np.linalg.norm(tau[:2]) >= np.linalg.norm(plain[:2]) - 1e-9


@pytest.mark.parametrize(("thrust", "expected"), [(40.0, 32.0), (-3.0, 0.0)])
def test_thrust_beyond_the_rotors_is_clamped(mixer: One, thrust: float, expected: float) -> None:
    t = mixer.thrusts(thrust, np.array([0.5, 0.5, 0.1]))
    f, _ = mixer.wrench(t)
    assert f == pytest.approx(expected, abs=1e-12)


@settings(max_examples=300, deadline=None)
@given(
    st.floats(-5.0, 40.0),
    st.lists(st.floats(-5.0, 5.0), min_size=3, max_size=3),
)
def test_outputs_always_within_rotor_limits(mixer: One, thrust: float, torque: list[float]) -> None:
    t = mixer.thrusts(thrust, np.asarray(torque))
    assert np.all(np.isfinite(t))
    assert np.all(t >= 0.0) and np.all(t <= 8.0)
    f, _ = mixer.wrench(t)
    assert f == pytest.approx(min(max(thrust, 0.0), 32.0), abs=1e-9)


def _saturated_numpy(mixer: Mixer, w: np.ndarray, first: np.ndarray) -> np.ndarray:
    """The prioritized saturation of every vehicle for its wrench ``w`` (n, 4), roll/pitch
    before thrust where ``first`` (n,), in NumPy: the formulation the compiled kernel
    replaced, kept as the reference for its bits."""
    inv, lo, hi = mixer.inverse, mixer.thrust_min[:, None], mixer.thrust_max[:, None]
    share = inv[:, :, 0]
    t_low, t_high = (lo / share).max(axis=1), (hi / share).min(axis=1)
    f = np.minimum(np.maximum(w[:, 0], t_low), t_high)
    rp = (inv[:, :, 1:3] @ w[:, 1:3, None])[:, :, 0]
    yaw = inv[:, :, 3]
    lo_s, hi_s = (lo - rp) / yaw, (hi - rp) / yaw
    a, c = np.where(yaw < 0.0, hi_s, lo_s), np.where(yaw < 0.0, lo_s, hi_s)
    b = -share / yaw
    slope = b[:, :, None] - b[:, None, :]  # pairs (j, k)
    room = c[:, None, :] - a[:, :, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = room / slope
    f_high = np.where(slope > 0.0, ratio, np.inf).min(axis=(1, 2))
    f_low = np.where(slope < 0.0, ratio, -np.inf).max(axis=(1, 2))
    fits = ~np.any((slope == 0.0) & (room < 0.0), axis=(1, 2)) & (f_low <= f_high)
    moved = np.where(fits, np.minimum(np.maximum(w[:, 0], f_low), f_high), 0.5 * (t_low + t_high))
    f = np.where(first, moved, f)
    base = share * f[:, None]
    p_a, p_b = (lo - base) / yaw, (hi - base) / yaw
    q = -rp / yaw
    p_lo, p_hi = np.where(yaw < 0.0, p_b, p_a), np.where(yaw < 0.0, p_a, p_b)
    gap = p_hi[:, None, :] - p_lo[:, :, None]
    slope = q[:, :, None] - q[:, None, :]
    limiting = gap < slope
    ratio = np.divide(gap, slope, out=np.ones(gap.shape), where=limiting)
    alpha = np.maximum(0.0, ratio.min(axis=(1, 2)))[:, None]
    s_lo = (p_lo + alpha * q).max(axis=1)
    s_hi = (p_hi + alpha * q).min(axis=1)
    s = np.minimum(np.maximum(w[:, 3], s_lo), s_hi)[:, None]
    return np.minimum(np.maximum(base + alpha * rp + s * yaw, lo), hi)


@pytest.mark.parametrize("layout", ["plus", "random"])
def test_compiled_saturation_is_the_numpy_formulation_bit_for_bit(layout: str) -> None:
    rng = np.random.default_rng(7)
    n = 4000
    if layout == "plus":
        one = Mixer.from_world(build_world([(0.0, 0.0, 1.0)]), 0)
        allocation = np.repeat(one.allocation, n, axis=0)
    else:  # rotors at random angles and arms, alternating spin: X, + and skewed layouts
        angle = rng.uniform(0.0, 2.0 * np.pi, (n, 1)) + np.arange(4) * np.pi / 2
        arm = rng.uniform(0.1, 0.3, (n, 1))
        allocation = np.stack(
            [
                np.ones((n, 4)),
                arm * np.sin(angle),
                -arm * np.cos(angle),
                rng.uniform(0.005, 0.05, (n, 1)) * np.array([1.0, -1.0, 1.0, -1.0]),
            ],
            axis=1,
        )
    mixer = Mixer(allocation=allocation, thrust_min=0.0, thrust_max=8.0)
    scale = rng.choice([0.01, 0.3, 3.0], (n, 1))
    w = np.column_stack(
        [rng.uniform(-5.0, 40.0, n), rng.normal(0.0, 1.0, (n, 2)) * scale, rng.normal(0, 0.2, n)]
    )
    first = rng.random(n) < 0.5
    got = mixer.saturate(w, np.zeros((n, 4)), np.zeros(n, dtype=bool), first)
    want = _saturated_numpy(mixer, w, first)
    assert np.array_equal(got.view(np.int64), want.view(np.int64))  # every bit, zeros' signs too
    w[::7, 1] = np.nan  # a nan wrench gives nan thrusts (the inner loop then refuses them)
    assert np.isnan(mixer.saturate(w, np.zeros((n, 4)), np.zeros(n, dtype=bool))[::7]).all()


def test_saturate_refuses_arrays_that_do_not_fit_the_fleet(mixer: One) -> None:
    fleet = mixer.fleet  # one vehicle
    for wrench, out, inside in (
        (np.zeros((3, 4)), np.zeros((3, 4)), np.zeros(3, dtype=bool)),
        (np.zeros((1, 2)), np.zeros((1, 4)), np.zeros(1, dtype=bool)),
        (np.zeros((1, 4)), np.zeros((1, 4), dtype=int), np.zeros(1, dtype=bool)),
        (np.zeros((1, 4)), np.zeros((1, 4)), np.zeros(2, dtype=bool)),
    ):
        with pytest.raises(ValueError, match=r"Mixer.saturate: wrench and out must be \(1, 4\)"):
            fleet.saturate(wrench, out, inside)
