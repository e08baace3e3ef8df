"""One vehicle's inner loop: (F, R_des) -> PD attitude torque -> mixer -> rotor thrusts."""

from __future__ import annotations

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
    """Attitude loop and mixer of vehicle i, with its parameters read from the compiled model.

    Call :meth:`apply` once per physics step, before ``mujoco.mj_step``.

    Attributes:
        world: the world the vehicle lives in.
        index: vehicle index i.
        mass: vehicle mass (kg).
        controller: the PD attitude law (gains from the vehicle's inertia).
        mixer: allocation and rotor limits of the vehicle.
    """

    def __init__(
        self,
        world: World,
        index: int,
        natural_frequency: float = ATTITUDE_NATURAL_FREQUENCY,
        damping: float = ATTITUDE_DAMPING,
    ) -> None:
        """Build the loop of vehicle ``index``; ``natural_frequency`` (rad/s) and ``damping``
        place the linearized attitude dynamics (see :class:`AttitudeController`)."""
        self.world = world
        self.index = index
        self.mass = world.mass(index)
        self.controller = AttitudeController.from_inertia(
            world.inertia(index), natural_frequency, damping
        )
        self.mixer = Mixer.from_world(world, index)

    @property
    def hover_thrust(self) -> float:
        """Total thrust balancing gravity, m g (N)."""
        return self.mass * self.world.gravity

    def apply(self, thrust: float, r_des: ArrayLike) -> NDArray[np.float64]:
        """Compute rotor thrusts from the current state and write them to ``data.ctrl``.

        Args:
            thrust: total thrust F (N) along body z.
            r_des: desired body-to-world rotation matrix (3, 3).

        Returns:
            The commanded rotor thrusts (N), shape (4,).
        """
        i = self.index
        torque = self.controller.torque(
            self.world.rotation(i), self.world.angular_velocity(i), r_des
        )
        thrusts = self.mixer.thrusts(thrust, torque)
        self.world.set_rotor_thrusts(i, thrusts)
        return thrusts
