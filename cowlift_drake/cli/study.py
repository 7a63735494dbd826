"""``cowlift study STUDY.yaml --out DIR [--workers N | --scheduler ADDRESS] [--users ...]
[--set KEY.PATH=VALUE]``."""

from __future__ import annotations

import argparse
from pathlib import Path

from cowlift_drake.cli._common import StudyProgress, add_engine_arguments, add_set_argument


def cmd_study(args: argparse.Namespace) -> int:
    from cowlift_drake.study.runner import run_study

    bar = StudyProgress(enabled=False if args.quiet else (True if args.progress else None))
    try:
        result = run_study(args.study, args.out, workers=args.workers,
                           scheduler=args.scheduler, dashboard=args.dashboard, users=args.users,
                           retry_failed=args.retry_failed, progress=bar,
                           scenario_overrides=args.overrides)
    finally:
        bar.close()
    n_total = len(result.executed) + len(result.skipped)
    print(f"study: {len(result.executed)} runs done now, {len(result.skipped)} already done "
          f"({n_total} in all), {len(result.failed)} failed now; "
          f"{result.wall_time_s:.0f} s wall time")
    if (Path(args.out) / "report.md").is_file():
        print(f"report: {Path(args.out) / 'report.md'}")
    return 1 if result.failed else 0


def add_study_parser(subparsers, handlers: dict) -> None:
    """Add ``study`` to a ``cowlift`` sub-parser set; ``handlers["study"]`` runs it."""
    p = subparsers.add_parser(
        "study", help="run a simulated user study (users × modes × transports) and its report",
        description="Runs every user × mode × transport of the study file on a Dask "
                    "cluster (local worker processes by default), resumable (finished runs in --out are not redone) and "
                    "reproducible (same seed, same numbers), then writes the tables, figures "
                    "and report.md into --out.")
    p.add_argument("study", type=Path, help="study YAML (e.g. scenarios/study.yaml)")
    p.add_argument("--out", type=Path, required=True, help="output folder (created; resumed)")
    add_engine_arguments(p)
    p.add_argument("--users", nargs="+", metavar="USER",
                   help="run only these users (the variability plans are then skipped)")
    p.add_argument("--retry-failed", action="store_true", help="redo runs recorded as failed")
    p.add_argument("--progress", action="store_true",
                   help="show the progress bar even when stderr is not a terminal")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_set_argument(p, "base-scenario")
    handlers["study"] = cmd_study
