"""Issue 26, the data in the field's standard: a dry-run session (``cowlift session
--simulate --bids ROOT``: it records its streams and exports itself; ``cowlift export-bids`` does
the same from the folder and the XDF file) passes the official BIDS validator (bids-validator-deno) with 0 errors and only the warnings listed in
docs/session.md; pybids finds every file by its entities; ``analyze physio --bids`` gives the
XDF analysis's per-phase results (1e-9)."""

from __future__ import annotations

import csv
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from cowlift_drake.analysis.bids import load_bids_study
from cowlift_drake.analysis.physio import PhysioConfig, analyze_physio
from cowlift_drake.analysis.xdf.reader import XdfStreams, load_xdf_study
from tests.lab.session_helpers import ROOT, answers, cli, write_protocol

ANALYSIS = PhysioConfig(welch_window_s=1.0)   # a dry-run transport lasts some seconds


def validator() -> str:
    """The BIDS validator's executable (the ``lab`` extra's bids-validator-deno); missing is a
    failure, not a skip."""
    here = Path(sys.executable).parent / "bids-validator-deno"
    found = str(here) if here.is_file() else shutil.which("bids-validator-deno")
    assert found, "bids-validator-deno is not installed: pip install -e '.[lab]' (.ci/run does)"
    return found


def documented_warnings() -> set[str]:
    """The warning codes listed in docs/session.md ("Sharing the data")."""
    text = (ROOT / "docs" / "session.md").read_text(encoding="utf-8")
    section = text.split("## Sharing the data", 1)[1]
    return set(re.findall(r"^\| `([A-Z_]+)` \|", section, flags=re.MULTILINE))


@pytest.fixture(scope="module")
def dry_run(tmp_path_factory):
    """One simulated participant's session with ``--bids``: it records its own streams (an
    in-process recorder) and ends with the export; (session folder, xdf, names, BIDS root)."""
    tmp = tmp_path_factory.mktemp("bids")
    protocol, names = write_protocol(tmp, modes=("dmp_v",))
    root = tmp / "bids"
    ses = cli("session", str(protocol), "--participant", "P01", "--simulate", "--bids",
              str(root))
    out, err = ses.communicate(answers(1), timeout=300)
    assert ses.returncode == 0, err
    folder = tmp / "participants" / "P01"
    xdf = folder / "recordings" / "run-1.xdf"
    assert "session P01: complete" in out and f"recorded {xdf}" in out
    assert f"wrote {root} (1 participant(s))" in out
    return folder, xdf, names, root


@pytest.fixture(scope="module")
def exported(dry_run):
    return dry_run[3]


@pytest.mark.slow
def test_export_passes_the_bids_validator(exported):
    proc = subprocess.run([validator(), "--format", "json", "--max-rows", "-1", str(exported)],
                          capture_output=True, text=True, timeout=300)
    report = json.loads(proc.stdout)
    issues = report["issues"]["issues"]
    errors = [i for i in issues if i["severity"] == "error"]
    assert not errors, json.dumps(errors, indent=1)[:3000]
    assert proc.returncode == 0
    warned = {i["code"] for i in issues if i["severity"] == "warning"}
    assert warned <= documented_warnings(), warned - documented_warnings()
    assert report["summary"]["subjects"] == ["P01"]


@pytest.mark.slow
def test_pybids_finds_every_file_by_its_entities(exported):
    import bids

    layout = bids.BIDSLayout(str(exported), validate=False)
    written = [p for p in exported.rglob("*") if p.is_file()]
    indexed = {Path(f.path) for f in layout.get()}
    assert set(written) - {exported / "README"} <= indexed
    ent = {"subject": "P01", "session": "01", "task": "cowl", "run": 1}
    assert len(layout.get(suffix="eeg", extension=".vhdr", **ent)) == 1
    assert len(layout.get(suffix="channels", extension=".tsv", **ent)) == 1
    assert len(layout.get(suffix="events", extension=".tsv", **ent)) == 1
    for rec in ("eda", "robot"):
        physio = layout.get(suffix="physio", extension=".tsv.gz", recording=rec, **ent)
        assert len(physio) == 1
        meta = physio[0].get_metadata()
        assert meta["SamplingFrequency"] > 0 and meta["Columns"]
    beh = layout.get(suffix="beh", extension=".tsv", subject="P01", task="questionnaire")
    assert len(beh) == 1
    with open(beh[0].path, newline="") as f:
        rows = list(csv.DictReader(f, delimiter="\t"))
    assert len(rows) == 14 and {r["mode"] for r in rows} == {"DMP_V"}
    with open(exported / "participants.tsv", newline="") as f:
        parts = list(csv.DictReader(f, delimiter="\t"))
    assert parts == [{"participant_id": "sub-P01", "mode_order": "dmp_v", "seed": "2025"}]
    with open(layout.get(suffix="events", extension=".tsv", **ent)[0].path, newline="") as f:
        events = list(csv.DictReader(f, delimiter="\t"))
    kinds = [e["trial_type"] for e in events]
    assert kinds.count("rest") == 1 and kinds.count("transport") == 1
    assert kinds[0] == "session_start" and kinds[-1] == "session_end"


@pytest.mark.slow
def test_bids_analysis_equals_the_xdf_analysis(dry_run, exported, tmp_path):
    _, xdf, names, _ = dry_run
    from_xdf = analyze_physio(load_xdf_study([xdf], XdfStreams(
        marker_stream=names["markers"])), ANALYSIS)
    from_bids = analyze_physio(load_bids_study(exported), ANALYSIS)
    assert [(r.phase.mode, r.phase.trial) for r in from_bids.phases] == [
        (r.phase.mode, r.phase.trial) for r in from_xdf.phases] == [("rest", 1), ("DMP_V", 1)]
    for a, b in zip(from_xdf.phases, from_bids.phases, strict=True):
        assert b.phase.start_s == pytest.approx(a.phase.start_s, abs=1e-9)
        assert b.phase.end_s == pytest.approx(a.phase.end_s, abs=1e-9)
        assert b.scl_uS == pytest.approx(a.scl_uS, rel=1e-9, abs=0)
        assert b.index == pytest.approx(a.index, rel=1e-9, abs=0)
        for ch, bands in a.band_powers.items():
            for band, value in bands.items():
                assert b.band_powers[ch][band] == pytest.approx(value, rel=1e-9, abs=0)
    # the CLI on the dataset
    proc = cli("analyze", "physio", "--bids", str(exported), "--out", str(tmp_path / "r"),
               "--welch-window-s", "1", stdin=None)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    with open(tmp_path / "r" / "physio_phases.csv", newline="") as f:
        assert {r["subject"] for r in csv.DictReader(f)} == {"P01"}


def test_export_refuses_a_folder_that_is_not_a_session(tmp_path):
    (tmp_path / "x.xdf").write_bytes(b"")
    proc = cli("export-bids", str(tmp_path), "--xdf", str(tmp_path / "x.xdf"), "--out",
               str(tmp_path / "bids"), stdin=None)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2
    assert err.strip().splitlines() == [
        f"cowlift export-bids: error: {tmp_path}: not a session folder (no readable "
        "session.json)"]


@pytest.mark.slow
def test_export_bids_cli_keeps_the_participants_exported_before(dry_run, exported, tmp_path):
    """``cowlift export-bids`` of the session's folder and recording into a dataset that holds
    another participant: both are listed."""
    folder, xdf, names, _ = dry_run
    root = tmp_path / "bids"
    shutil.copytree(exported, root)
    with open(root / "participants.tsv", "a", encoding="utf-8") as f:
        f.write("sub-P00\tbitrrt,dmp\t2025\n")   # a participant of an earlier export
    proc = cli("export-bids", str(folder), "--xdf", str(xdf), "--out", str(root),
               "--marker-stream", names["markers"], "--robot-stream", names["robot"], stdin=None)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    with open(root / "participants.tsv", newline="") as f:
        rows = list(csv.DictReader(f, delimiter="\t"))
    assert [r["participant_id"] for r in rows] == ["sub-P00", "sub-P01"]
