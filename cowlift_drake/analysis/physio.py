"""Physiological study pipeline: recordings + phases → SCL and θ/α index per phase and mode.

A study folder holds ``recordings.csv`` (``subject,path[,rate_hz]``: each subject's recording
files, paths relative to the folder, with the sampling rate the device was set to, if known) and
``phases.csv`` (see :mod:`cowlift_drake.analysis.phases`). The channels are looked up by name in a
subject's recordings: ``EDA`` [µS] and ``F3, F4, P3, P4`` [µV] by default. A channel may be in
several recordings of a subject if they do not overlap in time (the runs of a session that was
interrupted and resumed, or the segments of an XDF stream between its gaps): each phase is
analysed in the one that contains it.

Per phase: SCL = mean cleaned EDA (:mod:`~cowlift_drake.analysis.signals.eda`); θ/α index from the
filtered EEG (:mod:`~cowlift_drake.analysis.signals.eeg`). Signals are cleaned/filtered over the whole
recording, then cut into phases. Per subject and mode the trials are averaged, giving the
:class:`~cowlift_drake.analysis.stats.SubjectModeTable` that is min-max normalised per subject and
tested between modes.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cowlift_drake.analysis._csv import parse_float, read_table
from cowlift_drake.analysis.modes import MODES
from cowlift_drake.analysis.options import SIGNALS
from cowlift_drake.analysis.phases import Phase, read_phases
from cowlift_drake.analysis.recording import Recording, read_recordings
from cowlift_drake.analysis.signals import eda, eeg
from cowlift_drake.analysis.stats import SubjectModeTable
from cowlift_drake.errors import AnalysisError

RECORDINGS_FILE = "recordings.csv"
PHASES_FILE = "phases.csv"
#: Allowed relative mismatch between the declared and the measured sampling rate.
RATE_TOLERANCE = 0.005


@dataclass(frozen=True)
class PhysioConfig:
    """Channel names and method parameters (defaults as in the paper, see docs/analysis.md)."""

    signals: tuple[str, ...] = SIGNALS
    eda_channel: str = "EDA"
    eeg_channels: tuple[str, str, str, str] = eeg.INDEX_CHANNELS
    eda_lowpass_hz: float = eda.EDA_LOWPASS_HZ
    eda_smoothing_s: float = eda.EDA_SMOOTHING_S
    welch_window_s: float = eeg.WELCH_WINDOW_S
    welch_overlap: float = eeg.WELCH_OVERLAP

    def __post_init__(self) -> None:
        unknown = [s for s in self.signals if s not in SIGNALS]
        if unknown or not self.signals:
            raise AnalysisError(f"signals {list(self.signals)}: choose from {', '.join(SIGNALS)}")


@dataclass
class PhysioStudy:
    """Recordings (per subject) and phases of one or more study folders."""

    recordings: dict[str, list[Recording]]
    phases: list[Phase]
    sources: list[Path] = field(default_factory=list)
    #: What the loading left out or cut, one line each (e.g. a phase interrupted by the
    #: session's restart, a gap in a stream); reported with the results.
    notes: list[str] = field(default_factory=list)

    @property
    def subjects(self) -> list[str]:
        """Subjects with phases, sorted."""
        return sorted({p.subject for p in self.phases})


def load_study(folders: Sequence[Path | str]) -> PhysioStudy:
    """Read ``recordings.csv`` and ``phases.csv`` of each folder (subjects must not repeat).

    Raises:
        AnalysisError: missing manifest, unreadable recording, declared rate that does not match the
            time column, subject with phases but no recording (or vice versa), repeated subject.
    """
    recordings: dict[str, list[Recording]] = {}
    phases: list[Phase] = []
    for folder in (Path(f) for f in folders):
        if not folder.is_dir():
            raise AnalysisError(
                f"{folder}: not a study folder (expected a folder with {RECORDINGS_FILE} "
                f"and {PHASES_FILE})"
            )
        manifest = folder / RECORDINGS_FILE
        rows = read_table(manifest, ("subject", "path"), ("rate_hz",))
        local: dict[str, list[Recording]] = {}
        for row in rows:
            subject = row.get("subject")
            where = f"{manifest}, line {row.line}"
            if not subject:
                raise AnalysisError(f"{where}: field 'subject' is empty")
            if subject in recordings:
                raise AnalysisError(f"{where}: subject {subject} already appears in another folder")
            if not row.get("path"):
                raise AnalysisError(f"{where}: subject {subject}: field 'path' is empty")
            path = folder / row.get("path")
            if not path.is_file():
                raise AnalysisError(f"{where}: subject {subject}: recording {path} not found")
            recs = read_recordings(path)
            if row.get("rate_hz"):
                declared = parse_float(manifest, row, "rate_hz")
                for rec in recs:
                    if abs(rec.sampling_rate_hz - declared) > RATE_TOLERANCE * declared:
                        raise AnalysisError(
                            f"{path}: subject {subject}: sampling rate from the time stamps is "
                            f"{rec.sampling_rate_hz:g} Hz but {manifest.name} declares "
                            f"rate_hz = {declared:g}"
                        )
            local.setdefault(subject, []).extend(recs)
        folder_phases = read_phases(folder / PHASES_FILE)
        with_phases = {p.subject for p in folder_phases}
        for subject in sorted(with_phases - set(local)):
            raise AnalysisError(
                f"{folder / PHASES_FILE}: subject {subject} has phases but no recording in "
                f"{manifest}"
            )
        for subject in sorted(set(local) - with_phases):
            raise AnalysisError(
                f"{manifest}: subject {subject} has recordings but no phases in "
                f"{folder / PHASES_FILE}"
            )
        recordings.update(local)
        phases.extend(folder_phases)
    return PhysioStudy(recordings, phases, [Path(f) for f in folders])


def find_channel(study: PhysioStudy, subject: str, channel: str) -> Recording:
    """The recording of ``subject`` that has ``channel``.

    Raises:
        AnalysisError: no or more than one recording of the subject has the channel.
    """
    hits = channel_recordings(study, subject, channel)
    if len(hits) > 1:
        files = ", ".join(str(r.path) for r in hits)
        raise AnalysisError(f"subject {subject}: channel '{channel}' is in several files: {files}")
    return hits[0]


def channel_recordings(study: PhysioStudy, subject: str, channel: str) -> list[Recording]:
    """The recordings of ``subject`` that have ``channel``, in time order; several only if
    they do not overlap (module docstring).

    Raises:
        AnalysisError: no recording has the channel, or two of them overlap in time.
    """
    recs = study.recordings.get(subject, [])
    hits = sorted((r for r in recs if r.has(channel)), key=lambda r: r.start_s)
    if not hits:
        files = ", ".join(sorted({str(r.path) for r in recs})) or "none"
        raise AnalysisError(f"subject {subject}: missing channel '{channel}' (files: {files})")
    for a, b in itertools.pairwise(hits):
        if b.start_s < a.end_s - 0.5 / a.sampling_rate_hz:
            raise AnalysisError(
                f"subject {subject}: channel '{channel}' is in several files that overlap in "
                f"time: {a.path} [{a.start_s:.3f}, {a.end_s:.3f}) s and {b.path} "
                f"[{b.start_s:.3f}, {b.end_s:.3f}) s")
    return hits


def recording_for(recordings: list[Recording], phase: Phase) -> Recording:
    """The recording (of a channel's time-ordered, non-overlapping ``recordings``) that
    contains ``phase``.

    Raises:
        AnalysisError: the phase is outside every recording, or spans the gap between two
            (the message names the files and the gap).
    """
    for rec in recordings:
        tol = 0.5 / rec.sampling_rate_hz
        if rec.start_s - tol <= phase.start_s and phase.end_s <= rec.end_s + tol:
            return rec
    for a, b in itertools.pairwise(recordings):
        if phase.start_s < b.start_s and phase.end_s > a.end_s:
            raise AnalysisError(
                f"interval [{phase.start_s:.3f}, {phase.end_s:.3f}) s spans the gap between "
                f"{a.path} (until {a.end_s:.3f} s) and {b.path} (from {b.start_s:.3f} s)")
    if len(recordings) == 1:   # the recording's own message
        recordings[0].sample_range(phase.start_s, phase.end_s)
    spans = ", ".join(f"{r.path} [{r.start_s:.3f}, {r.end_s:.3f}) s" for r in recordings)
    raise AnalysisError(f"interval [{phase.start_s:.3f}, {phase.end_s:.3f}) s is outside the "
                        f"recordings {spans}")


@dataclass(frozen=True)
class PhaseResult:
    """Indexes of one phase (NaN for a signal that was not analysed)."""

    phase: Phase
    scl_uS: float = math.nan
    theta_alpha: eeg.ThetaAlpha | None = None
    #: θ and α power [µV²] at every index electrode (``eeg.band_powers``), for the scalp maps.
    band_powers: dict[str, dict[str, float]] | None = None

    @property
    def index(self) -> float:
        """θ/α index (NaN without EEG)."""
        return self.theta_alpha.index if self.theta_alpha else math.nan


@dataclass
class PhysioResults:
    """Per-phase results, the cleaned EDA per subject (for the time-series figure), the config."""

    phases: list[PhaseResult]
    config: PhysioConfig
    cleaned_eda: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=dict)
    #: The study's notes (:attr:`PhysioStudy.notes`): what was left out, and why.
    notes: list[str] = field(default_factory=list)

    def per_subject_mode(self, metric: str) -> SubjectModeTable:
        """Mean over trials per subject and transport mode of ``'scl'`` or ``'index'``."""
        getter = {"scl": lambda r: r.scl_uS, "index": lambda r: r.index}[metric]
        name = {"scl": "SCL [µS]", "index": "θ/α index"}[metric]
        sums: dict[str, dict[str, list[float]]] = {}
        for r in self.phases:
            if r.phase.is_rest:
                continue
            sums.setdefault(r.phase.subject, {}).setdefault(r.phase.mode, []).append(getter(r))
        data = {s: {m: float(np.mean(v)) for m, v in by_mode.items()} for s, by_mode in sums.items()}
        return SubjectModeTable.from_mapping(name, data, MODES)

    def rest_value(self, subject: str, metric: str) -> float:
        """Mean over the subject's rest phases (NaN if none)."""
        values = [
            (r.scl_uS if metric == "scl" else r.index)
            for r in self.phases if r.phase.subject == subject and r.phase.is_rest
        ]
        return float(np.mean(values)) if values else math.nan


def analyze_physio(study: PhysioStudy, config: PhysioConfig | None = None) -> PhysioResults:
    """Compute SCL and/or the θ/α index of every phase of every subject.

    Raises:
        AnalysisError: missing channel, sampling rate too low, phase outside a recording or
            shorter than a Welch window (messages name subject, phase and file).
    """
    config = config or PhysioConfig()
    by_subject: dict[str, list[Phase]] = {}
    for phase in study.phases:
        by_subject.setdefault(phase.subject, []).append(phase)
    results: list[PhaseResult] = []
    cleaned: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    for subject in sorted(by_subject):
        phases = sorted(by_subject[subject], key=lambda p: p.start_s)
        scl: dict[Phase, float] = {}
        bands: dict[Phase, dict[str, dict[str, float]]] = {}
        if "eda" in config.signals:
            recs = channel_recordings(study, subject, config.eda_channel)
            clean: list[tuple[Recording, np.ndarray, np.ndarray]] = []
            for rec in recs:
                raw = rec.channel_in(config.eda_channel, "conductance")  # µS
                with _context(f"subject {subject}, {rec.path}, channel {config.eda_channel}"):
                    clean.append((rec, raw, eda.clean_eda(
                        raw, rec.sampling_rate_hz, config.eda_lowpass_hz,
                        window_s=config.eda_smoothing_s)))
            cleaned[subject] = _joined(clean)
            by_rec = {id(rec): x for rec, _, x in clean}
            for p in phases:
                with _context(f"{p.label} ({p.source})"):
                    rec = recording_for(recs, p)
                    scl[p] = eda.skin_conductance_level(by_rec[id(rec)],
                                                        rec.sample_range(p.start_s, p.end_s))
        if "eeg" in config.signals:
            filtered: dict[str, list[tuple[Recording, np.ndarray]]] = {}
            for role, name in zip(eeg.INDEX_CHANNELS, config.eeg_channels, strict=True):
                filtered[role] = []
                for rec in channel_recordings(study, subject, name):
                    samples = rec.channel_in(name, "voltage")  # µV
                    with _context(f"subject {subject}, {rec.path}, channel {name}"):
                        filtered[role].append(
                            (rec, eeg.filter_eeg(samples, rec.sampling_rate_hz)))
            rates = {rec.sampling_rate_hz for recs in filtered.values() for rec, _ in recs}
            if max(rates) > min(rates) * (1.0 + RATE_TOLERANCE):
                raise AnalysisError(
                    f"subject {subject}: EEG channels {', '.join(config.eeg_channels)} have "
                    f"different sampling rates {sorted(rates)} Hz"
                )
            for p in phases:
                with _context(f"{p.label} ({p.source})"):
                    segments, fs = {}, math.nan
                    for role, pairs in filtered.items():
                        rec = recording_for([r for r, _ in pairs], p)
                        y = next(y for r, y in pairs if r is rec)
                        segments[role] = y[rec.sample_range(p.start_s, p.end_s)]
                        fs = rec.sampling_rate_hz
                    bands[p] = eeg.band_powers(segments, fs, config.welch_window_s,
                                               config.welch_overlap)
        for p in phases:
            b = bands.get(p)
            results.append(PhaseResult(p, scl.get(p, math.nan),
                                       eeg.theta_alpha_from_band_powers(b) if b else None, b))
    return PhysioResults(results, config, cleaned, list(study.notes))


def _joined(clean: list[tuple[Recording, np.ndarray, np.ndarray]]
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, raw, cleaned) of one channel's recordings end to end, a NaN sample between two (a
    gap in the figure)."""
    if len(clean) == 1:
        rec, raw, x = clean[0]
        return rec.time_s, raw, x
    parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    for k, (rec, raw, x) in enumerate(clean):
        if k:
            parts.append((np.array([rec.start_s]), np.array([np.nan]), np.array([np.nan])))
        parts.append((rec.time_s, raw, x))
    return tuple(np.concatenate([part[i] for part in parts]) for i in range(3))


@contextmanager
def _context(context: str) -> Iterator[None]:
    """Prefix the message of an AnalysisError raised inside with ``context``."""
    try:
        yield
    except AnalysisError as exc:
        raise AnalysisError(f"{context}: {exc}") from None
