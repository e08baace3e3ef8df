"""The ``mjformation`` command: errors, listing, and the summary file's keys."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mjformation.cli import EXIT_USAGE, main
from mjformation.config import builtin_scenarios
from mjformation.summary import SCHEMA_VERSION
from mjformation.video import read_video

SUMMARY_KEYS = {
    "scenario",
    "seed",
    "duration_s",
    "control_steps",
    "contacts",
    "min_clearance_obstacle_m",
    "min_clearance_vehicles_m",
    "max_tilt_deg",
    "max_commanded_tilt_deg",
    "thrust_command_min_n",
    "thrust_command_max_n",
    "formation_rms_error_m",
    "tracking_rms_error_m",
    "settle_s",
    "planning",
    "rules",
    "vehicles",
    "left_arena",
    "wall_time_s",
    "real_time_factor",
}
"""Summary keys of schema version 2 (more may be added; renaming one bumps the version)."""


def test_unknown_scenario_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "no-such-scenario"]) == EXIT_USAGE == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "paper" in err  # names the allowed built-ins


def test_invalid_scenario_file_names_the_field(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    source = Path(__file__).resolve().parents[1] / "mjformation" / "scenarios" / "paper.toml"
    bad = tmp_path / "bad.toml"
    bad.write_text(source.read_text().replace("duration = 30.0", "duration = -1.0"))
    assert main(["run", str(bad)]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert "bad.toml" in err and "duration" in err


def test_bad_duration_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "paper", "--duration", "0"]) == EXIT_USAGE
    assert "--duration" in capsys.readouterr().err


def test_scenarios_lists_the_builtins(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenarios"]) == 0
    listed = [line.split()[0] for line in capsys.readouterr().out.splitlines()]
    assert listed == builtin_scenarios()


def test_run_writes_the_summary_with_the_issue_keys(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "s.json"
    argv = ["run", "paper", "--duration", "0.1", "--seed", "3", "--summary", str(out)]
    assert main(argv) == 7  # unreached: 0.1 s is too short to arrive
    summary = json.loads(out.read_text())
    assert summary["status"] == "unreached"
    assert summary.keys() >= SUMMARY_KEYS
    assert (summary["scenario"], summary["seed"], summary["control_steps"]) == ("paper", 3, 5)
    assert summary["duration_s"] == pytest.approx(0.1)
    assert summary["schema_version"] == SCHEMA_VERSION
    assert set(summary["planning"]["compute_ms"]) == {"p50", "p99", "max"}
    assert summary["planning"]["periods"] == 15  # 3 vehicles x 5 periods
    assert len(summary["vehicles"]) == 3
    assert "min clearance obstacle" in capsys.readouterr().out


# --------------------------------------------------------------------------- issue 11

PAPER_TOML = Path(__file__).resolve().parents[1] / "mjformation" / "scenarios" / "paper.toml"


def _scenario_file(tmp_path: Path, extra: str = "", small_video: bool = True) -> Path:
    """paper.toml, optionally with a 160 x 120 video, plus ``extra`` TOML appended."""
    text = PAPER_TOML.read_text()
    if small_video:
        text = text.replace("width = 640", "width = 160").replace("height = 480", "height = 120")
    path = tmp_path / "scenario.toml"
    path.write_text(text + extra)
    return path


def _files(folder: Path) -> list[str]:
    """Every file under ``folder``, relative, sorted (hidden temporaries included)."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())


@pytest.mark.parametrize(
    ("option", "make"),
    [
        ("--video", lambda d: Path("/proc/nope/x.mp4")),
        ("--video", lambda d: (d / "v.mp4").mkdir() or d / "v.mp4"),
        ("--summary", lambda d: (d / "s.json").mkdir() or d / "s.json"),
        ("--plots", lambda d: (d / "plots").write_text("") or d / "plots"),
    ],
    ids=["video-in-proc", "video-onto-dir", "summary-onto-dir", "plots-onto-file"],
)
def test_bad_output_paths_fail_before_simulating(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], option: str, make
) -> None:
    """Each bad path is a usage error naming the option; nothing was simulated, since the
    good --summary beside it was never written, and no temporary is left behind."""
    bad = make(tmp_path)
    good = tmp_path / "good.json"
    before = _files(tmp_path)
    assert main(["run", "paper", "--summary", str(good), option, str(bad)]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert err.startswith(f"error: {option} {bad}")
    assert _files(tmp_path) == before


def test_one_file_for_two_outputs_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    both = tmp_path / "run.mp4"
    assert main(["run", "paper", "--summary", str(both), "--video", str(both)]) == EXIT_USAGE
    assert f"--video {both}: also given to --summary" in capsys.readouterr().err
    assert _files(tmp_path) == []


def test_duration_override_gets_the_files_validation(capsys: pytest.CaptureFixture[str]) -> None:
    """--duration 40 takes paper's climbing reference above the arena top at 36.7 s: the same
    error as duration = 40 in the file (it used to run, outside the arena)."""
    assert main(["run", "paper", "--duration", "40"]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert "--duration 40.0" in err and "reference" in err and "leaves the arena" in err
    assert main(["run", "paper", "--seed", "-1"]) == EXIT_USAGE
    assert "--seed -1" in capsys.readouterr().err


def test_a_scenario_force_beyond_a_push_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """1e12 N on vehicle 0 (it made MuJoCo flag the acceleration: the run diverged) is refused
    before anything runs, as a push of that size is: exit 2, the field and the bound named."""
    extra = '\n[[disturbances]]\ntype = "step"\nvehicles = [0]\nforce = [1e12, 0.0, 0.0]\n'
    extra += "start = 0.1\nend = 0.2\n"
    assert main(["run", str(_scenario_file(tmp_path, extra)), "--duration", "0.3"]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert "disturbances[0].force" in err and "<= 320 N" in err


def test_sustained_push_out_of_the_arena_fails_the_run(tmp_path: Path) -> None:
    """30 N along +x on vehicle 0 (the MPC's 10 N of lateral thrust cannot hold it): it used to
    end 776 m outside the arena with exit 0. Now the run stops when it is lost, 100 m out."""
    extra = '\n[[disturbances]]\ntype = "constant"\nvehicles = [0]\nforce = [30.0, 0.0, 0.0]\n'
    out = tmp_path / "s.json"
    argv = ["run", str(_scenario_file(tmp_path, extra)), "--summary", str(out), "--no-progress"]
    assert main([*argv, "--plots", str(tmp_path / "plots")]) == 4
    summary = json.loads(out.read_text())
    assert summary["status"] == "diverged"
    assert "vehicle 0 lost" in summary["divergence"]
    assert summary["status_reasons"][0].startswith("diverged: t = ")
    assert summary["duration_s"] < 5.0  # measured 2.82 s; the scenario asks for 30 s
    assert len(list((tmp_path / "plots").glob("*.png"))) == 5  # what was simulated, plotted


def test_video_summary_and_plots_written_as_a_set(tmp_path: Path) -> None:
    """A complete run (unreached, exit 7: 0.2 s is too short to arrive): the three outputs
    under their final names, readable, no temporaries, and the files have the usual
    permissions (not mkstemp's private 0600)."""
    out = tmp_path / "out"
    argv = ["run", str(_scenario_file(tmp_path)), "--duration", "0.2", "--no-progress"]
    argv += ["--summary", str(out / "s.json"), "--video", str(out / "v.mp4")]
    assert main([*argv, "--plots", str(out / "plots")]) == 7
    names = _files(out)
    assert names == ["plots/" + n for n in sorted(p.name for p in (out / "plots").iterdir())] + [
        "s.json",
        "v.mp4",
    ]
    assert len(names) == 7
    assert json.loads((out / "s.json").read_text())["status"] == "unreached"
    video, _ = read_video(out / "v.mp4")
    assert video.shape == (6, 120, 160, 3)  # 0.2 s x 30 fps
    assert (out / "s.json").stat().st_mode & 0o044 == 0o044  # group/other readable


def _interrupted_run(
    tmp_path: Path, out: Path, again_after: float | None = None
) -> subprocess.CompletedProcess[str]:
    """Run a 30 s scenario with all outputs in a new session; once the video's temporary has
    data (frames are being encoded), send SIGINT to the whole process group, as a terminal's
    Ctrl-C does (ffmpeg included), and again ``again_after`` seconds later if given."""
    scenario = _scenario_file(tmp_path)
    argv = [sys.executable, "-m", "mjformation.cli", "run", str(scenario), "--no-progress"]
    argv += ["--summary", str(out / "s.json"), "--video", str(out / "v.mp4")]
    argv += ["--plots", str(out / "plots")]
    process = subprocess.Popen(
        argv, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and process.poll() is None:
        temps = [p for p in out.glob(".*") if p.is_file() and p.stat().st_size > 0]
        if temps:
            break
        time.sleep(0.05)
    time.sleep(0.5)
    assert process.poll() is None, "the run ended before it could be interrupted"
    os.killpg(process.pid, signal.SIGINT)
    if again_after is not None:
        time.sleep(again_after)
        os.killpg(process.pid, signal.SIGINT)
    stdout, stderr = process.communicate(timeout=120)
    return subprocess.CompletedProcess(argv, process.returncode, stdout, stderr)


def test_ctrl_c_mid_encode_writes_an_aborted_summary_and_no_video(tmp_path: Path) -> None:
    """Ctrl-C on a rerun while frames are encoded: exit 130; the summary is this run's, marked
    aborted, with the periods simulated; no MP4 (the earlier run's is removed, not left beside
    the new summary); the figures are this run's; no temporary remains."""
    out = tmp_path / "out"
    (out / "plots").mkdir(parents=True)
    (out / "s.json").write_text('{"old": true}')
    (out / "v.mp4").write_bytes(b"old video")
    (out / "plots" / "fig9_tilt.png").write_bytes(b"old figure")
    result = _interrupted_run(tmp_path, out)
    assert result.returncode == 130, result.stderr
    summary = json.loads((out / "s.json").read_text())
    assert summary["status"] == "aborted"
    assert summary["status_reasons"][0].startswith("aborted by the user at t = ")
    assert 0 < summary["control_steps"] < 1500
    assert not (out / "v.mp4").exists()
    assert (out / "plots" / "fig9_tilt.png").read_bytes()[:4] == b"\x89PNG"
    assert [n for n in _files(out) if "/." in n or n.startswith(".")] == []


def test_second_ctrl_c_quits_at_once_and_keeps_the_earlier_outputs(tmp_path: Path) -> None:
    """A second Ctrl-C 0.3 s after the first (while the stopped run writes its summary and
    figures, which take seconds): exit 130, the earlier run's files untouched, no temporary."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "s.json").write_text('{"old": true}')
    (out / "v.mp4").write_bytes(b"old video")
    result = _interrupted_run(tmp_path, out, again_after=0.3)
    assert result.returncode == 130, result.stderr
    assert "earlier outputs left as they were" in result.stderr
    assert _files(out) == ["s.json", "v.mp4"]
    assert (out / "s.json").read_text() == '{"old": true}'


_FULL_DISK_SCRIPT = """
import json, sys
from pathlib import Path
from mjformation.cli import main

disk, fill, argv = Path(sys.argv[1]), sys.argv[2] == "fill", sys.argv[3:]
(disk / "s.json").write_text('{"old": true}')
(disk / "v.mp4").write_bytes(b"old video")
if fill:  # take every free byte before the run starts
    with open(disk / "filler", "wb", buffering=0) as f:
        try:
            while True:
                f.write(b"x" * 4096)
        except OSError:
            pass
rc = main([a.replace("DISK", str(disk)) for a in argv])
files = {str(p.relative_to(disk)): p.stat().st_size for p in disk.rglob("*") if p.is_file()}
summary = disk / "s.json"
print(json.dumps({"rc": rc, "files": files,
                  "summary": json.loads(summary.read_text()) if summary.exists() else None}))
"""


def _run_on_tiny_disk(tmp_path: Path, size_kb: int, fill: bool) -> tuple[dict, str]:
    """The CLI writing into a ``size_kb`` tmpfs (mounted in a private user and mount
    namespace: no privileges needed, gone when the process exits); returns its report."""
    unshare = shutil.which("unshare")
    if unshare is None:
        pytest.skip("needs unshare(1) to mount a small tmpfs")
    disk = tmp_path / "disk"
    disk.mkdir()
    scenario = _scenario_file(tmp_path, small_video=False)  # 640 x 480: about 30 KB for 1 s
    argv = ["run", str(scenario), "--duration", "1", "--no-progress"]
    argv += ["--summary", "DISK/s.json", "--video", "DISK/v.mp4", "--plots", "DISK/plots"]
    shell = 'mount -t tmpfs -o size="$1"k tmpfs "$2" || exit 77; shift 2; exec "$@"'
    command = [unshare, "-rm", "sh", "-c", shell, "sh", str(size_kb), str(disk)]
    command += [sys.executable, "-c", _FULL_DISK_SCRIPT, str(disk), "fill" if fill else "-"]
    result = subprocess.run(command + argv, capture_output=True, text=True, timeout=300)
    if result.returncode == 77:
        pytest.skip(f"cannot mount a tmpfs here: {result.stderr.strip()}")
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.splitlines()[-1]), result.stderr


def test_full_disk_during_the_video_keeps_the_summary(tmp_path: Path) -> None:
    """A 24 KB disk: the 1 s 640 x 480 video (about 30 KB) and the figures (40-110 KB each)
    do not fit. Exit 5; the summary is written whole (it does not depend on the video); no
    MP4 and no figure under a final name, the earlier run's MP4 removed, no temporary left."""
    report, stderr = _run_on_tiny_disk(tmp_path, 24, fill=False)
    assert report["rc"] == 5
    assert report["summary"]["status"] == "unreached"  # 1 s: still flying to the targets
    assert report["summary"]["duration_s"] == pytest.approx(1.0)
    assert list(report["files"]) == ["s.json"]
    assert "error: --video" in stderr and "error: --plots" in stderr


def test_full_disk_from_the_start_leaves_no_empty_files(tmp_path: Path) -> None:
    """A disk already full: nothing can be written. Exit 5 and no 0-byte or partial file under
    a final name; the earlier run's summary and MP4 are removed rather than left to pass for
    this run's."""
    report, stderr = _run_on_tiny_disk(tmp_path, 64, fill=True)
    assert report["rc"] == 5
    assert report["summary"] is None
    assert list(report["files"]) == ["filler"]
    assert "No space left on device" in stderr
