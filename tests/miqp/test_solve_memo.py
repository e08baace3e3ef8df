"""A solver's memo of its last solve: taken over only for bitwise the same matrices, and a
sequence of a controller's commits solved with it gives the bits of fresh solvers."""

from __future__ import annotations

import numpy as np
import pytest

from mjformation.config import load_scenario
from mjformation.miqp import BranchAndBound, DisjunctiveQP
from mjformation.miqp.presolve import row_classes_of
from mjformation.miqp.solve_memo import SolveMemo
from mjformation.sim import Simulation


def _rows(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Plain rows and face rows with parallel pairs (scaled copies), as the MPC has."""
    rng = np.random.default_rng(seed)
    base = rng.standard_normal((6, 4))
    A = np.vstack([base, -2.0 * base[:2]])
    F = np.vstack([3.0 * base[2:5], rng.standard_normal((2, 4))])
    return A, F


def _same_classes(a: tuple, b: tuple) -> None:  # type: ignore[type-arg]
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


def test_row_classes_are_taken_over_only_for_the_same_bits() -> None:
    memo = SolveMemo()
    A, F = _rows(0)
    first = memo.classes(A, F)
    _same_classes(first, row_classes_of(np.vstack([A, F])))
    assert memo.classes(A.copy(), F.copy()) is first  # the same bits, other arrays
    A[1, 2] = 7.0  # the caller changes its array in place: the memo kept its own copy
    changed = memo.classes(A, F)
    assert changed is not first
    _same_classes(changed, row_classes_of(np.vstack([A, F])))
    F2 = F.copy()
    F2[0, 0] = np.nextafter(F2[0, 0], np.inf)
    assert memo.classes(A, F2) is not changed
    assert memo.classes(A, F2[:-1]) is not memo.classes(A, F2)  # another row count


def test_the_workspace_is_taken_over_for_the_same_cost_matrix_and_class_rows() -> None:
    memo = SolveMemo()
    rng = np.random.default_rng(1)
    P = np.diag(rng.uniform(1.0, 2.0, 4))
    D = row_classes_of(np.vstack(_rows(1))).D
    first = memo.workspace(P, np.ones(4), D)
    again = memo.workspace(P.copy(), -np.ones(4), D.copy())
    assert again is first
    np.testing.assert_array_equal(again._q, -np.ones(4))  # re-costed
    assert memo.workspace(P, np.ones(4), D[:-1]) is not first
    assert memo.workspace(2.0 * P, np.ones(4), D[:-1]) is not first


@pytest.fixture(scope="module")
def commits() -> list[tuple[int, DisjunctiveQP, object, object]]:
    """The disjunctive QPs the three controllers of ``paper`` hand their solvers in 3 s of
    flight (its commits), with the solver that got each."""
    seen: list[tuple[int, DisjunctiveQP, object, object]] = []
    solve = BranchAndBound.solve

    def spy(self: BranchAndBound, prob: object, incumbent: object = None, face_hint: object = None):  # type: ignore[no-untyped-def]
        if isinstance(prob, DisjunctiveQP):
            seen.append((id(self), prob, incumbent, face_hint))
        return solve(self, prob, incumbent, face_hint)  # type: ignore[arg-type]

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(BranchAndBound, "solve", spy)
        Simulation(load_scenario("paper")).run(3.0, progress=False)
    return seen


def test_a_controllers_commits_solve_to_the_same_bits_with_the_memo(
    commits: list[tuple[int, DisjunctiveQP, object, object]],
) -> None:
    """One solver per vehicle, its memo taken over from commit to commit (most commits: the
    workspace, some: the row classes too), against a fresh solver for each commit: the same
    point to the last bit, objective, status and node count."""
    assert len(commits) >= 140
    solvers: dict[int, BranchAndBound] = {}
    taken = {"classes": 0, "workspace": 0}
    for owner, qp, incumbent, hint in commits:
        solver = solvers.setdefault(owner, BranchAndBound())
        memo = solver._memo
        classes, workspace = memo._classes, memo._workspace
        kept = solver.solve(qp, incumbent=incumbent, face_hint=hint)  # type: ignore[arg-type]
        taken["classes"] += memo._classes is classes
        taken["workspace"] += memo._workspace is workspace
        fresh = BranchAndBound().solve(qp, incumbent=incumbent, face_hint=hint)  # type: ignore[arg-type]
        assert kept.status is fresh.status
        assert kept.nodes == fresh.nodes and kept.objective == fresh.objective
        assert kept.x is not None and fresh.x is not None
        np.testing.assert_array_equal(kept.x, fresh.x)
    # The memo was used: in the first 3 s of paper 21 of 156 commits took the classes over,
    # 68 the workspace (later in the flight, 46 % and 90 %).
    assert taken["workspace"] >= 50 and taken["classes"] >= 10, taken
