"""The ``mjformation`` command: run a scenario and write its summary, plots and video.

    mjformation run SCENARIO [--duration S] [--seed N] [--summary FILE.json] [--plots DIR]
                             [--video FILE.mp4] [--no-progress] [-v]
    mjformation scenarios

SCENARIO is a built-in name (``mjformation scenarios`` lists them) or a path to a TOML
scenario file. ``--duration`` and ``--seed`` go through the same validation as the file.

Exit status (:mod:`mjformation.outcome`): 0 completed safely, 2 bad input (a scenario that
fails validation, a bad option, an output path that cannot be written, no GL backend for
``--video``; one ``error:`` line naming the fix), 3 unsafe, 4 diverged, 5 an output could not
be written, 130 aborted (Ctrl-C).

Outputs (:mod:`mjformation.outputs`): every path is checked before anything is simulated;
each file is written under a temporary name next to its final one and the set is moved into
place at the end, so no final name holds a partial file and old and new runs never mix. The
summary does not depend on the video: it is written when the video fails. The first Ctrl-C
stops the run at the end of the current control period and writes a summary marked
``aborted`` with what was simulated (and the plots; no video, and an earlier run's video is
removed); a second Ctrl-C quits at once and leaves the earlier run's files untouched.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from types import FrameType, TracebackType
from typing import TYPE_CHECKING, Any

from mjformation.campaign import cli as campaign_cli
from mjformation.config import Scenario, ScenarioError, builtin_scenarios, load_scenario
from mjformation.outcome import EXIT_CODES, EXIT_OUTPUT, EXIT_USAGE, RunStatus, assess
from mjformation.outputs import OutputError, OutputSet

if TYPE_CHECKING:
    from mjformation.sim import Simulation
    from mjformation.video import VideoRecorder

__all__ = ["EXIT_USAGE", "main"]

logger = logging.getLogger(__name__)


class _UsageError(Exception):
    """Bad command-line input; the message is printed as ``error: ...``."""


ABORTED_MESSAGE = "aborted: nothing written, earlier outputs left as they were"
"""What a run stopped before its outputs were written says on stderr."""


class _Stop(Exception):
    """Raised at a control-period boundary to end the run after a Ctrl-C."""


class _Interrupts:
    """SIGINT while running: the first asks the run to stop at the end of the current control
    period (``requested``); a second quits at once: ``on_quit`` (deleting the temporaries)
    runs with further SIGINTs ignored, then the process exits with status 130 without
    unwinding, so no half-done import or write can turn the quit into a crash. Only installed
    in the main thread (Python delivers signals there only)."""

    def __init__(self, on_quit: Callable[[], None]) -> None:
        self.requested = False
        self._on_quit = on_quit
        self._previous: Any = None

    def __enter__(self) -> _Interrupts:
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)

    @contextlib.contextmanager
    def deferred(self) -> Iterator[None]:
        """SIGINT ignored inside the block (an output set being renamed into place)."""
        if self._previous is None:
            yield
            return
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            yield
        finally:
            signal.signal(signal.SIGINT, self._handle)

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.requested:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            self._on_quit()
            print(ABORTED_MESSAGE, file=sys.stderr)
            sys.stderr.flush()
            os._exit(EXIT_CODES[RunStatus.ABORTED])
        self.requested = True
        print(
            "\ninterrupted: stopping after this control period (Ctrl-C again: quit now)",
            file=sys.stderr,
        )


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mjformation",
        description="Decentralized MPC of a multirotor formation, simulated in MuJoCo.",
        epilog="exit status: 0 completed, 2 bad input, 3 unsafe, 4 diverged, "
        "5 output not written, 130 aborted",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="simulate a scenario")
    run.add_argument("scenario", help="built-in scenario name or path to a .toml scenario file")
    run.add_argument("--duration", type=float, help="simulated time (s); default: the scenario's")
    run.add_argument("--seed", type=int, help="random seed (gusts, message loss)")
    run.add_argument("--summary", type=Path, metavar="FILE.json", help="write the summary")
    run.add_argument("--plots", type=Path, metavar="DIR", help="write Figures 7-10 as PNG")
    run.add_argument("--video", type=Path, metavar="FILE.mp4", help="render an MP4")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    run.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    sub.add_parser("scenarios", help="list the built-in scenarios")
    campaign_cli.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the process exit status."""
    args = _parser().parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if getattr(args, "verbose", False) else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        if args.command == "campaign":
            return campaign_cli.run(args)
        if args.command == "scenarios":
            _list_scenarios()
            return 0
        return _run(args)
    except (ScenarioError, _UsageError, OutputError) as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(ABORTED_MESSAGE, file=sys.stderr)
        return EXIT_CODES[RunStatus.ABORTED]


def _list_scenarios() -> None:
    for name in builtin_scenarios():
        print(f"{name:20s} {load_scenario(name).description}")


def _scenario(args: argparse.Namespace) -> Scenario:
    """The scenario with the command-line overrides, validated as the file is."""
    scenario = load_scenario(args.scenario)
    if args.video is not None and args.video.suffix.lower() != ".mp4":
        raise _UsageError(f"--video {args.video}: the file name must end in .mp4")
    for option, key, value in (
        ("--duration", "duration", args.duration),
        ("--seed", "seed", args.seed),
    ):
        if value is None:
            continue
        # settle_s must lie inside the run: score all of it (None keeps the file's)
        settle = 0.0 if key == "duration" and not scenario.settle_s < value else None
        try:
            scenario = scenario.with_overrides(**{key: value, "settle_s": settle})
        except ScenarioError as err:
            raise _UsageError(f"{option} {value}: {err}") from err
    return scenario


def _run(args: argparse.Namespace) -> int:
    scenario = _scenario(args)
    outputs = OutputSet()
    with _Interrupts(on_quit=outputs.discard) as interrupts:
        try:
            temps = {
                option: reserve(path, option)
                for option, path, reserve in (
                    ("--summary", args.summary, outputs.file),
                    ("--video", args.video, outputs.file),
                    ("--plots", args.plots, outputs.directory),
                )
                if path is not None
            }
            # Imported here so that `mjformation scenarios` and input errors answer at once.
            from mjformation.sim import Simulation
            from mjformation.world import steps_per_period

            # One logged state per control period: memory grows by ~25 kB per simulated
            # second; the summary's extrema still cover every physics step.
            per_period = steps_per_period(scenario.physics_step, scenario.control_period)
            sim = Simulation(scenario, log_every=per_period)
            recorder = _recorder(sim, temps.get("--video"))
            errors = _simulate(sim, recorder, interrupts, args.no_progress)
            aborted = interrupts.requested
            if recorder is not None and not aborted and "--video" not in errors:
                outputs.complete(temps["--video"])
            summary = sim.summary()
            if aborted:
                summary |= assess(summary, aborted=True).to_json()
            _print_summary(summary)
            errors |= _write_outputs(sim, summary, temps, outputs)
            with interrupts.deferred():  # the outputs replace the earlier ones as a set
                committed = outputs.commit()
            for option, path in committed:
                print(f"{option[2:]}: {path}")
        finally:
            outputs.discard()
    for option, message in errors.items():
        print(f"error: {option}: {message}", file=sys.stderr)
    if aborted:
        return EXIT_CODES[RunStatus.ABORTED]
    return EXIT_OUTPUT if errors else EXIT_CODES[RunStatus(summary["status"])]


def _recorder(sim: Simulation, temp: Path | None) -> VideoRecorder | None:
    """The video recorder streaming into ``temp``, or None without --video."""
    if temp is None:
        return None
    from mjformation.render import RenderError
    from mjformation.video import VideoRecorder

    video = sim.scenario.video
    try:
        return VideoRecorder(
            sim.world,
            temp,
            width=video.width,
            height=video.height,
            fps=video.fps,
            camera=video.camera,
            safety_margin=sim.scenario.mpc.protection_radius,
        )
    except (RenderError, ValueError) as err:
        raise _UsageError(f"--video: {err}") from err


def _simulate(
    sim: Simulation, recorder: VideoRecorder | None, interrupts: _Interrupts, quiet: bool
) -> dict[str, str]:
    """Run to the end, to a divergence, or to a Ctrl-C; finish the video unless aborted.

    Returns the failed outputs as {option: message} (the video only, here).
    """
    from mjformation.divergence import DivergenceError
    from mjformation.video import VideoError

    video_failed: list[str] = []

    def after_period(s: Simulation) -> None:
        if interrupts.requested:
            raise _Stop
        if recorder is not None and not video_failed and recorder.frames_due(s.time):
            try:
                recorder.capture(s.time, s.trails(), s.predictions)
            except VideoError as err:  # e.g. disk full: the run and its summary go on
                video_failed.append(str(err))
                recorder.close()

    with contextlib.ExitStack() as stack:  # the recorder is closed however the run ends
        if recorder is not None:
            stack.enter_context(recorder)
        try:
            sim.run(progress=False if quiet else None, frame_callback=after_period)
        except _Stop:
            pass
        except DivergenceError as err:
            logger.info("run stopped: %s", err)
        if recorder is not None and not (interrupts.requested or video_failed):
            try:
                recorder.finish()
            except (VideoError, ValueError, OSError) as err:
                video_failed.append(str(err))
    return {"--video": video_failed[0]} if video_failed else {}


def _write_outputs(
    sim: Simulation, summary: dict[str, Any], temps: dict[str, Path], outputs: OutputSet
) -> dict[str, str]:
    """Write the summary, then the plots, into their temporaries; returns the failures."""
    errors: dict[str, str] = {}
    if "--summary" in temps:
        try:
            with temps["--summary"].open("w", encoding="utf-8") as file:
                file.write(json.dumps(summary, indent=2) + "\n")
                file.flush()
                os.fsync(file.fileno())
            outputs.complete(temps["--summary"])
        except OSError as err:
            errors["--summary"] = f"could not write ({err.strerror}); no summary file written"
    if "--plots" in temps and sim.k == 0:
        print("plots: none (not one control period was simulated)")
    elif "--plots" in temps:
        from mjformation.plots import Limits, write_figures

        mpc = sim.scenario.mpc
        limits = Limits(mpc.tilt_max_deg, mpc.thrust_min, mpc.thrust_max)
        try:
            write_figures(sim.log, sim.scenario.obstacles, temps["--plots"], limits)
            outputs.complete(temps["--plots"])
        except OSError as err:
            errors["--plots"] = f"could not write ({err.strerror}); no new figures written"
    return errors


def _fmt(value: Any, unit: str = "", digits: int = 3) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, float):
        return f"{value:.{digits}f}{unit}"
    return f"{value}{unit}"


def _print_summary(s: dict[str, Any]) -> None:
    plan = s["planning"]
    compute = plan["compute_ms"]
    rules = s["rules"]
    rows = [
        ("scenario", f"{s['scenario']} (seed {s['seed']}, {s['duration_s']:.2f} s)"),
        ("status", s["status"]),
        *(("", reason) for reason in s["status_reasons"]),
        ("contacts", _fmt(s["contacts"])),
        ("min clearance obstacle", _fmt(s["min_clearance_obstacle_m"], " m")),
        ("min clearance vehicles", _fmt(s["min_clearance_vehicles_m"], " m")),
        ("CoM rule margin obstacle", _fmt(rules["obstacle_margin_min_m"], " m")),
        ("CoM rule margin separation", _fmt(rules["separation_margin_min_m"], " m")),
        ("left the arena", ", ".join(map(str, s["left_arena"])) or "none"),
        ("max tilt realized", _fmt(s["max_tilt_deg"], " deg", 1)),
        ("max tilt commanded", _fmt(s["max_commanded_tilt_deg"], " deg", 1)),
        (
            "commanded thrust",
            f"{_fmt(s['thrust_command_min_n'], '', 2)} .. "
            f"{_fmt(s['thrust_command_max_n'], ' N', 2)}",
        ),
        (f"formation RMS after {s['settle_s']:g} s", _fmt(s["formation_rms_error_m"], " m", 4)),
        (f"tracking RMS after {s['settle_s']:g} s", _fmt(s["tracking_rms_error_m"], " m", 4)),
        ("reached", " ".join("yes" if v["reached"] else "NO" for v in s["vehicles"])),
        ("stall events", _fmt(sum(v["stall_events"] for v in s["vehicles"]))),
        ("plans", f"{plan['source_counts']}, commits {plan['commit_counts']}"),
        ("recovery periods", _fmt(plan["recovery_periods"])),
        (
            "planning time",
            f"p50 {_fmt(compute['p50'], '', 1)} / p99 {_fmt(compute['p99'], '', 1)} / "
            f"max {_fmt(compute['max'], ' ms', 1)}, {plan['deadline_misses']} over "
            f"{1e3 * plan['budget_s']:g} ms",
        ),
        ("real-time factor", _fmt(s["real_time_factor"], "", 2)),
    ]
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"{key:<{width}}  {value}")


if __name__ == "__main__":
    sys.exit(main())
