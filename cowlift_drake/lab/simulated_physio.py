"""Synthetic EEG and EDA streamed as LSL outlets: the physiological devices of a dry run.

The signal model is the analysis's synthetic generator (:mod:`cowlift_drake.analysis.synthetic`),
driven live by the session's current phase (:meth:`SyntheticPhysioStreamer.set_phase`):

- EEG, 4 channels ``F3, F4, P3, P4`` [µV] at ``eeg_rate_hz``: at F a θ sinusoid of amplitude
  ``a_α √r`` (f_θ ∈ [5, 7] Hz), at P an α sinusoid of amplitude ``a_α`` (f_α ∈ [9.5, 11.5] Hz),
  a side band of 0.3 of the other, the 50 Hz line (5 µV) and white noise (1.5 µV), with ``r`` the
  phase's θ/α power ratio (the example study's ratios per mode, 0.6 at rest),
- EDA, 1 channel ``EDA`` [µS] at ``eda_rate_hz``: a tonic level that follows the phase's level
  (the example's SCL offsets per mode above the participant's base) with a first-order lag of
  τ = 2 s, and white noise (0.01 µS).

Sample ``k`` of a stream is stamped ``t0 + k / f_s`` on the LSL clock (a regular device clock),
``t0`` the start; chunks leave every 20 ms. Every value pushed is also kept, so that
:meth:`SyntheticPhysioStreamer.write_csv` writes the same signals as the CSV recordings of the
analysis (``time_s`` = the LSL stamps), for the CSV pipeline on the same data.
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

from cowlift_drake.analysis.synthetic import LINE_HZ, PhysioExampleSpec
from cowlift_drake.fileio import atomic_open
from cowlift_drake.lab.lsl_outlets import import_pylsl, stream_info
from cowlift_drake.modes import mode_label

EEG_CHANNELS = ("F3", "F4", "P3", "P4")
CHUNK_S = 0.02
EDA_TAU_S = 2.0


class SyntheticPhysioStreamer:
    """Streams synthetic EEG and EDA on two LSL outlets from :meth:`start` to :meth:`stop`."""

    def __init__(self, eeg_stream: str, eda_stream: str, *, eeg_rate_hz: float = 256.0,
                 eda_rate_hz: float = 32.0, seed: int = 7, source_id: str = ""):
        pylsl = import_pylsl()
        self._pylsl = pylsl
        self.eeg_rate_hz, self.eda_rate_hz = float(eeg_rate_hz), float(eda_rate_hz)
        sid = source_id or f"{eeg_stream}+{eda_stream}"
        self.eeg = pylsl.StreamOutlet(stream_info(
            eeg_stream, "EEG", [(c, "microvolts") for c in EEG_CHANNELS], eeg_rate_hz,
            "float32", f"{sid}-eeg", kind="EEG"), chunk_size=16)
        self.eda = pylsl.StreamOutlet(stream_info(
            eda_stream, "EDA", [("EDA", "microsiemens")], eda_rate_hz, "float32",
            f"{sid}-eda", kind="EDA"))
        rng = np.random.default_rng(seed)
        self._rng = rng
        spec = PhysioExampleSpec()
        self._ratio = {**dict(spec.ratio), "rest": spec.rest_ratio, "idle": spec.rest_ratio}
        base = float(rng.uniform(2.0, 8.0))
        gain = float(rng.uniform(0.5, 1.5))
        self._level = {**{m: base + gain * off for m, off in spec.scl_offset_uS},
                       "rest": base, "idle": base + 0.1 * gain}
        self._f_theta, self._f_alpha = rng.uniform(5.0, 7.0), rng.uniform(9.5, 11.5)
        self._a_alpha = rng.uniform(8.0, 14.0, size=2)
        self._phase_offsets = rng.uniform(0, 2 * np.pi, size=6)
        self._phase = "idle"
        self._eda_state = self._level["idle"]
        self._noise = (spec.eeg_noise_uV, spec.line_uV, spec.eda_noise_uS)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.t0 = float("nan")
        self._eeg_rows: list[np.ndarray] = []
        self._eda_rows: list[np.ndarray] = []
        self._n_eeg = self._n_eda = 0

    def set_phase(self, phase: str) -> None:
        """``rest``, ``idle`` or a mode name (``dmp_v``) / label (``DMP_V``)."""
        label = phase if phase in ("rest", "idle") else mode_label(phase)
        if label not in self._ratio:
            raise ValueError(f"unknown phase {phase!r}")
        with self._lock:
            self._phase = label

    def wait_for_consumers(self, timeout_s: float) -> bool:
        """Wait until a recorder listens on both outlets (or ``timeout_s``)."""
        return bool(self.eeg.wait_for_consumers(timeout_s)
                    and self.eda.wait_for_consumers(timeout_s))

    def start(self) -> None:
        """Start the device clock (``t0`` = now) and the streaming thread."""
        self.t0 = self._pylsl.local_clock()
        self._thread = threading.Thread(target=self._run, name="synthetic-physio", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Push what is due and stop."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def _run(self) -> None:
        while True:
            stopping = self._stop.wait(CHUNK_S)
            self._push_due(self._pylsl.local_clock())
            if stopping:
                return

    def _push_due(self, now: float) -> None:
        with self._lock:
            phase = self._phase
        n_eeg = int(np.floor((now - self.t0) * self.eeg_rate_hz)) + 1
        if n_eeg > self._n_eeg:
            k = np.arange(self._n_eeg, n_eeg)
            t = k / self.eeg_rate_hz
            x = self._eeg_values(t, phase).astype(np.float32)
            stamps = self.t0 + t
            self.eeg.push_chunk(x.tolist(), stamps.tolist())
            self._eeg_rows.append(np.column_stack([stamps, x]))
            self._n_eeg = n_eeg
        n_eda = int(np.floor((now - self.t0) * self.eda_rate_hz)) + 1
        if n_eda > self._n_eda:
            k = np.arange(self._n_eda, n_eda)
            y = np.empty(k.size)
            target = self._level[phase]
            decay = np.exp(-1.0 / (self.eda_rate_hz * EDA_TAU_S))
            for i in range(k.size):
                self._eda_state = target + (self._eda_state - target) * decay
                y[i] = self._eda_state
            y = (y + self._rng.normal(0, self._noise[2], k.size)).astype(np.float32)
            stamps = self.t0 + k / self.eda_rate_hz
            self.eda.push_chunk(y[:, None].tolist(), stamps.tolist())
            self._eda_rows.append(np.column_stack([stamps, y]))
            self._n_eda = n_eda

    def _eeg_values(self, t: np.ndarray, phase: str) -> np.ndarray:
        sigma, line, _ = self._noise
        r = self._ratio[phase]
        ph = self._phase_offsets
        cols = []
        for j in range(4):
            frontal = j < 2
            a_alpha = self._a_alpha[j % 2]
            main_amp, main_f = ((a_alpha * np.sqrt(r), self._f_theta) if frontal
                                else (a_alpha, self._f_alpha))
            side_f = self._f_alpha if frontal else self._f_theta
            cols.append(main_amp * np.sin(2 * np.pi * main_f * t + ph[j])
                        + 0.3 * a_alpha * np.sin(2 * np.pi * side_f * t + ph[4])
                        + line * np.sin(2 * np.pi * LINE_HZ * t + ph[5])
                        + self._rng.normal(0, sigma, t.size))
        return np.column_stack(cols)

    def write_csv(self, folder: Path, prefix: str = "") -> tuple[Path, Path]:
        """Write what was streamed as ``<prefix>eeg.csv`` and ``<prefix>eda.csv`` (``time_s`` =
        the LSL stamps, 9 decimals; values as the float32 pushed), atomically."""
        paths = (Path(folder) / f"{prefix}eeg.csv", Path(folder) / f"{prefix}eda.csv")
        for path, rows, names in ((paths[0], self._eeg_rows, EEG_CHANNELS),
                                  (paths[1], self._eda_rows, ("EDA",))):
            data = np.vstack(rows) if rows else np.zeros((0, 1 + len(names)))
            with atomic_open(path, "w") as f:
                f.write("time_s," + ",".join(names) + "\n")
                np.savetxt(f, data, fmt=["%.9f"] + ["%.9g"] * len(names), delimiter=",")
        return paths
