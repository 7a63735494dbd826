"""``cowlift analyze physio --bids BIDS_ROOT``: the physiology study of an exported dataset.

Reads what ``cowlift export-bids`` (:mod:`cowlift_drake.lab.bids_export`) wrote, found by its
entities with pybids (``BIDSLayout``): per subject and EEG run the BrainVision EEG (µV), the
``recording-eda`` physiological recording (µS) and the events. The time line is the recording
clock's: the run's first EEG sample at t₀ = ``RecordingClockStart_s`` of the EEG sidecar (0 if
absent), EEG sample k at t₀ + k/f_s with f_s = ``SamplingFrequency``; the EDA's first sample at
t₀ + ``StartTime``; a phase (events with ``trial_type`` ``rest`` or ``transport``) from t₀ +
``onset`` to t₀ + ``onset`` + ``duration``. So the per-phase results equal those of the XDF
files the dataset was exported from (tested).
"""

from __future__ import annotations

import csv
import gzip
import json
from pathlib import Path

import numpy as np

from cowlift_drake.analysis.phases import Phase
from cowlift_drake.analysis.physio import PhysioStudy
from cowlift_drake.analysis.recording import Recording
from cowlift_drake.errors import AnalysisError

PHASE_TYPES = ("rest", "transport")


def _layout(root: Path):
    try:
        import bids  # pybids; optional extra 'lab'
    except ImportError:
        raise AnalysisError(f"{root}: reading BIDS needs the optional extra 'lab' (pip install "
                            "'cowlift-drake[lab]', which installs pybids and mne-bids)") from None
    if not (root / "dataset_description.json").is_file():
        raise AnalysisError(f"{root}: not a BIDS dataset (no dataset_description.json)")
    return bids.BIDSLayout(str(root), validate=False)


def _sidecar(path: Path) -> dict:
    side = Path(str(path).removesuffix(".tsv.gz").removesuffix(path.suffix) + ".json")
    try:
        return json.loads(side.read_text(encoding="utf-8"))
    except OSError:
        raise AnalysisError(f"{path}: no sidecar {side.name}") from None
    except json.JSONDecodeError as exc:
        raise AnalysisError(f"{side}: not valid JSON ({exc.msg}, line {exc.lineno})") from None


def _number(path: Path, meta: dict, key: str, default: float | None = None) -> float:
    value = meta.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise AnalysisError(f"{path}: {key}: expected a number, got {value!r}")
    return float(value)


def _vhdr(path: Path) -> tuple[Path, list[str], np.ndarray]:
    """(data file, channel names, resolutions [µV]) of a BrainVision header with float32
    multiplexed data in µV, as ``export-bids`` writes it."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise AnalysisError(f"{path}: cannot read the BrainVision header ({exc})") from None
    keys = dict(line.split("=", 1) for line in lines if "=" in line and not line.startswith(";"))
    expected = {"DataFormat": "BINARY", "DataOrientation": "MULTIPLEXED",
                "BinaryFormat": "IEEE_FLOAT_32"}
    for key, value in expected.items():
        if keys.get(key) != value:
            raise AnalysisError(f"{path}: {key}: expected {value} (as cowlift export-bids "
                                f"writes), got {keys.get(key)!r}")
    names, res = [], []
    for k in range(1, int(keys.get("NumberOfChannels", "0")) + 1):
        fields = keys.get(f"Ch{k}", "").split(",")
        if len(fields) < 4 or fields[3] not in ("µV", "uV"):
            raise AnalysisError(f"{path}: Ch{k}: expected 'name,ref,resolution,µV'")
        names.append(fields[0].replace("\\1", ","))
        res.append(float(fields[2] or 1.0))
    if not names:
        raise AnalysisError(f"{path}: NumberOfChannels: expected ≥ 1")
    return path.parent / keys["DataFile"], names, np.array(res)


def _read_eeg(path: Path) -> Recording:
    """The run's EEG in µV: the stored float32 values × resolution, in float64 (exact)."""
    meta = _sidecar(path)
    rate = _number(path, meta, "SamplingFrequency")
    t0 = _number(path, meta, "RecordingClockStart_s", 0.0)
    data_file, names, res = _vhdr(path)
    try:
        flat = np.fromfile(data_file, dtype="<f4").astype(float)
    except OSError as exc:
        raise AnalysisError(f"{data_file}: cannot read the EEG data ({exc.strerror})") from None
    if flat.size % len(names):
        raise AnalysisError(f"{data_file}: {flat.size} values are not a multiple of "
                            f"{len(names)} channels")
    data = flat.reshape(-1, len(names)).T * res[:, None]
    channels = {n: np.ascontiguousarray(data[i]) for i, n in enumerate(names)}
    return Recording(path, rate, t0, channels, dict.fromkeys(names, "microvolts"))


def _read_physio(path: Path, t0: float) -> Recording:
    meta = _sidecar(path)
    columns = meta.get("Columns")
    if not isinstance(columns, list) or not columns:
        raise AnalysisError(f"{path}: Columns: expected the list of column names")
    rate = _number(path, meta, "SamplingFrequency")
    start = _number(path, meta, "StartTime", 0.0)
    with gzip.open(path, "rt", encoding="utf-8") as f:
        rows = [line.split("\t") for line in f.read().splitlines() if line]
    try:
        values = np.array(rows, dtype=float)
    except ValueError:
        raise AnalysisError(f"{path}: expected {len(columns)} numeric columns per row") from None
    if values.ndim != 2 or values.shape[1] != len(columns):
        raise AnalysisError(f"{path}: expected {len(columns)} columns ({', '.join(columns)})")
    units = {c: meta[c]["Units"] for c in columns
             if isinstance(meta.get(c), dict) and "Units" in meta[c]}
    return Recording(path, rate, t0 + start,
                     {c: np.ascontiguousarray(values[:, j]) for j, c in enumerate(columns)},
                     units)


def _read_phases(path: Path, subject: str, t0: float) -> list[Phase]:
    phases = []
    with open(path, newline="", encoding="utf-8") as f:
        for n, row in enumerate(csv.DictReader(f, delimiter="\t"), start=2):
            if row.get("trial_type") not in PHASE_TYPES:
                continue
            try:
                onset, duration = float(row["onset"]), float(row["duration"])
                trial = int(row["trial"])
            except (KeyError, TypeError, ValueError):
                raise AnalysisError(f"{path}, line {n}: a {row['trial_type']} row needs numeric "
                                    "onset, duration and trial") from None
            phases.append(Phase(subject, row.get("mode", ""), trial, t0 + onset,
                                t0 + onset + duration, f"{path}, line {n}"))
    return phases


def load_bids_study(root: Path | str, task: str | None = None) -> PhysioStudy:
    """A :class:`~cowlift_drake.analysis.physio.PhysioStudy` from a BIDS dataset written by
    ``cowlift export-bids`` (module docstring): EEG and EDA recordings per subject, the phases
    from the events.

    Raises:
        AnalysisError: not a BIDS dataset, no EEG run, a sidecar without its numbers, a
            physiological file that does not match its ``Columns``.
    """
    root = Path(root)
    layout = _layout(root)
    filters = {"task": task} if task else {}
    eegs = layout.get(suffix="eeg", extension=".vhdr", **filters)
    if not eegs:
        raise AnalysisError(f"{root}: no EEG run (sub-*/ses-*/eeg/*_eeg.vhdr)")
    recordings: dict[str, list[Recording]] = {}
    phases: list[Phase] = []
    for f in eegs:
        ent = f.get_entities()
        eeg = _read_eeg(Path(f.path))
        subject = ent["subject"]
        recordings.setdefault(subject, []).append(eeg)
        same = {k: ent[k] for k in ("subject", "session", "task", "run") if k in ent}
        for physio in layout.get(suffix="physio", extension=".tsv.gz", recording="eda", **same):
            recordings[subject].append(_read_physio(Path(physio.path), eeg.start_s))
        for events in layout.get(suffix="events", extension=".tsv", **same):
            phases += _read_phases(Path(events.path), subject, eeg.start_s)
    return PhysioStudy(recordings, phases, [root])
