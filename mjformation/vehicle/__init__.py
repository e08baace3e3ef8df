"""The vehicles' inner loop: thrust/attitude command (66)-(68), PD attitude law, mixer.

from mjformation.vehicle import InnerLoop, thrust_and_attitude
loop = InnerLoop(world)                                  # every vehicle of the world
F, R_des = thrust_and_attitude(u, loop.mass[i], world.gravity)   # vehicle i, once per period
loop.apply(thrusts, r_des)  # (n,), (n, 3, 3); once per physics step, before mujoco.mj_step
"""

from mjformation.vehicle.attitude import (
    AttitudeController,
    attitude_error,
    axis_angle_to_dcm,
    thrust_and_attitude,
)
from mjformation.vehicle.inner_loop import InnerLoop
from mjformation.vehicle.mixer import Mixer

__all__ = [
    "AttitudeController",
    "InnerLoop",
    "Mixer",
    "attitude_error",
    "axis_angle_to_dcm",
    "thrust_and_attitude",
]
