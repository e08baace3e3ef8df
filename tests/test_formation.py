"""Reference trajectories and the virtual structure against their closed forms."""

import numpy as np
import pytest

from mjformation.formation import (
    Formation,
    Hover,
    Line,
    OffsetSwitch,
    Spiral,
    StructureShift,
    Waypoints,
    minimum_jerk,
)

TIMES = np.linspace(0.0, 30.0, 301)


def test_default_spiral_is_the_papers() -> None:
    expected = np.column_stack(
        (2.0 * np.cos(0.2 * TIMES), -2.0 * np.sin(0.2 * TIMES), 0.3 * TIMES + 1.0)
    )
    np.testing.assert_allclose(Spiral().positions(TIMES), expected, atol=1e-12)


@pytest.mark.parametrize(
    "ref",
    [
        Spiral(center=(1.0, -1.0), radius=0.5, angular_rate=0.7, phase=1.0, z0=2.0),
        Line(start=(1.0, 2.0, 3.0), velocity=(0.1, -0.2, 0.3)),
        Hover(point=(0.0, 1.0, 2.0)),
        Waypoints(points=((0, 0, 1), (1, 0, 1), (1, 2, 3)), times=(1.0, 3.0, 7.0)),
    ],
)
def test_positions_is_position_vectorized(ref) -> None:
    looped = np.array([ref.position(t) for t in TIMES])
    np.testing.assert_allclose(ref.positions(TIMES), looped, atol=1e-12)
    assert ref.positions(TIMES).shape == (TIMES.size, 3)


def test_line_moves_at_its_velocity() -> None:
    line = Line(start=(1.0, 2.0, 3.0), velocity=(0.5, 0.0, -0.25))
    np.testing.assert_allclose(line.position(4.0), [3.0, 2.0, 2.0], atol=1e-12)


def test_minimum_jerk_ends_at_rest() -> None:
    s = np.array([0.0, 0.5, 1.0])
    np.testing.assert_allclose(minimum_jerk(s), [0.0, 0.5, 1.0], atol=1e-12)
    h = 1e-5
    for end in (0.0, 1.0):
        grid = np.array([end - h, end, end + h])
        vel = np.gradient(minimum_jerk(np.clip(grid, 0, 1)), h)
        assert np.all(np.abs(vel) < 1e-4)  # clipped outside, flat to first order inside
    np.testing.assert_allclose(minimum_jerk(np.array([-1.0, 2.0])), [0.0, 1.0])


def test_waypoints_arrive_on_time_at_rest_with_the_min_jerk_peak_speed() -> None:
    points = ((0.0, 0.0, 1.0), (2.0, 0.0, 1.0), (2.0, 3.0, 2.0))
    ref = Waypoints(points=points, times=(1.0, 5.0, 9.0))
    np.testing.assert_allclose(
        ref.positions(np.array([0.0, 1.0, 5.0, 9.0, 20.0])),
        [points[0], points[0], points[1], points[2], points[2]],
        atol=1e-12,
    )
    dt = 1e-4
    for t in (1.0, 5.0, 9.0):
        speed = np.linalg.norm(ref.position(t + dt) - ref.position(t - dt)) / (2 * dt)
        assert speed < 1e-6
    t = np.arange(1.0, 5.0, 1e-3)
    speed = np.linalg.norm(np.diff(ref.positions(t), axis=0), axis=1) / 1e-3
    assert speed.max() == pytest.approx(1.875 * 2.0 / 4.0, rel=1e-4)


def test_waypoints_reject_unordered_times() -> None:
    with pytest.raises(ValueError, match="strictly increasing"):
        Waypoints(points=((0, 0, 0), (1, 0, 0)), times=(2.0, 1.0))


def test_formation_target_is_reference_plus_offset() -> None:
    offsets = ((0.0, 0.0, 0.0), (-1.0, -1.0, 0.0), (1.0, 1.0, 0.0))
    formation = Formation(Spiral(), offsets)
    for i, rho in enumerate(offsets):
        np.testing.assert_allclose(formation.target(i, TIMES), Spiral().positions(TIMES) + rho)
    with pytest.raises(IndexError):
        formation.target(3, TIMES)


def test_offset_switch_blends_from_old_to_new_shape() -> None:
    old = ((-1.0, 0.0, 0.0), (1.0, 0.0, 0.0))
    new = ((1.0, 0.0, 0.0), (-1.0, 0.0, 0.0))
    formation = Formation(Hover((0.0, 0.0, 2.0)), old, (OffsetSwitch(4.0, 2.0, new),))
    x = formation.target(0, np.array([0.0, 4.0, 5.0, 6.0, 10.0]))[:, 0]
    np.testing.assert_allclose(x, [-1.0, -1.0, 0.0, 1.0, 1.0], atol=1e-12)


def test_overlapping_switches_are_rejected() -> None:
    rho = ((0.0, 0.0, 0.0),)
    switches = (OffsetSwitch(1.0, 2.0, rho), OffsetSwitch(2.0, 1.0, rho))
    with pytest.raises(ValueError, match="switch 1 starts"):
        Formation(Hover(), rho, switches)


def test_shift_moves_the_whole_structure() -> None:
    offsets = ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0))
    base = Formation(Line((0.0, 0.0, 1.0), (1.0, 0.0, 0.0)), offsets)
    moved = base.with_shift(
        StructureShift(offset=(0.0, 2.0, 0.0), velocity=(0.0, 0.0, 0.5), t0=2.0)
    )
    t = np.array([2.0, 4.0])
    for i in range(2):
        np.testing.assert_allclose(
            moved.target(i, t) - base.target(i, t), [[0.0, 2.0, 0.0], [0.0, 2.0, 1.0]], atol=1e-12
        )
    np.testing.assert_allclose(moved.with_shift(StructureShift()).target(1, t), base.target(1, t))


def test_every_vehicles_targets_are_the_switch_by_switch_blend_of_its_offsets() -> None:
    """Three vehicles, two switches in turn and a drifting shift: ``targets`` (all vehicles at
    once) and ``target`` (one) are, per vehicle, the reference plus the offset blended by each
    switch's minimum-jerk profile from where the last left it, plus the shift; written out per
    vehicle here, equal to the last bit."""
    first = ((0.0, 0.0, 0.0), (-1.0, -1.0, 0.0), (1.0, 1.0, 0.0))
    second = ((0.0, 1.0, 0.5), (-2.0, 0.0, 0.0), (2.0, -0.5, 0.25))
    third = ((0.5, 0.0, 0.0), (0.0, -2.0, 0.0), (0.0, 2.0, -0.25))
    switches = (OffsetSwitch(2.0, 3.0, second), OffsetSwitch(6.0, 1.5, third))
    shift = StructureShift((0.3, -0.2, 0.1), (0.05, 0.0, -0.02), 1.0)
    formation = Formation(Spiral(), first, switches, shift)
    times = np.linspace(0.0, 9.0, 37)
    got = formation.targets(times)
    for i in range(3):
        rho = np.tile(np.asarray(first[i]), (times.size, 1))
        for sw in switches:
            blend = minimum_jerk((times - sw.time) / sw.duration)[:, None]
            rho = rho + blend * (np.asarray(sw.offsets[i]) - rho)
        expected = Spiral().positions(times) + rho + shift.at(times)
        np.testing.assert_array_equal(got[i], expected)
        np.testing.assert_array_equal(formation.target(i, times), expected)
    end = got[:, -1] - Spiral().positions(times[-1:]) - shift.at(times[-1:])
    np.testing.assert_allclose(end, third, atol=1e-12)
