"""``cowlift fanuc-bridge``: the robot bridge to a FANUC controller over Stream Motion (J519).

Replaces ``cowlift driver-sim`` between ``cowlift run --hardware`` (LCM) and a real CRX (UDP)
or ``cowlift fake-fanuc``::

    COWLIFT_COMMAND ─► CommandGateCore (checks, jitter buffer) ─► JerkShaper ─► Command (UDP)
    Status (UDP) ─► COWLIFT_STATUS, COWLIFT_ROBOT_STATE (and COWLIFT_FT from a v4 status)

Bring-up (REFERENCE.md §7, :meth:`FanucBridge.bring_up`): RMI ``FRC_Connect`` (then the port
it names), ``FRC_Reset``, ``FRC_GetStatus`` (its ``NextSequenceID``: an instruction with a
stale id is dropped silently), ``FRC_Call STREAM_MOTN`` with that id **without waiting for its
reply** (it may come only when the program ends); UDP Stop (defensive), GetCapability (the
sampling rate must equal ``hardware.status_period_s``, else refused naming both; a controller
offering less than version 3 is refused naming its version), the threshold tables (velocity,
acceleration, jerk, per axis), Start with ``min(available_version, hardware.fanuc.max_version,
4)`` (a v4 session gets type 204 with the force/moment, published on the FT channel); then every
status is answered. Over the first ``period_check_statuses`` statuses the period actually
streamed is measured (median arrival interval and ``time_stamp`` step, ms) and refused before
any motion if either is off GetCapability's by more than ``period_tolerance_fraction``. The
controller side must run at the stream's period (one command per status):
``simulation.controller_period_s`` ≠ ``hardware.status_period_s`` is refused before the
bring-up, and the lower quartile of the ``utime`` steps of the controller side's first commands
(its own clock) is checked against T with the same tolerance before any motion (a
controller side at 8 ms behind a 4 ms stream plays each command for two periods: the measured
TCP speed alternates and the overspeed stop trips). The controller side sends commands only
once the robot-state channel says motion is possible, so that check takes its first
:data:`FanucBridge.COMMAND_CHECK_COMMANDS` commands, during which the robot is held where it is
(the plan starts at rest). Motion is
allowed once the period check passed and status bit 0 (ready) has held for
``hardware.fanuc.ready_hold_s``; without that within ``ready_timeout_s`` of the Start the
bridge ends (:class:`ReadyTimeout`, exit 1) with one line naming the status bits and
FRC_GetStatus's program status. The J3 convention is verified on the first status: the pose
the controller reports — the faceplate in FANUC's world frame (origin on J1 at the J2 axis
height; the faceplate is the flange rotated by rpy (180°, −90°, 0);
:mod:`~cowlift_drake.devices.fanuc.pose`) — computed with the model from the received joints
(in ``hardware.fanuc.j3_convention``) must match the status's within ``pose_tolerance_mm`` /
``pose_tolerance_deg``; otherwise the bridge refuses and names the convention that fits.

The tick (:meth:`FanucBridge.tick`, once per status, never on the bridge's own clock): the
status with sequence number s is answered by exactly one command with sequence number s. The
bridge's time is ``t = (s − s₀) · T`` (T = the sampling period): the gate's playback clock
advances by ``(s − s_prev) · T``, so the command stream is timed by the controller's clock and
local scheduling jitter never shows up as jerk. Commands carry the shaped setpoint in degrees
(in the controller's J3 convention), the data-style field 0xFFFF, and ``do_motn_ctrl = 1`` only
while the robot reports ready, no error, no E-stop, no contact stop, and a command stream is
being executed.

Command first (the status → command latency is what the controller sees): after the command
for status s is sent, the tick publishes on LCM, takes up the controller side's new commands
(the gate's checks) and computes the command for status s + 1 — the gate's playback advanced
by T and the shaper stepped, on copies of both. When status s + 1 arrives next in sequence with
motion still possible, that command goes out at once (decode, a few checks, send: 0.1–0.2 ms)
and the copies become the state; otherwise (a skipped status, a hold or its end, the first
command, a splice) the copies are dropped and the command is computed from the status as
before. A command that arrives from the controller side is therefore used from the second
status after it at the latest (≤ one period more than if it were taken up before each
command), well inside the gate's buffer (``hardware.driver_buffer_s``, five periods).

Shaping (:class:`JerkShaper`): per joint, with T the period, the command follows the gate's
setpoint x while

    |v| ≤ f · min(v_table, v_model),  |a| ≤ f · a_table,  |Δa / T| ≤ f · j_table

(f = ``hardware.fanuc.shaping_fraction``; the smallest value of each table over its velocity
bins, full payload): ``v_d = (x − q) / T``, ``a = clamp((v_d − v) / T)``, jerk-clamped, then
``v += a T``, ``q += v T``. A feasible setpoint passes unchanged.

Holds and re-sync: while motion is not possible the command is the measured position with
``do_motn_ctrl = 0``; when it becomes possible again (contact stop cleared; the gate's playback
skips to the newest command, :meth:`CommandGateCore.skip_to_newest`, so the held period is not
replayed with its lag) and when the
first command of a stream is farther from the robot than one period's speed but within
``hardware.start_tolerance_rad`` (the **start splice**), the command moves from the measured
position to the gate's setpoint at ``splice_speed_fraction`` of the model's speed limits while
the gate's playback waits; ``COWLIFT_ROBOT_STATE`` reports motion not possible until then, so
the controller side holds.

Robot-state channel (``hardware.robot_state_channel`` if set, else
``hardware.fanuc.robot_state_channel``; ``lcmt_robot_state``, one per status): ``utime`` as the status, ``joint_name`` = the flag names of
:data:`ROBOT_STATE_FIELDS` and ``joint_position`` their values (1/0, the safety scale 0–1,
the count of sequence gaps).

The first motion: the commands that arrived while motion was not yet possible are not played
back late — the gate's playback skips to the newest (as on a resume), spliced at the splice
speed if that is farther than one period's speed.

The session's end (:data:`~cowlift_drake.link.protocol.BRIDGE_END`): when the bridge stops
(status lost, E-stop, a refusal or ready timeout after the Start, a stop request, ``--duration``,
``--exit-after-idle``) it publishes a robot state with ``bridge_end`` = the reason's code and
motion not possible, and again with every status its shutdown reads; the controller side's
watchdog ends the run with that reason.

Shutdown — stop exactly once (Ctrl-C, SIGTERM, ``--duration``, no command for
``--exit-after-idle``, status lost, E-stop, a refusal or ready timeout): a command still moving is
brought to rest within the shaping limits (statuses answered as usual), then **one** command
with ``is_last_command = 1`` and no command after it; statuses are read, not answered, until
"in motion" (bit 3) clears (at most ``stop_timeout_s``); ``FRC_Abort``, Stop, RMI disconnect;
the JSON report says what happened.
"""

from __future__ import annotations

import copy
import itertools
import logging
import math
import select
import socket
import time
from dataclasses import asdict, dataclass, field

import numpy as np
from drake import lcmt_force_torque, lcmt_iiwa_command
from pydrake.lcm import DrakeLcm, DrakeLcmInterface

from cowlift_drake.devices.driver_sim import TcpPoint
from cowlift_drake.devices.fanuc import stream_motion as sm
from cowlift_drake.devices.fanuc.pose import fanuc_pose
from cowlift_drake.devices.fanuc.rmi import RmiClient
from cowlift_drake.devices.fanuc.shaping import JerkShaper
from cowlift_drake.errors import CowliftError
from cowlift_drake.fileio import write_json_atomic
from cowlift_drake.link.command_gate import CommandGateCore
from cowlift_drake.link.config import (
    J3_CONVENTIONS,
    HardwareConfig,
    hardware_config,
    robot_state_publish_channel,
)
from cowlift_drake.link.protocol import (  # the robot-state codec: re-exported
    ROBOT_STATE_FIELDS as ROBOT_STATE_FIELDS,
)
from cowlift_drake.link.protocol import (
    bridge_end_code,
    decode_command,
    encode_status,
    utime_us,
)
from cowlift_drake.link.protocol import decode_robot_state as decode_robot_state
from cowlift_drake.link.protocol import encode_robot_state as encode_robot_state
from cowlift_drake.link.realtime import realtime_loop
from cowlift_drake.link.watchdog import FaultEvent
from cowlift_drake.scenario import Scenario
from cowlift_drake.workcell import build_workcell_model

LOGGER = logging.getLogger("cowlift_drake.hardware.fanuc")

class FanucBridgeError(CowliftError):
    """The bridge refused to start or lost the controller (the message says why).
    ``exit_code``: what ``cowlift fanuc-bridge`` exits with (2: refused; 1: the bring-up saw no
    ready in time)."""

    exit_code = 2


class ReadyTimeout(FanucBridgeError):
    """No ready within ``hardware.fanuc.ready_timeout_s`` (the message says what was seen)."""

    exit_code = 1


class ReadyLost(FanucBridgeError):
    """Ready dropped during the session, with no contact stop or E-stop, and not back within
    ``hardware.fanuc.ready_timeout_s`` (the message says what was seen)."""

    exit_code = 1


#: The highest Stream Motion version this bridge speaks, and the lowest.
MAX_VERSION, MIN_VERSION = 4, 3


@dataclass
class FanucBridgeReport:
    """What a fanuc-bridge run did (``--report``, JSON)."""

    started: bool = False
    stop_reason: str = ""
    stop_detail: str = ""
    sampling_rate_ms: int = 0
    #: GetCapability's available_version, and the version started.
    available_version: int = 0
    version: int = 0
    #: FRC_GetStatus before FRC_Call (with the NextSequenceID used) and, after a ready
    #: timeout, again then.
    rmi_status: dict = field(default_factory=dict)
    #: The period measured over the first statuses (module docstring): median arrival interval
    #: and median ``time_stamp`` step, ms, and the statuses measured.
    period_check: dict = field(default_factory=dict)
    thresholds: dict = field(default_factory=dict)
    j3_check: dict = field(default_factory=dict)
    statuses: int = 0
    refused_packets: dict = field(default_factory=dict)
    sequence_gaps: int = 0
    sequence_errors: int = 0
    skipped_statuses: int = 0
    commands_sent: int = 0
    motion_commands: int = 0
    #: Motion commands computed after the previous command was sent (the usual period).
    ahead_commands: int = 0
    shaped: int = 0
    splices: int = 0
    gate: dict = field(default_factory=dict)
    events: list = field(default_factory=list)
    shutdown: dict = field(default_factory=dict)
    wall_time_s: float = 0.0
    latency_us: list = field(default_factory=list)


class FanucBridge:
    """The Stream Motion bridge (module docstring) to the controller at ``host``."""

    def __init__(self, scenario: Scenario, host: str, *, port: int | None = None,
                 rmi_port: int | None = None, lcm: DrakeLcmInterface | None = None,
                 config: HardwareConfig | None = None, keep_latency: bool = False,
                 compute_ahead: bool = True):
        self.scenario = scenario
        self.config = cfg = config if config is not None else hardware_config(scenario)
        self.fc = fc = cfg.fanuc
        self.host = host
        self.port = fc.port if port is None else int(port)
        self.rmi_port = fc.rmi_port if rmi_port is None else int(rmi_port)
        self.T = cfg.status_period_s
        self.lcm = lcm if lcm is not None else DrakeLcm(cfg.resolved_url())
        #: The robot model (kept: it owns the plant the kinematics below use).
        self.model = model = build_workcell_model(scenario.directives, packages=scenario.packages)
        plant = model.plant
        self.robot = robot = model.robot
        self.n = n = plant.num_positions(robot)
        lower = plant.GetPositionLowerLimits()[:n]
        upper = plant.GetPositionUpperLimits()[:n]
        self.v_model = plant.GetVelocityUpperLimits()[:n]
        #: The pose the controller reports for model joints (FANUC's world frame, faceplate).
        self.status_pose = fanuc_pose(plant, robot, fc)
        tcp = TcpPoint(plant, plant.GetFrameByName(
            "tcp", plant.GetModelInstanceByName("gripper")), robot)
        self.core = CommandGateCore(n, lower, upper, self.v_model,
                                    scenario.simulation.controller_period_s, cfg, tcp=tcp,
                                    tcp_speed_cap_m_s=scenario.limits.tcp_speed_cap_m_s)
        self._messages: list[lcmt_iiwa_command] = []
        self.lcm.Subscribe(cfg.command_channel,
                           lambda data: self._messages.append(lcmt_iiwa_command.decode(data)))
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect((host, self.port))
        self.counter = sm.PacketCounter()
        self.report = FanucBridgeReport()
        self.rmi: RmiClient | None = None
        self.stop_requested = False
        self.version = 3
        self._coupled = fc.j3_convention == "coupled"
        self.keep_latency = keep_latency
        #: Compute the next period's command after each send (module docstring, "Command
        #: first"); False: every command is computed when its status arrives.
        self.compute_ahead = compute_ahead
        self.x: np.ndarray | None = None
        self.shaper: JerkShaper | None = None
        self.seq0: int | None = None
        self.seq_last: int | None = None
        self.q_meas: np.ndarray | None = None
        self._q_prev: np.ndarray | None = None
        self._last_command_wall: float | None = None
        self._splice = False
        self._motion_possible_prev = False
        self._gap_prev = False
        self._ready_since: float | None = None
        self._ready_since_seq = 0
        self._first: sm.Status | None = None
        #: A v4 status's force is published with every this-many statuses (``_publish``).
        self._ft_every = max(1, math.floor(cfg.ft_period_s / self.T + 1e-9))
        self._t_rx: float | None = None
        self._held_cause = ""
        #: The next period's command, computed after this one was sent (:meth:`tick`).
        self._ahead: tuple | None = None
        #: Wall-clock instant of the Start packet (the ready timeout counts from it).
        self._t_start: float | None = None
        #: Motion has been possible once (the ready wait is over).
        self._ready_reached = False
        #: Since when (bridge time, s) ready has been dropped with no contact stop or E-stop.
        self._not_ready_since: float | None = None
        #: The first statuses' (sequence_no, arrival s, time_stamp ms) for the period check;
        #: None once it passed.
        self._period_samples: list[tuple[int, float, int]] | None = []
        #: The controller side's first commands' ``utime`` (µs) for the command period check
        #: (module docstring); None once it passed.
        self._command_samples: list[int] | None = []
        #: Why the session ends, for the robot-state channel (a value of BRIDGE_END, or "").
        self._end_reason = ""
        self._last: sm.Status | None = None
        self._end_utime = 0

    # ---- small helpers --------------------------------------------------------------------
    def _event(self, t: float, cause: str, detail: str) -> None:
        self.report.events.append(asdict(FaultEvent(round(t, 4), "fanuc", cause, detail)))
        LOGGER.warning("t = %.3f s: fanuc %s: %s", t, cause.replace("_", " "), detail)

    def _recv(self, timeout_s: float) -> bytes | None:
        ready, _, _ = select.select([self.sock], [], [], max(timeout_s, 0.0))
        if not ready:
            return None
        try:
            return self.sock.recv(2048)
        except OSError as exc:      # ICMP port unreachable: nobody listens
            raise FanucBridgeError(f"Stream Motion: {self.host}:{self.port}: {exc}") from None

    def _recv_queued(self) -> bytes | None:
        """A datagram already queued, else None (one non-blocking ``recv``, no ``select``)."""
        try:
            return self.sock.recv(2048, socket.MSG_DONTWAIT)
        except BlockingIOError:
            return None
        except OSError as exc:      # ICMP port unreachable: nobody listens
            raise FanucBridgeError(f"Stream Motion: {self.host}:{self.port}: {exc}") from None

    def _request(self, packet: bytes, decoder, what: str):
        """Send ``packet`` and return the first reply ``decoder`` accepts (others are counted,
        statuses ignored); :class:`FanucBridgeError` after ``reply_timeout_s``."""
        self.sock.send(packet)
        deadline = time.monotonic() + self.fc.reply_timeout_s
        while True:
            data = self._recv(deadline - time.monotonic())
            if data is None:
                raise FanucBridgeError(f"Stream Motion: no {what} reply from {self.host}:{self.port} "
                                  f"within {self.fc.reply_timeout_s:g} s (is STREAM_MOTN "
                                  "running, option J519 installed?)")
            kind = len(data) >= 8 and sm.packet_type(data)
            if kind in (sm.STATUS, sm.STATUS_V4) or (kind == sm.STATUS_V1 and len(data) == 132):
                continue
            got = self.counter.decode(decoder, data)
            if got is not None:
                return got

    def _send_command(self, seq: int, q_model: np.ndarray, motion: bool,
                      last: bool = False) -> None:
        # In degrees, in the controller's J3 convention (j3_to_wire, on plain floats).
        wire = np.asarray(q_model, dtype=float).tolist()
        if self._coupled:
            wire[2] -= wire[1]
        self.sock.send(sm.encode_command(sm.Command(
            seq, [math.degrees(a) for a in wire], is_last=last, do_motion=motion,
            version=self.version,
            data_style=sm.JOINT_DATA if self.version >= 3 else sm.JOINT_DATA_V1)))
        if self.keep_latency and self._t_rx is not None:
            # Status received → its command sent (the publications on LCM come after).
            self.report.latency_us.append((time.perf_counter() - self._t_rx) * 1e6)
            self._t_rx = None
        self.report.commands_sent += 1
        if motion:
            self.report.motion_commands += 1

    # ---- bring-up -------------------------------------------------------------------------
    def bring_up(self) -> sm.Status:
        """The session's start (module docstring); returns the first status."""
        fc = self.fc
        Tc = self.core_period()
        if abs(Tc - self.T) > 1e-9:
            raise FanucBridgeError(
                f"{self.scenario.source}: simulation.controller_period_s is {Tc * 1e3:g} ms but "
                f"hardware.status_period_s is {self.T * 1e3:g} ms: the bridge answers each "
                "status with one command, so the controller side must run at the stream's "
                f"period: set simulation.controller_period_s: {self.T:g}")
        self.rmi = RmiClient(self.host, self.rmi_port, fc.reply_timeout_s)
        self.rmi.connect()
        self.rmi.reset()
        # Every instruction must carry the controller's next SequenceID (one with a stale id
        # is dropped silently and STREAM_MOTN never runs): read it first.
        status = self.rmi.get_status()
        self.report.rmi_status = {"before_call": status}
        self.rmi.call_program(fc.program, status["NextSequenceID"])  # reply: when it ends
        self.sock.send(sm.encode_stop())
        cap = self._request(sm.encode_capability(sm.Capability()), sm.decode_capability,
                            "GetCapability")
        self.report.sampling_rate_ms = cap.sampling_rate_ms
        self.report.available_version = cap.available_version
        if abs(cap.sampling_rate_ms * 1e-3 - self.T) > 1e-9:
            raise FanucBridgeError(
                f"the controller streams every {cap.sampling_rate_ms} ms (GetCapability) but "
                f"hardware.status_period_s is {self.T * 1e3:g} ms: set "
                f"hardware.status_period_s: {cap.sampling_rate_ms * 1e-3:g}")
        if cap.available_version < MIN_VERSION:
            raise FanucBridgeError(
                f"the controller offers Stream Motion version {cap.available_version} only "
                f"(GetCapability available_version); this bridge speaks versions {MIN_VERSION} "
                f"and {MAX_VERSION} (J519 on controller software V9.40P/77 or later): update "
                "the controller's J519 option")
        # The highest version both sides support (a session started at 3 gets type 202).
        self.version = min(cap.available_version, fc.max_version, MAX_VERSION)
        self.report.version = self.version
        tables = {}
        for kind, name in enumerate(("velocity", "acceleration", "jerk")):
            values = []
            for axis in range(1, self.n + 1):
                rep = self._request(sm.encode_threshold_request(sm.ThresholdRequest(axis, kind)),
                                    sm.decode_threshold_reply, f"threshold ({name}, J{axis})")
                table = [x for x in rep.full_payload if x > 0] or [x for x in rep.no_payload
                                                                    if x > 0]
                if not table:
                    raise FanucBridgeError(f"the controller's {name} table for J{axis} is empty")
                values.append(min(table))
            tables[name] = values
        self.report.thresholds = tables
        f = fc.shaping_fraction
        v_lim = f * np.minimum(np.radians(tables["velocity"]), self.v_model)
        a_lim = f * np.radians(tables["acceleration"])
        j_lim = f * np.radians(tables["jerk"])
        self.sock.send(sm.encode_start(self.version))
        self._t_start = time.monotonic()
        try:
            first = self._wait_status(fc.reply_timeout_s, "the first status after Start")
        except FanucBridgeError as exc:
            raise FanucBridgeError(f"{exc}; {self._rmi_summary()}") from None
        self._check_j3(first)
        q = self._measured(first)
        self.shaper = JerkShaper(q, self.T, v_lim, a_lim, j_lim)
        self.x = self.core.initial(q)
        self.seq0 = first.sequence_no
        self.seq_last = first.sequence_no - 1
        self._q_prev = self.q_meas = q
        self._first = self._last = first
        self.report.started = True
        return first

    def _wait_status(self, timeout_s: float, what: str) -> sm.Status:
        deadline = time.monotonic() + timeout_s
        while True:
            data = self._recv(deadline - time.monotonic())
            if data is None:
                raise FanucBridgeError(f"Stream Motion: no status from {self.host}:{self.port} "
                                  f"within {timeout_s:g} s ({what})")
            st = self.counter.decode(sm.decode_status, data)
            if st is not None:
                self.report.statuses += 1
                return st

    def _rmi_summary(self) -> str:
        """What FRC_GetStatus says now, one clause (best effort: the failure if it fails)."""
        if self.rmi is None:
            return "no RMI session"
        try:
            st = self.rmi.get_status()
        except CowliftError as exc:
            return f"FRC_GetStatus failed ({exc})"
        self.report.rmi_status["at_failure"] = st
        running = ("running" if st.get("ProgramStatus") else "not running")
        return (f"FRC_GetStatus: ProgramStatus {st.get('ProgramStatus')} ({self.fc.program} "
                f"{running}?), ServoReady {st.get('ServoReady')}, RMIMotionStatus "
                f"{st.get('RMIMotionStatus')}, TPMode {st.get('TPMode')}, NextSequenceID "
                f"{st.get('NextSequenceID')}")

    @staticmethod
    def status_summary(st: sm.Status | None) -> str:
        """A status's bits as one clause."""
        if st is None:
            return "no status received"
        return (f"status bits: ready {int(st.ready)}, command received "
                f"{int(st.command_received)}, SYSRDY {int(st.sysrdy)}, in motion "
                f"{int(st.in_motion)}; in error {int(st.in_error)}, E-stop {int(st.e_stopped)}, "
                f"TP enabled {int(st.tp_enabled)}, contact stop {st.contact_stop}")

    def _check_period(self) -> None:
        """The period actually streamed (module docstring): from the first
        ``period_check_statuses`` statuses, the median arrival interval and the median
        ``time_stamp`` step per sequence step must agree with ``hardware.status_period_s``
        (= GetCapability's) within ``period_tolerance_fraction``; else refuse."""
        samples = self._period_samples
        arrival, stamp = [], []
        for (s0, t0, m0), (s1, t1, m1) in itertools.pairwise(samples):
            steps = s1 - s0
            if steps >= 1:
                arrival.append((t1 - t0) / steps * 1e3)
                stamp.append(((m1 - m0) & 0xFFFFFFFF) / steps)
        a_ms, s_ms = float(np.median(arrival)), float(np.median(stamp))
        T_ms, tol = self.T * 1e3, self.fc.period_tolerance_fraction
        self.report.period_check.update({"arrival_ms": a_ms, "time_stamp_ms": s_ms,
                                         "statuses": len(samples)})
        bad = [f"{what} {value:.2f} ms" for what, value in
               (("arrival every", a_ms), ("time_stamp steps of", s_ms))
               if abs(value - T_ms) > tol * T_ms]
        if bad:
            raise FanucBridgeError(
                f"the controller streams at another period than it reports: over the first "
                f"{len(samples)} statuses, {' and '.join(bad)}, but GetCapability says "
                f"{self.report.sampling_rate_ms} ms and hardware.status_period_s is "
                f"{T_ms:g} ms (tolerance {tol:g} × the period): check the controller's "
                "Stream Motion sampling rate; refused before any motion")
        self._period_samples = None

    #: How many of the controller side's first commands the command period check takes, and the
    #: quantile of their ``utime`` steps it compares with the period. The stamps are the
    #: controller's clock (k·T in ``cowlift run --hardware``), but its outbox sends the newest
    #: command only: a late update merges two, a step of 2T, most often in the first periods
    #: (seen: the median over the first 5 was 16 ms at 8 ms in 3 of 4 four-process runs). A
    #: controller side at another period has no step near T at all, so the lower quartile over
    #: 15 commands tells the two apart; the robot is held for those 15 periods (60–120 ms,
    #: inside the controller side's 0.25 s start hold, while its plan is still at rest).
    COMMAND_CHECK_COMMANDS = 15
    COMMAND_CHECK_QUANTILE = 0.25

    def _check_command_period(self) -> None:
        """The controller side's command period (module docstring): over its first
        :data:`COMMAND_CHECK_COMMANDS` commands, the lower quartile of the steps of their
        ``utime`` stamps (the controller's clock, so arrival jitter does not count; a merged,
        late command is one step of 2T) must agree with the stream's
        period T within ``period_tolerance_fraction``; else refuse before any motion (until
        then the bridge holds the robot where it is)."""
        u = np.asarray(self._command_samples, dtype=float)
        steps = np.diff(u)
        steps = steps[steps > 0]
        if steps.size == 0:
            return      # not yet two distinct stamps: keep measuring
        c_ms = float(np.quantile(steps, self.COMMAND_CHECK_QUANTILE)) * 1e-3
        T_ms, tol = self.T * 1e3, self.fc.period_tolerance_fraction
        self.report.period_check["command_ms"] = c_ms
        self.report.period_check["commands"] = len(u)
        if abs(c_ms - T_ms) > tol * T_ms:
            raise FanucBridgeError(
                f"the controller side sends a command every {c_ms:.2f} ms (lower quartile of "
                f"the utime steps of its first {len(u)} commands) but the controller streams every "
                f"{T_ms:g} ms (tolerance {tol:g} × the period): run 'cowlift run --hardware' "
                f"with simulation.controller_period_s: {self.T:g}; refused before any motion")
        self._command_samples = None

    def _measured(self, st: sm.Status, convention: str | None = None) -> np.ndarray:
        """The status's joints in the model's convention (rad; j3_from_wire on plain floats)."""
        q = [math.radians(a) for a in st.joints_deg[: self.n]]
        if (convention or self.fc.j3_convention) == "coupled":
            q[2] += q[1]
        return np.array(q)

    def pose_error(self, st: sm.Status, convention: str) -> tuple[float, float]:
        """(position mm, rotation deg) between the status's pose (the faceplate in FANUC's
        world frame) and the same pose computed with the model from the status's joints read
        in ``convention`` (compared as rotations: W and R are degenerate at P = ±90°)."""
        return self.status_pose.error(self._measured(st, convention), st.position[:6])

    def _check_j3(self, st: sm.Status) -> None:
        fc = self.fc
        errors = {c: self.pose_error(st, c) for c in J3_CONVENTIONS}
        self.report.j3_check = {c: {"position_mm": e[0], "rotation_deg": e[1]}
                                for c, e in errors.items()}

        def fits(c: str) -> bool:
            return errors[c][0] <= fc.pose_tolerance_mm and errors[c][1] <= fc.pose_tolerance_deg

        if fits(fc.j3_convention):
            return
        dp, dr = errors[fc.j3_convention]
        others = [c for c in J3_CONVENTIONS if c != fc.j3_convention and fits(c)]
        pose = self.status_pose
        hint = (f"the convention that fits is {others[0]!r}: set hardware.fanuc.j3_convention: "
                f"{others[0]}" if others else "no J3 convention fits: check the robot model, "
                f"FANUC's world frame ({pose.world_source}), the faceplate's rotation "
                f"({pose.faceplate_source}), that the status reports the faceplate (no tool, "
                "not a TCP) and the user frame")
        raise FanucBridgeError(
            f"hardware.fanuc.j3_convention: {fc.j3_convention!r} does not fit the controller: the "
            f"faceplate pose in FANUC's world frame computed from the received joints is "
            f"{dp:.1f} mm / {dr:.2f}° from the status's (tolerance {fc.pose_tolerance_mm:g} mm / "
            f"{fc.pose_tolerance_deg:g}°); {hint}")

    # ---- the tick -------------------------------------------------------------------------
    def motion_possible(self, st: sm.Status) -> bool:
        return (st.ready and not st.in_error and not st.e_stopped and st.contact_stop == 0
                and self._period_samples is None and self._ready_since is not None
                and (self.seq_last - self._ready_since_seq) * self.T >= self.fc.ready_hold_s)

    def tick(self, st: sm.Status) -> None:
        """Answer one status (module docstring): the command first, then everything else."""
        seq = st.sequence_no
        if seq <= self.seq_last:
            # Not newer (replayed or reordered): answering it would break the lockstep.
            self.report.sequence_errors += 1
            return
        if self._first is not None:
            # The first answered status (the newest after the bring-up's checks): the bridge's
            # time starts here.
            self._first = None
            self.seq0, self.seq_last = seq, seq - 1
        steps = seq - self.seq_last
        if steps > 1:
            self.report.sequence_gaps += steps - 1
        self.seq_last = seq
        self._last = st
        t = (seq - self.seq0) * self.T
        if self._period_samples is not None:
            arrival = self._t_rx if self._t_rx is not None else time.perf_counter()
            self._period_samples.append((seq, arrival, st.time_stamp_ms))
            if len(self._period_samples) >= self.fc.period_check_statuses:
                self._check_period()
        if st.ready and self._ready_since is None:
            self._ready_since, self._ready_since_seq = t, seq
        elif not st.ready:
            self._ready_since = None
        now = time.perf_counter()
        possible = self.motion_possible(st)
        self._ready_reached = self._ready_reached or possible
        ahead, self._ahead = self._ahead, None
        if (ahead is not None and possible and steps == 1 and ahead[0] == seq
                and self.core.active(self.x)):
            # The usual period: the command was computed after the previous one was sent.
            _, self.x, self.shaper, target = ahead
            self._send_command(seq, target, True)
            self.report.ahead_commands += 1
            q = self.q_meas = self._measured(st)
            gap = self._command_gap(t, now)
        else:
            q = self.q_meas = self._measured(st)
            gap = self._command_gap(t, now)
            self._answer(st, t, q, steps, possible)
        self._motion_possible_prev = possible
        # After the command: the publications, the controller side's new commands, and the
        # next period's command (used if the next status is the next in sequence, motion
        # still possible and nothing else changed).
        self._publish(st, t, q, steps, possible and not self._splice, gap)
        self._intake(t, now)
        if (self.compute_ahead and possible and self.report.motion_commands
                and not self._splice and self.core.active(self.x)):
            self._ahead = self._next_command(seq + 1, t + self.T)

    def _answer(self, st: sm.Status, t: float, q: np.ndarray, steps: int,
                possible: bool) -> None:
        """The command for ``st`` computed now (holds, transitions, the first command, the
        splice, a period after skipped statuses)."""
        x, core, shaper = self.x, self.core, self.shaper
        if possible and not self._motion_possible_prev and self.report.motion_commands:
            self._event(t, "resume", "motion possible again: re-sync from the measured "
                        "position to the newest command")
            core.skip_to_newest(x)   # the held period is not replayed (no lag after a hold)
            self._start_splice(q)
        if not possible and self._motion_possible_prev:
            self._held_cause = self._cause(st)
            self._event(t, "hold", f"robot: {self._held_cause}")
        if possible and core.active(x) and self._command_samples is None:
            if self.report.motion_commands == 0:
                # The first motion command: where the robot is. The commands that arrived
                # while motion was not yet possible are not played back late: the playback
                # skips to the newest (as on a resume), spliced if that is farther than one
                # period's speed.
                core.skip_to_newest(x)
                if not self._splice and np.any(np.abs(x[core.sp] - shaper.q)
                                               > self.v_model * self.T):
                    self._start_splice(q)
                target = shaper.q
            elif self._splice:
                target = self._splice_step(steps)
            else:
                core.play(x, t, self.T * steps)
                target = shaper.step(x[core.sp], steps)
            self._send_command(st.sequence_no, target, True)
        else:
            shaper.reset(q)
            self._send_command(st.sequence_no, q, False)

    def _next_command(self, seq: int, t: float) -> tuple:
        """``(seq, gate state, shaper, command)`` for status ``seq`` at time ``t`` if it is the
        next one: the gate's playback and the shaper stepped one period on copies (the
        originals stay as they are in case it is not)."""
        x = self.x.copy()
        shaper = copy.copy(self.shaper)
        self.core.play(x, t, self.T)
        return seq, x, shaper, shaper.step(x[self.core.sp])

    def _command_gap(self, t: float, now: float) -> bool:
        """No command from the controller side for ``command_timeout_s`` (reported once)."""
        gap = (self._last_command_wall is not None
               and now - self._last_command_wall > self.fc.command_timeout_s)
        if gap and not self._gap_prev:
            self._event(t, "command_gap", f"no command for more than "
                        f"{self.fc.command_timeout_s:g} s (hardware.fanuc.command_timeout_s): "
                        "the gate holds its last setpoint (shaped stop); motion reported not "
                        "possible")
        elif self._gap_prev and not gap:
            self._event(t, "commands_resumed", "commands arrive again")
        self._gap_prev = gap
        return gap

    def _intake(self, t: float, now: float) -> None:
        """The controller side's commands that arrived: checked into the gate's buffer (or
        the start of a splice)."""
        self.lcm.HandleSubscriptions(0)
        if self._command_samples is not None and self._messages:
            self._command_samples.extend(m.utime for m in self._messages)
            if len(self._command_samples) >= self.COMMAND_CHECK_COMMANDS:
                self._check_command_period()
        for msg in self._messages:
            if self._splice_candidate(msg):
                continue
            self.core.receive(msg, self.x, t)
            self._last_command_wall = now
        self._messages.clear()

    def _cause(self, st: sm.Status) -> str:
        if st.e_stopped:
            return "e_stop"
        if st.contact_stop:
            return "contact_stop"
        if st.in_error:
            return "in_error"
        return "not_ready"

    def _splice_candidate(self, msg: lcmt_iiwa_command) -> bool:
        """A stream's first command that is farther than one period's speed from the robot
        but within the start tolerance: make it the gate's starting point and splice."""
        x, core = self.x, self.core
        if core.active(x) or msg.num_joints != self.n:
            return False
        q, _ = decode_command(msg, self.n, self.config.fanuc_j3_convention)
        if q is None:
            return False
        d = np.abs(q - x[core.sp])
        if np.all(d <= self.v_model * self.core_period()) or np.any(
                d > self.config.start_tolerance_rad):
            return False
        x[core.sp] = q
        core.receive(msg, x, (self.seq_last - self.seq0) * self.T)
        self._start_splice(self.q_meas)
        self._last_command_wall = time.perf_counter()
        self._event((self.seq_last - self.seq0) * self.T, "splice",
                    f"first command {np.max(d) * 1e3:.1f} mrad from the robot: splicing at "
                    f"{self.fc.splice_speed_fraction:g} × the speed limits")
        return True

    def core_period(self) -> float:
        return self.scenario.simulation.controller_period_s

    def _start_splice(self, q: np.ndarray) -> None:
        self._splice = True
        self.report.splices += 1
        self.shaper.reset(q)
        self._v_lim_full = self.shaper.v_lim.copy()
        self.shaper.v_lim = np.minimum(self._v_lim_full,
                                       self.fc.splice_speed_fraction * self.v_model)

    #: The splice ends when the command is this close to the gate's setpoint (rad) and this
    #: slow (rad/s).
    SPLICE_DONE_RAD, SPLICE_DONE_RAD_S = 1e-6, 1e-4

    def _splice_step(self, steps: int) -> np.ndarray:
        """Move the command toward the gate's (waiting) setpoint, shaped, at the splice speed."""
        target = self.x[self.core.sp]
        sh = self.shaper
        q = sh.step(target, steps)
        if (np.max(np.abs(target - q)) <= self.SPLICE_DONE_RAD
                and np.max(np.abs(sh.v)) <= self.SPLICE_DONE_RAD_S):
            sh.v_lim = self._v_lim_full
            self._splice = False
            # The playback waited during the splice: do not replay that time with its lag.
            self.core.skip_to_newest(self.x, move_setpoint=False)
            self._event((self.seq_last - self.seq0) * self.T, "splice_done",
                        "the command reached the controller's setpoint")
        return q

    def _publish(self, st: sm.Status, t: float, q: np.ndarray, steps: int, possible: bool,
                 gap: bool) -> None:
        cfg = self.config
        utime = utime_us(self.T * st.sequence_no)
        dt = self.T * max(steps, 1)
        v = (q - self._q_prev) / dt
        self._q_prev = q
        msg = encode_status(utime, q, v, self.shaper.q, cfg.fanuc_j3_convention)
        self.lcm.Publish(cfg.status_channel, msg.encode())
        flags = self._robot_flags(st, possible and not gap)
        self.lcm.Publish(robot_state_publish_channel(cfg), encode_robot_state(utime, flags).encode())
        # A v4 status carries the force: it goes out with every k-th status, k = ⌊T_ft / T⌋
        # (≥ 1), so the stamps step evenly by k·T ≤ T_ft (T = 4 ms, T_ft = 10 ms: every 8 ms;
        # T = 8 ms: every status). Slots of T_ft would make uneven steps (8 and 16 ms at
        # T = 8 ms) that a receiver counts as missing messages.
        if st.force is not None and st.sequence_no % self._ft_every == 0:
            ft = lcmt_force_torque()
            ft.timestamp = utime
            ft.fx, ft.fy, ft.fz, ft.tx, ft.ty, ft.tz = (float(a) for a in st.force)
            self.lcm.Publish(cfg.ft_channel, ft.encode())

    def _robot_flags(self, st: sm.Status, possible: bool, end: str = "") -> dict[str, float]:
        """The robot-state flags of status ``st`` (``bridge_end``: the code of ``end``, if
        the session ends)."""
        return {"e_stop": float(st.e_stopped), "in_error": float(st.in_error),
                "motion_possible": float(possible), "contact_stop": float(st.contact_stop),
                "safety_scale": st.safety_scale,
                "sequence_gaps": float(self.report.sequence_gaps), "ready": float(st.ready),
                "bridge_end": float(bridge_end_code(end)) if end else 0.0}

    # ---- running --------------------------------------------------------------------------
    def run(self, duration_s: float | None = None, idle_exit_s: float | None = None
            ) -> FanucBridgeReport:
        """Bring up, tick until a stop condition (module docstring), tell the controller side
        why the session ends (robot-state ``bridge_end``), shut down; the report. A refusal
        or a ready timeout is raised after the shutdown (:class:`FanucBridgeError`)."""
        wall0 = time.perf_counter()
        failure: FanucBridgeError | None = None
        try:
            self.bring_up()
            with realtime_loop(self.config.realtime_priority):
                self._loop(duration_s, idle_exit_s)
        except FanucBridgeError as exc:
            failure = exc
            reason = ("ready_timeout" if isinstance(exc, ReadyTimeout) else
                      "ready_lost" if isinstance(exc, ReadyLost) else None)
            self.report.stop_reason = self.report.stop_reason or reason or "refused"
            self.report.stop_detail = str(exc)
            self._end_reason = self._end_reason or reason or "bridge_refused"
        finally:
            self.report.wall_time_s = time.perf_counter() - wall0
        if not self.report.started:
            self._close()
            raise failure
        self._announce_end()
        self._shutdown()
        if failure is not None:
            raise failure
        return self.report

    def _loop(self, duration_s: float | None, idle_exit_s: float | None) -> None:
        fc = self.fc
        while True:
            if self.stop_requested:
                self.report.stop_reason = "stopped"
                self._end_reason = "bridge_stopped"
                return
            data = self._recv(fc.stream_timeout_s)
            if data is None:
                self.report.stop_reason = "status_lost"
                self.report.stop_detail = (f"no status for {fc.stream_timeout_s:g} s "
                                           f"(last sequence_no {self.seq_last})")
                self._event((self.seq_last - self.seq0) * self.T, "status_lost",
                            self.report.stop_detail)
                self._end_reason = "status_lost"
                return
            self._t_rx = time.perf_counter()
            st = self._newest_status(data)
            if st is None:
                continue
            self.tick(st)
            t = (self.seq_last - self.seq0) * self.T
            if st.e_stopped:
                self.report.stop_reason = "e_stop"
                self.report.stop_detail = "the controller reports an E-stop"
                if not any(e["cause"] == "e_stop" for e in self.report.events):
                    self._event(t, "e_stop", "the controller reports an E-stop; ending")
                self._publish_until(0.3)
                self._end_reason = "e_stop"
                return
            if (not self._ready_reached
                    and time.monotonic() - self._t_start > fc.ready_timeout_s):
                self._ready_timeout(st)
            self._check_ready_kept(st, t)
            if duration_s is not None and t >= duration_s:
                self.report.stop_reason = "duration"
                self._end_reason = "bridge_stopped"
                return
            last = self._last_command_wall
            if idle_exit_s is not None and last is not None and \
                    time.perf_counter() - last > idle_exit_s:
                self.report.stop_reason = "idle"
                self._end_reason = "bridge_stopped"
                return

    def _ready_timeout(self, st: sm.Status) -> None:
        """No ready within ``ready_timeout_s`` (raises :class:`ReadyTimeout`, one line)."""
        fc = self.fc
        held = (f"ready held {(self.seq_last - self._ready_since_seq) * self.T:.2f} s of "
                f"hardware.fanuc.ready_hold_s = {fc.ready_hold_s:g} s"
                if self._ready_since is not None else "ready never set")
        period = ("; the period check has not passed"
                  if self._period_samples is not None and st.ready else "")
        raise ReadyTimeout(
            f"no ready within hardware.fanuc.ready_timeout_s = {fc.ready_timeout_s:g} s after "
            f"Start ({held}{period}): {self.status_summary(st)}; {self._rmi_summary()}")

    def _check_ready_kept(self, st: sm.Status, t: float) -> None:
        """After the first motion, ready (bit 0) dropped with no contact stop (which clears
        by itself) and no E-stop may come back within ``ready_timeout_s``; else the session is
        over — a controller stops with ready dropped when the commands stopped for longer
        than it coasts (REFERENCE §7), or on an alarm — and the bridge ends it (raises
        :class:`ReadyLost`, one line) instead of holding the controller side forever."""
        if not self._ready_reached or st.ready or st.contact_stop or st.e_stopped:
            self._not_ready_since = None
            return
        if self._not_ready_since is None:
            self._not_ready_since = t
            return
        lost_s = t - self._not_ready_since
        if lost_s > self.fc.ready_timeout_s:
            raise ReadyLost(
                f"ready dropped {lost_s:.1f} s ago during the session and did not come back "
                f"within hardware.fanuc.ready_timeout_s = {self.fc.ready_timeout_s:g} s, with "
                f"no contact stop or E-stop ({self.status_summary(st)}; "
                f"{self._rmi_summary()}): restart the session (the controller stops with ready "
                "dropped after commands stop for longer than it coasts, or on an alarm)")

    def _newest_status(self, data: bytes) -> sm.Status | None:
        """The newest valid status among ``data`` and every datagram already queued: when the
        bridge fell behind, only the newest is answered (the older ones are counted as
        ``skipped_statuses``; answering them would be too late anyway)."""
        newest = None
        while data is not None:
            st = self.counter.decode(sm.decode_status, data)
            if st is not None:
                self.report.statuses += 1
                if newest is not None:
                    self.report.skipped_statuses += 1
                newest = st
            data = self._recv_queued()
        return newest

    def _publish_until(self, seconds: float) -> None:
        """Keep answering statuses for ``seconds`` (so the controller side sees the state)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            data = self._recv(self.fc.stream_timeout_s)
            if data is None:
                return
            st = self.counter.decode(sm.decode_status, data)
            if st is not None:
                self.report.statuses += 1
                self.tick(st)

    def _announce_end(self, st: sm.Status | None = None) -> None:
        """Tell the controller side why the session ends: a robot-state message with
        ``bridge_end`` = the reason's code and motion not possible (module docstring), stamped
        as status ``st`` (default: the last one, plus one period). Sent once when the session
        ends and again with every status the shutdown reads (LCM is UDP, and a subscriber may
        keep one message between its reads)."""
        if not self._end_reason or self._last is None:
            return
        st = st if st is not None else self._last
        # Newer than everything published before (a status, or an earlier announcement).
        self._end_utime = max(self._end_utime + 1,
                              utime_us(self.T * max(st.sequence_no, self.seq_last + 1)))
        self.lcm.Publish(robot_state_publish_channel(self.config), encode_robot_state(
            self._end_utime, self._robot_flags(st, False, self._end_reason)).encode())
        self.report.shutdown["announced"] = self._end_reason

    def _next_status(self, deadline: float) -> sm.Status | None:
        """The newest status that arrives before ``deadline`` (None: none did)."""
        while time.monotonic() < deadline:
            data = self._recv(min(self.fc.stream_timeout_s, deadline - time.monotonic()))
            if data is None:
                return None
            st = self._newest_status(data)
            if st is not None:
                self._announce_end(st)
                return st
        return None

    #: Braking before the last command ends when every joint of the command is this slow
    #: (rad/s).
    BRAKE_DONE_RAD_S = 1e-4

    def _shutdown(self) -> None:
        """Stop exactly once (REFERENCE §7): a command still moving is first brought to rest
        within the shaping limits (statuses answered as usual); then **one** command with
        ``is_last_command = 1`` and no command after it; wait for status bit 3 (in motion) to
        clear; FRC_Abort; the Stop packet; RMI disconnect. Bounded by ``stop_timeout_s``."""
        info = self.report.shutdown
        info.update({"braked_periods": 0, "last_command_sent": False,
                     "in_motion_cleared": False, "aborted": False, "stop_sent": False})
        try:
            deadline = time.monotonic() + self.fc.stop_timeout_s
            st = self._next_status(deadline)
            sh = self.shaper
            # 1. Bring a moving command to rest (shaped), while the robot may move.
            stop_at = None
            while (st is not None and sh is not None and self.motion_possible(st)
                   and self.report.motion_commands
                   and np.max(np.abs(sh.v)) > self.BRAKE_DONE_RAD_S):
                if stop_at is None:
                    stop_at = sh.stopping_point()
                    sh.retarget(stop_at)
                steps = max(st.sequence_no - self.seq_last, 1)
                self.seq_last = st.sequence_no
                self._send_command(st.sequence_no, sh.step(stop_at, steps), True)
                info["braked_periods"] += 1
                st = self._next_status(deadline)
            # 2. The one last command, at the command's (resting) position.
            if st is not None:
                q = sh.q if sh is not None else self._measured(st)
                self._send_command(st.sequence_no, q, self.motion_possible(st), last=True)
                info["last_command_sent"] = True
                info["last_command_sequence_no"] = st.sequence_no
            # 3. Statuses are read, not answered, until "in motion" clears.
            while st is not None:
                st = self._next_status(deadline)
                if st is not None and not st.in_motion:
                    info["in_motion_cleared"] = True
                    break
        except (OSError, FanucBridgeError) as exc:
            info["error"] = str(exc)
        self._close(info)

    def _close(self, info: dict | None = None) -> None:
        info = info if info is not None else {}
        if self.rmi is not None:
            try:
                self.rmi.abort()
                info["aborted"] = True
            except CowliftError as exc:
                info["abort_error"] = str(exc)
        try:
            self.sock.send(sm.encode_stop(self.version))
            info["stop_sent"] = True
        except OSError:
            pass
        if self.rmi is not None:
            self.rmi.close()
        self.sock.close()
        self.report.refused_packets = dict(self.counter.counts)
        self.report.shaped = self.shaper.limited if self.shaper is not None else 0
        if self.x is not None:
            self.report.gate = self.core.counts(self.x)
            self.report.events.extend(asdict(e) for e in self.core.events)


def write_report(path, report: FanucBridgeReport) -> None:
    d = asdict(report)
    if d.get("latency_us"):
        lat = np.asarray(d["latency_us"])
        d["latency_us"] = {"p50": float(np.percentile(lat, 50)),
                           "p99": float(np.percentile(lat, 99)), "max": float(lat.max()),
                           "n": int(lat.size)}
    write_json_atomic(path, d, default=None, permissions=None)


