"""The Stream Motion path in separate processes: ``cowlift fake-fanuc`` (UDP + RMI on loopback)
⇄ ``cowlift fanuc-bridge`` ⇄ LCM ⇄ the controller (``cowlift run --hardware``, in this process).

The reference is the in-process simulation of the same transport (``run_transport``): the
executed TCP paths are compared as curves (≤ 2 mm) and the durations within 5 %. The
controller side, the bridge and the fake run at the process tests' loop period
(``procs.LOOP_PERIOD_S``; the fake streams at it too unless a test says otherwise).
"""

import contextlib
import itertools
import json
import math
import os
import subprocess
import time
from contextlib import contextmanager
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pytest

from cowlift_drake.cli import main as cowlift_main
from cowlift_drake.execution import run_transport
from cowlift_drake.planning.transport import TransportPlanner
from tests.procs import (
    LOOP_PERIOD_S,
    LOOP_SCENARIO,
    PATH_TOLERANCE_M,
    REALTIME_PRIORITY,
    fake_fanuc_ports,
    hardware_cli,
    loop_scenario,
    loop_scenario_fixture,  # noqa: F401 (the module's scenario)
    path_distance,
    read_json,
    read_run,
    relaxed_scenario_file,
    spawned,
    unique_url,
    wait,
    wait_for_file,
    wait_for_status,
)

#: The loop period in µs and ms, and a stream period other than it (ms).
P_US, P_MS = round(LOOP_PERIOD_S * 1e6), round(LOOP_PERIOD_S * 1e3)
OTHER_MS = 4 if P_MS == 8 else 8



def _start_fake(tmp_path, *extra):
    """``cowlift fake-fanuc`` on free ports; returns (command, report path, ports file). Its
    plant steps once per loop period, or once per ``--sampling-ms``/``--stream-ms`` period of
    ``extra`` if shorter (the fake refuses a plant step longer than the period it streams at)."""
    ports = tmp_path / "ports.json"
    report = tmp_path / "fake.json"
    periods_ms = [int(extra[i + 1]) for i, a in enumerate(extra)
                  if a in ("--sampling-ms", "--stream-ms")]
    plant_step_s = min([LOOP_PERIOD_S, *(ms * 1e-3 for ms in periods_ms)])
    cmd = hardware_cli("fake-fanuc", LOOP_SCENARIO, "--port", "0", "--rmi-port", "0",
                       "--ready-file", str(ports), "--report", str(report),
                       "--exit-after-idle", "2", "--set",
                       f"hardware.realtime_priority={REALTIME_PRIORITY}",
                       "--set", f"plant.time_step={plant_step_s:g}", *extra)
    return cmd, report, ports


def _bridge(url, ports, tmp_path, *extra):
    report = tmp_path / "bridge.json"
    cmd = hardware_cli("fanuc-bridge", LOOP_SCENARIO, "--robot", "127.0.0.1", "--port", ports[0],
                       "--rmi-port", ports[1], "--lcm-url", url, "--report", str(report),
                       "--set", "hardware.fanuc.ready_hold_s=0.3",
                       "--set", f"hardware.realtime_priority={2 * REALTIME_PRIORITY}", *extra)
    return cmd, report


class _Peers(NamedTuple):
    bridge: subprocess.Popen
    ports: tuple[str, str]
    fake_report: Path
    bridge_report: Path


@contextmanager
def _fake_and_bridge(tmp_path, url, fake_extra, bridge_extra=(), bridge_timeout_s=30,
                     bridge_exit=0):
    """fake-fanuc (with ``fake_extra``) and fanuc-bridge on its ports (with ``bridge_extra``),
    the bridge publishing status on ``url``; yields the bridge process, the ports and both
    report paths. After the body the bridge must exit with status ``bridge_exit`` within
    ``bridge_timeout_s``, then the fake with 0 within 30 s."""
    fake_cmd, fake_report, ports_file = _start_fake(tmp_path, *fake_extra)
    fake_log, bridge_log = tmp_path / "fake.log", tmp_path / "bridge.log"
    with spawned(fake_cmd, fake_log) as fake:
        ports = fake_fanuc_ports(ports_file, fake_log)
        bridge_cmd, bridge_report = _bridge(url, ports, tmp_path, *bridge_extra)
        with spawned(bridge_cmd, bridge_log) as bridge:
            wait_for_status(url, bridge_log)
            yield _Peers(bridge, ports, fake_report, bridge_report)
            assert wait(bridge, bridge_log, bridge_timeout_s) == bridge_exit, (
                bridge_log.read_text()[-3000:])
        assert wait(fake, fake_log, 30) == 0, fake_log.read_text()[-3000:]


def _robot_states(lcm) -> list:
    """Subscribe ``lcm`` to the bridge's robot-state channel; the list returned fills with the
    decoded messages (``decode_robot_state``: None for an undecodable one) as they arrive."""
    from drake import lcmt_robot_state

    from cowlift_drake.devices.fanuc.bridge import decode_robot_state

    states = []
    lcm.Subscribe("COWLIFT_ROBOT_STATE",
                  lambda d: states.append(decode_robot_state(lcmt_robot_state.decode(d))))
    return states


def _command_j6(lcm, q0, j6, bridge, seconds=1.5, states=None):
    """As the controller side does: wait until the robot-state channel says motion is possible
    (``states``, from :func:`_robot_states` on ``lcm``; 20 s at most), then publish a command
    every loop period for ``seconds``: ``q0`` with J6 offset by ``j6(k)`` (rad) at step k, handling LCM
    between; then handle LCM until the bridge exits (30 s at most from the start). Returns the
    last J6 offset sent (rad)."""
    from cowlift_drake.link.protocol import encode_command

    if states is not None:
        deadline = time.monotonic() + 20.0
        while not any(x and x["motion_possible"] for x in states):
            assert time.monotonic() < deadline, "the bridge never reported motion possible"
            lcm.HandleSubscriptions(10)
    t0 = time.monotonic()
    k = 0
    offset = 0.0
    while time.monotonic() - t0 < seconds:
        offset = j6(k)
        q = q0 + np.r_[0, 0, 0, 0, 0, offset]
        lcm.Publish("COWLIFT_COMMAND", encode_command(k * P_US, q, True).encode())
        k += 1
        end = t0 + k * LOOP_PERIOD_S
        while time.monotonic() < end:
            lcm.HandleSubscriptions(1)
    while bridge.poll() is None and time.monotonic() - t0 < 30:
        lcm.HandleSubscriptions(10)
    return offset


def test_dmp_v_through_the_stream_motion_bridge_matches_the_in_process_simulation(
        scenario, planned, tmp_path):
    url = unique_url()
    # As on a real cell: the controller side consumes the bridge's robot-state channel.
    scenario_path = relaxed_scenario_file(tmp_path, url, robot_state_channel="COWLIFT_ROBOT_STATE")
    out = tmp_path / "out"
    with _fake_and_bridge(tmp_path, url, ["--version4", "--limit-mode", "smooth"],
                          ["--exit-after-idle", "1.0"]) as peers:
        rc = cowlift_main(["run", str(scenario_path), "--hardware", "--mode", "dmp_v",
                           "--transport", "1", "--out", str(out), "--quiet", "--no-html"])
    assert rc == 0
    folder = out / "section_1_dmp_v_hardware"
    summary, hw_log = read_run(folder)

    ref = run_transport(scenario, planned, "dmp_v").summary
    assert summary["completed"] and ref["completed"]
    assert summary["hardware"]["messages"]["robot_state_accepted"] > 1000
    assert abs(summary["duration_s"] - ref["duration_s"]) <= 0.05 * ref["duration_s"], (
        summary["duration_s"], ref["duration_s"])
    sim = run_transport(scenario, planned, "dmp_v").log
    dist = path_distance(hw_log, sim)
    assert dist <= PATH_TOLERANCE_M, dist

    bridge = read_json(peers.bridge_report)
    assert bridge["started"] and bridge["stop_reason"] == "idle"
    assert bridge["sampling_rate_ms"] == P_MS and bridge["version"] == 4
    assert bridge["j3_check"]["independent"]["position_mm"] < 0.1
    assert bridge["gate"]["rejected"] == 0 and bridge["gate"]["accepted"] > 1000
    assert bridge["motion_commands"] > 0.5 * summary["duration_s"] / LOOP_PERIOD_S
    assert bridge["refused_packets"] == {} and bridge["sequence_errors"] == 0
    shutdown = bridge["shutdown"]
    assert shutdown["last_command_sent"] and shutdown["in_motion_cleared"]
    assert shutdown["aborted"] and shutdown["stop_sent"]
    fake = read_json(peers.fake_report)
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
        ports = fake_fanuc_ports(ports_file, fake_log)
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
    rc, log = _refused(tmp_path, ["--sampling-ms", str(OTHER_MS)])
    assert rc == 2, log
    line = next(x for x in log.splitlines() if "error:" in x)
    assert (f"streams every {OTHER_MS} ms (GetCapability) but hardware.status_period_s is "
            f"{P_MS} ms") in line, line


def test_a_start_offset_of_15_mrad_is_spliced_not_rejected(scenario, tmp_path):
    """The robot stands 15 mrad (J1) from the plan's start; a controller (this process) sends
    the plan's start. The bridge moves there at the splice speed, shaped, then follows."""
    from pydrake.lcm import DrakeLcm

    from cowlift_drake.link.protocol import encode_command

    q_plan = TransportPlanner(scenario).query(0).q_start
    url = unique_url()
    # "smooth" (newer firmware): on this loaded test machine a late answer makes a coasted
    # period, which the "alarm" mode may read as jerk.
    lcm = DrakeLcm(url)
    states = _robot_states(lcm)
    with _fake_and_bridge(tmp_path, url, ["--human", "none", "--start-offset", "0.015",
                                          "--limit-mode", "smooth"],
                          ["--exit-after-idle", "0.5"]) as peers:
        t0 = time.monotonic()
        k = 0
        while time.monotonic() - t0 < 2.5:          # 2.5 s of commands at the plan's start
            lcm.Publish("COWLIFT_COMMAND", encode_command(k * P_US, q_plan, True).encode())
            k += 1
            end = t0 + k * LOOP_PERIOD_S
            while time.monotonic() < end:
                lcm.HandleSubscriptions(1)
    bridge = read_json(peers.bridge_report)
    fake = read_json(peers.fake_report)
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


def test_contact_stop_holds_and_resumes_and_an_e_stop_ends_the_session(tmp_path):
    """``cowlift run --hardware`` (robot-state channel on) ⇄ fanuc-bridge ⇄ fake-fanuc. A contact
    stop (0.8 s into the motion, for 0.4 s) holds the robot and is reported by both sides; when
    it clears, the bridge re-syncs from the measured position, the controller side resumes after
    its own re-sync. An E-stop (at 4.5 s: the splice at 8 ms takes up to 2 s) ends the session
    and the run: reported by both sides,
    clean shutdown."""
    url = unique_url()
    scenario_path = relaxed_scenario_file(tmp_path, url, robot_state_channel="COWLIFT_ROBOT_STATE")
    out = tmp_path / "out"
    with _fake_and_bridge(tmp_path, url, ["--version4", "--contact-stop", "0.8:0.4",
                                          "--estop", "4.5:1.0", "--limit-mode", "smooth"]) as peers:
        rc = cowlift_main(["run", str(scenario_path), "--hardware", "--mode", "dmp",
                           "--transport", "1", "--out", str(out), "--quiet", "--no-html"])
    bridge = read_json(peers.bridge_report)
    fake = read_json(peers.fake_report)
    details = [(e["cause"], e["detail"]) for e in bridge["events"]]
    causes = [c for c, _ in details]
    assert ("hold", "robot: contact_stop") in details, details
    assert causes.index("hold") < causes.index("resume") < causes.index("splice_done"), (
        details, fake["events"])
    assert "e_stop" in causes and bridge["stop_reason"] == "e_stop"
    assert bridge["shutdown"]["aborted"] and bridge["shutdown"]["stop_sent"]
    assert bridge["gate"]["rejected"] == 0
    kinds = [e["kind"] for e in fake["events"]]
    assert "contact_stop" in kinds and "contact_clear" in kinds
    assert [a["code"] for a in fake["alarms"]] == ["SRVO-001"]
    # The resume is within the controller's tables: the fake's smoothing (older firmware:
    # MOTN-721/722) does not step in — unless the bridge missed a period on this loaded
    # machine (the fake coasted; the command after it may then exceed the tables). (Before:
    # the re-sync's first commands at 8 ms were 2.5–8 × the jerk table from the position the
    # fake held, 220 commands smoothed, with no coast.)
    times = {k: [e["t_s"] for e in fake["events"] if e["kind"] == k]
             for k in ("smoothed", "coast")}
    assert all(any(0 <= t - c <= 0.1 for c in times["coast"]) for t in times["smoothed"]), (
        fake["events"])
    if not times["coast"]:
        assert fake["max_jerk_ratio"] <= 1.0, fake["max_jerk_ratio"]
    # The controller side: held on the contact stop, resumed after the re-sync, ended on the
    # E-stop (exit status 1: not completed), each with its cause in summary.json.
    assert rc == 1
    summary = json.loads((out / "section_1_dmp_hardware" / "summary.json").read_text())
    hw = summary["hardware"]
    assert not summary["completed"] and hw["end_reason"] == "e_stop", hw
    events = hw["fault_events"]
    assert events.get("robot.contact_stop", 0) >= 1, events
    assert events.get("robot.e_stop", 0) == 1 and events.get("controller.stopped", 0) == 1
    assert events.get("watchdog.hold", 0) >= 2 and events.get("watchdog.resume", 0) >= 1
    # After the re-sync the robot follows without the held period's lag (the bridge's gate
    # skips it): no protective stop for tracking error.
    assert not any(k.startswith("protective_stop") for k in events), events
    assert hw["messages"]["robot_state_accepted"] > 200
    assert 0.4 <= hw["held_s"] < 3.0, hw["held_s"]


def test_a_command_gap_holds_the_robot_within_its_limits(scenario, tmp_path):
    """A controller (this process) moves J6 at up to 0.5 rad/s, then stops sending. The bridge
    reports the gap (report and robot-state channel) and the robot stops within its limits."""
    from drake import lcmt_iiwa_status
    from pydrake.lcm import DrakeLcm

    q0 = TransportPlanner(scenario).query(0).q_start
    url = unique_url()
    lcm = DrakeLcm(url)
    states = _robot_states(lcm)
    sent = {}      # utime (µs, = sequence × T) → J6 of the command the bridge sent
    lcm.Subscribe("COWLIFT_STATUS", lambda d: sent.__setitem__(
        (m := lcmt_iiwa_status.decode(d)).utime, m.joint_position_commanded[5]))
    with _fake_and_bridge(tmp_path, url, ["--human", "none", "--limit-mode", "smooth"],
                          ["--exit-after-idle", "1.0"]) as peers:
        # J6: ramp to 0.5 rad/s in 0.5 s, then cut
        ramp = itertools.accumulate(LOOP_PERIOD_S * 0.5 * min(k * LOOP_PERIOD_S / 0.5, 1.0)
                                    for k in itertools.count())
        s = _command_j6(lcm, q0, lambda k: next(ramp), peers.bridge, states=states)
    bridge = read_json(peers.bridge_report)
    fake = read_json(peers.fake_report)
    causes = [e["cause"] for e in bridge["events"]]
    assert "command_gap" in causes and bridge["stop_reason"] == "idle", bridge["events"]
    seen = [x for x in states if x is not None]
    assert any(x["motion_possible"] == 0.0 for x in seen[-100:])      # reported after the cut
    assert seen[-1]["motion_possible"] == 0.0
    # The robot stopped within its limits: no alarm, and the commands the bridge sent (one per
    # status, on the controller's sequence clock, so a late answer on a loaded machine does not
    # distort them) stay within the shaping fraction of the threshold tables.
    assert fake["alarms"] == [], fake["alarms"]
    assert fake["max_joint_speed_deg_s"][5] <= 180.0
    u = np.array(sorted(sent))
    q6 = np.array([sent[k] for k in u])
    T = LOOP_PERIOD_S
    ok3 = (np.diff(u[:-1]) == P_US) & (np.diff(u[1:]) == P_US)
    acc = np.diff(q6, n=2)[ok3] / T ** 2
    ok4 = ok3[:-1] & (np.diff(u[2:]) == P_US)
    jerk = np.diff(q6, n=3)[ok4] / T ** 3
    assert ok4.sum() > 0.8 * 1.5 / T
    a_lim = np.radians(bridge["thresholds"]["acceleration"][5]) * 0.9
    j_lim = np.radians(bridge["thresholds"]["jerk"][5]) * 0.9
    assert np.max(np.abs(acc)) <= a_lim * (1 + 1e-6), (np.max(np.abs(acc)), a_lim)
    assert np.max(np.abs(jerk)) <= j_lim * (1 + 1e-6), (np.max(np.abs(jerk)), j_lim)
    # ... and it did move (the check is not empty), then came to rest at the last command the
    # bridge sent, short of the controller's last one plus a braking distance. (On a loaded
    # machine this process's own stream can pause past the gap time before the cut: the bridge
    # then stops there, which is the behaviour under test too.)
    assert fake["max_joint_speed_deg_s"][5] > 0.8 * np.degrees(0.5)
    assert abs(fake["q_final_rad"][5] - q6[-1]) < 0.01, (fake["q_final_rad"][5], q6[-1])
    assert 0.05 < q6[-1] - q0[5] <= s + 0.05, (q6[-1] - q0[5], s)


def test_ready_lost_after_the_controller_stopped_ends_the_session_in_one_line(scenario,
                                                                            tmp_path):
    """The bridge process stalls (SIGSTOP, 0.4 s) while the robot moves: the controller coasts
    for its coast time, then stops with ready dropped (REFERENCE §7) — the session is over. The
    bridge, running again, sees ready dropped with no contact stop or E-stop; after
    ``hardware.fanuc.ready_timeout_s`` (2 s here) it ends the session with exit 1, one line
    naming what it saw, ``bridge_end`` = ready_lost on the robot-state channel, and stops
    exactly once. (Before: it held, and the controller side waited for its duration limit.)"""
    import signal
    import threading

    from pydrake.lcm import DrakeLcm

    from cowlift_drake.link.protocol import BRIDGE_END

    q0 = TransportPlanner(scenario).query(0).q_start
    url = unique_url()
    lcm = DrakeLcm(url)
    states = _robot_states(lcm)
    with _fake_and_bridge(tmp_path, url, ["--human", "none", "--limit-mode", "smooth"],
                          ["--set", "hardware.fanuc.ready_timeout_s=2.0"],
                          bridge_exit=1) as peers:
        bridge = peers.bridge

        def stall():
            deadline = time.monotonic() + 20.0
            while not any(x and x["motion_possible"] for x in states):
                if time.monotonic() > deadline:
                    return
                time.sleep(0.01)
            time.sleep(1.0)                     # moving (J6 at 0.2 rad/s)
            bridge.send_signal(signal.SIGSTOP)
            time.sleep(0.4)
            bridge.send_signal(signal.SIGCONT)

        staller = threading.Thread(target=stall)
        staller.start()
        _command_j6(lcm, q0, lambda k: 0.2 * k * LOOP_PERIOD_S, bridge, seconds=6.0,
                    states=states)
        staller.join()
    log = (tmp_path / "bridge.log").read_text()
    errors = [x for x in log.splitlines() if "error:" in x]
    assert len(errors) == 1 and "Traceback" not in log, log
    line = errors[0]
    assert "ready dropped" in line and "hardware.fanuc.ready_timeout_s = 2 s" in line, line
    assert "ready 0" in line and "contact stop 0" in line and "restart the session" in line
    fake_events = [e["kind"] for e in read_json(peers.fake_report)["events"]]
    assert "stopped" in fake_events, fake_events      # the controller stopped, ready dropped
    report = read_json(peers.bridge_report)
    assert report["stop_reason"] == "ready_lost", report["stop_reason"]
    assert report["shutdown"]["last_command_sent"] and report["shutdown"]["stop_sent"]
    ends = {x["bridge_end"] for x in states if x is not None}
    assert BRIDGE_END[6] == "ready_lost" and 6.0 in ends, ends


def test_a_version_1_controller_is_refused_naming_its_version(tmp_path):
    """A controller that offers Stream Motion version 1 only (GetCapability): the bridge
    refuses before Start, naming the version; the fake saw no Start and no alarm."""
    rc, log = _refused(tmp_path, ["--version1-only"])
    assert rc == 2, log
    line = next(x for x in log.splitlines() if "error:" in x)
    assert "offers Stream Motion version 1 only" in line and "versions 3 and 4" in line, line


def test_a_second_peer_is_refused(tmp_path):
    import socket

    from cowlift_drake.devices.fanuc import stream_motion as sm

    url = unique_url()
    with _fake_and_bridge(tmp_path, url, ["--human", "none", "--version4"],
                          ["--duration", "1.5"], bridge_timeout_s=60) as peers:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as intruder:
            intruder.sendto(sm.encode_start(3), ("127.0.0.1", int(peers.ports[0])))
            intruder.settimeout(0.3)
            with pytest.raises(TimeoutError):      # nothing is streamed to it
                intruder.recv(2048)
    bridge = read_json(peers.bridge_report)
    fake = read_json(peers.fake_report)
    assert bridge["started"] and bridge["version"] == 4 and bridge["refused_packets"] == {}
    assert fake["sessions"] == 1 and fake["alarms"] == [] and fake["deviations"] == {}
    assert fake["refused_packets"].get("second_peer", 0) >= 1
    assert bridge["shutdown"]["stop_sent"] and bridge["shutdown"]["aborted"]


def test_alarm_mode_a_command_beyond_the_limits_raises_the_alarm_and_both_sides_hold(
        scenario, tmp_path):
    """fake-fanuc in "alarm" mode whose threshold tables say 4 × the limits it checks: the
    bridge shapes a step of J6's speed (0 → 0.5 rad/s) within the tables it read, beyond the
    controller's real acceleration/jerk limits. The fake raises MOTN-721/722 (in error, not
    ready) and stops; the bridge reports the hold (``robot: in_error``) and answers with
    ``do_motn_ctrl`` 0 at the measured position; the controller side's watchdog, fed the
    bridge's messages as they arrived, holds on ``robot in_error``."""
    from drake import lcmt_robot_state
    from pydrake.common.value import Value
    from pydrake.lcm import DrakeLcm
    from pydrake.systems.analysis import Simulator

    from cowlift_drake.devices.fanuc.bridge import decode_robot_state
    from cowlift_drake.link.config import HardwareConfig
    from cowlift_drake.link.streams import MessageBatch
    from cowlift_drake.link.watchdog import HardwareWatchdog

    q0 = TransportPlanner(scenario).query(0).q_start
    url = unique_url()
    lcm = DrakeLcm(url)
    heard = []          # (channel, bytes) in arrival order: what the controller side receives
    for channel in ("COWLIFT_STATUS", "COWLIFT_FT", "COWLIFT_ROBOT_STATE"):
        lcm.Subscribe(channel, lambda d, c=channel: heard.append((c, d)))
    ready = _robot_states(lcm)
    with _fake_and_bridge(tmp_path, url, ["--human", "none", "--version4", "--limit-mode",
                                          "alarm", "--table-scale", "4"],
                          ["--exit-after-idle", "0.5"]) as peers:
        # rest 0.5 s, then J6 at 0.5 rad/s at once
        _command_j6(lcm, q0, lambda k: 0.5 * max(k * LOOP_PERIOD_S - 0.5, 0.0), peers.bridge,
                    states=ready)
    bridge = read_json(peers.bridge_report)
    fake = read_json(peers.fake_report)
    # The fake: one limit alarm (the bridge did not push on after it), then only holds.
    codes = [a["code"] for a in fake["alarms"]]
    assert codes in (["MOTN-721"], ["MOTN-722"]), fake["alarms"]
    assert "above its limit" in fake["alarms"][0]["detail"]
    assert fake["commands"]["no_motion"] > 50
    # The bridge read the tables as reported, stayed within them, and reported the hold.
    assert bridge["thresholds"]["jerk"][5] == pytest.approx(4 * fake_tables_jerk_j6(scenario),
                                                            rel=1e-6)
    assert ("hold", "robot: in_error") in [(e["cause"], e["detail"]) for e in bridge["events"]]
    assert bridge["gate"]["rejected"] == 0 and bridge["sequence_errors"] == 0
    states = [decode_robot_state(lcmt_robot_state.decode(d)) for c, d in heard
              if c == "COWLIFT_ROBOT_STATE"]
    assert states[-1]["in_error"] == 1.0 and states[-1]["motion_possible"] == 0.0
    assert any(x["motion_possible"] == 1.0 for x in states)

    # The controller side: its watchdog (robot-state channel), fed what the bridge published,
    # one period at a time by the status's utime.
    cfg = HardwareConfig(robot_state_channel="COWLIFT_ROBOT_STATE", status_timeout_s=0.2,
                         ft_timeout_s=0.2)
    dog = HardwareWatchdog(cfg, LOOP_PERIOD_S, 6, robot_state=True, stop_on_loss=False)
    sim = Simulator(dog)
    ctx = sim.get_mutable_context()
    names = {"COWLIFT_STATUS": "status_messages", "COWLIFT_FT": "ft_messages",
             "COWLIFT_ROBOT_STATE": "robot_state_messages"}
    for name in names.values():
        dog.GetInputPort(name).FixValue(ctx, Value(MessageBatch()))
    batches, current = [], {name: [] for name in names.values()}
    for channel, data in heard:
        if channel == "COWLIFT_STATUS" and current["status_messages"]:    # the next status
            batches.append(current)
            current = {name: [] for name in names.values()}
        current[names[channel]].append((0.0, data))
    batches.append(current)
    sim.Initialize()
    fault_after = []
    for seq, batch in enumerate(batches, start=1):
        for name, msgs in batch.items():
            dog.GetInputPort(name).FixValue(ctx, Value(MessageBatch(seq, tuple(msgs))))
        # The station commands where the robot is (the re-sync never waits on the command).
        q = dog.GetOutputPort("position_measured").Eval(ctx)
        dog.GetInputPort("position_commanded").FixValue(ctx, np.array(q))
        sim.AdvanceTo(seq * LOOP_PERIOD_S)
        fault_after.append(dog.GetOutputPort("watchdog.fault").Eval(ctx)[0])
    causes = [(e.source, e.cause) for e in dog.events]
    assert ("watchdog", "resume") in causes                  # it ran before the alarm
    assert ("robot", "in_error") in causes[causes.index(("watchdog", "resume")):], causes
    assert fault_after[-1] == 1.0 and fault_after.count(0.0) > 0.2 / LOOP_PERIOD_S


def fake_tables_jerk_j6(scenario) -> float:
    """The jerk limit (deg/s³) fake-fanuc checks on J6 (its default tables)."""
    from cowlift_drake.devices.fanuc.fake import default_thresholds
    from cowlift_drake.planning.timing import DEFAULT_JOINT_ACCELERATION_RAD_S2
    from cowlift_drake.workcell import build_workcell_model

    plant = build_workcell_model(scenario.directives).plant
    accel = (np.asarray(scenario.limits.joint_acceleration_rad_s2, float)
             if scenario.limits.joint_acceleration_rad_s2 is not None
             else DEFAULT_JOINT_ACCELERATION_RAD_S2)
    return float(default_thresholds(plant.GetVelocityUpperLimits()[:6], accel)["jerk"][5])


# ---- bring-up and shutdown as FANUC's controller does them (REFERENCE §7) ----------------------
def test_frc_call_carries_the_next_sequence_id_and_a_stale_one_is_dropped(scenario):
    """The fake's RMI (in this process, real TCP): FRC_GetStatus reports NextSequenceID (it
    persists: 57 here); an FRC_Call with another id gets no reply and the program does not
    run; the bridge's client reads the id first, and its call starts the program."""
    import socket

    from cowlift_drake.devices.fanuc.fake import FakeFanuc, FakeOptions
    from cowlift_drake.devices.fanuc.rmi import RmiClient, encode_line

    q0 = TransportPlanner(scenario).query(0).q_start
    fake = FakeFanuc(scenario, None, FakeOptions(sampling_ms=P_MS, rmi_next_sequence_id=57),
                     partner=False,
                     q_start=q0)
    try:
        client = RmiClient("127.0.0.1", fake.rmi.port, timeout_s=1.0)
        client.connect()
        assert client.get_status()["NextSequenceID"] == 57
        client._send({"Instruction": "FRC_Call", "SequenceID": 3, "ProgramName": "STREAM_MOTN"})
        with socket.create_connection(("127.0.0.1", fake.rmi.port)) as other:   # a 2nd look
            other.sendall(encode_line({"Communication": "FRC_Connect"}))
        time.sleep(0.3)
        assert not fake.program_running
        assert fake.report.deviations == {"stale_sequence_id": 1}
        assert client.call_program("STREAM_MOTN") == 57
        deadline = time.monotonic() + 2.0
        while not fake.program_running and time.monotonic() < deadline:
            time.sleep(0.01)
        assert fake.program_running
        assert client.get_status()["NextSequenceID"] == 58
        client.close()
    finally:
        fake.rmi.close()
        fake.sock.close()


def test_a_dropped_frc_call_ends_the_bridge_and_the_controller_side_with_what_was_seen(
        tmp_path):
    """STREAM_MOTN never runs (every FRC_Call dropped): statuses flow, ready never comes. The
    bridge gives up after hardware.fanuc.ready_timeout_s with exit 1 and one line naming the
    program status, the bits, E-stop and contact stop; the controller side (``cowlift run
    --hardware``, robot-state channel) ends too, with that reason, and nothing moved."""
    url = unique_url()
    scenario_path = relaxed_scenario_file(tmp_path, url, robot_state_channel="COWLIFT_ROBOT_STATE")
    with _fake_and_bridge(tmp_path, url, ["--human", "none", "--drop-frc-call"],
                          ["--set", "hardware.fanuc.ready_timeout_s=2.0"],
                          bridge_exit=1) as peers:
        t0 = time.monotonic()
        rc = cowlift_main(["run", str(scenario_path), "--hardware", "--mode", "dmp",
                           "--transport", "1", "--out", str(tmp_path / "out"), "--quiet",
                           "--no-html"])
        controller_s = time.monotonic() - t0
    bridge_log, bridge_report, fake_report = (tmp_path / "bridge.log", peers.bridge_report,
                                              peers.fake_report)
    assert rc == 2 and controller_s < 15.0, (rc, controller_s)
    errors = [x for x in bridge_log.read_text().splitlines() if "error:" in x]
    assert len(errors) == 1, bridge_log.read_text()[-3000:]
    line = errors[0]
    for what in ("no ready within hardware.fanuc.ready_timeout_s = 2 s", "ready never set",
                 "ready 0", "SYSRDY 1", "E-stop 0", "contact stop 0", "ProgramStatus 0"):
        assert what in line, (what, line)
    bridge = read_json(bridge_report)
    assert bridge["stop_reason"] == "ready_timeout" and bridge["motion_commands"] == 0
    assert bridge["shutdown"]["announced"] == "ready_timeout"
    fake = read_json(fake_report)
    assert fake["rmi"]["FRC_Call dropped"] == 1 and fake["sim_time_s"] == 0.0
    assert fake["last_commands"] == 1 and fake["deviations"] == {}, fake["deviations"]


def test_a_controller_streaming_at_another_period_than_it_reports_is_refused_before_motion(
        tmp_path):
    """GetCapability says the loop period, the stream comes at another (arrival and
    time_stamp): refused (exit 2, one line naming both measurements) before any motion
    command."""
    fake_cmd, fake_report, ports_file = _start_fake(tmp_path, "--human", "none",
                                                    "--stream-ms", str(OTHER_MS))
    fake_log, bridge_log = tmp_path / "fake.log", tmp_path / "bridge.log"
    with spawned(fake_cmd, fake_log) as fake:
        ports = fake_fanuc_ports(ports_file, fake_log)
        bridge_cmd, bridge_report = _bridge(unique_url(), ports, tmp_path, "--duration", "5")
        with spawned(bridge_cmd, bridge_log) as bridge:
            rc = wait(bridge, bridge_log, 90)
        assert wait(fake, fake_log, 30) == 0, fake_log.read_text()[-3000:]
    assert rc == 2, bridge_log.read_text()[-3000:]
    line = next(x for x in bridge_log.read_text().splitlines() if "error:" in x)
    assert "another period than it reports" in line, line
    assert f"GetCapability says {P_MS} ms" in line, line
    check = read_json(bridge_report)["period_check"]
    assert check["arrival_ms"] == pytest.approx(OTHER_MS, rel=0.15)
    assert check["time_stamp_ms"] == OTHER_MS
    fake = read_json(fake_report)
    assert fake["commands"].get("accepted", 0) == 0 and fake["sim_time_s"] == 0.0
    assert fake["last_commands"] == 1 and fake["deviations"] == {}, fake["deviations"]


def test_a_controller_side_at_another_period_than_the_stream_is_refused_before_motion(
        scenario, tmp_path):
    """The bridge's scenario is right, but the controller side (this test, as another
    scenario's ``cowlift run --hardware`` would) stamps its commands every other period: the
    bridge measures the commands' utime step and refuses (exit 2, one line naming both
    periods) before any motion command; the fake saw one last command and no deviation."""
    from pydrake.lcm import DrakeLcm

    from cowlift_drake.link.protocol import encode_command

    q0 = TransportPlanner(scenario).query(0).q_start
    url = unique_url()
    lcm = DrakeLcm(url)
    fake_cmd, fake_report, ports_file = _start_fake(tmp_path, "--human", "none")
    fake_log, bridge_log = tmp_path / "fake.log", tmp_path / "bridge.log"
    with spawned(fake_cmd, fake_log) as fake:
        ports = fake_fanuc_ports(ports_file, fake_log)
        bridge_cmd, bridge_report = _bridge(url, ports, tmp_path, "--duration", "20")
        with spawned(bridge_cmd, bridge_log) as bridge:
            wait_for_status(url, bridge_log)
            k, t0 = 0, time.monotonic()
            while bridge.poll() is None and time.monotonic() - t0 < 20:
                lcm.Publish("COWLIFT_COMMAND",
                            encode_command(k * OTHER_MS * 1000, q0, True).encode())
                k += 1
                time.sleep(max(0.0, t0 + k * LOOP_PERIOD_S - time.monotonic()))
            rc = wait(bridge, bridge_log, 30)
        assert wait(fake, fake_log, 30) == 0, fake_log.read_text()[-3000:]
    assert rc == 2, bridge_log.read_text()[-3000:]
    lines = [x for x in bridge_log.read_text().splitlines() if "error:" in x]
    assert len(lines) == 1, lines
    assert (f"the controller side sends a command every {OTHER_MS:.2f} ms" in lines[0]
            and f"the controller streams every {P_MS} ms" in lines[0]), lines[0]
    bridge = read_json(bridge_report)
    assert bridge["period_check"]["command_ms"] == OTHER_MS
    assert bridge["motion_commands"] == 0
    fake = read_json(fake_report)
    assert fake["last_commands"] == 1 and fake["deviations"] == {}, fake["deviations"]


def test_stop_exactly_once_while_the_robot_is_moving(scenario, tmp_path):
    """The bridge is stopped (--duration) while J6 moves at 0.5 rad/s: it brakes (shaped; the
    shaper's limits are tested on their own), sends one is_last_command and nothing after it,
    waits for "in motion" to clear, then FRC_Abort and Stop. The fake is in "smooth" mode: on a
    loaded machine a late answer makes a coasted period, which "alarm" mode may read as an
    acceleration step (seen once at 12 × the table after a coast)."""
    from pydrake.lcm import DrakeLcm

    q0 = TransportPlanner(scenario).query(0).q_start
    url = unique_url()
    lcm = DrakeLcm(url)
    states = _robot_states(lcm)
    with _fake_and_bridge(tmp_path, url, ["--human", "none", "--limit-mode", "smooth"],
                          ["--duration", "1.8"]) as peers:
        ramp = itertools.accumulate(LOOP_PERIOD_S * 0.5 * min(k * LOOP_PERIOD_S / 0.5, 1.0)
                                    for k in itertools.count())
        _command_j6(lcm, q0, lambda k: next(ramp), peers.bridge, seconds=6.0, states=states)
    bridge = read_json(peers.bridge_report)
    fake = read_json(peers.fake_report)
    shutdown = bridge["shutdown"]
    assert bridge["stop_reason"] == "duration" and shutdown["braked_periods"] >= 1, shutdown
    assert shutdown["last_command_sent"] and shutdown["in_motion_cleared"], shutdown
    assert shutdown["aborted"] and shutdown["stop_sent"]
    assert fake["alarms"] == [] and fake["deviations"] == {}, (fake["alarms"],
                                                                fake["deviations"])
    assert fake["last_commands"] == 1
    assert fake["max_joint_speed_deg_s"][5] > 0.8 * np.degrees(0.5)   # it was moving
    kinds = [e["kind"] for e in fake["events"]]
    assert kinds.index("last_command") < kinds.index("stop")
    assert states[-1] is not None and states[-1]["bridge_end"] == 5.0  # "bridge_stopped"


def test_a_lost_status_stream_ends_the_controller_side_with_status_lost(tmp_path):
    """The controller (fake-fanuc) stops streaming in the middle of a transport (3 s into the
    motion, its --duration): the bridge reports status_lost on the robot-state channel and the
    controller side ends its run with ``status_lost``, not with a tracking-error protective
    stop."""
    url = unique_url()
    scenario_path = relaxed_scenario_file(tmp_path, url, robot_state_channel="COWLIFT_ROBOT_STATE")
    out = tmp_path / "out"
    fake_cmd, _, ports_file = _start_fake(tmp_path, "--mode", "dmp", "--duration", "3",
                                          "--version4")
    fake_log, bridge_log = tmp_path / "fake.log", tmp_path / "bridge.log"
    with spawned(fake_cmd, fake_log) as fake:
        ports = fake_fanuc_ports(ports_file, fake_log)
        bridge_cmd, bridge_report = _bridge(url, ports, tmp_path)
        with spawned(bridge_cmd, bridge_log) as bridge:
            wait_for_status(url, bridge_log)
            rc = cowlift_main(["run", str(scenario_path), "--hardware", "--mode", "dmp",
                               "--transport", "1", "--out", str(out), "--quiet", "--no-html"])
            assert fake.poll() is not None, rc      # it stopped mid-transport
            wait(bridge, bridge_log, 30)
    assert rc == 1
    summary, _ = read_run(out / "section_1_dmp_hardware")
    assert not summary["completed"]
    assert summary["hardware"]["end_reason"] == "status_lost", summary["hardware"]
    assert summary["protective_stops"] == 0, summary.get("protective_stop")
    bridge = read_json(bridge_report)
    assert bridge["stop_reason"] == "status_lost"
    assert bridge["shutdown"]["announced"] == "status_lost"


def _lag_s(log, until_s: float) -> float:
    """How far the measured joints trail the commanded ones in a run's log over
    ``[0, until_s]``: the shift τ (s, 0–0.6 in 4 ms steps) that minimises
    RMS |q(t) − q_d(t − τ)|."""
    t = log["t_s"][log["t_s"] <= until_s]
    q = np.stack([np.interp(t, log["t_s"], log[f"q{i}_rad"]) for i in range(1, 7)])
    best, best_rms = 0.0, math.inf
    for tau in np.arange(0.0, 0.6, 0.004):
        qd = np.stack([np.interp(t - tau, log["t_s"], log[f"qd{i}_rad"]) for i in range(1, 7)])
        rms = float(np.sqrt(np.mean(np.sum((q - qd) ** 2, axis=0))))
        if rms < best_rms:
            best, best_rms = float(tau), rms
    return best


def _ft_stream(tmp_path, url, link_name="ttyFT300"):
    """The FT 300 path as on a cell, for a v3 session (whose status has no force): the fake's
    simulated wrist wrench on ``COWLIFT_FT_SIM`` → ``cowlift fake-ft300`` on a pty →
    ``cowlift ft300-bridge`` → ``COWLIFT_FT``. Returns the two command lines and the link."""
    link = tmp_path / link_name
    scenario_path = relaxed_scenario_file(tmp_path / "ft", url, ft300="{frame_timeout_s: 0.15}")
    double = hardware_cli("fake-ft300", "--link", str(link), "--wrench-channel",
                          "COWLIFT_FT_SIM", "--lcm-url", url, "--realtime-priority",
                          str(REALTIME_PRIORITY))
    bridge = hardware_cli("ft300-bridge", str(scenario_path), "--port", str(link))
    return double, bridge, link


#: The four-process cases: (stream period ms, version). Every process runs at the case's
#: period (the bridge refuses a controller side at another one), so the cases do not depend on
#: the loop period. The suite runs both versions at 8 ms and the loop period's v4;
#: ``COWLIFT_TEST_FANUC_4MS=1`` adds (4 ms, v3) and (4 ms, v4). Until session 12 the 4 ms runs
#: stopped on the TCP speed cap every time, because the fake's plant stepped every 8 ms (the
#: loop scenario's) behind its 4 ms stream and every other status repeated a position; the fake
#: now refuses that and :func:`_start_fake` steps its plant once per stream period. Since then,
#: on this 2-core VM: 6 runs of 6 passed with nothing else running (load 0.9–2.2), but about
#: 4 of 10 failed (overspeed or the speed cap after late periods) while another engineer's
#: benchmark took a core — five 250 Hz Python processes (the fake ~55 %, the controller side
#: ~50–60 %, the bridge ~30 % of a core) leave no margin, so they are not in the default suite.
FOUR_PROCESS_CASES = sorted({(P_MS, 4), (8, 3), (8, 4)}
                            | ({(4, 3), (4, 4)} if os.environ.get("COWLIFT_TEST_FANUC_4MS") else set()))


@pytest.mark.slow
@pytest.mark.parametrize(("period_ms", "version"), FOUR_PROCESS_CASES)
def test_transport_1_in_mode_dmp_through_fake_fanuc_in_fanucs_frames(
        scenario, period_ms, version, tmp_path):
    """Four processes as on a cell: fake-fanuc (poses in FANUC's frames; version 3 or 4
    offered; streaming every 4 or 8 ms), fanuc-bridge, ``cowlift run --hardware`` (this
    process, robot-state channel on) and the FT stream (v4: the status's force through the
    bridge; v3: fake-ft300 + ft300-bridge). Transport 1 in mode dmp completes with no protocol
    deviation the fake can detect, its TCP path within 2 mm of the in-process simulation, and
    on the plan's timing from the first period (no late replay at the first motion)."""
    (tmp_path / "ft").mkdir()
    url = unique_url()
    period_s = period_ms / 1000
    # Every process at the stream's period (the bridge refuses any other pairing).
    scenario_path = relaxed_scenario_file(tmp_path, url, period_s=period_s,
                                          robot_state_channel="COWLIFT_ROBOT_STATE")
    at_period = ["--set", f"simulation.controller_period_s={period_s}",
                 "--set", f"hardware.status_period_s={period_s}"]
    out = tmp_path / "out"
    # No simulated partner behind the fake: in mode dmp (σ ≡ 1) the path does not depend on
    # one, and without it the fake's 4 ms period costs this 2-core machine a third less.
    fake_extra = ["--mode", "dmp", "--human", "none", "--limit-mode", "smooth",
                  "--sampling-ms", str(period_ms), *at_period]
    bridge_extra = ["--exit-after-idle", "1.0", *at_period]
    logs = {n: tmp_path / f"{n}.log" for n in ("ft_double", "ft_bridge")}
    if version == 4:
        fake_extra.append("--version4")
    else:
        fake_extra += ["--wrench-channel", "COWLIFT_FT_SIM", "--lcm-url", url]
        bridge_extra += ["--set", "hardware.fanuc.max_version=3"]
    with contextlib.ExitStack() as stack:
        if version == 3:
            double, ft_bridge, link = _ft_stream(tmp_path, url)
            stack.enter_context(spawned(double, logs["ft_double"]))
            wait_for_file(link, logs["ft_double"])
            stack.enter_context(spawned(ft_bridge, logs["ft_bridge"]))
        peers = stack.enter_context(_fake_and_bridge(tmp_path, url, fake_extra, bridge_extra))
        rc = cowlift_main(["run", str(scenario_path), "--hardware", "--mode", "dmp",
                           "--transport", "1", "--out", str(out), "--quiet", "--no-html"])
    assert rc == 0
    summary, hw_log = read_run(out / "section_1_dmp_hardware")
    reference = loop_scenario(period_s)       # the in-process run at the same period
    planned = TransportPlanner(reference).plan(0, "dmp")
    sim = run_transport(reference, planned, "dmp")
    assert summary["completed"] and summary["protective_stops"] == 0
    assert path_distance(hw_log, sim.log) <= PATH_TOLERANCE_M
    # The plan's timing from the first period. The duration is the in-process run's plus the
    # σ ramp after the watchdog's start hold (σ restarts at its slew limit r: 1 / (2 r) s
    # later). And the robot executes the controller's commands from the first period with no
    # more than the link's own lag (command buffer, lockstep, servo: tens of ms) — not the
    # 0.36–0.54 s a replay of the wait for ready would add.
    ramp_s = 0.5 / scenario.velocity_scaling.sigma_rate_limit_per_s
    assert abs(summary["duration_s"] - sim.summary["duration_s"] - ramp_s) <= 0.02, (
        summary["duration_s"], sim.summary["duration_s"], ramp_s)
    lag = _lag_s(hw_log, until_s=2.0)
    assert lag <= 0.08, lag
    bridge = read_json(peers.bridge_report)
    assert bridge["version"] == version and bridge["sampling_rate_ms"] == period_ms
    assert bridge["period_check"]["time_stamp_ms"] == period_ms
    assert bridge["refused_packets"] == {} and bridge["sequence_errors"] == 0
    shutdown = bridge["shutdown"]
    assert shutdown["last_command_sent"] and shutdown["in_motion_cleared"]
    assert shutdown["aborted"] and shutdown["stop_sent"]
    fake = read_json(peers.fake_report)
    assert fake["alarms"] == [] and fake["deviations"] == {}, (fake["alarms"],
                                                                fake["deviations"])
    assert fake["last_commands"] == 1 and fake["sessions"] == 1
    assert fake["rmi"]["FRC_Call"] == 1 and fake["rmi"]["FRC_Abort"] == 1
    assert summary["hardware"]["messages"]["ft_accepted"] > 500
