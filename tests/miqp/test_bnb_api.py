"""Issue 4, criterion 2: shapes, infinite bounds, equality rows, sparse/dense input, warm start."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from miqp_cases import brute_force, random_miqp

from mjformation.miqp import MIQP, BranchAndBound, Disjunction, Status

REL = 1e-6


def _tiny() -> dict[str, object]:
    return {
        "P": np.eye(2),
        "q": np.array([-1.0, 0.3]),
        "A": np.array([[1.0, 1.0]]),
        "l": np.array([-np.inf]),
        "u": np.array([1.5]),
        "binary": [1],
    }


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"P": np.eye(3)}, "P has shape"),
        ({"P": np.array([[1.0, 2.0], [0.0, 1.0]])}, "symmetric"),
        ({"A": np.ones((1, 3))}, "A has 3 columns"),
        ({"l": np.zeros(2)}, "l has shape"),
        ({"u": np.array([np.nan])}, "u holds NaN"),
        ({"l": np.array([2.0])}, "exceeds"),
        ({"binary": [2]}, "binary indices"),
        ({"q": np.array([np.inf, 0.0])}, "q holds"),
        ({"A": np.array([[np.inf, 1.0]])}, "A holds NaN or infinite"),
    ],
)
def test_shape_and_value_errors_name_the_field(change: dict[str, object], message: str) -> None:
    """MIQP construction rejects malformed data with a message naming the field."""
    args = _tiny() | change
    with pytest.raises(ValueError, match=message):
        MIQP(**args)  # type: ignore[arg-type]


def test_solver_argument_errors() -> None:
    """Bad incumbent shape, face hints and limits are reported, not ignored."""
    prob = MIQP(**_tiny())  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="incumbent has shape"):
        BranchAndBound().solve(prob, incumbent=np.zeros(3))
    with pytest.raises(ValueError, match="time_limit"):
        BranchAndBound(time_limit=0.0)
    with pytest.raises(ValueError, match="node_limit"):
        BranchAndBound(node_limit=0)
    P = np.zeros((3, 3))
    P[0, 0] = 1.0
    A = np.array([[1.0, 5.0, 0.0], [1.0, 0.0, -5.0], [0.0, 1.0, 1.0]])
    dis = Disjunction(np.array([1, 2]), np.array([0, 1]))
    prob_d = MIQP(P, [0.0, 0, 0], A, [1.0, -np.inf, -np.inf], [np.inf, -1.0, 1.0], [1, 2], (dis,))
    with pytest.raises(ValueError, match="face_hint has 2 entries"):
        BranchAndBound().solve(prob_d, face_hint=[0, 1])
    for bad in ([2], [-2], np.array([5])):  # beyond the faces, below -1, as an array too
        with pytest.raises(ValueError, match="face_hint entries"):
            BranchAndBound().solve(prob_d, face_hint=bad)
    for fine in ([-1], [0], [1], np.array([1])):  # unknown, and each of the two faces
        assert BranchAndBound().solve(prob_d, face_hint=fine).status is Status.OPTIMAL


def test_infinite_bounds_and_equality_rows() -> None:
    """Free rows, one-sided rows and equalities: the optimum of a hand-solvable MIQP.

    min (x0 - 2.3)^2 + (x1 - b)^2 with x0 + x1 = 3, x0 free above, b binary:
    b = 1 gives x0 = 2.15, x1 = 0.85 (cost 0.045); b = 0 gives x0 = 2.65, x1 = 0.35 (0.245).
    """
    P = np.array([[2.0, 0.0, 0.0], [0.0, 2.0, -2.0], [0.0, -2.0, 2.0]])
    q = np.array([-4.6, 0.0, 0.0])
    A = np.array([[1.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 1.0]])
    l = np.array([3.0, -np.inf, -np.inf])
    u = np.array([3.0, np.inf, np.inf])
    prob = MIQP(P, q, A, l, u, binary=[2])
    res = BranchAndBound().solve(prob)
    assert res.status is Status.OPTIMAL
    assert res.x is not None
    np.testing.assert_allclose(res.x, [2.15, 0.85, 1.0], atol=1e-7)
    assert res.objective + 2.3**2 == pytest.approx(0.045, abs=1e-9)


def test_sparse_and_dense_input_agree() -> None:
    """The same MIQP given densely and as scipy.sparse gives the same answer."""
    dense = random_miqp(11, n_bin=6, n_cont=4, m=7)
    sparse = MIQP(
        sp.csr_matrix(dense.P.toarray()),
        dense.q,
        sp.coo_matrix(dense.A.toarray()),
        dense.l,
        dense.u,
        binary=dense.binary,
    )
    a = BranchAndBound().solve(
        MIQP(dense.P.toarray(), dense.q, dense.A.toarray(), dense.l, dense.u, binary=dense.binary)
    )
    b = BranchAndBound().solve(sparse)
    assert a.status is b.status
    assert a.objective == pytest.approx(b.objective, rel=1e-12, abs=1e-12)


def test_warm_start_incumbent_is_used_and_bad_one_ignored() -> None:
    """An optimal incumbent is kept (no worse answer, no more nodes); an infeasible one is
    ignored."""
    prob = random_miqp(5, n_bin=9, n_cont=4, m=6, infinite_bounds=False)
    best = brute_force(prob)
    cold = BranchAndBound().solve(prob)
    assert cold.status is Status.OPTIMAL and cold.x is not None
    warm = BranchAndBound().solve(prob, incumbent=cold.x)
    assert warm.status is Status.OPTIMAL
    assert warm.objective == pytest.approx(best, rel=REL, abs=REL)
    assert warm.nodes <= cold.nodes
    bad = np.full(prob.n, 7.0)
    res = BranchAndBound().solve(prob, incumbent=bad)
    assert res.status is Status.OPTIMAL
    assert res.objective == pytest.approx(best, rel=REL, abs=REL)


def test_warm_start_with_node_limit_returns_the_incumbent() -> None:
    """With one node only, the caller's incumbent (re-solved exactly) is what comes back."""
    prob = random_miqp(21, n_bin=10, n_cont=5, m=8, infinite_bounds=False)
    best = BranchAndBound().solve(prob)
    assert best.x is not None
    res = BranchAndBound(node_limit=1).solve(prob, incumbent=best.x)
    assert res.status in (Status.FEASIBLE, Status.OPTIMAL)
    assert res.objective <= best.objective + REL * max(1.0, abs(best.objective))


def test_no_binaries_is_a_qp() -> None:
    """Without binaries the result is the QP optimum: min |x - (1, 2)|^2, x0 + x1 <= 1."""
    prob = MIQP(2 * np.eye(2), [-2.0, -4.0], [[1.0, 1.0]], [-np.inf], [1.0])
    res = BranchAndBound().solve(prob)
    assert res.status is Status.OPTIMAL and res.x is not None
    np.testing.assert_allclose(res.x, [0.0, 1.0], atol=1e-8)


def test_infeasible_and_unbounded() -> None:
    """Binary parity conflict is INFEASIBLE; a cost-free direction with linear cost is
    UNBOUNDED."""
    infeasible = MIQP(
        np.eye(2), [0.0, 0.0], [[1.0, 1.0], [1.0, -1.0]], [0.4, 0.2], [0.6, 0.8], binary=[0, 1]
    )
    res = BranchAndBound().solve(infeasible)
    assert res.status is Status.INFEASIBLE and res.x is None and res.objective == np.inf
    unbounded = MIQP(np.diag([1.0, 0.0]), [0.0, 1.0], [[1.0, 0.0]], [-np.inf], [np.inf], binary=[0])
    assert BranchAndBound().solve(unbounded).status is Status.UNBOUNDED


@pytest.mark.parametrize(
    ("P", "message"),
    [
        (np.array([[1.0, 0.0], [0.0, -1.0]]), "smallest eigenvalue -1 "),
        (np.diag([1.0, -1e-7]), "smallest eigenvalue -1e-07"),
    ],
)
def test_nonconvex_cost_is_rejected_naming_the_eigenvalue(P: np.ndarray, message: str) -> None:
    """An indefinite P (even by -1e-7) is a ValueError naming its smallest eigenvalue, not an
    OSQP exception or a wrong OPTIMAL."""
    with pytest.raises(ValueError, match=message):
        MIQP(P, [0.0, 1.0], [[1.0, 1.0]], [-1.0], [1.0], binary=[0])


def test_psd_tolerance_accepts_round_off() -> None:
    """A PSD matrix with round-off level negative eigenvalues (1e-13) is accepted."""
    v = np.array([[1.0, 1.0], [1.0, -1.0]]) / np.sqrt(2.0)
    P = v @ np.diag([2.0, -1e-13]) @ v.T
    MIQP(0.5 * (P + P.T), [0.0, 0.0], [[1.0, 0.0]], [-1.0], [1.0], binary=[0])


def test_badly_scaled_cost_is_rejected() -> None:
    """q of 3e15 on a feasible box: a ValueError asking to rescale, never INFEASIBLE."""
    with pytest.raises(ValueError, match=r"q holds an entry of magnitude 3e\+15.*rescale"):
        MIQP(np.eye(2), [3e15, 0.0], np.eye(2), [-1.0, -1.0], [1.0, 1.0], binary=[0])


def test_empty_problem_and_fractional_binary_index_are_rejected() -> None:
    """n = 0 and binary=[0.7] are ValueErrors naming the field."""
    with pytest.raises(ValueError, match="n >= 1"):
        MIQP(np.zeros((0, 0)), [], np.zeros((0, 0)), [], [])
    with pytest.raises(ValueError, match="binary indices must be integers"):
        MIQP(np.eye(2), [0.0, 0.0], [[1.0, 1.0]], [-1.0], [1.0], binary=[0.7])


def test_osqp_path_writes_nothing_to_stdout_or_stderr(capfd: pytest.CaptureFixture[str]) -> None:
    """OSQP-node solves, feasible and infeasible, leave the C-level streams silent."""
    prob = random_miqp(3, n_bin=6, n_cont=4, m=6)
    BranchAndBound(node_solver="osqp").solve(prob)
    infeasible = MIQP(
        np.eye(2), [0.0, 0.0], [[1.0, 1.0], [1.0, -1.0]], [0.4, 0.2], [0.6, 0.8], binary=[0, 1]
    )
    assert BranchAndBound(node_solver="osqp").solve(infeasible).status is Status.INFEASIBLE
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_time_limit_forecasts_the_next_node(monkeypatch: pytest.MonkeyPatch) -> None:
    """A node is started only if it would end within the limit taking as long as the slowest
    node so far. On a clock that advances exactly 1 ms per node, a 10.5 ms limit allows 10
    nodes (ending at 10 ms), not an 11th that would end at 11 ms."""
    from mjformation.miqp import bnb, search

    clock = [0.0]
    monkeypatch.setattr(bnb.time, "perf_counter", lambda: clock[0])
    process = search.Search.process

    def one_ms(self: search.Search, node: search.Node) -> None:
        process(self, node)
        clock[0] += 1e-3

    monkeypatch.setattr(search.Search, "process", one_ms)
    prob = random_miqp(7, n_bin=24, n_cont=20, m=30, infinite_bounds=False)
    assert BranchAndBound(node_solver="daqp").solve(prob).nodes > 20  # longer than the limit
    clock[0] = 0.0
    res = BranchAndBound(time_limit=10.5e-3, node_solver="daqp").solve(prob)
    assert res.nodes == 10
    assert res.solve_time == pytest.approx(10e-3)
    assert res.status in (Status.FEASIBLE, Status.NO_SOLUTION)


def test_time_limit_is_checked_before_every_node() -> None:
    """A search much longer than the limit stops within about one node's work of it: the
    overshoot stays under three times the full solve's mean time per node (plus 50 ms for a
    loaded machine), with an honest status."""
    prob = random_miqp(7, n_bin=24, n_cont=20, m=30, infinite_bounds=False)
    full = BranchAndBound(node_solver="osqp").solve(prob)
    limit = 0.25 * full.solve_time
    res = BranchAndBound(time_limit=limit, node_solver="osqp").solve(prob)
    assert res.nodes < full.nodes
    assert res.status in (Status.FEASIBLE, Status.NO_SOLUTION)
    assert res.solve_time <= limit + 3.0 * full.solve_time / full.nodes + 0.05
