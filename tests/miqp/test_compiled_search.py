"""The compiled binary search and its dual active-set solver: exact against DAQP and Gurobi,
honest bounds and limits, and the general search when it does not apply."""

from __future__ import annotations

import signal
import time
from typing import Any

import numpy as np
import pytest
import scipy.sparse as sp
from miqp_cases import assert_matches_gurobi, exact_qp, random_miqp

from benchmarks.hostile_miqp import facility, ill_conditioned
from benchmarks.random_miqp import random_miqp as benchmark_miqp
from mjformation.miqp import MIQP, BranchAndBound, Status, bnb
from mjformation.miqp.compiled_search import (
    CUT,
    EXHAUSTED,
    FAILED,
    INFEASIBLE,
    LIMIT,
    NOT_APPLICABLE,
    OPTIMAL,
    POINT_FAILED,
    CompiledOutcome,
    _check,
    solve_compiled,
    solve_from,
)
from mjformation.miqp.detect import detect_disjunctions

COMPILED = "goldfarb-idnani"


def _root_state(P: np.ndarray, c: np.ndarray, m: int) -> dict[str, np.ndarray]:
    """The unconstrained minimizer as a :func:`solve_from` state (no active constraint)."""
    n = P.shape[0]
    JT = np.ascontiguousarray(np.linalg.inv(np.linalg.cholesky(P)))
    x = -(JT.T @ (JT @ c))
    return {
        "JT": JT,
        "R": np.zeros((n, n)),
        "x": x,
        "u": np.zeros(n),
        "act": np.zeros(n, dtype=np.int64),
        "active": np.zeros(2 * m, dtype=bool),
        "count": np.zeros(1, dtype=np.int64),
        "value": np.array([0.5 * c @ x]),
        "work": np.zeros((3, n)),
    }


def _random_qp(seed: int) -> tuple[np.ndarray, ...]:
    """A definite QP with unit rows, some one-sided, some equalities; some infeasible."""
    rng = np.random.default_rng(seed)
    n, m = int(rng.integers(2, 12)), int(rng.integers(1, 16))
    L = rng.standard_normal((n, n))
    P = L @ L.T + 0.05 * np.eye(n)
    c = rng.standard_normal(n) * 3.0
    A = rng.standard_normal((m, n))
    A /= np.linalg.norm(A, axis=1, keepdims=True)
    lo = rng.standard_normal(m) - rng.uniform(0.0, 1.5, m)
    hi = lo + rng.uniform(0.0, 2.0, m)
    lo[rng.random(m) < 0.2] = -np.inf
    hi[rng.random(m) < 0.2] = np.inf
    eq = rng.random(m) < 0.15
    hi[eq] = lo[eq] = np.where(np.isfinite(lo[eq]), lo[eq], 0.0)
    return P, c, A, lo, hi


@pytest.mark.parametrize("seed", range(60))
def test_dual_active_set_solves_qps_exactly(seed: int) -> None:
    """From the unconstrained minimizer: OPTIMAL at DAQP's verified optimum (1e-9 relative,
    rows within 1e-8) or INFEASIBLE exactly when DAQP and the LP say so."""
    P, c, A, lo, hi = _random_qp(seed)
    ref = exact_qp(P, c, A, lo, hi)
    s = _root_state(P, c, A.shape[0])
    outcome, steps = solve_from(A, lo, hi, **s, cutoff=np.inf, max_iter=1000)
    if ref is None:
        assert outcome == INFEASIBLE
        return
    assert outcome == OPTIMAL and steps <= 1000
    x = s["x"]
    objective = 0.5 * x @ P @ x + c @ x
    assert abs(objective - ref[0]) <= 1e-9 * max(1.0, abs(ref[0]))
    assert abs(s["value"][0] - objective) <= 1e-9 * max(1.0, abs(objective))
    ax = A @ x
    assert np.all(ax >= lo - 1e-8) and np.all(ax <= hi + 1e-8)


def test_a_cut_solve_stops_below_the_optimum() -> None:
    """With a cutoff halfway between the unconstrained minimum and the optimum the solve ends
    CUT, its objective between the cutoff and the optimum (every iterate is a lower bound): on
    each of the first 30 random QPs that is feasible with a constrained optimum (19 of them)."""
    checked = 0
    for seed in range(30):
        P, c, A, lo, hi = _random_qp(seed)
        ref = exact_qp(P, c, A, lo, hi)
        s0 = _root_state(P, c, A.shape[0])
        if ref is None or ref[0] - s0["value"][0] < 1e-6:
            continue  # infeasible, or the unconstrained minimizer is optimal
        cutoff = s0["value"][0] + 0.5 * (ref[0] - s0["value"][0])
        outcome, _ = solve_from(A, lo, hi, **s0, cutoff=cutoff, max_iter=1000)
        assert outcome == CUT
        assert cutoff <= s0["value"][0] <= ref[0] + 1e-9 * max(1.0, abs(ref[0]))
        checked += 1
    assert checked == 19


@pytest.mark.parametrize(("size", "seed"), [((30, 20, 5), 0), ((30, 20, 5), 3), ((80, 100, 10), 1)])
def test_auto_searches_definite_miqps_compiled_and_exactly(
    size: tuple[int, int, int], seed: int
) -> None:
    """Random benchmark MIQPs (definite cost): "auto" runs the compiled search and proves
    Gurobi's optimum."""
    prob = benchmark_miqp(*size, seed=1000 * size[0] + seed)
    assert BranchAndBound().solve(prob).node_solver == COMPILED
    assert_matches_gurobi(prob, BranchAndBound())


def test_auto_searches_up_to_dense_max_vars_without_osqp() -> None:
    """250 variables (beyond Gurobi's bundled licence): "auto" runs the compiled search or
    DAQP's, up to :data:`~mjformation.miqp.bnb.DENSE_MAX_VARS` (its nodes had run on OSQP,
    4-13x slower at 220 variables), and proves CPLEX's optimum (-5.392122791669876, gap 1e-9,
    recorded: CPLEX is a benchmark extra, not a test one)."""
    prob = benchmark_miqp(250, 300, 12, seed=7)
    res = BranchAndBound().solve(prob)
    assert res.node_solver in (COMPILED, "daqp") and res.status is Status.OPTIMAL
    assert res.objective == pytest.approx(-5.392122791669876, rel=1e-6)
    assert res.x is not None and prob.max_violation(res.x) <= 1e-6


def test_the_compiled_search_needs_a_definite_well_conditioned_cost_without_big_m() -> None:
    """Big-M rows, an ill-conditioned cost, a bounded zero row and an explicit node solver
    keep the general search; cost-free binaries are made definite (the exact eps term) and
    searched compiled."""

    def applies(prob: MIQP) -> bool:
        return bool(solve_compiled(prob, 1e-6, 1e-5, 1e-6).status != NOT_APPLICABLE)

    assert not applies(facility(0))
    assert not applies(ill_conditioned(94))
    prob = random_miqp(3, n_bin=6, n_cont=4, m=8)
    assert BranchAndBound(node_solver="daqp").solve(prob).node_solver == "daqp"
    free = random_miqp(3, n_bin=6, n_cont=4, m=8)
    P = free.P.toarray()
    P[:6, :] = P[:, :6] = 0.0
    P[6:, 6:] += np.eye(4)
    cost_free = MIQP(P, free.q, free.A, free.l, free.u, binary=free.binary)
    assert applies(cost_free)
    zero_row = MIQP(
        free.P,
        free.q,
        np.vstack([free.A.toarray(), np.zeros((1, 10))]),
        np.r_[free.l, -1.0],
        np.r_[free.u, 1.0],
        binary=free.binary,
    )
    assert not applies(zero_row)  # no unit normal: the general search takes it
    rng = np.random.default_rng(0)
    wide = MIQP(np.eye(200), rng.standard_normal(200), np.ones((1, 200)), [-1.0], [50.0],
                binary=np.arange(100))  # fmt: skip
    assert not applies(wide)  # a dive's factors would exceed MAX_STACK


def test_the_compiled_search_reads_the_sparse_arrays_as_toarray_does() -> None:
    """A MIQP whose CSC matrices hold duplicate entries (kept as given, summed by
    ``toarray``) is the MIQP of the summed matrices: the same optimum and nodes."""
    prob = random_miqp(3, n_bin=6, n_cont=4, m=8)

    def split(mat: sp.csc_matrix) -> sp.csc_matrix:
        """``mat`` with every entry stored as two halves."""
        coo = mat.tocoo()
        rows, cols = np.r_[coo.row, coo.row], np.r_[coo.col, coo.col]
        data = np.r_[0.5 * coo.data, 0.5 * coo.data]
        order = np.lexsort((rows, cols))
        indptr = np.searchsorted(cols[order], np.arange(mat.shape[1] + 1))
        return sp.csc_matrix((data[order], rows[order], indptr), shape=mat.shape)

    doubled = MIQP(split(prob.P), prob.q, split(prob.A), prob.l, prob.u, binary=prob.binary)
    assert doubled.A.nnz == 2 * prob.A.nnz and doubled.P.nnz == 2 * prob.P.nnz
    res, ref = BranchAndBound().solve(doubled), BranchAndBound().solve(prob)
    assert res.node_solver == COMPILED and res.status is Status.OPTIMAL
    assert res.nodes == ref.nodes
    assert res.objective == pytest.approx(ref.objective, rel=1e-12)


def test_a_failed_compiled_search_hands_over_to_the_general_one(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A node solve that does not converge: the DAQP search solves the problem instead, its
    nodes counted after the compiled search's against the node limit."""
    prob = random_miqp(3, n_bin=10, n_cont=5, m=8)
    expected = BranchAndBound(node_solver="daqp").solve(prob)
    assert expected.status is Status.OPTIMAL and expected.nodes > 5
    failed = CompiledOutcome(FAILED, None, np.inf, -np.inf, 3, 7, 0.0)
    monkeypatch.setattr(bnb, "solve_compiled", lambda *args, **kwargs: failed)
    res = BranchAndBound().solve(prob)
    assert res.node_solver == "daqp"
    assert res.status is expected.status and res.objective == pytest.approx(expected.objective)
    assert res.nodes == expected.nodes + 3
    limited = BranchAndBound(node_limit=5).solve(prob)
    assert limited.nodes == 5 and limited.status is not Status.OPTIMAL


def test_a_compiled_node_starts_only_if_it_would_end_by_the_deadline() -> None:
    """No node after the deadline, none whose forecast (the slowest node so far, at first the
    caller's) would end after it, and nodes while there is time, up to the node limit."""
    prob = random_miqp(7, n_bin=24, n_cont=20, m=30, infinite_bounds=False)

    def search(**limits: Any) -> CompiledOutcome:
        return solve_compiled(prob, 1e-6, 1e-5, 1e-6, **limits)

    past = search(deadline=time.perf_counter() - 1e-3)
    assert past.status == LIMIT and past.nodes == 0 and past.x is None
    assert past.bound == -np.inf  # the root, not solved, bounds nothing
    slow = search(deadline=time.perf_counter() + 5.0, forecast=10.0)
    assert slow.status == LIMIT and slow.nodes == 0
    two = search(max_nodes=2, deadline=time.perf_counter() + 5.0)
    assert two.status == LIMIT and two.nodes == 2 and two.slowest > 0.0
    full = search(deadline=time.perf_counter() + 5.0)
    assert full.status == EXHAUSTED and full.nodes > 20


def test_a_compiled_time_limit_stops_near_it_with_an_honest_answer() -> None:
    """A limit at a quarter of the full solve: fewer nodes, FEASIBLE or NO_SOLUTION with a
    valid bound, and an overshoot under three mean node times plus 50 ms (a loaded host)."""
    prob = random_miqp(7, n_bin=24, n_cont=20, m=30, infinite_bounds=False)
    full = BranchAndBound().solve(prob)
    assert full.node_solver == COMPILED and full.status is Status.OPTIMAL and full.nodes > 20
    limit = 0.25 * full.solve_time
    res = BranchAndBound(time_limit=limit).solve(prob)
    assert res.nodes < full.nodes
    assert res.status in (Status.FEASIBLE, Status.NO_SOLUTION)
    assert res.bound <= full.objective + 1e-9 * max(1.0, abs(full.objective))
    assert res.solve_time <= limit + 3.0 * full.solve_time / full.nodes + 0.05


def test_an_optimal_incumbent_closes_the_search_early() -> None:
    """The caller's optimal point is taken as the incumbent: the search proves it with fewer
    nodes and returns its objective."""
    prob = random_miqp(7, n_bin=24, n_cont=20, m=30, infinite_bounds=False)
    cold = BranchAndBound().solve(prob)
    assert cold.status is Status.OPTIMAL and cold.x is not None and cold.node_solver == COMPILED
    warm = BranchAndBound().solve(prob, incumbent=cold.x)
    assert warm.status is Status.OPTIMAL and warm.nodes < cold.nodes
    assert warm.objective == pytest.approx(cold.objective, rel=1e-9)


def test_a_compiled_point_that_fails_the_rows_hands_over_to_the_general_search(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The compiled search's point is verified in the MIQP's own rows (a tolerance below 0
    fails every point; at 1e-6 it passes, with the MIQP's own objective): one that fails them
    is not returned, the DAQP search answers instead."""
    prob = random_miqp(3, n_bin=10, n_cont=5, m=8)
    expected = BranchAndBound(node_solver="daqp").solve(prob)
    assert expected.status is Status.OPTIMAL
    passed = solve_compiled(prob, 1e-6, 1e-5, 1e-6)
    assert passed.status == EXHAUSTED and passed.x is not None
    assert passed.objective == pytest.approx(prob.objective(passed.x), rel=1e-12)
    assert solve_compiled(prob, 1e-6, 1e-5, -1.0).status == POINT_FAILED
    off = passed.x + 0.3
    ax = prob.A @ off
    worst = max(0.0, float(np.max(prob.l - ax)), float(np.max(ax - prob.u)))
    assert worst > 0.1
    dense_a, dense_p = (np.ascontiguousarray(m.toarray()) for m in (prob.A, prob.P))
    checked = _check(dense_a, prob.l, prob.u, dense_p, prob.q, off)
    assert checked == pytest.approx((worst, prob.objective(off)), rel=1e-12)
    failed = CompiledOutcome(POINT_FAILED, passed.x, passed.objective, passed.bound, 3, 7, 0.0)
    monkeypatch.setattr(bnb, "solve_compiled", lambda *args, **kwargs: failed)
    res = BranchAndBound().solve(prob)
    assert res.node_solver == "daqp"
    assert res.status is expected.status and res.objective == pytest.approx(expected.objective)


def _hard_binary_qp() -> MIQP:
    """55 binaries under three knapsack rows with a weak relaxation: about 3e5 nodes, 5 s of
    compiled search here."""
    rng = np.random.default_rng(0)
    L = rng.standard_normal((55, 55))
    P = L @ L.T / 55 + 0.01 * np.eye(55)
    q = -0.5 * np.diag(P) + 0.05 * rng.standard_normal(55)
    A = rng.uniform(0.0, 1.0, (3, 55))
    return MIQP(P, q, A, np.full(3, -np.inf), 0.5 * A.sum(axis=1), binary=np.arange(55))


def test_ctrl_c_interrupts_a_long_compiled_search() -> None:
    """A signal whose handler raises (SIGINT's raises KeyboardInterrupt; SIGALRM stands in for
    the terminal here: a timer thread could not run while the search holds the GIL) stops the
    compiled search at the next node: KeyboardInterrupt within a second, not after the 5 s
    the search takes."""
    previous = signal.signal(signal.SIGALRM, signal.default_int_handler)
    try:
        start = time.perf_counter()
        signal.setitimer(signal.ITIMER_REAL, 0.2)
        with pytest.raises(KeyboardInterrupt):
            BranchAndBound().solve(_hard_binary_qp())
        assert time.perf_counter() - start < 1.0
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)


class _Stop(Exception):
    """A signal handler's own exception."""


def _raise_stop(signum: int, frame: object) -> None:
    raise _Stop(f"signal {signum}")


def test_a_signal_handlers_own_exception_comes_out_of_the_compiled_search() -> None:
    """What the handler raises is what the caller gets (not a KeyboardInterrupt in its place),
    within a second of the signal."""
    previous = signal.signal(signal.SIGALRM, _raise_stop)
    try:
        start = time.perf_counter()
        signal.setitimer(signal.ITIMER_REAL, 0.2)
        with pytest.raises(_Stop, match="signal 14"):
            BranchAndBound().solve(_hard_binary_qp())
        assert time.perf_counter() - start < 1.0
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)


def _varied_miqp(seed: int) -> MIQP:
    """The random benchmark's recipe with its density, widths and binary count varied."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(5, 120))
    m, p = int(rng.integers(1, 2 * n)), int(rng.integers(1, n + 1))
    density = rng.uniform(0.1, 0.9)
    pt = sp.random(n, n, density=density, random_state=rng, data_rvs=rng.standard_normal)
    P = (pt @ pt.T).toarray() + rng.choice([0.0, 1e-6, 1e-2]) * np.eye(n)
    q = rng.standard_normal(n) * rng.choice([0.1, 1.0, 10.0])
    A = sp.random(m, n, density=density, random_state=rng, data_rvs=rng.standard_normal)
    width = rng.choice([0.05, 0.5, 2.0])
    l = -rng.uniform(0, width, m) + rng.standard_normal(m) * 0.1 * width
    u = l + rng.uniform(0, 2 * width, m)
    equal = rng.random(m) < 0.05
    u[equal] = l[equal]
    return MIQP(0.5 * (P + P.T), q, A.toarray(), l, u, binary=rng.choice(n, p, replace=False))


def test_after_an_incumbent_the_least_bound_is_searched_first() -> None:
    """A MIQP (115 variables, 92 binaries) on which depth-first alone ran 353,000 nodes in 30 s
    without closing: best bound after the first incumbent proves Gurobi's optimum in under
    2,000 nodes."""
    prob = _varied_miqp(20185)
    res = BranchAndBound(time_limit=30.0).solve(prob)
    assert res.node_solver == COMPILED and res.status is Status.OPTIMAL
    assert res.nodes < 2000
    assert res.objective == pytest.approx(-0.3928734395192749, rel=1e-6)


def test_a_leaf_completion_that_does_not_close_its_node_leaves_it_searched_whole() -> None:
    """With ``int_tol`` 0.3 most nodes are completed as leaves (their near-integral binaries
    fixed, on a copy) and then branched on, since the completion rarely closes them: the
    search still proves the optimum of the default tolerance."""
    for seed in range(6):
        prob = random_miqp(seed, n_bin=8, n_cont=6, m=10)
        ref = BranchAndBound().solve(prob)
        res = BranchAndBound(int_tol=0.3).solve(prob)
        assert res.node_solver == COMPILED and res.status is Status.OPTIMAL
        assert res.objective == pytest.approx(ref.objective, rel=1e-9, abs=1e-9)


def test_a_long_search_keeps_to_its_slots() -> None:
    """20,000 nodes of a search whose open nodes are mostly closed by the incumbent when
    taken: every slot freed is reused (a leak would exhaust the 1024 slots and hand over)."""
    res = BranchAndBound(node_limit=20_000).solve(_hard_binary_qp())
    assert res.node_solver == COMPILED
    assert res.status is Status.FEASIBLE and res.nodes == 20_000


def test_a_search_with_the_fewest_slots_reuses_them() -> None:
    """With only a dive's p + 2 slots the search takes the newest node throughout, and the
    incumbent (at a 1 % gap) closes many when taken: their slots are reused (leaking them ran
    out of slots after 1,784 nodes: FAILED); on a small MIQP it proves the full search's
    optimum."""
    prob = _hard_binary_qp()
    few = solve_compiled(prob, 1e-2, 1e-5, 1e-6, max_nodes=20_000, capacity=prob.binary.size + 2)
    assert few.status in (LIMIT, EXHAUSTED) and few.nodes > 1784 and few.x is not None
    small = random_miqp(7, n_bin=24, n_cont=20, m=30, infinite_bounds=False)
    full = solve_compiled(small, 1e-6, 1e-5, 1e-6)
    dive = solve_compiled(small, 1e-6, 1e-5, 1e-6, capacity=26)
    assert dive.status == EXHAUSTED and full.status == EXHAUSTED and dive.nodes != full.nodes
    assert dive.objective == pytest.approx(full.objective, rel=1e-9)


def test_detected_structure_that_does_not_condense_is_searched_compiled() -> None:
    """Detection finds the disjunctions (rows ``x_i <= d_i``, ``d_2 + d_3 <= 1``); they do not
    condense (the binaries carry cost), so the compiled search takes the MIQP after all, with
    the general search's optimum."""
    A = np.array([[1, 0, -1, 0], [0, 1, 0, -1], [0, 0, 1, 1], [1, 0, 0, 0], [0, 1, 0, 0.0]])
    prob = MIQP(
        np.diag([1.0, 1.0, 0.5, 0.5]),
        np.array([-3.0, -2.0, 0.1, 0.1]),
        A,
        np.array([-np.inf, -np.inf, -np.inf, -2.0, -2.0]),
        np.array([0.0, 0.0, 1.0, 2.0, 2.0]),
        binary=[2, 3],
    )
    assert len(detect_disjunctions(prob)) == 1
    res = BranchAndBound().solve(prob)
    ref = BranchAndBound(node_solver="daqp").solve(prob)
    assert res.node_solver == COMPILED and res.faces is None and res.status is Status.OPTIMAL
    assert res.objective == pytest.approx(ref.objective, rel=1e-12)
