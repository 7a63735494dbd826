"""EEG: band powers of known sinusoids, θ/α index, filter edges, MNE cross-check."""

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from mne.time_frequency import psd_array_welch
from scipy import signal

from cowlift_drake.analysis.signals.eeg import (
    ALPHA_BAND_HZ,
    THETA_BAND_HZ,
    band_power,
    eeg_filter_sos,
    filter_eeg,
    theta_alpha_index,
    theta_alpha_powers,
    welch_psd,
)
from cowlift_drake.analysis.synthetic import sinusoid_band_power, white_noise_band_power
from cowlift_drake.errors import AnalysisError

FS = 256.0


def _sines(t, comps, sigma, rng):
    x = sum(a * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi)) for f, a in comps)
    return x + rng.normal(0, sigma, t.size)


@pytest.mark.parametrize("f_theta,f_alpha", [(6.0, 10.0), (5.3, 11.7), (6.8, 9.4)])
def test_band_powers_and_ratio_within_5_percent_of_analytic(f_theta, f_alpha):
    rng = np.random.default_rng(int(f_theta * 10))
    t = np.arange(int(40 * FS)) / FS
    sigma = 1.0
    amps = {"F3": (12.0, 3.0), "F4": (9.0, 2.0), "P3": (4.0, 10.0), "P4": (3.0, 14.0)}
    raw = {ch: _sines(t, [(f_theta, a_t), (f_alpha, a_a), (50.0, 20.0)], sigma, rng)
           for ch, (a_t, a_a) in amps.items()}
    filtered = {ch: filter_eeg(x, FS) for ch, x in raw.items()}
    seg = slice(int(5 * FS), int(35 * FS))
    powers = theta_alpha_powers({ch: y[seg] for ch, y in filtered.items()}, FS)
    noise_t = white_noise_band_power(sigma, THETA_BAND_HZ, FS)
    noise_a = white_noise_band_power(sigma, ALPHA_BAND_HZ, FS)
    expected = {
        "theta_f3": sinusoid_band_power(12.0) + noise_t,
        "theta_f4": sinusoid_band_power(9.0) + noise_t,
        "alpha_p3": sinusoid_band_power(10.0) + noise_a,
        "alpha_p4": sinusoid_band_power(14.0) + noise_a,
    }
    for name, value in expected.items():
        assert getattr(powers, name) == pytest.approx(value, rel=0.05), name
        assert getattr(powers, name) == pytest.approx(value, rel=0.02), name  # measured margin
    true_index = 0.5 * (expected["theta_f3"] / expected["alpha_p3"]
                        + expected["theta_f4"] / expected["alpha_p4"])
    assert powers.index == pytest.approx(true_index, rel=0.05)


def test_index_formula_by_hand():
    assert theta_alpha_index(2.0, 4.0, 3.0, 1.0) == pytest.approx(0.5 * (0.5 + 3.0))
    with pytest.raises(AnalysisError, match="α power must be positive"):
        theta_alpha_index(1.0, 0.0, 1.0, 1.0)


def test_band_power_integrates_piecewise_linear_psd_exactly():
    f = np.arange(0, 20.5, 0.5)
    p = 3.0 + 0.5 * f  # linear: ∫_4^8 = 3·4 + 0.25·(64 − 16) = 24
    assert band_power(f, p, (4.0, 8.0)) == pytest.approx(24.0)
    assert band_power(f, p, (4.2, 7.9)) == pytest.approx(3 * 3.7 + 0.25 * (7.9**2 - 4.2**2))
    # adjacent bands add up
    assert band_power(f, p, (4, 8)) + band_power(f, p, (8, 13)) == pytest.approx(
        band_power(f, p, (4, 13)))
    with pytest.raises(AnalysisError, match="outside the PSD grid"):
        band_power(f, p, (4.0, 30.0))


def _zero_phase_gain(f_hz: float) -> float:
    _, h = signal.sosfreqz(eeg_filter_sos(FS), worN=[f_hz], fs=FS)
    return float(abs(h[0]) ** 2)  # forward + backward pass


def test_filter_response_at_band_edges():
    for edge in (0.5, 40.0):  # band-pass edges: −3 dB per pass, −6 dB zero phase
        sos = signal.butter(2, (0.5, 40.0), btype="bandpass", fs=FS, output="sos")
        _, h = signal.sosfreqz(sos, worN=[edge], fs=FS)
        assert abs(h[0]) ** 2 == pytest.approx(0.5, rel=1e-6)
    for edge in (49.0, 51.0):
        sos = signal.butter(2, (49.0, 51.0), btype="bandstop", fs=FS, output="sos")
        _, h = signal.sosfreqz(sos, worN=[edge], fs=FS)
        assert abs(h[0]) ** 2 == pytest.approx(0.5, rel=1e-6)
    # the cascade passes θ and α unchanged and removes the 50 Hz line
    for f in (4.0, 6.0, 8.0, 10.0, 13.0):
        assert _zero_phase_gain(f) == pytest.approx(1.0, abs=6e-3)  # 0.995 at 4 Hz
    assert _zero_phase_gain(50.0) < 1e-6
    assert _zero_phase_gain(0.1) < 2e-3  # 1.5e-3 (−28 dB) a factor 5 below the edge


def test_filtered_sinusoids_measured_at_edges():
    t = np.arange(int(60 * FS)) / FS
    mid = slice(int(10 * FS), int(50 * FS))
    for f in (0.5, 40.0, 50.0, 10.0):
        y = filter_eeg(np.sin(2 * np.pi * f * t), FS)[mid]
        gain = np.sqrt(2 * np.mean(y**2))
        expected = _zero_phase_gain(f)
        assert gain == pytest.approx(expected, rel=0.01, abs=1e-4), f
        if f in (0.5, 40.0):
            assert gain == pytest.approx(0.5, rel=0.01)


@pytest.mark.parametrize(
    "window_s,overlap,window", [(2.0, 0.5, "hann"), (1.0, 0.0, "hamming"), (4.0, 0.75, "hann")])
def test_welch_matches_mne_psd_array_welch_within_1_percent(window_s, overlap, window):
    rng = np.random.default_rng(7)
    t = np.arange(int(30 * FS)) / FS
    x = filter_eeg(_sines(t, [(6.0, 8.0), (10.5, 5.0)], 2.0, rng), FS)
    f, p = welch_psd(x, FS, window_s, overlap, window)
    n = round(window_s * FS)
    p_mne, f_mne = psd_array_welch(x, FS, fmin=0.0, fmax=FS / 2, n_fft=n, n_per_seg=n,
                                   n_overlap=round(overlap * n), window=window, verbose=False)
    assert np.allclose(f, f_mne)
    assert np.max(np.abs(p - p_mne)) <= 0.01 * np.max(p_mne)
    for band in (THETA_BAND_HZ, ALPHA_BAND_HZ):
        ours, ref = band_power(f, p, band), band_power(f_mne, p_mne, band)
        assert ours == pytest.approx(ref, rel=0.01)
        assert ours == pytest.approx(ref, rel=1e-9)  # measured: identical to rounding


def test_bad_input_messages():
    with pytest.raises(AnalysisError, match="too low for filter edges up to 51 Hz"):
        filter_eeg(np.zeros(1000), 100.0)
    with pytest.raises(AnalysisError, match="shorter than the Welch window of 512 samples"):
        welch_psd(np.zeros(300), FS)
    with pytest.raises(AnalysisError, match="channel P4 is missing"):
        theta_alpha_powers({"F3": np.zeros(600), "F4": np.zeros(600), "P3": np.ones(600)}, FS)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 9.0), st.floats(0.1, 5.0), st.floats(0.1, 5.0))
def test_band_power_is_additive_over_split_bands(lo, width1, width2):
    f = np.arange(0, 20.25, 0.25)
    p = 1.0 + np.sin(f) ** 2
    mid, hi = lo + width1, lo + width1 + width2
    assume(hi <= 20.0)
    assert band_power(f, p, (lo, mid)) + band_power(f, p, (mid, hi)) == pytest.approx(
        band_power(f, p, (lo, hi)), rel=1e-12)
