"""Compiled (numba) passes of a MIQP's set-up: reading a big-M MIQP's disjunctions off its
sparsity (:func:`disjunction_groups`), the condensation's checks and arrays
(:func:`face_owners`, :func:`split_columns`, :func:`face_rows_check`, :func:`dense_block`),
the presolve's row classes and bounds (:func:`row_directions`, :func:`row_classes`,
:func:`class_bounds`), the face tables of both (:func:`face_table`) and the check of a face
hint against one (:func:`hint_fits`).

Each replaced some tens of NumPy and scipy.sparse calls on arrays of a few hundred entries,
whose call overheads were most of a one-node solve of the paper's MIQPs. Like
:mod:`mjformation.miqp.kernels` they are compiled at import for one signature each and use
only exact operations, so their results equal the NumPy they replace; the only sums are a
sparse matrix's duplicate entries (in storage order, as scipy sums them) and the pattern
check's row values (compared against a tolerance). They do not bounds-check: callers pass
indices already checked.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numba import types as nt
from numpy.typing import NDArray

from mjformation.compiled import jit, maximum, minimum
from mjformation.miqp.kernels import touch

_F1, _F2 = nt.float64[:], nt.float64[:, :]
_I1, _I2 = nt.int64[:], nt.int64[:, :]
_B1 = nt.boolean[:]
_RI1 = nt.Array(nt.int64, 1, "A", readonly=True)


def csc_arrays(
    mat: sp.csc_matrix,
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """A CSC matrix's ``indptr``, ``indices`` (as int64, the kernels' one signature), ``data``."""
    return mat.indptr.astype(np.int64), mat.indices.astype(np.int64), mat.data


#: :func:`disjunction_groups` outcomes: the structure found, or which part of it is absent.
GROUPS_FOUND, GROUPS_MIXED_ROW, GROUPS_NO_FACE_ROW, GROUPS_LONE = 0, 1, 2, 3


@jit(_I1, _I1, _F1, _I1, _F1, _F1, nt.int64)
def disjunction_groups(
    indptr: NDArray[np.int64],
    indices: NDArray[np.int64],
    data: NDArray[np.float64],
    binary: NDArray[np.int64],
    l: NDArray[np.float64],
    u: NDArray[np.float64],
    n: int,
) -> tuple[int, NDArray[np.int64], NDArray[np.int64]]:
    """The big-M structure of ``A`` (CSC arrays, ``n`` columns, rows bounded by ``l, u``;
    stored zeros skipped), for :func:`mjformation.miqp.detect.detect_disjunctions`:
    ``(outcome, label, face_row)`` with, per binary (the columns ``binary``), its group
    (groups numbered by their smallest binary) and its face row.

    A face row holds one binary and continuous variables and is one-sided; every binary needs
    exactly one. Rows on several binaries and no continuous variable tie their binaries into
    one group (union-find); every group needs two binaries. A row on continuous variables and
    several binaries is no structure (``GROUPS_MIXED_ROW``)."""
    m, n_bin = l.size, binary.size
    position = np.full(n, -1, dtype=np.int64)  # index among the binaries, -1: continuous
    position[binary] = np.arange(n_bin)
    one_sided = np.isfinite(l) != np.isfinite(u)
    n_b = np.zeros(m, dtype=np.int64)
    n_c = np.zeros(m, dtype=np.int64)
    for j in range(position.size):
        for e in range(indptr[j], indptr[j + 1]):
            if data[e] != 0.0:
                if position[j] >= 0:
                    n_b[indices[e]] += 1
                else:
                    n_c[indices[e]] += 1
    label = np.full(n_bin, -1, dtype=np.int64)
    face_row = np.full(n_bin, -1, dtype=np.int64)
    for r in range(m):
        if n_b[r] > 1 and n_c[r] > 0:
            return GROUPS_MIXED_ROW, label, face_row
    parent = np.arange(n_bin)
    first = np.full(m, -1, dtype=np.int64)  # a pattern row's first binary met
    faces = np.zeros(n_bin, dtype=np.int64)
    for j in range(position.size):
        b = position[j]
        if b < 0:
            continue
        for e in range(indptr[j], indptr[j + 1]):
            r = indices[e]
            if data[e] == 0.0:
                continue
            if n_b[r] == 1 and n_c[r] > 0 and one_sided[r]:
                faces[b] += 1
                face_row[b] = r
            elif n_b[r] > 1 and n_c[r] == 0:
                if first[r] < 0:
                    first[r] = b
                else:
                    x, y = b, first[r]
                    while parent[x] != x:
                        x = parent[x]
                    while parent[y] != y:
                        y = parent[y]
                    if x != y:
                        parent[max(x, y)] = min(x, y)
    for b in range(n_bin):
        if faces[b] != 1:
            return GROUPS_NO_FACE_ROW, label, face_row
    size = np.zeros(n_bin, dtype=np.int64)
    n_groups = 0
    for b in range(n_bin):
        root = b
        while parent[root] != root:
            root = parent[root]
        if label[root] < 0:
            label[root] = n_groups
            n_groups += 1
        label[b] = label[root]
        size[label[b]] += 1
    for g in range(n_groups):
        if size[g] < 2:
            return GROUPS_LONE, label, face_row
    return GROUPS_FOUND, label, face_row


@jit(_I1, _I1, _F1, _B1, _I1, nt.int64, nt.int64)
def split_columns(
    indptr: NDArray[np.int64],
    indices: NDArray[np.int64],
    data: NDArray[np.float64],
    is_binary: NDArray[np.bool_],
    position: NDArray[np.int64],
    m: int,
    n_cont: int,
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """``A`` (CSC arrays, ``m`` rows) split by column kind, for
    :func:`mjformation.miqp.condense.condense`: ``(a_cont, indptr, indices, data)``, the
    continuous columns dense (m, n_cont) and the binary columns as CSR arrays (a row's entries
    by binary, no stored zeros). ``position``: a column's index among its kind.

    Duplicate entries are summed in storage order (each column's in turn), as ``toarray``
    and ``sum_duplicates`` do; an entry whose sum is zero is not stored."""
    a_cont = np.zeros((m, n_cont))
    start = np.zeros(m + 1, dtype=np.int64)
    for j in range(is_binary.size):
        if is_binary[j]:
            for e in range(indptr[j], indptr[j + 1]):
                start[indices[e] + 1] += 1
        else:
            c = position[j]
            for e in range(indptr[j], indptr[j + 1]):
                a_cont[indices[e], c] += data[e]
    for r in range(m):
        start[r + 1] += start[r]
    fill = start[:-1].copy()
    cols = np.empty(start[m], dtype=np.int64)
    vals = np.empty(start[m])
    for j in range(is_binary.size):  # by column: a row's entries come sorted, duplicates adjacent
        if is_binary[j]:
            for e in range(indptr[j], indptr[j + 1]):
                k = fill[indices[e]]
                cols[k] = position[j]
                vals[k] = data[e]
                fill[indices[e]] = k + 1
    out_ptr = np.zeros(m + 1, dtype=np.int64)
    n = 0
    for r in range(m):
        k = start[r]
        while k < start[r + 1]:
            col, total = cols[k], vals[k]
            k += 1
            while k < start[r + 1] and cols[k] == col:
                total += vals[k]
                k += 1
            if total != 0.0:
                cols[n], vals[n] = col, total
                n += 1
        out_ptr[r + 1] = n
    return a_cont, out_ptr, cols[:n].copy(), vals[:n].copy()


@jit(_I1, _I1, _F1, _B1, _I1, nt.int64)
def dense_block(
    indptr: NDArray[np.int64],
    indices: NDArray[np.int64],
    data: NDArray[np.float64],
    keep: NDArray[np.bool_],
    position: NDArray[np.int64],
    k: int,
) -> NDArray[np.float64]:
    """(k, k) dense block of a square CSC matrix on the rows and columns ``keep``, each at its
    ``position``; duplicate entries summed in storage order, as ``toarray`` does."""
    out = np.zeros((k, k))
    for j in range(keep.size):
        if keep[j]:
            for e in range(indptr[j], indptr[j + 1]):
                i = indices[e]
                if keep[i]:
                    out[position[i], position[j]] += data[e]
    return out


#: :func:`face_owners` outcomes: the faces name each binary once, or what breaks that.
(
    OWNERS_OK,
    BINARY_TWICE,
    BINARY_UNOWNED,
    ROW_TWICE,
    BINARY_COSTED,
    NO_CONTINUOUS,
    FACE_CONTINUOUS,
) = range(7)


@jit(_I1, _I1, _I1, _I1, _I1, _F1, nt.int64)
def face_owners(
    face_binary: NDArray[np.int64],
    face_rows: NDArray[np.int64],
    sizes: NDArray[np.int64],
    binary: NDArray[np.int64],
    p_indptr: NDArray[np.int64],
    q: NDArray[np.float64],
    m: int,
) -> tuple[int, int, NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_], NDArray[np.int64]]:
    """Who owns what, for :func:`mjformation.miqp.condense.condense_faces`: ``(outcome,
    where, group, owner, is_binary, position)``, the disjunction of each face and of each
    binary (by position in ``binary``), whether each of the ``n`` variables is binary and its
    position among its kind.

    Checks, in order: no binary is the face of two disjunctions (or twice of one); every
    binary is some face's (``where``: the first that is not); no row is two faces; binaries
    carry no cost (no stored entry in their columns of ``P``, CSC ``p_indptr``, and ``q`` zero
    on them); some variable is continuous; every face's variable is binary (``where``: the
    first that is not)."""
    n = q.size
    n_faces = face_binary.size
    group = np.empty(n_faces, dtype=np.int64)
    owner_of = np.full(n, -1, dtype=np.int64)
    is_binary = np.zeros(n, dtype=np.bool_)
    position = np.zeros(n, dtype=np.int64)
    owner = np.full(binary.size, -1, dtype=np.int64)
    f = 0
    for g in range(sizes.size):
        for _ in range(sizes[g]):
            group[f] = g
            if owner_of[face_binary[f]] >= 0:
                return BINARY_TWICE, -1, group, owner, is_binary, position
            owner_of[face_binary[f]] = g
            f += 1
    for b in range(binary.size):
        j = binary[b]
        if owner_of[j] < 0:
            return BINARY_UNOWNED, j, group, owner, is_binary, position
        owner[b] = owner_of[j]
    seen = np.zeros(m, dtype=np.bool_)
    for f in range(n_faces):
        if seen[face_rows[f]]:
            return ROW_TWICE, -1, group, owner, is_binary, position
        seen[face_rows[f]] = True
    for b in range(binary.size):
        j = binary[b]
        if p_indptr[j + 1] != p_indptr[j] or q[j] != 0.0:
            return BINARY_COSTED, -1, group, owner, is_binary, position
        is_binary[j] = True
        position[j] = b
    n_cont = 0
    for j in range(n):
        if not is_binary[j]:
            position[j] = n_cont
            n_cont += 1
    if n_cont == 0:
        return NO_CONTINUOUS, -1, group, owner, is_binary, position
    for f in range(n_faces):
        if not is_binary[face_binary[f]]:
            return FACE_CONTINUOUS, face_binary[f], group, owner, is_binary, position
    return OWNERS_OK, -1, group, owner, is_binary, position


#: :func:`face_rows_check` outcomes: the structure holds, or which part of it breaks.
(
    FACES_OK,
    FACE_NOT_ITS_BINARY,
    FACE_NO_CONTINUOUS,
    FACE_TWO_SIDED,
    PATTERN_NONE,
    PATTERN_MIXED,
    PATTERN_COUPLED,
    PATTERN_FORBIDS_FACE,
    PATTERN_UNGUARDED,
) = range(9)


@jit(_I1, _I1, _F1, _F2, _I1, _I1, _I1, _I1, _F1, _F1, nt.float64)
def face_rows_check(
    indptr: NDArray[np.int64],
    indices: NDArray[np.int64],
    data: NDArray[np.float64],
    a_cont: NDArray[np.float64],
    face_rows: NDArray[np.int64],
    face_pos: NDArray[np.int64],
    owner: NDArray[np.int64],
    sizes: NDArray[np.int64],
    l: NDArray[np.float64],
    u: NDArray[np.float64],
    tol: float,
) -> tuple[int, int, NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The structure checks of :func:`mjformation.miqp.condense.condense` and the faces'
    bounds, on ``A`` split by :func:`split_columns` (binary part ``indptr, indices, data``,
    continuous part ``a_cont``): ``(outcome, where, holds_at, face_bounds, relax_bounds)``.

    ``face_pos``: each face's binary as a position among the binaries; ``owner``: the
    disjunction of each binary position; ``where``: the face, row or disjunction that breaks
    the structure. ``face_bounds`` and ``relax_bounds`` are (2, F): lower, upper.

    Faces (in order of the checks): a face row holds exactly its binary, some continuous
    variable, and one finite bound. The face holds at the binary's value that tightens it.
    Pattern rows (rows on binaries that are no face): they hold no continuous variable and
    the binaries of one disjunction only; they admit every single-face pattern (``tol``); and
    every disjunction has one that rejects the pattern with all faces relaxed."""
    n_faces = face_rows.size
    m = indptr.size - 1
    holds_at = np.zeros(n_faces)
    bounds = np.full((2, n_faces), np.inf)
    relax = np.full((2, n_faces), np.inf)
    for f in range(n_faces):
        r = face_rows[f]
        if indptr[r + 1] - indptr[r] != 1 or indices[indptr[r]] != face_pos[f]:
            return FACE_NOT_ITS_BINARY, f, holds_at, bounds, relax
    for f in range(n_faces):
        r = face_rows[f]
        cont = False
        for j in range(a_cont.shape[1]):
            if a_cont[r, j] != 0.0:
                cont = True
                break
        if not cont:
            return FACE_NO_CONTINUOUS, f, holds_at, bounds, relax
    for f in range(n_faces):
        r = face_rows[f]
        if np.isinf(l[r]) == np.isinf(u[r]):
            return FACE_TWO_SIDED, f, holds_at, bounds, relax
    relaxed_value = np.zeros(owner.size)
    is_face = np.zeros(m, dtype=np.bool_)
    for f in range(n_faces):
        r = face_rows[f]
        is_face[r] = True
        coef = data[indptr[r]]
        upper = np.isinf(l[r])
        # a'x <= u - c b is tightest at b = 1 when c > 0; a'x >= l - c b is tightest at b = 0.
        held = 1.0 if (coef > 0.0 if upper else coef < 0.0) else 0.0
        holds_at[f] = held
        relaxed_value[face_pos[f]] = 1.0 - held
        side, bound = (1, u[r]) if upper else (0, l[r])
        bounds[side, f] = bound - coef * held
        relax[side, f] = bound - coef * (1.0 - held)
        bounds[1 - side, f] = -np.inf if upper else np.inf
        relax[1 - side, f] = bounds[1 - side, f]
    rows = np.empty(m, dtype=np.int64)
    n_rows = 0
    for r in range(m):
        if indptr[r + 1] > indptr[r] and not is_face[r]:
            rows[n_rows] = r
            n_rows += 1
    if n_rows == 0:
        return PATTERN_NONE, -1, holds_at, bounds, relax
    for i in range(n_rows):
        for j in range(a_cont.shape[1]):
            if a_cont[rows[i], j] != 0.0:
                return PATTERN_MIXED, rows[i], holds_at, bounds, relax
    for i in range(n_rows):
        r = rows[i]
        for e in range(indptr[r] + 1, indptr[r + 1]):
            if owner[indices[e]] != owner[indices[indptr[r]]]:
                return PATTERN_COUPLED, r, holds_at, bounds, relax
    guarded = np.zeros(sizes.size, dtype=np.bool_)
    for i in range(n_rows):
        r = rows[i]
        g = owner[indices[indptr[r]]]
        relaxed, c_max, c_min = 0.0, -np.inf, np.inf
        for e in range(indptr[r], indptr[r + 1]):
            v = relaxed_value[indices[e]]
            relaxed += data[e] * v
            # holding one face moves the row by +-c (its binary flips)
            step = data[e] * (1.0 - 2.0 * v)
            c_max, c_min = max(c_max, step), min(c_min, step)
        if indptr[r + 1] - indptr[r] < sizes[g]:  # absent faces move it by 0
            c_max, c_min = max(c_max, 0.0), min(c_min, 0.0)
        if relaxed + c_min < l[r] - tol or relaxed + c_max > u[r] + tol:
            return PATTERN_FORBIDS_FACE, r, holds_at, bounds, relax
        if relaxed < l[r] - tol or relaxed > u[r] + tol:
            guarded[g] = True
    for g in range(sizes.size):
        if not guarded[g]:
            return PATTERN_UNGUARDED, g, holds_at, bounds, relax
    return FACES_OK, -1, holds_at, bounds, relax


@jit(_F2)
def row_directions(rows: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Each row as ``s d`` with ``d``'s entry of largest magnitude (the first of ties) equal
    to 1: ``(d, s)``; a zero row has ``s = 1``."""
    k, n = rows.shape
    d = np.empty((k, n))
    scale = np.empty(k)
    for i in range(k):
        piv = 0
        for j in range(1, n):
            if abs(rows[i, j]) > abs(rows[i, piv]):
                piv = j
        s = rows[i, piv] if n > 0 else 0.0
        s = 1.0 if s == 0.0 else s
        scale[i] = s
        positive = s > 0.0
        for j in range(n):
            x = rows[i, j]
            # A zero over a number s is a zero with the sign IEEE division gives it, without
            # the division (most entries of the MPC's rows are zeros); over nan it is nan.
            d[i, j] = x / s if x != 0.0 or s != s else (x if positive else -x)
    return d, scale


@jit(_F2, _F1, nt.float64)
def row_classes(
    d: NDArray[np.float64], key: NDArray[np.float64], tol: float
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Classes of rows with equal directions ``d``, found through their hash ``key``:
    ``(first, cls)``, the first row of each class and the class of each row. Classes are
    numbered by increasing key (as ``np.unique`` numbers them); a row whose direction differs
    by more than ``tol`` (max-abs) from its class's first row's (a hash collision) gets a class
    of its own, numbered after all others in row order."""
    k = key.size
    order = np.argsort(key, kind="mergesort")  # stable: a class's first row comes first
    cls = np.empty(k, dtype=np.int64)
    first = np.empty(k, dtype=np.int64)
    n_cls = 0
    for i in range(k):
        r = order[i]
        if i == 0 or key[r] != key[order[i - 1]]:
            first[n_cls] = r
            n_cls += 1
        cls[r] = n_cls - 1
    for r in range(k):
        ref = first[cls[r]]
        for j in range(d.shape[1]):
            if abs(d[r, j] - d[ref, j]) > tol:
                first[n_cls] = r
                cls[r] = n_cls
                n_cls += 1
                break
    return first[:n_cls].copy(), cls


@jit(_I1, _F1, _F1, _F1, _F1, _F1, _F2, nt.int64, _I2, _I1)
def class_bounds(
    cls: NDArray[np.int64],
    scale: NDArray[np.float64],
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
    relax_lo: NDArray[np.float64],
    relax_hi: NDArray[np.float64],
    D: NDArray[np.float64],
    m: int,
    table: NDArray[np.int64],
    group: NDArray[np.int64],
) -> tuple[
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.int64],
    NDArray[np.bool_],
    NDArray[np.int64],
    bool,
]:
    """The bound reductions of :func:`mjformation.miqp.presolve.presolve` (its module
    docstring says why each is exact), from each row's class ``cls`` and scale: the ``m``
    plain rows first, then the faces, with bounds ``lo, hi`` (and the faces' relaxed bounds)
    on the rows as given; ``D`` the class directions, ``table`` and ``group`` the faces of
    each group and the group of each face.

    Returns ``(base_l, base_u, leaf_l, leaf_u, face_l, face_u, fixed, keep_face, face_pos,
    infeasible)``: the class bounds of the plain rows (free for constant classes), those
    intersected with every kept relaxed row, the faces' enforced bounds in class units, per
    group the face that always holds (-1: none), whether a face stays in its group, each
    face's position in its group, and whether a class or a group is proven empty."""
    n_cls = D.shape[0]
    n_rows = cls.size
    f = n_rows - m
    lo_c = np.empty(n_rows)
    hi_c = np.empty(n_rows)
    for i in range(n_rows):  # bounds on s d'x as bounds on d'x
        a, b = lo[i] / scale[i], hi[i] / scale[i]
        lo_c[i], hi_c[i] = (b, a) if scale[i] < 0.0 else (a, b)
    rl = np.empty(f)
    ru = np.empty(f)
    for i in range(f):
        s = scale[m + i]
        a, b = relax_lo[i] / s, relax_hi[i] / s
        rl[i], ru[i] = (b, a) if s < 0.0 else (a, b)
    base_l = np.full(n_cls, -np.inf)
    base_u = np.full(n_cls, np.inf)
    for i in range(m):
        c = cls[i]
        base_l[c] = maximum(base_l[c], lo_c[i])
        base_u[c] = minimum(base_u[c], hi_c[i])
    infeasible = False
    zero = np.zeros(n_cls, dtype=np.bool_)  # constant rows: the class value is 0
    for c in range(n_cls):
        zero[c] = True
        for j in range(D.shape[1]):
            if D[c, j] != 0.0:
                zero[c] = False
                break
        if base_l[c] > touch(base_u[c]):
            infeasible = True
        if zero[c]:
            if base_l[c] > 0.0 or base_u[c] < 0.0:
                infeasible = True
            base_l[c], base_u[c] = 0.0, 0.0
    face_l = lo_c[m:].copy()
    face_u = hi_c[m:].copy()
    never = np.zeros(f, dtype=np.bool_)
    always = np.zeros(f, dtype=np.bool_)
    relax_kept = np.zeros(f, dtype=np.bool_)
    for i in range(f):
        c = cls[m + i]
        never[i] = face_l[i] > touch(base_u[c]) or face_u[i] < -touch(-base_l[c])
        always[i] = face_l[i] <= base_l[c] and face_u[i] >= base_u[c]
        relax_kept[i] = not (rl[i] <= base_l[c] and ru[i] >= base_u[c])
    for c in range(n_cls):
        if zero[c]:  # no row for the solvers
            base_l[c], base_u[c] = -np.inf, np.inf
    leaf_l = base_l.copy()
    leaf_u = base_u.copy()
    for i in range(f):
        if relax_kept[i]:
            c = cls[m + i]
            leaf_l[c] = maximum(leaf_l[c], rl[i])
            leaf_u[c] = minimum(leaf_u[c], ru[i])
    n_groups, width = table.shape
    face_pos = np.zeros(f, dtype=np.int64)
    fixed = np.full(n_groups, -1, dtype=np.int64)
    for g in range(n_groups):
        for p in range(width):
            face = table[g, p]
            if face >= 0:
                face_pos[face] = p
                if fixed[g] < 0 and always[face]:
                    fixed[g] = p
    keep_face = np.zeros(f, dtype=np.bool_)
    kept = np.zeros(n_groups, dtype=np.int64)
    for i in range(f):
        keep_face[i] = not never[i] and fixed[group[i]] < 0
        if keep_face[i]:
            kept[group[i]] += 1
    for g in range(n_groups):
        if fixed[g] < 0 and kept[g] == 0:
            infeasible = True
    return base_l, base_u, leaf_l, leaf_u, face_l, face_u, fixed, keep_face, face_pos, infeasible


@jit(_I1, nt.int64)
def face_table(group: NDArray[np.int64], n_groups: int) -> NDArray[np.int64]:
    """(G, K) faces of each of ``n_groups`` groups in index order, -1 padded (K >= 1), from
    each face's ``group``."""
    sizes = np.zeros(n_groups, dtype=np.int64)
    for g in group:
        sizes[g] += 1
    width = 1
    for g in range(n_groups):
        width = max(width, sizes[g])
    table = np.full((n_groups, width), -1, dtype=np.int64)
    fill = np.zeros(n_groups, dtype=np.int64)
    for f in range(group.size):
        g = group[f]
        table[g, fill[g]] = f
        fill[g] += 1
    return table


@jit(_RI1, _I1, _I2, _I1)
def kept_positions(
    faces: NDArray[np.int64],
    kept_group: NDArray[np.int64],
    table: NDArray[np.int64],
    face_pos: NDArray[np.int64],
) -> NDArray[np.int64]:
    """(G',) position in the kept table ``table`` (G', K') of each kept group's face
    ``faces[kept_group]`` (an original face index, ``face_pos`` of each kept face), -1 where
    the face is unknown (< 0) or was dropped."""
    out = np.full(kept_group.size, -1, dtype=np.int64)
    for k in range(kept_group.size):
        want = faces[kept_group[k]]
        if want < 0:
            continue
        for c in range(table.shape[1]):
            f = table[k, c]
            if f >= 0 and face_pos[f] == want:
                out[k] = c
                break
    return out


@jit(nt.int64[:, :], _RI1)
def hint_fits(table: NDArray[np.int64], hint: NDArray[np.int64]) -> bool:
    """Whether every entry of ``hint`` (G,) is -1 or a face position of its group in the
    (G, K) face ``table`` (-1 padded): ``0 <= hint[g] < (table[g] >= 0).sum()``."""
    for g in range(table.shape[0]):
        size = 0
        for k in range(table.shape[1]):
            size += table[g, k] >= 0
        if hint[g] < -1 or hint[g] >= size:
            return False
    return True
