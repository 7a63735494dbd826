"""Scalp maps: the interpolation between electrodes, the band powers behind them, the figure."""

import numpy as np
import pytest

from cowlift_drake.analysis.figures import plot_scalp_maps
from cowlift_drake.analysis.signals import eeg, scalp
from cowlift_drake.errors import AnalysisError

VALUES = {"F3": 4.0, "F4": 2.0, "P3": 1.0, "P4": 3.0}


def test_map_equals_the_values_at_the_electrodes_and_stays_between_them():
    at = np.array([scalp.ELECTRODES_XY[k] for k in VALUES])
    np.testing.assert_array_equal(scalp.idw(VALUES, at), list(VALUES.values()))
    x, y, v = scalp.interpolate(VALUES, n=61)
    inside = x ** 2 + y ** 2 <= 1.0
    assert np.all(np.isfinite(v[inside])) and np.all(np.isnan(v[~inside]))
    assert 1.0 <= np.nanmin(v) and np.nanmax(v) <= 4.0
    # Nearer an electrode, nearer its value: just behind F3 the map is above F4's side.
    assert scalp.idw(VALUES, np.array([-0.44, 0.45])) > scalp.idw(VALUES, np.array([0.44, 0.45]))
    _, _, flat = scalp.interpolate(dict.fromkeys(VALUES, 7.5), n=21)
    np.testing.assert_allclose(flat[np.isfinite(flat)], 7.5)


def test_positions_are_left_right_and_front_back_symmetric():
    (x3, y3), (x4, y4) = scalp.ELECTRODES_XY["F3"], scalp.ELECTRODES_XY["F4"]
    assert x3 == pytest.approx(-x4) and y3 == pytest.approx(y4) and x3 < 0 < y3
    assert scalp.ELECTRODES_XY["P3"][1] == pytest.approx(-y3)
    assert all(np.hypot(*p) < 1.0 for p in scalp.ELECTRODES_XY.values())


@pytest.mark.parametrize("values, match", [
    ({}, "no electrode values"),
    ({"Cz": 1.0}, "no position for electrode"),
    ({"F3": float("nan")}, "non-finite"),
])
def test_bad_values_are_refused(values, match):
    with pytest.raises(AnalysisError, match=match):
        scalp.interpolate(values)


def test_band_powers_agree_with_the_index_powers():
    rng = np.random.default_rng(3)
    fs = 256.0
    t = np.arange(0, 20.0, 1 / fs)
    segments = {name: eeg.filter_eeg(10 * np.sin(2 * np.pi * f0 * t) + rng.normal(0, 2, t.size),
                                     fs)
                for name, f0 in (("F3", 6.0), ("F4", 6.0), ("P3", 10.0), ("P4", 10.0))}
    bands = eeg.band_powers(segments, fs)
    ta = eeg.theta_alpha_powers(segments, fs)
    assert (bands["F3"]["theta"], bands["F4"]["theta"]) == (ta.theta_f3, ta.theta_f4)
    assert (bands["P3"]["alpha"], bands["P4"]["alpha"]) == (ta.alpha_p3, ta.alpha_p4)
    # A 6 Hz rhythm is θ power, a 10 Hz one α power.
    assert bands["F3"]["theta"] > 10 * bands["F3"]["alpha"]
    assert bands["P3"]["alpha"] > 10 * bands["P3"]["theta"]


def test_figure_is_written(tmp_path):
    powers = {k: {"theta": v, "alpha": 5.0 - v} for k, v in VALUES.items()}
    path = plot_scalp_maps([("DMP, trial 1", powers), ("BiTRRT, trial 1", powers)],
                           tmp_path / "scalp.png")
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
