"""A seeded leaf that solves the root relaxation closes the root: its KKT point is the root's
when every nonzero multiplier sits on a bound the root has too. Checked against enumeration
of every face choice, with the faces written as lower and as upper bounds."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from mjformation.miqp import BranchAndBound, DisjunctiveQP, Status
from mjformation.miqp.exact_qp import solve_exact


def _enumerated(qp: DisjunctiveQP) -> float:
    """The optimum over every choice of one face per group (its enforced rows, the other
    faces' relaxed rows)."""
    best = np.inf
    for faces in itertools.product(*(row[row >= 0] for row in qp.table)):
        lo, hi = qp.relax_l.copy(), qp.relax_u.copy()
        chosen = np.array(faces, dtype=np.int64)
        lo[chosen], hi[chosen] = qp.face_l[chosen], qp.face_u[chosen]
        sol = solve_exact(qp.P, qp.q, np.vstack([qp.A, qp.F]), np.r_[qp.l, lo], np.r_[qp.u, hi])
        if sol is not None:
            best = min(best, sol.objective)
    return best


def _point_and_box(target: tuple[float, float], upper: bool) -> DisjunctiveQP:
    """A point in [-5, 5]^2 pulled to ``target``, out of the box [-1, 1]^2: four faces in one
    group, each ``d'x >= 1`` (``upper``: written ``-d'x <= -1``)."""
    d = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    F, face_l, face_u = (-d, np.full(4, -np.inf), -np.ones(4)) if upper else (d, np.ones(4), None)
    return DisjunctiveQP(
        np.eye(2),
        -np.asarray(target, dtype=float),
        np.eye(2),
        np.full(2, -5.0),
        np.full(2, 5.0),
        F,
        face_l,
        np.full(4, np.inf) if face_u is None else face_u,
        np.zeros(4, dtype=np.int64),
    )


@pytest.mark.parametrize("upper", [False, True])
def test_a_hinted_leaf_inside_its_face_closes_the_root(upper: bool) -> None:
    """Target (3, 0.5), hint x >= 1: the hinted leaf's point is the target, its face row
    inactive: the root is closed by it, no node is solved."""
    qp = _point_and_box((3.0, 0.5), upper)
    res = BranchAndBound().solve(qp, face_hint=[0])
    assert res.status is Status.OPTIMAL and res.nodes == 0 and res.gap == 0.0
    assert res.x is not None and np.allclose(res.x, [3.0, 0.5], atol=1e-12)
    assert res.objective == pytest.approx(_enumerated(qp), abs=1e-12)


@pytest.mark.parametrize("upper", [False, True])
@pytest.mark.parametrize("hint", [1, 2, 3])
def test_a_hinted_leaf_pressed_on_its_face_does_not(upper: bool, hint: int) -> None:
    """Target (3, 0.5) with a hint whose face the target breaks: the hinted leaf presses on
    that face (a nonzero multiplier on a bound the root does not have), so the search runs
    and finds the enumerated optimum, the target, on face 0."""
    qp = _point_and_box((3.0, 0.5), upper)
    res = BranchAndBound().solve(qp, face_hint=[hint])
    assert res.status is Status.OPTIMAL and res.nodes >= 1
    assert res.objective == pytest.approx(_enumerated(qp), abs=1e-12)
    assert res.faces is not None and res.faces.tolist() == [0]
