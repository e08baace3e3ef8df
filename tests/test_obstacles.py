"""Box obstacles: the swept path of a moving box (:meth:`Box.sweep`), against dense sampling."""

from __future__ import annotations

import numpy as np
import pytest

from mjformation.obstacles import SWEEP_STEP, Box

R_MIN, R_MAX = np.array([-4.0, -4.0, 0.0]), np.array([4.0, 4.0, 6.0])


def inside_any(points: np.ndarray, lowers: np.ndarray, uppers: np.ndarray) -> np.ndarray:
    """(m,) whether each point (m, 3) lies in some closed box of ``[lowers, uppers]``."""
    return np.any(
        np.all((points[:, None] >= lowers - 1e-12) & (points[:, None] <= uppers + 1e-12), -1), 1
    )


@pytest.mark.parametrize("seed", range(20))
def test_sweep_covers_the_box_wherever_it_goes_inside_the_arena(seed: int) -> None:
    rng = np.random.default_rng(seed)
    centre, half = rng.uniform(-3.0, 3.0, 3), rng.uniform(0.1, 0.6, 3)
    centre[2] = 2.0
    velocity = np.append(rng.uniform(-0.5, 0.5, 2), 0.0)
    box = Box("b", centre - half, centre + half, velocity)
    t_from = rng.uniform(0.0, 5.0)
    ids, lowers, uppers = box.sweep(t_from, R_MIN, R_MAX, SWEEP_STEP)
    corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float)
    for t in np.linspace(t_from, t_from + 60.0, 6001):
        lo, hi = box.at(t)
        if np.any(lo > R_MAX) or np.any(hi < R_MIN):
            break  # left the arena for good
        points = lo + corners * (hi - lo)  # the box is convex: its corners suffice
        assert inside_any(points, lowers, uppers).all(), t
    # Segments on a fixed grid: a later start keeps the later segments' names and boxes.
    later_ids, later_lo, later_hi = box.sweep(t_from + 1.0, R_MIN, R_MAX, SWEEP_STEP)
    common = np.intersect1d(ids, later_ids)[1:]  # the first later segment is cut short
    a, b = np.searchsorted(ids, common), np.searchsorted(later_ids, common)
    np.testing.assert_allclose(lowers[a], later_lo[b])
    np.testing.assert_allclose(uppers[a], later_hi[b])


def test_sweep_hugs_the_path() -> None:
    # Along +x at 0.2 m/s from x in [0, 1]: the segments' union is the strip from x = 0 to
    # the arena's edge (the box leaves at t = 20 s), no wider than the box in y and z.
    box = Box("b", np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.5, 2.0]), np.array([0.2, 0, 0]))
    ids, lowers, uppers = box.sweep(0.0, R_MIN, R_MAX, SWEEP_STEP)
    assert ids.size == round(4.0 / SWEEP_STEP)
    assert lowers[:, 0].min() == 0.0 and uppers[:, 0].max() == pytest.approx(5.0)
    np.testing.assert_allclose(lowers[:, 1:], [[0.0, 1.0]] * ids.size)
    np.testing.assert_allclose(uppers[:, 1:], [[0.5, 2.0]] * ids.size)
    assert box.sweep(25.0, R_MIN, R_MAX, SWEEP_STEP)[0].size == 0  # gone


def test_a_static_box_sweeps_only_itself() -> None:
    box = Box("b", np.zeros(3), np.ones(3))
    ids, lowers, uppers = box.sweep(3.0, R_MIN, R_MAX, SWEEP_STEP)
    assert ids.tolist() == [0]
    np.testing.assert_array_equal(lowers, [box.lower])
    np.testing.assert_array_equal(uppers, [box.upper])


def test_a_box_far_outside_sweeps_only_its_crossing() -> None:
    """From 100 km away along +x at 1 m/s: the segments start when the box reaches the arena
    (ids from there on the same grid), cover its crossing like a box starting at the edge, and
    their count is the crossing's; a box that misses the arena on an axis it does not move
    along sweeps nothing. Before, the far box made 400 016 segments, every commit MIQP one
    disjunction each."""
    far = Box(
        "f", np.array([-1e5, 0.0, 1.0]), np.array([-1e5 + 1.0, 0.5, 2.0]), np.array([1, 0, 0])
    )
    ids, lowers, uppers = far.sweep(0.0, R_MIN, R_MAX, SWEEP_STEP)
    t_enter = (R_MIN[0] - far.upper[0]) / 1.0  # the box's +x face reaches x = -4
    assert ids[0] == int(t_enter // SWEEP_STEP) and ids.size == round(9.0 / SWEEP_STEP)
    assert far.sweep_segments(0.0, R_MIN, R_MAX, SWEEP_STEP) == ids.size
    assert lowers[:, 0].min() <= R_MIN[0] - 1.0 and uppers[:, 0].max() >= R_MAX[0]
    corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float)
    for t in np.linspace(t_enter, t_enter + 9.0, 901):  # every place it takes in the arena
        lo, hi = far.at(t)
        assert inside_any(lo + corners * (hi - lo), lowers, uppers).all(), t
    above = Box("a", np.array([-1e5, 0.0, 7.0]), np.array([-1e5 + 1.0, 0.5, 8.0]), far.velocity)
    assert above.sweep(0.0, R_MIN, R_MAX, SWEEP_STEP)[0].size == 0
    assert above.sweep_segments(0.0, R_MIN, R_MAX, SWEEP_STEP) == 0
