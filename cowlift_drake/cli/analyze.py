"""``cowlift analyze physio|questionnaire INPUTS --out DIR``.

``physio``: INPUTS are study folders (``recordings.csv`` + ``phases.csv``), or ``--xdf FILE...``
(XDF recordings with the session's markers; ``--allow-truncated`` analyses a cut file as far as
it goes); ``questionnaire``:
INPUTS are questionnaire CSV files. Both write CSV tables, PNG figures and ``report.md`` into
``--out``. User errors print one line ``cowlift analyze: error: ...`` to stderr and return 2
(:func:`cowlift_drake.cli._policy.run_handler`, the policy of every command).
"""

from __future__ import annotations

from pathlib import Path

from cowlift_drake.analysis.options import INDEX_CHANNELS, SIGNALS, WELCH_OVERLAP, WELCH_WINDOW_S
from cowlift_drake.cli._policy import run_handler
from cowlift_drake.errors import CowliftError

TEST_CHOICES = ("paper", "mannwhitney", "wilcoxon")


def add_analyze_parser(subparsers, handlers: dict | None = None) -> None:
    """Add the ``analyze`` sub-command (with ``physio`` and ``questionnaire``) to ``subparsers``."""
    analyze = subparsers.add_parser(
        "analyze", help="analyse physiological recordings or questionnaire answers",
        description="Compute the paper's human-side indexes and statistics.")
    sub = analyze.add_subparsers(dest="analyze_command", metavar="{physio,questionnaire}")
    sub.required = True
    test_help = ("rank test drawn in figures: 'paper' (Mann–Whitney U for SCL and questionnaire,"
                 " Wilcoxon signed-rank for θ/α), or one for all; both are always tabulated")
    phys = sub.add_parser("physio", help="EDA (SCL) and EEG (θ/α) per transport mode",
                          description="INPUTS: study folders with recordings.csv and phases.csv "
                                      "(format: docs/analysis.md), or --xdf FILE... (XDF "
                                      "recordings with the session markers, docs/session.md).")
    phys.add_argument("inputs", nargs="*", type=Path, metavar="INPUTS")
    phys.add_argument("--xdf", nargs="+", type=Path, metavar="FILE",
                      help="XDF recordings: EEG, EDA and the markers (the files of one "
                           "participant are the segments of one session, e.g. run-001, "
                           "run-002)")
    phys.add_argument("--bids", type=Path, metavar="BIDS_ROOT",
                      help="a BIDS dataset written by cowlift export-bids")
    phys.add_argument("--eeg-stream", default=None,
                      help="XDF: the EEG stream's name (default: the stream of type EEG)")
    phys.add_argument("--eda-stream", default=None,
                      help="XDF: the EDA stream's name (default: the stream of type EDA)")
    phys.add_argument("--marker-stream", default="cowlift-markers",
                      help="XDF: the marker stream's name (default cowlift-markers; '' = the "
                           "stream of type Markers)")
    phys.add_argument("--no-clock-sync", action="store_true",
                      help="XDF: do not apply the recorded clock offsets (pyxdf)")
    phys.add_argument("--no-dejitter", action="store_true",
                      help="XDF: keep the recorded time stamps (no pyxdf dejittering)")
    phys.add_argument("--allow-truncated", action="store_true",
                      help="XDF: analyse a file that was cut before its end (no StreamFooter, "
                           "a last chunk cut mid-way) as far as it goes, said in report.md "
                           "(default: refused)")
    phys.add_argument("--out", type=Path, required=True, metavar="DIR")
    phys.add_argument("--test", choices=TEST_CHOICES, default="paper", help=test_help)
    phys.add_argument("--signals", default=",".join(SIGNALS),
                      help="comma-separated subset of eda,eeg (default: both)")
    phys.add_argument("--eda-channel", default="EDA", help="EDA channel name (default EDA)")
    phys.add_argument("--eeg-channels", default=",".join(INDEX_CHANNELS),
                      help="channels used as F3,F4,P3,P4 (default F3,F4,P3,P4)")
    phys.add_argument("--welch-window-s", type=float, default=WELCH_WINDOW_S,
                      help=f"Welch segment length [s] (default {WELCH_WINDOW_S:g})")
    phys.add_argument("--welch-overlap", type=float, default=WELCH_OVERLAP,
                      help=f"Welch overlap fraction (default {WELCH_OVERLAP:g})")
    phys.add_argument("--example-subject", default=None,
                      help="subject of the EDA time-series figure (default: the first)")
    quest = sub.add_parser("questionnaire", help="Hoffman (2019) scales, ranking, velocity",
                           description="INPUTS: CSV files with subject,mode,item,response rows "
                                       "(format: docs/analysis.md).")
    quest.add_argument("inputs", nargs="+", type=Path, metavar="INPUTS")
    quest.add_argument("--out", type=Path, required=True, metavar="DIR")
    quest.add_argument("--test", choices=TEST_CHOICES, default="paper", help=test_help)
    if handlers is not None:
        handlers["analyze"] = cmd_analyze


def cmd_analyze(args) -> int:
    """Run the parsed ``analyze`` command; 0 on success (errors: :func:`cowlift_drake.cli._policy.run_handler`)."""
    # imported here, not at the top: they load scipy, which every other command's start-up
    # (and ``cowlift --help``) would pay for
    from cowlift_drake.analysis.physio import PhysioConfig, analyze_physio, load_study
    from cowlift_drake.analysis.questionnaire import read_questionnaire
    from cowlift_drake.analysis.report import write_physio_report, write_questionnaire_report

    if args.analyze_command == "physio":
        channels = tuple(c.strip() for c in args.eeg_channels.split(","))
        if len(channels) != 4 or not all(channels):
            raise CowliftError(
                f"--eeg-channels {args.eeg_channels!r}: give four names for F3,F4,P3,P4")
        config = PhysioConfig(
            signals=tuple(s.strip() for s in args.signals.split(",") if s.strip()),
            eda_channel=args.eda_channel, eeg_channels=channels,
            welch_window_s=args.welch_window_s, welch_overlap=args.welch_overlap)
        if sum(map(bool, (args.inputs, args.xdf, args.bids))) != 1:
            raise CowliftError("analyze physio: give study folders, --xdf FILE... or --bids "
                               "BIDS_ROOT (one of them)")
        if args.bids:
            # Deferred to the command: `cowlift --help` and the other commands do not load it.
            from cowlift_drake.analysis.bids import load_bids_study

            study = load_bids_study(args.bids)
        elif args.xdf:
            # Deferred to the command: `cowlift --help` and the other commands do not load it.
            from cowlift_drake.analysis.xdf.reader import XdfStreams, load_xdf_study

            study = load_xdf_study(args.xdf, XdfStreams(
                eeg_stream=args.eeg_stream, eda_stream=args.eda_stream,
                marker_stream=args.marker_stream or None,
                synchronize_clocks=not args.no_clock_sync,
                dejitter_timestamps=not args.no_dejitter,
                allow_truncated=args.allow_truncated), config.signals)
        else:
            study = load_study(args.inputs)
        results = analyze_physio(study, config)
        for note in results.notes:   # what was left out (an interrupted phase, a gap)
            print(f"note: {note}")
        report = write_physio_report(results, args.out, args.test, args.example_subject)
    elif args.analyze_command == "questionnaire":
        report = write_questionnaire_report(read_questionnaire(args.inputs), args.out, args.test)
    else:  # pragma: no cover - argparse enforces the choice
        raise CowliftError(f"unknown analyze command {args.analyze_command!r}")
    print(f"wrote {report}")
    return 0


def run_analyze(args) -> int:
    """:func:`cmd_analyze` under the ``cowlift`` error policy (0 on success, 2 on a user error
    with one line on stderr)."""
    return run_handler("analyze", cmd_analyze, args)
