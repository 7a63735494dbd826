"""``cowlift plan SCENARIO``: plan, time and collision-check the scenario's transports."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cowlift_drake.cli._common import add_scenario_arguments, load_scenario_arg, transport_indices
from cowlift_drake.errors import LimitViolationError


def cmd_plan(args: argparse.Namespace) -> int:
    # Deferred to the command: `cowlift --help` and the other commands do not load it.
    from cowlift_drake.outputs.trajectory_csv import save_trajectory_csv, write_json_atomic
    from cowlift_drake.planning.transport import TransportPlanner, failed_repair_note

    scenario = load_scenario_arg(args)
    planner = TransportPlanner(scenario)
    rows, refused = [], []
    # Every selected transport is planned before anything is written: a bad pose (a
    # ScenarioError) in any of them leaves --out untouched.
    plans = []
    for i in transport_indices(args.transport, len(scenario.transports)):
        try:
            plans.append(planner.plan(i, args.planner, seed=args.seed,
                                      require_collision_free=False))
        except LimitViolationError as exc:
            refused.append(f"{scenario.transports[i].name or i + 1}: {exc}")
    for planned in plans:
        row = planned.summary()
        if args.planner == "dmp":
            row.update(repair_row(planned))
        rows.append(row)
        if not planned.collision.collision_free:
            note = failed_repair_note(planned.info)
            refused.append(
                f"{row['transport']}: collides at t = {planned.collision.first_collision_time_s:.2f}"
                f" s ({' / '.join(planned.collision.body_pair or ('?', '?'))})"
                + (f"; {note}" if note else "")
            )
        elif args.out:
            save_trajectory_csv(args.out / f"{row['transport']}_{args.planner}.csv", planned)
    print_plan_table(rows)
    if args.planner == "dmp":
        print_repair_table(rows)
    if args.out and rows:
        write_json_atomic(args.out / f"plan_{args.planner}.json", rows)
    for line in refused:
        print(f"REFUSED {line}", file=sys.stderr)
    return 2 if refused else 0


def _print_table(head: str, lines) -> None:
    """A text table: ``head``, a rule as wide, then ``lines``."""
    print(head)
    print("-" * len(head))
    for line in lines:
        print(line)


def print_plan_table(rows: list[dict]) -> None:
    head = (f"{'transport':<12} {'planner':<7} {'T [s]':>6} {'path [rad]':>10} {'TCP [m]':>8} "
            f"{'v_max/limit [m/s]':>18} {'clearance [m]':>13} {'free':>5}")
    _print_table(head, (
        f"{r['transport']:<12} {r['planner']:<7} {r['duration_s']:6.2f} "
        f"{r['joint_path_length_rad']:10.3f} {r['tcp_path_length_m']:8.3f} "
        f"{r['max_tcp_speed_m_s']:8.3f} / {r['tcp_speed_limit_m_s']:.2f}   "
        f"{r['min_clearance_m']:13.3f} {'yes' if r['collision_free'] else 'NO':>5}"
        for r in rows))


def repair_row(planned) -> dict:
    """The repair fields of a DMP plan's row (SI units; zeros when the DMP path was free)."""
    rep = planned.info.get("repair")
    keys = ("tcp_rms_from_dmp_m", "tcp_max_from_dmp_m", "joint_rms_from_dmp_rad",
            "joint_max_from_dmp_rad", "mean_tcp_height_change_m")
    if rep is None:
        return {"repaired": False, **dict.fromkeys(keys, 0.0), "repair_time_s": 0.0}
    ok = rep["repaired"]
    return {"repaired": bool(ok), **{k: (float(rep[k]) if ok else 0.0) for k in keys},
            "repair_time_s": float(rep["repair_time_s"])}


def print_repair_table(rows: list[dict]) -> None:
    head = (f"{'transport':<12} {'repaired':>8} {'TCP rms/max from DMP [m]':>25} "
            f"{'joint rms/max [rad]':>20} {'mean dz [m]':>11} {'clearance [m]':>13} "
            f"{'planning [s]':>12}")
    print()
    _print_table(head, (
        f"{r['transport']:<12} {'yes' if r['repaired'] else 'no':>8} "
        f"{r['tcp_rms_from_dmp_m']:12.3f} / {r['tcp_max_from_dmp_m']:.3f}   "
        f"{r['joint_rms_from_dmp_rad']:9.3f} / {r['joint_max_from_dmp_rad']:.3f}  "
        f"{r['mean_tcp_height_change_m']:+11.3f} {r['min_clearance_m']:13.3f} "
        f"{r['planning_time_s']:12.2f}"
        for r in rows))


def add_plan_parser(sub, handlers: dict) -> None:
    """Add ``plan`` to ``sub``; ``handlers["plan"]`` runs it."""
    p = sub.add_parser("plan", help="plan, time and collision-check the scenario's transports")
    add_scenario_arguments(p)
    p.add_argument("--planner", choices=("dmp", "bitrrt"), default="dmp",
                   help="path generator (dmp)")
    p.add_argument("--transport", type=int, help="plan only this transport (1-based)")
    p.add_argument("--seed", type=int, help="planner seed (BiTRRT); unseeded runs differ")
    p.add_argument("--out", type=Path, help="folder for the timed trajectories (CSV) and table")
    handlers["plan"] = cmd_plan
