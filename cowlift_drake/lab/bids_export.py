"""``cowlift export-bids``: a study's lab sessions as one EEG-BIDS dataset (BIDS 1.10).

Inputs: the participants' session folders (``<out>/<participant>/`` of ``cowlift session``) and
the XDF recordings of their sessions (matched to a folder by the ``participant`` of the
recording's ``session_start`` marker). The recordings are read exactly as ``cowlift analyze
physio --xdf`` reads them (:func:`cowlift_drake.analysis.xdf.load_xdf_study`: clock offsets,
dejittering, the cut at gaps), so the dataset holds the signals the analysis sees. Each EEG
segment (a continuous stretch between gaps, usually the whole session) becomes one run::

    BIDS_ROOT/
      dataset_description.json  README  participants.tsv  participants.json
      sub-<p>/sub-<p>_sessions.tsv                      (mode order, seed)
      sub-<p>/ses-01/sub-<p>_ses-01_scans.tsv
      sub-<p>/ses-01/eeg/sub-<p>_ses-01_task-cowl_run-<k>_eeg.vhdr|.eeg|.vmrk|.json
                        ..._channels.tsv  ..._events.tsv  ..._events.json
                        ..._recording-eda_physio.tsv.gz|.json
                        ..._recording-robot_physio.tsv.gz|.json
      sub-<p>/ses-01/beh/sub-<p>_ses-01_task-questionnaire_beh.tsv|.json

- EEG: BrainVision (``pybv``), float32 samples in µV with resolution 1 (the LSL streams'
  float32 values are stored exactly), the sidecars by ``mne-bids``; ``SamplingFrequency`` is
  the stream's effective rate f_s [Hz] (from its time stamps), and ``RecordingClockStart_s`` the
  LSL time t₀ [s] of the run's first sample (sample k at t₀ + k/f_s).
- Events: every marker of the session as a row, ``onset`` = t_marker − t₀ [s]; the analysis's
  phases (rest baseline, transports) with ``duration`` = t_end − t_start [s], ``trial_type``
  ``rest`` or ``transport`` and their ``mode``/``trial``; the other markers (faults, protective
  stops, mode and questionnaire boundaries) with ``duration`` 0.
- Physiological recordings (EDA, the robot stream): ``_physio.tsv.gz`` without header, the
  sidecar's ``SamplingFrequency`` [Hz], ``StartTime`` = t_first − t₀ [s], ``Columns``. The
  robot streams only during transports, one sample per scaling period of controller time (its
  nominal 100 Hz, faster than real time in a dry run): its first column ``time_s`` is each
  sample's LSL stamp − t₀ [s].
"""

from __future__ import annotations

import csv
import gzip
import io
import json
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cowlift_drake.analysis.recording import Recording, parse_unit
from cowlift_drake.analysis.xdf.reader import XdfStreams, load_xdf_study
from cowlift_drake.errors import CowliftError
from cowlift_drake.lab.markers import KINDS, MarkerError, parse_marker
from cowlift_drake.modes import mode_label

TASK = "cowl"
SESSION = "01"
BIDS_VERSION = "1.10.0"
LABEL = re.compile(r"[A-Za-z0-9]+")
EVENT_COLUMNS = ("onset", "duration", "trial_type", "mode", "trial", "marker")
PHASE_TYPES = ("rest", "transport")
ROBOT_TYPE = "Robot"


README = """\
# cowlift_drake collaborative transport study

Each participant carried a cowl lip together with a FANUC CRX-25iA robot whose speed is scaled
by the partner's force, in four modes (DMP, BiTRRT, and both with velocity scaling), after a
seated rest baseline. Recorded: EEG (BrainVision, µV), EDA (recording-eda physio, µS), the
robot's state (recording-robot physio: speed override σ, force sigmoid ρ, TCP speed, path
progress), the session's markers (events.tsv: phases, faults, protective stops) and the
questionnaires (beh/). The mode order of each participant is in participants.tsv and
sub-*/sub-*_sessions.tsv.

Exported by `cowlift export-bids` (cowlift_drake, docs/session.md, "Sharing the data") from the
session folders of `cowlift session` and their XDF recordings.
"""


class BidsExportError(CowliftError):
    """A session folder, a recording or the output folder is refused."""


@dataclass
class ExportSummary:
    """What :func:`export_bids` wrote."""

    root: Path
    participants: list[str] = field(default_factory=list)
    files: list[Path] = field(default_factory=list)


def _import(name: str):
    # optional extra 'lab': imported where used so that the rest of the package loads without it
    try:
        return __import__(name)
    except ImportError:
        raise BidsExportError(f"export-bids needs the optional extra 'lab' (pip install "
                              f"'cowlift-drake[lab]', which installs {name})") from None


def _session_info(folder: Path) -> dict:
    path = folder / "session.json"
    try:
        info = json.loads(path.read_text(encoding="utf-8"))
    except OSError:
        raise BidsExportError(f"{folder}: not a session folder (no readable session.json)"
                              ) from None
    except json.JSONDecodeError as exc:
        raise BidsExportError(f"{path}: not valid JSON ({exc.msg}, line {exc.lineno})"
                              ) from None
    for key in ("participant", "order", "seed"):
        if key not in info:
            raise BidsExportError(f"{path}: {key}: missing (expected the session's record)")
    if not LABEL.fullmatch(str(info["participant"])):
        raise BidsExportError(f"{path}: participant: {info['participant']!r} is not a BIDS "
                              "label (expected letters and digits only)")
    return info


def _write_json(path: Path, data: dict, files: list[Path]) -> None:
    path.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    files.append(path)


def _write_tsv(path: Path, header: Sequence[str] | None, rows, files: list[Path]) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, delimiter="\t", lineterminator="\n")
    if header is not None:
        w.writerow(header)
    w.writerows(rows)
    if path.suffix == ".gz":
        with open(path, "wb") as raw, gzip.GzipFile(filename="", mode="wb", fileobj=raw,
                                                    mtime=0) as f:   # no name, no time
            f.write(buf.getvalue().encode("utf-8"))
    else:
        path.write_text(buf.getvalue(), encoding="utf-8")
    files.append(path)


def _num(x: float) -> str:
    """A float as the shortest text that reads back to the same double (``repr``)."""
    return repr(float(x))


def _xdf_extras(path: Path, options: XdfStreams, robot_stream: str | None):
    """(markers [(t, text)], robot stream dict or None) of one XDF file, read with the
    analysis's pyxdf options."""
    pyxdf = _import("pyxdf")
    streams, _ = pyxdf.load_xdf(
        str(path), synchronize_clocks=options.synchronize_clocks,
        dejitter_timestamps=options.dejitter_timestamps,
        jitter_break_threshold_seconds=options.jitter_break_threshold_s,
        jitter_break_threshold_samples=options.jitter_break_threshold_samples)

    def info(s, key):
        return s["info"][key][0] if s["info"].get(key) else ""

    markers, robot = [], None
    for s in streams:
        kind, name = info(s, "type"), info(s, "name")
        if (options.marker_stream and name == options.marker_stream) or (
                not options.marker_stream and kind == "Markers"):
            markers += [(float(t), str(v[0])) for t, v in zip(s["time_stamps"],
                                                              s["time_series"], strict=True)]
        if (robot_stream and name == robot_stream) or (not robot_stream and kind == ROBOT_TYPE):
            robot = s
    return markers, robot


def _robot_columns(stream: dict) -> list[str]:
    try:
        chans = stream["info"]["desc"][0]["channels"][0]["channel"]
        return [c["label"][0] for c in chans]
    except (KeyError, IndexError, TypeError):
        n = np.asarray(stream["time_series"]).shape[1]
        return [f"ch{k + 1}" for k in range(n)]


def _write_eeg(eeg: Recording, bids_path, files: list[Path]) -> None:
    mne = _import("mne")
    pybv = _import("pybv")
    mne_bids = _import("mne_bids")
    names = list(eeg.channels)
    data_uv = np.vstack([eeg.channel_in(n, "voltage") for n in names])
    info = mne.create_info(names, eeg.sampling_rate_hz, "eeg")
    info["line_freq"] = 50.0
    raw = mne.io.RawArray(data_uv * 1e-6, info, verbose="error")
    mne_bids.write_raw_bids(raw, bids_path, format="BrainVision", allow_preload=True,
                            overwrite=True, verbose="error")
    # mne-bids stores data_V·1e6/0.1 as float32 (pybv's default resolution 0.1 µV), which
    # rounds; the files are written again with resolution 1 µV: the streams' float32 µV values
    # exactly (pybv takes volts; x·1e-6·1e6 is within an ulp of x in float64)
    vhdr = bids_path.copy().update(suffix="eeg", extension=".vhdr").fpath
    pybv.write_brainvision(data=data_uv * 1e-6, sfreq=eeg.sampling_rate_hz, ch_names=names,
                           fname_base=vhdr.stem, folder_out=vhdr.parent, unit="µV",
                           resolution=1.0, fmt="binary_float32", overwrite=True)
    for suffix, ext in (("eeg", ".vhdr"), ("eeg", ".eeg"), ("eeg", ".vmrk"),
                        ("channels", ".tsv")):
        files.append(bids_path.copy().update(suffix=suffix, extension=ext).fpath)
    side = bids_path.copy().update(suffix="eeg", extension=".json").fpath
    meta = json.loads(side.read_text(encoding="utf-8"))
    meta.update({
        "TaskName": TASK,
        "TaskDescription": "Collaborative transport of a cowl lip with a robot (CRX-25iA): a "
                           "seated rest baseline, then transports in the participant's mode "
                           "order.",
        "SamplingFrequency": eeg.sampling_rate_hz,   # the effective rate, not the vhdr's µs
        "EEGReference": "n/a",
        "PowerLineFrequency": 50,
        "SoftwareFilters": "n/a",
        "MISCChannelCount": 0,
        "RecordingClockStart_s": eeg.start_s,
    })
    side.write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    files.append(side)


def _events(phases, markers: list[tuple[float, str]], t0: float, t1: float) -> list[list[str]]:
    rows = []
    for p in phases:
        kind = "rest" if p.is_rest else "transport"
        rows.append((p.start_s, [_num(p.start_s - t0), _num(p.end_s - p.start_s), kind, p.mode,
                                 str(p.trial), f"{kind}_start"]))
    for t, text in markers:
        if not t0 <= t < t1:
            continue
        try:
            m = parse_marker(text, t)
        except MarkerError:
            m = None
        kind = m.kind if m is not None else "marker"
        if kind in ("rest_start", "rest_end", "transport_start", "transport_end"):
            continue   # the phases' rows carry them
        mode = mode_label(m.fields.get("mode", "n/a")) if m is not None else "n/a"
        trial = m.fields.get("trial", "n/a") if m is not None else "n/a"
        rows.append((t, [_num(t - t0), "0.0", kind, mode, trial, text.replace("\t", " ")]))
    rows.sort(key=lambda r: r[0])
    return [r for _, r in rows]


#: The physiological recordings' columns (the robot stream: cowlift_drake/systems/robot_stream.py).
COLUMN_DESCRIPTIONS = {
    "EDA": "Skin conductance",
    "time_s": "The sample's LSL time stamp from the run's first EEG sample",
    "sigma": "Speed override σ applied by the controller (0 = hold, 1 = the plan's timing)",
    "rho": "The partner's force projected on the path tangent, through the sigmoid (ρ)",
    "tcp_speed": "Speed of the tool centre point [m/s]",
    "progress": "Path progress s (0 = pick, 1 = place)",
}

EVENTS_JSON = {
    "onset": {"Description": "Time of the marker from the run's first EEG sample",
              "Units": "s"},
    "duration": {"Description": "Length of the phase (rest baseline, transport); 0 for a "
                                "point marker", "Units": "s"},
    "trial_type": {"Description": "Phase (rest, transport) or marker kind "
                                  "(cowlift_drake/lab/markers.py, docs/session.md)",
                   "Levels": {**{k: f"marker {k}" for k in KINDS if k not in (
                       "rest_start", "rest_end", "transport_start", "transport_end")},
                              "rest": "the seated rest baseline (rest_start to rest_end)",
                              "transport": "one transport (transport_start to transport_end)",
                              "marker": "a marker outside the grammar"}},
    "mode": {"Description": "Transport mode (DMP, BiTRRT, DMP_V, BiTRRT_V; rest)"},
    "trial": {"Description": "Transport number within the mode (1-based)"},
    "marker": {"Description": "The marker string as streamed over LSL"},
}


def _write_physio(rec_rows: np.ndarray, rate_hz: float, start_s: float, columns: list[str],
                  units: list[str], base: Path, label: str, files: list[Path]) -> None:
    stem = f"{base.name}_recording-{label}_physio"
    rows = ([_num(v) for v in row] for row in rec_rows)
    _write_tsv(base.parent / f"{stem}.tsv.gz", None, rows, files)
    meta = {"TaskName": TASK, "SamplingFrequency": rate_hz, "StartTime": start_s,
            "Columns": columns, "PhysioType": "generic"}
    for c, u in zip(columns, units, strict=True):
        meta[c] = {"Description": COLUMN_DESCRIPTIONS.get(c, f"channel {c} of the LSL stream")}
        if u:
            meta[c]["Units"] = u
    _write_json(base.parent / f"{stem}.json", meta, files)


def _questionnaires(folder: Path) -> list[list[str]]:
    rows = []
    for path in sorted(folder.glob("steps/*/questionnaire.csv")):
        with open(path, newline="", encoding="utf-8") as f:
            for r in csv.DictReader(f):
                rows.append([r["mode"], r["item"], r["response"] or "n/a"])
    return rows


def export_bids(sessions: Sequence[Path | str], xdf_files: Sequence[Path | str], root: Path | str,
                options: XdfStreams | None = None, robot_stream: str | None = None,
                progress: Callable[[str], None] | None = None) -> ExportSummary:
    """Write the BIDS dataset of ``sessions`` (participant folders) with the signals of
    ``xdf_files`` into ``root`` (module docstring). ``robot_stream``: the robot stream's name
    (default: the stream of type ``Robot``).

    Raises:
        BidsExportError / AnalysisError: not a session folder, a participant without recording
            or a recording without session folder, a participant id that is not a BIDS label,
            ``root`` not empty and not a BIDS dataset, a missing optional extra.
    """
    options = options or XdfStreams()
    say = progress or (lambda _text: None)
    root = Path(root)
    if root.exists() and any(root.iterdir()) and not (root / "dataset_description.json"
                                                      ).is_file():
        raise BidsExportError(f"--out {root}: not empty and not a BIDS dataset (no "
                              "dataset_description.json); give a new folder")
    mne_bids = _import("mne_bids")
    infos = {}
    for folder in map(Path, sessions):
        info = _session_info(folder)
        if info["participant"] in infos:
            raise BidsExportError(f"{folder}: participant {info['participant']} given twice")
        infos[info["participant"]] = (folder, info)
    if not xdf_files:
        raise BidsExportError("export-bids: no recording given (--xdf FILE...)")
    study = load_xdf_study(xdf_files, options, ("eda", "eeg"))
    for subject in study.recordings:
        if subject not in infos:
            raise BidsExportError(f"participant {subject} of the recordings has no session "
                                  f"folder among {', '.join(str(f) for f, _ in infos.values())}")
    extras = [_xdf_extras(Path(f), options, robot_stream) for f in xdf_files]
    markers = sorted(m for ms, _ in extras for m in ms)
    robots = [r for _, r in extras if r is not None]
    summary = ExportSummary(root)
    files = summary.files
    root.mkdir(parents=True, exist_ok=True)
    participants = []
    for subject, (folder, info) in sorted(infos.items()):
        recs = study.recordings.get(subject)
        if not recs:
            raise BidsExportError(f"{folder}: participant {subject} has no recording among "
                                  "the --xdf files (matched by the session_start marker)")
        eegs = sorted((r for r in recs if any(is_eeg_channel(r, c) for c in r.channels)),
                      key=lambda r: r.start_s)
        edas = [r for r in recs if r not in eegs]
        say(f"sub-{subject}: {len(eegs)} run(s)")
        for k, eeg in enumerate(eegs, start=1):
            t0, t1 = eeg.start_s, eeg.end_s
            bp = mne_bids.BIDSPath(subject=subject, session=SESSION, task=TASK, run=k,
                                   datatype="eeg", root=root)
            _write_eeg(eeg, bp, files)
            phases = [p for p in study.phases if p.subject == subject and t0 <= p.start_s < t1]
            ev = bp.copy().update(suffix="events", extension=".tsv").fpath
            _write_tsv(ev, EVENT_COLUMNS, _events(phases, markers, t0, t1), files)
            _write_json(ev.with_suffix(".json"), EVENTS_JSON, files)
            base = bp.directory / f"sub-{subject}_ses-{SESSION}_task-{TASK}_run-{k}"
            for eda in edas:
                if t0 - 1.0 <= eda.start_s < t1:
                    names = list(eda.channels)
                    data = np.column_stack([eda.channel_in(n, "conductance") for n in names])
                    _write_physio(data, eda.sampling_rate_hz, eda.start_s - t0, names,
                                  ["uS"] * len(names), base, "eda", files)
            for robot in robots:
                stamps = np.asarray(robot["time_stamps"], dtype=float)
                inside = (stamps >= t0) & (stamps < t1)
                if inside.sum() < 2:
                    continue
                values = np.asarray(robot["time_series"], dtype=float)[inside]
                rate = float(robot["info"]["nominal_srate"][0])
                cols = ["time_s", *_robot_columns(robot)]
                rows = np.column_stack([stamps[inside] - t0, values])
                _write_physio(rows, rate, float(stamps[inside][0]) - t0, cols,
                              ["s"] + [""] * (len(cols) - 1), base, "robot", files)
        _write_beh(root, subject, folder, files)
        _write_tsv(root / f"sub-{subject}" / f"sub-{subject}_sessions.tsv",
                   ("session_id", "mode_order", "seed"),
                   [[f"ses-{SESSION}", ",".join(info["order"]), str(info["seed"])]], files)
        participants.append([f"sub-{subject}", ",".join(info["order"]), str(info["seed"])])
        summary.participants.append(subject)
    _write_tsv(root / "participants.tsv", ("participant_id", "mode_order", "seed"),
               _merged_participants(root / "participants.tsv", participants), files)
    _write_json(root / "participants.json", {
        "participant_id": {"Description": "BIDS label of the participant (cowlift session "
                                          "--participant)"},
        "mode_order": {"Description": "The participant's mode order, drawn from (seed, "
                                      "participant) by cowlift session"},
        "seed": {"Description": "The session file's seed of the mode order"}}, files)
    _write_json(root / "sessions.json", {
        "mode_order": {"Description": "The participant's mode order in this session"},
        "seed": {"Description": "The session file's seed of the mode order"}}, files)
    _write_json(root / "dataset_description.json", {
        "Name": "cowlift_drake collaborative transport study",
        "BIDSVersion": BIDS_VERSION, "DatasetType": "raw",
        "GeneratedBy": [{"Name": "cowlift_drake", "Description": "cowlift export-bids"}],
        "Authors": ["n/a"]}, files)
    readme = root / "README"
    readme.write_text(README, encoding="utf-8")
    files.append(readme)
    say(f"wrote {root} ({len(summary.participants)} participant(s))")
    return summary


def _merged_participants(path: Path, rows: list[list[str]]) -> list[list[str]]:
    """``rows`` and the rows of an earlier export's ``participants.tsv`` for participants not
    exported now (a dataset grows participant by participant), sorted by id."""
    by_id = {}
    if path.is_file():
        with open(path, newline="", encoding="utf-8") as f:
            for r in csv.DictReader(f, delimiter="\t"):
                by_id[r["participant_id"]] = [r["participant_id"], r.get("mode_order", "n/a"),
                                              r.get("seed", "n/a")]
    by_id.update({r[0]: r for r in rows})
    return [by_id[k] for k in sorted(by_id)]


def is_eeg_channel(rec: Recording, channel: str) -> bool:
    """Whether ``channel`` of ``rec`` is an EEG channel (a voltage unit, or unitless µV)."""

    unit = rec.units.get(channel)
    if unit is None:
        return False
    parsed = parse_unit(unit)
    return parsed is not None and parsed[0] == "voltage"


def _write_beh(root: Path, subject: str, folder: Path, files: list[Path]) -> None:
    rows = _questionnaires(folder)
    if not rows:
        return
    beh = root / f"sub-{subject}" / f"ses-{SESSION}" / "beh"
    beh.mkdir(parents=True, exist_ok=True)
    stem = f"sub-{subject}_ses-{SESSION}_task-questionnaire_beh"
    _write_tsv(beh / f"{stem}.tsv", ("mode", "item", "response"), rows, files)
    _write_json(beh / f"{stem}.json", {
        "TaskName": "questionnaire",
        "TaskDescription": "After each mode: 13 Likert items (Hoffman 2019 scales) and the "
                           "velocity item; after all modes: the ranking of the modes",
        "mode": {"Description": "The mode the answer is about (ranking: all modes)"},
        "item": {"Description": "Questionnaire item (cowlift_drake/analysis/questionnaire.py)"},
        "response": {"Description": "Likert 1-7, the velocity item, or a rank (1 = most "
                                    "preferred)"}}, files)

