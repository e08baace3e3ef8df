"""Peak memory of long runs (issue 11): a 30 s video, and 600 s against 60 s without video.

    python -m benchmarks.memory [--quick] [--out FILE.json]

Each case is one ``mjformation run`` (the command a user types, through ``cli.main``) in its
own Python process; this process samples the case's resident set size with psutil every
20 ms, and the case reports its own peak (``ru_maxrss``) when it ends. ffmpeg, a child of the
video case, is counted separately. Cases:

- ``video-30s``: ``paper`` with its 640 x 480, 30 fps video (goal: peak under 500 MB);
- ``no-video-60s`` and ``no-video-600s``: ``swap`` (it hovers after its swap, so any duration
  stays in the arena) with summary and no video (goal: 600 s within 50 MB of 60 s).

``--quick`` shortens the runs tenfold (3 s video, 6 s against 60 s) to check the script and
writes no results unless ``--out`` is given; otherwise results go to
``benchmarks/results/memory.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import psutil

RESULTS = Path(__file__).resolve().parent / "results" / "memory.json"

VIDEO_GOAL_MB = 500.0
"""Peak RSS allowed for the 30 s 640 x 480 video run (MB)."""

GROWTH_GOAL_MB = 50.0
"""Allowed peak RSS growth from the 60 s run to the 600 s run (MB)."""

MB = 1e6


def _cases(quick: bool, folder: Path) -> dict[str, list[str]]:
    """Each case's ``mjformation`` arguments."""
    scale = 0.1 if quick else 1.0
    video = ["run", "paper", "--duration", f"{30 * scale:g}", "--video", str(folder / "v.mp4")]
    long = ["run", "swap", "--summary", str(folder / "s.json"), "--duration"]
    return {
        "video-30s": [*video, "--no-progress"],
        "no-video-60s": [*long, f"{60 * scale:g}", "--no-progress"],
        "no-video-600s": [*long, f"{600 * scale:g}", "--no-progress"],
    }


def _child(argv: list[str]) -> None:
    """Run one case in this process; print its exit status and peak RSS as JSON."""
    import contextlib
    import io

    from mjformation.cli import main

    with contextlib.redirect_stdout(io.StringIO()):
        status = main(argv)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # kB on Linux
    print(json.dumps({"exit": status, "ru_maxrss_mb": peak / MB}))


def measure(argv: list[str]) -> dict[str, Any]:
    """Peak RSS of one case in a new process (MB), sampled and self-reported."""
    command = [sys.executable, "-m", "benchmarks.memory", "--child", *argv]
    start = time.perf_counter()
    process = subprocess.Popen(command, stdout=subprocess.PIPE, text=True)
    watched = psutil.Process(process.pid)
    peak_main = peak_children = 0
    while process.poll() is None:
        try:
            peak_main = max(peak_main, watched.memory_info().rss)
            children = sum(c.memory_info().rss for c in watched.children(recursive=True))
            peak_children = max(peak_children, children)
        except psutil.NoSuchProcess:
            break
        time.sleep(0.02)
    out, _ = process.communicate()
    report = json.loads(out.strip().splitlines()[-1])
    return {
        "argv": argv,
        "exit": report["exit"],
        "wall_s": time.perf_counter() - start,
        "peak_rss_mb": report["ru_maxrss_mb"],
        "sampled_rss_mb": peak_main / MB,
        "children_rss_mb": peak_children / MB,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="runs ten times shorter")
    parser.add_argument(
        "--out", type=Path, help=f"results JSON (default {RESULTS.name}, none with --quick)"
    )
    parser.add_argument("--cases", nargs="+", help="run only these cases (default: all)")
    parser.add_argument("--child", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child is not None:
        _child(args.child)
        return 0
    results: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as folder:
        for name, case in _cases(args.quick, Path(folder)).items():
            if args.cases and name not in args.cases:
                continue
            results[name] = measure(case)
            r = results[name]
            print(
                f"{name:14s} exit {r['exit']}  peak RSS {r['peak_rss_mb']:7.1f} MB "
                f"(ffmpeg {r['children_rss_mb']:5.1f} MB)  {r['wall_s']:6.1f} s wall",
                flush=True,
            )
    goals: dict[str, bool] = {}
    if "video-30s" in results:
        video = results["video-30s"]["peak_rss_mb"]
        goals["video"] = video < VIDEO_GOAL_MB
        print(f"video run peak {video:.1f} MB (goal < {VIDEO_GOAL_MB:g} MB)")
    if {"no-video-60s", "no-video-600s"} <= results.keys():
        growth = results["no-video-600s"]["peak_rss_mb"] - results["no-video-60s"]["peak_rss_mb"]
        goals["growth"] = growth < GROWTH_GOAL_MB
        results["growth_600_vs_60_mb"] = growth
        print(f"600 s - 60 s peak growth {growth:+.1f} MB (goal < {GROWTH_GOAL_MB:g} MB)")
    out = args.out or (None if args.quick else RESULTS)
    if out is None:
        return 0
    record = {
        "machine": {"python": platform.python_version(), "cpus": psutil.cpu_count()},
        "quick": args.quick,
        "cases": results,
        "goals_met": goals,
    }
    out.write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
