"""``cowlift calibrate-ft --hardware`` end to end: ``cowlift driver-sim`` (the simulated robot,
its wrist FT 300 with a known bias and mounting, no partner) in a subprocess over loopback LCM,
the controller side in this process through the command line.

It refuses to start with the robot away from the first pose (nothing written), then visits four
static poses around the first transport's start (where driver-sim puts the robot), recovers the
bias, payload mass, centre of mass and mounting within the issue's tolerances (bias 0.05 N /
0.005 N·m, mass 2 %, CoM 5 mm, yaw 0.5°), and the executed joint speeds (the driver's plant and
the status stream) stay within the plan's (+15 %: the jitter buffer plays late commands back up
to 10 % faster, plus the servo's overshoot). Then ``--check`` with the written fragment applied:
against the bridge that still rotates the readings by the old mounting it fails (exit 1: the
pitfall docs/hardware.md warns of), and against a bridge restarted with the calibrated mounting
it passes; neither writes anything.
"""

from __future__ import annotations

import re
import signal

import numpy as np
import yaml

from cowlift_drake.calibration.fit import rotate_wrench, rotation_rpy_deg
from cowlift_drake.calibration.procedure import fragment_overrides, model_payload
from cowlift_drake.cli import main as cowlift_main
from cowlift_drake.planning.transport import TransportPlanner
from cowlift_drake.scenario import load_scenario
from tests.procs import (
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


def _check(path, sets: list[str], base_deg, capsys) -> int:
    """``calibrate-ft --hardware --check`` on three quick poses from ``base_deg``; the exit
    status, after checking the verdict line agrees with it."""
    rc = cowlift_main(["calibrate-ft", str(path), *sets, "--hardware", "--check", "--quiet",
                       "--base-deg", ",".join(f"{x:.9f}" for x in base_deg),
                       "--wrist-offsets", "0,0,0;0,45,0;45,0,0",
                       "--settle", "0.3", "--sample", "0.3"])
    printed = capsys.readouterr()
    verdict = {0: "PASS", 1: "FAIL"}.get(rc)
    assert verdict is not None and verdict in printed.out, printed.out + printed.err[-3000:]
    return rc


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
                          "--exit-after-idle", "20", "--max-wait", "120", "--report",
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
        # --check with the fragment applied, against the bridge that still applies the old
        # mounting to every reading: the calibration does not fit what it receives.
        calibrated = [a for k, v in fragment_overrides(yaml.safe_load(out.read_text())).items()
                      for a in ("--set", f"{k}={v}")]
        written = out.read_text()
        assert _check(path, [*truth, *calibrated], start, capsys) == 1
        proc.send_signal(signal.SIGTERM)   # a clean stop: the driver writes its report
        assert wait(proc, log, 60) == 0, log.read_text()[-3000:]
    # The bridge restarted with the calibrated mounting (as docs/hardware.md says to): PASS.
    log2 = tmp_path / "driver2.log"
    driver2 = hardware_cli("driver-sim", str(path), *truth, *calibrated, "--transport", "1",
                           "--human", "none", "--exit-after-idle", "20", "--max-wait", "120")
    with spawned(driver2, log2) as proc2:
        wait_for_status(url, log2)
        assert _check(path, [*truth, *calibrated], start, capsys) == 0
        proc2.send_signal(signal.SIGTERM)
        assert wait(proc2, log2, 60) == 0, log2.read_text()[-3000:]
    assert out.read_text() == written   # --check writes nothing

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
