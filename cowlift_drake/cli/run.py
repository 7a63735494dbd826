"""``cowlift run SCENARIO``: simulated collaborative transports (``--hardware``: against an LCM
robot bridge, :func:`cowlift_drake.cli.hardware.cmd_run_hardware`; the summary lines of both:
:func:`cowlift_drake.cli._common.print_summary`).

Exit status: 0 every transport completed, 1 one did not, 2 refused input, 3 a protective stop
tripped (:data:`~cowlift_drake.execution.EXIT_PROTECTIVE_STOP`). ``--graphviz FILE`` writes the
transport loop's diagram (Graphviz DOT) of the first selected transport and exits 0 without
simulating.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from cowlift_drake.cli._common import (
    TransportProgress,
    add_scenario_arguments,
    load_scenario_arg,
    print_summary,
    require_writable_file,
    transport_indices,
)
from cowlift_drake.cli.hardware import cmd_run_hardware
from cowlift_drake.errors import CowliftError
from cowlift_drake.fileio import write_text_atomic
from cowlift_drake.modes import MODE_NAMES, parse_mode


def cmd_run(args: argparse.Namespace) -> int:
    # Imported here, not at the top: the simulation's modules load Drake's systems, which
    # ``cowlift --help`` and the other commands' start-up would pay for.
    from cowlift_drake.execution import EXIT_PROTECTIVE_STOP, run_transport
    from cowlift_drake.outputs.run_log import LOG_COLUMNS
    from cowlift_drake.outputs.run_report import write_run_outputs
    from cowlift_drake.outputs.trajectory_csv import write_csv_atomic, write_json_atomic
    from cowlift_drake.planning.transport import TransportPlanner

    if args.graphviz is not None:
        return write_graphviz(args)
    if args.gripper and not args.hardware:
        raise CowliftError("--gripper needs --hardware (in simulation, --set "
                           "station.grasp=constraint grasps and releases the part)")
    if args.hardware:
        return cmd_run_hardware(args)
    scenario = load_scenario_arg(args)
    planner_name, _ = parse_mode(args.mode)
    planner = TransportPlanner(scenario)
    summaries = []
    # Every selected transport is planned (a refused plan raises) before any is simulated or
    # written: a bad third transport leaves --out untouched.
    plans = [planner.plan(i, planner_name, seed=args.seed)
             for i in transport_indices(args.transport, len(scenario.transports))]
    for planned in plans:
        meshcat = None
        if args.out and not args.no_html:
            from pydrake.geometry import Meshcat

            meshcat = Meshcat()
        bar = TransportProgress(f"{planned.query.name} {args.mode}",
                                enabled=False if args.quiet else None)
        try:
            # station.grasp: constraint: one line per grasp, carry and release step, as it
            # happens (a refused grasp's too).
            run = run_transport(scenario, planned, args.mode, meshcat=meshcat, progress=bar,
                                log=lambda text: print(text, flush=True))
        finally:
            bar.close()
        summaries.append(run.summary)
        if args.out:
            folder = args.out / f"{planned.query.name}_{args.mode}"
            write_csv_atomic(folder / "log.csv", LOG_COLUMNS,
                             np.column_stack([run.log[c] for c in LOG_COLUMNS]))
            write_json_atomic(folder / "summary.json", run.summary)
            write_run_outputs(folder, run, planner, meshcat)
        print_summary(run.summary)
    if args.out and len(summaries) > 1:
        write_json_atomic(args.out / f"summary_{args.mode}.json", summaries)
    if any(s["protective_stops"] for s in summaries):
        return EXIT_PROTECTIVE_STOP
    return 0 if all(s["completed"] for s in summaries) else 1


def write_graphviz(args: argparse.Namespace) -> int:
    """``--graphviz FILE``: plan the first selected transport, build its loop
    (:func:`~cowlift_drake.execution.build_transport_diagram`, with the LCM station if
    ``--hardware``) and write ``diagram.GetGraphvizString()`` to FILE; nothing is simulated."""
    # Deferred to the command: `cowlift --help` and the other commands do not load it.
    from cowlift_drake.execution import build_transport_diagram
    from cowlift_drake.planning.transport import TransportPlanner

    target = require_writable_file(args.graphviz)
    scenario = load_scenario_arg(args)
    planner_name, _ = parse_mode(args.mode)
    index = transport_indices(args.transport, len(scenario.transports))[0]
    planned = TransportPlanner(scenario).plan(index, planner_name, seed=args.seed)
    loop = build_transport_diagram(scenario, planned, args.mode, hardware=args.hardware)
    write_text_atomic(target, loop.diagram.GetGraphvizString(), mkdir=False)
    print(f"diagram: {target} ({planned.query.name}, {args.mode}"
          f"{', hardware' if args.hardware else ''})")
    return 0


def add_run_parser(sub, handlers: dict) -> None:
    """Add ``run`` to ``sub``; ``handlers["run"]`` runs it."""
    p = sub.add_parser("run", help="simulate (or run on hardware) collaborative transports")
    add_scenario_arguments(p)
    p.add_argument("--mode", default="dmp_v", choices=sorted(MODE_NAMES),
                   help="planner and velocity scaling (dmp_v)")
    p.add_argument("--transport", type=int, help="run only this transport (1-based)")
    p.add_argument("--seed", type=int, help="planner seed (BiTRRT)")
    p.add_argument("--out", type=Path, help="output folder (log, summary, plots, replay)")
    p.add_argument("--no-html", action="store_true", help="skip the Meshcat HTML replay")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--hardware", action="store_true",
                   help="run the controller side against an LCM robot bridge")
    p.add_argument("--gripper", action="store_true",
                   help="with --hardware: grasp at the pick and release at the place through "
                        "'cowlift gripper-bridge'; a grasp without an object refuses the "
                        "transport")
    p.add_argument("--graphviz", type=Path, metavar="FILE",
                   help="write the transport loop's diagram (Graphviz DOT; the first selected "
                        "transport) to FILE and exit without running")
    handlers["run"] = cmd_run
