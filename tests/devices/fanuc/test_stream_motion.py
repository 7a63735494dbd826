"""The Stream Motion codec: sizes, byte layouts (big-endian), round trips, refusals."""

import math
import struct

import pytest

from cowlift_drake.devices.fanuc import stream_motion as sm


def _status(**kw):
    base = dict(sequence_no=77, status=0b1101, robot_status=0b100, contact_stop=2,
                time_stamp_ms=123456, position=[500.0, -20.5, 300.25, 180.0, -1.5, 90.0],
                joints_deg=[10.0, 20.0, -30.0, 0.5, -90.0, 45.0], current=[1.5] * 6,
                safety_scale=0.25)
    base.update(kw)
    return sm.Status(**base)


def test_sizes_of_every_packet():
    assert len(sm.encode_start()) == 8 and len(sm.encode_stop()) == 8
    assert len(sm.encode_command(sm.Command(1, [0.0] * 6))) == 344
    assert len(sm.encode_status(_status())) == 388
    assert len(sm.encode_status(_status(force=[1, 2, 3, 4, 5, 6], fs_type=2))) == 416
    assert len(sm.encode_threshold_request(sm.ThresholdRequest(1, 2))) == 16
    assert len(sm.encode_threshold_reply(sm.ThresholdReply(1, 2, 1000, 5, [1.0] * 20,
                                                           [2.0] * 20))) == 184
    assert len(sm.encode_capability(sm.Capability())) == 28
    assert len(sm.encode_start(1)) == 8
    assert len(sm.encode_command(sm.Command(1, [0.0] * 6, version=1, data_style=1))) == 64
    assert len(sm.encode_status(_status(version=1))) == 132


def test_start_stop_bytes_are_big_endian():
    assert sm.encode_start() == bytes.fromhex("000000c8 00000003")
    assert sm.encode_stop() == bytes.fromhex("00000002 00000003")
    assert sm.encode_start(1) == bytes.fromhex("00000000 00000001")
    assert sm.decode_start_stop(sm.encode_start()) == ("start", 3)
    assert sm.decode_start_stop(sm.encode_stop()) == ("stop", 3)


def test_command_layout_joint_data_field_and_degrees():
    data = sm.encode_command(sm.Command(0x01020304, [1.5, -2.25, 3.0, 0, 0, 0], is_last=True))
    assert data[:8] == bytes.fromhex("000000c9 00000003")
    assert data[8:12] == bytes.fromhex("01020304")            # sequence_no, big-endian
    assert data[12] == 1 and data[13] == 1                    # last command, do_motn_ctrl
    assert data[14:16] == b"\xff\xff"                         # joint data, never 0
    assert struct.unpack(">d", data[16:24])[0] == 1.5         # f64 degrees, big-endian
    assert data[16:24] == struct.pack(">d", 1.5)
    assert struct.unpack(">9d", data[16:88])[:3] == (1.5, -2.25, 3.0)
    assert data[88:] == bytes(256)
    back = sm.decode_command(data)
    assert back.sequence_no == 0x01020304 and back.is_last and back.do_motion
    assert back.data_style == sm.JOINT_DATA and back.joints_deg[:3] == [1.5, -2.25, 3.0]


def test_command_v1_layout():
    data = sm.encode_command(sm.Command(9, [1.0, 2.0], version=1, data_style=1))
    assert data[:12] == bytes.fromhex("00000001 00000001 00000009")
    assert data[18] == 1                                      # data style: joints
    assert struct.unpack(">9f", data[28:64])[:2] == (1.0, 2.0)
    back = sm.decode_command(data)
    assert back.version == 1 and back.data_style == 1 and back.sequence_no == 9


def test_status_layout_round_trip_and_bits():
    st = _status()
    data = sm.encode_status(st)
    assert data[:12] == struct.pack(">III", 202, 3, 77)
    assert data[12:16] == bytes([0b1101, 0b100, 2, 0])
    assert struct.unpack(">I", data[16:20])[0] == 123456
    assert struct.unpack(">f", data[20:24])[0] == 500.0       # X of the faceplate (mm)
    assert struct.unpack(">f", data[56:60])[0] == 10.0        # J1 (deg)
    assert struct.unpack(">f", data[128:132])[0] == 0.25      # safety_scale
    back = sm.decode_status(data)
    assert back.sequence_no == 77 and back.ready and not back.command_received
    assert back.sysrdy and back.in_motion and back.e_stopped and not back.in_error
    assert back.contact_stop == 2 and back.force is None
    assert back.joints_deg[:6] == pytest.approx(st.joints_deg, abs=1e-5)
    assert back.position[:6] == pytest.approx(st.position, abs=1e-4)
    v4 = sm.decode_status(sm.encode_status(_status(force=[1, -2, 3, 0.5, 0, -0.25], fs_type=2)))
    assert v4.force == pytest.approx([1, -2, 3, 0.5, 0, -0.25]) and v4.fs_type == 2
    v1 = sm.decode_status(sm.encode_status(_status(version=1)))
    assert v1.version == 1 and v1.sequence_no == 77 and v1.joints_deg[2] == -30.0


def test_threshold_and_capability_round_trips():
    req = sm.decode_threshold_request(sm.encode_threshold_request(sm.ThresholdRequest(6, 2)))
    assert (req.axis, req.kind) == (6, 2)
    assert sm.encode_threshold_request(sm.ThresholdRequest(6, 2)) == struct.pack(">IIII", 3, 3,
                                                                                 6, 2)
    rep = sm.ThresholdReply(3, 1, 1500, 5, [float(i) for i in range(20)],
                            [float(2 * i) for i in range(20)])
    data = sm.encode_threshold_reply(rep)
    assert data[:24] == struct.pack(">IIIIII", 3, 3, 3, 1, 1500, 5)
    assert struct.unpack(">f", data[24 + 4 * 19: 24 + 4 * 20])[0] == 19.0
    assert sm.decode_threshold_reply(data) == rep
    cap = sm.Capability(sm.CAPABILITY_GET, 3, 1, 8, 0, 3, 0)
    data = sm.encode_capability(cap)
    assert data == struct.pack(">7I", 7, 3, 1, 8, 0, 3, 0)
    assert sm.decode_capability(data) == cap


@pytest.mark.parametrize(("data", "cause"), [
    (b"\x00\x00", "length"),                                               # not even a header
    (sm.encode_status(_status())[:-1], "length"),                          # truncated
    (sm.encode_status(_status()) + b"\0", "length"),                       # trailing byte
    (struct.pack(">II", 999, 3) + bytes(380), "type"),                     # unknown type
    (struct.pack(">II", 202, 2) + sm.encode_status(_status())[8:], "version"),
    (sm.encode_status(_status(joints_deg=[math.nan] * 6)), "non_finite"),
    (sm.encode_status(_status(safety_scale=1.5)), "field"),
])
def test_malformed_status_is_refused_and_counted(data, cause):
    counter = sm.PacketCounter()
    assert counter.decode(sm.decode_status, data) is None
    assert counter.counts == {cause: 1} and counter.refused == 1 and counter.last_reason


def test_malformed_replies_and_commands_are_refused():
    counter = sm.PacketCounter()
    assert counter.decode(sm.decode_threshold_reply, bytes(183)) is None
    assert counter.decode(sm.decode_threshold_reply, struct.pack(">6I", 3, 3, 10, 0, 0, 5)
                          + bytes(160)) is None                            # axis 10
    assert counter.decode(sm.decode_capability, bytes(27)) is None
    cmd = bytearray(sm.encode_command(sm.Command(1, [0.0] * 6)))
    cmd[12] = 7                                                             # is_last = 7
    assert counter.decode(sm.decode_command, bytes(cmd)) is None
    assert counter.decode(sm.decode_start_stop, struct.pack(">II", 5, 3)) is None
    assert counter.counts == {"length": 2, "field": 2, "type": 1}
