"""The watchdog's view of the robot over real LCM, with a fault-injecting proxy in between.

Three processes: ``cowlift driver-sim`` publishes on the bridge URL, ``tests/hardware/lcm_proxy``
republishes (with faults) on the controller URL, and the controller (``cowlift run --hardware``
or ``run_hardware_transport``) runs in this process on the controller URL. Transport 1 in mode
``dmp`` (σ ≡ 1, ≈ 9.5 s). The proxy's fault times count from the first command it forwards.
"""

import csv
import dataclasses
import json
import re
import sys

import numpy as np
import pytest

from cowlift_drake.cli import main as cowlift_main
from cowlift_drake.link.config import hardware_config
from cowlift_drake.link.run import run_hardware_transport
from tests.procs import (
    LOOP_PERIOD_S,
    LOOP_SCENARIO,
    REALTIME_PRIORITY,
    driver_sim_cli,
    hold_ramp_s,
    loop_scenario_fixture,  # noqa: F401 (the module's scenario)
    read_json,
    scenario_file,
    spawned,
    unique_url,
    wait,
    wait_for_status,
)


def _driver(url, tmp_path):
    report = tmp_path / "driver.json"
    return driver_sim_cli(LOOP_SCENARIO, url, report), report


def _proxy(bridge_url, controller_url, tmp_path, *faults):
    report = tmp_path / "proxy.json"
    cmd = [sys.executable, "-m", "tests.link.lcm_proxy", "--bridge-url", bridge_url,
           "--controller-url", controller_url, "--report", str(report), *faults]
    return cmd, report


class Cell:
    """driver-sim on one URL, the proxy between it and the controller's URL."""

    def __init__(self, tmp_path, *faults):
        self.bridge_url, self.url = unique_url(), unique_url()
        self.tmp = tmp_path
        self.driver_cmd, self.driver_report = _driver(self.bridge_url, tmp_path)
        self.proxy_cmd, self.proxy_report = _proxy(self.bridge_url, self.url, tmp_path, *faults)

    def run(self, controller):
        """Start both peers, wait for status through the proxy, run ``controller()``; return its
        result once the bridge stopped (idle) and the proxy wrote its report."""
        drv_log, proxy_log = self.tmp / "driver.log", self.tmp / "proxy.log"
        with spawned(self.proxy_cmd, proxy_log) as proxy:
            with spawned(self.driver_cmd, drv_log) as driver:
                wait_for_status(self.url, drv_log)
                result = controller()
                assert wait(driver, drv_log, 30) == 0, drv_log.read_text()[-3000:]
            proxy.terminate()
            assert wait(proxy, proxy_log, 30) == 0, proxy_log.read_text()[-3000:]
        self.driver = read_json(self.driver_report)
        self.proxy = read_json(self.proxy_report)
        return result


def _events(run):
    return [(e.t_s, e.source, e.cause, e.detail) for e in run.faults]


def _find(events, source, cause):
    found = [e for e in events if (e[1], e[2]) == (source, cause)]
    assert found, (source, cause, [e[:3] for e in events])
    return found


def test_replayed_reordered_and_jumping_status_hold_or_are_ignored_with_cause_and_time(
        scenario, planned, tmp_path):
    scenario = dataclasses.replace(scenario)
    cell = Cell(tmp_path, "--reorder", "1.0:5:25", "--jump", "3.0:1:0.2",
                "--replay", "5.0:0.3")
    scenario.hardware = dataclasses.replace(hardware_config(scenario), lcm_url=cell.url,
                                            realtime_priority=REALTIME_PRIORITY)
    # Three times the tracking bound: what is under test is the watchdog's view of the status
    # stream, and on the loaded CI VM a stalled driver-sim put the robot 10+ mrad behind its
    # command 2 s after the faults (a tracking-error stop in 2 attempts of 2 in one CI run).
    # The bound itself is tested in test_protective_stop_hw.py and tests/test_safety.py.
    scenario.safety = dataclasses.replace(
        scenario.safety, tracking_error_rad=[3 * e for e in scenario.safety.tracking_error_rad])
    cfg = scenario.hardware
    run = cell.run(lambda: run_hardware_transport(scenario, planned, "dmp"))
    proxy, driver = cell.proxy, cell.driver
    events = _events(run)
    holds = [e[0] for e in _find(events, "watchdog", "hold")]
    resumes = [e[0] for e in _find(events, "watchdog", "resume")]

    assert run.completed and run.end_reason == "completed"
    assert driver["commands"]["rejected"] == 0
    assert driver["max_joint_speed_ratio"] < 1.0

    # Reordered pairs: the newer message is taken, the late one ignored and logged (at the time
    # the proxy sent it), and counted as arrived, not missing.
    pairs = proxy["reorder"]
    assert len(pairs) == 5
    late = _find(events, "status", "out_of_order")
    assert len(late) == 5
    for pair, event in zip(pairs, late, strict=True):
        assert f"utime {pair['late_utime']} µs is not newer than the newest" in event[3]
        sent = run.controller_time(pair["wall_s"])
        assert sent - 0.002 <= event[0] <= sent + 0.03, (sent, event)
    assert run.counters["status_late"] == 5
    # No message was lost on the wire: the only gap is the proxy's replay (its withheld
    # messages); the reordered ones are not counted as missing.
    assert run.counters["status_missing"] == proxy["replay"]["withheld"]
    assert run.counters["ft_missing"] == 0 and run.counters["status_undecodable"] == 0

    # A 0.2 rad spike of joint 1 in one message: refused, the robot holds at once, resumes
    # resume_after_s after the next (plausible) message.
    jump = proxy["jump"]
    sent = run.controller_time(jump["wall_s"])
    (t_jump, _, _, detail), = _find(events, "status", "implausible_step")
    assert sent - 0.002 <= t_jump <= sent + 0.03, (sent, t_jump)
    # (0.2 rad less the robot's own motion in that period)
    period_ms = f"{LOOP_PERIOD_S * 1e3:.1f} ms"
    moved = re.search(rf"joint_1 moved ([0-9.]+) rad in {period_ms} \(utime (\d+) µs\)", detail)
    assert moved and abs(float(moved.group(1)) - 0.2) < 0.01, detail
    assert int(moved.group(2)) == jump["utime"]
    # The plausible step: k × v_max × Δu + a, with Δu one status period.
    bound = re.search(rf"at most ([0-9.]+) rad is plausible \(([0-9.]+) × ([0-9.]+) rad/s × "
                      rf"{period_ms} \+ ([0-9.]+) rad\)", detail)
    assert bound, detail
    allowed, k, v, a = map(float, bound.groups())
    assert allowed == pytest.approx(k * v * LOOP_PERIOD_S + a, abs=1e-4) and allowed < 0.05
    assert any(abs(t - t_jump) < 1e-9 for t in holds)
    resume = min(t for t in resumes if t > t_jump)
    assert t_jump + cfg.resume_after_s - 0.01 <= resume <= t_jump + cfg.resume_after_s + 0.1
    assert run.counters["status_implausible"] == 1
    measured = np.column_stack([run.log[f"q{i}_rad"] for i in range(1, 7)])
    near = np.abs(run.log["t_s"] - t_jump) < 0.3
    assert np.max(np.abs(np.diff(measured[near, 0]))) < 0.02   # the spike never got out

    # Replay of two old messages for 0.3 s: none is taken (q frozen), so the status goes stale
    # status_timeout_s after the last fresh one: hold; resume once fresh data flows again.
    replay = proxy["replay"]
    start, end = (run.controller_time(w) for w in replay["wall_s"])
    replayed = _find(events, "status", "replayed")
    assert len(replayed) == replay["sent"] == run.counters["status_replayed"]
    assert all(start - 0.002 <= e[0] <= end + 0.03 for e in replayed)
    stale = [e[0] for e in _find(events, "status", "stale") if start <= e[0] <= end]
    assert stale and stale[0] <= start + cfg.status_timeout_s + 0.03, (start, stale)
    replay_hold = min(t for t in holds if t >= stale[0] - 1e-9)
    assert replay_hold <= stale[0] + 1e-9
    replay_resume = min(t for t in resumes if t > replay_hold)
    assert replay_resume >= end + cfg.resume_after_s - 0.02
    log_t = run.log["t_s"]
    # The hold stops the trajectory jerk-limited (SigmaGate): at rest after hold_ramp_s, and
    # from then on until the resume it does not advance.
    ramp = hold_ramp_s(scenario, planned)
    during = (log_t > replay_hold + ramp) & (log_t < replay_resume - 0.02)
    assert during.sum() > 10
    assert np.ptp(run.log["s_s"][during]) < 1e-9   # the trajectory did not advance


def test_lost_ft_stream_ends_the_run_with_its_reason(tmp_path):
    cell = Cell(tmp_path, "--drop-ft", "2.0")
    path = scenario_file(tmp_path, cell.url, realtime_priority=REALTIME_PRIORITY)
    out = tmp_path / "out"
    rc = cell.run(lambda: cowlift_main(["run", str(path), "--hardware", "--mode", "dmp",
                                        "--transport", "1", "--out", str(out), "--quiet",
                                        "--no-html"]))
    assert rc == 1   # not completed
    folder = out / "section_1_dmp_hardware"
    summary = json.loads((folder / "summary.json").read_text())
    with open(folder / "faults.csv") as f:
        rows = [(float(r["t_s"]), r["source"], r["cause"], r["detail"]) for r in csv.DictReader(f)]
    assert not summary["completed"]
    assert summary["hardware"]["end_reason"] == "ft_lost"
    assert "no accepted FT message for 2 s" in summary["hardware"]["end_detail"]
    assert summary["hardware"]["messages"]["lost"] == "ft_lost"
    # The drop starts ≈ 2.0 s (proxy time ≈ controller time − 7 ms): stale 50 ms after the last
    # reading, lost hardware.stream_give_up_s (2 s) after it; the run ends there, long before
    # simulation.duration_limit_s (60 s).
    (t_lost, _, _, detail), = [r for r in rows if r[1:3] == ("ft", "lost")]
    # The stale event that began the loss (a loaded VM can add an earlier, recovered one).
    t_stale = max(r[0] for r in rows if r[1:3] == ("ft", "stale") and r[0] <= t_lost)
    assert 2.0 <= t_stale <= 2.0 + 0.01 + 0.05 + 0.05, t_stale
    assert t_lost == pytest.approx(t_stale - 0.05 + 2.0, abs=0.02)
    assert "last FT message of any kind 2.0" in detail
    assert [r for r in rows if r[1:3] == ("controller", "stopped")]
    assert summary["duration_s"] == pytest.approx(t_lost, abs=0.01)
    # The status stream was fine all along.
    assert summary["hardware"]["messages"]["status_missing"] == 0
    assert cell.proxy["dropped"]["ft"] > 0


def test_fault_free_run_through_the_proxy_reports_no_missing_message(tmp_path):
    cell = Cell(tmp_path)
    path = scenario_file(tmp_path, cell.url, realtime_priority=REALTIME_PRIORITY)
    out = tmp_path / "out"
    rc = cell.run(lambda: cowlift_main(["run", str(path), "--hardware", "--mode", "dmp",
                                        "--transport", "1", "--out", str(out), "--quiet",
                                        "--no-html"]))
    assert rc == 0
    summary = json.loads((tmp_path / "out" / "section_1_dmp_hardware" / "summary.json")
                         .read_text())
    messages = summary["hardware"]["messages"]
    assert summary["completed"] and summary["hardware"]["end_reason"] == "completed"
    for stream in ("status", "ft"):
        assert messages[f"{stream}_missing"] == 0, messages
        assert messages[f"{stream}_out_of_order"] == 0, messages
        assert messages[f"{stream}_undecodable"] == 0, messages
    # The controller counts from its start check on: a message per status period of the run.
    assert cell.proxy["forwarded"]["status"] > messages["status_received"]
    assert messages["status_received"] >= summary["duration_s"] / LOOP_PERIOD_S - 5
