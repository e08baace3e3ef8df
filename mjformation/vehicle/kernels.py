"""Compiled (numba) inner loop of a fleet: attitude law and mixer per physics step, one call.

A physics step of the inner loop used to be about 25 NumPy and Python calls (the rotation
matrices, two batched matrix products, the torque, the mixer, the checks), 72 us here, for a
few hundred floating-point operations. :func:`fleet_thrusts` does the whole step for every
vehicle in one call (3.7 us for three vehicles); :func:`torques`, :func:`unsaturated` and
:func:`saturate` are its parts, the only implementation of :meth:`AttitudeController.torque`
and of :meth:`Mixer.thrusts` (the prioritized saturation, on 4-14 % of the steps of the
built-ins, took about 100 us in NumPy).

The arithmetic is written out in the order the NumPy code computed it here, so flights are
unchanged to the last bit (checked on all built-in scenarios):

- the body rotation is MuJoCo's own ``mju_quat2Mat``, called from the compiled code (at the
  address the bindings' library has it), of the quaternion divided by its 2-norm, the squares
  summed in order w, x, y, z;
- ``A = R_des' R``: each entry ``fma(a2, b2, fma(a1, b1, a0 b0))``, the fused multiply-adds
  of the BLAS matrix kernel NumPy's ``matmul`` called;
- ``J omega``: products summed in index order (exact for the diagonal inertia the MJCF
  models give, whatever the order);
- the torque ``(-Kr e_R - Kw omega) + omega x (J omega)``, as the Python floats gave it;
- ``T = A^-1 w``: ``(m0 w0 + m2 w2) + (m1 w1 + m3 w3)`` per rotor, the two-lane order of the
  BLAS matrix-vector kernel;
- in the saturation, the roll/pitch part ``fma(m1, w1, m2 w2)`` per rotor (the batched matrix
  product's order: 8000 random X and + layouts, every bit equal), the rest elementwise in
  NumPy's order, ``min`` and ``max`` as ``np.minimum`` and ``np.maximum`` (nan propagates).

The public functions are compiled for one signature each at import, the row helpers with
them, and cached next to this module. They do not bounds-check: :class:`InnerLoop` and the
callers in :mod:`~mjformation.vehicle.attitude` and :mod:`~mjformation.vehicle.mixer` pass
arrays of the shapes documented.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
from llvmlite import ir
from numba import types as nt
from numba.core import cgutils
from numba.extending import intrinsic
from numpy.typing import NDArray

from mjformation.compiled import jit, link_mujoco, maximum, minimum

_F1, _F2, _F3 = nt.float64[:], nt.float64[:, :], nt.float64[:, :, :]
_I1, _I2 = nt.int64[:], nt.int64[:, :]
_C2 = nt.float64[:, ::1]
_R1 = nt.Array(nt.float64, 1, "A", readonly=True)
_R2 = nt.Array(nt.float64, 2, "A", readonly=True)
_B1 = nt.boolean[:]
Array = NDArray[np.float64]
Index = NDArray[np.int64]
Mask = NDArray[np.bool_]


link_mujoco("mju_quat2Mat")


@intrinsic
def _quat2mat(typingctx: Any, out: Any, quat: Any) -> tuple[Any, Any]:
    """``mju_quat2Mat(out, quat)``: out (9,) and quat (4,) contiguous float64 arrays."""
    sig = nt.void(out, quat)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        double_ptr = ir.DoubleType().as_pointer()
        fn_type = ir.FunctionType(ir.VoidType(), [double_ptr, double_ptr])
        fn = cgutils.get_or_insert_function(builder.module, fn_type, "mju_quat2Mat")
        res = context.make_array(signature.args[0])(context, builder, args[0])
        q = context.make_array(signature.args[1])(context, builder, args[1])
        builder.call(fn, [res.data, q.data])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _fma(typingctx: Any, a: Any, b: Any, c: Any) -> tuple[Any, Any]:
    """``a b + c`` rounded once (IEEE fused multiply-add), float64."""
    sig = nt.float64(nt.float64, nt.float64, nt.float64)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.fma(*args)

    return sig, codegen


@jit(_F1, _I1, _C2, _C2)
def rotations(qpos: Array, quat_adr: Index, unit: Array, rotation: Array) -> None:
    """Body-to-world matrices (n, 9), row-major, of the quaternions at ``qpos[quat_adr[i]:+4]``
    normalized into ``unit`` (n, 4) (the same numbers as ``World.rotation``)."""
    for i in range(quat_adr.size):
        a = quat_adr[i]
        w, x, y, z = qpos[a], qpos[a + 1], qpos[a + 2], qpos[a + 3]
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        unit[i, 0], unit[i, 1], unit[i, 2], unit[i, 3] = w / norm, x / norm, y / norm, z / norm
        _quat2mat(rotation[i], unit[i])  # type: ignore[call-arg]


@numba.njit(cache=True, nogil=True)
def _product(r_des: Array, r: Array, row: int, col: int) -> float:
    """Entry (row, col) of ``R_des' R`` from the flat row-major (9,) matrices."""
    acc = r_des[row] * r[col]
    acc = _fma(r_des[3 + row], r[3 + col], acc)  # type: ignore[call-arg]
    return _fma(r_des[6 + row], r[6 + col], acc)


@numba.njit(cache=True, nogil=True)
def _torque_row(
    r: Array,
    w0: float,
    w1: float,
    w2: float,
    r_des: Array,
    neg_kr: Array,
    kw: Array,
    j: Array,
    out: Array,
) -> None:
    """One vehicle's torque (3,) into ``out``: r, r_des flat (9,), body rates w, gains (3,),
    inertia J (3, 3)."""
    j0 = j[0, 0] * w0 + j[0, 1] * w1 + j[0, 2] * w2
    j1 = j[1, 0] * w0 + j[1, 1] * w1 + j[1, 2] * w2
    j2 = j[2, 0] * w0 + j[2, 1] * w1 + j[2, 2] * w2
    e0 = 0.5 * (_product(r_des, r, 2, 1) - _product(r_des, r, 1, 2))
    e1 = 0.5 * (_product(r_des, r, 0, 2) - _product(r_des, r, 2, 0))
    e2 = 0.5 * (_product(r_des, r, 1, 0) - _product(r_des, r, 0, 1))
    out[0] = (neg_kr[0] * e0 - kw[0] * w0) + (w1 * j2 - w2 * j1)
    out[1] = (neg_kr[1] * e1 - kw[1] * w1) + (w2 * j0 - w0 * j2)
    out[2] = (neg_kr[2] * e2 - kw[2] * w2) + (w0 * j1 - w1 * j0)


@numba.njit(cache=True, nogil=True)
def _mix_row(inverse: Array, low: float, high: float, wrench: Array, out: Array) -> bool:
    """One vehicle's rotor thrusts (4,) ``A^-1 w`` into ``out``; whether all lie in
    ``[low, high]`` (False for nan)."""
    inside = True
    for rotor in range(4):
        m = inverse[rotor]
        t = (m[0] * wrench[0] + m[2] * wrench[2]) + (m[1] * wrench[1] + m[3] * wrench[3])
        out[rotor] = t
        inside &= low <= t <= high
    return inside


@jit(_F2, _F2, _F2, _F2, _F2, _F3, _F2)
def torques(
    r: Array, omega: Array, r_des: Array, neg_kr: Array, kw: Array, inertia: Array, out: Array
) -> None:
    """PD attitude torques (n, 3) into ``out`` (see :meth:`AttitudeController.torque`);
    ``r`` and ``r_des`` flat row-major (n, 9)."""
    for i in range(out.shape[0]):
        w = omega[i]
        _torque_row(r[i], w[0], w[1], w[2], r_des[i], neg_kr[i], kw[i], inertia[i], out[i])


@jit(_F3, _F1, _F1, _F2, _F2, _B1)
def unsaturated(
    inverse: Array, low: Array, high: Array, wrench: Array, out: Array, inside: Mask
) -> None:
    """Rotor thrusts ``A^-1 w`` (n, 4) into ``out`` and per vehicle whether all lie within
    the rotor limits ``[low, high]`` into ``inside``."""
    for i in range(out.shape[0]):
        inside[i] = _mix_row(inverse[i], low[i], high[i], wrench[i], out[i])


@numba.njit(cache=True, nogil=True)
def _yaw_range(low: float, high: float, taken: float, y: float) -> tuple[float, float]:
    """The yaw torques s for which a rotor with ``taken`` (N) of its thrust spoken for and
    yaw coefficient ``y`` stays in ``[low, high]``: ``low <= taken + y s <= high``."""
    s_a, s_b = (low - taken) / y, (high - taken) / y
    return (s_b, s_a) if y < 0.0 else (s_a, s_b)


@numba.njit(cache=True, nogil=True)
def _roll_pitch_thrust(
    inverse: Array, low: float, high: float, request: float, rp: Array, middle: float
) -> float:
    """The total thrust nearest ``request`` at which the roll/pitch shares ``rp`` (4,) and some
    yaw torque fit the rotors: rotor r holds ``low <= share f + rp + y s <= high``, i.e. s in
    ``[a_r + b_r f, c_r + b_r f]``, and some s fits when ``a_j + b_j f <= c_k + b_k f`` for
    every pair (j, k), an interval of f. ``middle`` when it is empty (rp spans more than the
    rotors do; the roll/pitch scale then shrinks rp)."""
    a, b, c = np.empty(4), np.empty(4), np.empty(4)
    for rotor in range(4):
        m = inverse[rotor]
        a[rotor], c[rotor] = _yaw_range(low, high, rp[rotor], m[3])
        b[rotor] = -m[0] / m[3]
    f_low, f_high, fits = -np.inf, np.inf, True
    for j in range(4):
        for k in range(4):
            slope, room = b[j] - b[k], c[k] - a[j]
            if slope > 0.0:
                f_high = minimum(f_high, room / slope)
            elif slope < 0.0:
                f_low = maximum(f_low, room / slope)
            elif room < 0.0:
                fits = False
    if fits and f_low <= f_high:
        return minimum(maximum(request, f_low), f_high)
    return middle


@numba.njit(cache=True, nogil=True)
def _saturated_row(
    inverse: Array, low: float, high: float, wrench: Array, out: Array, roll_pitch_first: bool
) -> None:
    """One vehicle's prioritized rotor thrusts (4,) for ``wrench`` (4,) into ``out`` (see
    :class:`~mjformation.vehicle.mixer.Mixer`), nan when the wrench has one."""
    rp = np.empty(4)
    for rotor in range(4):
        m = inverse[rotor]
        rp[rotor] = _fma(m[1], wrench[1], m[2] * wrench[2])  # type: ignore[call-arg]
    # (1) total thrust: the range four rotors reach with zero torque; or, roll/pitch first,
    # the range at which the whole roll/pitch share rp and some yaw torque s fit (below).
    t_low, t_high = low / inverse[0, 0], high / inverse[0, 0]
    for rotor in range(1, 4):
        t_low = maximum(t_low, low / inverse[rotor, 0])
        t_high = minimum(t_high, high / inverse[rotor, 0])
    f = minimum(maximum(wrench[0], t_low), t_high)
    if roll_pitch_first:
        f = _roll_pitch_thrust(inverse, low, high, wrench[0], rp, 0.5 * (t_low + t_high))
    # (2) roll/pitch scale alpha: T = base + alpha rp + s yaw must fit for some yaw s, whose
    # bounds per rotor are [p_lo + alpha q, p_hi + alpha q].
    base, q = np.empty(4), np.empty(4)
    p_lo, p_hi = np.empty(4), np.empty(4)
    for rotor in range(4):
        m = inverse[rotor]
        base[rotor] = m[0] * f
        p_lo[rotor], p_hi[rotor] = _yaw_range(low, high, base[rotor], m[3])
        q[rotor] = -rp[rotor] / m[3]
    # Need p_lo[j] + alpha q[j] <= p_hi[k] + alpha q[k] for all rotor pairs (j, k): the pairs
    # that bind before alpha = 1 (slope > gap >= 0) limit it.
    least = 0.0
    for j in range(4):
        for k in range(4):
            gap, slope = p_hi[k] - p_lo[j], q[j] - q[k]
            ratio = gap / slope if gap < slope else 1.0
            least = ratio if j == 0 and k == 0 else minimum(least, ratio)
    alpha = maximum(0.0, least)
    # (3) yaw: nearest to the request within the interval left at this alpha.
    s_low, s_high = p_lo[0] + alpha * q[0], p_hi[0] + alpha * q[0]
    for rotor in range(1, 4):
        s_low = maximum(s_low, p_lo[rotor] + alpha * q[rotor])
        s_high = minimum(s_high, p_hi[rotor] + alpha * q[rotor])
    s = minimum(maximum(wrench[3], s_low), s_high)
    for rotor in range(4):
        t = base[rotor] + alpha * rp[rotor] + s * inverse[rotor, 3]
        out[rotor] = minimum(maximum(t, low), high)


@jit(_F3, _F1, _F1, _F2, _F2, _B1, _B1)
def saturate(
    inverse: Array,
    low: Array,
    high: Array,
    wrench: Array,
    out: Array,
    inside: Mask,
    roll_pitch_first: Mask,
) -> None:
    """The rows of ``out`` (n, 4) of the vehicles not ``inside`` their rotor limits replaced
    by their prioritized thrusts for ``wrench`` (n, 4) (:meth:`Mixer.saturate`), roll/pitch
    before thrust where ``roll_pitch_first``."""
    for i in range(out.shape[0]):
        if not inside[i]:
            _saturated_row(inverse[i], low[i], high[i], wrench[i], out[i], roll_pitch_first[i])


FLEET_THRUSTS_TYPES = (
    _F1,
    _F1,
    _I1,
    _I2,
    _R1,
    _R2,
    _F2,
    _F2,
    _F3,
    _F3,
    _F1,
    _F1,
    _F1,
    _C2,
    _C2,
    _F2,
    _F2,
    _B1,
    _F1,
    _I2,
)
"""The argument types of :func:`fleet_thrusts` (for the kernels that call it)."""


@jit(*FLEET_THRUSTS_TYPES)
def fleet_thrusts(
    qpos: Array,
    qvel: Array,
    quat_adr: Index,
    omega_idx: Index,
    thrust: Array,
    r_des: Array,
    neg_kr: Array,
    kw: Array,
    inertia: Array,
    inverse: Array,
    low: Array,
    high: Array,
    first_cos: Array,
    unit: Array,
    rotation: Array,
    wrench: Array,
    out: Array,
    inside: Mask,
    ctrl: Array,
    ctrl_idx: Index,
) -> bool:
    """One physics step of every vehicle's inner loop (see :class:`InnerLoop`).

    Reads attitudes and body rates from ``qpos`` / ``qvel``; ``r_des`` flat row-major (n, 9).
    A saturated vehicle's mixer puts roll/pitch before total thrust once its tilt is beyond
    the one whose cosine ``first_cos`` (n,) holds (:class:`InnerLoop`).
    Fills ``unit`` (n, 4), ``rotation`` (n, 9), the wrenches ``(F, tau)`` (n, 4), the rotor
    thrusts ``out`` (n, 4) (prioritized where the unsaturated ones leave the rotor limits) and
    ``inside`` (n,): whether the unsaturated ones were within them. Returns whether every
    thrust is finite; then (only then) writes them to ``ctrl[ctrl_idx]``.
    """
    rotations(qpos, quat_adr, unit, rotation)
    n = quat_adr.size
    finite = True
    for i in range(n):
        w0, w1, w2 = qvel[omega_idx[i, 0]], qvel[omega_idx[i, 1]], qvel[omega_idx[i, 2]]
        wrench[i, 0] = thrust[i]
        _torque_row(rotation[i], w0, w1, w2, r_des[i], neg_kr[i], kw[i], inertia[i], wrench[i, 1:])
        inside[i] = _mix_row(inverse[i], low[i], high[i], wrench[i], out[i])
        if not inside[i]:  # beyond the rotor limits, or nan; R_zz = cos(tilt)
            first = rotation[i, 8] < first_cos[i]
            _saturated_row(inverse[i], low[i], high[i], wrench[i], out[i], first)
            for rotor in range(4):
                finite &= math.isfinite(out[i, rotor])
    if finite:
        for i in range(n):
            for rotor in range(4):
                ctrl[ctrl_idx[i, rotor]] = out[i, rotor]
    return finite
