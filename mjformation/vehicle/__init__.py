"""The vehicle's inner loop: thrust/attitude command (66)-(68), PD attitude law, mixer.

from mjformation.vehicle import InnerLoop, thrust_and_attitude
loop = InnerLoop(world, i)
F, R_des = thrust_and_attitude(u, loop.mass, world.gravity)
loop.apply(F, R_des)        # once per physics step, before mujoco.mj_step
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
