"""``cowlift fake-fanuc``: a simulated FANUC controller speaking Stream Motion and RMI.

The test double of a real R-30iB Mini Plus running ``STREAM_MOTN`` (REFERENCE.md §7), on
loopback, behind the real wire protocols (:mod:`~cowlift_drake.devices.fanuc.stream_motion` over
UDP, :mod:`~cowlift_drake.devices.fanuc.rmi` JSON lines over TCP). The robot behind it is the
simulated station (plant, joint driver, partner), as in ``cowlift driver-sim``.

Session (one peer; the first Start fixes it, a Start from anyone else is refused and counted)::

    RMI FRC_Connect → PortNumber; FRC_Initialize; FRC_GetStatus → NextSequenceID
        · FRC_Call STREAM_MOTN with that id (reply when it ends; another id: dropped, no reply)
    UDP Stop (ignored while idle) · GetCapability → sampling rate, available version (1, 3, 4)
        · threshold requests → the fake's tables · Start (version ≤ available, else MOTN-607)
        → one status per period (type 204 with the wrench only to a version-4 session)
    status k (sequence_no k) ─► exactly one command with sequence_no k before status k + 1
    is_last_command → motion ends, "in motion" clears; Stop → streaming ends;
    FRC_Abort → the program ends (its FRC_Call reply is sent then)

The facts (REFERENCE.md §7, from FANUC's driver, airo-fanuc and the J519 dissector): the
version negotiation and the v4 status only after a Start at 4 (``stream.cpp``); the RMI
sequence ids (FRC_GetStatus's ``NextSequenceID``; a stale one dropped silently; persisting
across sessions, airo-fanuc); a Start while STREAM_MOTN is not running streams statuses but
ready never comes; ``time_stamp`` is the controller's clock in ms (it shows the period actually
streamed; ``stream_ms`` injects a controller that streams at another period than GetCapability
says); stop exactly once (one ``is_last_command``, no command after it, then FRC_Abort and Stop
once "in motion" cleared). Deviations from these by the peer are counted in the report's
``deviations`` (``command_after_last``, ``abort_in_motion``, ``stop_in_motion``,
``stale_sequence_id``, ``version``).

Every period T (``sampling_ms``, wall clock): the commands that arrived are checked — the
sequence number must be that of the last status (a newer one or a second one: alarm MOTN-601,
in error, not ready; one answering the status before, i.e. one period late: counted as
``late`` and executed in this period unless the on-time one comes too, which then wins; an
older one: dropped, counted as ``stale``), the
joint-data field must be 0xFFFF (v3) / 1 (v1) (else alarm: the controller would read
XYZWPR), joints finite and within the joint limits; a motion command (``do_motn_ctrl`` while
ready) is checked against the threshold tables: per joint, with Δ over one period,

    v = Δq / T,  a = Δv / T,  j = Δa / T   against   v_max, a_max, j_max (deg/s, /s², /s³)

``alarm`` mode: an excess is an alarm (MOTN-721/722: in error, the robot stops where it was);
``smooth`` mode: a command beyond the tables is smoothed (REFERENCE §7: newer firmware smooths
the commands that *exceed* them) — the controller's limited interpolation from where its
interpolator is, until it has caught up with the commands (counted) — and a command within them
is executed as it is. With no command for a period
the robot **coasts** at the last commanded velocity for ``coast_s``, then stops with the ready
bit dropped (the session must be restarted). The simulation's clock starts with the first
motion command (the partner and the controller side start together, as with ``driver-sim``).

Timing: status k + 1 leaves at the period's deadline (``t₀ + k T``, wall clock), like a real
controller's. The simulation step of period k (about 1 ms with the partner) runs as soon as
period k has its on-time command, inside the wait for the deadline, not after it (a step taken
at the deadline delayed every status by its duration, leaving the peer T minus that to answer);
without an on-time command it runs at the deadline. For a peer that keeps to the protocol nothing
changes; a second command for the same status (MOTN-601) then takes effect from the next period. The report's ``timing`` gives, per period,
deadline → status sent, status → its command (as received here) and the simulation step (p50,
p99, max in ms); ``commands.stalls`` counts periods whose deadline this process itself missed
by more than a period (the clock then restarts: no burst of statuses).

Status: sequence number, bits (ready, command received, SYSRDY, in motion; in error,
E-stopped; contact stop), the pose as a controller reports it (REFERENCE.md §7, "The status pose
is in FANUC's frames, not the URDF's"; :mod:`~cowlift_drake.devices.fanuc.pose`): the
faceplate (no tool) — the model's flange rotated by rpy (180°, −90°, 0) — in FANUC's world frame,
whose origin is on the J1 axis at the height of the J2 axis (0.370 m above the base mounting
plane on the CRX-30iA/25iA), X, Y, Z mm; W, P, R deg with R = Rz(R)·Ry(P)·Rx(W) (at all-zero
joints a CRX-25iA reports (930, −185, 950) mm, (180, −90, 0)°); the frames are the model's
``fanuc_world`` / ``faceplate`` or ``hardware.fanuc.world_offset_m`` / ``faceplate_rpy_deg``,
as the bridge's. Then the joint angles in degrees in the
configured J3 convention (``coupled``: J3 = q3 − q2), the safety scale (1, or
``contact_scale`` during a contact stop), and with ``version4`` the wrist wrench (v4 packet).

Injected faults (times in simulation time, from the first motion): E-stop (robot stops at
once, E-stopped + in error, the program ends; FRC_Reset clears the error after the window),
contact stop (robot stops, contact stop = STOP, not ready, for the window; then ready again;
the first motion command after it is checked from the joint angles the statuses report, as the
session's first one is — REFERENCE §7: "the first command is the current joint_angle" — not
from the position held during the stop, from which the simulated servo is deflected by the
partner's push and the residual of its PD: 0.43 mrad of J2 at 8 ms, 2.5–8 × the jerk table for
a command from there),
version-1-only (a v3 Start is refused with MOTN-607, counted), threshold tables reported at
``table_scale`` × the limits checked (so that a command within the tables is beyond the limits:
the limit mode's alarm or smoothing end to end).
"""

from __future__ import annotations

import json
import logging
import math
import select
import socket
import threading
import time
from dataclasses import asdict, dataclass, field

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from cowlift_drake.devices.driver_sim import add_simulated_partner
from cowlift_drake.devices.fanuc import stream_motion as sm
from cowlift_drake.devices.fanuc.pose import fanuc_pose
from cowlift_drake.devices.fanuc.rmi import RmiError, decode_line, encode_line
from cowlift_drake.devices.fanuc.shaping import JerkShaper
from cowlift_drake.errors import CowliftError
from cowlift_drake.link.config import hardware_config
from cowlift_drake.link.realtime import realtime_loop
from cowlift_drake.planning.timing import DEFAULT_JOINT_ACCELERATION_RAD_S2
from cowlift_drake.scenario import Scenario
from cowlift_drake.station.simulated import (
    MakeStation,
    get_plant,
    set_initial_configuration,
    with_welded_part,
)

LOGGER = logging.getLogger("cowlift_drake.devices.fanuc.fake")

Window = tuple[float, float]

#: The simulation advances to ``(k − PERIOD_EDGE_FRACTION) T`` at the end of period k: far
#: above the rounding of ``k T`` (1e-16 relative), far below a plant step.
PERIOD_EDGE_FRACTION = 1e-6
#: The robot counts as in motion (status bit 3) while a joint moves faster than this (rad/s).
IN_MOTION_RAD_S = 1e-3


def j3_to_wire(q_model: np.ndarray, convention: str) -> np.ndarray:
    """Model joints (rad) → the controller's joint angles (rad) in ``convention``:
    ``coupled``: J3 = q3 − q2; ``independent``: unchanged."""
    out = np.array(q_model, float, copy=True)
    if convention == "coupled":
        out[2] -= out[1]
    return out


def j3_from_wire(q_wire: np.ndarray, convention: str) -> np.ndarray:
    """The controller's joint angles (rad) in ``convention`` → model joints (rad)."""
    out = np.array(q_wire, float, copy=True)
    if convention == "coupled":
        out[2] += out[1]
    return out


def default_thresholds(v_max: np.ndarray, accel: np.ndarray) -> dict[str, np.ndarray]:
    """The fake's limit tables (deg/s, deg/s², deg/s³): the model's speed limits, 4 × the
    planner's default accelerations, and a jerk of 25 × that per second. A real controller's
    tables come from its firmware and the payload schedule."""
    a = 4.0 * np.asarray(accel, float)
    return {"velocity": np.degrees(v_max), "acceleration": np.degrees(a),
            "jerk": np.degrees(25.0 * a)}


def plant_steps_per_period(plant_step_s: float, period_ms: float) -> int:
    """How many plant steps the servo takes per stream period (1 for a continuous plant).
    Each status must carry one period's motion, so the period must be a whole number m ≥ 1 of
    plant steps: with a plant step longer than the period every other status would repeat the
    last position and the next carry two periods' motion (a measured speed twice the real one:
    the 4 ms four-process runs on an 8 ms plant stopped on the TCP speed cap at 0.40 m/s), and
    with a step that does not divide it the periods would hold unequal numbers of plant
    updates. Else :class:`CowliftError`, one line."""
    if plant_step_s <= 0:
        return 1
    given = (f"plant.time_step is {plant_step_s * 1e3:g} ms but the stream period is "
             f"{period_ms:g} ms")
    if plant_step_s > period_ms * 1e-3 + 1e-9:
        raise CowliftError(f"{given}: set plant.time_step to at most {period_ms:g} ms (the "
                           "servo steps inside a period)")
    m = round(period_ms * 1e-3 / plant_step_s)
    if abs(m * plant_step_s - period_ms * 1e-3) > 1e-9:
        raise CowliftError(f"{given}: set plant.time_step to a whole fraction of the period "
                           f"(e.g. {period_ms:g} or {period_ms / 2:g} ms)")
    return m


@dataclass
class FakeOptions:
    """How the simulated controller behaves (``cowlift fake-fanuc`` options)."""

    sampling_ms: int = 4
    #: The period it actually streams at (ms; None: ``sampling_ms``). Another value injects a
    #: controller whose GetCapability disagrees with its stream (REFERENCE §7, "The sampling
    #: period is the controller's").
    stream_ms: int | None = None
    j3_convention: str = "independent"
    limit_mode: str = "alarm"
    version1_only: bool = False
    version4: bool = False
    coast_s: float = 0.1
    estop: Window | None = None
    contact_stop: Window | None = None
    contact_scale: float = 0.0
    #: The threshold tables it reports are this multiple of the limits it checks (1: the same;
    #: > 1 injects a controller whose tables do not match its limit checks, e.g. set for
    #: another payload, so that a command within the tables trips the limit mode).
    table_scale: float = 1.0
    #: The RMI SequenceID the controller expects next when the fake starts; it persists across
    #: RMI sessions (airo-fanuc's measurement, REFERENCE §7 "RMI sequence ids").
    rmi_next_sequence_id: int = 1
    #: Fault injection: every FRC_Call is dropped without a reply, as REFERENCE §7 says of one
    #: with a stale SequenceID (the program never runs; statuses flow, ready never comes).
    drop_frc_call: bool = False

    @property
    def available_version(self) -> int:
        """What GetCapability reports: 1 (version-1-only), 4 (``version4``) or 3."""
        return 1 if self.version1_only else (4 if self.version4 else 3)

    @property
    def period_ms(self) -> int:
        """The period streamed (ms)."""
        return self.sampling_ms if self.stream_ms is None else self.stream_ms

    def __post_init__(self) -> None:
        if self.limit_mode not in ("alarm", "smooth"):
            raise CowliftError(f"limit mode {self.limit_mode!r}: expected alarm or smooth")
        if self.j3_convention not in ("independent", "coupled"):
            raise CowliftError(f"J3 convention {self.j3_convention!r}: expected independent or "
                               "coupled")
        for name in ("sampling_ms", "stream_ms"):
            ms = getattr(self, name)
            if ms is not None and not (1 <= ms <= 100):
                raise CowliftError(f"{name} {ms} ms: expected 1 to 100 ms")
        if not (isinstance(self.rmi_next_sequence_id, int) and self.rmi_next_sequence_id >= 1):
            raise CowliftError(f"RMI sequence id {self.rmi_next_sequence_id!r}: expected an "
                               "integer ≥ 1")
        if not (math.isfinite(self.table_scale) and self.table_scale > 0):
            raise CowliftError(f"table scale {self.table_scale!r}: expected a number > 0")
        for name in ("estop", "contact_stop"):
            w = getattr(self, name)
            if w is not None and not (len(w) == 2 and w[0] >= 0 and w[1] > 0):
                raise CowliftError(f"{name}: expected (at_s ≥ 0, for_s > 0), got {w!r}")


def _active(window: Window | None, t: float) -> bool:
    return window is not None and window[0] <= t < window[0] + window[1]


@dataclass
class FakeReport:
    """What the simulated controller saw and did (``--report``, JSON)."""

    sessions: int = 0
    status_sent: int = 0
    commands: dict = field(default_factory=dict)
    refused_packets: dict = field(default_factory=dict)
    alarms: list = field(default_factory=list)
    #: Protocol deviations of the peer this fake can detect, by kind (module docstring).
    deviations: dict = field(default_factory=dict)
    #: Commands with ``is_last_command`` received.
    last_commands: int = 0
    events: list = field(default_factory=list)
    rmi: dict = field(default_factory=dict)
    sim_time_s: float = 0.0
    max_joint_speed_deg_s: list = field(default_factory=list)
    max_jerk_ratio: float = 0.0
    q_final_rad: list = field(default_factory=list)
    path: list = field(default_factory=list)
    stop_reason: str = ""
    timing: dict = field(default_factory=dict)


class RmiResponder:
    """A minimal RMI server on loopback (a thread): FRC_Connect → PortNumber (a second
    listener), FRC_Initialize, FRC_Reset, FRC_Abort, FRC_GetStatus, FRC_ReadJointAngles (coupled
    J3, 0.001°), FRC_Call (its reply is held until the program ends), FRC_Disconnect. One
    session at a time.

    Sequence ids (REFERENCE §7 "RMI sequence ids", from FANUC's driver and airo-fanuc): every
    instruction (``FRC_Call``) must carry the controller's next SequenceID, which
    ``FRC_GetStatus`` reports as ``NextSequenceID``; one with another id is **dropped
    silently** (no reply; the program never runs, so ready never comes) and counted as the
    deviation ``stale_sequence_id``. The id starts at ``rmi_next_sequence_id`` and persists
    across RMI sessions (airo-fanuc); ``FRC_Initialize`` resets it to 1 (FANUC's driver).
    ``FRC_GetStatus`` fields as FANUC's driver declares them (``rmi/packets.hpp``):
    ``ServoReady`` (0 in error or E-stopped, else 1), ``TPMode`` 0, ``RMIMotionStatus`` 0,
    ``ProgramStatus`` (this fake's own encoding — the RMI manual's enumeration is not in
    REFERENCE: 1 while the program runs, else 0), ``SingleStepMode`` 0, ``NumberUTool`` 1,
    ``NextSequenceID``, ``NumberUFrame`` 0, ``Override`` 100.
    """

    def __init__(self, controller: FakeFanuc, port: int = 0, host: str = "127.0.0.1"):
        self._c = controller
        self._listen = socket.create_server((host, port))
        self._session = socket.create_server((host, 0))
        self.port = self._listen.getsockname()[1]
        self.session_port = self._session.getsockname()[1]
        self._stop = False
        self.next_sequence_id = controller.options.rmi_next_sequence_id
        self.counts: dict[str, int] = {}
        self._pending_call: tuple[socket.socket, int] | None = None
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._serve, name="rmi", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop = True
        self._thread.join(timeout=2.0)
        self._listen.close()
        self._session.close()

    def program_ended(self) -> None:
        """Send the held FRC_Call reply (the program ended)."""
        with self._lock:
            pending, self._pending_call = self._pending_call, None
        if pending is not None:
            conn, seq = pending
            try:
                conn.sendall(encode_line({"Instruction": "FRC_Call", "ErrorID": 0,
                                          "SequenceID": seq}))
            except OSError:
                pass

    def _count(self, name: str) -> None:
        self.counts[name] = self.counts.get(name, 0) + 1

    def _serve(self) -> None:
        conns: dict[socket.socket, bytes] = {}
        while not self._stop:
            ready, _, _ = select.select([self._listen, self._session, *conns], [], [], 0.05)
            for s in ready:
                if s in (self._listen, self._session):
                    conn, _ = s.accept()
                    conns[conn] = b""
                    continue
                try:
                    chunk = s.recv(4096)
                except OSError:
                    chunk = b""
                if not chunk:
                    conns.pop(s, None)
                    s.close()
                    continue
                conns[s] += chunk
                while b"\r\n" in conns[s]:
                    line, conns[s] = conns[s].split(b"\r\n", 1)
                    if line.strip():
                        self._handle(s, line)
        for s in conns:
            s.close()

    def _handle(self, conn: socket.socket, line: bytes) -> None:
        try:
            req = decode_line(line)
        except RmiError:
            self._count("malformed")
            return
        c = self._c
        reply: dict | None
        if "Communication" in req:
            name = req["Communication"]
            reply = {"Communication": name, "ErrorID": 0}
            if name == "FRC_Connect":
                reply.update(PortNumber=self.session_port, MajorVersion=1, MinorVersion=0)
        elif "Command" in req:
            name = req["Command"]
            reply = {"Command": name, "ErrorID": 0}
            if name == "FRC_Reset":
                c.rmi_reset()
            elif name == "FRC_Abort":
                c.rmi_abort()
            elif name == "FRC_Initialize":
                self.next_sequence_id = 1
            elif name == "FRC_GetStatus":
                reply.update(c.rmi_status(), NextSequenceID=self.next_sequence_id)
            elif name == "FRC_ReadJointAngles":
                q = j3_to_wire(c.rmi_joints(), "coupled")
                angles = {f"J{i + 1}": round(math.degrees(x), 3) for i, x in enumerate(q)}
                angles.update({f"J{i}": 0.0 for i in range(len(q) + 1, 10)})
                reply.update(JointAngle=angles, TimeTag=int(time.monotonic() * 1000) & 0xFFFFFF,
                             Group=req.get("Group", 1))
            else:
                reply["ErrorID"] = 2556941          # Invalid RMI Command
        elif req.get("Instruction") == "FRC_Call":
            name = "FRC_Call"
            seq = req.get("SequenceID")
            if c.options.drop_frc_call:
                self._count("FRC_Call dropped")
                return
            if seq != self.next_sequence_id:
                # Not the controller's next id: dropped without a reply (module docstring).
                c.deviation("stale_sequence_id", f"FRC_Call with SequenceID {seq!r}, the "
                            f"controller expects {self.next_sequence_id}: dropped, no reply")
                self._count(name)
                return
            self.next_sequence_id += 1
            if req.get("ProgramName") != c.program:
                reply = {"Instruction": name, "ErrorID": 2556981, "SequenceID": seq}
            else:
                reply = None                         # answered when the program ends
                with self._lock:
                    self._pending_call = (conn, seq)
                c.rmi_call()
        else:
            name = "unknown"
            reply = {"ErrorID": 2556941}
        self._count(name)
        if reply is not None:
            try:
                conn.sendall(encode_line(reply))
            except OSError:
                pass


class FakeFanuc:
    """The simulated controller (module docstring). ``planned`` gives the start configuration
    (``q_start`` overrides it, e.g. to offset the robot from the plan's start) and the partner's
    path (``partner=False``: no partner; then ``planned`` may be ``None`` with ``q_start``)."""

    def __init__(self, scenario: Scenario, planned, options: FakeOptions | None = None, *,
                 port: int = 0, rmi_port: int = 0, host: str = "127.0.0.1",
                 partner: bool = True, q_start: np.ndarray | None = None,
                 hand_guide=None, wrench_out=None):
        self.options = opt = options if options is not None else FakeOptions()
        #: A scripted hand-guided motion (a Trajectory of the model's joints, rad, of seconds
        #: since the first FRC_ReadJointAngles): what RMI reports instead of the simulated
        #: plant, as a person guiding the robot while no STREAM_MOTN runs.
        self.hand_guide = hand_guide
        self._hand_guide_t0: float | None = None
        self.scenario = scenario
        self.program = scenario.hardware.fanuc.program if scenario.hardware else "STREAM_MOTN"
        #: The period it streams at (s): ``stream_ms`` (default ``sampling_ms``).
        self.T = opt.period_ms * 1e-3
        #: Plant steps per period (the servo's interpolation, :meth:`_close_period`; checked
        #: before anything is built).
        self._substeps = plant_steps_per_period(scenario.plant.time_step, opt.period_ms)
        #: ``wrench_out(utime_us, wrench)``: called once per period while streaming with the
        #: simulated wrist sensor's reading ``[τ; f]`` (the physical world's wrench, for an FT
        #: sensor's double such as ``cowlift fake-ft300 --wrench-channel``); None: not published.
        self.wrench_out = wrench_out
        self._wrench_period_s = (scenario.hardware.ft_period_s if scenario.hardware else 0.01)
        self._wrench_slot: int | None = None
        builder = DiagramBuilder()
        self.station = station = builder.AddNamedSystem(
            "station", MakeStation(with_welded_part(scenario)))
        plant = self.plant = get_plant(station)
        robot = self.robot = plant.GetModelInstanceByName(scenario.robot_model_instance)
        self.n = n = plant.num_positions(robot)
        add_simulated_partner(builder, station, scenario, planned if partner else None)
        builder.ExportInput(station.GetInputPort("robot.position_commanded"), "position")
        builder.ExportOutput(station.GetOutputPort("robot.position_measured"), "q")
        builder.ExportOutput(station.GetOutputPort("ft.wrench_sensor"), "wrench")
        self.diagram = builder.Build()
        self.lower = plant.GetPositionLowerLimits()[:n]
        self.upper = plant.GetPositionUpperLimits()[:n]
        v_max = plant.GetVelocityUpperLimits()[:n]
        accel = (np.asarray(scenario.limits.joint_acceleration_rad_s2, float)
                 if scenario.limits.joint_acceleration_rad_s2 is not None
                 else DEFAULT_JOINT_ACCELERATION_RAD_S2)
        self.tables = default_thresholds(v_max, accel)
        #: The pose a controller reports for model joints (FANUC's world frame, faceplate).
        self.status_pose = fanuc_pose(plant, robot, hardware_config(scenario).fanuc)
        if planned is None and (partner or q_start is None):
            raise CowliftError("FakeFanuc: without a planned transport give q_start and "
                               "partner=False")
        self.q0 = np.asarray(q_start if q_start is not None
                             else planned.timed.trajectory.value(0).ravel(), float)

        self.context = self.diagram.CreateDefaultContext()
        set_initial_configuration(station, self.context, self.q0, scenario.robot_model_instance)
        self._cmd_port = self.diagram.get_input_port(0)
        self._cmd_port.FixValue(self.context, self.q0)
        #: Periods simulated since the first motion command (the simulation's clock).
        self.periods = 0
        self._q_cmd_last_period: np.ndarray | None = None
        self.simulator = Simulator(self.diagram, self.context)
        self.simulator.Initialize()

        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.port = self.sock.getsockname()[1]
        self.rmi = RmiResponder(self, rmi_port, host)
        self.report = FakeReport()
        self.counter = sm.PacketCounter()
        self.stop_requested = False
        self._lock = threading.Lock()
        # Session state.
        self.peer = None
        self.version = 3
        self.program_running = False
        self.streaming = False
        self.seq = 0                        # sequence number of the last status sent
        self.ready = False
        self.in_error = False
        self.in_motion = False
        self.command_received = False
        self.moving_started = False         # the simulation clock runs (first motion command)
        self.ended = False                  # is_last received: motion ended
        self.coasting_since: float | None = None
        self.coast_stopped = False          # stopped after coasting: ready stays dropped
        self.q_cmd = self.q0.copy()         # model convention, rad
        self.v_cmd = np.zeros(n)
        self.a_cmd = np.zeros(n)
        self.got_command = False            # a command for the last status arrived
        self.max_speed = np.zeros(n)
        self.path: list[list[float]] = []
        self._estop_latched = False
        #: Statuses sent since the process started (the ``time_stamp`` clock, module docstring).
        self._clock_periods = 0
        self._q_prev_meas: np.ndarray | None = None
        self._ended_at: float | None = None
        self._measured_speed = 0.0
        self._coasted = False
        #: A contact stop began: the next motion command (there is none while it lasts)
        #: re-anchors at the measured joints.
        self._reanchor = False
        #: Smooth mode: the last command was smoothed (the interpolator catches up).
        self._smoothing = False
        self._smoother: JerkShaper | None = None
        self._late_applied = False
        self._before_late = (self.q_cmd.copy(), self.v_cmd.copy(), self.a_cmd.copy())
        # Timing diagnostics (s, wall clock): the period's deadline, when the last status went
        # out, and per period: deadline → status sent, status → its command, simulation step.
        self._deadline: float | None = None
        self._t_status: float | None = None
        self._t_status_prev: float | None = None
        self._timing: dict[str, list[float]] = {"status_delay": [], "response": [], "step": []}
        #: The measurements the next status carries (:meth:`_measure`; None: take them then).
        self._measurement: tuple | None = None

    # ---- RMI hooks (called from the RMI thread) ---------------------------------------------
    def rmi_joints(self) -> np.ndarray:
        """The joints FRC_ReadJointAngles reports (model convention, rad): the hand-guided
        motion if there is one (its clock starts with the first reading), else the plant's."""
        if self.hand_guide is None:
            return self.measured_q()
        now = time.monotonic()
        if self._hand_guide_t0 is None:
            self._hand_guide_t0 = now
        t = min(now - self._hand_guide_t0, self.hand_guide.end_time())
        return np.asarray(self.hand_guide.value(t)).ravel()

    def measured_q(self) -> np.ndarray:
        with self._lock:
            return np.array(self.plant.GetPositions(
                self.plant.GetMyContextFromRoot(self.context), self.robot))

    def rmi_status(self) -> dict:
        """FRC_GetStatus's fields but NextSequenceID (:class:`RmiResponder`)."""
        with self._lock:
            servo = 0 if (self.in_error or self._estop_active()) else 1
            return {"ServoReady": servo, "TPMode": 0, "RMIMotionStatus": 0,
                    "ProgramStatus": int(self.program_running), "SingleStepMode": 0,
                    "NumberUTool": 1, "NumberUFrame": 0, "Override": 100}

    def deviation(self, kind: str, detail: str) -> None:
        """Count one protocol deviation of the peer (the first three of a kind are events)."""
        d = self.report.deviations
        d[kind] = d.get(kind, 0) + 1
        if d[kind] <= 3:
            self._event("deviation", f"{kind}: {detail}")
        LOGGER.warning("fake-fanuc deviation %s: %s", kind, detail)

    def rmi_call(self) -> None:
        with self._lock:
            self.program_running = True
            self._event("program", f"{self.program} running")

    def rmi_abort(self) -> None:
        with self._lock:
            if self.streaming and self.in_motion:
                self.deviation("abort_in_motion", "FRC_Abort while status bit 3 (in motion) is "
                               "set: the stop must wait for it to clear")
            self._end_program("FRC_Abort")

    def rmi_reset(self) -> None:
        with self._lock:
            if self.in_error and not self._estop_active():
                self.in_error = False
                self._event("reset", "alarm cleared by FRC_Reset")

    # ---- helpers --------------------------------------------------------------------------
    def _event(self, kind: str, detail: str) -> None:
        self.report.events.append({"t_s": round(self.sim_time(), 4), "kind": kind,
                                   "detail": detail})
        LOGGER.info("fake-fanuc %s: %s", kind, detail)

    def _alarm(self, code: str, detail: str) -> None:
        self.report.alarms.append({"t_s": round(self.sim_time(), 4), "code": code,
                                   "detail": detail})
        LOGGER.warning("fake-fanuc alarm %s: %s", code, detail)
        self.in_error = True
        self.ready = False
        self.v_cmd[:] = 0.0
        self.a_cmd[:] = 0.0
        self.q_cmd = self._measured_unlocked()

    def _count(self, key: str) -> None:
        self.report.commands[key] = self.report.commands.get(key, 0) + 1

    def _end_program(self, why: str) -> None:
        if self.program_running:
            self.program_running = False
            self._event("program", f"{self.program} ended ({why})")
            self.rmi.program_ended()
        self.ready = False

    def _measured_unlocked(self) -> np.ndarray:
        return np.array(self.plant.GetPositions(self.plant.GetMyContextFromRoot(self.context),
                                                self.robot))

    def sim_time(self) -> float:
        """The simulation's clock: ``periods × T`` (s), counted, not read off the context
        (whose time stops just short of each period's end, see :meth:`_period_end`)."""
        return self.periods * self.T

    def _estop_active(self) -> bool:
        return self.moving_started and _active(self.options.estop, self.sim_time())

    def _contact_active(self) -> bool:
        return self.moving_started and _active(self.options.contact_stop, self.sim_time())

    # ---- packets --------------------------------------------------------------------------
    def _handle(self, data: bytes, addr) -> None:
        try:
            kind = sm.packet_type(data)
        except sm.PacketError as exc:
            self.counter.refuse(exc)
            return
        if self.peer is not None and addr != self.peer:
            self.counter.refuse(sm.PacketError("second_peer", f"packet from {addr}: the "
                                               f"session belongs to {self.peer}"))
            return
        if len(data) == 8:
            got = self.counter.decode(sm.decode_start_stop, data)
            if got is None:
                return
            what, version = got
            if what == "start":
                self._start(version, addr)
            else:
                self._stop_streaming("Stop packet")
            return
        if kind == sm.THRESHOLD and len(data) == 16:
            req = self.counter.decode(sm.decode_threshold_request, data)
            if req is not None:
                name = ("velocity", "acceleration", "jerk")[req.kind]
                value = (float(self.tables[name][req.axis - 1]) * self.options.table_scale
                         if req.axis <= self.n else 0.0)
                self.sock.sendto(sm.encode_threshold_reply(sm.ThresholdReply(
                    req.axis, req.kind, 250, 5, [value] * sm.BINS, [value] * sm.BINS)), addr)
            return
        if kind in (sm.CAPABILITY_GET, sm.CAPABILITY_SET):
            cap = self.counter.decode(sm.decode_capability, data)
            if cap is not None:
                self.sock.sendto(sm.encode_capability(sm.Capability(
                    cap.kind, cap.version, cap.id, self.options.sampling_ms, cap.start_move,
                    self.options.available_version, 0)), addr)
            return
        cmd = self.counter.decode(sm.decode_command, data)
        if cmd is None:
            return
        self._command(cmd)

    def _start(self, version: int, addr) -> None:
        available = self.options.available_version
        if (version >= 3) != (available >= 3) or version > available:
            self._alarm("MOTN-607", f"protocol version mismatch: Start version {version}, this "
                        f"controller offers version {available}")
            self.counter.refuse(sm.PacketError("version", f"Start version {version} on a "
                                               f"version-{available} controller (MOTN-607)"))
            self.deviation("version", f"Start version {version} above the available {available}")
            return
        self.peer, self.version = addr, version
        self.streaming = True
        self._ended_at = None
        # Without STREAM_MOTN running (e.g. its FRC_Call was dropped) statuses flow but ready
        # never comes (REFERENCE §7 "RMI sequence ids").
        self.ready = self.program_running and not self.in_error
        self.ended = False
        self.coasting_since = None
        self.coast_stopped = False
        self.report.sessions += 1
        self._event("start", f"streaming to {addr[0]}:{addr[1]}, version {version}")

    def _stop_streaming(self, why: str) -> None:
        if self.streaming:
            if self.in_motion:
                self.deviation("stop_in_motion", "Stop packet while status bit 3 (in motion) is "
                               "set")
            self._event("stop", why)
        self.streaming = False
        self.peer = None
        self.ready = False

    def _command(self, cmd: sm.Command) -> None:
        self._count("received")
        if not self.streaming:
            self._count("ignored")
            return
        if self.ended:
            # After is_last_command no command may follow (REFERENCE §7 "Stop exactly once").
            self.deviation("command_after_last", f"command {cmd.sequence_no} after the "
                           "is_last_command")
            return
        sent = {self.seq: self._t_status, self.seq - 1: self._t_status_prev}.get(cmd.sequence_no)
        if sent is not None:
            # Status sent → its command received (one period late: counted too).
            self._timing["response"].append(time.perf_counter() - sent)
        if cmd.sequence_no == self.seq - 1:
            # Answers the previous status, after this period's status went out: its period
            # coasted. Executed in this period if nothing newer came (one period late), else
            # dropped; counted either way. (A real controller's tolerance of late packets is
            # not documented; this fake tolerates one period to stay usable on a loaded test
            # machine.)
            self._count("late")
            if self.got_command:
                return
            self._late_applied = True
        elif cmd.sequence_no < self.seq:
            self._count("stale")             # answers an older status: dropped
            return
        elif cmd.sequence_no != self.seq:
            self._alarm("MOTN-601", f"command sequence_no {cmd.sequence_no}, expected "
                        f"{self.seq} (the last status)")
            return
        elif self.got_command and not self._late_applied:
            self._alarm("MOTN-601", f"a second command for status {self.seq}")
            return
        elif self.got_command:
            # The on-time command after a late one in the same period: the newest wins.
            self._late_applied = False
            self.q_cmd, self.v_cmd, self.a_cmd = self._before_late
        expected = sm.JOINT_DATA if cmd.version >= 3 else sm.JOINT_DATA_V1
        if cmd.data_style != expected:
            self._alarm("MOTN-DATA", f"command data style {cmd.data_style:#x}: the controller "
                        f"would read XYZWPR (expected {expected:#x} for joints)")
            return
        self.got_command = True
        self.command_received = True
        if cmd.is_last:
            self.ended = True
            self._ended_at = self.sim_time()
            self.report.last_commands += 1
            self.v_cmd[:] = 0.0
            self.a_cmd[:] = 0.0
            self._event("last_command", "is_last_command received: motion ends")
        if not cmd.do_motion or not self.ready or self.ended:
            self._count("no_motion")
            if self.moving_started:
                self.v_cmd[:] = 0.0        # the robot holds its last commanded position
                self.a_cmd[:] = 0.0
            return
        if self._late_applied:
            self._before_late = (self.q_cmd.copy(), self.v_cmd.copy(), self.a_cmd.copy())
        q_wire = np.radians(cmd.joints_deg[: self.n])
        q = j3_from_wire(q_wire, self.options.j3_convention)
        if np.any(q < self.lower) or np.any(q > self.upper):
            self._alarm("MOTN-LIMIT", "command beyond a joint limit")
            return
        T = self.T
        v = (q - self.q_cmd) / T
        if not self.moving_started:
            if np.max(np.abs(q - self.q_cmd)) > 1e-6:
                self._alarm("MOTN-START", "the first command is not the current position")
                return
            self.moving_started = True
            self.simulator.ResetStatistics()
            self._event("motion", "first motion command: the simulation starts")
        if self._reanchor or self._coasted:
            self._smoothing = False   # the smoothing's target history ends with the gap
        if self._reanchor:
            # Motion restarts after a contact stop: from where the robot is, at rest (the
            # statuses' joint angles, as at the session's first command).
            self._reanchor = False
            self.q_cmd = self._measured_unlocked()
            self.v_cmd, self.a_cmd = np.zeros(self.n), np.zeros(self.n)
            v = (q - self.q_cmd) / T
        a = (v - self.v_cmd) / T
        j = (a - self.a_cmd) / T
        if self._coasted:
            # After a coasted period the interpolator re-anchors: speed is checked, the
            # acceleration and jerk of this one step are not (documented simplification).
            a, j = np.zeros(self.n), np.zeros(self.n)
            self._coasted = False
        lim_v = np.radians(self.tables["velocity"][: self.n])
        lim_a = np.radians(self.tables["acceleration"][: self.n])
        lim_j = np.radians(self.tables["jerk"][: self.n])
        ratios = {"velocity": np.abs(v) / lim_v, "acceleration": np.abs(a) / lim_a,
                  "jerk": np.abs(j) / lim_j}
        worst = max(ratios, key=lambda k: float(np.max(ratios[k])))
        ratio = float(np.max(ratios[worst]))
        where = f"{worst} of J{int(np.argmax(ratios[worst])) + 1}"
        self.report.max_jerk_ratio = max(self.report.max_jerk_ratio,
                                         float(np.max(np.abs(j) / lim_j)))
        if self.options.limit_mode == "smooth" and (ratio > 1.0 + 1e-6 or self._smoothing):
            # Newer firmware smooths a command that exceeds the tables (REFERENCE §7): the
            # controller's own limited interpolation (the same tracking law as the bridge's
            # shaper) from where its interpolator is, until it has caught up with the commands;
            # a command within the tables is executed as it is.
            if self._smoother is None:
                self._smoother = JerkShaper(self.q_cmd, T, lim_v, lim_a, lim_j)
            shaper = self._smoother
            if self._smoothing:      # catching up: the commands it follows so far
                shaper.q, shaper.v, shaper.a = (self.q_cmd.copy(), self.v_cmd.copy(),
                                                self.a_cmd.copy())
            else:                    # the commands so far were executed exactly
                shaper.track(self.q_cmd, self.v_cmd, self.a_cmd)
            before = shaper.limited
            q_in, q_before = q, self.q_cmd
            q = shaper.step(q)
            v, a = shaper.v.copy(), shaper.a.copy()
            self._smoothing = shaper.limited > before
            if self._smoothing:
                self._count("smoothed")
                if self.report.commands["smoothed"] <= 3:
                    self._event("smoothed", f"command {ratio:.2f} × the tables ({where}): "
                                f"smoothed; {np.max(np.abs(q_in - q_before)) * 1e3:.4f} mrad "
                                "from the last commanded position")
        elif ratio > 1.0 + 1e-6:
            worst = ("velocity" if np.max(ratios["velocity"]) > 1 + 1e-6 else
                     "acceleration" if np.max(ratios["acceleration"]) > 1 + 1e-6 else "jerk")
            code = "MOTN-721" if worst == "acceleration" else "MOTN-722"
            self._alarm(code, f"command {worst} above its limit ({ratio:.2f} × the table)")
            return
        self._count("accepted")
        self.a_cmd, self.v_cmd, self.q_cmd = a, v, q
        self.max_speed = np.maximum(self.max_speed, np.abs(v))
        self.coasting_since = None

    # ---- the period -----------------------------------------------------------------------
    def _period_end(self) -> None:
        """Close period k and open period k + 1 (:meth:`_close_period`, :meth:`_open_period`)."""
        self._close_period()
        self._open_period()

    def _period_answered(self) -> bool:
        """The last status has its on-time command: nothing that arrives later in this period
        can change the period's motion (a late answer to the status before is dropped then; a
        second command is an alarm, effective from the next period)."""
        return self.streaming and self.got_command and not self._late_applied

    def _close_period(self) -> None:
        """Close period k: coast or hold if needed, advance the simulation by T and take the
        measurements status k + 1 will carry. :meth:`run` calls it as soon as the period is
        answered (:meth:`_period_answered`), so the simulation's cost falls into the wait
        for the deadline and status k + 1 leaves on time; else at the deadline."""
        if self.streaming and self.moving_started and not self.got_command and self.ready \
                and not self.ended:
            if self.coasting_since is None:
                self.coasting_since = self.sim_time()
                self._event("coast", "no command for the last status: coasting")
            if self.sim_time() - self.coasting_since < self.options.coast_s:
                self.q_cmd = self.q_cmd + self.v_cmd * self.T
                self._coasted = True
                self._count("coasted")
            else:
                self._event("stopped", f"no command for {self.options.coast_s:g} s: stopped, "
                            "ready dropped")
                self.coast_stopped = True
                self.ready = False
                self.v_cmd[:] = 0.0
                self.a_cmd[:] = 0.0
        estop, contact = self._estop_active(), self._contact_active()
        if estop and not self._estop_latched:
            self._estop_latched = True
            self._alarm("SRVO-001", "E-stop")
            self._end_program("E-stop")
        if not estop:
            self._estop_latched = False
        if contact and self.ready:
            self._event("contact_stop", "contact stop: robot stopped")
            self.ready = False
            self._reanchor = True
            # Stopped, not coasting: a late command just before the contact must neither keep
            # ready dropped after the contact clears nor count towards a later coast's limit.
            self.coasting_since = None
            self.v_cmd[:] = 0.0
            self.a_cmd[:] = 0.0
            self.q_cmd = self._measured_unlocked()
        elif (not contact and self.streaming and not self.ready and not self.in_error
              and not self.ended and self.program_running and not self.coast_stopped):
            if self.report.events and self.report.events[-1]["kind"] == "contact_stop":
                self._event("contact_clear", "contact stop cleared: ready")
            self.ready = True
        if self.moving_started:
            t_step = time.perf_counter()
            self.periods += 1
            # The servo runs at the plant's step inside the period: with a period of m plant
            # steps (8 ms on a 4 ms plant: m = 2) the command is interpolated linearly from the
            # last period's to this one's over them, as a controller interpolates a stream
            # slower than its servo loop (m = 1: the command itself). Each sub-step advances to
            # just short of its end, from a period count: every plant update of this period
            # runs with this period's command, and none of the next. (Advancing to
            # ``get_time() + T`` drifts by rounding: after 1005 periods of 4 ms the target fell
            # 1 ulp short of the plant's update time, which then ran a period late — a period
            # without motion, then one with two updates: a jolt the FT read as 180 N and the
            # controller side as 0.30 m/s.)
            m = self._substeps
            q_from = self._q_cmd_last_period if self._q_cmd_last_period is not None else self.q_cmd
            for j in range(1, m + 1):
                self._cmd_port.FixValue(self.context, q_from + (j / m) * (self.q_cmd - q_from))
                self.simulator.AdvanceTo((self.periods - 1 + (j - PERIOD_EDGE_FRACTION) / m)
                                         * self.T)
            self._q_cmd_last_period = self.q_cmd.copy()
            self._timing["step"].append(time.perf_counter() - t_step)
            q = self._measured_unlocked()
            if self._q_prev_meas is not None:
                self._measured_speed = float(np.max(np.abs(q - self._q_prev_meas))) / self.T
            self._q_prev_meas = q
            if len(self.path) == 0 or self.sim_time() - self.path[-1][0] >= 0.02 - 1e-9:
                self.path.append([self.sim_time(), *[float(x) for x in q]])
        # In motion: commanded to move, or after the last command the robot still settling
        # (faster than IN_MOTION_RAD_S) for at most coast_s, the controller's stopping time
        # (REFERENCE §7: it stops 70–120 ms after the commands stop).
        settling = (self.ended and self.sim_time() - self._ended_at < self.options.coast_s
                    and self._measured_speed > IN_MOTION_RAD_S)
        self.in_motion = self.moving_started and (
            (not self.ended and bool(np.any(np.abs(self.v_cmd) > 1e-9))) or settling)
        self._measurement = self._measure()

    def _open_period(self) -> None:
        """Open period k + 1: send its status (at the deadline)."""
        self._clock_periods += 1
        if self.streaming:
            self.seq += 1
            self.got_command = False
            self._late_applied = False
            self.sock.sendto(self._status_packet(), self.peer)
            self._t_status_prev, self._t_status = self._t_status, time.perf_counter()
            now = self._t_status
            if self._deadline is not None:
                self._timing["status_delay"].append(now - self._deadline)
            self.report.status_sent += 1

    def _measure(self) -> tuple[list[float], list[float], list[float] | None]:
        """What a status reports of the simulated robot: the faceplate pose in FANUC's world
        frame (mm, deg; module docstring), the joints (deg, in the controller's J3 convention)
        and, with ``version4``, the wrench."""
        q = self._measured_unlocked()
        pose = self.status_pose.xyzwpr(q)
        joints = list(np.degrees(j3_to_wire(q, self.options.j3_convention)))
        force = None
        slot = None
        if self.wrench_out is not None and self.streaming:
            slot = math.floor(self._clock_periods * self.T / self._wrench_period_s + 1e-9)
            slot = slot if slot != self._wrench_slot else None
        v4 = self.options.version4 and self.version >= 4     # 204 only to a version-4 session
        if v4 or slot is not None:
            w = self.diagram.GetOutputPort("wrench").Eval(self.context)
            if v4:
                force = [float(x) for x in (*w[3:], *w[:3])]
            if slot is not None:   # at the FT sensor's rate (hardware.ft_period_s)
                self._wrench_slot = slot
                self.wrench_out(round(self._clock_periods * self.T * 1e6), np.asarray(w, float))
        return pose, joints, force

    def _status_packet(self) -> bytes:
        if self._measurement is None:
            self._measurement = self._measure()
        pose, joints, force = self._measurement
        status = (int(self.ready) | int(self.command_received) << 1 | 1 << 2
                  | int(self.in_motion) << 3)
        robot = int(self.in_error) | int(self._estop_active()) << 2
        contact = 2 if self._contact_active() else 0
        scale = self.options.contact_scale if contact else 1.0
        # time_stamp: the controller's clock in ms, one period per status since it started
        # (REFERENCE §7: it shows the period actually streamed).
        stamp = (self._clock_periods * self.options.period_ms) & 0xFFFFFFFF
        return sm.encode_status(sm.Status(
            self.seq, status, robot, contact, stamp, pose, joints, [0.0] * self.n, scale,
            force, 1 if force else None, self.version))

    def run(self, duration_s: float = math.inf, idle_exit_s: float | None = None) -> FakeReport:
        """Serve until stopped, ``duration_s`` of simulation time, or (after a session) no
        packet for ``idle_exit_s``."""
        t0 = time.perf_counter()
        k = 0
        last_packet = None
        reason = "stopped"
        prio = self.scenario.hardware.realtime_priority if self.scenario.hardware else 0
        rt = realtime_loop(prio)
        rt.__enter__()
        try:
            while not self.stop_requested:
                k += 1
                deadline = t0 + k * self.T
                closed = False
                while True:
                    remaining = deadline - time.perf_counter()
                    if remaining <= 0:
                        break
                    ready, _, _ = select.select([self.sock], [], [], remaining)
                    if ready:
                        data, addr = self.sock.recvfrom(2048)
                        last_packet = time.perf_counter()
                        with self._lock:
                            self._handle(data, addr)
                            if not closed and self._period_answered():
                                self._close_period()
                                closed = True
                if time.perf_counter() - deadline > self.T:
                    # Stalled for more than a period: no burst of statuses to catch up (a real
                    # controller cannot be late); the clock restarts from now.
                    t0, k = time.perf_counter(), 0
                    self.report.commands["stalls"] = self.report.commands.get("stalls", 0) + 1
                with self._lock:
                    self._deadline = deadline
                    if not closed:
                        self._close_period()
                    self._open_period()
                if self.sim_time() >= duration_s:
                    reason = "duration"
                    break
                if (idle_exit_s is not None and last_packet is not None and not self.streaming
                        and time.perf_counter() - last_packet > idle_exit_s):
                    reason = "idle"
                    break
        finally:
            rt.__exit__(None, None, None)
            self.rmi.close()
            self.sock.close()
        return self._fill(reason)

    def _fill(self, reason: str) -> FakeReport:
        r = self.report
        r.stop_reason = reason
        r.refused_packets = dict(self.counter.counts)
        r.rmi = dict(self.rmi.counts)
        r.sim_time_s = self.sim_time()
        r.max_joint_speed_deg_s = [float(x) for x in np.degrees(self.max_speed)]
        r.q_final_rad = [float(x) for x in self._measured_unlocked()]
        r.path = self.path
        r.timing = {name: _percentiles_ms(values) for name, values in self._timing.items()
                    if values}
        return r


def _percentiles_ms(values: list[float]) -> dict:
    a = np.asarray(values) * 1e3
    return {"n": int(a.size), "p50_ms": float(np.percentile(a, 50)),
            "p99_ms": float(np.percentile(a, 99)), "max_ms": float(a.max())}


def report_json(report: FakeReport) -> str:
    return json.dumps(asdict(report))
