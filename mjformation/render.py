"""Offscreen rendering of a formation flight and MP4 output.

Rendering runs headless through the GL backend chosen by ``MUJOCO_GL`` (``egl`` by default, set
in ``mjformation/__init__.py`` before MuJoCo is imported). On top of the MuJoCo scene each frame
draws, as extra scene geoms:

- the path flown by each vehicle (a trail of CoM positions, world frame, m);
- the MPC's predicted horizon of each vehicle (thinner, translucent);
- each obstacle's inflated safety box (translucent), i.e. the box the CoM constraints keep out of.

`FrameRenderer` renders one frame; :mod:`mjformation.video` streams frames into MP4s.
"""

from __future__ import annotations

import abc
import itertools
import logging
import os
from collections.abc import Sequence
from types import TracebackType
from typing import TYPE_CHECKING, Self

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from mjformation.world import World

logger = logging.getLogger(__name__)

TRAIL_WIDTH_PX = 3.0
"""Width of the lines drawing a vehicle's flown path (pixels; lines render far faster than
capsules with the software EGL backends of headless machines)."""

PREDICTION_WIDTH_PX = 2.0
"""Width of the lines drawing a vehicle's predicted MPC horizon (pixels)."""

SAFETY_BOX_RGBA = np.array([1.0, 0.55, 0.1, 0.18], dtype=np.float32)
"""Colour of the inflated safety boxes (translucent orange)."""

VEHICLE_RGB = np.array(
    [
        [0.12, 0.47, 0.71],
        [0.84, 0.15, 0.16],
        [0.17, 0.63, 0.17],
        [0.58, 0.40, 0.74],
        [0.55, 0.34, 0.29],
        [0.89, 0.47, 0.76],
        [0.50, 0.50, 0.50],
        [0.74, 0.74, 0.13],
    ],
    dtype=np.float32,
)
"""Trail colour of vehicle i is ``VEHICLE_RGB[i % 8]``."""


class RenderError(RuntimeError):
    """No OpenGL context could be created for offscreen rendering."""


def _make_renderer(
    model: mujoco.MjModel, width: int, height: int, max_geom: int
) -> mujoco.Renderer:
    """A `mujoco.Renderer`, or `RenderError` naming the fix when no GL backend starts."""
    try:
        return mujoco.Renderer(model, height=height, width=width, max_geom=max_geom)
    except (ImportError, OSError, RuntimeError, mujoco.FatalError) as err:
        if "framebuffer is not complete" in str(err):  # the GL started, the size is too large
            raise RenderError(
                f"the GL cannot make a {width} x {height} px offscreen image ({err}); "
                "use a smaller width and height (GL limits are typically 8192 to 16384 px)"
            ) from err
        raise RenderError(
            "no OpenGL context for offscreen rendering "
            f"(MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r}): {err}. "
            "Fix: run with MUJOCO_GL=egl and install the EGL library (Debian/Ubuntu: "
            "apt-get install libegl1), or MUJOCO_GL=osmesa with libosmesa6, set before "
            "mjformation or mujoco is imported."
        ) from err


def _subsample(points: ArrayLike, max_points: int) -> NDArray[np.float64]:
    """At most ``max_points`` rows of ``points`` (K, 3), evenly spaced, first and last kept."""
    array = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(array) <= max_points:
        return array
    keep = np.unique(np.linspace(0, len(array) - 1, max_points).round().astype(int))
    return array[keep]


class ClosedOnExit(abc.ABC):
    """``with`` support for objects holding a GL context: ``close()`` on leaving the block."""

    @abc.abstractmethod
    def close(self) -> None:
        """Free the GL context; may be called more than once."""

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def camera_id(model: mujoco.MjModel, camera: str) -> int:
    """The id of the scene camera named ``camera`` in the compiled ``model``.

    Raises:
        ValueError: no camera of that name (the message lists the scene's cameras).
    """
    found = -1
    if isinstance(camera, str):
        found = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    if found < 0:
        names = [model.camera(i).name for i in range(model.ncam)]
        raise ValueError(f"camera {camera!r} is not in the scene: use one of {names}")
    return int(found)


class FrameRenderer(ClosedOnExit):
    """Renders annotated frames of a `World` offscreen.

    Args:
        world: the simulated world (its ``model`` and ``data`` are read, never written, except
            that the model's offscreen buffer size is raised to at least ``width`` x ``height``).
        width, height: image size (pixels); both even so that yuv420p video can hold them.
        camera: a camera of the scene by name: ``"wide"`` (fixed, whole arena) or ``"follow"``
            (tracks the vehicles' centre of mass).
        safety_margin: growth of each obstacle box into its safety box (m), normally the MPC's
            protection radius; 0 draws no safety box.
        max_points: most points drawn per trail and per predicted horizon (longer ones are
            subsampled evenly).

    Raises:
        ValueError: bad size, unknown camera, negative margin.
        RenderError: no GL backend could start.
    """

    def __init__(
        self,
        world: World,
        width: int = 640,
        height: int = 480,
        camera: str = "wide",
        safety_margin: float = 0.0,
        max_points: int = 200,
    ) -> None:
        for name, value in (("width", width), ("height", height)):
            if value <= 0 or value % 2:
                raise ValueError(f"{name} must be a positive even number of pixels, got {value}")
        if not safety_margin >= 0.0:
            raise ValueError(f"safety_margin must be >= 0 m, got {safety_margin}")
        if max_points < 2:
            raise ValueError(f"max_points must be >= 2, got {max_points}")
        model = world.model
        self._camera = camera_id(model, camera)
        self._world = world
        self._safety_margin = float(safety_margin)
        self._max_points = max_points
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        overlays = 2 * world.n_vehicles * max_points + len(world.obstacles)
        self._renderer: mujoco.Renderer | None = _make_renderer(
            model, width, height, max_geom=model.ngeom + model.nsite + overlays + 500
        )
        self._buffer = np.empty((height, width, 3), dtype=np.uint8)

    @property
    def width(self) -> int:
        """Image width (pixels)."""
        return self._buffer.shape[1]

    @property
    def height(self) -> int:
        """Image height (pixels)."""
        return self._buffer.shape[0]

    def render(
        self,
        trails: Sequence[ArrayLike] = (),
        predictions: Sequence[ArrayLike] = (),
    ) -> NDArray[np.uint8]:
        """The current state of the world as an (height, width, 3) RGB image.

        Args:
            trails: per vehicle, its flown CoM positions (K, 3), world frame (m), oldest first.
            predictions: per vehicle, its predicted CoM positions (N, 3) over the MPC horizon.

        Returns:
            A view of an internal buffer that the next call overwrites: copy it to keep it.
        """
        if self._renderer is None:
            raise RuntimeError("render() after close(): build a new FrameRenderer")
        self._renderer.update_scene(self._world.data, camera=self._camera)
        scene = self._renderer.scene
        self._draw_safety_boxes(scene)
        for i, path in enumerate(trails):
            rgba = np.append(VEHICLE_RGB[i % len(VEHICLE_RGB)], 1.0).astype(np.float32)
            self._draw_polyline(scene, path, TRAIL_WIDTH_PX, rgba)
        for i, path in enumerate(predictions):
            rgba = np.append(0.5 + 0.5 * VEHICLE_RGB[i % len(VEHICLE_RGB)], 0.6).astype(np.float32)
            self._draw_polyline(scene, path, PREDICTION_WIDTH_PX, rgba)
        return self._renderer.render(out=self._buffer)

    def close(self) -> None:
        """Free the GL context; may be called more than once."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def _draw_safety_boxes(self, scene: mujoco.MjvScene) -> None:
        if self._safety_margin <= 0.0:
            return
        data = self._world.data
        for box, geom_id in zip(self._world.obstacles, self._world.obstacle_geom_ids, strict=True):
            geom = self._new_geom(scene)
            mujoco.mjv_initGeom(
                geom,
                mujoco.mjtGeom.mjGEOM_BOX,
                box.half_size + self._safety_margin,
                data.geom_xpos[geom_id],
                data.geom_xmat[geom_id],
                SAFETY_BOX_RGBA,
            )

    def _draw_polyline(
        self, scene: mujoco.MjvScene, points: ArrayLike, width_px: float, rgba: NDArray[np.float32]
    ) -> None:
        path = _subsample(points, self._max_points)
        for start, end in itertools.pairwise(path):
            if np.array_equal(start, end):
                continue
            geom = self._new_geom(scene)
            mujoco.mjv_initGeom(
                geom,
                mujoco.mjtGeom.mjGEOM_LINE,
                np.zeros(3),
                np.zeros(3),
                np.eye(3).ravel(),
                rgba,
            )
            mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_LINE, width_px, start, end)

    @staticmethod
    def _new_geom(scene: mujoco.MjvScene) -> mujoco.MjvGeom:
        if scene.ngeom >= scene.maxgeom:
            raise RuntimeError(f"scene is full ({scene.maxgeom} geoms): lower max_points")
        geom = scene.geoms[scene.ngeom]
        scene.ngeom += 1
        return geom
