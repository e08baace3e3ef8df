"""Metrics against geometry and physics: clearances, contacts, tilt, summaries."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from mjformation.metrics import (
    ClearanceMeter,
    ContactMonitor,
    quaternion_tilt_deg,
    rms,
    thrust_tilt_deg,
)
from mjformation.obstacles import Box
from mjformation.world import LANDING_HEIGHT, World, build_world

BOX = Box("obstacle", np.array([1.4, 1.4, 1.4]), np.array([1.9, 2.5, 2.9]))


def _support(world: World, i: int, direction: np.ndarray) -> float:
    """Largest ``direction . p`` over vehicle i's collision geometry (m), computed
    analytically from the geom types and sizes (independent of mj_geomDistance)."""
    m, d = world.model, world.data
    best = -math.inf
    for g in world.vehicle_geom_ids(i):
        rot = d.geom_xmat[g].reshape(3, 3)
        local = rot.T @ direction  # direction in the geom frame
        size = m.geom_size[g]
        centre = float(direction @ d.geom_xpos[g])
        kind = m.geom_type[g]
        if kind == mujoco.mjtGeom.mjGEOM_BOX:
            reach = float(np.abs(local) @ size)
        elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
            reach = size[0] * math.hypot(local[0], local[1]) + size[1] * abs(local[2])
        elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
            reach = size[0] + size[1] * abs(local[2])
        else:
            raise AssertionError(f"geom type {kind} not covered by the test")
        best = max(best, centre + reach)
    return best


def _place(world: World, i: int, position: np.ndarray, quat: np.ndarray | None = None) -> None:
    a = world.vehicles[i].qpos_adr
    world.data.qpos[a : a + 3] = position
    world.data.qpos[a + 3 : a + 7] = [1.0, 0.0, 0.0, 0.0] if quat is None else quat
    mujoco.mj_forward(world.model, world.data)


@pytest.fixture(scope="module")
def world() -> World:
    return build_world([[-3.0, -3.0, 1.0], [3.0, -3.0, 1.0]], obstacles=[BOX])


@pytest.mark.parametrize("gap", [0.03, 0.2, 0.61])
def test_obstacle_clearance_equals_analytic_face_distance(world: World, gap: float) -> None:
    # Vehicle 0 faces the box's x = 1.4 face at the face centre (y, z); its +x support is
    # computed analytically, so the true distance is lower_x - support.
    _place(world, 0, np.array([0.0, 1.95, 2.15]))
    reach = _support(world, 0, np.array([1.0, 0.0, 0.0]))  # support at x = 0 placement
    _place(world, 0, np.array([BOX.lower[0] - reach - gap, 1.95, 2.15]))
    meter = ClearanceMeter(world, distmax=1.0)
    assert meter.measure().obstacle[0] == pytest.approx(gap, abs=1e-6)
    # Vehicle 1 is far from everything: its clearance is the cap.
    assert meter.measure().obstacle[1] == 1.0


def test_vehicle_clearance_equals_analytic_gap(world: World) -> None:
    _place(world, 0, np.array([0.0, -2.0, 4.0]))
    _place(world, 1, np.array([0.0, -2.0, 4.0]))
    ex = np.array([1.0, 0.0, 0.0])
    reach0 = _support(world, 0, ex)  # vehicle 0's +x extent from its CoM
    reach1 = _support(world, 1, -ex)  # vehicle 1's -x extent from its CoM
    gap = 0.137
    _place(world, 1, np.array([reach0 + reach1 + gap, -2.0, 4.0]))
    meter = ClearanceMeter(world, distmax=0.5)
    assert meter.pairs == [(0, 1)]
    assert meter.measure().vehicles[0] == pytest.approx(gap, abs=1e-6)


def test_pruned_clearance_matches_brute_force_on_random_poses(world: World) -> None:
    """The bounding-sphere pruning never changes the result (random tilted poses near the
    box and each other, including penetrations)."""
    rng = np.random.default_rng(7)
    meter = ClearanceMeter(world, distmax=0.4)
    m, d = world.model, world.data
    geoms = [world.vehicle_geom_ids(i) for i in range(2)]
    box_geom = int(world.obstacle_geom_ids[0])
    seen = []
    for _ in range(60):
        for i in range(2):
            q = rng.normal(size=4)
            _place(world, i, BOX.center + rng.uniform(-1.2, 1.2, 3), q / np.linalg.norm(q))
        got = meter.measure()
        seen.extend([*got.obstacle, *got.vehicles])
        for i in range(2):
            brute = min(
                mujoco.mj_geomDistance(m, d, int(a), box_geom, 10.0, None) for a in geoms[i]
            )
            assert got.obstacle[i] == pytest.approx(min(brute, 0.4), abs=1e-9)
        brute_v = min(
            mujoco.mj_geomDistance(m, d, int(a), int(b), 10.0, None)
            for a in geoms[0]
            for b in geoms[1]
        )
        assert got.vehicles[0] == pytest.approx(min(brute_v, 0.4), abs=1e-9)
    # The poses cover penetration, near misses and the cap.
    values = np.array(seen)
    assert (values < 0).sum() >= 10 and ((values > 0) & (values < 0.4)).sum() >= 10
    assert (values == 0.4).sum() >= 10


def test_contacts_count_events_and_skip_floor_before_takeoff() -> None:
    rest = LANDING_HEIGHT - 1e-3  # legs 1 mm into the floor, as after settling
    world = build_world([[0.0, 0.0, rest], [1.5, -1.5, rest]], [BOX])
    monitor = ContactMonitor(world, world.model.geom("floor").id)
    mujoco.mj_forward(world.model, world.data)
    assert world.data.ncon > 0  # legs on the floor
    assert monitor.update(0.0) == 0  # resting on the floor before take-off is no contact
    # Vehicle 0 climbs, then drops back onto the floor: one floor contact event.
    _place(world, 0, np.array([0.0, 0.0, 1.0]))
    assert monitor.update(0.1) == 0
    _place(world, 0, np.array([0.0, 0.0, LANDING_HEIGHT - 0.001]))
    assert monitor.update(0.2) == 1
    assert monitor.update(0.3) == 0  # still touching: the same event
    _place(world, 0, np.array([0.0, 0.0, 0.3]))
    assert monitor.update(0.35) == 0
    _place(world, 0, np.array([0.0, 0.0, LANDING_HEIGHT - 0.001]))
    assert monitor.update(0.36) == 0  # a bounce within CONTACT_DEBOUNCE: the same event
    # Vehicle 0 pushed into the box: one more event, naming the box.
    _place(world, 0, np.array([BOX.lower[0] - 0.1, 1.95, 2.15]))
    assert monitor.update(0.5) == 1
    assert monitor.count == 2
    assert (monitor.events[1].vehicle, monitor.events[1].other) == (0, "obstacle")
    # Vehicle 1 (still on the floor, never airborne) shares no event.
    assert all(e.vehicle == 0 for e in monitor.events)


def test_vehicle_vehicle_contact_is_one_event() -> None:
    world = build_world([[0.0, 0.0, 2.0], [0.35, 0.0, 2.0]], [BOX])
    monitor = ContactMonitor(world, world.model.geom("floor").id)
    mujoco.mj_forward(world.model, world.data)
    assert monitor.update(0.0) == 1  # props 0 of vehicle 0 and 2 of vehicle 1 overlap
    assert (monitor.events[0].vehicle, monitor.events[0].other) == (1, "quad0")


def test_tilt_functions() -> None:
    angle = math.radians(25.0)
    quat = np.array([math.cos(angle / 2), math.sin(angle / 2), 0.0, 0.0])
    assert float(quaternion_tilt_deg(quat)) == pytest.approx(25.0, abs=1e-9)
    assert float(quaternion_tilt_deg(3.0 * quat)) == pytest.approx(25.0, abs=1e-9)
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, quat)
    # the DCM's (3, 3) entry is cos(tilt)
    assert math.degrees(math.acos(mat[8])) == pytest.approx(25.0, abs=1e-9)
    assert thrust_tilt_deg([1.0, 0.0, 1.0]) == pytest.approx(45.0, abs=1e-12)
    assert thrust_tilt_deg([0.0, 0.0, 9.81]) == 0.0
    assert math.isnan(thrust_tilt_deg([0.0, 0.0, math.nan]))  # a broken thrust is not 0 deg


def test_rms() -> None:
    assert rms(np.array([[3.0, 4.0], [0.0, 0.0]])) == pytest.approx(math.sqrt(12.5))
    assert math.isnan(rms(np.zeros((0, 3))))


@pytest.mark.parametrize("n", [3, 8])
def test_clearances_equal_all_pairs_exactly_with_moving_obstacle(n: int) -> None:
    """The two broad-phase levels (whole vehicles, then geom pairs) never change the result:
    equal to the minimum over every geom pair, to the last bit, with a moving obstacle (its
    box is re-read each call) and vehicles crowded round the boxes."""
    moving = Box("mover", np.array([-0.3, -0.3, 0.8]), np.array([0.3, 0.3, 1.4]), [0.5, 0, 0])
    grid = [(1.0 * (k % 4) - 1.5, 1.0 * (k // 4) - 0.5, 1.5) for k in range(n)]
    world = build_world(grid, obstacles=[BOX, moving])
    meter = ClearanceMeter(world, distmax=0.6)
    m, d = world.model, world.data
    geoms = [world.vehicle_geom_ids(i) for i in range(n)]
    boxes = [int(g) for g in world.obstacle_geom_ids]
    rng = np.random.default_rng(11)
    seen, period = [], []
    for step in range(25):
        d.time = 0.1 * step
        world.move_obstacles()
        for i in range(n):
            q = rng.normal(size=4)
            a = world.vehicles[i].qpos_adr
            d.qpos[a : a + 3] = np.array(grid[i]) + rng.uniform(-0.5, 0.5, 3)
            d.qpos[a + 3 : a + 7] = q / np.linalg.norm(q)
        mujoco.mj_forward(m, d)
        got = meter.measure()

        def brute(pairs: list[tuple[int, int]]) -> float:
            return min([0.6, *(mujoco.mj_geomDistance(m, d, a, b, 0.6, None) for a, b in pairs)])

        for i in range(n):
            pairs = [(int(a), b) for a in geoms[i] for b in boxes]
            assert got.obstacle[i] == brute(pairs)
        for p, (i, j) in enumerate(meter.pairs):
            pairs = [(int(a), int(b)) for a in geoms[i] for b in geoms[j]]
            assert got.vehicles[p] == brute(pairs)
        seen.extend([*got.obstacle, *got.vehicles])
        # The closed loop's way: record each step, measure a period's steps at once.
        k = step % world.steps_per_period
        meter.record(k)
        period.append(np.concatenate([got.obstacle, got.vehicles]))
        if k == world.steps_per_period - 1 or step == 24:
            live = d.geom_xpos.copy()
            np.testing.assert_array_equal(meter.measure_recorded(k + 1), np.array(period))
            np.testing.assert_array_equal(d.geom_xpos, live)  # data left as it was
            period = []
    values = np.array(seen)
    assert (values < 0).sum() >= 5 and ((values > 0) & (values < 0.6)).sum() >= 20
    steps = world.steps_per_period
    with pytest.raises(ValueError, match=rf"measure_recorded: k must be in 0\.\.{steps}"):
        meter.measure_recorded(steps + 1)
    assert (values == 0.6).sum() >= 20


def test_no_obstacle_reports_the_cap() -> None:
    world = build_world([(0.0, 0.0, 1.0), (0.9, 0.0, 1.0)])
    got = ClearanceMeter(world, distmax=1.0).measure()
    np.testing.assert_array_equal(got.obstacle, [1.0, 1.0])
    assert 0.0 < got.vehicles[0] < 0.9


def test_quaternion_tilt_matches_the_rotation_matrix() -> None:
    rng = np.random.default_rng(3)
    quats = rng.normal(size=(200, 4)) * rng.uniform(0.2, 3.0, (200, 1))
    expected = np.empty(200)
    for k, q in enumerate(quats):
        mat = np.empty(9)
        mujoco.mju_quat2Mat(mat, q / np.linalg.norm(q))
        expected[k] = math.degrees(math.acos(np.clip(mat[8], -1.0, 1.0)))
    got = quaternion_tilt_deg(quats.reshape(50, 4, 4)).ravel()
    # Near 0 and 180 deg arccos turns the ~1e-16 rounding of R33 into up to ~1e-6 deg.
    np.testing.assert_allclose(got, expected, rtol=0, atol=2e-6)
    mid = np.abs(expected - 90.0) < 80.0
    assert mid.sum() > 150
    np.testing.assert_allclose(got[mid], expected[mid], rtol=0, atol=1e-11)
