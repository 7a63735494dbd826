"""FANUC Stream Motion (controller option J519) packets: encoding and checked decoding.

The protocol layer of ``cowlift fanuc-bridge`` and ``cowlift fake-fanuc`` (REFERENCE.md §7;
field order as in FANUC's public driver and the J519 Wireshark dissector; this code is the
project's own). UDP, one packet per datagram, every field **big-endian**, packed (``struct``
format ``>``). Angles in degrees, positions in mm, times in ms, as on the wire.

Version 3 (and the version-4 status), device → controller:

=========================  ====  =====  ==================================================
packet                     type  bytes  fields after ``u32 type, u32 version``
=========================  ====  =====  ==================================================
Start                       200      8  —
Stop                          2      8  —
Command                     201    344  u32 sequence_no, u8 is_last_command, u8 do_motn_ctrl,
                                        u16 data style (**0xFFFF** = joints; 0 would make the
                                        controller read XYZWPR), f64 command_pos[9] (deg),
                                        u8 io_command[256]
Threshold request             3     16  u32 axis_number (1–9), u32 threshold_type
                                        (0 velocity °/s, 1 acceleration °/s², 2 jerk °/s³)
Get / set capability        7/8     28  u32 id, u32 sampling_rate (ms), u32 start_move,
                                        u32 available_version, u32 rob_status_use_tcp
=========================  ====  =====  ==================================================

controller → device:

=========================  ====  =====  ==================================================
Status                      202    388  u32 sequence_no, u8 status, u8 robot_status,
                                        u8 contact_stop_status, u8 unused, u32 time_stamp
                                        (ms), f32 position[9] (faceplate X, Y, Z mm, W, P, R
                                        deg), f32 joint_angle[9] (deg), f32 current[9] (A),
                                        f32 safety_scale (0–1), u8 io_status[256]
Status v4                   204    416  as 202, with f32 force_x, y, z (N), moment_x, y, z
                                        (N·m) and u32 fs_type after safety_scale
Threshold reply               3    184  u32 axis_number, u32 threshold_type,
                                        u32 max_cartesian_speed (mm/s), u32 interval,
                                        f32 no_payload[20], f32 full_payload[20] (one limit
                                        per velocity bin of ``interval`` % of the maximum)
Capability reply            7/8     28  as the request, filled in by the controller
=========================  ====  =====  ==================================================

Version 1 (older controllers): Start type 0 (8 B, version 1); Command type 1, 64 B: u32
sequence_no, u8 last_data, u8 read_io_type, u16 read_io_index, u16 read_io_mask, u8 data_style
(1 = joints), u8 write_io_type, u16 write_io_index, u16 write_io_mask, u16 write_io_value, u16
unused, f32 joints[9] (deg); Status type 0, 132 B: u32 sequence_no, u8 status, u8 read_io_type,
u16 read_io_index, u16 read_io_mask, u16 read_io_value, u32 time_stamp, f32 position[9], f32
joint_angle[9], f32 current[9].

Status bits (``status``): 0 ready for commands, 1 command received, 2 SYSRDY, 3 in motion;
``robot_status``: 0 in error, 1 TP enabled, 2 E-stopped; ``contact_stop_status``: 0 none,
1 SAFE, 2 STOP, 3 DSBL, 4 ESCP.

Decoding never trusts the wire: a datagram of the wrong length, an unknown type, a version
that does not match its type, non-finite numbers or a wrong data-style field raise
:class:`PacketError`; :class:`PacketCounter` counts such refusals by cause.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

from cowlift_drake.errors import CowliftError

__all__ = [
    "AXES",
    "CAPABILITY_GET",
    "CAPABILITY_SET",
    "COMMAND",
    "COMMAND_V1",
    "JOINT_DATA",
    "START",
    "START_V1",
    "STATUS",
    "STATUS_V1",
    "STATUS_V4",
    "STOP",
    "THRESHOLD",
    "Capability",
    "Command",
    "PacketCounter",
    "PacketError",
    "Status",
    "ThresholdReply",
    "ThresholdRequest",
    "decode_capability",
    "decode_command",
    "decode_start_stop",
    "decode_status",
    "decode_threshold_reply",
    "decode_threshold_request",
    "encode_capability",
    "encode_command",
    "encode_start",
    "encode_status",
    "encode_stop",
    "encode_threshold_reply",
    "encode_threshold_request",
]

AXES = 9
IO_BYTES = 256
START, STOP, THRESHOLD, CAPABILITY_GET, CAPABILITY_SET = 200, 2, 3, 7, 8
COMMAND, STATUS, STATUS_V4 = 201, 202, 204
START_V1, COMMAND_V1, STATUS_V1 = 0, 1, 0
#: The version-3 command's data-style field for joint data.
JOINT_DATA = 0xFFFF
#: Version-1 data style for joint data.
JOINT_DATA_V1 = 1
#: Threshold types.
VELOCITY, ACCELERATION, JERK = 0, 1, 2
BINS = 20

_HEADER = struct.Struct(">II")
_COMMAND = struct.Struct(f">IIIBBH{AXES}d{IO_BYTES}s")
_COMMAND_V1 = struct.Struct(f">IIIBBHHBBHHHH{AXES}f")
_STATUS = struct.Struct(f">IIIBBBBI{AXES}f{AXES}f{AXES}ff{IO_BYTES}s")
_STATUS_V4 = struct.Struct(f">IIIBBBBI{AXES}f{AXES}f{AXES}ff6fI{IO_BYTES}s")
_STATUS_V1 = struct.Struct(f">IIIBBHHHI{AXES}f{AXES}f{AXES}f")
_THRESHOLD_REQ = struct.Struct(">IIII")
_THRESHOLD_REPLY = struct.Struct(f">IIIIII{BINS}f{BINS}f")
_CAPABILITY = struct.Struct(">IIIIIII")

SIZES = {"start": 8, "stop": 8, "command": _COMMAND.size, "status": _STATUS.size,
         "status_v4": _STATUS_V4.size, "threshold_request": _THRESHOLD_REQ.size,
         "threshold_reply": _THRESHOLD_REPLY.size, "capability": _CAPABILITY.size,
         "command_v1": _COMMAND_V1.size, "status_v1": _STATUS_V1.size}
assert SIZES["command"] == 344 and SIZES["status"] == 388 and SIZES["status_v4"] == 416
assert SIZES["threshold_reply"] == 184 and SIZES["capability"] == 28
assert SIZES["command_v1"] == 64 and SIZES["status_v1"] == 132


class PacketError(CowliftError):
    """A datagram that is not a well-formed packet of the expected kind; ``cause`` is a short
    key (``length``, ``type``, ``version``, ``non_finite``, ``data_style``, ``field``)."""

    def __init__(self, cause: str, detail: str):
        super().__init__(detail)
        self.cause = cause


def _header(data: bytes) -> tuple[int, int]:
    if len(data) < _HEADER.size:
        raise PacketError("length", f"a {len(data)}-byte datagram is shorter than a header (8 B)")
    return _HEADER.unpack_from(data)


def _expect_length(data: bytes, size: int, what: str) -> None:
    if len(data) != size:
        raise PacketError("length", f"{what}: {len(data)} B, expected {size} B")


def _finite(values, what: str) -> tuple[float, ...]:
    values = tuple(float(v) for v in values)
    if not all(math.isfinite(v) for v in values):
        raise PacketError("non_finite", f"{what} has non-finite values")
    return values


def _pad(values, n: int = AXES) -> list[float]:
    values = [float(v) for v in values][:n]
    return values + [0.0] * (n - len(values))


# ---- start / stop ----------------------------------------------------------------------------
def encode_start(version: int = 3) -> bytes:
    """Start (status output start): type 200 with version 3, type 0 with version 1."""
    return _HEADER.pack(START if version >= 3 else START_V1, version)


def encode_stop(version: int = 3) -> bytes:
    """Stop (status output stop): type 2."""
    return _HEADER.pack(STOP, version)


def decode_start_stop(data: bytes) -> tuple[str, int]:
    """``("start" | "stop", version)`` of an 8-byte Start/Stop packet."""
    _expect_length(data, 8, "start/stop packet")
    kind, version = _HEADER.unpack(data)
    if kind == STOP:
        return "stop", version
    if (kind == START and version >= 3) or (kind == START_V1 and version == 1):
        return "start", version
    raise PacketError("type", f"8-byte packet of type {kind} version {version} is neither a "
                      "Start nor a Stop")


# ---- command ---------------------------------------------------------------------------------
@dataclass
class Command:
    """A motion command (device → controller). ``joints_deg``: 9 values, degrees (unused axes
    0). ``data_style`` is the v3 u16 field (0xFFFF for joints) or the v1 byte (1)."""

    sequence_no: int
    joints_deg: list[float]
    is_last: bool = False
    do_motion: bool = True
    version: int = 3
    data_style: int = JOINT_DATA
    io: bytes = bytes(IO_BYTES)


def encode_command(cmd: Command) -> bytes:
    """A Command packet: 344 B (v3, f64 joints) or 64 B (v1, f32 joints)."""
    joints = _pad(cmd.joints_deg)
    if cmd.version >= 3:
        return _COMMAND.pack(COMMAND, cmd.version, cmd.sequence_no & 0xFFFFFFFF,
                             int(cmd.is_last), int(cmd.do_motion), cmd.data_style & 0xFFFF,
                             *joints, bytes(cmd.io).ljust(IO_BYTES, b"\0")[:IO_BYTES])
    return _COMMAND_V1.pack(COMMAND_V1, cmd.version, cmd.sequence_no & 0xFFFFFFFF,
                            int(cmd.is_last), 0, 0, 0, cmd.data_style & 0xFF, 0, 0, 0, 0, 0,
                            *joints)


def decode_command(data: bytes) -> Command:
    """A Command packet (for the controller's side, :mod:`.fake_fanuc`). The data-style field
    is returned as sent (the caller decides what a wrong one does); ``is_last`` and
    ``do_motn_ctrl`` must be 0 or 1."""
    kind, version = _header(data)
    if kind == COMMAND:
        if version < 3:
            raise PacketError("version", f"command type 201 with version {version}")
        _expect_length(data, _COMMAND.size, "command v3")
        f = _COMMAND.unpack(data)
        seq, last, motion, style = f[2], f[3], f[4], f[5]
        joints, io = f[6:6 + AXES], f[6 + AXES]
    elif kind == COMMAND_V1:
        if version != 1:
            raise PacketError("version", f"command type 1 with version {version}")
        _expect_length(data, _COMMAND_V1.size, "command v1")
        f = _COMMAND_V1.unpack(data)
        seq, last, motion, style = f[2], f[3], 1, f[7]
        joints, io = f[13:13 + AXES], bytes(IO_BYTES)
    else:
        raise PacketError("type", f"packet type {kind} is not a command")
    if last not in (0, 1) or motion not in (0, 1):
        raise PacketError("field", f"command flags {last}/{motion}: expected 0 or 1")
    return Command(seq, list(_finite(joints, "command_pos")), bool(last), bool(motion),
                   version, style, io)


# ---- status ----------------------------------------------------------------------------------
@dataclass
class Status:
    """A status packet (controller → device), one per control period.

    ``position``: faceplate X, Y, Z (mm), W, P, R (deg) then 3 extended axes; ``joints_deg``:
    joint angles (deg); ``current`` (A); ``force`` = (fx, fy, fz N, mx, my, mz N·m) and
    ``fs_type`` only in the version-4 packet (type 204), else ``None``.
    """

    sequence_no: int
    status: int = 0
    robot_status: int = 0
    contact_stop: int = 0
    time_stamp_ms: int = 0
    position: list[float] = field(default_factory=lambda: [0.0] * AXES)
    joints_deg: list[float] = field(default_factory=lambda: [0.0] * AXES)
    current: list[float] = field(default_factory=lambda: [0.0] * AXES)
    safety_scale: float = 1.0
    force: list[float] | None = None
    fs_type: int | None = None
    version: int = 3
    io: bytes = bytes(IO_BYTES)

    @property
    def ready(self) -> bool:
        return bool(self.status & 1)

    @property
    def command_received(self) -> bool:
        return bool(self.status & 2)

    @property
    def sysrdy(self) -> bool:
        return bool(self.status & 4)

    @property
    def in_motion(self) -> bool:
        return bool(self.status & 8)

    @property
    def in_error(self) -> bool:
        return bool(self.robot_status & 1)

    @property
    def tp_enabled(self) -> bool:
        return bool(self.robot_status & 2)

    @property
    def e_stopped(self) -> bool:
        return bool(self.robot_status & 4)


def encode_status(st: Status) -> bytes:
    """A Status packet: 388 B (type 202), 416 B (type 204, when ``force`` is given) or
    132 B (version 1, type 0)."""
    pos, joints, cur = _pad(st.position), _pad(st.joints_deg), _pad(st.current)
    seq = st.sequence_no & 0xFFFFFFFF
    if st.version < 3:
        return _STATUS_V1.pack(STATUS_V1, st.version, seq, st.status, 0, 0, 0, 0,
                               st.time_stamp_ms & 0xFFFFFFFF, *pos, *joints, *cur)
    io = bytes(st.io).ljust(IO_BYTES, b"\0")[:IO_BYTES]
    head = (seq, st.status, st.robot_status, st.contact_stop, 0, st.time_stamp_ms & 0xFFFFFFFF,
            *pos, *joints, *cur, float(st.safety_scale))
    if st.force is not None:
        fs = 0 if st.fs_type is None else st.fs_type
        return _STATUS_V4.pack(STATUS_V4, st.version, *head, *_pad(st.force, 6), fs, io)
    return _STATUS.pack(STATUS, st.version, *head, io)


def decode_status(data: bytes) -> Status:
    """A Status packet of any version (refused with :class:`PacketError` if malformed)."""
    kind, version = _header(data)
    if kind == STATUS_V1 and version == 1:
        _expect_length(data, _STATUS_V1.size, "status v1")
        f = _STATUS_V1.unpack(data)
        pos, joints, cur = f[9:18], f[18:27], f[27:36]
        return Status(f[2], f[3], 0, 0, f[8], list(_finite(pos, "position")),
                      list(_finite(joints, "joint_angle")), list(_finite(cur, "current")),
                      1.0, version=version)
    if kind not in (STATUS, STATUS_V4):
        raise PacketError("type", f"packet type {kind} (version {version}) is not a status")
    if version < 3:
        raise PacketError("version", f"status type {kind} with version {version}")
    size = _STATUS.size if kind == STATUS else _STATUS_V4.size
    _expect_length(data, size, f"status type {kind}")
    f = (_STATUS if kind == STATUS else _STATUS_V4).unpack(data)
    pos, joints, cur = f[8:17], f[17:26], f[26:35]
    scale = _finite([f[35]], "safety_scale")[0]
    st = Status(f[2], f[3], f[4], f[5], f[7], list(_finite(pos, "position")),
                list(_finite(joints, "joint_angle")), list(_finite(cur, "current")), scale,
                version=version, io=f[-1])
    if kind == STATUS_V4:
        st.force = list(_finite(f[36:42], "force"))
        st.fs_type = f[42]
    if not (0.0 <= scale <= 1.0):
        raise PacketError("field", f"safety_scale {scale} is outside [0, 1]")
    return st


# ---- thresholds ------------------------------------------------------------------------------
@dataclass
class ThresholdRequest:
    """Ask for one axis's limit table: ``axis`` 1–9, ``kind`` 0 velocity, 1 acceleration, 2 jerk."""

    axis: int
    kind: int
    version: int = 3


@dataclass
class ThresholdReply:
    """One axis's limit table (°/s, °/s² or °/s³), one value per velocity bin of ``interval``
    % of the axis's maximum speed, without and with the full payload."""

    axis: int
    kind: int
    max_cartesian_speed: int
    interval: int
    no_payload: list[float]
    full_payload: list[float]
    version: int = 3


def _check_threshold_fields(axis: int, kind: int) -> None:
    if not (1 <= axis <= AXES) or kind not in (VELOCITY, ACCELERATION, JERK):
        raise PacketError("field", f"threshold axis {axis} / type {kind}: expected 1–9 / 0–2")


def encode_threshold_request(req: ThresholdRequest) -> bytes:
    return _THRESHOLD_REQ.pack(THRESHOLD, req.version, req.axis, req.kind)


def decode_threshold_request(data: bytes) -> ThresholdRequest:
    _expect_length(data, _THRESHOLD_REQ.size, "threshold request")
    kind, version, axis, ttype = _THRESHOLD_REQ.unpack(data)
    if kind != THRESHOLD:
        raise PacketError("type", f"packet type {kind} is not a threshold request")
    _check_threshold_fields(axis, ttype)
    return ThresholdRequest(axis, ttype, version)


def encode_threshold_reply(rep: ThresholdReply) -> bytes:
    return _THRESHOLD_REPLY.pack(THRESHOLD, rep.version, rep.axis, rep.kind,
                                 rep.max_cartesian_speed, rep.interval,
                                 *_pad(rep.no_payload, BINS), *_pad(rep.full_payload, BINS))


def decode_threshold_reply(data: bytes) -> ThresholdReply:
    _expect_length(data, _THRESHOLD_REPLY.size, "threshold reply")
    f = _THRESHOLD_REPLY.unpack(data)
    if f[0] != THRESHOLD:
        raise PacketError("type", f"packet type {f[0]} is not a threshold reply")
    _check_threshold_fields(f[2], f[3])
    no_load = list(_finite(f[6:6 + BINS], "no_payload"))
    full = list(_finite(f[6 + BINS:6 + 2 * BINS], "full_payload"))
    return ThresholdReply(f[2], f[3], f[4], f[5], no_load, full, f[1])


# ---- capability ------------------------------------------------------------------------------
@dataclass
class Capability:
    """Get (7) / set (8) controller capability, request or reply: ``sampling_rate_ms`` the
    Stream Motion period (read only), ``start_move`` (0–9, commands buffered before motion),
    ``available_version`` (read only), ``rob_status_use_tcp`` (0 faceplate, 1 TCP pose)."""

    kind: int = CAPABILITY_GET
    version: int = 3
    id: int = 1
    sampling_rate_ms: int = 0
    start_move: int = 0
    available_version: int = 0
    rob_status_use_tcp: int = 0


def encode_capability(cap: Capability) -> bytes:
    return _CAPABILITY.pack(cap.kind, cap.version, cap.id, cap.sampling_rate_ms,
                            cap.start_move, cap.available_version, cap.rob_status_use_tcp)


def decode_capability(data: bytes) -> Capability:
    _expect_length(data, _CAPABILITY.size, "capability packet")
    f = _CAPABILITY.unpack(data)
    if f[0] not in (CAPABILITY_GET, CAPABILITY_SET):
        raise PacketError("type", f"packet type {f[0]} is not a capability packet")
    if f[6] not in (0, 1):
        raise PacketError("field", f"rob_status_use_tcp {f[6]}: expected 0 or 1")
    return Capability(*f)


def packet_type(data: bytes) -> int:
    """The type field of a datagram (``PacketError`` if shorter than a header)."""
    return _header(data)[0]


class PacketCounter:
    """Counts refused datagrams by cause (``counts``) and keeps the last reason; use
    :meth:`decode` to decode-or-refuse in one call."""

    def __init__(self):
        self.counts: dict[str, int] = {}
        self.last_reason = ""

    @property
    def refused(self) -> int:
        return sum(self.counts.values())

    def refuse(self, exc: PacketError) -> None:
        self.counts[exc.cause] = self.counts.get(exc.cause, 0) + 1
        self.last_reason = str(exc)

    def decode(self, decoder, data: bytes):
        """``decoder(data)``, or ``None`` (counted) if the packet is refused."""
        try:
            return decoder(data)
        except PacketError as exc:
            self.refuse(exc)
            return None
