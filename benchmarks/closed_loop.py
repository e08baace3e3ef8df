"""Closed-loop benchmark: every built-in scenario at full length, one after another.

    python -m benchmarks.closed_loop [--scenarios NAME ...] [--duration S] [--deadline]
                                     [--out FILE.json]

Runs each scenario (plus two variants: ``paper-triangle-lossy``, ``paper-triangle`` with a
1-period message delay and 20 % message loss, issue 5's robustness case; and
``obstacle-on-path-osqp``, ``obstacle-on-path`` with OSQP node solves, issue 12's
``node_solver="osqp"`` case) in one process on one core, the MPCs
of the vehicles run one after another, prints a table (contacts, CoM rule margins,
clearances, realized and commanded tilt, realized thrust, reached / stalls, recovery periods,
planning time percentiles against the 20 ms deadline, real-time factor) and writes every
summary to
``benchmarks/results/closed_loop.json``. Rendering is not involved. ``--deadline`` runs every
scenario with ``solver.deterministic = false`` (each commit search stops at the compute
budget, the flights may then differ from run to run) and writes
``benchmarks/results/closed_loop_deadline.json``; the "cut" column counts the solves stopped by
a limit (node budget, or the clock in that mode) with an incumbent / without one.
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
DEADLINE_RESULTS = RESULTS.with_name("closed_loop_deadline.json")

LOSSY = "paper-triangle-lossy"
"""paper-triangle with delay_periods = 1 and loss_probability = 0.2."""

OSQP = "obstacle-on-path-osqp"
"""obstacle-on-path with ``solver.node_solver = "osqp"``."""


def scenario(name: str, deadline: bool = False) -> Scenario:
    """A built-in scenario by name, or one of the variants :data:`LOSSY` and :data:`OSQP`;
    with ``deadline``, its solves stop at the compute budget (``deterministic`` off)."""
    if name == LOSSY:
        base = load_scenario("paper-triangle")
        comms = dataclasses.replace(base.comms, delay_periods=1, loss_probability=0.2)
        base = base.replace(name=LOSSY, comms=comms)
    elif name == OSQP:
        base = load_scenario("obstacle-on-path")
        base = base.replace(name=OSQP, mpc=dataclasses.replace(base.mpc, node_solver="osqp"))
    else:
        base = load_scenario(name)
    if deadline:
        base = base.replace(mpc=dataclasses.replace(base.mpc, deterministic=False))
    return base


def run(name: str, duration: float | None, deadline: bool = False) -> dict[str, Any]:
    """The summary of one full run (progress bar on a terminal)."""
    sim = Simulation(scenario(name, deadline))
    sim.run(duration)
    return sim.summary()


def _cell(value: Any, digits: int) -> str:
    return "n/a" if value is None else f"{value:.{digits}f}"


def table(summaries: list[dict[str, Any]]) -> str:
    """The results as a Markdown table: safety, realized limits, liveness, planning cost."""
    head = (
        "| scenario | s | contacts | CoM margin obst. / sep. (m) | clear. obst. / veh. (m) "
        "| tilt realized / cmd (deg) | thrust realized (N) | reached | stalls | recovery "
        "| planning p50 / p99 / max (ms) | deadline misses | cut | RTF |"
    )
    rows = [head, "|" + "---|" * 14]
    for s in summaries:
        plan, rules, vehicles = s["planning"], s["rules"], s["vehicles"]
        status = plan["status_counts"]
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
            f"| {status.get('feasible', 0)} / {plan['commit_counts'].get('no-solution', 0)} "
            f"| {_cell(s['real_time_factor'], 2)} |"
        )
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--scenarios", nargs="+", default=[*builtin_scenarios(), LOSSY, OSQP], help="names to run"
    )
    parser.add_argument("--duration", type=float, help="override every duration (s)")
    parser.add_argument(
        "--deadline", action="store_true", help="stop every solve at the compute budget"
    )
    parser.add_argument("--out", type=Path, help="JSON output file")
    args = parser.parse_args(argv)
    out = args.out or (DEADLINE_RESULTS if args.deadline else RESULTS)
    summaries = []
    for name in args.scenarios:
        summary = run(name, args.duration, args.deadline)
        summaries.append(summary)
        print(f"{name}: done in {summary['wall_time_s']:.1f} s", file=sys.stderr)
    print(table(summaries))
    out.parent.mkdir(parents=True, exist_ok=True)
    record = {
        "machine": {"python": platform.python_version(), "processor": platform.machine()},
        "summaries": summaries,
    }
    out.write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
