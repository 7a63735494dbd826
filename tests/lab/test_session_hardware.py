"""``cowlift session --hardware`` against the simulated robot bridge (``cowlift driver-sim``) over
loopback LCM: the teaching step records the hand-guided demonstration from the status stream (as
``cowlift record-demo``); the robot then stands at another transport's pick (the bridge simulates
transport 2), so the session first brings it back to its transport's pick (the return motion:
planned, timed, checked, executed as ``cowlift run --hardware``, after a prompt), then runs the
transport as ``cowlift run --hardware``; three processes, the session driven through its
prompts."""

from __future__ import annotations

import csv
import json
import subprocess

import numpy as np
import pytest

from cowlift_drake.paths import DEFAULT_SCENARIO
from cowlift_drake.planning.transport import TransportPlanner
from cowlift_drake.scenario import load_scenario
from tests.lab.session_helpers import cli, drive, write_protocol
from tests.procs import (
    REALTIME_PRIORITY,
    hardware_cli,
    relaxed_scenario_file,
    spawned,
    unique_url,
    wait,
    wait_for_status,
)


@pytest.mark.slow
def test_hardware_session_teaches_and_transports_over_lcm(tmp_path):
    url = unique_url()
    # generous watchdog timeouts: this shared VM stalls for tens of ms (tests/hardware)
    scenario = relaxed_scenario_file(tmp_path, url)
    protocol, _ = write_protocol(tmp_path, modes=("dmp",), transports=1, confirm=True,
                                 rest_s=0.5, questionnaire="template")
    text = json.loads(protocol.read_text())
    text["scenario"] = str(scenario)
    protocol.write_text(json.dumps(text))
    demo = DEFAULT_SCENARIO.parent / "demos" / "cowl_lip_demo.csv"
    guide = hardware_cli("driver-sim", str(scenario), "--hand-guide", str(demo), "--lcm-url",
                         url, "--lead-in", "1.0", "--tail", "1.5")
    # the robot at transport 2's pick, nobody holding the part (one bridge for the return and
    # the transport: it stays up between the two runs, stopped at the end)
    bridge = hardware_cli("driver-sim", str(scenario), "--transport", "2", "--mode", "dmp",
                          "--human", "none", "--lcm-url", url, "--exit-after-idle", "60",
                          "--max-wait", "90", "--realtime-priority", str(REALTIME_PRIORITY))
    drivers: list[subprocess.Popen] = []
    logs = [tmp_path / "guide.log", tmp_path / "bridge.log"]

    with spawned(guide, logs[0]) as guide_proc:
        def on_line(line: str):
            if "step teaching" in line and "press Enter" in line:
                return "\n"   # the recorder listens while the guided motion starts
            if "step dmp_t1: transport" in line and "press Enter" in line:
                assert wait(guide_proc, logs[0], 90) == 0, logs[0].read_text()
                ctx = spawned(bridge, logs[1])
                drivers.append(ctx)
                ctx.__enter__()
                wait_for_status(url, logs[1])   # the bridge plans and builds first
                return "\n"
            return "\n" if "press Enter" in line else None

        session = cli("session", str(protocol), "--participant", "H1", "--hardware")
        try:
            lines = drive(session, on_line)
        finally:
            for ctx in drivers:
                ctx.__exit__(None, None, None)
    assert any("session H1: complete" in line for line in lines), (
        "\n".join(lines[-5:]) + session.stderr.read()
        + (logs[1].read_text()[-2000:] if logs[1].exists() else ""))
    steps = tmp_path / "participants" / "H1" / "steps"
    teaching = json.loads((steps / "teaching" / "teaching.json").read_text())
    assert teaching["demo_samples"] > 100 and teaching["dmp_plan"]
    assert any("step dmp_t1: return to the pick" in line and "press Enter" in line
               for line in lines)
    # the return: from transport 2's pick to transport 1's, within the limits, collision free
    back = json.loads((steps / "dmp_t1" / "return.json").read_text())
    planner = TransportPlanner(load_scenario(scenario))
    np.testing.assert_allclose(back["from_q_rad"], planner.query(1).q_start, atol=0.02)
    np.testing.assert_allclose(back["to_q_rad"], planner.query(0).q_start, atol=1e-4)
    assert back["completed"] and back["end_reason"] == "completed"
    assert back["plan"]["collision_free"] and back["plan"]["max_joint_speed_ratio"] <= 1.0
    assert back["plan"]["max_tcp_speed_m_s"] <= back["plan"]["tcp_speed_limit_m_s"]
    assert back["lsl_start_s"] < back["lsl_end_s"]
    back_summary = json.loads((steps / "dmp_t1" / "return_summary.json").read_text())
    assert back_summary["mode"] == "bitrrt" and back_summary["protective_stops"] == 0
    # σ: nobody's force scales it; after the gate's start ramp (2.5 /s, every hardware run)
    # it is 1 until the end
    with open(steps / "dmp_t1" / "return_log.csv", newline="") as f:
        log = [(float(r["t_s"]), float(r["sigma"])) for r in csv.DictReader(f)]
    assert len(log) > 100 and all(sigma == 1.0 for t, sigma in log if t >= 0.45)
    summary = json.loads((steps / "dmp_t1" / "summary.json").read_text())
    assert summary["completed"] and summary["hardware"]["end_reason"] == "completed"
    transport = json.loads((steps / "dmp_t1" / "transport.json").read_text())
    assert transport["lsl_start_s"] > back["lsl_end_s"]
    # the real-time loop: the transport's LSL span is its controller duration (plus settling)
    span = transport["lsl_end_s"] - transport["lsl_start_s"]
    assert summary["duration_s"] <= span <= summary["duration_s"] + 5.0
    with open(steps / "questionnaire_dmp" / "questionnaire.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 14 and all(r["response"] == "" for r in rows)
