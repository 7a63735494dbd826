"""The protective stop over LCM: `cowlift run --hardware` against `cowlift driver-sim`.

A scenario whose tracking bound (2 mrad, no lag allowance) is tighter than the bridge's 20 ms
command buffer lets the measured motion lag the command trips the stop once the robot moves; the
run must then command a smooth stop from the measured state (the bridge rejects nothing and the
robot stays within its joint limits), report the trip in `faults.csv` and `summary.json`, and
exit with status 3.
"""

import csv
import json

import numpy as np

from cowlift_drake.cli import main as cowlift_main
from cowlift_drake.execution import EXIT_PROTECTIVE_STOP
from tests.procs import (
    driver_sim_cli,
    relaxed_scenario_file,
    spawned,
    unique_url,
    wait,
    wait_for_status,
)


def test_a_trip_over_lcm_stops_smoothly_is_logged_and_exits_3(tmp_path):
    url = unique_url()
    path = relaxed_scenario_file(tmp_path, url, safety={
        "tracking_error_rad": "[0.002, 0.002, 0.002, 0.002, 0.002, 0.002]",
        "hardware_command_lag_s": 0.0})
    report = tmp_path / "driver.json"
    cmd = driver_sim_cli(path, url, report, mode="dmp_v")
    log = tmp_path / "driver.log"
    out = tmp_path / "out"
    with spawned(cmd, log) as proc:
        wait_for_status(url, log)
        rc = cowlift_main(["run", str(path), "--hardware", "--mode", "dmp_v", "--transport", "1",
                           "--out", str(out), "--quiet", "--no-html"])
        assert wait(proc, log, 30) == 0, log.read_text()[-3000:]
    assert rc == EXIT_PROTECTIVE_STOP
    folder = out / "section_1_dmp_v_hardware"
    summary = json.loads((folder / "summary.json").read_text())
    trip = summary["protective_stop"]
    assert summary["protective_stops"] == 1 and trip["cause"] == "tracking_error"
    assert summary["hardware"]["end_reason"] == "protective_stop"
    rows = list(csv.DictReader(open(folder / "faults.csv")))
    stops = [r for r in rows if r["source"] == "protective_stop"]
    assert len(stops) == 1 and stops[0]["cause"] == "tracking_error"
    assert abs(float(stops[0]["t_s"]) - trip["t_s"]) < 1e-9
    # The stop was smooth and within the robot's limits on the bridge's side.
    driver = json.loads(report.read_text())
    assert driver["commands"]["rejected"] == 0
    assert driver["max_joint_speed_ratio"] < 1.0 and driver["min_joint_limit_margin_rad"] > 0
    # After the stop's duration the command holds still, near where the robot was measured.
    data = np.genfromtxt(folder / "log.csv", delimiter=",", names=True)
    qd = np.column_stack([data[f"qd{i}_rad"] for i in range(1, 7)])
    q = np.column_stack([data[f"q{i}_rad"] for i in range(1, 7)])
    rest = data["t_s"] > trip["t_s"] + trip["stop_duration_s"] + 0.02
    assert rest.sum() >= 5
    assert np.ptp(qd[rest], axis=0).max() < 1e-9
    assert np.all(data["sigma"][data["t_s"] > trip["t_s"] + 0.011] == 0.0)
    assert np.max(np.abs(q[rest][-1] - qd[rest][-1])) < 0.005
