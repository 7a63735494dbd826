"""``cowlift calibrate-ft SCENARIO``: fit the wrist sensor's bias, mounting and payload from
static poses (:mod:`cowlift_drake.calibration.procedure`), or ``--check`` an existing calibration."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from cowlift_drake.cli._common import add_scenario_arguments, load_scenario_arg
from cowlift_drake.errors import CowliftError

#: Exit status of a ``--check`` that failed (a residual above its threshold).
EXIT_CHECK_FAILED = 1


def _wrist_offsets(text: str) -> list[list[float]]:
    """``J4,J5,J6;J4,J5,J6;...`` (deg) → offsets."""
    try:
        poses = [[float(x) for x in pose.split(",")] for pose in text.split(";") if pose.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected J4,J5,J6 offsets in degrees separated by ';', got {text!r}") from None
    if not poses or any(len(p) != 3 for p in poses):
        raise argparse.ArgumentTypeError(
            f"expected J4,J5,J6 offsets in degrees separated by ';', got {text!r}")
    return poses


def add_calibrate_parser(subparsers, handlers: dict) -> None:
    """Add ``calibrate-ft`` to ``subparsers`` and register its handler."""
    # Deferred to the command: `cowlift --help` and the other commands do not load it.
    from cowlift_drake.calibration.defaults import (
        CHECK_FORCE_RMS_N,
        CHECK_TORQUE_RMS_NM,
        DEFAULT_WRIST_OFFSETS_DEG,
    )

    p = subparsers.add_parser(
        "calibrate-ft", help="calibrate the wrist FT sensor: bias, mounting, payload",
        description="Move through static poses (planned, timed and collision-checked), average "
        "the FT readings at each and fit by least squares the sensor bias, its mounting "
        "rotation and the payload's mass and centre of mass; write a scenario fragment. With "
        "--check, test the scenario's calibration instead (exit status 1 if it fails). Runs on "
        "the simulated station (the scenario's ft_sensor section), or with --hardware on the "
        "robot behind the LCM bridges (the loop of 'cowlift run --hardware': watchdog, hold, "
        "protective stop); the robot must be at the base first.")
    add_scenario_arguments(p)
    p.add_argument("--out", type=Path, default=Path("ft_calibration.yaml"),
                   help="scenario fragment to write (YAML, ft_calibration.yaml)")
    p.add_argument("--check", action="store_true",
                   help="check the scenario's calibration against the thresholds; write nothing")
    p.add_argument("--rotation", choices=("rpy", "yaw", "none"), default="rpy",
                   help="which part of the mounting rotation to fit (rpy)")
    offsets = ";".join(",".join(f"{x:g}" for x in o) for o in DEFAULT_WRIST_OFFSETS_DEG)
    p.add_argument("--wrist-offsets", type=_wrist_offsets, metavar="J4,J5,J6;...",
                   help=f"the poses: wrist joint offsets (deg) from the base ({offsets})")
    p.add_argument("--base-deg", type=lambda t: [float(x) for x in t.split(",")],
                   metavar="Q1,...,Q6",
                   help="base configuration (deg; default the demonstration's middle sample)")
    p.add_argument("--settle", type=float, default=0.6, help="rest before sampling (s, 0.6)")
    p.add_argument("--sample", type=float, default=1.0,
                   help="readings averaged at each pose (s, 1.0)")
    p.add_argument("--force-threshold", type=float, default=CHECK_FORCE_RMS_N, metavar="N",
                   help=f"--check: largest force residual RMS per axis (N, {CHECK_FORCE_RMS_N})")
    p.add_argument("--torque-threshold", type=float, default=CHECK_TORQUE_RMS_NM, metavar="NM",
                   help="--check: largest torque residual RMS per axis (N·m, "
                        f"{CHECK_TORQUE_RMS_NM})")
    p.add_argument("--hardware", action="store_true",
                   help="run the poses on the robot behind the bridges (hardware section: LCM "
                   "URL, channels); refused unless the robot is at the base")
    p.add_argument("--quiet", action="store_true", help="print only the verdict")
    handlers["calibrate-ft"] = cmd_calibrate_ft


def cmd_calibrate_ft(args: argparse.Namespace) -> int:
    # Deferred to the command: `cowlift --help` and the other commands do not load it.
    from cowlift_drake.calibration.fit import AXES
    from cowlift_drake.calibration.procedure import (
        DEFAULT_WRIST_OFFSETS_DEG,
        check_calibration,
        fit_record,
        plan_poses,
        record_simulated,
        write_fragment,
    )
    from cowlift_drake.cli._common import require_writable_file
    from cowlift_drake.planning.transport import TransportPlanner

    for name in ("settle", "sample", "force_threshold", "torque_threshold"):
        value = getattr(args, name)
        if not (np.isfinite(value) and value >= 0) or (name == "sample" and value == 0):
            raise CowliftError(f"--{name.replace('_', '-')}: expected a number "
                               f"{'> 0' if name == 'sample' else '≥ 0'}, got {value}")
    if not args.check:
        require_writable_file(args.out)
    scenario = load_scenario_arg(args)
    planner = TransportPlanner(scenario)
    base = None
    if args.base_deg is not None:
        n = planner.plant.num_positions()
        if len(args.base_deg) != n:
            raise CowliftError(f"--base-deg: expected {n} joint values, got {len(args.base_deg)}")
        base = np.radians(args.base_deg)
    # Deferred to the command: `cowlift --help` and the other commands do not load it.
    from cowlift_drake.calibration.defaults import (
        HARDWARE_JOINT_SPEED_FRACTION,
        HARDWARE_TCP_SPEED_FRACTION,
    )

    if args.hardware:   # refuse before planning the poses if the robot is not at the base
        # Deferred to the command: `cowlift --help` and the other commands do not load it.
        from cowlift_drake.calibration.hardware_run import require_robot_at

        require_robot_at(scenario, base if base is not None else planner.demo.q[
            len(planner.demo.q) // 2])
    plan = plan_poses(planner, base=base,
                      offsets_deg=args.wrist_offsets or DEFAULT_WRIST_OFFSETS_DEG,
                      joint_speed_fraction=HARDWARE_JOINT_SPEED_FRACTION if args.hardware
                      else 1.0,
                      tcp_speed_fraction=HARDWARE_TCP_SPEED_FRACTION if args.hardware else 1.0)
    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, file=sys.stderr))
    if args.hardware:
        # Deferred to the command: `cowlift --help` and the other commands do not load it.
        from cowlift_drake.calibration.hardware_run import record_hardware
        from cowlift_drake.link.run import refuse_simulation_only

        refuse_simulation_only(scenario)
        hw = record_hardware(scenario, planner, plan, settle_s=args.settle,
                             sample_s=args.sample,
                             log=lambda text: say(f"calibrate-ft (hardware): {text}"))
        record = hw.record
        say(f"calibrate-ft (hardware): joint speeds: executed up to "
            f"{100 * hw.executed_peak_ratio:.1f} % of the limits, planned up to "
            f"{100 * hw.plan_peak_ratio:.1f} %; {hw.holds} watchdog holds (outside the "
            "sampling windows)")
    else:
        say(f"calibrate-ft: {len(plan.poses)} poses, {plan.motion_s:.1f} s of checked motion "
            f"(simulated station)")
        record = record_simulated(scenario, plan, settle_s=args.settle, sample_s=args.sample,
                                  progress=lambda k, n: say(f"  pose {k}/{n} recorded"))
    if args.check:
        result = check_calibration(scenario, record, force_threshold_N=args.force_threshold,
                                   torque_threshold_Nm=args.torque_threshold)
        print(f"check of {scenario.source}: residual RMS at rest per axis after compensation")
        print("\n".join(result.lines()))
        print("PASS" if result.passed else "FAIL")
        return 0 if result.passed else EXIT_CHECK_FAILED
    cal = fit_record(record, rotation=args.rotation)
    write_fragment(args.out, cal, scenario.source)
    if not args.quiet:
        print(f"payload mass      {cal.mass_kg:.4f} kg")
        print(f"centre of mass S  {np.round(cal.com_S_m * 1000, 2).tolist()} mm")
        print(f"mounting rpy      {np.round(cal.mounting_rpy_deg, 3).tolist()} deg")
        print(f"bias (S) [τ; f]   {np.round(cal.bias_S, 4).tolist()} N·m, N")
        print("residual RMS      " + ", ".join(
            f"{a} {v:.4g}" for a, v in zip(AXES, cal.residual_rms, strict=True)) + " (N·m, N)")
        print(f"condition number  {cal.condition_number:.3g}")
    for warning in cal.warnings:
        print(f"calibrate-ft: warning: {warning}", file=sys.stderr)
    print(f"wrote {args.out}")
    return 0
