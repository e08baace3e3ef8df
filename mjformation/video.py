"""MP4 video of a simulation: frames streamed to ffmpeg as they are rendered, and decoding.

`VideoRecorder` samples frames of a simulation at a fixed video rate (rendered by
:class:`~mjformation.render.FrameRenderer`) and sends each to an H.264 / yuv420p encoder, the
ffmpeg binary shipped by imageio-ffmpeg, so memory does not grow with the video's length;
`read_video` decodes an MP4 back into frames.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import subprocess
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import TYPE_CHECKING

import imageio_ffmpeg
import numpy as np
from numpy.typing import ArrayLike, NDArray

from mjformation.render import ClosedOnExit, FrameRenderer

if TYPE_CHECKING:
    from mjformation.world import World

logger = logging.getLogger(__name__)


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


class VideoRecorder(ClosedOnExit):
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
