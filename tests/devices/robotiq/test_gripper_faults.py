"""Issue 28 on the pseudo-terminal: the simulated 2F-140 (its behaviours from Robotiq's facts,
``devices/robotiq/gripper_fake.py``) behind ``cowlift gripper-bridge`` in its own process, the
controller's side (``GripperLink``, the steps of ``grasp_carry_release``) in this one.

- A power cycle while the part is held: the bridge latches a fault, writes neither rACT nor
  rGTO again, the controller's release step fails naming the lost activation; only a restart
  of the bridge (after the part was taken out) activates the gripper again.
- A silent gripper (a pulled cable) is reported within ``silent_report_time_s`` (measured).
- Every error of the gripper commands is one line on stderr (no pymodbus log line).
- A release that ends at the manual's open stop (gPO 13) is detected as a release.
"""

from __future__ import annotations

import subprocess
import sys
import time
from types import SimpleNamespace

import pytest
from pydrake.lcm import DrakeLcm

from cowlift_drake.devices.robotiq.gripper_bridge import COMM_FAILURES, silent_report_time_s
from cowlift_drake.devices.robotiq.gripper_fake import (
    GripperServer,
    GripperSimParams,
    SimulatedGripper,
)
from cowlift_drake.link.config import GripperConfig, HardwareConfig
from cowlift_drake.link.gripper import GripperLink
from cowlift_drake.link.gripper_protocol import (
    FAULT_NO_ANSWER,
    GripperError,
    GripperState,
    counts_to_opening,
    decode_status,
    opening_to_counts,
    release_done,
)
from cowlift_drake.station.gripper_steps import grasp_carry_release
from tests.procs import (
    hardware_cli,
    scenario_file,
    spawned,
    unique_url,
    wait,
    wait_until,
)


@pytest.fixture
def server():
    srv = GripperServer(SimulatedGripper(GripperSimParams(object_present=True))).start()
    yield srv
    srv.stop()


def _bridge(tmp_path, url, port, name, modbus_timeout_s=0.5):
    scenario = scenario_file(tmp_path, url, gripper=f"{{modbus_timeout_s: {modbus_timeout_s}}}")
    log = tmp_path / f"{name}.log"
    return hardware_cli("gripper-bridge", str(scenario), "--port", port), log


def test_the_open_stop_of_the_manuals_example_reads_as_the_stroke():
    """gPO 13 at gOBJ 3 after rPR 0 (Robotiq's example reply): on the nominal scale 132.9 mm,
    below the release threshold; through the reported open stop, the stroke."""
    stroke = 140.0
    nominal = GripperState(1, counts_to_opening(13, stroke), 0.0, 0.0)
    assert nominal.opening_mm == pytest.approx(132.86, abs=0.01)
    assert not release_done(nominal, stroke)
    at_stop = GripperState(1, counts_to_opening(13, stroke, open_counts=13), 0.0, 0.0)
    assert at_stop.opening_mm == stroke and release_done(at_stop, stroke)
    assert counts_to_opening(255, stroke, 13) == 0.0
    assert opening_to_counts(stroke, stroke, 13) == 0   # a full open is requested as rPR 0
    assert opening_to_counts(70.0, stroke, 13) == 134   # 255 − 242 · 0.5, rounded


def test_power_cycle_while_holding_is_a_latched_fault_until_the_bridge_restarts(tmp_path,
                                                                               server):
    url = unique_url()
    cmd, log = _bridge(tmp_path, url, server.client_port, "bridge")
    gripper = server.gripper
    steps = []
    with spawned(cmd, log) as proc:
        link = GripperLink(HardwareConfig(lcm_url=url))
        link.wait_for_bridge(90.0)
        assert gripper.activations == 1

        def carry():   # the part is carried; meanwhile the gripper loses its power
            gripper.power_cycle()
            mark.append(len(gripper.commands))
            return SimpleNamespace(completed=True, duration_s=0.0)

        mark: list[int] = []
        with pytest.raises(GripperError, match=r"release: the gripper bridge reports a fault "
                                               r".*lost its activation"):
            grasp_carry_release(link, carry, lambda kind, detail: steps.append((kind, detail)),
                                name="t", mode="dmp", nominal_s=1.0)
        kinds = [k for k, _ in steps]
        assert kinds == ["grasp", "carry", "carry", "release"]
        assert steps[0][1].startswith("object held")
        assert steps[-1][1].startswith("failed: release: the gripper bridge reports a fault")
        assert "take the part out of the fingers, then restart" in steps[-1][1]
        assert steps[-1][1].endswith("the part may still be held")
        # A further command is dropped too; the gripper is sent nothing, never re-activated.
        with pytest.raises(GripperError, match="lost its activation"):
            link.grasp()
        time.sleep(0.2)
        assert gripper.commands[mark[0]:] == []
        assert gripper.activations == 1 and gripper.drops == 0
        assert gripper.status().sta == 0   # still as the power cycle left it
        proc.terminate()
        assert wait(proc, log, 20) == 0
    text = log.read_text()
    assert "FAULT: the gripper lost its activation" in text
    assert "dropped a command" in text and text.count("FAULT:") == 1

    # The operator takes the part out of the fingers and restarts the bridge: it activates.
    gripper.params.object_present = False
    cmd, log2 = _bridge(tmp_path, url, server.client_port, "bridge2")
    with spawned(cmd, log2):
        link = GripperLink(HardwareConfig(lcm_url=url))
        link.wait_for_bridge(90.0)
        assert gripper.activations == 2 and gripper.drops == 0
        release = link.release()   # the fingers stop at the open stop, 13: a release
        assert release.state.opening_mm == pytest.approx(140.0) and not release.object_detected
    assert "open stop at position 13" in log2.read_text()


def test_a_silent_gripper_is_reported_within_the_documented_time(tmp_path, server):
    """The default ``modbus_timeout_s`` (0.2 s) and status period (20 ms): the bridge's NaN
    status comes within ``silent_report_time_s`` (0.66 s) of the cable being pulled."""
    cfg = GripperConfig()
    bound = silent_report_time_s(cfg)
    assert bound == pytest.approx(COMM_FAILURES * 0.2 + 3 * 0.02)
    url = unique_url()
    cmd, log = _bridge(tmp_path, url, server.client_port, "bridge",
                       modbus_timeout_s=cfg.modbus_timeout_s)
    states: list[tuple[float, GripperState]] = []
    lcm = DrakeLcm(url)
    lcm.Subscribe(cfg.status_channel,
                  lambda data: states.append((time.monotonic(), decode_status(data))))

    def pump(until):
        while not (found := until()):
            lcm.HandleSubscriptions(5)
        return found

    measured = []
    with spawned(cmd, log):
        wait_until(lambda: (lcm.HandleSubscriptions(50), states)[1], 90.0, log,
                   "no gripper status")
        for _ in range(3):
            states.clear()
            pump(lambda: len(states) > 5 and not states[-1][1].faulted)  # answering again
            server.link.connected = False
            cut = time.monotonic()
            first = pump(lambda cut=cut: next((s for s in states if s[0] > cut and s[1].faulted),
                                              None))
            measured.append(first[0] - cut)
            assert first[1].fault_code == FAULT_NO_ANSWER
            server.link.connected = True
        states.clear()
        pump(lambda: states and not states[-1][1].faulted)   # the last cut is cleared too
    print(f"silent gripper reported after {', '.join(f'{t:.3f}' for t in measured)} s "
          f"(bound {bound:.2f} s)")
    assert max(measured) <= bound, measured
    assert min(measured) >= (COMM_FAILURES - 1) * cfg.modbus_timeout_s   # not before it is due
    text = log.read_text()
    assert text.count(f"FAULT: {COMM_FAILURES} or more requests in a row without an answer") == 3
    assert text.count("fault cleared") == 3


def _stderr_lines(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "cowlift_drake.cli", *args],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def test_every_gripper_cli_error_is_one_line(tmp_path, server):
    """pymodbus logs "could not open port", "Could not configure port", "No response received"
    on its own; none of it reaches the user's stderr above the command's one line."""
    scenario = scenario_file(tmp_path, unique_url(), gripper="{modbus_timeout_s: 0.1}")
    silent = GripperServer(SimulatedGripper()).start()
    silent.link.connected = False
    try:
        cases = {
            "/dev/nonexistent-gripper": "cannot open the gripper's serial port",
            "/dev/null": "cannot open the gripper's serial port",
            silent.client_port: "No response received",
        }
        procs = {port: _stderr_lines("gripper-bridge", str(scenario), "--port", port)
                 for port in cases}
        sim = _stderr_lines("gripper-sim", "--object-position", "5", "--duration", "0")
        for port, expected in cases.items():
            _, err = procs[port].communicate(timeout=120)
            lines = err.splitlines()
            assert procs[port].returncode == 2 and len(lines) == 1, lines
            assert lines[0].startswith(f"cowlift gripper-bridge: error: {port}: ")
            assert expected in lines[0]
        _, err = sim.communicate(timeout=120)
    finally:
        silent.stop()
    assert sim.returncode == 2 and err.splitlines() == [
        "cowlift gripper-sim: error: gripper sim: object_position: expected 14..254 counts "
        "(beyond the open stop), got 5"]
