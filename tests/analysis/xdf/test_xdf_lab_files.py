"""``cowlift analyze physio --xdf`` on XDF files as labs get them, written by an independent
writer that follows the XDF specification (``xdf_spec_writer.py``, not the package's code):
amplifiers whose clocks drift, files cut before their end, one session over several files, and
pyxdf's log lines kept off the console."""

from __future__ import annotations

import logging
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cowlift_drake.analysis.physio import analyze_physio, recording_for
from cowlift_drake.analysis.xdf.chunks import read_layout
from cowlift_drake.analysis.xdf.reader import XdfStreams, load_xdf_study
from cowlift_drake.cli import main
from cowlift_drake.errors import AnalysisError

from .xdf_spec_writer import (
    SAMPLES,
    Clock,
    Stream,
    build_xdf,
    marker_stream,
    regular_times,
)

ROOT = Path(__file__).resolve().parents[3]
MODE_NAMES = ("dmp", "bitrrt", "dmp_v", "bitrrt_v")


ORDER = "dmp,bitrrt,dmp_v,bitrrt_v"


def _session_markers(participant: str, phases, run: int = 1, order: str = ORDER):
    """Markers (recorder time, text) of a session: ``session_start`` 1 s before the first
    phase, ``rest``/``transport`` start and end markers per phase ``(kind, mode, trial, t0,
    t1)``."""
    first = min(p[3] for p in phases)
    out = [(first - 1.0, f"session_start participant={participant} order={order} run={run}")]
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


# -- a lab session's streams --------------------------------------------------------------------

EEG_CHANNELS = ("F3", "F4", "P3", "P4")
LEVEL = {"rest": 2.0, "dmp": 6.0, "bitrrt": 4.0, "dmp_v": 5.0, "bitrrt_v": 3.0}


def _signals(t_eeg: np.ndarray, t_eda: np.ndarray, phases, seed: int):
    """EEG (θ at F3/F4, α at P3/P4, µV) and EDA (a tonic level per phase, µS) at the samples'
    true times."""
    rng = np.random.default_rng(seed)
    theta, alpha = np.sin(2 * np.pi * 6.0 * t_eeg), np.sin(2 * np.pi * 10.0 * t_eeg)
    eeg = np.column_stack([8 * theta + 2 * alpha, 7 * theta + 2 * alpha, 2 * theta + 9 * alpha,
                           3 * theta + 8 * alpha]) + rng.normal(0, 1.5, (t_eeg.size, 4))
    level = np.full(t_eda.size, 1.0)
    for _, mode, _, t0, t1 in phases:
        level[(t_eda >= t0) & (t_eda < t1)] = LEVEL[mode]
    return eeg, (level + rng.normal(0, 0.01, t_eda.size))[:, None]


#: The EEG's, the EDA's and the markers' host clocks against the recorder's (constant offsets:
#: the reference of :func:`_reference` is at the nominal rates; item 9's test drifts).
LAB_CLOCKS = (Clock(300.0), Clock(-50.0), Clock(12.0))


def _lab_streams(t0: float, t1: float, phases, *, seed: int = 1, markers=None,
                 clocks=LAB_CLOCKS, keep=None):
    """EEG at 256 Hz, EDA at 32 Hz from ``t0`` to ``t1`` (recorder time; ``keep``: a mask
    function of the times, False = no sample: a gap), and the session's markers."""
    eeg_clock, eda_clock, marker_clock = clocks
    t_eeg, t_eda = regular_times(t0, t1 - t0, 256.0), regular_times(t0, t1 - t0, 32.0)
    eeg, eda = _signals(t_eeg, t_eda, phases, seed)
    if keep is not None:
        k1, k2 = keep(t_eeg), keep(t_eda)
        t_eeg, eeg, t_eda, eda = t_eeg[k1], eeg[k1], t_eda[k2], eda[k2]
    return [Stream("bio-eeg", "EEG", list(EEG_CHANNELS), ["microvolts"] * 4, 256.0, "float32",
                   t_eeg, eeg, eeg_clock),
            Stream("bio-eda", "EDA", ["EDA"], ["microsiemens"], 32.0, "float32", t_eda, eda,
                   eda_clock),
            marker_stream(markers if markers is not None else
                          _session_markers("P01", phases), clock=marker_clock)]


def _phases(t0: float, modes, trial: int = 1, rest: bool = True):
    """A 10 s rest (if ``rest``) then a 5 s transport per mode every 8 s, from ``t0`` (+ 13.7
    ms: no boundary on a sample, where clock synchronisation's µs decide the side)."""
    t0 += 0.0137
    out = [("rest", "rest", 1, t0, t0 + 10.0)] if rest else []
    for i, mode in enumerate(modes):
        s = t0 + (12.0 if rest else 0.0) + 8.0 * i
        out.append(("transport", mode, trial, s, s + 5.0))
    return out


def _reference(streams_by_file, phases_by_file):
    """The analysis of the same signals (as the float32 the files hold) and phases handed over
    directly (recordings at their true rate and start, phases at their true times): what the
    files must give."""
    from cowlift_drake.analysis.phases import Phase
    from cowlift_drake.analysis.physio import PhysioStudy, analyze_physio
    from cowlift_drake.analysis.recording import Recording

    label = {"rest": "rest", "dmp": "DMP", "bitrrt": "BiTRRT", "dmp_v": "DMP_V",
             "bitrrt_v": "BiTRRT_V"}
    recs, phases = [], []
    for streams, file_phases in zip(streams_by_file, phases_by_file, strict=True):
        for s in streams[:2]:
            rate = s.nominal_srate
            recs.append(Recording(Path(s.name), rate, float(s.times[0]),
                                  {c: np.asarray(s.values, np.float32).astype(float)[:, j]
                                   for j, c in enumerate(s.labels)},
                                  dict(zip(s.labels, s.units, strict=True))))
        phases += [Phase("P01", label[m], trial, t0, t1) for _, m, trial, t0, t1 in file_phases]
    return {(r.phase.mode, r.phase.trial): r
            for r in analyze_physio(PhysioStudy({"P01": recs}, phases)).phases}


def _assert_same(results, reference, rtol=1e-9):
    got = {(r.phase.mode, r.phase.trial): r for r in results.phases}
    assert set(got) == set(reference)
    for key, r in got.items():
        np.testing.assert_allclose([r.scl_uS, r.index], [reference[key].scl_uS,
                                                         reference[key].index], rtol=rtol,
                                   err_msg=str(key))


def _by_key(results):
    return {(r.phase.mode, r.phase.trial): r for r in results.phases}


def _cli(*args, debug: bool = False):
    """``cowlift [--debug] analyze physio ARGS`` in a process of its own (its real stderr)."""
    argv = [sys.executable, "-m", "cowlift_drake.cli", *(["--debug"] if debug else []),
            "analyze", "physio", *map(str, args)]
    return subprocess.run(argv, capture_output=True, text=True, cwd=ROOT, timeout=300)


# -- 10. truncated files --------------------------------------------------------------------

def _session_file(drift: bool = True):
    """P01: rest 20–30 s, then dmp, bitrrt, dmp_v, bitrrt_v transports of 5 s every 8 s from
    32 s; EEG and EDA from 15 to 70 s; with ``drift`` the hosts' clocks drift (+20, −15, +5
    ppm; offsets measured with 10 µs of noise), else :data:`LAB_CLOCKS`."""
    phases = _phases(20.0, MODE_NAMES)
    clocks = (Clock(300.0, 20.0), Clock(-50.0, -15.0), Clock(12.0, 5.0)) if drift \
        else LAB_CLOCKS
    streams = _lab_streams(15.0, 70.0, phases, clocks=clocks)
    return phases, streams, build_xdf(streams, offset_noise_s=1e-5 if drift else 0.0)


def test_a_file_cut_after_its_last_marker_is_refused_unless_allowed(tmp_path, capsys, caplog):
    """No StreamFooter (the recorder died after the last marker; every chunk whole): pyxdf
    reads it without a word; the command says it was cut (exit 2, one line, nothing written);
    ``--allow-truncated`` analyses it — the values of the whole file — and says so."""
    _, _, xdf = _session_file()
    whole = xdf.write(tmp_path / "whole.xdf")
    cut = xdf.without_footers().write(tmp_path / "sub-P01_run-001.xdf")
    import pyxdf

    with caplog.at_level(logging.WARNING, logger="pyxdf"):
        pyxdf.load_xdf(str(cut))
    assert not caplog.records          # the premise: pyxdf says nothing
    out = tmp_path / "r"
    assert main(["analyze", "physio", "--xdf", str(cut), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cowlift analyze: error: ") and err.count("\n") == 1
    assert f"{cut}: the file was cut before its end: no StreamFooter for streams 'bio-eeg', " \
           "'bio-eda', 'cowlift-markers'" in err and "--allow-truncated" in err
    assert not out.exists()
    assert main(["analyze", "physio", "--xdf", str(cut), "--out", str(out),
                 "--allow-truncated"]) == 0
    report = (out / "report.md").read_text(encoding="utf-8")
    assert f"{cut}: the file was cut before its end" in report
    assert "analysed what it holds (--allow-truncated)" in report
    got = analyze_physio(load_xdf_study([cut], XdfStreams(allow_truncated=True)))
    assert len(got.phases) == 5
    _assert_same(got, _by_key(analyze_physio(load_xdf_study([whole]))))


def test_a_file_cut_in_the_middle_of_a_chunk_during_a_transport(tmp_path, capsys, caplog):
    """Cut in the middle of the EEG's Samples chunk at 50 s (during dmp_v, 48–53 s): pyxdf logs
    "likely XDF file corruption" and returns; the command refuses it in one line; allowed, the
    phases before the cut give the values of the signals up to the cut, dmp_v (cut during it)
    is left out and said so, bitrrt_v was never recorded."""
    phases, streams, xdf = _session_file(drift=False)
    chunk = xdf.first_after(SAMPLES, 1, 50.0)
    cut = xdf.write(tmp_path / "cut.xdf", (chunk.start + chunk.end) // 2)
    import pyxdf

    with caplog.at_level(logging.ERROR, logger="pyxdf"):
        pyxdf.load_xdf(str(cut))
    assert any("likely XDF file corruption" in r.getMessage() for r in caplog.records)
    layout = read_layout(cut)
    assert layout.complete_end == chunk.start and "cut in the middle of it" in layout.cut
    assert "Samples of stream 'bio-eeg'" in layout.cut
    out = tmp_path / "r"
    assert main(["analyze", "physio", "--xdf", str(cut), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(cut) in err and "cut in the middle" in err
    assert not out.exists()
    study = load_xdf_study([cut], XdfStreams(allow_truncated=True))
    got = analyze_physio(study)
    assert sorted(_by_key(got)) == [("BiTRRT", 1), ("DMP", 1), ("rest", 1)]
    left = [n for n in study.notes if "transport dmp_v trial 1" in n]
    assert len(left) == 1 and "left out (the file was cut during it)" in left[0]
    # the reference: the same signals, as far as the file holds them
    held = {r.path.name.split("stream ")[1].rstrip(")"): r.n_samples
            for r in study.recordings["P01"]}
    short = [Stream(s.name, s.type, s.labels, s.units, s.nominal_srate, s.channel_format,
                    s.times[:held[s.name]], s.values[:held[s.name]]) for s in streams[:2]]
    assert max(s.times[-1] for s in short) < 50.0
    _assert_same(got, _reference([short], [phases[:3]]))
    assert main(["analyze", "physio", "--xdf", str(cut), "--out", str(out),
                 "--allow-truncated"]) == 0
    report = (out / "report.md").read_text(encoding="utf-8")
    assert left[0] in report and "cut in the middle of it" in report


def test_every_cut_point_is_found(tmp_path):
    """A small file (Samples chunks with 8-byte length fields, the others 1 or 4) cut at every
    chunk boundary and inside every chunk: the layout says where its complete chunks end and
    that it was cut; loading it is an AnalysisError of one line naming the file (allowed: that,
    or a study), never another exception."""
    phases = [("rest", "rest", 1, 1.0, 3.0), ("transport", "dmp", 1, 3.5, 6.0)]
    xdf = build_xdf(_lab_streams(0.5, 7.0, phases), samples_length_width=8)
    assert {xdf.data[c.start] for c in xdf.chunks} == {1, 4, 8}
    whole = xdf.write(tmp_path / "whole.xdf")
    assert read_layout(whole).cut == "" and read_layout(whole).complete_end == len(xdf.data)
    starts = [c.start for c in xdf.chunks]
    points = sorted({n for c in xdf.chunks for n in (c.start, c.start + 1, c.start + 2,
                                                       c.start + 5, (c.start + c.end) // 2,
                                                       c.end - 1)} - {len(xdf.data)})
    loaded = refused = 0
    for n in points:
        path = xdf.write(tmp_path / f"cut{n}.xdf", n)
        if n < 4:
            with pytest.raises(AnalysisError, match="not an XDF file"):
                read_layout(path)
            continue
        layout = read_layout(path)
        assert layout.cut or not layout.streams, n      # no stream yet: nothing to analyse
        assert layout.complete_end == max(s for s in [*starts, len(xdf.data)] if s <= n), n
        if n % 7 and n not in starts:
            continue    # load a sample of them (pyxdf takes ~0.1 s a file)
        for allow in (False, True):
            try:
                load_xdf_study([path], XdfStreams(allow_truncated=allow))
                assert allow, n
                loaded += 1
            except AnalysisError as exc:
                assert "\n" not in str(exc) and str(path) in str(exc), (n, exc)
                refused += allow
    assert loaded and refused


# -- 11. one session over several files ------------------------------------------------------

def _transport_markers(phases):
    return [m for m in _session_markers("P01", phases) if not m[1].startswith("session_start")]


def _two_runs(tmp_path, run2_modes=("dmp_v", "bitrrt_v"), order2: str = ORDER):
    """run-001: P01's rest, dmp, bitrrt, then dmp_v started at 48 s — the session was killed
    and LabRecorder stopped (the file is closed); run-002, 50 s later: the session restarted
    (``session_start ... run=2``) and ran ``run2_modes`` from 100 s. The devices ran on (the
    same clocks)."""
    p1 = _phases(20.0, ("dmp", "bitrrt"))
    m1 = [*_session_markers("P01", p1), (48.0, "transport_start mode=dmp_v trial=1")]
    s1 = _lab_streams(15.0, 50.0, p1, markers=m1, seed=1)
    p2 = _phases(100.0, run2_modes, rest=False)
    m2 = [(98.0, f"session_start participant=P01 order={order2} run=2"),
          *_transport_markers(p2)]
    s2 = _lab_streams(95.0, 118.0, p2, markers=m2, seed=2)
    tmp_path.mkdir(parents=True, exist_ok=True)
    f1 = build_xdf(s1).write(tmp_path / "sub-P01_run-001.xdf")
    f2 = build_xdf(s2).write(tmp_path / "sub-P01_run-002.xdf")
    return (f1, s1, p1), (f2, s2, p2)


def test_one_session_over_two_files(tmp_path, capsys):
    """``--xdf run-002 run-001`` (any order): one participant, the phases of both files each
    analysed in its own file — the values of the signals and phases handed over directly —,
    the transport interrupted at the end of run-001 left out (it ran again in run-002), and
    both said in report.md. A second participant's file stays a subject of its own."""
    (f1, s1, p1), (f2, s2, p2) = _two_runs(tmp_path)
    other = build_xdf(_lab_streams(15.0, 50.0, _phases(20.0, ("bitrrt",)), seed=3, markers=[
        (m[0], m[1].replace("P01", "P02")) for m in _session_markers(
            "P02", _phases(20.0, ("bitrrt",)))])).write(tmp_path / "sub-P02_run-001.xdf")
    study = load_xdf_study([f2, f1])
    assert study.subjects == ["P01"]
    _assert_same(analyze_physio(study), _reference([s1, s2], [p1, p2]))
    interrupted = [n for n in study.notes if "was interrupted" in n]
    assert len(interrupted) == 1 and interrupted[0].startswith(str(f1))
    assert "transport dmp_v trial 1 started at 48.000 s" in interrupted[0]
    assert f"the session restarted in {f2} at 98.000 s): left out; its run in {f2}" \
           in interrupted[0]
    session = [n for n in study.notes if "one session over 2 files" in n]
    assert len(session) == 1 and session[0].index(str(f1)) < session[0].index(str(f2))
    out = tmp_path / "r"
    assert main(["analyze", "physio", "--xdf", str(f2), str(other), str(f1), "--out",
                 str(out)]) == 0
    rows = (out / "physio_phases.csv").read_text().splitlines()[1:]
    assert sorted(r.split(",")[0] for r in rows) == ["P01"] * 5 + ["P02"] * 2
    report = (out / "report.md").read_text(encoding="utf-8")
    assert interrupted[0] in report and session[0] in report


def _refused(args, *parts, capsys):
    assert main(["analyze", "physio", "--xdf", *map(str, args), "--out",
                 str(args[0].parent / "r")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cowlift analyze: error: ") and err.count("\n") == 1, err
    for part in parts:
        assert str(part) in err, err
    assert not (args[0].parent / "r").exists()
    return err


def test_files_that_do_not_belong_together_are_refused(tmp_path, capsys):
    """A phase in both files, the same file twice (or a copy of it: they overlap in time),
    another mode order, and the first file alone (a transport left open and no file that
    restarts the session): one line each, naming the files."""
    (f1, _, _), (f2, _, _) = _two_runs(tmp_path / "twice", run2_modes=("bitrrt", "dmp_v"))
    _refused([f1, f2], f1, f2, "BiTRRT trial 1", "a phase recorded twice", capsys=capsys)
    (f1, _, _), (f2, _, _) = _two_runs(tmp_path / "order", order2="bitrrt,dmp,dmp_v,bitrrt_v")
    _refused([f2, f1], f1, f2, "mode order", "not one session", capsys=capsys)
    _refused([f1, f1], f1, "given twice", capsys=capsys)
    g = f2.with_name("copy-of-run-001.xdf")
    g.write_bytes(f1.read_bytes())
    _refused([f1, g], f1, g, "overlap in time", capsys=capsys)
    _refused([f1], f1, "transport dmp_v trial 1 started at 48.000000 s has no transport_end",
             capsys=capsys)


# -- 12. library logging ---------------------------------------------------------------------

def test_pyxdf_log_lines_stay_off_the_console_outside_debug(tmp_path):
    """Through the real command (its own process, its real stderr): a file whose streams have
    a gap (pyxdf warns "Segments and clock-segments differ"), a cut file and a file with a
    damaged Samples chunk (pyxdf logs "likely XDF file corruption") give no pyxdf line on stderr
    — nothing at all on success, one line on error —, and ``--debug`` shows pyxdf's lines."""
    phases = _phases(20.0, MODE_NAMES)
    gappy = build_xdf(_lab_streams(15.0, 70.0, phases, keep=lambda t: (t < 30.5) | (t > 31.7))
                      ).write(tmp_path / "gap.xdf")
    run = _cli("--xdf", gappy, "--out", tmp_path / "r1")
    assert run.returncode == 0 and run.stderr == "", run.stderr
    assert "no samples for" in run.stdout            # the gap is the command's own note
    run = _cli("--xdf", gappy, "--out", tmp_path / "r2", debug=True)
    assert run.returncode == 0 and "Segments and clock-segments differ" in run.stderr

    _, _, xdf = _session_file()
    chunk = xdf.first_after(SAMPLES, 1, 50.0)
    cut = xdf.write(tmp_path / "cut.xdf", (chunk.start + chunk.end) // 2)
    run = _cli("--xdf", cut, "--out", tmp_path / "r3")
    assert run.returncode == 2 and run.stderr.count("\n") == 1
    assert run.stderr.startswith(f"cowlift analyze: error: {cut}: the file was cut")
    run = _cli("--xdf", cut, "--out", tmp_path / "r4", "--allow-truncated")
    assert run.returncode == 0 and run.stderr == "", run.stderr

    # a damaged NumSamples field in the Samples chunk of the EEG at 63 s (after every phase):
    # pyxdf skips to the next Boundary chunk and logs it
    chunk = xdf.first_after(SAMPLES, 1, 63.0)
    count_at = chunk.start + 1 + xdf.data[chunk.start] + 2 + 4
    damaged = xdf.patched(count_at, b"\x02").write(tmp_path / "damaged.xdf")
    assert read_layout(damaged).cut == ""            # every chunk's frame is whole
    run = _cli("--xdf", damaged, "--out", tmp_path / "r5")
    assert run.returncode == 2 and run.stderr.count("\n") == 1, run.stderr
    assert f"{damaged}: the file is damaged: pyxdf could not read all of it" in run.stderr
    assert not (tmp_path / "r5").exists()
    run = _cli("--xdf", damaged, "--out", tmp_path / "r6", "--allow-truncated")
    assert run.returncode == 0 and run.stderr == "", run.stderr
    assert "pyxdf could not read all of it" in (tmp_path / "r6" / "report.md").read_text(
        encoding="utf-8")
    run = _cli("--xdf", damaged, "--out", tmp_path / "r7", "--allow-truncated", debug=True)
    assert run.returncode == 0 and "likely XDF file corruption" in run.stderr


def test_library_output_keeps_the_packages_own_lines(capsys):
    """Outside --debug a library's log record and warning are dropped, the package's own
    warning line is printed as before (the bridges' status lines)."""
    import warnings

    from cowlift_drake.cli import library_output

    with library_output(debug=False):
        logging.getLogger("pyxdf.pyxdf").warning("Stream 1: Segments and clock-segments differ")
        logging.getLogger("cowlift_drake.hardware").warning("bridge: link lost")
        warnings.warn_explicit("a library warning", UserWarning, "lib.py", 1, module="lib")
    err = capsys.readouterr().err
    assert err == "bridge: link lost\n"
    assert not [h for h in logging.getLogger().handlers
                if type(h).__name__ == "_PackageRecordsToStderr"]


def test_an_effective_rate_a_hair_below_32_hz_smooths_as_32_hz():
    """The EDA's 0.75 s smoothing at an effective rate 0.1 ppm below 32 Hz (a clock fit's noise)
    is 24 samples, as at 32 Hz (``int(23.9999976)`` would be 23); 100 ppm below it is 23."""
    from cowlift_drake.analysis.signals import eda

    x = np.random.default_rng(0).normal(5.0, 0.1, 2000)
    np.testing.assert_allclose(eda.eda_smooth(x, 32.0 * (1 - 1e-7)), eda.eda_smooth(x, 32.0),
                               rtol=1e-15)
    assert not np.allclose(eda.eda_smooth(x, 32.0 * (1 - 1e-4)), eda.eda_smooth(x, 32.0))
