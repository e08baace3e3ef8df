"""Gymnasium environment: fly a scenario's formation, at one of four levels of control.

Registered by ``import mjformation`` as ``"mjformation/Formation-v0"``::

    env = gymnasium.make("mjformation/Formation-v0", scenario="paper", render_mode="rgb_array")

One ``step`` is one control period ``Ts`` of :class:`~mjformation.sim.Simulation` (20 ms): the
action is turned into that period's :class:`~mjformation.overrides.Overrides`, the decentralized
MPCs (when the mode uses them), attitude loops and MuJoCo run, and the period's metrics give
``info``, the reward and the termination. Frames and units: world frame z-up, metres, seconds,
newtons, radians; quaternions (w, x, y, z), body to world.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from numpy.typing import ArrayLike, NDArray

from mjformation.actions import CONTROL_MODES, ActionMap, ControlMode
from mjformation.config import Scenario, load_scenario
from mjformation.divergence import DivergenceError
from mjformation.errors import FieldError
from mjformation.period import PeriodReport
from mjformation.render import FrameRenderer, camera_id
from mjformation.scenario import limits
from mjformation.sim import Simulation
from mjformation.values import is_real, is_whole

CONTACT_PENALTY = 10.0
"""Reward lost per new contact event (a collision, or touching the floor after take-off)."""

ARENA_PENALTY = 10.0
"""Reward lost in the step in which a vehicle leaves the arena."""

DIVERGENCE_PENALTY = 10.0
"""Reward lost in the step in which the physics diverges (the episode ends there)."""

WARNING_CLEARANCE = 0.2
"""Clearance (m, on the collision geometry) below which the safety term starts to cost."""

POSITION_MARGIN = 10.0
"""Observed positions are bounded by the arena grown by this much on every side (m)."""

SPEED_LIMIT = 50.0
"""Bound on each observed velocity component (m/s)."""

BODY_RATE_LIMIT = 200.0
"""Bound on each observed body-rate component (rad/s)."""

Observation = dict[str, NDArray[np.float32]]


class FormationEnv(gymnasium.Env[dict[str, Any], NDArray[np.float32]]):
    """A formation of n multirotors in MuJoCo, one control period ``Ts`` per step.

    Args:
        scenario: built-in scenario name (``mjformation/scenarios/*.toml``), path to a
            scenario file, or a :class:`~mjformation.config.Scenario`.
        control_mode: what the action commands (see Actions).
        render_mode: ``None`` or ``"rgb_array"`` (offscreen, ``MUJOCO_GL``).
        duration: episode length (s); None = the scenario's ``duration``.
        max_shift: largest displacement of the formation reference per axis in ``formation``
            mode (m).
        solve_times_in_info: add each MPC's wall-clock solve time to ``info``. Off by
            default: wall time differs between identical runs, so it would make ``info``
            non-deterministic (``gymnasium.utils.env_checker.check_env`` rejects that).
        width, height, camera: rendered frame size (pixels) and scene camera (``"wide"`` or
            ``"follow"``); None = the scenario's ``[video]`` settings. Checked at construction
            against the compiled scene's cameras (ValueError).

    Actions (``Box(-1, 1)``, float32, affine in each component; ``n`` vehicles):
        - ``formation``, shape (3,): shift of the whole virtual structure, ``a * max_shift``
          (m, world frame). Every vehicle's MPC tracks ``r_d(t) + rho_i(t) + shift``; the zero
          action flies the scenario's own reference, so a script can take over at any step.
        - ``position``, shape (n, 3): CoM target of each vehicle, mapped from [-1, 1] onto the
          scenario's arena ``[r_min, r_max]`` (m); each MPC flies to its target (held over
          the horizon) with the obstacle and collision constraints in force.
        - ``thrust_attitude``, shape (n, 4): per vehicle total thrust ``F`` from
          ``[thrust_min, thrust_max]`` (N), roll and pitch ``a * tilt_max`` (rad) and yaw
          ``a * pi`` (rad), giving ``R_des = Rz(yaw) Ry(pitch) Rx(roll)`` (body to world); the
          PD attitude loop and mixer fly it, no MPC runs.
        - ``rotor``, shape (n, 4): thrust of each rotor (N, order 0..3), mapped from [-1, 1]
          onto the actuators' ``ctrlrange``; neither MPC nor attitude loop runs.

    Observations (``Dict`` of float32 ``Box`` spaces, physical units, state at the end of
    the step):
        - ``position`` (n, 3): CoM positions, world frame (m).
        - ``velocity`` (n, 3): CoM velocities, world frame (m/s).
        - ``quaternion`` (n, 4): attitudes (w, x, y, z), body to world, in [-1, 1].
        - ``angular_velocity`` (n, 3): body rates, body frame (rad/s).
        - ``target`` (n, 3): each vehicle's formation target ``r_d(t) + rho_i(t)`` (m), the
          point the reward measures tracking against (the scenario's, never shifted).
        - ``obstacles`` (m, 6): each box's lower then upper corner at time t (m).

        Each is clipped to its bounds: positions to the arena grown by ``POSITION_MARGIN``,
        velocities to ``SPEED_LIMIT``, body rates to ``BODY_RATE_LIMIT`` per component: bounds
        well beyond what a vehicle reaches inside the arena (full thrust straight up from the
        floor leaves it through the top at about 23 m/s).

    Reward (each term in ``info["reward_terms"]``, their sum returned):
        - ``tracking``: minus the mean distance of the vehicles from their targets (m).
        - ``safety``: minus the sum over vehicle-obstacle and vehicle-pair clearances ``c``
          of ``max(0, 1 - c / WARNING_CLEARANCE)``, clearances the period's minimum on the
          collision geometry.
        - ``contact``: ``-CONTACT_PENALTY`` per contact event that started in the period.
        - ``arena``: ``-ARENA_PENALTY`` when a vehicle has left the arena.

    Termination: ``terminated`` on a new contact (a collision, or the floor after take-off),
    when a CoM leaves the arena (at any physics step, the arena grown by the protection
    radius: the summary's ``left_arena``, so an episode ends for it exactly when the summary
    says so), or when the physics diverges
    (:meth:`~mjformation.world.World.divergence`: MuJoCo's warnings, a non-finite state, a
    vehicle lost far outside the arena). A diverged step returns the last valid observation,
    reward ``-DIVERGENCE_PENALTY`` and ``info`` with ``time``, ``divergence`` (the cause),
    ``contacts`` 0, ``contacts_total`` and ``reward_terms``. ``truncated`` when the simulated
    time reaches ``duration``, after ``round(duration / Ts)`` steps; the registration sets no
    ``max_episode_steps``, so gymnasium's ``TimeLimit`` only applies when one is passed to
    ``gymnasium.make`` (it can then only shorten the episode).

    ``info``: ``time`` (s); ``clearance_obstacle`` (n,) and ``clearance_vehicles`` (P,), the
    period's minimum clearances (m, capped at 1 m), pairs in ``info["pairs"]`` order;
    ``contacts`` (new contact events) and ``contacts_total``; ``out_of_arena`` (n,) bools;
    ``solver_status`` (n,) strings (``"not_run"`` when no MPC ran), ``solver_nodes``,
    ``plan_source`` (where each command came from: committed, tube, tube-widened, brake);
    ``solve_time_s`` (n,) wall seconds when ``solve_times_in_info``; ``reward_terms``. At
    the end of an episode (terminated or truncated) also ``status`` and ``status_reasons``,
    as in the run summary (:func:`mjformation.outcome.assess`).

    Order: ``step`` before the first ``reset``, or after a step that returned ``terminated``
    or ``truncated``, raises ``gymnasium.error.ResetNeeded`` (the rule gymnasium's
    ``OrderEnforcing`` wrapper applies before the first reset).

    Scripting: :meth:`push` adds a timed external force on one vehicle (a gust);
    :meth:`position_action` turns CoM targets in metres into a ``position``-mode action.

    Randomness: ``reset(seed=...)`` seeds ``np_random``, from which each episode draws the
    simulation seed (gusts, message loss); the scenario's own ``seed`` is not used. Two
    environments reset with the same seed and given the same actions return identical
    observations, rewards and infos.
    """

    # Gymnasium reads a class-level dict before construction; each instance gets its own copy.
    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}  # noqa: RUF012
    """Render modes; ``render_fps`` becomes ``1 / Ts`` of the scenario on each instance."""

    def __init__(
        self,
        scenario: str | Path | Scenario = "paper",
        control_mode: ControlMode = "formation",
        render_mode: str | None = None,
        duration: float | None = None,
        max_shift: float = 2.0,
        solve_times_in_info: bool = False,
        width: int | None = None,
        height: int | None = None,
        camera: str | None = None,
    ) -> None:
        if control_mode not in CONTROL_MODES:
            raise ValueError(f"control_mode must be one of {CONTROL_MODES}, got {control_mode!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        if not (is_real(max_shift) and math.isfinite(max_shift) and max_shift > 0.0):
            raise ValueError(f"max_shift must be a positive distance (m), got {max_shift!r}")
        if not isinstance(scenario, Scenario | str | Path):
            raise ValueError(
                "scenario must be a built-in scenario name, a path to a scenario file or a "
                f"Scenario, got {scenario!r}"
            )
        loaded = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        if duration is not None:
            if not (
                is_real(duration) and math.isfinite(duration) and duration >= loaded.control_period
            ):
                raise ValueError(
                    f"duration must be None or a time (s) of at least one control period "
                    f"({loaded.control_period} s), got {duration!r}"
                )
            # settle_s (when formation errors start to count) must lie inside the run.
            settle = loaded.settle_s if loaded.settle_s < duration else 0.0
            loaded = loaded.with_overrides(duration=float(duration), settle_s=settle)
        self.scenario = loaded
        self.control_mode: ControlMode = control_mode
        self.render_mode = render_mode
        self.max_shift = float(max_shift)
        self.solve_times_in_info = solve_times_in_info
        self.metadata = {**self.metadata, "render_fps": 1.0 / loaded.control_period}
        self.max_steps = loaded.control_steps
        video = loaded.video
        self._frame_size = (
            _pixels("width", video.width if width is None else width),
            _pixels("height", video.height if height is None else height),
        )
        try:  # the scenario's own bounds on a frame (memory, decoders)
            dataclasses.replace(video, width=self._frame_size[0], height=self._frame_size[1])
        except FieldError as err:
            raise ValueError(f"{err.field}: {err}; allowed: {err.allowed}") from err
        self._camera = video.camera if camera is None else camera

        self.sim = Simulation(loaded)
        world = self.sim.world
        camera_id(world.model, self._camera)  # an unknown camera fails here, not at render()
        n, m = world.n_vehicles, len(world.obstacles)
        self.n_vehicles = n
        mpc = loaded.mpc
        self._arena_low = np.asarray(mpc.r_min, dtype=float)
        self._arena_high = np.asarray(mpc.r_max, dtype=float)
        self._actions = ActionMap.build(control_mode, loaded, world, self.max_shift)
        self.action_space = spaces.Box(-1.0, 1.0, shape=self._actions.shape, dtype=np.float32)
        self._observation_boxes = _observation_boxes(self._arena_low, self._arena_high, n, m)
        self.observation_space = spaces.Dict(dict(self._observation_boxes))
        self._pushes: list[tuple[int, NDArray[np.float64], float]] = []
        self._renderer: FrameRenderer | None = None
        self._ended: str | None = "the environment has not been reset yet"
        self._last_observation: Observation | None = None

    # ------------------------------------------------------------------ Gymnasium API

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Observation, dict[str, Any]]:
        """Back to t = 0; the simulation seed is drawn from ``np_random``. No options.

        Raises:
            ValueError: ``options`` other than None or an empty dict (none is understood).
        """
        if options is not None and (not isinstance(options, dict) or options):
            names = sorted(options, key=repr) if isinstance(options, dict) else options
            raise ValueError(
                f"reset: options must be None or empty (this environment takes no options), "
                f"got {names!r}"
            )
        super().reset(seed=seed)
        self.sim.reset(seed=int(self.np_random.integers(2**31 - 1)))
        self._pushes = []
        self._ended = None
        self._last_observation = self._observation()
        return self._last_observation, {"time": self.sim.time}

    def step(self, action: ArrayLike) -> tuple[Observation, float, bool, bool, dict[str, Any]]:
        """One control period with ``action`` (see the class docstring).

        Raises:
            gymnasium.error.ResetNeeded: before the first reset or after the episode ended.
            ValueError: an action that is not real, finite numbers of the action's shape.
        """
        if self._ended is not None:
            raise ResetNeeded(f"step() called but {self._ended}: call reset() first")
        overrides = self._actions.overrides(action, self._push_forces())
        try:
            report = self.sim.step(overrides)
        except DivergenceError as err:
            return self._diverged(str(err))
        world = self.sim.world
        positions = np.array([world.position(i) for i in range(self.n_vehicles)])
        out_of_arena = self.sim.left_arena.copy()  # the summary's test, at every physics step
        terms = self._reward_terms(report, positions, out_of_arena)
        terminated = bool(report.new_contacts > 0 or out_of_arena.any())
        truncated = not terminated and self.sim.k >= self.max_steps
        info = self._info(report, out_of_arena, terms)
        if terminated or truncated:
            info |= self._end("terminated" if terminated else "truncated")
        self._last_observation = self._observation()
        return self._last_observation, float(sum(terms.values())), terminated, truncated, info

    def render(self) -> NDArray[np.uint8] | None:
        """The current frame (height, width, 3) uint8 when ``render_mode="rgb_array"``.

        Draws each vehicle's flown path this episode and, in the MPC modes, its predicted
        horizon, plus each obstacle's box inflated by the protection radius.
        """
        if self.render_mode is None:
            return None
        if self._renderer is None:
            width, height = self._frame_size
            self._renderer = FrameRenderer(
                self.sim.world,
                width=width,
                height=height,
                camera=self._camera,
                safety_margin=self.scenario.mpc.protection_radius,
            )
        uses_mpc = self.control_mode in ("formation", "position")
        predictions = self.sim.predictions if uses_mpc else []
        return self._renderer.render(self.sim.trails(), predictions).copy()

    def close(self) -> None:
        """Free the renderer; may be called more than once."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------------ scripting

    def push(self, vehicle: int, force: ArrayLike, duration: float) -> None:
        """Add an external force on a vehicle's CoM for the next ``duration`` seconds.

        Args:
            vehicle: vehicle index.
            force: world-frame force (N), added to the scenario's disturbances; its
                magnitude at most ``MAX_PUSH_THRUST_RATIO`` (10) times the sum of the vehicle's
                largest rotor thrusts (``World.total_thrust``, 320 N for
                ``assets/quadrotor.xml``): no controller can oppose more.
            duration: how long it acts from the current time (s), > 0; rounded up to whole
                control periods. Cleared by ``reset``.
        """
        if self._ended is not None:  # a push before reset would be cleared by it unseen
            raise ResetNeeded(f"push() called but {self._ended}: call reset() first")
        if not is_whole(vehicle) or not 0 <= vehicle < self.n_vehicles:
            raise ValueError(
                f"vehicle must be in 0..{self.n_vehicles - 1} (an integer index), got {vehicle!r}"
            )
        wrong = f"force must be 3 finite newtons (world frame), got {force!r}"
        try:
            value = np.asarray(force, dtype=float)
        except (TypeError, ValueError) as err:
            raise ValueError(wrong) from err
        if value.shape != (3,) or not np.all(np.isfinite(value)):
            raise ValueError(wrong)
        bound = limits.MAX_PUSH_THRUST_RATIO * self.sim.world.total_thrust(int(vehicle))
        # the largest component first: the norm of 1e300 N would overflow
        if float(np.max(np.abs(value))) > bound or float(np.linalg.norm(value)) > bound:
            raise ValueError(
                f"force must be at most {bound:g} N in magnitude ({limits.PUSH_REASON}), "
                f"got {force!r}"
            )
        if not (is_real(duration) and math.isfinite(duration) and duration > 0.0):
            raise ValueError(f"duration must be a positive time (s, a number), got {duration!r}")
        self._pushes.append((int(vehicle), value, self.sim.time + duration))

    def position_action(self, targets: ArrayLike) -> NDArray[np.float32]:
        """The ``position``-mode action that commands CoM ``targets`` (n, 3) (m, world frame);
        targets outside the arena map outside [-1, 1] and are clipped by ``step``."""
        try:
            goal = np.asarray(targets, dtype=float)
        except (TypeError, ValueError) as err:
            raise ValueError(f"targets must be real numbers (m), got {targets!r}") from err
        if goal.shape != (self.n_vehicles, 3) or not np.all(np.isfinite(goal)):
            raise ValueError(
                f"targets must be finite with shape ({self.n_vehicles}, 3), got shape {goal.shape}"
            )
        scaled = 2.0 * (goal - self._arena_low) / (self._arena_high - self._arena_low) - 1.0
        return scaled.astype(np.float32)

    # ------------------------------------------------------------------ internals

    def _end(self, how: str) -> dict[str, Any]:
        """Mark the episode ended; its ``status`` and ``status_reasons`` for ``info``."""
        summary = self.sim.summary()
        self._ended = f"the episode {how} at t = {self.sim.time:.2f} s ({summary['status']})"
        return {"status": summary["status"], "status_reasons": summary["status_reasons"]}

    def _diverged(self, cause: str) -> tuple[Observation, float, bool, bool, dict[str, Any]]:
        """The step in which the physics diverged: terminated, with the cause in ``info``."""
        assert self._last_observation is not None
        info: dict[str, Any] = {
            "time": self.sim.time,
            "divergence": cause,
            "contacts": 0,
            "contacts_total": self.sim.contacts.count,
            "reward_terms": {"divergence": -DIVERGENCE_PENALTY},
        }
        info |= self._end("terminated")
        return self._last_observation, -DIVERGENCE_PENALTY, True, False, info

    def _push_forces(self) -> NDArray[np.float64] | None:
        """(n, 3) scripted forces for the coming period (N), None when there are none."""
        t = self.sim.time
        self._pushes = [p for p in self._pushes if p[2] > t + 1e-9]
        if not self._pushes:
            return None
        forces = np.zeros((self.n_vehicles, 3))
        for vehicle, force, _ in self._pushes:
            forces[vehicle] += force
        return forces

    def _targets(self) -> NDArray[np.float64]:
        """(n, 3) formation targets ``r_d(t) + rho_i(t)`` at the current time (m)."""
        t = np.array([self.sim.time])
        return np.array([self.sim.formation.target(i, t)[0] for i in range(self.n_vehicles)])

    def _observation(self) -> Observation:
        """The current state, clipped to the observation space (see the class docstring)."""
        world = self.sim.world
        idx = range(self.n_vehicles)
        t = self.sim.time
        corners = [np.concatenate(box.at(t)) for box in world.obstacles]
        values = {
            "position": [world.position(i) for i in idx],
            "velocity": [world.velocity(i) for i in idx],
            "quaternion": [world.quaternion(i) for i in idx],
            "angular_velocity": [world.angular_velocity(i) for i in idx],
            "target": self._targets(),
            "obstacles": np.reshape(corners, (len(corners), 6)),
        }
        boxes = self._observation_boxes
        return {
            key: np.clip(np.asarray(value, dtype=np.float32), boxes[key].low, boxes[key].high)
            for key, value in values.items()
        }

    def _reward_terms(
        self, report: PeriodReport, positions: NDArray[np.float64], out_of_arena: NDArray[np.bool_]
    ) -> dict[str, float]:
        distance = np.linalg.norm(positions - self._targets(), axis=1)
        clearances = np.concatenate((report.clearance_obstacle, report.clearance_vehicles))
        return {
            "tracking": 0.0 - float(distance.mean()),
            "safety": 0.0 - float(np.maximum(0.0, 1.0 - clearances / WARNING_CLEARANCE).sum()),
            "contact": 0.0 - CONTACT_PENALTY * report.new_contacts,
            "arena": -ARENA_PENALTY if out_of_arena.any() else 0.0,
        }

    def _info(
        self, report: PeriodReport, out_of_arena: NDArray[np.bool_], terms: dict[str, float]
    ) -> dict[str, Any]:
        stats = [None if s is None else s.stats for s in report.mpc]
        info: dict[str, Any] = {
            "time": report.t_end,
            "clearance_obstacle": report.clearance_obstacle.copy(),
            "clearance_vehicles": report.clearance_vehicles.copy(),
            "pairs": list(self.sim.pairs),
            "contacts": report.new_contacts,
            "contacts_total": self.sim.contacts.count,
            "out_of_arena": out_of_arena,
            "solver_status": tuple("not_run" if s is None else s.status.value for s in stats),
            "solver_nodes": np.array([0 if s is None else s.nodes for s in stats]),
            "plan_source": tuple("not_run" if s is None else s.source.value for s in stats),
            "reward_terms": terms,
        }
        if self.solve_times_in_info:
            info["solve_time_s"] = np.array([0.0 if s is None else s.compute_time_s for s in stats])
        return info


def _pixels(name: str, value: Any) -> int:
    """``value`` checked as a frame size: a positive even whole number of pixels."""
    if not is_whole(value) or value <= 0:
        raise ValueError(f"{name} must be a positive even number of pixels, got {value!r}")
    if value % 2:
        raise ValueError(f"{name} must be even (H.264 yuv420p), got {value}")
    return int(value)


def _observation_boxes(
    arena_low: NDArray[np.float64], arena_high: NDArray[np.float64], n: int, m: int
) -> dict[str, spaces.Box]:
    """The bounds of every observation for ``n`` vehicles and ``m`` boxes, positions within
    the arena corners (3,) (m) grown by ``POSITION_MARGIN`` (see the class docstring)."""
    low = arena_low - POSITION_MARGIN
    high = arena_high + POSITION_MARGIN
    return {
        "position": _box(np.tile(low, (n, 1)), np.tile(high, (n, 1))),
        "velocity": _box(np.full((n, 3), -SPEED_LIMIT), np.full((n, 3), SPEED_LIMIT)),
        "quaternion": _box(np.full((n, 4), -1.0), np.ones((n, 4))),
        "angular_velocity": _box(
            np.full((n, 3), -BODY_RATE_LIMIT), np.full((n, 3), BODY_RATE_LIMIT)
        ),
        "target": _box(np.tile(low, (n, 1)), np.tile(high, (n, 1))),
        "obstacles": _box(np.tile(np.r_[low, low], (m, 1)), np.tile(np.r_[high, high], (m, 1))),
    }


def _box(low: NDArray[np.float64], high: NDArray[np.float64]) -> spaces.Box:
    """A float32 Box with the given bounds."""
    return spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
