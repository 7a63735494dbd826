"""``cowlift session --hardware`` against the simulated robot bridge (``cowlift driver-sim``) over
loopback LCM: the teaching step records the hand-guided demonstration from the status stream (as
``cowlift record-demo``), the transport runs as ``cowlift run --hardware``; three processes, the
session driven through its prompts."""

from __future__ import annotations

import csv
import json
import subprocess

import pytest

from cowlift_drake.paths import DEFAULT_SCENARIO
from tests.hardware.procs import (
    REALTIME_PRIORITY,
    hardware_cli,
    scenario_file,
    spawned,
    unique_url,
    wait,
    wait_for_status,
)
from tests.lab.session_helpers import cli, drive, write_protocol


@pytest.mark.slow
def test_hardware_session_teaches_and_transports_over_lcm(tmp_path):
    url = unique_url()
    # generous watchdog timeouts: this shared VM stalls for tens of ms (tests/hardware)
    scenario = scenario_file(tmp_path, url, status_timeout_s=0.2, ft_timeout_s=0.2,
                             realtime_priority=REALTIME_PRIORITY)
    protocol, _ = write_protocol(tmp_path, modes=("dmp_v",), transports=1, confirm=True,
                                 rest_s=0.5, questionnaire="template")
    text = json.loads(protocol.read_text())
    text["scenario"] = str(scenario)
    protocol.write_text(json.dumps(text))
    demo = DEFAULT_SCENARIO.parent / "demos" / "cowl_lip_demo.csv"
    guide = hardware_cli("driver-sim", str(scenario), "--hand-guide", str(demo), "--lcm-url",
                         url, "--lead-in", "1.0", "--tail", "1.5")
    bridge = hardware_cli("driver-sim", str(scenario), "--transport", "1", "--mode", "dmp_v",
                          "--lcm-url", url, "--exit-after-idle", "1.0", "--max-wait", "90",
                          "--realtime-priority", str(REALTIME_PRIORITY))
    drivers: list[subprocess.Popen] = []
    logs = [tmp_path / "guide.log", tmp_path / "bridge.log"]

    with spawned(guide, logs[0]) as guide_proc:
        def on_line(line: str):
            if "step teaching" in line and "press Enter" in line:
                return "\n"   # the recorder listens while the guided motion starts
            if "step dmp_v_t1" in line and "press Enter" in line:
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
    summary = json.loads((steps / "dmp_v_t1" / "summary.json").read_text())
    assert summary["completed"] and summary["hardware"]["end_reason"] == "completed"
    transport = json.loads((steps / "dmp_v_t1" / "transport.json").read_text())
    # the real-time loop: the transport's LSL span is its controller duration (plus settling)
    span = transport["lsl_end_s"] - transport["lsl_start_s"]
    assert summary["duration_s"] <= span <= summary["duration_s"] + 5.0
    with open(steps / "questionnaire_dmp_v" / "questionnaire.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 14 and all(r["response"] == "" for r in rows)
