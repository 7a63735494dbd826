"""Controller and robot bridge in two processes over real LCM traffic (loopback, ttl=0).

``cowlift driver-sim`` runs in a subprocess; the controller runs in this process, once through
the CLI (``cowlift run --hardware``) and once through the API with faults injected on the wire.
Path tolerance: the executed TCP paths of the hardware and the in-process run are compared as
curves (largest distance of a point of either to the other), ≤ 2 mm. Both sides run at the
process tests' loop period (``procs.LOOP_PERIOD_S``).
"""

import dataclasses

import numpy as np
import pytest

from cowlift_drake.cli import main as cowlift_main
from cowlift_drake.execution import run_transport
from cowlift_drake.link.config import hardware_config
from cowlift_drake.link.run import run_hardware_transport
from tests.procs import (
    LOOP_PERIOD_S,
    LOOP_SCENARIO,
    PATH_TOLERANCE_M,
    REALTIME_PRIORITY,
    driver_sim_cli,
    hold_ramp_s,
    loop_scenario_fixture,  # noqa: F401 (the module's scenario)
    path_distance,
    read_json,
    read_run,
    relaxed_scenario_file,
    spawned,
    unique_url,
    wait,
    wait_for_status,
)


@pytest.fixture(scope="module")
def simulated(scenario, planned):
    """The in-process reference run (same partner parameters and seed as driver-sim's)."""
    return run_transport(scenario, planned, "dmp_v")


def _driver(url, tmp_path, *extra):
    report = tmp_path / "driver.json"
    return driver_sim_cli(LOOP_SCENARIO, url, report, *extra, mode="dmp_v"), report


def test_dmp_v_run_over_lcm_matches_the_in_process_simulation(simulated, tmp_path):
    url = unique_url()
    # This shared VM loses its CPUs for tens of milliseconds at a time (hypervisor steal of
    # 10–20 % measured): a 50 ms watchdog would hold the robot on those stalls and the run
    # would no longer be comparable. The watchdog itself is tested with its defaults below.
    scenario_path = relaxed_scenario_file(tmp_path, url)
    cmd, report_path = _driver(url, tmp_path)
    log = tmp_path / "driver.log"
    out = tmp_path / "out"
    with spawned(cmd, log) as proc:
        wait_for_status(url, log)
        rc = cowlift_main(["run", str(scenario_path), "--hardware", "--mode", "dmp_v",
                           "--transport", "1", "--out", str(out), "--quiet", "--no-html"])
        assert wait(proc, log, 30) == 0, log.read_text()[-3000:]
    assert rc == 0
    folder = out / "section_1_dmp_v_hardware"
    summary, hw_log = read_run(folder)
    assert (folder / "faults.csv").exists() and (folder / "speed_override.png").exists()

    ref = simulated.summary
    assert summary["completed"] and ref["completed"]
    assert abs(summary["duration_s"] - ref["duration_s"]) <= 0.05 * ref["duration_s"], (
        summary["duration_s"], ref["duration_s"])
    dist = path_distance(hw_log, simulated.log)
    assert dist <= PATH_TOLERANCE_M, dist
    messages = summary["hardware"]["messages"]
    assert messages["status_accepted"] > 0.5 * summary["duration_s"] / LOOP_PERIOD_S
    # Every message that was sent arrived and was counted (issue 13: 41–72 "missing" before).
    assert messages["status_missing"] == 0 and messages["ft_missing"] == 0, messages
    assert messages["status_out_of_order"] == 0 and messages["status_undecodable"] == 0
    assert messages["status_received"] >= summary["duration_s"] / LOOP_PERIOD_S - 5
    assert summary["hardware"]["end_reason"] == "completed"

    driver = read_json(report_path)
    assert driver["started"] and driver["stop_reason"] == "idle"
    assert driver["commands"]["rejected"] == 0 and driver["commands"]["accepted"] > 1000
    assert driver["max_joint_speed_ratio"] < 1.0
    assert driver["max_tcp_speed_m_s"] <= summary["tcp_speed_cap_m_s"]


def test_faults_on_the_wire_hold_resume_and_are_reported(scenario, planned, tmp_path):
    url = unique_url()
    scenario = dataclasses.replace(scenario)
    scenario.hardware = dataclasses.replace(hardware_config(scenario), lcm_url=url,
                                            realtime_priority=REALTIME_PRIORITY)
    cfg = scenario.hardware
    stall_at, stall_for = 4.5, 0.3   # driver time (s)
    cmd, report_path = _driver(
        url, tmp_path, "--drop-status", "0.2", "--drop-seed", "1",
        "--stall-status", f"{stall_at}:{stall_for}", "--nan-ft", "7.0:0.1",
        "--wrong-joints", "2.0:0.1")
    log = tmp_path / "driver.log"
    with spawned(cmd, log) as proc:
        wait_for_status(url, log)
        run = run_hardware_transport(scenario, planned, "dmp_v")
        assert wait(proc, log, 30) == 0, log.read_text()[-3000:]
    driver = read_json(report_path)
    injected = driver["faults_injected"]
    # (of the statuses drawn for a drop: those published and those dropped)
    drawn = driver["status"]["published"] + injected["status_dropped"]
    assert injected["status_dropped"] > 0.15 * drawn, (injected, drawn)
    assert injected["status_stalled"] >= 0.9 * stall_for / LOOP_PERIOD_S
    assert injected["ft_nan"] >= 9       # 0.1 s of FT at 10 ms
    # (0.1 s of status, less the 20 % dropped)
    assert injected["status_wrong_joints"] >= 0.6 * 0.1 / LOOP_PERIOD_S

    # No crash, no limit violation: the run completes, the bridge rejected nothing and the
    # robot stayed within its joint speed and position limits and the TCP speed cap.
    assert run.completed
    assert driver["commands"]["rejected"] == 0
    assert driver["max_joint_speed_ratio"] < 1.0 and driver["min_joint_limit_margin_rad"] > 0
    assert driver["max_tcp_speed_m_s"] <= scenario.limits.tcp_speed_cap_m_s

    # Each fault is reported, at the time it happened (the driver reports when, on the shared
    # monotonic clock, the affected messages were due; mapped here to controller time).
    events = [(e.t_s, e.source, e.cause) for e in run.faults]
    window = {k: (run.controller_time(a), run.controller_time(b))
              for k, (a, b) in injected["wall_s"].items()}

    def times(source, cause):
        found = [t for t, s, c in events if (s, c) == (source, cause)]
        assert found, (source, cause, events)
        return found

    start, end = window["wrong_joints"]
    assert any(start - 0.01 <= t <= end + 0.02 for t in times("status", "wrong_joint_count"))
    start, end = window["nan"]
    assert any(start - 0.01 <= t <= end + 0.02 for t in times("ft", "non_finite"))
    stall_start, stall_end = window["stalled"]
    # The stale event of the stall: after it began (the statuses before it are 20 % dropped,
    # so the last one taken may be a few periods earlier), within the timeout and 70 ms.
    stale = [t for t in times("status", "stale")
             if stall_start <= t <= stall_start + cfg.status_timeout_s + 0.07]
    assert stale, (window["stalled"], [e for e in events if e[2] == "stale"])
    holds = times("watchdog", "hold")
    resumes = times("watchdog", "resume")
    assert len(holds) >= 3 and len(resumes) >= len(holds) - 1
    missing = run.counters["status_missing"]
    assert missing >= 0.9 * (injected["status_dropped"] + injected["status_stalled"])
    assert times("status", "missing")

    # The robot holds during the stall (σ brought to 0 jerk-limited within hold_ramp_s, then
    # the commanded position does not move) and resumes after it, once fresh data has flowed
    # for resume_after_s.
    log_t = run.log["t_s"]
    stall_hold = max(t for t in holds if t <= stale[0] + 1e-9)
    resume = min(t for t in resumes if t > stall_hold)
    assert resume >= stall_end + cfg.resume_after_s - 0.02
    during = (log_t > stall_hold + hold_ramp_s(scenario, planned)) & (log_t < resume - 0.02)
    assert during.sum() > 10
    assert np.all(run.log["sigma"][during] == 0.0)
    assert np.ptp(run.log["s_s"][during]) < 1e-9
    qd = np.column_stack([run.log[f"qd{i}_rad"] for i in range(1, 7)])
    assert np.max(np.ptp(qd[during], axis=0)) < 1e-9
    after = (log_t > resume + 0.05) & (log_t < resume + 1.0)
    assert run.log["s_s"][after][-1] > run.log["s_s"][after][0] + 0.05
