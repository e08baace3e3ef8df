"""Face branching on big-M disjunctions: same MIQP, same optimum as binary branching and as
Gurobi / SCIP; hints; structure checks."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from miqp_cases import brute_force, obstacle_miqp

from mjformation.miqp import MIQP, BranchAndBound, Disjunction, Status
from mjformation.miqp.condense import NotCondensable, condense, condense_faces, hint_faces

REL = 1e-6


def _gurobi(prob: MIQP) -> float:
    gp = pytest.importorskip("gurobipy")
    with gp.Env(params={"OutputFlag": 0, "Threads": 1}) as env, gp.Model(env=env) as model:
        vtype = [gp.GRB.CONTINUOUS] * prob.n
        for j in prob.binary:
            vtype[j] = gp.GRB.BINARY
        x = model.addMVar(prob.n, lb=-gp.GRB.INFINITY, vtype=vtype)
        model.setObjective(0.5 * (x @ prob.P @ x) + prob.q @ x)
        a = prob.A.tocsr()
        lo, hi = np.isfinite(prob.l), np.isfinite(prob.u)
        model.addConstr(a[lo] @ x >= prob.l[lo])
        model.addConstr(a[hi] @ x <= prob.u[hi])
        model.Params.MIPGap = 1e-9
        model.optimize()
        assert model.Status == gp.GRB.OPTIMAL
        return float(model.ObjVal)


@pytest.mark.parametrize("seed", range(6))
def test_face_branching_matches_binary_branching_and_gurobi(seed: int) -> None:
    """Two points, two boxes (32 binaries): face and binary branching (each with OSQP and
    dense node solves) and Gurobi agree to 1e-6 relative."""
    prob = obstacle_miqp(seed, points=2, boxes=2)
    faces = BranchAndBound().solve(prob)
    faces_osqp = BranchAndBound(node_solver="osqp").solve(prob)
    binary = BranchAndBound(use_disjunctions=False).solve(prob)
    binary_osqp = BranchAndBound(use_disjunctions=False, node_solver="osqp").solve(prob)
    ref = _gurobi(prob)
    for res in (faces, faces_osqp, binary, binary_osqp):
        assert res.status is Status.OPTIMAL and res.x is not None
        assert prob.max_violation(res.x) <= 1e-6
        assert res.objective == pytest.approx(ref, rel=REL, abs=REL)


def test_face_branching_matches_brute_force_in_3d() -> None:
    """One point in space, one box (6 binaries): enumeration agrees."""
    prob = obstacle_miqp(4, points=1, boxes=1, dim=3)
    res = BranchAndBound().solve(prob)
    assert res.status is Status.OPTIMAL
    assert res.objective == pytest.approx(brute_force(prob), rel=REL, abs=REL)


def test_larger_instance_matches_scip() -> None:
    """Six points, five boxes (240 binaries, beyond Gurobi's free licence): SCIP agrees."""
    ps = pytest.importorskip("pyscipopt")
    prob = obstacle_miqp(2, points=6, boxes=5)
    res = BranchAndBound().solve(prob)
    assert res.status is Status.OPTIMAL and res.x is not None
    model = ps.Model()
    model.hideOutput()
    model.setParam("limits/gap", 1e-9)
    model.setParam("numerics/feastol", 1e-9)
    binary = set(prob.binary.tolist())
    x = [model.addVar(vtype="B") if j in binary else model.addVar(lb=None) for j in range(prob.n)]
    a = prob.A.tocsr()
    for r in range(prob.m):
        row = a[r].tocoo()
        expr = ps.quicksum(v * x[j] for j, v in zip(row.col, row.data, strict=True))
        if np.isfinite(prob.l[r]):
            model.addCons(expr >= prob.l[r])
        if np.isfinite(prob.u[r]):
            model.addCons(expr <= prob.u[r])
    n_c = prob.n - prob.binary.size
    w, v = np.linalg.eigh(prob.P.toarray()[:n_c, :n_c])
    z = [ps.quicksum(np.sqrt(w[k]) * v[j, k] * x[j] for j in range(n_c)) for k in range(n_c)]
    t = model.addVar(lb=None)
    lin = ps.quicksum(prob.q[j] * x[j] for j in range(n_c))
    model.addCons(0.5 * ps.quicksum(zk * zk for zk in z) + lin <= t)
    model.setObjective(t)
    model.optimize()
    assert model.getStatus() == "optimal"
    assert res.objective == pytest.approx(model.getObjVal(), rel=REL, abs=REL)


def test_hints_change_the_path_not_the_optimum() -> None:
    """Right, wrong and partial face hints all give the same optimum; the right one seeds
    the incumbent so the tree needs no more nodes than without it."""
    prob = obstacle_miqp(3, points=4, boxes=3)
    plain = BranchAndBound().solve(prob)
    assert plain.status is Status.OPTIMAL and plain.x is not None
    right = [int(np.argmin(plain.x[d.binaries])) for d in prob.disjunctions]
    wrong = [(f + 1) % 4 for f in right]
    partial = [f if k % 2 else -1 for k, f in enumerate(right)]
    for hint in (right, wrong, partial):
        res = BranchAndBound().solve(prob, face_hint=hint)
        assert res.status is Status.OPTIMAL
        assert res.objective == pytest.approx(plain.objective, rel=REL, abs=REL)
    assert BranchAndBound().solve(prob, face_hint=right).nodes <= plain.nodes


def test_node_limit_on_disjunctions_returns_true_gap() -> None:
    """With a one-node budget the answer is FEASIBLE/OPTIMAL with a bound below the optimum."""
    prob = obstacle_miqp(5, points=6, boxes=5)
    full = BranchAndBound().solve(prob)
    res = BranchAndBound(node_limit=1).solve(prob)
    assert res.bound <= full.objective + REL * abs(full.objective)
    if res.x is not None:
        assert prob.max_violation(res.x) <= 1e-6
        assert res.objective >= full.objective - REL * abs(full.objective)


def test_structure_checks() -> None:
    """Missing cardinality rows, two-sided faces and costed binaries are not condensed,
    and the solver still answers exactly by binary branching."""
    good = obstacle_miqp(1, points=1, boxes=1)
    condense(good)
    a = good.A.toarray()
    card = np.flatnonzero(
        np.all(a[:, :2] == 0.0, axis=1) & (np.isfinite(good.u)) & np.isinf(good.l)
    )
    keep = np.setdiff1d(np.arange(good.m), card)
    # Dropping the cardinality row allows "no face": not condensable.
    no_card = MIQP(
        good.P,
        good.q,
        sp.csc_matrix(a[keep]),
        good.l[keep],
        good.u[keep],
        good.binary,
        tuple(Disjunction(d.binaries, np.searchsorted(keep, d.rows)) for d in good.disjunctions),
    )
    with pytest.raises(NotCondensable, match="forbidding all faces"):
        condense(no_card)
    res = BranchAndBound().solve(no_card)
    assert res.status is Status.OPTIMAL
    assert res.objective == pytest.approx(brute_force(no_card), rel=REL, abs=REL)
    q = good.q.copy()
    q[good.binary[0]] = 0.1
    costed = MIQP(good.P, q, good.A, good.l, good.u, good.binary, good.disjunctions)
    with pytest.raises(NotCondensable, match="carry cost"):
        condense(costed)
    res = BranchAndBound().solve(costed)
    assert res.objective == pytest.approx(brute_force(costed), rel=REL, abs=REL)
    b = int(good.binary[0])  # a cost on a binary through P (a stored entry) is refused too
    p_binary = sp.csc_matrix(good.P) + sp.csc_matrix(([0.2], ([b], [b])), shape=good.P.shape)
    quadratic = MIQP(p_binary, good.q, good.A, good.l, good.u, good.binary, good.disjunctions)
    with pytest.raises(NotCondensable, match="carry cost"):
        condense(quadratic)
    res = BranchAndBound().solve(quadratic)
    assert res.objective == pytest.approx(brute_force(quadratic), rel=REL, abs=REL)


def test_duplicate_entries_condense_as_their_sum() -> None:
    """A constraint matrix with every entry stored as two halves (not canonical CSC) condenses
    to the same disjunctive QP, array for array, as the canonical one (x/2 + x/2 = x exactly)."""
    prob = obstacle_miqp(3, points=2, boxes=2)
    a = prob.A.tocsc()
    doubled = sp.csc_matrix(
        (np.repeat(a.data, 2) / 2.0, np.repeat(a.indices, 2), 2 * a.indptr), shape=a.shape
    )
    dup = MIQP(prob.P, prob.q, doubled, prob.l, prob.u, prob.binary, prob.disjunctions)
    assert dup.A.nnz == 2 * a.nnz and not dup.A.has_canonical_format
    want, got = condense(prob).qp, condense(dup).qp
    for name in ("P", "q", "A", "l", "u", "F", "face_l", "face_u", "relax_l", "relax_u"):
        assert np.array_equal(getattr(want, name), getattr(got, name)), name


def _broken(good: MIQP, a: np.ndarray, l: np.ndarray, u: np.ndarray) -> MIQP:
    """``good`` with constraint rows ``a, l, u`` (the first ``good.m`` in place), same hints."""
    return MIQP(good.P, good.q, sp.csc_matrix(a), l, u, good.binary, good.disjunctions)


def _hinted(good: MIQP, disjunctions: tuple[Disjunction, ...]) -> MIQP:
    """``good`` with other disjunction hints."""
    return MIQP(good.P, good.q, good.A, good.l, good.u, good.binary, disjunctions)


def test_each_structure_break_is_named_and_still_solved_exactly() -> None:
    """Every check of the condensation names what breaks (face row, row or disjunction), and
    the refused MIQP is still solved exactly by binary branching. One point, two boxes:
    binaries 2-5 (faces in rows 0-3, cardinality row 4) and 6-9 (rows 5-8, row 9); then the
    hints themselves broken (a binary or a row in two disjunctions, a binary in none) and a
    MIQP without continuous variables."""
    good = obstacle_miqp(2, points=1, boxes=2)
    a0, l0, u0 = good.A.toarray(), good.l, good.u
    assert [d.rows.tolist() for d in good.disjunctions] == [[0, 1, 2, 3], [5, 6, 7, 8]]
    cases = []
    a = a0.copy()
    a[0, 3] = 1.0  # face row 0 also holds binary 3
    cases.append((_broken(good, a, l0, u0), "face row 0 must hold exactly its binary 2"))
    a = a0.copy()
    a[1, :2] = 0.0  # face row 1 on its binary only
    cases.append((_broken(good, a, l0, u0), "face row 1 holds no continuous variable"))
    u = u0.copy()
    u[2] = 50.0  # face row 2 bounded on both sides
    cases.append((_broken(good, a0, l0, u), "face row 2 is not one-sided"))
    a = a0.copy()
    a[4, 0] = 1.0  # the cardinality row on a continuous variable
    cases.append((_broken(good, a, l0, u0), "row 4 mixes continuous variables"))
    a = a0.copy()
    a[4, 6] = 1.0  # the cardinality row on a binary of the other box
    cases.append((_broken(good, a, l0, u0), "row 4 couples binaries of several disjunctions"))
    row = np.zeros((1, good.n))
    row[0, 2] = 1.0  # b_2 >= 1: face 0 (holding at b_2 = 0) can never hold alone
    forbid = np.vstack([a0, row]), np.append(l0, 1.0), np.append(u0, np.inf)
    cases.append((_broken(good, *forbid), f"row {good.m} forbids enforcing a single face"))
    row = np.zeros((1, good.n))
    row[0, [2, 3]] = 1.0  # b_2 + b_3 <= 1 (both relax at 1): face 2 or 3 alone breaks it
    partial = np.vstack([a0, row]), np.append(l0, -np.inf), np.append(u0, 1.0)
    cases.append((_broken(good, *partial), f"row {good.m} forbids enforcing a single face"))
    u = u0.copy()
    u[4] = np.inf  # box 0's cardinality row no longer rejects "all faces relaxed"
    cases.append((_broken(good, a0, l0, u), "disjunction 0 has no row forbidding all faces"))
    keep = np.setdiff1d(np.arange(good.m), [4, 9])  # no binary-only row at all
    hints = tuple(Disjunction(d.binaries, np.searchsorted(keep, d.rows)) for d in good.disjunctions)
    no_rows = MIQP(good.P, good.q, sp.csc_matrix(a0[keep]), l0[keep], u0[keep], good.binary, hints)
    cases.append((no_rows, r"no row forbidding all faces relaxed \(add sum b <= K - 1 rows\)"))
    d0, d1 = good.disjunctions
    shared = Disjunction(np.append(d1.binaries[:3], d0.binaries[0]), d1.rows)
    cases.append((_hinted(good, (d0, shared)), "a binary belongs to two disjunctions"))
    cases.append((_hinted(good, (d0,)), f"binary {int(d1.binaries[0])} is in no disjunction"))
    same_row = Disjunction(d1.binaries, np.append(d1.rows[:3], d0.rows[0]))
    cases.append((_hinted(good, (d0, same_row)), "a row is the face of two binaries"))
    only_binaries = MIQP(
        np.zeros((2, 2)),
        np.zeros(2),
        [[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]],
        [-np.inf, -np.inf, -np.inf],
        [1.0, 1.0, 1.0],
        [0, 1],
        (Disjunction(np.array([0, 1]), np.array([0, 1])),),
    )
    cases.append((only_binaries, "no continuous variables"))
    faces = hint_faces(good.disjunctions)
    with pytest.raises(NotCondensable, match="variable 0 of a face is not binary"):
        sizes = faces[2].copy()
        sizes[-1] += 1  # box 1 gains a face: continuous variable 0 on arena row 10
        condense_faces(good, np.append(faces[0], 0), np.append(faces[1], 10), sizes)
    with pytest.raises(ValueError, match="one entry per face"):
        condense_faces(good, faces[0], faces[1][:-1], faces[2])
    with pytest.raises(ValueError, match=r"rows in \[0, "):
        condense_faces(good, faces[0], np.append(faces[1][:-1], good.m), faces[2])
    for prob, message in cases:
        with pytest.raises(NotCondensable, match=message):
            condense(prob)
        res = BranchAndBound().solve(prob)
        assert res.objective == pytest.approx(brute_force(prob), rel=REL, abs=REL), message
