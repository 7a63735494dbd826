"""``cowlift analyze physio --xdf``: XDF files written with the package's XDF writer (the format
pyxdf reads) give the same per-phase values as the CSV inputs of the same signals; a marker
without its pair, a phase outside a stream and a missing stream are one-line errors naming the
file and the stream."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cowlift_drake.analysis.physio import PhysioStudy, analyze_physio, load_study
from cowlift_drake.analysis.recording import Recording
from cowlift_drake.analysis.synthetic import PhysioExampleSpec, make_physio_example
from cowlift_drake.analysis.xdf.reader import XdfStreams, load_xdf_study
from cowlift_drake.cli import main
from cowlift_drake.errors import AnalysisError
from cowlift_drake.lab.markers import format_marker
from cowlift_drake.lab.xdf_writer import XdfWriter, footer_xml
from cowlift_drake.modes import MODES

ROOT = Path(__file__).resolve().parents[3]
LABEL_TO_NAME = {m.label: m.name for m in MODES}


def _info_xml(name: str, kind: str, labels, units, rate: float, fmt: str) -> str:
    chans = "".join(f"<channel><label>{label}</label><unit>{u}</unit></channel>"
                    for label, u in zip(labels, units, strict=True))
    return (f'<?xml version="1.0"?><info><name>{name}</name><type>{kind}</type>'
            f"<channel_count>{len(labels)}</channel_count><nominal_srate>{rate}</nominal_srate>"
            f"<channel_format>{fmt}</channel_format><source_id>{name}</source_id>"
            f"<desc><channels>{chans}</channels></desc></info>")


def write_xdf(path: Path, streams: list[tuple[str, str, list, list, float, str, list, list]],
              offset_s: float = 0.0) -> Path:
    """streams: (name, type, labels, units, rate, format, stamps, values); every stream with
    two ClockOffset measurements of ``offset_s``."""
    with open(path, "wb") as f:
        w = XdfWriter(f)
        for k, (name, kind, labels, units, rate, fmt, _, _) in enumerate(streams, 1):
            w.stream_header(k, _info_xml(name, kind, labels, units, rate, fmt))
        for k, (*_, fmt, stamps, values) in enumerate(streams, 1):
            for i in range(0, len(stamps), 500):
                w.samples(k, fmt, stamps[i:i + 500], values[i:i + 500])
            t0, t1 = (stamps[0], stamps[-1]) if len(stamps) else (0.0, 1.0)
            w.clock_offset(k, t0, offset_s)
            w.clock_offset(k, t1, offset_s)
            w.stream_footer(k, footer_xml(t0, t1, len(stamps), [(t0, offset_s)]))
    return path


def _example(tmp_path: Path):
    spec = PhysioExampleSpec(n_subjects=1, trials=1, rest_s=6.0, transport_s=4.0, gap_s=2.0,
                             lead_s=1.0)
    folder = make_physio_example(tmp_path / "csv", spec)
    return folder, load_study([folder])


def _streams_from_csv(study, markers):
    (subject,) = study.subjects
    eeg = next(r for r in study.recordings[subject] if r.has("F3"))
    eda = next(r for r in study.recordings[subject] if r.has("EDA"))
    chans = ("F3", "F4", "P3", "P4")
    return [
        ("cowlift-markers", "Markers", ["marker"], [""], 0.0, "string",
         [t for t, _ in markers], [[m] for _, m in markers]),
        ("dev-eeg", "EEG", list(chans), ["microvolts"] * 4, eeg.sampling_rate_hz, "double64",
         list(eeg.time_s), np.column_stack([eeg.channel(c) for c in chans])),
        ("dev-eda", "EDA", ["EDA"], ["microsiemens"], eda.sampling_rate_hz, "double64",
         list(eda.time_s), eda.channel("EDA")[:, None]),
    ]


def _markers(study):
    out = [(0.5, format_marker("session_start", participant=study.subjects[0]))]
    for p in sorted(study.phases, key=lambda p: p.start_s):
        if p.is_rest:
            out += [(p.start_s, "rest_start"), (p.end_s, "rest_end")]
        else:
            name = LABEL_TO_NAME[p.mode]
            out += [(p.start_s, format_marker("transport_start", mode=name, trial=p.trial)),
                    (p.end_s, format_marker("transport_end", mode=name, trial=p.trial))]
    return out


def test_xdf_gives_the_csv_pipelines_values(tmp_path):
    _, study = _example(tmp_path)
    xdf = write_xdf(tmp_path / "s.xdf", _streams_from_csv(study, _markers(study)))
    reference = {(r.phase.mode, r.phase.trial): r for r in analyze_physio(study).phases}
    for sync, dejitter in ((True, True), (False, False)):
        got = analyze_physio(load_xdf_study([xdf], XdfStreams(
            synchronize_clocks=sync, dejitter_timestamps=dejitter)))
        assert len(got.phases) == len(reference) == 5
        for r in got.phases:
            ref = reference[(r.phase.mode, r.phase.trial)]
            assert r.phase.start_s == pytest.approx(ref.phase.start_s, abs=1e-9)
            np.testing.assert_allclose([r.scl_uS, r.index], [ref.scl_uS, ref.index], rtol=1e-9)


def test_clock_offsets_move_every_stream(tmp_path):
    """A constant recorded offset shifts markers and signals alike: the same values."""
    _, study = _example(tmp_path)
    xdf = write_xdf(tmp_path / "s.xdf", _streams_from_csv(study, _markers(study)), 12.5)
    got = load_xdf_study([xdf])
    assert min(p.start_s for p in got.phases) == pytest.approx(
        min(p.start_s for p in study.phases) + 12.5)
    ref = sorted(r.scl_uS for r in analyze_physio(study).phases)
    np.testing.assert_allclose(sorted(r.scl_uS for r in analyze_physio(got).phases), ref,
                               rtol=1e-9)


def _expect(tmp_path, streams, *parts, options=None):
    xdf = write_xdf(tmp_path / "bad.xdf", streams)
    with pytest.raises(AnalysisError) as info:
        analyze_physio(load_xdf_study([xdf], options))
    message = str(info.value)
    assert "\n" not in message and str(xdf) in message
    for part in parts:
        assert part in message, message


def test_unpaired_marker_is_one_line_naming_file_and_stream(tmp_path):
    _, study = _example(tmp_path)
    markers = [m for m in _markers(study) if not m[1].startswith("transport_end")]
    _expect(tmp_path, _streams_from_csv(study, markers), "stream 'cowlift-markers'",
            "has no transport_end")


def test_phase_outside_a_stream(tmp_path):
    _, study = _example(tmp_path)
    markers = [*_markers(study), (900.0, "transport_start mode=dmp trial=9"),
               (901.0, "transport_end mode=dmp trial=9")]
    _expect(tmp_path, _streams_from_csv(study, markers), "(stream dev-", "outside the recording")


def test_missing_stream(tmp_path):
    _, study = _example(tmp_path)
    streams = [s for s in _streams_from_csv(study, _markers(study)) if s[1] != "EDA"]
    _expect(tmp_path, streams, "no stream of type 'EDA'")
    _expect(tmp_path, _streams_from_csv(study, _markers(study)), "no stream named 'bio-eeg'",
            options=XdfStreams(eeg_stream="bio-eeg"))


def test_cli_one_line_error(tmp_path):
    _, study = _example(tmp_path)
    xdf = write_xdf(tmp_path / "s.xdf", [s for s in _streams_from_csv(study, _markers(study))
                                         if s[1] != "EEG"])
    proc = subprocess.run([sys.executable, "-m", "cowlift_drake.cli", "analyze", "physio",
                           "--xdf", str(xdf), "--out", str(tmp_path / "r")],
                          capture_output=True, text=True, env={"PYTHONPATH": str(ROOT)},
                          timeout=300)
    assert proc.returncode == 2
    assert proc.stderr.startswith("cowlift analyze: error: ") and proc.stderr.count("\n") == 1
    assert str(xdf) in proc.stderr and "'EEG'" in proc.stderr


def _cut(streams, t0: float, t1: float):
    """The streams without their samples in [t0, t1) (markers kept): the outlets gone while
    the session was down."""
    out = []
    for name, kind, labels, units, rate, fmt, stamps, values in streams:
        if kind != "Markers":
            keep = [i for i, t in enumerate(stamps) if not t0 <= t < t1]
            stamps, values = [stamps[i] for i in keep], np.asarray(values)[keep]
        out.append((name, kind, labels, units, rate, fmt, stamps, values))
    return out


def test_session_interrupted_and_resumed_under_one_recording(tmp_path, capsys):
    """Killed at the start of a transport, resumed 1.5 s later: the streams have a gap; the
    complete phases are analysed in their segments (exactly as recordings split at the gap),
    the interrupted transport is left out, and both are said in the notes."""
    _, study = _example(tmp_path)
    phases = sorted(study.phases, key=lambda p: p.start_s)
    before, after = phases[1], phases[2]      # the gap of 2 s between two transports
    t0, t1 = before.end_s + 0.2, after.start_s - 0.2
    subject, mode = study.subjects[0], LABEL_TO_NAME[after.mode]
    markers = sorted([*_markers(study),
                      (t0 - 0.1, format_marker("transport_start", mode=mode, trial=after.trial)),
                      (t1 + 0.05, format_marker("session_start", participant=subject))])
    xdf = write_xdf(tmp_path / "s.xdf", _cut(_streams_from_csv(study, markers), t0, t1))
    got = load_xdf_study([xdf])
    interrupted = [n for n in got.notes if "was interrupted" in n]
    assert len(interrupted) == 1 and f"transport {mode} trial {after.trial}" in interrupted[0]
    assert "left out; its run at" in interrupted[0] and str(xdf) in interrupted[0]
    gaps = [n for n in got.notes if "no samples for" in n]
    assert len(gaps) == 2 and all("started again" in n for n in gaps)   # EEG and EDA
    assert sorted(r.path.name.endswith("segment 2 of 2)") for r in got.recordings[subject]) \
        == [False, False, True, True]
    # the reference: the CSV recordings cut at the same gap (two files per signal)
    split = []
    for rec in study.recordings[subject]:
        for lo, hi in ((-np.inf, t0), (t1, np.inf)):
            k = np.flatnonzero((rec.time_s >= lo) & (rec.time_s < hi))
            split.append(Recording(rec.path, rec.sampling_rate_hz, float(rec.time_s[k[0]]),
                                   {c: v[k] for c, v in rec.channels.items()}, rec.units))
    reference = {(r.phase.mode, r.phase.trial): r for r in analyze_physio(
        PhysioStudy({subject: split}, study.phases)).phases}
    results = analyze_physio(got)
    assert len(results.phases) == len(reference) == 5
    assert results.notes == got.notes
    for r in results.phases:
        ref = reference[(r.phase.mode, r.phase.trial)]
        assert r.phase.start_s == pytest.approx(ref.phase.start_s, abs=1e-9)
        np.testing.assert_allclose([r.scl_uS, r.index], [ref.scl_uS, ref.index], rtol=1e-9)
    # the command: exit 0, the notes printed and in the report
    assert main(["analyze", "physio", "--xdf", str(xdf), "--out", str(tmp_path / "r")]) == 0
    printed = [line for line in capsys.readouterr().out.splitlines() if line.startswith("note: ")]
    assert printed == [f"note: {n}" for n in got.notes]
    report = (tmp_path / "r" / "report.md").read_text(encoding="utf-8")
    assert "## Left out and cut" in report and interrupted[0] in report


def test_phase_across_a_gap_and_overlapping_recordings_are_refused(tmp_path):
    _, study = _example(tmp_path)
    p = sorted(study.phases, key=lambda p: p.start_s)[2]
    mid = 0.5 * (p.start_s + p.end_s)
    _expect(tmp_path, _cut(_streams_from_csv(study, _markers(study)), mid - 0.6, mid + 0.6),
            "spans the gap between", "segment 1 of 2", "segment 2 of 2")
    subject = study.subjects[0]
    twice = PhysioStudy({subject: [*study.recordings[subject], *study.recordings[subject]]},
                        study.phases)
    with pytest.raises(AnalysisError, match="in several files that overlap in time"):
        analyze_physio(twice)
