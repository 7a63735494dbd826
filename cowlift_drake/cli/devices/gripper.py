"""``cowlift gripper-bridge SCENARIO --port ...`` (the 2F-140 behind the gripper's LCM channels)
and ``cowlift gripper-sim`` (a simulated 2F-140 as a Modbus RTU server on a pseudo-terminal)."""

from __future__ import annotations

import argparse
import json
import signal
import time
from pathlib import Path

from cowlift_drake.cli._common import (
    add_scenario_arguments,
    load_scenario_arg,
    stop_on_signals,
)
from cowlift_drake.errors import CowliftError


def cmd_gripper_bridge(args: argparse.Namespace) -> int:
    # Deferred to the command: `cowlift --help` and the other commands do not load it.
    from cowlift_drake.devices.robotiq.gripper_bridge import GripperBridge
    from cowlift_drake.fileio import write_json_atomic
    from cowlift_drake.link.config import hardware_config

    overrides = [f"hardware.lcm_url={json.dumps(args.lcm_url)}"] if args.lcm_url else []
    scenario = load_scenario_arg(args, overrides)
    cfg = hardware_config(scenario)
    port = args.port or cfg.gripper.port
    if not port:
        raise CowliftError(f"{scenario.source}: hardware.gripper.port is empty and no --port "
                           "was given: expected the gripper's serial device")
    log = (lambda text: None) if args.quiet else (lambda text: print(text, flush=True))
    bridge = GripperBridge(cfg.gripper, port, lcm_url=cfg.resolved_url(), log=log)
    stop_on_signals(bridge)
    report = bridge.run(duration_s=args.duration)
    if args.report:
        write_json_atomic(args.report, vars(report))
    log(f"gripper-bridge: stopped ({report.commands} commands, {report.statuses} status "
        f"messages, {len(report.faults)} faults)")
    return 0


def cmd_gripper_sim(args: argparse.Namespace) -> int:
    # Deferred to the command: `cowlift --help` and the other commands do not load it.
    from cowlift_drake.devices.robotiq.gripper_fake import (
        GripperServer,
        GripperSimParams,
        SimulatedGripper,
    )
    from cowlift_drake.fileio import write_text_atomic

    params = GripperSimParams(object_present=args.object == "present",
                              object_position=args.object_position, fault=args.fault,
                              fault_code=args.fault_code,
                              activation_time_s=args.activation_time,
                              open_position=args.open_position)
    gripper = SimulatedGripper(params)
    server = GripperServer(gripper, slave_id=args.slave_id, baudrate=args.baudrate).start()
    stop_on_signals(server)

    def toggle(_signum, _frame):   # SIGUSR1: the object is put in / taken out of the fingers
        params.object_present = not params.object_present
        print(f"gripper-sim: object {'present' if params.object_present else 'absent'}",
              flush=True)

    def power_cycle(_signum, _frame):   # SIGUSR2: power off and on (the activation is lost)
        gripper.power_cycle()
        print("gripper-sim: power cycled (not activated; fingers where they were)", flush=True)

    signal.signal(signal.SIGUSR1, toggle)
    signal.signal(signal.SIGUSR2, power_cycle)
    try:
        if args.port_file:
            write_text_atomic(args.port_file, server.client_port + "\n")
        print(f"gripper-sim: serving a simulated 2F-140 (slave {args.slave_id}, object "
              f"{args.object}{', fault ' + args.fault if args.fault else ''}) on "
              f"{server.client_port}", flush=True)
        t0 = time.monotonic()
        while not server.stop_requested:
            if args.duration is not None and time.monotonic() - t0 >= args.duration:
                break
            time.sleep(0.05)
    finally:
        server.stop()
    print(f"gripper-sim: stopped after {len(gripper.commands)} commands, "
          f"{gripper.activations} activations, {gripper.drops} parts dropped", flush=True)
    return 0


def _fault_code(text: str) -> int:
    try:
        value = int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a fault code (e.g. 0x0E), got {text!r}"
                                         ) from None
    if not 1 <= value <= 255:
        raise argparse.ArgumentTypeError(f"expected a fault code in 1..255, got {text!r}")
    return value


def _open_position(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= 127:
        raise argparse.ArgumentTypeError(f"expected a position in counts, 0..127, got {text!r}")
    return value


def add_gripper_commands(subparsers, handlers: dict) -> None:
    """Add ``gripper-bridge`` and ``gripper-sim`` to ``subparsers``; register their handlers."""
    p = subparsers.add_parser(
        "gripper-bridge", help="the Robotiq 2F-140 (Modbus RTU) behind the gripper LCM channels",
        description="Open the gripper's serial port, activate it, then forward commands from "
        "hardware.gripper.command_channel and publish its status on "
        "hardware.gripper.status_channel (docs/hardware.md). A fault is published as a NaN "
        "opening with its cause; a silent gripper is reported after 3 unanswered requests "
        "(within 3 x modbus_timeout_s + 3 status periods, 0.66 s at the defaults). If the gripper "
        "loses its activation (a power cycle) the bridge sends it nothing more and never "
        "re-activates it (an activation sweeps the fingers and drops a held part): take the "
        "part out of the fingers, then restart the bridge.")
    add_scenario_arguments(p, "scenario YAML (hardware.gripper, LCM settings)")
    p.add_argument("--port", help="serial device (overrides hardware.gripper.port)")
    p.add_argument("--lcm-url", help="override hardware.lcm_url")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    p.add_argument("--report", type=Path, help="write a JSON report here at exit")
    p.add_argument("--quiet", action="store_true", help="no event lines")
    handlers["gripper-bridge"] = cmd_gripper_bridge

    p = subparsers.add_parser(
        "gripper-sim", help="a simulated 2F-140: Modbus RTU server on a pseudo-terminal",
        description="Serve a simulated Robotiq 2F-140 with pymodbus's serial server on a "
        "pseudo-terminal and print the device to open (the test double of gripper-bridge). "
        "SIGUSR1 toggles whether an object is between the fingers; SIGUSR2 power-cycles it "
        "(the activation is lost, the fingers stay where they are).")
    p.add_argument("--object", choices=("present", "absent"), default="present",
                   help="whether the fingers close on an object (present)")
    p.add_argument("--object-position", type=int, default=180,
                   help="position (counts, 0 open … 255 closed) where they meet it (180)")
    p.add_argument("--fault", choices=("activation", "motion"),
                   help="inject a fault at the activation or 0.1 s into the next move")
    p.add_argument("--fault-code", type=_fault_code, default=0x0E,
                   help="gFLT of the injected fault (0x0E, overcurrent)")
    p.add_argument("--open-position", type=_open_position, default=13,
                   help="the open stop: where a full-open request ends (counts, 13 as in "
                   "Robotiq's manual example)")
    p.add_argument("--activation-time", type=float, default=0.3,
                   help="how long the activation takes (s, 0.3)")
    p.add_argument("--slave-id", type=int, default=9, help="Modbus slave id (9)")
    p.add_argument("--baudrate", type=int, default=115200, help="baud rate (115200)")
    p.add_argument("--port-file", type=Path, help="also write the device path to this file")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    handlers["gripper-sim"] = cmd_gripper_sim

