"""The 2F-140 over Modbus RTU on a pseudo-terminal: the register codec, the client against
pymodbus's serial server with the simulated gripper (activation, close on an object, close on
nothing, open, faults), and ``cowlift gripper-bridge`` in its own process answering the
controller's grasp and release over LCM."""

from __future__ import annotations

import pytest

from cowlift_drake.cli import main
from cowlift_drake.devices.robotiq.gripper import (
    OBJ_AT_REQUEST,
    OBJ_CONTACT_CLOSING,
    GripperStatus,
    NotActivated,
    Robotiq2F140,
    decode_command,
    decode_status,
    encode_command,
    encode_status,
)
from cowlift_drake.devices.robotiq.gripper_fake import (
    GripperServer,
    GripperSimParams,
    SimulatedGripper,
)
from cowlift_drake.link.config import HardwareConfig
from cowlift_drake.link.gripper import GripperLink
from cowlift_drake.link.gripper_protocol import (
    GripperError,
    counts_to_opening,
    force_to_counts,
    opening_to_counts,
)
from tests.procs import (
    SCENARIO,
    hardware_cli,
    read_json,
    scenario_file,
    spawned,
    unique_url,
    wait,
)

SPEED, FORCE = 255, 100
#: Modbus answer timeout of the tests (s): generous, the server shares a loaded machine.
TIMEOUT_S = 1.0


def test_register_codec_matches_the_documented_bytes():
    regs = encode_command(act=True, gto=True, position=0xC8, speed=0x40, force=0x20)
    assert regs == [0x0900, 0x00C8, 0x4020]   # byte 0 = rACT | rGTO, byte 3 rPR, 4 rSP, 5 rFR
    cmd = decode_command(regs)
    assert (cmd.act, cmd.gto, cmd.atr, cmd.position, cmd.speed, cmd.force) == (
        True, True, False, 0xC8, 0x40, 0x20)
    status = GripperStatus(act=True, gto=True, sta=3, obj=2, fault=0x0E, position_request=255,
                           position=180, current=7)
    regs = encode_status(status)
    assert regs[0] == (0b10111001 << 8)   # gOBJ 2 | gSTA 3 | gGTO | gACT
    assert decode_status(regs) == status and status.object_held and status.activated
    with pytest.raises(GripperError, match="position"):
        encode_command(act=True, position=256)
    assert opening_to_counts(140.0, 140.0) == 0 and opening_to_counts(0.0, 140.0) == 255
    assert counts_to_opening(255, 140.0) == 0.0 and force_to_counts(125.0) == 255


@pytest.fixture
def server_factory():
    servers = []

    def make(**params):
        server = GripperServer(SimulatedGripper(GripperSimParams(**params))).start()
        servers.append(server)
        return server

    yield make
    for server in servers:
        server.stop()


def test_activation_close_on_an_object_and_open_over_the_pty(server_factory):
    server = server_factory(object_present=True, object_position=180)
    with Robotiq2F140(server.client_port, timeout_s=TIMEOUT_S) as gripper:
        before = gripper.read_status()
        assert not before.act and before.sta == 0
        status = gripper.activate(timeout_s=5.0)
        assert status.act and status.activated and status.fault == 0
        closed = gripper.close_fingers(speed=SPEED, force=FORCE, timeout_s=5.0)
        assert closed.object_detected and closed.status.obj == OBJ_CONTACT_CLOSING
        assert closed.status.position == 180 and closed.duration_s > 0.05
        opened = gripper.open_fingers(speed=SPEED, force=FORCE, timeout_s=5.0)
        assert not opened.object_detected and opened.status.obj == OBJ_AT_REQUEST
        # The manual's example reply to a full open: gOBJ 3, gPR 0, gPO 13 (the open stop).
        assert (opened.status.position_request, opened.status.position) == (0, 13)
    # The simulated gripper saw the activation sequence: rACT 0, then rACT 1.
    acts = [c.act for c in server.gripper.commands]
    assert acts[:2] == [False, True]


def test_close_without_an_object_reaches_the_request(server_factory):
    server = server_factory(object_present=False)
    with Robotiq2F140(server.client_port, timeout_s=TIMEOUT_S) as gripper:
        gripper.activate()
        closed = gripper.close_fingers(speed=SPEED, force=FORCE)
        assert not closed.object_detected and closed.status.obj == OBJ_AT_REQUEST
        assert closed.status.position == 255
        again = gripper.close_fingers(speed=SPEED, force=FORCE)   # same request: re-issued
        assert again.status.position == 255 and not again.object_detected


def test_faults_are_reported_with_their_code(server_factory):
    server = server_factory(fault="activation", fault_code=0x0D, activation_time_s=0.05)
    with Robotiq2F140(server.client_port, timeout_s=TIMEOUT_S) as gripper, pytest.raises(
            GripperError, match=r"activation failed: fault 0x0D \(activation fault\)"):
        gripper.activate(timeout_s=5.0)
    server = server_factory(fault="motion", fault_code=0x0E)
    with Robotiq2F140(server.client_port, timeout_s=TIMEOUT_S) as gripper:
        gripper.activate()
        with pytest.raises(GripperError, match=r"fault 0x0E \(overcurrent\) while moving"):
            gripper.close_fingers(speed=SPEED, force=FORCE)
    server = server_factory()
    with Robotiq2F140(server.client_port, timeout_s=TIMEOUT_S) as gripper:
        # The client sends no move to a gripper that is not activated: nothing is written.
        gripper.write_command(encode_command(act=False))
        written = len(server.gripper.commands)
        with pytest.raises(NotActivated, match=r"not activated \(gSTA = 0\): move request to "
                                               r"255 not sent"):
            gripper.move(255, speed=SPEED, force=FORCE, timeout_s=1.0)
        assert len(server.gripper.commands) == written
        # The double, written raw: rACT 1 starts an activation, an rGTO with it is refused.
        gripper.write_command(encode_command(act=True, gto=True, position=255))
        status = gripper.read_status()
        assert (status.fault, status.sta) == (0x05, 1) and server.gripper.activations == 1


def test_a_missing_gripper_is_a_clear_error(server_factory):
    server = server_factory()
    with Robotiq2F140(server.client_port, slave_id=3, timeout_s=0.1) as gripper, \
            pytest.raises(GripperError, match="no valid Modbus answer from slave 3"):
        gripper.read_status()
    with pytest.raises(GripperError, match="cannot open"):
        Robotiq2F140("/dev/nonexistent-gripper-port")


def test_gripper_bridge_process_answers_grasp_and_release(tmp_path, server_factory):
    """The bridge in its own process, the simulated gripper on the pty, the controller's side
    (GripperLink) in this one: a grasp reports the object, a release opens; with the object
    taken away, a grasp reports none."""
    url = unique_url()
    scenario = scenario_file(tmp_path, url, gripper=f"{{modbus_timeout_s: {TIMEOUT_S}}}")
    server = server_factory(object_present=True)
    log = tmp_path / "bridge.log"
    report = tmp_path / "bridge.json"
    cmd = hardware_cli("gripper-bridge", str(scenario), "--port", server.client_port,
                       "--report", str(report))
    with spawned(cmd, log) as proc:
        link = GripperLink(HardwareConfig(lcm_url=url))
        link.wait_for_bridge(90.0)   # the bridge process imports Drake and activates first
        for present in (True, False):
            server.gripper.params.object_present = present
            grasp = link.grasp()
            assert grasp.object_detected is present
            assert grasp.state.stopped and (grasp.state.force_N > 0) is present
            expected = counts_to_opening(180, 140.0) if present else 0.0
            assert grasp.state.opening_mm == pytest.approx(expected, abs=0.6)
            release = link.release()
            assert not release.object_detected
            assert release.state.opening_mm == pytest.approx(140.0)
        proc.terminate()
        assert wait(proc, log, 20) == 0
    text = log.read_text()
    assert "activated on" in text and "close to 0.0 mm" in text and "open to 140.0 mm" in text
    assert text.count("object detected") == 1
    assert read_json(report)["objects_detected"] == 1 and read_json(report)["grasps"] == 2
    commands = [c.position for c in server.gripper.commands if c.gto]
    assert commands[-4:] == [255, 0, 255, 0]


def test_gripper_bridge_refuses_without_a_port_and_stops_on_a_faulted_gripper(
        tmp_path, server_factory, capsys):
    scenario = scenario_file(tmp_path, unique_url(), gripper=f"{{modbus_timeout_s: {TIMEOUT_S}}}")
    assert main(["gripper-bridge", str(scenario)]) == 2
    assert "hardware.gripper.port is empty" in capsys.readouterr().err
    server = server_factory(fault="activation", fault_code=0x0D, activation_time_s=0.05)
    assert main(["gripper-bridge", str(scenario), "--port", server.client_port]) == 2
    assert "activation failed: fault 0x0D" in capsys.readouterr().err


def test_run_gripper_needs_hardware(capsys):
    assert main(["run", SCENARIO, "--gripper"]) == 2
    assert "--gripper needs --hardware" in capsys.readouterr().err
