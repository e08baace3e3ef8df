"""The fleet's inner loop: (F, R_des) per vehicle -> PD attitude torque -> mixer -> rotor thrusts.

One :meth:`InnerLoop.apply` serves every vehicle of the world: the attitudes, the attitude law
and the mixer of all vehicles are one compiled call (:mod:`mjformation.vehicle.kernels`), so a
physics step costs a few microseconds whatever the number of vehicles.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mjformation.vehicle import kernels
from mjformation.vehicle.attitude import (
    ATTITUDE_DAMPING,
    ATTITUDE_NATURAL_FREQUENCY,
    AttitudeController,
)
from mjformation.vehicle.mixer import Mixer
from mjformation.world import World


class InnerLoop:
    """Attitude loops and mixers of all n vehicles, parameters read from the compiled model.

    Call :meth:`apply` once per physics step, before ``mujoco.mj_step``.

    Attributes:
        world: the world the vehicles live in.
        mass: (n,) vehicle masses (kg).
        controller: the PD attitude law, gains from each vehicle's inertia (leading dim n).
        mixer: allocation and rotor limits of the n vehicles.
    """

    def __init__(
        self,
        world: World,
        natural_frequency: float = ATTITUDE_NATURAL_FREQUENCY,
        damping: float = ATTITUDE_DAMPING,
        roll_pitch_first_deg: ArrayLike | None = None,
    ) -> None:
        """Build the loops of every vehicle; ``natural_frequency`` (rad/s) and ``damping``
        place the linearized attitude dynamics (see :class:`AttitudeController`).

        ``roll_pitch_first_deg``: per vehicle (or for all), the tilt (deg) beyond which a
        saturated mixer puts roll/pitch torque before total thrust (:class:`Mixer`), so the
        attitude loop can stop a rotation towards a tilt limit however little thrust is left;
        None: never (total thrust first always)."""
        n = world.n_vehicles
        first = 180.0 if roll_pitch_first_deg is None else roll_pitch_first_deg
        self._first_cos = np.broadcast_to(np.cos(np.radians(np.asarray(first, float))), (n,))
        self._first_cos = np.where(self._first_cos <= -1.0, -2.0, self._first_cos)  # never
        self.world = world
        self.mass = np.array([world.mass(i) for i in range(n)])
        self.controller = AttitudeController.from_inertia(
            np.stack([world.inertia(i) for i in range(n)]), natural_frequency, damping
        )
        self.mixer = Mixer.stack([Mixer.from_world(world, i) for i in range(n)])
        handles = world.vehicles
        data = world.data
        self._qpos, self._qvel, self._ctrl = data.qpos, data.qvel, data.ctrl  # views, no copy
        self._quat_adr = np.array([h.qpos_adr + 3 for h in handles], dtype=np.int64)
        omega = [[h.qvel_adr + 3 + k for k in range(3)] for h in handles]
        self._omega_idx = np.array(omega, dtype=np.int64).reshape(-1, 3)
        rotors = [list(h.actuator_ids) for h in handles]
        self._ctrl_idx = np.array(rotors, dtype=np.int64).reshape(-1, 4)
        self._unit = np.empty((n, 4))
        self._rotation = np.empty((n, 9))
        self._wrench = np.empty((n, 4))
        self._thrusts = np.empty((n, 4))
        self._inside = np.empty(n, dtype=bool)

    @property
    def hover_thrust(self) -> NDArray[np.float64]:
        """(n,) total thrust balancing gravity, m g (N)."""
        return self.mass * self.world.gravity

    def rotations(self) -> NDArray[np.float64]:
        """(n, 3, 3) body-to-world rotation matrices of the current attitudes (a copy).

        The same numbers as ``World.rotation(i)``: the quaternion divided by its 2-norm (the
        squares summed in order w, x, y, z), then ``mju_quat2Mat``.
        """
        kernels.rotations(self._qpos, self._quat_adr, self._unit, self._rotation)
        return self._rotation.reshape(-1, 3, 3).copy()

    def apply(self, thrust: ArrayLike, r_des: ArrayLike) -> NDArray[np.float64]:
        """Compute every vehicle's rotor thrusts from the current state; write ``data.ctrl``.

        One compiled pass (:func:`~mjformation.vehicle.kernels.fleet_thrusts`) computes the
        attitudes, :meth:`AttitudeController.torque` and :meth:`Mixer.thrusts` (with the
        prioritized saturation of a vehicle beyond its rotor limits) for all vehicles, the
        same numbers as those methods.

        Args:
            thrust: (n,) total thrust F per vehicle (N) along its body z.
            r_des: (n, 3, 3) desired body-to-world rotation matrices.

        Returns:
            The commanded rotor thrusts (N), shape (n, 4), rotor order 0..3.

        Raises:
            ValueError: if a commanded thrust is not finite (e.g. a non-finite state), or
                the commands are not of shapes (n,) and (n, 3, 3).
        """
        if not kernels.fleet_thrusts(*self.arguments(thrust, r_des)):
            raise self.not_finite()
        return self._thrusts.copy()

    def arguments(self, thrust: ArrayLike, r_des: ArrayLike) -> tuple[NDArray[Any], ...]:
        """:func:`~mjformation.vehicle.kernels.fleet_thrusts`'s arguments for the commands
        ``thrust`` (n,) (N) and ``r_des`` (n, 3, 3) (checked as :meth:`apply` says): views of
        ``data`` and this loop's arrays, valid while both live, so one tuple serves every
        physics step of a period."""
        n = self.mass.size
        thrust = np.asarray(thrust, dtype=float)
        r_des = np.asarray(r_des, dtype=float)
        if thrust.shape != (n,) or r_des.shape != (n, 3, 3):
            raise ValueError(
                f"InnerLoop.apply: thrust must be of shape ({n},) and r_des ({n}, 3, 3), got "
                f"{thrust.shape} and {r_des.shape}"
            )
        c, m = self.controller, self.mixer
        return (
            self._qpos,
            self._qvel,
            self._quat_adr,
            self._omega_idx,
            thrust,
            r_des.reshape(n, 9),
            c.neg_kr,
            c.kw,
            c.inertia,
            m.inverse,
            m.thrust_min,
            m.thrust_max,
            self._first_cos,
            self._unit,
            self._rotation,
            self._wrench,
            self._thrusts,
            self._inside,
            self._ctrl,
            self._ctrl_idx,
        )

    def not_finite(self) -> ValueError:
        """The error of a step whose rotor thrusts are not finite (nothing was written)."""
        return ValueError(
            f"InnerLoop.apply: rotor thrusts {self._thrusts} are not finite; check the thrust "
            "commands and the state (qpos, qvel) for nan or inf"
        )
