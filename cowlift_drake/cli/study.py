"""``cowlift study STUDY.yaml --out DIR [--workers N | --scheduler ADDRESS] [--users ...]
[--set KEY.PATH=VALUE]``."""

from __future__ import annotations

import argparse
from pathlib import Path

from cowlift_drake.cli._common import (
    add_output_and_engine_arguments,
    add_resume_arguments,
    run_on_engine,
)


def cmd_study(args: argparse.Namespace) -> int:
    # Deferred to the command: `cowlift --help` and the other commands do not load it.
    from cowlift_drake.study.runner import run_study

    result = run_on_engine(run_study, args, args.study, args.out, users=args.users)
    n_total = len(result.executed) + len(result.skipped)
    print(f"study: {len(result.executed)} runs done now, {len(result.skipped)} already done "
          f"({n_total} in all), {len(result.failed)} failed now; "
          f"{result.wall_time_s:.0f} s wall time")
    if args.replays and not result.failed:
        # Deferred to the command: `cowlift --help` and the other commands do not load it.
        from cowlift_drake.study.replays import write_mode_replays

        replays = write_mode_replays(args.study, args.out, progress=print,
                                     scenario_overrides=args.overrides or None)
        print(f"replays: {', '.join(i['link'] for i in replays.values())}")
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
    add_output_and_engine_arguments(p)
    p.add_argument("--users", nargs="+", metavar="USER",
                   help="run only these users (the variability plans are then skipped)")
    add_resume_arguments(p)
    p.add_argument("--replays", action="store_true",
                   help="also write one Meshcat replay per mode (replays/<mode>/replay.html, "
                        "linked from report.md)")
    handlers["study"] = cmd_study
