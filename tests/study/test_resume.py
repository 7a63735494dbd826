"""An interrupted study completes without redoing the runs it had finished, and gives the same
tables and per-run records as the study run in one go (1 worker here, interrupted and resumed,
against the 2-worker run ``mini_a``: the engine, the worker count and an interruption change no
number)."""

import json

import pytest

from cowlift_drake.errors import CowliftError
from cowlift_drake.study.runner import run_study

from .conftest import MINI, TABLES, Interrupt, stop_after

WALL_CLOCK = {"wall_time_s"}


def test_interrupted_study_resumes_without_redoing_runs(mini_a, tmp_path):
    out = tmp_path / "mini_resume"
    finished: list[str] = []
    with pytest.raises(Interrupt):   # like Ctrl-C after the second run
        run_study(MINI, out, workers=1, on_result=stop_after(2, finished))
    done = sorted((out / "runs").rglob("*.json"))
    assert [p.relative_to(out / "runs").with_suffix("").as_posix() for p in done] == \
        sorted(finished)
    assert not (out / "report.md").exists()
    snapshot = {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in done}

    resumed = run_study(MINI, out, workers=1)
    assert sorted(resumed.skipped) == sorted(finished)
    assert len(resumed.executed) == 2 and not set(resumed.executed) & set(finished)
    assert {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in done} == snapshot
    # Interrupted and resumed on 1 worker, the study gives the same tables as in one go on 2.
    out_a, _ = mini_a
    for table in TABLES:
        assert (out / table).read_bytes() == (out_a / table).read_bytes(), table
    # Every per-run number too, except the wall-clock times.
    records = sorted((out_a / "runs").rglob("*.json"))
    assert len(records) == 4
    for rec_a in records:
        rec_b = out / rec_a.relative_to(out_a)
        a, b = json.loads(rec_a.read_text()), json.loads(rec_b.read_text())
        assert {k: v for k, v in a.items() if k not in WALL_CLOCK} == \
            {k: v for k, v in b.items() if k not in WALL_CLOCK}, rec_a.name


def test_results_of_another_study_are_refused(mini_a, tmp_path):
    out_a, _ = mini_a
    other = tmp_path / "other.yaml"
    other.write_text(MINI.read_text().replace("seed: 11", "seed: 12").replace(
        "../../../scenarios/", str(MINI.parents[3] / "scenarios") + "/"))
    with pytest.raises(CowliftError, match="holds results of a different study"):
        run_study(other, out_a, workers=1)
