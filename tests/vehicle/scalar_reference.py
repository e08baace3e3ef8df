"""Reference for the fleet inner loop: the one-vehicle attitude law and mixer, one vehicle per call.

The scalar code the package ran before the inner loop was vectorized over vehicles and then
compiled (kept here, not in the package, so the package has one implementation), with its two
matrix products written out as the package rounds them (``R_des' R`` by fused multiply-adds,
``A^-1 w`` in two lanes, the orders NumPy's BLAS kernels had here): the fleet code must
reproduce it to the last bit, on any machine, whatever its BLAS.
"""

from __future__ import annotations

import math
from fractions import Fraction

import mujoco
import numpy as np
from numpy.typing import NDArray

from mjformation.world import World


def rotation(world: World, i: int) -> NDArray[np.float64]:
    """Body-to-world DCM of vehicle i: the quaternion over its norm (squares summed in order
    w, x, y, z), then ``mju_quat2Mat``."""
    a = world.vehicles[i].qpos_adr
    q = world.data.qpos[a + 3 : a + 7].copy()
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, q / math.sqrt(float(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)))
    return mat.reshape(3, 3)


def torque(
    kr: NDArray[np.float64],
    kw: NDArray[np.float64],
    inertia: NDArray[np.float64],
    r: NDArray[np.float64],
    omega: NDArray[np.float64],
    r_des: NDArray[np.float64],
) -> NDArray[np.float64]:
    """``-Kr e_R - Kw omega + omega x (J omega)`` of one vehicle (N m, body frame)."""
    a = _transposed_product(r_des, r)
    m = a - a.T  # R_des' R - R' R_des: the same products, transposed
    e_r = 0.5 * np.array([m[2, 1], m[0, 2], m[1, 0]])
    return -kr * e_r - kw * omega + np.cross(omega, inertia @ omega)


def thrusts(
    inv: NDArray[np.float64],
    lo: float,
    hi: float,
    thrust: float,
    tau: NDArray[np.float64],
    roll_pitch_first: bool = False,
) -> NDArray[np.float64]:
    """One vehicle's prioritized mixer (``inv`` = A^-1, (4, 4)); rotor thrusts (N), (4,)."""
    w = [thrust, float(tau[0]), float(tau[1]), float(tau[2])]
    exact = np.array(
        [(row[0] * w[0] + row[2] * w[2]) + (row[1] * w[1] + row[3] * w[3]) for row in inv.tolist()]
    )
    if np.all(exact >= lo) and np.all(exact <= hi):
        return exact
    share = inv[:, 0]
    yaw = inv[:, 3]
    rp = np.array([_fma(row[1], float(tau[0]), row[2] * float(tau[1])) for row in inv.tolist()])
    t_low, t_high = float(np.max(lo / share)), float(np.min(hi / share))
    f = min(max(thrust, t_low), t_high)
    if roll_pitch_first:  # the thrust nearest the request at which rp and some yaw fit
        lo_s, hi_s = (lo - rp) / yaw, (hi - rp) / yaw
        a, c = np.where(yaw < 0.0, hi_s, lo_s), np.where(yaw < 0.0, lo_s, hi_s)
        b = -share / yaw
        f_low, f_high, fits = -math.inf, math.inf, True
        for j in range(4):
            for k in range(4):
                slope, room = b[j] - b[k], c[k] - a[j]
                if slope > 0.0:
                    f_high = min(f_high, float(room / slope))
                elif slope < 0.0:
                    f_low = max(f_low, float(room / slope))
                elif room < 0.0:
                    fits = False
        fit = fits and f_low <= f_high
        f = min(max(thrust, f_low), f_high) if fit else 0.5 * (t_low + t_high)
    base = share * f
    p_a, p_b = (lo - base) / yaw, (hi - base) / yaw
    q = -rp / yaw
    neg = yaw < 0.0
    p_lo = np.where(neg, p_b, p_a)
    p_hi = np.where(neg, p_a, p_b)
    gap = p_hi[None, :] - p_lo[:, None]
    slope = q[:, None] - q[None, :]
    limiting = gap < slope
    alpha = max(0.0, float(np.min(gap[limiting] / slope[limiting], initial=1.0)))
    s_lo = float(np.max(p_lo + alpha * q))
    s_hi = float(np.min(p_hi + alpha * q))
    s = min(max(float(tau[2]), s_lo), s_hi)
    return np.asarray(np.clip(base + alpha * rp + s * yaw, lo, hi))


def _fma(a: float, b: float, c: float) -> float:
    """``a b + c`` rounded once: exact rational arithmetic, then the nearest double."""
    return float(Fraction(a) * Fraction(b) + Fraction(c))


def _transposed_product(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
    """``x' y`` of 3 x 3 matrices, each entry ``fma(x2 y2, fma(x1 y1, x0 y0))``."""
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            acc = float(x[0, i]) * float(y[0, j])
            acc = _fma(float(x[1, i]), float(y[1, j]), acc)
            out[i, j] = _fma(float(x[2, i]), float(y[2, j]), acc)
    return out
