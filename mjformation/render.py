"""Offscreen rendering of a formation flight and MP4 output.

Rendering runs headless through the GL backend chosen by ``MUJOCO_GL`` (``egl`` by default, set
in ``mjformation/__init__.py`` before MuJoCo is imported). On top of the MuJoCo scene each frame
draws, as extra scene geoms:

- the path flown by each vehicle (a trail of CoM positions, world frame, m);
- the MPC's predicted horizon of each vehicle (thinner, translucent);
- each obstacle's inflated safety box (translucent), i.e. the box the CoM constraints keep out of.

`FrameRenderer` renders one frame; `VideoRecorder` samples frames at a fixed video rate along a
simulation and streams them, one by one, to an H.264 / yuv420p MP4 encoder: the ffmpeg binary
shipped by imageio-ffmpeg.
"""

from __future__ import annotations

import abc
import contextlib
import itertools
import logging
import math
import os
import subprocess
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Self

import imageio_ffmpeg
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


class _ClosedOnExit(abc.ABC):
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


class FrameRenderer(_ClosedOnExit):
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
        self._camera = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if self._camera < 0:
            names = [model.camera(i).name for i in range(model.ncam)]
            raise ValueError(f"camera {camera!r} is not in the scene: use one of {names}")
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


class VideoError(RuntimeError):
    """The video encoder failed (e.g. the disk is full); the message quotes ffmpeg."""


class _Encoder:
    """ffmpeg reading raw RGB frames on its stdin, writing H.264 / yuv420p MP4 to ``path``.

    The same encoder settings as ``mediapy.write_video`` (codec h264, qp 20 up to 640 x 480,
    28 above), run directly so that: ffmpeg starts in its own session (a Ctrl-C in the
    terminal reaches this process, which decides, not ffmpeg, which would otherwise finish a
    truncated MP4 that decodes as if complete); its exit status is checked; an abort kills
    it; its messages go to a temporary file, so it never blocks on a full pipe.
    """

    def __init__(self, path: Path, width: int, height: int, fps: float) -> None:
        qp = 20 if width * height <= 640 * 480 else 28
        command = [
            imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-nostdin",
            "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{width}x{height}",
            "-r", str(Fraction(fps).limit_denominator()), "-i", "pipe:0",
            "-an", "-vcodec", "h264", "-pix_fmt", "yuv420p", "-qp", str(qp),
            "-f", "mp4", "-y", str(path),
        ]  # fmt: skip
        self.path = path
        fd, name = tempfile.mkstemp(prefix="mjformation-ffmpeg-", suffix=".log")
        os.unlink(name)  # an anonymous file: gone when its descriptor is closed
        self._log_fd: int | None = fd
        self._process: subprocess.Popen[bytes] | None = subprocess.Popen(
            command, stdin=subprocess.PIPE, stderr=fd, start_new_session=True
        )

    def write(self, frame: NDArray[np.uint8]) -> None:
        """Send one (height, width, 3) uint8 frame (blocks while ffmpeg catches up)."""
        assert self._process is not None and self._process.stdin is not None
        try:
            self._process.stdin.write(np.ascontiguousarray(frame).data)
        except OSError as err:  # ffmpeg has exited: a broken pipe
            self._process.wait()
            raise self._error(f"writing a frame ({err.strerror})") from err

    def finish(self) -> None:
        """Flush and wait for ffmpeg; VideoError when it did not exit cleanly."""
        assert self._process is not None and self._process.stdin is not None
        with contextlib.suppress(OSError):  # a broken pipe: the exit status below says why
            self._process.stdin.close()
        status = self._process.wait()
        if status != 0:
            raise self._error(f"finishing (exit status {status})")
        self._process = None
        self._close_log()

    def abort(self) -> None:
        """Kill ffmpeg if it runs; the partial file is the caller's to delete."""
        if self._process is not None:
            self._process.kill()
            self._process.wait()
            if self._process.stdin is not None:
                with contextlib.suppress(OSError):
                    self._process.stdin.close()
            self._process = None
        self._close_log()

    def _close_log(self) -> None:
        if self._log_fd is not None:
            os.close(self._log_fd)
            self._log_fd = None

    def _error(self, what: str) -> VideoError:
        assert self._log_fd is not None
        size = os.lseek(self._log_fd, 0, os.SEEK_END)
        os.lseek(self._log_fd, max(0, size - 2000), os.SEEK_SET)
        message = os.read(self._log_fd, 2000).decode(errors="replace").strip()
        return VideoError(f"ffmpeg failed {what} for {self.path}: {message or 'no message'}")


class VideoRecorder(_ClosedOnExit):
    """Samples frames of a simulation at a fixed video rate and streams them into an MP4.

    Frame k (k = 1, 2, ...) shows the simulation at time ``k / fps`` (s), taken at the first
    `capture` whose ``sim_time`` reaches it: a run of ``duration`` seconds, captured at least at
    its end, yields exactly ``floor(duration * fps)`` frames, whatever the control period
    (when the control period is longer than a frame interval, the frame is repeated).

    Each frame goes to ffmpeg as it is rendered, nothing is held (memory does not grow with
    the video's length). ffmpeg writes a temporary file next to ``path``; :meth:`finish` moves
    the complete MP4 onto ``path``; :meth:`close` before :meth:`finish` (an error, Ctrl-C)
    kills ffmpeg and deletes the temporary. So ``path`` never holds a partial video.

    Args:
        world: the simulated world.
        path: where the finished MP4 goes.
        width, height: video size (pixels, even).
        fps: video frame rate (frames per simulated second), > 0.
        camera: a scene camera by name, ``"wide"`` or ``"follow"`` (see `FrameRenderer`).
        safety_margin: growth of each obstacle into its drawn safety box (m).
        max_points: most points drawn per trail and per predicted horizon.

    Raises:
        ValueError: bad size, fps, camera or margin.
        RenderError: no GL backend could start.
        OSError: the temporary file cannot be created next to ``path``.
    """

    def __init__(
        self,
        world: World,
        path: str | Path,
        width: int = 640,
        height: int = 480,
        fps: float = 30.0,
        camera: str = "wide",
        safety_margin: float = 0.0,
        max_points: int = 200,
    ) -> None:
        if not (math.isfinite(fps) and fps > 0):
            raise ValueError(f"fps must be a positive number of frames per second, got {fps}")
        self.fps = float(fps)
        self.path = Path(path)
        self.frame_count = 0
        """Frames sent to the encoder so far."""
        self._renderer = FrameRenderer(world, width, height, camera, safety_margin, max_points)
        self._encoder: _Encoder | None = None
        try:
            fd, temp = tempfile.mkstemp(prefix=f".{self.path.name}.", dir=self.path.parent)
            os.close(fd)
            self._encoder = _Encoder(Path(temp), width, height, self.fps)
        except BaseException:
            self.close()
            raise

    def frames_due(self, sim_time: float) -> int:
        """How many frames a `capture` at ``sim_time`` (s) would add."""
        return max(0, math.floor(sim_time * self.fps + 1e-6) - self.frame_count)

    def capture(
        self,
        sim_time: float,
        trails: Sequence[ArrayLike] = (),
        predictions: Sequence[ArrayLike] = (),
    ) -> int:
        """Render the world now if a frame is due at ``sim_time`` (s); returns frames added.

        ``trails`` and ``predictions`` are as in `FrameRenderer.render`.

        Raises:
            VideoError: ffmpeg has failed (e.g. disk full).
        """
        if self._encoder is None:
            raise RuntimeError("capture() after finish() or close(): make a new VideoRecorder")
        due = self.frames_due(sim_time)
        if due:
            image = self._renderer.render(trails, predictions)
            for _ in range(due):
                self._encoder.write(image)
            self.frame_count += due
        return due

    def finish(self) -> Path:
        """Complete the MP4 and move it onto ``path``; returns ``path``.

        Raises:
            ValueError: no frame was captured.
            VideoError: ffmpeg failed (the temporary is deleted by :meth:`close`).
        """
        if self._encoder is None:
            raise RuntimeError("finish() after finish() or close(): make a new VideoRecorder")
        if not self.frame_count:
            raise ValueError(
                f"no frames to write to {self.path}: call capture() with sim_time >= 1/fps "
                f"({1.0 / self.fps:.4f} s) first"
            )
        self._encoder.finish()
        os.replace(self._encoder.path, self.path)
        self._encoder = None
        logger.info(
            "wrote %d frames (%.2f s of video) to %s",
            self.frame_count,
            self.frame_count / self.fps,
            self.path,
        )
        return self.path

    def close(self) -> None:
        """Free the GL context; before :meth:`finish`, also kill ffmpeg and delete the partial
        video. May be called twice."""
        self._renderer.close()
        if self._encoder is not None:
            self._encoder.abort()
            self._encoder.path.unlink(missing_ok=True)
            self._encoder = None


@dataclass(frozen=True)
class VideoInfo:
    """Stream properties of a decoded video.

    Attributes:
        codec: video codec, e.g. ``"h264"``.
        pixel_format: encoded pixel format, e.g. ``"yuv420p"``.
        fps: frame rate (frames per second).
        width, height: frame size (pixels).
    """

    codec: str
    pixel_format: str
    fps: float
    width: int
    height: int


def read_video(path: str | Path) -> tuple[NDArray[np.uint8], VideoInfo]:
    """Decode a video into (frames, height, width, 3) RGB frames and its stream properties.

    Decodes with imageio-ffmpeg's binary directly: ``mediapy.read_video`` passes ``-vsync``,
    an option that ffmpeg 9 (shipped by imageio-ffmpeg 0.8) no longer accepts.
    """
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    width, height = meta["size"]
    frames = [np.frombuffer(raw, dtype=np.uint8).reshape(height, width, 3) for raw in reader]
    info = VideoInfo(
        codec=meta["codec"],
        pixel_format=meta["pix_fmt"].split("(")[0],
        fps=float(meta["fps"]),
        width=width,
        height=height,
    )
    return np.stack(frames) if frames else np.empty((0, height, width, 3), np.uint8), info
