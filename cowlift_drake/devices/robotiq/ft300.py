"""The Robotiq FT 300's serial protocol: registers, the 16-byte stream frame and its parser.

Facts (REFERENCE.md §7: ros-industrial/robotiq ``robotiq_ft_sensor``, the FT 300 manual):

- RS-485 through a USB adapter, 19200 bit/s 8N1, Modbus RTU slave 9 (:mod:`.modbus_rtu`).
- Holding registers: 180–182 Fx, Fy, Fz (int16, value/100 N), 183–185 Mx, My, Mz (int16,
  value/1000 N·m), 500–502 the firmware version, 510–513 the serial number
  (:func:`decode_firmware`, :func:`decode_serial`); writing 0x0200 to register 410 starts the
  stream.
- Stream mode (not Modbus): 100 frames per second of 16 bytes each::

      0x20 0x4E | Fx Fy Fz Mx My Mz (int16, little endian) | CRC-16/Modbus (low byte first)

  with ``F = count / 100`` N, ``M = count / 1000`` N·m and the CRC (init 0xFFFF, reflected poly
  0xA001) over the first 14 bytes. A burst of about 50 0xFF bytes stops the stream; the sensor
  then answers Modbus again once the line is silent.

:class:`StreamParser` takes whatever a serial read returned (a partial frame, several frames,
garbage) and returns **every** valid frame in it, in order; frames split over reads are
completed by the next read. It resynchronizes on the next ``0x20 0x4E`` header after a bad byte
or a CRC error and counts what it saw (:class:`ParserCounts`).

A count with ``|count| ≥ 32767`` (:data:`SATURATION_COUNT`: 32767, −32767 or −32768) is
*saturated*: the physical value is at or beyond ±327.67 N / ±32.767 N·m, beyond the sensor's
rated ±300 N / ±30 N·m. REFERENCE.md §7: treat ``|raw| ≥ 32767`` as the range limit on either
side, since which negative value the sensor sends at its limit is not documented (−32767, the
mirror of 32767, or int16's −32768). Such a frame is still passed on (the controller's range
check, ``hardware.ft_force_range_N``, flags it) and counted.
"""

from __future__ import annotations

import struct
from dataclasses import asdict, dataclass

import numpy as np

from cowlift_drake.devices.robotiq.modbus_rtu import crc16_modbus

__all__ = [
    "FIRMWARE_REGISTER",
    "FIRMWARE_REGISTERS",
    "FORCE_SCALE",
    "FRAME_HEADER",
    "FRAME_LENGTH",
    "FRAME_PERIOD_S",
    "INT16_MAX",
    "INT16_MIN",
    "SATURATION_COUNT",
    "SERIAL_REGISTER",
    "SERIAL_REGISTERS",
    "STREAM_REGISTER",
    "STREAM_START_VALUE",
    "TORQUE_SCALE",
    "WRENCH_REGISTER",
    "Frame",
    "ParserCounts",
    "StreamParser",
    "counts_to_wrench",
    "decode_firmware",
    "decode_serial",
    "encode_frame",
    "mounting_rotation",
    "wrench_to_counts",
]

#: The first register of Fx, Fy, Fz, Mx, My, Mz (six int16 registers).
WRENCH_REGISTER = 180
#: Firmware version: registers 500–502 (three characters, then three numbers).
FIRMWARE_REGISTER, FIRMWARE_REGISTERS = 500, 3
#: Serial number: registers 510–513 (three characters, then a 32-bit number).
SERIAL_REGISTER, SERIAL_REGISTERS = 510, 4
#: Writing :data:`STREAM_START_VALUE` here starts the stream.
STREAM_REGISTER, STREAM_START_VALUE = 410, 0x0200

FRAME_HEADER = b"\x20\x4e"
FRAME_LENGTH = 16
#: The stream's frame period (s): 100 Hz.
FRAME_PERIOD_S = 0.01
#: Counts per newton and per newton-metre.
FORCE_SCALE, TORQUE_SCALE = 100.0, 1000.0
INT16_MIN, INT16_MAX = -32768, 32767
#: A count this large in magnitude is the sensor's range limit (either sign; module docstring).
SATURATION_COUNT = 32767

_BODY = struct.Struct("<2s6h")
_FRAME = struct.Struct("<2s6hH")


def wrench_to_counts(force_N, torque_Nm) -> tuple[int, ...]:
    """``(Fx, Fy, Fz, Mx, My, Mz)`` counts (rounded, clipped to int16) of a force (N) and a
    torque (N·m) in the sensor's frame."""
    values = np.concatenate([np.asarray(force_N, float) * FORCE_SCALE,
                             np.asarray(torque_Nm, float) * TORQUE_SCALE])
    values = np.clip(np.rint(np.nan_to_num(values)), INT16_MIN, INT16_MAX)
    return tuple(int(v) for v in values)


def counts_to_wrench(counts) -> np.ndarray:
    """``[τ; f]`` (N·m, N; the project's wrench order) of ``(Fx, Fy, Fz, Mx, My, Mz)`` counts."""
    c = np.asarray(counts, dtype=float)
    return np.concatenate([c[3:] / TORQUE_SCALE, c[:3] / FORCE_SCALE])


def mounting_rotation(rpy_deg) -> np.ndarray:
    """``R = Rz(yaw) · Ry(pitch) · Rx(roll)`` (3×3) of roll, pitch, yaw in degrees about the
    fixed x, y, z axes (Drake's ``RollPitchYaw`` convention): a vector ``v_S`` of the physical
    sensor's frame is ``R · v_S`` in the model's sensor frame."""
    r, p, y = np.radians(np.asarray(rpy_deg, dtype=float).reshape(3))
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def encode_frame(counts) -> bytes:
    """The 16-byte stream frame of six int16 counts (header, little-endian values, CRC)."""
    body = _BODY.pack(FRAME_HEADER, *(int(c) for c in counts))
    return body + struct.pack("<H", crc16_modbus(body))


def _char(byte: int) -> str:
    """One byte as C's ``%c`` prints it when it is printable ASCII, else ``\\xNN``."""
    return chr(byte) if 32 <= byte < 127 else f"\\x{byte:02x}"


def _bytes_of(registers: list[int], n: int, what: str) -> list[int]:
    """The bytes of ``n`` 16-bit registers, each high byte first."""
    if len(registers) != n:
        raise ValueError(f"{what}: expected {n} registers, got {len(registers)}")
    return [b for r in registers for b in (int(r) >> 8 & 0xFF, int(r) & 0xFF)]


def decode_firmware(registers: list[int]) -> str:
    """The firmware version of registers 500–502, as the maker's driver prints it: three
    characters, a dash, three numbers (``FTS-3.0.2``).

    Source (REFERENCE.md §7; ros-industrial/robotiq ``robotiq_ft_sensor/src/rq_sensor_com.cpp``):
    its Modbus read builds each register from the reply's two data bytes, the first one as the
    high byte (Modbus's big-endian register order), and ``rq_sensor_com_read_info_high_lvl``
    prints ``%c%c%c-%hhu.%hhu.%hhu`` of, in order, the high and low byte of 500, the high and
    low byte of 501 and the high and low byte of 502. So the six bytes as they come on the wire
    are ``'F' 'T' 'S' 3 0 2`` for ``FTS-3.0.2``. A character that is not printable ASCII is
    shown as ``\\xNN`` (the C driver would print the raw byte; a NUL would cut its string).
    """
    b = _bytes_of(registers, FIRMWARE_REGISTERS, "firmware (500–502)")
    return f"{_char(b[0])}{_char(b[1])}{_char(b[2])}-{b[3]}.{b[4]}.{b[5]}"


def decode_serial(registers: list[int]) -> str:
    """The serial number of registers 510–513, as the maker's driver prints it: three
    characters, a dash, the number with at least four digits (``DBL-4242``); ``UNKNOWN`` when
    the number is 0.

    Source (REFERENCE.md §7; ros-industrial/robotiq ``rq_sensor_com.cpp``,
    ``rq_sensor_com_read_info_high_lvl``): the characters are the high and low byte of 510 and
    the high byte of 511 (the low byte of 511 is not used); the number is 512 as its low 16 bits
    and 513 as its high 16 bits (``n = r513 · 65536 + r512``), printed ``%.4lu`` (zero-padded to
    four digits). Registers are big endian (high byte first on the wire), as for
    :func:`decode_firmware`. A character that is not printable ASCII is shown as ``\\xNN``.
    """
    b = _bytes_of(registers, SERIAL_REGISTERS, "serial number (510–513)")
    number = (int(registers[3]) & 0xFFFF) << 16 | (int(registers[2]) & 0xFFFF)
    if number == 0:
        return "UNKNOWN"
    return f"{_char(b[0])}{_char(b[1])}{_char(b[2])}-{number:04d}"


@dataclass(frozen=True)
class Frame:
    """One valid stream frame: its int16 ``counts`` (Fx, Fy, Fz, Mx, My, Mz), whether one is
    at the range limit (``|count| ≥ 32767``), and ``lost_before``: the frames presumably lost
    just before it (the bytes skipped since the previous valid frame, in frames, rounded: a
    corrupted frame is one, a few noise bytes none)."""

    counts: tuple[int, int, int, int, int, int]
    saturated: bool
    lost_before: int = 0

    @property
    def wrench(self) -> np.ndarray:
        """``[τ; f]`` (N·m, N) in the sensor's frame."""
        return counts_to_wrench(self.counts)


@dataclass
class ParserCounts:
    """What a :class:`StreamParser` saw.

    - ``frames``: valid frames returned; ``bytes``: bytes fed.
    - ``crc_errors``: 16 bytes starting with the header whose CRC did not match (a corrupted
      frame, or a header pattern inside garbage).
    - ``resyncs``: times the parser lost the frame boundary and skipped bytes to the next header
      (after garbage, a CRC error, or the first bytes of a stream joined mid-frame);
      ``skipped_bytes``: the bytes it dropped doing so.
    - ``saturated``: valid frames with a count at the range limit (``|count| ≥ 32767``).
    """

    frames: int = 0
    bytes: int = 0
    crc_errors: int = 0
    resyncs: int = 0
    skipped_bytes: int = 0
    saturated: int = 0

    def as_dict(self) -> dict:
        return asdict(self)


class StreamParser:
    """Incremental parser of the FT 300's frame stream (module docstring).

    :meth:`feed` returns the list of every valid frame completed by the bytes given; incomplete
    trailing bytes wait for the next call. Cost: one ``bytes.find`` per resync and one CRC per
    frame candidate (~16 table look-ups).
    """

    def __init__(self):
        self.counts = ParserCounts()
        self._buf = bytearray()
        self._in_sync = True
        self._skipped_since = 0

    def reset(self) -> None:
        """Drop buffered bytes (e.g. after the stream was restarted); counts are kept."""
        self._buf.clear()
        self._in_sync = True
        self._skipped_since = 0

    def _skip(self, n: int) -> None:
        if n <= 0:
            return
        if self._in_sync:
            self.counts.resyncs += 1
            self._in_sync = False
        self.counts.skipped_bytes += n
        self._skipped_since += n
        del self._buf[:n]

    def feed(self, data: bytes) -> list[Frame]:
        """Parse ``data`` (appended to what is buffered); return the valid frames completed."""
        c = self.counts
        c.bytes += len(data)
        buf = self._buf
        buf += data
        out: list[Frame] = []
        while True:
            if len(buf) < 2:
                if len(buf) == 1 and buf[0] != FRAME_HEADER[0]:
                    self._skip(1)
                break
            if buf[0] != FRAME_HEADER[0] or buf[1] != FRAME_HEADER[1]:
                at = buf.find(FRAME_HEADER, 1)
                if at < 0:   # keep a trailing 0x20 that may start the next header
                    self._skip(len(buf) - (1 if buf[-1] == FRAME_HEADER[0] else 0))
                    break
                self._skip(at)
                continue
            if len(buf) < FRAME_LENGTH:
                break
            fields = _FRAME.unpack_from(buf, 0)
            if crc16_modbus(bytes(buf[:14])) != fields[7]:
                c.crc_errors += 1
                self._skip(1)
                continue
            counts = fields[1:7]
            saturated = any(v >= SATURATION_COUNT or v <= -SATURATION_COUNT
                            for v in counts)
            if saturated:
                c.saturated += 1
            del buf[:FRAME_LENGTH]
            self._in_sync = True
            c.frames += 1
            lost = (self._skipped_since + FRAME_LENGTH // 2) // FRAME_LENGTH
            self._skipped_since = 0
            out.append(Frame(counts, saturated, lost))
        return out
