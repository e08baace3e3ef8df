"""Compose the MuJoCo world: the arena scene plus n quadrotors plus box obstacles.

Frames and units: world frame z-up, metres, seconds, newtons; quaternions (w, x, y, z).
Each vehicle i is ``assets/quadrotor.xml`` attached with ``dm_control.mjcf`` under the name
prefix ``"quad{i}/"``; its free joint sits on the attachment frame body ``"quad{i}/"``, whose
origin coincides with the vehicle's centre of mass (CoM). All element ids are looked up once,
when the world is built.

Timing: the attitude loop runs once per physics step, the position MPC once per control period
(20 ms); the physics step must divide the control period exactly (:class:`TimingError`).

Divergence: a :class:`World` turns MuJoCo's silent auto-reset off (``mjDSBL_AUTORESET``);
:meth:`World.divergence` names what went wrong after a step (:mod:`mjformation.divergence`).
"""

from __future__ import annotations

import functools
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from dm_control import mjcf
from numpy.typing import ArrayLike, NDArray

from mjformation.divergence import divergence
from mjformation.obstacles import Box

logger = logging.getLogger(__name__)

ASSETS_DIR = Path(__file__).resolve().parent / "assets"
QUADROTOR_XML = ASSETS_DIR / "quadrotor.xml"
SCENE_XML = ASSETS_DIR / "scene_obstacle.xml"

DEFAULT_PHYSICS_STEP = 0.002
"""Default physics (and attitude-loop) step (s): 10 steps per 20 ms control period.

The attitude loop's natural frequency is 30 rad/s (``mjformation.vehicle.attitude``); at 2 ms
the sampled PD loop has ``omega_n h = 0.06`` and a zero-order-hold phase lag of about 1.3 deg
at its 22 rad/s bandwidth, i.e. it behaves like the continuous design; RK4 is far inside its
stability region and floor contacts stay well resolved. The paper's own setting (RK4 at
20 ms, the attitude loop sampled at 50 Hz) also runs stably (tested), with more lag."""

CONTROL_PERIOD = 0.02
"""The paper's control period Ts (s)."""

INTEGRATORS = {
    "Euler": mujoco.mjtIntegrator.mjINT_EULER,
    "RK4": mujoco.mjtIntegrator.mjINT_RK4,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}
"""Integrator names accepted by :func:`build_world` (MJCF spelling)."""

_N_ROTORS = 4
_VEHICLE_BODY = "quadrotor"
_INITIAL_KEY = "initial"
SCENE_OBSTACLE = "obstacle"
_FOLLOW_CAMERA = "follow"


class TimingError(ValueError):
    """The physics step does not divide the control period into a whole number of steps."""


def steps_per_period(physics_step: float, control_period: float) -> int:
    """Number of physics steps per control period, checked to be a whole number.

    Args:
        physics_step: MuJoCo time step (s), > 0.
        control_period: control period (s), > 0.

    Returns:
        ``round(control_period / physics_step)`` when it reproduces the period to a relative
        1e-9 (so 0.002 and 0.02 / 3 pass, 0.003 does not).

    Raises:
        TimingError: if either value is not positive and finite or the ratio is not an integer.
    """
    if not (math.isfinite(physics_step) and physics_step > 0.0):
        raise TimingError(f"physics_step must be a positive number of seconds, got {physics_step}")
    if not (math.isfinite(control_period) and control_period > 0.0):
        raise TimingError(
            f"control_period must be a positive number of seconds, got {control_period}"
        )
    n = round(control_period / physics_step)
    if n < 1 or abs(n * physics_step - control_period) > 1e-9 * control_period:
        raise TimingError(
            f"physics_step={physics_step} s does not divide control_period={control_period} s "
            f"(ratio {control_period / physics_step:.6g}); choose physics_step = "
            f"control_period / k for a whole k, e.g. {control_period / max(n, 1):.6g} s"
        )
    return n


def _lowest_point(model: mujoco.MjModel, data: mujoco.MjData, geom: int) -> float:
    """World z (m) of the lowest point of a box, sphere, capsule or cylinder geom (exact)."""
    rot = data.geom_xmat[geom].reshape(3, 3)
    zrow = rot[2]  # world z of the geom's axes
    size = model.geom_size[geom]
    centre = float(data.geom_xpos[geom][2])
    gtype = model.geom_type[geom]
    if gtype == mujoco.mjtGeom.mjGEOM_BOX:
        return centre - float(np.abs(zrow) @ size)
    if gtype == mujoco.mjtGeom.mjGEOM_SPHERE:
        return centre - float(size[0])
    if gtype == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return centre - abs(float(zrow[2])) * float(size[1]) - float(size[0])
    if gtype == mujoco.mjtGeom.mjGEOM_CYLINDER:
        radial = math.sqrt(max(0.0, 1.0 - float(zrow[2]) ** 2))
        return centre - abs(float(zrow[2])) * float(size[1]) - radial * float(size[0])
    raise ValueError(
        f"geom {model.geom(geom).name!r} of {QUADROTOR_XML.name}: collision geom type {gtype} "
        "not supported for the landing height; use box, sphere, capsule or cylinder"
    )


TILT_AXES = 72
"""Horizontal tilt axes (evenly spaced headings, 5 deg apart) over which
:func:`depth_below_com` takes the worst case: exact for this asset, whose legs and propellers
lie on that grid (45 and 0 deg), a lower bound for geometry off it."""


@functools.cache
def depth_below_com(tilt_deg: float) -> float:
    """Largest depth (m) of the vehicle's collision geometry below its CoM when tilted by
    ``tilt_deg`` about any horizontal axis (the worst of :data:`TILT_AXES` headings). At
    0 deg it is the landing height; at the tilt limit it is how far above the floor a flying
    CoM must stay for nothing to touch it."""
    model = mujoco.MjModel.from_xml_path(str(QUADROTOR_XML))
    data = mujoco.MjData(model)
    body = model.body(_VEHICLE_BODY).id
    collision = [
        g
        for g in range(model.ngeom)
        if model.geom_bodyid[g] == body and (model.geom_contype[g] or model.geom_conaffinity[g])
    ]
    half = math.radians(tilt_deg) / 2.0
    depth = 0.0
    for heading in np.linspace(0.0, 2.0 * math.pi, TILT_AXES, endpoint=False):
        data.qpos[3:7] = [
            math.cos(half),
            *(math.sin(half) * np.array([np.cos(heading), np.sin(heading), 0.0])),
        ]
        mujoco.mj_kinematics(model, data)
        com_z = float(data.xipos[body][2])
        depth = max(depth, com_z - min(_lowest_point(model, data, g) for g in collision))
    return depth


LANDING_HEIGHT = depth_below_com(0.0)
"""CoM height (m) of a vehicle resting upright on the floor, from the collision geometry of
``assets/quadrotor.xml`` (the bottoms of the landing legs)."""


@dataclass(frozen=True)
class VehicleHandles:
    """Ids of one vehicle's elements in the compiled model (looked up once).

    Attributes:
        index: vehicle index i.
        prefix: MJCF name prefix, ``"quad{i}/"``.
        root_body_id: attachment frame body carrying the free joint.
        body_id: the rigid body with the vehicle's inertia (same pose as the root body).
        qpos_adr: address of the free joint in qpos (position xyz, then quaternion wxyz).
        qvel_adr: address in qvel (world linear velocity, then body-frame angular velocity).
        actuator_ids: the four rotor ``motor`` actuators, rotor order 0..3.
        rotor_site_ids: the four rotor sites (thrust along each site's +z).
        geom_ids: the collision geoms (enclose hub, arms, propellers and legs).
        sensor_adr: sensordata address of "gyro", "accelerometer" and "orientation".
    """

    index: int
    prefix: str
    root_body_id: int
    body_id: int
    qpos_adr: int
    qvel_adr: int
    actuator_ids: NDArray[np.intp]
    rotor_site_ids: NDArray[np.intp]
    geom_ids: NDArray[np.intp]
    sensor_adr: dict[str, int]


class World:
    """A compiled scene with n vehicles, its data and the element ids, read by name once.

    Attributes:
        model: the compiled ``mujoco.MjModel``.
        data: its ``mujoco.MjData``.
        n_vehicles: number of vehicles n.
        obstacles: the boxes in the scene, in the order of ``obstacle_geom_ids``.
        physics_step: MuJoCo time step (s).
        control_period: control period (s).
        steps_per_period: physics steps per control period.
        vehicles: one :class:`VehicleHandles` per vehicle.
        com_qpos_adr: (n,) address of each vehicle's CoM position in ``qpos``.
        obstacle_geom_ids: geom id of each obstacle.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        obstacles: Sequence[Box],
        physics_step: float,
        control_period: float,
    ) -> None:
        self.model = model
        model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET  # see the module doc
        self.data = mujoco.MjData(model)
        self.physics_step = physics_step
        self.control_period = control_period
        self.steps_per_period = steps_per_period(physics_step, control_period)
        self.obstacles = list(obstacles)
        self.obstacle_geom_ids = np.array([model.geom(b.name).id for b in self.obstacles], int)
        self._mocap = [
            (int(model.body_mocapid[model.geom_bodyid[g]]), box)
            for g, box in zip(self.obstacle_geom_ids, self.obstacles, strict=True)
            if np.any(box.velocity != 0.0)
        ]
        self.vehicles: list[VehicleHandles] = []
        i = 0
        while mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"quad{i}/") >= 0:
            self.vehicles.append(_vehicle_handles(model, i))
            i += 1
        self.n_vehicles = len(self.vehicles)
        self.com_qpos_adr = np.array([h.qpos_adr for h in self.vehicles], dtype=np.int64)
        self._key = model.key(_INITIAL_KEY).id
        self.reset()

    def reset(self) -> None:
        """Restore the initial state: vehicles at rest at their initial positions, rotors at
        hover thrust, obstacles at their t = 0 positions, time 0."""
        mujoco.mj_resetDataKeyframe(self.model, self.data, self._key)
        self.move_obstacles()
        mujoco.mj_forward(self.model, self.data)

    def divergence(
        self, arena_low: ArrayLike | None = None, arena_high: ArrayLike | None = None
    ) -> str | None:
        """The first sign of divergence, or None (:func:`mjformation.divergence.divergence`)."""
        return divergence(self, arena_low, arena_high)

    def move_obstacles(self) -> None:
        """Place the moving (mocap) obstacles at their positions at the current ``data.time``."""
        for mocap_id, box in self._mocap:
            self.data.mocap_pos[mocap_id] = box.center + box.velocity * self.data.time

    def position(self, i: int) -> NDArray[np.float64]:
        """CoM position of vehicle i in the world frame (m), shape (3,)."""
        a = self.vehicles[i].qpos_adr
        return self.data.qpos[a : a + 3].copy()

    def velocity(self, i: int) -> NDArray[np.float64]:
        """CoM velocity of vehicle i in the world frame (m/s), shape (3,)."""
        a = self.vehicles[i].qvel_adr
        return self.data.qvel[a : a + 3].copy()

    def quaternion(self, i: int) -> NDArray[np.float64]:
        """Attitude of vehicle i, body to world, unit quaternion (w, x, y, z).

        The stored quaternion over its 2-norm, the squares summed in the order w, x, y, z (not
        BLAS's dot, whose order depends on the CPU's kernel), so the result is the same on
        every machine.
        """
        a = self.vehicles[i].qpos_adr
        w, x, y, z = self.data.qpos[a + 3 : a + 7].tolist()
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        return np.array([w / norm, x / norm, y / norm, z / norm])

    def rotation(self, i: int) -> NDArray[np.float64]:
        """Rotation matrix of vehicle i, body to world (columns: body axes in world), (3, 3)."""
        mat = np.empty(9)
        mujoco.mju_quat2Mat(mat, self.quaternion(i))
        return mat.reshape(3, 3)

    def angular_velocity(self, i: int) -> NDArray[np.float64]:
        """Angular velocity of vehicle i in its body frame (rad/s), shape (3,)."""
        a = self.vehicles[i].qvel_adr
        return self.data.qvel[a + 3 : a + 6].copy()

    def set_rotor_thrusts(self, i: int, thrusts: ArrayLike) -> None:
        """Command the four rotor thrusts of vehicle i (N, rotor order 0..3).

        MuJoCo clamps each to the actuator's ctrlrange (see ``rotor_limits``).

        Raises:
            ValueError: if ``thrusts`` is not 4 finite numbers.
        """
        value = np.asarray(thrusts, dtype=float)
        if value.shape != (_N_ROTORS,) or not np.all(np.isfinite(value)):
            raise ValueError(f"thrusts for vehicle {i} must be 4 finite newtons, got {value}")
        self.data.ctrl[self.vehicles[i].actuator_ids] = value

    def rotor_limits(self, i: int) -> tuple[float, float]:
        """(min, max) thrust of each rotor of vehicle i (N), the actuators' ctrlrange."""
        ranges = self.model.actuator_ctrlrange[self.vehicles[i].actuator_ids]
        return float(ranges[:, 0].max()), float(ranges[:, 1].min())

    def total_thrust(self, i: int) -> float:
        """Sum of the largest thrusts of vehicle i's rotors (N), the ctrlranges' upper ends."""
        return float(self.model.actuator_ctrlrange[self.vehicles[i].actuator_ids, 1].sum())

    def apply_force(self, i: int, force_world: ArrayLike) -> None:
        """Apply an external force (N, world frame) at vehicle i's CoM until changed.

        Uses ``data.xfrc_applied``; the torque part is set to zero.
        """
        value = np.asarray(force_world, dtype=float)
        if value.shape != (3,) or not np.all(np.isfinite(value)):
            raise ValueError(f"force_world for vehicle {i} must be 3 finite newtons, got {value}")
        body = self.vehicles[i].body_id
        self.data.xfrc_applied[body, :3] = value
        self.data.xfrc_applied[body, 3:] = 0.0

    def vehicle_geom_ids(self, i: int) -> NDArray[np.intp]:
        """Collision geom ids of vehicle i."""
        return self.vehicles[i].geom_ids

    def mass(self, i: int) -> float:
        """Total mass of vehicle i (kg), from the compiled model."""
        return float(self.model.body_subtreemass[self.vehicles[i].root_body_id])

    def inertia(self, i: int) -> NDArray[np.float64]:
        """Inertia tensor of vehicle i about its CoM in the body frame (kg m^2), (3, 3)."""
        body = self.vehicles[i].body_id
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, self.model.body_iquat[body])
        r = rot.reshape(3, 3)
        return r @ np.diag(self.model.body_inertia[body]) @ r.T

    @property
    def gravity(self) -> float:
        """Magnitude of gravity (m/s^2), from the model options."""
        return float(np.linalg.norm(self.model.opt.gravity))


def _vehicle_handles(model: mujoco.MjModel, i: int) -> VehicleHandles:
    """Look up vehicle i's elements by name and check its CoM sits at the joint origin."""
    prefix = f"quad{i}/"
    root = model.body(prefix).id
    body = model.body(prefix + _VEHICLE_BODY).id
    if (
        np.any(model.body_pos[body] != 0.0)
        or np.any(model.body_quat[body] != [1.0, 0.0, 0.0, 0.0])
        or np.any(model.body_ipos[body] != 0.0)
    ):
        raise ValueError(
            f"{QUADROTOR_XML.name}: body {_VEHICLE_BODY!r} must have pos 0, identity quat and its "
            "inertial at its origin, so that the free joint's state is the CoM state"
        )
    joint = int(model.body_jntadr[root])
    sensors = {}
    for name in ("gyro", "accelerometer", "orientation"):
        sensors[name] = int(model.sensor_adr[model.sensor(prefix + name).id])
    geoms = [
        g
        for g in range(model.ngeom)
        if model.geom_bodyid[g] == body and (model.geom_contype[g] or model.geom_conaffinity[g])
    ]
    return VehicleHandles(
        index=i,
        prefix=prefix,
        root_body_id=root,
        body_id=body,
        qpos_adr=int(model.jnt_qposadr[joint]),
        qvel_adr=int(model.jnt_dofadr[joint]),
        actuator_ids=np.array([model.actuator(f"{prefix}thrust{j}").id for j in range(4)]),
        rotor_site_ids=np.array([model.site(f"{prefix}rotor{j}").id for j in range(4)]),
        geom_ids=np.array(geoms, dtype=np.intp),
        sensor_adr=sensors,
    )


def _scene_obstacle_box(scene: mjcf.RootElement) -> Box:
    """The scene's own box obstacle as a :class:`Box` (read from its MJCF geom)."""
    geom = scene.find("geom", SCENE_OBSTACLE)
    centre = np.asarray(geom.pos, dtype=float)
    half = np.asarray(geom.size, dtype=float)
    return Box(SCENE_OBSTACLE, centre - half, centre + half)


def _add_obstacle(scene: mjcf.RootElement, box: Box) -> None:
    """Add a box: a static world geom, or a mocap body when the box moves."""
    if np.any(box.velocity != 0.0):
        body = scene.worldbody.add("body", name=box.name, mocap=True, pos=box.center)
        body.add("geom", name=box.name, dclass="obstacle", size=box.half_size)
    else:
        scene.worldbody.add(
            "geom", name=box.name, dclass="obstacle", pos=box.center, size=box.half_size
        )


def build_world(
    initial_positions: Sequence[ArrayLike],
    obstacles: Sequence[Box] | None = None,
    physics_step: float = DEFAULT_PHYSICS_STEP,
    control_period: float = CONTROL_PERIOD,
    integrator: str | None = None,
) -> World:
    """Build the scene with one quadrotor per initial position and the given obstacles.

    Args:
        initial_positions: CoM position of each vehicle in the world frame (m); z may be
            :data:`LANDING_HEIGHT` (resting on the floor). Vehicles start upright, at rest,
            with every rotor at hover thrust (the quadrotor's ``hover`` keyframe ctrl).
        obstacles: ``None`` keeps the scene's paper box named "obstacle"; otherwise exactly
            these boxes (static ones as world geoms, moving ones as mocap bodies, each geom
            named ``box.name``).
        physics_step: MuJoCo time step (s), must divide ``control_period``.
        control_period: control period (s).
        integrator: one of :data:`INTEGRATORS`; ``None`` keeps the scene's RK4.

    Raises:
        TimingError: ``physics_step`` does not divide ``control_period``.
        ValueError: bad positions or integrator name.
    """
    steps_per_period(physics_step, control_period)
    positions = np.asarray(initial_positions, dtype=float)
    if positions.ndim != 2 or positions.shape[1] != 3 or len(positions) == 0:
        raise ValueError(
            f"initial_positions must be a non-empty sequence of (x, y, z) in m, got shape "
            f"{positions.shape}"
        )
    if not np.all(np.isfinite(positions)):
        raise ValueError(f"initial_positions must be finite, got {positions}")
    if integrator is not None and integrator not in INTEGRATORS:
        raise ValueError(f"integrator must be one of {sorted(INTEGRATORS)}, got {integrator!r}")

    scene = mjcf.from_path(str(SCENE_XML))
    scene.option.timestep = physics_step
    if integrator is not None:
        scene.option.integrator = integrator
    if obstacles is None:
        boxes = [_scene_obstacle_box(scene)]
    else:
        boxes = list(obstacles)
        scene.find("geom", SCENE_OBSTACLE).remove()
        for box in boxes:
            _add_obstacle(scene, box)

    _attach_vehicles(scene, positions)
    # The follow camera's scene pos is its offset from the formation CoM (mode "trackcom").
    follow = scene.find("camera", _FOLLOW_CAMERA)
    follow.pos = np.asarray(follow.pos, dtype=float) + positions.mean(axis=0)

    model = mujoco.MjModel.from_xml_string(scene.to_xml_string(), scene.get_assets())
    n, m = len(positions), len(boxes)
    logger.debug("built world: %d vehicles, %d obstacles, step %g s", n, m, physics_step)
    return World(model, boxes, physics_step, control_period)


def _attach_vehicles(scene: mjcf.RootElement, positions: NDArray[np.float64]) -> None:
    """One quadrotor per CoM position (n, 3) (m), upright, at rest, at hover thrust."""
    qpos: list[float] = []
    ctrl: list[float] = []
    for i, position in enumerate(positions):
        quad = mjcf.from_path(str(QUADROTOR_XML))
        quad.model = f"quad{i}"
        hover = quad.find("key", "hover")
        ctrl.extend(hover.ctrl)
        # The free joint must sit on a top-level body: move it onto the attachment frame, and
        # drop the stand-alone keyframe (the scene gets one keyframe for all vehicles).
        quad.find("joint", "root").remove()
        hover.remove()
        frame = scene.worldbody.attach(quad)
        frame.pos = position
        frame.add("freejoint", name="root")
        qpos.extend([*position, 1.0, 0.0, 0.0, 0.0])
    scene.keyframe.add("key", name=_INITIAL_KEY, qpos=qpos, ctrl=ctrl)
