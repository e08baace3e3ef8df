"""Closed-loop benchmark: every built-in scenario at full length, one after another.

    python -m benchmarks.closed_loop [--scenarios NAME ...] [--duration S] [--out FILE.json]

Runs each scenario (plus ``paper-triangle-lossy``: ``paper-triangle`` with a 1-period message
delay and 20 % message loss, issue 5's robustness case) in one process on one core, the MPCs
of the vehicles run one after another, prints a table (contacts, CoM rule margins,
clearances, realized and commanded tilt, realized thrust, reached / stalls, recovery periods,
planning time percentiles against the 20 ms deadline, real-time factor) and writes every
summary to
``benchmarks/results/closed_loop.json``. Rendering is not involved.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import sys
from pathlib import Path
from typing import Any

from mjformation.config import Scenario, builtin_scenarios, load_scenario
from mjformation.sim import Simulation

RESULTS = Path(__file__).resolve().parent / "results" / "closed_loop.json"

LOSSY = "paper-triangle-lossy"
"""paper-triangle with delay_periods = 1 and loss_probability = 0.2."""


def scenario(name: str) -> Scenario:
    """A built-in scenario by name, or the lossy paper-triangle variant."""
    if name != LOSSY:
        return load_scenario(name)
    base = load_scenario("paper-triangle")
    comms = dataclasses.replace(base.comms, delay_periods=1, loss_probability=0.2)
    return base.replace(name=LOSSY, comms=comms)


def run(name: str, duration: float | None) -> dict[str, Any]:
    """The summary of one full run (progress bar on a terminal)."""
    sim = Simulation(scenario(name))
    sim.run(duration)
    return sim.summary()


def _cell(value: Any, digits: int) -> str:
    return "n/a" if value is None else f"{value:.{digits}f}"


def table(summaries: list[dict[str, Any]]) -> str:
    """The results as a Markdown table: safety, realized limits, liveness, planning cost."""
    head = (
        "| scenario | s | contacts | CoM margin obst. / sep. (m) | clear. obst. / veh. (m) "
        "| tilt realized / cmd (deg) | thrust realized (N) | reached | stalls | recovery "
        "| planning p50 / p99 / max (ms) | deadline misses | RTF |"
    )
    rows = [head, "|" + "---|" * 13]
    for s in summaries:
        plan, rules, vehicles = s["planning"], s["rules"], s["vehicles"]
        t = plan["compute_ms"]
        reached = sum(1 for v in vehicles if v["reached"])
        rows.append(
            f"| {s['scenario']} | {s['duration_s']:.0f} | {s['contacts']} "
            f"| {_cell(rules['obstacle_margin_min_m'], 3)} / "
            f"{_cell(rules['separation_margin_min_m'], 3)} "
            f"| {_cell(s['min_clearance_obstacle_m'], 3)} / "
            f"{_cell(s['min_clearance_vehicles_m'], 3)} "
            f"| {_cell(s['max_tilt_deg'], 1)} / {_cell(s['max_commanded_tilt_deg'], 1)} "
            f"| {_cell(s['realized_thrust_min_n'], 1)}-{_cell(s['realized_thrust_max_n'], 1)} "
            f"| {reached}/{len(vehicles)} | {sum(v['stall_events'] for v in vehicles)} "
            f"| {plan['recovery_periods']} "
            f"| {_cell(t['p50'], 1)} / {_cell(t['p99'], 1)} / {_cell(t['max'], 1)} "
            f"| {plan['deadline_misses']} / {plan['periods']} "
            f"| {_cell(s['real_time_factor'], 2)} |"
        )
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--scenarios", nargs="+", default=[*builtin_scenarios(), LOSSY], help="names to run"
    )
    parser.add_argument("--duration", type=float, help="override every duration (s)")
    parser.add_argument("--out", type=Path, default=RESULTS, help="JSON output file")
    args = parser.parse_args(argv)
    summaries = []
    for name in args.scenarios:
        summary = run(name, args.duration)
        summaries.append(summary)
        print(f"{name}: done in {summary['wall_time_s']:.1f} s", file=sys.stderr)
    print(table(summaries))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    record = {
        "machine": {"python": platform.python_version(), "processor": platform.machine()},
        "summaries": summaries,
    }
    args.out.write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
