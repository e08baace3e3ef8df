"""Mixer: total thrust and body torques <-> the four rotor thrusts.

The allocation matrix ``A`` maps rotor thrusts ``T`` (N) to the body wrench
``w = (F, tau_x, tau_y, tau_z) = A T``: ``F`` the total thrust along body z (N) and ``tau`` the
torque about the CoM in the body frame (N m), including each rotor's reaction (yaw) moment.
It is read from the compiled model (rotor site positions, actuator gears), never copied.
A :class:`Mixer` holds n vehicles (stack them with :meth:`Mixer.stack`) and maps all their
wrenches in one call.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from mjformation.vehicle import kernels
from mjformation.world import World


@dataclass(frozen=True)
class Mixer:
    """Inverse of the allocation ``A`` with prioritized saturation, for n vehicles at once.

    Unsaturated, :meth:`thrusts` is the exact inverse ``T = A^-1 w``. When that violates the
    rotor limits, the priorities are, in order: (1) total thrust ``F`` (clamped only if it is
    outside what four rotors can give with zero torque), (2) roll/pitch torque, scaled by the
    largest factor in [0, 1] for which some yaw torque keeps every rotor within limits
    (direction kept), (3) yaw torque, the value nearest the request inside the remaining
    headroom.

    Roll/pitch first (``roll_pitch_first``, per vehicle): the roll/pitch torque before the
    total thrust, which moves to the value nearest the request at which that torque and some
    yaw torque fit (only a torque that no thrust allows is scaled, at the middle of what four
    rotors make without torque). It keeps a vehicle able to stop a rotation when little
    thrust leaves little differential thrust; the inner loop asks for it near the tilt limit
    (:class:`~mjformation.vehicle.inner_loop.InnerLoop`).

    Attributes:
        allocation: A per vehicle, shape (n, 4, 4), rows (F, tau_x, tau_y, tau_z), columns
            rotors 0..3.
        thrust_min: lowest rotor thrust per vehicle (N), shape (n,).
        thrust_max: highest rotor thrust per vehicle (N), shape (n,).
        inverse: ``A^-1`` per vehicle, shape (n, 4, 4) (derived).
    """

    allocation: NDArray[np.float64]
    thrust_min: NDArray[np.float64]
    thrust_max: NDArray[np.float64]
    inverse: NDArray[np.float64] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        a = np.asarray(self.allocation, dtype=float)
        if a.ndim != 3 or a.shape[1:] != (4, 4) or not np.all(np.isfinite(a)):
            raise ValueError(
                f"Mixer.allocation must be finite of shape (n, 4, 4), got {a.shape}; "
                "stack single vehicles with Mixer.stack"
            )
        low = np.broadcast_to(np.asarray(self.thrust_min, dtype=float), a.shape[:1]).copy()
        high = np.broadcast_to(np.asarray(self.thrust_max, dtype=float), a.shape[:1]).copy()
        if not np.all(high > low):
            raise ValueError(
                f"Mixer.thrust_max ({high} N) must exceed thrust_min ({low} N) on every vehicle"
            )
        inverse = np.linalg.inv(a)
        if np.any(inverse[:, :, 0] <= 0.0) or np.any(inverse[:, :, 3] == 0.0):
            raise ValueError(
                "Mixer.allocation: every rotor must take a positive share of F and a non-zero "
                "share of yaw torque (a standard quadrotor layout)"
            )
        object.__setattr__(self, "allocation", a)
        object.__setattr__(self, "thrust_min", low)
        object.__setattr__(self, "thrust_max", high)
        object.__setattr__(self, "inverse", inverse)

    @classmethod
    def from_world(cls, world: World, i: int) -> Mixer:
        """Allocation and rotor limits of vehicle i from the compiled model (n = 1).

        Rotor j's force is ``gear[:3]`` and its moment ``gear[3:]`` per newton in its site frame;
        in the body frame it contributes ``f_j`` to the force and ``p_j x f_j + m_j`` to the
        torque about the CoM, with ``p_j`` the site position relative to the CoM.

        Raises:
            ValueError: if a rotor's force is not along body z.
        """
        model = world.model
        handles = world.vehicles[i]
        com = model.body_ipos[handles.body_id]
        a = np.empty((4, 4))
        for j, (site, act) in enumerate(
            zip(handles.rotor_site_ids, handles.actuator_ids, strict=True)
        ):
            rot = np.empty(9)
            mujoco.mju_quat2Mat(rot, model.site_quat[site])
            r = rot.reshape(3, 3)
            gear = model.actuator_gear[act]
            force = r @ gear[:3]
            if np.any(np.abs(force[:2]) > 1e-12 * np.linalg.norm(force)):
                raise ValueError(
                    f"rotor site {model.site(site).name!r}: thrust must act along body z, "
                    f"got direction {force}"
                )
            a[0, j] = force[2]
            a[1:, j] = np.cross(model.site_pos[site] - com, force) + r @ gear[3:]
        low, high = world.rotor_limits(i)
        return cls(allocation=a[None], thrust_min=np.array([low]), thrust_max=np.array([high]))

    @classmethod
    def stack(cls, mixers: Sequence[Mixer]) -> Mixer:
        """One mixer for the vehicles of ``mixers``, in that order."""
        return cls(
            allocation=np.concatenate([m.allocation for m in mixers]),
            thrust_min=np.concatenate([m.thrust_min for m in mixers]),
            thrust_max=np.concatenate([m.thrust_max for m in mixers]),
        )

    def wrench(self, thrusts: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(F, tau)``: (n,) thrusts (N) and (n, 3) body torques (N m) of rotor ``thrusts``
        (N), shape (n, 4)."""
        w = (self.allocation @ np.asarray(thrusts, dtype=float)[:, :, None])[:, :, 0]
        return w[:, 0], w[:, 1:]

    def thrusts(
        self, thrust: ArrayLike, torque: ArrayLike, roll_pitch_first: ArrayLike = False
    ) -> NDArray[np.float64]:
        """Rotor thrusts (N), shape (n, 4), realizing ``(F, tau)`` within the rotor limits.

        Args:
            thrust: total thrust F along body z per vehicle (N), shape (n,).
            torque: body torques (tau_x, tau_y, tau_z) about the CoM (N m), shape (n, 3).
            roll_pitch_first: per vehicle (or for all), roll/pitch before thrust when
                saturated (see the class docstring).
        """
        n = self.allocation.shape[0]
        wrench = np.empty((n, 4))
        wrench[:, 0] = thrust
        wrench[:, 1:] = torque
        out, inside = np.empty((n, 4)), np.empty(n, dtype=bool)
        kernels.unsaturated(self.inverse, self.thrust_min, self.thrust_max, wrench, out, inside)
        return self.saturate(wrench, out, inside, roll_pitch_first)

    def saturate(
        self,
        wrench: NDArray[np.float64],
        out: NDArray[np.float64],
        inside: NDArray[np.bool_],
        roll_pitch_first: ArrayLike = False,
    ) -> NDArray[np.float64]:
        """``out`` (n, 4) with the rows of the vehicles not ``inside`` their rotor limits
        replaced by their prioritized thrusts for ``wrench`` (n, 4) (in place; returned;
        compiled: :func:`~mjformation.vehicle.kernels.saturate`), roll/pitch before thrust
        where ``roll_pitch_first`` (per vehicle, or one for all).

        Raises:
            ValueError: unless ``wrench`` and ``out`` are float (n, 4) and ``inside`` bool (n,).
        """
        n = self.allocation.shape[0]
        w = np.asarray(wrench, dtype=float)
        if (
            w.shape != (n, 4)
            or not isinstance(out, np.ndarray)
            or out.shape != (n, 4)
            or out.dtype != np.float64
            or np.asarray(inside).shape != (n,)
        ):
            raise ValueError(
                f"Mixer.saturate: wrench and out must be ({n}, 4) float arrays and inside ({n},), "
                f"got {w.shape}, {np.shape(out)} and {np.shape(inside)}"
            )
        kernels.saturate(
            self.inverse,
            self.thrust_min,
            self.thrust_max,
            w,
            out,
            np.asarray(inside, dtype=bool),
            np.broadcast_to(np.asarray(roll_pitch_first, dtype=bool), (n,)).copy(),
        )
        return out
