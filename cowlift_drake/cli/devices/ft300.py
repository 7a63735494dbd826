"""``cowlift ft300-bridge`` (the real FT 300 → ``COWLIFT_FT``) and ``cowlift fake-ft300`` (its
test double on a pseudo-terminal); see :func:`add_ft300_commands`."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cowlift_drake.cli._common import (
    add_scenario_arguments,
    load_scenario_arg,
    stop_on_signals,
    time_window,
)
from cowlift_drake.errors import CowliftError


def _numbers(n: int):
    def parse(text: str) -> list[float]:
        try:
            values = [float(x) for x in text.split(",")]
        except ValueError:
            values = []
        if len(values) != n:
            raise argparse.ArgumentTypeError(f"expected {n} comma-separated numbers, got "
                                             f"{text!r}")
        return values
    return parse


def cmd_ft300_bridge(args: argparse.Namespace) -> int:
    # Deferred to the command: `cowlift --help` and the other commands do not load it.
    from cowlift_drake.devices.robotiq.ft300_bridge import (
        Ft300Bridge,
        PortMissing,
        check_port,
        write_report,
    )
    from cowlift_drake.link.config import hardware_config

    extra = [f"hardware.lcm_url={json.dumps(args.lcm_url)}"] if args.lcm_url else []
    cfg = hardware_config(load_scenario_arg(args, extra))
    port = args.port or cfg.ft300.port
    # Refused before anything is set up or printed: the error is the one line of the output.
    waiting = ""
    try:
        check_port(port)
    except PortMissing:
        if not args.wait_for_port:
            raise
        waiting = " (waiting for the port to appear)"
    bridge = Ft300Bridge(cfg, port=port)
    stop_on_signals(bridge)
    if not args.quiet:
        print(f"ft300-bridge: {bridge.port} ({cfg.ft300.baud} bit/s, slave "
              f"{cfg.ft300.slave_id}) → {cfg.ft_channel!r} on {cfg.resolved_url()}, mounting "
              f"rpy {cfg.ft300.mounting_rpy_deg} deg{waiting}", file=sys.stderr, flush=True)
    report = bridge.run(args.duration, wait_for_port=args.wait_for_port)
    if args.report:
        write_report(args.report, report)
    if not args.quiet:
        p = report.parser
        lt = report.latency_timer
        print(f"ft300-bridge: {report.stop_reason} after {report.wall_time_s:.1f} s; "
              f"{report.frames_published} frames published; firmware {report.firmware!r}, "
              f"serial {report.serial_number!r}; CRC errors {p.get('crc_errors', 0)}, resyncs "
              f"{p.get('resyncs', 0)}, saturated {p.get('saturated', 0)}, gaps {report.gaps}, "
              f"restarts {report.stream_restarts}, reopens {report.reopens}; latency timer "
              + (f"set ({lt.get('how')})" if lt.get("set") else
                 f"not set ({lt.get('detail') or lt.get('how') or 'port never opened'})"),
              file=sys.stderr)
    return 0 if report.frames_published > 0 else 1


def cmd_fake_ft300(args: argparse.Namespace) -> int:
    # Deferred to the command: `cowlift --help` and the other commands do not load it.
    from cowlift_drake.devices.robotiq.ft300_fake import (
        ConstantWrench,
        Ft300Faults,
        Ft300Sim,
        LcmWrench,
        ScriptedWrench,
    )

    chosen = [x is not None for x in (args.constant, args.script, args.wrench_channel)]
    if sum(chosen) > 1:
        raise CowliftError("fake-ft300: give one of --constant, --script, --wrench-channel")
    if args.wrench_channel is not None:
        if not args.lcm_url:
            raise CowliftError("fake-ft300 --wrench-channel: needs --lcm-url")
        source = LcmWrench(args.lcm_url, args.wrench_channel)
    elif args.script is not None:
        source = ScriptedWrench.load(args.script)
    else:
        source = ConstantWrench(args.constant or [0.0] * 6)
    faults = Ft300Faults(crc_error_every=args.crc_error_every, split_every=args.split_every,
                         burst_ms=args.burst_ms, stalls=args.stall, hangups=args.hangup,
                         saturate=args.saturate, saturate_negative=args.saturate_negative,
                         garbage_every=args.garbage_every)
    if args.link.exists() and not args.link.is_symlink():
        raise CowliftError(f"--link {args.link}: exists and is not a symbolic link")
    sim = Ft300Sim(source, faults, link=args.link, mounting_rpy_deg=args.mounting_rpy_deg,
                   clock_ppm=args.clock_ppm, streaming_at_start=args.streaming_at_start)
    stop_on_signals(sim.stop)
    if not args.quiet:
        print(f"fake-ft300: serving on {sim.port_name} (link {args.link})", file=sys.stderr,
              flush=True)
    try:
        counts = sim.run(args.duration, realtime_priority=args.realtime_priority)
    finally:
        if isinstance(source, LcmWrench):
            source.close()
        if args.link.is_symlink():
            args.link.unlink()
    if args.report:
        from dataclasses import asdict

        # Deferred to the command: `cowlift --help` and the other commands do not load it.
        from cowlift_drake.fileio import write_json_atomic

        write_json_atomic(args.report, asdict(counts))
    if not args.quiet:
        print(f"fake-ft300: {counts.frames_sent} frames sent", file=sys.stderr)
    return 0


def add_ft300_commands(subparsers, handlers: dict) -> None:
    """Add ``ft300-bridge`` and ``fake-ft300`` to ``subparsers``; register their handlers."""
    p = subparsers.add_parser(
        "ft300-bridge", help="Robotiq FT 300 on a serial port → COWLIFT_FT (LCM)",
        description="Open the FT 300's serial port, stop a stream left running, read the "
        "firmware and serial number, start the stream and publish every frame on the FT "
        "channel, rotated into the model's sensor frame (hardware.ft300.mounting_rpy_deg). "
        "A port that cannot be opened at start (missing, not a terminal) is refused (exit 2). "
        "Restarts the stream after 50 ms without a valid frame; reopens a port lost after the "
        "start with back-off. Ctrl-C / SIGTERM stop it (the report is still written).",
    )
    add_scenario_arguments(p, "scenario YAML (its hardware section)")
    p.add_argument("--port", help="serial device (default hardware.ft300.port, /dev/ttyUSB0)")
    p.add_argument("--wait-for-port", action="store_true",
                   help="if the port does not exist yet (a /dev/serial/by-id/ link before the "
                   "adapter is plugged in), wait for it, checking again with back-off; a path "
                   "that is not a terminal is still refused at once")
    p.add_argument("--lcm-url", help="override hardware.lcm_url")
    p.add_argument("--duration", type=float, help="stop after this many seconds")
    p.add_argument("--report", type=Path, help="write the JSON report here at exit")
    p.add_argument("--quiet", action="store_true", help="no start/end lines")
    handlers["ft300-bridge"] = cmd_ft300_bridge

    p = subparsers.add_parser(
        "fake-ft300", help="simulated FT 300 on a pseudo-terminal (test double)",
        description="Serve the FT 300's Modbus registers and frame stream on a new pty; "
        "--link names it for the client (ft300-bridge --port LINK).",
    )
    p.add_argument("--link", type=Path, required=True,
                   help="symbolic link to create to the pty's slave side")
    src = p.add_argument_group("wrench source, model's sensor frame (default: zero)")
    src.add_argument("--constant", type=_numbers(6), metavar="TX,TY,TZ,FX,FY,FZ",
                     help="constant [τ; f] (N·m, N)")
    src.add_argument("--script", type=Path, metavar="CSV",
                     help="t_s,tx_Nm,ty_Nm,tz_Nm,fx_N,fy_N,fz_N, interpolated")
    src.add_argument("--wrench-channel", metavar="CHANNEL",
                     help="the newest lcmt_force_torque on this channel (driver-sim "
                     "--ft-channel)")
    src.add_argument("--lcm-url", help="the LCM URL of --wrench-channel (udpm://)")
    p.add_argument("--mounting-rpy-deg", type=_numbers(3), default=[0.0, 0.0, 0.0],
                   metavar="R,P,Y", help="the sensor's mounting: frames carry Rᵀ·w (0,0,0)")
    p.add_argument("--streaming-at-start", action="store_true",
                   help="stream from the start, before any request (a sensor left streaming)")
    p.add_argument("--clock-ppm", type=float, default=0.0,
                   help="the sensor clock's error (ppm; positive = slow)")
    g = p.add_argument_group("faults (times: s since the first start of the stream)")
    g.add_argument("--crc-error-every", type=int, default=0, metavar="N")
    g.add_argument("--split-every", type=int, default=0, metavar="N")
    g.add_argument("--garbage-every", type=int, default=0, metavar="N")
    g.add_argument("--burst-ms", type=float, default=0.0,
                   help="release output every this many ms (16 = a default latency timer)")
    g.add_argument("--stall", type=time_window, action="append", default=[], metavar="AT:FOR")
    g.add_argument("--saturate", type=time_window, action="append", default=[], metavar="AT:FOR",
                   help="Fx at +32767 counts (the range limit)")
    g.add_argument("--saturate-negative", type=time_window, action="append", default=[],
                   metavar="AT:FOR", help="Fx at -32767 counts")
    g.add_argument("--hangup", type=float, action="append", default=[], metavar="AT")
    p.add_argument("--realtime-priority", type=int, default=0, metavar="P",
                   help="serve at SCHED_FIFO priority P (0 = off, default)")
    p.add_argument("--duration", type=float, help="stop after this many seconds")
    p.add_argument("--report", type=Path, help="write the counts (JSON) here at exit")
    p.add_argument("--quiet", action="store_true")
    handlers["fake-ft300"] = cmd_fake_ft300
