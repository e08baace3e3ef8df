"""Disjunctive QPs solved directly, plain big-M MIQPs reduced to them without hints, and the
exact presolve and reformulations behind both."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from miqp_cases import brute_force, obstacle_miqp

from mjformation.miqp import MIQP, BranchAndBound, DisjunctiveQP, Status
from mjformation.miqp.detect import detect_disjunctions
from mjformation.miqp.presolve import _weights, presolve
from mjformation.miqp.setup_kernels import row_directions

REL = 1e-6


def _unhinted(prob: MIQP) -> MIQP:
    """The same MIQP without its disjunction hints."""
    return MIQP(prob.P, prob.q, prob.A, prob.l, prob.u, prob.binary)


def _points_and_boxes(seed: int, points: int, boxes: int) -> DisjunctiveQP:
    """obstacle_miqp's problem written directly as a disjunctive QP (no binaries): points in
    the plane pulled to targets, one group of four box faces per point and box."""
    ref = obstacle_miqp(seed, points, boxes)
    n_c = 2 * points
    rng = np.random.default_rng(seed)
    target = rng.uniform(-3.0, 3.0, n_c)
    F, fl, fu, group = [], [], [], []
    for b in range(boxes):
        c, h = rng.uniform(-2.0, 2.0, 2), rng.uniform(0.3, 1.0, 2)
        for t in range(points):
            for d in range(2):
                row = np.zeros(n_c)
                row[2 * t + d] = 1.0
                F += [row, row]
                fl += [c[d] + h[d], -np.inf]
                fu += [np.inf, c[d] - h[d]]
                group += [b * points + t] * 2
    P = ref.P.toarray()[:n_c, :n_c]
    assert np.allclose(ref.q[:n_c], -2.0 * target)
    return DisjunctiveQP(
        P, -2.0 * target, np.eye(n_c), np.full(n_c, -5.0), np.full(n_c, 5.0), F, fl, fu, group
    )


@pytest.mark.parametrize("seed", range(4))
def test_disjunctive_qp_matches_the_big_m_miqp(seed: int) -> None:
    """The disjunctive QP and the big-M MIQP of the same scene have the same optimum, with
    DAQP and OSQP nodes; the returned faces hold at x."""
    big_m = obstacle_miqp(seed, points=3, boxes=2)
    direct = _points_and_boxes(seed, points=3, boxes=2)
    ref = BranchAndBound().solve(big_m)
    assert ref.status is Status.OPTIMAL
    for node_solver in ("daqp", "osqp"):
        res = BranchAndBound(node_solver=node_solver).solve(direct)
        assert res.status is Status.OPTIMAL and res.x is not None and res.faces is not None
        assert res.node_solver == node_solver
        assert res.objective == pytest.approx(ref.objective, rel=REL, abs=REL)
        assert direct.max_violation(res.x, res.faces) <= 1e-6


def test_plain_big_m_is_detected_and_solved_by_faces() -> None:
    """Without hints the structure is found (one group per point and box) and the optimum
    equals enumeration; face branching needs far fewer nodes than binary branching."""
    prob = _unhinted(obstacle_miqp(4, points=1, boxes=2))
    groups = detect_disjunctions(prob)
    assert len(groups) == 2 and all(g.binaries.size == 4 for g in groups)
    res = BranchAndBound().solve(prob)
    binary = BranchAndBound(use_disjunctions=False).solve(prob)
    best = brute_force(prob)
    assert res.status is Status.OPTIMAL and res.faces is not None
    assert res.objective == pytest.approx(best, rel=REL, abs=REL)
    assert binary.objective == pytest.approx(best, rel=REL, abs=REL)
    assert res.nodes < binary.nodes


def _groups(prob: MIQP) -> list[tuple[list[int], list[int]]]:
    return [(g.binaries.tolist(), g.rows.tolist()) for g in detect_disjunctions(prob)]


def test_detection_reads_stored_entries_one_sided_rows_and_numbers_groups() -> None:
    """Detection returns the builder's own hints (groups by their smallest binary, faces in
    increasing order); a stored zero is no entry; a two-sided row is no face, so its binary
    has none and nothing is detected; interleaved binaries keep each group's members in order
    and number groups by their smallest member."""
    hinted = obstacle_miqp(4, points=1, boxes=2)
    prob = _unhinted(hinted)
    expected = [(g.binaries.tolist(), g.rows.tolist()) for g in hinted.disjunctions]
    assert _groups(prob) == expected == [([2, 3, 4, 5], [0, 1, 2, 3]), ([6, 7, 8, 9], [5, 6, 7, 8])]
    a = prob.A.tocoo()
    zero = sp.coo_matrix(([0.0], ([0], [6])), shape=a.shape)  # group 1's binary in row 0
    stored = sp.csc_matrix(
        (np.append(a.data, zero.data), (np.append(a.row, 0), np.append(a.col, 6)))
    )
    assert stored.nnz == a.nnz + 1  # the zero is stored
    assert _groups(MIQP(prob.P, prob.q, stored, prob.l, prob.u, prob.binary)) == expected
    two_sided = prob.l.copy()
    two_sided[1] = -1e3  # row 1 was an upper-bounded face row
    assert _groups(MIQP(prob.P, prob.q, prob.A, two_sided, prob.u, prob.binary)) == []
    order = np.array([0, 1, 2, 6, 3, 7, 4, 8, 5, 9])  # new column k is old column order[k]
    where = np.argsort(order)
    mixed = MIQP(
        prob.P.toarray()[np.ix_(order, order)],
        prob.q[order],
        prob.A.toarray()[:, order],
        prob.l,
        prob.u,
        np.sort(where[prob.binary]),
    )
    assert _groups(mixed) == [([2, 4, 6, 8], [0, 1, 2, 3]), ([3, 5, 7, 9], [5, 6, 7, 8])]


def test_indicator_polarity_d_equals_one_enforces() -> None:
    """Rows ``a'x <= b + M (1 - d)`` with ``sum d >= 1`` (the face holds at d = 1): detected
    and solved to the enumerated optimum."""
    hinted = obstacle_miqp(2, points=1, boxes=2)
    a = hinted.A.toarray()
    l, u = hinted.l.copy(), hinted.u.copy()
    b = hinted.binary
    # Substitute a = 1 - d: a face row c'x + m a >= lo becomes c'x - m d >= lo - m; the
    # cardinality row sum a <= K - 1 becomes -sum d <= K - 1 - K, i.e. sum d >= 1.
    shift = a[:, b].sum(axis=1)
    a[:, b] = -a[:, b]
    l, u = l - shift, u - shift
    prob = MIQP(hinted.P, hinted.q, a, l, u, b)
    assert len(detect_disjunctions(prob)) == 2
    res = BranchAndBound().solve(prob)
    assert res.status is Status.OPTIMAL and res.faces is not None
    assert res.objective == pytest.approx(brute_force(prob), rel=REL, abs=REL)


def test_presolve_decides_faces_and_drops_big_m_rows() -> None:
    """A face outside the plain bounds is dropped, a group with an always-holding face is
    dropped, parallel rows share a class; the optimum is unchanged (against enumeration of
    the same problem written with binaries)."""
    P = np.eye(2)
    q = np.array([-2.0, -1.0])
    A = np.array([[1.0, 0.0], [0.0, 2.0]])  # x0 in [-1, 1], x1 in [-1, 1] (as 2 x1 in [-2, 2])
    l, u = np.array([-1.0, -2.0]), np.array([1.0, 2.0])
    # group 0: x0 >= 3 (never) or x1 <= -0.5 or x0 <= 0.2; group 1: x1 <= 5 (always) or x0 >= 0.9
    F = np.array([[1.0, 0.0], [0.0, 1.0], [2.0, 0.0], [0.0, 1.0], [1.0, 0.0]])
    fl = np.array([3.0, -np.inf, -np.inf, -np.inf, 0.9])
    fu = np.array([np.inf, -0.5, 0.4, 5.0, np.inf])
    qp = DisjunctiveQP(P, q, A, l, u, F, fl, fu, [0, 0, 0, 1, 1], relax_l=np.full(5, -50.0))
    pre = presolve(qp)
    assert not pre.infeasible
    assert pre.kept_group.tolist() == [0] and pre.fixed.tolist() == [-1, 0]
    assert sorted(pre.face_pos.tolist()) == [1, 2]
    assert pre.D.shape[0] == 2  # x0 rows and x1 rows, each one class
    # the -50 rows are implied by the box: leaves get no extra bound
    assert np.array_equal(pre.leaf_l, pre.base_l) and np.array_equal(pre.leaf_u, pre.base_u)
    res = BranchAndBound().solve(qp)
    leaves = []  # group 0's two possible faces, each as a plain QP
    for extra_a, extra_u in (([0.0, 1.0], -0.5), ([1.0, 0.0], 0.2)):
        big = MIQP(P, q, np.vstack([A, extra_a]), np.append(l, -np.inf), np.append(u, extra_u))
        leaves.append(BranchAndBound().solve(big).objective)
    assert res.status is Status.OPTIMAL and res.faces is not None
    assert res.objective == pytest.approx(min(leaves), rel=1e-9, abs=1e-9)
    assert res.faces[1] == 0
    # hints map to positions among the kept faces: the dropped face 0 and unknowns give -1
    for hint, position in (([1, -1], 0), ([2, 0], 1), ([0, 0], -1), ([-1, 1], -1)):
        faces = np.array(hint, dtype=np.int64)
        assert pre.decisions_of(faces).tolist() == [position]
        if position >= 0:
            assert pre.faces_of(pre.decisions_of(faces))[0] == hint[0]


def test_face_hints_map_to_kept_table_positions_and_back() -> None:
    """Two groups of two and three kept faces (the first padded): a hint names a face by its
    index in its group; its position in the kept table round-trips, a face the group lacks
    (or -1) maps to -1, whatever the padding reads."""
    P, q = np.eye(2), np.zeros(2)
    A, l, u = np.eye(2), -np.ones(2), np.ones(2)
    F = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 0.0], [0.0, 1.0]])
    fl = np.array([0.5, -np.inf, -np.inf, 0.8, 0.3])
    fu = np.array([np.inf, -0.5, -0.5, np.inf, np.inf])
    qp = DisjunctiveQP(P, q, A, l, u, F, fl, fu, [0, 0, 1, 1, 1], relax_l=np.full(5, -50.0))
    pre = presolve(qp)
    assert pre.kept_group.tolist() == [0, 1] and pre.table.tolist() == [[0, 1, -1], [2, 3, 4]]
    cases = [([1, 2], [1, 2]), ([0, 0], [0, 0]), ([2, 1], [-1, 1]), ([-1, -1], [-1, -1])]
    for hint, positions in cases:
        faces = np.array(hint, dtype=np.int64)
        assert pre.decisions_of(faces).tolist() == positions
        known = np.array(positions) >= 0
        if known.all():
            np.testing.assert_array_equal(pre.faces_of(pre.decisions_of(faces)), faces)
    with pytest.raises(ValueError, match="one entry per group"):
        pre.decisions_of(np.zeros(1, dtype=np.int64))  # the compiled scan does not bounds-check


def test_presolve_separates_rows_whose_hash_collides() -> None:
    """Rows are grouped by a hash of their direction, then checked entry by entry: two rows
    with the same hash and different directions get a class each (their bounds are not
    intersected), and parallel rows still share one."""
    w = _weights(3)
    s = 0.5 * w[1] / w[2]  # (1, 0.5, 0) and (1, 0, s) hash alike
    rows = np.array([[1.0, 0.5, 0.0], [2.0, 0.0, 2.0 * s], [-3.0, -1.5, 0.0]])
    d = rows / np.array([1.0, 2.0, -3.0])[:, None]
    assert np.unique(np.round(d @ w, 9)).size == 1
    lo, hi = [-np.inf, -np.inf, -1.2], [0.5, 1.0, np.inf]  # d'x <= 0.5, 0.5 and 0.4
    face = [[0.0, 0.0, 1.0]]
    qp = DisjunctiveQP(np.eye(3), -np.ones(3), rows, lo, hi, face, [-np.inf], [10.0], [0])
    pre = presolve(qp)
    cls = {tuple(row): c for c, row in enumerate(pre.D.tolist())}
    assert len(cls) == 3  # the two colliding directions and the face's
    assert pre.base_u[cls[(1.0, 0.5, 0.0)]] == pytest.approx(0.4, rel=1e-15)
    assert pre.base_u[cls[(1.0, 0.0, s)]] == pytest.approx(0.5, rel=1e-15)
    res = BranchAndBound().solve(qp)
    plain = MIQP(np.eye(3), -np.ones(3), rows, lo, hi)
    assert res.objective == pytest.approx(BranchAndBound().solve(plain).objective, rel=1e-9)


def test_presolve_intersects_bounds_as_numpy_does_signs_of_zero_included() -> None:
    """Parallel rows' bounds are intersected with NumPy's ``maximum`` / ``minimum`` rule (the
    later operand on ties), so presolved bounds repeat bit for bit what the NumPy code gave,
    down to the sign of a zero bound."""
    a = np.ones((3, 1))
    lo, hi = np.array([-0.0, 0.0, -1.0]), np.array([2.0, 0.0, -0.0])
    qp = DisjunctiveQP(np.eye(1), [0.0], a, lo, hi, [[1.0]], [-np.inf], [10.0], [0])
    pre = presolve(qp)
    want_l = np.maximum(np.maximum(np.maximum(-np.inf, lo[0]), lo[1]), lo[2])
    want_u = np.minimum(np.minimum(np.minimum(np.inf, hi[0]), hi[1]), hi[2])
    assert pre.base_l[0] == 0.0 and np.signbit(pre.base_l[0]) == np.signbit(want_l)
    assert pre.base_u[0] == 0.0 and np.signbit(pre.base_u[0]) == np.signbit(want_u)


def test_row_directions_are_ieee_division_by_the_pivot_signs_of_zero_included() -> None:
    """Every entry of a row over its largest-magnitude entry (the first of ties; a zero row
    over 1), bit for bit: zeros keep the sign the division would give them."""
    rng = np.random.default_rng(0)
    rows = rng.normal(size=(3000, 18)) * (rng.random((3000, 18)) < 0.3)
    rows[::7] *= -1.0  # negative zeros, and negative pivots that flip a zero's sign
    rows[5], rows[9] = 0.0, -0.0
    rows[10, 2], rows[11, 4] = np.inf, np.nan
    rows[12], rows[12, 0] = 0.0, np.nan  # a nan pivot: every entry over it is nan, zeros too
    d, scale = row_directions(rows)
    expected = np.ones(rows.shape[0])
    for i, row in enumerate(rows):
        pivot = 0
        for j in range(1, row.size):
            if abs(row[j]) > abs(row[pivot]):
                pivot = j
        expected[i] = row[pivot] if row[pivot] != 0.0 else 1.0
    np.testing.assert_array_equal(scale, expected)
    with np.errstate(invalid="ignore"):
        divided = rows / expected[:, None]
    assert np.array_equal(d.view(np.int64), divided.view(np.int64))
    assert np.signbit(d[rows == 0.0]).any() and (~np.signbit(d[rows == 0.0])).any()


def test_presolve_proves_infeasibility() -> None:
    """A group whose every face misses the plain bounds: INFEASIBLE without a node."""
    qp = DisjunctiveQP(
        np.eye(1),
        [0.0],
        [[1.0]],
        [-1.0],
        [1.0],
        [[1.0], [1.0]],
        [2.0, -np.inf],
        [np.inf, -3.0],
        [0, 0],
    )
    res = BranchAndBound().solve(qp)
    assert res.status is Status.INFEASIBLE and res.nodes == 0


def test_binary_branching_on_semidefinite_p_uses_daqp() -> None:
    """Binaries without cost make P semidefinite; the eps/2 (d^2 - d) reformulation lets DAQP
    run the nodes of binary branching, and the optimum is the enumerated one."""
    prob = obstacle_miqp(1, points=1, boxes=1)
    res = BranchAndBound(use_disjunctions=False, node_solver="daqp").solve(prob)
    assert res.node_solver == "daqp"
    assert res.status is Status.OPTIMAL
    assert res.objective == pytest.approx(brute_force(prob), rel=REL, abs=REL)


def test_disjunctive_qp_input_errors() -> None:
    """Shapes, group numbering and zero face rows are checked when built."""
    ok = {
        "P": np.eye(2),
        "q": np.zeros(2),
        "A": np.zeros((0, 2)),
        "l": [],
        "u": [],
        "F": np.eye(2),
        "face_l": [1.0, 1.0],
        "face_u": [np.inf, np.inf],
        "group": [0, 0],
    }
    DisjunctiveQP(**ok)  # type: ignore[arg-type]
    for change, message in (
        ({"group": [0, 2]}, "group 1 has no face"),
        ({"group": [0.5, 0]}, "group entries must be integers"),
        ({"F": np.array([[1.0, 0.0], [0.0, 0.0]])}, "F\\[1\\] is zero"),
        ({"face_l": [1.0]}, "face_l has shape"),
        ({"P": -np.eye(2)}, "smallest eigenvalue -1"),
    ):
        with pytest.raises(ValueError, match=message):
            DisjunctiveQP(**(ok | change))  # type: ignore[arg-type]
    DisjunctiveQP(**(ok | {"P": sp.csr_matrix(np.eye(2))}))  # type: ignore[arg-type]


def test_presolve_infeasible_on_osqp_nodes_is_silent(capfd: pytest.CaptureFixture[str]) -> None:
    """Contradictory plain rows (x <= -1 and x >= 1 as parallel rows): INFEASIBLE from the
    presolve with OSQP nodes too, and OSQP prints nothing."""
    qp = DisjunctiveQP(
        np.eye(1), [0.0], [[1.0], [2.0]], [-np.inf, 2.0], [-1.0, np.inf], [[1.0]], [0.0], [1.0], [0]
    )
    res = BranchAndBound(node_solver="osqp").solve(qp)
    assert res.status is Status.INFEASIBLE and res.nodes == 0
    out, err = capfd.readouterr()
    assert out == "" and err == ""
