"""Per-period cost split of the closed loop: where the wall time of a control period goes.

    python -m benchmarks.period [--scenarios NAME ...] [--duration S] [--runs 3] [--out FILE]

Every built-in scenario (``eight-obstacle`` is eight vehicles with an obstacle) runs
``--runs`` times in this one process on one core (pinned where the OS allows; BLAS threads 1, see
``benchmarks/__init__.py``). Timers wrap the phases from outside, so the package is measured
as it is:

- plan / MPC build: ``Simulation._plan`` (bus, every MPC, the attitude commands) minus solve;
- solve: ``BranchAndBound.solve`` (outermost calls only);
- step start: ``StepBlock.start`` per physics step (every vehicle's attitude loop and
  mixer, the push, the start state; one compiled call);
- physics: ``mujoco.mj_step``;
- step end + clearance / metrics: ``StepBlock.end`` per physics step (divergence signs, the
  clearance meter's poses, rotor forces; one compiled call), ``ClearanceMeter`` (``measure``,
  ``measure_recorded`` per period), ``ContactMonitor.update`` and the tilt
  (``quaternion_tilt_deg``);
- rest (logging): the remainder of ``Simulation.step``: disturbances, targets, recording.

Each phase is the median over the runs of its ms per control period; the real-time factor is
simulated s per wall s of ``Simulation.step`` (the timers add about ``timer_overhead_us`` per
wrapped call, reported). "total / physics" is a period's cost in units of its own MuJoCo steps
(median of the runs' ratios): the host's speed drifts by 10-50 % from hour to hour here and
moves both, so this column compares across runs where the milliseconds do not. Writes
``benchmarks/results/period.json`` and prints a Markdown table (the README's).
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import mujoco

from mjformation import metrics, sim
from mjformation.config import builtin_scenarios, load_scenario
from mjformation.miqp import BranchAndBound
from mjformation.stepblock import StepBlock

RESULTS = Path(__file__).resolve().parent / "results" / "period.json"

PHASES = ("plan", "solve", "inner_loop", "physics", "metrics", "rest")
LABELS = {
    "plan": "plan / MPC build",
    "solve": "solve",
    "inner_loop": "step start (attitude loop, mixer)",
    "physics": "physics (mj_step)",
    "metrics": "step end + clearance / metrics",
    "rest": "rest (logging)",
}


class PhaseTimers:
    """Wall time (s) accumulated per wrapped function, outermost calls only."""

    def __init__(self) -> None:
        self.total: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self._depth: dict[str, int] = {}

    def wrap(self, key: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        """``fn`` timed under ``key`` (nested calls of the same key are not counted twice)."""
        self.total.setdefault(key, 0.0)
        self.calls.setdefault(key, 0)
        self._depth.setdefault(key, 0)
        clock = time.perf_counter

        @functools.wraps(fn)
        def timed(*args: Any, **kwargs: Any) -> Any:
            if self._depth[key]:
                return fn(*args, **kwargs)
            self._depth[key] += 1
            start = clock()
            try:
                return fn(*args, **kwargs)
            finally:
                self.total[key] += clock() - start
                self.calls[key] += 1
                self._depth[key] -= 1

        return timed


# (owner, attribute, key): the wrapped phases; the owner is a class or a module.
_TARGETS: tuple[tuple[Any, str, str], ...] = (
    (sim.Simulation, "step", "step"),
    (sim.Simulation, "_plan", "plan"),
    (BranchAndBound, "solve", "solve"),
    (StepBlock, "start", "inner_loop"),
    (mujoco, "mj_step", "physics"),
    (StepBlock, "end", "metrics"),
    (metrics.ClearanceMeter, "measure", "metrics"),
    (metrics.ClearanceMeter, "measure_recorded", "metrics"),
    (metrics.ContactMonitor, "update", "metrics"),
    (sim, "quaternion_tilt_deg", "metrics"),
)


@contextmanager
def timed_phases(timers: PhaseTimers) -> Iterator[None]:
    """Wrap every phase of :data:`_TARGETS` while the block runs; restore them after."""
    saved = [(owner, name, getattr(owner, name)) for owner, name, _ in _TARGETS]
    try:
        for (owner, name, key), (_, _, original) in zip(_TARGETS, saved, strict=True):
            setattr(owner, name, timers.wrap(key, original))
        yield
    finally:
        for owner, name, original in saved:
            setattr(owner, name, original)


def timer_overhead_us() -> float:
    """Extra wall time of one wrapped call (us), from an empty function."""

    def empty() -> None:
        return None

    timed = PhaseTimers().wrap("x", empty)
    count = 20000
    start = time.perf_counter()
    for _ in range(count):
        timed()
    wrapped = time.perf_counter() - start
    start = time.perf_counter()
    for _ in range(count):
        empty()
    plain = time.perf_counter() - start
    return 1e6 * (wrapped - plain) / count


def measure(name: str, duration: float | None) -> dict[str, Any]:
    """One run: ms per period of every phase, the real-time factor, set-up and summary s."""
    timers = PhaseTimers()
    start = time.perf_counter()
    simulation = sim.Simulation(load_scenario(name))
    setup_s = time.perf_counter() - start
    with timed_phases(timers):
        simulation.run(duration, progress=False)
    start = time.perf_counter()
    summary = simulation.summary()
    summary_s = time.perf_counter() - start
    periods = max(simulation.k, 1)
    t = timers.total
    ms = {
        "plan": t["plan"] - t["solve"],
        "solve": t["solve"],
        "inner_loop": t["inner_loop"],
        "physics": t["physics"],
        "metrics": t["metrics"],
    }
    ms["rest"] = t["step"] - sum(ms.values())
    return {
        "ms_per_period": {key: 1e3 * value / periods for key, value in ms.items()},
        "total_ms_per_period": 1e3 * t["step"] / periods,
        "real_time_factor": summary["real_time_factor"],
        "wrapped_calls_per_period": sum(timers.calls.values()) / periods,
        "periods": simulation.k,
        "n_vehicles": simulation.n,
        "setup_s": setup_s,
        "summary_s": summary_s,
        "solver": summary.get("planning", summary.get("solver", {})).get("status_counts"),
        "contacts": summary["contacts"],
        "min_clearance_obstacle_m": summary["min_clearance_obstacle_m"],
        "min_clearance_vehicles_m": summary["min_clearance_vehicles_m"],
    }


def median_of(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Per-phase medians over runs (each phase separately), and the median real-time factor."""
    return {
        "ms_per_period": {
            key: statistics.median(r["ms_per_period"][key] for r in runs) for key in PHASES
        },
        "total_ms_per_period": statistics.median(r["total_ms_per_period"] for r in runs),
        "total_per_physics": statistics.median(
            r["total_ms_per_period"] / r["ms_per_period"]["physics"] for r in runs
        ),
        "real_time_factor": statistics.median(r["real_time_factor"] for r in runs),
    }


def table(results: list[dict[str, Any]]) -> str:
    """The medians as a Markdown table (ms per control period)."""
    head = "| scenario | n | " + " | ".join(LABELS[k] for k in PHASES)
    rows = [
        head + " | total | total / physics | real-time factor |",
        "|" + "---|" * (len(PHASES) + 5),
    ]
    for r in results:
        m = r["median"]
        cells = " | ".join(f"{m['ms_per_period'][k]:.2f}" for k in PHASES)
        rows.append(
            f"| {r['scenario']} | {r['n_vehicles']} | {cells} | {m['total_ms_per_period']:.2f} "
            f"| {m['total_per_physics']:.1f} | {m['real_time_factor']:.2f} |"
        )
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="+", default=builtin_scenarios(), help="names to run")
    parser.add_argument("--duration", type=float, help="override every duration (s)")
    parser.add_argument("--runs", type=int, default=3, help="runs per scenario (median)")
    parser.add_argument("--out", type=Path, default=RESULTS, help="JSON output file")
    args = parser.parse_args(argv)
    if hasattr(os, "sched_setaffinity"):  # one core (Linux); BLAS threads are 1 already
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    results = []
    for name in args.scenarios:
        runs = []
        for k in range(args.runs):
            runs.append(measure(name, args.duration))
            total = runs[-1]["total_ms_per_period"]
            print(f"{name} run {k + 1}: {total:.2f} ms per period", file=sys.stderr)
        results.append(
            {"scenario": name, "n_vehicles": runs[0]["n_vehicles"], "median": median_of(runs)}
            | {"runs": runs}
        )
    print(table(results))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    record = {
        "machine": {"python": platform.python_version(), "processor": platform.machine()},
        "timer_overhead_us": timer_overhead_us(),
        "results": results,
    }
    args.out.write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
