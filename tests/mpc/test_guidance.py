"""The guidance: its shortest path round boxes against an exact all-pairs search, and when it
diverts a reference (a neighbour alongside on a curve: not; one resting in the way: round it)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

from mjformation.mpc import MPCConfig, MPCController, NeighbourPlan, guidance
from mjformation.mpc.config import rest_separation
from mjformation.obstacles import Box


def _exact_length(start, goal, lowers, uppers):  # type: ignore[no-untyped-def]
    """Shortest penalized path length over the full visibility graph (SciPy's Dijkstra)."""
    lowers, uppers = guidance._excluding(lowers, uppers, start)
    goal = guidance._pushed_out(goal, lowers, uppers)
    corners = guidance._corners(
        lowers - guidance.CORNER_CLEARANCE, uppers + guidance.CORNER_CLEARANCE
    )
    corners = corners[~guidance._inside_any(corners, lowers, uppers)]
    nodes = np.vstack([start, goal, corners])
    penalty = guidance._left_penalty(start, goal, nodes)
    seen = np.array([~guidance.blocked(a, nodes, lowers, uppers).any(axis=1) for a in nodes])
    weight = np.linalg.norm(nodes[None, :, :] - nodes[:, None, :], axis=2) + penalty[None, :]
    graph = np.where(seen, weight, 0.0)
    np.fill_diagonal(graph, 0.0)
    return dijkstra(graph, directed=True, indices=0)[1], nodes, penalty


def _path_cost(path, nodes, penalty):  # type: ignore[no-untyped-def]
    index = [int(np.flatnonzero(np.all(nodes == p, axis=1))[0]) for p in path]
    return float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)) + penalty[index[1:]].sum())


@pytest.mark.parametrize("seed", range(40))
def test_path_is_the_shortest_on_the_visibility_graph(seed: int) -> None:
    """Random boxes (1-6, overlapping allowed): the A* path costs what an exhaustive Dijkstra
    over every visible pair finds (1e-9 m), and is None exactly when that search finds none."""
    rng = np.random.default_rng(seed)
    b = int(rng.integers(1, 7))
    centre = rng.uniform(-3.0, 3.0, (b, 3))
    half = rng.uniform(0.2, 1.2, (b, 3))
    lowers, uppers = centre - half, centre + half
    start, goal = rng.uniform(-5.0, 5.0, 3), rng.uniform(-5.0, 5.0, 3)
    exact, nodes, penalty = _exact_length(start, goal, lowers, uppers)
    path = guidance.shortest_path(start, goal, lowers, uppers)
    if path is None:
        assert not np.isfinite(exact)
        return
    assert np.array_equal(path[0], start)
    assert _path_cost(path, nodes, penalty) == pytest.approx(exact, abs=1e-9)
    for a, b in itertools.pairwise(path):
        assert not guidance.blocked(a, b, lowers, uppers).any()


def test_goal_inside_nested_boxes_has_no_path(monkeypatch: pytest.MonkeyPatch) -> None:
    """Four nested boxes: three passes push the goal out of the inner three only, so it stays
    inside the fourth and nothing reaches it (the exhaustive search agrees); that is known
    without a search (an exhaustive one took up to 45 ms in eight-obstacle)."""
    half = np.array([[1.0, 1.0, 10.0], [2.0, 2.0, 10.0], [3.0, 3.0, 10.0], [4.0, 4.0, 10.0]])
    start, goal = np.array([-6.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.0])
    with monkeypatch.context() as m:
        m.setattr(guidance, "_a_star", lambda *a: pytest.fail("searched"))
        assert guidance.shortest_path(start, goal, -half, half) is None
    assert not np.isfinite(_exact_length(start, goal, -half, half)[0])


def test_a_goal_is_pushed_out_of_a_box_through_a_face_inside_the_arena() -> None:
    """A box reaching past the arena's wall: the goal's nearest face leads out of the arena,
    where no corner can see it, so it leaves through the nearest face that stays inside."""
    lower, upper = np.array([[2.55, -1.0, 0.5]]), np.array([[4.25, 1.0, 2.5]])
    arena = (np.array([-4.0, -4.0, 0.15]), np.array([4.0, 4.0, 6.0]))
    start, goal = np.array([-2.0, 0.0, 1.5]), np.array([3.6, 0.0, 1.5])
    path = guidance.shortest_path(start, goal, lower, upper, arena)
    assert path is not None
    assert np.all((path >= arena[0]) & (path <= arena[1]))
    assert not guidance._contains(lower, upper, path[-1]).any()


def test_sweep_cover_covers_the_path_but_not_a_goal_on_it() -> None:
    # The guidance's few boxes cover every segment of the box's future path (outside them a
    # plan could rest); a goal on that path is left uncovered, so a path to it is still found
    # (round the other boxes) and the MIQP keeps the plan off the band until the box passes.
    box = Box(
        "mover", np.array([-3.0, -3.0, 0.5]), np.array([-2.5, -2.5, 1.5]), np.array([0.2, 0.3, 0])
    )
    r_min, r_max = np.array([-4.0, -4.0, 0.15]), np.array([4.0, 4.0, 12.0])
    _, seg_lo, seg_hi = box.sweep(1.4, r_min, r_max, 0.05)
    lo, hi = guidance.sweep_cover(seg_lo, seg_hi, np.array([5.0, -2.0, 1.0]), 0.1)
    assert 1 <= len(lo) <= guidance.SWEEP_BOXES
    covered = np.all((seg_lo[:, None] >= lo - 1e-12) & (seg_hi[:, None] <= hi + 1e-12), axis=2)
    assert covered.any(axis=1).all()
    on_path = 0.5 * (seg_lo[len(seg_lo) // 2] + seg_hi[len(seg_hi) // 2])
    lo, hi = guidance.sweep_cover(seg_lo, seg_hi, on_path, 0.1)
    assert not np.any(np.all((on_path > lo) & (on_path < hi), axis=1))


def test_a_group_counts_only_when_it_crosses_the_straight_way() -> None:
    """A wall across the way and a band closing its near end, clear of the straight way: as a
    group the band is dropped (it does not cross the straight segment) and the path keeps
    left round the wall's near end as if the band were absent; as a plain box it counts."""
    wall_lo, wall_hi = np.array([-0.5, -2.0, 0.0]), np.array([0.5, 1.0, 3.0])
    band_lo, band_hi = np.array([-0.3, 0.9, 0.0]), np.array([0.3, 1.8, 3.0])
    lowers, uppers = np.array([wall_lo, band_lo]), np.array([wall_hi, band_hi])
    start, goal = np.array([-3.0, 0.5, 1.0]), np.array([3.0, 0.5, 1.0])
    alone = guidance.shortest_path(start, goal, lowers[:1], uppers[:1])
    grouped = guidance.shortest_path(start, goal, lowers, uppers, groups=np.array([-1, 0]))
    plain = guidance.shortest_path(start, goal, lowers, uppers, groups=np.array([-1, -1]))
    assert alone is not None and grouped is not None and plain is not None
    assert np.array_equal(grouped, alone)
    assert not np.array_equal(plain, alone)
    assert np.array_equal(guidance.shortest_path(start, goal, lowers, uppers), plain)


# A formation flying a curve: the structure's centre on a circle (the campaign spiral where the
# old test diverted a vehicle 0.5 m, seen from 6.74 s), the two vehicles 0.85 m and 0.60 m apart
# on x and y: clear of the separation rule (D = 0.7 m on some axis) all along, but inside the
# rest box (0.9 m), where a neighbour's promise held off by this vehicle's own plan can be.
CURVE = MPCConfig(r_min=(-4.0, -4.0, 0.15), r_max=(4.0, 4.0, 12.0), protection_radius=0.35)
OFFSETS = np.array([[-0.8454, 0.143, 0.0], [0.0046, 0.743, 0.0]])


def _curve(offset: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """Positions (m) of a vehicle at ``offset`` from the structure at ``steps`` (periods)."""
    angle = 0.3546 - 0.2725 * (6.74 + CURVE.Ts * steps)
    centre = np.stack(
        [-0.1941 + 2.2516 * np.cos(angle), 0.3351 + 2.2516 * np.sin(angle), 2.73 + 0 * angle], 1
    )
    return centre + offset


def _guided(reference: np.ndarray, neighbour: np.ndarray) -> np.ndarray:
    """Vehicle 0's guided reference with vehicle 1's promise ``neighbour`` (N + 1, 3) from now."""
    mpc = MPCController(CURVE, [], 0)
    mpc.reset(reference[0], np.zeros(3))
    state = mpc._estimate(0.0, reference[0], np.zeros(3), None)
    plan = NeighbourPlan(sender=1, stamp=0.0, positions=neighbour)
    return mpc.assembler.guided(state, mpc._reference(reference[1:]), [plan])


def test_a_neighbour_alongside_on_a_curve_does_not_divert_the_reference() -> None:
    """The chord from here to the horizon's end cuts inside the curve, through the neighbour's
    rest box, and the rest box round where the neighbour is at each step holds the reference;
    neither is a conflict (the rule holds with 0.15 m to spare), so the vehicle tracks its
    reference."""
    steps = np.arange(CURVE.N + 1)
    # the neighbour 0.1 s behind its place in the formation
    reference, neighbour = _curve(OFFSETS[0], steps), _curve(OFFSETS[1], np.maximum(steps - 5, 0))
    gap = np.abs(reference - neighbour).max(axis=1)
    half = rest_separation(CURVE.safety_distance, CURVE.tube_radius, CURVE.max_speed, CURVE.Ts)
    assert CURVE.safety_distance[0] + 0.1 < gap.min() and gap.min() < np.min(half)
    end = neighbour[-1]
    # what the old test saw: the chord to the end point crosses the neighbour's rest box
    assert guidance.blocked(reference[0], reference[-1], end - half, end + half)
    np.testing.assert_array_equal(_guided(reference, neighbour), reference[1:])


def test_a_neighbour_resting_across_the_reference_diverts_it_round() -> None:
    """A neighbour resting on the straight way is a conflict: the guided reference goes
    round its rest box (D + tubes per axis) and reaches the far side."""
    steps = np.arange(CURVE.N + 1)[:, None]
    reference = np.array([-1.5, 0.0, 2.0]) + steps * np.array([3.0 / CURVE.N, 0.0, 0.0])
    neighbour = np.tile([0.0, 0.1, 2.0], (CURVE.N + 1, 1))
    guided = _guided(reference, neighbour)
    assert not np.array_equal(guided, reference[1:])
    gap = np.abs(guided - neighbour[1:]).max(axis=1)
    assert gap.min() >= CURVE.safety_distance[0]


def test_the_exported_commit_problem_is_the_one_step_solves(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """``MPCController.problem`` (what benchmarks and users export) tracks the guided
    reference, as ``step`` does: with a neighbour resting in the way their cost terms agree,
    and differ from the unguided problem's."""
    steps = np.arange(CURVE.N + 1)[:, None]
    reference = np.array([-1.5, 0.0, 2.0]) + steps * np.array([3.0 / CURVE.N, 0.0, 0.0])
    plan = NeighbourPlan(sender=1, stamp=0.0, positions=np.tile([0.0, 0.1, 2.0], (CURVE.N + 1, 1)))
    mpc = MPCController(CURVE, [], 0)
    mpc.reset(reference[0], np.zeros(3))
    exported = mpc.problem(0.0, reference[0], np.zeros(3), reference[1:], [plan])
    built = []
    commit_problem = mpc.assembler.commit_problem
    monkeypatch.setattr(
        mpc.assembler, "commit_problem", lambda *a: built.append(commit_problem(*a)) or built[-1]
    )
    mpc.step(0.0, reference[0], np.zeros(3), reference[1:], [plan])
    assert len(built) == 1
    np.testing.assert_array_equal(exported.disjunctive[0].q, built[0].disjunctive[0].q)
    fresh = MPCController(CURVE, [], 0)
    fresh.reset(reference[0], np.zeros(3))
    state = fresh._estimate(0.0, reference[0], np.zeros(3), None)
    plain = fresh.assembler.commit_problem(state, reference[1:], [plan], fresh._warm)
    assert not np.array_equal(plain.disjunctive[0].q, exported.disjunctive[0].q)


def test_compiled_way_test_equals_the_slab_test_of_every_segment() -> None:
    """``way_blocked`` (compiled, stops at the first crossing) gives ``blocked(...).any()``
    over the way's segments: random ways, shared or per-segment boxes, axis-parallel segments
    (the slab test's ``|d| <= eps`` branch), unbounded boxes and nan (in a way: no motion on
    that axis; in a box: no crossing of it); a way along a face of an open box does not
    cross it."""
    rng = np.random.default_rng(3)
    crossed = 0
    for trial in range(4000):
        k, b = int(rng.integers(1, 8)), int(rng.integers(0, 4))
        way = rng.uniform(-2.0, 2.0, (k + 1, 3))
        if trial % 3 == 0:
            way[:, trial % 9 // 3] = 0.5
        if trial % 10 == 0:
            way[rng.integers(0, k + 1), rng.integers(0, 3)] = np.nan
        shape = (k, b, 3) if trial % 2 else (b, 3)
        centre, half = rng.uniform(-2.0, 2.0, shape), rng.uniform(0.0, 1.0, shape)
        lowers, uppers = centre - half, centre + half
        if trial % 7 == 0:
            lowers[...] = -np.inf
        if trial % 5 == 0 and b:
            bound = lowers if trial % 4 else uppers
            bound.reshape(-1, 3)[rng.integers(0, bound.size // 3), rng.integers(0, 3)] = np.nan
        with np.errstate(invalid="ignore"):
            expected = bool(guidance.blocked(way[:-1, None, :], way[1:], lowers, uppers).any())
        assert guidance.way_blocked(way, lowers, uppers) == expected
        crossed += expected
    assert 1000 < crossed < 3000  # both answers exercised
    box = (np.array([[-0.5, -0.5, -0.5]]), np.array([[0.5, 0.5, 0.5]]))
    assert guidance.way_blocked(np.array([[-1.0, 0, 0], [1.0, 0, 0]]), *box)
    assert not guidance.way_blocked(np.array([[-1.0, 1, 0], [1.0, 1, 0]]), *box)
    assert not guidance.way_blocked(np.array([[-1.0, -0.5, 0], [1.0, -0.5, 0]]), *box)  # a face
    with pytest.raises(ValueError, match=r"lowers and uppers must be \(b, 3\) or \(1, b, 3\)"):
        guidance.way_blocked(np.zeros((2, 3)), np.zeros((2, 2, 3)), np.zeros((2, 2, 3)))
    with pytest.raises(ValueError, match=r"way must be \(k \+ 1, 3\) points, got \(2, 2\)"):
        guidance.way_blocked(np.zeros((2, 2)), *box)
    shared = [np.broadcast_to(b, (1, 3)) for b in box]  # read-only views are fine
    assert guidance.way_blocked(np.array([[-1.0, 0, 0], [1.0, 0, 0]]), *shared)
