"""Reference for the fleet inner loop: the one-vehicle attitude law and mixer, one vehicle per call.

This is the scalar code the package ran before the inner loop was vectorized over vehicles
(kept here, not in the package, so the package has one implementation). The fleet code must
reproduce it to the last bit: it performs the same floating-point operations in the same order.
"""

from __future__ import annotations

import math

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
    m = r_des.T @ r - r.T @ r_des
    e_r = 0.5 * np.array([m[2, 1], m[0, 2], m[1, 0]])
    return -kr * e_r - kw * omega + np.cross(omega, inertia @ omega)


def thrusts(
    inv: NDArray[np.float64], lo: float, hi: float, thrust: float, tau: NDArray[np.float64]
) -> NDArray[np.float64]:
    """One vehicle's prioritized mixer (``inv`` = A^-1, (4, 4)); rotor thrusts (N), (4,)."""
    exact = inv @ np.array([thrust, tau[0], tau[1], tau[2]])
    if np.all(exact >= lo) and np.all(exact <= hi):
        return exact
    share = inv[:, 0]
    f = min(max(thrust, float(np.max(lo / share))), float(np.min(hi / share)))
    base = share * f
    rp = inv[:, 1:3] @ tau[:2]
    yaw = inv[:, 3]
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
