"""The guidance's shortest path round boxes against an exact all-pairs search."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

from mjformation.mpc import guidance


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
