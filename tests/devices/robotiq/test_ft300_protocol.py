"""The FT 300's protocol layer: CRC-16/Modbus, RTU framing, the 16-byte frame, the stream parser."""

import random
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymodbus.framer.rtu import FramerRTU

from cowlift_drake.devices.robotiq import modbus_rtu as rtu
from cowlift_drake.devices.robotiq.ft300 import (
    Frame,
    StreamParser,
    counts_to_wrench,
    decode_firmware,
    decode_serial,
    encode_frame,
    wrench_to_counts,
)


def _bitwise_crc(data: bytes) -> int:
    """CRC-16/Modbus bit by bit, straight from its definition (no table)."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return crc


def test_crc_known_vectors():
    # The catalogued check value of CRC-16/MODBUS.
    assert rtu.crc16_modbus(b"123456789") == 0x4B37
    # The classic "read 10 holding registers of slave 1" request: 01 03 00 00 00 0A C5 CD.
    assert rtu.read_request(1, 0, 10) == bytes.fromhex("01 03 00 00 00 0A C5 CD")
    # A device manual's FC16 example: write 2 to register 0 of slave 1, and its reply.
    assert rtu.write_request(1, 0, [2]) == bytes.fromhex("01 10 00 00 00 01 02 00 02 27 91")
    assert rtu.write_reply(1, 0, 1) == bytes.fromhex("01 10 00 00 00 01 01 C9")


@settings(max_examples=200, deadline=None)
@given(st.binary(min_size=0, max_size=64))
def test_crc_matches_an_independent_computation(data):
    crc = rtu.crc16_modbus(data)
    assert crc == _bitwise_crc(data)
    # pymodbus's own implementation returns the CRC byte-swapped, to be packed big endian:
    # the bytes on the wire are the same.
    assert struct.pack(">H", FramerRTU.compute_CRC(data)) == struct.pack("<H", crc)


def test_frame_layout_sign_and_scaling():
    counts = (-1, 2, -30000, 32767, -32768, 1234)
    frame = encode_frame(counts)
    assert len(frame) == 16 and frame[:2] == b"\x20\x4e"
    assert struct.unpack("<6h", frame[2:14]) == counts
    assert frame[2:4] == b"\xff\xff"                      # -1, little endian
    crc = _bitwise_crc(frame[:14])
    assert frame[14] == crc & 0xFF and frame[15] == crc >> 8   # low byte first
    (parsed,) = StreamParser().feed(frame)
    assert parsed.counts == counts and parsed.saturated
    # [τ; f]: Mx, My, Mz / 1000 N·m, then Fx, Fy, Fz / 100 N.
    np.testing.assert_allclose(parsed.wrench, [32.767, -32.768, 1.234, -0.01, 0.02, -300.0])
    assert wrench_to_counts([1.234, -0.005, 299.99], [0.0015, -2.5, 0.0]) == (
        123, -0, 29999, 2, -2500, 0)
    np.testing.assert_allclose(counts_to_wrench((100, 0, 0, 0, 0, -1000)), [0, 0, -1, 1, 0, 0])
    assert wrench_to_counts([1e4, -1e4, 0], [0, 0, 0])[:2] == (32767, -32768)   # clipped


def _frames(n: int, seed: int = 0) -> list[tuple[int, ...]]:
    rng = random.Random(seed)
    return [tuple(rng.randint(-30000, 30000) for _ in range(6)) for _ in range(n)]


def test_split_frames_and_bursts_lose_nothing():
    frames = _frames(40)
    stream = b"".join(encode_frame(c) for c in frames)
    rng = random.Random(1)
    parser = StreamParser()
    got = []
    i = 0
    while i < len(stream):    # reads of 1 to 70 bytes: split frames and bursts of several
        n = rng.randint(1, 70)
        got += parser.feed(stream[i:i + n])
        i += n
    assert [f.counts for f in got] == frames
    assert parser.counts.frames == 40 and parser.counts.crc_errors == 0
    assert parser.counts.resyncs == 0 and parser.counts.skipped_bytes == 0
    burst = StreamParser().feed(stream)          # one read with all 40 frames
    assert len(burst) == 40


def test_resync_after_garbage_and_crc_errors():
    frames = _frames(6, seed=3)
    good = [encode_frame(c) for c in frames]
    corrupted = bytearray(good[2])
    corrupted[5] ^= 0x40                           # a flipped bit in Fy: CRC error
    garbage = b"\x00\x20\x13\xff\x4e\x20"          # contains a lone 0x20 and a reversed header
    stream = (b"\x4e\x01\x02" + good[0] + garbage + good[1] + bytes(corrupted) + good[3]
              + b"\x20\x4e\x00\x00" + good[4] + good[5])
    parser = StreamParser()
    got = []
    for i in range(0, len(stream), 7):
        got += parser.feed(stream[i:i + 7])
    assert [f.counts for f in got] == [frames[k] for k in (0, 1, 3, 4, 5)]
    c = parser.counts
    assert c.crc_errors == 2       # the corrupted frame, the truncated header before good[4]
    # Lost sync: at the start, after the garbage, at the corrupted frame, at the short header.
    assert c.resyncs == 4
    assert c.skipped_bytes == 3 + len(garbage) + 16 + 4
    assert c.frames == 5 and c.bytes == len(stream)


def test_saturation_is_counted_at_the_range_limit_on_both_sides():
    """|raw| ≥ 32767 is the range limit on either side (REFERENCE.md §7: the negative limit is
    not documented, so −32767 and −32768 both count); 32766 and −32766 are in range."""
    limits = [(32767, 0, 0, 0, 0, 0), (0, -32767, 0, 0, 0, 0), (0, 0, 0, 0, 0, -32768),
              (0, 0, 0, -32767, 32767, 0)]
    inside = [(32766, -32766, 0, 0, 0, 0), (0, 0, 0, 0, 0, 0)]
    parser = StreamParser()
    out = parser.feed(b"".join(encode_frame(c) for c in [*limits, *inside]))
    assert [f.saturated for f in out] == [True] * len(limits) + [False] * len(inside)
    assert parser.counts.saturated == len(limits) and parser.counts.frames == 6
    assert isinstance(out[0], Frame) and out[0].wrench[3] == pytest.approx(327.67)
    assert out[1].wrench[4] == pytest.approx(-327.67)          # passed on as read
    assert out[2].wrench[2] == pytest.approx(-32.768)


def _fc03_reply(data: bytes, slave: int = 9) -> bytes:
    """An FC03 reply carrying ``data`` as the device sends it (slave, 3, byte count, data, CRC
    low byte first), built from the Modbus RTU definition, not from the bridge's encoder."""
    body = bytes([slave, 3, len(data)]) + data
    crc = _bitwise_crc(body)
    return body + bytes([crc & 0xFF, crc >> 8])


# The identification bytes as REFERENCE.md §7 describes them (ros-industrial/robotiq
# rq_sensor_com.cpp): registers are big endian (high byte first on the wire); 500–502 hold
# three characters then three numbers; 510 two characters, the high byte of 511 a third (its
# low byte unused), 512 the number's low word, 513 its high word.
IDENTIFICATION = [
    # (first register, bytes on the wire, as the ROS driver prints them)
    (500, b"FTS" + bytes([3, 0, 2]), "FTS-3.0.2"),
    (500, b"FTS" + bytes([255, 10, 0]), "FTS-255.10.0"),
    (510, b"DB" + b"L\x00" + (4242).to_bytes(2, "big") + (0).to_bytes(2, "big"), "DBL-4242"),
    (510, b"DB" + b"L\x7f" + (42).to_bytes(2, "big") + (0).to_bytes(2, "big"), "DBL-0042"),
    # 0x0001_E240 = 123456: 512 the low word (0xE240), 513 the high word (0x0001).
    (510, b"ABC\x00" + bytes.fromhex("E240") + bytes.fromhex("0001"), "ABC-123456"),
    (510, b"DBL\x00" + bytes(4), "UNKNOWN"),
]


@pytest.mark.parametrize(("register", "data", "printed"), IDENTIFICATION,
                         ids=[e[2] for e in IDENTIFICATION])
def test_identification_is_decoded_as_the_makers_driver_prints_it(register, data, printed):
    n = len(data) // 2
    registers = rtu.parse_read_reply(_fc03_reply(data), 9, n)
    decode = decode_firmware if register == 500 else decode_serial
    assert decode(registers) == printed


def test_identification_with_unprintable_characters_stays_one_printable_line():
    assert decode_firmware([0x4600, 0x0A03, 0x0002]) == "F\\x00\\x0a-3.0.2"
    assert decode_serial([0x0044, 0x4C41, 7, 0]) == "\\x00DL-0007"
    with pytest.raises(ValueError, match="expected 3 registers"):
        decode_firmware([0x4654, 0x5303])


def test_modbus_reply_parsing_checks_everything():
    reply = rtu.read_reply(9, [0x4654, 0x5333, 0x0001])
    assert rtu.parse_read_reply(reply, 9, 3) == [0x4654, 0x5333, 0x0001]
    bad = bytearray(reply)
    bad[4] ^= 1
    with pytest.raises(rtu.ModbusError, match="bad CRC"):
        rtu.parse_read_reply(bytes(bad), 9, 3)
    with pytest.raises(rtu.ModbusError, match="slave 9, expected 8"):
        rtu.parse_read_reply(reply, 8, 3)
    with pytest.raises(rtu.ModbusError, match="exception 2"):
        rtu.parse_read_reply(rtu.exception_reply(9, 3, 2), 9, 3)
    rtu.parse_write_reply(rtu.write_reply(9, 410, 1), 9, 410, 1)
    with pytest.raises(rtu.ModbusError, match="echo"):
        rtu.parse_write_reply(rtu.write_reply(9, 411, 1), 9, 410, 1)
    # Server side: a request is recognized once complete, with its length.
    req = rtu.write_request(9, 410, [0x0200])
    assert rtu.parse_request(req[:-1]) is None
    used, request, _ = rtu.parse_request(req + b"\x09")
    assert used == len(req) and request == (9, 16, 410, [0x0200])
    assert rtu.parse_request(rtu.read_request(9, 180, 6))[1] == (9, 3, 180, 6)


def test_mounting_rotation_is_drakes_roll_pitch_yaw():
    from pydrake.math import RollPitchYaw

    from cowlift_drake.devices.robotiq.ft300 import mounting_rotation

    for rpy in ([0, 0, 0], [10, -20, 30], [180, 45, -90], [-3, 0.5, 177]):
        expected = RollPitchYaw(np.radians(rpy)).ToRotationMatrix().matrix()
        np.testing.assert_allclose(mounting_rotation(rpy), expected, atol=1e-12)
