"""The ``cli`` package: ``--set`` scenario layering, ``run --graphviz``, the progress callback,
``python -m cowlift_drake.cli`` and the one error policy of every command."""

import itertools
import json
import os
import re
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from cowlift_drake.cli import main
from cowlift_drake.cli._common import StudyProgress, TransportProgress, stop_on_signals
from cowlift_drake.errors import ScenarioError
from cowlift_drake.execution import run_transport
from cowlift_drake.paths import DEFAULT_SCENARIO
from cowlift_drake.planning.transport import TransportPlanner
from cowlift_drake.scenario import load_scenario

DATA = Path(__file__).parent / "data" / "scenarios"
ONE_LINE_ERROR = re.compile(r"^cowlift (?P<cmd>[a-z-]+): error: \S.*\n$")


# ---- load_scenario(path, overrides=...) ------------------------------------------------------


def test_overrides_are_applied_as_strings_or_a_mapping():
    s = load_scenario(DEFAULT_SCENARIO, overrides=[
        "limits.tcp_speed_m_s=0.15", "transports[1].name=second",
        "simulation.controller_period_s=4e-3", "hardware.lcm_url=udpm://239.255.76.67:7667?ttl=0",
    ])
    assert s.limits.tcp_speed_m_s == 0.15
    assert s.transports[1].name == "second"
    assert s.simulation.controller_period_s == 0.004
    assert s.hardware.lcm_url == "udpm://239.255.76.67:7667?ttl=0"
    base = load_scenario(DEFAULT_SCENARIO)
    assert s.transports[0].name == base.transports[0].name     # nothing else changed
    assert s.velocity_scaling == base.velocity_scaling
    m = load_scenario(DEFAULT_SCENARIO, overrides={"limits.tcp_speed_m_s": 0.12})
    assert m.limits.tcp_speed_m_s == 0.12


@pytest.mark.parametrize(("override", "fragments"), [
    ("limits.bogus=1", ["--set limits.bogus=1", "unknown field 'bogus' in limits"]),
    ("bogus.x=1", ["--set bogus.x=1", "unknown field 'bogus'"]),
    ("transports[9].name=x", ["--set transports[9].name=x", "transports[9]: no such item"]),
    ("limits.tcp_speed_m_s.x=1", ["limits.tcp_speed_m_s: is a number"]),
    ("limits..x=1", ["--set limits..x=1", "expected a key path"]),
    ("limits", ["--set limits", "expected KEY.PATH=VALUE"]),
    ("limits.tcp_speed_m_s=fast", ["limits.tcp_speed_m_s: expected a number, got 'fast'"]),
    ("limits.tcp_speed_m_s=-1", ["limits.tcp_speed_m_s: expected a positive"]),
])
def test_bad_overrides_are_refused_in_one_line(override, fragments):
    with pytest.raises(ScenarioError) as info:
        load_scenario(DEFAULT_SCENARIO, overrides=[override])
    text = str(info.value)
    assert "\n" not in text
    for fragment in fragments:
        assert fragment in text


# ---- --set on the command line ----------------------------------------------------------------


def test_plan_set_is_applied(tmp_path, capsys):
    assert main(["plan", str(DEFAULT_SCENARIO), "--transport", "1", "--out", str(tmp_path),
                 "--set", "limits.tcp_speed_m_s=0.15", "--set", "transports[0].name=first"]) == 0
    (row,) = json.loads((tmp_path / "plan_dmp.json").read_text())
    assert row["transport"] == "first"
    assert row["tcp_speed_limit_m_s"] == 0.15
    assert row["max_tcp_speed_m_s"] <= 0.15
    assert (tmp_path / "first_dmp.csv").is_file()


@pytest.mark.parametrize(("argv", "fragment"), [
    (["plan", str(DEFAULT_SCENARIO), "--set", "limits.bogus=1"],
     "--set limits.bogus=1: unknown field 'bogus' in limits"),
    (["run", str(DEFAULT_SCENARIO), "--set", "limits.tcp_speed_m_s=fast"],
     "limits.tcp_speed_m_s: expected a number, got 'fast'"),
    (["driver-sim", str(DEFAULT_SCENARIO), "--set", "hardware.bogus=1"],
     "--set hardware.bogus=1: unknown field 'bogus' in hardware"),
    (["record-demo", str(DEFAULT_SCENARIO), "--out", "x.csv", "--set", "hardware.ft_period_s=-1"],
     "hardware.ft_period_s"),
])
def test_set_errors_are_one_line_with_status_2(capsys, argv, fragment):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert ONE_LINE_ERROR.match(err), err
    assert fragment in err


# ---- cowlift run --graphviz ----------------------------------------------------------------


def test_run_graphviz_writes_the_loop_diagram(tmp_path, capsys):
    out = tmp_path / "loop.dot"
    assert main(["run", str(DEFAULT_SCENARIO), "--mode", "dmp_v", "--transport", "2",
                 "--graphviz", str(out), "--out", str(tmp_path / "runs")]) == 0
    text = out.read_text()
    assert text.lstrip().startswith("digraph")
    for name in ("trajectory_source", "protective_stop", "velocity_scaling", "station"):
        assert name in text
    assert not (tmp_path / "runs").exists()                # nothing simulated, nothing written
    assert "diagram: " in capsys.readouterr().out
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temp file


def test_run_graphviz_refuses_a_missing_folder_before_planning(tmp_path, capsys):
    assert main(["run", str(DEFAULT_SCENARIO), "--graphviz", str(tmp_path / "no" / "x.dot")]) == 2
    err = capsys.readouterr().err
    assert ONE_LINE_ERROR.match(err) and "does not exist" in err


# ---- progress ----------------------------------------------------------------------------------


def test_run_transport_reports_increasing_progress():
    scenario = load_scenario(DEFAULT_SCENARIO, overrides=["simulation.duration_limit_s=2.0",
                                                             "hardware.stream_give_up_s=1.0"])
    planned = TransportPlanner(scenario).plan(0, "dmp")
    calls: list[tuple[float, float]] = []
    run = run_transport(scenario, planned, "dmp", progress=lambda f, t: calls.append((f, t)))
    assert len(calls) >= 10
    fractions = [f for f, _ in calls]
    times = [t for _, t in calls]
    assert all(0.0 <= f <= 1.0 for f in fractions)
    assert all(b >= a for a, b in itertools.pairwise(fractions))
    assert fractions[-1] > fractions[0]
    assert all(b > a for a, b in itertools.pairwise(times))
    assert times[-1] == pytest.approx(run.duration_s, abs=0.06)


def test_progress_bars_are_silent_without_a_terminal(capsys):
    bar = TransportProgress("section_1 dmp")          # stderr is not a terminal under pytest
    for k in range(11):
        bar(k / 10, 0.1 * k)
    bar.close()
    study = StudyProgress()
    study(1, 3, 0, "u1/section_1__dmp__r0")
    study.close()
    assert capsys.readouterr().err == ""
    forced = StudyProgress(enabled=True)
    forced(1, 2, 1, "u1/section_1__dmp__r0")
    forced.close()
    err = capsys.readouterr().err
    assert "1/2 done, 1 failed" in err and "u1/section_1__dmp__r0" in err


def test_progress_bars_start_no_monitor_thread():
    from tqdm import tqdm

    before = threading.active_count()
    bar = TransportProgress("section_1 dmp (hw)", enabled=True)
    bar(0.5, 1.0)
    assert tqdm.monitor_interval == 0 and tqdm.monitor is None
    assert threading.active_count() == before
    bar.close()


# ---- python -m and the one error policy ------------------------------------------------------


def test_python_m_cli_help_lists_set_and_graphviz():
    proc = subprocess.run([sys.executable, "-m", "cowlift_drake.cli", "run", "--help"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0
    assert "--set KEY.PATH=VALUE" in proc.stdout and "--graphviz FILE" in proc.stdout


def test_one_error_policy_for_plan_study_and_analyze(tmp_path, capsys):
    errors = {}
    assert main(["plan", str(DATA / "unknown_key.yaml")]) == 2
    errors["plan"] = capsys.readouterr().err
    assert main(["study", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "s")]) == 2
    errors["study"] = capsys.readouterr().err
    bad = tmp_path / "q.csv"
    bad.write_text("subject,mode,item,response\nP1,DMP,cooperative,9\n")
    assert main(["analyze", "questionnaire", str(bad), "--out", str(tmp_path / "a")]) == 2
    errors["analyze"] = capsys.readouterr().err
    for cmd, err in errors.items():
        m = ONE_LINE_ERROR.match(err)
        assert m and m["cmd"] == cmd, err
        assert "Traceback" not in err
    assert "missing.yaml" in errors["study"] and "q.csv" in errors["analyze"]


def test_debug_shows_the_traceback_for_every_command(tmp_path):
    with pytest.raises(ScenarioError):
        main(["--debug", "study", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "s")])
    with pytest.raises(ScenarioError):
        main(["--debug", "plan", str(DATA / "unknown_key.yaml")])


def test_building_the_parser_loads_no_scientific_stack():
    """Every ``cowlift`` process builds the whole parser: bridges and ``--help`` must not pay for
    scipy, matplotlib or the planner (about 2.5 s of start-up before the lazy imports)."""
    import subprocess
    import sys

    code = ("import sys\nfrom cowlift_drake.cli import build_parser\nbuild_parser()\n"
            "print(','.join(m for m in ('scipy', 'matplotlib', 'cowlift_drake.execution',"
            " 'cowlift_drake.planning.transport') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120)
    assert out.stdout.strip() == "", f"loaded at parser build: {out.stdout.strip()}"


# ---- stop_on_signals -------------------------------------------------------------------------


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_sigterm_and_sigint_set_the_stop_flag_or_call_the_stop(signum):
    class Loop:
        stop_requested = False

    loop, calls = Loop(), []
    saved = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        stop_on_signals(loop)
        os.kill(os.getpid(), signum)
        assert loop.stop_requested
        stop_on_signals(lambda: calls.append(signum))
        os.kill(os.getpid(), signum)
        assert calls == [signum]
    finally:
        for s, handler in saved.items():
            signal.signal(s, handler)
