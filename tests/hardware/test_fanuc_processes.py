"""The Stream Motion path in separate processes: ``cowlift fake-fanuc`` (UDP + RMI on loopback)
⇄ ``cowlift fanuc-bridge`` ⇄ LCM ⇄ the controller (``cowlift run --hardware``, in this process).

The reference is the in-process simulation of the same transport (``run_transport``): the
executed TCP paths are compared as curves (≤ 2 mm) and the durations within 5 %.
"""

import csv
import json
import time

import numpy as np
import pytest

from cowlift_drake.cli import main as cowlift_main
from cowlift_drake.execution import run_transport
from cowlift_drake.planning.transport import TransportPlanner
from cowlift_drake.scenario import load_scenario
from tests.hardware.procs import (
    REALTIME_PRIORITY,
    SCENARIO,
    hardware_cli,
    read_json,
    scenario_file,
    spawned,
    unique_url,
    wait,
    wait_for_status,
)
from tests.hardware.test_loopback import PATH_TOLERANCE_M, _curve_distance, _tcp


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(SCENARIO)


@pytest.fixture(scope="module")
def planned(scenario):
    return TransportPlanner(scenario).plan(0, "dmp")


def _start_fake(tmp_path, *extra):
    """``cowlift fake-fanuc`` on free ports; returns (command, report path, ports file)."""
    ports = tmp_path / "ports.json"
    report = tmp_path / "fake.json"
    cmd = hardware_cli("fake-fanuc", SCENARIO, "--port", "0", "--rmi-port", "0",
                       "--ready-file", str(ports), "--report", str(report),
                       "--exit-after-idle", "2", "--set",
                       f"hardware.realtime_priority={REALTIME_PRIORITY}", *extra)
    return cmd, report, ports


def _ports(path, log, timeout_s=90.0):
    deadline = time.monotonic() + timeout_s
    while not path.exists():
        if time.monotonic() > deadline:
            raise AssertionError(f"fake-fanuc did not start:\n{log.read_text()[-3000:]}")
        time.sleep(0.1)
    p = json.loads(path.read_text())
    return str(p["port"]), str(p["rmi_port"])


def _bridge(url, ports, tmp_path, *extra):
    report = tmp_path / "bridge.json"
    cmd = hardware_cli("fanuc-bridge", SCENARIO, "--robot", "127.0.0.1", "--port", ports[0],
                       "--rmi-port", ports[1], "--lcm-url", url, "--report", str(report),
                       "--set", "hardware.fanuc.ready_hold_s=0.3",
                       "--set", f"hardware.realtime_priority={2 * REALTIME_PRIORITY}", *extra)
    return cmd, report


def test_dmp_v_through_the_stream_motion_bridge_matches_the_in_process_simulation(
        scenario, planned, tmp_path):
    url = unique_url()
    scenario_path = scenario_file(tmp_path, url, realtime_priority=REALTIME_PRIORITY,
                                  status_timeout_s=0.2, ft_timeout_s=0.2)
    fake_cmd, fake_report, ports_file = _start_fake(tmp_path, "--version4", "--limit-mode",
                                                    "smooth")
    fake_log, bridge_log = tmp_path / "fake.log", tmp_path / "bridge.log"
    out = tmp_path / "out"
    with spawned(fake_cmd, fake_log) as fake:
        ports = _ports(ports_file, fake_log)
        bridge_cmd, bridge_report = _bridge(url, ports, tmp_path, "--exit-after-idle", "1.0")
        with spawned(bridge_cmd, bridge_log) as bridge:
            wait_for_status(url, bridge_log)
            rc = cowlift_main(["run", str(scenario_path), "--hardware", "--mode", "dmp_v",
                               "--transport", "1", "--out", str(out), "--quiet", "--no-html"])
            assert wait(bridge, bridge_log, 30) == 0, bridge_log.read_text()[-3000:]
        assert wait(fake, fake_log, 30) == 0, fake_log.read_text()[-3000:]
    assert rc == 0
    folder = out / "section_1_dmp_v_hardware"
    summary = json.loads((folder / "summary.json").read_text())
    with open(folder / "log.csv") as f:
        rows = list(csv.DictReader(f))
    hw_log = {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}

    ref = run_transport(scenario, planned, "dmp_v").summary
    assert summary["completed"] and ref["completed"]
    assert abs(summary["duration_s"] - ref["duration_s"]) <= 0.05 * ref["duration_s"], (
        summary["duration_s"], ref["duration_s"])
    sim = run_transport(scenario, planned, "dmp_v").log
    dist = max(_curve_distance(_tcp(hw_log), _tcp(sim)), _curve_distance(_tcp(sim), _tcp(hw_log)))
    assert dist <= PATH_TOLERANCE_M, dist

    bridge = read_json(bridge_report)
    assert bridge["started"] and bridge["stop_reason"] == "idle"
    assert bridge["sampling_rate_ms"] == 4 and bridge["version"] == 3
    assert bridge["j3_check"]["independent"]["position_mm"] < 0.1
    assert bridge["gate"]["rejected"] == 0 and bridge["gate"]["accepted"] > 1000
    assert bridge["motion_commands"] > 0.5 * summary["duration_s"] / 0.004
    assert bridge["refused_packets"] == {} and bridge["sequence_errors"] == 0
    shutdown = bridge["shutdown"]
    assert shutdown["last_command_sent"] and shutdown["in_motion_cleared"]
    assert shutdown["aborted"] and shutdown["stop_sent"]
    fake = read_json(fake_report)
    assert fake["alarms"] == [] and fake["sessions"] == 1
    assert fake["rmi"]["FRC_Call"] == 1 and fake["rmi"]["FRC_Abort"] == 1
    kinds = [e["kind"] for e in fake["events"]]
    assert kinds.index("last_command") < kinds.index("stop")
    # The commands the fake executed stayed within its speed table (the model's limits).
    assert all(v <= lim + 1e-6 for v, lim in zip(fake["max_joint_speed_deg_s"],
                                                   [80, 80, 120, 180, 180, 180], strict=True))


def _refused(tmp_path, fake_extra, bridge_extra=()):
    """Run a bridge against a fake that should make it refuse; (exit status, its log)."""
    fake_cmd, _, ports_file = _start_fake(tmp_path, "--human", "none", *fake_extra)
    fake_log, bridge_log = tmp_path / "fake.log", tmp_path / "bridge.log"
    with spawned(fake_cmd, fake_log):
        ports = _ports(ports_file, fake_log)
        bridge_cmd, _ = _bridge(unique_url(), ports, tmp_path, "--duration", "1",
                                *bridge_extra)
        with spawned(bridge_cmd, bridge_log) as bridge:
            rc = wait(bridge, bridge_log, 90)
    return rc, bridge_log.read_text()


def test_the_wrong_j3_convention_is_refused_naming_the_one_that_fits(tmp_path):
    rc, log = _refused(tmp_path, ["--j3", "coupled"])
    assert rc == 2, log
    line = next(x for x in log.splitlines() if "error:" in x)
    assert "hardware.fanuc.j3_convention: 'independent' does not fit" in line
    assert "the convention that fits is 'coupled'" in line


def test_a_sampling_rate_other_than_the_status_period_is_refused_naming_both(tmp_path):
    rc, log = _refused(tmp_path, ["--sampling-ms", "8"])
    assert rc == 2, log
    line = next(x for x in log.splitlines() if "error:" in x)
    assert "streams every 8 ms but hardware.status_period_s is 4 ms" in line


def test_a_start_offset_of_15_mrad_is_spliced_not_rejected(scenario, tmp_path):
    """The robot stands 15 mrad (J1) from the plan's start; a controller (this process) sends
    the plan's start. The bridge moves there at the splice speed, shaped, then follows."""
    from drake import lcmt_robot_state
    from pydrake.lcm import DrakeLcm

    from cowlift_drake.hardware.fanuc_bridge import decode_robot_state
    from cowlift_drake.hardware.protocol import encode_command

    q_plan = TransportPlanner(scenario).query(0).q_start
    url = unique_url()
    # "smooth" (newer firmware): on this loaded test machine a late answer makes a coasted
    # period, which the "alarm" mode may read as jerk.
    fake_cmd, fake_report, ports_file = _start_fake(tmp_path, "--human", "none",
                                                    "--start-offset", "0.015",
                                                    "--limit-mode", "smooth")
    fake_log, bridge_log = tmp_path / "fake.log", tmp_path / "bridge.log"
    lcm = DrakeLcm(url)
    states = []
    lcm.Subscribe("COWLIFT_ROBOT_STATE",
                  lambda d: states.append(decode_robot_state(lcmt_robot_state.decode(d))))
    with spawned(fake_cmd, fake_log) as fake:
        ports = _ports(ports_file, fake_log)
        bridge_cmd, bridge_report = _bridge(url, ports, tmp_path, "--exit-after-idle", "0.5")
        with spawned(bridge_cmd, bridge_log) as bridge:
            wait_for_status(url, bridge_log)
            t0 = time.monotonic()
            k = 0
            while time.monotonic() - t0 < 2.5:          # 2.5 s of commands at the plan's start
                lcm.Publish("COWLIFT_COMMAND", encode_command(k * 4000, q_plan, True).encode())
                k += 1
                end = t0 + k * 0.004
                while time.monotonic() < end:
                    lcm.HandleSubscriptions(1)
            assert wait(bridge, bridge_log, 30) == 0, bridge_log.read_text()[-3000:]
        assert wait(fake, fake_log, 30) == 0, fake_log.read_text()[-3000:]
    bridge = read_json(bridge_report)
    fake = read_json(fake_report)
    assert bridge["gate"]["rejected"] == 0 and bridge["splices"] == 1, bridge["events"]
    causes = [e["cause"] for e in bridge["events"]]
    assert "splice" in causes and "splice_done" in causes, (bridge["events"], fake["alarms"])
    splice = next(e for e in bridge["events"] if e["cause"] == "splice")
    assert "15.0 mrad from the robot" in splice["detail"]
    assert fake["alarms"] == []
    # The robot reached the plan's start, no faster than the splice speed (0.1 × 80 °/s on J1).
    assert np.max(np.abs(np.array(fake["q_final_rad"]) - q_plan)) < 1e-3
    assert fake["max_joint_speed_deg_s"][0] <= 0.1 * 80.0 + 1e-6
    # Motion was reported impossible during the splice, possible after it.
    possible = [s["motion_possible"] for s in states if s is not None]
    assert 0.0 in possible and possible[-1] == 1.0


def test_contact_stop_holds_and_resumes_and_an_e_stop_ends_the_session(scenario, tmp_path):
    """A contact stop (0.5 s into the motion, for 0.4 s) holds the robot and is reported; when
    it clears, the bridge re-syncs from the measured position and resumes. An E-stop (at 2 s)
    ends the session: reported by both sides, clean shutdown."""
    from drake import lcmt_robot_state
    from pydrake.lcm import DrakeLcm

    from cowlift_drake.hardware.fanuc_bridge import decode_robot_state
    from cowlift_drake.hardware.protocol import encode_command

    q0 = TransportPlanner(scenario).query(0).q_start
    url = unique_url()
    fake_cmd, fake_report, ports_file = _start_fake(tmp_path, "--human", "none",
                                                    "--contact-stop", "0.5:0.4",
                                                    "--estop", "2.0:1.0",
                                                    "--limit-mode", "smooth")
    fake_log, bridge_log = tmp_path / "fake.log", tmp_path / "bridge.log"
    lcm = DrakeLcm(url)
    states = []
    lcm.Subscribe("COWLIFT_ROBOT_STATE",
                  lambda d: states.append(decode_robot_state(lcmt_robot_state.decode(d))))
    with spawned(fake_cmd, fake_log) as fake:
        ports = _ports(ports_file, fake_log)
        bridge_cmd, bridge_report = _bridge(url, ports, tmp_path)
        with spawned(bridge_cmd, bridge_log) as bridge:
            wait_for_status(url, bridge_log)
            t0 = time.monotonic()
            k = 0
            # A slow J6 motion (0.05 rad/s) from the start, until the bridge ends.
            while bridge.poll() is None and time.monotonic() - t0 < 20:
                q = q0 + np.r_[0, 0, 0, 0, 0, 0.05 * min(k * 0.004, 1.0)]
                lcm.Publish("COWLIFT_COMMAND", encode_command(k * 4000, q, True).encode())
                k += 1
                end = t0 + k * 0.004
                while time.monotonic() < end:
                    lcm.HandleSubscriptions(1)
            assert wait(bridge, bridge_log, 30) == 0, bridge_log.read_text()[-3000:]
        assert wait(fake, fake_log, 30) == 0, fake_log.read_text()[-3000:]
    bridge = read_json(bridge_report)
    fake = read_json(fake_report)
    details = [(e["cause"], e["detail"]) for e in bridge["events"]]
    causes = [c for c, _ in details]
    assert ("hold", "robot: contact_stop") in details, details
    assert causes.index("hold") < causes.index("resume") < causes.index("splice_done")
    assert "e_stop" in causes and bridge["stop_reason"] == "e_stop"
    assert bridge["shutdown"]["aborted"] and bridge["shutdown"]["stop_sent"]
    assert bridge["gate"]["rejected"] == 0
    kinds = [e["kind"] for e in fake["events"]]
    assert "contact_stop" in kinds and "contact_clear" in kinds
    assert [a["code"] for a in fake["alarms"]] == ["SRVO-001"]
    # The controller side saw the causes on the robot-state channel.
    seen = [s for s in states if s is not None]
    assert any(s["contact_stop"] == 2.0 and s["motion_possible"] == 0.0 for s in seen)
    assert any(s["e_stop"] == 1.0 and s["in_error"] == 1.0 for s in seen)


def test_a_version_1_controller_is_driven_in_version_1_and_a_second_peer_is_refused(tmp_path):
    import socket

    from cowlift_drake.hardware import stream_motion as sm

    url = unique_url()
    fake_cmd, fake_report, ports_file = _start_fake(tmp_path, "--human", "none",
                                                    "--version1-only")
    fake_log, bridge_log = tmp_path / "fake.log", tmp_path / "bridge.log"
    with spawned(fake_cmd, fake_log) as fake:
        ports = _ports(ports_file, fake_log)
        bridge_cmd, bridge_report = _bridge(url, ports, tmp_path, "--duration", "1.5")
        with spawned(bridge_cmd, bridge_log) as bridge:
            wait_for_status(url, bridge_log)
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as intruder:
                intruder.sendto(sm.encode_start(1), ("127.0.0.1", int(ports[0])))
                intruder.settimeout(0.3)
                with pytest.raises(TimeoutError):      # nothing is streamed to it
                    intruder.recv(2048)
            assert wait(bridge, bridge_log, 60) == 0, bridge_log.read_text()[-3000:]
        assert wait(fake, fake_log, 30) == 0, fake_log.read_text()[-3000:]
    bridge = read_json(bridge_report)
    fake = read_json(fake_report)
    assert bridge["started"] and bridge["version"] == 1 and bridge["refused_packets"] == {}
    assert fake["sessions"] == 1 and fake["alarms"] == []
    assert fake["refused_packets"].get("second_peer", 0) >= 1
    assert bridge["shutdown"]["stop_sent"] and bridge["shutdown"]["aborted"]
