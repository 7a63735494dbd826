"""EEG: filtering, Welch power spectral density, θ/α band powers and the θ/α workload index.

Filtering, as in the paper: a Butterworth band-pass 0.5–40 Hz and a Butterworth band-stop
49–51 Hz (power-line notch), each designed with ``N = 2`` (scipy's convention: a band filter of
``N = 2`` has 4 poles, 2 per edge) and applied forward and backward (zero phase), so the magnitude
at each band edge is ``|H(f_edge)|² = 1/2`` (−6 dB). Edges are padded by odd extension of
``3 f_s / 0.5 Hz`` samples (6 s) so the 0.5 Hz high-pass settles before the first phase.

PSD: Welch's method (``scipy.signal.welch``) with segments of ``window_s`` = 2 s (0.5 Hz bins),
Hann window, 50 % overlap, mean detrending, one-sided density scaling [µV²/Hz]:
``P(f) = (1/K) Σ_k |X_k(f)|² / (f_s Σ_n w[n]²)`` (×2 except at DC and Nyquist).

Band power: the integral of the piecewise-linear PSD over ``[f_lo, f_hi]`` (trapezoid rule with
the PSD linearly interpolated at the band edges, so adjacent bands add up exactly) [µV²].
θ = 4–8 Hz, α = 8–13 Hz. Index = ``(θ_F3/α_P3 + θ_F4/α_P4) / 2``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from cowlift_drake.analysis.options import (
    INDEX_CHANNELS,
    WELCH_OVERLAP,
    WELCH_WINDOW_S,
)
from cowlift_drake.errors import AnalysisError

#: Band-pass edges [Hz].
EEG_BANDPASS_HZ: tuple[float, float] = (0.5, 40.0)
#: Power-line band-stop edges [Hz].
EEG_NOTCH_HZ: tuple[float, float] = (49.0, 51.0)
#: Design order N of both band filters (scipy convention).
EEG_FILTER_ORDER = 2
#: θ band [Hz].
THETA_BAND_HZ: tuple[float, float] = (4.0, 8.0)
#: α band [Hz].
ALPHA_BAND_HZ: tuple[float, float] = (8.0, 13.0)
#: Welch window; segment length, overlap and the index's channels: :mod:`.options`.
WELCH_WINDOW = "hann"


def eeg_filter_sos(
    sampling_rate_hz: float,
    bandpass_hz: tuple[float, float] = EEG_BANDPASS_HZ,
    notch_hz: tuple[float, float] | None = EEG_NOTCH_HZ,
    order: int = EEG_FILTER_ORDER,
) -> np.ndarray:
    """Second-order sections of band-pass (then band-stop) Butterworth filters.

    Raises:
        AnalysisError: the sampling rate is too low for the filter edges.
    """
    top = max(bandpass_hz[1], notch_hz[1] if notch_hz else 0.0)
    if sampling_rate_hz <= 2 * top:
        raise AnalysisError(
            f"EEG: sampling rate {sampling_rate_hz:g} Hz too low for filter edges up to {top:g} Hz "
            f"(needs more than {2 * top:g} Hz)"
        )
    sos = signal.butter(order, bandpass_hz, btype="bandpass", fs=sampling_rate_hz, output="sos")
    if notch_hz is not None:
        stop = signal.butter(order, notch_hz, btype="bandstop", fs=sampling_rate_hz, output="sos")
        sos = np.vstack([sos, stop])
    return sos


def filter_eeg(
    eeg_uV: np.ndarray,
    sampling_rate_hz: float,
    bandpass_hz: tuple[float, float] = EEG_BANDPASS_HZ,
    notch_hz: tuple[float, float] | None = EEG_NOTCH_HZ,
    order: int = EEG_FILTER_ORDER,
) -> np.ndarray:
    """Zero-phase band-pass + notch of one EEG channel [µV] (see the module docstring)."""
    x = np.asarray(eeg_uV, dtype=float)
    if x.ndim != 1:
        raise AnalysisError(f"EEG: expected a 1-D signal, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise AnalysisError(f"EEG: sample {int(np.flatnonzero(~np.isfinite(x))[0])} is not finite")
    sos = eeg_filter_sos(sampling_rate_hz, bandpass_hz, notch_hz, order)
    padlen = min(len(x) - 1, round(3 * sampling_rate_hz / bandpass_hz[0]))
    if padlen < 3 * (2 * len(sos) + 1):
        raise AnalysisError(f"EEG: {len(x)} samples are too few to filter")
    return signal.sosfiltfilt(sos, x, padlen=padlen)


def welch_psd(
    segment_uV: np.ndarray,
    sampling_rate_hz: float,
    window_s: float = WELCH_WINDOW_S,
    overlap: float = WELCH_OVERLAP,
    window: str = WELCH_WINDOW,
) -> tuple[np.ndarray, np.ndarray]:
    """One-sided Welch PSD: (frequencies [Hz], density [µV²/Hz]).

    Segment length ``round(window_s · f_s)`` samples, ``round(overlap · nperseg)`` overlap.

    Raises:
        AnalysisError: the segment is shorter than one Welch window.
    """
    x = np.asarray(segment_uV, dtype=float)
    nperseg = round(window_s * sampling_rate_hz)
    if not 0 <= overlap < 1:
        raise AnalysisError(f"EEG: Welch overlap {overlap:g} must be in [0, 1)")
    if nperseg < 2 or len(x) < nperseg:
        raise AnalysisError(
            f"EEG: segment of {len(x)} samples ({len(x) / sampling_rate_hz:.2f} s) is shorter than "
            f"the Welch window of {nperseg} samples ({window_s:g} s)"
        )
    return signal.welch(
        x,
        fs=sampling_rate_hz,
        window=window,
        nperseg=nperseg,
        noverlap=round(overlap * nperseg),
        detrend="constant",
        scaling="density",
        average="mean",
    )


def band_power(freqs_hz: np.ndarray, psd: np.ndarray, band_hz: tuple[float, float]) -> float:
    """``∫_{f_lo}^{f_hi} P(f) df`` of the piecewise-linear PSD [µV²].

    Raises:
        AnalysisError: the band is empty or outside the frequency grid.
    """
    lo, hi = band_hz
    f = np.asarray(freqs_hz, dtype=float)
    p = np.asarray(psd, dtype=float)
    if not (f[0] <= lo < hi <= f[-1]):
        raise AnalysisError(
            f"EEG: band [{lo:g}, {hi:g}] Hz is empty or outside the PSD grid [{f[0]:g}, {f[-1]:g}] Hz"
        )
    inner = (f > lo) & (f < hi)
    grid = np.concatenate([[lo], f[inner], [hi]])
    values = np.interp(grid, f, p)
    return float(np.sum(0.5 * (values[1:] + values[:-1]) * np.diff(grid)))


@dataclass(frozen=True)
class ThetaAlpha:
    """θ band power at F3/F4, α band power at P3/P4 [µV²] and the index (dimensionless)."""

    theta_f3: float
    theta_f4: float
    alpha_p3: float
    alpha_p4: float

    @property
    def index(self) -> float:
        """``(θ_F3/α_P3 + θ_F4/α_P4) / 2``."""
        return theta_alpha_index(self.theta_f3, self.alpha_p3, self.theta_f4, self.alpha_p4)


def theta_alpha_index(theta_f3: float, alpha_p3: float, theta_f4: float, alpha_p4: float) -> float:
    """Workload index ``(θ_F3/α_P3 + θ_F4/α_P4) / 2``.

    Raises:
        AnalysisError: an α power is not positive.
    """
    if not (alpha_p3 > 0 and alpha_p4 > 0):
        raise AnalysisError(f"EEG: α power must be positive (P3 {alpha_p3:g}, P4 {alpha_p4:g})")
    return 0.5 * (theta_f3 / alpha_p3 + theta_f4 / alpha_p4)


#: The bands of :func:`band_powers`, by name.
BANDS_HZ: dict[str, tuple[float, float]] = {"theta": THETA_BAND_HZ, "alpha": ALPHA_BAND_HZ}


def band_powers(
    segments_uV: dict[str, np.ndarray],
    sampling_rate_hz: float,
    window_s: float = WELCH_WINDOW_S,
    overlap: float = WELCH_OVERLAP,
    window: str = WELCH_WINDOW,
) -> dict[str, dict[str, float]]:
    """θ and α band power [µV²] of every channel's filtered segment (one Welch PSD each):
    ``{channel: {"theta": P_θ, "alpha": P_α}}``."""
    out = {}
    for name, x in segments_uV.items():
        f, p = welch_psd(x, sampling_rate_hz, window_s, overlap, window)
        out[name] = {band: band_power(f, p, edges) for band, edges in BANDS_HZ.items()}
    return out


def theta_alpha_from_band_powers(powers: dict[str, dict[str, float]]) -> ThetaAlpha:
    """The index's four powers (θ at F3/F4, α at P3/P4) out of :func:`band_powers`' result."""
    for name in INDEX_CHANNELS:
        if name not in powers:
            raise AnalysisError(f"EEG: channel {name} is missing")
    return ThetaAlpha(powers["F3"]["theta"], powers["F4"]["theta"], powers["P3"]["alpha"],
                      powers["P4"]["alpha"])


def theta_alpha_powers(
    segments_uV: dict[str, np.ndarray],
    sampling_rate_hz: float,
    window_s: float = WELCH_WINDOW_S,
    overlap: float = WELCH_OVERLAP,
    window: str = WELCH_WINDOW,
) -> ThetaAlpha:
    """θ (F3, F4) and α (P3, P4) band powers of filtered phase segments keyed by channel."""
    index_segments = {name: segments_uV[name] for name in INDEX_CHANNELS if name in segments_uV}
    return theta_alpha_from_band_powers(   # raises for a missing channel
        band_powers(index_segments, sampling_rate_hz, window_s, overlap, window))
