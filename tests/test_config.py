"""Scenario files: the built-in scenarios hold the paper's numbers; bad files are rejected
before anything runs, with an error naming the file, the field and the allowed values."""

import dataclasses
import re
import warnings
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mjformation.config import (
    SCENARIO_DIR,
    CommsSettings,
    RotorFault,
    ScenarioError,
    SensorSettings,
    VideoSettings,
    builtin_scenarios,
    load_scenario,
)
from mjformation.errors import FieldError
from mjformation.formation import Hover, Spiral
from mjformation.mpc import MPCConfig
from mjformation.scenario import limits
from mjformation.scenario.checks import ScenarioWarning
from mjformation.world import LANDING_HEIGHT

PAPER = (SCENARIO_DIR / "paper.toml").read_text()
DOCS = Path(__file__).resolve().parents[1] / "docs" / "scenarios.md"


def test_builtins_are_the_listed_scenarios() -> None:
    assert builtin_scenarios() == [
        "corner",
        "eight-obstacle",
        "fast-dodge",
        "four-swap",
        "narrow-gap",
        "obstacle-on-path",
        "overhead-slab",
        "paper",
        "paper-triangle",
        "swap",
    ]
    for name in builtin_scenarios():
        assert load_scenario(name).name == name


def test_paper_holds_the_printed_numbers() -> None:
    s = load_scenario("paper")
    assert s.reference == Spiral(center=(0.0, 0.0), radius=2.0, angular_rate=-0.2, z0=1.0)
    expected = np.array([[0.5, 0.5, 0.0], [-0.5, -0.5, 0.0], [1.5, 1.5, 0.0]])
    expected[:, 2] = LANDING_HEIGHT  # z = 0 in the paper: resting on the floor
    np.testing.assert_allclose(s.initial_positions(), expected, atol=1e-12)
    assert s.vehicles.offsets == ((0, 0, 0), (-1, -1, 0), (1, 1, 0))
    (box,) = s.obstacles
    np.testing.assert_array_equal(box.lower, [1.4, 1.4, 1.4])
    np.testing.assert_array_equal(box.upper, [1.9, 2.5, 2.9])
    assert (s.mpc.N, s.mpc.M, s.mpc.eta, s.mpc.rho) == (70, 5, 1.0, 0.01)
    assert (s.mpc.tilt_max_deg, s.mpc.thrust_min, s.mpc.thrust_max) == (30.0, 2.0, 20.0)
    assert (s.duration, s.control_period, s.control_steps) == (30.0, 0.02, 1500)
    # D >= 2 l per axis, l = arm 0.2 m + propeller 0.1 m (plus margin)
    assert s.mpc.protection_radius >= 0.3
    assert min(s.mpc.safety_distance) >= 2 * s.mpc.protection_radius


def test_paper_triangle_is_equilateral_not_colinear() -> None:
    rho = np.array(load_scenario("paper-triangle").vehicles.offsets)
    sides = [np.linalg.norm(rho[i] - rho[j]) for i, j in ((0, 1), (1, 2), (0, 2))]
    np.testing.assert_allclose(sides, 1.5, atol=1e-5)


def test_obstacle_on_path_blocks_every_vehicle_under_a_sustained_push() -> None:
    s = load_scenario("obstacle-on-path")
    (box,) = s.obstacles
    formation = s.formation()
    times = np.arange(s.control_steps + 1) * s.control_period
    for i in range(s.n_vehicles):
        target = formation.target(i, times)
        inside = np.all((target > box.lower) & (target < box.upper), axis=1)
        assert inside.any(), f"vehicle {i}'s reference misses the box"
        # the target runs >= 0.25 m deep inside the 0.5 m half-width: a real detour
        depth = np.min(box.half_size[:2] - np.abs(target[inside, :2] - box.center[:2]), axis=1)
        assert depth.max() >= 0.25 - 1e-3
    schedule = s.disturbance_schedule()
    np.testing.assert_array_equal(schedule.forces(4.99), np.zeros((3, 3)))
    for t in (5.0, 20.0, s.duration):
        assert np.all(np.linalg.norm(schedule.forces(t), axis=1) >= 1.0)


def test_swap_paths_cross_so_avoidance_is_needed() -> None:
    s = load_scenario("swap")
    assert isinstance(s.reference, Hover)
    formation = s.formation()
    before, after = np.array(s.vehicles.offsets), np.array(s.vehicles.offset_switches[0].offsets)
    assert (after[0, 0], after[1, 0], after[2, 1]) == (before[1, 0], before[0, 0], -before[2, 1])
    times = np.arange(s.control_steps + 1) * s.control_period
    targets = np.array([formation.target(i, times) for i in range(3)])
    d = np.array(s.mpc.safety_distance)
    for i, j in ((0, 1), (0, 2), (1, 2)):
        conflict = np.all(np.abs(targets[i] - targets[j]) < d, axis=1)
        assert conflict.any(), f"the nominal paths of {i} and {j} never conflict"


def test_mpc_config_carries_the_file_and_the_model_mass() -> None:
    s = load_scenario("paper")
    config = s.mpc_config(2, mass=1.1)
    assert isinstance(config, MPCConfig)
    assert (config.Ts, config.N, config.mass, config.protection_radius) == (0.02, 70, 1.1, 0.35)
    assert config.r_min == (-4.0, -4.0, 0.25) and config.safety_distance == (0.7, 0.7, 0.7)
    assert s.mpc_config(0).mass == MPCConfig().mass
    with pytest.raises(IndexError):
        s.mpc_config(3)
    assert s.replace(control_period=0.04, physics_step=0.004).mpc_config(0).Ts == 0.04


def test_mpc_config_and_replace_name_what_they_refuse() -> None:
    """``mpc_config("a")`` raised a bare TypeError, ``replace(foo=1)`` dataclasses' TypeError."""
    s = load_scenario("paper")
    for i in ("a", 1.0, True, None):
        with pytest.raises(IndexError, match=r"vehicle index must be an integer in 0\.\.2"):
            s.mpc_config(i)  # type: ignore[arg-type]
    assert s.mpc_config(np.int64(1)) is s.mpc
    with pytest.raises(
        ScenarioError, match=r"replace: fields \['foo'\]: unknown; allowed: .*'seed'"
    ):
        s.replace(foo=1, seed=2)


def test_replace_revalidates() -> None:
    s = load_scenario("paper")
    short = s.replace(duration=2.0, seed=7, settle_s=1.0)
    assert (short.duration, short.seed, short.control_steps) == (2.0, 7, 100)
    with pytest.raises(ScenarioError, match=r"paper\.toml: duration: .*allowed"):
        s.replace(duration=-1.0)


def test_replace_refuses_fields_of_the_wrong_type() -> None:
    """``replace(vehicles=None)``, ``obstacles=("abc",)`` ... raised AttributeError or
    TypeError from deep in the checks; ``name=3`` passed."""
    s = load_scenario("paper")
    for changes, field in (
        ({"vehicles": None}, "vehicles"),
        ({"mpc": None}, "mpc"),
        ({"sensors": None}, "sensors"),
        ({"obstacles": ("abc",)}, r"obstacles\[0\]"),
        ({"obstacles": None}, "obstacles"),
        ({"disturbances": ("abc",)}, r"disturbances\[0\]"),
        ({"rotor_faults": None}, "rotor_faults"),
        ({"integrator": []}, "integrator"),
        ({"name": 3}, "name"),
    ):
        with pytest.raises(ScenarioError, match=rf"paper\.toml: {field}: got .*; allowed: a "):
            s.replace(**changes)


def test_load_scenario_refuses_what_is_no_name_or_path() -> None:
    """``load_scenario(None)`` / ``(3)`` raised os' ``TypeError: expected str, bytes or
    os.PathLike object``."""
    for value in (None, 3, ["paper"]):
        with pytest.raises(ScenarioError, match=r"name_or_path must be a built-in scenario name"):
            load_scenario(value)  # type: ignore[arg-type]


def test_domain_types_refuse_garbage_built_in_code() -> None:
    """Built in Python (not read from TOML), a NaN start reached the physics, a float rotor or
    vehicle index crashed the world's build, ``relay = "no"`` and ``delay_periods = 1.5``
    passed, a text noise raised TypeError and the same rotor twice multiplied its scale."""
    s = load_scenario("paper")
    with pytest.raises(FieldError, match=r"got \(nan, 0.5, 0.0\)") as info:
        dataclasses.replace(
            s.vehicles, initial_positions=((np.nan, 0.5, 0.0), (-0.5, -0.5, 0.0), (1.5, 1.5, 0.0))
        )
    assert (info.value.field, info.value.allowed) == (
        "initial_positions[0]",
        "[x, y, z]: three finite numbers (m)",
    )
    with pytest.raises(FieldError) as info:
        dataclasses.replace(s.vehicles, offsets=((0.0, 0.0), (1, 1, 0), (2, 2, 0)))
    assert info.value.field == "offsets[0]"
    for vehicle, rotor in ((1.5, 0), (True, 0), (0, 1.5), ("0", 0)):
        with pytest.raises(FieldError):
            RotorFault(vehicle, rotor, 0.7)  # type: ignore[arg-type]
    with pytest.raises(FieldError) as info:
        SensorSettings(position_noise="a")  # type: ignore[arg-type]
    assert info.value.field == "position_noise"
    for key, value in (("fps", 30.5), ("width", "a")):
        with pytest.raises(FieldError) as info:
            VideoSettings(**{key: value})
        assert info.value.field == key
    for comms, field in (
        (CommsSettings(delay_periods=1.5), "delay_periods"),  # type: ignore[arg-type]
        (CommsSettings(relay="no"), "relay"),  # type: ignore[arg-type]
        (CommsSettings(neighbours="abc"), r"neighbours\[0\]"),  # type: ignore[arg-type]
        (CommsSettings(neighbours=5), "neighbours"),  # type: ignore[arg-type]
        (CommsSettings(slot_margin=-1), "slot_margin"),
        (CommsSettings(slot_margin=0.5), "slot_margin"),  # type: ignore[arg-type]
    ):
        with pytest.raises(ScenarioError, match=rf": comms\.{field}: "):
            s.replace(comms=comms)
    twice = (RotorFault(0, 1, 0.7), RotorFault(0, 1, 0.7))
    with pytest.raises(ScenarioError, match=r"rotor_faults\[1\]: vehicle 0 rotor 1 is already"):
        s.replace(rotor_faults=twice)


def test_gusts_are_seeded_horizontal_and_bounded(tmp_path: Path) -> None:
    text = PAPER + (
        '\n[[disturbances]]\ntype = "gusts"\nvehicles = [1]\nmax_force = 2.0\n'
        "mean_interval = 1.0\ngust_duration = 0.5\n"
    )
    s = _load(tmp_path, text)
    a, b, c = s.disturbance_schedule(3), s.disturbance_schedule(3), s.disturbance_schedule(4)
    times = np.arange(0.0, s.duration, 0.01)
    fa = np.array([a.forces(t) for t in times])
    assert np.array_equal(fa, np.array([b.forces(t) for t in times]))
    assert not np.array_equal(fa, np.array([c.forces(t) for t in times]))
    assert np.all(fa[:, [0, 2]] == 0.0) and np.all(fa[:, 1, 2] == 0.0)
    assert np.abs(fa).max() > 0.5 and np.linalg.norm(fa, axis=2).max() <= 2.0 + 1e-12
    assert 10 <= a.vehicle.size <= 40  # ~30 s / (1 s + 0.5 s) gusts


def test_message_bus_follows_the_comms_section(tmp_path: Path) -> None:
    text = PAPER.replace("delay_periods = 0", "delay_periods = 2").replace(
        'neighbours = "all"', "neighbours = [[1], [0, 2], [1]]"
    )
    with pytest.warns(ScenarioWarning, match="vehicles 0 and 2 do not hear each other"):
        bus = _load(tmp_path, text).message_bus()
    assert bus.delay_periods == 2 and bus.neighbours == ((1,), (0, 2), (1,))


# ----------------------------------------------------------------- one test per error kind


def _load(tmp_path: Path, text: str, name: str = "bad.toml"):
    path = tmp_path / name
    path.write_text(text)
    return load_scenario(path)


def _rejects(tmp_path: Path, text: str, field: str, allowed: str) -> str:
    with pytest.raises(ScenarioError) as info:
        _load(tmp_path, text)
    message = str(info.value)
    assert re.match(re.escape(str(tmp_path / "bad.toml")) + ": " + field + ":", message), message
    assert re.search("allowed: .*" + allowed, message), message
    return message


def test_unknown_key_suggests_the_closest(tmp_path: Path) -> None:
    message = _rejects(
        tmp_path, PAPER.replace("tilt_max_deg =", "tilt_max_degs ="), "mpc.tilt_max_degs", "N"
    )
    assert "did you mean 'tilt_max_deg'" in message


def test_wrong_type(tmp_path: Path) -> None:
    _rejects(tmp_path, PAPER.replace("N = 70", 'N = "70"'), "mpc.N", "an integer")


def test_nan(tmp_path: Path) -> None:
    message = _rejects(tmp_path, PAPER.replace("rho = 0.01", "rho = nan"), "mpc.rho", "finite")
    assert "NaN and infinities are not allowed" in message


def test_infinite(tmp_path: Path) -> None:
    text = PAPER.replace("upper = [1.9, 2.5, 2.9]", "upper = [1.9, inf, 2.9]")
    message = _rejects(tmp_path, text, r"obstacles\[0\].upper\[1\]", "finite")
    assert "NaN and infinities are not allowed" in message


def test_negative_size(tmp_path: Path) -> None:
    text = PAPER.replace("upper = [1.9, 2.5, 2.9]", "upper = [1.9, 1.0, 2.9]")
    _rejects(tmp_path, text, r"obstacles\[0\].upper", "upper > lower")


def test_non_positive_period(tmp_path: Path) -> None:
    # MPCConfig holds the period as Ts and checks it; the error is reported at the file's key
    text = PAPER.replace("control_period = 0.02", "control_period = 0.0")
    message = _rejects(tmp_path, text, "control_period", "its Ts is control_period")
    assert "MPCConfig.Ts must be a finite number > 0" in message


def test_physics_step_must_divide_control_period(tmp_path: Path) -> None:
    text = PAPER.replace("physics_step = 0.002", "physics_step = 0.003")
    _rejects(tmp_path, text, "physics_step", "control_period / k")


def test_vehicle_inside_an_inflated_obstacle(tmp_path: Path) -> None:
    # 1 m above the landing height: about 0.3 m under the box, inside its 0.4 m inflation
    text = PAPER.replace("[1.5, 1.5, 0.0]]", "[1.5, 1.5, 1.0]]")
    _rejects(tmp_path, text, r"vehicles.initial_positions\[2\]", "outside")


def test_vehicles_inside_each_other(tmp_path: Path) -> None:
    text = PAPER.replace("[-0.5, -0.5, 0.0]", "[0.9, 0.7, 0.0]")
    _rejects(tmp_path, text, r"vehicles.initial_positions\[1\]", "safety_distance")


def test_offsets_closer_than_the_safety_distance(tmp_path: Path) -> None:
    text = PAPER.replace("[1.0, 1.0, 0.0]]", "[0.5, 0.5, 0.5]]")
    _rejects(tmp_path, text, r"vehicles.offsets\[2\]", "safety_distance")


def test_an_arena_bottom_a_tilted_vehicle_can_touch_the_floor_from_warns(tmp_path: Path) -> None:
    """Tilted 32 deg (the realized limit) the landing legs reach 0.160 m below the CoM, and
    the CoM is within the 0.05 m promise of a plan resting at the bottom: 0.15 m (the
    arena's old bottom) warns and names the height that does not (0.210 m); 0.25 m is quiet."""
    low = PAPER.replace("r_min = [-4.0, -4.0, 0.25]", "r_min = [-4.0, -4.0, 0.15]")
    with pytest.warns(ScenarioWarning, match=r"mpc.r_min: .* 0.15 m .* at least 0.210 m"):
        _load(tmp_path, low)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _load(tmp_path, PAPER, "ok.toml")


def test_offsets_inside_the_rest_separation_warn(tmp_path: Path) -> None:
    """0.8 m apart on x (above D = 0.7 m, below D + 2 tube_radius + max_speed Ts = 0.9 m):
    valid, but both vehicles cannot hold their targets, so the loader says so and where."""
    text = PAPER.replace("[1.0, 1.0, 0.0]]", "[0.8, 0.0, 0.0]]")
    with pytest.warns(ScenarioWarning, match=r"vehicles.offsets\[2\].*\[0.9, 0.9, 0.9\] m"):
        _load(tmp_path, text)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _load(tmp_path, PAPER.replace("[1.0, 1.0, 0.0]]", "[0.95, 0.0, 0.0]]"), "ok.toml")
    # per axis: with D_z = 1.2 m the x axis still needs only 0.9 m
    tall = PAPER.replace("safety_distance = [0.7, 0.7, 0.7]", "safety_distance = [0.7, 0.7, 1.2]")
    assert tall != PAPER
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _load(tmp_path, tall.replace("[1.0, 1.0, 0.0]]", "[0.95, 0.0, 0.0]]"), "tall.toml")


def test_rest_points_inside_the_rest_clearance_of_a_static_box_warn(tmp_path: Path) -> None:
    """0.4 m from the paper's box on x (above the protection radius 0.35 m, below it plus
    tube_radius 0.05 m and the corner margin 0.05 m = 0.45 m): valid, but no committed plan
    can rest there, so the loader names the vehicle, the box, the gap and the clearance; at
    0.46 m, or with the box moving, it is quiet."""
    near = PAPER.replace("[1.5, 1.5, 0.0]]", "[2.3, 1.5, 1.5]]")
    assert near != PAPER
    pattern = (
        r"vehicles.initial_positions\[2\]: vehicle 2's start .* 0.400 m from static obstacle "
        r"'obstacle' .* inside the 0.450 m .* move it or the box 0.450 m apart"
    )
    with pytest.warns(ScenarioWarning, match=pattern):
        _load(tmp_path, near)
    end = load_scenario("paper")
    target = end.formation().target(0, [end.duration])[0]
    box = (
        f'[[obstacles]]\nname = "late"\nlower = {np.add(target, [0.4, -0.2, -0.2]).tolist()}\n'
        f"upper = {np.add(target, [0.9, 0.2, 0.2]).tolist()}\n\n[comms]"
    )
    with pytest.warns(ScenarioWarning, match=r"vehicles.offsets\[0\]: vehicle 0's final target"):
        _load(tmp_path, PAPER.replace("[comms]", box, 1), "target.toml")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _load(tmp_path, PAPER.replace("[1.5, 1.5, 0.0]]", "[2.36, 1.5, 1.5]]"), "ok.toml")
        moving = near.replace(
            "upper = [1.9, 2.5, 2.9]", "upper = [1.9, 2.5, 2.9]\nvelocity = [0, 0, 0.1]"
        )
        assert moving != near
        _load(tmp_path, moving, "moving.toml")


def test_offset_switch_closer_than_the_safety_distance(tmp_path: Path) -> None:
    text = PAPER.replace(
        "[reference]",
        "[[vehicles.offset_switch]]\ntime = 5.0\nduration = 2.0\n"
        "offsets = [[0, 0, 0], [0.3, 0.0, 0.0], [1, 1, 0]]\n\n[reference]",
    )
    _rejects(tmp_path, text, r"vehicles.offset_switch\[0\].offsets\[1\]", "safety_distance")


def test_targets_leaving_the_arena(tmp_path: Path) -> None:
    text = PAPER.replace("r_max = [4.0, 4.0, 12.0]", "r_max = [4.0, 4.0, 8.0]")
    _rejects(tmp_path, text, "reference", "mpc.r_max")


def test_mpc_cross_field_error_names_the_field(tmp_path: Path) -> None:
    # 18 N minimum thrust cannot fit under 20 N x cos(30 deg) = 17.3 N
    text = PAPER.replace("thrust_min = 2.0", "thrust_min = 18.0")
    message = _rejects(tmp_path, text, "mpc.thrust_min", "MPCConfig accepts")
    assert "MPCConfig.thrust_min = 18.0 N must be below" in message


def test_disallowed_choice(tmp_path: Path) -> None:
    _rejects(tmp_path, PAPER.replace('"spiral"', '"circle"'), "reference.type", "'hover'")


def test_count_must_match_positions(tmp_path: Path) -> None:
    _rejects(tmp_path, PAPER.replace("count = 3", "count = 4"), "vehicles.count", "count equal")


def test_neighbour_must_be_another_vehicle(tmp_path: Path) -> None:
    text = PAPER.replace('neighbours = "all"', "neighbours = [[1, 2], [1], [0]]")
    _rejects(tmp_path, text, r"comms.neighbours\[1\]", "other than 1")


def test_unknown_builtin_lists_the_builtins() -> None:
    with pytest.raises(ScenarioError, match=r"no such built-in scenario; allowed: \['corner"):
        load_scenario("papers")


# ----------------------------------------------------------------- docs cover the schema


REFERENCE = PAPER[PAPER.index("[reference]") : PAPER.index("[[obstacles]]")]
SECTIONS = {
    "top level": ("", ""),
    "vehicles": ("vehicles", "[vehicles]"),
    "offset_switch": (
        "vehicles.offset_switch",
        "[[vehicles.offset_switch]]\ntime = 1.0\nduration = 1.0\n"
        "offsets = [[0, 0, 0], [-1, -1, 0], [1, 1, 0]]",
    ),
    "spiral": ("reference", '[reference]\ntype = "spiral"'),
    "line": ("reference", '[reference]\ntype = "line"\nstart = [0, 0, 1]'),
    "hover": ("reference", '[reference]\ntype = "hover"\npoint = [0, 0, 1]'),
    "waypoints": (
        "reference",
        '[reference]\ntype = "waypoints"\npoints = [[0, 0, 1], [0, 0, 2]]\ntimes = [0, 5]',
    ),
    "obstacles": ("obstacles", "[[obstacles]]\nlower = [3, 3, 0]\nupper = [3.5, 3.5, 1]"),
    "constant": ("disturbances", '[[disturbances]]\ntype = "constant"\nforce = [0, 0, 0]'),
    "step": ("disturbances", '[[disturbances]]\ntype = "step"\nforce = [0, 0, 0]\nstart = 1'),
    "gusts": (
        "disturbances",
        '[[disturbances]]\ntype = "gusts"\nmax_force = 1\nmean_interval = 1\ngust_duration = 1',
    ),
    "comms": ("comms", "[comms]"),
    "mpc": ("mpc", "[mpc]"),
    "solver": ("solver", "[solver]"),
    "video": ("video", "[video]"),
    "sensors": ("sensors", "[sensors]"),
    "rotor_faults": (
        "rotor_faults",
        "[[rotor_faults]]\nvehicle = 0\nrotor = 1\nthrust_scale = 0.8",
    ),
}


@pytest.mark.parametrize("section", SECTIONS)
def test_every_key_the_loader_knows_is_documented(tmp_path: Path, section: str) -> None:
    prefix, header = SECTIONS[section]
    if not header:
        text = "zz_unknown = 1\n" + PAPER
    elif prefix == "reference":
        text = PAPER.replace(REFERENCE, header + "\nzz_unknown = 1\n\n")
    elif header in PAPER:
        text = PAPER.replace(header, header + "\nzz_unknown = 1", 1)
    else:
        text = PAPER + "\n" + header + "\nzz_unknown = 1\n"
    with pytest.raises(ScenarioError, match=r"unknown key") as info:
        _load(tmp_path, text)
    keys = re.findall(r"'([^']+)'", str(info.value).split("allowed: keys")[1])
    assert keys
    docs = DOCS.read_text()
    for key in keys:
        dotted = f"{prefix}.{key}" if prefix else key
        assert f"`{dotted}`" in docs, f"{dotted} missing from docs/scenarios.md"


# ----------------------------------------------------------------- extends


FLAT = Path(__file__).resolve().parent / "data" / "flat_scenarios"


def _canon(x: Any) -> Any:
    """A comparable form of a parsed scenario: dataclasses, arrays and floats made exact."""
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return (type(x).__name__, [(f.name, _canon(getattr(x, f.name))) for f in fields(x)])
    if isinstance(x, np.ndarray):
        return ("array", x.dtype.str, x.shape, x.tobytes())
    if isinstance(x, tuple | list):
        return [_canon(v) for v in x]
    if isinstance(x, float):
        return float.hex(x)
    return x


@pytest.mark.parametrize("name", ["paper-triangle", "obstacle-on-path", "swap"])
def test_derived_builtins_parse_as_their_flat_versions(name: str) -> None:
    derived = load_scenario(name)
    assert "extends" in (SCENARIO_DIR / f"{name}.toml").read_text()
    flat = load_scenario(FLAT / f"{name}.toml")  # the file as it was, every key written out
    assert derived.name == flat.name == name
    assert _canon(dataclasses.replace(derived, source=None)) == _canon(
        dataclasses.replace(flat, source=None)
    )


def test_extends_merges_tables_and_replaces_arrays(tmp_path: Path) -> None:
    (tmp_path / "base.toml").write_text(
        'extends = "paper"\nname = "not-inherited"\nseed = 4\n[mpc]\nN = 60\n'
    )
    text = (
        'extends = "base.toml"\nduration = 20.0\n[mpc]\nM = 4\n'
        "[[obstacles]]\nlower = [3, 3, 0]\nupper = [3.5, 3.5, 1]\n"
    )
    s = _load(tmp_path, text, "child.toml")
    paper = load_scenario("paper")
    assert (s.name, s.seed, s.duration) == ("child", 4, 20.0)
    assert (s.mpc.N, s.mpc.M, s.mpc.eta, s.mpc.r_min) == (60, 4, 1.0, paper.mpc.r_min)
    assert [b.name for b in s.obstacles] == ["obstacle0"]  # the base's box is replaced
    assert s.vehicles == paper.vehicles and s.reference == paper.reference


def test_extends_a_different_type_replaces_the_table(tmp_path: Path) -> None:
    text = 'extends = "paper"\n[reference]\ntype = "hover"\npoint = [-1, 0, 2]\n'
    assert _load(tmp_path, text).reference == Hover((-1.0, 0.0, 2.0))


def test_extends_errors(tmp_path: Path) -> None:
    (tmp_path / "a.toml").write_text('extends = "b.toml"\n')
    (tmp_path / "b.toml").write_text('extends = "a.toml"\n')
    with pytest.raises(ScenarioError, match=r"a\.toml extends itself"):
        load_scenario(tmp_path / "a.toml")
    _rejects(tmp_path, "extends = 3\n", "extends", "a built-in name")
    with pytest.raises(ScenarioError, match=r"bad\.toml: extends: .*nope\.toml: no such file"):
        _load(tmp_path, 'extends = "nope.toml"\n')
    with pytest.raises(ScenarioError, match=r"bad\.toml: extends: papers: no such built-in"):
        _load(tmp_path, 'extends = "papers"\n')
    # the merged document is checked as a whole, with the child's file named
    _rejects(tmp_path, 'extends = "paper"\n[mpc]\nNN = 3\n', "mpc.NN", "keys")


# ----------------------------------------------------------------- bounds and bad files


def test_not_utf8_or_binary(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_bytes(PAPER.encode("utf-16"))
    with pytest.raises(ScenarioError, match=r"bad\.toml: not UTF-8 text"):
        load_scenario(path)
    path.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(ScenarioError, match=r"bad\.toml: not UTF-8 text"):
        load_scenario(path)
    path.write_text("duration = 1e\n")
    with pytest.raises(ScenarioError, match=r"bad\.toml: not valid TOML"):
        load_scenario(path)


def test_huge_and_tiny_numbers(tmp_path: Path) -> None:
    for value in ("1e7", "1e308"):
        text = PAPER.replace("duration = 30.0", f"duration = {value}")
        message = _rejects(tmp_path, text, "duration", "one state per control period")
        assert "vehicle periods" in message
    text = PAPER.replace("duration = 30.0", "duration = 1e400")  # TOML reads it as inf
    _rejects(tmp_path, text, "duration", "finite")
    text = PAPER.replace("seed = 0", "seed = 99999999999999999999999")  # beyond int64: fine
    assert _load(tmp_path, text).seed == 99999999999999999999999
    text = PAPER.replace("control_period = 0.02", "control_period = 1e-12").replace(
        "physics_step = 0.002", "physics_step = 1e-13"
    )
    _rejects(tmp_path, text, "control_period", "1000 solves")
    text = PAPER.replace("physics_step = 0.002", "physics_step = 1e-6")
    _rejects(tmp_path, text, "physics_step", "at most 1000, physics_step >= 2e-05 s")


def test_a_box_the_geometry_or_the_miqp_cannot_hold_is_refused(tmp_path: Path) -> None:
    """Found by a hostile probe: corners of 1e308 overflowed the box's size (contacts at t = 0
    beside a clearance of 1 m), a velocity of 1e308 divided by zero, and a sweep step of 1e-9
    m asked for 62 GiB of path segments."""
    box = "upper = [1.9, 2.5, 2.9]"
    assert box in PAPER
    huge = PAPER.replace("lower = [1.4, 1.4, 1.4]", "lower = [-1e308, 1.4, 1.4]")
    _rejects(tmp_path, huge, r"obstacles\[0\]\.lower", "overflow")
    fast = PAPER.replace(box, box + "\nvelocity = [1e308, 0.0, 0.0]")
    _rejects(tmp_path, fast, r"obstacles\[0\]\.velocity", "between two plans")
    slow = PAPER.replace(box, box + "\nvelocity = [0.001, 0.0, 0.0]")
    assert _load(tmp_path, slow).obstacles[0].velocity[0] == 0.001
    tiny = slow.replace("[mpc]", "[mpc]\nsweep_step = 1e-9")
    _rejects(tmp_path, tiny, r"mpc\.sweep_step", "at most 1000")


def test_a_protection_radius_that_does_not_hold_the_vehicle_is_refused(tmp_path: Path) -> None:
    """The rules keep the CoM ``l`` from a box; with ``l`` = 0.1 m and D = 0.2 m (accepted
    before) a vehicle 0.3 m across touched a box with every rule held (clearance -0.013 m)."""
    assert limits.vehicle_radius() == pytest.approx(0.30295, abs=1e-5)
    assert "protection_radius = 0.35" in PAPER
    small = PAPER.replace("protection_radius = 0.35", "protection_radius = 0.30")
    _rejects(tmp_path, small, r"vehicles\.protection_radius", "holds the vehicle")
    held = PAPER.replace("protection_radius = 0.35", "protection_radius = 0.31")
    assert _load(tmp_path, held).mpc.protection_radius == 0.31


def test_starts_closer_than_plans_at_rest_are_warned_of(tmp_path: Path) -> None:
    """Two vehicles 0.70 m apart on the ground (outside D = 0.7, under the 0.9 m kept between
    plans at rest): no commit found a plan and neither took off, loaded without a word."""
    starts = "[[0.5, 0.5, 0.0], [-0.5, -0.5, 0.0], [1.5, 1.5, 0.0]]"
    assert starts in PAPER, "paper's initial positions moved: update this test"
    close = PAPER.replace(starts, "[[0.5, 0.5, 0.0], [-0.201, 0.5, 0.0], [1.5, 1.5, 0.0]]")
    with pytest.warns(ScenarioWarning, match=r"vehicles 0 and 1 start \[0.701, 0, 0\] m apart"):
        _load(tmp_path, close)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _load(tmp_path, PAPER)  # 1 m apart per axis: no warning


def test_a_pair_that_does_not_hear_each_other_is_warned_of(tmp_path: Path) -> None:
    """Only pairs that hear each other both ways are kept apart; with no links two vehicles
    of a swap collided (a hostile probe), reported unsafe but loaded without a word."""
    for graph in ("[[1, 2], [0], [0]]", "[[1, 2], [0, 2], [0]]"):  # none, one way (1 hears 2)
        text = PAPER.replace('neighbours = "all"', f"neighbours = {graph}")
        with pytest.warns(ScenarioWarning, match=r"vehicles 1 and 2 do not hear each") as seen:
            _load(tmp_path, text)
        assert len(seen) == 1  # 0-1 and 0-2 hear each other
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _load(tmp_path, PAPER)


def test_fuzz_findings(tmp_path: Path) -> None:
    # a ratio control_period / physics_step of inf (OverflowError when rounded)
    text = PAPER.replace("physics_step = 0.002", "physics_step = 5e-324")
    _rejects(tmp_path, text, "physics_step", "at most 1000")
    # corner margins max_speed x Ts overflowing in the controller (RuntimeWarning)
    text = PAPER.replace("max_speed = 5.0", "max_speed = 1e308")
    _rejects(tmp_path, text, "mpc.max_speed", "corner-cutting margins")
    _rejects(tmp_path, PAPER.replace("eta = 1.0", "eta = 1e308"), "mpc.eta", "finite")
    text = PAPER.replace("r_min = [-4.0, -4.0, 0.25]", "r_min = [-1e308, -4.0, 0.25]")
    assert (
        _load(tmp_path, text.replace("[4.0, 4.0, 12.0]", "[1e308, 4.0, 12.0]")).mpc.r_max[0]
        == 1e308
    )
    # huge offsets: the targets overflow to inf (a RuntimeWarning in the message): outside
    swap = (SCENARIO_DIR / "swap.toml").read_text()
    start = swap.replace(
        "[[-1.5, 0.0, 0.0], [1.5, 0.1, 0.2]", "[[-1e308, 0.0, 0.0], [1.5, 0.1, 0.2]"
    )
    _rejects(tmp_path, start, "reference", "targets within")


def test_gust_pulse_count_is_bounded_before_drawing(tmp_path: Path) -> None:
    gusts = (
        '\n[[disturbances]]\ntype = "gusts"\nmax_force = 1.0\n'
        "mean_interval = {m}\ngust_duration = {g}\n"
    )
    message = _rejects(
        tmp_path, PAPER + gusts.format(m=1e-9, g=1e-9), "disturbances", "gust_duration"
    )
    assert "force pulses" in message
    # a tiny interval with long gusts is fine: at most 30 s / 0.5 s + 1 gusts per vehicle
    s = _load(tmp_path, PAPER + gusts.format(m=1e-9, g=0.5))
    assert 3 * 55 <= s.disturbance_schedule().vehicle.size <= 3 * 61


def test_mpc_size_bounds(tmp_path: Path) -> None:
    for n, why in (("20000", "lower N"), ("2000", "lower N"), ("1000\nM = 200", "N M <= 100000")):
        _rejects(tmp_path, PAPER.replace("N = 70\nM = 5", f"N = {n}"), "mpc.N", why)
    assert _load(tmp_path, PAPER.replace("N = 70", "N = 500")).mpc.N == 500
    _rejects(
        tmp_path,
        PAPER.replace("pyramid_faces = 8", "pyramid_faces = 1000"),
        "mpc.pyramid_faces",
        "3..64",
    )


def test_thrust_max_beyond_the_rotors(tmp_path: Path) -> None:
    message = _rejects(
        tmp_path,
        PAPER.replace("thrust_max = 20.0", "thrust_max = 1e12"),
        "mpc.thrust_max",
        "<= 32 N",
    )
    assert "1000000000000.0 N is more than the rotors give: 4 x 8 N = 32 N" in message


def test_vehicle_under_the_floor(tmp_path: Path) -> None:
    text = PAPER.replace('z_datum = "landing"', 'z_datum = "world"')
    _rejects(tmp_path, text, r"vehicles.initial_positions\[0\]", f"z >= {LANDING_HEIGHT:.6g} m")
    text = PAPER.replace("[0.5, 0.5, 0.0]", "[0.5, 0.5, -5.0]")
    message = _rejects(tmp_path, text, r"vehicles.initial_positions\[0\]", "z >= 0 m")
    assert "under the floor" in message


def test_video_bounds_and_cameras(tmp_path: Path) -> None:
    cases = (
        ("fps = 30", "fps = 1000000", "video.fps", "1..240"),
        ("fps = 30", "fps = 0", "video.fps", "1..240"),
        ("width = 640", "width = 100000", "video.width", "16..4096"),
        ("width = 640", "width = 641", "video.width", "even"),
        ('camera = "wide"', 'camera = "nope"', "video.camera", "'wide', 'follow'"),
    )
    for old, new, field, allowed in cases:
        _rejects(tmp_path, PAPER.replace(old, new), field, allowed)
    text = PAPER.replace("width = 640", "width = 4096").replace("height = 480", "height = 4096")
    _rejects(tmp_path, text, "video.width", "4096 x 2304")
    text = PAPER.replace("width = 640", "width = 4096").replace("height = 480", "height = 2304")
    assert _load(tmp_path, text).video.width == 4096
    assert _load(tmp_path, PAPER.replace('"wide"', '"follow"')).video.camera == "follow"


def test_overrides_run_the_file_checks() -> None:
    paper = load_scenario("paper")
    # 40 s of the spiral climbs to 13 m, above the arena's 12 m: rejected as in the file
    with pytest.raises(ScenarioError, match=r"paper\.toml: reference: .*leaves the arena"):
        paper.with_overrides(duration=40.0)
    with pytest.raises(ScenarioError, match=r"paper\.toml: duration: .*vehicle periods"):
        paper.with_overrides(duration=1e9)
    with pytest.raises(ScenarioError, match=r"paper\.toml: seed: got -1"):
        paper.with_overrides(seed=-1)
    with pytest.raises(ScenarioError, match=r"unknown; allowed: \['duration'"):
        paper.with_overrides(mass=3.0)
    short = paper.with_overrides(duration=2.0, seed=None)
    assert (short.duration, short.seed, short.settle_s) == (2.0, 0, 10.0)
    assert paper.with_overrides() is paper


# ----------------------------------------------------------------- new sections


def test_sensors_faults_and_solver_settings(tmp_path: Path) -> None:
    text = PAPER.replace(
        "gap_tol = 1e-6", 'gap_tol = 1e-6\nnode_solver = "daqp"\ncompute_budget = 0.01'
    ) + (
        "\n[sensors]\nposition_noise = 0.01\nvelocity_noise = 0.05\n"
        "\n[[rotor_faults]]\nvehicle = 2\nrotor = 3\nthrust_scale = 0.7\n"
    )
    s = _load(tmp_path, text)
    assert s.sensors == SensorSettings(0.01, 0.05)
    assert s.rotor_faults == (RotorFault(2, 3, 0.7),)
    assert (s.mpc.node_solver, s.mpc.compute_budget, s.mpc.deterministic) == ("daqp", 0.01, True)
    assert s.mpc.budget == 0.01
    paper = load_scenario("paper")
    assert paper.sensors == SensorSettings() and paper.rotor_faults == ()
    assert (paper.mpc.node_solver, paper.mpc.deterministic, paper.mpc.compute_budget) == (
        "auto",
        True,
        None,
    )
    assert paper.mpc.budget == paper.control_period


@pytest.mark.parametrize(
    ("extra", "field", "allowed"),
    [
        ("[sensors]\nposition_noise = 0.2", "sensors.position_noise", r"\[0, 0.1\]"),
        ("[sensors]\nvelocity_noise = -0.1", "sensors.velocity_noise", r"\[0, 0.1\]"),
        ("[sensors]\nvelocity_noise = 0.5", "sensors.velocity_noise", r"tube QP can follow"),
        (
            "[[rotor_faults]]\nvehicle = 3\nrotor = 0\nthrust_scale = 0.9",
            r"rotor_faults\[0\].vehicle",
            "0..2",
        ),
        (
            "[[rotor_faults]]\nvehicle = 0\nrotor = 4\nthrust_scale = 0.9",
            r"rotor_faults\[0\].rotor",
            "0..3",
        ),
        (
            "[[rotor_faults]]\nvehicle = 0\nrotor = 1\nthrust_scale = 0.4",
            r"rotor_faults\[0\].thrust_scale",
            r"\[0.5, 1\]",
        ),
        (
            "[[rotor_faults]]\nvehicle = 0\nrotor = 1\nthrust_scale = 0.9\n"
            "[[rotor_faults]]\nvehicle = 0\nrotor = 1\nthrust_scale = 0.8",
            r"rotor_faults\[1\].rotor",
            "one entry per rotor",
        ),
    ],
)
def test_new_sections_reject_bad_values(
    tmp_path: Path, extra: str, field: str, allowed: str
) -> None:
    _rejects(tmp_path, PAPER + "\n" + extra + "\n", field, allowed)


def test_solver_settings_reject_bad_values(tmp_path: Path) -> None:
    def solver(extra: str) -> str:
        return PAPER.replace("gap_tol = 1e-6", "gap_tol = 1e-6\n" + extra)

    _rejects(tmp_path, solver('node_solver = "gurobi"'), "solver.node_solver", "'daqp'")
    message = _rejects(
        tmp_path, solver("compute_budget = 0.0"), "solver.compute_budget", "solver.compute_budget"
    )
    assert "MPCConfig.compute_budget must be > 0" in message
    _rejects(tmp_path, solver("deterministic = 1"), "solver.deterministic", "true or false")
    assert not _load(tmp_path, solver("deterministic = false")).mpc.deterministic


def test_domain_errors_are_reported_at_their_toml_path(tmp_path: Path) -> None:
    """Rules of Formation, OffsetSwitch, Waypoints and Box, raised by those types."""
    switch = "[[vehicles.offset_switch]]\ntime = {t}\nduration = 2.0\noffsets = {o}\n\n"
    rho = "[[0, 0, 0], [-1, -1, 0], [1, 1, 0]]"
    two = switch.format(t=5.0, o=rho) + switch.format(t=6.0, o=rho)
    message = _rejects(
        tmp_path,
        PAPER.replace("[reference]", two + "[reference]"),
        r"vehicles.offset_switch\[1\].time",
        r">= 7.0 s \(time order, no overlap\)",
    )
    assert "Formation switch 1 starts at 6.0 s" in message
    text = PAPER.replace("[reference]", switch.format(t=-1.0, o=rho) + "[reference]")
    _rejects(tmp_path, text, r"vehicles.offset_switch\[0\].time", ">= 0")
    waypoints = (
        '[reference]\ntype = "waypoints"\npoints = [[0, 0, 1], [0, 0, 2]]\ntimes = [5, 5]\n\n'
    )
    _rejects(
        tmp_path, PAPER.replace(REFERENCE, waypoints), "reference.times", "strictly increasing"
    )
    _rejects(tmp_path, PAPER.replace("radius = 2.0", "radius = 0.0"), "reference.radius", "> 0")


def test_comms_rules_are_the_message_bus_own(tmp_path: Path) -> None:
    text = PAPER.replace("loss_probability = 0.0", "loss_probability = 1.0")
    message = _rejects(tmp_path, text, "comms.loss_probability", r"\[0, 1\)")
    assert "loss_probability must lie in [0, 1), got 1.0" in message
    text = PAPER.replace("delay_periods = 0", "delay_periods = -1")
    _rejects(tmp_path, text, "comms.delay_periods", "an integer >= 0")
    text = PAPER.replace('neighbours = "all"', "neighbours = [[1], [0]]")
    _rejects(tmp_path, text, "comms.neighbours", "3 arrays")
    text = PAPER.replace('neighbours = "all"', 'neighbours = [[1], [0], ["2"]]')
    _rejects(tmp_path, text, r"comms.neighbours\[2\]\[0\]", "an integer")


def test_a_new_mpc_parameter_is_read_and_checked_from_the_file(tmp_path: Path) -> None:
    # mpc.sweep_step was added to MPCConfig and docs/scenarios.md only: the reader takes it.
    s = _load(tmp_path, 'extends = "paper"\n[mpc]\nsweep_step = 0.1\n')
    assert s.mpc.sweep_step == 0.1
    assert load_scenario("paper").mpc.sweep_step == 0.25
    message = _rejects(
        tmp_path, 'extends = "paper"\n[mpc]\nsweep_step = -1.0\n', "mpc.sweep_step", "MPCConfig"
    )
    assert "sweep_step must be a finite number > 0, got -1.0" in message


@pytest.mark.parametrize("name", ["floor", "world", "", "a/b"])
def test_obstacle_names_mjcf_cannot_take(tmp_path: Path, name: str) -> None:
    """Names that loaded and then crashed the world's build: the scene's floor geom and
    world body, an empty name, a '/' (dm_control's namespace separator)."""
    text = PAPER.replace('name = "obstacle"', f'name = "{name}"')
    _rejects(tmp_path, text, r"obstacles\[0\].name", "without '/' that the scene does not use")


@pytest.mark.parametrize(
    ("extra", "field", "allowed"),
    [
        (
            '[[disturbances]]\ntype = "constant"\nforce = [1e4, 0.0, 0.0]',
            r"disturbances\[0\].force",
            "<= 320 N, as for a push",
        ),
        (
            '[[disturbances]]\ntype = "gusts"\nmax_force = 1e6\nmean_interval = 1.0\n'
            "gust_duration = 0.5",
            r"disturbances\[0\].max_force",
            "<= 320 N",
        ),
        (
            '[[disturbances]]\ntype = "constant"\nforce = [30.0, 0.0, 0.0]\nvehicles = []',
            r"disturbances\[0\].vehicles",
            "at least one vehicle index",
        ),
    ],
)
def test_disturbances_a_controller_could_face(
    tmp_path: Path, extra: str, field: str, allowed: str
) -> None:
    """Forces beyond a push's bound (1e4 N threw a vehicle 100 m out); a vehicle list that
    silently meant no vehicle."""
    _rejects(tmp_path, PAPER + "\n" + extra + "\n", field, allowed)


def test_waypoint_times_start_at_zero_or_later(tmp_path: Path) -> None:
    reference = (
        '[reference]\ntype = "waypoints"\npoints = [[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]]\n'
        "times = [-5.0, -1.0]\n"
    )
    _rejects(tmp_path, PAPER.replace(REFERENCE, reference + "\n"), "reference.times", ">= 0")


def test_a_start_in_a_moving_box_path_warns(tmp_path: Path) -> None:
    """A wall across the arena moving along +x: every start lies in its path, which the safety
    argument assumes no start does (the run had 2 wall contacts); a box that moves away from
    the starts (the same wall along -x from beyond them) does not warn."""
    wall = (
        '\n[[obstacles]]\nname = "wall"\nlower = [-6.0, -5.0, 0.0]\nupper = [-5.5, 5.0, 13.0]\n'
        "velocity = [{vx}, 0.0, 0.0]\n"
    )
    boxes = PAPER[PAPER.index("[[obstacles]]") : PAPER.index("[comms]")]
    with pytest.warns(ScenarioWarning) as caught:
        _load(tmp_path, PAPER.replace(boxes, wall.format(vx=0.5) + "\n"), "wall.toml")
    path = [str(w.message) for w in caught if "moving obstacle 'wall'" in str(w.message)]
    assert len(path) == 3 and path[0].startswith("vehicles.initial_positions[0]: "), path
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _load(tmp_path, PAPER.replace(boxes, wall.format(vx=-0.5) + "\n"), "away.toml")


def test_a_required_key_misspelt_is_named(tmp_path: Path) -> None:
    """A typo in a required key was reported as the key missing, not as the typo."""
    extra = "\n[[rotor_faults]]\nvehicle = 0\nrotor = 1\nthrust_scal = 0.9\n"
    message = _rejects(tmp_path, PAPER + extra, r"rotor_faults\[0\].thrust_scale", "docs")
    assert "missing required key (is 'thrust_scal' a typo of it?)" in message


def test_a_long_constraint_stride_warns_of_starts_too_close() -> None:
    """mpc.constraint_stride = 70 (one avoidance row per horizon) grows the corner margin
    two resting plans keep to max_speed x 70 Ts: no vehicle of a four-vehicle swap left the
    ground, unwarned. The rest gaps count the stride."""
    with pytest.warns(ScenarioWarning) as caught:
        load_scenario("paper").replace(
            mpc=dataclasses.replace(load_scenario("paper").mpc, constraint_stride=70)
        )
    starts = [str(w.message) for w in caught if "apart per axis, under the" in str(w.message)]
    assert any(
        m.startswith("vehicles.initial_positions[1]: vehicles 0 and 1 start") for m in starts
    )
    assert all("under the [7.8, 7.8, 7.8] m" in m for m in starts), starts
