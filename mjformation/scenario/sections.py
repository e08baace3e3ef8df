"""Readers of the scenario file's sections: TOML values into domain types.

Each reader takes values by TOML type (:class:`~mjformation.scenario.table.Table`) and leaves
their rules to the type it builds, whose :class:`~mjformation.errors.FieldError` it reports at
the TOML path.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Callable
from typing import Any

import numpy as np

from mjformation.disturbances import ConstantForce, Disturbance, Gusts, StepForce
from mjformation.formation import Hover, Line, OffsetSwitch, Reference, Spiral, Waypoints
from mjformation.mpc import MPCConfig, MPCConfigError
from mjformation.obstacles import Box
from mjformation.scenario.settings import (
    Z_DATUMS,
    CommsSettings,
    RotorFault,
    SensorSettings,
    VehicleSettings,
    VideoSettings,
)
from mjformation.scenario.table import Table, join, kind

REFERENCE_TYPES = ("spiral", "line", "waypoints", "hover")
DISTURBANCE_TYPES = ("constant", "step", "gusts")
MPC_DEFAULTS: dict[str, Any] = {f.name: f.default for f in dataclasses.fields(MPCConfig)}
_SOLVER_KEYS = ("node_limit", "gap_tol", "compute_budget", "deterministic", "node_solver")
_MPC_PATHS = {"Ts": "control_period", "protection_radius": "vehicles.protection_radius"} | {
    k: f"solver.{k}" for k in _SOLVER_KEYS
}
"""TOML path of the ``MPCConfig`` fields that do not live in ``[mpc]``."""
_NOT_IN_FILES = ("mass", "g", "position_noise", "velocity_noise")
"""``MPCConfig`` fields not read from ``[mpc]``: from the compiled model, or ``[sensors]``."""
_MPC_HINTS = typing.get_type_hints(MPCConfig)
_BY_TYPE: dict[Any, Callable[[Table, str, Any], Any]] = {
    float: Table.number,
    int: Table.integer,
    bool: Table.boolean,
    str: Table.string,
    tuple[float, float, float]: Table.vector,
    float | None: Table.number,
    int | None: Table.integer,
}
"""Getter of each annotated ``MPCConfig`` field type."""
_MPC_ALLOWED = "values MPCConfig accepts (docs/scenarios.md); " + ", ".join(
    f"its {k} is {v}" for k, v in _MPC_PATHS.items()
)


def read_reference(tab: Table) -> Reference:
    kind_ = tab.string("type", choices=REFERENCE_TYPES)
    ref: Reference
    with tab.domain():
        if kind_ == "spiral":
            ref = Spiral(
                center=tab.vector("center", (0.0, 0.0), size=2),
                radius=tab.number("radius", 2.0),
                angular_rate=tab.number("angular_rate", -0.2),
                phase=tab.number("phase", 0.0),
                z0=tab.number("z0", 1.0),
                climb_rate=tab.number("climb_rate", 0.3),
            )
        elif kind_ == "line":
            ref = Line(start=tab.vector("start"), velocity=tab.vector("velocity", (0.0, 0.0, 0.0)))
        elif kind_ == "hover":
            ref = Hover(point=tab.vector("point"))
        else:
            points = tab.vectors("points")
            ref = Waypoints(points=points, times=tab.vector("times", size=len(points)))
    tab.close()
    return ref


def read_vehicles(tab: Table) -> tuple[VehicleSettings, float]:
    """The vehicles and their protection radius (m)."""
    positions = tab.vectors("initial_positions")
    count = tab.integer("count", len(positions))
    if count != len(positions):
        raise tab.error(
            tab.key("count"),
            f"count = {count} but {len(positions)} initial_positions are given",
            "count equal to the number of initial_positions",
        )
    offsets = tab.vectors("offsets")
    switches = []
    for sw in tab.tables("offset_switch"):
        with sw.domain():
            switches.append(
                OffsetSwitch(sw.number("time"), sw.number("duration"), sw.vectors("offsets"))
            )
        sw.close()
    with tab.domain():
        vehicles = VehicleSettings(
            initial_positions=positions,
            offsets=offsets,
            offset_switches=tuple(switches),
            z_datum=tab.string("z_datum", "landing", Z_DATUMS),
        )
    radius = tab.number("protection_radius", MPC_DEFAULTS["protection_radius"])
    tab.close()
    return vehicles, radius


def read_obstacles(tabs: list[Table]) -> tuple[Box, ...]:
    boxes: list[Box] = []
    for k, tab in enumerate(tabs):
        name = tab.string("name", f"obstacle{k}")
        if name in {b.name for b in boxes}:
            raise tab.error(tab.key("name"), f"duplicate name {name!r}", "unique names")
        with tab.domain():
            box = Box(
                name,
                np.array(tab.vector("lower")),
                np.array(tab.vector("upper")),
                np.array(tab.vector("velocity", (0.0, 0.0, 0.0))),
            )
        tab.close()
        boxes.append(box)
    return tuple(boxes)


def read_disturbance(tab: Table, n: int) -> Disturbance:
    kind_ = tab.string("type", choices=DISTURBANCE_TYPES)
    vehicles = tab.integers("vehicles", tuple(range(n)))
    dist: Disturbance
    with tab.domain():
        if kind_ == "constant":
            dist = ConstantForce(vehicles, tab.vector("force"))
        elif kind_ == "step":
            dist = StepForce(
                vehicles, tab.vector("force"), tab.number("start"), tab.number("end", None)
            )
        else:
            dist = Gusts(
                vehicles,
                max_force=tab.number("max_force"),
                mean_interval=tab.number("mean_interval"),
                gust_duration=tab.number("gust_duration"),
                start=tab.number("start", 0.0),
                end=tab.number("end", None),
            )
    tab.close()
    return dist


def read_comms(tab: Table) -> CommsSettings:
    """``[comms]`` by TOML type; ``MessageBus`` checks the values (see ``Scenario``)."""
    raw = tab.lookup("neighbours", "all")[1]
    path = tab.key("neighbours")
    graph: tuple[tuple[int, ...], ...] | None = None
    if isinstance(raw, list) and all(isinstance(row, list) for row in raw):
        graph = tuple(
            tuple(tab.as_integer(v, join(join(path, i), k)) for k, v in enumerate(row))
            for i, row in enumerate(raw)
        )
    elif raw != "all":
        raise tab.error(
            path,
            f"got {kind(raw)}",
            '"all" or one array of neighbour indices per vehicle (neighbours[i] = the vehicles '
            "i hears)",
        )
    settings = CommsSettings(
        tab.integer("delay_periods", 0),
        tab.number("loss_probability", 0.0),
        graph,
        tab.boolean("relay", True),
        tab.integer("slot_margin", None),
    )
    tab.close()
    return settings


def _mpc_fields(tab: Table, solver: Table) -> dict[str, Any]:
    """Every ``MPCConfig`` field read from the file, by its annotated type: ``[solver]``'s
    from that table, the others from ``[mpc]``; a new ``MPCConfig`` field is read without a
    change here."""
    fields: dict[str, Any] = {}
    for f in dataclasses.fields(MPCConfig):
        if f.name in _NOT_IN_FILES or (f.name in _MPC_PATHS and f.name not in _SOLVER_KEYS):
            continue
        hint = _MPC_HINTS[f.name]
        if hint not in _BY_TYPE:
            raise TypeError(f"MPCConfig.{f.name}: no TOML reader for {hint} (add one here)")
        source = solver if f.name in _SOLVER_KEYS else tab
        fields[f.name] = _BY_TYPE[hint](source, f.name, f.default)
    return fields


def read_mpc(
    tab: Table, solver: Table, protection_radius: float, control_period: float
) -> MPCConfig:
    """``MPCConfig`` from ``[mpc]``, ``[solver]`` and the two top-level values."""
    fields: dict[str, Any] = _mpc_fields(tab, solver) | {
        "Ts": control_period,
        "protection_radius": protection_radius,
    }
    tab.close()
    solver.close()
    try:
        return MPCConfig(**fields)
    except MPCConfigError as exc:
        # Reported at the field's key; a rule on a field no file sets (mass), at the table.
        field = exc.field
        path = "mpc" if field in _NOT_IN_FILES else _MPC_PATHS.get(field, f"mpc.{field}")
        raise tab.error(path, str(exc), _MPC_ALLOWED) from exc


def read_video(tab: Table) -> VideoSettings:
    d = VideoSettings()
    with tab.domain():
        settings = VideoSettings(
            width=tab.integer("width", d.width),
            height=tab.integer("height", d.height),
            fps=tab.integer("fps", d.fps),
            camera=tab.string("camera", d.camera),
        )
    tab.close()
    return settings


def read_sensors(tab: Table) -> SensorSettings:
    with tab.domain():
        settings = SensorSettings(
            position_noise=tab.number("position_noise", 0.0),
            velocity_noise=tab.number("velocity_noise", 0.0),
        )
    tab.close()
    return settings


def read_rotor_faults(tabs: list[Table]) -> tuple[RotorFault, ...]:
    faults: list[RotorFault] = []
    for tab in tabs:
        with tab.domain():
            fault = RotorFault(
                tab.integer("vehicle"), tab.integer("rotor"), tab.number("thrust_scale")
            )
        if any((f.vehicle, f.rotor) == (fault.vehicle, fault.rotor) for f in faults):
            raise tab.error(
                tab.key("rotor"), "a second fault on the same rotor", "one entry per rotor"
            )
        tab.close()
        faults.append(fault)
    return tuple(faults)
