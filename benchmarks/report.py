"""Benchmark bookkeeping: per-instance rows, per-size summaries and the printed table."""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from benchmarks.reference_solvers import Reference
from mjformation.miqp import MIQPResult

#: Objective agreement required by the issue (relative, ``/ max(1, |ref|)``).
AGREE_TOL = 1e-6


@dataclass(frozen=True)
class Row:
    """One instance: our result, the references, our incumbent's row violation."""

    group: str
    instance: int
    ours: MIQPResult
    refs: list[Reference]
    violation: float

    def line(self) -> str:
        """Progress line."""
        o = self.ours
        parts = [
            f"{self.group:>16} #{self.instance:<3} ours {o.status.value:>8} "
            f"{o.objective:.9g} {1e3 * o.solve_time:8.2f} ms {o.nodes:5d} nodes"
        ]
        for ref in self.refs:
            if ref.skipped is None:
                parts.append(f"{ref.solver} {ref.objective:.9g} {1e3 * ref.time:8.2f} ms")
        return " | ".join(parts)

    def as_dict(self) -> dict[str, object]:
        """JSON-ready record."""
        return {
            "group": self.group,
            "instance": self.instance,
            "status": self.ours.status.value,
            "objective": self.ours.objective,
            "bound": self.ours.bound,
            "time_s": self.ours.solve_time,
            "nodes": self.ours.nodes,
            "qp_iterations": self.ours.qp_iterations,
            "violation": self.violation,
            "references": [
                {
                    "solver": r.solver,
                    "objective": r.objective,
                    "time_s": r.time,
                    "optimal": r.optimal,
                    "infeasible": r.infeasible,
                    "skipped": r.skipped,
                }
                for r in self.refs
            ],
        }


def _rel(a: float, b: float) -> float:
    return abs(a - b) / max(1.0, abs(b))


def summarize(rows: list[Row]) -> list[dict[str, object]]:
    """Per group and reference solver: agreement and time ratios (ours / reference)."""
    out: list[dict[str, object]] = []
    groups = list(dict.fromkeys(r.group for r in rows))
    solvers = list(dict.fromkeys(ref.solver for r in rows for ref in r.refs))
    for g in groups:
        mine = [r for r in rows if r.group == g]
        times = np.array([r.ours.solve_time for r in mine])
        entry: dict[str, object] = {
            "group": g,
            "instances": len(mine),
            "ours_optimal": sum(r.ours.status.value == "optimal" for r in mine),
            "ours_median_ms": 1e3 * float(np.median(times)),
            "ours_p99_ms": 1e3 * float(np.percentile(times, 99)),
            "ours_max_violation": max(r.violation for r in mine),
        }
        refs: dict[str, object] = {}
        infeasible = [r for r in mine if r.ours.status.value == "infeasible"]
        entry["ours_infeasible"] = len(infeasible)
        for s in solvers:
            ran = [ref for r in infeasible for ref in r.refs if ref.solver == s and not ref.skipped]
            entry[f"{s}_confirms_infeasible"] = f"{sum(ref.infeasible for ref in ran)}/{len(ran)}"
            pairs = [
                (r.ours, ref)
                for r in mine
                for ref in r.refs
                if ref.solver == s and ref.skipped is None and np.isfinite(ref.objective)
            ]
            ran = [ref for r in mine for ref in r.refs if ref.solver == s and ref.skipped is None]
            if not pairs:
                refs[s] = {"ran": len(ran), "solved": 0} if ran else None
                continue
            ratio = np.array([o.solve_time / ref.time for o, ref in pairs])
            diff = np.array([_rel(o.objective, ref.objective) for o, ref in pairs])
            refs[s] = {
                "compared": len(pairs),
                "agree": int(np.sum(diff <= AGREE_TOL)),
                "max_rel_diff": float(np.max(diff)),
                "ours_better": int(sum(o.objective < ref.objective - 1e-9 for o, ref in pairs)),
                "ref_optimal": int(sum(ref.optimal for _, ref in pairs)),
                "ref_median_ms": 1e3 * float(np.median([ref.time for _, ref in pairs])),
                "ratio_median": float(np.median(ratio)),
                "ratio_p95": float(np.percentile(ratio, 95)),
            }
        entry["refs"] = refs
        out.append(entry)
    return out


def print_table(summary: list[dict[str, object]]) -> None:
    """The table of objective agreement and time ratios (ours / reference); "infeas." counts
    instances we proved infeasible (each reference's confirmation is in the JSON summary)."""
    first = summary[0]["refs"]
    assert isinstance(first, dict)
    solvers = list(first)
    head = f"{'size':>16} {'infeas.':>7} {'ours med/p99 ms':>17}"
    for s in solvers:
        head += f" | {s + ' agree':>12} {'med ms':>8} {'ratio med':>9} {'p95':>7}"
    print(head)
    for e in summary:
        line = f"{e['group']:>16} {e['ours_infeasible']:>7} "
        line += f"{e['ours_median_ms']:8.2f}/{e['ours_p99_ms']:<8.2f}"
        refs = e["refs"]
        assert isinstance(refs, dict)
        for s in solvers:
            v = refs.get(s)
            if isinstance(v, dict) and "agree" not in v:
                line += f" | {'none of ' + str(v['ran']):>12} {'':>8} {'':>9} {'':>7}"
            elif isinstance(v, dict):
                agree = f"{v['agree']}/{v['compared']}"
                line += (
                    f" | {agree:>12} {v['ref_median_ms']:8.2f} "
                    f"{v['ratio_median']:9.3f} {v['ratio_p95']:7.3f}"
                )
            else:
                line += f" | {'n/a (size)':>12} {'':>8} {'':>9} {'':>7}"
        print(line)


def print_markdown(summary: list[dict[str, object]]) -> None:
    """The same table as Markdown for the README: per solver "agreeing / compared, median
    ratio ours / solver" (a ratio below 1: ours faster); "-" where the solver did not run
    (licence size), "infeasible, confirmed c/k" where it found no point and confirmed c of the k
    instances we proved infeasible, "no answer on k" where it ran k times
    within its limit without a point or a proof."""
    first = summary[0]["refs"]
    assert isinstance(first, dict)
    solvers = list(first)
    print("| set | instances | ours, median / p99 (ms) | " + " | ".join(solvers) + " |")
    print("|" + " --- |" * (3 + len(solvers)))
    for e in summary:
        cells = [
            str(e["group"]),
            str(e["instances"]),
            f"{e['ours_median_ms']:.2f} / {e['ours_p99_ms']:.2f}",
        ]
        refs = e["refs"]
        assert isinstance(refs, dict)
        for s in solvers:
            v = refs.get(s)
            confirmed = str(e[f"{s}_confirms_infeasible"])
            if isinstance(v, dict) and "agree" not in v and confirmed.split("/")[0] != "0":
                cells.append(f"infeasible, confirmed {confirmed}")
            elif isinstance(v, dict) and "agree" not in v:
                cells.append(f"no answer on {v['ran']}")
            elif isinstance(v, dict):
                cells.append(f"{v['agree']}/{v['compared']}, {v['ratio_median']:.3g}")
            else:
                cells.append("-")
        print("| " + " | ".join(cells) + " |")


def report(rows: list[Row], out: Path) -> None:
    """Print the summary of ``rows`` as a table and as Markdown, and write it with every
    instance's record to the JSON file ``out``."""
    summary = summarize(rows)
    print_table(summary)
    print_markdown(summary)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(
        json.dumps({"summary": summary, "instances": [r.as_dict() for r in rows]}, indent=1)
    )
    print(f"results written to {out}")


def arguments(doc: str, quick_help: str, results: Path) -> argparse.ArgumentParser:
    """A benchmark's command line: its docstring's first line, ``--quick`` (a subset,
    ``quick_help`` says which) and ``--out`` (the JSON results file, ``results`` by
    default); the caller adds its own options and parses."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help=quick_help)
    parser.add_argument("--out", type=Path, default=results, help="JSON results file")
    return parser
