"""``cowlift driver-sim``, ``cowlift record-demo`` (see :func:`add_hardware_commands`) and
``cowlift run SCENARIO --hardware`` (:func:`cmd_run_hardware`, the controller side, reached
through ``cowlift run``: :mod:`.run` imports this module, never the other way round)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from cowlift_drake.cli._common import (
    TransportProgress,
    add_scenario_arguments,
    hardware_scenario,
    load_scenario_arg,
    print_summary,
    stop_on_signals,
    time_window,
    transport_indices,
)
from cowlift_drake.errors import CowliftError

#: Flags that are shorthands for ``--set hardware.<field>=...`` / ``simulation.<field>``.
_FIELD_FLAGS = {"lcm_url": "hardware.lcm_url", "status_period_s": "hardware.status_period_s",
                "ft_period_s": "hardware.ft_period_s",
                "ft_channel": "hardware.ft_channel",
                "realtime_priority": "hardware.realtime_priority",
                "controller_period": "simulation.controller_period_s"}



def cmd_driver_sim(args: argparse.Namespace) -> int:
    # Deferred to the command: `cowlift --help` and the other commands do not load it.
    from cowlift_drake.devices.driver_sim import (
        DriverSim,
        WireFaults,
        write_report,
    )
    from cowlift_drake.dmp.demo import load_demo
    from cowlift_drake.modes import parse_mode
    from cowlift_drake.systems.partner.human import HumanParams

    scenario = hardware_scenario(args, _FIELD_FLAGS)
    faults = WireFaults(
        drop_status_ratio=args.drop_status, drop_seed=args.drop_seed,
        stall_status=args.stall_status, nan_ft=args.nan_ft, wrong_joints=args.wrong_joints,
        wrong_joint_count=args.wrong_joint_count,
    )
    if args.hand_guide is not None:
        driver = DriverSim(scenario, hand_guide=load_demo(args.hand_guide), faults=faults,
                           lead_in_s=args.lead_in, tail_s=args.tail)
        what = f"hand-guiding {args.hand_guide}"
    else:
        # Deferred to the command: `cowlift --help` and the other commands do not load it.
        from cowlift_drake.planning.transport import TransportPlanner

        (index,) = transport_indices(args.transport, len(scenario.transports))
        planner_name, _ = parse_mode(args.mode)
        planned = TransportPlanner(scenario).plan(index, planner_name, seed=args.seed)
        human = {"scenario": None, "passive": HumanParams.passive()}.get(args.human)
        driver = DriverSim(scenario, planned=planned, human=human, faults=faults,
                           partner=args.human != "none")
        what = f"transport {planned.query.name} ({args.mode} plan), partner: {args.human}"
    stop_on_signals(driver)
    if args.log:
        driver.status_pub.rows = []
    cfg = driver.config
    if not args.quiet:
        print(f"driver-sim: {what}; LCM {cfg.resolved_url()}: commands on "
              f"{cfg.command_channel!r}, status on {cfg.status_channel!r} every "
              f"{cfg.status_period_s * 1e3:g} ms, FT on {cfg.ft_channel!r} every "
              f"{cfg.ft_period_s * 1e3:g} ms", file=sys.stderr, flush=True)
    report = driver.run(args.duration, idle_exit_s=args.exit_after_idle,
                        max_wait_s=args.max_wait if args.max_wait is not None else math.inf)
    if args.report:
        write_report(args.report, report)
    if args.log:
        # Deferred to the command: `cowlift --help` and the other commands do not load it.
        from cowlift_drake.devices.driver_sim import log_columns
        from cowlift_drake.outputs.trajectory_csv import write_csv_atomic

        write_csv_atomic(args.log, log_columns(), driver.status_pub.rows)
    if not args.quiet:
        c = report.commands
        print(f"driver-sim: {report.stop_reason} after {report.sim_time_s:.2f} s "
              f"(wall {report.wall_time_s:.2f} s); commands {c.get('accepted', 0)} accepted, "
              f"{c.get('rejected', 0)} rejected; status {report.status.get('published', 0)} "
              f"published; injected {dict((k, v) for k, v in report.faults_injected.items() if k != 'config' and v)}; "
              f"max joint speed {100 * report.max_joint_speed_ratio:.0f} % of the limit",
              file=sys.stderr)
    return 0 if report.started else 1


def cmd_record_demo(args: argparse.Namespace) -> int:
    # Deferred to the command: `cowlift --help` and the other commands do not load it.
    from cowlift_drake.devices.record_demo import RecorderParams, record_demo
    from cowlift_drake.dmp.demo import save_demo
    from cowlift_drake.link.config import hardware_config
    from cowlift_drake.workcell import build_workcell_model

    if args.out.is_dir():  # before the session: a teaching session must not be lost at the end
        raise CowliftError(f"--out {args.out}: is a directory, expected the demonstration CSV")
    scenario = hardware_scenario(args, _FIELD_FLAGS)
    cfg = hardware_config(scenario)
    model = build_workcell_model(scenario.directives, packages=scenario.packages)
    plant = model.plant
    n = plant.num_positions(model.robot)
    names = [plant.get_joint(j).name() for j in plant.GetJointIndices(model.robot)
             if plant.get_joint(j).num_positions() == 1][:n]
    params = RecorderParams(trigger=args.trigger, start_speed_rad_s=args.start_speed,
                            stop_speed_rad_s=args.stop_speed, still_s=args.still,
                            pre_roll_s=args.pre_roll)

    def log(text: str) -> None:
        if not args.quiet:
            print(f"record-demo: {text}", file=sys.stderr, flush=True)

    enter = " (press Enter to start and to stop)" if args.trigger == "enter" else ""
    if args.source == "rmi":
        # Deferred to the command: `cowlift --help` and the other commands do not load it.
        from cowlift_drake.devices.record_demo import record_demo_rmi

        if not args.robot:
            raise CowliftError("record-demo --source rmi: --robot HOST is required (the "
                               "controller's address)")
        if args.trigger == "enter":
            raise CowliftError("record-demo --source rmi: --trigger enter is not supported "
                               "(use the motion trigger)")
        port = args.rmi_port if args.rmi_port is not None else cfg.fanuc.rmi_port
        log(f"reading joints through RMI from {args.robot}:{port} every {args.rmi_period:g} s "
            f"(stop STREAM_MOTN first: hand-guiding is impossible while it runs); trigger: "
            f"{args.trigger}")
        demo, counts = record_demo_rmi(args.robot, port, n, params, period_s=args.rmi_period,
                                       resample_s=args.resample, timeout_s=cfg.fanuc.reply_timeout_s,
                                       max_duration_s=args.max_duration, joint_names=names,
                                       log=log)
    else:
        log(f"listening on {cfg.status_channel!r} ({cfg.resolved_url()}); trigger: "
            f"{args.trigger}{enter}")
        demo, counts = record_demo(cfg, n, params, wait_s=args.wait,
                                   max_duration_s=args.max_duration, joint_names=names, log=log)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    save_demo(args.out, demo)
    moved = (demo.q.max(axis=0) - demo.q.min(axis=0))
    print(f"record-demo: {demo.n_samples} samples, {demo.duration_s:.2f} s, joint ranges "
          f"{', '.join(f'{x:.3f}' for x in moved)} rad; {counts['rejected']} malformed messages "
          f"rejected; saved {args.out}")
    return 0


def add_hardware_commands(subparsers, handlers: dict) -> None:
    """Add ``driver-sim`` and ``record-demo`` to ``subparsers``; register their handlers."""
    p = subparsers.add_parser(
        "driver-sim", help="simulated robot bridge speaking the LCM protocol (real time)",
        description="Run the simulated robot, FT sensor and partner behind the LCM protocol, as a "
        "robot bridge would. The simulation starts with the first command.",
    )
    add_scenario_arguments(p)
    p.add_argument("--transport", type=int, default=1,
                   help="transport whose start and partner to simulate (1-based, 1)")
    p.add_argument("--mode", default="dmp_v", help="mode of the controller's plan (dmp_v)")
    p.add_argument("--seed", type=int, help="planner seed (BiTRRT), as given to the controller")
    p.add_argument("--human", choices=("scenario", "passive", "none"), default="scenario",
                   help="simulated partner: the scenario's, passive (carries only), none")
    p.add_argument("--hand-guide", type=Path, metavar="DEMO.csv",
                   help="no partner, ignore commands: the robot follows this joint motion "
                   "as if guided by hand (teaching session)")
    p.add_argument("--lead-in", type=float, default=1.0, help="rest before the hand-guided "
                   "motion (s, 1.0)")
    p.add_argument("--tail", type=float, default=1.5, help="rest after it (s, 1.5)")
    p.add_argument("--duration", type=float, help="driver time to run after the start (s)")
    p.add_argument("--exit-after-idle", type=float, metavar="S",
                   help="stop when no command has arrived for S seconds")
    p.add_argument("--max-wait", type=float, metavar="S",
                   help="give up if no command arrives within S seconds")
    p.add_argument("--lcm-url", help="override hardware.lcm_url (= --set hardware.lcm_url=...)")
    p.add_argument("--controller-period", type=float, metavar="S",
                   help="override simulation.controller_period_s (must match the controller)")
    p.add_argument("--status-period", dest="status_period_s", type=float, metavar="S",
                   help="override hardware.status_period_s")
    p.add_argument("--ft-period", dest="ft_period_s", type=float, metavar="S",
                   help="override hardware.ft_period_s")
    p.add_argument("--realtime-priority", type=int, metavar="P",
                   help="override hardware.realtime_priority (SCHED_FIFO, 0 = off)")
    p.add_argument("--ft-channel", metavar="CHANNEL",
                   help="publish the simulated wrist wrench here instead of hardware.ft_channel "
                   "(e.g. COWLIFT_FT_SIM for cowlift fake-ft300 --wrench-channel, leaving "
                   "COWLIFT_FT to cowlift ft300-bridge)")
    g = p.add_argument_group("fault injection on the wire (times: s since the start)")
    g.add_argument("--drop-status", type=float, default=0.0, metavar="RATIO",
                   help="drop this fraction of the status messages")
    g.add_argument("--drop-seed", type=int, default=0, help="seed of the drops (0)")
    g.add_argument("--stall-status", type=time_window, metavar="AT:FOR",
                   help="publish no status during [AT, AT+FOR)")
    g.add_argument("--nan-ft", type=time_window, metavar="AT:FOR", help="NaN FT readings")
    g.add_argument("--wrong-joints", type=time_window, metavar="AT:FOR",
                   help="status with a wrong joint count")
    g.add_argument("--wrong-joint-count", type=int, default=7, help="that joint count (7)")
    p.add_argument("--report", type=Path, help="write a JSON report here at exit")
    p.add_argument("--log", type=Path, metavar="CSV",
                   help="write the executed motion (q, q̇, setpoint at the status rate) here")
    p.add_argument("--quiet", action="store_true", help="no start/end lines")
    handlers["driver-sim"] = cmd_driver_sim

    p = subparsers.add_parser(
        "record-demo", help="record a hand-guided demonstration from the robot's status stream",
    )
    add_scenario_arguments(p, "scenario YAML (LCM settings, joint names)")
    p.add_argument("--out", type=Path, required=True, help="demonstration CSV to write")
    p.add_argument("--trigger", choices=("motion", "enter"), default="motion",
                   help="start/stop on motion (default) or on Enter")
    p.add_argument("--start-speed", type=float, default=0.05,
                   help="motion start: fastest joint above this (rad/s, 0.05)")
    p.add_argument("--stop-speed", type=float, default=0.01,
                   help="motion stop: every joint below this (rad/s, 0.01) ...")
    p.add_argument("--still", type=float, default=0.5, help="... for this long (s, 0.5)")
    p.add_argument("--pre-roll", type=float, default=0.3,
                   help="keep this much before the detected start (s, 0.3)")
    p.add_argument("--wait", type=float, default=30.0,
                   help="give up if no status arrives within this (s, 30)")
    p.add_argument("--max-duration", type=float, default=600.0,
                   help="end the session after this (s, 600)")
    p.add_argument("--lcm-url", help="override hardware.lcm_url")
    p.add_argument("--source", choices=("lcm", "rmi"), default="lcm",
                   help="the robot bridge's status channel (lcm, default) or FANUC RMI's "
                   "FRC_ReadJointAngles (rmi: a real CRX guided by hand, no STREAM_MOTN)")
    p.add_argument("--robot", metavar="HOST", help="the controller's address (--source rmi)")
    p.add_argument("--rmi-port", type=int, help="RMI TCP port (hardware.fanuc.rmi_port, 16001)")
    p.add_argument("--rmi-period", type=float, default=1.0 / 15.0, metavar="S",
                   help="time between two joint readings through RMI (s, 1/15)")
    p.add_argument("--resample", type=float, default=0.01, metavar="S",
                   help="sample period of the demo written from RMI readings (s, 0.01)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    handlers["record-demo"] = cmd_record_demo


def cmd_run_hardware(args: argparse.Namespace) -> int:
    """``cowlift run SCENARIO --hardware`` (args: scenario, overrides, mode, transport, seed, out,
    quiet, no_html). Without ``--transport`` only the first transport runs: each transport
    starts from its own pick pose, where the robot (and the partner) must be."""
    # Imported here, not at the top: the controller's modules load Drake's systems, which
    # ``cowlift --help`` and the other commands' start-up would pay for.
    from cowlift_drake.execution import EXIT_PROTECTIVE_STOP
    from cowlift_drake.link.config import hardware_config
    from cowlift_drake.link.run import (
        FAULT_COLUMNS,
        refuse_simulation_only,
        run_hardware_transport,
        summarize_hardware,
    )
    from cowlift_drake.modes import parse_mode
    from cowlift_drake.outputs.run_log import LOG_COLUMNS
    from cowlift_drake.outputs.run_report import write_run_outputs
    from cowlift_drake.outputs.trajectory_csv import write_csv_atomic, write_json_atomic
    from cowlift_drake.planning.transport import TransportPlanner

    scenario = load_scenario_arg(args)
    refuse_simulation_only(scenario)
    hardware_config(scenario)
    planner_name, _ = parse_mode(args.mode)
    n = len(scenario.transports)
    if args.transport is None:
        index = 0
        print(f"hardware: running transport 1 of {n}; pass --transport to choose another",
              file=sys.stderr)
    else:
        (index,) = transport_indices(args.transport, n)
    planner = TransportPlanner(scenario)
    planned = planner.plan(index, planner_name, seed=args.seed)   # refuses colliding plans
    meshcat = None
    if args.out and not getattr(args, "no_html", False):
        from pydrake.geometry import Meshcat

        meshcat = Meshcat()
    # Updated only between the real-time loop's 50 ms chunks; no tqdm monitor thread.
    bar = TransportProgress(f"{planned.query.name} {args.mode} (hw)",
                            enabled=False if args.quiet else None)
    try:
        if getattr(args, "gripper", False):
            # Deferred to the command: `cowlift --help` and the other commands do not load it.
            from cowlift_drake.link.gripper import GripperLink
            from cowlift_drake.link.run import run_gripper_transport

            run = run_gripper_transport(
                scenario, planned, args.mode, GripperLink(hardware_config(scenario)),
                log=lambda text: print(f"hardware: {text}", file=sys.stderr, flush=True),
                meshcat=meshcat, progress=bar)
        else:
            run = run_hardware_transport(scenario, planned, args.mode, meshcat=meshcat,
                                         progress=bar)
    finally:
        bar.close()
    run.summary = summarize_hardware(run, scenario)
    if args.out:
        folder = args.out / f"{planned.query.name}_{args.mode}_hardware"
        write_csv_atomic(folder / "log.csv", LOG_COLUMNS,
                         np.column_stack([run.log[c] for c in LOG_COLUMNS]))
        write_json_atomic(folder / "summary.json", run.summary)
        write_csv_atomic(folder / "faults.csv", FAULT_COLUMNS, [e.as_row() for e in run.faults])
        write_run_outputs(folder, run, planner, meshcat)
    print_summary(run.summary)
    hw = run.summary["hardware"]
    held = hw["held_s"]
    print(f"hardware: {len(run.faults)} fault events {hw['fault_events'] or ''}; held "
          f"{held:.2f} s; command jitter p99 "
          f"{hw['command_jitter_ms'].get('p99', math.nan):.3f} ms")
    if run.protective_stop is not None:
        return EXIT_PROTECTIVE_STOP
    if not run.completed:
        print(f"hardware: the run did not complete: {run.end_reason}"
              + (f": {run.end_detail}" if run.end_detail else ""), file=sys.stderr)
    return 0 if run.completed else 1
