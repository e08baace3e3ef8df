"""One episode, start to record: generate, load, simulate, summarize. Runs in any worker.

:func:`run_task` is what every backend calls (a process-pool worker, a Ray task, or the
calling process); :func:`replay` reruns a saved scenario file and gives the same record.
"""

from __future__ import annotations

import dataclasses
import logging
import time
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from mjformation.campaign.generator import Episode, episode_from_text, generate
from mjformation.campaign.ranges import Ranges
from mjformation.campaign.records import make_record

logger = logging.getLogger(__name__)

Task = tuple[int, int, Ranges]
"""(campaign seed, episode index, ranges): everything a worker needs."""


def run_task(task: Task) -> tuple[dict[str, Any], str | None]:
    """Run one episode; returns its record and, when it failed, its scenario TOML text."""
    seed, index, ranges = task
    episode = generate(seed, index, ranges)
    record = evaluate(episode)
    return record, episode.text if record["failed"] else None


def replay(path: str | Path) -> dict[str, Any]:
    """The record of a scenario file saved by a campaign, simulated again."""
    return evaluate(episode_from_text(Path(path).read_text(encoding="utf-8")))


def evaluate(episode: Episode) -> dict[str, Any]:
    """Simulate ``episode`` and build its record; an exception becomes a failed record."""
    from mjformation.sim import Simulation  # heavy: imported where episodes run

    start, cpu = time.perf_counter(), time.process_time()
    summary: dict[str, Any] = {}
    tilt_limit = final_error = error = None
    try:
        scenario = episode.scenario()
        tilt_limit = scenario.mpc.tilt_max_deg
        sim = Simulation(scenario)
        sim.run(progress=False)
        summary = summary_dict(sim.summary())
        final_error = _final_error(sim)
    except Exception as err:  # one bad episode is a failed record, not a lost campaign
        logger.warning("episode %d raised %s: %s", episode.index, type(err).__name__, err)
        error = f"{type(err).__name__}: {err}"
    head = {
        "campaign_seed": episode.campaign_seed,
        "episode": episode.index,
        "scenario_seed": _scenario_seed(episode),
        "scenario_hash": episode.digest,
        **episode.labels,
    }
    record = make_record(head, summary, tilt_limit, final_error, error)
    record["wall_time_s"] = time.perf_counter() - start
    record["cpu_time_s"] = time.process_time() - cpu
    return record


def summary_dict(summary: Any) -> dict[str, Any]:
    """The summary as a plain dict, whether ``Simulation.summary()`` gives a dict or a typed
    object with a JSON form (``to_dict`` / ``as_dict`` / a dataclass)."""
    if isinstance(summary, dict):
        return summary
    for name in ("to_dict", "as_dict", "to_json_dict"):
        method = getattr(summary, name, None)
        if callable(method):
            return dict(method())
    if dataclasses.is_dataclass(summary) and not isinstance(summary, type):
        return dataclasses.asdict(summary)
    raise TypeError(f"cannot read a run summary of type {type(summary).__name__}")


def _final_error(sim: Any) -> float | None:
    """Largest distance of a vehicle from its target at the last recorded state (m)."""
    log = getattr(sim, "log", None)
    if log is None or not hasattr(log, "tracking_error"):
        return None
    errors = log.tracking_error()
    return float(np.max(errors[-1])) if len(errors) else None


def _scenario_seed(episode: Episode) -> int | None:
    """The ``seed`` key of the scenario text (gusts, message loss)."""
    seed = tomllib.loads(episode.text).get("seed")
    return seed if isinstance(seed, int) else None
