"""Run a campaign: episodes 0..N-1 on a local process pool or on Ray, journaled, resumable.

Backends yield finished episodes in any order; the calling process alone writes the journal
(``records.jsonl``, :class:`~mjformation.campaign.records.Journal`), saves every failing
episode's scenario under ``failures/`` and, once all episodes are in, writes
``episodes.parquet`` and the report. ``campaign.json`` holds the campaign's seed and ranges;
``resume=True`` checks them and runs only the episodes the journal lacks.
"""

from __future__ import annotations

import json
import logging
import multiprocessing
import os
import signal
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from mjformation.campaign.episode import Task, run_task
from mjformation.campaign.ranges import Ranges, load_ranges
from mjformation.campaign.records import (
    Journal,
    read_journal,
    read_manifest,
    versions,
    write_parquet,
)

logger = logging.getLogger(__name__)

BACKENDS = ("local", "ray")
Result = tuple[dict[str, Any], str | None]


class CampaignError(ValueError):
    """A campaign that cannot start: bad options or an output folder of another campaign."""


@dataclass(frozen=True)
class CampaignResult:
    """A finished campaign.

    Attributes:
        out: its folder.
        records: every episode's record, by episode index.
        ran: episodes simulated by this call (the others came from the journal).
    """

    out: Path
    records: list[dict[str, Any]]
    ran: int

    @property
    def failures(self) -> int:
        """Failed episodes."""
        return sum(1 for r in self.records if r["failed"])


def failure_path(out: Path, index: int) -> Path:
    """Where a failing episode's scenario is saved."""
    return out / "failures" / f"e{index:06d}.toml"


def run_campaign(
    out: str | Path,
    episodes: int,
    seed: int = 0,
    ranges: Ranges | None = None,
    workers: int = 1,
    backend: str = "local",
    address: str | None = None,
    resume: bool = False,
    progress: bool | None = None,
    report: bool = True,
    on_record: Callable[[dict[str, Any]], None] | None = None,
) -> CampaignResult:
    """Run (or resume) a campaign of ``episodes`` episodes into the folder ``out``.

    Args:
        out: output folder (created).
        episodes: number of episodes, indices 0..episodes-1.
        seed: campaign seed.
        ranges: generator ranges; None = the defaults.
        workers: parallel episodes (local processes, or Ray CPUs of a local Ray).
        backend: ``"local"`` (process pool; ``workers = 1`` runs in this process) or ``"ray"``.
        address: Ray cluster address (``ray`` backend); None starts a local Ray.
        resume: continue the campaign already in ``out``.
        progress: tqdm bar on stderr; None = when stderr is a terminal.
        report: write ``report.md`` and its figures at the end.
        on_record: called with each new record after it is journaled.

    Raises:
        CampaignError: bad options, or ``out`` holds another (or, without ``resume``, any)
            campaign.
        KeyboardInterrupt: passed on after the workers are stopped; the journal is complete
            up to the last finished episode.
    """
    ranges = load_ranges() if ranges is None else ranges
    out = Path(out)
    _check_options(episodes, seed, workers, backend, address)
    done = _prepare(out, seed, episodes, ranges, resume)
    todo = [(seed, i, ranges) for i in range(episodes) if i not in done]
    bar = _bar(episodes, episodes - len(todo), progress)
    lines = _StatusLines(episodes, episodes - len(todo)) if _lines_wanted(progress) else None
    old = [r for i, r in done.items() if i < episodes]
    failures = sum(1 for r in old if r["failed"])
    collisions = sum(1 for r in old if r["collisions"] > 0)
    journal = Journal(out / "records.jsonl")
    try:
        for record, text in _backend(todo, workers, backend, address):
            _keep(out, journal, record, text)
            done[record["episode"]] = record
            failures += text is not None
            collisions += record["collisions"] > 0
            bar.set_postfix(failures=failures, collisions=collisions, refresh=False)
            bar.update(1)
            if lines is not None:
                lines.update(failures, collisions)
            if on_record is not None:
                on_record(record)
    finally:
        bar.close()
        journal.close()
    return _finish(out, [done[i] for i in range(episodes)], ranges, report, len(todo))


def _finish(
    out: Path, records: list[dict[str, Any]], ranges: Ranges, report: bool, ran: int
) -> CampaignResult:
    """Parquet export and report of a complete campaign."""
    write_parquet(records, out / "episodes.parquet")
    if report:
        from mjformation.campaign.report import write_report

        write_report(out, records, ranges)
    return CampaignResult(out, records, ran)


def _bar(total: int, initial: int, progress: bool | None) -> tqdm:
    """The progress bar: episodes, ETA, episodes/s and (as postfix) failures so far."""
    return tqdm(
        total=total,
        initial=initial,
        unit="ep",
        desc="campaign",
        file=sys.stderr,
        disable=not (sys.stderr.isatty() if progress is None else progress),
        smoothing=0.1,
        bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}, "
        "{rate_noinv_fmt}{postfix}]",  # episodes/s even below one per second
    )


STATUS_INTERVAL_S = 60.0
"""Seconds between two status lines when stderr is not a terminal (a log, CI, nohup)."""


def _lines_wanted(progress: bool | None) -> bool:
    """Status lines instead of the bar: progress left to the terminal test, and no terminal."""
    return progress is None and not sys.stderr.isatty()


class _StatusLines:
    """One plain line on stderr at most every :data:`STATUS_INTERVAL_S` and at the end: the
    bar's figures (episodes, rate, ETA, failures, collisions) for a log that keeps no ``\r``."""

    def __init__(self, total: int, done: int) -> None:
        self.total, self.done, self.first = total, done, done
        self.start = self.last = time.monotonic()

    def update(self, failures: int, collisions: int) -> None:
        self.done += 1
        now = time.monotonic()
        if now - self.last < STATUS_INTERVAL_S and self.done < self.total:
            return
        self.last = now
        rate = (self.done - self.first) / max(now - self.start, 1e-9) * 60.0
        eta = (self.total - self.done) / rate if rate > 0 else float("inf")
        print(
            f"campaign: {self.done}/{self.total} episodes, {rate:.1f} per min, "
            f"ETA {eta:.0f} min, failures {failures}, collisions {collisions}",
            file=sys.stderr,
            flush=True,
        )


def _check_options(episodes: int, seed: int, workers: int, backend: str, address: str | None):
    if episodes < 1:
        raise CampaignError(f"--episodes {episodes}: must be >= 1")
    if seed < 0:
        raise CampaignError(f"--seed {seed}: must be an integer >= 0")
    if workers < 1:
        raise CampaignError(f"--workers {workers}: must be >= 1")
    if backend not in BACKENDS:
        raise CampaignError(f"--backend {backend!r}: allowed: {list(BACKENDS)}")
    if address is not None and backend != "ray":
        raise CampaignError("--address needs --backend ray")


def _prepare(
    out: Path, seed: int, episodes: int, ranges: Ranges, resume: bool
) -> dict[int, dict[str, Any]]:
    """Check or write ``campaign.json``; the records already in the journal."""
    manifest = out / "campaign.json"
    journal = out / "records.jsonl"
    if manifest.exists():
        old = read_manifest(out)
        if not resume:
            raise CampaignError(
                f"{out} already holds a campaign (seed {old['seed']}): pass --resume to "
                "continue it, or choose another --out"
            )
        if old["seed"] != seed or old["ranges_digest"] != ranges.digest():
            raise CampaignError(
                f"{out} holds the campaign of seed {old['seed']} and ranges digest "
                f"{old['ranges_digest'][:12]}, not seed {seed} and {ranges.digest()[:12]}: resume "
                "with the same --seed and --ranges, or choose another --out"
            )
        done = read_journal(journal)
    else:
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise CampaignError(
                f"--out {out}: cannot create the output folder ({err.strerror}): give a "
                "writable directory path"
            ) from err
        if journal.exists():
            raise CampaignError(f"{journal} exists without campaign.json: choose another --out")
        done = {}
    content = {
        "seed": seed,
        "episodes": episodes,
        "ranges_digest": ranges.digest(),
        "ranges": ranges.as_dict(),
        "versions": versions(),
    }
    tmp = manifest.with_name(".campaign.json.tmp")
    tmp.write_text(json.dumps(content, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, manifest)
    return done


def _keep(out: Path, journal: Journal, record: dict[str, Any], text: str | None) -> None:
    """Stamp ``record`` with its finishing time and journal it; save a failure's scenario
    ``text`` (None: the episode passed)."""
    record["finished_unix_s"] = time.time()
    journal.append(record)
    if text is not None:
        _save_failure(out, record["episode"], text)


def _save_failure(out: Path, index: int, text: str) -> None:
    path = failure_path(out, index)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def _backend(todo: list[Task], workers: int, backend: str, address: str | None):
    if backend == "ray":
        return _ray(todo, workers, address)
    if workers == 1:
        return (run_task(t) for t in todo)
    return _pool(todo, workers)


def _ignore_sigint() -> None:
    """Pool workers leave Ctrl-C to the parent, which stops them (no tracebacks from each)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _pool(todo: list[Task], workers: int) -> Iterator[Result]:
    """Episodes on ``workers`` spawned processes (fresh interpreters: no forked threads)."""
    if not todo:
        return
    pool = multiprocessing.get_context("spawn").Pool(workers, initializer=_ignore_sigint)
    try:
        yield from pool.imap_unordered(run_task, todo, chunksize=1)
        pool.close()
    finally:
        pool.terminate()
        pool.join()


def _ray(todo: list[Task], workers: int, address: str | None) -> Iterator[Result]:
    """Episodes as Ray tasks, at most two per CPU in flight; a local Ray is started (with
    ``workers`` CPUs) and stopped here unless one is running or ``address`` is given."""
    try:
        import ray
    except ImportError as err:
        raise CampaignError("--backend ray needs Ray: pip install 'mjformation[campaign]'") from err
    started = not ray.is_initialized()
    if started:
        ray.init(
            address=address,
            num_cpus=None if address else workers,
            include_dashboard=False,
            log_to_driver=False,
            logging_level=logging.ERROR,
            runtime_env={"env_vars": {"OPENBLAS_NUM_THREADS": "1"}},
        )
    remote = ray.remote(num_cpus=1, max_retries=0)(run_task)
    window = 2 * max(1, int(ray.cluster_resources().get("CPU", workers)))
    queue, pending = list(todo), list[Any]()
    try:
        while queue or pending:
            while queue and len(pending) < window:
                pending.append(remote.remote(queue.pop(0)))
            ready, pending = ray.wait(pending, num_returns=1)
            yield ray.get(ready[0])
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
        if started:
            ray.shutdown()
