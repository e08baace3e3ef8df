"""The ``mjformation`` command: run a scenario and write its summary, plots and video.

    mjformation run SCENARIO [--duration S] [--seed N] [--summary FILE.json] [--plots DIR]
                             [--video FILE.mp4] [--no-progress] [-v]
    mjformation scenarios

SCENARIO is a built-in name (``mjformation scenarios`` lists them) or a path to a TOML
scenario file. Bad input (a scenario that fails validation, a bad duration, no GL backend for
``--video``) prints one ``error:`` line naming the fix and exits with status 2.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mjformation.config import ScenarioError, builtin_scenarios, load_scenario

EXIT_USAGE = 2
"""Exit status for bad input: scenario errors, bad options, no rendering backend."""


class _UsageError(Exception):
    """Bad command-line input; the message is printed as ``error: ...``."""


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mjformation",
        description="Decentralized MPC of a multirotor formation, simulated in MuJoCo.",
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
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the process exit status."""
    args = _parser().parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if getattr(args, "verbose", False) else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        if args.command == "scenarios":
            _list_scenarios()
            return 0
        return _run(args)
    except (ScenarioError, _UsageError) as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_USAGE


def _list_scenarios() -> None:
    for name in builtin_scenarios():
        print(f"{name:20s} {load_scenario(name).description}")


def _run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    duration = scenario.duration if args.duration is None else args.duration
    if not (math.isfinite(duration) and duration >= scenario.control_period):
        raise _UsageError(
            f"--duration {args.duration}: must be a number of seconds >= the control period "
            f"{scenario.control_period} s"
        )
    if args.seed is not None and args.seed < 0:
        raise _UsageError(f"--seed {args.seed}: must be an integer >= 0")
    if args.video is not None and args.video.suffix.lower() != ".mp4":
        raise _UsageError(f"--video {args.video}: the file name must end in .mp4")

    # Imported here so that `mjformation scenarios` and input errors answer at once.
    from mjformation.sim import Simulation

    sim = Simulation(scenario, seed=args.seed)
    recorder = None
    if args.video is not None:
        from mjformation.render import RenderError, VideoRecorder

        try:
            recorder = VideoRecorder(
                sim.world,
                width=scenario.video.width,
                height=scenario.video.height,
                fps=scenario.video.fps,
                camera=scenario.video.camera,
                safety_margin=scenario.mpc.protection_radius,
            )
        except RenderError as err:
            raise _UsageError(str(err)) from err

    def capture(s: Simulation) -> None:
        assert recorder is not None
        if recorder.frames_due(s.time):
            recorder.capture(s.time, s.trails(), s.predictions)

    try:
        sim.run(
            duration,
            progress=False if args.no_progress else None,
            frame_callback=None if recorder is None else capture,
        )
        if recorder is not None:
            recorder.write(args.video)
    finally:
        if recorder is not None:
            recorder.close()

    summary = sim.summary()
    _print_summary(summary)
    if args.summary is not None:
        args.summary.parent.mkdir(parents=True, exist_ok=True)
        args.summary.write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
        print(f"summary: {args.summary}")
    if args.plots is not None:
        from mjformation.plots import Limits, write_figures

        limits = Limits(scenario.mpc.tilt_max_deg, scenario.mpc.thrust_min, scenario.mpc.thrust_max)
        for path in write_figures(sim.log, scenario.obstacles, args.plots, limits):
            print(f"plot: {path}")
    if args.video is not None:
        print(f"video: {args.video}")
    return 0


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
