"""The campaign's report: ``report.md`` with PNG figures, every file written atomically.

Headline rates with Clopper-Pearson bounds, distributions (clearance, realized tilt, solve
time), breakdowns by vehicle count, message loss, delay, box count and reference kind, and the
ten worst episodes, each with the command that renders it to MP4.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mjformation.campaign import stats
from mjformation.campaign.generator import generate
from mjformation.campaign.ranges import Ranges, load_ranges
from mjformation.campaign.records import read_journal, read_manifest
from mjformation.campaign.stats import Record

FIGURES = "figures"


def report_from_dir(out: str | Path) -> Path:
    """Rewrite the report of the campaign in ``out`` from its journal; returns its path."""
    out = Path(out)
    manifest = read_manifest(out)
    records = [r for _, r in sorted(read_journal(out / "records.jsonl").items())]
    return write_report(out, records, load_ranges(overrides=manifest["ranges"]))


def write_report(out: Path, records: Sequence[Record], ranges: Ranges) -> Path:
    """Write ``out/report.md`` and ``out/figures/*.png`` for ``records``; returns the report."""
    worst = stats.worst(records)
    commands = {r["episode"]: _render_command(out, r, ranges) for r in worst}
    figures = _figures(out, records)
    parts = [
        _headline(records),
        _distributions(records),
        "".join(f"![{name}]({FIGURES}/{name}.png)\n" for name in figures),
        _breakdowns(records),
        _worst_table(worst, commands),
    ]
    path = out / "report.md"
    _atomic_text(path, "\n".join(parts))
    return path


def _atomic_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def _pct(x: float) -> str:
    return f"{100.0 * x:.2f} %"


def _m(x: float | None, digits: int = 3) -> str:
    return "n/a" if x is None else f"{x:.{digits}f}"


def _headline(records: Sequence[Record]) -> str:
    n = len(records)
    seed = records[0]["campaign_seed"] if records else "n/a"
    collisions = sum(map(stats.collided, records))
    known = [r for r in records if r.get("reached_all") is not None]
    reached = sum(map(stats.reached, known))
    lo, hi = stats.clopper_pearson_interval(reached, len(known))
    failed = [r for r in records if r["failed"]]
    reasons: dict[str, int] = {}
    for r in failed:
        for reason in r["failure_reasons"].split(";"):
            reasons[reason] = reasons.get(reason, 0) + 1
    wall, cpu = stats.values(records, "wall_time_s"), stats.values(records, "cpu_time_s")
    cpu_mean = _mean(cpu)
    done = np.sort(stats.values(records, "finished_unix_s"))
    rate = 3600.0 * (done.size - 1) / (done[-1] - done[0]) if done.size > 1 else None
    sources = sorted({str(r.get("reached_source")) for r in known})
    lines = [
        "# Safety campaign report",
        "",
        f"Campaign seed {seed}, {n} episodes. Versions: "
        + ", ".join(f"{k[2:]} {v}" for k, v in sorted(records[0].items()) if k.startswith("v_"))
        if records
        else "No episodes.",
        "",
        "| measure | value |",
        "|---|---|",
        f"| collisions (vehicle-vehicle or vehicle-box contact) | {collisions} of {n} = "
        f"{_pct(collisions / max(n, 1))} |",
        f"| collision rate, 95 % upper bound (one-sided Clopper-Pearson) | "
        f"{_pct(stats.clopper_pearson_upper(collisions, n))} |",
        f"| success: every vehicle reached ({', '.join(sources) or 'n/a'}) | {reached} of "
        f"{len(known)} = {_pct(reached / max(len(known), 1))} (95 % CI {_pct(lo)} - {_pct(hi)}) |",
        f"| failed, any reason | {len(failed)} of {n}: "
        + (", ".join(f"{k} {v}" for k, v in sorted(reasons.items())) or "none")
        + " |",
        f"| episode wall time mean / max (s) | {_m(_mean(wall), 1)} / "
        f"{_m(float(wall.max()) if wall.size else None, 1)} |",
        f"| episode CPU time mean (s); episodes per hour per core | {_m(cpu_mean, 1)}; "
        f"{_m(3600.0 / cpu_mean if cpu_mean else None, 0)} |",
        f"| throughput, episodes per hour (first to last finish; resumed runs include the pause) "
        f"| {_m(rate, 0)} |",
        "",
    ]
    return "\n".join(lines)


def _mean(x: np.ndarray) -> float | None:
    return float(x.mean()) if x.size else None


def _distributions(records: Sequence[Record]) -> str:
    boxed = [r for r in records if r["n_boxes"] > 0]
    low = [
        ("clearance to boxes, m (episodes with boxes)", "min_clearance_obstacle_m", boxed),
        ("clearance between vehicles, m", "min_clearance_vehicles_m", records),
        ("centre-of-mass rule margin to boxes, m", "obstacle_margin_min_m", boxed),
        ("centre-of-mass separation rule margin, m", "separation_margin_min_m", records),
    ]
    high = [
        ("realized tilt, deg (episode max)", "max_tilt_deg"),
        ("commanded tilt, deg (episode max)", "max_commanded_tilt_deg"),
        ("solve time p50, ms (episode)", "solve_ms_p50"),
        ("solve time p99, ms (episode)", "solve_ms_p99"),
        ("solve time max, ms (episode)", "solve_ms_max"),
    ]
    lines = [
        "## Distributions over episodes",
        "",
        "| smallest value of an episode | min | p1 | p5 | median |",
        "|---|---|---|---|---|",
    ]
    for label, key, group in low:
        qs = stats.quantiles(stats.values(group, key), (0, 1, 5, 50))
        lines.append(f"| {label} | " + " | ".join(_m(q) for q in qs) + " |")
    lines += ["", "| episode value | median | p95 | p99 | max |", "|---|---|---|---|---|"]
    for label, key in high:
        qs = stats.quantiles(stats.values(records, key), (50, 95, 99, 100))
        lines.append(f"| {label} | " + " | ".join(_m(q, 2) for q in qs) + " |")
    return "\n".join([*lines, ""])


def _breakdowns(records: Sequence[Record]) -> str:
    keys = [
        ("vehicles", lambda r: r["n_vehicles"]),
        ("message loss", stats.loss_bin),
        ("delay (periods)", lambda r: r["delay_periods"]),
        ("boxes", lambda r: r["n_boxes"]),
        ("reference", lambda r: r["reference_kind"]),
        ("sensor position noise (std)", stats.noise_bin),
        ("degraded rotor (thrust scale)", stats.fault_bin),
    ]
    out = ["## Breakdowns", ""]
    for title, key in keys:
        out += [
            f"### By {title}",
            "",
            f"| {title} | episodes | collisions | reached | failed | min clearance (m) "
            "| max tilt (deg) |",
            "|---|---|---|---|---|---|---|",
        ]
        for row in stats.breakdown(records, key):
            e = max(row.episodes, 1)
            out.append(
                f"| {row.label} | {row.episodes} | {row.collisions} ({_pct(row.collisions / e)}) "
                f"| {_pct(row.reached / e)} | {row.failed} | {_m(row.min_clearance_m)} "
                f"| {_m(row.max_tilt_deg, 1)} |"
            )
        out.append("")
    return "\n".join(out)


def _render_command(out: Path, r: Record, ranges: Ranges) -> str:
    """The command rendering episode ``r``: its saved failure file, or one written now under
    ``worst/`` (regenerated, checked against the record's scenario hash)."""
    from mjformation.campaign.runner import failure_path

    path = failure_path(out, r["episode"])
    if not path.exists():
        episode = generate(r["campaign_seed"], r["episode"], ranges)
        if episode.digest != r["scenario_hash"]:
            return "(scenario differs from the record: other ranges or package version)"
        path = out / "worst" / path.name
        episode.save(path)
    return f"`mjformation run {path} --video {path.with_suffix('.mp4').name}`"


def _worst_table(worst: Sequence[Record], commands: dict[int, str]) -> str:
    lines = [
        "## The worst episodes",
        "",
        "Collisions first, then other unsafe episodes (floor strikes, broken rules, tilt, left "
        "the arena), then other failures, then by the smallest clearance.",
        "",
        "| episode | reference | vehicles | boxes | loss | delay | collisions | min clearance (m) "
        "| max tilt (deg) | failure | render |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in worst:
        lines.append(
            f"| {r['episode']} | {r['reference_kind']} | {r['n_vehicles']} | {r['n_boxes']} "
            f"| {r['loss_probability']:.2f} | {r['delay_periods']} | {r['collisions']} "
            f"| {_m(stats.min_clearance(r))} | {_m(r['max_tilt_deg'], 1)} "
            f"| {r['failure_reasons'] or '-'} | {commands[r['episode']]} |"
        )
    return "\n".join([*lines, ""])


def _figures(out: Path, records: Sequence[Record]) -> list[str]:
    """Histograms of clearance, realized tilt and solve time; rates by vehicle count."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = out / FIGURES
    folder.mkdir(parents=True, exist_ok=True)
    names = []

    def save(fig: Any, name: str) -> None:
        fig.tight_layout()
        tmp = folder / f".{name}.tmp.png"
        fig.savefig(tmp, dpi=110)
        plt.close(fig)
        os.replace(tmp, folder / f"{name}.png")
        names.append(name)

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
    for ax, key, title in zip(
        axes,
        ("min_clearance_obstacle_m", "min_clearance_vehicles_m"),
        ("to boxes", "between vehicles"),
        strict=True,
    ):
        ax.hist(stats.values(records, key), bins=40, color="tab:blue")
        ax.axvline(0.0, color="tab:red", lw=1)
        ax.set(xlabel=f"smallest clearance {title} (m)", ylabel="episodes")
    save(fig, "clearance")

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
    tilt = stats.values(records, "max_tilt_deg")
    axes[0].hist(tilt, bins=40, color="tab:orange")
    limits = stats.values(records, "tilt_limit_deg")
    if limits.size:
        axes[0].axvline(float(limits.max()) + 2.0, color="tab:red", lw=1, label="limit + 2 deg")
        axes[0].legend()
    axes[0].set(xlabel="realized tilt, episode max (deg)", ylabel="episodes")
    p99 = stats.values(records, "solve_ms_p99")
    axes[1].hist(np.log10(np.maximum(p99, 1e-3)), bins=40, color="tab:green")
    axes[1].set(xlabel="log10 solve time p99 per episode (ms)", ylabel="episodes")
    save(fig, "tilt_solve")

    rows = stats.breakdown(records, lambda r: r["n_vehicles"])
    fig, ax = plt.subplots(figsize=(5, 3.2))
    x = [int(r.label) for r in rows]
    ax.plot(x, [r.collisions / r.episodes for r in rows], "o-", label="collision rate")
    ax.plot(x, [r.reached / r.episodes for r in rows], "s-", label="reached rate")
    ax.set(xlabel="vehicles", ylabel="fraction of episodes", ylim=(-0.02, 1.02))
    ax.legend()
    save(fig, "by_vehicles")
    return names
