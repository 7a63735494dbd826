"""``cowlift sweep SWEEP.yaml --out DIR [--workers N | --scheduler ADDRESS] [--set ...]``."""

from __future__ import annotations

import argparse
from pathlib import Path

from cowlift_drake.cli._common import (
    add_output_and_engine_arguments,
    add_resume_arguments,
    run_on_engine,
)


def cmd_sweep(args: argparse.Namespace) -> int:
    # Deferred to the command: `cowlift --help` and the other commands do not load it.
    from cowlift_drake.study.sweep.run import run_sweep

    result = run_on_engine(run_sweep, args, args.sweep, args.out, label="sweep")
    n_total = len(result.executed) + len(result.skipped)
    print(f"sweep: {result.n_points} points, {len(result.executed)} runs done now, "
          f"{len(result.skipped)} already done ({n_total} in all), {len(result.failed)} failed "
          f"now; {result.wall_time_s:.0f} s wall time")
    for name in ("results.parquet", "results.csv", "report.md"):
        if (Path(args.out) / name).is_file():
            print(f"{name.split('.')[0]}: {Path(args.out) / name}")
    return 1 if result.failed else 0


def add_sweep_parser(subparsers, handlers: dict) -> None:
    """Add ``sweep`` to a ``cowlift`` sub-parser set; ``handlers["sweep"]`` runs it."""
    p = subparsers.add_parser(
        "sweep", help="a parameter sweep: scenario fields × users/profiles, one table",
        description="Runs every point of the sweep file's design (factors: scenario field "
                    "paths as --set takes them, partner profiles, users, modes) × transport × "
                    "repetition on a Dask cluster (local worker processes by default), "
                    "resumable and reproducible, then writes a tidy results table (Parquet, "
                    "or CSV without pyarrow), a figure per factor and report.md into --out.")
    p.add_argument("sweep", type=Path, help="sweep YAML (e.g. scenarios/sweep_example.yaml)")
    add_output_and_engine_arguments(p)
    add_resume_arguments(p)
    handlers["sweep"] = cmd_sweep
