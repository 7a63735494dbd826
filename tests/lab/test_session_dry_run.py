"""Done-when tests of issue 17 over real LSL outlets and inlets on loopback, with real processes:

- a dry run of two simulated participants (``cowlift session --simulate``) recorded to XDF
  (``cowlift record-lsl``), analysed with ``cowlift analyze physio --xdf``: the same per-phase
  SCL and θ/α as the CSV pipeline on the same signals (1e-6 relative) and phase boundaries within
  one EEG sample of the run logs' transport times;
- an interrupted session (killed during a transport, then between two) resumes without losing or
  repeating a completed step; a questionnaire answer out of range is refused as typed; a step is
  repeated on purpose with its reason logged; the three runs, recorded to one XDF file, are
  analysed: the complete phases (as the CSV pipeline on the same signals), the interrupted
  transport reported and left out.
"""

from __future__ import annotations

import csv
import hashlib
import json
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from cowlift_drake.analysis.physio import PhysioConfig, analyze_physio, load_study
from cowlift_drake.analysis.xdf.reader import XdfStreams, load_xdf_study
from cowlift_drake.modes import mode_label
from tests.lab.session_helpers import answers, cli, drive, write_protocol

EEG_RATE_HZ = 256.0


#: The dry run simulates its transports faster than real time (by default; a scenario's
#: ``simulator.target_realtime_rate: 1`` paces them), so a transport phase lasts the simulation's
#: wall time: about 2 s here, less on a faster machine. The paper's 2 s Welch window would then
#: not fit in a phase; these tests analyse with a 1 s window (the XDF and the CSV side alike).
ANALYSIS = PhysioConfig(welch_window_s=1.0)

def _start(protocol: Path, names: dict, participant: str, xdf: Path):
    streams = [a for n in names.values() for a in ("--stream", n)]
    rec = cli("record-lsl", "--out", str(xdf), *streams, "--resolve-timeout-s", "90")
    ses = cli("session", str(protocol), "--participant", participant, "--simulate")
    ses.stdin.write(answers(2))
    ses.stdin.flush()
    return rec, ses


def _csv_study(folder: Path, subject: str, out: Path) -> Path:
    """The CSV pipeline's study folder for a participant: the streamed signals as written by the
    session, phases from its run logs (rest.json, transport.json)."""
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "recordings.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["subject", "path", "rate_hz"])
        w.writerow([subject, str(folder / "physio" / "run1_eeg.csv"), f"{EEG_RATE_HZ:g}"])
        w.writerow([subject, str(folder / "physio" / "run1_eda.csv"), "32"])
    rest = json.loads((folder / "steps" / "rest" / "rest.json").read_text())
    rows = [[subject, "rest", 1, repr(rest["lsl_start_s"]), repr(rest["lsl_end_s"])]]
    for t in sorted(folder.glob("steps/*/transport.json")):
        d = json.loads(t.read_text())
        rows.append([subject, mode_label(d["mode"]), d["trial"], repr(d["lsl_start_s"]),
                     repr(d["lsl_end_s"])])
    with open(out / "phases.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["subject", "mode", "trial", "start_s", "end_s"])
        w.writerows(rows)
    return out


def _near_a_sample(t: float, t0: float, tol_s: float) -> bool:
    k = (t - t0) * EEG_RATE_HZ
    return abs(k - round(k)) / EEG_RATE_HZ < tol_s


@pytest.mark.slow
def test_dry_run_two_participants_xdf_equals_csv_pipeline(tmp_path):
    runs = {}
    for participant in ("P01", "P02"):   # in parallel: their own streams and recorders
        folder = tmp_path / participant
        folder.mkdir()
        protocol, names = write_protocol(folder, wait_s=60.0)
        xdf = tmp_path / f"{participant}.xdf"
        runs[participant] = (protocol, xdf, *_start(protocol, names, participant, xdf))
    for participant, (_, xdf, rec, ses) in runs.items():
        out, err = ses.communicate(timeout=300)
        assert ses.returncode == 0, err
        assert f"session {participant}: complete" in out
        rec.send_signal(signal.SIGINT)
        _, rerr = rec.communicate(timeout=60)
        assert rec.returncode == 0, rerr
        assert xdf.is_file()
    # the CLI on both files (streams found by type; markers by type, '' = any name)
    report = tmp_path / "report"
    proc = cli("analyze", "physio", "--xdf", *(str(r[1]) for r in runs.values()), "--out",
               str(report), "--marker-stream", "", "--welch-window-s", "1", stdin=None)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert (report / "physio_phases.csv").is_file() and (report / "report.md").is_file()
    with open(report / "physio_phases.csv", newline="") as f:
        table = list(csv.DictReader(f))
    assert {r["subject"] for r in table} == {"P01", "P02"}
    # the library: XDF (pyxdf's clock offsets and dejittering) against the CSV pipeline
    for participant, (protocol, xdf, *_) in runs.items():
        folder = protocol.parent / "participants" / participant
        csv_results = analyze_physio(load_study([_csv_study(folder, participant,
                                                            tmp_path / f"csv_{participant}")]),
                                     ANALYSIS)
        reference = {(r.phase.mode, r.phase.trial): r for r in csv_results.phases}
        assert len(reference) == 3   # rest + one transport per mode
        for sync in (False, True):
            study = load_xdf_study([xdf], XdfStreams(marker_stream=None,
                                                     synchronize_clocks=sync))
            eeg = next(r for r in study.recordings[participant] if r.has("F3"))
            # the stamps' effective rate (no rounding to the nominal one): on loopback the
            # clock fit's noise is far below a ppm
            assert eeg.sampling_rate_hz == pytest.approx(EEG_RATE_HZ, rel=1e-6)
            offsets = 0.0
            if sync:   # the recorded offsets differ between streams by some µs on loopback
                offsets = 2e-4
            results = analyze_physio(study, ANALYSIS)
            assert len(results.phases) == 3
            for r in results.phases:
                ref = reference[(r.phase.mode, r.phase.trial)]
                # boundaries within one EEG sample of the run logs' times
                assert abs(r.phase.start_s - ref.phase.start_s) < 1 / EEG_RATE_HZ
                assert abs(r.phase.end_s - ref.phase.end_s) < 1 / EEG_RATE_HZ
                ambiguous = sync and any(
                    _near_a_sample(t, eeg.start_s, offsets)
                    for t in (ref.phase.start_s, ref.phase.end_s))
                rtol = 1e-2 if ambiguous else 1e-6   # a boundary on a sample: one sample more
                np.testing.assert_allclose(r.scl_uS, ref.scl_uS, rtol=rtol)
                np.testing.assert_allclose(r.index, ref.index, rtol=rtol)
                assert np.isfinite(r.scl_uS) and np.isfinite(r.index)


def _hash(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.iterdir())}


@pytest.mark.slow
def test_interrupted_session_resumes_without_losing_or_repeating_steps(tmp_path):
    # the rest phase as long as a Welch window (the recording is analysed)
    protocol, names = write_protocol(tmp_path, modes=("dmp",), transports=2, confirm=True,
                                     rest_s=2.5, wait_s=60.0)
    args = ("session", str(protocol), "--participant", "P7", "--simulate")
    folder = tmp_path / "participants" / "P7"
    steps = folder / "steps"
    # one recording of runs 1-3 (the outlets vanish with each killed run and come back)
    xdf = tmp_path / "P7.xdf"
    rec = cli("record-lsl", "--out", str(xdf),
              *(a for n in names.values() for a in ("--stream", n)),
              "--resolve-timeout-s", "90", stdin=None)
    try:
        kept = _interrupted_runs(args, steps, folder)
    finally:
        rec.send_signal(signal.SIGINT)
        _, rerr = rec.communicate(timeout=60)
    assert rec.returncode == 0, rerr
    _analyse_resumed_recording(xdf, names, folder, tmp_path)

    # run 4 (not recorded: no waiting for a recorder): one step repeated on purpose, the
    # reason logged
    text = json.loads(protocol.read_text())
    text["lsl"]["wait_for_recorder_s"] = 0.0
    protocol.write_text(json.dumps(text))
    lines = drive(cli(*args, "--repeat", "dmp_t2", "--reason", "partner let go"),
                  lambda line: "\n" if "press Enter" in line else None)
    assert any("repeating dmp_t2 (reason: partner let go)" in line for line in lines), lines
    state = json.loads((folder / "session.json").read_text())
    assert state["repeats"][0]["step"] == "dmp_t2"
    assert state["repeats"][0]["reason"] == "partner let go"
    assert (folder / "repeats" / "dmp_t2.1" / "done.json").is_file()
    assert json.loads((steps / "dmp_t2" / "done.json").read_text())["run"] == 4
    assert len(state["runs"]) == 4
    for step, hashes in kept.items():
        assert _hash(steps / step) == hashes, step


def _interrupted_runs(args, steps: Path, folder: Path) -> dict:
    """Runs 1-3 of the interrupted session; the hashes of the steps completed before run 3."""

    # run 1: killed during the first transport
    def during(line: str):
        if "transport dmp trial 1: started" in line:
            time.sleep(1.0)   # inside run_transport
            return "KILL"
        return "\n" if "press Enter" in line else None

    lines = drive(cli(*args), during)
    assert any("trial 1: started" in line for line in lines)
    assert (steps / "rest" / "done.json").is_file()
    assert (steps / "teaching" / "done.json").is_file()
    assert not (steps / "dmp_t1" / "done.json").exists()
    kept = {s: _hash(steps / s) for s in ("rest", "teaching")}

    # run 2: resumes at dmp_t1, killed between the two transports (at dmp_t2's prompt)
    def between(line: str):
        if "step dmp_t2" in line and "press Enter" in line:
            return "KILL"
        return "\n" if "press Enter" in line else None

    lines = drive(cli(*args), between)
    assert any("2 of 5 steps done" in line for line in lines), lines
    assert not any(line.startswith("step rest") or line.startswith("step teaching")
                   for line in lines)
    assert (steps / "dmp_t1" / "done.json").is_file()
    assert not (steps / "dmp_t2").exists() or not (steps / "dmp_t2" / "done.json").exists()
    kept["dmp_t1"] = _hash(steps / "dmp_t1")

    # run 3: dmp_t2 and the questionnaire; an out-of-range answer is refused as typed
    typed = iter(answers(1, first_bad="9").splitlines())

    def finish(line: str):
        if "press Enter" in line:
            return "\n"
        if line.startswith("[DMP "):
            return next(typed) + "\n"
        return None

    lines = drive(cli(*args), finish)
    assert any("refused: item fluency_together = '9' is not an integer in 1–7" in line
               for line in lines), lines
    assert any("session P7: complete" in line for line in lines)
    for step, hashes in kept.items():   # completed steps untouched
        assert _hash(steps / step) == hashes, step
    state = json.loads((folder / "session.json").read_text())
    assert state["order"] == ["dmp"] and len(state["runs"]) == 3
    assert state["done"] == state["steps"] == ["rest", "teaching", "dmp_t1", "dmp_t2",
                                               "questionnaire_dmp"]
    run_of = {s: json.loads((steps / s / "done.json").read_text())["run"]
              for s in state["steps"]}
    assert run_of == {"rest": 1, "teaching": 1, "dmp_t1": 2, "dmp_t2": 3,
                      "questionnaire_dmp": 3}
    with open(steps / "questionnaire_dmp" / "questionnaire.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert rows[0] == {"subject": "P7", "mode": "DMP", "item": "fluency_together",
                       "response": "5"}
    assert len(rows) == 14
    return kept


def _analyse_resumed_recording(xdf: Path, names: dict, folder: Path, tmp_path: Path) -> None:
    """The XDF of runs 1-3 is analysed and says what it left out (the CLI prints these notes
    and writes them into the report: tests/analysis/xdf/test_xdf_input.py); the phases are the run
    logs' (within one EEG sample); dmp_t2 gives the CSV pipeline's values on run 3's signals
    (the only run not killed, so the only one with CSV files)."""
    study = load_xdf_study([xdf], XdfStreams(marker_stream=names["markers"],
                                             synchronize_clocks=False))
    assert any("transport dmp trial 1 started at" in n and "was interrupted" in n
               and "left out; its run at" in n for n in study.notes), study.notes
    # two gaps (after runs 1 and 2) in each of EEG and EDA
    assert sum("no samples for" in n and "started again" in n for n in study.notes) == 4, \
        study.notes
    results = {(r.phase.mode, r.phase.trial): r for r in analyze_physio(study, ANALYSIS).phases}
    logged = {("rest", 1): json.loads((folder / "steps" / "rest" / "rest.json").read_text())}
    for k in (1, 2):
        logged[("DMP", k)] = json.loads(
            (folder / "steps" / f"dmp_t{k}" / "transport.json").read_text())
    assert set(results) == set(logged)
    for key, r in results.items():
        assert abs(r.phase.start_s - logged[key]["lsl_start_s"]) < 1 / EEG_RATE_HZ, key
        assert abs(r.phase.end_s - logged[key]["lsl_end_s"]) < 1 / EEG_RATE_HZ, key
        assert np.isfinite(r.scl_uS) and np.isfinite(r.index)
    csv_dir = tmp_path / "csv_P7"
    csv_dir.mkdir()
    with open(csv_dir / "recordings.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["subject", "path", "rate_hz"])
        w.writerow(["P7", str(folder / "physio" / "run3_eeg.csv"), f"{EEG_RATE_HZ:g}"])
        w.writerow(["P7", str(folder / "physio" / "run3_eda.csv"), "32"])
    t2 = logged[("DMP", 2)]
    with open(csv_dir / "phases.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["subject", "mode", "trial", "start_s", "end_s"])
        w.writerow(["P7", "DMP", 2, repr(t2["lsl_start_s"]), repr(t2["lsl_end_s"])])
    (ref,) = analyze_physio(load_study([csv_dir]), ANALYSIS).phases
    np.testing.assert_allclose(results[("DMP", 2)].scl_uS, ref.scl_uS, rtol=1e-6)
    np.testing.assert_allclose(results[("DMP", 2)].index, ref.index, rtol=1e-6)
