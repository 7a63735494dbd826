"""The simulated FT 300 on a pseudo-terminal, spoken to with pyserial as a client would."""

import time

import numpy as np
import pytest
import serial

from cowlift_drake.devices.robotiq import modbus_rtu as rtu
from cowlift_drake.devices.robotiq.ft300 import StreamParser, mounting_rotation
from cowlift_drake.devices.robotiq.ft300_fake import (
    ConstantWrench,
    Ft300Faults,
    Ft300Identity,
    Ft300Sim,
    ScriptedWrench,
)
from cowlift_drake.errors import CowliftError

W = np.array([0.5, -0.25, 0.125, 10.0, -20.0, 30.0])   # [τ; f], N·m and N


def _transact(ser, request: bytes, n: int, timeout_s: float = 2.0) -> bytes:
    ser.reset_input_buffer()
    ser.write(request)
    reply = b""
    deadline = time.monotonic() + timeout_s
    while len(reply) < n and time.monotonic() < deadline:
        reply += ser.read(n - len(reply))
    return reply


def _read_for(ser, seconds: float) -> bytes:
    data = b""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        data += ser.read(4096)
    return data


def test_modbus_registers_stream_start_and_stop():
    with Ft300Sim(ConstantWrench(W), mounting_rpy_deg=[0.0, 0.0, 90.0]) as sim, \
            serial.Serial(sim.port_name, 19200, timeout=0.02) as ser:
        regs = rtu.parse_read_reply(_transact(ser, rtu.read_request(9, 180, 6), 17), 9, 6)
        counts = [r - 65536 if r >= 32768 else r for r in regs]
        # On the wire: the physical sensor's frame, Rᵀ · w_model (yaw 90°).
        r_t = mounting_rotation([0, 0, 90]).T
        expected = np.concatenate([r_t @ W[3:] * 100, r_t @ W[:3] * 1000])
        np.testing.assert_allclose(counts, expected, atol=0.51)
        # Identification as REFERENCE.md §7 lays it out (registers high byte first): 500–502
        # 'F' 'T' 'S' 3 0 2; 510 'D' 'B', 511 'L' (low byte unused), 512–513 4242 low word first.
        fw = _transact(ser, rtu.read_request(9, 500, 3), 11)
        assert fw[3:9] == b"FTS" + bytes([3, 0, 2])
        sn = _transact(ser, rtu.read_request(9, 510, 4), 13)
        assert sn[3:6] == b"DBL" and sn[7:11] == (4242).to_bytes(2, "big") + bytes(2)
        # Another slave does not answer; an unknown register is an exception.
        assert _transact(ser, rtu.read_request(8, 180, 6), 17, timeout_s=0.3) == b""
        with pytest.raises(rtu.ModbusError, match="exception 2"):
            rtu.parse_read_reply(_transact(ser, rtu.read_request(9, 300, 2), 5), 9, 2)
        reply = _transact(ser, rtu.write_request(9, 410, [0x0200]), 8)
        rtu.parse_write_reply(reply, 9, 410, 1)
        frames = StreamParser().feed(_read_for(ser, 0.5))
        assert 40 <= len(frames) <= 55 and sim.streaming     # 100 Hz
        ser.write(b"\xff" * 50)
        _read_for(ser, 0.15)                                  # the rest of the stream
        assert not sim.streaming and _read_for(ser, 0.1) == b""
        # Modbus again after the stop.
        assert len(rtu.parse_read_reply(_transact(ser, rtu.read_request(9, 510, 4), 13),
                                        9, 4)) == 4


def test_identity_registers_and_their_checks():
    ident = Ft300Identity(firmware_chars=b"FTS", firmware_version=(3, 1, 20),
                          serial_chars=b"ABC", serial_number=0x0001_E240)
    assert ident.firmware_registers() == [0x4654, 0x5303, 0x0114]
    assert ident.serial_registers() == [0x4142, 0x4300, 0xE240, 0x0001]
    assert Ft300Identity(serial_number=0).serial_registers()[2:] == [0, 0]
    with pytest.raises(CowliftError, match="three characters"):
        Ft300Identity(serial_chars=b"DB")
    with pytest.raises(CowliftError, match=r"0\.\.255"):
        Ft300Identity(firmware_version=(3, 0, 256))


def test_faults_are_injected_as_configured():
    faults = Ft300Faults(crc_error_every=10, split_every=4, burst_ms=16.0,
                         saturate=[(0.0, 100.0)])
    with Ft300Sim(ConstantWrench(W), faults) as sim, \
            serial.Serial(sim.port_name, 19200, timeout=0.002) as ser:
        _transact(ser, rtu.write_request(9, 410, [0x0200]), 8)
        sizes = []
        data = b""
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            chunk = ser.read(4096)
            if chunk:
                sizes.append(len(chunk))
                data += chunk
        ser.write(b"\xff" * 50)          # stop, and take what was still on its way
        data += _read_for(ser, 0.2)
        parser = StreamParser()
        frames = parser.feed(data)
        sent = sim.counts.frames_sent
        assert parser.counts.crc_errors == sim.counts.crc_errors_injected >= 8
        assert len(frames) == sent - sim.counts.crc_errors_injected
        assert all(f.saturated and f.counts[0] == 32767 for f in frames)
        # 16 ms bursts: reads carry one or two frames (split ones may straddle a tick), and
        # most reads carry more than one frame's worth less often than a 10 ms stream would.
        assert max(sizes) >= 32 and np.mean(sizes) > 16


def test_scripted_source_and_bad_scripts(tmp_path):
    script = ScriptedWrench([0.0, 1.0], [[0.0] * 6, [1.0, 0, 0, 0, 0, 10.0]])
    np.testing.assert_allclose(script(0.5), [0.5, 0, 0, 0, 0, 5.0])
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,tx_Nm\n0,1\n")
    with pytest.raises(CowliftError, match="expected columns"):
        ScriptedWrench.load(bad)
    with pytest.raises(CowliftError, match="--link"):
        Ft300Sim(ConstantWrench(W), Ft300Faults(hangups=[1.0]))


def test_cli_refuses_bad_input_in_one_line(tmp_path, capsys):
    from cowlift_drake.cli import main
    from tests.procs import SCENARIO

    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,tx_Nm\n0,1\n")
    assert main(["fake-ft300", "--link", str(tmp_path / "tty"), "--script", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("cowlift fake-ft300: error: ") and "bad.csv" in err
    assert "\n" not in err
    assert main(["ft300-bridge", SCENARIO, "--set", "hardware.ft300.baud=0"]) == 2
    err = capsys.readouterr().err.strip()
    assert "hardware.ft300.baud" in err and "\n" not in err
