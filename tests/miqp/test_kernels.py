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
    other = np.where(np.isinf(viol), np.inf, rng.uniform(0.0, 3.0, viol.shape))  # at x(y)
    for squared in (True, False):
        gains = viol**2 / scale if squared else viol
        group, got = kernels.branching_group(viol, viol, decisions, scale, squared)
        assert group == undecided[int(np.argmax(gains[undecided].min(axis=1)))]
        np.testing.assert_array_equal(got, gains[group])
        group, got = kernels.branching_group(viol, other, decisions, scale, squared)
        assert group == undecided[int(np.argmax(gains[undecided].min(axis=1)))]
        np.testing.assert_array_equal(got, (other**2 / scale if squared else other)[group])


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


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_chosen_bounds_intersect_the_decided_faces(seed: int) -> None:
    rng = np.random.default_rng(seed)
    groups, faces, classes = int(rng.integers(1, 8)), int(rng.integers(2, 6)), 10
    n_faces = groups * faces
    table = rng.permutation(n_faces).reshape(groups, faces)
    face_class = rng.integers(0, classes, n_faces)
    face_l = np.where(rng.random(n_faces) < 0.3, -np.inf, rng.normal(size=n_faces))
    face_u = np.where(rng.random(n_faces) < 0.3, np.inf, rng.normal(size=n_faces))
    l0 = np.where(rng.random(classes) < 0.3, -np.inf, rng.normal(size=classes) - 1.0)
    u0 = np.where(rng.random(classes) < 0.3, np.inf, rng.normal(size=classes) + 1.0)
    touching0 = np.flatnonzero(rng.random(classes) < 0.2)
    l0[touching0] = u0[touching0] = rng.normal(size=touching0.size)
    u0[touching0] -= 1e-14 * np.maximum(1.0, np.abs(u0[touching0]))  # crossed by round-off
    decisions = np.where(rng.random(groups) < 0.6, rng.integers(0, faces, groups), -1)
    chosen = [int(table[g, d]) for g, d in enumerate(decisions) if d >= 0]
    if chosen:  # a chosen face ending a round-off below its class's lower bound: touching
        f, c = chosen[0], face_class[chosen[0]]
        l0[c] = 0.0 if np.isinf(l0[c]) else l0[c]
        face_l[f], face_u[f] = -np.inf, l0[c] - 1e-14 * max(1.0, abs(l0[c]))
    want_l, want_u = l0.copy(), u0.copy()
    for f in chosen:
        c = face_class[f]
        want_l[c] = max(want_l[c], face_l[f])
        want_u[c] = min(want_u[c], face_u[f])
    crossed = set(face_class[chosen].tolist()) | set(touching0.tolist())
    for c in crossed:
        slack = kernels.TOUCH_TOL * max(1.0, abs(want_u[c]))
        if want_u[c] < want_l[c] <= want_u[c] + slack:
            want_u[c] = want_l[c]
    got_l, got_u = kernels.chosen_bounds(
        decisions, table, face_class, face_l, face_u, l0, u0, touching0
    )
    np.testing.assert_array_equal(got_l, want_l)
    np.testing.assert_array_equal(got_u, want_u)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_daqp_bounds_clip_and_flag_the_working_set(seed: int) -> None:
    rng = np.random.default_rng(seed)
    m, big = int(rng.integers(1, 30)), 1e30
    l = np.where(rng.random(m) < 0.3, -np.inf, rng.normal(size=m))
    u = np.where(rng.random(m) < 0.3, np.inf, np.abs(rng.normal(size=m)) + np.maximum(l, 0))
    equal = rng.random(m) < 0.2
    l[equal] = u[equal] = rng.normal(size=int(equal.sum()))
    y0 = np.where(rng.random(m) < 0.3, 0.0, rng.normal(size=m))
    active, lower, equality = 1, 2, 5
    for warm in (False, True):
        lo, hi, sense = kernels.daqp_bounds(l, u, y0, warm, big, active, lower, equality)
        np.testing.assert_array_equal(lo, np.maximum(l, -big))
        np.testing.assert_array_equal(hi, np.minimum(u, big))
        want = np.zeros(m, dtype=np.int32)
        if warm:
            want[(y0 > 0) & (hi < big)] = active
            want[(y0 < 0) & (lo > -big)] = active | lower
        want[lo == hi] = equality
        assert sense.dtype == np.int32
        np.testing.assert_array_equal(sense, want)
