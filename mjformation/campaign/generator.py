"""Randomized scenarios, reproducible from (campaign seed, episode index).

Episode ``k`` of campaign seed ``s`` draws from ``numpy.random.SeedSequence(s, spawn_key=(k,))``
(the k-th child of ``SeedSequence(s).spawn``), split again into one stream per part (scenario
seed, vehicles, reference, obstacles, disturbances, comms, rotor faults, sensors), so turning a
part on or off leaves the others' draws unchanged. The result is scenario TOML text (schema:
docs/scenarios.md) with a ``# campaign: {...}`` header line holding the seed, index and labels;
it is loaded through :func:`mjformation.config.load_scenario` like any user file, so a saved
episode reruns bit-identically with ``mjformation run``. Ranges: docs/campaign.md.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import tempfile
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mjformation.campaign.ranges import REFERENCE_KINDS, Ranges, RangesError, merge
from mjformation.campaign.references import Arena, Plan, plan_reference
from mjformation.campaign.toml_text import dumps
from mjformation.config import SCENARIO_DIR, Scenario, builtin_scenarios, load_scenario
from mjformation.formation import Formation, Hover, Line, OffsetSwitch, Spiral, Waypoints
from mjformation.mpc.config import rest_clearance, rest_separation
from mjformation.mpc.estimator import estimation_margin
from mjformation.obstacles import SWEEP_STEP, Box
from mjformation.world import LANDING_HEIGHT

HEADER_TAG = "campaign: "
"""Prefix of the header comment line that carries an episode's identity and labels (JSON)."""
_STREAMS = (
    "seed",
    "vehicles",
    "reference",
    "obstacles",
    "disturbances",
    "comms",
    "faults",
    "sensors",
)
_DIGITS = 4
"""Decimals kept in generated numbers (0.1 mm, 0.1 ms, 0.1 mN)."""
START_WINDOW = 1.0
"""s: no box comes near a vehicle's start position this early (take-off room; at most a fifth
of the episode). Boxes block a target path between this and ``hold_end`` before the end."""


class GeneratorError(RuntimeError):
    """The generator produced a scenario the validation rejects: a bug, reported with the seed."""


@dataclass(frozen=True)
class Episode:
    """One generated episode.

    Attributes:
        campaign_seed: the campaign's seed.
        index: episode index within the campaign.
        labels: what was drawn (reference kind, vehicle and box counts, loss, delay, ...).
        text: the scenario TOML (with the ``# campaign:`` header).
    """

    campaign_seed: int
    index: int
    labels: dict[str, Any]
    text: str

    @property
    def digest(self) -> str:
        """SHA-256 of the scenario text (the record's ``scenario_hash``)."""
        return hashlib.sha256(self.text.encode()).hexdigest()

    def scenario(self) -> Scenario:
        """The scenario, loaded and validated from the text as a user file would be.

        Raises:
            GeneratorError: the text fails validation.
        """
        with tempfile.TemporaryDirectory(prefix="mjformation-episode-") as tmp:
            path = Path(tmp) / f"e{self.index:06d}.toml"
            path.write_text(self.text, encoding="utf-8")
            try:
                return load_scenario(path)
            except ValueError as err:
                problem = str(err).replace(str(path), path.name)  # no temporary path in records
                raise GeneratorError(
                    f"campaign seed {self.campaign_seed} episode {self.index}: generated "
                    f"scenario fails validation ({problem}); please report it"
                ) from err

    def save(self, path: Path) -> None:
        """Write the scenario TOML to ``path`` atomically (temporary name, then rename)."""
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_text(self.text, encoding="utf-8")
        os.replace(tmp, path)


def episode_from_text(text: str) -> Episode:
    """The episode a saved scenario file came from (its ``# campaign:`` header).

    Raises:
        ValueError: the text has no campaign header.
    """
    for line in text.splitlines():
        if line.startswith(f"# {HEADER_TAG}"):
            meta = json.loads(line[len(f"# {HEADER_TAG}") :])
            return Episode(meta["campaign_seed"], meta["episode"], meta["labels"], text)
    raise ValueError(f"no '# {HEADER_TAG}' header line: not a file written by the campaign")


def generate(campaign_seed: int, index: int, ranges: Ranges) -> Episode:
    """Episode ``index`` of the campaign with seed ``campaign_seed`` (see the module docstring)."""
    children = np.random.SeedSequence(campaign_seed, spawn_key=(index,)).spawn(len(_STREAMS))
    rng = {name: np.random.default_rng(c) for name, c in zip(_STREAMS, children, strict=True)}
    base = _base(ranges)
    mpc = base["mpc"]
    arena = _arena(mpc, ranges)
    radius = float(base["vehicles"]["protection_radius"])
    safety = base["rest_separation"] + 10.0 ** -(_DIGITS - 1)
    n = int(rng["vehicles"].integers(ranges.vehicles.count[0], ranges.vehicles.count[1] + 1))
    kinds = [k for k in REFERENCE_KINDS if ranges.reference.kinds.get(k, 0.0) > 0.0]
    weights = np.array([ranges.reference.kinds[k] for k in kinds])
    kind = str(rng["reference"].choice(kinds, p=weights / weights.sum()))
    plan = _rounded(plan_reference(rng["reference"], kind, n, ranges, arena, safety))
    formation = _formation(plan)
    vehicles, ground = _vehicles(rng["vehicles"], plan, formation, ranges, safety)
    start = _world_start(vehicles)
    boxes = _obstacles(
        rng["obstacles"], ranges, formation, start, radius, base["rest_clearance"], mpc
    )
    disturbances, pushes = _disturbances(rng["disturbances"], ranges, n)
    loss = round(rng["comms"].uniform(*ranges.comms.loss), _DIGITS)
    delay = int(rng["comms"].integers(ranges.comms.delay[0], ranges.comms.delay[1] + 1))
    data: dict[str, Any] = {
        "name": f"campaign-{campaign_seed}-{index:06d}",
        "description": f"Campaign seed {campaign_seed}, episode {index}: {kind}, {n} vehicles.",
        "duration": ranges.duration,
        "control_period": base["control_period"],
        "physics_step": base["physics_step"],
        "settle_s": ranges.settle_s,
        "seed": int(children[0].generate_state(1)[0]),
        "vehicles": vehicles | {"protection_radius": radius},
        "reference": plan.reference,
        "comms": {"delay_periods": delay, "loss_probability": loss, "neighbours": "all"},
        "mpc": mpc,
        "solver": base["solver"],
        "video": base["video"],
    }
    if boxes:
        data["obstacles"] = boxes
    if disturbances:
        data["disturbances"] = disturbances
    labels = {
        "reference_kind": kind,
        **{k: plan.labels.get(k, "") for k in ("shape", "target_shape")},
        **{k: plan.labels[k] for k in ("spacing_m", "peak_speed_mps")},
        "n_vehicles": n,
        "n_boxes": len(boxes),
        "n_moving_boxes": sum(1 for b in boxes if "velocity" in b),
        "loss_probability": loss,
        "delay_periods": delay,
        "ground_start": ground,
        "horizon_N": int(mpc.get("N", 70)),
        "duration_s": ranges.duration,
        **pushes,
        **_faults(rng["faults"], rng["sensors"], ranges, n, data),
    }
    return _episode(campaign_seed, index, data, labels)


def _episode(
    campaign_seed: int, index: int, data: dict[str, Any], labels: dict[str, Any]
) -> Episode:
    """The episode with its TOML text; the header carries seed, index and (rounded) labels."""
    labels = {k: round(float(v), _DIGITS) if isinstance(v, float) else v for k, v in labels.items()}
    meta = {"campaign_seed": campaign_seed, "episode": index, "labels": labels}
    header = (
        f"Generated by `mjformation campaign` (seed {campaign_seed}, episode {index}); "
        "schema: docs/scenarios.md.\nReproduce: mjformation run <this file>\n"
        f"{HEADER_TAG}{json.dumps(meta, sort_keys=True)}"
    )
    return Episode(campaign_seed, index, labels, dumps(data, header))


def _arena(mpc: dict[str, Any], ranges: Ranges) -> Arena:
    """The base's arena shrunk by ``margin``, its top at ``reference.z_max`` at most."""
    top = np.array([math.inf, math.inf, ranges.reference.z_max])
    return Arena(
        np.asarray(mpc["r_min"], float) + ranges.margin,
        np.minimum(np.asarray(mpc["r_max"], float) - ranges.margin, top),
    )


@functools.lru_cache(maxsize=8)
def _base_tables(name: str) -> tuple[str, str]:
    """The base scenario's TOML text and the validated scenario's arena defaults (as JSON)."""
    if name not in builtin_scenarios():
        raise RangesError(
            f"base: {name!r} is not a built-in scenario; allowed: {builtin_scenarios()}"
        )
    scenario = load_scenario(name)
    m = scenario.mpc
    resolved = {
        "r_min": list(m.r_min),
        "r_max": list(m.r_max),
        "safety_distance": list(m.safety_distance),
        "tube_radius": m.tube_radius,
        "max_speed": m.max_speed,
        "constraint_stride": m.constraint_stride,
        "obstacle_tightening": m.obstacle_tightening,
        "protection_radius": m.protection_radius,
        "control_period": scenario.control_period,
        "physics_step": scenario.physics_step,
    }
    return (SCENARIO_DIR / f"{name}.toml").read_text(encoding="utf-8"), json.dumps(resolved)


def _base(ranges: Ranges) -> dict[str, Any]:
    """Periods, protection radius, ``[mpc]`` and ``[solver]`` of the base, overrides merged,
    the separation two resting plans need and the clearance a resting plan keeps from a
    static box beyond the protection radius (targets and starts keep both, docs/campaign.md)."""
    text, resolved_json = _base_tables(ranges.base)
    data, resolved = tomllib.loads(text), json.loads(resolved_json)
    mpc = {k: resolved[k] for k in ("r_min", "r_max", "safety_distance")} | data.get("mpc", {})
    mpc = merge(mpc, ranges.base_overrides.get("mpc", {}))
    # the full promise with the estimation margin of the noisiest sensors the ranges allow,
    # switched on or not: turning them on moves no other draw
    noise = ranges.sensors
    period = resolved["control_period"]
    margin = estimation_margin(period, noise.position_noise[1], noise.velocity_noise[1])
    promise = mpc.get("tube_radius", resolved["tube_radius"]) + margin
    rest = rest_separation(
        mpc["safety_distance"],
        promise,
        mpc.get("max_speed", resolved["max_speed"]),
        resolved["control_period"],
        mpc.get("constraint_stride", resolved["constraint_stride"]),
    )
    clearance = rest_clearance(
        promise,
        mpc.get("max_speed", resolved["max_speed"]),
        resolved["control_period"],
        mpc.get("constraint_stride", resolved["constraint_stride"]),
        mpc.get("obstacle_tightening", resolved["obstacle_tightening"]),
    )
    return {
        "rest_separation": rest,
        "rest_clearance": clearance,
        "control_period": resolved["control_period"],
        "physics_step": resolved["physics_step"],
        "vehicles": {"protection_radius": resolved["protection_radius"]},
        "mpc": mpc,
        "solver": merge(data.get("solver", {}), ranges.base_overrides.get("solver", {})),
        "video": data.get("video", {}),
    }


def _r(value: Any) -> Any:
    """``value`` with every float rounded to :data:`_DIGITS` decimals (lists recursively)."""
    if isinstance(value, list | tuple | np.ndarray):
        return [_r(v) for v in value]
    if isinstance(value, dict):
        return {k: _r(v) for k, v in value.items()}
    if isinstance(value, float | np.floating):
        return round(float(value), _DIGITS) + 0.0  # + 0.0: no "-0.0" in the files
    return value


def _rounded(plan: Plan) -> Plan:
    return Plan(
        plan.kind,
        _r(plan.reference),
        np.array(_r(plan.offsets)),
        [_r(s) for s in plan.switches],
        plan.labels,
    )


def _formation(plan: Plan) -> Formation:
    """The plan as the simulator's virtual structure (for the geometry checks)."""
    ref = plan.reference
    kind = ref["type"]
    if kind == "spiral":
        reference: Any = Spiral(
            center=ref["center"],
            radius=ref["radius"],
            angular_rate=ref["angular_rate"],
            phase=ref["phase"],
            z0=ref["z0"],
            climb_rate=ref["climb_rate"],
        )
    elif kind == "line":
        reference = Line(start=ref["start"], velocity=ref["velocity"])
    elif kind == "waypoints":
        reference = Waypoints(points=ref["points"], times=ref["times"])
    else:
        reference = Hover(point=ref["point"])
    switches = tuple(OffsetSwitch(s["time"], s["duration"], s["offsets"]) for s in plan.switches)
    return Formation(reference, tuple(map(tuple, plan.offsets)), switches)


def _vehicles(
    rng: np.random.Generator, plan: Plan, formation: Formation, ranges: Ranges, safety: float
) -> tuple[dict[str, Any], bool]:
    """The ``[vehicles]`` table: in the air at the first targets, or on the floor below them
    (when the floor positions keep the rest separation ``safety``)."""
    n = len(plan.offsets)
    first = np.array([formation.target(i, [0.0])[0] for i in range(n)])
    flat = np.column_stack([first[:, :2], np.zeros(n)])
    ground = bool(rng.uniform() < ranges.vehicles.p_ground_start)
    gaps = np.abs(flat[:, None] - flat[None]).max(axis=2)[np.triu_indices(n, 1)]
    ground = ground and bool(gaps.min(initial=math.inf) >= safety)
    table: dict[str, Any] = {
        "count": n,
        "z_datum": "landing" if ground else "world",
        "initial_positions": _r(flat if ground else first),
        "offsets": _r(plan.offsets),
    }
    if plan.switches:
        table["offset_switch"] = plan.switches
    return table, ground


def _world_start(vehicles: dict[str, Any]) -> NDArray[np.float64]:
    """(n, 3) start positions in the world frame (m), for the box checks."""
    start = np.asarray(vehicles["initial_positions"], dtype=float)
    if vehicles["z_datum"] == "landing":
        start[:, 2] += LANDING_HEIGHT
    return start


def _obstacles(
    rng: np.random.Generator,
    ranges: Ranges,
    formation: Formation,
    start: NDArray[np.float64],
    radius: float,
    rest: float,
    mpc: dict[str, Any],
) -> list[dict[str, Any]]:
    """Boxes on the targets' paths. A static box stays clear of every start and of every
    target of the last ``hold_end`` s by the protection ``radius`` plus the clearance
    ``rest`` a resting plan keeps (:func:`~mjformation.mpc.config.rest_clearance`), so each
    can be a committed plan's rest point; a moving one keeps its whole path inside the
    arena clear of every start and of the targets of the last ``hold_end`` s from then on (the
    premise of the safety argument for moving boxes, docs/safety.md). Each failed try shrinks
    the next one by 5 %, and a box that fails 50 times is left out (``n_boxes`` counts the
    boxes placed)."""
    o, T, hold = ranges.obstacles, ranges.duration, ranges.reference.hold_end
    n = formation.n_vehicles
    times = np.arange(0.0, T + 1e-9, 0.05)
    targets = formation.targets(times)  # (n, K, 3)
    window = min(START_WINDOW, 0.2 * T)
    late = times >= T - hold
    arena = (np.asarray(mpc["r_min"], float), np.asarray(mpc["r_max"], float))
    tau_range = (
        min(window + 0.5, 0.3 * T),
        max(min(window + 0.5, 0.3 * T), T - hold - min(0.5, 0.1 * T)),
    )
    boxes: list[dict[str, Any]] = []
    for k in range(int(rng.integers(o.count[0], o.count[1] + 1))):
        for attempt in range(50):
            i, tau = int(rng.integers(n)), rng.uniform(*tau_range)
            anchor = formation.target(i, [tau])[0] + rng.normal(0.0, o.scatter, 3)
            half = 0.5 * rng.uniform(*o.size, 3) * 0.95**attempt  # crowded: smaller boxes
            moving = rng.uniform() < o.p_moving
            azimuth, speed = rng.uniform(0.0, 2.0 * math.pi), rng.uniform(*o.speed)
            velocity = np.array(_r([speed * math.cos(azimuth), speed * math.sin(azimuth), 0.0]))
            velocity = velocity if moving else np.zeros(3)
            lower = np.array(_r(anchor - half - velocity * tau))
            upper = np.array(_r(anchor + half - velocity * tau))
            if moving:
                box = Box(f"box{k}", lower, upper, velocity)
                margin = radius + o.clear_path
                if (
                    box.path_holds(start, 0.0, *arena, SWEEP_STEP, margin).any()
                    or box.path_holds(
                        targets[:, late].reshape(-1, 3), T - hold, *arena, SWEEP_STEP, margin
                    ).any()
                ):
                    continue
            elif _hits(start[:, None, :], lower, upper, radius + rest + o.clear_start) or _hits(
                targets[:, late], lower, upper, radius + rest + o.clear_end
            ):
                continue
            table = {"name": f"box{k}", "lower": lower.tolist(), "upper": upper.tolist()}
            boxes.append(table | ({"velocity": velocity.tolist()} if moving else {}))
            break
    return boxes


def _hits(
    points: NDArray[np.float64],
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    margin: float,
) -> bool:
    """Any point (..., K, 3) strictly inside its time's box ``[lower, upper]`` (K, 3) + margin."""
    inside = np.all((points > lower - margin) & (points < upper + margin), axis=-1)
    return bool(np.any(inside))


def _disturbances(
    rng: np.random.Generator, ranges: Ranges, n: int
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Gusts on every vehicle and a sustained horizontal push on some (all draws always made)."""
    d, T = ranges.disturbances, ranges.duration
    gusts = rng.uniform() < d.p_gusts
    gust = {
        "type": "gusts",
        "max_force": rng.uniform(*d.gust_max_force),
        "mean_interval": rng.uniform(*d.gust_mean_interval),
        "gust_duration": rng.uniform(*d.gust_duration),
    }
    push = rng.uniform() < d.p_push
    pushed = sorted(int(v) for v in rng.choice(n, int(rng.integers(1, n + 1)), replace=False))
    azimuth, magnitude = rng.uniform(0.0, 2.0 * math.pi), rng.uniform(*d.push_force)
    begin = rng.uniform(0.0, 0.5 * T)
    step = {
        "type": "step",
        "vehicles": pushed,
        "force": [magnitude * math.cos(azimuth), magnitude * math.sin(azimuth), 0.0],
        "start": begin,
        "end": begin + rng.uniform(*d.push_length),
    }
    tables = [t for t, on in ((gust, gusts), (step, push)) if on]
    labels = {
        "gust_max_force_n": gust["max_force"] if gusts else 0.0,
        "push_force_n": magnitude if push else 0.0,
        "pushed_vehicles": len(pushed) if push else 0,
    }
    return _r(tables), labels


def _faults(
    rng_f: np.random.Generator,
    rng_s: np.random.Generator,
    ranges: Ranges,
    n: int,
    data: dict[str, Any],
) -> dict[str, Any]:
    """A degraded rotor and sensor noise, added to ``data`` when their switches are on."""
    vehicle, rotor = int(rng_f.integers(n)), int(rng_f.integers(4))
    scale = round(rng_f.uniform(*ranges.rotor_faults.thrust_scale), _DIGITS)
    noise_p = round(rng_s.uniform(*ranges.sensors.position_noise), _DIGITS)
    noise_v = round(rng_s.uniform(*ranges.sensors.velocity_noise), _DIGITS)
    labels = {"rotor_fault_scale": 1.0, "position_noise_m": 0.0, "velocity_noise_mps": 0.0}
    if ranges.rotor_faults.enabled:
        data["rotor_faults"] = [{"vehicle": vehicle, "rotor": rotor, "thrust_scale": scale}]
        labels["rotor_fault_scale"] = scale
    if ranges.sensors.enabled:
        data["sensors"] = {"position_noise": noise_p, "velocity_noise": noise_v}
        labels |= {"position_noise_m": noise_p, "velocity_noise_mps": noise_v}
    return labels
