"""``cowlift analyze physio --xdf`` on XDF files as labs get them, written by an independent
writer that follows the XDF specification (``xdf_spec_writer.py``, not the package's code):
amplifiers whose clocks drift, files cut before their end, one session over several files, and
pyxdf's log lines kept off the console."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cowlift_drake.analysis.physio import recording_for
from cowlift_drake.analysis.xdf import load_xdf_study

from .xdf_spec_writer import Clock, Stream, build_xdf, marker_stream, regular_times

ROOT = Path(__file__).resolve().parents[2]
MODE_NAMES = ("dmp", "bitrrt", "dmp_v", "bitrrt_v")


def _session_markers(participant: str, phases, restart_at: float | None = None):
    """Markers (recorder time, text) of a session: ``session_start`` 1 s before the first
    phase, ``rest``/``transport`` start and end markers per phase ``(kind, mode, trial, t0,
    t1)``."""
    first = min(p[3] for p in phases)
    out = [(first - 1.0 if restart_at is None else restart_at,
            f"session_start participant={participant} order=dmp,bitrrt,dmp_v,bitrrt_v run=1")]
    for kind, mode, trial, t0, t1 in phases:
        if kind == "rest":
            out += [(t0, "rest_start"), (t1, "rest_end")]
        else:
            out += [(t0, f"transport_start mode={mode} trial={trial}"),
                    (t1, f"transport_end mode={mode} trial={trial} completed=1")]
    return out


# -- 9. effective sampling rates --------------------------------------------------------------

HOUR_S, EEG_HZ, EEG_PPM, EDA_HZ, EDA_PPM = 3600.0, 500.0, 100.0, 32.0, -60.0
T0_S = 40.0


def _hour_phases():
    """A rest, then 56 transports of 20.37 s every 61.3 s up to the end of the hour, their
    boundaries off every sample grid."""
    phases = [("rest", "rest", 1, 45.1234, 105.6789)]
    for i in range(56):
        t0 = 120.0 + 61.3 * i + 0.017 * i
        phases.append(("transport", MODE_NAMES[i % 4], i // 4 + 1, t0, t0 + 20.37))
    return phases


@pytest.fixture(scope="module")
def drifting_hour(tmp_path_factory):
    """An hour: EEG at 500 Hz nominal whose amplifier runs 100 ppm fast, stamped by a host clock
    2 h ahead and 40 ppm fast; EDA at 32 Hz, 60 ppm slow, on another host (−30 ppm); the markers
    on a third clock. Each signal's one channel is its sample number (float32, exact)."""
    eeg_t = regular_times(T0_S, HOUR_S, EEG_HZ, EEG_PPM)
    eda_t = regular_times(T0_S + 0.3, HOUR_S, EDA_HZ, EDA_PPM)
    streams = [
        Stream("amp-eeg", "EEG", ["eeg_k"], ["microvolts"], EEG_HZ, "float32", eeg_t,
               np.arange(eeg_t.size, dtype=np.float32)[:, None], Clock(7200.0, 40.0),
               stamps="first", jitter_s=2e-4),
        Stream("amp-eda", "EDA", ["eda_k"], ["microsiemens"], EDA_HZ, "float32", eda_t,
               np.arange(eda_t.size, dtype=np.float32)[:, None], Clock(-300.0, -30.0),
               jitter_s=1e-3),
        marker_stream(_session_markers("P01", _hour_phases()), clock=Clock(1234.5, 25.0)),
    ]
    path = build_xdf(streams, offset_noise_s=2e-5).write(
        tmp_path_factory.mktemp("hour") / "sub-P01_run-001.xdf")
    return path, load_xdf_study([path])


def test_an_hour_at_100_ppm_keeps_every_phase_boundary_within_one_sample(drifting_hour):
    """Every phase's first and last-plus-one sample, as the analysis cuts it, is the sample
    whose true time is the marker's true time (±1 sample) in both streams, over the hour."""
    _, study = drifting_hour
    (subject,) = study.subjects
    assert subject == "P01" and len(study.phases) == 57
    truth = {(kind if kind == "rest" else mode, trial): (t0, t1)
             for kind, mode, trial, t0, t1 in _hour_phases()}
    label = {"rest": "rest", "dmp": "DMP", "bitrrt": "BiTRRT", "dmp_v": "DMP_V",
             "bitrrt_v": "BiTRRT_V"}
    truth = {(label[m], trial): t for (m, trial), t in truth.items()}
    worst = {}
    for channel, f_true, start in (("eeg_k", EEG_HZ * (1 + EEG_PPM * 1e-6), T0_S),
                                   ("eda_k", EDA_HZ * (1 + EDA_PPM * 1e-6), T0_S + 0.3)):
        recs = [r for r in study.recordings[subject] if r.has(channel)]
        assert len(recs) == 1
        assert recs[0].sampling_rate_hz == pytest.approx(f_true, rel=1e-6)
        errors = []
        for p in study.phases:
            t0, t1 = truth[(p.mode, p.trial)]
            assert p.start_s == pytest.approx(t0, abs=1e-4)   # the markers, synchronised
            rec = recording_for(recs, p)
            cut = rec.sample_range(p.start_s, p.end_s)
            k = rec.channel(channel)
            first = math.ceil((t0 - start) * f_true)
            stop = math.ceil((t1 - start) * f_true)
            errors += [float(k[cut.start]) - first, float(k[cut.stop]) - stop]
        worst[channel] = max(abs(e) for e in errors)
    print(f"worst boundary error [samples]: {worst}")
    assert worst["eeg_k"] <= 1 and worst["eda_k"] <= 1, worst
