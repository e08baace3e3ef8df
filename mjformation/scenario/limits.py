"""Bounds on scenario values, each derived from what the value costs, and the vehicle and scene
facts the checks read from the compiled MuJoCo models (never copied).

Every bound comes with the reason that the error message quotes.
"""

from __future__ import annotations

import functools

import mujoco
import numpy as np

from mjformation import world

# --- time and memory of a run

MIN_CONTROL_PERIOD = 1e-3
"""s. Each control period runs one MIQP per vehicle (milliseconds of CPU each): below 1 ms a
simulated second costs more than 1000 solves per vehicle."""
CONTROL_PERIOD_REASON = (
    "each period solves one MIQP per vehicle; below 1 ms a simulated second costs more than "
    "1000 solves per vehicle"
)

MAX_STEPS_PER_PERIOD = 1000
"""Physics steps per control period: each one runs every vehicle's attitude loop in Python
(tens of microseconds), so 1000 steps (20 us at 20 ms) already cost tens of ms per period."""

LOG_BYTES_PER_VEHICLE_PERIOD = 400
"""Bytes a run's record grows by per vehicle per control period when it logs one state per
period, as the command line does (measured with tracemalloc on ``paper``, 3 vehicles: 56 kB per
simulated second, 375 B, the arrays' doubling included). Logging every physics step
(``Simulation(log_every=1)``) costs about ten times more: the caller's choice."""
MAX_LOG_BYTES = 1024**3
"""Memory the run's record may take (B)."""
MAX_VEHICLE_PERIODS = MAX_LOG_BYTES // LOG_BYTES_PER_VEHICLE_PERIOD
"""Vehicles x control periods of one run: ~2.7e6, e.g. 3 vehicles x 17900 s at 20 ms."""
LOG_REASON = (
    f"the record keeps at least one state per control period per vehicle "
    f"(~{LOG_BYTES_PER_VEHICLE_PERIOD} B), so vehicles x duration / control_period is bounded "
    f"by {MAX_VEHICLE_PERIODS:.3g} ({MAX_LOG_BYTES / 1024**3:.0f} GiB)"
)

# --- MPC size

MAX_HORIZON_PRODUCT = 100_000
"""Largest ``N M``: the prediction matrix G is 3N x 3M (72 N M bytes, 7.2 MB at the bound) and the
check below factors the 3M x 3M cost Hessian."""
MAX_HESSIAN_CONDITION = 1e10
"""Largest condition number of the cost Hessian ``eta G'G + rho I``. It grows like N^5 Ts^4;
at 1e10 a solve with it loses up to 1e10 x 2.2e-16 = 2e-6 relative accuracy, the size of the
default gap tolerance (N = 1000 at 20 ms: 4e9; N = 2000: 1.3e11; N = 20000: 5e17, no longer
positive definite in floating point)."""
MAX_PYRAMID_FACES = 64
"""The inscribed pyramid's thrust loss is 1 - cos(pi / K): 0.12 % at K = 64; more faces only add
rows to every MIQP."""

# --- video

MIN_IMAGE_SIDE = 16
MAX_IMAGE_SIDE = 4096
IMAGE_SIDE_REASON = "H.264 level 5.2's widest frame, which hardware decoders play"
MAX_IMAGE_PIXELS = 4096 * 2304
IMAGE_PIXELS_REASON = (
    "H.264 level 5.2's largest frame, 36864 macroblocks = 4096 x 2304; MuJoCo's offscreen "
    "buffer under EGL (llvmpipe) took 0.8 GB to render it, 2.4 GB at 8192 x 4320, and is "
    "incomplete at 16384 wide"
)
MIN_FPS = 1
MAX_FPS = 240
FPS_REASON = (
    "frames per simulated second; each is rendered and encoded, and 240 Hz is the fastest "
    "common display"
)

# --- sensors and faults

MAX_POSITION_NOISE = 0.1
POSITION_NOISE_REASON = (
    "m; 0.1 m is twice the 0.05 m margin between the protection radius and the vehicle's size"
)
MAX_VELOCITY_NOISE = 0.1
VELOCITY_NOISE_REASON = (
    "m/s; at 0.5 m/s the Kalman filter's velocity estimate jumps by 0.06-0.07 m/s (std) "
    "every period, more than the slew-bounded tube QP can follow: paper braked in 137 of "
    "1500 vehicle-periods, with 0.1 m of position noise too vehicles struck the floor"
)
# --- the scene

MAX_COORDINATE = 1e6
"""m. Box corners within this of the origin: a quarter of a million arenas of 4 m, far more
than any scene; at 1e308 the box's half-sizes overflow to inf (contacts reported at t = 0 with
a clearance of 1 m)."""
COORDINATE_REASON = "larger corners overflow the box's size and centre (1e308 gave inf)"
MAX_SWEEP_SEGMENTS = 1000
"""Segments of a moving box's path, from the start until it has left the arena
(:meth:`~mjformation.obstacles.Box.sweep`): each is one disjunction of six faces in every
commit MIQP, so 1000 already make 6000 face rows; a 1e-9 m step asked for 62 GiB."""
SWEEP_REASON = f"each segment is one disjunction in every commit MIQP: at most {MAX_SWEEP_SEGMENTS}"

# --- scripted commands (Gym env, Overrides)

MAX_PUSH_THRUST_RATIO = 10.0
"""A scripted push (``FormationEnv.push``) is at most this many times the sum of the pushed
vehicle's largest rotor thrusts (32 N for ``assets/quadrotor.xml``, so 320 N)."""
PUSH_REASON = (
    f"at most {MAX_PUSH_THRUST_RATIO:g} x what the vehicle's rotors give together: no "
    "controller can oppose more, and larger forces (1e300 N) only make the physics diverge"
)
THRUST_COMMAND_REASON = (
    "the sum of the rotors' largest thrusts (their actuators' ctrlrange): the vehicle cannot "
    "make more, and larger commands (1e300 N) overflow the attitude loop"
)

MIN_THRUST_SCALE = 0.5
THRUST_SCALE_REASON = (
    "fraction of the commanded thrust the motor delivers: a weakened motor; a dead or nearly "
    "dead rotor is a different vehicle (a quadrotor cannot hover on three)"
)


def landing_height() -> float:
    """CoM height (m) of a vehicle resting on the floor (``mjformation.world.LANDING_HEIGHT``)."""
    return world.LANDING_HEIGHT


@functools.cache
def _quadrotor() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(world.QUADROTOR_XML))


def rotor_count() -> int:
    """Rotors (thrust actuators) of one vehicle, from the compiled quadrotor model."""
    return int(_quadrotor().nu)


def rotors_total_thrust() -> float:
    """Sum of the rotors' largest thrusts (N): the upper ends of the actuators' ``ctrlrange``."""
    return float(np.sum(_quadrotor().actuator_ctrlrange[:, 1]))


@functools.cache
def vehicle_radius() -> float:
    """Radius (m) of the smallest sphere round the CoM that holds every collision geom of one
    vehicle (each geom's bounding sphere, ``geom_rbound``, at its distance from the CoM): 0.303
    m for ``assets/quadrotor.xml``, arm 0.2 m + propeller 0.1 m at 0.03 m up."""
    model = _quadrotor()
    collides = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
    centre = model.body_ipos[model.geom_bodyid]
    reach = np.linalg.norm(model.geom_pos - centre, axis=1) + model.geom_rbound
    return float(np.max(reach[collides]))


@functools.cache
def _scene() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(world.SCENE_XML))


@functools.cache
def scene_cameras() -> tuple[str, ...]:
    """Names of the cameras in the scene (``assets/scene_obstacle.xml``, compiled)."""
    model = _scene()
    return tuple(model.camera(i).name for i in range(model.ncam))


@functools.cache
def scene_names() -> frozenset[str]:
    """Names of the scene's geoms and bodies that stay when a scenario gives its own boxes
    (``assets/scene_obstacle.xml``, compiled; its paper box is replaced): a box may not take
    one, MJCF names are unique per kind."""
    model = _scene()
    geoms = {model.geom(i).name for i in range(model.ngeom)}
    bodies = {model.body(i).name for i in range(model.nbody)}
    return frozenset((geoms | bodies) - {world.SCENE_OBSTACLE, ""})
