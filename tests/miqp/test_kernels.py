"""The numba kernels of the face search against the plain NumPy they stand for, bit for bit,
on random data with padding, infinite bounds, decided groups and ties."""

from __future__ import annotations

import numpy as np
import pytest

from mjformation.miqp import kernels

RNG_SEEDS = range(20)


def _faces(rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """Class values, (G, K) class table, interval tables with infinite sides, validity mask."""
    groups, faces, classes = rng.integers(1, 8), rng.integers(2, 7), rng.integers(1, 12)
    fx = rng.normal(size=classes)
    table = rng.integers(0, classes, size=(groups, faces))
    lo = np.where(rng.random((groups, faces)) < 0.4, -np.inf, rng.normal(size=(groups, faces)))
    hi = np.where(rng.random((groups, faces)) < 0.4, np.inf, lo + rng.random((groups, faces)))
    hi = np.where(np.isinf(lo) & np.isinf(hi), rng.normal(size=(groups, faces)), hi)
    valid = rng.random((groups, faces)) < 0.85
    valid[:, 0] = True
    return fx, table, lo, hi, valid


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_face_violations_are_the_interval_excess(seed: int) -> None:
    fx, table, lo, hi, valid = _faces(np.random.default_rng(seed))
    v = fx[table]
    with np.errstate(invalid="ignore"):
        expected = np.where(valid, np.maximum(np.maximum(lo - v, v - hi), 0.0), np.inf)
    np.testing.assert_array_equal(kernels.face_violations(fx, table, lo, hi, valid), expected)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_satisfied_faces_and_branching_group_follow_their_definitions(seed: int) -> None:
    rng = np.random.default_rng(seed)
    fx, table, lo, hi, valid = _faces(rng)
    viol = kernels.face_violations(fx, table, lo, hi, valid)
    viol[rng.random(viol.shape) < 0.2] = 0.0  # ties and satisfied faces
    groups, faces = viol.shape
    decisions = np.where(rng.random(groups) < 0.3, rng.integers(0, faces, groups), -1)
    hint = np.where(rng.random(groups) < 0.5, rng.integers(0, faces, groups), -1)
    tol = 0.1
    undecided = np.flatnonzero(decisions < 0)
    ok, complete = kernels.satisfied_faces(viol, decisions, hint, tol)
    assert ok == bool(np.all(viol[undecided].min(axis=1) <= tol))
    if ok:
        for g in undecided:
            h = hint[g]
            want = h if h >= 0 and viol[g, h] <= tol else int(np.argmin(viol[g]))
            assert complete[g] == want
        assert np.array_equal(complete[decisions >= 0], decisions[decisions >= 0])
    if undecided.size == 0:
        return
    scale = rng.uniform(0.5, 2.0, viol.shape)
    for squared in (True, False):
        gains = viol**2 / scale if squared else viol
        group, got = kernels.branching_group(viol, decisions, scale, squared)
        assert group == undecided[int(np.argmax(gains[undecided].min(axis=1)))]
        np.testing.assert_array_equal(got, gains[group])


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_dual_support_keeps_what_enters_the_dual_function(seed: int) -> None:
    rng = np.random.default_rng(seed)
    m = int(rng.integers(1, 30))
    y = np.where(rng.random(m) < 0.3, 0.0, rng.normal(size=m))
    l = np.where(rng.random(m) < 0.3, -np.inf, rng.normal(size=m))
    u = np.where(rng.random(m) < 0.3, np.inf, l + 1.0)
    box = rng.random(m) < 0.2
    keep = (y != 0) & ~box & ~((y > 0) & np.isinf(u)) & ~((y < 0) & np.isinf(l))
    np.testing.assert_array_equal(kernels.dual_support(y, l, u, box), np.flatnonzero(keep))
