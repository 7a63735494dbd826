"""Physiological recordings and phases straight from XDF files (LabRecorder, ``cowlift
record-lsl``): ``cowlift analyze physio --xdf FILE...``.

An XDF file holds the EEG stream, the EDA stream and the session's marker stream
(:mod:`cowlift_drake.lab.markers`), all brought to the recorder's clock. Loading (pyxdf ``load_xdf``):

- clock synchronisation (``synchronize_clocks``): pyxdf fits every stream's ClockOffset
  measurements (a line: a device clock that drifts by tens of ppm against the recorder's) and
  adds the offset to its stamps, bringing all streams to the recorder's clock;
- dejittering (``dejitter_timestamps``): pyxdf replaces a regular stream's stamps by a linear fit
  ``t_k = t_0 + k / f_eff`` (within segments between gaps).

**Sample times are the synchronised stamps**: a segment's rate is its stamps' ``f_eff = (n − 1)
/ (t_{n−1} − t_0)`` (pyxdf's ``effective_srate`` of the segment), never the nominal rate nor a
rate rounded to it: a 500 Hz amplifier running 100 ppm fast is a recording at 500.05 Hz (placed
on a 500 Hz grid its samples would drift 0.36 s an hour from the markers).

Streams are found by name (:class:`XdfStreams`; a ``None`` name: the only stream of that LSL type,
``EEG``, ``EDA``, ``Markers``), channels by their ``desc/channels/channel/label`` (the analysis
options' ``eda_channel`` and ``eeg_channels``), with their ``unit`` converted as EDF units are
(:meth:`~cowlift_drake.analysis.recording.Recording.channel_in`). A stream must be uniformly
sampled (the CSV rule, :func:`~cowlift_drake.analysis.recording.sampling_rate_from_time`) between
its gaps: a step longer than ``jitter_break_threshold_s`` (1 s) means the stream stopped and
started again (its outlet was closed: a session interrupted and resumed under one recording),
and every segment between gaps becomes a recording of its own. pyxdf dejitters each segment on
its own when it breaks the stream at the same gaps, so :class:`XdfStreams` passes it
``jitter_break_threshold_seconds`` = 1 s and ``jitter_break_threshold_samples`` = 10 (pyxdf's
default of 500 samples would be 15.6 s at 32 Hz: the EDA of an interrupted session would be
fitted by one line across its gap, shifting every stamp).

**A file cut before its end** (no StreamFooter for a stream whose header was written, or a last
chunk cut in the middle: :mod:`~cowlift_drake.analysis.xdf.chunks`; or data pyxdf logged as
corrupt) is a one-line error naming the file and what was cut, unless
:attr:`XdfStreams.allow_truncated`: then its complete chunks are analysed, a phase the cut left
unfinished (or beyond the end of a stream) is left out, and both are said in the notes.

Phases come from the markers (:func:`cowlift_drake.lab.markers.pair_phases`): ``rest_start``/
``rest_end`` the rest baseline, ``transport_start``/``transport_end`` with ``mode`` and ``trial``
a transport; the subject is the ``participant`` of ``session_start`` (phases before any
``session_start``: the one participant the file's ``session_start``/``session_end`` markers name,
else the file's stem). A phase left open when the session restarted (``session_start`` again: it
was interrupted during that phase and resumed) is left out, and said so in
:attr:`PhysioStudy.notes <cowlift_drake.analysis.physio.PhysioStudy.notes>` (the resumed session
ran it again: that run is analysed).

**One session over several files** (LabRecorder's ``run-001``, ``run-002``, …: the session
stopped and started again): the files whose phases have the same participant are the segments
of that participant's session (:func:`load_xdf_study`) when they belong together — the same
mode ``order`` in their ``session_start`` markers, recordings that follow one another in time
(on the recorder's clock), no phase in two files, no phases that overlap. A phase left open at
the end of one file is the interrupted phase when the next file of the participant starts with
``session_start``. A marker without its pair, a phase outside a stream (or across one of its
gaps), a missing stream, a phase recorded in two files or files that overlap in time are one-line
:class:`~cowlift_drake.errors.AnalysisError` naming the file(s) and the stream.
"""

from __future__ import annotations

import itertools
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cowlift_drake.analysis.modes import REST
from cowlift_drake.analysis.phases import Phase
from cowlift_drake.analysis.physio import PhysioStudy
from cowlift_drake.analysis.recording import Recording, sampling_rate_from_time
from cowlift_drake.analysis.xdf.chunks import XdfLayout, complete_chunks, read_layout
from cowlift_drake.errors import AnalysisError
from cowlift_drake.lab.markers import MarkedPhase, MarkerError, pair_phases, parse_marker
from cowlift_drake.modes import MODE_NAMES, mode_label

#: pyxdf's loggers (its ERROR records are noted while a file loads: corruption it found; a
#: filter, not a handler, so that they still go wherever the application sends them).
PYXDF_LOGGERS = ("pyxdf", "pyxdf.pyxdf")
#: A segment's rate within this (relative) of an integer is that integer: the float rounding
#: of the stamps' fit, not the nominal rate (:func:`sampling_rate_from_time`).
XDF_RATE_SNAP = 1e-9


@dataclass(frozen=True)
class XdfStreams:
    """Which streams of an XDF file are the EEG, the EDA and the markers (by name; ``None``: the
    only stream of type ``EEG``, ``EDA`` resp. ``Markers``), and pyxdf's loading options."""

    eeg_stream: str | None = None
    eda_stream: str | None = None
    marker_stream: str | None = "cowlift-markers"
    synchronize_clocks: bool = True
    dejitter_timestamps: bool = True
    #: A step between two samples longer than this (s) is a gap: the stream is cut there into
    #: segments (pyxdf's break threshold in seconds, and this module's).
    jitter_break_threshold_s: float = 1.0
    #: pyxdf's break threshold in sample periods (a gap must also be longer than this many).
    jitter_break_threshold_samples: int = 10
    #: Analyse a file that was cut before its end (its complete chunks), instead of refusing it.
    allow_truncated: bool = False


class _Records(logging.Filter):
    """Notes the records of ERROR and above (pyxdf's "likely XDF file corruption"), letting
    every record through."""

    def __init__(self):
        super().__init__()
        self.records: list[logging.LogRecord] = []

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno >= logging.ERROR:
            self.records.append(record)
        return True


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _load(path: Path, options: XdfStreams) -> tuple[list[dict], str]:
    """pyxdf's streams of the file and, for a cut file (``allow_truncated``), why it is cut
    (``''`` for a closed file)."""
    try:
        import pyxdf
    except ImportError:
        raise AnalysisError(f"{path}: reading XDF needs the optional extra 'lab' (pip install "
                            "'cowlift-drake[lab]', which installs pyxdf)") from None
    if not path.is_file():
        raise AnalysisError(f"{path}: file not found")
    layout: XdfLayout = read_layout(path)
    cut = layout.cut
    if cut and not options.allow_truncated:
        raise AnalysisError(f"{path}: {cut}; the recorder did not close it (a crash, a full "
                            "disk, a pulled cable?): analyse what it holds with "
                            "--allow-truncated")
    records = _Records()
    for name in PYXDF_LOGGERS:
        logging.getLogger(name).addFilter(records)
    try:
        streams, _ = pyxdf.load_xdf(
            complete_chunks(layout) if cut else str(path),
            synchronize_clocks=options.synchronize_clocks,
            dejitter_timestamps=options.dejitter_timestamps,
            jitter_break_threshold_seconds=options.jitter_break_threshold_s,
            jitter_break_threshold_samples=options.jitter_break_threshold_samples)
    except Exception as exc:   # pyxdf raises plain Exceptions for unreadable files
        raise AnalysisError(f"{path}: not a readable XDF file ({_one_line(exc)})") from None
    finally:
        for name in PYXDF_LOGGERS:
            logging.getLogger(name).removeFilter(records)
    if records.records:
        damage = (f"pyxdf could not read all of it ({_one_line(records.records[0].getMessage())}"
                  f"{f'; and {len(records.records) - 1} more' if len(records.records) > 1 else ''})")
        if not options.allow_truncated:
            raise AnalysisError(f"{path}: the file is damaged: {damage}: analyse what it holds "
                                "with --allow-truncated")
        cut = f"{cut}; {damage}" if cut else damage
    return streams, cut


def _info(stream: dict, key: str) -> str:
    value = stream["info"].get(key, [""])
    return value[0] if value and isinstance(value[0], str) else ""


def _find(path: Path, streams: list[dict], name: str | None, kind: str, what: str) -> dict:
    names = [_info(s, "name") for s in streams]
    if name is not None:
        hits = [s for s in streams if _info(s, "name") == name]
        label = f"named {name!r}"
    else:
        hits = [s for s in streams if _info(s, "type").lower() == kind.lower()]
        label = f"of type {kind!r}"
    if len(hits) != 1:
        problem = "no stream" if not hits else f"{len(hits)} streams"
        raise AnalysisError(f"{path}: {problem} {label} ({what}; streams: "
                            f"{', '.join(names) or 'none'}); name it in the analysis options")
    return hits[0]


def _labels(stream: dict) -> tuple[list[str], dict[str, str]]:
    n = int(_info(stream, "channel_count") or 0)
    labels, units = [], {}
    try:
        channels = stream["info"]["desc"][0]["channels"][0]["channel"]
    except (KeyError, IndexError, TypeError):
        channels = []
    for ch in channels:
        label = (ch.get("label") or [""])[0] or ""
        labels.append(label)
        unit = (ch.get("unit") or [""])[0] or ""
        if unit:
            units[label] = unit
    if len(labels) != n:
        labels, units = [f"ch{i + 1}" for i in range(n)], {}
    return labels, units


def stream_recordings(path: Path, stream: dict, gap_s: float = 1.0,
                      notes: list[str] | None = None) -> list[Recording]:
    """The :class:`Recording` of each segment of one numeric XDF stream between its gaps
    (steps > ``gap_s``; module docstring), in time order (channels by label, units kept), at the
    segment's effective rate (its stamps'; module docstring). One recording when the stream has
    no gap; with gaps, each gap is described in ``notes``.

    Raises:
        AnalysisError: fewer than two samples, non-uniform stamps within a segment (names the
            file, the stream and the segment).
    """
    name = _info(stream, "name")
    where = f"{path} (stream {name})"
    stamps = np.asarray(stream["time_stamps"], dtype=float)
    data = np.asarray(stream["time_series"], dtype=float)
    if data.ndim != 2 or stamps.size < 2:
        raise AnalysisError(f"{where}: fewer than two samples")
    labels, units = _labels(stream)
    cuts = np.flatnonzero(np.diff(stamps) > gap_s) + 1
    bounds = list(zip([0, *cuts.tolist()], [*cuts.tolist(), stamps.size], strict=True))
    recordings = []
    for k, (i0, i1) in enumerate(bounds):
        label = (Path(where) if len(bounds) == 1 else
                 Path(f"{path} (stream {name}, segment {k + 1} of {len(bounds)})"))
        if i1 - i0 < 2:
            if notes is not None:
                notes.append(f"{label}: a single sample at {stamps[i0]:.3f} s between gaps: "
                             "left out")
            continue
        rate = sampling_rate_from_time(label, stamps[i0:i1], snap_rel=XDF_RATE_SNAP)
        channels = {lab: np.ascontiguousarray(data[i0:i1, j]) for j, lab in enumerate(labels)}
        recordings.append(Recording(label, rate, float(stamps[i0]), channels, units))
    if notes is not None:
        for i in cuts:
            notes.append(f"{where}: no samples for {stamps[i] - stamps[i - 1]:.2f} s, from "
                         f"{stamps[i - 1]:.3f} s to {stamps[i]:.3f} s (the stream stopped and "
                         "started again); the segments on either side are analysed separately")
    return recordings


def _what(kind: str, mode: str, trial: int) -> str:
    return "rest" if kind == "rest" else f"transport {mode} trial {trial}"


def _mode(where: str, p: MarkedPhase) -> str:
    """The analysis' mode label of a marked phase (``rest`` or a mode's label)."""
    if p.kind == "rest":
        return REST
    if p.mode in MODE_NAMES:
        return mode_label(p.mode)
    raise AnalysisError(f"{where}: transport mode {p.mode!r} is not one of "
                        f"{', '.join(MODE_NAMES)}")


@dataclass
class _Markers:
    """The phases of one file's marker stream and what the file says about its session."""

    where: str
    phases: list[Phase]
    #: Phases still open after the last marker (``end_s`` NaN), with their subject.
    unfinished: list[tuple[str, MarkedPhase]]
    #: participant → the ``order`` fields of its ``session_start`` markers.
    orders: dict[str, set[str]]
    #: participant → time of a ``session_start`` of it before the file's first phase starts
    #: (the file begins with the session's (re)start).
    starts_with: dict[str, float]


def _read_markers(path: Path, stream: dict, notes: list[str]) -> _Markers:
    name = _info(stream, "name")
    where = f"{path}, stream {name!r}"
    interrupted: list[MarkedPhase] = []
    unfinished: list[MarkedPhase] = []
    try:
        markers = [parse_marker(str(sample[0]), t)
                   for sample, t in zip(stream["time_series"], stream["time_stamps"],
                                        strict=True)]
        marked = pair_phases(markers, where, interrupted, unfinished)
    except MarkerError as exc:
        raise AnalysisError(str(exc) if str(exc).startswith(where) else f"{where}: {exc}"
                            ) from None
    named = {m.fields["participant"] for m in markers
             if m.kind in ("session_start", "session_end") and m.fields.get("participant")}
    default = next(iter(named)) if len(named) == 1 else path.stem

    def subject(p: MarkedPhase) -> str:
        return p.participant or default

    for p in interrupted:
        again = [q for q in marked if (subject(q), q.kind, q.mode, q.trial)
                 == (subject(p), p.kind, p.mode, p.trial)]
        then = (f"its run at {again[0].start_s:.3f} s is analysed" if again else
                "it was not run again in this recording")
        notes.append(f"{where}: participant {subject(p)}, {_what(p.kind, p.mode, p.trial)} "
                     f"started at {p.start_s:.3f} s was interrupted (the session restarted at "
                     f"{p.end_s:.3f} s): left out; {then}")
    orders: dict[str, set[str]] = {}
    starts_with: dict[str, float] = {}
    before_phases = True
    for m in sorted(markers, key=lambda m: m.time_s):
        if m.kind in ("rest_start", "transport_start"):
            before_phases = False
        if m.kind == "session_start":
            who = m.fields.get("participant") or default
            if "order" in m.fields:
                orders.setdefault(who, set()).add(m.fields["order"])
            if before_phases:
                starts_with.setdefault(who, m.time_s)
    phases = [Phase(subject(p), _mode(where, p), p.trial, p.start_s, p.end_s,
                    f"{where}, {p.kind} markers at {p.start_s:.6f} s") for p in marked]
    return _Markers(where, phases, [(subject(p), p) for p in unfinished], orders, starts_with)


def marker_phases(path: Path, stream: dict, notes: list[str] | None = None) -> list[Phase]:
    """The rest and transport phases of a marker stream (module docstring); every phase left
    out because the session restarted during it is described in ``notes``.

    Raises:
        AnalysisError: a marker without its pair (a phase still open at the end included), an
            unknown mode, no phases.
    """
    found = _read_markers(path, stream, notes if notes is not None else [])
    for _, p in found.unfinished:
        _raise_unfinished(found.where, p)
    if not found.phases:
        raise AnalysisError(f"{found.where}: no rest or transport phases in the markers")
    return found.phases


def _raise_unfinished(where: str, p: MarkedPhase) -> None:
    raise AnalysisError(f"{where}: {_what(p.kind, p.mode, p.trial)} started at "
                        f"{p.start_s:.6f} s has no {p.kind}_end")


@dataclass
class _File:
    """What one XDF file gives the study."""

    path: Path
    markers: _Markers
    recordings: list[Recording]
    cut: str
    notes: list[str] = field(default_factory=list)

    @property
    def subjects(self) -> set[str]:
        return {p.subject for p in self.markers.phases} | {s for s, _ in self.markers.unfinished}

    @property
    def span(self) -> tuple[float, float]:
        """[first sample, end) of its recordings (else of its phases) [s]."""
        if self.recordings:
            return (min(r.start_s for r in self.recordings),
                    max(r.end_s for r in self.recordings))
        times = [t for p in self.markers.phases for t in (p.start_s, p.end_s)]
        times += [p.start_s for _, p in self.markers.unfinished]
        return (min(times), max(times)) if times else (math.nan, math.nan)


def _read_file(path: Path, options: XdfStreams, signals: Sequence[str]) -> _File:
    streams, cut = _load(path, options)
    notes: list[str] = []
    marks = _find(path, streams, options.marker_stream, "Markers", "the session markers")
    markers = _read_markers(path, marks, notes)
    gap_s = options.jitter_break_threshold_s
    by_signal: dict[str, list[Recording]] = {}
    if "eeg" in signals:
        by_signal["EEG"] = stream_recordings(path, _find(path, streams, options.eeg_stream,
                                                         "EEG", "the EEG"), gap_s, notes)
    if "eda" in signals:
        by_signal["EDA"] = stream_recordings(path, _find(path, streams, options.eda_stream,
                                                         "EDA", "the EDA"), gap_s, notes)
    if cut:
        ends = {kind: max(r.end_s for r in rs) for kind, rs in by_signal.items() if rs}
        said = ", ".join(f"the {kind} at {t:.3f} s" for kind, t in ends.items())
        notes.insert(0, f"{path}: {cut}: analysed what it holds (--allow-truncated): its "
                        f"data end with {said or 'the markers'}")
        end = min(ends.values(), default=math.inf)
        kept = []
        for p in markers.phases:
            if p.end_s > end + 1e-6:
                notes.append(f"{markers.where}: participant {p.subject}, {p.mode} trial "
                             f"{p.trial} from {p.start_s:.3f} s to {p.end_s:.3f} s: left out "
                             f"(the file was cut at {end:.3f} s, before its end)")
            else:
                kept.append(p)
        markers.phases = kept
        if not kept:
            raise AnalysisError(f"{path}: {cut}: no complete phase before the cut, nothing "
                                "to analyse")
    elif not markers.phases and not markers.unfinished:
        raise AnalysisError(f"{markers.where}: no rest or transport phases in the markers")
    return _File(path, markers, [r for rs in by_signal.values() for r in rs], cut, notes)


def _session_order(subject: str, files: list[_File]) -> list[_File]:
    """The files of one participant's session in time order, checked to belong together
    (module docstring)."""
    files = sorted(files, key=lambda f: f.span[0])
    ordered = [(f, frozenset(f.markers.orders[subject])) for f in files
               if f.markers.orders.get(subject)]
    for (a, oa), (b, ob) in itertools.pairwise(ordered):
        if oa != ob:
            raise AnalysisError(
                f"participant {subject}: mode order {', '.join(sorted(oa))} in {a.path} but "
                f"{', '.join(sorted(ob))} in {b.path}: not one session (a session keeps its "
                "order; give the files of one session)")
    for a, b in itertools.pairwise(files):
        (a0, a1), (b0, b1) = a.span, b.span
        if b0 < a1:
            raise AnalysisError(
                f"participant {subject}: {a.path} [{a0:.3f}, {a1:.3f}) s and {b.path} "
                f"[{b0:.3f}, {b1:.3f}) s overlap in time: the files of one session follow one "
                "another on the recorder's clock (the same file twice, or two sessions?)")
    seen: dict[tuple[str, int], tuple[_File, Phase]] = {}
    for f in files:
        for p in f.markers.phases:
            if p.subject != subject:
                continue
            key = (p.mode, p.trial)
            if key in seen:
                g, q = seen[key]
                raise AnalysisError(
                    f"participant {subject}: {p.mode} trial {p.trial} is in {g.path} (from "
                    f"{q.start_s:.3f} s) and in {f.path} (from {p.start_s:.3f} s): a phase "
                    "recorded twice (one session runs each phase once)")
            seen[key] = (f, p)
    mine = sorted(((f, p) for f in files for p in f.markers.phases if p.subject == subject),
                  key=lambda fp: fp[1].start_s)
    for (f, p), (g, q) in itertools.pairwise(mine):
        if f is not g and q.start_s < p.end_s:
            raise AnalysisError(
                f"participant {subject}: {p.mode} trial {p.trial} in {f.path} [{p.start_s:.3f},"
                f" {p.end_s:.3f}) s overlaps {q.mode} trial {q.trial} in {g.path} "
                f"[{q.start_s:.3f}, {q.end_s:.3f}) s")
    return files


def load_xdf_study(files: Sequence[Path | str], options: XdfStreams | None = None,
                   signals: Sequence[str] = ("eda", "eeg")) -> PhysioStudy:
    """A :class:`~cowlift_drake.analysis.physio.PhysioStudy` from XDF files: the EEG and EDA
    streams as recordings, the phases from the markers; the files of one participant are the
    segments of that participant's session (module docstring).

    Raises:
        AnalysisError: unreadable or cut file (unless ``options.allow_truncated``), missing or
            ambiguous stream, unpaired marker, files of one participant that do not belong
            together (a phase in two files, files that overlap in time, another mode order).
    """
    options = options or XdfStreams()
    given: dict[Path, Path] = {}
    for f in map(Path, files):
        if f.resolve() in given:
            raise AnalysisError(f"{f}: given twice (also as {given[f.resolve()]})")
        given[f.resolve()] = f
    loaded = [_read_file(Path(f), options, signals) for f in files]
    by_subject: dict[str, list[_File]] = {}
    for f in loaded:
        for subject in sorted(f.subjects):
            by_subject.setdefault(subject, []).append(f)
    sessions = {s: _session_order(s, fs) for s, fs in by_subject.items()}
    notes: list[str] = []
    for f in sorted(loaded, key=lambda f: f.span[0]):
        notes += f.notes
        for subject, p in f.markers.unfinished:
            later = sessions[subject][sessions[subject].index(f) + 1:]
            what = f"participant {subject}, {_what(p.kind, p.mode, p.trial)}"
            if later and subject in later[0].markers.starts_with:
                mode = _mode(f.markers.where, p)
                again = [(g, q) for g in later for q in g.markers.phases
                         if (q.subject, q.mode, q.trial) == (subject, mode, p.trial)]
                then = (f"its run in {again[0][0].path} at {again[0][1].start_s:.3f} s is "
                        "analysed" if again else "it was not run again")
                notes.append(f"{f.markers.where}: {what} started at {p.start_s:.3f} s was "
                             "interrupted (the file ends during it; the session restarted in "
                             f"{later[0].path} at {later[0].markers.starts_with[subject]:.3f} "
                             f"s): left out; {then}")
            elif f.cut:
                notes.append(f"{f.markers.where}: {what} started at {p.start_s:.3f} s: left "
                             "out (the file was cut during it)")
            else:
                _raise_unfinished(f.markers.where, p)
    recordings: dict[str, list[Recording]] = {}
    phases: list[Phase] = []
    for subject, fs in sessions.items():
        recordings[subject] = [r for f in fs for r in f.recordings]
        phases += [p for f in fs for p in f.markers.phases if p.subject == subject]
        if len(fs) > 1:
            parts = ", ".join(f"{f.path} [{f.span[0]:.3f}, {f.span[1]:.3f}) s" for f in fs)
            notes.append(f"participant {subject}: one session over {len(fs)} files, in time "
                         f"order: {parts} (each phase analysed in its own file)")
    return PhysioStudy(recordings, phases, [Path(f) for f in files], notes)
