"""Facility-type MIQPs (``x_c <= M b_j``, binaries with a cost): exact against Gurobi for big-M
values up to 1e6, where a fixed binary's row and its big-M rows are nearly parallel and plain
DAQP declared feasible nodes infeasible."""

from __future__ import annotations

import numpy as np
import pytest
from miqp_cases import assert_matches_gurobi

from benchmarks.hostile_miqp import facility
from mjformation.miqp import BranchAndBound
from mjformation.miqp.binary_space import big_m_rows

# Seeds on which DAQP nodes without the elimination failed (M from 7.5e3 to 9.4e5), and two
# with M = 487 and 12.
SEEDS = [5, 6, 17, 21, 24, 25, 32, 33, 39, 40, 0, 1]


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("node_solver", ["daqp", "osqp"])
def test_facility_miqps_match_gurobi(seed: int, node_solver: str) -> None:
    assert_matches_gurobi(facility(seed), BranchAndBound(node_solver=node_solver))


def test_big_m_rows_finds_the_link_rows_only() -> None:
    """``x - 1000 b <= 0`` is a big-M row; the random benchmark's rows (standard normal
    entries) and ``x - 50 b <= 0`` are not."""
    binary = np.array([0])
    assert big_m_rows(np.array([[-1000.0, 1.0, 0.0]]), binary)
    assert not big_m_rows(np.array([[-50.0, 1.0, 0.0]]), binary)
    rng = np.random.default_rng(0)
    assert not big_m_rows(rng.standard_normal((40, 30)), np.arange(5))
    assert not big_m_rows(np.eye(3)[:1], binary)  # the binary's own bound row
