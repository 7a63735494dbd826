"""A simulated Robotiq FT 300 on a pseudo-terminal pair: the test double of ``cowlift
ft300-bridge`` (and ``cowlift fake-ft300``), speaking the sensor's real wire protocol.

``os.openpty()`` gives a master/slave pair; the double owns the master side and a client opens
the slave by its name (``os.ttyname``) with pyserial, exactly as it opens ``/dev/ttyUSB0``. With
``link`` the double also keeps a symbolic link to the current slave (as udev's
``/dev/serial/by-id/...``), which a hang-up replaces with a new pty, as a replugged adapter.

Every behaviour below comes from a public source, never from what the bridge does; each says
which, and says so where the FT 300's sources are silent. [R] is REFERENCE.md §7 "Robotiq FT 300" (its sources: ros-industrial/
robotiq ``robotiq_ft_sensor/src/rq_sensor_com.cpp``, the FT 300 manual); [D] is that ROS
driver's ``rq_sensor_com.cpp`` itself (function names given); [M] is the Modbus RTU framing
every Modbus device follows (not FT 300-specific: Modbus over Serial Line, V1.02).

- **At start** the double answers Modbus, or with ``streaming_at_start`` it streams (a sensor
  left streaming by a previous client, or streaming after its boot): [D]
  ``rq_com_tentative_connexion`` listens for a stream before anything else and stops it
  (``rq_com_stop_stream_after_boot``), so a client must expect either; which one a powered-up
  FT 300 does is not stated.
- **Modbus mode** (at start, and after the stream is stopped), slave ``slave_id`` (9) [R]:
  FC03 reads of 180–185 (the current wrench as int16 counts, F·100 and M·1000) [R];
  500–502, the firmware version, and 510–513, the serial number (:class:`Ft300Identity`:
  three characters then three numbers; two characters in 510, a third in the high byte of
  511, the number's low word in 512 and high word in 513; each register high byte first) [R],
  [D] ``rq_sensor_com_read_info_high_lvl``, ``rq_com_send_fc_03``.
  FC16 writing 0x0200 to 410 starts the stream [R]; the double first sends the write's echo,
  which [D] ``rq_com_start_stream`` waits for (``rq_com_wait_for_fc_16_echo``).
- Not documented for the FT 300, so the double follows Modbus [M]: a request for another slave
  gets no answer; a request with a bad CRC is dropped; a read of a register outside the blocks
  above gets exception 2 (illegal data address) and another function exception 1. (The real
  sensor has more registers: [D] also reads 514, the production year, which the double does not
  serve.)
- **Stream mode**: a 16-byte frame (0x20 0x4E, six little-endian int16, CRC-16/Modbus low byte
  first) every ``period_s`` (10 ms: 100 Hz) [R] on an absolute schedule, from the wrench
  source sampled at that instant. Counts are rounded and clipped to int16; a source beyond the
  range therefore reads 32767 or −32768, and one at exactly −327.67 N reads −32767 ([R]: the
  negative limit the sensor sends is not documented, so the double can send either).
- **Stopping**: a 0xFF byte received while streaming stops the stream; the rest of the burst is
  discarded, and the double answers Modbus again [R] (a burst of about 50 0xFF, then silence;
  [D] ``rq_com_send_jam_signal`` sends 50, ``rq_com_stop_stream_after_boot`` repeats it while
  bytes still come). How many 0xFF the sensor needs is not documented; the double needs one.
- **Wrench source**: a callable ``t_s → [τ; f]`` (N·m, N) in the *model's* sensor frame (see
  :class:`ConstantWrench`, :class:`ScriptedWrench`, :class:`LcmWrench`), turned into the
  physical sensor's frame as ``w_S = Rᵀ(rpy) · w_model``: the definition of
  ``hardware.ft300.mounting_rpy_deg`` (the physical frame's rotation in the model's), i.e. how
  the sensor is mounted, not something the sensor does.
- **Faults** (:class:`Ft300Faults`; times in seconds since the first start of the stream, so
  they do not depend on how long the client took to start) are the link's and the device's
  failures a client must survive, each after a documented one: frames whose CRC fails and
  noise bytes between frames ([R]: the frame CRC; [D] ``rq_com_listen_stream`` searches its
  buffer for the header and drops frames whose CRC fails); frames split over reads and output
  held and released every ``burst_ms`` ([R]: a USB adapter's 16 ms latency timer delivers the
  frames in bursts); stalls, the stream stopping while the sensor stays in stream mode ([D]:
  80 ms without bytes means stopped, 160 ms without a valid frame a failing link); hang-ups, the
  pty closed and a new one behind ``link`` (an unplugged and replugged USB adapter: not an FT
  300 fact but Linux's, whose udev removes the ``/dev/serial/by-id/`` link and creates it
  again); saturated counts, Fx at 32767 or
  −32767 ([R]: the range limit on either side). ``clock_ppm`` (a sensor clock off its nominal
  10 ms) has no FT 300 source: the stream's rate is only documented as 100 Hz, and the double
  uses it to exercise a client's time stamps against a clock error.

The master is non-blocking: when the client does not read, output that does not fit the pty's
buffer is dropped and counted (``tx_dropped``), as a UART overruns.
"""

from __future__ import annotations

import contextlib
import csv
import logging
import os
import select
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cowlift_drake.devices.robotiq import modbus_rtu as rtu
from cowlift_drake.devices.robotiq.ft300 import (
    FIRMWARE_REGISTER,
    FIRMWARE_REGISTERS,
    FRAME_PERIOD_S,
    SATURATION_COUNT,
    SERIAL_REGISTER,
    SERIAL_REGISTERS,
    STREAM_REGISTER,
    STREAM_START_VALUE,
    WRENCH_REGISTER,
    encode_frame,
    mounting_rotation,
    wrench_to_counts,
)
from cowlift_drake.errors import CowliftError
from cowlift_drake.link.protocol import decode_ft
from cowlift_drake.link.realtime import realtime_loop
from cowlift_drake.link.streams import UdpmReceiver

LOGGER = logging.getLogger("cowlift_drake.devices.robotiq.ft300_fake")

Window = tuple[float, float]
WrenchSource = Callable[[float], np.ndarray]



@dataclass(frozen=True)
class Ft300Identity:
    """What the double holds in its identification registers, laid out as the real sensor holds
    them (module docstring: REFERENCE.md §7, the ROS driver's
    ``rq_sensor_com_read_info_high_lvl``), every register high byte first on the wire:

    - 500–502: ``firmware_chars`` (three bytes) then the three ``firmware_version`` numbers
      (0–255): ``('F','T'), ('S', 3), (0, 2)`` for ``FTS`` 3.0.2, which the driver prints
      ``FTS-3.0.2``;
    - 510–513: ``serial_chars``' first two bytes in 510, the third in the high byte of 511
      (its low byte, unused by the driver and undocumented, is 0), then ``serial_number``
      (32 bit) with its low word in 512 and its high word in 513: ``DBL`` 4242 is printed
      ``DBL-4242``, a number of 0 ``UNKNOWN``.

    The defaults are REFERENCE.md's examples.
    """

    firmware_chars: bytes = b"FTS"
    firmware_version: tuple[int, int, int] = (3, 0, 2)
    serial_chars: bytes = b"DBL"
    serial_number: int = 4242

    def __post_init__(self):
        if len(self.firmware_chars) != 3 or len(self.serial_chars) != 3:
            raise CowliftError("Ft300Identity: expected three characters for the firmware "
                               "and for the serial number")
        if len(self.firmware_version) != 3 or not all(
                0 <= int(v) <= 255 for v in self.firmware_version):
            raise CowliftError("Ft300Identity: expected three firmware numbers in 0..255")
        if not 0 <= int(self.serial_number) < 2 ** 32:
            raise CowliftError("Ft300Identity: expected a 32-bit serial number")

    def firmware_registers(self) -> list[int]:
        """Registers 500–502."""
        c, v = self.firmware_chars, [int(x) for x in self.firmware_version]
        return [c[0] << 8 | c[1], c[2] << 8 | v[0], v[1] << 8 | v[2]]

    def serial_registers(self) -> list[int]:
        """Registers 510–513."""
        c, n = self.serial_chars, int(self.serial_number)
        return [c[0] << 8 | c[1], c[2] << 8, n & 0xFFFF, n >> 16 & 0xFFFF]


@dataclass
class Ft300Faults:
    """Faults the double injects (times: s since the first stream start; windows
    ``(at, for)``).

    - ``crc_error_every`` (0 = off): every n-th frame has a flipped bit (its CRC fails).
    - ``split_every`` (0): every n-th frame leaves in two writes, 7 + 9 bytes, 3 ms apart.
    - ``burst_ms`` (0 = off): output is held and released every this many ms (16 = an FTDI
      adapter's default latency timer).
    - ``stalls``: no frames inside these windows (the sensor stays in stream mode).
    - ``hangups``: at these times the pty closes; a new one replaces it behind ``link``
      after ``hangup_s``.
    - ``saturate``: windows in which Fx reads 32767 counts (the range limit, REFERENCE.md §7);
      ``saturate_negative``: windows in which it reads −32767 (the limit's mirror: the sensor's
      negative limit is not documented, and a client must count it too).
    - ``garbage_every`` (0): every n-th frame is preceded by 5 noise bytes.
    """

    crc_error_every: int = 0
    split_every: int = 0
    burst_ms: float = 0.0
    stalls: list[Window] = field(default_factory=list)
    hangups: list[float] = field(default_factory=list)
    hangup_s: float = 0.3
    saturate: list[Window] = field(default_factory=list)
    saturate_negative: list[Window] = field(default_factory=list)
    garbage_every: int = 0

    @staticmethod
    def active(windows: list[Window], t: float) -> bool:
        return any(at <= t < at + length for at, length in windows)


class ConstantWrench:
    """A constant ``[τ; f]`` (N·m, N)."""

    def __init__(self, wrench):
        self.wrench = np.asarray(wrench, dtype=float).reshape(6)

    def __call__(self, t_s: float) -> np.ndarray:
        return self.wrench


class ScriptedWrench:
    """``[τ; f]`` interpolated linearly in time between scripted points (held beyond them).

    ``load`` reads a CSV with columns ``t_s, tx_Nm, ty_Nm, tz_Nm, fx_N, fy_N, fz_N``.
    """

    COLUMNS = ("t_s", "tx_Nm", "ty_Nm", "tz_Nm", "fx_N", "fy_N", "fz_N")

    def __init__(self, t_s, wrenches):
        self.t = np.asarray(t_s, dtype=float)
        self.w = np.asarray(wrenches, dtype=float).reshape(len(self.t), 6)
        if len(self.t) == 0 or np.any(np.diff(self.t) <= 0) or not np.all(np.isfinite(self.w)):
            raise CowliftError("scripted wrench: expected increasing times and finite values")

    @classmethod
    def load(cls, path: Path) -> ScriptedWrench:
        try:
            with open(path, newline="") as f:
                rows = list(csv.DictReader(f))
            data = np.array([[float(r[c]) for c in cls.COLUMNS] for r in rows])
        except (KeyError, ValueError, TypeError) as exc:
            raise CowliftError(f"{path}: expected columns {', '.join(cls.COLUMNS)} of numbers "
                               f"({exc})") from None
        if data.size == 0:
            raise CowliftError(f"{path}: no rows")
        return cls(data[:, 0], data[:, 1:])

    def __call__(self, t_s: float) -> np.ndarray:
        return np.array([np.interp(t_s, self.t, self.w[:, i]) for i in range(6)])


class LcmWrench:
    """The newest ``lcmt_force_torque`` on an LCM channel of a ``udpm://`` URL (e.g. what
    ``cowlift driver-sim --ft-channel COWLIFT_FT_SIM`` publishes: the simulated wrist wrench).
    Zero until one arrives; non-finite readings are skipped. A socket thread
    (:class:`~cowlift_drake.link.streams.UdpmReceiver`) receives; each call takes the
    newest message."""

    def __init__(self, url: str, channel: str):

        try:
            self._rx = UdpmReceiver(url, [channel])
        except ValueError as exc:
            raise CowliftError(f"fake-ft300 --lcm-url: {exc}") from None
        self._channel = channel
        self._wrench = np.zeros(6)
        self.received = 0
        self._rx.start()

    def close(self) -> None:
        self._rx.close()

    def __call__(self, t_s: float) -> np.ndarray:
        from drake import lcmt_force_torque

        for _, payload in self._rx.drain(self._channel):
            self.received += 1
            try:
                w = decode_ft(lcmt_force_torque.decode(payload))
            except ValueError:
                continue
            if np.all(np.isfinite(w)):
                self._wrench = w
        return self._wrench


@dataclass
class SimCounts:
    """What the double did."""

    frames_sent: int = 0
    crc_errors_injected: int = 0
    splits_injected: int = 0
    saturated_injected: int = 0
    garbage_injected: int = 0
    stalled_frames: int = 0
    hangups: int = 0
    stream_starts: int = 0
    stream_stops: int = 0
    modbus_requests: int = 0
    modbus_bad_crc: int = 0
    tx_dropped_bytes: int = 0


class Ft300Sim:
    """The simulated sensor (module docstring). :meth:`start` runs it in a thread (tests),
    :meth:`run` in the calling thread (``cowlift fake-ft300``); :meth:`stop` ends either.

    ``port_name`` is the slave side's name; ``link`` (optional) a symbolic link kept pointing
    at it; ``identity`` what registers 500–502 and 510–513 hold (:class:`Ft300Identity`);
    ``streaming_at_start``: the double streams from the start, before any request (module
    docstring).
    """

    def __init__(self, source: WrenchSource, faults: Ft300Faults | None = None,
                 link: Path | None = None, mounting_rpy_deg=(0.0, 0.0, 0.0),
                 period_s: float = FRAME_PERIOD_S, clock_ppm: float = 0.0, slave_id: int = 9,
                 identity: Ft300Identity | None = None, streaming_at_start: bool = False):
        self.source = source
        self.identity = identity or Ft300Identity()
        self.faults = faults or Ft300Faults()
        if self.faults.hangups and link is None:
            raise CowliftError("fake-ft300: hang-ups need a --link path for the client to reopen")
        self.link = Path(link) if link is not None else None
        self.rotation_T = mounting_rotation(mounting_rpy_deg).T
        self.period_s = period_s * (1.0 + clock_ppm * 1e-6)
        self.slave_id = slave_id
        self.counts = SimCounts()
        self.streaming = False
        self._stream_t0, self._k = 0.0, 0   # stream start (s) and frames since
        self._t_first_stream: float | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._master = -1
        self._slave = -1
        self.port_name = ""
        self._t0 = time.monotonic()
        self._open_pty()
        if streaming_at_start:
            self._start_streaming()

    # -- the pty ------------------------------------------------------------------------
    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)          # no echo, no line editing, before any client opens it
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self.port_name = os.ttyname(slave)
        if self.link is not None:
            tmp = self.link.with_name(self.link.name + ".new")
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            os.symlink(self.port_name, tmp)
            os.replace(tmp, self.link)

    def _close_pty(self) -> None:
        for fd in (self._master, self._slave):
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = -1

    # -- life cycle ---------------------------------------------------------------------
    def start(self) -> Ft300Sim:
        self._thread = threading.Thread(target=self.run, name="ft300-sim", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)

    def __enter__(self) -> Ft300Sim:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def now(self) -> float:
        """Seconds since the double started."""
        return time.monotonic() - self._t0

    def fault_time(self, t: float) -> float | None:
        """The fault windows' clock at double time ``t``: s since the first stream start
        (``None`` before it)."""
        return None if self._t_first_stream is None else t - self._t_first_stream

    def run(self, duration_s: float | None = None, realtime_priority: int = 0) -> SimCounts:
        """Serve until :meth:`stop` (or ``duration_s``); with ``realtime_priority`` > 0 at
        ``SCHED_FIFO`` (a sensor's firmware is not delayed by the host's other processes)."""

        with realtime_loop(realtime_priority):
            return self._serve(duration_s)

    def _serve(self, duration_s: float | None) -> SimCounts:
        rx = bytearray()
        pending: list[tuple[float, bytes]] = []   # (release time, bytes), in order
        hangups = sorted(self.faults.hangups)
        burst = self.faults.burst_ms * 1e-3
        try:
            while not self._stop.is_set():
                t = self.now()
                if duration_s is not None and t >= duration_s:
                    break
                tf = self.fault_time(t)
                if hangups and tf is not None and tf >= hangups[0]:
                    hangups.pop(0)
                    self._hangup()
                    rx.clear()
                    pending.clear()
                    self.streaming = False
                    continue
                due = self._next_frame_at() if self.streaming else t + 0.01
                release = pending[0][0] if pending else due
                wait = max(0.0, min(due, release, t + 0.01) - t)
                ready, _, _ = select.select([self._master], [], [], wait)
                if ready:
                    try:
                        data = os.read(self._master, 4096)
                    except BlockingIOError:
                        data = b""
                    except OSError:      # EIO: no client has the slave open; keep serving
                        data = b""
                        time.sleep(0.005)
                    if data:
                        rx += data
                        for out in self._handle_input(rx):
                            pending.append((self.now(), out))
                t = self.now()
                while self.streaming and self._next_frame_at() <= t:
                    t_frame = self._next_frame_at()
                    self._k += 1
                    for release_at, chunk in self._frame(t_frame, self._k):
                        if burst > 0:   # held until the next tick of the latency timer
                            release_at = (np.floor(release_at / burst) + 1) * burst
                        pending.append((release_at, chunk))
                pending.sort(key=lambda p: p[0])
                t = self.now()
                while pending and pending[0][0] <= t:
                    chunks = []
                    while pending and pending[0][0] <= t:
                        chunks.append(pending.pop(0)[1])
                    self._write(b"".join(chunks))
        finally:
            self._close_pty()
        return self.counts

    # -- protocol -----------------------------------------------------------------------
    def _next_frame_at(self) -> float:
        return self._stream_t0 + self._k * self.period_s

    def _handle_input(self, rx: bytearray) -> list[bytes]:
        """Consume received bytes; return the replies to send."""
        if self.streaming:
            if 0xFF in rx:
                self.streaming = False
                self.counts.stream_stops += 1
            rx.clear()
            return []
        while rx and rx[0] == 0xFF:   # the tail of a stop burst
            del rx[0]
        replies = []
        while rx:
            try:
                parsed = rtu.parse_request(bytes(rx))
            except rtu.ModbusError:
                self.counts.modbus_bad_crc += 1
                rx.clear()
                break
            if parsed is None:
                break
            used, request, _ = parsed
            del rx[:used]
            self.counts.modbus_requests += 1
            reply = self._answer(request)
            if reply:
                replies.append(reply)
        return replies

    def _answer(self, request: tuple) -> bytes:
        slave, function, start, arg = request
        if slave != self.slave_id:
            return b""
        if function == rtu.FC_READ_HOLDING:
            regs = self._registers(start, arg)
            if regs is None:
                return rtu.exception_reply(slave, function, 2)
            return rtu.read_reply(slave, regs)
        if function == rtu.FC_WRITE_MULTIPLE:
            if start == STREAM_REGISTER and arg == [STREAM_START_VALUE]:
                self._start_streaming()
                return rtu.write_reply(slave, start, len(arg))
            return rtu.exception_reply(slave, function, 2)
        return rtu.exception_reply(slave, function, 1)

    def _start_streaming(self) -> None:
        self.streaming = True
        self._stream_t0, self._k = self.now() + self.period_s, 0
        self.counts.stream_starts += 1
        if self._t_first_stream is None:
            self._t_first_stream = self._stream_t0

    def _registers(self, start: int, count: int) -> list[int] | None:
        blocks = {   # (first register, count, contents); the wrench sampled only if asked
            WRENCH_REGISTER: (6, lambda: [c & 0xFFFF for c in self._counts(self.now())]),
            FIRMWARE_REGISTER: (FIRMWARE_REGISTERS, self.identity.firmware_registers),
            SERIAL_REGISTER: (SERIAL_REGISTERS, self.identity.serial_registers),
        }
        for base, (n, contents) in blocks.items():
            if base <= start and start + count <= base + n:
                return contents()[start - base:start - base + count]
        return None

    def _counts(self, t: float) -> list[int]:
        w = np.asarray(self.source(t), dtype=float)
        torque, force = self.rotation_T @ w[:3], self.rotation_T @ w[3:]
        counts = list(wrench_to_counts(force, torque))
        tf = self.fault_time(t)
        if tf is not None and Ft300Faults.active(self.faults.saturate, tf):
            counts[0] = SATURATION_COUNT
            self.counts.saturated_injected += 1
        elif tf is not None and Ft300Faults.active(self.faults.saturate_negative, tf):
            counts[0] = -SATURATION_COUNT
            self.counts.saturated_injected += 1
        return counts

    def _frame(self, t: float, k: int) -> list[tuple[float, bytes]]:
        f = self.faults
        tf = self.fault_time(t)
        if tf is not None and Ft300Faults.active(f.stalls, tf):
            self.counts.stalled_frames += 1
            return []
        frame = bytearray(encode_frame(self._counts(t)))
        out = []
        if f.garbage_every and k % f.garbage_every == 0:
            out.append((t, b"\x4e\x00\x20\x99\x20"))
            self.counts.garbage_injected += 1
        if f.crc_error_every and k % f.crc_error_every == 0:
            frame[6] ^= 0x10
            self.counts.crc_errors_injected += 1
        self.counts.frames_sent += 1
        if f.split_every and k % f.split_every == 0:
            self.counts.splits_injected += 1
            return [*out, (t, bytes(frame[:7])), (t + 0.003, bytes(frame[7:]))]
        return [*out, (t, bytes(frame))]

    def _write(self, data: bytes) -> None:
        try:
            n = os.write(self._master, data)
        except BlockingIOError:
            n = 0
        except OSError:
            n = 0
        if n < len(data):
            self.counts.tx_dropped_bytes += len(data) - n

    def _hangup(self) -> None:
        self.counts.hangups += 1
        LOGGER.info("ft300 sim: hang-up of %s", self.port_name)
        self._close_pty()
        time.sleep(self.faults.hangup_s)
        self._open_pty()
