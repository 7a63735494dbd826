"""Grasp, carry and release as the steps of a transport, end to end in separate processes:
``cowlift driver-sim`` as the robot, ``cowlift gripper-sim`` (the simulated 2F-140 on a
pseudo-terminal) behind ``cowlift gripper-bridge``, and ``cowlift run --hardware --gripper`` in
this process. A grasp without an object refuses the transport before any command is sent."""

from __future__ import annotations

import itertools
import json
import signal

import pytest
from pydrake.lcm import DrakeLcm

from cowlift_drake.cli import main as cowlift_main
from tests.procs import (
    LOOP_SCENARIO,
    driver_sim_cli,
    hardware_cli,
    read_json,
    relaxed_scenario_file,
    spawned,
    unique_url,
    wait,
    wait_for_status,
    wait_for_text,
)


@pytest.mark.slow
def test_grasp_carry_release_in_order_and_no_object_refuses(tmp_path, capsys):
    url = unique_url()
    # As in test_loopback: relaxed stream timeouts, this shared VM stalls for tens of ms.
    scenario = relaxed_scenario_file(tmp_path, url, gripper="{modbus_timeout_s: 1.0}")
    port_file = tmp_path / "gripper.port"
    driver_report = tmp_path / "driver.json"
    driver = driver_sim_cli(LOOP_SCENARIO, url, driver_report, max_wait_s=120)
    sim = hardware_cli("gripper-sim", "--object", "absent", "--port-file", str(port_file))
    logs = {k: tmp_path / f"{k}.log" for k in ("driver", "sim", "bridge")}
    with spawned(driver, logs["driver"]) as robot, spawned(sim, logs["sim"]) as gripper_sim:
        wait_for_text(logs["sim"], "gripper-sim: serving")
        bridge = hardware_cli("gripper-bridge", str(scenario), "--port",
                              port_file.read_text().strip())
        with spawned(bridge, logs["bridge"]):
            wait_for_status(url, logs["driver"])
            wait_for_text(logs["bridge"], "activated on", 90.0)
            commands = []
            listener = DrakeLcm(url)
            listener.Subscribe("COWLIFT_COMMAND", commands.append)
            run = ["run", str(scenario), "--hardware", "--gripper", "--mode", "dmp",
                   "--transport", "1", "--quiet", "--no-html"]

            # 1. Nothing between the fingers: refused, nothing moves.
            assert cowlift_main(run) == 2
            err = capsys.readouterr().err
            assert "cowlift run: error: transport 'section_1': the grasp at the pick " \
                   "reported no object" in err
            while listener.HandleSubscriptions(0) > 0:
                pass
            assert commands == []

            # 2. The part is there: grasp, carry, release, in this order.
            gripper_sim.send_signal(signal.SIGUSR1)
            wait_for_text(logs["sim"], "object present")
            out = tmp_path / "out"
            assert cowlift_main([*run, "--out", str(out)]) == 0, capsys.readouterr().err
            err = capsys.readouterr().err
            lines = [line for line in err.splitlines() if line.startswith("hardware: section_1")]
            kinds = [line.split(": ")[2] for line in lines]
            assert kinds == ["grasp", "carry", "carry", "release"], err
            # 140 · (255 − 180) / (255 − 13) mm: the release of run 1 reported the open stop.
            assert "object held at 43.4 mm" in lines[0] and "completed" in lines[2]
            assert "opened to 140.0 mm" in lines[3]
            summary = json.loads((out / "section_1_dmp_hardware" / "summary.json").read_text())
            steps = summary["hardware"]["gripper_steps"]
            assert [s["step"] for s in steps] == kinds
            assert all(a["wall_s"] <= b["wall_s"] for a, b in itertools.pairwise(steps))
            assert summary["completed"]
            assert wait(robot, logs["driver"], 60) == 0
        bridge_log = logs["bridge"].read_text()
    assert bridge_log.count("close to 0.0 mm") == 2 and bridge_log.count("open to 140.0 mm") == 2
    assert bridge_log.count("object detected") == 1
    assert read_json(driver_report)["commands"]["accepted"] > 100
