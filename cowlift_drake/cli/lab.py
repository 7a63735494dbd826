"""The lab session's commands: ``cowlift record-lsl`` (an XDF recorder of LSL streams) and
``cowlift session`` (a participant's whole protocol, :mod:`cowlift_drake.lab.session`)."""

from __future__ import annotations

import argparse
import signal
import threading
from pathlib import Path

from cowlift_drake.cli._common import add_set_argument
from cowlift_drake.errors import CowliftError


def quiet_liblsl(args: argparse.Namespace) -> None:
    """liblsl's INFO lines on stderr are noise for users (as Drake's, ``quiet_libraries``):
    keep fatal errors only (a recorder's inlets report every outlet that ends as an error),
    unless ``--debug`` or a liblsl config file (``LSLAPICFG``) is given."""
    import os

    if getattr(args, "debug", False) or "LSLAPICFG" in os.environ:
        return
    # Deferred to the command: `cowlift --help` and the other commands do not load it.
    from cowlift_drake.lab.lsl_outlets import import_pylsl

    import_pylsl().set_config_content("[log]\nlevel = -3\n")


def cmd_record_lsl(args: argparse.Namespace) -> int:
    """Record the named LSL streams to ``--out`` until SIGINT/SIGTERM or ``--duration-s``."""
    # Deferred to the command: `cowlift --help` and the other commands do not load it.
    from cowlift_drake.lab.lsl_record import record_xdf

    quiet_liblsl(args)
    if args.duration_s is not None and not args.duration_s > 0:
        raise CowliftError(f"--duration-s {args.duration_s:g}: expected a duration > 0 s")
    if not str(args.out).endswith(".xdf"):
        raise CowliftError(f"--out {args.out}: expected a file name ending in .xdf")
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set())
                for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        summary = record_xdf(args.out, args.stream, duration_s=args.duration_s, stop=stop,
                             resolve_timeout_s=args.resolve_timeout_s,
                             on_ready=lambda: print(f"recording {', '.join(args.stream)} to "
                                                    f"{args.out}", flush=True))
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    counts = ", ".join(f"{name}: {n} samples" for name, n in summary.samples.items())
    print(f"wrote {summary.path} ({summary.duration_s:.1f} s; {counts})")
    return 0


def cmd_session(args: argparse.Namespace) -> int:
    """Run (or resume) a participant's session."""
    # Deferred to the command: `cowlift --help` and the other commands do not load it.
    from cowlift_drake.lab.protocol import load_protocol
    from cowlift_drake.lab.session import Session

    quiet_liblsl(args)
    if args.hardware and args.simulate:
        raise CowliftError("--hardware and --simulate: choose one")
    if (args.repeat is None) != (args.reason is None):
        raise CowliftError("--repeat STEP and --reason TEXT go together")
    protocol = load_protocol(args.session, out=args.out)
    if args.bids is not None:   # the session records itself and ends with the BIDS export
        # Deferred to the command: `cowlift --help` and the other commands do not load it.
        from cowlift_drake.lab.session_recording import run_recorded, with_recorder_wait

        protocol = with_recorder_wait(protocol)
    elif args.record_stream:
        raise CowliftError("--record-stream NAME goes with --bids BIDS_ROOT")
    session = Session(protocol, args.participant, hardware=args.hardware,
                      scenario_overrides=args.overrides or None)

    def run() -> int:
        return session.run(repeat=args.repeat, reason=args.reason, simulate=not args.hardware)

    if args.bids is None:
        return run()
    return run_recorded(session, simulate=not args.hardware, bids_root=args.bids,
                        record_streams=args.record_stream or (), run=run)


def cmd_export_bids(args: argparse.Namespace) -> int:
    """Export session folders and their XDF recordings as one BIDS dataset."""
    # Deferred to the command: `cowlift --help` and the other commands do not load it.
    from cowlift_drake.analysis.xdf.reader import XdfStreams
    from cowlift_drake.lab.bids_export import export_bids

    summary = export_bids(args.sessions, args.xdf, args.out, XdfStreams(
        eeg_stream=args.eeg_stream, eda_stream=args.eda_stream,
        marker_stream=args.marker_stream or None), robot_stream=args.robot_stream or None,
        progress=print)
    print(f"wrote {len(summary.files)} files for {len(summary.participants)} participant(s)")
    return 0


def add_lab_commands(sub, handlers: dict) -> None:
    """Add ``record-lsl``, ``session`` and ``export-bids`` to ``sub``."""
    # Deferred to the command: `cowlift --help` and the other commands do not load it.
    from cowlift_drake.lab.lsl_outlets import MARKER_STREAM, ROBOT_STREAM

    ses = sub.add_parser(
        "session", help="run a participant's lab session (protocol, markers over LSL)",
        description="Run a participant's protocol (SESSION.yaml, docs/session.md) step by "
                    "step; an interrupted session resumes at the next undone step.")
    ses.add_argument("session", type=Path, metavar="SESSION.yaml")
    ses.add_argument("--participant", required=True, metavar="ID")
    how = ses.add_mutually_exclusive_group()
    how.add_argument("--hardware", action="store_true",
                     help="the real cell: record-demo and run --hardware (bridges running)")
    how.add_argument("--simulate", action="store_true",
                     help="the dry run (default): simulated partner, synthetic EEG/EDA on LSL")
    ses.add_argument("--repeat", metavar="STEP", help="repeat a completed step on purpose")
    ses.add_argument("--reason", metavar="TEXT", help="why the step is repeated (logged)")
    ses.add_argument("--out", type=Path, metavar="DIR",
                     help="participants' folders (default: the session file's 'out')")
    ses.add_argument("--bids", type=Path, metavar="BIDS_ROOT",
                     help="record the session's streams (<participant>/recordings/run-<k>.xdf) "
                          "and export the participant to this EEG-BIDS dataset at the end")
    ses.add_argument("--record-stream", action="append", metavar="NAME",
                     help="with --bids: one more stream to record (the lab's EEG and EDA "
                          "devices on --hardware; repeatable)")
    add_set_argument(ses)
    handlers["session"] = cmd_session

    rec = sub.add_parser(
        "record-lsl", help="record LSL streams to an XDF file",
        description="Record LSL streams (resolved by name) to an XDF 1.0 file, with the clock "
                    "offsets pyxdf synchronises with; stops on Ctrl-C/SIGTERM or after "
                    "--duration-s. The file appears only when the recording ended.")
    rec.add_argument("--out", type=Path, required=True, metavar="FILE.xdf")
    rec.add_argument("--stream", action="append", metavar="NAME",
                     help=f"a stream's name (repeatable; default {MARKER_STREAM}, "
                          f"{ROBOT_STREAM})")
    rec.add_argument("--duration-s", type=float, default=None,
                     help="stop after this many seconds (default: on Ctrl-C/SIGTERM)")
    rec.add_argument("--resolve-timeout-s", type=float, default=30.0,
                     help="wait this long for every stream to appear (default 30)")
    rec.set_defaults(stream_default=[MARKER_STREAM, ROBOT_STREAM])
    handlers["record-lsl"] = _record_lsl_with_defaults

    bids = sub.add_parser(
        "export-bids", help="export sessions and their XDF recordings as one BIDS dataset",
        description="Write one EEG-BIDS dataset (docs/session.md, 'Sharing the data') from "
                    "participants' session folders and the XDF recordings of their sessions "
                    "(matched by the participant of the session_start marker).")
    bids.add_argument("sessions", nargs="+", type=Path, metavar="SESSION_DIR",
                      help="participant folders of cowlift session (<out>/<participant>)")
    bids.add_argument("--xdf", nargs="+", type=Path, required=True, metavar="FILE",
                      help="the sessions' XDF recordings")
    bids.add_argument("--out", type=Path, required=True, metavar="BIDS_ROOT")
    bids.add_argument("--eeg-stream", default=None, help="default: the stream of type EEG")
    bids.add_argument("--eda-stream", default=None, help="default: the stream of type EDA")
    bids.add_argument("--marker-stream", default=MARKER_STREAM,
                      help=f"default {MARKER_STREAM}; '' = the stream of type Markers")
    bids.add_argument("--robot-stream", default="",
                      help="default: the stream of type Robot")
    handlers["export-bids"] = cmd_export_bids


def _record_lsl_with_defaults(args: argparse.Namespace) -> int:
    if not args.stream:
        args.stream = list(args.stream_default)
    return cmd_record_lsl(args)
