"""A failing run is recorded with its error and the study goes on; the ``study`` sub-command."""

import argparse
import csv
import json

import pytest

from cowlift_drake.cli.study import add_study_parser
from cowlift_drake.errors import CowliftError
from cowlift_drake.paths import SCENARIOS_DIR

# With dmp.repair on (the default) lowone's colliding path is repaired since the multi-start
# repair (issue 25); this study turns the repair off so that the path is refused, as the paper
# does, and the run fails at planning.
STUDY = """\
scenario: {scenario}
scenario_overrides: ["dmp.repair.enabled=false"]
seed: 5
modes: [dmp]
transports: [section_1]
preference: {{min_lift_m: -0.5}}
variability: {{n_plans: 0}}
users:
- {{name: lowone, sex: male, height_m: 1.75, preferred_top_height_m: 0.80}}
- {{name: fine, sex: female, height_m: 1.65}}
"""


def _study_command(tmp_path, text):
    """``cowlift study`` on ``text`` (a study file, ``{scenario}`` filled in) as a function of
    its extra arguments, with the sub-parser the CLI builds; and the output folder."""
    study = tmp_path / "study.yaml"
    study.write_text(text.format(scenario=SCENARIOS_DIR / "cowl_lip_transport.yaml"))
    parser = argparse.ArgumentParser(prog="cowlift")
    handlers: dict = {}
    add_study_parser(parser.add_subparsers(dest="command", required=True), handlers)
    out = tmp_path / "out"

    def run(*extra):
        args = parser.parse_args(["study", str(study), "--out", str(out), "--workers", "1",
                                  "--quiet", *extra])
        assert args.workers == 1
        return handlers["study"](args)

    return run, out


def test_failed_run_is_recorded_and_the_study_goes_on(tmp_path, capsys):
    run, out = _study_command(tmp_path, STUDY)
    status = run()
    assert status == 1                                    # some run failed
    printed = capsys.readouterr().out
    assert "2 runs done now" in printed and "1 failed" in printed

    # lowone's preferred path (top 0.80 m) dips below the straight line into the table.
    rec = json.loads((out / "runs" / "lowone" / "section_1__dmp__r0.json").read_text())
    assert rec["status"] == "failed" and rec["stage"] == "planning"
    assert rec["error_type"] == "CollisionError"
    assert "table::top" in rec["error"]
    ok = json.loads((out / "runs" / "fine" / "section_1__dmp__r0.json").read_text())
    assert ok["status"] == "ok" and ok["completed"]
    with open(out / "table_time.csv") as f:
        row = next(csv.DictReader(f))
    assert (row["mode"], row["n_users"], row["n_not_ok"]) == ("dmp", "1", "1")
    report = (out / "report.md").read_text()
    assert "lowone/section_1__dmp__r0" in report and "CollisionError" in report

    # Resuming keeps the failure as done; --retry-failed redoes it (and it fails again).
    assert run("--users", "lowone", "--retry-failed") == 1
    assert "1 runs done now, 0 already done" in capsys.readouterr().out


ONE_USER = """\
scenario: {scenario}
seed: 5
modes: [dmp]
transports: [section_1]
variability: {{n_plans: 0}}
users:
- {{name: fine, sex: female, height_m: 1.65}}
"""


def test_set_overrides_the_base_scenario_in_every_worker(tmp_path):
    from cowlift_drake.study.config import load_study

    run, out = _study_command(tmp_path, ONE_USER)
    assert run("--set", "limits.tcp_speed_m_s=0.15") == 0
    rec = json.loads((out / "runs" / "fine" / "section_1__dmp__r0.json").read_text())
    assert rec["status"] == "ok"
    # The worker planned with 0.15 m/s (×0.94 margin): the run's peak TCP speed shows it.
    assert rec["max_tcp_speed_m_s"] < 0.15
    meta = json.loads((out / "study.json").read_text())
    assert meta["study"]["scenario_overrides"] == ["limits.tcp_speed_m_s=0.15"]
    # Without the override the same folder is another study (its fingerprint differs).
    _, scenario = load_study(tmp_path / "study.yaml", overrides=["limits.tcp_speed_m_s=0.15"])
    assert scenario.limits.tcp_speed_m_s == 0.15
    with pytest.raises(CowliftError, match="different study"):
        run()


def test_set_with_an_unknown_field_is_refused_in_one_line(tmp_path, capsys):
    from cowlift_drake.cli import main

    study = tmp_path / "study.yaml"
    study.write_text(ONE_USER.format(scenario=SCENARIOS_DIR / "cowl_lip_transport.yaml"))
    code = main(["study", str(study), "--out", str(tmp_path / "out"), "--quiet",
                 "--set", "limits.bogus=1"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "limits.bogus" in err[0]
    assert not (tmp_path / "out" / "runs").exists()
