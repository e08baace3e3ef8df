"""DAQP node solves under the search's cutoff: a cut is cheaper than the solve it replaces and
proves that the node's optimum exceeds the cutoff; above the optimum the cutoff changes
nothing; leaves (exact solves) never see it."""

from __future__ import annotations

import numpy as np
import pytest

from mjformation.miqp.node_dense import CUTOFF_MARGIN, DenseNodeQP
from mjformation.miqp.node_qp import NodeStatus


def _parent_and_child(seed: int) -> tuple[DenseNodeQP, tuple[np.ndarray, ...]]:
    """A QP with 30 random rows on 40 variables, and bounds ``(l, u, l_child, u_child)``: the
    child fixes the first variable far from the parent's optimum, as fixing a binary to 1
    does."""
    rng = np.random.default_rng(seed)
    n, m = 40, 30
    root = rng.standard_normal((n, n))
    P = root @ root.T / n + 0.1 * np.eye(n)
    q = rng.standard_normal(n)
    A = np.vstack([rng.standard_normal((m, n)), np.eye(n)[:1]])
    l = np.concatenate([-np.full(m, 0.2), [-np.inf]])
    u = np.concatenate([np.full(m, 0.2), [np.inf]])
    l_child, u_child = l.copy(), u.copy()
    l_child[-1] = u_child[-1] = 3.0
    return DenseNodeQP(P, q, A), (l, u, l_child, u_child)


def _objective(qp: DenseNodeQP, x: np.ndarray) -> float:
    return float(0.5 * x @ qp._p @ x + qp._q @ x)


@pytest.mark.parametrize("seed", range(6))
def test_a_cut_proves_the_optimum_lies_above_the_cutoff(seed: int) -> None:
    """Cold solves: a cut closes the node just above the cutoff, in fewer iterations than the
    solve it replaces. Warm solves are never cut (from the parent's working set DAQP's bound
    is no proof): with any cutoff they give the warm optimum, to the last bit."""
    qp, (l, u, l_child, u_child) = _parent_and_child(seed)
    parent = qp.solve(l, u, None, None)
    full = qp.solve(l_child, u_child, None, None)
    warm = qp.solve(l_child, u_child, None, parent.y)
    assert parent.status is full.status is warm.status is NodeStatus.SOLVED
    low, best = _objective(qp, parent.x), _objective(qp, full.x)
    assert best > low + 1.0  # the fixing moves the optimum far
    for share in (0.2, 0.6, 0.95):
        cutoff = low + share * (best - low)
        cut = qp.solve(l_child, u_child, None, None, cutoff=cutoff)
        assert cut.status is NodeStatus.CUT
        assert cutoff < cut.bound <= best  # closed just above the cutoff
        if share < 0.9:
            assert cut.iterations < full.iterations  # the point: fewer iterations
        uncut = qp.solve(l_child, u_child, None, parent.y, cutoff=cutoff)
        assert uncut.status is NodeStatus.SOLVED and uncut.iterations == warm.iterations
        np.testing.assert_array_equal(uncut.x, warm.x)
    # The margin: a cutoff a quarter margin below the optimum may not cut (DAQP's bound lies
    # above the optimum), one four margins below must (DAQP passes it at the latest when
    # optimal).
    shift = 0.5 * qp._q @ np.linalg.solve(qp._p, qp._q)
    margin = CUTOFF_MARGIN * max(1.0, abs(best), shift)
    near = qp.solve(l_child, u_child, None, None, cutoff=best - 0.25 * margin)
    assert near.status is NodeStatus.SOLVED
    assert qp.solve(l_child, u_child, None, None, cutoff=best - 4 * margin).status is (
        NodeStatus.CUT
    )
    # A cutoff the optimum does not reach changes nothing, to the last bit.
    above = qp.solve(l_child, u_child, None, None, cutoff=best + 1e-6 * max(1.0, abs(best)))
    assert above.status is NodeStatus.SOLVED and above.iterations == full.iterations
    np.testing.assert_array_equal(above.x, full.x)
    # A leaf's exact solve after a cut ignores the cutoff.
    qp.solve(l_child, u_child, None, None, cutoff=low)
    exact = qp.exact(l_child, u_child)
    assert exact is not None
    assert exact.objective == pytest.approx(best, rel=1e-12, abs=1e-12)


def test_the_search_settles_nodes_by_cuts_with_the_same_answer(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Binary branching on random MIQPs: with cuts (cold node solves only) the search
    returns the brute-force optimum, the same as without them, and spends no more DAQP
    iterations (node and leaf solves together; 1775 both here: the nodes are warm)."""
    from miqp_cases import brute_force, random_miqp

    from mjformation.miqp import BranchAndBound, Status

    problems = [random_miqp(seed, n_bin=7, n_cont=6, m=10) for seed in range(12)]
    solver = BranchAndBound(node_solver="daqp")
    with_cuts = [solver.solve(p) for p in problems]
    monkeypatch.setattr(DenseNodeQP, "_set_cutoff", lambda self, cutoff: None)  # never cut
    without = [solver.solve(p) for p in problems]
    for prob, cut, plain in zip(problems, with_cuts, without, strict=True):
        best = brute_force(prob)
        if np.isinf(best):
            assert cut.status is plain.status is Status.INFEASIBLE
            continue
        assert cut.status is Status.OPTIMAL and plain.status is Status.OPTIMAL
        assert cut.objective == pytest.approx(best, rel=1e-6, abs=1e-6)
        assert cut.objective == pytest.approx(plain.objective, rel=1e-9, abs=1e-9)

    def spent(results: list) -> int:  # type: ignore[type-arg]
        return sum(r.qp_iterations + r.leaf_iterations for r in results)

    assert spent(with_cuts) <= spent(without)


def test_no_cuts_when_the_shift_cannot_be_trusted() -> None:
    """With ``cond(R) = 1e9`` (``P = R'R``) the rounding of ``1/2 q'P^-1 q`` could pass the
    cut margin; DAQP runs proximal-point iterations there and gets no objective bound: no cut,
    whatever the cutoff."""
    P = np.diag([1.0, 1e-18])  # cond(R) = 1e9
    qp = DenseNodeQP(P, np.array([1.0, 1e-12]), np.eye(2))
    l, u = np.array([2.0, -1.0]), np.array([2.0, 1.0])  # x_0 = 2: optimum 4
    sol = qp.solve(l, u, None, None, cutoff=-10.0)
    assert sol.status is NodeStatus.SOLVED and sol.x[0] == pytest.approx(2.0)
    well = DenseNodeQP(np.eye(2), np.array([1.0, 0.0]), np.eye(2))
    assert well.solve(l, u, None, None, cutoff=-10.0).status is NodeStatus.CUT


def _same_solution(a: object, b: object) -> None:
    """Two node or exact solutions equal to the last bit (point, multipliers, status,
    iterations and a cut's bound)."""
    assert a is not None and b is not None
    np.testing.assert_array_equal(a.x, b.x)  # type: ignore[attr-defined]
    np.testing.assert_array_equal(a.y, b.y)  # type: ignore[attr-defined]
    assert a.iterations == b.iterations  # type: ignore[attr-defined]
    assert getattr(a, "status", None) is getattr(b, "status", None)
    assert getattr(a, "bound", None) == getattr(b, "bound", None)


def test_a_recosted_workspace_solves_as_a_new_one_to_the_last_bit() -> None:
    """A workspace worn by a search (warm starts, cuts) and then re-costed gives the bits of a
    workspace set up for the new cost: node solves cold, warm and cut, and the exact solve."""
    worn, (l, u, l_child, u_child) = _parent_and_child(1)
    P, A = worn._p, worn._a
    parent = worn.solve(l, u, None, None)
    worn.solve(l_child, u_child, None, parent.y, cutoff=_objective(worn, parent.x) + 0.1)
    worn.solve(l_child, u_child, None, None, cutoff=_objective(worn, parent.x) + 0.1)
    worn.exact(l_child, u_child)
    q = np.random.default_rng(9).standard_normal(worn.n)
    assert worn.serves(P, A)
    worn.recost(q)
    new = DenseNodeQP(P, q, A)
    first_new, first_worn = new.solve(l, u, None, None), worn.solve(l, u, None, None)
    _same_solution(first_worn, first_new)
    cutoff = _objective(new, first_new.x) + 0.5
    cut = new.solve(l_child, u_child, None, None, cutoff=cutoff)
    assert cut.status is NodeStatus.CUT  # the cut path is among those compared
    for y0, bound in ((None, np.inf), (first_new.y, np.inf), (None, cutoff)):
        _same_solution(
            worn.solve(l_child, u_child, None, y0, cutoff=bound),
            new.solve(l_child, u_child, None, y0, cutoff=bound),
        )
    _same_solution(worn.exact(l_child, u_child), new.exact(l_child, u_child))


def test_a_proximal_workspace_is_never_taken_over() -> None:
    """Under proximal-point iterations (``cond(P) = 1e12``) DAQP starts from where its last
    solve ended: a re-costed workspace gave other bits than a new one (5e-8 apart in x), so
    such a workspace serves no later solve."""
    qp, (l, u, _, _) = _parent_and_child(1)
    vecs, _ = np.linalg.qr(np.random.default_rng(5).standard_normal((qp.n, qp.n)))
    P = (vecs * np.logspace(0.0, -12.0, qp.n)) @ vecs.T
    P = 0.5 * (P + P.T)
    worn = DenseNodeQP(P, qp._q, qp._a)
    assert worn._proximal
    worn.solve(l, u, None, None)
    assert not worn.serves(P, qp._a)


def test_a_workspace_serves_only_the_bits_it_was_set_up_with() -> None:
    """``serves``: the same P and rows, also as other arrays with the same bits; not a row
    changed in its last bit, a zero of the other sign, another row count, or another P."""
    qp, _ = _parent_and_child(2)
    P, A = qp._p.copy(), qp._a.copy()
    assert qp.serves(P, A)
    nudged = A.copy()
    nudged[3, 4] = np.nextafter(nudged[3, 4], np.inf)
    signed = A.copy()
    signed[0, 0] = 0.0
    zero = DenseNodeQP(P, qp._q, signed)
    signed[0, 0] = -0.0
    assert not qp.serves(P, nudged)
    assert zero.serves(P, np.where(signed == 0.0, 0.0, signed)) and not zero.serves(P, signed)
    assert not qp.serves(P, A[:-1])
    assert not qp.serves(2.0 * P, A)
