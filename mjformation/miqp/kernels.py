"""Compiled (numba) inner loops of a face-branching node: its bounds, face violations and
choices (the set-up's passes are in :mod:`mjformation.miqp.setup_kernels`).

A node of the condensed MPC QP costs about 0.4 ms here, of which the DAQP solve is a quarter;
the rest was some 60 NumPy calls on arrays of a few hundred entries, each paying its call
overhead. These loops do that work in one call each. They use only exact operations
(comparisons, gathers, min/max, one subtraction, product or quotient per entry, in the same
order as the NumPy they replace), never a sum, so every result is bit-identical to it; the
sums and matrix products stay in NumPy. Each is compiled for its one signature when this module
is imported (about 3 s the first time, then loaded from the cache next to the module in about
0.3 s), so no compilation ever lands in a control period; other argument types are refused.
"""

from __future__ import annotations

import numpy as np
from numba import types as nt
from numpy.typing import NDArray

from mjformation.compiled import jit

#: Relative slack below which a lower bound above its upper bound counts as touching.
TOUCH_TOL = 1e-12

_F1, _F2 = nt.float64[:], nt.float64[:, :]
_I1, _I2 = nt.int64[:], nt.int64[:, :]
_B1, _B2 = nt.boolean[:], nt.boolean[:, :]


@jit(nt.float64)
def touch(bound: float) -> float:
    """``bound`` loosened by ``TOUCH_TOL`` (relative, at least absolute): a lower bound up to
    this far above an upper ``bound`` crosses it by round-off only (negate for lower bounds)."""
    return bound + TOUCH_TOL * max(1.0, abs(bound))


@jit(_I1, _I2, _I1, _F1, _F1, _F1, _F1, _I1)
def chosen_bounds(
    decisions: NDArray[np.int64],
    table: NDArray[np.int64],
    face_class: NDArray[np.int64],
    face_l: NDArray[np.float64],
    face_u: NDArray[np.float64],
    l0: NDArray[np.float64],
    u0: NDArray[np.float64],
    touching0: NDArray[np.int64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Class bounds ``l0, u0`` intersected with each decided group's face interval; where a
    lower bound then exceeds its upper one by round-off only (``TOUCH_TOL`` relative), the
    upper is set to the lower. Only the chosen faces' classes and ``touching0`` can cross."""
    l = l0.copy()
    u = u0.copy()
    crossing = np.empty(decisions.size + touching0.size, dtype=np.int64)
    n = 0
    for g in range(decisions.size):
        d = decisions[g]
        if d >= 0:
            f = table[g, d]
            c = face_class[f]
            l[c] = max(l[c], face_l[f])
            u[c] = min(u[c], face_u[f])
            crossing[n] = c
            n += 1
    for c in touching0:
        crossing[n] = c
        n += 1
    for i in range(n):
        c = crossing[i]
        if l[c] > u[c] and l[c] <= touch(u[c]):
            u[c] = l[c]
    return l, u


@jit(_F1, _I2, _F2, _F2, _B2)
def face_violations(
    fx: NDArray[np.float64],
    class_table: NDArray[np.int64],
    l_table: NDArray[np.float64],
    u_table: NDArray[np.float64],
    valid: NDArray[np.bool_],
) -> NDArray[np.float64]:
    """(G, K) violation ``max(l - d'x, d'x - u, 0)`` of each face's interval, from the class
    values ``fx = D x``; inf on padding."""
    rows, cols = class_table.shape
    viol = np.empty((rows, cols))
    for g in range(rows):
        for k in range(cols):
            if valid[g, k]:
                v = fx[class_table[g, k]]
                viol[g, k] = max(max(l_table[g, k] - v, v - u_table[g, k]), 0.0)
            else:
                viol[g, k] = np.inf
    return viol


@jit(_F2, _I1, _I1, nt.float64)
def satisfied_faces(
    viol: NDArray[np.float64],
    decisions: NDArray[np.int64],
    hint: NDArray[np.int64],
    sat_tol: float,
) -> tuple[bool, NDArray[np.int64]]:
    """Whether every undecided group has a face violated by at most ``sat_tol``; if so the
    decisions completed with, per undecided group, its hinted face when satisfied, else its
    least violated face (the first on ties)."""
    complete = decisions.copy()
    for g in range(decisions.size):
        if decisions[g] >= 0:
            continue
        best = 0
        for k in range(1, viol.shape[1]):
            if viol[g, k] < viol[g, best]:
                best = k
        if viol[g, best] > sat_tol:
            return False, complete
        h = hint[g]
        complete[g] = h if h >= 0 and viol[g, h] <= sat_tol else best
    return True, complete


@jit(_F2, _F2, _I1, _F2, nt.boolean)
def branching_group(
    viol: NDArray[np.float64],
    gain_viol: NDArray[np.float64],
    decisions: NDArray[np.int64],
    gain_scale: NDArray[np.float64],
    squared: bool,
) -> tuple[int, NDArray[np.float64]]:
    """The undecided group whose least child gain at the violations ``viol`` is largest (the
    first on ties), and its faces' gains at ``gain_viol``: ``v^2 / gain_scale``
    (``squared``) or ``v``; inf on padding."""
    best_group = -1
    best_min = -np.inf
    for g in range(decisions.size):
        if decisions[g] >= 0:
            continue
        low = np.inf
        for k in range(viol.shape[1]):
            v = viol[g, k]
            gain = v * v / gain_scale[g, k] if squared else v
            low = min(low, gain)
        if best_group < 0 or low > best_min:
            best_group, best_min = g, low
    gains = np.empty(viol.shape[1])
    for k in range(viol.shape[1]):
        v = gain_viol[best_group, k]
        gains[k] = v * v / gain_scale[best_group, k] if squared else v
    return best_group, gains


@jit(_F1, _F1, _F1, _B1)
def dual_support(
    y: NDArray[np.float64],
    l: NDArray[np.float64],
    u: NDArray[np.float64],
    is_box_row: NDArray[np.bool_],
) -> NDArray[np.int64]:
    """Indices of the components of ``y`` that enter ``g(y)``: nonzero, not on a folded box
    row, and not pushing on an infinite bound."""
    keep = np.empty(y.size, dtype=np.int64)
    n = 0
    for i in range(y.size):
        yi = y[i]
        if yi == 0.0 or is_box_row[i]:
            continue
        if (yi > 0.0 and np.isinf(u[i])) or (yi < 0.0 and np.isinf(l[i])):
            continue
        keep[n] = i
        n += 1
    return keep[:n]


@jit(_F1, _F1, _F1, nt.boolean, nt.float64, nt.int64, nt.int64, nt.int64)
def daqp_bounds(
    l: NDArray[np.float64],
    u: NDArray[np.float64],
    y0: NDArray[np.float64],
    warm: bool,
    big: float,
    active: int,
    lower: int,
    equality: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int32]]:
    """DAQP's bounds (clipped to ``+-big``) and constraint flags: ``equality`` where the
    bounds meet; with ``warm``, ``active`` (upper) or ``active | lower`` where ``y0`` pushes
    on a finite bound (the parent's working set)."""
    m = l.size
    lo = np.empty(m)
    hi = np.empty(m)
    sense = np.zeros(m, dtype=np.int32)
    for i in range(m):
        lo[i] = max(l[i], -big)
        hi[i] = min(u[i], big)
        if lo[i] == hi[i]:
            sense[i] = equality
        elif warm:
            if y0[i] < 0.0 and lo[i] > -big:
                sense[i] = active | lower
            elif y0[i] > 0.0 and hi[i] < big:
                sense[i] = active
    return lo, hi, sense
