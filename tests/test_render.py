"""Offscreen rendering and MP4 output, decoded back and checked pixel by pixel."""

from __future__ import annotations

import os
import subprocess
import sys
import tracemalloc
from pathlib import Path

import mujoco
import numpy as np
import pytest

from mjformation.render import FrameRenderer, RenderError
from mjformation.video import VideoRecorder, read_video
from mjformation.world import LANDING_HEIGHT, World, build_world

PAPER_START = [(0.5, 0.5, LANDING_HEIGHT), (-0.5, -0.5, LANDING_HEIGHT), (1.5, 1.5, LANDING_HEIGHT)]
TS = 0.02  # control period (s)
SMALL = {"width": 160, "height": 120}


@pytest.fixture(scope="module")
def world() -> World:
    built = build_world(PAPER_START)
    # A 1024 px shadow map instead of the scene's 4096 px makes each frame ~3x cheaper with the
    # software EGL of CI machines; what is drawn is unchanged.
    built.model.vis.quality.shadowsize = 1024
    return built


def _place(world: World, t: float) -> None:
    """Fly every vehicle straight up at 1 m/s: CoM at its start + (0, 0, t) (m)."""
    for i, start in enumerate(PAPER_START):
        adr = world.vehicles[i].qpos_adr
        world.data.qpos[adr : adr + 3] = np.add(start, (0.0, 0.0, t))
    mujoco.mj_forward(world.model, world.data)


def _changed_pixels(a: np.ndarray, b: np.ndarray) -> int:
    """Pixels whose colour differs by more than 30 (of 255) in some channel."""
    return int(np.count_nonzero(np.abs(a.astype(int) - b.astype(int)).max(axis=2) > 30))


@pytest.mark.parametrize(("fps", "frames"), [(30.0, 12), (25.0, 10), (60.0, 24)])
def test_mp4_decodes_with_duration_times_fps_frames(
    world: World, tmp_path: Path, fps: float, frames: int
) -> None:
    """0.4 s captured once per control period: exactly 0.4 s x fps H.264 yuv420p frames (60 fps
    repeats frames of the 50 Hz loop), not blank, differing over time (each stored frame is a
    copy, not a view of the render buffer)."""
    with VideoRecorder(world, tmp_path / "out.mp4", fps=fps, camera="follow", **SMALL) as recorder:
        for k in range(21):  # t = 0, 0.02, ..., 0.4 s
            _place(world, k * TS)
            recorder.capture(k * TS)
        assert not (tmp_path / "out.mp4").exists()  # nothing under the final name until done
        path = recorder.finish()
    video, info = read_video(path)
    assert video.shape == (frames, 120, 160, 3)
    assert (info.codec, info.pixel_format, info.width, info.height) == ("h264", "yuv420p", 160, 120)
    assert info.fps == pytest.approx(fps, rel=1e-3)
    assert min(float(frame.std()) for frame in video) > 10.0
    # The camera tracks the formation's CoM while it climbs 0.4 m: the floor slides in view.
    assert _changed_pixels(video[0], video[-1]) > 500


def test_trail_and_prediction_change_the_image(world: World) -> None:
    """Trail and prediction lines through the field of view alter many pixels (160 x 120)."""
    _place(world, 1.0)
    with FrameRenderer(world, camera="follow", **SMALL) as renderer:
        plain = renderer.render().copy()
        again = renderer.render().copy()
        starts = np.array(PAPER_START)
        trails = [np.linspace(p, np.add(p, (0.0, 0.0, 1.0)), 60) for p in starts]
        with_trails = renderer.render(trails=trails).copy()
        predictions = [
            np.linspace(np.add(p, (0.0, 0.0, 1.0)), np.add(p, (2.0, -2.0, 1.0)), 70) for p in starts
        ]
        with_predictions = renderer.render(predictions=predictions).copy()
    assert _changed_pixels(plain, again) == 0
    assert _changed_pixels(plain, with_trails) > 50  # measured 109
    assert _changed_pixels(plain, with_predictions) > 100  # measured 289


def test_safety_box_is_drawn_around_the_obstacle(world: World) -> None:
    """A 0.3 m safety margin adds a translucent box: pixels around the obstacle change."""
    _place(world, 0.0)
    with FrameRenderer(world, camera="wide", **SMALL) as bare:
        without = bare.render().copy()
    with FrameRenderer(world, camera="wide", safety_margin=0.3, **SMALL) as boxed:
        with_box = boxed.render().copy()
    assert _changed_pixels(without, with_box) > 80  # measured 192


def test_bad_arguments_name_the_field(world: World, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="width must be a positive even"):
        FrameRenderer(world, width=161, height=120)
    with pytest.raises(ValueError, match=r"camera 'top' is not in the scene.*'wide'"):
        FrameRenderer(world, camera="top", **SMALL)
    with pytest.raises(ValueError, match="fps must be a positive"):
        VideoRecorder(world, tmp_path / "unused.mp4", fps=0.0, **SMALL)
    with VideoRecorder(world, tmp_path / "unused.mp4", **SMALL) as recorder:
        assert recorder.capture(0.02) == 0  # the first frame is due at 1/30 s
        with pytest.raises(ValueError, match="no frames to write"):
            recorder.finish()
    assert list(tmp_path.iterdir()) == []  # the closed recorder left no temporary


def test_frames_are_streamed_not_held(world: World, tmp_path: Path) -> None:
    """120 frames of 320 x 240 (27.6 MB of RGB) go to ffmpeg as they are rendered: Python's
    allocations grow by less than 3 MB (measured 0.3 MB; holding the frames costs 27.6 MB)."""
    with VideoRecorder(world, tmp_path / "long.mp4", width=320, height=240) as recorder:
        tracemalloc.start()
        try:
            for k in range(1, 121):
                recorder.capture(k / recorder.fps)
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        recorder.finish()
    assert recorder.frame_count == 120
    assert peak < 3e6, f"{peak / 1e6:.1f} MB allocated while capturing"
    video, _ = read_video(tmp_path / "long.mp4")
    assert video.shape == (120, 240, 320, 3)


def test_closing_before_finish_kills_ffmpeg_and_leaves_no_file(
    world: World, tmp_path: Path
) -> None:
    """An interrupted recording (close without finish, as on Ctrl-C or an error): neither the
    final MP4 nor a temporary remains, and the encoder process is gone."""
    recorder = VideoRecorder(world, tmp_path / "cut.mp4", **SMALL)
    for k in range(1, 31):
        recorder.capture(k / recorder.fps)
    encoder = recorder._encoder
    assert encoder is not None and encoder._process is not None
    process = encoder._process
    assert [p.name for p in tmp_path.iterdir()] != []  # the temporary being written
    recorder.close()
    recorder.close()
    assert process.poll() is not None  # ffmpeg was killed and reaped
    assert list(tmp_path.iterdir()) == []


def test_oversized_frame_names_the_size_not_the_backend() -> None:
    """100000 px wide: the GL starts but cannot hold the image; the error says so (it used to
    ask for libegl, which is installed). Own world: the renderer raises its offscreen size."""
    with pytest.raises(RenderError, match=r"cannot make a 100000 x 480 px.*smaller width"):
        FrameRenderer(build_world(PAPER_START), width=100000, height=480)


def test_missing_gl_backend_raises_render_error_naming_the_fix() -> None:
    """GLFW without a display cannot start: RenderError says to use MUJOCO_GL=egl."""
    script = (
        "from mjformation.render import FrameRenderer, RenderError\n"
        "from mjformation.world import build_world\n"
        "try:\n"
        "    FrameRenderer(build_world([(0, 0, 1)]), width=64, height=48)\n"
        "except RenderError as err:\n"
        "    print(err)\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env.update(MUJOCO_GL="glfw", PYOPENGL_PLATFORM="")
    result = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=60
    )
    assert "MUJOCO_GL=egl" in result.stdout, result.stderr
    assert "libegl1" in result.stdout
