"""``cowlift ft300-bridge``: the Robotiq FT 300 on its serial port → ``COWLIFT_FT`` on LCM.

Session (facts: :mod:`~cowlift_drake.devices.robotiq.ft300`, REFERENCE.md §7)::

    open the port (pyserial, 19200 8N1) ─ try the latency timer ─ stop a stream left running
    (0xFF burst, wait for silence) ─ FC03 firmware (500–502) and serial (510–513) ─ FC16 0x0200
    → 410 (start) ─ frames ─ parser ─ every frame → R(rpy)·w ─ lcmt_force_torque on COWLIFT_FT

- **Every frame is published**, in order, as soon as the read that completed it returns
  (a burst of frames in one read gives a burst of messages).
- **Time stamps** (``timestamp``, µs on the host's monotonic clock): the sensor's sample clock,
  ``t_k = anchor + k · 10 ms``, strictly increasing, 10 ms apart, so the controller's sequence
  accounting sees no gap while no frame is lost. The anchor is the host time of the first frame
  after each (re)start; it is re-anchored when the sensor's clock drifts by more than
  ``reanchor_threshold_s`` (25 ms) against the host's, judged on the smallest transport lag of
  the last second so that latency spikes do not move it (:class:`SampleClock`). A frame lost
  to a CRC error leaves its 10 ms slot empty (the controller counts it missing).
- **Rotation**: the sensor's reading ``w_S`` (force and torque) reaches the controller as
  ``R(rpy) · w_S``, rpy = ``hardware.ft300.mounting_rpy_deg`` (Drake's roll-pitch-yaw).
- **Start** (:func:`check_port`): a port that cannot be opened at start is refused with one
  :class:`PortError` naming it and what was expected (the CLI: one line, exit status 2): a
  missing path (or a link to nothing), a path that is not a terminal (a regular file, a
  directory, ``/dev/null``), one that cannot be opened (permissions) or configured as a serial
  port. With ``wait_for_port`` only a *missing* path is waited for, checked again after
  ``backoff_initial_s`` doubling up to ``backoff_max_s`` (a ``/dev/serial/by-id/`` link comes
  back when the adapter is plugged in); a path that exists but is not a terminal is refused at
  once, waiting or not.
- **Supervision** (after a good start, i.e. once the port opened): no valid frame for
  ``frame_timeout_s`` (50 ms) is a *gap*: nothing is
  published (the controller's FT watchdog holds the robot once its own ``ft_timeout_s``
  passes), the stream is stopped and started again; after ``restart_attempts`` failed restarts
  (or a read error, a hang-up, a Modbus error, a port gone after a replug), the port is closed
  and reopened after a back-off of ``backoff_initial_s`` doubling up to ``backoff_max_s`` (reset
  by a stream that delivers).
- **Latency timer**: a USB-serial adapter (FTDI) holds received bytes up to its latency timer
  (16 ms by default), which delivers the 100 Hz frames in bursts. The bridge tries to set
  ``/sys/bus/usb-serial/devices/<tty>/latency_timer`` to ``latency_timer_ms``, else
  ``ASYNC_LOW_LATENCY`` through the ``TIOCSSERIAL`` ioctl (pyserial's
  ``set_low_latency_mode``), and reports what worked (on a pty neither does).
- **Report** (:class:`BridgeReport`, JSON through ``--report``): frames published, parser
  counts (CRC errors, resyncs, skipped bytes, saturations), gaps, stream restarts, reopens,
  the time waited for the port at start, re-anchors, the longest interval between frames, the device's firmware and serial number,
  the latency-timer outcome and the errors met.
- Runs as the controller's loop does (:func:`~cowlift_drake.link.realtime.realtime_loop`:
  no garbage-collector pauses, ``SCHED_FIFO`` at ``hardware.realtime_priority`` if > 0).
"""

from __future__ import annotations

import collections
import contextlib
import errno
import logging
import math
import os
import select
import stat
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from drake import lcmt_force_torque

from cowlift_drake.devices.robotiq import modbus_rtu as rtu
from cowlift_drake.devices.robotiq.ft300 import (
    FIRMWARE_REGISTER,
    FIRMWARE_REGISTERS,
    FORCE_SCALE,
    FRAME_PERIOD_S,
    SERIAL_REGISTER,
    SERIAL_REGISTERS,
    STREAM_REGISTER,
    STREAM_START_VALUE,
    TORQUE_SCALE,
    StreamParser,
    decode_firmware,
    decode_serial,
    mounting_rotation,
)
from cowlift_drake.errors import CowliftError
from cowlift_drake.fileio import write_json_atomic
from cowlift_drake.link.config import HardwareConfig
from cowlift_drake.link.protocol import decode_ft
from cowlift_drake.link.realtime import realtime_loop

LOGGER = logging.getLogger("cowlift_drake.devices.robotiq.ft300_bridge")

__all__ = ["BridgeReport", "Ft300Bridge", "PortError", "PortMissing", "SampleClock",
           "check_port", "set_latency_timer"]

#: Errors of the link that make the bridge close and reopen the port.
try:
    from serial import SerialException as _SerialException
    LINK_ERRORS: tuple[type[BaseException], ...] = (OSError, _SerialException)
except ImportError:   # pragma: no cover - the hardware extra is missing; open_port says so
    LINK_ERRORS = (OSError,)


class _Restart(Exception):
    """The stream stopped delivering (a gap): restart it."""


class PortError(CowliftError):
    """The serial port cannot be used at start (module docstring): the message names the port
    and what was expected, in one line."""


class PortMissing(PortError):
    """The port's path does not exist (yet): the one start failure ``wait_for_port`` waits
    out."""


#: What a port must be (the end of every :class:`PortError`).
EXPECTED_PORT = ("expected the FT 300's serial port, a terminal device such as /dev/ttyUSB0 or "
                 "a /dev/serial/by-id/ link")


def _file_kind(mode: int) -> str:
    for test, name in ((stat.S_ISREG, "a regular file"), (stat.S_ISDIR, "a directory"),
                       (stat.S_ISFIFO, "a named pipe"), (stat.S_ISSOCK, "a socket"),
                       (stat.S_ISBLK, "a block device")):
        if test(mode):
            return name
    return "not a character device"


def check_port(port: str) -> None:
    """Raise :class:`PortMissing` if ``port`` does not exist (a link to nothing included),
    :class:`PortError` if it is not a terminal device (``os.isatty`` of the opened path: a
    regular file, a directory, ``/dev/null`` are not) or cannot be opened for reading and
    writing; return if pyserial can be given it. The check opens the path once
    (``O_NOCTTY | O_NONBLOCK``, so it neither becomes the controlling terminal nor waits for a
    carrier) and closes it."""
    try:
        mode = os.stat(port).st_mode
    except FileNotFoundError:
        what = "is a link to nothing" if os.path.islink(port) else "does not exist"
        raise PortMissing(f"{port}: {what} (--wait-for-port waits for it); "
                          f"{EXPECTED_PORT}") from None
    except OSError as exc:
        raise PortError(f"{port}: {exc.strerror or exc}; {EXPECTED_PORT}") from None
    if not stat.S_ISCHR(mode):
        raise PortError(f"{port}: is {_file_kind(mode)}, not a terminal; {EXPECTED_PORT}")
    try:
        fd = os.open(port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    except OSError as exc:
        hint = (" (the user needs the dialout group)"
                if exc.errno in (errno.EACCES, errno.EPERM) else "")
        raise PortError(f"{port}: cannot be opened: {exc.strerror or exc}{hint}; "
                        f"{EXPECTED_PORT}") from None
    try:
        is_tty = os.isatty(fd)
    finally:
        os.close(fd)
    if not is_tty:
        raise PortError(f"{port}: is a character device but not a terminal; {EXPECTED_PORT}")


class SampleClock:
    """The sample-clock time stamps of the module docstring (µs).

    Stamp ``t_k = anchor + k · T``. A frame's *lag* ``arrival − t_k`` is its transport latency
    (≥ 0, up to the latency timer plus scheduling delays) plus the drift between the sensor's
    clock and the host's. Latency spikes must not move the stamps, drift must:

    - the smallest lag of the last ``window`` frames (1 s) above ``threshold`` means the stamps
      fall behind the host clock (every frame of a second late by more than the threshold:
      a slow sensor clock): the anchor moves forward by that smallest lag;
    - a lag below ``−threshold`` (a frame arriving before its stamp: a fast sensor clock, or an
      anchor frame that was itself delayed) moves it back by the lag.

    The correction is applied by at most 0.49 T per frame, so consecutive stamps stay
    0.51–1.49 T apart (strictly increasing, and never read as a lost or repeated frame); each
    correction counts one re-anchor. :meth:`restart` (after a gap) anchors the next frame at its
    arrival.
    """

    def __init__(self, period_s: float = FRAME_PERIOD_S, threshold_s: float = 0.025,
                 window: int = 100):
        self.period_us = period_s * 1e6
        self.threshold_us = threshold_s * 1e6
        self.window = window
        self.last_us: int | None = None
        self.reanchors = 0
        self._anchor = 0.0
        self._k = -1
        self._pending = 0.0
        self._lags: collections.deque = collections.deque(maxlen=window)

    def restart(self) -> None:
        """The next stamp anchors at its arrival (after a gap)."""
        self._k = -1

    def stamp(self, arrival_us: int, lost_before: int = 0) -> int:
        """The stamp of the next frame, which arrived at ``arrival_us`` after ``lost_before``
        lost frames (their sample slots are skipped)."""
        last = self.last_us
        if self._k < 0:
            ts = arrival_us if last is None else max(arrival_us, last + 1)
            self._anchor, self._k, self._pending = float(ts), 0, 0.0
            self._lags.clear()
            self._lags.append(0.0)
            self.last_us = ts
            return ts
        self._k += 1 + max(0, int(lost_before))
        lag = arrival_us - (self._anchor + self._k * self.period_us)
        self._lags.append(lag)
        if self._pending == 0.0:
            low = min(self._lags)
            if lag < -self.threshold_us:
                self._pending = lag
            elif len(self._lags) == self.window and low > self.threshold_us:
                self._pending = low
            if self._pending != 0.0:
                self.reanchors += 1
                self._lags.clear()
        if self._pending != 0.0:
            limit = 0.49 * self.period_us
            delta = min(max(self._pending, -limit), limit)
            self._anchor += delta
            self._pending = 0.0 if abs(self._pending - delta) < 1.0 else self._pending - delta
        ts = round(self._anchor + self._k * self.period_us)
        self.last_us = ts
        return ts


def set_latency_timer(port_name: str, ms: int, ser=None) -> dict:
    """Try to set the USB adapter's latency timer to ``ms``; return ``{"set": bool, "how":
    ..., "detail": ...}``. ``ms`` = 0 leaves it."""
    if ms <= 0:
        return {"set": False, "how": "left as is (latency_timer_ms = 0)", "detail": ""}
    tty_name = Path(os.path.realpath(port_name)).name
    sysfs = Path("/sys/bus/usb-serial/devices") / tty_name / "latency_timer"
    details = []
    try:
        sysfs.write_text(f"{int(ms)}\n")
        value = sysfs.read_text().strip()
        return {"set": True, "how": str(sysfs), "detail": f"now {value} ms"}
    except OSError as exc:
        details.append(f"{sysfs}: {exc.strerror or exc}")
    if ser is not None and hasattr(ser, "set_low_latency_mode"):
        try:
            ser.set_low_latency_mode(True)
            return {"set": True, "how": "ASYNC_LOW_LATENCY (TIOCSSERIAL)",
                    "detail": "; ".join(details)}
        except (OSError, ValueError) as exc:
            details.append(f"ASYNC_LOW_LATENCY: {exc}")
    return {"set": False, "how": "", "detail": "; ".join(details)}


@dataclass
class BridgeReport:
    """What an ``ft300-bridge`` run did (module docstring; JSON through ``--report``)."""

    port: str = ""
    firmware: str = ""
    firmware_ok: bool = False
    serial_number: str = ""
    latency_timer: dict = field(default_factory=dict)
    frames_published: int = 0
    parser: dict = field(default_factory=dict)
    gaps: int = 0
    stream_starts: int = 0
    stream_restarts: int = 0
    reopens: int = 0
    #: With ``wait_for_port``: how long the port was waited for at start (s) and how many
    #: times it was checked in vain.
    port_wait_s: float = 0.0
    port_checks: int = 0
    reanchors: int = 0
    #: The longest time between two reads that returned frames, within a stream (s).
    max_frame_interval_s: float = 0.0
    first_frame_utime: int | None = None
    last_frame_utime: int | None = None
    wall_time_s: float = 0.0
    stop_reason: str = ""
    errors: list = field(default_factory=list)
    error_count: int = 0

    def to_json(self) -> dict:
        return asdict(self)


class Ft300Bridge:
    """The bridge (module docstring). ``lcm``: a ``DrakeLcm`` (default: one on
    ``config.resolved_url()``); ``port``: the serial device (default ``config.ft300.port``)."""

    #: Errors kept in the report (the newest ones; all are counted).
    MAX_ERRORS = 50
    #: A read returns as soon as a byte is there; this bounds it on a silent line (s), so a gap
    #: is seen at most this late and an idle line costs 100 wake-ups per second.
    READ_TIMEOUT_S = 0.01

    def __init__(self, config: HardwareConfig, port: str | None = None, lcm=None):
        self.config = config
        self.ft = config.ft300
        self.port = port or self.ft.port
        if lcm is None:
            from pydrake.lcm import DrakeLcm

            lcm = DrakeLcm(config.resolved_url())
        self._lcm = lcm
        self._channel = config.ft_channel
        self._r = tuple(tuple(float(x) for x in row)
                        for row in mounting_rotation(self.ft.mounting_rpy_deg))
        self._msg = lcmt_force_torque()
        self.parser = StreamParser()
        self.clock = SampleClock(FRAME_PERIOD_S, self.ft.reanchor_threshold_s)
        self.report = BridgeReport(port=self.port)
        self.stop_requested = False
        self._ser = None
        self._last_frame_t: float | None = None
        #: Optional hook called with (timestamp_us, wrench [τ; f], arrival monotonic s) after
        #: each publication (the benchmark's probe).
        self.on_publish = None

    # -- serial link ------------------------------------------------------------------------
    def _open(self):
        try:
            import serial
        except ImportError as exc:   # pragma: no cover - the hardware extra installs it
            raise OSError("ft300-bridge needs pyserial: pip install 'cowlift-drake[hardware]'"
                          ) from exc
        ser = serial.Serial(self.port, baudrate=self.ft.baud, bytesize=8, parity="N",
                            stopbits=1, timeout=self.READ_TIMEOUT_S, write_timeout=1.0,
                            exclusive=True)
        self._ser = ser
        if not self.report.latency_timer.get("set"):
            self.report.latency_timer = set_latency_timer(self.port, self.ft.latency_timer_ms,
                                                          ser)
        return ser

    def _close(self) -> None:
        if self._ser is not None:
            with contextlib.suppress(*LINK_ERRORS):
                self._ser.close()
        self._ser = None

    def _stop_stream(self) -> None:
        """0xFF burst, then read until ``stop_silence_s`` of silence (at most 2 s)."""
        ser = self._ser
        ser.write(b"\xff" * self.ft.stop_burst_bytes)
        ser.flush()
        deadline = time.monotonic() + 2.0
        quiet_since = time.monotonic()
        while time.monotonic() - quiet_since < self.ft.stop_silence_s:
            if ser.read(4096):
                quiet_since = time.monotonic()
            if time.monotonic() > deadline:
                raise OSError("the stream did not stop after the 0xFF burst (bytes for 2 s)")
        ser.reset_input_buffer()

    def _transact(self, request: bytes, function: int, count: int) -> bytes:
        ser = self._ser
        ser.reset_input_buffer()
        ser.write(request)
        ser.flush()
        want = rtu.reply_length(function, count)
        deadline = time.monotonic() + self.ft.modbus_timeout_s
        reply = bytearray()
        while len(reply) < want and time.monotonic() < deadline:
            reply += ser.read(want - len(reply))
            if len(reply) >= 5 and reply[1] & 0x80:
                break                                       # exception reply: 5 bytes
        if len(reply) < 5:
            raise rtu.ModbusError(
                f"no Modbus reply from slave {self.ft.slave_id} within "
                f"{self.ft.modbus_timeout_s} s ({len(reply)} bytes)")
        return bytes(reply[:5] if reply[1] & 0x80 else reply)

    def _read_registers(self, start: int, count: int) -> list[int]:
        slave = self.ft.slave_id
        reply = self._transact(rtu.read_request(slave, start, count), rtu.FC_READ_HOLDING, count)
        return rtu.parse_read_reply(reply, slave, count)

    def _identify(self) -> None:
        fw = decode_firmware(self._read_registers(FIRMWARE_REGISTER, FIRMWARE_REGISTERS))
        sn = decode_serial(self._read_registers(SERIAL_REGISTER, SERIAL_REGISTERS))
        r = self.report
        if (fw, sn) != (r.firmware, r.serial_number):
            LOGGER.info("FT 300 on %s: firmware %s, serial number %s", self.port, fw, sn)
        r.firmware, r.serial_number, r.firmware_ok = fw, sn, fw.startswith("F")
        if not r.firmware_ok:
            LOGGER.warning("firmware %r does not start with 'F': is this an FT 300?", fw)

    def _start_stream(self) -> None:
        slave = self.ft.slave_id
        reply = self._transact(rtu.write_request(slave, STREAM_REGISTER, [STREAM_START_VALUE]),
                               rtu.FC_WRITE_MULTIPLE, 1)
        rtu.parse_write_reply(reply, slave, STREAM_REGISTER, 1)
        self.parser.reset()
        self.clock.restart()
        self.report.stream_starts += 1

    # -- the stream -------------------------------------------------------------------------
    def _publish(self, frames, arrival_s: float) -> None:
        """Rotate and publish each frame (plain floats: ~10 µs of Python per frame besides
        LCM's send; ``benchmarks/ft300_bridge.py``)."""
        arrival_us = int(arrival_s * 1e6)
        r = self.report
        msg = self._msg
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = self._r
        for frame in frames:
            c = frame.counts
            fx, fy, fz = c[0] / FORCE_SCALE, c[1] / FORCE_SCALE, c[2] / FORCE_SCALE
            tx, ty, tz = c[3] / TORQUE_SCALE, c[4] / TORQUE_SCALE, c[5] / TORQUE_SCALE
            msg.fx = r00 * fx + r01 * fy + r02 * fz
            msg.fy = r10 * fx + r11 * fy + r12 * fz
            msg.fz = r20 * fx + r21 * fy + r22 * fz
            msg.tx = r00 * tx + r01 * ty + r02 * tz
            msg.ty = r10 * tx + r11 * ty + r12 * tz
            msg.tz = r20 * tx + r21 * ty + r22 * tz
            ts = self.clock.stamp(arrival_us, frame.lost_before)
            msg.timestamp = ts
            self._lcm.Publish(self._channel, msg.encode())
            r.frames_published += 1
            if r.first_frame_utime is None:
                r.first_frame_utime = ts
            r.last_frame_utime = ts
            if self.on_publish is not None:
                self.on_publish(ts, decode_ft(msg), arrival_s)

    def _stream(self, until: float) -> None:
        """Read, parse and publish until a gap (raises :class:`_Restart`) or the end."""
        fd = self._ser.fileno()
        started = time.monotonic()
        last_valid: float | None = None
        while not self.stop_requested and time.monotonic() < until:
            # One select and one read per wake-up (pyserial's read costs two of each).
            ready, _, _ = select.select([fd], [], [], self.READ_TIMEOUT_S)
            data = os.read(fd, 4096) if ready else b""
            if ready and not data:
                raise OSError("the port reported data but returned none (hung up?)")
            now = time.monotonic()
            if data:
                frames = self.parser.feed(data)
                if frames:
                    if self._last_frame_t is not None and last_valid is not None:
                        self.report.max_frame_interval_s = max(
                            self.report.max_frame_interval_s, now - self._last_frame_t)
                    self._last_frame_t = last_valid = now
                    self._publish(frames, now)
                    self._backoff = self.ft.backoff_initial_s
                    self._restarts_in_row = 0
            limit = (self.ft.frame_timeout_s if last_valid is not None
                     else self.ft.start_timeout_s)
            if now - (last_valid if last_valid is not None else started) > limit:
                self.report.gaps += 1
                raise _Restart(f"no valid frame for {limit * 1e3:.0f} ms")

    def _error(self, text: str) -> None:
        r = self.report
        r.error_count += 1
        r.errors.append({"t_s": round(time.monotonic() - self._t0, 4), "error": text})
        del r.errors[:-self.MAX_ERRORS]
        LOGGER.warning("ft300-bridge: %s", text)

    def run(self, duration_s: float | None = None, wait_for_port: bool = False
            ) -> BridgeReport:
        """Serve until :attr:`stop_requested` (a signal) or ``duration_s``; return the report.

        Raises :class:`PortError` if the port cannot be opened at start; with
        ``wait_for_port`` a missing port is waited for instead (module docstring)."""
        with realtime_loop(self.config.realtime_priority):
            return self._run(duration_s, wait_for_port)

    def _await_port(self, wait_for_port: bool, until: float) -> bool:
        """:func:`check_port` until the port is there (``wait_for_port``: a missing one is
        checked again with back-off); ``False`` if stopped or out of time meanwhile."""
        r = self.report
        backoff = self.ft.backoff_initial_s
        t_start = time.monotonic()
        try:
            while True:
                try:
                    check_port(self.port)
                except PortMissing:
                    if not wait_for_port:
                        raise
                    if r.port_checks == 0:
                        LOGGER.warning("ft300-bridge: %s: not there; waiting for it to appear "
                                       "(--wait-for-port)", self.port)
                    r.port_checks += 1
                    self._sleep(backoff, until)
                    if self.stop_requested or time.monotonic() >= until:
                        return False
                    backoff = min(2 * backoff, self.ft.backoff_max_s)
                    continue
                if r.port_checks:
                    LOGGER.warning("ft300-bridge: %s appeared after %.1f s", self.port,
                                   time.monotonic() - t_start)
                return True
        finally:
            if r.port_checks:
                r.port_wait_s += time.monotonic() - t_start

    def _run(self, duration_s: float | None, wait_for_port: bool = False) -> BridgeReport:
        self._t0 = time.monotonic()
        until = self._t0 + (duration_s if duration_s is not None else math.inf)
        self._backoff = self.ft.backoff_initial_s
        self._restarts_in_row = 0
        started = False        # the port opened once: from then on, failures reopen it
        r = self.report
        try:
            while not self.stop_requested and time.monotonic() < until:
                if not started and not self._await_port(wait_for_port, until):
                    break
                try:
                    if started:
                        r.reopens += 1
                    try:
                        self._open()
                    except LINK_ERRORS as exc:
                        if started:
                            raise
                        self._close()
                        if wait_for_port and not os.path.exists(self.port):
                            continue        # gone again between the check and the open
                        raise PortError(f"{self.port}: cannot be opened as a serial port "
                                        f"({exc}); {EXPECTED_PORT}") from None
                    started = True
                    self._stop_stream()
                    self._identify()
                    while not self.stop_requested and time.monotonic() < until:
                        try:
                            self._start_stream()
                            self._stream(until)
                        except _Restart as exc:
                            self._restarts_in_row += 1
                            if self._restarts_in_row > self.ft.restart_attempts:
                                raise OSError(f"{exc}; {self.ft.restart_attempts} stream "
                                              "restarts failed") from None
                            r.stream_restarts += 1
                            self._error(f"{exc}: restarting the stream")
                            self._stop_stream()
                except LINK_ERRORS as exc:
                    self._close()
                    if self.stop_requested or time.monotonic() >= until:
                        break
                    self._error(f"{self.port}: {exc}; reopening in {self._backoff:.2f} s")
                    self._restarts_in_row = 0
                    self._sleep(self._backoff, until)
                    self._backoff = min(2 * self._backoff, self.ft.backoff_max_s)
            r.stop_reason = "signal" if self.stop_requested else "duration"
        finally:
            if self._ser is not None:     # leave the sensor in Modbus mode
                with contextlib.suppress(*LINK_ERRORS):
                    self._ser.write(b"\xff" * self.ft.stop_burst_bytes)
                    self._ser.flush()
            self._close()
            r.parser = self.parser.counts.as_dict()
            r.reanchors = self.clock.reanchors
            r.wall_time_s = time.monotonic() - self._t0
        return r

    def _sleep(self, seconds: float, until: float) -> None:
        end = min(time.monotonic() + seconds, until)
        while not self.stop_requested and time.monotonic() < end:
            time.sleep(min(0.01, max(0.0, end - time.monotonic())))




def write_report(path: Path, report: BridgeReport) -> None:
    write_json_atomic(path, report.to_json())
