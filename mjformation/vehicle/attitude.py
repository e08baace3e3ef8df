"""Outer-to-inner loop command (66)-(68) and the PD attitude law on SO(3).

Frames: world frame z-up; R maps body to world (columns are the body axes in world
coordinates); body rates and torques in the body frame. Units: N, N m, rad, rad/s, kg m^2.
:func:`attitude_error` and :class:`AttitudeController` take any leading (vehicle) dimensions,
so one call serves a whole fleet; the arithmetic per element is the same as for one vehicle.
The controller's torque runs in :mod:`mjformation.vehicle.kernels` (``R_des' R`` by fused
multiply-adds); :func:`attitude_error` uses NumPy's matrix product, which may differ from it in
the last bit on another BLAS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mjformation.vehicle import kernels

DEFAULT_TILT_LIMIT = math.radians(60.0)
"""Largest tilt (rad) :func:`thrust_and_attitude` commands; the MPC itself stays within 30 deg,
so this only bounds degenerate or infeasible requests."""

ATTITUDE_NATURAL_FREQUENCY = 30.0
"""Default natural frequency omega_n of the linearized attitude loop (rad/s), about 4.8 Hz."""

ATTITUDE_DAMPING = 0.9
"""Default damping ratio zeta of the linearized attitude loop."""

_E3 = np.array([0.0, 0.0, 1.0])
_TINY = 1e-12


def _hat(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Skew-symmetric matrix with hat(a) @ b = a x b."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


_SKEW = np.array([7, 2, 3, 5, 6, 1])
"""Flat (row-major 3 x 3) indices of (m21, m02, m10) then of their transposes (m12, m20, m01)."""


def axis_angle_to_dcm(axis: ArrayLike, angle: float) -> NDArray[np.float64]:
    """Rotation matrix of a rotation by ``angle`` (rad) about the unit ``axis`` (Rodrigues)."""
    k = _hat(np.asarray(axis, dtype=float))
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


def thrust_and_attitude(
    u: ArrayLike, mass: float, g: float = 9.81, tilt_limit: float = DEFAULT_TILT_LIMIT
) -> tuple[float, NDArray[np.float64]]:
    """Thrust magnitude and zero-heading attitude command from the MPC output, (66)-(68).

    ``f = m (u + g e3)`` (66), ``F = |f|`` (67), tilt ``phi = acos(f_z / F)`` (2) and axis
    ``e = (e3 x f) / |e3 x f|`` (68): ``R_des`` rotates e3 about ``e`` by ``phi``, so its third
    column (the commanded body z axis) is ``f / F`` and it has no rotation about e3 (zero heading).

    Degenerate and infeasible requests, without NaN:
      * ``f_xy = 0``: ``R_des = I`` (upright), ``F = max(f_z, 0)``; so ``f = 0`` or a purely
        downward ``f`` gives F = 0 upright (rotors cannot push down).
      * ``phi > tilt_limit`` (including any ``f_z <= 0`` with ``f_xy != 0``): the tilt is clamped
        to ``tilt_limit`` about the same axis ``e`` and ``F`` is the part of ``f`` along the
        clamped body z axis, ``max(f . z_des, 0)``.

    Args:
        u: MPC input ``f/m - g e3`` in the world frame (m/s^2), shape (3,).
        mass: vehicle mass m (kg).
        g: gravity (m/s^2).
        tilt_limit: largest commanded tilt (rad), in (0, pi/2].

    Returns:
        ``(F, R_des)``: thrust (N) and body-to-world rotation matrix (3, 3).
    """
    f = mass * (np.asarray(u, dtype=float) + g * _E3)
    f_xy = math.hypot(f[0], f[1])
    if f_xy <= _TINY * max(1.0, abs(f[2])):
        return max(float(f[2]), 0.0), np.eye(3)
    axis = np.array([-f[1], f[0], 0.0]) / f_xy  # e3 x f, normalized
    phi = math.atan2(f_xy, f[2])
    if phi <= tilt_limit:
        return float(np.linalg.norm(f)), axis_angle_to_dcm(axis, phi)
    r_des = axis_angle_to_dcm(axis, tilt_limit)
    return max(float(f @ r_des[:, 2]), 0.0), r_des


def attitude_error(r: NDArray[np.float64], r_des: NDArray[np.float64]) -> NDArray[np.float64]:
    """Geometric attitude error ``e_R = 1/2 vee(R_des' R - R' R_des)`` (body frame, rad-like).

    For a rotation by angle theta about a body axis a from ``R_des`` to ``R``,
    ``e_R = sin(theta) a``. Shapes (..., 3, 3) -> (..., 3). ``R' R_des`` is the transpose of
    ``A = R_des' R`` (the matmul kernel gives it bit for bit), so one product serves both:
    ``vee(A - A')``.
    """
    a = np.swapaxes(r_des, -1, -2) @ r
    pick = a.reshape(*a.shape[:-2], 9)[..., _SKEW]
    return 0.5 * (pick[..., :3] - pick[..., 3:])


@dataclass(frozen=True)
class AttitudeController:
    """PD attitude law on SO(3) with gyroscopic compensation (desired body rate zero).

    ``torque = -Kr e_R - Kw omega + omega x (J omega)``, with ``e_R`` as
    :func:`attitude_error` defines it. Linearized about the target, each axis is
    ``J_a theta'' + Kw_a theta' + Kr_a theta = 0``; :meth:`from_inertia` places it at natural
    frequency omega_n and damping zeta via ``Kr = J omega_n^2`` and ``Kw = 2 zeta omega_n J``.

    Bandwidth: the default omega_n = 30 rad/s, zeta = 0.9 gives the attitude loop
    ``omega_n^2 / (s^2 + 2 zeta omega_n s + omega_n^2)`` a -3 dB bandwidth of 22 rad/s (3.6 Hz)
    and a 2 % settling time of ~0.15 s for small steps. The position loop (the unconstrained
    MPC, Ts = 20 ms, N = 70, M = 5, eta = 1, rho = 0.01, on the double integrator) has its
    dominant closed-loop pole at 3.2 rad/s and a -3 dB bandwidth of 3.2 rad/s: the attitude
    loop is about seven times faster. Large steps are limited by rotor saturation (about
    1 N m of roll/pitch torque at hover thrust without touching yaw).

    A fleet is one controller with leading vehicle dimensions: ``kr``, ``kw`` of shape (n, 3)
    and ``inertia`` (n, 3, 3) (one vehicle: (3,) and (3, 3)).

    Attributes:
        kr: attitude gain per body axis (N m / rad), shape (..., 3).
        kw: rate gain per body axis (N m s / rad), shape (..., 3).
        inertia: inertia tensor about the CoM in the body frame (kg m^2), shape (..., 3, 3).
        neg_kr: ``-kr`` (derived), the sign the torque law uses.
    """

    kr: NDArray[np.float64]
    kw: NDArray[np.float64]
    inertia: NDArray[np.float64]
    neg_kr: NDArray[np.float64] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        lead = np.shape(self.inertia)[:-2]
        for name, shape in (("kr", (*lead, 3)), ("kw", (*lead, 3)), ("inertia", (*lead, 3, 3))):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != shape or not np.all(np.isfinite(value)):
                raise ValueError(
                    f"AttitudeController.{name} must be finite of shape {shape} "
                    "(the inertia's leading dimensions, then the axes)"
                )
            object.__setattr__(self, name, value)
        if np.any(self.kr <= 0.0) or np.any(self.kw <= 0.0):
            raise ValueError("AttitudeController gains kr and kw must be positive on every axis")
        object.__setattr__(self, "neg_kr", -self.kr)

    @classmethod
    def from_inertia(
        cls,
        inertia: ArrayLike,
        natural_frequency: float = ATTITUDE_NATURAL_FREQUENCY,
        damping: float = ATTITUDE_DAMPING,
    ) -> AttitudeController:
        """Gains ``Kr = J_aa omega_n^2``, ``Kw = 2 zeta omega_n J_aa`` per body axis.

        Args:
            inertia: inertia tensor about the CoM, body frame (kg m^2), (..., 3, 3).
            natural_frequency: omega_n (rad/s) > 0.
            damping: zeta > 0.
        """
        if natural_frequency <= 0.0 or damping <= 0.0:
            raise ValueError(
                f"natural_frequency ({natural_frequency} rad/s) and damping ({damping}) must be > 0"
            )
        j = np.asarray(inertia, dtype=float)
        diag = np.diagonal(j, axis1=-2, axis2=-1).copy()
        return cls(
            kr=diag * natural_frequency**2, kw=2.0 * damping * natural_frequency * diag, inertia=j
        )

    def torque(self, r: ArrayLike, omega_body: ArrayLike, r_des: ArrayLike) -> NDArray[np.float64]:
        """Body torque (N m, body frame) driving attitude ``r`` to ``r_des``, shape (..., 3).

        Args:
            r: current body-to-world rotation matrices (..., 3, 3).
            omega_body: body angular velocities in the body frame (rad/s), (..., 3).
            r_des: desired body-to-world rotation matrices (..., 3, 3).
        """
        rot = np.asarray(r, dtype=float)
        omega = np.asarray(omega_body, dtype=float)
        desired = np.asarray(r_des, dtype=float)
        lead = np.broadcast_shapes(
            rot.shape[:-2], omega.shape[:-1], desired.shape[:-2], self.kr.shape[:-1]
        )
        # One compiled pass over the vehicles (mjformation.vehicle.kernels), flat (count, ...).
        out = np.empty((*lead, 3))
        kernels.torques(
            _flat(rot, lead, 9),
            _flat(omega, lead, 3),
            _flat(desired, lead, 9),
            _flat(self.neg_kr, lead, 3),
            _flat(self.kw, lead, 3),
            np.broadcast_to(self.inertia, (*lead, 3, 3)).reshape(-1, 3, 3).copy(),
            out.reshape(-1, 3),
        )
        return out


def _flat(x: NDArray[np.float64], lead: tuple[int, ...], width: int) -> NDArray[np.float64]:
    """``x`` (..., width) or (..., 3, 3) broadcast to ``lead``, as a new (count, width) array."""
    tail = x.shape[-2:] if width == 9 else x.shape[-1:]
    return np.broadcast_to(x, (*lead, *tail)).reshape(-1, width).copy()
