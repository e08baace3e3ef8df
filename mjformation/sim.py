"""The closed loop: n decentralized MPCs, a message bus, the attitude loops and MuJoCo.

Once per control period ``Ts`` (:meth:`Simulation.step`), at ``t = k Ts``:

1. every vehicle ``i`` receives its neighbours' latest plans from the bus (all receive before
   anyone sends, so every vehicle decides on plans made in earlier periods, as on the paper's
   separate computers);
2. its MPC runs on its own measured position and velocity (plus ``[sensors]`` noise), its
   reference ``r_d + rho_i`` over the horizon ``t + j Ts, j = 1..N`` and those plans only: no
   controller reads another vehicle's state. In its commit slot it may replace its committed
   plan (see :mod:`mjformation.mpc.commitment`); otherwise it tracks it;
3. every vehicle sends its committed plan, stamped ``t``, on the bus (the pre-flight rest
   plans are announced at reset);
4. the command ``u`` becomes a thrust magnitude and attitude ``(F, R_des)`` (66)-(68), and for
   every physics step of the period the disturbance forces are applied (``xfrc_applied``),
   the :class:`~mjformation.vehicle.inner_loop.InnerLoop` turns every vehicle's ``(F, R_des)``
   into rotor thrusts from the current attitudes, MuJoCo steps, and the metrics are recorded.

Metrics are taken at every physics step. Positions, velocities, attitudes and the CoM rule
margins are read before ``mj_step``: the state at the start of the step. Clearances and
contacts are measured after ``mj_step`` on the kinematics it leaves in ``data``; under RK4 (the
scene's integrator) those are the step's *end* state, so a logged clearance belongs to the
state one physics step after the logged position. What a step measures is read at the step
and evaluated for all the period's steps in one pass at its end (:mod:`mjformation.stepblock`,
:meth:`~mjformation.clearance.ClearanceMeter.record`). Nothing in the loop depends on wall-clock
time, so a run is bit-identical for the same scenario and seed; planning times are recorded,
never used (unless ``solver.deterministic = false``).

Frames and units: world frame z-up, metres, seconds, newtons; quaternions (w, x, y, z).
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray
from tqdm import tqdm

from mjformation.config import Scenario
from mjformation.divergence import DivergenceError
from mjformation.folds import fold_max, fold_min
from mjformation.formation import Formation
from mjformation.heap import frozen_heap
from mjformation.metrics import (
    DEFAULT_DISTMAX,
    ClearanceMeter,
    ContactEvent,
    ContactMonitor,
    quaternion_tilt_deg,
    thrust_tilt_deg,
)
from mjformation.mpc import CommitSchedule, MPCController, MPCStep
from mjformation.outcome import TILT_TOLERANCE_DEG, assess
from mjformation.overrides import (
    AttitudeCommands,
    Command,
    FormationShift,
    Overrides,
    PositionTargets,
    RotorThrusts,
    validated,
)
from mjformation.period import PeriodMeasures, PeriodReport
from mjformation.rules import RuleMeter, mutual_pairs
from mjformation.scenario import limits
from mjformation.simlog import Recorder, SimLog
from mjformation.stepblock import StepBlock
from mjformation.summary import PlanningTally, RunSummary, summarize
from mjformation.values import is_real, is_whole
from mjformation.vehicle.attitude import thrust_and_attitude
from mjformation.vehicle.inner_loop import InnerLoop
from mjformation.world import World, build_world

logger = logging.getLogger(__name__)

PROGRESS_MIN_DURATION = 2.0
"""Runs longer than this (simulated s) show a progress bar by default (when stderr is a TTY)."""


class Simulation:
    """One scenario in closed loop (see the module docstring for the order of events).

    Args:
        scenario: a validated scenario.
        seed: seed of every random draw (message loss, gusts); None = ``scenario.seed``.
        distmax: clearance cap (m), see :class:`~mjformation.metrics.ClearanceMeter`.
        log_every: record the state every this-many physics steps (1: every step; memory
            then grows by about 1 MB per simulated second for three vehicles). The summary's
            extrema and rule margins cover every step whatever the rate.

    Attributes:
        scenario: the scenario.
        seed: the seed in use.
        world: the MuJoCo world.
        formation: the virtual structure (reference and offsets).
        controllers: one MPC per vehicle.
        inner_loop: the attitude loops + mixers of all vehicles.
        pairs: vehicle pairs (i, j), i < j, of the vehicle clearances.
        predictions: each vehicle's latest predicted CoM trajectory (N+1, 3), m (for video).
        contact_events: every contact event so far.
        planning: running statistics of every vehicle's planning.
        left_arena: (n,) whether each vehicle's CoM has left the arena grown by the
            protection radius.
        realized_thrust_range: (n,) smallest and (n,) largest realized total rotor thrust
            over every physics step so far (N).
    """

    def __init__(
        self,
        scenario: Scenario,
        seed: int | None = None,
        distmax: float = DEFAULT_DISTMAX,
        log_every: int = 1,
    ) -> None:
        if not isinstance(scenario, Scenario):
            raise TypeError(
                f"Simulation: scenario must be a Scenario (load_scenario(name_or_path) gives "
                f"one), got {scenario!r}"
            )
        self.scenario = scenario
        self.log_every = log_every
        self.seed = scenario.seed if seed is None else _seed(seed)
        self.world: World = build_world(
            list(scenario.initial_positions()),
            obstacles=list(scenario.obstacles),
            physics_step=scenario.physics_step,
            control_period=scenario.control_period,
            integrator=scenario.integrator,
        )
        world = self.world
        self.n = world.n_vehicles
        self._max_thrust = tuple(world.total_thrust(i) for i in range(self.n))
        for fault in scenario.rotor_faults:
            # The motor delivers thrust_scale of its command: its gain, not its range (the
            # attitude loop and the command stay unaware; actuator_force shows the truth).
            actuator = world.vehicles[fault.vehicle].actuator_ids[fault.rotor]
            world.model.actuator_gainprm[actuator, 0] *= fault.thrust_scale
        self.formation: Formation = scenario.formation()
        self.configs = [scenario.mpc_config(i, mass=world.mass(i)) for i in range(self.n)]
        self.schedule = CommitSchedule.for_bus(
            self.n,
            scenario.comms.delay_periods,
            scenario.comms.loss_probability,
            scenario.comms.slot_margin,
        )
        self.controllers = [
            MPCController(self.configs[i], list(scenario.obstacles), i, self.schedule)
            for i in range(self.n)
        ]
        # From the tilt limit less the lag the outcome allows on, roll/pitch before thrust:
        # the loop then keeps the realized tilt within the band it is judged by.
        first = [c.tilt_max_deg - TILT_TOLERANCE_DEG for c in self.configs]
        self.inner_loop = InnerLoop(world, roll_pitch_first_deg=first)
        self.clearance_meter = ClearanceMeter(world, distmax)
        self.pairs = self.clearance_meter.pairs
        floor = mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        self._floor_geom = None if floor < 0 else floor
        self._pos_idx = np.array([[h.qpos_adr + k for k in range(3)] for h in world.vehicles])
        mpc = scenario.mpc
        # The arena a vehicle is lost beyond (by LOST_MARGIN), as arrays once, not per step.
        self._lost_box = (np.asarray(mpc.r_min, dtype=float), np.asarray(mpc.r_max, dtype=float))
        self._block = StepBlock(
            world, world.steps_per_period, self.inner_loop, self.clearance_meter, self._lost_box
        )
        self.reset()

    # ------------------------------------------------------------------ lifecycle

    def reset(self, seed: int | None = None) -> None:
        """Back to t = 0: world, controllers, bus, disturbances and logs.

        Args:
            seed: new seed for the random draws; None keeps :attr:`seed`.
        """
        if seed is not None:
            self.seed = _seed(seed)
        self.world.reset()
        self.bus = self.scenario.message_bus(self.seed)
        self.disturbances = self.scenario.disturbance_schedule(self.seed)
        self._sensor_rng = np.random.default_rng(np.random.SeedSequence([self.seed, 2]))
        self.contacts = ContactMonitor(self.world, self._floor_geom)
        for i, controller in enumerate(self.controllers):
            controller.reset(self.world.position(i), self.world.velocity(i))
            # Stamped one period before the first: the pre-flight plan is older than anything
            # sent in period 0, so a receiver that misses vehicle 0's period-0 commit is stale.
            self.bus.announce(controller.broadcast(-self.scenario.control_period))
        self.k = 0
        self.divergence: str | None = None  # cause and time, once diverged
        self._realized_thrust: NDArray[np.float64] | None = None
        self.predictions: list[NDArray[np.float64]] = [
            np.tile(self.world.position(i), (self.configs[i].N + 1, 1)) for i in range(self.n)
        ]
        self.planning = PlanningTally()
        cfg = self.configs[0]
        self.rules = RuleMeter(
            self.scenario.obstacles,
            cfg.protection_radius,
            cfg.safety_distance,
            mutual_pairs(self.scenario.neighbours()),
        )
        start = self.world.data.qpos[self._pos_idx]
        grow = cfg.protection_radius
        self._arena = (
            np.minimum(cfg.r_min, start.min(axis=0)) - grow,
            np.asarray(cfg.r_max) + grow,
        )
        self.left_arena = np.zeros(self.n, dtype=bool)
        self.realized_thrust_range = (np.full(self.n, np.inf), np.full(self.n, -np.inf))
        self.wall_time_s = 0.0
        self.recorder = Recorder(
            self.n, list(self.pairs), self.clearance_meter.distmax, self.log_every
        )

    @property
    def time(self) -> float:
        """Current control time ``k Ts`` (s)."""
        return self.k * self.scenario.control_period

    def trails(self) -> list[NDArray[np.float64]]:
        """Each vehicle's flown CoM path (K + 1, 3), world frame (m), oldest first: its
        position at the start of every control period so far, then now (for video)."""
        now = self.world.data.qpos[self._pos_idx]
        path = np.concatenate([self.recorder.trail(), now[None]])
        return [path[:, i] for i in range(self.n)]

    @property
    def contact_events(self) -> list[ContactEvent]:
        """Every contact event so far."""
        return self.contacts.events

    # ------------------------------------------------------------------ one period

    def step(self, overrides: Overrides | None = None) -> PeriodReport:
        """Advance one control period (``steps_per_period`` physics steps), in phases: plan
        (receive, every MPC, broadcast), substeps (attitude loops and physics, measured at
        every step), record.

        Args:
            overrides: optional replacement commands for this period (see
                :class:`~mjformation.overrides.Overrides`).

        Raises:
            OverrideError: malformed overrides (nothing is simulated).
            DivergenceError: the physics diverged; :attr:`divergence` says how.
        """
        wall_start = time.perf_counter()
        o = validated(overrides if overrides is not None else Overrides(), self.n, self._max_thrust)
        command = o.command
        t = self.k * self.scenario.control_period
        step_times = (
            t + np.arange(self.world.steps_per_period, dtype=float) * self.world.physics_step
        )
        formation = self.formation
        if isinstance(command, FormationShift):
            formation = formation.with_shift(command.shift)
        with frozen_heap():  # no full collector sweep inside a period (mjformation.heap)
            self.recorder.period_start(self.world.data.qpos[self._pos_idx])
            mpc_steps, commands, thrust_vectors = self._plan(t, formation, command)
            targets = self._targets(formation, command, step_times)
            period = self._substeps(step_times, commands, o, targets)
            thrust = np.linalg.norm(thrust_vectors, axis=1)
            tilt = np.array([thrust_tilt_deg(f) for f in thrust_vectors])
            if isinstance(command, RotorThrusts):
                tilt[:] = np.nan
            self.recorder.period(t, thrust_vectors, thrust, tilt)
        self.k += 1
        self.wall_time_s += time.perf_counter() - wall_start
        return PeriodReport(
            t_start=t,
            t_end=self.k * self.scenario.control_period,
            mpc=tuple(mpc_steps),
            commanded_thrust=thrust,
            commanded_tilt_deg=tilt,
            clearance_obstacle=period.obstacle,
            clearance_vehicles=period.vehicles,
            new_contacts=period.new_contacts,
        )

    def _targets(
        self, formation: Formation, command: Command | None, step_times: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """(n, steps, 3) logged targets at the period's physics steps (m)."""
        if not isinstance(command, PositionTargets):
            return formation.targets(step_times)
        return np.repeat(np.asarray(command.targets)[:, None, :], step_times.size, axis=1)

    def _plan(
        self, t: float, formation: Formation, command: Command | None
    ) -> tuple[list[MPCStep | None], list[tuple[float, NDArray[np.float64]]], NDArray[np.float64]]:
        """Plan phase: each vehicle's MPC output (None where overridden), its attitude-loop
        command ``(F, R_des)`` and its commanded thrust vector (n, 3) (N, world)."""
        n, world = self.n, self.world
        mpc_steps: list[MPCStep | None] = [None] * n
        commands: list[tuple[float, NDArray[np.float64]]] = []
        thrust_vectors = np.zeros((n, 3))
        if isinstance(command, RotorThrusts):
            rotor = np.asarray(command.thrusts)
            for i in range(n):
                thrust_vectors[i] = rotor[i].sum() * world.rotation(i)[:, 2]
        elif isinstance(command, AttitudeCommands):
            commands = [(float(f), np.asarray(r)) for f, r in command.commands]
            for i, (magnitude, r_des) in enumerate(commands):
                thrust_vectors[i] = magnitude * r_des[:, 2]
        else:
            goals = command.targets if isinstance(command, PositionTargets) else None
            mpc_steps = list(self._solve_all(t, formation, goals))
            for i, s in enumerate(mpc_steps):
                assert s is not None
                cfg = self.configs[i]
                commands.append(thrust_and_attitude(s.u, cfg.mass, cfg.g))
                thrust_vectors[i] = s.thrust_vector
        return mpc_steps, commands, thrust_vectors

    def _substeps(
        self,
        step_times: NDArray[np.float64],
        commands: list[tuple[float, NDArray[np.float64]]],
        o: Overrides,
        targets: NDArray[np.float64],
    ) -> PeriodMeasures:
        """Substep phase: for every physics step, disturbances, attitude loops (or rotor
        overrides), physics and the step's readings; then every step's measurements, in one
        pass over the period's rows (also when a step raises: the steps before it)."""
        world, n, block = self.world, self.n, self._block
        data, model = world.data, world.model
        rotor = np.asarray(o.command.thrusts) if isinstance(o.command, RotorThrusts) else None
        extra = np.zeros((n, 3)) if o.forces is None else np.asarray(o.forces)
        if rotor is None:
            block.command([f for f, _ in commands], [r for _, r in commands])
        measures = PeriodMeasures.start(n, len(self.pairs))
        block.started = block.ended = 0
        try:
            for s_idx, state_time in enumerate(step_times.tolist()):
                push = self.disturbances.forces(state_time) + extra
                if rotor is not None:
                    data.ctrl[block.rotor_idx] = rotor
                block.start(s_idx, push, inner_loop=rotor is None)
                world.move_obstacles()
                mujoco.mj_step(model, data)
                # Issue 11: stop at the first sign of divergence (the world disables auto-reset).
                if not block.end(s_idx):
                    cause = world.divergence(*self._lost_box)
                    self.divergence = f"t = {state_time:.3f} s: {cause}"
                    raise DivergenceError(self.divergence)
                measures.new_contacts += self.contacts.update(state_time)
        finally:
            self._measure_steps(step_times, targets, measures)
        return measures

    def _measure_steps(
        self, step_times: NDArray[np.float64], targets: NDArray[np.float64], m: PeriodMeasures
    ) -> None:
        """Every step's measurements from the period's rows: the CoM rules and the arena on
        the steps started, realized thrust, tilt, clearances (into ``m``) and the log on the
        steps ended (targets (n, steps, 3), m)."""
        block, n, started, ended = self._block, self.n, self._block.started, self._block.ended
        position = block.pose[:started, :, :3]
        self.rules.update(step_times[:started].tolist(), position)
        outside = (position < self._arena[0]) | (position > self._arena[1])
        self.left_arena |= outside.any(axis=(0, 2))
        if not ended:
            return
        total, summed = block.thrust(ended)
        fold_min(self.realized_thrust_range[0], total)
        fold_max(self.realized_thrust_range[1], total)
        if ended == step_times.size:  # a whole period: the average the MPCs take next
            self._realized_thrust = summed / ended
        clear = self.clearance_meter.measure_recorded(ended)
        m.add(clear[:, :n], clear[:, n:])
        quaternion = block.pose[:ended, :, 3:]
        self.recorder.states(
            step_times[:ended],
            block.pose[:ended, :, :3],
            block.velocity[:ended],
            quaternion,
            quaternion_tilt_deg(quaternion),
            targets[:, :ended].swapaxes(0, 1),
            block.push[:ended],
            clear[:, :n],
            clear[:, n:],
        )

    def _solve_all(self, t: float, formation: Formation, goals: ArrayLike | None) -> list[MPCStep]:
        """Every vehicle's MPC at time ``t``, then every vehicle's broadcast.

        Args:
            t: control time (s).
            formation: the virtual structure to track.
            goals: (n, 3) position targets replacing the formation's, or None.
        """
        inbox = [self.bus.receive(i, t) for i in range(self.n)]
        steps = []
        mpc = self.scenario.mpc  # every vehicle's N and Ts (only the mass differs)
        if goals is None:
            references = formation.targets(t + mpc.Ts * np.arange(1, mpc.N + 1))
        else:
            references = np.repeat(np.asarray(goals, dtype=float)[:, None, :], mpc.N, axis=1)
        for i, controller in enumerate(self.controllers):
            reference = references[i]
            realized = None if self._realized_thrust is None else self._realized_thrust[i]
            true_state = self.world.position(i), self.world.velocity(i)
            position, velocity = self.scenario.sensors.measure(self._sensor_rng, *true_state)
            s = controller.step(t, position, velocity, reference, inbox[i], realized)
            steps.append(s)
            self.planning.add(s.stats)
        for i, s in enumerate(steps):
            self.predictions[i] = s.predicted
            self.bus.send(self.controllers[i].broadcast(t))
        return steps

    # ------------------------------------------------------------------ runs

    def run(
        self,
        duration: float | None = None,
        progress: bool | None = None,
        frame_callback: Callable[[Simulation], None] | None = None,
    ) -> SimLog:
        """Run control periods until ``duration`` (s, default the scenario's) is reached.

        Args:
            duration: total simulated time from t = 0 (s); rounded to whole periods.
            progress: show a tqdm bar on stderr; None = only when stderr is a terminal and
                the run is longer than :data:`PROGRESS_MIN_DURATION`.
            frame_callback: called with the simulation after every period (e.g. to capture
                video frames); its time is excluded from :attr:`wall_time_s`.

        Returns:
            The log of the whole run so far.
        """
        total = self.scenario.duration if duration is None else self._duration(duration)
        periods = max(0, round(total / self.scenario.control_period) - self.k)
        if progress is None:
            progress = sys.stderr.isatty() and total > PROGRESS_MIN_DURATION
        with tqdm(
            total=periods,
            disable=not progress,
            desc=self.scenario.name,
            unit="period",
            file=sys.stderr,
            leave=False,
        ) as bar:
            for _ in range(periods):
                self.step()
                if frame_callback is not None:
                    frame_callback(self)
                bar.update(1)
        return self.log

    def _duration(self, duration: Any) -> float:
        """``duration`` (s) checked as :meth:`run`'s: a finite time >= 0 within the record's
        memory bound (the one the scenario's ``duration`` obeys)."""
        s = self.scenario
        longest = limits.MAX_VEHICLE_PERIODS * s.control_period / s.n_vehicles
        if not is_real(duration) or not 0.0 <= duration <= longest:
            raise ValueError(
                f"Simulation.run: duration must be a number of seconds in [0, {longest:.6g}] "
                f"({limits.LOG_REASON}), got {duration!r}"
            )
        return float(duration)

    @property
    def log(self) -> SimLog:
        """The run so far as arrays (copied), at the recording rate (see ``log_every``)."""
        return self.recorder.log()

    def record(self) -> RunSummary:
        """The run's typed summary (see :func:`~mjformation.summary.summarize`)."""
        return summarize(self)

    def summary(self) -> dict[str, Any]:
        """:meth:`record` in its JSON form, plus ``divergence`` (None, or when and
        why the physics diverged), ``status`` and ``status_reasons`` (see ``outcome``)."""
        summary = self.record().as_dict() | {"divergence": self.divergence}
        return summary | assess(summary).to_json()


def _seed(seed: Any) -> int:
    """``seed`` checked as a scenario's: an integer >= 0 (numpy integers too)."""
    if not is_whole(seed) or seed < 0:
        raise ValueError(f"Simulation: seed must be an integer >= 0, got {seed!r}")
    return int(seed)
