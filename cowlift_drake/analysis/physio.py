"""Physiological study pipeline: recordings + phases → SCL and θ/α index per phase and mode.

A study folder holds ``recordings.csv`` (``subject,path[,rate_hz]``: each subject's recording
files, paths relative to the folder, with the sampling rate the device was set to, if known) and
``phases.csv`` (see :mod:`cowlift_drake.analysis.phases`). The channels are looked up by name in a
subject's recordings: ``EDA`` [µS] and ``F3, F4, P3, P4`` [µV] by default.

Per phase: SCL = mean cleaned EDA (:mod:`~cowlift_drake.analysis.eda`); θ/α index from the
filtered EEG (:mod:`~cowlift_drake.analysis.eeg`). Signals are cleaned/filtered over the whole
recording, then cut into phases. Per subject and mode the trials are averaged, giving the
:class:`~cowlift_drake.analysis.stats.SubjectModeTable` that is min-max normalised per subject and
tested between modes.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cowlift_drake.analysis import eda, eeg
from cowlift_drake.analysis._csv import parse_float, read_table
from cowlift_drake.analysis.modes import MODES
from cowlift_drake.analysis.options import SIGNALS
from cowlift_drake.analysis.phases import Phase, read_phases
from cowlift_drake.analysis.recording import Recording, read_recordings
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
    recs = study.recordings.get(subject, [])
    hits = [r for r in recs if r.has(channel)]
    if not hits:
        files = ", ".join(sorted({str(r.path) for r in recs})) or "none"
        raise AnalysisError(f"subject {subject}: missing channel '{channel}' (files: {files})")
    if len(hits) > 1:
        files = ", ".join(str(r.path) for r in hits)
        raise AnalysisError(f"subject {subject}: channel '{channel}' is in several files: {files}")
    return hits[0]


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
            rec = find_channel(study, subject, config.eda_channel)
            raw = rec.channel_in(config.eda_channel, "conductance")  # µS
            with _context(f"subject {subject}, {rec.path}, channel {config.eda_channel}"):
                x = eda.clean_eda(raw, rec.sampling_rate_hz, config.eda_lowpass_hz,
                                  window_s=config.eda_smoothing_s)
            cleaned[subject] = (rec.time_s, raw, x)
            for p in phases:
                with _context(f"{p.label} ({p.source})"):
                    scl[p] = eda.skin_conductance_level(x, rec.sample_range(p.start_s, p.end_s))
        if "eeg" in config.signals:
            filtered: dict[str, tuple[Recording, np.ndarray]] = {}
            for role, name in zip(eeg.INDEX_CHANNELS, config.eeg_channels, strict=True):
                rec = find_channel(study, subject, name)
                samples = rec.channel_in(name, "voltage")  # µV
                with _context(f"subject {subject}, {rec.path}, channel {name}"):
                    filtered[role] = (rec, eeg.filter_eeg(samples, rec.sampling_rate_hz))
            rates = {rec.sampling_rate_hz for rec, _ in filtered.values()}
            if len(rates) > 1:
                raise AnalysisError(
                    f"subject {subject}: EEG channels {', '.join(config.eeg_channels)} have "
                    f"different sampling rates {sorted(rates)} Hz"
                )
            fs = rates.pop()
            for p in phases:
                with _context(f"{p.label} ({p.source})"):
                    segments = {role: y[rec.sample_range(p.start_s, p.end_s)]
                                for role, (rec, y) in filtered.items()}
                    bands[p] = eeg.band_powers(segments, fs, config.welch_window_s,
                                               config.welch_overlap)
        for p in phases:
            b = bands.get(p)
            results.append(PhaseResult(p, scl.get(p, math.nan),
                                       eeg.theta_alpha_from_band_powers(b) if b else None, b))
    return PhysioResults(results, config, cleaned)


@contextmanager
def _context(context: str) -> Iterator[None]:
    """Prefix the message of an AnalysisError raised inside with ``context``."""
    try:
        yield
    except AnalysisError as exc:
        raise AnalysisError(f"{context}: {exc}") from None
