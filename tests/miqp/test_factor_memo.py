"""The memoized factorizations equal fresh ones bit for bit, per distinct matrix."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as la

from mjformation.miqp.factor_memo import cholesky_rcond, cost_inverse, upper_cholesky


def _spd(seed: int, n: int = 6) -> np.ndarray:
    a = np.random.default_rng(seed).normal(size=(n, n))
    return a @ a.T + n * np.eye(n)


def test_upper_cholesky_is_scipys_bit_for_bit_and_per_matrix() -> None:
    p, other = _spd(0), _spd(1)
    for matrix in (p, other, p):  # the third call is a memo hit
        factor = upper_cholesky(matrix)
        assert factor is not None
        expected = la.cho_factor(matrix)[0]
        assert np.array_equal(np.triu(factor), np.triu(expected))
    assert not np.array_equal(np.triu(upper_cholesky(p)), np.triu(upper_cholesky(other)))


def test_cost_inverse_inverts_the_support_and_is_read_only() -> None:
    p = np.zeros((5, 5))
    p[:3, :3] = _spd(2, 3)  # variables 3 and 4 are cost-free
    inverse = cost_inverse(p)
    assert inverse.definite
    assert inverse.support.tolist() == [0, 1, 2]
    assert inverse.h is not None
    np.testing.assert_allclose(inverse.h @ p[:3, :3], np.eye(3), atol=1e-12)
    assert cost_inverse(p.copy()) is inverse  # same bytes: the memoized result
    with pytest.raises(ValueError, match="read-only"):
        inverse.h[0, 0] = 1.0


def test_a_semidefinite_cost_gets_its_pseudo_inverse_and_null_space() -> None:
    v = np.array([1.0, -1.0, 0.0]) / np.sqrt(2.0)
    p = np.eye(3) - np.outer(v, v)  # rank 2, null space along v
    inverse = cost_inverse(p)
    assert not inverse.definite
    assert inverse.null_basis.shape == (3, 1)
    assert abs(abs(float(inverse.null_basis[:, 0] @ v)) - 1.0) < 1e-12
    singular = np.diag([1.0, 0.0, 1.0])  # LAPACK stops at the zero pivot
    assert upper_cholesky(singular) is None


def test_cholesky_rcond_estimates_the_factors_condition() -> None:
    """``dtrcon`` of the upper factor: exact for a diagonal ``P`` (cond(R) = 1e9 here), 0 for a
    ``P`` that is not positive definite."""
    assert cholesky_rcond(np.diag([1.0, 1e-18])) == pytest.approx(1e-9, rel=1e-12)
    assert cholesky_rcond(np.eye(3)) == 1.0
    assert cholesky_rcond(np.diag([1.0, -1.0])) == 0.0
