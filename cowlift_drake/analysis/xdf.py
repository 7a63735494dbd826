"""Physiological recordings and phases straight from XDF files (LabRecorder, ``cowlift
record-lsl``): ``cowlift analyze physio --xdf FILE...``.

One XDF file per participant holds the EEG stream, the EDA stream and the session's marker stream
(:mod:`cowlift_drake.markers`), all on one clock. Loading (pyxdf ``load_xdf``):

- clock synchronisation (``synchronize_clocks``): pyxdf fits every stream's ClockOffset
  measurements and adds the offset to its stamps, bringing all streams to the recorder's clock;
- dejittering (``dejitter_timestamps``): pyxdf replaces a regular stream's stamps by a linear fit
  ``t_k = t_0 + k / f_eff`` (within segments between gaps).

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

Phases come from the markers (:func:`cowlift_drake.markers.pair_phases`): ``rest_start``/
``rest_end`` the rest baseline, ``transport_start``/``transport_end`` with ``mode`` and ``trial``
a transport; the subject is the ``participant`` of ``session_start`` (or the file's stem).
A phase left open when the session restarted (``session_start`` again: it was interrupted during
that phase and resumed) is left out, and said so in :attr:`PhysioStudy.notes
<cowlift_drake.analysis.physio.PhysioStudy.notes>` (the resumed session ran it again: that run
is analysed). A marker without its pair, a phase outside a stream (or across one of its gaps) or
a missing stream is a one-line :class:`~cowlift_drake.errors.AnalysisError` naming the file and
the stream.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cowlift_drake.analysis.modes import REST
from cowlift_drake.analysis.phases import Phase
from cowlift_drake.analysis.physio import PhysioStudy
from cowlift_drake.analysis.recording import Recording, sampling_rate_from_time
from cowlift_drake.errors import AnalysisError
from cowlift_drake.markers import MarkerError, pair_phases, parse_marker
from cowlift_drake.modes import MODE_NAMES, mode_label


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


def _load(path: Path, options: XdfStreams):
    try:
        import pyxdf
    except ImportError:
        raise AnalysisError(f"{path}: reading XDF needs the optional extra 'lab' (pip install "
                            "'cowlift-drake[lab]', which installs pyxdf)") from None
    if not path.is_file():
        raise AnalysisError(f"{path}: file not found")
    try:
        streams, _ = pyxdf.load_xdf(
            str(path), synchronize_clocks=options.synchronize_clocks,
            dejitter_timestamps=options.dejitter_timestamps,
            jitter_break_threshold_seconds=options.jitter_break_threshold_s,
            jitter_break_threshold_samples=options.jitter_break_threshold_samples)
    except Exception as exc:   # pyxdf raises plain Exceptions for unreadable files
        raise AnalysisError(f"{path}: not a readable XDF file ({exc})") from None
    return streams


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
    (steps > ``gap_s``; module docstring), in time order (channels by label, units kept). One
    recording when the stream has no gap; with gaps, each gap is described in ``notes``.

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
        rate = sampling_rate_from_time(label, stamps[i0:i1])
        channels = {lab: np.ascontiguousarray(data[i0:i1, j]) for j, lab in enumerate(labels)}
        recordings.append(Recording(label, rate, float(stamps[i0]), channels, units))
    if notes is not None:
        for i in cuts:
            notes.append(f"{where}: no samples for {stamps[i] - stamps[i - 1]:.2f} s, from "
                         f"{stamps[i - 1]:.3f} s to {stamps[i]:.3f} s (the stream stopped and "
                         "started again); the segments on either side are analysed separately")
    return recordings


def marker_phases(path: Path, stream: dict, notes: list[str] | None = None) -> list[Phase]:
    """The rest and transport phases of a marker stream (module docstring); every phase left
    out because the session restarted during it is described in ``notes``."""
    name = _info(stream, "name")
    where = f"{path}, stream {name!r}"
    interrupted = []
    try:
        markers = [parse_marker(str(sample[0]), t)
                   for sample, t in zip(stream["time_series"], stream["time_stamps"],
                                        strict=True)]
        marked = pair_phases(markers, where, interrupted)
    except MarkerError as exc:
        raise AnalysisError(str(exc) if str(exc).startswith(where) else f"{where}: {exc}"
                            ) from None
    for p in interrupted if notes is not None else ():
        what = "rest" if p.kind == "rest" else f"transport {p.mode} trial {p.trial}"
        again = [q for q in marked if (q.participant, q.kind, q.mode, q.trial)
                 == (p.participant, p.kind, p.mode, p.trial)]
        then = (f"its run at {again[0].start_s:.3f} s is analysed" if again else
                "it was not run again in this recording")
        notes.append(f"{where}: participant {p.participant or path.stem}, {what} started at "
                     f"{p.start_s:.3f} s was interrupted (the session restarted at "
                     f"{p.end_s:.3f} s): left out; {then}")
    phases = []
    for p in marked:
        if p.kind == "rest":
            mode = REST
        elif p.mode in MODE_NAMES:
            mode = mode_label(p.mode)
        else:
            raise AnalysisError(f"{where}: transport mode {p.mode!r} is not one of "
                                f"{', '.join(MODE_NAMES)}")
        phases.append(Phase(p.participant or path.stem, mode, p.trial, p.start_s, p.end_s,
                            f"{where}, {p.kind} markers at {p.start_s:.6f} s"))
    if not phases:
        raise AnalysisError(f"{where}: no rest or transport phases in the markers")
    return phases


def load_xdf_study(files: Sequence[Path | str], options: XdfStreams | None = None,
                   signals: Sequence[str] = ("eda", "eeg")) -> PhysioStudy:
    """A :class:`~cowlift_drake.analysis.physio.PhysioStudy` from XDF files (one participant
    each): the EEG and EDA streams as recordings, the phases from the markers.

    Raises:
        AnalysisError: unreadable file, missing or ambiguous stream, unpaired marker, a
            participant in two files.
    """
    options = options or XdfStreams()
    recordings: dict[str, list[Recording]] = {}
    phases: list[Phase] = []
    notes: list[str] = []
    seen: dict[str, Path] = {}
    gap_s = options.jitter_break_threshold_s
    for path in (Path(f) for f in files):
        streams = _load(path, options)
        marks = _find(path, streams, options.marker_stream, "Markers", "the session markers")
        these = marker_phases(path, marks, notes)
        for subject in sorted({p.subject for p in these}):
            if subject in seen:
                raise AnalysisError(f"{path}: participant {subject} is also in {seen[subject]}")
            seen[subject] = path
        recs = []
        if "eeg" in signals:
            recs += stream_recordings(path, _find(path, streams, options.eeg_stream, "EEG",
                                                  "the EEG"), gap_s, notes)
        if "eda" in signals:
            recs += stream_recordings(path, _find(path, streams, options.eda_stream, "EDA",
                                                  "the EDA"), gap_s, notes)
        for subject in {p.subject for p in these}:
            recordings[subject] = list(recs)
        phases.extend(these)
    return PhysioStudy(recordings, phases, [Path(f) for f in files], notes)
