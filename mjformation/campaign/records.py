"""One record per episode: identity, labels, outcome, timings; and the append-only journal.

A record is a flat dict of JSON scalars (one Parquet row). It is built from the run's summary
(``Simulation.summary()``) read defensively: keys the summary does not carry yet are None. The
fields in :data:`TIMING_FIELDS` depend on the machine's speed; every other field is identical
for the same episode whatever the backend, worker count or machine load (:func:`identity`).

The journal ``records.jsonl`` gets one line per finished episode, flushed and fsync'd as it
arrives; a line cut by a crash is dropped when the journal is read again (:func:`read_journal`),
so a resumed campaign redoes exactly the episodes without a complete line.
"""

from __future__ import annotations

import functools
import importlib.metadata
import json
import logging
import math
import os
import platform
from collections.abc import Iterable
from pathlib import Path
from typing import IO, Any

from mjformation.outcome import EXIT_CODES, TILT_TOLERANCE_DEG, RunStatus

logger = logging.getLogger(__name__)

TIMING_FIELDS = (
    "status",
    "status_reasons",
    "wall_time_s",
    "cpu_time_s",
    "finished_unix_s",
    "solve_ms_p50",
    "solve_ms_p99",
    "solve_ms_max",
    "deadline_misses",
    "real_time_factor",
)
"""Fields that depend on the machine's speed: kept in the records, left out of
:func:`identity`. The run status counts deadline misses (planning wall time over the budget),
so it is one of them; its other causes are failure reasons here, from the simulated states."""
PACKAGES = ("mjformation", "mujoco", "numpy", "scipy", "daqp", "osqp")
REACH_TOLERANCE = 0.25
"""m: when the summary has no per-vehicle ``reached``, a vehicle counts as reached if it ends
within this distance of its final target (``reached_source = "final_error"``)."""
FAILED_STATUSES = ("diverged", "aborted")
"""Run statuses (``mjformation.outcome.RunStatus``) that are a failure reason by themselves
(``status:<name>``). "unsafe" and "unreached" are not read: their parts are checked one by
one here (contacts, rules, arena, tilt; the vehicles' ``reached``), except deadline misses,
which depend on the machine's speed and are reported as a timing field."""


@functools.lru_cache(maxsize=1)
def versions() -> dict[str, str]:
    """Versions of Python and of the packages a result depends on."""
    out = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "absent"
    return out


def make_record(
    head: dict[str, Any],
    summary: dict[str, Any],
    tilt_limit_deg: float | None,
    final_error_m: float | None,
    error: str | None,
) -> dict[str, Any]:
    """The record of one episode.

    Args:
        head: identity and labels (campaign seed, episode, scenario seed and hash, labels...).
        summary: the run's summary as a dict (``{}`` when the episode raised).
        tilt_limit_deg: the scenario's ``mpc.tilt_max_deg`` (None when it did not load).
        final_error_m: largest distance of a vehicle from its target at the end (m).
        error: ``"Type: message"`` when the episode raised, else None.
    """
    events = summary.get("contact_events") or []
    floor = sum(1 for e in events if e.get("other") == "floor")
    vehicle = sum(1 for e in events if str(e.get("other", "")).startswith("quad"))
    rules = summary.get("rules") or {}
    planning = summary.get("planning") or {}
    compute = summary.get("compute_ms") or (summary.get("solver") or {}).get("time_ms") or {}
    rec: dict[str, Any] = {
        **head,
        **{f"v_{k}": v for k, v in versions().items()},
        "error": error,
        "status": summary.get("status"),
        "status_reasons": _joined(summary.get("status_reasons")),
        "contacts": summary.get("contacts"),
        "contacts_vehicle": vehicle,
        "contacts_obstacle": len(events) - floor - vehicle,
        "contacts_floor": floor,
        "collisions": len(events) - floor,
        "min_clearance_obstacle_m": _num(summary.get("min_clearance_obstacle_m")),
        "min_clearance_vehicles_m": _num(summary.get("min_clearance_vehicles_m")),
        "obstacle_margin_min_m": _num(rules.get("obstacle_margin_min_m")),
        "separation_margin_min_m": _num(rules.get("separation_margin_min_m")),
        "max_tilt_deg": _num(summary.get("max_tilt_deg")),
        "max_commanded_tilt_deg": _num(summary.get("max_commanded_tilt_deg")),
        "tilt_limit_deg": tilt_limit_deg,
        **_reach(summary.get("vehicles"), final_error_m),
        "recovery_periods": summary.get("recovery_periods"),
        "left_arena": _count(summary.get("left_arena")),
        "nodes_max": planning.get("nodes_max"),
        **_commits(planning.get("commit_counts")),
        "tracking_rms_error_m": _num(summary.get("tracking_rms_error_m")),
        "messages_lost": summary.get("messages_lost", (summary.get("messages") or {}).get("lost")),
        "deadline_misses": summary.get("deadline_misses"),
        "solve_ms_p50": _num(compute.get("p50")),
        "solve_ms_p99": _num(compute.get("p99")),
        "solve_ms_max": _num(compute.get("max")),
        "real_time_factor": _num(summary.get("real_time_factor")),
    }
    reasons = failure_reasons(rec)
    rec["failure_reasons"] = ";".join(reasons)
    rec["failed"] = bool(reasons)
    return rec


def _commits(counts: dict[str, int] | None) -> dict[str, int | None]:
    """Commit chances over all vehicles (the periods of their commit windows up to and
    including the window's commit), how many were stale (no settled view of every neighbour:
    the starvation that leaves vehicles short under loss) and how many committed. Keys are
    ``mjformation.mpc.CommitOutcome`` values ("not-slot" is every other period)."""
    if not counts:
        return {"commit_slots": None, "commit_stale": None, "commits": None}
    slots = sum(n for outcome, n in counts.items() if outcome != "not-slot")
    return {
        "commit_slots": slots,
        "commit_stale": counts.get("stale", 0),
        "commits": counts.get("committed", 0),
    }


UNSAFE_REASONS = frozenset({"collision", "floor", "rule", "tilt", "left_arena"})
"""Failure reasons that break a safety criterion (the others: error, status, not reached)."""


def exit_status(records: list[dict[str, Any]]) -> int:
    """The campaign's exit status: 3 when some episode broke a safety criterion
    (:data:`UNSAFE_REASONS`, the run's "unsafe"), else 4 when one raised, diverged or was
    aborted, else 7 when one did not reach its targets (the run's "unreached"), else 0."""
    reasons = {r for rec in records for r in rec["failure_reasons"].split(";") if r}
    if reasons & UNSAFE_REASONS:
        return EXIT_CODES[RunStatus.UNSAFE]
    if reasons - {"not_reached"}:
        return EXIT_CODES[RunStatus.DIVERGED]
    return EXIT_CODES[RunStatus.UNREACHED] if reasons else 0


def failure_reasons(rec: dict[str, Any]) -> list[str]:
    """Why an episode failed: error, collision, floor strike, a centre-of-mass rule broken,
    not reached, left the arena, realized tilt over the limit, or a status in
    :data:`FAILED_STATUSES`. Every reason is a function of the simulated states only."""
    reasons = []
    if rec["error"] is not None:
        reasons.append("error")
    if rec["collisions"] > 0:
        reasons.append("collision")
    if rec["contacts_floor"] > 0:
        reasons.append("floor")
    margins = (rec["obstacle_margin_min_m"], rec["separation_margin_min_m"])
    if any(m is not None and m < 0.0 for m in margins):
        reasons.append("rule")
    if rec["reached_all"] is False:
        reasons.append("not_reached")
    if rec["left_arena"]:
        reasons.append("left_arena")
    tilt, limit = rec["max_tilt_deg"], rec["tilt_limit_deg"]
    if tilt is not None and limit is not None and tilt > limit + TILT_TOLERANCE_DEG:
        reasons.append("tilt")
    if rec["status"] is not None and str(rec["status"]).lower() in FAILED_STATUSES:
        reasons.append(f"status:{rec['status']}")
    return reasons


def _reach(vehicles: Any, final_error_m: float | None) -> dict[str, Any]:
    """Reach fields from the summary's per-vehicle entries, else from the final error."""
    if vehicles:
        reached = [bool(v.get("reached")) for v in vehicles]
        times = [v.get("time_to_reach_s") for v in vehicles]
        errors = [e for e in (_num(v.get("final_error_m")) for v in vehicles) if e is not None]
        return {
            "reached_all": all(reached),
            "reached_count": sum(reached),
            "reached_source": "summary",
            "time_to_reach_max_s": max(times) if all(t is not None for t in times) else None,
            "final_error_max_m": max(errors) if errors else _num(final_error_m),
            "stall_events": sum(int(v.get("stall_events") or 0) for v in vehicles),
        }
    ok = None if final_error_m is None else bool(final_error_m <= REACH_TOLERANCE)
    return {
        "reached_all": ok,
        "reached_count": None,
        "reached_source": None if ok is None else "final_error",
        "time_to_reach_max_s": None,
        "final_error_max_m": _num(final_error_m),
        "stall_events": None,
    }


def identity(record: dict[str, Any]) -> dict[str, Any]:
    """The record without its wall-time fields: equal for equal episodes on any backend."""
    return {k: v for k, v in record.items() if k not in TIMING_FIELDS}


def _num(value: Any) -> float | None:
    """A finite float, or None (JSON null) for absent, nan or infinite values."""
    if value is None or isinstance(value, bool):
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def _count(value: Any) -> int | None:
    """How many: the length of a list (e.g. the vehicles that left the arena), an int as is."""
    if value is None:
        return None
    return len(value) if isinstance(value, list | tuple) else int(value)


def _joined(value: Any) -> str | None:
    if value is None:
        return None
    if isinstance(value, list | tuple):
        return ";".join(str(v) for v in value)
    return str(value)


# --------------------------------------------------------------------------- journal


class CampaignFileError(ValueError):
    """A campaign folder's file that cannot be read back (the message names it and the fix)."""


def read_manifest(out: Path) -> dict[str, Any]:
    """``out/campaign.json`` with its ``seed``, ``ranges_digest`` and ``ranges``.

    Raises:
        CampaignFileError: missing, unreadable, not JSON or without those keys.
    """
    path = out / "campaign.json"
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise CampaignFileError(
            f"{path}: cannot read the campaign manifest ({err}): give --out a folder a "
            "campaign wrote, or choose a new one"
        ) from err
    missing = [
        k
        for k in ("seed", "ranges_digest", "ranges")
        if not isinstance(manifest, dict) or k not in manifest
    ]
    if missing:
        raise CampaignFileError(
            f"{path}: not a campaign manifest (no {', '.join(missing)}): give --out a folder "
            "a campaign wrote, or choose a new one"
        )
    return manifest


def read_journal(path: Path) -> dict[int, dict[str, Any]]:
    """Records by episode index; a cut last line (crash mid-write) is removed from the file.

    Raises:
        CampaignFileError: unreadable, or a complete line that is not a record.
    """
    if not path.exists():
        return {}
    try:
        return _read_journal(path)
    except (OSError, UnicodeDecodeError) as err:
        raise CampaignFileError(f"{path}: cannot read the journal ({err})") from err


def _read_journal(path: Path) -> dict[int, dict[str, Any]]:
    data = path.read_bytes()
    complete = data[: data.rfind(b"\n") + 1]
    if len(complete) != len(data):
        logger.warning("%s: dropping a cut last line (%d bytes)", path, len(data) - len(complete))
        with path.open("r+b") as f:
            f.truncate(len(complete))
    records: dict[int, dict[str, Any]] = {}
    for number, line in enumerate(complete.decode("utf-8").splitlines(), start=1):
        if line.strip():
            try:
                rec = json.loads(line)
                records[int(rec["episode"])] = rec
            except (ValueError, TypeError, KeyError) as err:
                raise CampaignFileError(
                    f"{path}: line {number} is not an episode record ({err!r}): remove that "
                    "line (the episode runs again with --resume) or choose another --out"
                ) from err
    return records


class Journal:
    """Appends records to ``records.jsonl``, one fsync'd line each (the parent writes alone)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._file: IO[str] = path.open("a", encoding="utf-8")

    def append(self, record: dict[str, Any]) -> None:
        """Write one record and force it to disk."""
        self._file.write(json.dumps(record, sort_keys=True, allow_nan=False) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        """Close the file (idempotent)."""
        if not self._file.closed:
            self._file.close()


def write_parquet(records: Iterable[dict[str, Any]], path: Path) -> bool:
    """All records, sorted by episode, as one Parquet file written atomically.

    Returns False (and logs why) when pyarrow is not installed; the JSONL journal holds the
    same data.
    """
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        logger.warning(
            "pyarrow missing: %s not written (pip install 'mjformation[campaign]')", path
        )
        return False
    rows = sorted(records, key=lambda r: r["episode"])
    tmp = path.with_name(f".{path.name}.tmp")
    pq.write_table(pa.Table.from_pylist(rows), tmp)
    os.replace(tmp, path)
    return True
