"""``cowlift record-lsl``: a real recorder process on loopback LSL outlets; its XDF files load with
pyxdf (with and without clock synchronisation and dejittering) and hold what was pushed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pylsl
import pyxdf

from cowlift_drake.lab.lsl_outlets import MarkerOutlet, stream_info
from cowlift_drake.lab.xdf_writer import chunk, samples_content, varlen
from tests.lab.lsl_helpers import unique

ROOT = Path(__file__).resolve().parents[2]


def _start_recorder(out: Path, *names: str, extra=()) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "cowlift_drake.cli", "record-lsl", "--out", str(out),
           "--resolve-timeout-s", "30", *extra]
    for n in names:
        cmd += ["--stream", n]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env)


def _wait_ready(proc: subprocess.Popen, timeout_s: float = 60.0) -> None:
    line = proc.stdout.readline()   # "recording ..." once every inlet is open
    assert line.startswith("recording"), (line, proc.stderr.read() if proc.poll() else "")


def test_varlen_and_chunk_layout():
    assert varlen(5) == b"\x01\x05"
    assert varlen(300) == b"\x04" + (300).to_bytes(4, "little")
    assert varlen(2**33) == b"\x08" + (2**33).to_bytes(8, "little")
    body = samples_content(7, "string", [1.5], [["a b"]])
    assert body[:4] == (7).to_bytes(4, "little") and body[4:6] == b"\x01\x01"
    assert chunk(3, body)[:2] == varlen(len(body) + 2)


def test_recorder_process_writes_a_file_pyxdf_reads(tmp_path):
    markers_name, eeg_name = unique("cowlift-markers"), unique("test-eeg")
    markers = MarkerOutlet(markers_name, source_id=markers_name)
    fs = 256.0
    eeg = pylsl.StreamOutlet(stream_info(eeg_name, "EEG", [("F3", "microvolts"),
                                                            ("P3", "microvolts")],
                                         fs, "float32", eeg_name))
    out = tmp_path / "rec.xdf"
    proc = _start_recorder(out, markers_name, eeg_name)
    try:
        _wait_ready(proc)
        t0 = pylsl.local_clock()
        n = 600
        data = np.column_stack([np.arange(n), -np.arange(n)]).astype(np.float32)
        stamps = t0 + np.arange(n) / fs
        for k in range(0, n, 32):
            eeg.push_chunk(data[k:k + 32].tolist(), stamps[k:k + 32].tolist())
        sent = [markers.push("rest_start", t0 + 0.1),
                markers.push("transport_start", t0 + 1.0, mode="dmp_v", trial=1)]
        time.sleep(1.0)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            stdout, stderr = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()          # never left running after the test
            stdout, stderr = proc.communicate(timeout=10)
            raise AssertionError(
                f"record-lsl did not stop within 60 s of SIGINT:\n{stderr}") from None
    assert proc.returncode == 0, stderr
    assert "wrote" in stdout and out.is_file()
    assert not list(tmp_path.glob(".*partial"))
    for sync, dejitter in ((True, True), (False, False), (True, False)):
        streams, header = pyxdf.load_xdf(str(out), synchronize_clocks=sync,
                                         dejitter_timestamps=dejitter)
        assert header["info"]["version"] == ["1.0"]
        by_name = {s["info"]["name"][0]: s for s in streams}
        m, e = by_name[markers_name], by_name[eeg_name]
        assert [x[0] for x in m["time_series"]] == [text for text, _ in sent]
        np.testing.assert_array_equal(e["time_series"], data)
        # loopback: the clock offsets are microseconds at most
        np.testing.assert_allclose(m["time_stamps"], [s for _, s in sent], atol=1e-3)
        np.testing.assert_allclose(e["time_stamps"], stamps, atol=1e-3)
        assert e["clock_times"] and len(e["clock_times"]) == len(e["clock_values"])
        assert e["footer"]["info"]["sample_count"] == [str(n)]
    raw, _ = pyxdf.load_xdf(str(out), synchronize_clocks=False, dejitter_timestamps=False)
    np.testing.assert_array_equal({s["info"]["name"][0]: s for s in raw}[eeg_name]["time_stamps"],
                                  stamps)


def test_recorder_refuses_a_missing_stream_and_writes_nothing(tmp_path):
    out = tmp_path / "none.xdf"
    proc = _start_recorder(out, unique("no-such-stream"), extra=("--resolve-timeout-s", "1"))
    _stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 2
    assert stderr.count("\n") == 1 and "not found within 1 s" in stderr
    assert not out.exists() and not list(tmp_path.iterdir())


def test_recorder_stops_on_sigterm(tmp_path):
    name = unique("cowlift-markers")
    markers = MarkerOutlet(name, source_id=name)
    out = tmp_path / "m.xdf"
    proc = _start_recorder(out, name)
    _wait_ready(proc)
    markers.push("rest_start")
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    _stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 0, stderr
    streams, _ = pyxdf.load_xdf(str(out))
    assert [x[0] for x in streams[0]["time_series"]] == ["rest_start"]


def test_record_xdf_stops_after_its_duration(tmp_path):
    from cowlift_drake.lab.lsl_record import record_xdf

    name = unique("cowlift-markers")
    markers = MarkerOutlet(name, source_id=name)
    out = tmp_path / "d.xdf"
    t0 = time.monotonic()
    # 2 s at one offset every 0.3 s: ≥ 3 offsets even when a loaded machine makes LSL's time
    # correction slow (1 s gave 2 once under load).
    summary = record_xdf(out, [name], duration_s=2.0, offset_interval_s=0.3,
                         on_ready=lambda: markers.push("rest_start"))
    assert 2.0 <= time.monotonic() - t0 < 30.0
    assert summary.samples == {name: 1} and summary.path == out
    streams, _ = pyxdf.load_xdf(str(out))
    assert [x[0] for x in streams[0]["time_series"]] == ["rest_start"]
    assert len(streams[0]["clock_times"]) >= 3   # start, every 0.3 s, end
