"""The generator's ranges: a TOML file of their own, typed and checked before any episode runs.

The defaults live in ``mjformation/campaign/ranges.toml`` (documented in docs/campaign.md); a
user file is merged over them key by key (:func:`load_ranges`). ``[lo, hi]`` pairs are inclusive
uniform ranges (integers for counts), ``p_*`` keys are probabilities. Units: m, s, N, m/s, rad/s.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
import math
import tomllib
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mjformation.scenario import limits

DEFAULT_RANGES = Path(__file__).with_name("ranges.toml")
REFERENCE_KINDS = ("spiral", "line", "waypoints", "formation_switch", "swap", "point_to_point")


class RangesError(ValueError):
    """A ranges file that cannot drive the generator; the message names the key and the fix."""


@dataclass(frozen=True)
class VehicleRanges:
    """Vehicle count, formation spacing (m), ground-start probability, layer height (m)."""

    count: tuple[int, int]
    spacing: tuple[float, float]
    p_ground_start: float
    layer_height: float


@dataclass(frozen=True)
class ReferenceRanges:
    """Reference kinds (weights) and their geometry: m, s, m/s, rad/s."""

    kinds: dict[str, float]
    speed_max: float
    spiral_radius: tuple[float, float]
    spiral_rate: tuple[float, float]
    spiral_climb: tuple[float, float]
    z: tuple[float, float]
    z_max: float
    line_speed: tuple[float, float]
    waypoints: tuple[int, int]
    switch_start: tuple[float, float]
    switch_duration: tuple[float, float]
    hold_end: float


@dataclass(frozen=True)
class ObstacleRanges:
    """Box count, moving probability, size (m), speed (m/s) and placement margins (m)."""

    count: tuple[int, int]
    p_moving: float
    size: tuple[float, float]
    speed: tuple[float, float]
    scatter: float
    clear_start: float
    clear_end: float
    clear_path: float


@dataclass(frozen=True)
class DisturbanceRanges:
    """Gusts and sustained pushes (N, s)."""

    p_gusts: float
    gust_max_force: tuple[float, float]
    gust_mean_interval: tuple[float, float]
    gust_duration: tuple[float, float]
    p_push: float
    push_force: tuple[float, float]
    push_length: tuple[float, float]


@dataclass(frozen=True)
class CommsRanges:
    """Message loss probability and delay (control periods)."""

    loss: tuple[float, float]
    delay: tuple[int, int]


@dataclass(frozen=True)
class RotorFaultRanges:
    """One degraded rotor per episode when enabled (thrust scale, 1 = healthy)."""

    enabled: bool
    thrust_scale: tuple[float, float]


@dataclass(frozen=True)
class SensorRanges:
    """Noise on the measured position (m) and velocity (m/s) when enabled (std)."""

    enabled: bool
    position_noise: tuple[float, float]
    velocity_noise: tuple[float, float]


@dataclass(frozen=True)
class Ranges:
    """Everything the generator draws from (see docs/campaign.md).

    Attributes:
        base: built-in scenario whose periods, arena, ``[mpc]`` and ``[solver]`` are copied.
        duration: simulated time of every episode (s).
        settle_s: formation errors are scored after it (s).
        margin: targets keep this far inside the arena (m).
        base_overrides: ``{"mpc": {...}, "solver": {...}}`` merged over the base's tables.
    """

    base: str
    duration: float
    settle_s: float
    margin: float
    base_overrides: dict[str, dict[str, Any]]
    vehicles: VehicleRanges
    reference: ReferenceRanges
    obstacles: ObstacleRanges
    disturbances: DisturbanceRanges
    comms: CommsRanges
    rotor_faults: RotorFaultRanges
    sensors: SensorRanges

    def as_dict(self) -> dict[str, Any]:
        """The ranges as plain TOML-like data (tuples as lists)."""
        return json.loads(json.dumps(dataclasses.asdict(self)))

    def digest(self) -> str:
        """SHA-256 of the canonical JSON form: a campaign's identity together with its seed."""
        text = json.dumps(self.as_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()


def load_ranges(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> Ranges:
    """The default ranges, merged with the file at ``path`` and then with ``overrides``.

    Raises:
        RangesError: unreadable TOML, unknown keys, wrong types or empty ranges.
    """
    data = _read_toml(DEFAULT_RANGES)
    where = str(DEFAULT_RANGES)
    if path is not None:
        data = merge(data, _read_toml(Path(path)))
        where = str(path)
    if overrides:
        data = merge(data, overrides)
    ranges = _build(Ranges, data, "", where)
    _check(ranges, where)
    return ranges


def merge(base: dict[str, Any], new: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``new`` merged in: tables recursively, every other value replaced."""
    out = dict(base)
    for key, value in new.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise RangesError(f"{path}: cannot read ({exc.strerror})") from exc
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise RangesError(f"{path}: not valid TOML: {exc}") from exc


def _build(cls: Any, data: Any, path: str, where: str) -> Any:
    """An instance of the dataclass ``cls`` from ``data``, every field type-checked."""
    if not isinstance(data, dict):
        raise RangesError(f"{where}: {path or 'top level'}: expected a table")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    for key in data:
        if key not in names:
            close = difflib.get_close_matches(key, names, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise RangesError(f"{where}: {path}{key}: unknown key{hint}; allowed: {names}")
    values = {}
    for name in names:
        key = f"{path}{name}"
        if name not in data:
            raise RangesError(f"{where}: {key}: missing; copy it from {DEFAULT_RANGES}")
        values[name] = _value(hints[name], data[name], key, where)
    return cls(**values)


def _value(hint: Any, value: Any, key: str, where: str) -> Any:
    if dataclasses.is_dataclass(hint):
        return _build(hint, value, f"{key}.", where)
    origin = typing.get_origin(hint)
    if origin is tuple:
        kind = typing.get_args(hint)[0]
        ok = isinstance(value, list) and len(value) == 2 and all(_is(kind, v) for v in value)
        if not ok or value[0] > value[1]:
            raise RangesError(
                f"{where}: {key}: got {value!r}; allowed: [lo, hi] with lo <= hi ({kind.__name__})"
            )
        return (kind(value[0]), kind(value[1]))
    if origin is dict:
        if not isinstance(value, dict):
            raise RangesError(f"{where}: {key}: got {value!r}; allowed: a table")
        return dict(value)
    if not _is(hint, value):
        raise RangesError(f"{where}: {key}: got {value!r}; allowed: a {hint.__name__}")
    return hint(value)


def _is(kind: type, value: Any) -> bool:
    """``value`` fits ``kind``: booleans are never numbers, numbers must be finite."""
    if kind is bool or isinstance(value, bool):
        return kind is bool and isinstance(value, bool)
    if kind is float:
        return isinstance(value, int | float) and math.isfinite(value)
    return isinstance(value, kind)


def _check(r: Ranges, where: str) -> None:
    """Ranges of the right sign and size; the generator relies on them."""

    def need(ok: bool, key: str, allowed: str) -> None:
        if not ok:
            raise RangesError(f"{where}: {key}: out of range; allowed: {allowed}")

    need(r.duration > 0.0, "duration", "> 0 s")
    need(0.0 <= r.settle_s < r.duration, "settle_s", "in [0, duration)")
    need(r.margin >= 0.0, "margin", ">= 0 m")
    need(set(r.base_overrides) <= {"mpc", "solver"}, "base_overrides", "tables mpc, solver")
    need(r.vehicles.count[0] >= 1, "vehicles.count", "[lo, hi] with lo >= 1")
    need(r.vehicles.spacing[0] > 0.0, "vehicles.spacing", "> 0 m")
    need(set(r.reference.kinds) <= set(REFERENCE_KINDS), "reference.kinds", str(REFERENCE_KINDS))
    weights = list(r.reference.kinds.values())
    need(
        all(_is(float, w) and w >= 0 for w in weights) and sum(weights) > 0,
        "reference.kinds",
        "weights >= 0, at least one > 0",
    )
    need(r.reference.waypoints[0] >= 2, "reference.waypoints", "[lo, hi] with lo >= 2")
    need(r.reference.switch_duration[0] > 0.0, "reference.switch_duration", "> 0 s")
    need(r.reference.speed_max > 0.0, "reference.speed_max", "> 0 m/s")
    need(r.reference.hold_end < 0.8 * r.duration, "reference.hold_end", "< 0.8 duration")
    need(
        r.reference.switch_start[0] < r.duration - r.reference.hold_end,
        "reference.switch_start",
        "a lower end < duration - reference.hold_end",
    )
    need(r.obstacles.count[0] >= 0, "obstacles.count", "[lo, hi] with lo >= 0")
    need(r.obstacles.size[0] > 0.0, "obstacles.size", "> 0 m")
    need(r.comms.loss[1] < 1.0 and r.comms.loss[0] >= 0.0, "comms.loss", "within [0, 1)")
    need(r.comms.delay[0] >= 0, "comms.delay", ">= 0 periods")
    scale = r.rotor_faults.thrust_scale
    need(scale[0] >= 0.5 and scale[1] <= 1.0, "rotor_faults.thrust_scale", "within [0.5, 1]")
    bound = limits.MAX_PUSH_THRUST_RATIO * limits.rotors_total_thrust()
    for key in ("gust_max_force", "push_force"):
        top = getattr(r.disturbances, key)[1]
        need(top <= bound, f"disturbances.{key}", f"an upper end <= {bound:g} N, as a scenario's")
    for name, value in _probabilities(r):
        need(0.0 <= value <= 1.0, name, "a probability in [0, 1]")
    for name, value in _lower_bounds(r):
        need(value >= 0.0, name, ">= 0")


def _probabilities(r: Ranges) -> list[tuple[str, float]]:
    out = []
    for table in ("vehicles", "obstacles", "disturbances"):
        for key, value in dataclasses.asdict(getattr(r, table)).items():
            if key.startswith("p_"):
                out.append((f"{table}.{key}", value))
    return out


def _lower_bounds(r: Ranges) -> list[tuple[str, float]]:
    """Every range's lower end and every plain number, which must not be negative."""
    out = []
    for table in ("vehicles", "reference", "obstacles", "disturbances", "sensors"):
        for key, value in dataclasses.asdict(getattr(r, table)).items():
            if isinstance(value, list | tuple):
                out.append((f"{table}.{key}", float(value[0])))
            elif isinstance(value, float):
                out.append((f"{table}.{key}", value))
    return out
