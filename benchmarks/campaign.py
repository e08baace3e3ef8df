"""Campaign benchmark: episodes per hour against workers, and where an episode's time goes.

    python -m benchmarks.campaign [--episodes E] [--seed S] [--workers 1 2] [--out FILE.json]

1. Cost split: episodes 0..E-1 of the default ranges, one after another in this process, with
   timers around the Simulation's phases (the module is not edited; its callees are wrapped):
   MPC (``MPCController.step``), attitude loop (``InnerLoop.apply``), physics
   (``mujoco.mj_step``), metrics (``ClearanceMeter.measure`` + ``ContactMonitor.update``),
   build (``Simulation.__init__``: MJCF compile and MPC set-up) and the rest (generation,
   loading, logging, summary).
2. Throughput: the same E episodes as a campaign with each worker count (``run_campaign``,
   local backend, no report), episodes per hour = E / wall time.

Prints a table and writes ``benchmarks/results/campaign.json``. Absolute times depend on the
machine's load; the split's fractions and the worker ratio are the comparable numbers.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import platform
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import mujoco

from mjformation.campaign import generate, load_ranges, run_campaign
from mjformation.campaign.episode import evaluate
from mjformation.metrics import ClearanceMeter, ContactMonitor
from mjformation.mpc import MPCController
from mjformation.sim import Simulation
from mjformation.vehicle.inner_loop import InnerLoop

RESULTS = Path(__file__).resolve().parent / "results" / "campaign.json"
PHASES = ("mpc", "attitude", "physics", "metrics", "build")


class Timers:
    """Accumulated wall time per phase (s), by wrapping callables in place."""

    def __init__(self) -> None:
        self.total = dict.fromkeys(PHASES, 0.0)
        self._undo: list[Callable[[], None]] = []

    def wrap(self, owner: Any, name: str, phase: str) -> None:
        original = getattr(owner, name)

        @functools.wraps(original)
        def timed(*args: Any, **kwargs: Any) -> Any:
            start = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                self.total[phase] += time.perf_counter() - start

        setattr(owner, name, timed)
        self._undo.append(lambda: setattr(owner, name, original))

    def __enter__(self) -> Timers:
        self.wrap(MPCController, "step", "mpc")
        self.wrap(InnerLoop, "apply", "attitude")
        self.wrap(mujoco, "mj_step", "physics")
        self.wrap(ClearanceMeter, "measure", "metrics")
        self.wrap(ContactMonitor, "update", "metrics")
        self.wrap(Simulation, "__init__", "build")
        return self

    def __exit__(self, *exc: object) -> None:
        for undo in reversed(self._undo):
            undo()


def cost_split(episodes: int, seed: int) -> dict[str, Any]:
    """Per-phase seconds over ``episodes`` episodes run in this process."""
    ranges = load_ranges()
    vehicle_periods = 0
    start, cpu = time.perf_counter(), time.process_time()
    with Timers() as timers:
        for k in range(episodes):
            record = evaluate(generate(seed, k, ranges))
            vehicle_periods += record["n_vehicles"] * round(record["duration_s"] / 0.02)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    phases = dict(timers.total)
    phases["other"] = wall - sum(phases.values())
    return {
        "episodes": episodes,
        "wall_s": wall,
        "per_episode_s": wall / episodes,
        "cpu_per_episode_s": cpu / episodes,
        "vehicle_periods": vehicle_periods,
        "ms_per_vehicle_period": 1e3 * wall / vehicle_periods,
        "phases_s": phases,
        "fractions": {k: v / wall for k, v in phases.items()},
    }


def throughput(episodes: int, seed: int, workers: int) -> dict[str, Any]:
    """Episodes per hour of a local campaign of ``episodes`` episodes on ``workers`` processes."""
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        result = run_campaign(
            Path(tmp) / "c", episodes, seed, workers=workers, progress=False, report=False
        )
        wall = time.perf_counter() - start
    return {
        "workers": workers,
        "episodes": episodes,
        "wall_s": wall,
        "per_hour": 3600 * episodes / wall,
        "cpu_per_episode_s": sum(r["cpu_time_s"] for r in result.records) / episodes,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    split = cost_split(args.episodes, args.seed)
    print(
        f"cost split over {args.episodes} episodes ({split['per_episode_s']:.1f} s wall, "
        f"{split['cpu_per_episode_s']:.1f} s CPU each, "
        f"{split['ms_per_vehicle_period']:.2f} ms wall per vehicle-period):"
    )
    for phase, seconds in split["phases_s"].items():
        print(f"  {phase:9s} {seconds:8.1f} s  {100 * split['fractions'][phase]:5.1f} %")
    runs = [throughput(args.episodes, args.seed, w) for w in args.workers]
    for r in runs:
        print(
            f"workers {r['workers']}: {r['per_hour']:.0f} episodes/hour ({r['wall_s']:.0f} s, "
            f"{r['cpu_per_episode_s']:.1f} s CPU per episode)"
        )
    hours_1000 = {r["workers"]: 1000 / r["per_hour"] for r in runs}
    print("1000 episodes: " + ", ".join(f"{h:.2f} h at {w} workers" for w, h in hours_1000.items()))
    result = {
        "machine": {"python": platform.python_version(), "load_average": os.getloadavg()},
        "ranges_digest": load_ranges().digest(),
        "cost_split": split,
        "throughput": runs,
        "hours_for_1000": hours_1000,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    print(f"results: {args.out}")


if __name__ == "__main__":
    main()
