"""A simulated Robotiq 2F-140 behind a real Modbus RTU serial server on a pseudo-terminal
(``cowlift gripper-sim``, the test double of ``cowlift gripper-bridge``).

:class:`SimulatedGripper` is the gripper's behaviour on its registers
(:mod:`~cowlift_drake.devices.robotiq.gripper`), advanced lazily at every access from a monotonic
clock. Every behaviour is a maker's fact (REFERENCE.md §7 "Robotiq 2F-140", from Robotiq's
2F-85/2F-140 manual and ros-industrial/robotiq), never what the bridge happens to do:

- rACT 0 resets (gACT = 0, gSTA = 0, fault cleared); a rising edge of rACT starts the
  activation, which ends ``activation_time_s`` later with gSTA = 3 (or, with
  ``fault="activation"``, never, with gFLT = ``fault_code``). The activation moves the fingers
  through their stroke and leaves them open (REFERENCE: "Activation moves the fingers"): a
  part between them is dropped (:attr:`SimulatedGripper.drops` counts it).
- rGTO 1 before the activation is complete gives gFLT 0x05 (activating) or 0x07 (not
  activated) (REFERENCE; the manual's fault table). A new request (rGTO 0 → 1, or another rPR)
  starts a move at ``v = (30 + 220 · rSP/255) mm/s`` (the 2F-140's range) over ``stroke_mm`` =
  255 counts.
- Closing with ``object_present`` stops at ``object_position`` with gOBJ = 2 (object held);
  otherwise the fingers reach the request with gOBJ = 3. Opening from an object gives gOBJ = 3
  at the request. ``fault="motion"`` raises gFLT = ``fault_code`` (default 0x0E, overcurrent)
  ``0.1 s`` into the next move, which stops.

Changed for issue 28, each on a maker's fact:

- **The open stop** (``open_position``, 13): the fingers do not travel below it; a request
  below it (a full open, rPR 0) ends there with gOBJ = 3, gPR echoing the request. Fact:
  Robotiq's manual (2F-85/2F-140, Modbus RTU example, step 8 "read gripper status until the
  opening is completed") answers a full-open request with ``09 04 06 F9 00 00 00 0D 00``:
  gOBJ = 3, gPR = 0, gPO = 13, "the fingers have reached their software limit". The
  activation leaves the fingers there too (it was position 0 before).
- **A power cycle** (:meth:`SimulatedGripper.power_cycle`, SIGUSR2 in ``cowlift
  gripper-sim``): the activation is lost — every register reads as at power-on (rACT = 0,
  gACT = 0, gSTA = 0, gOBJ = 0, no fault) — while the fingers stay where they are, on the part
  if they held one. Fact: REFERENCE §7, "a gripper that lost its activation (a power cycle,
  gSTA ≠ 3) while holding a part drops it if re-activated": it holds it until then. The next
  rACT = 1 is then a rising edge (an activation: the part drops), and an rGTO with it is
  refused with 0x05 — what the previous double already did for any activation.

:class:`PtyLink` is a null-modem cable between two pseudo-terminals (``os.openpty``): bytes
written on one end's slave device are read on the other's, as on a serial line.
:class:`GripperServer` runs pymodbus's ``ModbusSerialServer`` (RTU framer, slave id 9) on one
end in a thread of its own; a client opens :attr:`GripperServer.client_port`.
"""

from __future__ import annotations

import asyncio
import os
import select
import termios
import threading
import time
import tty
from dataclasses import dataclass

from cowlift_drake.devices.robotiq.gripper import (
    COMMAND_ADDRESS,
    OBJ_AT_REQUEST,
    OBJ_CONTACT_CLOSING,
    OBJ_MOVING,
    REGISTERS,
    STA_ACTIVATED,
    STATUS_ADDRESS,
    GripperStatus,
    decode_command,
    encode_status,
)
from cowlift_drake.errors import CowliftError

#: The kinds of injected fault.
FAULT_KINDS = ("activation", "motion")


@dataclass
class GripperSimParams:
    """Behaviour of :class:`SimulatedGripper` (module docstring). SI units, positions in
    counts (0 = open … 255 = closed)."""

    object_present: bool = True
    object_position: int = 180
    activation_time_s: float = 0.3
    stroke_mm: float = 140.0
    fault: str | None = None
    fault_code: int = 0x0E
    open_position: int = 13

    def validate(self) -> None:
        if self.fault is not None and self.fault not in FAULT_KINDS:
            raise CowliftError(f"gripper sim: fault: expected one of {FAULT_KINDS}, got "
                               f"{self.fault!r}")
        if not 0 <= self.open_position < 128:
            raise CowliftError(f"gripper sim: open_position: expected 0..127 counts, got "
                               f"{self.open_position}")
        if not self.open_position < self.object_position < 255:
            raise CowliftError(f"gripper sim: object_position: expected "
                               f"{self.open_position + 1}..254 counts (beyond the open stop), "
                               f"got {self.object_position}")
        if not (self.activation_time_s >= 0 and self.stroke_mm > 0):
            raise CowliftError("gripper sim: activation_time_s must be ≥ 0 and stroke_mm > 0")


class SimulatedGripper:
    """The register-level behaviour of a 2F-140 (module docstring); thread-safe."""

    def __init__(self, params: GripperSimParams | None = None, clock=time.monotonic):
        self.params = params or GripperSimParams()
        self.params.validate()
        self._clock = clock
        self._lock = threading.Lock()
        self._act = self._gto = False
        self._sta = 0
        self._obj = OBJ_MOVING
        self._fault = 0
        self._pr = self._speed = self._force = 0
        self._position = 0.0
        self._activation_end: float | None = None
        self._moving = False
        self._move_start = 0.0
        self._t = clock()
        #: Every command written, decoded (a log for tests and the report).
        self.commands: list = []
        #: Activations started (rising edges of rACT), and parts dropped by one of them.
        self.activations = 0
        self.drops = 0

    def _counts_per_s(self) -> float:
        mm_s = 30.0 + 220.0 * self._speed / 255.0
        return mm_s * 255.0 / self.params.stroke_mm

    def _advance(self, now: float) -> None:
        dt, self._t = max(now - self._t, 0.0), now
        p = self.params
        if self._activation_end is not None and now >= self._activation_end:
            self._activation_end = None
            if p.fault == "activation":
                self._fault = p.fault_code
            else:
                self._sta = STA_ACTIVATED
        if not self._moving:
            return
        if p.fault == "motion" and now - self._move_start >= 0.1:
            self._fault, self._moving = p.fault_code, False
            return
        step = self._counts_per_s() * dt
        target = float(max(self._pr, p.open_position))   # never below the open stop
        closing = target > self._position
        if closing and p.object_present and target >= p.object_position > self._position - 1e-9:
            stop = float(p.object_position)
            if self._position + step >= stop:
                self._position, self._moving, self._obj = stop, False, OBJ_CONTACT_CLOSING
                return
        if abs(target - self._position) <= step:
            self._position, self._moving, self._obj = target, False, OBJ_AT_REQUEST
        else:
            self._position += step if closing else -step

    def write(self, registers: list[int]) -> None:
        """A write of the command registers (FC16 at 0x03E8)."""
        cmd = decode_command(registers)
        with self._lock:
            now = self._clock()
            self._advance(now)
            self.commands.append(cmd)
            if not cmd.act:
                self._act = self._gto = self._moving = False
                self._sta, self._fault, self._obj = 0, 0, OBJ_MOVING
                self._activation_end = None
                return
            if not self._act:
                self._act, self._sta = True, 1
                self._activation_end = now + self.params.activation_time_s
                self.activations += 1
                if self._holding():
                    self.drops += 1   # the sweep through the stroke lets the part go
                self._obj = OBJ_MOVING
                self._position = float(self.params.open_position)   # it ends open
            new_request = cmd.gto and (not self._gto or cmd.position != self._pr)
            self._gto = cmd.gto
            self._speed, self._force = cmd.speed, cmd.force
            if cmd.gto and self._sta != STA_ACTIVATED:
                self._fault = 0x05 if self._activation_end is not None else 0x07
                return
            if new_request and not self._fault:
                self._pr = cmd.position
                self._moving, self._move_start, self._obj = True, now, OBJ_MOVING
            elif not cmd.gto:
                self._moving = False

    def _holding(self) -> bool:
        p = self.params
        return p.object_present and abs(self._position - p.object_position) < 0.5

    def power_cycle(self) -> None:
        """Power off and on (module docstring): the activation and every register are lost,
        the fingers stay where they are."""
        with self._lock:
            self._advance(self._clock())
            self._act = self._gto = self._moving = False
            self._sta, self._fault, self._obj, self._pr = 0, 0, OBJ_MOVING, 0
            self._speed = self._force = 0
            self._activation_end = None

    def status(self) -> GripperStatus:
        """The status block now."""
        with self._lock:
            self._advance(self._clock())
            held = self._obj == OBJ_CONTACT_CLOSING
            return GripperStatus(
                act=self._act, gto=self._gto, sta=self._sta,
                obj=self._obj if self._gto else OBJ_MOVING, fault=self._fault,
                position_request=self._pr, position=round(self._position),
                current=round(self._force * 0.3) if held else (5 if self._moving else 0))


class PtyLink:
    """A null-modem cable between two pseudo-terminals: what is written to :attr:`ports`\\[0]
    is read from :attr:`ports`\\[1] and back (a relay thread copies between the two masters).
    With :attr:`connected` False the relay drops every byte both ways: a pulled cable (the
    gripper falls silent; nothing the gripper itself does).
    """

    def __init__(self):
        self._fds = [os.openpty(), os.openpty()]
        for _, slave in self._fds:
            tty.setraw(slave, termios.TCSANOW)
        self.ports = [os.ttyname(slave) for _, slave in self._fds]
        self.connected = True
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._relay, name="pty-link", daemon=True)
        self._thread.start()

    def _relay(self) -> None:
        (m0, _), (m1, _) = self._fds
        other = {m0: m1, m1: m0}
        while not self._stop.is_set():
            ready, _, _ = select.select([m0, m1], [], [], 0.05)
            for fd in ready:
                try:
                    data = os.read(fd, 4096)
                except OSError:   # the slave side is not open yet / was closed
                    continue
                if data and self.connected:
                    os.write(other[fd], data)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        for master, slave in self._fds:
            for fd in (master, slave):
                try:
                    os.close(fd)
                except OSError:
                    pass


class GripperServer:
    """pymodbus's RTU serial server with a :class:`SimulatedGripper` behind it, on one end of a
    :class:`PtyLink`; the client side is :attr:`client_port`. Start with :meth:`start` (returns
    once the server listens), stop with :meth:`stop`; usable as a context manager."""

    def __init__(self, gripper: SimulatedGripper | None = None, *, slave_id: int = 9,
                 baudrate: int = 115200):
        self.gripper = gripper or SimulatedGripper()
        self.slave_id = int(slave_id)
        self.baudrate = int(baudrate)
        self.link = PtyLink()
        self.client_port = self.link.ports[1]
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server = None
        self._ready = threading.Event()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self._stopping = False
        #: Set (e.g. by a signal handler) to ask the process serving this server to stop.
        self.stop_requested = False

    async def _action(self, function_code, start_address, address, count, registers,
                      set_values):
        if set_values is not None and address == COMMAND_ADDRESS:
            self.gripper.write(list(set_values) + [0] * (REGISTERS - len(set_values)))
        if set_values is None and STATUS_ADDRESS <= address < STATUS_ADDRESS + REGISTERS:
            regs = encode_status(self.gripper.status())
            offset = STATUS_ADDRESS - start_address
            registers[offset:offset + REGISTERS] = regs
        return None

    async def _serve(self) -> None:
        from pymodbus.server import ModbusSerialServer
        from pymodbus.simulator import DataType, SimData, SimDevice

        device = SimDevice(self.slave_id, simdata=[
            SimData(COMMAND_ADDRESS, count=REGISTERS, values=0, datatype=DataType.REGISTERS),
            SimData(STATUS_ADDRESS, count=REGISTERS, values=0, datatype=DataType.REGISTERS),
        ], action=self._action)
        self._server = ModbusSerialServer(device, port=self.link.ports[0],
                                          baudrate=self.baudrate, bytesize=8, parity="N",
                                          stopbits=1, timeout=1.0)
        self._loop = asyncio.get_running_loop()
        await self._server.serve_forever(background=True)
        self._ready.set()
        while self._server is not None and not self._stopping:
            await asyncio.sleep(0.05)
        await self._server.shutdown()

    def _run(self) -> None:
        try:
            asyncio.run(self._serve())
        except BaseException as exc:   # reported by start()
            self._error = exc
            self._ready.set()

    def start(self, timeout_s: float = 10.0) -> GripperServer:
        self._stopping = False
        self._thread = threading.Thread(target=self._run, name="gripper-server", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout_s) or self._error is not None:
            self.stop()
            raise CowliftError(f"gripper sim: the Modbus server did not start: {self._error}")
        return self

    def stop(self) -> None:
        self._stopping = True
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self.link.close()

    def __enter__(self) -> GripperServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
