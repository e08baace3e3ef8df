"""Scenario files: the typed schema, TOML loading and validation before anything runs.

A scenario is a TOML file (schema: docs/scenarios.md); built-in ones live in
``mjformation/scenarios/*.toml`` and are loaded by name. :func:`load_scenario` checks every key,
type, range and the geometry (vehicles inside obstacles or each other, offsets closer than the
safety distance, targets leaving the arena) and raises :class:`ScenarioError` naming the file,
the dotted field path and the allowed values. Units: m, s, N, deg where the key says so.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from mjformation.comms import MessageBus, all_to_all
from mjformation.formation import (
    Formation,
    Hover,
    Line,
    OffsetSwitch,
    Reference,
    Spiral,
    Vec3,
    Waypoints,
)
from mjformation.mpc import MPCConfig, MPCConfigError
from mjformation.obstacles import Box
from mjformation.world import DEFAULT_PHYSICS_STEP, LANDING_HEIGHT

SCENARIO_DIR = Path(__file__).with_name("scenarios")
Z_DATUMS = ("landing", "world")
INTEGRATORS = ("Euler", "implicit", "implicitfast", "RK4")
REFERENCE_TYPES = ("spiral", "line", "waypoints", "hover")
DISTURBANCE_TYPES = ("constant", "step", "gusts")


class ScenarioError(ValueError):
    """A scenario file that cannot run; the message names the file, the field and the fix."""


def builtin_scenarios() -> list[str]:
    """Names of the scenarios shipped in ``mjformation/scenarios``."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


# --------------------------------------------------------------------------- schema


@dataclass(frozen=True)
class VehicleSettings:
    """Vehicles of the formation.

    Attributes:
        initial_positions: (n, 3) initial CoM positions (m); z per ``z_datum``.
        offsets: (n, 3) formation offsets ``rho_i`` from t = 0 (m).
        offset_switches: scheduled formation changes (time order, non-overlapping).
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

    @property
    def count(self) -> int:
        """Number of vehicles n."""
        return len(self.initial_positions)


@dataclass(frozen=True)
class ConstantForce:
    """A force applied during the whole run.

    Attributes:
        vehicles: indices of the vehicles it acts on.
        force: world-frame force on each (N).
    """

    vehicles: tuple[int, ...]
    force: Vec3


@dataclass(frozen=True)
class StepForce:
    """A force switched on at ``start`` and off at ``end``.

    Attributes:
        vehicles: indices of the vehicles it acts on.
        force: world-frame force on each (N).
        start: switch-on time (s).
        end: switch-off time (s); None keeps it on to the end of the run.
    """

    vehicles: tuple[int, ...]
    force: Vec3
    start: float
    end: float | None = None


@dataclass(frozen=True)
class Gusts:
    """Random horizontal gusts, seeded from the scenario seed.

    Gust onsets form a Poisson process of mean spacing ``mean_interval`` within
    ``[start, end)``, drawn per vehicle; each gust has a uniform random horizontal direction, a
    peak uniform in ``[0, max_force]`` and a ``1 - cos`` profile lasting ``gust_duration``.

    Attributes:
        vehicles: indices of the vehicles it acts on.
        max_force: largest peak force (N).
        mean_interval: mean time between gust onsets (s).
        gust_duration: length of one gust (s).
        start: first possible onset (s).
        end: last possible onset (s); None = end of the run.
    """

    vehicles: tuple[int, ...]
    max_force: float
    mean_interval: float
    gust_duration: float
    start: float = 0.0
    end: float | None = None


Disturbance = ConstantForce | StepForce | Gusts


@dataclass(frozen=True, eq=False)
class DisturbanceSchedule:
    """Every disturbance of a run as force pulses, evaluated by :meth:`force`.

    Attributes:
        n: number of vehicles.
        vehicle: (P,) vehicle of each pulse.
        start: (P,) onset (s).
        end: (P,) end (s), may be inf.
        force: (P, 3) world-frame force (N), the peak for a shaped pulse.
        shaped: (P,) True for a ``1 - cos`` gust profile, False for a constant pulse.
    """

    n: int
    vehicle: NDArray[np.int64]
    start: NDArray[np.float64]
    end: NDArray[np.float64]
    force: NDArray[np.float64]
    shaped: NDArray[np.bool_]

    def forces(self, t: float) -> NDArray[np.float64]:
        """External world-frame force on every vehicle at time ``t`` (s), shape (n, 3) in N."""
        out = np.zeros((self.n, 3))
        active = (self.start <= t) & (t < self.end)
        if not np.any(active):
            return out
        weight = np.ones(self.start.shape)
        shaped = active & self.shaped
        span = self.end[shaped] - self.start[shaped]
        weight[shaped] = 0.5 * (1.0 - np.cos(2.0 * np.pi * (t - self.start[shaped]) / span))
        np.add.at(out, self.vehicle[active], self.force[active] * weight[active, None])
        return out


@dataclass(frozen=True)
class CommsSettings:
    """Communication between vehicles.

    Attributes:
        delay_periods: delivery delay in control periods.
        loss_probability: chance that one receiver misses one message, in [0, 1).
        neighbours: ``neighbours[i]`` = vehicles whose plans vehicle i receives; None =
            all-to-all.
    """

    delay_periods: int = 0
    loss_probability: float = 0.0
    neighbours: tuple[tuple[int, ...], ...] | None = None


@dataclass(frozen=True)
class VideoSettings:
    """Rendering of MP4 videos.

    Attributes:
        width: frame width (pixels, even).
        height: frame height (pixels, even).
        fps: frames per second.
        camera: camera name: ``"wide"``, ``"follow"`` or a camera of the scene.
    """

    width: int = 640
    height: int = 480
    fps: int = 30
    camera: str = "wide"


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
            ``vehicles.protection_radius``; ``Ts`` = ``control_period``); ``mass`` is the
            default, the simulation passes the compiled model's to :meth:`mpc_config`.
        video: video settings.
        duration: simulated time (s).
        physics_step: MuJoCo time step (s), divides ``control_period``.
        control_period: Ts (s).
        settle_s: time after which formation errors are scored (s).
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
    duration: float = 30.0
    physics_step: float = DEFAULT_PHYSICS_STEP
    control_period: float = 0.02
    settle_s: float = 10.0
    seed: int = 0
    integrator: str | None = None

    def __post_init__(self) -> None:
        _check_scenario(self)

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

        A new ``control_period`` also becomes the MPC's ``Ts`` unless ``mpc`` is replaced too.
        """
        if "control_period" in changes and "mpc" not in changes:
            changes["mpc"] = dataclasses.replace(self.mpc, Ts=changes["control_period"])
        return dataclasses.replace(self, **changes)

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
        )

    def disturbance_schedule(self, seed: int | None = None) -> DisturbanceSchedule:
        """Every disturbance as force pulses; gusts k drawn from ``[seed, 2, k]``."""
        base = self.seed if seed is None else seed
        rows: list[tuple[int, float, float, Vec3, bool]] = []
        for k, dist in enumerate(self.disturbances):
            if isinstance(dist, ConstantForce):
                rows += [(v, -math.inf, math.inf, dist.force, False) for v in dist.vehicles]
            elif isinstance(dist, StepForce):
                end = math.inf if dist.end is None else dist.end
                rows += [(v, dist.start, end, dist.force, False) for v in dist.vehicles]
            else:
                rng = np.random.default_rng([base, 2, k])
                last = self.duration if dist.end is None else dist.end
                for v in dist.vehicles:
                    onset = dist.start + rng.exponential(dist.mean_interval)
                    while onset < last:
                        angle = rng.uniform(0.0, 2.0 * np.pi)
                        peak = rng.uniform(0.0, dist.max_force)
                        force = (peak * math.cos(angle), peak * math.sin(angle), 0.0)
                        rows.append((v, onset, onset + dist.gust_duration, force, True))
                        onset += dist.gust_duration + rng.exponential(dist.mean_interval)
        return DisturbanceSchedule(
            n=self.n_vehicles,
            vehicle=np.array([r[0] for r in rows], dtype=np.int64),
            start=np.array([r[1] for r in rows], dtype=float),
            end=np.array([r[2] for r in rows], dtype=float),
            force=np.array([r[3] for r in rows], dtype=float).reshape(-1, 3),
            shaped=np.array([r[4] for r in rows], dtype=bool),
        )


# --------------------------------------------------------------------------- reading


_REQUIRED: Any = object()


def _fmt(path: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else key


class _Table:
    """One TOML table being read: typed getters that record the keys they consumed.

    A getter returns ``default`` when the key is absent (raising if it is required) and
    otherwise the checked value.
    """

    def __init__(self, data: Any, path: str, file: str) -> None:
        self.path = path
        self.file = file
        if not isinstance(data, dict):
            raise self.error(path, f"expected a table, got {_kind(data)}", "a TOML table")
        self.data: dict[str, Any] = data
        self.known: list[str] = []

    def error(self, path: str, problem: str, allowed: str) -> ScenarioError:
        return ScenarioError(f"{self.file}: {path or '<top level>'}: {problem}; allowed: {allowed}")

    def _lookup(self, key: str, default: Any) -> tuple[bool, Any]:
        """(present, value); raises for a missing required key."""
        self.known.append(key)
        if key in self.data:
            return True, self.data[key]
        if default is _REQUIRED:
            raise self.error(self.key(key), "missing required key", "see docs/scenarios.md")
        return False, default

    def key(self, key: str | int) -> str:
        """Dotted path of ``key`` in this table."""
        return _fmt(self.path, key)

    def number(
        self,
        key: str,
        default: Any = _REQUIRED,
        *,
        check: Callable[[float], bool] | None = None,
        allowed: str = "a finite number",
    ) -> Any:
        present, value = self._lookup(key, default)
        return _number(value, self.key(key), self, check, allowed) if present else value

    def integer(
        self, key: str, default: Any = _REQUIRED, *, minimum: int = 0, maximum: int | None = None
    ) -> Any:
        present, value = self._lookup(key, default)
        return _integer(value, self.key(key), self, minimum, maximum) if present else value

    def string(self, key: str, default: Any = _REQUIRED, choices: Sequence[str] = ()) -> Any:
        present, value = self._lookup(key, default)
        if not present:
            return value
        allowed = f"one of {list(choices)}" if choices else "a string"
        if not isinstance(value, str) or (choices and value not in choices):
            raise self.error(self.key(key), f"got {value!r}", allowed)
        return value

    def boolean(self, key: str, default: Any = _REQUIRED) -> Any:
        present, value = self._lookup(key, default)
        if present and not isinstance(value, bool):
            raise self.error(self.key(key), f"got {_kind(value)}", "true or false")
        return value

    def vector(
        self,
        key: str,
        default: Any = _REQUIRED,
        *,
        size: int = 3,
        check: Callable[[float], bool] | None = None,
        allowed: str = "a finite number",
    ) -> Any:
        present, value = self._lookup(key, default)
        return _vector(value, self.key(key), self, size, check, allowed) if present else value

    def vectors(self, key: str, default: Any = _REQUIRED, *, size: int = 3) -> Any:
        present, value = self._lookup(key, default)
        if not present:
            return value
        path = self.key(key)
        if not isinstance(value, list) or not value:
            raise self.error(path, f"got {_kind(value)}", f"a non-empty array of {size}-arrays")
        return tuple(
            _vector(v, _fmt(path, k), self, size, None, "a finite number")
            for k, v in enumerate(value)
        )

    def indices(self, key: str, n: int, default: Any = _REQUIRED) -> Any:
        present, value = self._lookup(key, default)
        return _indices(value, self.key(key), self, n, None) if present else value

    def table(self, key: str) -> _Table:
        return _Table(self._lookup(key, {})[1], self.key(key), self.file)

    def tables(self, key: str) -> list[_Table]:
        value = self._lookup(key, [])[1]
        path = self.key(key)
        if not isinstance(value, list):
            raise self.error(path, f"got {_kind(value)}", f"an array of tables ([[{path}]])")
        return [_Table(v, _fmt(path, k), self.file) for k, v in enumerate(value)]

    def close(self) -> None:
        """Reject keys nobody read, suggesting the closest known one."""
        for key in self.data:
            if key not in self.known:
                close = difflib.get_close_matches(key, self.known, n=1, cutoff=0.5)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise self.error(self.key(key), f"unknown key{hint}", f"keys {sorted(self.known)}")


def _kind(value: Any) -> str:
    return f"{type(value).__name__} {value!r}"


def _number(
    value: Any, path: str, table: _Table, check: Callable[[float], bool] | None, allowed: str
) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise table.error(path, f"expected a number, got {_kind(value)}", allowed)
    number = float(value)
    if not math.isfinite(number):
        raise table.error(path, f"got {number} (NaN and infinities are not allowed)", allowed)
    if check is not None and not check(number):
        raise table.error(path, f"got {number}", allowed)
    return number


def _integer(value: Any, path: str, table: _Table, minimum: int, maximum: int | None) -> int:
    allowed = f"an integer >= {minimum}" + ("" if maximum is None else f" and <= {maximum}")
    if isinstance(value, bool) or not isinstance(value, int):
        raise table.error(path, f"expected an integer, got {_kind(value)}", allowed)
    if value < minimum or (maximum is not None and value > maximum):
        raise table.error(path, f"got {value}", allowed)
    return value


def _vector(
    value: Any,
    path: str,
    table: _Table,
    size: int,
    check: Callable[[float], bool] | None,
    allowed: str,
) -> tuple[float, ...]:
    what = f"an array of {size} finite numbers" + (f", each {allowed}" if check is not None else "")
    if not isinstance(value, list) or len(value) != size:
        raise table.error(path, f"got {_kind(value)}", what)
    return tuple(_number(v, _fmt(path, k), table, check, what) for k, v in enumerate(value))


def _indices(value: Any, path: str, table: _Table, n: int, exclude: int | None) -> tuple[int, ...]:
    allowed = f"an array of distinct vehicle indices in 0..{n - 1}" + (
        "" if exclude is None else f" other than {exclude}"
    )
    if not isinstance(value, list):
        raise table.error(path, f"got {_kind(value)}", allowed)
    out = tuple(_integer(v, _fmt(path, k), table, 0, n - 1) for k, v in enumerate(value))
    if len(set(out)) != len(out) or exclude in out:
        raise table.error(path, f"got {list(out)}", allowed)
    return out


def _positive(x: float) -> bool:
    return x > 0.0


def _non_negative(x: float) -> bool:
    return x >= 0.0


def _read_reference(tab: _Table) -> Reference:
    kind = tab.string("type", choices=REFERENCE_TYPES)
    ref: Reference
    if kind == "spiral":
        ref = Spiral(
            center=tab.vector("center", (0.0, 0.0), size=2),
            radius=tab.number("radius", 2.0, check=_positive, allowed="a number > 0 (m)"),
            angular_rate=tab.number("angular_rate", -0.2),
            phase=tab.number("phase", 0.0),
            z0=tab.number("z0", 1.0),
            climb_rate=tab.number("climb_rate", 0.3),
        )
    elif kind == "line":
        ref = Line(start=tab.vector("start"), velocity=tab.vector("velocity", (0.0, 0.0, 0.0)))
    elif kind == "hover":
        ref = Hover(point=tab.vector("point"))
    else:
        points = tab.vectors("points")
        times = tab.vector("times", size=len(points), check=_non_negative, allowed=">= 0 (s)")
        if np.any(np.diff(times) <= 0.0):
            raise tab.error(tab.key("times"), f"got {list(times)}", "strictly increasing times (s)")
        if len(points) < 2:
            raise tab.error(tab.key("points"), "got 1 point", "at least 2 points")
        ref = Waypoints(points=points, times=times)
    tab.close()
    return ref


def _read_vehicles(tab: _Table) -> tuple[VehicleSettings, float]:
    """The vehicles and their protection radius (m)."""
    positions = tab.vectors("initial_positions")
    n = len(positions)
    count = tab.integer("count", n, minimum=1)
    if count != n:
        raise tab.error(
            tab.key("count"),
            f"count = {count} but {n} initial_positions are given",
            "count equal to the number of initial_positions",
        )
    offsets = tab.vectors("offsets")
    if len(offsets) != n:
        raise tab.error(tab.key("offsets"), f"got {len(offsets)} offsets", f"{n} offsets")
    switches: list[OffsetSwitch] = []
    for sw in tab.tables("offset_switch"):
        new = sw.vectors("offsets")
        if len(new) != n:
            raise sw.error(sw.key("offsets"), f"got {len(new)} offsets", f"{n} offsets")
        time = sw.number("time", check=_non_negative, allowed="a number >= 0 (s)")
        duration = sw.number("duration", check=_positive, allowed="a number > 0 (s)")
        if switches and time < switches[-1].time + switches[-1].duration:
            raise sw.error(
                sw.key("time"),
                f"got {time} s, before the previous switch ends",
                f">= {switches[-1].time + switches[-1].duration} s (time order, no overlap)",
            )
        sw.close()
        switches.append(OffsetSwitch(time, duration, new))
    vehicles = VehicleSettings(
        initial_positions=positions,
        offsets=offsets,
        offset_switches=tuple(switches),
        z_datum=tab.string("z_datum", "landing", Z_DATUMS),
    )
    radius = tab.number(
        "protection_radius",
        _MPC_DEFAULTS["protection_radius"],
        check=_non_negative,
        allowed="a number >= 0 (m)",
    )
    tab.close()
    return vehicles, radius


def _read_obstacles(tabs: list[_Table]) -> tuple[Box, ...]:
    boxes: list[Box] = []
    for k, tab in enumerate(tabs):
        name = tab.string("name", f"obstacle{k}")
        if name in {b.name for b in boxes}:
            raise tab.error(tab.key("name"), f"duplicate name {name!r}", "unique names")
        lower, upper = tab.vector("lower"), tab.vector("upper")
        if any(u <= lo for lo, u in zip(lower, upper, strict=True)):
            raise tab.error(
                tab.key("upper"),
                f"size {np.subtract(upper, lower).round(6).tolist()} m",
                "upper > lower on every axis (positive size)",
            )
        velocity = tab.vector("velocity", (0.0, 0.0, 0.0))
        tab.close()
        boxes.append(Box(name, np.array(lower), np.array(upper), np.array(velocity)))
    return tuple(boxes)


def _read_disturbance(tab: _Table, n: int) -> Disturbance:
    kind = tab.string("type", choices=DISTURBANCE_TYPES)
    vehicles = tab.indices("vehicles", n, tuple(range(n)))
    dist: Disturbance
    if kind == "constant":
        dist = ConstantForce(vehicles, tab.vector("force"))
    elif kind == "step":
        start = tab.number("start", check=_non_negative, allowed="a number >= 0 (s)")
        end = tab.number("end", None, check=lambda e: e > start, allowed=f"> start = {start} s")
        dist = StepForce(vehicles, tab.vector("force"), start, end)
    else:
        start = tab.number("start", 0.0, check=_non_negative, allowed="a number >= 0 (s)")
        dist = Gusts(
            vehicles,
            max_force=tab.number("max_force", check=_non_negative, allowed="a number >= 0 (N)"),
            mean_interval=tab.number("mean_interval", check=_positive, allowed="> 0 (s)"),
            gust_duration=tab.number("gust_duration", check=_positive, allowed="> 0 (s)"),
            start=start,
            end=tab.number("end", None, check=lambda e: e > start, allowed=f"> start = {start} s"),
        )
    tab.close()
    return dist


def _read_comms(tab: _Table, n: int) -> CommsSettings:
    delay = tab.integer("delay_periods", 0, minimum=0)
    loss = tab.number(
        "loss_probability", 0.0, check=lambda p: 0.0 <= p < 1.0, allowed="a number in [0, 1)"
    )
    raw = tab._lookup("neighbours", "all")[1]
    path = tab.key("neighbours")
    graph: tuple[tuple[int, ...], ...] | None = None
    if isinstance(raw, list) and len(raw) == n:
        graph = tuple(_indices(row, _fmt(path, i), tab, n, i) for i, row in enumerate(raw))
    elif raw != "all":
        raise tab.error(
            path,
            f"got {_kind(raw)}",
            f'"all" or {n} arrays of neighbour indices (neighbours[i] = the vehicles i hears)',
        )
    tab.close()
    return CommsSettings(delay, loss, graph)


_MPC_DEFAULTS: dict[str, Any] = {f.name: f.default for f in dataclasses.fields(MPCConfig)}
# MPCConfig field -> TOML path, for its own cross-field errors
_MPC_PATHS = {"Ts": "control_period", "protection_radius": "vehicles.protection_radius"} | {
    k: f"solver.{k}"
    for k in ("node_limit", "gap_tol", "compute_budget", "deterministic", "node_solver")
}


def _read_mpc(
    tab: _Table, solver: _Table, protection_radius: float, control_period: float
) -> MPCConfig:
    """``MPCConfig`` from ``[mpc]`` and ``[solver]``; defaults are ``MPCConfig``'s."""
    d = _MPC_DEFAULTS
    horizon = tab.integer("N", d["N"], minimum=1)
    fields: dict[str, Any] = {
        "Ts": control_period,
        "N": horizon,
        "M": tab.integer("M", d["M"], minimum=1, maximum=horizon),
        "eta": tab.number("eta", d["eta"], check=_positive, allowed="a number > 0"),
        "rho": tab.number("rho", d["rho"], check=_non_negative, allowed="a number >= 0"),
        "tilt_max_deg": tab.number(
            "tilt_max_deg",
            d["tilt_max_deg"],
            check=lambda a: 0.0 < a < 90.0,
            allowed="a number in (0, 90) (deg)",
        ),
        "thrust_min": tab.number("thrust_min", d["thrust_min"], check=_positive, allowed="> 0 N"),
        "thrust_max": tab.number("thrust_max", d["thrust_max"], check=_positive, allowed="> 0 N"),
        "pyramid_faces": tab.integer("pyramid_faces", d["pyramid_faces"], minimum=3),
        "r_min": tab.vector("r_min", d["r_min"]),
        "r_max": tab.vector("r_max", d["r_max"]),
        "protection_radius": protection_radius,
        "safety_distance": tab.vector(
            "safety_distance", d["safety_distance"], check=_positive, allowed="> 0 (m)"
        ),
        "max_speed": tab.number("max_speed", d["max_speed"], check=_positive, allowed="> 0 m/s"),
        "disturbance_max": tab.number(
            "disturbance_max",
            None,
            check=_non_negative,
            allowed="a number >= 0 (m/s^2); omit for the paper's unbounded estimate",
        ),
        "disturbance_filter_s": tab.number(
            "disturbance_filter_s",
            d["disturbance_filter_s"],
            check=_non_negative,
            allowed="a number >= 0 (s); 0 for the paper's unfiltered estimate",
        ),
        "disturbance_from_thrust": tab.boolean(
            "disturbance_from_thrust", d["disturbance_from_thrust"]
        ),
        "obstacle_tightening": tab.number(
            "obstacle_tightening",
            d["obstacle_tightening"],
            check=_non_negative,
            allowed="a number >= 0 (m); 0 for the paper's problem",
        ),
        "tightening_steps": tab.integer("tightening_steps", d["tightening_steps"], minimum=1),
        "detection_radius": tab.number(
            "detection_radius", None, check=_positive, allowed="a number > 0 (m); omit for all"
        ),
        "constraint_stride": tab.integer("constraint_stride", d["constraint_stride"], minimum=1),
        "prune_unreachable": tab.boolean("prune_unreachable", d["prune_unreachable"]),
        "node_limit": solver.integer("node_limit", d["node_limit"], minimum=1),
        "gap_tol": solver.number("gap_tol", d["gap_tol"], check=_positive, allowed="> 0"),
        "compute_budget": solver.number(
            "compute_budget", None, check=_positive, allowed="> 0 s; omit for control_period"
        ),
        "deterministic": solver.boolean("deterministic", d["deterministic"]),
        "node_solver": solver.string(
            "node_solver", d["node_solver"], choices=("auto", "daqp", "osqp")
        ),
        "tube_radius": tab.number(
            "tube_radius", d["tube_radius"], check=_non_negative, allowed="a number >= 0 (m)"
        ),
    }
    for axis in range(3):
        if fields["r_max"][axis] <= fields["r_min"][axis]:
            raise tab.error(
                _fmt(tab.key("r_max"), axis),
                f"got {fields['r_max'][axis]} m",
                f"> r_min[{axis}] = {fields['r_min'][axis]} m (positive arena size)",
            )
    tab.close()
    solver.close()
    try:
        return MPCConfig(**fields)
    except MPCConfigError as exc:
        name = re.search(r"MPCConfig\.(\w+)", str(exc))
        field = name.group(1) if name else "mpc"
        path = _MPC_PATHS.get(field, f"mpc.{field}")
        raise tab.error(path, str(exc), "values MPCConfig accepts (see docs/scenarios.md)") from exc


def _read_video(tab: _Table) -> VideoSettings:
    d = VideoSettings()
    width = tab.integer("width", d.width, minimum=16)
    height = tab.integer("height", d.height, minimum=16)
    for key, value in (("width", width), ("height", height)):
        if value % 2:
            raise tab.error(tab.key(key), f"got {value}", "an even number (H.264 yuv420p)")
    settings = VideoSettings(
        width=width,
        height=height,
        fps=tab.integer("fps", d.fps, minimum=1),
        camera=tab.string("camera", d.camera),
    )
    tab.close()
    return settings


def _parse(data: dict[str, Any], file: str, stem: str) -> Scenario:
    top = _Table(data, "", file)
    vehicles, protection_radius = _read_vehicles(top.table("vehicles"))
    n = vehicles.count
    control_period = top.number("control_period", 0.02, check=_positive, allowed="a number > 0 (s)")
    scenario = Scenario(
        name=top.string("name", stem),
        description=top.string("description", ""),
        source=Path(file),
        vehicles=vehicles,
        reference=_read_reference(top.table("reference")),
        obstacles=_read_obstacles(top.tables("obstacles")),
        disturbances=tuple(_read_disturbance(t, n) for t in top.tables("disturbances")),
        comms=_read_comms(top.table("comms"), n),
        mpc=_read_mpc(top.table("mpc"), top.table("solver"), protection_radius, control_period),
        video=_read_video(top.table("video")),
        duration=top.number("duration", check=_positive, allowed="a number > 0 (s)"),
        physics_step=top.number(
            "physics_step", DEFAULT_PHYSICS_STEP, check=_positive, allowed="a number > 0 (s)"
        ),
        control_period=control_period,
        settle_s=top.number("settle_s", 10.0, check=_non_negative, allowed=">= 0 (s)"),
        seed=top.integer("seed", 0, minimum=0),
        integrator=top.string("integrator", None, INTEGRATORS),
    )
    top.close()
    return scenario


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load and validate a scenario: a built-in name (see :func:`builtin_scenarios`) or a path.

    Raises:
        ScenarioError: the file is missing, not TOML, or breaks the schema or the geometry.
    """
    path = Path(name_or_path)
    if not path.suffix and not path.exists():
        path = SCENARIO_DIR / f"{name_or_path}.toml"
        if not path.is_file():
            raise ScenarioError(
                f"{name_or_path}: no such built-in scenario; allowed: {builtin_scenarios()} "
                "or a path to a .toml file"
            )
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read ({exc.strerror})") from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from exc
    return _parse(data, str(path), path.stem)


# --------------------------------------------------------------------------- cross checks


def _check_scenario(s: Scenario) -> None:
    """Cross-field checks; field-level checks happen while reading."""
    file = str(s.source) if s.source is not None else f"<scenario {s.name}>"

    def fail(path: str, problem: str, allowed: str) -> ScenarioError:
        return ScenarioError(f"{file}: {path}: {problem}; allowed: {allowed}")

    for key in ("duration", "physics_step", "control_period"):
        value = getattr(s, key)
        if not (math.isfinite(value) and value > 0.0):
            raise fail(key, f"got {value}", "a finite number > 0 (s)")
    ratio = s.control_period / s.physics_step
    if abs(ratio - round(ratio)) > 1e-9 * ratio:
        raise fail(
            "physics_step",
            f"{s.physics_step} s does not divide control_period "
            f"{s.control_period} s ({ratio:.6g} steps)",
            f"control_period / k for a whole k, e.g. {s.control_period / max(1, round(ratio))} s",
        )
    if s.duration < s.control_period:
        raise fail("duration", f"got {s.duration} s", f">= control_period = {s.control_period} s")
    if not (math.isfinite(s.settle_s) and 0.0 <= s.settle_s < s.duration):
        raise fail("settle_s", f"got {s.settle_s} s", f"a number in [0, duration = {s.duration})")
    if isinstance(s.seed, bool) or not isinstance(s.seed, int) or s.seed < 0:
        raise fail("seed", f"got {s.seed!r}", "an integer >= 0")
    if s.comms.neighbours is not None and len(s.comms.neighbours) != s.n_vehicles:
        raise fail("comms.neighbours", f"{len(s.comms.neighbours)} rows", f"{s.n_vehicles} rows")

    positions = s.initial_positions()
    d = np.array(s.mpc.safety_distance)
    r_min, r_max = np.array(s.mpc.r_min), np.array(s.mpc.r_max)
    for i, p in enumerate(positions):
        path = f"vehicles.initial_positions[{i}]"
        if np.any(p[:2] < r_min[:2]) or np.any(p[:2] > r_max[:2]) or p[2] > r_max[2]:
            raise fail(
                path,
                f"CoM {p.round(3).tolist()} m is outside the arena",
                f"x, y within mpc.r_min..mpc.r_max {r_min[:2].tolist()}..{r_max[:2].tolist()}, "
                f"z <= {r_max[2]} (z may be below r_min for take-off)",
            )
        for box in s.obstacles:
            inflated = box.inflated(s.mpc.protection_radius)
            if np.all(p > inflated.lower) and np.all(p < inflated.upper):
                raise fail(
                    path,
                    f"CoM {p.round(3).tolist()} m starts inside obstacle {box.name!r} "
                    f"inflated by protection_radius {s.mpc.protection_radius} m",
                    f"a position outside [{inflated.lower.round(6).tolist()}, "
                    f"{inflated.upper.round(6).tolist()}]",
                )
        for j in range(i):
            gap = np.abs(p - positions[j])
            if np.all(gap < d):
                raise fail(
                    path,
                    f"vehicles {j} and {i} start {gap.round(3).tolist()} m apart per axis, "
                    f"inside each other's safety box",
                    f"separation >= mpc.safety_distance {d.tolist()} m on at least one axis",
                )

    formation = s.formation()
    for k, offsets in enumerate(formation.offset_sets()):
        base = "vehicles.offsets" if k == 0 else f"vehicles.offset_switch[{k - 1}].offsets"
        rho = np.array(offsets)
        for i in range(len(rho)):
            for j in range(i):
                gap = np.abs(rho[i] - rho[j])
                if np.all(gap < d):
                    raise fail(
                        f"{base}[{i}]",
                        f"offsets of vehicles {j} and {i} are "
                        f"{gap.round(3).tolist()} m apart per axis",
                        f"separation >= mpc.safety_distance {d.tolist()} m on at least one axis",
                    )

    times = np.arange(s.control_steps + 1) * s.control_period
    for i in range(s.n_vehicles):
        target = formation.target(i, times)
        outside = np.any((target < r_min) | (target > r_max), axis=1)
        if np.any(outside):
            k = int(np.argmax(outside))
            raise fail(
                "reference",
                f"vehicle {i}'s target {target[k].round(3).tolist()} m at "
                f"t = {times[k]:.2f} s leaves the arena",
                f"targets within mpc.r_min {r_min.tolist()} .. mpc.r_max {r_max.tolist()} "
                "(move the reference, the offsets, or the arena)",
            )
