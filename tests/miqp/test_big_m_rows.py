"""Facility-type MIQPs (``x_c <= M b_j``, binaries with a cost): exact against Gurobi for big-M
values up to 1e6, where a fixed binary's row and its big-M rows are nearly parallel and plain
DAQP declared feasible nodes infeasible."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from miqp_cases import assert_matches_gurobi

from mjformation.miqp import MIQP, BranchAndBound
from mjformation.miqp.binary_space import big_m_rows


def _facility(seed: int) -> MIQP:
    """1-7 binaries ``b`` (opening costs) among 5-19 variables; each continuous ``x_c`` (a
    concave-free profit ``1/2 d x_c^2 - r x_c``) is allowed only where its binary is open,
    ``x_c - M b_(c mod p) <= 0``, M = 10^U(1, 6); random rows and a box."""
    rng = np.random.default_rng([631, seed])
    n = int(rng.integers(5, 20))
    p = int(rng.integers(1, min(8, n)))
    m = int(rng.integers(2, 15))
    nc = n - p
    P = np.diag(np.concatenate([np.zeros(p), rng.uniform(0.1, 2.0, nc)]))
    q = np.concatenate([rng.uniform(0.5, 3.0, p), -rng.uniform(1.0, 5.0, nc)])
    big = 10.0 ** rng.uniform(1.0, 6.0)
    link = np.zeros((nc, n))
    link[np.arange(nc), p + np.arange(nc)] = 1.0
    link[np.arange(nc), np.arange(nc) % p] = -big
    A = np.vstack([rng.standard_normal((m, n)), link, np.eye(n)])
    l = np.concatenate([-rng.uniform(0.5, 2.0, m), np.full(nc, -np.inf), np.full(n, -10.0)])
    u = np.concatenate([rng.uniform(0.5, 2.0, m), np.zeros(nc), np.full(n, 10.0)])
    return MIQP(P, q, sp.csc_matrix(A), l, u, binary=np.arange(p))


# Seeds on which DAQP nodes without the elimination failed (M from 7.5e3 to 9.4e5), and two
# with M = 487 and 12.
SEEDS = [5, 6, 17, 21, 24, 25, 32, 33, 39, 40, 0, 1]


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("node_solver", ["daqp", "osqp"])
def test_facility_miqps_match_gurobi(seed: int, node_solver: str) -> None:
    assert_matches_gurobi(_facility(seed), BranchAndBound(node_solver=node_solver))


def test_big_m_rows_finds_the_link_rows_only() -> None:
    """``x - 1000 b <= 0`` is a big-M row; the random benchmark's rows (standard normal
    entries) and ``x - 50 b <= 0`` are not."""
    binary = np.array([0])
    assert big_m_rows(np.array([[-1000.0, 1.0, 0.0]]), binary)
    assert not big_m_rows(np.array([[-50.0, 1.0, 0.0]]), binary)
    rng = np.random.default_rng(0)
    assert not big_m_rows(rng.standard_normal((40, 30)), np.arange(5))
    assert not big_m_rows(np.eye(3)[:1], binary)  # the binary's own bound row
