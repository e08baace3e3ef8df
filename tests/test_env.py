"""The Gymnasium environment: API conformance, action mappings against physics, determinism."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env

import mjformation  # noqa: F401  (registers mjformation/Formation-v0)
from mjformation.config import Gusts, Scenario, StepForce, load_scenario
from mjformation.disturbances import build_schedule
from mjformation.env import (
    ARENA_PENALTY,
    CONTACT_PENALTY,
    CONTROL_MODES,
    DIVERGENCE_PENALTY,
    FormationEnv,
)
from mjformation.video import read_video

ENV_ID = "mjformation/Formation-v0"
SMALL = {"width": 160, "height": 120}
G = 9.81  # m/s^2, the scene's gravity


def _open_sky() -> Scenario:
    """``paper`` without its obstacle (vehicle 2 starts right under it)."""
    return load_scenario("paper").replace(obstacles=())


def _gusty() -> Scenario:
    """``paper`` without obstacle, with seeded random gusts on every vehicle."""
    gusts = Gusts(vehicles=(0, 1, 2), max_force=2.0, mean_interval=0.1, gust_duration=0.2)
    return _open_sky().replace(disturbances=(gusts,))


def _hover_thrust_action(env: FormationEnv) -> float:
    """Normalized thrust action whose F equals the vehicle's weight m g (N)."""
    low, high = env.scenario.mpc.thrust_min, env.scenario.mpc.thrust_max
    return 2.0 * (env.sim.world.mass(0) * G - low) / (high - low) - 1.0


@pytest.mark.parametrize("mode", CONTROL_MODES)
def test_check_env_passes_without_warning(mode: str) -> None:
    """Gymnasium's checker, every warning turned into an error, rendering included."""
    env = gymnasium.make(
        ENV_ID, scenario="paper", control_mode=mode, duration=0.2, render_mode="rgb_array", **SMALL
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
        env.reset(seed=0)
        frame = env.render()
    env.close()
    assert isinstance(frame, np.ndarray)
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8


def test_registration_takes_the_episode_length_from_the_scenario() -> None:
    """30 s paper scenario at Ts = 20 ms: 1500 steps; no TimeLimit unless asked for."""
    env = gymnasium.make(ENV_ID, scenario="paper", render_mode="rgb_array")
    assert env.spec is not None
    assert env.spec.entry_point == "mjformation.env:FormationEnv"
    assert env.spec.max_episode_steps is None
    unwrapped = env.unwrapped
    assert isinstance(unwrapped, FormationEnv)
    assert unwrapped.max_steps == 1500
    assert unwrapped.metadata["render_fps"] == pytest.approx(50.0)
    assert unwrapped.action_space.shape == (3,)
    env.close()


def test_truncation_at_duration_and_time_limit() -> None:
    """0.1 s = 5 steps: truncated exactly at step 5; max_episode_steps=3 cuts at 3."""
    for limit, expected in ((None, 5), (3, 3)):
        env = gymnasium.make(
            ENV_ID, scenario="paper", control_mode="thrust_attitude", duration=0.1,
            max_episode_steps=limit,
        )  # fmt: skip
        env.reset(seed=0)
        action = np.zeros(env.action_space.shape, dtype=np.float32)
        flags = [env.step(action)[3] for _ in range(expected)]
        assert flags == [False] * (expected - 1) + [True]
        env.close()


def test_same_seed_same_episode_and_seed_matters() -> None:
    """Gusts drawn from the reset seed: two envs with seed 7 and the same actions agree bit for
    bit over a whole 1 s episode; seed 8 gives other gusts. (The MPC modes' determinism is
    checked by check_env; a whole gusty MPC episode costs minutes.)"""

    def episode(seed: int) -> list[dict[str, np.ndarray]]:
        env = FormationEnv(_gusty(), control_mode="thrust_attitude", duration=1.0)
        env.action_space.seed(seed)
        observations = [env.reset(seed=seed)[0]]
        truncated = False
        while not truncated:
            action = 0.05 * env.action_space.sample()
            action[:, 0] = _hover_thrust_action(env) + 0.1
            obs, _, terminated, truncated, _ = env.step(action)
            assert not terminated
            observations.append(obs)
        env.close()
        return observations

    first, second, other = episode(7), episode(7), episode(8)
    assert len(first) == 51
    for a, b in zip(first, second, strict=True):
        assert a.keys() == b.keys()
        assert all(np.array_equal(a[k], b[k]) for k in a)
    assert not np.array_equal(first[-1]["velocity"], other[-1]["velocity"])


def test_thrust_attitude_mode_flies_the_commanded_thrust() -> None:
    """Level attitude and F = 11 N (action 0) on a 1 kg vehicle: it climbs at
    (F - m g) / m = 1.19 m/s^2, so z rises 0.5 a t^2 = 0.149 m in 0.5 s (within 1 %)."""
    env = FormationEnv("paper", control_mode="thrust_attitude", duration=1.0)
    obs, _ = env.reset(seed=0)
    z0 = obs["position"][:, 2].copy()
    for _ in range(25):
        obs, *_ = env.step(np.zeros((3, 4), dtype=np.float32))
    mass = env.sim.world.mass(0)
    climb = 0.5 * (11.0 - mass * G) / mass * 0.5**2
    np.testing.assert_allclose(obs["position"][:, 2] - z0, climb, rtol=0.01)  # measured 1e-7
    np.testing.assert_allclose(obs["quaternion"][:, 0], 1.0, atol=1e-4)  # stays level


def test_rotor_mode_maps_onto_the_actuator_range_and_arena_exit_terminates() -> None:
    """Action +1 commands every rotor its ctrlrange maximum; full thrust climbs out of the top
    of the arena (z > r_max), which terminates the episode with the arena penalty."""
    env = FormationEnv(_open_sky(), control_mode="rotor")
    env.reset(seed=0)
    world = env.sim.world
    top = env.scenario.mpc.r_max[2]
    full = np.ones((3, 4), dtype=np.float32)
    terminated, steps = False, 0
    while not terminated:
        obs, _, terminated, truncated, info = env.step(full)
        steps += 1
        assert not truncated and steps < 200
    realized = world.data.actuator_force[world.vehicles[0].actuator_ids]
    assert realized == pytest.approx([world.rotor_limits(0)[1]] * 4)
    assert info["out_of_arena"].all() and np.all(obs["position"][:, 2] > top)
    assert info["reward_terms"]["arena"] == -ARENA_PENALTY
    assert info["contacts_total"] == 0
    assert obs["obstacles"].shape == (0, 6)
    # Rest to z > r_max at a = 4 T_max / m - g: t = sqrt(2 (r_max - z0) / a), within a step.
    accel = 4 * world.rotor_limits(0)[1] / world.mass(0) - G
    z0 = env.scenario.initial_positions()[0, 2]
    assert steps * env.scenario.control_period == pytest.approx(
        np.sqrt(2 * (top - z0) / accel), abs=0.03
    )


def test_floor_contact_after_take_off_terminates() -> None:
    """Climb for 0.2 s, cut the rotors: the fall onto the floor is a contact, terminated."""
    env = FormationEnv("paper", control_mode="rotor")
    env.reset(seed=0)
    for _ in range(10):
        *_, terminated, _, _ = env.step(np.ones((3, 4), dtype=np.float32))
        assert not terminated
    off = -np.ones((3, 4), dtype=np.float32)
    for _ in range(100):
        _, reward, terminated, _, info = env.step(off)
        if terminated:
            break
    assert terminated and info["contacts"] >= 1
    assert info["reward_terms"]["contact"] == -CONTACT_PENALTY * info["contacts"]
    assert reward == pytest.approx(sum(info["reward_terms"].values()))


def test_formation_and_position_actions_set_the_mpc_targets() -> None:
    """formation: the target moves by a * max_shift; position: a = 0 is the arena centre."""
    env = FormationEnv("paper", control_mode="formation", max_shift=2.0)
    env.reset(seed=0)
    env.step(np.array([0.5, -0.25, 0.0], dtype=np.float32))
    log = env.sim.log
    own = np.array([env.sim.formation.target(i, log.time[-1:])[0] for i in range(3)])
    np.testing.assert_allclose(log.target[-1] - own, np.tile([1.0, -0.5, 0.0], (3, 1)))
    assert all(s in ("optimal", "feasible") for s in env.step(np.zeros(3))[4]["solver_status"])

    env = FormationEnv("paper", control_mode="position")
    env.reset(seed=0)
    env.step(np.zeros((3, 3), dtype=np.float32))
    centre = 0.5 * (np.array(env.scenario.mpc.r_min) + np.array(env.scenario.mpc.r_max))
    np.testing.assert_allclose(env.sim.log.target[-1], np.tile(centre, (3, 1)))


def test_push_and_position_action_refuse_garbage() -> None:
    """push(0.5, ...) was accepted and crashed the next step with numpy's IndexError, push(True)
    pushed vehicle 1; position_action(NaN) returned a NaN action."""
    env = FormationEnv("paper", control_mode="position", duration=0.04)
    env.reset(seed=0)
    for vehicle in (0.5, True, "0", np.float64(1.0)):
        with pytest.raises(ValueError, match=r"vehicle must be in 0\.\.2 \(an integer index\)"):
            env.push(vehicle, (0.0, 0.0, 1.0), 1.0)  # type: ignore[arg-type]
    env.push(np.int64(1), (0.0, 0.0, 1.0), 1.0)
    with pytest.raises(ValueError, match=r"targets must be finite with shape \(3, 3\)"):
        env.position_action(np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match="targets must be real numbers"):
        env.position_action("abc")
    env.step(np.zeros((3, 3), dtype=np.float32))


def test_push_and_step_name_the_argument_at_fault() -> None:
    """Found by a hostile probe: push(duration="0.1" / None) and a complex force were bare
    TypeErrors, push(duration=True) was taken for 1 s, push(force="abc") and a ragged action
    gave numpy's own messages, a push before reset was silently dropped by it, and a 100000 x
    100000 frame was accepted (the scenario allows 4096 x 2304)."""
    env = FormationEnv("paper", control_mode="position", duration=0.04)
    with pytest.raises(ResetNeeded, match=r"push\(\) called but .* not been reset"):
        env.push(0, (0.0, 0.0, 1.0), 1.0)
    env.reset(seed=0)
    for duration in ("0.1", None, True, complex(1.0, 0.0)):
        with pytest.raises(ValueError, match="duration must be a positive time"):
            env.push(0, (0.0, 0.0, 1.0), duration)  # type: ignore[arg-type]
    for force in ("abc", (1j, 0.0, 0.0), ((1.0, 2.0), (3.0,))):
        with pytest.raises(ValueError, match="force must be 3 finite newtons"):
            env.push(0, force, 1.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="rows of different lengths"):
        env.step([[0.0, 0.0, 0.0], [0.0, 0.0]])
    assert env.sim.k == 0
    with pytest.raises(
        ValueError, match=r"width: got 100000; allowed: an even number in 16\.\.4096"
    ):
        FormationEnv("paper", width=100000, height=100000)


def test_push_is_bounded_by_the_rotors_thrust() -> None:
    """``push(0, [0, 0, 1e300], 1)`` was accepted and ended the episode as a divergence: a push
    is at most 10 x the vehicle's total rotor thrust (4 x 8 N)."""
    env = FormationEnv("paper", duration=0.04)
    env.reset(seed=0)
    assert env.sim.world.total_thrust(0) == 32.0
    for force in ((0.0, 0.0, 1e300), (1e200, 1e200, 1e200), (0.0, 0.0, -320.1), (200, 200, 200)):
        with pytest.raises(ValueError, match=r"force must be at most 320 N in magnitude .*rotors"):
            env.push(0, force, 1.0)
    env.push(0, (0.0, 0.0, -320.0), 0.02)


def test_push_accelerates_only_the_pushed_vehicle() -> None:
    """2 N along +x for 0.2 s on a hovering 1 kg vehicle: its x velocity grows by
    F t / m = 0.4 m/s (within 1 %, the attitude loop keeps it level); the others not at all."""

    def fly(push: bool) -> np.ndarray:
        env = FormationEnv("paper", control_mode="thrust_attitude")
        env.reset(seed=0)
        action = np.zeros((3, 4), dtype=np.float32)
        for _ in range(10):  # lift off the floor first (no friction in the air)
            env.step(action)
        action[:, 0] = _hover_thrust_action(env)
        if push:
            env.push(0, (2.0, 0.0, 0.0), duration=0.2)
        for _ in range(10):
            obs, *_ = env.step(action)
        return obs["velocity"]

    gained = fly(push=True) - fly(push=False)
    assert gained[0, 0] == pytest.approx(0.4, rel=0.01)  # measured 1e-7
    assert np.all(gained[1:] == 0.0)


def test_bad_arguments_name_the_field() -> None:
    with pytest.raises(ValueError, match="control_mode must be one of"):
        FormationEnv("paper", control_mode="velocity")  # type: ignore[arg-type]
    env = FormationEnv("paper", control_mode="rotor")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be finite with shape \(3, 4\)"):
        env.step(np.zeros(3, dtype=np.float32))
    with pytest.raises(ValueError, match=r"vehicle must be in 0\.\.2"):
        env.push(3, (1.0, 0.0, 0.0), 0.1)
    assert env.render() is None  # render_mode None
    env.close()
    env.close()


def test_bad_scenario_duration_and_max_shift_are_refused_by_name() -> None:
    """``scenario=3`` / ``None`` raised os' ``TypeError: expected str, bytes or os.PathLike``;
    ``duration="5"`` and ``max_shift="a"`` ``TypeError: must be real number, not str``."""
    for scenario in (3, None):
        with pytest.raises(ValueError, match="scenario must be a built-in scenario name"):
            gymnasium.make(ENV_ID, scenario=scenario)
    for duration in ("5", True, float("nan"), 0.0):
        with pytest.raises(ValueError, match="duration must be None or a time"):
            FormationEnv("paper", duration=duration)  # type: ignore[arg-type]
    for max_shift in ("a", None, float("inf"), 0.0):
        with pytest.raises(ValueError, match="max_shift must be a positive distance"):
            FormationEnv("paper", max_shift=max_shift)  # type: ignore[arg-type]
    assert FormationEnv("paper", duration=np.int64(1), max_shift=np.float32(1.0)).max_steps == 50


def test_unknown_camera_is_refused_at_construction() -> None:
    """``camera="nope"`` was accepted and failed only at the first ``render()``."""
    for camera in ("nope", 3):
        with pytest.raises(ValueError, match=rf"camera {camera!r} is not in the scene.*'wide'"):
            FormationEnv("paper", render_mode="rgb_array", camera=camera)  # type: ignore[arg-type]
    assert FormationEnv("paper", render_mode="rgb_array", camera="follow").render_mode


def test_reset_refuses_options_it_does_not_know() -> None:
    """``reset(options={"x": 1})`` was silently ignored although none is understood."""
    env = FormationEnv("paper", duration=0.04)
    for options, match in (({"x": 1}, r"\['x'\]"), ("x", "'x'"), ([1], r"\[1\]")):
        with pytest.raises(ValueError, match=rf"options must be None or empty.*got {match}"):
            env.reset(seed=0, options=options)  # type: ignore[arg-type]
    assert env.reset(seed=0, options={})[1]["time"] == 0.0


def test_scripted_flight_example_runs_headless(tmp_path: Path) -> None:
    """The example as a user runs it from a fresh clone (no MUJOCO_GL set, no display): exit
    status 0 (no contact other than touchdowns) and a 1 s x 30 fps MP4 that is not blank."""
    script = Path(__file__).resolve().parents[1] / "examples" / "scripted_flight.py"
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY", "WAYLAND_DISPLAY")
    }
    output = tmp_path / "flight.mp4"
    args = ["--output", str(output), "--duration", "1", "--no-progress"]
    result = subprocess.run(
        [sys.executable, str(script), *args, "--width", "160", "--height", "120"],
        env=env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert "other contacts: 0" in result.stdout
    video, info = read_video(output)
    assert video.shape == (30, 120, 160, 3) and info.fps == pytest.approx(30.0)
    assert float(video[-1].std()) > 10.0


# --------------------------------------------------------------------------- issue 11


def test_diverged_physics_terminates_with_the_cause_not_the_floor() -> None:
    """A 1e12 N step force in the second period: MuJoCo flags the acceleration. The episode
    terminates in that step with the cause in info (it used to auto-reset onto the floor and
    blame a floor contact); the observation is the last valid one (finite, inside the space);
    the next step must reset. ``push`` and the scenario loader refuse such a force (320 N at
    most), so it enters the episode's force schedule after the reset: the physics diverging
    is what this tests, whatever makes it."""
    kick = StepForce(vehicles=(0,), force=(1e12, 0.0, 0.0), start=0.02, end=0.04)
    env = FormationEnv(_open_sky(), control_mode="thrust_attitude", duration=1.0)
    env.reset(seed=0)
    env.sim.disturbances = build_schedule((kick,), 3, 1.0, 0)
    action = np.zeros((3, 4), dtype=np.float32)
    before, *_ = env.step(action)
    obs, reward, terminated, truncated, info = env.step(action)
    assert terminated and not truncated
    assert "mjWARN_BADQACC" in info["divergence"] and info["status"] == "diverged"
    assert info["contacts"] == 0 and info["contacts_total"] == 0
    assert reward == -DIVERGENCE_PENALTY
    assert env.observation_space.contains(obs)
    assert all(np.array_equal(obs[k], before[k]) for k in obs)
    with pytest.raises(ResetNeeded, match=r"terminated at t = 0\.02 s"):
        env.step(action)
    env.reset(seed=0)  # the world's warnings are cleared: a normal episode again
    assert not env.step(action)[2]


def test_step_outside_an_episode_raises_reset_needed() -> None:
    """Before the first reset and after truncation, step raises gymnasium's ResetNeeded (it
    used to go on simulating); the last step's info carries the run status."""
    env = FormationEnv("paper", control_mode="thrust_attitude", duration=0.04)
    action = np.zeros((3, 4), dtype=np.float32)
    with pytest.raises(ResetNeeded, match="not been reset"):
        env.step(action)
    env.reset(seed=0)
    env.step(action)
    *_, truncated, info = env.step(action)
    assert truncated and info["status"] == "unreached"  # 0.04 s: nobody at the target yet
    assert isinstance(info["status_reasons"], list)
    with pytest.raises(ResetNeeded, match=r"truncated at t = 0\.04 s"):
        env.step(action)


@pytest.mark.parametrize(
    ("size", "message"),
    [
        ({"width": 0}, "width must be a positive even number of pixels, got 0"),
        ({"height": -2}, "height must be a positive even number of pixels, got -2"),
        ({"width": 161}, "width must be even"),
        ({"height": 120.0}, "height must be a positive even number of pixels, got 120.0"),
    ],
)
def test_bad_frame_sizes_are_rejected_not_defaulted(size: dict, message: str) -> None:
    """width=0 used to fall back silently to the scenario's 640."""
    with pytest.raises(ValueError, match=message):
        FormationEnv("paper", render_mode="rgb_array", **size)


@pytest.mark.parametrize(
    ("action", "dtype"),
    [
        (np.zeros((3, 4), dtype=complex), "complex128"),
        (np.zeros((3, 4), dtype=bool), "bool"),
        (np.full((3, 4), "0"), "<U1"),
    ],
)
def test_actions_that_are_not_real_numbers_are_rejected(action: np.ndarray, dtype: str) -> None:
    """A complex action used to be cast with a ComplexWarning (its imaginary part dropped)."""
    env = FormationEnv("paper", control_mode="rotor")
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match=f"action must be real numbers.*got dtype {dtype}"):
            env.step(action)
    with pytest.raises(ValueError, match="action must be finite"):
        env.step(np.full((3, 4), np.nan, dtype=np.float32))
    assert env.sim.k == 0  # nothing was simulated


def test_the_episode_ends_for_the_arena_exactly_when_the_summary_says_so() -> None:
    """Position targets on the arena's x = r_max face (inside the action's range): the CoMs
    ride a hair past the bare arena. The env ended the episode there (arena penalty,
    ``out_of_arena``) while the summary called the run completed, nothing having left the
    arena grown by the protection radius, its own test; now both read the same flags."""
    env = FormationEnv("swap", control_mode="position", duration=10.0)
    env.reset(seed=0)
    edge = env.scenario.mpc.r_max[0]
    action = env.position_action(np.array([[edge, -2.0, 3.0], [edge, 0.0, 3.0], [edge, 2.0, 3.0]]))
    beyond = False
    terminated = truncated = False
    while not (terminated or truncated):
        _, _, terminated, truncated, info = env.step(action)
        com = np.array([env.sim.world.position(i) for i in range(env.n_vehicles)])
        beyond |= bool(np.any(com[:, 0] > edge))
        left = env.sim.summary()["left_arena"]
        assert info["out_of_arena"].tolist() == [i in left for i in range(env.n_vehicles)]
    assert beyond  # the case: past the bare arena
    assert truncated and not terminated and info["status"] == "completed", info
