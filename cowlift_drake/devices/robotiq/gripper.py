"""The Robotiq 2F-140 gripper over Modbus RTU: its registers and a client (``pymodbus`` 3.x).

Facts (REFERENCE §7: ros-industrial/robotiq ``robotiq_modbus_rtu``,
``robotiq_2f_gripper_control``, and the gripper's manual): serial 115200 bit/s 8N1, slave 9.
Each register holds two bytes, the first byte high (big-endian).

Command, FC16 (write multiple registers) at 0x03E8 (1000), 3 registers = bytes 0–5::

    byte 0  action request: rACT (bit 0, activate), rGTO (bit 3, go to the request),
            rATR (bit 4, automatic release)
    byte 1, 2  reserved (0)
    byte 3  rPR position request (0 = open … 255 = closed)
    byte 4  rSP speed (0 … 255)
    byte 5  rFR force (0 … 255)

Status, FC03 (read holding registers) at 0x07D0 (2000), 3 registers = bytes 0–5::

    byte 0  gACT (bit 0), gGTO (bit 3), gSTA (bits 4–5: 0 reset, 1 activating, 3 activated),
            gOBJ (bits 6–7: 0 moving, 1 stopped on contact while opening, 2 stopped on contact
            while closing = object held, 3 at the request, no object)
    byte 1  reserved
    byte 2  gFLT fault (0 none; see :data:`FAULTS`)
    byte 3  gPR echo of the position request
    byte 4  gPO position (0 … 255)
    byte 5  gCU motor current (≈ 10 mA per count)

Activation: write rACT = 0 (reset), then rACT = 1, and poll until gSTA = 3.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from cowlift_drake.link.gripper_protocol import GripperError, fault_text

#: First command register (FC16) and first status register (FC03).
COMMAND_ADDRESS = 0x03E8
STATUS_ADDRESS = 0x07D0
#: Registers in the command and in the status block.
REGISTERS = 3

#: gOBJ values.
OBJ_MOVING, OBJ_CONTACT_OPENING, OBJ_CONTACT_CLOSING, OBJ_AT_REQUEST = 0, 1, 2, 3
#: gSTA value of an activated gripper.
STA_ACTIVATED = 3



class NotActivated(GripperError):
    """The gripper is not activated (gSTA ≠ 3): a move request was not sent."""


def _byte(name: str, value: int) -> int:
    if not (isinstance(value, int) and 0 <= value <= 255):
        raise GripperError(f"{name}: expected an integer in [0, 255], got {value!r}")
    return value


def encode_command(*, act: bool, gto: bool = False, atr: bool = False, position: int = 0,
                   speed: int = 0, force: int = 0) -> list[int]:
    """The three command registers (bytes 0–5 of the module docstring)."""
    action = (1 if act else 0) | (8 if gto else 0) | (16 if atr else 0)
    return [action << 8, _byte("position", position),
            (_byte("speed", speed) << 8) | _byte("force", force)]


@dataclass(frozen=True)
class CommandRequest:
    """A decoded command (what the gripper was asked)."""

    act: bool
    gto: bool
    atr: bool
    position: int
    speed: int
    force: int


def decode_command(registers: list[int]) -> CommandRequest:
    """The inverse of :func:`encode_command`."""
    r0, r1, r2 = (int(x) for x in registers[:3])
    action = r0 >> 8
    return CommandRequest(act=bool(action & 1), gto=bool(action & 8), atr=bool(action & 16),
                          position=r1 & 0xFF, speed=r2 >> 8, force=r2 & 0xFF)


@dataclass(frozen=True)
class GripperStatus:
    """The decoded status block (module docstring)."""

    act: bool
    gto: bool
    sta: int
    obj: int
    fault: int
    position_request: int
    position: int
    current: int

    @property
    def activated(self) -> bool:
        return self.sta == STA_ACTIVATED

    @property
    def moving(self) -> bool:
        return self.gto and self.obj == OBJ_MOVING

    @property
    def object_held(self) -> bool:
        """The fingers stopped on an object (gOBJ 1 or 2)."""
        return self.obj in (OBJ_CONTACT_OPENING, OBJ_CONTACT_CLOSING)


def encode_status(status: GripperStatus) -> list[int]:
    """The three status registers of ``status``."""
    byte0 = ((1 if status.act else 0) | (8 if status.gto else 0) | ((status.sta & 3) << 4)
             | ((status.obj & 3) << 6))
    return [byte0 << 8, ((status.fault & 0xFF) << 8) | (status.position_request & 0xFF),
            ((status.position & 0xFF) << 8) | (status.current & 0xFF)]


def decode_status(registers: list[int]) -> GripperStatus:
    """The inverse of :func:`encode_status`."""
    r0, r1, r2 = (int(x) for x in registers[:3])
    byte0 = r0 >> 8
    return GripperStatus(act=bool(byte0 & 1), gto=bool(byte0 & 8), sta=(byte0 >> 4) & 3,
                         obj=(byte0 >> 6) & 3, fault=r1 >> 8, position_request=r1 & 0xFF,
                         position=r2 >> 8, current=r2 & 0xFF)


@dataclass
class MotionResult:
    """How a move ended: the final status and whether the fingers stopped on an object."""

    status: GripperStatus
    object_detected: bool
    duration_s: float


class Robotiq2F140:
    """A Modbus RTU client of the 2F-140 (``pymodbus.client.ModbusSerialClient``).

    ``port``: the serial device; ``slave_id`` (9), ``baudrate`` (115200), ``timeout_s`` (per
    request). Use as a context manager or call :meth:`close`. Every method raises
    :class:`GripperError` (naming the port) on a missing answer, a Modbus exception or a fault.

    A request is sent once (pymodbus ``retries=0``): an unanswered one fails after
    ``timeout_s``, and the caller decides whether to try again (with pymodbus's ``retries=1``
    each failure took ``2 · timeout_s``, which doubled the time a silent gripper took to show).
    """

    def __init__(self, port: str, *, slave_id: int = 9, baudrate: int = 115200,
                 timeout_s: float = 0.2, poll_period_s: float = 0.01):
        from pymodbus.client import ModbusSerialClient

        self.port = port
        self.slave_id = int(slave_id)
        self.poll_period_s = float(poll_period_s)
        self._client = ModbusSerialClient(port, baudrate=int(baudrate), bytesize=8, parity="N",
                                          stopbits=1, timeout=float(timeout_s), retries=0)
        if not self._client.connect():
            raise GripperError(f"{port}: cannot open the gripper's serial port")

    def __enter__(self) -> Robotiq2F140:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._client.close()

    # -- registers ------------------------------------------------------------------------------
    def _check(self, response, what: str):
        if response is None or response.isError():
            raise GripperError(f"{self.port}: {what}: no valid Modbus answer from slave "
                               f"{self.slave_id} ({response})")
        return response

    def write_command(self, registers: list[int]) -> None:
        """FC16 of the three command registers."""
        from pymodbus.exceptions import ModbusException

        try:
            response = self._client.write_registers(COMMAND_ADDRESS, registers,
                                                    device_id=self.slave_id)
        except ModbusException as exc:
            raise GripperError(f"{self.port}: write of the command registers: {exc}") from None
        self._check(response, "write of the command registers")

    def read_status(self) -> GripperStatus:
        """FC03 of the three status registers."""
        from pymodbus.exceptions import ModbusException

        try:
            response = self._client.read_holding_registers(STATUS_ADDRESS, count=REGISTERS,
                                                           device_id=self.slave_id)
        except ModbusException as exc:
            raise GripperError(f"{self.port}: read of the status registers: {exc}") from None
        return decode_status(self._check(response, "read of the status registers").registers)

    # -- procedures -----------------------------------------------------------------------------
    def activate(self, timeout_s: float = 5.0) -> GripperStatus:
        """rACT = 0 (reset), then rACT = 1; poll until gSTA = 3. Raises on a fault or timeout."""
        self.write_command(encode_command(act=False))
        self.write_command(encode_command(act=True))
        deadline = time.monotonic() + timeout_s
        lost = 0
        while True:
            try:
                status = self.read_status()
                lost = 0
            except GripperError:
                lost += 1   # one lost answer (noise) is read again; three in a row are not
                if lost >= 3 or time.monotonic() > deadline:
                    raise
                continue
            if status.fault and status.fault not in (0x05,):
                raise GripperError(f"{self.port}: activation failed: fault "
                                   f"{fault_text(status.fault)}")
            if status.activated:
                return status
            if time.monotonic() > deadline:
                raise GripperError(f"{self.port}: not activated within {timeout_s:g} s "
                                   f"(gSTA = {status.sta})")
            time.sleep(self.poll_period_s)

    def request(self, position: int, *, speed: int, force: int) -> None:
        """Send a move request and return at once (rGTO = 1; a request equal to the current
        one is preceded by rGTO = 0, so the gripper takes it as a new one). Raises
        :class:`NotActivated`, writing nothing, if the status read first shows gSTA ≠ 3: to a
        gripper that lost its activation, rACT = 1 would start an activation (its fingers sweep
        through the stroke: REFERENCE §7, "Activation moves the fingers")."""
        status = self.read_status()
        if not status.activated:
            raise NotActivated(f"{self.port}: the gripper is not activated (gSTA = "
                               f"{status.sta}): move request to {position} not sent")
        if status.position_request == position:
            self.write_command(encode_command(act=True, gto=False, position=position,
                                              speed=speed, force=force))
        self.write_command(encode_command(act=True, gto=True, position=position, speed=speed,
                                          force=force))

    def move(self, position: int, *, speed: int, force: int,
             timeout_s: float = 5.0) -> MotionResult:
        """Go to ``position`` (0 open … 255 closed) and wait until the fingers stop: at the
        request (gOBJ = 3) or on an object (gOBJ = 1 or 2)."""
        t0 = time.monotonic()
        self.request(position, speed=speed, force=force)
        while True:
            status = self.read_status()
            if status.fault:
                raise GripperError(f"{self.port}: fault {fault_text(status.fault)} while moving "
                                   f"to {position}")
            if not status.activated:
                raise GripperError(f"{self.port}: the gripper is not activated (gSTA = "
                                   f"{status.sta})")
            # The status may still show the previous move until the request is echoed.
            if status.gto and status.position_request == position and status.obj != OBJ_MOVING:
                return MotionResult(status, status.object_held, time.monotonic() - t0)
            if time.monotonic() - t0 > timeout_s:
                raise GripperError(f"{self.port}: the fingers did not stop within "
                                   f"{timeout_s:g} s (position {status.position})")
            time.sleep(self.poll_period_s)

    def close_fingers(self, *, speed: int, force: int, timeout_s: float = 5.0) -> MotionResult:
        """Close fully (255): ``object_detected`` if they stopped on something first."""
        return self.move(255, speed=speed, force=force, timeout_s=timeout_s)

    def open_fingers(self, *, speed: int, force: int, timeout_s: float = 5.0) -> MotionResult:
        """Open fully (0)."""
        return self.move(0, speed=speed, force=force, timeout_s=timeout_s)
