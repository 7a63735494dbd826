"""Modbus RTU framing (the FT 300's and the 2F-140's serial protocol): CRC-16/Modbus and the two
function codes a Robotiq device needs.

An RTU frame is ``address (1 B) · function code (1 B) · data · CRC (2 B, low byte first)``,
sent as one burst; the silence of 3.5 characters between frames delimits them on the wire, so a
reader that knows the request it sent also knows the reply's length:

=====================================  =============================================================
FC03 read holding registers, request   ``addr 03 · start (u16 BE) · count (u16 BE)``
FC03 reply                             ``addr 03 · byte count = 2·count · registers (u16 BE each)``
FC16 write multiple registers, request ``addr 10 · start · count · byte count · values (u16 BE)``
FC16 reply                             ``addr 10 · start · count``
exception reply                        ``addr (0x80 | fc) · exception code``
=====================================  =============================================================

CRC-16/Modbus: reflected polynomial 0xA001 (0x8005 reversed), initial value 0xFFFF, no final
XOR; the check value of ``b"123456789"`` is 0x4B37.

The framing is this module's own rather than ``pymodbus``'s client: the FT 300 switches the same
port from Modbus to a raw frame stream (not Modbus) after the start-stream write, and the
bridge must own the byte stream across that switch.
"""

from __future__ import annotations

import struct

__all__ = [
    "FC_READ_HOLDING",
    "FC_WRITE_MULTIPLE",
    "ModbusError",
    "crc16_modbus",
    "exception_reply",
    "parse_read_reply",
    "parse_request",
    "parse_write_reply",
    "read_reply",
    "read_request",
    "reply_length",
    "with_crc",
    "write_reply",
    "write_request",
]

FC_READ_HOLDING = 0x03
FC_WRITE_MULTIPLE = 0x10


class ModbusError(OSError):
    """A malformed, mismatched or exception reply (an ``OSError``: a fault of the link or the
    device, handled like a read error)."""


def _table() -> tuple[int, ...]:
    out = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
        out.append(crc)
    return tuple(out)


_TABLE = _table()


def crc16_modbus(data: bytes) -> int:
    """CRC-16/Modbus of ``data`` (init 0xFFFF, reflected poly 0xA001, no final XOR)."""
    crc = 0xFFFF
    for b in data:
        crc = (crc >> 8) ^ _TABLE[(crc ^ b) & 0xFF]
    return crc


def with_crc(body: bytes) -> bytes:
    """``body`` followed by its CRC, low byte first."""
    return body + struct.pack("<H", crc16_modbus(body))


def read_request(slave: int, start: int, count: int) -> bytes:
    """FC03 request for ``count`` registers from ``start``."""
    return with_crc(struct.pack(">BBHH", slave, FC_READ_HOLDING, start, count))


def write_request(slave: int, start: int, values: list[int]) -> bytes:
    """FC16 request writing ``values`` (u16 each) from ``start``."""
    body = struct.pack(">BBHHB", slave, FC_WRITE_MULTIPLE, start, len(values), 2 * len(values))
    return with_crc(body + struct.pack(f">{len(values)}H", *values))


def read_reply(slave: int, registers: list[int]) -> bytes:
    """FC03 reply carrying ``registers``."""
    body = struct.pack(">BBB", slave, FC_READ_HOLDING, 2 * len(registers))
    return with_crc(body + struct.pack(f">{len(registers)}H", *registers))


def write_reply(slave: int, start: int, count: int) -> bytes:
    """FC16 reply (echo of start and count)."""
    return with_crc(struct.pack(">BBHH", slave, FC_WRITE_MULTIPLE, start, count))


def exception_reply(slave: int, function: int, code: int) -> bytes:
    """An exception reply (code 2: illegal data address, 3: illegal data value)."""
    return with_crc(struct.pack(">BBB", slave, 0x80 | function, code))


def reply_length(function: int, count: int) -> int:
    """Bytes of the normal reply to an FC03 (``count`` registers) or FC16 request."""
    return 5 + 2 * count if function == FC_READ_HOLDING else 8


def _check(frame: bytes, slave: int, function: int) -> None:
    if len(frame) < 5:
        raise ModbusError(f"Modbus reply too short ({len(frame)} bytes)")
    if crc16_modbus(frame[:-2]) != struct.unpack("<H", frame[-2:])[0]:
        raise ModbusError(f"Modbus reply with a bad CRC: {frame.hex(' ')}")
    if frame[0] != slave:
        raise ModbusError(f"Modbus reply from slave {frame[0]}, expected {slave}")
    if frame[1] == 0x80 | function:
        raise ModbusError(f"Modbus exception {frame[2]} to function {function}")
    if frame[1] != function:
        raise ModbusError(f"Modbus reply to function {frame[1]}, expected {function}")


def parse_read_reply(frame: bytes, slave: int, count: int) -> list[int]:
    """The registers of an FC03 reply (checked: CRC, slave, function, length)."""
    _check(frame, slave, FC_READ_HOLDING)
    if frame[2] != 2 * count or len(frame) != 5 + 2 * count:
        raise ModbusError(f"FC03 reply with {frame[2]} data bytes, expected {2 * count}")
    return list(struct.unpack(f">{count}H", frame[3:3 + 2 * count]))


def parse_write_reply(frame: bytes, slave: int, start: int, count: int) -> None:
    """Check an FC16 reply (CRC, slave, function, echoed start and count)."""
    _check(frame, slave, FC_WRITE_MULTIPLE)
    if len(frame) != 8 or struct.unpack(">HH", frame[2:6]) != (start, count):
        raise ModbusError(f"FC16 reply does not echo start {start}, count {count}")


def parse_request(buffer: bytes) -> tuple[int, tuple, bytes] | None:
    """Server side: the first complete request in ``buffer`` as ``(used_bytes, request, frame)``
    with ``request`` = ``(slave, 3, start, count)`` or ``(slave, 16, start, values)``, or
    ``(slave, fc, None, None)`` for another function code; ``None`` while incomplete. A frame
    with a bad CRC raises :class:`ModbusError` (the caller drops its buffer, as a device does)."""
    if len(buffer) < 8:
        return None
    slave, function = buffer[0], buffer[1]
    if function == FC_WRITE_MULTIPLE:
        if len(buffer) < 7:
            return None
        length = 9 + buffer[6]
    else:
        length = 8
    if len(buffer) < length:
        return None
    frame = bytes(buffer[:length])
    if crc16_modbus(frame[:-2]) != struct.unpack("<H", frame[-2:])[0]:
        raise ModbusError(f"request with a bad CRC: {frame.hex(' ')}")
    start, count = struct.unpack(">HH", frame[2:6])
    if function == FC_READ_HOLDING:
        return length, (slave, function, start, count), frame
    if function == FC_WRITE_MULTIPLE:
        n = frame[6] // 2
        values = list(struct.unpack(f">{n}H", frame[7:7 + 2 * n]))
        return length, (slave, function, start, values), frame
    return length, (slave, function, None, None), frame
