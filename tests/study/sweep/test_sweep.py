"""``cowlift sweep``: the mini sweep (2 factors × 3 values × 1 transport) interrupted and
resumed, its table against a re-run from scratch on a 2-worker local cluster; the design; one-line
errors for bad sweep files."""

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from cowlift_drake.cli import main
from cowlift_drake.study.sweep.config import design_points, load_sweep
from cowlift_drake.study.sweep.report import INDEX_COLUMNS
from cowlift_drake.study.sweep.run import run_sweep

from ..conftest import Interrupt, stop_after

DATA = Path(__file__).parents[1] / "data"
MINI_SWEEP = DATA / "mini_sweep.yaml"
SCENARIO = Path(__file__).parents[3] / "scenarios" / "cowl_lip_transport.yaml"
SLOPES = [0.15, 0.3, 0.6]
READY = [0.2, 0.5, 0.8]


def test_interrupted_sweep_resumes_and_matches_a_rerun(tmp_path):
    out = tmp_path / "resumed"
    finished: list[str] = []
    with pytest.raises(Interrupt):   # like Ctrl-C after the fourth run
        run_sweep(MINI_SWEEP, out, workers=1, on_result=stop_after(4, finished))
    done = sorted((out / "runs").rglob("*.json"))
    assert [p.relative_to(out / "runs").with_suffix("").as_posix() for p in done] == finished
    assert not (out / "results.parquet").exists()
    snapshot = {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in done}

    resumed = run_sweep(MINI_SWEEP, out, workers=1)
    assert resumed.n_points == 9
    assert sorted(resumed.skipped) == sorted(finished)
    assert len(resumed.executed) == 5 and not set(resumed.executed) & set(finished)
    assert {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in done} == snapshot

    again = tmp_path / "rerun"
    rerun = run_sweep(MINI_SWEEP, again, workers=2)          # a 2-worker local cluster
    assert len(rerun.executed) == 9 and not rerun.failed
    assert (out / "results.parquet").read_bytes() == (again / "results.parquet").read_bytes()
    assert (out / "report.md").read_text().replace(str(out), "") == \
        (again / "report.md").read_text().replace(str(again), "")

    table = pq.read_table(out / "results.parquet").to_pylist()
    assert len(table) == 9
    assert [(r["velocity_scaling.slope_per_N"], r["human.ready_time_s"]) for r in table] == \
        [(s, p) for s in SLOPES for p in READY]
    for col in ("run_id", "point_id", "user", "mode", "transport", "repetition", "status",
                *INDEX_COLUMNS):
        assert col in table[0], col
    assert all(r["mode"] == "dmp_v" and r["transport"] == "section_1" for r in table)
    # Cut at 1 s of simulated time: incomplete, and the indexes measured over that second.
    assert all(r["status"] == "incomplete" and r["duration_s"] == pytest.approx(1.0, abs=0.02)
               for r in table)
    assert all(0.0 <= r["sigma_mean"] <= 1.0 and r["min_clearance_m"] > 0 for r in table)
    # The factors reached the simulation: in the first second the partner's force along the
    # motion is negative on average (σ̄ < 0.5 = σ(0)), so a steeper law σ = 1/(1 + e^(−m ρ))
    # slows the robot more; the same partner noise at every point (common random numbers)
    # leaves the slope as the cause.
    for ready in READY:
        sigma = [r["sigma_mean"] for r in table if r["human.ready_time_s"] == ready]
        assert sigma[0] - sigma[1] > 0.005 and sigma[1] - sigma[2] > 0.005, (ready, sigma)
        assert sigma[0] < 0.5, (ready, sigma)
    for name in ("velocity_scaling.slope_per_N.png", "human.ready_time_s.png"):
        assert (out / "figures" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"figures/{name}" in (out / "report.md").read_text()


def test_sweep_cli_prints_where_the_results_are(tmp_path, capsys):
    # A finished sweep folder: nothing to run, the table and report are rewritten.
    sweep = tmp_path / "one.yaml"
    sweep.write_text(MINI_SWEEP.read_text().replace(
        "../../../scenarios/cowl_lip_transport.yaml", str(SCENARIO)).replace(
        "values: [0.15, 0.3, 0.6]", "values: [0.3]").replace("num: 3", "num: 1"))
    code = main(["sweep", str(sweep), "--out", str(tmp_path / "out"), "--workers", "1",
                 "--quiet"])
    printed = capsys.readouterr().out
    assert code == 0, printed
    assert "1 points, 1 runs done now" in printed
    assert f"results: {tmp_path / 'out' / 'results.parquet'}" in printed
    assert pq.read_table(tmp_path / "out" / "results.parquet").num_rows == 1


def test_grid_and_random_designs():
    sweep, _ = load_sweep(MINI_SWEEP)
    grid = design_points(sweep)
    assert [(p.value("velocity_scaling.slope_per_N"), p.value("human.ready_time_s")) for p in grid] == \
        [(s, p) for s in SLOPES for p in READY]
    assert dict(grid[4].overrides) == {"velocity_scaling.slope_per_N": 0.3,
                                       "human.ready_time_s": 0.5}
    sweep.design, sweep.n_points = "random", 40
    pts = design_points(sweep)
    assert pts == design_points(sweep)                  # seeded: the same points every time
    assert {p.value("velocity_scaling.slope_per_N") for p in pts} == set(SLOPES)
    ready = np.array([p.value("human.ready_time_s") for p in pts])
    assert np.all((ready >= 0.2) & (ready <= 0.8)) and len(set(ready)) == 40
    sweep.seed += 1
    assert design_points(sweep) != pts


BAD = [
    ("factors:\n- {path: limits.bogus, values: [1]}", "factors[0].values[0]", "limits.bogus"),
    ("factors:\n- {path: human.pace, values: [-1.0]}", "factors[0].values[0]", "human.pace"),
    ("factors:\n- {path: human.pace, range: {start: 0.5, stop: -3, num: 2}}", "factors[0].range",
     "start ≤ stop"),
    ("factors:\n- {path: human.pace, values: [1], sample: {low: 0, high: 1}}", "factors[0]",
     "exactly one of"),
    ("factors:\n- {name: user, values: [u1]}", "factors[0].name", "base study"),
    ("factors:\n- {name: mode, values: [fast]}", "factors[0].values[0]", "expected one of"),
    ("factors:\n- {path: 'human..pace', values: [1]}", "factors[0].path", "key path"),
    ("design: lhs\nfactors:\n- {path: human.pace, values: [1]}", "design", "expected one of"),
    ("factors:\n- {name: partner, profiles: {calm: {human.pase: 0.9}}}",
     "factors[0].profiles.calm", "human.pase"),
    ("transports: [section_9]\nfactors:\n- {path: human.pace, values: [1]}", "transports[0]",
     "section_9"),
    ("factors: []", "factors", "at least one"),
    ("factors:\n- {path: human.pace, values: [1], colour: red}", "factors[0]", "colour"),
]


@pytest.mark.parametrize(("body", "where", "what"), BAD)
def test_bad_sweep_file_is_a_one_line_error(tmp_path, capsys, body, where, what):
    sweep = tmp_path / "bad.yaml"
    sweep.write_text(f"scenario: {SCENARIO}\n{body}\n")
    code = main(["sweep", str(sweep), "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1, err
    assert str(sweep) in err[0] and where in err[0] and what in err[0], err[0]
    assert not (tmp_path / "out").exists()                 # refused before anything ran


def test_without_pyarrow_the_table_is_csv(tmp_path, monkeypatch):
    import csv
    import sys

    from cowlift_drake.study.sweep.report import has_pyarrow, write_sweep_outputs

    sweep, base = load_sweep(MINI_SWEEP)
    points = design_points(sweep)[:2]
    records = [{"run_id": f"{p.point_id}/section_1__r0", "point_id": p.point_id,
                "point": dict(p.values), "user": None, "mode": "dmp_v",
                "transport": "section_1", "repetition": 0, "status": "incomplete",
                "completed": False, "duration_s": 1.0, "sigma_mean": 0.25 * (1 + p.index),
                "faults": 0} for p in points]
    monkeypatch.setitem(sys.modules, "pyarrow", None)          # as if it were not installed
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
    assert not has_pyarrow()
    table = write_sweep_outputs(sweep, base, points, records, tmp_path)
    assert table == tmp_path / "results.csv" and not (tmp_path / "results.parquet").exists()
    with open(table) as f:
        rows = list(csv.DictReader(f))
    assert [r["run_id"] for r in rows] == ["p00000/section_1__r0", "p00001/section_1__r0"]
    assert [float(r["human.ready_time_s"]) for r in rows] == [0.2, 0.5]
    assert [float(r["sigma_mean"]) for r in rows] == [0.25, 0.5]
    assert rows[0]["mean_tcp_height_m"] == "nan" and rows[0]["completed"] == "False"
    assert "`results.csv`" in (tmp_path / "report.md").read_text()


def test_the_shipped_example_sweep_loads_and_its_profiles_name_the_partner():
    from cowlift_drake.study.sweep.run import human_overrides

    sweep, base = load_sweep(SCENARIO.parent / "sweep_example.yaml")
    assert base.study is not None and base.transports == ["section_1", "section_2", "section_3"]
    points = design_points(sweep)
    assert len(points) == 3 * 2 * 3 * 2
    calm = next(p for p in points if p.value("partner") == "calm" and p.value("user") == "u07")
    # Applied over the user's own timing preference (u07's pace is 0.95 in the study file).
    assert human_overrides(calm) == {"pace": 0.9, "reaction_delay_s": 0.25, "force_noise_N": 0.5}
    assert dict(calm.overrides)["velocity_scaling.slope_per_N"] == calm.value(
        "velocity_scaling.slope_per_N")
