"""Physiological recordings: uniformly sampled channels read from CSV (or EDF, optional).

CSV format (see ``docs/analysis.md``): optional ``#`` comment lines, then a header whose first
column is ``time_s`` (seconds, strictly increasing, uniform step) followed by one column per channel
(for example ``EDA`` in µS, ``F3``, ``F4``, ``P3``, ``P4`` in µV). ``*.csv.gz`` is read transparently.
The sampling rate is ``f_s = (n − 1) / (t_{n−1} − t_0)``; every step must be within 5 % of ``1/f_s``.

EDF/EDF+ files are read with pyedflib (the optional extra ``edf``); the time of sample ``k`` is
``k / f_s`` from the file start. Channels with different rates give one :class:`Recording` each.
Each EDF signal keeps its physical unit; :meth:`Recording.channel_in` converts a voltage (``uV``,
``µV``, ``μV``, ``mV``, ``V``, ``nV``; case ignored) to µV and a conductance (``uS``, ``mS``, ``S``,
``nS``, ``umho``, …) to µS, and refuses an unknown unit or one of the wrong quantity. CSV
recordings carry no units: their channels are in µV and µS as documented.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cowlift_drake.analysis._csv import fmt_s, read_lines, split_csv_line
from cowlift_drake.errors import AnalysisError

#: Name of the time column of a CSV recording.
TIME_COLUMN = "time_s"
#: Allowed relative deviation of one time step from the mean step.
STEP_TOLERANCE = 0.05
#: The unit the analysis works in, per physical quantity.
ANALYSIS_UNITS = {"voltage": "µV", "conductance": "µS"}
_UNIT_EXAMPLES = {"voltage": "uV, mV or V", "conductance": "uS, mS or S"}
_UNIT_RE = re.compile(r"(nano|micro|milli|n|u|m)?(volts?|v|siemens|mhos?|s)")
#: Factor from the prefixed unit to the micro unit (µV, µS).
_PREFIX_TO_MICRO = {"": 1e6, "milli": 1e3, "m": 1e3, "micro": 1.0, "u": 1.0, "nano": 1e-3,
                    "n": 1e-3}


def parse_unit(unit: str) -> tuple[str, float] | None:
    """``(quantity, factor to the micro unit)`` of a physical unit, or ``None`` if unknown.

    ``'uV'``, ``'µV'`` (micro sign), ``'μV'`` (Greek mu), ``'UV'`` → ``('voltage', 1)``; ``'mV'`` →
    1e3; ``'V'`` → 1e6; ``'uS'``, ``'µmho'`` → ``('conductance', 1)``; ``'S'`` → 1e6. Case and
    spaces are ignored (``'MV'`` is read as millivolt: no biosignal is in megavolts).
    """
    key = "".join(unit.split()).replace("\u00b5", "u").replace("\u03bc", "u").lower()
    match = _UNIT_RE.fullmatch(key)
    if match is None:
        return None
    quantity = "voltage" if match.group(2).startswith("v") else "conductance"
    return quantity, _PREFIX_TO_MICRO[match.group(1) or ""]


@dataclass(frozen=True)
class Recording:
    """Channels sampled at one rate: sample ``k`` is at ``start_s + k / sampling_rate_hz``.

    Attributes:
        path: file the channels were read from (used in error messages).
        sampling_rate_hz: sampling rate f_s [Hz].
        start_s: time of the first sample [s], in the clock of the phases file.
        channels: channel name → samples (1-D float arrays of equal length), in the file's unit.
        units: channel name → physical unit as written in the file (EDF); a channel without an
            entry (every CSV channel) is in the documented unit (µV, µS).
    """

    path: Path
    sampling_rate_hz: float
    start_s: float
    channels: dict[str, np.ndarray] = field(repr=False)
    units: dict[str, str] = field(default_factory=dict, repr=False)

    @property
    def n_samples(self) -> int:
        """Number of samples per channel."""
        return len(next(iter(self.channels.values())))

    @property
    def end_s(self) -> float:
        """End of the recording [s]: time of the last sample plus one sample period."""
        return self.start_s + self.n_samples / self.sampling_rate_hz

    @property
    def time_s(self) -> np.ndarray:
        """Sample times t_k = start_s + k / f_s [s]."""
        return self.start_s + np.arange(self.n_samples) / self.sampling_rate_hz

    def has(self, name: str) -> bool:
        """Whether the recording has a channel ``name``."""
        return name in self.channels

    def channel(self, name: str) -> np.ndarray:
        """Samples of channel ``name``.

        Raises:
            AnalysisError: no such channel (the message lists the channels present).
        """
        if name not in self.channels:
            raise AnalysisError(
                f"{self.path}: no channel '{name}' (channels: {', '.join(self.channels)})"
            )
        return self.channels[name]

    def channel_in(self, name: str, quantity: str) -> np.ndarray:
        """Samples of channel ``name`` in the analysis unit of ``quantity`` (``'voltage'`` → µV,
        ``'conductance'`` → µS), converted from the file's unit (:func:`parse_unit`).

        Raises:
            AnalysisError: no such channel, or its unit is unknown or not a ``quantity`` unit (the
                message names the file, the signal label and the unit).
        """
        samples = self.channel(name)
        if name not in self.units:
            return samples
        unit = self.units[name]
        parsed = parse_unit(unit)
        if parsed is None or parsed[0] != quantity:
            what = "an unknown unit" if parsed is None else f"a {parsed[0]} unit"
            raise AnalysisError(
                f"{self.path}: signal '{name}': physical unit {unit!r} is {what}; expected a "
                f"{quantity} unit ({_UNIT_EXAMPLES[quantity]}, converted to "
                f"{ANALYSIS_UNITS[quantity]})"
            )
        factor = parsed[1]
        return samples if factor == 1.0 else samples * factor

    def sample_range(self, start_s: float, end_s: float) -> slice:
        """Indices of the samples with ``start_s ≤ t_k < end_s``.

        Raises:
            AnalysisError: the interval is empty or not inside the recording.
        """
        tol = 0.5 / self.sampling_rate_hz
        if not end_s > start_s:
            raise AnalysisError(
                f"{self.path}: empty interval [{fmt_s(start_s)}, {fmt_s(end_s)}) s")
        if start_s < self.start_s - tol or end_s > self.end_s + tol:
            raise AnalysisError(
                f"{self.path}: interval [{fmt_s(start_s)}, {fmt_s(end_s)}) s is outside the "
                f"recording [{fmt_s(self.start_s)}, {fmt_s(self.end_s)}) s"
            )
        fs = self.sampling_rate_hz
        i0 = max(0, math.ceil((start_s - self.start_s) * fs - 1e-9))
        i1 = min(self.n_samples, math.ceil((end_s - self.start_s) * fs - 1e-9))
        return slice(i0, i1)


def sampling_rate_from_time(path: Path, time_s: np.ndarray, snap_rel: float = 1e-4) -> float:
    """Sampling rate f_s = (n − 1)/(t_{n−1} − t_0) of a uniform time column [Hz].

    A rate within ``snap_rel`` (relative) of an integer is that integer: 1e-4 for a CSV time
    column printed with few digits; XDF stamps (synchronised and dejittered: an amplifier's
    effective rate, e.g. 500.05 Hz for a 500 Hz one running 100 ppm fast) pass 1e-9, which only
    removes the float rounding of pyxdf's fit (2e-3 samples an hour at 500 Hz), so that a
    stream stamped at exactly 32 Hz is 32 Hz, not 31.999999999999986 Hz.

    Raises:
        AnalysisError: fewer than two samples, non-increasing or non-uniform time stamps (the
            message names the first offending sample).
    """
    if len(time_s) < 2:
        raise AnalysisError(f"{path}: fewer than two samples")
    steps = np.diff(time_s)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        raise AnalysisError(
            f"{path}: '{TIME_COLUMN}' is not strictly increasing at sample {k} "
            f"(t = {fmt_s(time_s[k])} s after {fmt_s(time_s[k - 1])} s)"
        )
    mean_step = (time_s[-1] - time_s[0]) / (len(time_s) - 1)
    bad = np.flatnonzero(np.abs(steps - mean_step) > STEP_TOLERANCE * mean_step)
    if bad.size:
        k = int(bad[0]) + 1
        raise AnalysisError(
            f"{path}: non-uniform sampling at sample {k} (step {steps[k - 1]:g} s, "
            f"mean step {mean_step:g} s): gaps or jitter above {STEP_TOLERANCE:.0%}"
        )
    rate = 1.0 / mean_step
    nearest = round(rate)
    if nearest > 0 and abs(rate - nearest) < snap_rel * rate:
        rate = float(nearest)
    return float(rate)


def read_csv_recording(path: Path | str) -> Recording:
    """Read a CSV recording (``time_s`` column then channels).

    Raises:
        AnalysisError: missing file or time column, duplicate channel, non-numeric cell (names the
            line and column), non-uniform time stamps.
    """
    path = Path(path)
    lines = read_lines(path)
    first = next(
        (i for i, line in enumerate(lines) if line.strip() and not line.lstrip().startswith("#")),
        None,
    )
    if first is None:
        raise AnalysisError(f"{path}: empty file (expected a header '{TIME_COLUMN},<channels>')")
    header = [h.strip() for h in split_csv_line(path, first + 1, lines[first])]
    if header[0].lower() != TIME_COLUMN:
        raise AnalysisError(
            f"{path}, line {first + 1}: first column must be '{TIME_COLUMN}', found '{header[0]}'"
        )
    names = header[1:]
    if not names or any(not n for n in names):
        raise AnalysisError(f"{path}, line {first + 1}: empty or missing channel name in header")
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise AnalysisError(f"{path}: duplicate channel(s) {', '.join(duplicates)} in header")
    data_lines = [
        (i + 1, line)
        for i, line in enumerate(lines[first + 1 :], start=first + 1)
        if line.strip() and not line.lstrip().startswith("#")
    ]
    if len(data_lines) < 2:
        raise AnalysisError(f"{path}: fewer than two samples")
    try:
        data = np.loadtxt([line for _, line in data_lines], delimiter=",", ndmin=2)
    except ValueError:
        _raise_first_bad_line(path, data_lines, header)
        raise  # pragma: no cover - _raise_first_bad_line always raises
    if data.shape[1] != len(header):
        _raise_first_bad_line(path, data_lines, header)
    bad = np.argwhere(~np.isfinite(data))
    if bad.size:
        row, col = (int(v) for v in bad[0])
        raise AnalysisError(
            f"{path}, line {data_lines[row][0]}: field '{header[col]}' is not finite"
        )
    rate = sampling_rate_from_time(path, data[:, 0])
    channels = {name: np.ascontiguousarray(data[:, j + 1]) for j, name in enumerate(names)}
    return Recording(path, rate, float(data[0, 0]), channels)


def _raise_first_bad_line(path: Path, data_lines: list[tuple[int, str]], header: list[str]) -> None:
    for line_no, line in data_lines:
        cells = line.split(",")
        if len(cells) != len(header):
            raise AnalysisError(
                f"{path}, line {line_no}: {len(cells)} cells but the header has {len(header)}"
            )
        for name, cell in zip(header, cells, strict=True):
            try:
                float(cell)
            except ValueError:
                raise AnalysisError(
                    f"{path}, line {line_no}: field '{name}' = {cell.strip()!r} is not a number"
                ) from None
    raise AnalysisError(f"{path}: cannot be parsed as numbers")


def read_edf_recordings(path: Path | str) -> list[Recording]:
    """Read an EDF/EDF+ file with pyedflib (optional extra ``edf``).

    Channels are grouped by sampling rate, one :class:`Recording` per rate, each starting at 0 s.

    Raises:
        AnalysisError: pyedflib is not installed, or the file cannot be read.
    """
    path = Path(path)
    try:
        import pyedflib  # optional dependency, imported lazily
    except ImportError:
        raise AnalysisError(
            f"{path}: reading EDF needs the optional extra 'edf' "
            "(pip install 'cowlift-drake[edf]', which installs pyedflib)"
        ) from None
    if not path.is_file():
        raise AnalysisError(f"{path}: file not found")
    try:
        reader = pyedflib.EdfReader(str(path))
    except OSError as exc:
        raise AnalysisError(f"{path}: not a readable EDF file ({exc})") from exc
    try:
        labels = [label.strip() for label in reader.getSignalLabels()]
        by_rate: dict[float, dict[str, np.ndarray]] = {}
        units: dict[str, str] = {}
        for i, label in enumerate(labels):
            rate = float(reader.getSampleFrequency(i))
            group = by_rate.setdefault(rate, {})
            if label in group:
                raise AnalysisError(f"{path}: duplicate channel '{label}'")
            group[label] = np.asarray(reader.readSignal(i), dtype=float)
            units[label] = reader.getPhysicalDimension(i).strip()
    finally:
        reader.close()
    if not by_rate:
        raise AnalysisError(f"{path}: no signals")
    return [Recording(path, rate, 0.0, chans, {c: units[c] for c in chans})
            for rate, chans in by_rate.items()]


def read_recordings(path: Path | str) -> list[Recording]:
    """Read a recording file by extension: ``.csv``/``.csv.gz`` or ``.edf``/``.bdf``."""
    path = Path(path)
    name = path.name.lower()
    if name.endswith((".edf", ".bdf")):
        return read_edf_recordings(path)
    if name.endswith((".csv", ".csv.gz")):
        return [read_csv_recording(path)]
    raise AnalysisError(f"{path}: unknown recording format (expected .csv, .csv.gz or .edf)")
