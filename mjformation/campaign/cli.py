"""The ``mjformation campaign`` subcommand (registered by :mod:`mjformation.cli`).

mjformation campaign [--episodes N] [--seed S] [--workers N] [--backend local|ray]
                     [--address ADDR] [--ranges FILE.toml] --out DIR [--resume]
                     [--report-only] [--no-progress] [-v]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

EXIT_USAGE = 2
"""Bad options or ranges, as for ``mjformation run``."""
EXIT_INTERRUPTED = 130
"""Exit status after Ctrl-C (128 + SIGINT), as shells report it."""


def add_parser(sub: Any) -> None:
    """Add the ``campaign`` subcommand to ``sub`` (an argparse subparsers object)."""
    p = sub.add_parser(
        "campaign",
        help="run randomized episodes and write records and a safety report",
        description="Randomized safety campaign: records.jsonl, episodes.parquet, report.md "
        "and the scenario of every failing episode under DIR (docs/campaign.md).",
        epilog="exit status: 0 every episode passed, 7 some did not reach their targets (and "
        "none failed otherwise), 2 bad input, 3 some broke a safety criterion, 4 some raised "
        "or diverged, 130 interrupted",
    )
    p.add_argument("--episodes", type=int, default=1000, help="episodes (default 1000)")
    p.add_argument("--seed", type=int, default=0, help="campaign seed (default 0)")
    p.add_argument(
        "--workers", type=int, default=os.cpu_count() or 1, help="parallel episodes (default: CPUs)"
    )
    p.add_argument("--backend", choices=("local", "ray"), default="local")
    p.add_argument("--address", help="Ray cluster address (--backend ray); default: a local Ray")
    p.add_argument("--ranges", type=Path, metavar="FILE.toml", help="generator ranges to merge")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    p.add_argument("--resume", action="store_true", help="continue the campaign in DIR")
    p.add_argument(
        "--report-only", action="store_true", help="rewrite DIR's report from its records"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("-v", "--verbose", action="store_true", help="log details")


def run(args: argparse.Namespace) -> int:
    """Run the subcommand; returns the exit status (2 with one ``error:`` line on bad input)."""
    from mjformation.campaign.ranges import RangesError
    from mjformation.campaign.records import CampaignFileError
    from mjformation.campaign.runner import CampaignError

    try:
        return _run(args)
    except (CampaignError, CampaignFileError, RangesError) as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_USAGE


def _run(args: argparse.Namespace) -> int:
    from mjformation.campaign.ranges import load_ranges
    from mjformation.campaign.records import exit_status
    from mjformation.campaign.report import report_from_dir
    from mjformation.campaign.runner import run_campaign

    if args.report_only:
        path = report_from_dir(args.out)
        print(f"report: {path}")
        return 0
    ranges = load_ranges(args.ranges)
    try:
        result = run_campaign(
            args.out,
            args.episodes,
            seed=args.seed,
            ranges=ranges,
            workers=args.workers,
            backend=args.backend,
            address=args.address,
            resume=args.resume,
            progress=False if args.no_progress else None,
        )
    except KeyboardInterrupt:
        print(
            f"interrupted: finished episodes are in {args.out / 'records.jsonl'}; "
            "continue with the same command and --resume",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    collisions = sum(1 for r in result.records if r["collisions"] > 0)
    print(
        f"{len(result.records)} episodes ({result.ran} run now): {collisions} with collisions, "
        f"{result.failures} failed"
    )
    print(f"records: {args.out / 'records.jsonl'}")
    print(f"report: {args.out / 'report.md'}")
    return exit_status(result.records)
