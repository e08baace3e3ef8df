"""Normalized Gym actions in [-1, 1] to the simulation's per-period overrides.

:class:`ActionMap` holds the affine maps of :class:`~mjformation.env.FormationEnv`'s four
control modes (documented there) and checks each action first: real numbers only (complex,
boolean or text arrays are refused, not cast with a loss), the mode's shape, finite values;
components outside [-1, 1] are clipped. Units: metres, newtons, radians; world frame z-up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mjformation.config import Scenario
from mjformation.formation import StructureShift
from mjformation.overrides import (
    AttitudeCommands,
    FormationShift,
    Overrides,
    PositionTargets,
    RotorThrusts,
)
from mjformation.world import World

ControlMode = Literal["formation", "position", "thrust_attitude", "rotor"]
CONTROL_MODES: tuple[ControlMode, ...] = ("formation", "position", "thrust_attitude", "rotor")


@dataclass(frozen=True, eq=False)
class ActionMap:
    """The maps of one control mode, with the limits read from the scenario and the world.

    Attributes:
        mode: the control mode.
        shape: the action's shape: (3,) in ``formation``, (n, 3) in ``position``, (n, 4)
            otherwise.
        max_shift: largest formation shift per axis (m).
        arena_low, arena_high: arena corners (3,) (m).
        thrust_range: (min, max) total thrust of the ``thrust_attitude`` mode (N).
        tilt_max: largest roll and pitch of the ``thrust_attitude`` mode (rad).
        rotor_low, rotor_high: (n,) each vehicle's rotor thrust range (N).
    """

    mode: ControlMode
    shape: tuple[int, ...]
    max_shift: float
    arena_low: NDArray[np.float64]
    arena_high: NDArray[np.float64]
    thrust_range: tuple[float, float]
    tilt_max: float
    rotor_low: NDArray[np.float64]
    rotor_high: NDArray[np.float64]

    @classmethod
    def build(
        cls, mode: ControlMode, scenario: Scenario, world: World, max_shift: float
    ) -> ActionMap:
        """The maps of ``mode`` for ``scenario`` flown in ``world``."""
        n = world.n_vehicles
        mpc = scenario.mpc
        shape = {"formation": (3,), "position": (n, 3)}.get(mode, (n, 4))
        limits = np.array([world.rotor_limits(i) for i in range(n)])
        return cls(
            mode=mode,
            shape=shape,
            max_shift=max_shift,
            arena_low=np.asarray(mpc.r_min, dtype=float),
            arena_high=np.asarray(mpc.r_max, dtype=float),
            thrust_range=(mpc.thrust_min, mpc.thrust_max),
            tilt_max=math.radians(mpc.tilt_max_deg),
            rotor_low=limits[:, 0],
            rotor_high=limits[:, 1],
        )

    def overrides(self, action: ArrayLike, forces: NDArray[np.float64] | None) -> Overrides:
        """The period's overrides for ``action``, with the extra ``forces`` (n, 3) (N).

        Raises:
            ValueError: not real numbers, wrong shape, or not finite.
        """
        a = np.clip(self._checked(action), -1.0, 1.0)
        if self.mode == "formation":
            shift = StructureShift(offset=tuple(a * self.max_shift))
            return Overrides(FormationShift(shift), forces)
        if self.mode == "position":
            centre = 0.5 * (self.arena_low + self.arena_high)
            half = 0.5 * (self.arena_high - self.arena_low)
            return Overrides(PositionTargets(centre + a * half), forces)
        fraction = 0.5 * (a + 1.0)
        if self.mode == "rotor":
            span = (self.rotor_high - self.rotor_low)[:, None]
            return Overrides(RotorThrusts(self.rotor_low[:, None] + fraction * span), forces)
        low, high = self.thrust_range
        commands = [
            (
                low + f[0] * (high - low),
                rotation_zyx(ai[1] * self.tilt_max, ai[2] * self.tilt_max, ai[3] * np.pi),
            )
            for f, ai in zip(fraction, a, strict=True)
        ]
        return Overrides(AttitudeCommands(commands), forces)

    def _checked(self, action: ArrayLike) -> NDArray[np.float64]:
        try:
            array = np.asarray(action)
        except ValueError as err:  # ragged nested sequences
            raise ValueError(
                f"action must be an array of shape {self.shape} (float32 in [-1, 1]), got "
                f"rows of different lengths: {action!r}"
            ) from err
        if array.dtype.kind not in "fiu":
            raise ValueError(
                f"action must be real numbers (float32 in [-1, 1], shape {self.shape}), got "
                f"dtype {array.dtype}"
            )
        if array.shape != self.shape or not np.all(np.isfinite(array)):
            raise ValueError(
                f"action must be finite with shape {self.shape}, got shape {array.shape}"
            )
        return array.astype(float)


def rotation_zyx(roll: float, pitch: float, yaw: float) -> NDArray[np.float64]:
    """Body-to-world rotation ``Rz(yaw) Ry(pitch) Rx(roll)`` (3, 3) from angles in radians."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )
