"""``cowlift calibrate-ft --hardware`` end to end: ``cowlift driver-sim`` (the simulated robot,
its wrist FT 300 with a known bias and mounting, no partner) in a subprocess over loopback LCM,
the controller side in this process through the command line.

It refuses to start with the robot away from the first pose (nothing written), then visits four
static poses around the first transport's start (where driver-sim puts the robot), recovers the
bias, payload mass, centre of mass and mounting within the issue's tolerances (bias 0.05 N /
0.005 N·m, mass 2 %, CoM 5 mm, yaw 0.5°), and the executed joint speeds (the driver's plant and
the status stream) stay within the plan's (+15 %: the jitter buffer plays late commands back up
to 10 % faster, plus the servo's overshoot).
"""

from __future__ import annotations

import re

import numpy as np
import yaml

from cowlift_drake.cli import main as cowlift_main
from cowlift_drake.ft_calibration import model_payload
from cowlift_drake.ft_fit import rotate_wrench, rotation_rpy_deg
from cowlift_drake.planning.transport import TransportPlanner
from cowlift_drake.scenario import load_scenario
from tests.hardware.procs import (
    hardware_cli,
    read_json,
    relaxed_scenario_file,
    spawned,
    unique_url,
    wait,
    wait_for_status,
)

TRUE_OFFSET = [0.03, -0.02, 0.01, 1.5, -2.0, 3.0]
TRUE_RPY_DEG = [0.8, -0.5, 12.0]
#: Four poses around the first transport's start clear of the table (tilts towards it collide).
OFFSETS = "0,0,0;0,45,0;45,0,0;30,30,90"


def test_calibrate_ft_through_the_robot_bridge(tmp_path, capsys):
    url = unique_url()
    # As the other process tests: this shared machine loses its CPUs for tens of ms at a time;
    # a 50 ms watchdog would hold the robot on those stalls (holds are safe but slow the run).
    path = relaxed_scenario_file(tmp_path, url)
    truth = ["--set", f"ft_sensor.offset={TRUE_OFFSET}",
             "--set", f"ft_sensor.mounting_rpy_deg={TRUE_RPY_DEG}"]
    scenario = load_scenario(path)
    start = np.degrees(TransportPlanner(scenario).query(0).q_start)
    report = tmp_path / "driver.json"
    log = tmp_path / "driver.log"
    out = tmp_path / "ft_calibration.yaml"
    driver = hardware_cli("driver-sim", str(path), *truth, "--transport", "1", "--human", "none",
                          "--exit-after-idle", "1.0", "--max-wait", "120", "--report",
                          str(report))
    with spawned(driver, log) as proc:
        wait_for_status(url, log)
        # The default base (the demonstration's middle) is not where the robot is: refused.
        assert cowlift_main(["calibrate-ft", str(path), *truth, "--hardware", "--out",
                             str(out)]) == 2
        assert "not at the first pose" in capsys.readouterr().err and not out.exists()
        rc = cowlift_main(["calibrate-ft", str(path), *truth, "--hardware", "--out", str(out),
                           "--base-deg", ",".join(f"{x:.9f}" for x in start),
                           "--wrist-offsets", OFFSETS, "--settle", "0.3", "--sample", "0.5"])
        err = capsys.readouterr().err
        assert rc == 0, err[-3000:]
        assert wait(proc, log, 60) == 0, log.read_text()[-3000:]

    fragment = yaml.safe_load(out.read_text())
    true_mass, true_com = model_payload(scenario)
    true_bias_S = rotate_wrench(rotation_rpy_deg(TRUE_RPY_DEG), np.array(TRUE_OFFSET))
    comp = fragment["wrench_compensation"]
    bias = np.array(comp["bias"])
    assert np.abs(bias[3:] - true_bias_S[3:]).max() <= 0.05, bias         # N
    assert np.abs(bias[:3] - true_bias_S[:3]).max() <= 0.005, bias        # N·m
    assert abs(comp["payload_mass_kg"] - true_mass) <= 0.02 * true_mass
    assert np.linalg.norm(np.array(comp["payload_com_m"]) - true_com) <= 0.005
    rpy = fragment["hardware"]["ft300"]["mounting_rpy_deg"]
    assert abs(rpy[2] - TRUE_RPY_DEG[2]) <= 0.5
    np.testing.assert_allclose(rpy[:2], TRUE_RPY_DEG[:2], atol=0.5)

    # Executed joint speeds within the plan's: the controller's view (status velocities) ...
    speeds = re.search(r"executed up to ([\d.]+) % of the limits, planned up to ([\d.]+) %",
                       err)
    assert speeds, err[-2000:]
    executed, planned = (float(x) / 100 for x in speeds.groups())
    assert 0.1 < planned <= 0.5 and executed <= 1.15 * planned, (executed, planned)
    # ... and the driver's (its plant's joint velocities); nothing it had to reject.
    bridge = read_json(report)
    assert bridge["started"] and bridge["commands"]["rejected"] == 0
    assert bridge["max_joint_speed_ratio"] <= 1.15 * planned, (bridge["max_joint_speed_ratio"],
                                                               planned)
