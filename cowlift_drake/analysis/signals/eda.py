"""Electrodermal activity: cleaning and skin conductance level (SCL).

Cleaning, as in the paper (and as BioSPPy / neurokit2 ``eda_clean(method="biosppy")`` do it):

1. Low-pass Butterworth of order 4, cutoff ``f_c = 5 Hz`` (the −3 dB point of one pass), applied
   forward and backward (zero phase): ``|H_zp(f)| = |H(f)|² = 1 / (1 + (f/f_c)^8)``, so −6 dB at
   ``f_c``. Edges are padded by odd extension of 15 samples with steady-state initial conditions.
2. Convolution smoothing with ``N = int(0.75 s · f_s)`` samples (counted with a relative
   tolerance of 1e-6: an XDF stream's effective rate up to 1 ppm below 32 Hz — the noise of a
   clock fit on one computer — gives 24 samples as 32 Hz does, not 23): a boxcar moving average (edges
   extended with the end values), then a normalised periodic Parzen window of ``N`` samples (edges extended
   with ``N`` copies of the end values). Both kernels have unit DC gain, so a constant level passes
   unchanged.

SCL of a phase = mean of the cleaned signal over the samples ``start ≤ t < end``:
``SCL = (1/n) Σ_k x_clean[k]`` [µS].
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage, signal

from cowlift_drake.errors import AnalysisError

#: Order of the Butterworth low-pass.
EDA_LOWPASS_ORDER = 4
#: Cutoff of the low-pass [Hz].
EDA_LOWPASS_HZ = 5.0
#: Length of the smoothing kernels [s].
EDA_SMOOTHING_S = 0.75
#: Relative tolerance of the smoothing window's sample count ``int(window_s · f_s)``.
SIZE_TOLERANCE = 1e-6


def _check_signal(x: np.ndarray, what: str) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.ndim != 1:
        raise AnalysisError(f"{what}: expected a 1-D signal, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        k = int(np.flatnonzero(~np.isfinite(x))[0])
        raise AnalysisError(f"{what}: sample {k} is not finite")
    return x


def eda_lowpass(
    eda_uS: np.ndarray,
    sampling_rate_hz: float,
    cutoff_hz: float = EDA_LOWPASS_HZ,
    order: int = EDA_LOWPASS_ORDER,
) -> np.ndarray:
    """Zero-phase Butterworth low-pass: ``|H_zp(f)| = 1/(1 + (f/f_c)^(2·order))``.

    Raises:
        AnalysisError: the cutoff is not below the Nyquist frequency, or the signal is too short.
    """
    x = _check_signal(eda_uS, "EDA")
    if not 0 < cutoff_hz < sampling_rate_hz / 2:
        raise AnalysisError(
            f"EDA: sampling rate {sampling_rate_hz:g} Hz too low for the {cutoff_hz:g} Hz low-pass "
            f"(needs more than {2 * cutoff_hz:g} Hz)"
        )
    sos = signal.butter(order, cutoff_hz, btype="lowpass", fs=sampling_rate_hz, output="sos")
    padlen = 3 * (2 * len(sos) + 1)
    if len(x) <= padlen:
        raise AnalysisError(f"EDA: {len(x)} samples, need more than {padlen} to filter")
    return signal.sosfiltfilt(sos, x, padlen=padlen)


def eda_smooth(
    eda_uS: np.ndarray, sampling_rate_hz: float, window_s: float = EDA_SMOOTHING_S
) -> np.ndarray:
    """Boxcar then Parzen smoothing, each ``N = int(window_s · f_s)`` samples long (unit DC gain;
    ``window_s · f_s`` within 1e-6, relative, below an integer counts as that integer)."""
    x = _check_signal(eda_uS, "EDA")
    size = int(window_s * sampling_rate_hz * (1.0 + SIZE_TOLERANCE))
    if size < 1 or size > len(x):
        raise AnalysisError(
            f"EDA: smoothing window of {size} samples does not fit a signal of {len(x)} samples"
        )
    boxed = ndimage.uniform_filter1d(x, size, mode="nearest")
    kernel = signal.windows.parzen(size, sym=False)
    kernel /= kernel.sum()
    padded = np.pad(boxed, size, mode="edge")
    return np.convolve(padded, kernel, mode="same")[size:-size]


def clean_eda(
    eda_uS: np.ndarray,
    sampling_rate_hz: float,
    cutoff_hz: float = EDA_LOWPASS_HZ,
    order: int = EDA_LOWPASS_ORDER,
    window_s: float = EDA_SMOOTHING_S,
) -> np.ndarray:
    """Cleaned EDA [µS]: :func:`eda_lowpass` followed by :func:`eda_smooth`."""
    filtered = eda_lowpass(eda_uS, sampling_rate_hz, cutoff_hz, order)
    return eda_smooth(filtered, sampling_rate_hz, window_s)


def skin_conductance_level(cleaned_uS: np.ndarray, samples: slice) -> float:
    """SCL [µS]: mean of the cleaned EDA over the phase samples ``samples``."""
    segment = np.asarray(cleaned_uS)[samples]
    if segment.size == 0:
        raise AnalysisError("EDA: the phase contains no samples")
    return float(segment.mean())
