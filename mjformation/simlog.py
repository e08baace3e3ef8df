"""What a run records, in bounded memory: the log arrays and the exact extrema.

:class:`Recorder` keeps every ``log_every``-th physics step's state (and every control period's
commands) in preallocated arrays that double when full, so a long run costs a few bytes per
recorded value and no Python object per step; the extrema the summary reports (smallest
clearances, largest realized tilt) are kept over *every* physics step, whatever the rate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mjformation.folds import fold_max, fold_min

Array = NDArray[np.float64]


@dataclass(frozen=True)
class SimLog:
    """Arrays of a run. T = recorded physics steps (every ``log_every``-th), K = control
    periods, n vehicles, P pairs.

    Attributes:
        time: (T,) time of each recorded state (s).
        position: (T, n, 3) CoM positions, world frame (m).
        velocity: (T, n, 3) CoM velocities, world frame (m/s).
        quaternion: (T, n, 4) attitudes, body to world (w, x, y, z).
        tilt_deg: (T, n) realized inclination of the body z axis (deg).
        target: (T, n, 3) desired CoM positions ``r_d + rho_i (+ shift)`` or the position
            overrides (m).
        disturbance: (T, n, 3) external force applied during the step, world frame (N).
        clearance_obstacle: (T, n) vehicle-obstacle clearance (m), capped at ``distmax``.
        clearance_vehicles: (T, P) vehicle-pair clearance (m), capped at ``distmax``.
        pairs: the vehicle pairs (i, j), i < j, of ``clearance_vehicles``.
        distmax: the clearance cap (m).
        control_time: (K,) start of each control period (s).
        thrust_vector: (K, n, 3) commanded thrust vector f, world frame (N).
        commanded_thrust: (K, n) ``|f|`` (N).
        commanded_tilt_deg: (K, n) inclination of f (deg); nan under rotor overrides.
    """

    time: NDArray[np.float64]
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    quaternion: NDArray[np.float64]
    tilt_deg: NDArray[np.float64]
    target: NDArray[np.float64]
    disturbance: NDArray[np.float64]
    clearance_obstacle: NDArray[np.float64]
    clearance_vehicles: NDArray[np.float64]
    pairs: list[tuple[int, int]]
    distmax: float
    control_time: NDArray[np.float64]
    thrust_vector: NDArray[np.float64]
    commanded_thrust: NDArray[np.float64]
    commanded_tilt_deg: NDArray[np.float64]

    def tracking_error(self) -> NDArray[np.float64]:
        """(T, n) distance of each CoM from its target (m)."""
        return np.asarray(np.linalg.norm(self.position - self.target, axis=-1))

    def formation_error(self) -> NDArray[np.float64]:
        """(T, n, 3) shape error: each vehicle's position relative to the formation centroid,
        minus the same for the targets (m). Zero when the formation holds its shape, wherever
        the structure is."""
        actual = self.position - self.position.mean(axis=1, keepdims=True)
        desired = self.target - self.target.mean(axis=1, keepdims=True)
        return np.asarray(actual - desired)


@dataclass
class Extrema:
    """Per-vehicle (or per-pair) extrema over every physics step (inf/-inf: none yet)."""

    clearance_obstacle: Array
    clearance_vehicles: Array
    tilt_deg: Array


class _Columns:
    """Named growable arrays: ``add`` appends one row per name; ``view`` returns copies."""

    def __init__(self, shapes: dict[str, tuple[int, ...]]) -> None:
        self.shapes = shapes
        self.size = 0
        self.data = {k: np.zeros((16, *shape)) for k, shape in shapes.items()}

    def add(self, **values: Array | float | None) -> None:
        """Append one row per name."""
        self.extend(1, **{k: np.asarray(v)[None] for k, v in values.items()})

    def extend(self, rows: int, **blocks: Array) -> None:
        """Append ``rows`` rows per name (each block has that leading dimension)."""
        while self.size + rows > len(next(iter(self.data.values()))):
            self.data = {k: np.concatenate([a, np.zeros_like(a)]) for k, a in self.data.items()}
        for key, block in blocks.items():
            self.data[key][self.size : self.size + rows] = block
        self.size += rows

    def view(self, key: str) -> Array:
        return self.data[key][: self.size].copy()


class Recorder:
    """The log of one run.

    Args:
        n: vehicles.
        pairs: the vehicle pairs of the clearances.
        distmax: the clearance cap (m).
        log_every: record every this-many physics steps (1 = every step; the steps per
            control period = one state per period).
    """

    def __init__(
        self, n: int, pairs: list[tuple[int, int]], distmax: float, log_every: int = 1
    ) -> None:
        if log_every < 1:
            raise ValueError(f"Recorder: log_every must be >= 1 physics step, got {log_every}")
        self.pairs, self.distmax, self.log_every = pairs, distmax, log_every
        p = len(pairs)
        self._states = _Columns(
            {
                "time": (),
                "position": (n, 3),
                "velocity": (n, 3),
                "quaternion": (n, 4),
                "tilt_deg": (n,),
                "target": (n, 3),
                "disturbance": (n, 3),
                "clearance_obstacle": (n,),
                "clearance_vehicles": (p,),
            }
        )
        self._periods = _Columns(
            {
                "control_time": (),
                "thrust_vector": (n, 3),
                "commanded_thrust": (n,),
                "commanded_tilt_deg": (n,),
                "trail": (n, 3),
            }
        )
        self._step = 0
        self.final: tuple[float, Array] = (float("-inf"), np.full(n, np.nan))
        """Time (s) and (n,) tracking errors (m) of the last step seen, logged or not."""
        self._trail_start: Array | None = None
        self.extrema = Extrema(np.full(n, np.inf), np.full(p, np.inf), np.full(n, -np.inf))

    def period_start(self, positions: Array) -> None:
        """The CoM positions (n, 3) at the start of a period (the flown trail)."""
        self._trail_start = positions.copy()

    def period(self, t: float, thrust_vector: Array, thrust: Array, tilt: Array) -> None:
        """One period's commands, at its start time ``t`` (s)."""
        self._periods.add(
            control_time=t,
            thrust_vector=thrust_vector,
            commanded_thrust=thrust,
            commanded_tilt_deg=tilt,
            trail=self._trail_start,
        )

    def states(
        self,
        t: Array,
        position: Array,
        velocity: Array,
        quaternion: Array,
        tilt_deg: Array,
        target: Array,
        disturbance: Array,
        clearance_obstacle: Array,
        clearance_vehicles: Array,
    ) -> None:
        """The states at the start of k consecutive physics steps and their clearances (every
        argument has leading dimension k): every step enters the extrema, every
        ``log_every``-th the log."""
        e = self.extrema
        fold_min(e.clearance_obstacle, clearance_obstacle)
        fold_min(e.clearance_vehicles, clearance_vehicles)
        fold_max(e.tilt_deg, tilt_deg)
        k = len(t)
        self.final = (float(t[-1]), np.linalg.norm(position[-1] - target[-1], axis=-1))
        keep = slice((-self._step) % self.log_every, k, self.log_every)
        rows = len(range(k)[keep])
        if rows:
            self._states.extend(
                rows,
                time=t[keep],
                position=position[keep],
                velocity=velocity[keep],
                quaternion=quaternion[keep],
                tilt_deg=tilt_deg[keep],
                target=target[keep],
                disturbance=disturbance[keep],
                clearance_obstacle=clearance_obstacle[keep],
                clearance_vehicles=clearance_vehicles[keep],
            )
        self._step += k

    def trail(self) -> Array:
        """(K, n, 3) the CoM positions at the start of every recorded period (m)."""
        return self._periods.view("trail")

    def log(self) -> SimLog:
        """The recorded arrays (copies)."""
        s, c = self._states, self._periods
        return SimLog(
            time=s.view("time"),
            position=s.view("position"),
            velocity=s.view("velocity"),
            quaternion=s.view("quaternion"),
            tilt_deg=s.view("tilt_deg"),
            target=s.view("target"),
            disturbance=s.view("disturbance"),
            clearance_obstacle=s.view("clearance_obstacle"),
            clearance_vehicles=s.view("clearance_vehicles"),
            pairs=list(self.pairs),
            distmax=self.distmax,
            control_time=c.view("control_time"),
            thrust_vector=c.view("thrust_vector"),
            commanded_thrust=c.view("commanded_thrust"),
            commanded_tilt_deg=c.view("commanded_tilt_deg"),
        )
