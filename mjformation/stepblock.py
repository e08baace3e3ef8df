"""One control period's physics steps: the work round each ``mj_step`` in two compiled calls,
and the rows it reads, measured once per period.

Before ``mj_step`` (:meth:`StepBlock.start`): every vehicle's inner loop (attitude law and
mixer, :func:`~mjformation.vehicle.kernels.fleet_thrusts`; or the rotor thrusts given), the
step's external push applied, and the state the step starts from read into row ``s``. After
it (:meth:`StepBlock.end`): the signs of divergence (:func:`~mjformation.divergence.first_sign`;
the step is not recorded when one shows), the poses the clearance meter keeps
(:func:`~mjformation.clearance.record_poses`), and the step's rotor forces and body axes. The
rare paths stay in Python: moving obstacles' boxes, the divergence message. These are the
functions the loop called one by one, so the numbers are the same to the last bit; a physics
step's work round MuJoCo is two calls instead of about ten.

The run's meters (CoM rules, arena, extrema, log) then take all the period's rows in one
vectorized pass: every step is still measured, and the numbers are those of measuring step by
step, bit for bit.

Frames and units: world frame, metres, seconds, newtons; quaternions (w, x, y, z).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numba import types as nt
from numpy.typing import ArrayLike, NDArray

from mjformation.clearance import RECORD_POSES_TYPES, ClearanceMeter, record_poses
from mjformation.compiled import jit
from mjformation.divergence import FIRST_SIGN_TYPES, NONE, first_sign, watched
from mjformation.vehicle.inner_loop import InnerLoop
from mjformation.vehicle.kernels import FLEET_THRUSTS_TYPES, fleet_thrusts

if TYPE_CHECKING:
    from mjformation.world import World

Array = NDArray[np.float64]
Index = NDArray[np.int64]

_F1, _F2, _F3 = nt.float64[:], nt.float64[:, :], nt.float64[:, :, :]
_I1, _I2 = nt.int64[:], nt.int64[:, :]
_ROWS = (_F2, _I1, _F1, _F1, _I2, _I2, _F3, _F3, _F3)  # _start_row's arguments after (s, push)


@jit(nt.int64, _F2, *_ROWS)
def _start_row(
    s: int,
    push: Array,
    xfrc: Array,
    body_idx: Index,
    qpos: Array,
    qvel: Array,
    pose_idx: Index,
    vel_idx: Index,
    push_rows: Array,
    pose_rows: Array,
    velocity_rows: Array,
) -> None:
    """Row ``s`` before ``mj_step``: ``push`` (n, 3) (N) applied on each vehicle body
    (``xfrc_applied``, no torque) and kept, the pose and velocity read from ``qpos``/``qvel``."""
    for i in range(body_idx.size):
        for k in range(3):
            xfrc[body_idx[i], k] = push[i, k]
            xfrc[body_idx[i], 3 + k] = 0.0
            push_rows[s, i, k] = push[i, k]
            velocity_rows[s, i, k] = qvel[vel_idx[i, k]]
        for k in range(7):
            pose_rows[s, i, k] = qpos[pose_idx[i, k]]


@jit(nt.int64, _F2, nt.Tuple(_ROWS), nt.Tuple(FLEET_THRUSTS_TYPES))
def _start_with_inner_loop(
    s: int, push: Array, rows: tuple[Any, ...], inner: tuple[Any, ...]
) -> bool:
    """:func:`fleet_thrusts` (its arguments ``inner``; whether every thrust is finite
    returned), then, when they are, :func:`_start_row` (its arguments after ``push``:
    ``rows``)."""
    finite: bool = fleet_thrusts(*inner)
    if finite:  # else nothing is written: the caller raises
        _start_row(s, push, *rows)
    return finite


@jit(
    nt.int64,
    nt.Tuple(FIRST_SIGN_TYPES),
    nt.Tuple(RECORD_POSES_TYPES[1:]),
    _F1,
    _I2,
    _F2,
    _I1,
    _F3,
    _F3,
)
def _end_row(
    s: int,
    signs: tuple[Any, ...],
    poses: tuple[Any, ...],
    force: Array,
    rotor_idx: Index,
    xmat: Array,
    body_idx: Index,
    rotor_rows: Array,
    frame_rows: Array,
) -> bool:
    """Row ``s`` after ``mj_step``, unless :func:`first_sign` (its arguments ``signs``) shows
    divergence (then False, nothing recorded): :func:`record_poses` (``poses``: its arguments
    after ``s``), the rotor forces ``force[rotor_idx]`` (n, 4) (N) and the body frames
    ``xmat[body_idx]`` (n, 9)."""
    sign, _, _ = first_sign(*signs)
    if sign != NONE:
        return False
    record_poses(s, *poses)
    for i in range(body_idx.size):
        for r in range(4):
            rotor_rows[s, i, r] = force[rotor_idx[i, r]]
        for k in range(9):
            frame_rows[s, i, k] = xmat[body_idx[i], k]
    return True


class StepBlock:
    """Rows of the physics steps of one control period (leading dimension: the step).

    Args:
        world: the world whose ``data`` is read and written (its arrays are kept as views).
        steps: physics steps per control period.
        inner_loop: every vehicle's attitude loop and mixer.
        meter: the clearance meter whose poses each step records.
        lost_box: arena corners (3,) (m) a vehicle is lost beyond (by
            :data:`~mjformation.divergence.LOST_MARGIN`).

    Attributes:
        started: steps of the period whose start state is read (``start`` sets it; the
            caller zeroes both counts at the period's start).
        ended: steps of the period that ended normally (``end`` sets it).
        rotor_idx: (n, 4) actuator ids of every vehicle's rotors.
        pose: (steps, n, 7) CoM position (m) and attitude quaternion at each step's start.
        velocity: (steps, n, 3) CoM velocity (m/s) at each step's start.
        push: (steps, n, 3) external force applied during each step (N).
        rotor_force: (steps, n, 4) rotor forces of each step (N, ``actuator_force``).
        body_frame: (steps, n, 9) body-to-world matrices ``xmat`` left by each step.
    """

    def __init__(
        self,
        world: World,
        steps: int,
        inner_loop: InnerLoop,
        meter: ClearanceMeter,
        lost_box: tuple[Array, Array],
    ) -> None:
        n, data = world.n_vehicles, world.data
        handles = world.vehicles
        self.inner_loop, self.meter = inner_loop, meter
        self.rotor_idx = np.array([list(h.actuator_ids) for h in handles], dtype=np.int64)
        self.started = self.ended = 0
        self.pose = np.empty((steps, n, 7))
        self.velocity = np.empty((steps, n, 3))
        self.push = np.empty((steps, n, 3))
        self.rotor_force = np.empty((steps, n, 4))
        self.body_frame = np.empty((steps, n, 9))
        body_idx = np.array([h.body_id for h in handles], dtype=np.int64)
        self._rows = (
            data.xfrc_applied,
            body_idx,
            data.qpos,
            data.qvel,
            np.array([[h.qpos_adr + k for k in range(7)] for h in handles], dtype=np.int64),
            np.array([[h.qvel_adr + k for k in range(3)] for h in handles], dtype=np.int64),
            self.push,
            self.pose,
            self.velocity,
        )
        low, high = (np.ascontiguousarray(b, dtype=float) for b in lost_box)
        if low.shape != (3,) or high.shape != (3,):
            raise ValueError(
                f"StepBlock: lost_box must be two (3,) arena corners (m), got shapes {low.shape} "
                f"and {high.shape}"
            )
        self._signs = (*watched(world), low, high)
        self._ends = (
            meter.pose_rows(),
            data.actuator_force,
            self.rotor_idx,
            data.xmat,
            body_idx,
            self.rotor_force,
            self.body_frame,
        )
        self._inner: tuple[Any, ...] | None = None  # the inner loop's kernel arguments
        self._steps, self._n = steps, n

    def command(self, thrust: ArrayLike, r_des: ArrayLike) -> None:
        """The inner loops' commands for the period's steps: thrust (n,) (N) and desired
        attitude (n, 3, 3) (checked as :meth:`InnerLoop.apply` says)."""
        self._inner = self.inner_loop.arguments(thrust, r_des)

    def start(self, s: int, push: Array, inner_loop: bool = True) -> None:
        """Before ``mj_step``: with ``inner_loop`` every vehicle's rotor thrusts from the
        commands (:meth:`command`) written to ``data.ctrl`` (else ``ctrl`` is left as the caller
        set it); the step's ``push`` (n, 3) (N, on each CoM, no torque) applied; row ``s``: the
        push and the state the step starts from.

        Raises:
            ValueError: if a rotor thrust is not finite (nothing is written), or ``s`` or
                ``push`` do not fit the block.
            RuntimeError: with ``inner_loop`` before any :meth:`command`.
        """
        self._check_step(s)
        push = np.ascontiguousarray(push, dtype=float)
        if push.shape != (self._n, 3):
            raise ValueError(
                f"StepBlock.start: push must be ({self._n}, 3) forces (N), got {push.shape}"
            )
        if not inner_loop:
            _start_row(s, push, *self._rows)
        elif self._inner is None:
            raise RuntimeError("StepBlock.start: give the commands first (StepBlock.command)")
        elif not _start_with_inner_loop(s, push, self._rows, self._inner):
            raise self.inner_loop.not_finite()
        self.started = s + 1

    def end(self, s: int) -> bool:
        """After ``mj_step``: False when :func:`~mjformation.divergence.first_sign` shows
        divergence (nothing recorded; :func:`~mjformation.divergence.divergence` names it);
        else row ``s`` of this block and of the clearance meter (its poses and moving boxes)
        is recorded: the rotor forces and body axes the step left.

        Raises:
            ValueError: unless ``0 <= s < steps``.
        """
        self._check_step(s)
        if not _end_row(s, self._signs, *self._ends):
            return False
        self.meter.record_boxes(s)
        self.ended = s + 1
        return True

    def _check_step(self, s: int) -> None:
        """A ValueError unless row ``s`` exists (the kernels do not bounds-check)."""
        if not 0 <= s < self._steps:
            raise ValueError(f"StepBlock: step s must be in 0..{self._steps - 1}, got {s}")

    def thrust(self, k: int) -> tuple[Array, Array]:
        """Realized thrust of the first ``k`` steps: (k, n) total rotor thrust (N) and the
        (n, 3) sum over the steps of the thrust vectors along body z (N, world)."""
        total = self.rotor_force[:k].sum(axis=2)
        vectors = total[:, :, None] * self.body_frame[:k, :, 2::3]
        summed = np.zeros(vectors.shape[1:])
        for vector in vectors:  # in step order, as accumulated step by step
            summed += vector
        return total, summed
