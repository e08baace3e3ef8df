"""The fleet's inner loop: (F, R_des) per vehicle -> PD attitude torque -> mixer -> rotor thrusts.

One :meth:`InnerLoop.apply` serves every vehicle of the world: the attitude law and the mixer
are evaluated on stacked arrays, so a physics step costs a fixed handful of numpy calls
whatever the number of vehicles (plus one ``mju_quat2Mat`` per vehicle, MuJoCo's own
quaternion-to-matrix conversion, which numpy cannot reproduce to the last bit).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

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
    ) -> None:
        """Build the loops of every vehicle; ``natural_frequency`` (rad/s) and ``damping``
        place the linearized attitude dynamics (see :class:`AttitudeController`)."""
        n = world.n_vehicles
        self.world = world
        self.mass = np.array([world.mass(i) for i in range(n)])
        self.controller = AttitudeController.from_inertia(
            np.stack([world.inertia(i) for i in range(n)]), natural_frequency, damping
        )
        self.mixer = Mixer.stack([Mixer.from_world(world, i) for i in range(n)])
        handles = world.vehicles
        data = world.data
        self._qpos, self._qvel, self._ctrl = data.qpos, data.qvel, data.ctrl  # views, no copy
        self._quat_adr = [h.qpos_adr + 3 for h in handles]
        self._omega_idx = np.array([[h.qvel_adr + 3 + k for k in range(3)] for h in handles])
        self._ctrl_idx = np.array([list(h.actuator_ids) for h in handles])
        self._unit = np.empty((n, 4))
        self._rotation = np.empty((n, 9))
        self._rotation_3x3 = self._rotation.reshape(n, 3, 3)  # a view of _rotation
        self._rows = list(zip(self._rotation, self._unit, strict=True))

    @property
    def hover_thrust(self) -> NDArray[np.float64]:
        """(n,) total thrust balancing gravity, m g (N)."""
        return self.mass * self.world.gravity

    def _update_rotations(self) -> None:
        """Fill the (n, 3, 3) rotation buffer from the current attitudes.

        The same numbers as ``World.rotation(i)``: the quaternion divided by its 2-norm (the
        squares summed in order w, x, y, z), then ``mju_quat2Mat``.
        """
        q = self._qpos.tolist()
        unit = []
        for a in self._quat_adr:
            w, x, y, z = q[a : a + 4]
            norm = math.sqrt(w * w + x * x + y * y + z * z)
            unit.append([w / norm, x / norm, y / norm, z / norm])
        self._unit[:] = unit
        for rotation, quaternion in self._rows:
            mujoco.mju_quat2Mat(rotation, quaternion)

    def rotations(self) -> NDArray[np.float64]:
        """(n, 3, 3) body-to-world rotation matrices of the current attitudes (a copy)."""
        self._update_rotations()
        return self._rotation_3x3.copy()

    def apply(self, thrust: ArrayLike, r_des: ArrayLike) -> NDArray[np.float64]:
        """Compute every vehicle's rotor thrusts from the current state; write ``data.ctrl``.

        Args:
            thrust: (n,) total thrust F per vehicle (N) along its body z.
            r_des: (n, 3, 3) desired body-to-world rotation matrices.

        Returns:
            The commanded rotor thrusts (N), shape (n, 4), rotor order 0..3.

        Raises:
            ValueError: if a commanded thrust is not finite (e.g. a non-finite state).
        """
        self._update_rotations()
        omega = self._qvel[self._omega_idx]
        torque = self.controller.torque(self._rotation_3x3, omega, r_des)
        thrusts = self.mixer.thrusts(thrust, torque)
        # Mixed thrusts lie within the rotor limits or are nan (clamping keeps nan), so their
        # sum is finite exactly when all of them are (rotor limits are far from overflow).
        if not math.isfinite(np.add.reduce(thrusts, axis=None)):
            raise ValueError(
                f"InnerLoop.apply: rotor thrusts {thrusts} are not finite; check the thrust "
                "commands and the state (qpos, qvel) for nan or inf"
            )
        self._ctrl[self._ctrl_idx] = thrusts
        return thrusts
