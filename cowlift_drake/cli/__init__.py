"""The ``cowlift`` command line: the only part of the package that sees the terminal.

Sub-commands (each documented by ``cowlift <cmd> --help``), one module each:

- ``cowlift dmp DEMO.csv`` (:mod:`.dmp`): learn a DMP from a demonstration, report the fit.
- ``cowlift plan SCENARIO`` (:mod:`.plan`): personalized paths for the scenario's transports,
  timed and checked.
- ``cowlift run SCENARIO [--hardware]`` (:mod:`.run`): a simulated collaborative transport (the
  README's main command), or the controller side against an LCM robot bridge (:mod:`.hardware`).
- ``cowlift driver-sim``, ``cowlift record-demo`` (:mod:`.hardware`): the simulated robot bridge
  and the teaching session.
- ``cowlift fanuc-bridge``, ``cowlift fake-fanuc`` (:mod:`.fanuc`): the Stream Motion bridge to
  a FANUC controller and its simulated controller.
- ``cowlift calibrate-ft SCENARIO [--check]`` (:mod:`.calibrate`): the wrist sensor's bias,
  mounting and payload from static poses, or a check of them.
- ``cowlift gripper-bridge SCENARIO --port ...``, ``cowlift gripper-sim`` (:mod:`.gripper`):
  the 2F-140 gripper behind its LCM channels, and its simulated double on a pseudo-terminal.
- ``cowlift ft300-bridge``, ``cowlift fake-ft300`` (:mod:`.ft300`): the FT 300's serial bridge
  and its pseudo-terminal test double.
- ``cowlift study STUDY.yaml`` (:mod:`.study`): a simulated user study and its report.
- ``cowlift sweep SWEEP.yaml`` (:mod:`.sweep`): a parameter sweep, its table and figures.
- ``cowlift analyze physio|questionnaire ...`` (:mod:`.analyze`): the human-side evaluation.
- ``cowlift record-lsl`` (:mod:`.lab`): record LSL streams to XDF.

Every command that reads a scenario takes ``--set key.path=value`` (repeatable; see
:func:`cowlift_drake.scenario.load_scenario`).

One error policy for every command (:func:`run_command`, :mod:`._policy`): a user error (:class:`CowliftError`:
bad files, out-of-limit plans, colliding paths; or an ``OSError`` such as an unwritable output
folder) prints one line ``cowlift <cmd>: error: ...`` naming the file and field at fault and
exits with status 2, with no traceback unless ``--debug`` is given; Ctrl-C exits with 130.
Other exit statuses: 0 ok, 1 not completed, 3 protective stop
(:data:`cowlift_drake.execution.EXIT_PROTECTIVE_STOP`).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from cowlift_drake.cli._policy import (
    EXIT_INTERRUPTED,
    EXIT_USER_ERROR,
    Handler,
    library_output,
    quiet_libraries,
    run_handler,
)


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, Handler]]:
    """The ``cowlift`` parser and the handler of each sub-command."""
    # Imported here, not at the top: importing one sub-command's module (a test of
    # ``cowlift_drake.cli.analyze``, say) loads this package first, and need not load the others.
    from cowlift_drake.cli import analyze, calibrate, dmp, hardware, lab, plan, run, study, sweep
    from cowlift_drake.cli.devices import fanuc, ft300, gripper

    parser = argparse.ArgumentParser(
        prog="cowlift",
        description="Personalized human-robot collaborative transport on Drake.",
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks and library logs")
    sub = parser.add_subparsers(dest="command", required=True)
    handlers: dict[str, Handler] = {}
    # In the order `cowlift --help` lists them.
    for add_commands in (dmp.add_dmp_parser, plan.add_plan_parser, run.add_run_parser,
                         hardware.add_hardware_commands, fanuc.add_fanuc_commands,
                         calibrate.add_calibrate_parser, gripper.add_gripper_commands,
                         ft300.add_ft300_commands, study.add_study_parser,
                         sweep.add_sweep_parser, analyze.add_analyze_parser,
                         lab.add_lab_commands):
        add_commands(sub, handlers)
    return parser, handlers


def main(argv: Sequence[str] | None = None) -> int:
    """``cowlift [--debug] <command> ...``; returns the exit status."""
    parser, handlers = build_parser()
    return run_command(parser, handlers, argv)


def run_command(parser: argparse.ArgumentParser, handlers: dict[str, Handler],
                argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` and run the chosen handler under the one error policy (module docstring).
    """
    args = parser.parse_args(argv)
    return run_handler(args.command, handlers[args.command], args)


__all__ = ["EXIT_INTERRUPTED", "EXIT_USER_ERROR", "Handler", "build_parser", "library_output",
           "main", "quiet_libraries", "run_command", "run_handler"]
