"""Compiled (numba) numerics of a vehicle's control period: state, rows, groups, disjunctions.

A period's state (:meth:`~mjformation.mpc.controller.MPCController._estimate`) and its plain
rows (slew, thrust, arena, speed, tube or terminal rest) used to be some 80 NumPy calls on
arrays of a few hundred entries, about 200 us per vehicle and period, most of it call
overhead. :func:`period_state` and :func:`plain_rows` compute them in one call each,
:func:`exact_disturbance` the disturbance estimate with exact sensors, :func:`qp_terms` the
rows with the cost terms and the unconstrained minimizer (LAPACK's ``dpotrs``, SciPy's, called
from the kernel); :func:`exclusion_groups` and :func:`disjunctive_parts` do the same for a
commit's exclusion groups and its disjunctions, :func:`toward`, :func:`row_violation` and
:func:`trajectory` for the polytope projection, the row check and the plan's positions, and
:func:`plan_numbers` for what a period flies from a solution. The
arithmetic is that of the NumPy code they replaced, operation for operation, so flights are
unchanged to the last bit: elementwise operations in the same order, and the products
(``Phi xi``, ``H u``, ``A x``) through BLAS's matrix-vector routine (numba's ``@`` calls
SciPy's BLAS for contiguous float64 arrays). That this equals NumPy's product to the bit holds
where both libraries' kernels agree: here (SciPy's OpenBLAS 0.3.30, NumPy's 0.3.31, Haswell
kernels) on every shape used, 0 mismatches in 300 random products each; the tests allow
1e-14 there, so they hold on any BLAS.

``min`` and ``max`` follow ``np.minimum`` and ``np.maximum`` where the NumPy code used them
(nan propagates, a tie gives the second operand, so even a zero's sign is NumPy's).

Compiled for one signature at import and cached next to this module. The kernels do not
bounds-check: their callers pass arrays of the documented shapes, and the public ones that
reach them (``ThrustPolytope.toward``, ``Rows.violation``, ``exclusion_groups``,
``PredictionModel.trajectory``, ``ProblemAssembler``'s problems) check or convert what they are
given first.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from llvmlite import ir
from numba import types as nt
from numba.core import cgutils
from numba.extending import intrinsic
from numpy.typing import NDArray

from mjformation.compiled import jit, link_scipy_lapack, maximum, minimum

_F1 = nt.Array(nt.float64, 1, "A", readonly=True)
_C2 = nt.Array(nt.float64, 2, "C", readonly=True)
_I1 = nt.Array(nt.int64, 1, "C", readonly=True)
_R2 = nt.Array(nt.float64, 2, "A", readonly=True)
_V1 = nt.Array(nt.float64, 1, "C", readonly=True)
_FORTRAN2 = nt.Array(nt.float64, 2, "F", readonly=True)
Array = NDArray[np.float64]


@jit(
    _F1,  # p
    _F1,  # v
    _F1,  # p_prev
    _F1,  # v_prev
    _C2,  # Phi
    _F1,  # reach_gain
    _F1,  # u_lower
    _F1,  # u_upper
    _F1,  # u_prev
    _F1,  # r_min
    _F1,  # r_max
    nt.float64,  # Ts
    nt.float64,  # max_speed
    _I1,  # previous_steps
    _I1,  # steps
)
def period_state(
    p: Array,
    v: Array,
    p_prev: Array,
    v_prev: Array,
    Phi: Array,
    reach_gain: Array,
    u_lower: Array,
    u_upper: Array,
    u_prev: Array,
    r_min: Array,
    r_max: Array,
    Ts: float,
    max_speed: float,
    previous_steps: NDArray[np.int64],
    steps: NDArray[np.int64],
) -> tuple[Array, Array, Array, Array, Array, Array, Array, Array, Array, Array]:
    """The period's model state from position ``p``, velocity ``v`` (3,) and the previous
    period's ``p_prev``, ``v_prev`` as the model sees them (m, m/s, world frame).

    Returns, in order:

    - ``xi`` (9,): the incremental state ``[x(k) - x(k-1); y(k)]``, states in the paper's
      order ``[r_x v_x r_y v_y r_z v_z]``;
    - ``free`` (3N,): the free response ``F = Phi xi`` (m);
    - ``reach_lo``, ``reach_hi`` (N, 3): per-step bounding box of every position the thrust
      limits can reach: ``y_j = F_j + sum_i c_ji (u(k+i) - u(k-1))`` with ``c_ji >= 0`` summing
      to ``reach_gain[j]`` (s^2) and each ``u(k+i)`` in the polytope's bounding box
      ``[u_lower, u_upper]`` (m/s^2), so the per-axis extremes are
      ``F_j + reach_gain[j] (u_lower - u(k-1))`` and likewise for the upper;
    - ``r_min``, ``r_max`` (3,): the arena widened to hold ``p`` (a vehicle outside it may
      not move further out);
    - ``free_velocity`` (3N,): velocities ``v(k+1) .. v(k+N)`` with ``u`` held,
      ``v + j dv(k)`` (m/s);
    - ``v_lo``, ``v_hi`` (N, 3): their bounds over every input within the thrust limits,
      ``free_j + j Ts (u_lower - u(k-1))`` and likewise for the upper;
    - ``segment_speed`` (S, 3): the per-axis speed bound over the segment ending at each
      constrained step ``steps`` (from ``previous_steps``; both ends included: the
      acceleration is constant over each period, so the speed is monotone in between) of the
      per-step bounds (N+1, 3), ``min(|v|, max_speed)`` now and ``min(max(-v_lo, v_hi),
      max_speed)`` at steps ``1 .. N`` (m/s).
    """
    n = reach_gain.size
    xi = np.empty(9)
    for a in range(3):
        xi[2 * a] = p[a] - p_prev[a]
        xi[2 * a + 1] = v[a] - v_prev[a]
        xi[6 + a] = p[a]
    free = Phi @ xi
    reach_lo = np.empty((n, 3))
    reach_hi = np.empty((n, 3))
    free_velocity = np.empty(3 * n)
    v_lo = np.empty((n, 3))
    v_hi = np.empty((n, 3))
    speed = np.empty((n + 1, 3))
    box_min = np.empty(3)
    box_max = np.empty(3)
    for a in range(3):
        down = u_lower[a] - u_prev[a]
        up = u_upper[a] - u_prev[a]
        box_min[a] = minimum(r_min[a], p[a])
        box_max[a] = maximum(r_max[a], p[a])
        speed[0, a] = minimum(abs(v[a]), max_speed)
        for j in range(n):
            f = free[3 * j + a]
            reach_lo[j, a] = f + reach_gain[j] * down
            reach_hi[j, a] = f + reach_gain[j] * up
            fv = v[a] + float(j + 1) * xi[2 * a + 1]
            free_velocity[3 * j + a] = fv
            gain = Ts * float(j + 1)
            lo = fv + gain * down
            hi = fv + gain * up
            v_lo[j, a] = lo
            v_hi[j, a] = hi
            speed[j + 1, a] = minimum(maximum(-lo, hi), max_speed)
    segment = np.empty((steps.size, 3))
    for s in range(steps.size):
        for a in range(3):
            top = speed[previous_steps[s], a]
            for j in range(previous_steps[s] + 1, steps[s] + 1):
                top = maximum(top, speed[j, a])
            segment[s, a] = top
    return xi, free, reach_lo, reach_hi, box_min, box_max, free_velocity, v_lo, v_hi, segment


@jit(_F1, _F1, _F1, _F1, nt.float64, nt.float64, nt.float64)
def exact_disturbance(
    v: Array, v_prev: Array, applied: Array, previous: Array, Ts: float, gain: float, bound: float
) -> Array:
    """The disturbance acceleration (3,) (m/s^2, world) with exact sensors: the inferred
    ``(v - v_prev) / Ts - applied`` low-passed from ``previous`` with ``gain`` and bounded per
    axis by ``bound`` (inf: none), as ``np.minimum(np.maximum(d, -bound), bound)`` gives it
    (``MPCController._bounded``'s clamp, which the estimator's path applies in NumPy)."""
    out = np.empty(3)
    for a in range(3):
        inferred = (v[a] - v_prev[a]) / Ts - applied[a]
        d = previous[a] + gain * (inferred - previous[a])
        out[a] = minimum(maximum(d, -bound), bound)
    return out


_B = nt.boolean


_PLAIN_ROWS = (
    _F1,  # slew
    _C2,  # thrust_matrix
    _C2,  # H
    _F1,  # h
    _V1,  # u_prev
    _C2,  # G
    _C2,  # Gv
    _F1,  # free
    _F1,  # free_velocity
    _F1,  # r_min
    _F1,  # r_max
    _R2,  # reach_lo
    _R2,  # reach_hi
    _R2,  # v_lo
    _R2,  # v_hi
    _B,  # prune
    nt.float64,  # max_speed
    _R2,  # promised
    _F1,  # radius
    _B,  # tube
)


@jit(*_PLAIN_ROWS)
def plain_rows(
    slew: Array,
    thrust_matrix: Array,
    H: Array,
    h: Array,
    u_prev: Array,
    G: Array,
    Gv: Array,
    free: Array,
    free_velocity: Array,
    r_min: Array,
    r_max: Array,
    reach_lo: Array,
    reach_hi: Array,
    v_lo: Array,
    v_hi: Array,
    prune: bool,
    max_speed: float,
    promised: Array,
    radius: Array,
    tube: bool,
) -> tuple[Array, Array, Array]:
    """A period's plain rows ``l <= A dU <= u`` (m, n) on the increments, in this order:

    - slew: ``|du_n(k+i)| <= slew`` per entry of ``dU`` (``slew`` (n,) or empty for none);
    - thrust: the polytope ``H u <= h`` on the input of every move, ``u(k-1)`` plus the
      increments so far: ``thrust_matrix dU <= h - H u(k-1)`` per move (``l = -inf``);
    - arena: ``r_min <= y(k+j) <= r_max`` per step and axis (m), ``G dU`` plus the free
      response ``free``; with ``prune`` a row is left out when the reachable box
      ``reach_lo, reach_hi`` (N, 3) lies inside the arena on that axis at that step (it could
      never bind, so the optimum is unchanged);
    - speed: ``|v_n(k+j)| <= max_speed`` per axis and step (m/s), ``Gv dU`` plus
      ``free_velocity``: the premise of the corner-cutting margins; rows that no input within
      the thrust limits can violate (the velocity bounds ``v_lo, v_hi`` (N, 3)) are left out;
    - with ``tube``, the tube: ``|y(k+j) - c(k+j)| <= radius_j`` per axis at every step round
      the committed positions ``promised`` (N, 3) (m), radii ``radius`` (N,) (m); else the
      terminal rest ``v(k+N) = 0`` (the plan ends at rest, so it can be held forever).
    """
    n = G.shape[1]
    n_steps = reach_lo.shape[0]
    arena = np.empty(3 * n_steps, dtype=np.int64)
    n_arena = 0
    speed = np.empty(3 * n_steps, dtype=np.int64)
    n_speed = 0
    for j in range(n_steps):
        for a in range(3):
            if not prune or reach_lo[j, a] < r_min[a] or reach_hi[j, a] > r_max[a]:
                arena[n_arena] = 3 * j + a
                n_arena += 1
            if v_hi[j, a] > max_speed or v_lo[j, a] < -max_speed:
                speed[n_speed] = 3 * j + a
                n_speed += 1
    n_tail = 3 * n_steps if tube else 3
    m = slew.size + thrust_matrix.shape[0] + n_arena + n_speed + n_tail
    A = np.zeros((m, n))
    lower = np.empty(m)
    upper = np.empty(m)
    row = 0
    for i in range(slew.size):
        A[row, i] = 1.0
        lower[row] = -slew[i]
        upper[row] = slew[i]
        row += 1
    room = h - H @ u_prev
    for i in range(thrust_matrix.shape[0]):
        A[row] = thrust_matrix[i]
        lower[row] = -np.inf
        upper[row] = room[i % h.size]
        row += 1
    for i in range(n_arena):
        r = arena[i]
        A[row] = G[r]
        lower[row] = r_min[r % 3] - free[r]
        upper[row] = r_max[r % 3] - free[r]
        row += 1
    for i in range(n_speed):
        r = speed[i]
        A[row] = Gv[r]
        lower[row] = -max_speed - free_velocity[r]
        upper[row] = max_speed - free_velocity[r]
        row += 1
    if tube:
        for r in range(3 * n_steps):
            c = promised[r // 3, r % 3] - free[r]
            A[row] = G[r]
            lower[row] = c - radius[r // 3]
            upper[row] = c + radius[r // 3]
            row += 1
    else:
        for r in range(3 * n_steps - 3, 3 * n_steps):
            A[row] = Gv[r]
            lower[row] = -free_velocity[r]
            upper[row] = -free_velocity[r]
            row += 1
    return A, lower, upper


@jit(_C2, _F1, _F1, _V1)
def row_violation(A: Array, lower: Array, upper: Array, x: Array) -> float:
    """Largest violation of ``lower <= A x <= upper`` at ``x`` (0 when satisfied; inf when a
    row's value is nan)."""
    ax = A @ x
    worst = 0.0
    for i in range(ax.size):
        below, above = lower[i] - ax[i], ax[i] - upper[i]
        if below != below or above != above:
            return np.inf  # nan in a bound or in A x: no number meets the row
        worst = max(worst, below, above)
    return worst


_DPOTRS = link_scipy_lapack("dpotrs")


@intrinsic
def _cholesky_solve(typingctx: Any, factor: Any, rhs: Any, upper: Any) -> tuple[Any, Any]:
    """LAPACK's ``dpotrs`` (SciPy's, as ``scipy.linalg.lapack.dpotrs`` calls it): ``rhs``
    (n,) overwritten by ``H^-1 rhs`` from ``factor`` (n, n), H's Cholesky factor in Fortran
    order (its upper triangle when ``upper``, else the lower); returns LAPACK's ``info``."""
    sig = nt.int32(factor, rhs, upper)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        i8, i32, f64 = ir.IntType(8), ir.IntType(32), ir.DoubleType()
        pointers = [i8.as_pointer(), i32.as_pointer(), i32.as_pointer(), f64.as_pointer()]
        pointers += [i32.as_pointer(), f64.as_pointer(), i32.as_pointer(), i32.as_pointer()]
        fn_type = ir.FunctionType(ir.VoidType(), pointers)
        fn = cgutils.get_or_insert_function(builder.module, fn_type, _DPOTRS)
        factor_array = context.make_array(signature.args[0])(context, builder, args[0])
        rhs_array = context.make_array(signature.args[1])(context, builder, args[1])
        n = builder.trunc(cgutils.unpack_tuple(builder, rhs_array.shape, 1)[0], i32)
        uplo = builder.select(args[2], ir.Constant(i8, ord("U")), ir.Constant(i8, ord("L")))
        uplo_p, n_p = (
            cgutils.alloca_once_value(builder, uplo),
            cgutils.alloca_once_value(builder, n),
        )
        one_p = cgutils.alloca_once_value(builder, ir.Constant(i32, 1))
        info_p = cgutils.alloca_once_value(builder, ir.Constant(i32, 0))
        data = [factor_array.data, n_p, rhs_array.data, n_p, info_p]
        builder.call(fn, [uplo_p, n_p, one_p, *data])
        return builder.load(info_p)

    return sig, codegen


_FREE = 7
"""Position of the free response among :func:`plain_rows`' arguments."""


@jit(
    nt.Tuple(_PLAIN_ROWS),  # the plain rows' arguments
    _R2,  # ref
    _FORTRAN2,  # eta_gt
    nt.float64,  # eta
    _FORTRAN2,  # factor
    _B,  # upper
)
def qp_terms(
    rows: tuple[Any, ...], ref: Array, eta_gt: Array, eta: float, factor: Array, upper: bool
) -> tuple[Array, Array, Array, Array, float, Array, float]:
    """A period's QP but its exclusion groups, in one pass: the :func:`plain_rows` (their
    arguments ``rows``), then the cost (65) ``dU' H dU + 2 lin' dU + constant`` for the
    reference ``ref`` (N, 3) (m), ``lin = eta_gt (F - Rd)`` (``eta_gt`` = eta G' (3M, 3N) in
    Fortran order, as NumPy's product reads it) and ``constant = (eta (F - Rd))' (F - Rd)``
    (m^2), its unconstrained minimizer ``-H^-1 lin`` from H's Cholesky ``factor`` (Fortran
    order, its ``upper`` triangle or the lower; :func:`_cholesky_solve`) and the plain rows'
    largest violation there (:func:`row_violation`).

    Returns ``(A, l, u, lin, constant, unconstrained, violation)``.

    Raises:
        RuntimeError: if LAPACK reports an illegal argument (as ``dpotrs``' wrapper did).
    """
    A, lower, upper_bound = plain_rows(*rows)
    free = rows[_FREE]
    err = np.empty(free.size)
    for r in range(free.size):
        err[r] = free[r] - ref[r // 3, r % 3]
    lin = eta_gt @ err
    constant = (eta * err) @ err
    minimizer = lin.copy()
    if _cholesky_solve(factor, minimizer, upper) != 0:  # type: ignore[call-arg]
        raise RuntimeError("dpotrs: illegal argument (the factor or its order)")
    unconstrained = -minimizer
    violation = row_violation(A, lower, upper_bound, unconstrained)
    return A, lower, upper_bound, lin, constant, unconstrained, violation


@jit(_C2, _F1, _V1, _V1)
def toward(H: Array, h: Array, inside: Array, target: Array) -> Array:
    """The point of the segment from ``inside`` (strictly inside ``H u <= h``) to ``target``
    (3,) that is closest to ``target`` and still in the polytope (m/s^2)."""
    step = target - inside
    rate = H @ step
    room = h - H @ inside
    s = 1.0
    for i in range(rate.size):
        if rate[i] > 0.0:
            s = min(s, room[i] / rate[i])
    return inside + max(s, 0.0) * step


@jit(_C2, _C2, _V1, _V1)
def trajectory(G: Array, Phi: Array, xi: Array, dU: Array) -> Array:
    """(N+1, 3) the position ``y(k)`` now (the last three entries of ``xi``), then the
    predicted positions ``G dU + Phi xi`` at steps ``1 .. N`` (m) for the increments ``dU``."""
    forced = G @ dU
    free = Phi @ xi
    out = np.empty((forced.size // 3 + 1, 3))
    out[0] = xi[6:]
    for r in range(forced.size):
        out[1 + r // 3, r % 3] = forced[r] + free[r]
    return out


@jit(_C2, _F1, _V1, _V1, _C2, _C2, _V1, _C2, _V1, nt.float64)
def plan_numbers(
    H: Array,
    h: Array,
    u_prev: Array,
    dU: Array,
    G: Array,
    Phi: Array,
    xi: Array,
    hessian: Array,
    lin: Array,
    constant: float,
) -> tuple[Array, Array, Array, float]:
    """What a period flies from the increments ``dU`` (3M,) a solve gave: the input ``u``
    (3,) pulled onto the thrust polytope ``H u <= h`` along the segment from 0 to ``u_prev +
    du`` (:func:`toward`; solver tolerance may leave it a hair outside), the increments with
    that first move, the plan's positions (:func:`trajectory`) and its cost (65)
    ``dU' hessian dU + 2 lin' dU + constant``. Returns ``(u, dU, positions, cost)``."""
    target = np.empty(3)
    for a in range(3):
        target[a] = u_prev[a] + dU[a]
    u = toward(H, h, np.zeros(3), target)
    flown = dU.copy()
    for a in range(3):
        flown[a] = u[a] - u_prev[a]
    positions = trajectory(G, Phi, xi, flown)
    cost = float(flown @ hessian @ flown + 2.0 * lin @ flown + constant)
    return u, flown, positions, cost


_I2 = nt.Array(nt.int64, 2, "A", readonly=True)
_A1i = nt.Array(nt.int64, 1, "A", readonly=True)


@jit(_I2, _A1i, _R2, _R2, _F1, _F1, _R2, _R2, _B, nt.float64)
def exclusion_groups(
    key: NDArray[np.int64],
    steps: NDArray[np.int64],
    lower: Array,
    upper: Array,
    r_min: Array,
    r_max: Array,
    reach_lo: Array,
    reach_hi: Array,
    prune: bool,
    pad: float,
) -> tuple[
    NDArray[np.int64], Array, Array, Array, NDArray[np.bool_], NDArray[np.bool_], NDArray[np.int64]
]:
    """The big-M, active faces and pruning of exclusion boxes ``[lower, upper]`` (g, 3) at
    prediction steps ``steps`` (g,) (see :func:`~mjformation.mpc.constraints.exclusion_groups`);
    returns the kept groups' ``(steps, lower, upper, big_m, active, satisfiable, key)``."""
    g = steps.size
    need = np.empty((g, 6))
    possible = np.empty((g, 6), dtype=np.bool_)
    satisfiable = np.empty(g, dtype=np.bool_)
    keep = np.empty(g, dtype=np.bool_)
    for i in range(g):
        j = steps[i] - 1
        any_face = False
        all_need = True
        for a in range(3):
            lo = maximum(r_min[a], reach_lo[j, a])
            hi = minimum(r_max[a], reach_hi[j, a])
            need[i, a] = upper[i, a] - lo
            need[i, a + 3] = hi - lower[i, a]
            possible[i, a] = hi >= upper[i, a]
            possible[i, a + 3] = lo <= lower[i, a]
        for p in range(6):
            any_face = any_face or possible[i, p]
            all_need = all_need and need[i, p] > 0.0
        satisfiable[i] = any_face
        keep[i] = all_need or not prune
    kept = np.flatnonzero(keep)
    big_m = np.empty((kept.size, 6))
    active = np.empty((kept.size, 6), dtype=np.bool_)
    for r in range(kept.size):
        i = kept[r]
        for p in range(6):
            big_m[r, p] = maximum(need[i, p], 0.0) + pad
            active[r, p] = possible[i, p] or not prune or not satisfiable[i]
    out_lower = np.empty((kept.size, 3))
    out_upper = np.empty((kept.size, 3))
    out_key = np.empty((kept.size, key.shape[1]), dtype=np.int64)
    for r in range(kept.size):
        out_lower[r] = lower[kept[r]]
        out_upper[r] = upper[kept[r]]
        out_key[r] = key[kept[r]]
    return steps[kept], out_lower, out_upper, big_m, active, satisfiable[kept], out_key


_R3 = nt.Array(nt.float64, 3, "A", readonly=True)
_Bo2 = nt.Array(nt.boolean, 2, "A", readonly=True)


@jit(_R2, _F1, _F1, _Bo2, _R3, _R2, _R2, _A1i)
def disjunctive_parts(
    A: Array,
    lower: Array,
    upper: Array,
    active: NDArray[np.bool_],
    a: Array,
    lo: Array,
    big_m: Array,
    guess: NDArray[np.int64],
) -> tuple[
    Array,
    Array,
    Array,
    Array,
    Array,
    Array,
    NDArray[np.int64],
    NDArray[np.int64],
    NDArray[np.int64],
    NDArray[np.int64],
]:
    """A problem's disjunctions from its plain rows ``lower <= A dU <= upper`` and its
    exclusion groups' face rows ``a_p' dU >= lo_p`` ((g, 6, n), (g, 6)), big-M (g, 6) and
    active faces (g, 6): a group with one active face is a plain row, one with two or more a
    disjunction, its active faces in face order.

    Returns ``(A, l, u)`` of the plain rows (the given ones, then the single faces, ``u``
    infinite), then per disjunction face its row ``F``, enforced lower bound ``face_l``, big-M,
    disjunction, group and face index ``p``, and per disjunction the position of the face
    ``guess`` (g,) names among its active faces (-1 when unknown or inactive)."""
    g, n = active.shape[0], A.shape[1]
    count = np.zeros(g, dtype=np.int64)
    for i in range(g):
        for p in range(6):
            count[i] += active[i, p]
    n_one = 0
    n_faces = 0
    n_multi = 0
    for i in range(g):
        if count[i] == 1:
            n_one += 1
        elif count[i] > 1:
            n_faces += count[i]
            n_multi += 1
    m = A.shape[0]
    plain = np.empty((m + n_one, n))
    plain[:m] = A
    plain_l = np.empty(m + n_one)
    plain_l[:m] = lower
    plain_u = np.full(m + n_one, np.inf)
    plain_u[:m] = upper
    F = np.empty((n_faces, n))
    face_l = np.empty(n_faces)
    face_m = np.empty(n_faces)
    disjunction = np.empty(n_faces, dtype=np.int64)
    source = np.empty(n_faces, dtype=np.int64)
    index = np.empty(n_faces, dtype=np.int64)
    hint = np.empty(n_multi, dtype=np.int64)
    row, face, k = m, 0, 0
    for i in range(g):
        if count[i] == 1:
            for p in range(6):
                if active[i, p]:
                    plain[row] = a[i, p]
                    plain_l[row] = lo[i, p]
                    row += 1
        elif count[i] > 1:
            hint[k] = -1
            position = 0
            for p in range(6):
                if active[i, p]:
                    if p == guess[i]:
                        hint[k] = position
                    F[face] = a[i, p]
                    face_l[face] = lo[i, p]
                    face_m[face] = big_m[i, p]
                    disjunction[face] = k
                    source[face] = i
                    index[face] = p
                    face += 1
                    position += 1
            k += 1
    return plain, plain_l, plain_u, F, face_l, face_m, disjunction, source, index, hint
