"""``cowlift fanuc-bridge``: the robot bridge to a FANUC controller over Stream Motion (J519).

Replaces ``cowlift driver-sim`` between ``cowlift run --hardware`` (LCM) and a real CRX (UDP)
or ``cowlift fake-fanuc``::

    COWLIFT_COMMAND ─► CommandGateCore (checks, jitter buffer) ─► JerkShaper ─► Command (UDP)
    Status (UDP) ─► COWLIFT_STATUS, COWLIFT_ROBOT_STATE (and COWLIFT_FT from a v4 status)

Bring-up (REFERENCE.md §7, :meth:`FanucBridge.bring_up`): RMI ``FRC_Connect`` (then the port
it names), ``FRC_Reset``, ``FRC_Call STREAM_MOTN`` **without waiting for its reply** (it may
come only when the program ends); UDP Stop (defensive), GetCapability (the sampling rate must
equal ``hardware.status_period_s``, else refused naming both; version 1 if that is all the
controller has), the threshold tables (velocity, acceleration, jerk, per axis), Start; then
every status is answered, and motion is allowed once status bit 0 (ready) has held for
``hardware.fanuc.ready_hold_s``. The J3 convention is verified on the first status: the pose
the controller reports — the faceplate in FANUC's world frame (origin on J1 at the J2 axis
height; the faceplate is the flange rotated by rpy (180°, −90°, 0);
:mod:`~cowlift_drake.hardware.fanuc_pose`) — computed with the model from the received joints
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

Shutdown (Ctrl-C, SIGTERM, ``--duration``, no command for ``--exit-after-idle``, status lost
or E-stop): every status is answered with ``is_last_command = 1`` at the current command
until "in motion" clears (at most ``stop_timeout_s``), ``FRC_Abort``, Stop, RMI
disconnect; the JSON report says what happened.
"""

from __future__ import annotations

import copy
import logging
import math
import select
import signal
import socket
import time
from dataclasses import asdict, dataclass, field

import numpy as np
from drake import lcmt_force_torque, lcmt_iiwa_command
from pydrake.lcm import DrakeLcm, DrakeLcmInterface

from cowlift_drake.errors import CowliftError
from cowlift_drake.fileio import write_json_atomic
from cowlift_drake.hardware import stream_motion as sm
from cowlift_drake.hardware.command_gate import CommandGateCore
from cowlift_drake.hardware.config import (
    J3_CONVENTIONS,
    HardwareConfig,
    hardware_config,
    robot_state_publish_channel,
)
from cowlift_drake.hardware.driver_sim import TcpPoint
from cowlift_drake.hardware.fanuc_pose import fanuc_pose
from cowlift_drake.hardware.protocol import (  # the robot-state codec: re-exported
    ROBOT_STATE_FIELDS as ROBOT_STATE_FIELDS,
)
from cowlift_drake.hardware.protocol import decode_command, encode_status, utime_us
from cowlift_drake.hardware.protocol import decode_robot_state as decode_robot_state
from cowlift_drake.hardware.protocol import encode_robot_state as encode_robot_state
from cowlift_drake.hardware.realtime import realtime_loop
from cowlift_drake.hardware.rmi import RmiClient
from cowlift_drake.hardware.shaping import JerkShaper
from cowlift_drake.hardware.watchdog import FaultEvent
from cowlift_drake.scenario import Scenario
from cowlift_drake.workcell import build_workcell_model

LOGGER = logging.getLogger("cowlift_drake.hardware.fanuc")

class FanucBridgeError(CowliftError):
    """The bridge refused to start or lost the controller (the message says why)."""


@dataclass
class FanucBridgeReport:
    """What a fanuc-bridge run did (``--report``, JSON)."""

    started: bool = False
    stop_reason: str = ""
    stop_detail: str = ""
    sampling_rate_ms: int = 0
    version: int = 0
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
        self.model = model = build_workcell_model(scenario.directives)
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
        self._ft_slot = -1
        self._t_rx: float | None = None
        self._held_cause = ""
        #: The next period's command, computed after this one was sent (:meth:`tick`).
        self._ahead: tuple | None = None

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
        self.rmi = RmiClient(self.host, self.rmi_port, fc.reply_timeout_s)
        self.rmi.connect()
        self.rmi.reset()
        self.rmi.call_program(fc.program)          # its reply comes when the program ends
        self.sock.send(sm.encode_stop())
        cap = self._request(sm.encode_capability(sm.Capability()), sm.decode_capability,
                            "GetCapability")
        self.report.sampling_rate_ms = cap.sampling_rate_ms
        if abs(cap.sampling_rate_ms * 1e-3 - self.T) > 1e-9:
            raise FanucBridgeError(
                f"the controller streams every {cap.sampling_rate_ms} ms but "
                f"hardware.status_period_s is {self.T * 1e3:g} ms: set "
                f"hardware.status_period_s: {cap.sampling_rate_ms * 1e-3:g}")
        self.version = 1 if cap.available_version == 1 else 3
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
        first = self._wait_status(fc.reply_timeout_s, "the first status after Start")
        self._check_j3(first)
        q = self._measured(first)
        self.shaper = JerkShaper(q, self.T, v_lim, a_lim, j_lim)
        self.x = self.core.initial(q)
        self.seq0 = first.sequence_no
        self.seq_last = first.sequence_no - 1
        self._q_prev = self.q_meas = q
        self._first = first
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
                and self._ready_since is not None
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
        t = (seq - self.seq0) * self.T
        if st.ready and self._ready_since is None:
            self._ready_since, self._ready_since_seq = t, seq
        elif not st.ready:
            self._ready_since = None
        now = time.perf_counter()
        possible = self.motion_possible(st)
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
        if possible and core.active(x):
            if self.report.motion_commands == 0:
                target = shaper.q                # the first motion command: where it is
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
        flags = {"e_stop": float(st.e_stopped), "in_error": float(st.in_error),
                 "motion_possible": float(possible and not gap),
                 "contact_stop": float(st.contact_stop), "safety_scale": st.safety_scale,
                 "sequence_gaps": float(self.report.sequence_gaps), "ready": float(st.ready)}
        self.lcm.Publish(robot_state_publish_channel(cfg), encode_robot_state(utime, flags).encode())
        slot = math.floor(t / cfg.ft_period_s + 1e-9)
        if st.force is not None and slot != self._ft_slot:
            self._ft_slot = slot
            ft = lcmt_force_torque()
            ft.timestamp = utime
            ft.fx, ft.fy, ft.fz, ft.tx, ft.ty, ft.tz = (float(a) for a in st.force)
            self.lcm.Publish(cfg.ft_channel, ft.encode())

    # ---- running --------------------------------------------------------------------------
    def run(self, duration_s: float | None = None, idle_exit_s: float | None = None
            ) -> FanucBridgeReport:
        """Bring up, tick until a stop condition (module docstring), shut down; the report."""
        wall0 = time.perf_counter()
        try:
            self.bring_up()
            with realtime_loop(self.config.realtime_priority):
                self._loop(duration_s, idle_exit_s)
        except FanucBridgeError as exc:
            self.report.stop_reason = self.report.stop_reason or "refused"
            self.report.stop_detail = str(exc)
            if not self.report.started:
                self._close()
                raise
        finally:
            self.report.wall_time_s = time.perf_counter() - wall0
        self._shutdown()
        return self.report

    def _loop(self, duration_s: float | None, idle_exit_s: float | None) -> None:
        fc = self.fc
        while True:
            if self.stop_requested:
                self.report.stop_reason = "stopped"
                return
            data = self._recv(fc.stream_timeout_s)
            if data is None:
                self.report.stop_reason = "status_lost"
                self.report.stop_detail = (f"no status for {fc.stream_timeout_s:g} s "
                                           f"(last sequence_no {self.seq_last})")
                self._event((self.seq_last - self.seq0) * self.T, "status_lost",
                            self.report.stop_detail)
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
                return
            if duration_s is not None and t >= duration_s:
                self.report.stop_reason = "duration"
                return
            last = self._last_command_wall
            if idle_exit_s is not None and last is not None and \
                    time.perf_counter() - last > idle_exit_s:
                self.report.stop_reason = "idle"
                return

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

    def _shutdown(self) -> None:
        """Last command, wait for "in motion" to clear, FRC_Abort, Stop (module docstring)."""
        info = {"last_command_sent": False, "in_motion_cleared": False, "aborted": False,
                "stop_sent": False}
        try:
            deadline = time.monotonic() + self.fc.stop_timeout_s
            sent = 0
            while time.monotonic() < deadline:
                data = self._recv(min(self.fc.stream_timeout_s, deadline - time.monotonic()))
                if data is None:
                    break
                st = self._newest_status(data)
                if st is None:
                    continue
                q = self.shaper.q if self.shaper is not None else self._measured(st)
                # Every answer carries the last-command flag until the motion has ended (one
                # answer may be too late to count).
                self._send_command(st.sequence_no, q, False, last=True)
                sent += 1
                info["last_command_sent"] = True
                if sent > 1 and not st.in_motion:
                    info["in_motion_cleared"] = True
                    break
        except (OSError, FanucBridgeError) as exc:
            info["error"] = str(exc)
        self._close(info)
        self.report.shutdown = info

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


def install_stop_handlers(bridge: FanucBridge) -> None:
    """SIGTERM and SIGINT end the run with the clean shutdown."""

    def handler(_signum, _frame):
        bridge.stop_requested = True

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
