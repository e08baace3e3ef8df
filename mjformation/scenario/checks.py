"""Rules across the fields of a scenario, and the bounds on what a run costs.

Each function raises :class:`~mjformation.errors.FieldError` whose field is the TOML path;
``Scenario`` adds the file. Rules of a single domain type live in that type. What is allowed
but cannot work as written is a :class:`ScenarioWarning` naming the field.
"""

from __future__ import annotations

import math
import warnings
from typing import TYPE_CHECKING

import numpy as np

from mjformation import disturbances, world
from mjformation.comms import CommsError
from mjformation.errors import FieldError
from mjformation.mpc.commitment import CommitSchedule
from mjformation.mpc.config import rest_clearance, rest_gaps
from mjformation.mpc.model import PredictionModel
from mjformation.outcome import TILT_TOLERANCE_DEG
from mjformation.scenario import limits

NODE_SOLVERS = ("auto", "daqp", "osqp")


class ScenarioWarning(UserWarning):
    """A scenario that validates but cannot do what it asks (the message names the field,
    the figure and the fix)."""


if TYPE_CHECKING:
    from mjformation.config import Scenario


def _vec(values: np.ndarray) -> str:
    """A vector for a message, 6 significant digits (no overflow for huge values)."""
    return "[" + ", ".join(f"{v:.6g}" for v in values) + "]"


def _number(value: object, field: str, allowed: str, low: float = 0.0) -> float:
    """``value`` as a finite float > ``low``."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise FieldError(field, f"got {value!r}", allowed)
    if not (math.isfinite(value) and value > low):
        raise FieldError(field, f"got {value}", allowed)
    return float(value)


def check_timing(s: Scenario) -> None:
    """Control period, physics step, duration, settle time and seed; the run's size."""
    period = s.control_period  # MPCConfig checks Ts > 0
    if period < limits.MIN_CONTROL_PERIOD:
        raise FieldError(
            "control_period",
            f"got {period} s",
            f">= {limits.MIN_CONTROL_PERIOD} s ({limits.CONTROL_PERIOD_REASON})",
        )
    step = _number(s.physics_step, "physics_step", "a number > 0 (s)")
    if not period / step <= limits.MAX_STEPS_PER_PERIOD + 0.5:  # before rounding the ratio
        raise FieldError(
            "physics_step",
            f"{period / step:.3g} physics steps per control period",
            f"at most {limits.MAX_STEPS_PER_PERIOD}, physics_step >= "
            f"{period / limits.MAX_STEPS_PER_PERIOD:.3g} s (each step runs every vehicle's "
            "attitude loop)",
        )
    try:
        world.steps_per_period(step, period)
    except world.TimingError as exc:
        raise FieldError("physics_step", str(exc), "control_period / k for a whole k") from exc
    duration = _number(s.duration, "duration", f">= control_period = {period} s")
    if duration < period:
        raise FieldError("duration", f"got {duration} s", f">= control_period = {period} s")
    vehicle_periods = s.n_vehicles * duration / period
    if vehicle_periods > limits.MAX_VEHICLE_PERIODS:
        longest = limits.MAX_VEHICLE_PERIODS * period / s.n_vehicles
        raise FieldError(
            "duration",
            f"{duration} s x {s.n_vehicles} vehicles at control_period {period} s "
            f"= {vehicle_periods:.3g} vehicle periods",
            f"<= {longest:.6g} s ({limits.LOG_REASON})",
        )
    settle = _number(s.settle_s, "settle_s", "a number >= 0 (s)", low=-math.inf)
    if settle < 0.0:
        raise FieldError("settle_s", f"got {settle}", "a number >= 0 (s)")
    if isinstance(s.seed, bool) or not isinstance(s.seed, int) or s.seed < 0:
        raise FieldError("seed", f"got {s.seed!r}", "an integer >= 0")
    if s.integrator is not None and s.integrator not in world.INTEGRATORS:
        raise FieldError("integrator", f"got {s.integrator!r}", f"one of {list(world.INTEGRATORS)}")


def check_indices(s: Scenario) -> None:
    """Vehicle indices of the disturbances and faults, pulse count, the message bus."""
    n = s.n_vehicles
    for k, dist in enumerate(s.disturbances):
        if any(v >= n for v in dist.vehicles):
            raise FieldError(
                f"disturbances[{k}].vehicles",
                f"got {list(dist.vehicles)}",
                f"indices in 0..{n - 1}",
            )
    pulses = disturbances.max_pulses(s.disturbances, s.duration)
    if pulses > disturbances.MAX_PULSES:
        raise FieldError(
            "disturbances",
            f"up to {pulses} force pulses over {s.duration} s",
            f"at most {disturbances.MAX_PULSES} (every pulse is weighed at each physics step): "
            "longer gust_duration, fewer vehicles or a shorter start..end",
        )
    seen: dict[tuple[int, int], int] = {}
    for k, fault in enumerate(s.rotor_faults):
        if fault.vehicle >= n:
            raise FieldError(f"rotor_faults[{k}].vehicle", f"got {fault.vehicle}", f"0..{n - 1}")
        first = seen.setdefault((fault.vehicle, fault.rotor), k)
        if first != k:
            raise FieldError(
                f"rotor_faults[{k}]",
                f"vehicle {fault.vehicle} rotor {fault.rotor} is already rotor_faults[{first}]",
                "one fault per (vehicle, rotor): the scales would multiply past the 0.5 bound",
            )
    try:
        s.message_bus()
    except CommsError as exc:
        raise FieldError(f"comms.{exc.field}", str(exc), exc.allowed) from exc
    heard = s.neighbours()
    for i in range(n):
        for j in range(i + 1, n):
            if not (j in heard[i] and i in heard[j]):
                warnings.warn(
                    ScenarioWarning(
                        f"comms.neighbours: vehicles {i} and {j} do not hear each other both "
                        f"ways ({i} hears {j}: {j in heard[i]}, {j} hears {i}: "
                        f"{i in heard[j]}): only a pair that does is kept apart (the "
                        "separation rule, docs/safety.md), so nothing stops these two from "
                        "colliding; list each in the other's neighbours"
                    ),
                    stacklevel=2,
                )
    c = s.comms
    try:  # the schedule's own rule, once the bus (delay, loss) is known to be valid
        CommitSchedule.for_bus(n, c.delay_periods, c.loss_probability, c.slot_margin)
    except ValueError as exc:
        raise FieldError(
            "comms.slot_margin",
            str(exc),
            "an integer >= 0 (periods between commit slots beyond the bus latency)",
        ) from exc


_WEIGHTS = "weights whose cost Hessian eta G'G + rho I is finite (overflows; scale both down)"


def check_disturbance_forces(s: Scenario) -> None:
    """Each disturbance's force (a gust's peak) within a push's bound."""
    bound = limits.MAX_PUSH_THRUST_RATIO * limits.rotors_total_thrust()
    for k, dist in enumerate(s.disturbances):
        key, force = (
            ("max_force", dist.max_force)
            if isinstance(dist, disturbances.Gusts)
            else ("force", float(np.linalg.norm(dist.force)))
        )
        if not force <= bound:
            raise FieldError(
                f"disturbances[{k}].{key}",
                f"{force:.6g} N in magnitude",
                f"<= {bound:g} N, as for a push: {limits.PUSH_REASON}",
            )


def check_mpc_size(s: Scenario) -> None:
    """Horizon, pyramid and thrust limit against what they cost and what the rotors give."""
    c = s.mpc
    if c.N * c.M > limits.MAX_HORIZON_PRODUCT:
        raise FieldError(
            "mpc.N",
            f"N M = {c.N} x {c.M} = {c.N * c.M}",
            f"N M <= {limits.MAX_HORIZON_PRODUCT} (the prediction matrix is 3N x 3M)",
        )
    if c.pyramid_faces > limits.MAX_PYRAMID_FACES:
        raise FieldError(
            "mpc.pyramid_faces",
            f"got {c.pyramid_faces}",
            f"3..{limits.MAX_PYRAMID_FACES} (thrust loss 1 - cos(pi/K) is 0.12 % at 64)",
        )
    G = PredictionModel.build(c.Ts, c.N, c.M).G
    with np.errstate(over="ignore", invalid="ignore"):
        hessian = c.eta * G.T @ G + c.rho * np.eye(3 * c.M)
    if not np.all(np.isfinite(hessian)):
        raise FieldError("mpc.eta", f"eta = {c.eta}, rho = {c.rho}", _WEIGHTS)
    eig = np.linalg.eigvalsh(hessian)
    condition = math.inf if eig[0] <= 0.0 else float(eig[-1] / eig[0])
    if condition > limits.MAX_HESSIAN_CONDITION:
        raise FieldError(
            "mpc.N",
            f"N = {c.N}: the cost Hessian eta G'G + rho I has condition number {condition:.3g}",
            f"<= {limits.MAX_HESSIAN_CONDITION:.0e}; lower N, raise rho or shorten "
            "control_period (it grows like N^5 Ts^4)",
        )
    with np.errstate(over="ignore"):
        extent = float(np.min(np.subtract(c.r_max, c.r_min)))
    if c.max_speed * c.Ts > extent:
        raise FieldError(
            "mpc.max_speed",
            f"{c.max_speed} m/s x control_period {c.Ts} s = {c.max_speed * c.Ts:.3g} m",
            f"<= {extent / c.Ts:.6g} m/s: the corner-cutting margins grow with max_speed x Ts "
            f"and beyond the arena's smallest side ({extent:.6g} m) no plan is feasible",
        )
    if c.node_solver not in NODE_SOLVERS:  # MPCConfig does not check it (yet)
        raise FieldError(
            "solver.node_solver", f"got {c.node_solver!r}", f"one of {list(NODE_SOLVERS)}"
        )
    radius = limits.vehicle_radius()
    if c.protection_radius < radius:
        raise FieldError(
            "vehicles.protection_radius",
            f"{c.protection_radius} m is less than the vehicle's own radius, {radius:.4f} m "
            "(its collision geometry round the CoM, quadrotor.xml)",
            f">= {radius:.4f} m: the rules keep the CoM that far from a box and D apart, which "
            "keeps the geometry clear only when it holds the vehicle (docs/safety.md)",
        )
    total = limits.rotors_total_thrust()
    if c.thrust_max > total:
        raise FieldError(
            "mpc.thrust_max",
            f"{c.thrust_max} N is more than the rotors give: {limits.rotor_count()} x "
            f"{total / limits.rotor_count():g} N = {total:g} N (quadrotor.xml ctrlrange)",
            f"<= {total:g} N",
        )


def check_obstacles(s: Scenario) -> None:
    """Box names MJCF takes, box corners of a finite size, box speeds one period can follow,
    and a moving box's path in at most
    :data:`~mjformation.scenario.limits.MAX_SWEEP_SEGMENTS` segments."""
    c = s.mpc
    with np.errstate(over="ignore"):
        extent = float(np.min(np.subtract(c.r_max, c.r_min)))
    for k, box in enumerate(s.obstacles):
        if not box.name or "/" in box.name or box.name in limits.scene_names():
            raise FieldError(
                f"obstacles[{k}].name",
                f"got {box.name!r}",
                "a non-empty name without '/' that the scene does not use "
                f"({', '.join(sorted(limits.scene_names()))}): it names the box's MJCF geom",
            )
        for name, corner in (("lower", box.lower), ("upper", box.upper)):
            if np.max(np.abs(corner)) > limits.MAX_COORDINATE:
                raise FieldError(
                    f"obstacles[{k}].{name}",
                    f"got {_vec(corner)}",
                    f"|coordinates| <= {limits.MAX_COORDINATE:g} m: {limits.COORDINATE_REASON}",
                )
        with np.errstate(over="ignore"):
            speed = float(np.linalg.norm(box.velocity))
        if speed * c.Ts > extent:
            raise FieldError(
                f"obstacles[{k}].velocity",
                f"|velocity| {speed:.6g} m/s x control_period {c.Ts} s = {speed * c.Ts:.3g} m",
                f"<= {extent / c.Ts:.6g} m/s: beyond the arena's smallest side ({extent:.6g} m) "
                "per period the box crosses it between two plans",
            )
        segments = box.sweep_segments(0.0, np.array(c.r_min), np.array(c.r_max), c.sweep_step)
        if segments > limits.MAX_SWEEP_SEGMENTS:
            raise FieldError(
                "mpc.sweep_step",
                f"{c.sweep_step} m cuts obstacles[{k}]'s path until it leaves the arena into "
                f"{segments} segments",
                f"a longer step or a box that leaves the arena sooner: {limits.SWEEP_REASON}",
            )


def check_start(s: Scenario) -> None:
    """Initial positions inside the arena, outside the inflated obstacles and each other."""
    positions = s.initial_positions()
    d = np.array(s.mpc.safety_distance)
    r_min, r_max = np.array(s.mpc.r_min), np.array(s.mpc.r_max)
    radius = s.mpc.protection_radius
    m = s.mpc
    at_rest = rest_gaps(d, m.promise_radius, m.max_speed, m.Ts, m.constraint_stride)
    for i, p in enumerate(positions):
        path = f"vehicles.initial_positions[{i}]"
        if np.any(p[:2] < r_min[:2]) or np.any(p[:2] > r_max[:2]) or p[2] > r_max[2]:
            raise FieldError(
                path,
                f"CoM {_vec(p)} m is outside the arena",
                f"x, y within mpc.r_min..mpc.r_max {r_min[:2].tolist()}..{r_max[:2].tolist()}, "
                f"z <= {r_max[2]} (z may be below r_min for take-off)",
            )
        for box in s.obstacles:
            inflated = box.inflated(radius)
            if np.all(p > inflated.lower) and np.all(p < inflated.upper):
                raise FieldError(
                    path,
                    f"CoM {_vec(p)} m starts inside obstacle {box.name!r} "
                    f"inflated by protection_radius {radius} m",
                    f"a position outside [{_vec(inflated.lower)}, {_vec(inflated.upper)}]",
                )
            moving = np.any(box.velocity != 0.0)
            if moving and box.path_holds(p[None, :], 0.0, r_min, r_max, m.sweep_step, radius)[0]:
                warnings.warn(
                    ScenarioWarning(
                        f"{path}: CoM {_vec(p)} m starts in moving obstacle {box.name!r}'s "
                        f"path (inflated by protection_radius {radius} m): the safety "
                        "argument assumes no vehicle does (docs/safety.md); the vehicle is "
                        "safe only if its first commit leaves the path before the box "
                        "arrives (a wall across the arena hit every vehicle)"
                    ),
                    stacklevel=2,
                )
        for j in range(i):
            gap = np.abs(p - positions[j])
            if np.all(gap < d):
                raise FieldError(
                    path,
                    f"vehicles {j} and {i} start {_vec(gap)} m apart per axis, "
                    "inside each other's safety box",
                    f"separation >= mpc.safety_distance {d.tolist()} m on at least one axis",
                )
            if np.all(gap < at_rest):
                warnings.warn(
                    ScenarioWarning(
                        f"{path}: vehicles {j} and {i} start {_vec(gap)} m apart per axis, under "
                        f"the {_vec(at_rest)} m that two plans at rest are kept apart (D + 2 "
                        "promise + max_speed x constraint_stride x Ts, docs/safety.md): their "
                        "commits may find no plan and neither take off (0.70 m apart on the "
                        "ground, none did); "
                        "start them that far apart on one axis"
                    ),
                    stacklevel=2,
                )


_FORMATION_PATHS = {"offsets": "vehicles.offsets", "switches": "vehicles.offset_switch"}
"""TOML path of the ``Formation`` fields."""


def check_formation(s: Scenario) -> None:
    """Offsets apart by the safety distance in every formation; targets inside the arena."""
    try:
        formation = s.formation()
    except FieldError as exc:
        head, bracket, rest = exc.field.partition("[")
        path = _FORMATION_PATHS.get(head, "vehicles") + bracket + rest
        raise FieldError(path, str(exc), exc.allowed) from exc
    d = np.array(s.mpc.safety_distance)
    m = s.mpc
    at_rest = rest_gaps(d, m.promise_radius, m.max_speed, m.Ts, m.constraint_stride)
    for k, offsets in enumerate(formation.offset_sets()):
        base = "vehicles.offsets" if k == 0 else f"vehicles.offset_switch[{k - 1}].offsets"
        rho = np.array(offsets)
        for i in range(len(rho)):
            for j in range(i):
                gap = np.abs(rho[i] - rho[j])
                if np.all(gap < d):
                    raise FieldError(
                        f"{base}[{i}]",
                        f"offsets of vehicles {j} and {i} are {_vec(gap)} m apart per axis",
                        f"separation >= mpc.safety_distance {d.tolist()} m on at least one axis",
                    )
                if np.all(gap < at_rest):
                    warnings.warn(
                        ScenarioWarning(
                            f"{base}[{i}]: offsets of vehicles {j} and {i} are {_vec(gap)} m "
                            f"apart per axis, under the {_vec(at_rest)} m that two plans at rest "
                            "are kept apart (D + 2 promise + max_speed x constraint_stride x Ts, "
                            "docs/safety.md): both cannot hold their targets; space them that "
                            "far on one axis"
                        ),
                        stacklevel=2,
                    )
    r_min, r_max = np.array(s.mpc.r_min), np.array(s.mpc.r_max)
    times = np.arange(s.control_steps + 1) * s.control_period
    for i in range(s.n_vehicles):
        target = formation.target(i, times)
        outside = ~np.all((target >= r_min) & (target <= r_max), axis=1)  # NaN: outside
        if np.any(outside):
            k = int(np.argmax(outside))
            raise FieldError(
                "reference",
                f"vehicle {i}'s target {_vec(target[k])} m at "
                f"t = {times[k]:.2f} s leaves the arena",
                f"targets within mpc.r_min {r_min.tolist()} .. mpc.r_max {r_max.tolist()} "
                "(move the reference, the offsets, or the arena)",
            )


def check_rest_points(s: Scenario) -> None:
    """Warn of starts and final targets nearer a static box (largest per-axis gap) than the
    protection radius plus :func:`~mjformation.mpc.config.rest_clearance`: no committed
    plan can rest there, so the vehicle never commits (a start) or never holds it."""
    m = s.mpc
    extra = rest_clearance(
        m.promise_radius, m.max_speed, m.Ts, m.constraint_stride, m.obstacle_tightening
    )
    clearance = m.protection_radius + extra
    formation = s.formation()
    points = {
        "start": (np.asarray(s.initial_positions(), dtype=float), "vehicles.initial_positions"),
        "final target": (
            np.array([formation.target(i, [s.duration])[0] for i in range(s.n_vehicles)]),
            "vehicles.offsets",
        ),
    }
    for box in s.obstacles:
        if np.any(box.velocity):
            continue
        for what, (positions, field) in points.items():
            gaps = np.max(np.maximum(box.lower - positions, positions - box.upper), axis=1)
            for i in np.flatnonzero(gaps < clearance):
                warnings.warn(
                    ScenarioWarning(
                        f"{field}[{i}]: vehicle {i}'s {what} {_vec(positions[i])} m is "
                        f"{max(0.0, float(gaps[i])):.3f} m from static obstacle {box.name!r} "
                        f"(largest per-axis gap), inside the {clearance:.3f} m a resting plan "
                        f"keeps from it (protection_radius {m.protection_radius:g} m + "
                        f"{extra:.3f} m: promise, max_speed x constraint_stride x Ts / 2 "
                        "and obstacle_tightening, mpc.config.rest_clearance): no committed plan "
                        f"can rest there; move it or the box {clearance:.3f} m apart on one axis"
                    ),
                    stacklevel=2,
                )


def check_floor(s: Scenario) -> None:
    """Warn of an arena bottom (``mpc.r_min`` z) from which a flying vehicle can touch the
    floor: a plan may rest at the bottom, the true CoM is within the promise below it, and at
    the realized tilt limit the collision geometry reaches
    :func:`mjformation.world.depth_below_com` below the CoM. Take-off and landing start below
    the bottom and are exempt (the arena rule only keeps them from going further down)."""
    m = s.mpc
    tilt = m.tilt_max_deg + TILT_TOLERANCE_DEG
    depth = world.depth_below_com(tilt)
    needed = depth + m.promise_radius
    if float(m.r_min[2]) < needed:
        warnings.warn(
            ScenarioWarning(
                f"mpc.r_min: the arena's bottom z = {float(m.r_min[2]):g} m lets a flying "
                f"vehicle touch the floor: a plan may rest there, the CoM is within the "
                f"{m.promise_radius:.3f} m promise below it, and tilted {tilt:g} deg (the "
                f"realized limit) the vehicle reaches {depth:.3f} m below "
                f"its CoM; raise r_min z to at least {needed:.3f} m"
            ),
            stacklevel=2,
        )


def check_scenario(s: Scenario) -> None:
    """Every cross-field rule, cheapest and most basic first."""
    check_timing(s)
    check_indices(s)
    check_disturbance_forces(s)
    check_mpc_size(s)
    check_obstacles(s)
    with np.errstate(over="ignore", invalid="ignore"):  # huge coordinates: inf, NaN
        check_start(s)
        check_formation(s)
        check_rest_points(s)
        check_floor(s)
