"""What a script or the Gym env may override in one control period: one typed command.

An :class:`Overrides` holds at most one :data:`Command` (the control mode of the period: a
formation shift, position targets, attitude commands or rotor thrusts), so two modes cannot
be asked for at once, plus extra external forces that combine with any of them.
:func:`validated` checks and converts the arrays before anything is simulated.

Frames and units: world frame z-up, metres, newtons; rotations body to world.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import get_args

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mjformation.formation import StructureShift
from mjformation.scenario import limits
from mjformation.values import is_real

ROTATION_TOLERANCE = 1e-6
"""Largest entry of ``R'R - I`` an attitude command's ``R_des`` may have."""


class OverrideError(ValueError):
    """Bad :class:`Overrides`: wrong shape, non-finite values or not a :data:`Command`."""


@dataclass(frozen=True)
class FormationShift:
    """Rigid displacement of the virtual structure for this period (replaces the
    formation's shift): each MPC tracks ``r_d + rho_i + shift(t)`` and the logged targets
    move with it. An env accumulates its actions into one shift and passes it every period."""

    shift: StructureShift


@dataclass(frozen=True)
class PositionTargets:
    """(n, 3) world-frame CoM position targets (m); each MPC tracks its target held constant
    over the horizon, with the usual avoidance constraints."""

    targets: ArrayLike


@dataclass(frozen=True)
class AttitudeCommands:
    """n pairs ``(F, R_des)``: total thrust (N) and desired body-to-world rotation (3, 3),
    flown by the attitude loops. The MPCs do not run and send nothing this period. ``F`` lies
    in ``[0, World.total_thrust(i)]``, 0 to the sum of the vehicle's largest rotor thrusts
    (32 N for ``assets/quadrotor.xml``): the vehicle cannot make more."""

    commands: Sequence[tuple[float, ArrayLike]]


@dataclass(frozen=True)
class RotorThrusts:
    """(n, 4) rotor thrusts (N, rotor order 0..3), held for every physics step of the period
    (clamped by MuJoCo to the actuators' range). Neither the MPCs nor the attitude loops run."""

    thrusts: ArrayLike


Command = FormationShift | PositionTargets | AttitudeCommands | RotorThrusts
"""The control mode of one period; None (in :class:`Overrides`) = the scenario's loop."""


@dataclass(frozen=True)
class Overrides:
    """Commands that replace parts of the loop for one control period (the Gym env's hooks).

    Attributes:
        command: the period's control mode (see :data:`Command`); None keeps the scenario's
            formation, MPCs and attitude loops.
        forces: (n, 3) extra world-frame external force on each CoM (N) during this period,
            added to the scenario's disturbances (e.g. a scripted gust); combines with any
            command.
    """

    command: Command | None = None
    forces: ArrayLike | None = None


def validated(o: Overrides, n: int, max_thrust: Sequence[float]) -> Overrides:
    """``o`` for ``n`` vehicles with every array checked and converted to float arrays.

    Args:
        o: the overrides.
        n: number of vehicles.
        max_thrust: per vehicle, the largest total thrust ``F`` an attitude command may ask
            for (N): ``World.total_thrust(i)``.

    Raises:
        OverrideError: a command that is not a :data:`Command`, a wrong shape, a non-finite
            value or a thrust out of range (the message names the field).
    """
    if not isinstance(o, Overrides):
        raise OverrideError(f"overrides must be an Overrides or None, got {o!r}")
    command = _validated_command(o.command, n, max_thrust)
    forces = None if o.forces is None else _checked(o.forces, (n, 3), "forces")
    return Overrides(command, forces)


def _validated_command(
    command: Command | None, n: int, max_thrust: Sequence[float]
) -> Command | None:
    if command is None:
        return command
    if isinstance(command, FormationShift):
        if not isinstance(command.shift, StructureShift):
            raise OverrideError(
                f"formation_shift.shift must be a StructureShift, got {command.shift!r}"
            )
        return command
    if isinstance(command, PositionTargets):
        return PositionTargets(_checked(command.targets, (n, 3), "position_targets"))
    if isinstance(command, RotorThrusts):
        return RotorThrusts(_checked(command.thrusts, (n, 4), "rotor_thrusts"))
    if isinstance(command, AttitudeCommands):
        return AttitudeCommands(_attitude_commands(command.commands, n, max_thrust))
    names = ", ".join(c.__name__ for c in get_args(Command))
    raise OverrideError(f"command must be one of {names} or None, got {command!r}")


def _attitude_commands(
    commands: Sequence[tuple[float, ArrayLike]], n: int, max_thrust: Sequence[float]
) -> list[tuple[float, NDArray[np.float64]]]:
    if not isinstance(commands, Sequence) or isinstance(commands, str):
        raise OverrideError(
            f"attitude_commands must be a sequence of (F, R_des) pairs, got {commands!r}"
        )
    if len(commands) != n:
        raise OverrideError(
            f"attitude_commands needs one (F, R_des) per vehicle ({n}), got {len(commands)}"
        )
    out = []
    for i, pair in enumerate(commands):
        if not isinstance(pair, Sequence) or isinstance(pair, str) or len(pair) != 2:
            raise OverrideError(f"attitude_commands[{i}] must be a pair (F, R_des), got {pair!r}")
        force, r_des = pair
        rot = _checked(r_des, (3, 3), f"attitude_commands[{i}] R_des")
        if not np.allclose(rot.T @ rot, np.eye(3), atol=ROTATION_TOLERANCE) or not (
            np.linalg.det(rot) > 0.0
        ):
            raise OverrideError(
                f"attitude_commands[{i}] R_des must be a rotation matrix (R'R = I within "
                f"{ROTATION_TOLERANCE:g}, det R = +1), got {rot.tolist()}"
            )
        if not is_real(force) or not np.isfinite(force) or force < 0.0:
            raise OverrideError(
                f"attitude_commands[{i}] F must be a finite thrust >= 0 N, got {force!r}"
            )
        if force > max_thrust[i]:
            raise OverrideError(
                f"attitude_commands[{i}] F must be at most {max_thrust[i]:g} N "
                f"({limits.THRUST_COMMAND_REASON}), got {force!r}"
            )
        out.append((float(force), rot))
    return out


def _checked(value: ArrayLike, shape: tuple[int, ...], name: str) -> NDArray[np.float64]:
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise OverrideError(
            f"{name} must be finite numbers with shape {shape}, got {value!r} ({err})"
        ) from err
    if array.shape != shape or not np.all(np.isfinite(array)):
        raise OverrideError(f"{name} must be finite with shape {shape}, got shape {array.shape}")
    return array
