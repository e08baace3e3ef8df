"""Scenario files: the typed scenario, loaded from TOML and checked before anything runs.

A scenario is a TOML file (schema: docs/scenarios.md); built-in ones live in
``mjformation/scenarios/*.toml`` and are loaded by name; a file may extend another
(``extends = "paper"``, :mod:`mjformation.scenario.source`). :func:`load_scenario` reads each
section into its domain type, which checks its own rules; :class:`Scenario` checks the rules
across fields (:mod:`mjformation.scenario.checks`). Every failure is a :class:`ScenarioError`
naming the file, the dotted TOML path and the allowed values. Units: m, s, N, deg where the key
says so.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mjformation.comms import MessageBus, all_to_all
from mjformation.disturbances import (
    ConstantForce,
    Disturbance,
    DisturbanceSchedule,
    Gusts,
    StepForce,
    build_schedule,
)
from mjformation.errors import FieldError, ScenarioError
from mjformation.formation import Formation, Reference
from mjformation.mpc import MPCConfig
from mjformation.obstacles import Box
from mjformation.scenario import checks, sections
from mjformation.scenario.settings import (
    CommsSettings,
    RotorFault,
    SensorSettings,
    VehicleSettings,
    VideoSettings,
)
from mjformation.scenario.source import SCENARIO_DIR, builtin_scenarios, locate, read_document
from mjformation.scenario.table import Table
from mjformation.values import is_whole
from mjformation.world import DEFAULT_PHYSICS_STEP, LANDING_HEIGHT

__all__ = [
    "SCENARIO_DIR",
    "CommsSettings",
    "ConstantForce",
    "Disturbance",
    "DisturbanceSchedule",
    "Gusts",
    "RotorFault",
    "Scenario",
    "ScenarioError",
    "SensorSettings",
    "StepForce",
    "VehicleSettings",
    "VideoSettings",
    "builtin_scenarios",
    "load_scenario",
]

_OVERRIDABLE = ("duration", "seed", "settle_s")
"""Scenario fields a command line may override (:meth:`Scenario.with_overrides`)."""


@dataclass(frozen=True, eq=False)
class Scenario:
    """A complete, validated scenario.

    Attributes:
        name: scenario name (file stem unless the file sets ``name``).
        description: one-paragraph description.
        source: the file it was loaded from (None if built in code).
        vehicles: vehicle settings.
        reference: the virtual structure's reference trajectory.
        obstacles: boxes in the world (static or moving).
        disturbances: external forces on the vehicles.
        comms: communication settings.
        mpc: every vehicle's MPC and branch-and-bound settings (TOML ``[mpc]``, ``[solver]``,
            ``vehicles.protection_radius``; ``Ts`` is ``control_period``, kept only here);
            ``mass`` is the default, the simulation passes the compiled model's to
            :meth:`mpc_config`; its sensor noise is always ``sensors``'.
        video: video settings.
        sensors: measurement noise fed to the MPC (TOML ``[sensors]``).
        rotor_faults: motors delivering part of their thrust (TOML ``[[rotor_faults]]``).
        duration: simulated time (s).
        physics_step: MuJoCo time step (s), divides ``control_period``.
        settle_s: time after which formation errors are scored (s); none are when it is
            >= ``duration``.
        seed: seed of every random draw (gusts, message loss).
        integrator: MuJoCo integrator; None = the world's default.
    """

    name: str
    description: str
    source: Path | None
    vehicles: VehicleSettings
    reference: Reference
    obstacles: tuple[Box, ...] = ()
    disturbances: tuple[Disturbance, ...] = ()
    comms: CommsSettings = dataclasses.field(default_factory=CommsSettings)
    mpc: MPCConfig = dataclasses.field(default_factory=MPCConfig)
    video: VideoSettings = dataclasses.field(default_factory=VideoSettings)
    sensors: SensorSettings = dataclasses.field(default_factory=SensorSettings)
    rotor_faults: tuple[RotorFault, ...] = ()
    duration: float = 30.0
    physics_step: float = DEFAULT_PHYSICS_STEP
    settle_s: float = 10.0
    seed: int = 0
    integrator: str | None = None

    def __post_init__(self) -> None:
        _check_types(self)
        noise = self.sensors.position_noise, self.sensors.velocity_noise
        if (self.mpc.position_noise, self.mpc.velocity_noise) != noise:
            # every vehicle's estimator assumes the sensors' noise (MPCConfig.position_noise)
            sensed = dataclasses.replace(self.mpc, position_noise=noise[0], velocity_noise=noise[1])
            object.__setattr__(self, "mpc", sensed)
        try:
            checks.check_scenario(self)
        except FieldError as exc:
            file = str(self.source) if self.source is not None else f"<scenario {self.name}>"
            raise ScenarioError(f"{file}: {exc.field}: {exc}; allowed: {exc.allowed}") from exc

    @property
    def control_period(self) -> float:
        """Ts (s): the MPC's period, ``mpc.Ts``."""
        return self.mpc.Ts

    @property
    def n_vehicles(self) -> int:
        """Number of vehicles n."""
        return self.vehicles.count

    @property
    def control_steps(self) -> int:
        """Control periods in ``duration``."""
        return round(self.duration / self.control_period)

    def replace(self, **changes: Any) -> Scenario:
        """A copy with ``changes`` (e.g. ``duration=5.0, seed=3``), validated again.

        ``control_period`` sets the MPC's ``Ts``, its only home (with ``mpc`` given too, on
        that ``mpc``).

        Raises:
            ScenarioError: a field the scenario does not have, or a value it does not accept.
        """
        allowed = [f.name for f in dataclasses.fields(self)] + ["control_period"]
        unknown = sorted(set(changes) - set(allowed))
        if unknown:
            raise ScenarioError(f"replace: fields {unknown}: unknown; allowed: {allowed}")
        if "control_period" in changes:
            mpc = changes.get("mpc", self.mpc)
            changes["mpc"] = dataclasses.replace(mpc, Ts=changes.pop("control_period"))
        return dataclasses.replace(self, **changes)

    def with_overrides(self, **values: Any) -> Scenario:
        """A copy with command-line overrides (``duration``, ``seed``, ``settle_s``; None =
        keep), checked exactly as the same values in the file would be.

        Raises:
            ScenarioError: an unknown key, or a value the file would not accept either.
        """
        unknown = sorted(set(values) - set(_OVERRIDABLE))
        if unknown:
            raise ScenarioError(f"overrides {unknown}: unknown; allowed: {list(_OVERRIDABLE)}")
        changes = {k: v for k, v in values.items() if v is not None}
        return self.replace(**changes) if changes else self

    def formation(self) -> Formation:
        """The virtual structure: reference, offsets and formation switches."""
        return Formation(self.reference, self.vehicles.offsets, self.vehicles.offset_switches)

    def initial_positions(self) -> NDArray[np.float64]:
        """Initial CoM positions in the world frame (n, 3), m (``z_datum`` resolved)."""
        positions = np.array(self.vehicles.initial_positions, dtype=float)
        if self.vehicles.z_datum == "landing":
            positions[:, 2] += LANDING_HEIGHT
        return positions

    def mpc_config(self, i: int, mass: float | None = None) -> MPCConfig:
        """The MPC configuration of vehicle ``i`` (the same settings for every vehicle).

        Args:
            i: vehicle index, checked against the vehicle count.
            mass: vehicle mass (kg), normally ``World.mass(i)`` read from the compiled model;
                None keeps ``MPCConfig``'s default.

        Raises:
            IndexError: ``i`` is not a vehicle of this scenario.
            MPCConfigError: the hover thrust ``mass g`` lies outside the thrust limits.
        """
        if not is_whole(i):
            raise IndexError(
                f"vehicle index must be an integer in 0..{self.n_vehicles - 1}, got {i!r}"
            )
        if not 0 <= i < self.n_vehicles:
            raise IndexError(f"vehicle index {i} outside 0..{self.n_vehicles - 1}")
        return self.mpc if mass is None else dataclasses.replace(self.mpc, mass=mass)

    def neighbours(self) -> tuple[tuple[int, ...], ...]:
        """The neighbour graph: ``neighbours()[i]`` = vehicles heard by vehicle i."""
        if self.comms.neighbours is None:
            return all_to_all(self.n_vehicles)
        return self.comms.neighbours

    def message_bus(self, seed: int | None = None) -> MessageBus:
        """A fresh message bus; loss draws seeded from ``[seed, 1]`` (seed None = scenario's)."""
        base = self.seed if seed is None else seed
        return MessageBus(
            self.n_vehicles,
            delay_periods=self.comms.delay_periods,
            loss_probability=self.comms.loss_probability,
            seed=int(np.random.SeedSequence([base, 1]).generate_state(1)[0]),
            neighbours=self.neighbours(),
            control_period=self.control_period,
            relay=self.comms.relay,
        )

    def disturbance_schedule(self, seed: int | None = None) -> DisturbanceSchedule:
        """Every disturbance as force pulses; gusts k drawn from ``[seed, 2, k]``."""
        base = self.seed if seed is None else seed
        return build_schedule(self.disturbances, self.n_vehicles, self.duration, base)


_FIELD_TYPES: dict[str, tuple[type, ...]] = {
    "name": (str,),
    "description": (str,),
    "source": (Path, type(None)),
    "vehicles": (VehicleSettings,),
    "reference": (Reference,),
    "comms": (CommsSettings,),
    "mpc": (MPCConfig,),
    "video": (VideoSettings,),
    "sensors": (SensorSettings,),
    "integrator": (str, type(None)),
}
"""The type each single-valued field of :class:`Scenario` must have."""

_ITEM_TYPES: dict[str, tuple[type, ...]] = {
    "obstacles": (Box,),
    "disturbances": (ConstantForce, StepForce, Gusts),
    "rotor_faults": (RotorFault,),
}
"""The type of every item of each tuple field of :class:`Scenario`."""


def _check_types(s: Scenario) -> None:
    """Every field of the type its rules read (a ``replace`` can pass anything), else a
    :class:`ScenarioError` naming the field and the type."""
    where = f"<scenario {s.name!r}>" if not isinstance(s.source, Path) else str(s.source)
    for key, types in _FIELD_TYPES.items():
        value = getattr(s, key)
        if not isinstance(value, types):
            names = " or ".join("None" if t is type(None) else t.__name__ for t in types)
            raise ScenarioError(f"{where}: {key}: got {value!r}; allowed: a {names}")
    for key, types in _ITEM_TYPES.items():
        value = getattr(s, key)
        names = " or ".join(t.__name__ for t in types)
        if not isinstance(value, tuple | list):
            raise ScenarioError(f"{where}: {key}: got {value!r}; allowed: a tuple of {names}")
        for k, item in enumerate(value):
            if not isinstance(item, types):
                raise ScenarioError(f"{where}: {key}[{k}]: got {item!r}; allowed: a {names}")


def _parse(data: dict[str, Any], file: str, stem: str) -> Scenario:
    top = Table(data, "", file)
    vehicles, protection_radius = sections.read_vehicles(top.table("vehicles"))
    n = vehicles.count
    control_period = top.number("control_period", 0.02)
    solver = top.table("solver")
    mpc = sections.read_mpc(top.table("mpc"), solver, protection_radius, control_period)
    fields = dict(
        name=top.string("name", stem),
        description=top.string("description", ""),
        source=Path(file),
        vehicles=vehicles,
        reference=sections.read_reference(top.table("reference")),
        obstacles=sections.read_obstacles(top.tables("obstacles")),
        disturbances=tuple(sections.read_disturbance(t, n) for t in top.tables("disturbances")),
        comms=sections.read_comms(top.table("comms")),
        mpc=mpc,
        video=sections.read_video(top.table("video")),
        sensors=sections.read_sensors(top.table("sensors")),
        rotor_faults=sections.read_rotor_faults(top.tables("rotor_faults")),
        duration=top.number("duration"),
        physics_step=top.number("physics_step", DEFAULT_PHYSICS_STEP),
        settle_s=top.number("settle_s", 10.0),
        seed=top.integer("seed", 0),
        integrator=top.string("integrator", None),
    )
    top.close()
    return Scenario(**fields)


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load and validate a scenario: a built-in name (see :func:`builtin_scenarios`) or a path.

    Raises:
        ScenarioError: ``name_or_path`` is no text or path; the file is missing, not UTF-8
            TOML, or breaks the schema, a bound or the geometry.
    """
    if not isinstance(name_or_path, str | os.PathLike):
        raise ScenarioError(
            f"load_scenario: name_or_path must be a built-in scenario name (str) or a path to a "
            f".toml file, got {name_or_path!r}; allowed names: {builtin_scenarios()}"
        )
    path = locate(name_or_path)
    return _parse(read_document(path), str(path), path.stem)
