"""One control period's physics steps, read into preallocated rows, measured once per period.

At every physics step the closed loop copies what it measures into row ``s`` of a
:class:`StepBlock`: before ``mj_step`` the state the step starts from and the external force
it applies (:meth:`StepBlock.start`), after it the step's rotor forces and body axes
(:meth:`StepBlock.end`). The run's meters (CoM
rules, arena, extrema, log) then take all the period's rows in one vectorized pass: every step
is still measured, and the numbers are those of measuring step by step, bit for bit.

Frames and units: world frame, metres, seconds, newtons; quaternions (w, x, y, z).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from mjformation.world import World

Array = NDArray[np.float64]


class StepBlock:
    """Rows of the physics steps of one control period (leading dimension: the step).

    Args:
        world: the world whose ``data`` is read (its arrays are kept as views).
        steps: physics steps per control period.

    Attributes:
        started: steps of the period whose start state is read (``start`` sets it; the
            caller zeroes both counts at the period's start).
        ended: steps of the period that ended normally (``end`` sets it).
        rotor_idx: (n, 4) actuator ids of every vehicle's rotors.
        pose: (steps, n, 7) CoM position (m) and attitude quaternion at each step's start.
        velocity: (steps, n, 3) CoM velocity (m/s) at each step's start.
        push: (steps, n, 3) external force applied during each step (N).
        rotor_force: (steps, n, 4) rotor forces of each step (N, ``actuator_force``).
        body_frame: (steps, n, 9) body-to-world matrices ``xmat`` left by each step.
    """

    def __init__(self, world: World, steps: int) -> None:
        n, data = world.n_vehicles, world.data
        handles = world.vehicles
        self._qpos, self._qvel, self._xfrc = data.qpos, data.qvel, data.xfrc_applied
        self._force, self._xmat = data.actuator_force, data.xmat
        self._pose_idx = np.array([[h.qpos_adr + k for k in range(7)] for h in handles])
        self._vel_idx = np.array([[h.qvel_adr + k for k in range(3)] for h in handles])
        self.rotor_idx = np.array([list(h.actuator_ids) for h in handles])
        self._body_idx = np.array([h.body_id for h in handles])
        self._wrench = np.zeros((n, 6))  # external force (N) and torque (N m), world frame
        self.started = self.ended = 0
        self.pose = np.empty((steps, n, 7))
        self.velocity = np.empty((steps, n, 3))
        self.push = np.empty((steps, n, 3))
        self.rotor_force = np.empty((steps, n, 4))
        self.body_frame = np.empty((steps, n, 9))

    def start(self, s: int, push: Array) -> None:
        """Row ``s`` before ``mj_step``: apply the step's ``push`` (n, 3) (N, on each CoM,
        no torque) and read the current state."""
        self._wrench[:, :3] = push
        self._xfrc[self._body_idx] = self._wrench
        self.push[s] = push
        self.pose[s] = self._qpos[self._pose_idx]
        self.velocity[s] = self._qvel[self._vel_idx]
        self.started = s + 1

    def end(self, s: int) -> None:
        """Row ``s`` after ``mj_step``: the rotor forces and body axes the step left."""
        self.rotor_force[s] = self._force[self.rotor_idx]
        self.body_frame[s] = self._xmat[self._body_idx]
        self.ended = s + 1

    def thrust(self, k: int) -> tuple[Array, Array]:
        """Realized thrust of the first ``k`` steps: (k, n) total rotor thrust (N) and the
        (n, 3) sum over the steps of the thrust vectors along body z (N, world)."""
        total = self.rotor_force[:k].sum(axis=2)
        vectors = total[:, :, None] * self.body_frame[:k, :, 2::3]
        summed = np.zeros(vectors.shape[1:])
        for vector in vectors:  # in step order, as accumulated step by step
            summed += vector
        return total, summed
