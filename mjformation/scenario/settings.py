"""Settings of a scenario that have no home in another domain type; each checks its fields.

Units: m, s, pixels. Errors are :class:`~mjformation.errors.FieldError` naming the field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from mjformation.errors import FieldError
from mjformation.formation import OffsetSwitch, Vec3
from mjformation.scenario import limits

Z_DATUMS = ("landing", "world")


@dataclass(frozen=True)
class VehicleSettings:
    """Vehicles of the formation.

    Attributes:
        initial_positions: (n, 3) initial CoM positions (m); z per ``z_datum``.
        offsets: (n, 3) formation offsets ``rho_i`` from t = 0 (m).
        offset_switches: scheduled formation changes (time order, non-overlapping; checked by
            :class:`~mjformation.formation.Formation`).
        z_datum: ``"landing"``: initial z is the height above the resting CoM height
            (``mjformation.world.LANDING_HEIGHT``), so z = 0 means resting on the floor, as in
            the paper; ``"world"``: initial z is the absolute CoM height.

    The protection radius (TOML ``vehicles.protection_radius``) is kept in
    ``Scenario.mpc.protection_radius``.
    """

    initial_positions: tuple[Vec3, ...]
    offsets: tuple[Vec3, ...]
    offset_switches: tuple[OffsetSwitch, ...] = ()
    z_datum: Literal["landing", "world"] = "landing"

    def __post_init__(self) -> None:
        n = len(self.initial_positions)
        if n < 1:
            raise FieldError("initial_positions", "no vehicle", "one [x, y, z] per vehicle")
        for key in ("initial_positions", "offsets"):
            for i, p in enumerate(getattr(self, key)):
                _check_vec3(f"{key}[{i}]", p)
        if len(self.offsets) != n:
            raise FieldError("offsets", f"got {len(self.offsets)} offsets", f"{n} offsets")
        for k, switch in enumerate(self.offset_switches):
            if not isinstance(switch, OffsetSwitch):
                raise FieldError(f"offset_switch[{k}]", f"got {switch!r}", "an OffsetSwitch")
            if len(switch.offsets) != n:
                raise FieldError(
                    f"offset_switch[{k}].offsets", f"got {len(switch.offsets)}", f"{n} offsets"
                )
        if self.z_datum not in Z_DATUMS:
            raise FieldError("z_datum", f"got {self.z_datum!r}", f"one of {list(Z_DATUMS)}")
        floor = 0.0 if self.z_datum == "landing" else limits.landing_height()
        for i, p in enumerate(self.initial_positions):
            if not p[2] >= floor - 1e-9:
                raise FieldError(
                    f"initial_positions[{i}]",
                    f"z = {p[2]} m puts the vehicle under the floor (z_datum = "
                    f"{self.z_datum!r}; resting CoM height {limits.landing_height():.4f} m)",
                    f"z >= {floor:.6g} m",
                )

    @property
    def count(self) -> int:
        """Number of vehicles n."""
        return len(self.initial_positions)


def _check_vec3(field: str, value: object) -> None:
    """``value`` as a position in metres: three finite real numbers."""
    if (
        not isinstance(value, tuple | list | np.ndarray)
        or len(value) != 3
        or not all(
            isinstance(x, int | float | np.integer | np.floating)
            and not isinstance(x, bool)
            and math.isfinite(x)
            for x in value
        )
    ):
        raise FieldError(field, f"got {value!r}", "[x, y, z]: three finite numbers (m)")


def _is_int(value: object) -> bool:
    """An integer, not a bool (``True`` is no vehicle or rotor index)."""
    return isinstance(value, int) and not isinstance(value, bool)


@dataclass(frozen=True)
class CommsSettings:
    """Communication between vehicles (checked by :class:`~mjformation.comms.MessageBus`).

    Attributes:
        delay_periods: delivery delay in control periods.
        loss_probability: chance that one receiver misses one message, in [0, 1).
        neighbours: ``neighbours[i]`` = vehicles whose plans vehicle i receives; None =
            all-to-all.
        relay: every broadcast also carries the newest plans its sender holds from the
            others (see :mod:`mjformation.comms`).
        slot_margin: periods between commit slots beyond the bus latency (>= 0); None: 1
            when messages can be lost, else 0 (see
            :meth:`~mjformation.mpc.CommitSchedule.for_bus`).
    """

    delay_periods: int = 0
    loss_probability: float = 0.0
    neighbours: tuple[tuple[int, ...], ...] | None = None
    relay: bool = True
    slot_margin: int | None = None


@dataclass(frozen=True)
class VideoSettings:
    """Rendering of MP4 videos.

    Attributes:
        width: frame width (pixels, even).
        height: frame height (pixels, even).
        fps: frames per simulated second, 1..240.
        camera: a camera of the scene (``"wide"``, ``"follow"``; see
            :func:`~mjformation.scenario.limits.scene_cameras`).
    """

    width: int = 640
    height: int = 480
    fps: int = 30
    camera: str = "wide"

    def __post_init__(self) -> None:
        for key in ("width", "height"):
            value = getattr(self, key)
            if (
                not _is_int(value)
                or not limits.MIN_IMAGE_SIDE <= value <= limits.MAX_IMAGE_SIDE
                or value % 2
            ):
                raise FieldError(
                    key,
                    f"got {value}",
                    f"an even number in {limits.MIN_IMAGE_SIDE}..{limits.MAX_IMAGE_SIDE} "
                    f"(H.264 yuv420p; {limits.IMAGE_SIDE_REASON})",
                )
        if self.width * self.height > limits.MAX_IMAGE_PIXELS:
            raise FieldError(
                "width",
                f"{self.width} x {self.height} = {self.width * self.height} pixels",
                f"at most {limits.MAX_IMAGE_PIXELS} pixels ({limits.IMAGE_PIXELS_REASON})",
            )
        if not _is_int(self.fps) or not limits.MIN_FPS <= self.fps <= limits.MAX_FPS:
            raise FieldError(
                "fps",
                f"got {self.fps}",
                f"{limits.MIN_FPS}..{limits.MAX_FPS} ({limits.FPS_REASON})",
            )
        cameras = limits.scene_cameras()
        if not isinstance(self.camera, str) or self.camera not in cameras:
            raise FieldError(
                "camera", f"no camera {self.camera!r} in the scene", str(list(cameras))
            )


@dataclass(frozen=True)
class SensorSettings:
    """Measurement noise on what each vehicle's MPC is fed (white, Gaussian, per axis).

    Attributes:
        position_noise: standard deviation of the measured CoM position (m).
        velocity_noise: standard deviation of the measured CoM velocity (m/s).
    """

    position_noise: float = 0.0
    velocity_noise: float = 0.0

    def __post_init__(self) -> None:
        for key, most, reason in (
            ("position_noise", limits.MAX_POSITION_NOISE, limits.POSITION_NOISE_REASON),
            ("velocity_noise", limits.MAX_VELOCITY_NOISE, limits.VELOCITY_NOISE_REASON),
        ):
            value = getattr(self, key)
            real = isinstance(value, int | float) and not isinstance(value, bool)
            if not (real and math.isfinite(value) and 0.0 <= value <= most):
                raise FieldError(key, f"got {value}", f"a number in [0, {most}] ({reason})")

    def measure(
        self, rng: np.random.Generator, position: NDArray[np.float64], velocity: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """A CoM ``position`` (3,) (m) and ``velocity`` (3,) (m/s) as the sensors report them:
        plus white Gaussian noise drawn from ``rng`` (position first; drawn only when set)."""
        if self.position_noise > 0.0:
            position = position + rng.normal(0.0, self.position_noise, 3)
        if self.velocity_noise > 0.0:
            velocity = velocity + rng.normal(0.0, self.velocity_noise, 3)
        return position, velocity


@dataclass(frozen=True)
class RotorFault:
    """A motor that delivers only part of its commanded thrust; the attitude loop does not know.

    Attributes:
        vehicle: index of the vehicle (checked against the vehicle count by the scenario).
        rotor: rotor index, 0..3 (the quadrotor's ``thrust0`` .. ``thrust3`` actuators).
        thrust_scale: delivered / commanded thrust of that rotor, in [0.5, 1].
    """

    vehicle: int
    rotor: int
    thrust_scale: float

    def __post_init__(self) -> None:
        if not _is_int(self.vehicle) or self.vehicle < 0:
            raise FieldError("vehicle", f"got {self.vehicle!r}", "a vehicle index >= 0")
        rotors = limits.rotor_count()
        if not _is_int(self.rotor) or not 0 <= self.rotor < rotors:
            raise FieldError("rotor", f"got {self.rotor}", f"0..{rotors - 1}")
        low = limits.MIN_THRUST_SCALE
        scale = self.thrust_scale
        real = isinstance(scale, int | float) and not isinstance(scale, bool)
        if not (real and math.isfinite(scale) and low <= scale <= 1.0):
            raise FieldError(
                "thrust_scale",
                f"got {self.thrust_scale}",
                f"a number in [{low}, 1] ({limits.THRUST_SCALE_REASON})",
            )
