"""EDA cleaning: known tonic level, filter response at its edge, neurokit2 cross-check."""

import neurokit2 as nk
import numpy as np
import pytest
from scipy import signal

from cowlift_drake.analysis.recording import Recording
from cowlift_drake.analysis.signals.eda import (
    EDA_LOWPASS_HZ,
    clean_eda,
    eda_lowpass,
    eda_smooth,
    skin_conductance_level,
)
from cowlift_drake.analysis.synthetic import scr, step_profile
from cowlift_drake.errors import AnalysisError


def _amplitude(x: np.ndarray, t: np.ndarray, f: float) -> float:
    """Least-squares amplitude of the f-Hz component of x."""
    basis = np.column_stack([np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t)])
    coef, *_ = np.linalg.lstsq(basis, x, rcond=None)
    return float(np.hypot(*coef))


@pytest.mark.parametrize("fs", [32.0, 128.0, 256.0])
def test_scl_of_known_tonic_level_within_1_percent(fs):
    rng = np.random.default_rng(1)
    t = np.arange(int(60 * fs)) / fs
    levels = [4.0, 5.2, 4.6]
    tonic = step_profile(t, [(19.0, 21.0, levels[1]), (39.0, 41.0, levels[2])], levels[0])
    ripple_hz = 0.3 * fs  # above the 5 Hz cutoff, below Nyquist
    raw = tonic + rng.normal(0, 0.05, t.size) + 0.02 * np.sin(2 * np.pi * ripple_hz * t)
    rec = Recording("mem", fs, 0.0, {"EDA": raw})
    cleaned = clean_eda(raw, fs)
    for (start, end), level in zip([(2, 18), (22, 38), (42, 58)], levels, strict=True):
        scl = skin_conductance_level(cleaned, rec.sample_range(start, end))
        assert abs(scl - level) / level < 0.01
        assert abs(scl - level) / level < 0.002  # in practice far inside the 1 % requirement


def test_scl_with_responses_equals_mean_of_clean_signal():
    fs = 64.0
    t = np.arange(int(30 * fs)) / fs
    truth = 3.0 + scr(t, 5.0, 0.4) + scr(t, 14.0, 0.3)
    raw = truth + np.random.default_rng(2).normal(0, 0.02, t.size)
    rec = Recording("mem", fs, 0.0, {"EDA": raw})
    sel = rec.sample_range(4.0, 24.0)
    scl = skin_conductance_level(clean_eda(raw, fs), sel)
    assert scl == pytest.approx(truth[sel].mean(), rel=0.01)


def test_lowpass_response_at_band_edge_is_minus_6_db_zero_phase():
    fs = 256.0
    t = np.arange(int(40 * fs)) / fs
    for f, expected in [(0.2, 1.0), (EDA_LOWPASS_HZ, 0.5), (15.0, 1 / (1 + 3.0**8))]:
        y = eda_lowpass(np.sin(2 * np.pi * f * t), fs)
        mid = slice(int(5 * fs), int(35 * fs))
        gain = _amplitude(y[mid], t[mid], f)
        assert gain == pytest.approx(expected, rel=0.01, abs=1e-4), f
        if expected > 0.1:  # zero phase: the output is in phase with the input
            assert np.corrcoef(y[mid], np.sin(2 * np.pi * f * t[mid]))[0, 1] > 0.9999
    sos = signal.butter(4, EDA_LOWPASS_HZ, fs=fs, output="sos")
    _, h = signal.sosfreqz(sos, worN=[EDA_LOWPASS_HZ], fs=fs)
    assert abs(h[0]) ** 2 == pytest.approx(0.5, rel=1e-6)  # single pass −3 dB, two passes −6 dB


def test_smoothing_keeps_constant_and_averages_fast_ripple():
    fs = 100.0
    x = np.full(1000, 2.5)
    assert np.allclose(eda_smooth(x, fs), 2.5)
    t = np.arange(2000) / fs
    ripple = np.sin(2 * np.pi * 4.0 * t)  # 3 periods in the 0.75 s boxcar
    assert np.max(np.abs(eda_smooth(ripple, fs)[200:-200])) < 0.01


@pytest.mark.parametrize("fs", [32, 100, 256, 1000])
def test_matches_neurokit2_biosppy_within_1_percent(fs):
    raw = nk.eda_simulate(duration=40, sampling_rate=fs, scr_number=6, noise=0.05,
                          random_state=3) + 2.0
    ours = clean_eda(raw, fs)
    ref = nk.eda_clean(raw, sampling_rate=fs, method="biosppy")
    assert np.max(np.abs(ours - ref) / np.abs(ref)) < 0.01
    assert np.max(np.abs(ours - ref)) < 1e-8  # measured: equal to rounding


def test_bad_input_messages():
    with pytest.raises(AnalysisError, match="too low for the 5 Hz low-pass"):
        eda_lowpass(np.zeros(100), 8.0)
    with pytest.raises(AnalysisError, match="sample 3 is not finite"):
        clean_eda(np.array([1.0, 1, 1, np.nan, 1] * 10), 32.0)
    with pytest.raises(AnalysisError, match="need more than 15"):
        eda_lowpass(np.zeros(10), 32.0)
