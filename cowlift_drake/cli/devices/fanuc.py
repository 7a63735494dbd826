"""``cowlift fake-fanuc`` (a simulated FANUC controller on loopback) and ``cowlift
fanuc-bridge`` (the Stream Motion bridge), see :func:`add_fanuc_commands`."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from cowlift_drake.cli._common import (
    add_scenario_arguments,
    hardware_scenario,
    stop_on_signals,
    time_window,
    transport_indices,
)
from cowlift_drake.errors import CowliftError

#: Flags that are shorthands for ``--set hardware.<field>=...``.
_FIELD_FLAGS = {"lcm_url": "hardware.lcm_url", "status_period_s": "hardware.status_period_s"}




def cmd_fake_fanuc(args: argparse.Namespace) -> int:
    import numpy as np

    # Deferred to the command: `cowlift --help` and the other commands do not load it.
    from cowlift_drake.devices.fanuc.fake import FakeFanuc, FakeOptions
    from cowlift_drake.fileio import write_json_atomic
    from cowlift_drake.link.config import hardware_config
    from cowlift_drake.modes import parse_mode
    from cowlift_drake.planning.transport import TransportPlanner

    scenario = hardware_scenario(args, _FIELD_FLAGS)
    cfg = hardware_config(scenario)
    (index,) = transport_indices(args.transport, len(scenario.transports))
    planner_name, _ = parse_mode(args.mode)
    planner = TransportPlanner(scenario)
    if args.human == "none":      # no partner to simulate: the start configuration suffices
        planned, q_start = None, planner.query(index).q_start
    else:
        planned = planner.plan(index, planner_name, seed=args.seed)
        q_start = planned.timed.trajectory.value(0).ravel()
    sampling = args.sampling_ms if args.sampling_ms is not None else round(
        cfg.status_period_s * 1e3)
    options = FakeOptions(sampling_ms=sampling, stream_ms=args.stream_ms,
                          j3_convention=args.j3 or cfg.fanuc.j3_convention,
                          limit_mode=args.limit_mode, version1_only=args.version1_only,
                          version4=args.version4, coast_s=args.coast, estop=args.estop,
                          contact_stop=args.contact_stop, table_scale=args.table_scale,
                          rmi_next_sequence_id=args.rmi_next_sequence_id,
                          drop_frc_call=args.drop_frc_call)
    if args.start_offset:
        q_start = q_start + np.r_[args.start_offset, np.zeros(len(q_start) - 1)]
    hand_guide = None
    if args.hand_guide is not None:   # RMI reports a scripted hand-guided motion
        # Deferred to the command: `cowlift --help` and the other commands do not load it.
        from cowlift_drake.devices.driver_sim import hand_guide_trajectory
        from cowlift_drake.dmp.demo import load_demo

        demo = load_demo(args.hand_guide)
        hand_guide = hand_guide_trajectory(demo, args.lead_in, args.tail)
        if planned is None:
            q_start = demo.q[0]
    wrench_out = None
    if args.wrench_channel is not None:   # the simulated wrist wrench, for an FT double
        from pydrake.lcm import DrakeLcm

        # Deferred to the command: `cowlift --help` and the other commands do not load it.
        from cowlift_drake.link.protocol import encode_ft

        lcm = DrakeLcm(cfg.resolved_url())

        def wrench_out(utime, w):
            lcm.Publish(args.wrench_channel, encode_ft(utime, w).encode())
    fake = FakeFanuc(scenario, planned, options, hand_guide=hand_guide, wrench_out=wrench_out,
                     port=args.port if args.port is not None else cfg.fanuc.port,
                     rmi_port=args.rmi_port if args.rmi_port is not None else cfg.fanuc.rmi_port,
                     partner=args.human != "none", q_start=q_start)
    stop_on_signals(fake)
    if args.ready_file:
        write_json_atomic(args.ready_file, {"port": fake.port, "rmi_port": fake.rmi.port},
                          default=None, permissions=None)
    if not args.quiet:
        print(f"fake-fanuc: Stream Motion on udp 127.0.0.1:{fake.port} every {sampling} ms, "
              f"RMI on tcp 127.0.0.1:{fake.rmi.port}; J3 {options.j3_convention}, limits "
              f"{options.limit_mode}", file=sys.stderr, flush=True)
    report = fake.run(args.duration if args.duration is not None else math.inf,
                      idle_exit_s=args.exit_after_idle)
    if args.report:
        from dataclasses import asdict

        write_json_atomic(args.report, asdict(report), default=None, permissions=None)
    if not args.quiet:
        print(f"fake-fanuc: {report.stop_reason}; {report.sessions} session(s), "
              f"{report.status_sent} statuses, commands {report.commands}, alarms "
              f"{[a['code'] for a in report.alarms]}, refused {report.refused_packets}",
              file=sys.stderr)
    return 0


def cmd_fanuc_bridge(args: argparse.Namespace) -> int:
    # Deferred to the command: `cowlift --help` and the other commands do not load it.
    from cowlift_drake.devices.fanuc.bridge import FanucBridge, write_report
    from cowlift_drake.link.config import robot_state_publish_channel

    scenario = hardware_scenario(args, _FIELD_FLAGS)
    bridge = FanucBridge(scenario, args.robot, port=args.port, rmi_port=args.rmi_port)
    stop_on_signals(bridge)
    cfg = bridge.config
    if not args.quiet:
        print(f"fanuc-bridge: controller {args.robot} (udp {bridge.port}, rmi {bridge.rmi_port});"
              f" LCM {cfg.resolved_url()}: commands on {cfg.command_channel!r}, status on "
              f"{cfg.status_channel!r}, robot state on {robot_state_publish_channel(cfg)!r}",
              file=sys.stderr, flush=True)
    try:
        report = bridge.run(args.duration, idle_exit_s=args.exit_after_idle)
    except CowliftError as exc:
        if args.report:
            write_report(args.report, bridge.report)
        if getattr(exc, "exit_code", 2) == 2:
            raise
        # A bring-up that saw no ready in time: exit 1 with the one line of what it saw.
        print(f"cowlift fanuc-bridge: error: {exc}", file=sys.stderr)
        return exc.exit_code
    if args.report:
        write_report(args.report, report)
    if not args.quiet:
        print(f"fanuc-bridge: {report.stop_reason}"
              + (f" ({report.stop_detail})" if report.stop_detail else "")
              + f"; {report.statuses} statuses, {report.motion_commands} motion commands, "
              f"{report.sequence_gaps} sequence gaps, gate {json.dumps(report.gate)}, "
              f"shutdown {report.shutdown}", file=sys.stderr)
    return 0 if report.started else 1


def add_fanuc_commands(subparsers, handlers: dict) -> None:
    """Add ``fake-fanuc`` and ``fanuc-bridge`` to ``subparsers``; register their handlers."""
    p = subparsers.add_parser(
        "fake-fanuc", help="simulated FANUC controller (Stream Motion + RMI) on loopback",
        description="A simulated R-30iB controller running STREAM_MOTN, with the simulated "
        "station and partner behind it (real time).")
    add_scenario_arguments(p)
    p.add_argument("--port", type=int, help="Stream Motion UDP port (hardware.fanuc.port; "
                   "0 = any free one)")
    p.add_argument("--rmi-port", type=int, help="RMI TCP port (hardware.fanuc.rmi_port)")
    p.add_argument("--ready-file", type=Path, help="write the bound ports here (JSON) once "
                   "listening")
    p.add_argument("--transport", type=int, default=1, help="transport to simulate (1)")
    p.add_argument("--mode", default="dmp_v", help="mode of the controller's plan (dmp_v)")
    p.add_argument("--seed", type=int, help="planner seed (BiTRRT)")
    p.add_argument("--human", choices=("scenario", "none"), default="scenario",
                   help="simulated partner: the scenario's, or none")
    p.add_argument("--sampling-ms", type=int,
                   help="the controller's period (ms; default hardware.status_period_s)")
    p.add_argument("--stream-ms", type=int, metavar="MS",
                   help="stream at this period while GetCapability reports --sampling-ms (a "
                   "controller that disagrees with itself; default: the same)")
    p.add_argument("--rmi-next-sequence-id", type=int, default=1, metavar="N",
                   help="the RMI SequenceID the controller expects first (1); it persists "
                   "across RMI sessions, an instruction with another one is dropped")
    p.add_argument("--drop-frc-call", action="store_true",
                   help="drop every FRC_Call without a reply (the program never runs; fault "
                   "injection)")
    p.add_argument("--wrench-channel", metavar="CHANNEL",
                   help="publish the simulated wrist wrench (lcmt_force_torque) on this LCM "
                   "channel, e.g. for cowlift fake-ft300 --wrench-channel")
    p.add_argument("--lcm-url", help="the LCM URL of --wrench-channel (default "
                   "hardware.lcm_url)")
    p.add_argument("--j3", choices=("independent", "coupled"),
                   help="the controller's J3 convention (default hardware.fanuc.j3_convention)")
    p.add_argument("--limit-mode", choices=("alarm", "smooth"), default="alarm",
                   help="what a command over the limits does (alarm)")
    p.add_argument("--version1-only", action="store_true", help="an old controller")
    p.add_argument("--version4", action="store_true", help="offer version 4 (GetCapability): "
                   "a session started at 4 gets the v4 status with force, one started at 3 "
                   "the v3 status")
    p.add_argument("--coast", type=float, default=0.1, help="coasting time when commands "
                   "stop (s, 0.1)")
    p.add_argument("--estop", type=time_window, metavar="AT:FOR", help="E-stop window (s of "
                   "motion)")
    p.add_argument("--contact-stop", type=time_window, metavar="AT:FOR",
                   help="contact-stop window (s of motion)")
    p.add_argument("--table-scale", type=float, default=1.0, metavar="F",
                   help="report threshold tables F times the limits checked (1; > 1: a "
                   "controller whose tables do not match its limits)")
    p.add_argument("--start-offset", type=float, default=0.0, metavar="RAD",
                   help="start J1 this far from the plan's start (rad)")
    p.add_argument("--hand-guide", type=Path, metavar="DEMO.csv",
                   help="RMI's FRC_ReadJointAngles reports this joint motion, as if guided by "
                   "hand (its clock starts with the first reading; for record-demo --source rmi)")
    p.add_argument("--lead-in", type=float, default=1.0,
                   help="rest before the hand-guided motion (s, 1.0)")
    p.add_argument("--tail", type=float, default=1.5, help="rest after it (s, 1.5)")
    p.add_argument("--duration", type=float, help="simulation time to run (s)")
    p.add_argument("--exit-after-idle", type=float, metavar="S",
                   help="after a session, stop when nothing arrived for S seconds")
    p.add_argument("--report", type=Path, help="write a JSON report here at exit")
    p.add_argument("--quiet", action="store_true", help="no start/end lines")
    handlers["fake-fanuc"] = cmd_fake_fanuc

    p = subparsers.add_parser(
        "fanuc-bridge", help="robot bridge to a FANUC controller over Stream Motion (J519)",
        description="Bring up STREAM_MOTN over RMI and Stream Motion and serve the LCM protocol "
        "of cowlift run --hardware (docs/hardware.md).")
    add_scenario_arguments(p)
    p.add_argument("--robot", required=True, metavar="HOST", help="the controller's address")
    p.add_argument("--port", type=int, help="Stream Motion UDP port (hardware.fanuc.port, "
                   "60015)")
    p.add_argument("--rmi-port", type=int, help="RMI TCP port (hardware.fanuc.rmi_port, 16001)")
    p.add_argument("--lcm-url", help="override hardware.lcm_url")
    p.add_argument("--status-period", dest="status_period_s", type=float, metavar="S",
                   help="override hardware.status_period_s")
    p.add_argument("--duration", type=float, help="time to run after the start (s)")
    p.add_argument("--exit-after-idle", type=float, metavar="S",
                   help="shut down when no command has arrived for S seconds")
    p.add_argument("--report", type=Path, help="write a JSON report here at exit")
    p.add_argument("--quiet", action="store_true", help="no start/end lines")
    handlers["fanuc-bridge"] = cmd_fanuc_bridge
