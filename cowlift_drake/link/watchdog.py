"""HardwareWatchdog: decodes the robot bridge's status and FT messages, and decides when to hold.

The controller side of the LCM boundary. Every controller period it takes *every* status and FT
message that arrived since the previous period (in arrival order, from
:class:`~cowlift_drake.link.streams.LcmReceiver`), accepts or ignores or rejects each, and
outputs the last accepted joint state and wrench together with two fault flags; the transport
diagram forces σ = 0 (hold position) while ``watchdog.fault`` is 1.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from drake import lcmt_force_torque, lcmt_iiwa_status, lcmt_robot_state
from pydrake.common.value import Value
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, EventStatus, LeafSystem

from cowlift_drake.link.config import HardwareConfig
from cowlift_drake.link.protocol import (
    BRIDGE_END,
    DecodedStatus,
    decode_ft,
    decode_robot_state,
    decode_status,
    ft_out_of_range,
)
from cowlift_drake.link.streams import MessageBatch, SequenceTracker, StreamStats

LOGGER = logging.getLogger("cowlift_drake.hardware")

# Cause bits (the ``causes`` output and the fault log).
STATUS_STALE = 1
STATUS_WRONG_JOINTS = 2
STATUS_NON_FINITE = 4
FT_STALE = 8
FT_NON_FINITE = 16
FT_OUT_OF_RANGE = 32
STATUS_IMPLAUSIBLE = 64
STATUS_LOST = 128
FT_LOST = 256
# The robot-state channel (``hardware.robot_state_channel``; only when it is set).
ROBOT_E_STOP = 512
ROBOT_IN_ERROR = 1024
ROBOT_CONTACT_STOP = 2048
ROBOT_NO_MOTION = 4096
ROBOT_STATE_STALE = 8192
ROBOT_STATE_INVALID = 16384
ROBOT_STATE_LOST = 32768
#: A robot-state hold waits for the re-sync of measured and commanded positions.
OUT_OF_SYNC = 65536
#: The robot bridge reported (``bridge_end`` ≠ 0) that it has ended its session.
ROBOT_BRIDGE_ENDED = 131072
#: Causes of the robot-state channel (a hold with any of them ends only after a re-sync).
ROBOT_CAUSES = (ROBOT_E_STOP | ROBOT_IN_ERROR | ROBOT_CONTACT_STOP | ROBOT_NO_MOTION
                | ROBOT_STATE_STALE | ROBOT_STATE_INVALID | ROBOT_STATE_LOST
                | ROBOT_BRIDGE_ENDED)
#: Causes that hold the robot (``watchdog.fault``).
WATCHDOG_CAUSES = (STATUS_STALE | STATUS_WRONG_JOINTS | STATUS_NON_FINITE | STATUS_IMPLAUSIBLE
                   | STATUS_LOST | FT_STALE | FT_NON_FINITE | FT_LOST | ROBOT_CAUSES
                   | OUT_OF_SYNC)
#: Causes that make the FT reading unusable (``ft.fault``).
FT_CAUSES = FT_STALE | FT_NON_FINITE | FT_OUT_OF_RANGE | FT_LOST
#: Causes that end the run (the watchdog gives up).
LOST_CAUSES = STATUS_LOST | FT_LOST | ROBOT_STATE_LOST | ROBOT_E_STOP | ROBOT_BRIDGE_ENDED
# Causes that belong to the newest message of a stream (until the next one replaces them).
_STATUS_MSG = STATUS_WRONG_JOINTS | STATUS_NON_FINITE | STATUS_IMPLAUSIBLE
_FT_MSG = FT_NON_FINITE | FT_OUT_OF_RANGE
_ROBOT_MSG = ROBOT_E_STOP | ROBOT_IN_ERROR | ROBOT_CONTACT_STOP | ROBOT_NO_MOTION \
    | ROBOT_STATE_INVALID | ROBOT_BRIDGE_ENDED
CAUSE_NAMES = {
    STATUS_STALE: ("status", "stale"),
    STATUS_WRONG_JOINTS: ("status", "wrong_joint_count"),
    STATUS_NON_FINITE: ("status", "non_finite"),
    STATUS_IMPLAUSIBLE: ("status", "implausible_step"),
    STATUS_LOST: ("status", "lost"),
    FT_STALE: ("ft", "stale"),
    FT_NON_FINITE: ("ft", "non_finite"),
    FT_OUT_OF_RANGE: ("ft", "out_of_range"),
    FT_LOST: ("ft", "lost"),
    ROBOT_E_STOP: ("robot", "e_stop"),
    ROBOT_IN_ERROR: ("robot", "in_error"),
    ROBOT_CONTACT_STOP: ("robot", "contact_stop"),
    ROBOT_NO_MOTION: ("robot", "motion_not_possible"),
    ROBOT_STATE_STALE: ("robot_state", "stale"),
    ROBOT_STATE_INVALID: ("robot_state", "invalid"),
    ROBOT_STATE_LOST: ("robot_state", "lost"),
    OUT_OF_SYNC: ("watchdog", "out_of_sync"),
    ROBOT_BRIDGE_ENDED: ("robot", "bridge_ended"),
}
#: At most this many out-of-order / replayed messages per stream get a row of their own in the
#: fault log (a bridge replaying for minutes would otherwise fill it); all are counted.
MAX_ORDER_EVENTS = 1000

# Layout of the discrete state (after q, v, w of n, n, 6 entries).
_FIELDS = (
    "status_stamp",     # utime of the newest status message seen in order (valid or not), µs
    "ft_stamp",         # timestamp of the newest FT message seen in order, µs
    "accepted_utime",   # utime of the newest accepted status, µs
    "t_status",         # controller time the newest accepted status was taken up, s
    "t_ft",             # controller time the newest accepted FT reading was taken up, s
    "t_status_any",     # controller time of the last status message of any kind, s
    "t_ft_any",         # controller time of the last FT message of any kind, s
    "t_start",          # start of the loss clock before the first accepted message, s
    "msg_causes",       # causes that belong to the newest message of each stream (bits)
    "causes",           # all current causes (bits)
    "lost",             # the lost streams' bits, once the watchdog gave up (latched)
    "latched",          # watchdog fault latched (1/0)
    "clean_since",      # time since which no watchdog cause is present, s (inf: not clean)
    "bad_joints",       # joint count of the last status rejected for its joint count
    "t_update",         # time of the last update, s
    "status_seq",       # sequence number of the last status batch processed
    "ft_seq",           # sequence number of the last FT batch processed
    "n_status",         # accepted status messages
    "n_ft",             # accepted FT messages
    "n_status_rejected",
    "n_ft_rejected",
    "n_status_old",     # status messages not newer than the newest: ignored
    "n_ft_old",
    "n_status_implausible",
    "ft_peak_force",    # largest |f_i| of the last out-of-range FT reading, N
    "ft_peak_torque",   # largest |τ_i| of the last out-of-range FT reading, N·m
    "jump_joint",       # the last implausible step: joint index,
    "jump_step",        # |Δq| (rad),
    "jump_allowed",     # the plausible bound (rad),
    "jump_dt",          # the utime difference to the last accepted status (s),
    "jump_dt_bound",    # the time the bound allows (s: min(Δu, timeout + silence)),
    "jump_utime",       # and its utime (µs)
    "robot_stamp",      # utime of the newest robot-state message seen in order, µs
    "t_robot",          # controller time the newest valid robot state was taken up, s
    "t_robot_any",      # controller time of the last robot-state message of any kind, s
    "robot_seq",        # sequence number of the last robot-state batch processed
    "n_robot",          # accepted robot-state messages
    "n_robot_rejected",
    "robot_hold",       # the current hold involves a robot-state cause: resume needs a re-sync
    "robot_contact",    # the contact-stop code of the last message reporting one
    "robot_end",        # the bridge's ``bridge_end`` code (0: serving; BRIDGE_END)
    "robot_scale",      # the safety speed scale of the newest robot state (0-1)
    "robot_scale_min",  # the lowest safety speed scale reported
    "robot_gaps",       # the bridge's count of sequence gaps (newest robot state)
    "sync_error",       # max |q_measured - q_commanded| at the last update, rad
)


class StreamLost(RuntimeError):
    """Raised out of the simulator when the watchdog gives up on a lost stream (the status or
    FT stream had no accepted message for ``hardware.stream_give_up_s``). ``reason`` is
    ``"status_lost"``, ``"ft_lost"``, ``"robot_state_lost"`` or ``"e_stop"`` (the robot-state
    channel reported an E-stop; joined by ``+`` if several), ``t_s`` the controller time."""

    def __init__(self, reason: str, t_s: float, detail: str):
        super().__init__(f"t = {t_s:.3f} s: {reason}: {detail}")
        self.reason = reason
        self.t_s = t_s
        self.detail = detail


@dataclass
class FaultEvent:
    """One entry of the fault log: when (controller time, s), which stream, what, and details."""

    t_s: float
    source: str
    cause: str
    detail: str

    def as_row(self) -> list:
        return [self.t_s, self.source, self.cause, self.detail]


class HardwareWatchdog(LeafSystem):
    r"""Status/FT decoding with ordering, plausibility, staleness and loss checks, and a latched
    hold flag.

    Every ``period_s`` (the controller period Δt), at controller time t, each message that
    arrived since the previous period is taken in arrival order:

    - a message whose stamp (``utime`` / ``timestamp``) is **not strictly newer** than every
      message of its stream before it is ignored: it is not accepted, does not refresh the
      stream, is counted and logged (``out_of_order``: a stamp never received, i.e. reordered
      or delayed; ``replayed``: a stamp already received);
    - a newer status is **accepted** if it has ``n_joints`` joints, finite positions and
      velocities and a **plausible step**: every joint i moved since the last accepted status
      by at most ``k · v_max,i · min(Δu, status_timeout_s + Δs) + a`` (Δu the difference of
      the two ``utime``\ s; Δs the silence before this message: its ``utime`` less that of the
      stream's previous newer message, accepted or rejected; ``k`` =
      ``status_step_speed_factor``, ``a`` = ``status_step_allowance_rad``, ``v_max`` =
      ``velocity_limits``). So a robot may have moved on through a gap in its stream (after a
      300 ms stall the first fresh status may be 300 ms of motion away), but not while the
      messages it keeps sending are rejected (a persistent offset stays rejected). Its
      values (converted from the wire's joint convention) become ``q``, ``v``. Otherwise it is rejected (``wrong_joint_count``, ``non_finite``,
      ``implausible_step``) and the last accepted values are held. A rejected step is measured
      against the last *accepted* status, so after a one-message spike the next message is
      plausible again (accepted; the hold ends ``resume_after_s`` later), while a stream that
      stays off by more than the bound stays rejected and is eventually lost (below).
    - a newer FT message is accepted if finite (``non_finite`` otherwise); an accepted reading
      at or beyond the sensor's range raises ``out_of_range`` but is passed on (it is the
      sensor's true, saturated reading).

    Then:

    - a stream is stale when ``t − t_accepted > timeout`` (``status_timeout_s``,
      ``ft_timeout_s``; half a period of slack for the sampling grid); before the first
      message a stream is stale.
    - a stream is **lost** when ``t − t_accepted > stream_give_up_s`` (counted from the start
      before its first message): the watchdog gives up, for good: ``watchdog.fault`` stays 1,
      the loss is logged (``status lost`` / ``ft lost``, with the age of the last accepted
      message and of the last message of any kind) and, with ``stop_on_loss``, its publish
      event raises :class:`StreamLost` out of the simulator, which ends the run.
    - ``watchdog.fault`` = 1 as soon as any of stale status, stale FT, a rejected status/FT
      message (the newest, or any one during this period) or a lost stream is present, and it
      latches: it returns to 0 only after no such cause has been present for
      ``resume_after_s`` (fresh valid data flowed on both streams that long).
    - ``ft.fault`` = 1 while the FT stream is stale or lost, its newest message was rejected,
      or it is out of range (no latch here; the velocity-scaling law latches its own
      ``sensor_fault``).

    With the robot-state channel (``robot_state=True``, ``hardware.robot_state_channel`` set):

    - each newer robot-state message (``lcmt_robot_state``,
      :func:`~cowlift_drake.link.protocol.decode_robot_state`) is accepted if it carries
      every flag, finite (``robot_state invalid`` otherwise); its flags become causes that hold:
      ``robot e_stop`` (``e_stop`` = 1), ``robot in_error``, ``robot contact_stop`` (code ≠ 0)
      and ``robot motion_not_possible`` (``motion_possible`` = 0). The stream is stale after
      ``status_timeout_s`` and lost after ``stream_give_up_s`` like the status stream.
    - an E-stop ends the run: it latches like a lost stream and, with ``stop_on_loss``, raises
      :class:`StreamLost` with reason ``e_stop``.
    - **re-sync**: a hold that involved a robot-state cause is released only when the flags
      are clear *and* ``max_i |q_measured,i − q_commanded,i| ≤ resync_tolerance_rad``
      (``position_commanded`` input: the command the station sends), both continuously for
      ``resume_after_s``; while the positions differ the cause ``watchdog out_of_sync`` is
      present. The bridge's count of sequence gaps is logged when it grows (at most once a
      second).
    - the **safety speed scale** of the newest accepted robot state (the controller's own speed
      override, e.g. while a person is in a reduced-speed zone) is the output ``safety_scale``,
      clamped to [0, 1] (1 without the channel or before the first robot state); the
      transport diagram caps σ at it (:class:`~cowlift_drake.systems.sigma_gate.SigmaGate`'s
      ``sigma_cap``). A change of at least 0.01 is logged (``robot safety_scale``, at most
      once a second, and always when it returns to 1); the summary has the newest and the
      lowest.

    Every change is logged with its controller time and cause (:attr:`events`, and the
    ``cowlift_drake.hardware`` logger; out-of-order messages get a row each, up to
    :data:`MAX_ORDER_EVENTS` per stream, and a logger warning at most once a second); the
    streams' sequences are accounted by :class:`~cowlift_drake.link.streams.SequenceTracker`\ s
    (:attr:`status_stream`, :attr:`ft_stream`: received, missing, out of order, replayed,
    undecodable), with the missing ones logged at most once per second. Control decisions use
    only the state; the trackers and the log are diagnostics.

    .. pydrake_system::

        name: HardwareWatchdog
        input_ports:
        - status_messages
        - ft_messages
        - robot_state_messages
        - position_commanded
        output_ports:
        - position_measured
        - velocity_estimated
        - state
        - wrench
        - ft.fault
        - watchdog.fault
        - status_utime
        - causes
        - safety_scale

    Ports:

    - input ``status_messages``, ``ft_messages`` (abstract
      :class:`~cowlift_drake.link.streams.MessageBatch` of encoded ``lcmt_iiwa_status`` /
      ``lcmt_force_torque``); ``robot_state_messages`` (the same, of ``lcmt_robot_state``) and
      ``position_commanded`` (n, rad, model convention): read only with ``robot_state=True``.
    - output ``position_measured`` (n, rad), ``velocity_estimated`` (n, rad/s), ``state`` (2n,
      ``[q; v]``), ``wrench`` (6, ``[τ; f]`` sensor frame, N·m and N), ``ft.fault`` (1),
      ``watchdog.fault`` (1), ``status_utime`` (1, µs of the newest accepted status), ``causes``
      (1, the cause bits), ``safety_scale`` (1, 0–1). All outputs come from the state (no
      direct feed-through).
    """

    def __init__(self, config: HardwareConfig, period_s: float, n_joints: int = 6, *,
                 velocity_limits: np.ndarray | None = None,
                 joint_names: list[str] | None = None, stop_on_loss: bool = True,
                 robot_state: bool = False):
        super().__init__()
        self.config = config
        self._n = n = int(n_joints)
        self._period = float(period_s)
        self._vmax = (None if velocity_limits is None
                      else np.asarray(velocity_limits, dtype=float).reshape(n))
        self.joint_names = list(joint_names) if joint_names else [f"joint_{k + 1}"
                                                                  for k in range(n)]
        self._stop_on_loss = stop_on_loss
        self.robot_state = bool(robot_state)
        self._q, self._v, self._w = slice(0, n), slice(n, 2 * n), slice(2 * n, 2 * n + 6)
        self._i = {name: 2 * n + 6 + k for k, name in enumerate(_FIELDS)}
        #: Sequence accounting of the two streams (diagnostics).
        self.status_stream = SequenceTracker(config.status_period_s)
        self.ft_stream = SequenceTracker(config.ft_period_s)
        self.robot_stream = SequenceTracker(config.status_period_s)
        self._gaps_logged = self._last_gaps = 0.0
        self._scale_logged, self._scale_logged_t = 1.0, -math.inf
        self.events: list[FaultEvent] = []
        # Out-of-order messages seen by the update, logged by the next publish event.
        self._pending: list[FaultEvent] = []
        self._order_logged = {"status": 0, "ft": 0}
        self._order_warned = {"status": (-math.inf, 0), "ft": (-math.inf, 0)}
        # The initial condition (no data yet, holding) is not an event; changes from it are.
        self._logged_causes = self._initial_causes()
        self._logged_latched = 1.0
        self._hold_started: float | None = 0.0
        self._missing_logged = {"status": 0, "ft": 0}
        self._undecodable_logged = {"status": 0, "ft": 0}
        self._last_missing_log = -math.inf
        self._raised = False

        self._status_in = self.DeclareAbstractInputPort("status_messages", Value(MessageBatch()))
        self._ft_in = self.DeclareAbstractInputPort("ft_messages", Value(MessageBatch()))
        self._robot_in = self.DeclareAbstractInputPort("robot_state_messages",
                                                       Value(MessageBatch()))
        self._commanded_in = self.DeclareVectorInputPort("position_commanded", n)
        self.DeclareDiscreteState(self._initial_state())
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self._update)
        self.DeclarePeriodicPublishEvent(period_s, 0.0, self._log)
        dep = {self.xd_ticket()}
        self.DeclareVectorOutputPort("position_measured", n,
                                     lambda c, o: o.SetFromVector(self._x(c)[self._q]), dep)
        self.DeclareVectorOutputPort("velocity_estimated", n,
                                     lambda c, o: o.SetFromVector(self._x(c)[self._v]), dep)
        self.DeclareVectorOutputPort("state", 2 * n,
                                     lambda c, o: o.SetFromVector(self._x(c)[: 2 * n]), dep)
        self.DeclareVectorOutputPort("wrench", 6,
                                     lambda c, o: o.SetFromVector(self._x(c)[self._w]), dep)
        self.DeclareVectorOutputPort("ft.fault", 1, self._calc_ft_fault, dep)
        self.DeclareVectorOutputPort("watchdog.fault", 1, self._calc_fault, dep)
        self.DeclareVectorOutputPort(
            "status_utime", 1, lambda c, o: o.SetAtIndex(0, self._get(c, "accepted_utime")), dep
        )
        self.DeclareVectorOutputPort(
            "causes", 1, lambda c, o: o.SetAtIndex(0, self._get(c, "causes")), dep
        )
        self.DeclareVectorOutputPort("safety_scale", 1, self._calc_safety_scale, dep)

    # ---- state helpers --------------------------------------------------------------------
    def _initial_state(self) -> np.ndarray:
        x = np.zeros(2 * self._n + 6 + len(_FIELDS))
        i = self._i
        for name in ("status_stamp", "ft_stamp", "t_status", "t_ft", "t_status_any",
                     "t_ft_any", "status_seq", "ft_seq", "robot_stamp", "t_robot",
                     "t_robot_any", "robot_seq"):
            x[i[name]] = -math.inf
        x[i["causes"]] = self._initial_causes()
        x[i["robot_hold"]] = 1.0 if self.robot_state else 0.0
        x[i["robot_scale"]] = x[i["robot_scale_min"]] = 1.0
        x[i["latched"]] = 1.0
        x[i["clean_since"]] = math.inf
        return x

    def _initial_causes(self) -> int:
        return STATUS_STALE | FT_STALE | (ROBOT_STATE_STALE if self.robot_state else 0)

    def _x(self, context: Context) -> np.ndarray:
        return context.get_discrete_state_vector().value()

    def _get(self, context: Context, name: str) -> float:
        return float(self._x(context)[self._i[name]])

    def stream_stats(self, source: str) -> StreamStats:
        """The sequence accounting of ``"status"``, ``"ft"`` or ``"robot_state"``."""
        return {"status": self.status_stream, "ft": self.ft_stream,
                "robot_state": self.robot_stream}[source].stats

    def _sources(self) -> tuple[str, ...]:
        return ("status", "ft", "robot_state") if self.robot_state else ("status", "ft")

    def set_initial_status(self, context: Context, status: DecodedStatus, ft_timestamp_us: int,
                           wrench: np.ndarray, robot_state: tuple[int, dict] | None = None
                           ) -> None:
        """Start from a status and FT reading received just before t = 0 (both fresh, no fault):
        later messages must be newer than these, the status's steps are measured from it, and
        the streams' accounting starts with them.

        With the robot-state channel, ``robot_state`` = ``(utime, flags)`` of the newest
        robot-state message (required): if its flags hold the robot, the run starts held and
        the hold is logged by the first publish.

        ``context`` is the root context (or this system's own context if it is the root).
        """
        if self.robot_state and robot_state is None:
            raise ValueError("set_initial_status: the robot-state channel is used: pass the "
                             "newest robot state")
        own = self.GetMyMutableContextFromRoot(context)
        t = own.get_time()
        x = self._initial_state()
        i = self._i
        x[self._q], x[self._v], x[self._w] = status.q, status.v, wrench
        x[i["status_stamp"]] = x[i["accepted_utime"]] = status.utime
        x[i["ft_stamp"]] = ft_timestamp_us
        for name in ("t_status", "t_ft", "t_status_any", "t_ft_any", "t_start", "t_update"):
            x[i[name]] = t
        x[i["causes"]] = 0.0
        x[i["latched"]] = 0.0
        x[i["robot_hold"]] = 0.0
        x[i["clean_since"]] = t - self.config.resume_after_s
        if self.robot_state:
            utime, flags = robot_state
            causes = self._robot_causes(x, flags)
            x[i["robot_stamp"]] = utime
            x[i["t_robot"]] = x[i["t_robot_any"]] = t
            x[i["n_robot"]] = 1
            x[i["msg_causes"]] = x[i["causes"]] = causes
            self._gaps_logged = self._last_gaps = float(x[i["robot_gaps"]])
            self.robot_stream.reset(int(utime))
            if causes:
                x[i["latched"]] = x[i["robot_hold"]] = 1.0
                x[i["clean_since"]] = math.inf
        own.SetDiscreteState(x)
        self.status_stream.reset(int(status.utime))
        self.ft_stream.reset(int(ft_timestamp_us))
        self._logged_causes, self._logged_latched, self._hold_started = 0, 0.0, None

    # ---- the update ---------------------------------------------------------------------------
    def _out_of_order(self, t: float, source: str, kind: str, stamp: int, newest: float) -> None:
        if self._order_logged[source] >= MAX_ORDER_EVENTS:
            return
        self._order_logged[source] += 1
        field = "utime" if source == "status" else "timestamp"
        cause = "replayed" if kind == "replayed" else "out_of_order"
        what = "already received" if cause == "replayed" else "not received before"
        self._pending.append(FaultEvent(
            t, source, cause,
            f"{field} {stamp} µs is not newer than the newest {int(newest)} µs (by "
            f"{(newest - stamp) * 1e-3:.1f} ms; {what}): ignored"))

    def _status_message(self, x: np.ndarray, t: float, arrival: float, data: bytes) -> int | None:
        """Take up one status message; returns None (ignored), 0 (accepted) or a cause bit."""
        i = self._i
        try:
            msg = lcmt_iiwa_status.decode(data)
        except Exception:   # ValueError, struct.error, ...: counted, never fatal
            self.status_stream.stats.undecodable += 1
            return None
        stamp = int(msg.utime)
        kind = self.status_stream.classify(stamp, arrival)
        x[i["t_status_any"]] = t
        if stamp <= x[i["status_stamp"]]:
            x[i["n_status_old"]] += 1
            self._out_of_order(t, "status", kind, stamp, x[i["status_stamp"]])
            return None
        # (newer than the newest seen: checked above)
        silence_s = ((stamp - x[i["status_stamp"]]) * 1e-6
                     if math.isfinite(x[i["status_stamp"]]) else 0.0)
        x[i["status_stamp"]] = stamp
        decoded, _ = decode_status(msg, self._n, self.config.fanuc_j3_convention)
        if decoded is None:
            x[i["n_status_rejected"]] += 1
            if msg.num_joints != self._n:
                x[i["bad_joints"]] = msg.num_joints
                return STATUS_WRONG_JOINTS
            return STATUS_NON_FINITE
        if self._vmax is not None and math.isfinite(x[i["t_status"]]):
            cfg = self.config
            dt = min(max(stamp - x[i["accepted_utime"]], 0.0) * 1e-6,
                     cfg.status_timeout_s + silence_s)
            allowed = cfg.status_step_speed_factor * self._vmax * dt + cfg.status_step_allowance_rad
            step = np.abs(decoded.q - x[self._q])
            excess = step - allowed
            k = int(np.argmax(excess))
            if excess[k] > 0.0:
                x[i["n_status_rejected"]] += 1
                x[i["n_status_implausible"]] += 1
                x[i["jump_joint"]], x[i["jump_step"]] = k, step[k]
                x[i["jump_allowed"]], x[i["jump_utime"]] = allowed[k], stamp
                x[i["jump_dt"]] = (stamp - x[i["accepted_utime"]]) * 1e-6
                x[i["jump_dt_bound"]] = dt
                return STATUS_IMPLAUSIBLE
        x[self._q], x[self._v] = decoded.q, decoded.v
        x[i["accepted_utime"]] = stamp
        x[i["t_status"]] = t
        x[i["n_status"]] += 1
        return 0

    def _ft_message(self, x: np.ndarray, t: float, arrival: float, data: bytes) -> int | None:
        """Take up one FT message; returns None (ignored), 0 (accepted) or a cause bit."""
        i = self._i
        try:
            msg = lcmt_force_torque.decode(data)
        except Exception:
            self.ft_stream.stats.undecodable += 1
            return None
        stamp = int(msg.timestamp)
        kind = self.ft_stream.classify(stamp, arrival)
        x[i["t_ft_any"]] = t
        if stamp <= x[i["ft_stamp"]]:
            x[i["n_ft_old"]] += 1
            self._out_of_order(t, "ft", kind, stamp, x[i["ft_stamp"]])
            return None
        x[i["ft_stamp"]] = stamp
        w = decode_ft(msg)
        if not np.all(np.isfinite(w)):
            x[i["n_ft_rejected"]] += 1
            return FT_NON_FINITE
        x[self._w] = w
        x[i["t_ft"]] = t
        x[i["n_ft"]] += 1
        cfg = self.config
        if ft_out_of_range(w, cfg.ft_force_range_N, cfg.ft_torque_range_Nm):
            x[i["ft_peak_force"]] = float(np.max(np.abs(w[3:])))
            x[i["ft_peak_torque"]] = float(np.max(np.abs(w[:3])))
            return FT_OUT_OF_RANGE
        return 0

    def _robot_causes(self, x: np.ndarray, flags: dict[str, float]) -> int:
        """The hold causes of one robot state's flags (and its values kept in ``x``)."""
        i = self._i
        causes = 0
        if flags["e_stop"] > 0.5:
            causes |= ROBOT_E_STOP
        if flags["in_error"] > 0.5:
            causes |= ROBOT_IN_ERROR
        if flags["contact_stop"] != 0.0:
            causes |= ROBOT_CONTACT_STOP
            x[i["robot_contact"]] = flags["contact_stop"]
        if flags["motion_possible"] < 0.5:
            causes |= ROBOT_NO_MOTION
        end = int(flags.get("bridge_end", 0.0))
        if end:
            # The bridge has ended its session (and says why): the run ends with that reason.
            causes |= ROBOT_BRIDGE_ENDED
            x[i["robot_end"]] = end
        x[i["robot_scale"]] = flags["safety_scale"]
        x[i["robot_scale_min"]] = min(x[i["robot_scale_min"]], flags["safety_scale"])
        x[i["robot_gaps"]] = flags["sequence_gaps"]
        return causes

    def _robot_message(self, x: np.ndarray, t: float, arrival: float, data: bytes) -> int | None:
        """Take up one robot-state message; returns None (ignored) or its cause bits."""
        i = self._i
        try:
            msg = lcmt_robot_state.decode(data)
        except Exception:
            self.robot_stream.stats.undecodable += 1
            return None
        stamp = int(msg.utime)
        self.robot_stream.classify(stamp, arrival)
        x[i["t_robot_any"]] = t
        if stamp <= x[i["robot_stamp"]]:
            return None
        x[i["robot_stamp"]] = stamp
        flags = decode_robot_state(msg)
        if flags is None:
            x[i["n_robot_rejected"]] += 1
            return ROBOT_STATE_INVALID
        x[i["t_robot"]] = t
        x[i["n_robot"]] += 1
        return self._robot_causes(x, flags)

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        cfg = self.config
        t = context.get_time()
        x = self._x(context).copy()
        i = self._i
        carry = int(x[i["msg_causes"]])   # the causes of each stream's newest message
        seen = 0                          # causes of messages rejected during this period
        streams = [(self._status_in, "status_seq", self._status_message, _STATUS_MSG),
                   (self._ft_in, "ft_seq", self._ft_message, _FT_MSG)]
        if self.robot_state:
            streams.append((self._robot_in, "robot_seq", self._robot_message, _ROBOT_MSG))
        for port, seq, handle, mask in streams:
            batch: MessageBatch = port.Eval(context)
            if batch.seq == x[i[seq]]:
                continue
            x[i[seq]] = batch.seq
            for arrival, data in batch.messages:
                result = handle(x, t, arrival, data)
                if result is not None:
                    carry = (carry & ~mask) | result
                    seen |= result

        causes = carry | seen
        slack = 0.5 * self._period   # the messages are taken up on the controller's grid
        if t - x[i["t_status"]] > cfg.status_timeout_s + slack:
            causes |= STATUS_STALE
        if t - x[i["t_ft"]] > cfg.ft_timeout_s + slack:
            causes |= FT_STALE
        clocks = [("t_status", STATUS_LOST), ("t_ft", FT_LOST)]
        if self.robot_state:
            clocks.append(("t_robot", ROBOT_STATE_LOST))
            if t - x[i["t_robot"]] > cfg.status_timeout_s + slack:
                causes |= ROBOT_STATE_STALE
            lost_robot = causes & (ROBOT_E_STOP | ROBOT_BRIDGE_ENDED)
        else:
            lost_robot = 0
        lost = int(x[i["lost"]]) | lost_robot
        for name, bit in clocks:
            since = x[i[name]] if math.isfinite(x[i[name]]) else x[i["t_start"]]
            if t - since > cfg.stream_give_up_s + slack:
                lost |= bit
        x[i["lost"]] = lost
        causes |= lost
        if self.robot_state:
            if causes & ROBOT_CAUSES:
                x[i["robot_hold"]] = 1.0
            q_c = self._commanded_in.Eval(context)
            error = float(np.max(np.abs(x[self._q] - q_c)))
            x[i["sync_error"]] = error
            if (x[i["latched"]] and x[i["robot_hold"]] and not (causes & ROBOT_CAUSES)
                    and not error <= cfg.resync_tolerance_rad):
                causes |= OUT_OF_SYNC
        if causes & WATCHDOG_CAUSES:
            x[i["latched"]] = 1.0
            x[i["clean_since"]] = math.inf
        else:
            if math.isinf(x[i["clean_since"]]):
                x[i["clean_since"]] = t
            if x[i["latched"]] and t - x[i["clean_since"]] >= cfg.resume_after_s - 1e-9:
                x[i["latched"]] = 0.0
                x[i["robot_hold"]] = 0.0
        x[i["msg_causes"]] = carry
        x[i["causes"]] = causes
        x[i["t_update"]] = t
        discrete_state.get_mutable_vector().SetFromVector(x)

    def _calc_fault(self, context: Context, output: BasicVector) -> None:
        output.SetAtIndex(0, self._get(context, "latched"))

    def _calc_safety_scale(self, context: Context, output: BasicVector) -> None:
        # Accepted robot states are finite (an invalid one is rejected and holds).
        output.SetAtIndex(0, min(max(self._get(context, "robot_scale"), 0.0), 1.0))

    def _calc_ft_fault(self, context: Context, output: BasicVector) -> None:
        output.SetAtIndex(0, 1.0 if int(self._get(context, "causes")) & FT_CAUSES else 0.0)

    def gave_up(self, context: Context) -> str:
        """``""`` while both streams live; else the reason (``status_lost``, ``ft_lost`` or
        ``status_lost+ft_lost``). ``context`` is the root context."""
        lost = int(self._get(self.GetMyContextFromRoot(context), "lost"))
        return _lost_reason(lost, int(self._get(self.GetMyContextFromRoot(context), "robot_end")))

    # ---- the fault log --------------------------------------------------------------------
    def _event(self, t: float, source: str, cause: str, detail: str, warn: bool = True) -> None:
        event = FaultEvent(t, source, cause, detail)
        self.events.append(event)
        if warn:
            LOGGER.warning("t = %.3f s: %s %s: %s", t, source, cause, detail)

    def _age(self, x: np.ndarray, t: float, name: str) -> str:
        value = x[self._i[name]]
        return "never" if math.isinf(value) else f"{t - value:.3f} s ago"

    def _detail(self, bit: int, x: np.ndarray, t: float) -> str:
        cfg, i = self.config, self._i
        if bit == STATUS_STALE:
            if math.isinf(x[i["t_status"]]):
                return "no status message received yet"
            return (f"no valid status for {t - x[i['t_status']]:.3f} s "
                    f"(> {cfg.status_timeout_s:g} s)")
        if bit == FT_STALE:
            if math.isinf(x[i["t_ft"]]):
                return "no FT message received yet"
            return f"no valid FT reading for {t - x[i['t_ft']]:.3f} s (> {cfg.ft_timeout_s:g} s)"
        if bit in (STATUS_LOST, FT_LOST):
            name = "status" if bit == STATUS_LOST else "FT"
            key = "t_status" if bit == STATUS_LOST else "t_ft"
            return (f"no accepted {name} message for {cfg.stream_give_up_s:g} s "
                    f"(hardware.stream_give_up_s; last accepted {self._age(x, t, key)}, last "
                    f"{name} message of any kind {self._age(x, t, key + '_any')}): giving up, "
                    "the run ends")
        if bit == ROBOT_STATE_LOST:
            return (f"no valid robot-state message on {cfg.robot_state_channel!r} for "
                    f"{cfg.stream_give_up_s:g} s (hardware.stream_give_up_s; last valid "
                    f"{self._age(x, t, 't_robot')}): giving up, the run ends")
        if bit == ROBOT_STATE_STALE:
            if math.isinf(x[i["t_robot"]]):
                return f"no robot-state message on {cfg.robot_state_channel!r} received yet"
            return (f"no valid robot state for {t - x[i['t_robot']]:.3f} s "
                    f"(> {cfg.status_timeout_s:g} s)")
        if bit == ROBOT_STATE_INVALID:
            return "robot-state message without every flag or with non-finite values: rejected"
        if bit == ROBOT_E_STOP:
            return "the robot reports an E-stop: holding; the run ends"
        if bit == ROBOT_BRIDGE_ENDED:
            code = int(x[i["robot_end"]])
            return (f"the robot bridge ended its session: {BRIDGE_END.get(code, code)} "
                    "(robot-state channel; its log says more): the run ends")
        if bit == ROBOT_IN_ERROR:
            return "the robot reports an error (alarm): holding"
        if bit == ROBOT_CONTACT_STOP:
            return (f"the robot reports a contact stop (code {x[i['robot_contact']]:g}): "
                    "holding")
        if bit == ROBOT_NO_MOTION:
            return "the robot bridge reports motion not possible: holding"
        if bit == OUT_OF_SYNC:
            return (f"the robot's flags are clear; waiting for the re-sync: max |q_measured − "
                    f"q_commanded| = {x[i['sync_error']]:.4f} rad > "
                    f"hardware.resync_tolerance_rad = {cfg.resync_tolerance_rad:g}")
        if bit == STATUS_WRONG_JOINTS:
            return (f"status message with {int(x[i['bad_joints']])} joints, expected {self._n}: "
                    "rejected")
        if bit == STATUS_NON_FINITE:
            return "status message with non-finite positions or velocities: rejected"
        if bit == STATUS_IMPLAUSIBLE:
            k = int(x[i["jump_joint"]])
            dt = x[i["jump_dt"]]
            vmax = self._vmax[k] if self._vmax is not None else math.nan
            return (f"{self.joint_names[k]} moved {x[i['jump_step']]:.4f} rad in "
                    f"{dt * 1e3:.1f} ms (utime {int(x[i['jump_utime']])} µs) since the last "
                    f"accepted status; at most {x[i['jump_allowed']]:.4f} rad is plausible "
                    f"({cfg.status_step_speed_factor:g} × {vmax:.3f} rad/s × "
                    f"{x[i['jump_dt_bound']] * 1e3:.1f} ms + "
                    f"{cfg.status_step_allowance_rad:g} rad): rejected")
        if bit == FT_NON_FINITE:
            return "FT message with non-finite values: rejected"
        return (f"FT reading at or beyond the sensor range: max |f| {x[i['ft_peak_force']]:.1f} N "
                f"(range ±{cfg.ft_force_range_N:g} N), max |τ| {x[i['ft_peak_torque']]:.2f} N·m "
                f"(range ±{cfg.ft_torque_range_Nm:g} N·m)")

    def _flush_order_events(self) -> None:
        """The out-of-order messages of the last update(s): a row each; a warning at most once a
        second per stream (with the count since the previous warning)."""
        for event in self._pending:
            last, quiet = self._order_warned[event.source]
            warn = event.t_s - last >= 1.0
            self._event(event.t_s, event.source, event.cause,
                        event.detail + (f" ({quiet} more since the last warning)" if warn and quiet
                                        else ""), warn=warn)
            self._order_warned[event.source] = (event.t_s, 0) if warn else (last, quiet + 1)
        self._pending.clear()

    def _log(self, context: Context) -> EventStatus:
        x = self._x(context)
        i = self._i
        t = float(x[i["t_update"]])
        if self._pending:
            self._flush_order_events()
        self._last_gaps = float(x[i["robot_gaps"]])
        if self.robot_state:
            self._log_safety_scale(t, min(max(float(x[i["robot_scale"]]), 0.0), 1.0))
        causes = int(x[i["causes"]])
        new = causes & ~self._logged_causes
        for bit, (source, cause) in CAUSE_NAMES.items():
            if new & bit:
                self._event(t, source, cause, self._detail(bit, x, t))
        self._logged_causes = causes
        latched = float(x[i["latched"]])
        if latched and not self._logged_latched:
            self._hold_started = t
            names = [CAUSE_NAMES[b][0] + " " + CAUSE_NAMES[b][1] for b in CAUSE_NAMES
                     if causes & b & WATCHDOG_CAUSES]
            self._event(t, "watchdog", "hold", "holding position (σ = 0): " + ", ".join(names))
        elif not latched and self._logged_latched:
            held = t - self._hold_started if self._hold_started is not None else math.nan
            resync = (f", measured within {self.config.resync_tolerance_rad:g} rad of the "
                      "command (re-synced)" if self.robot_state else "")
            self._event(t, "watchdog", "resume",
                        f"fresh valid data for {self.config.resume_after_s:g} s{resync}; "
                        f"resumed after {held:.3f} s of hold")
            self._hold_started = None
        self._logged_latched = latched
        if t - self._last_missing_log >= 1.0:
            self._log_stream_counts(t)
        lost = int(x[i["lost"]])
        if lost and self._stop_on_loss and not self._raised:
            self._raised = True
            self._log_stream_counts(t)
            bit = next(b for b in (ROBOT_BRIDGE_ENDED, ROBOT_E_STOP, STATUS_LOST, FT_LOST,
                                   ROBOT_STATE_LOST) if lost & b)
            raise StreamLost(_lost_reason(lost, int(x[i["robot_end"]])), t,
                             self._detail(bit, x, t))
        return EventStatus.Succeeded()

    def _log_safety_scale(self, t: float, scale: float) -> None:
        """Log a change of the robot's safety speed scale (≥ 0.01; at most once a second, and
        always when it returns to 1)."""
        if abs(scale - self._scale_logged) < 0.01 and not (
                scale == 1.0 and self._scale_logged != 1.0):
            return
        if t - self._scale_logged_t < 1.0 and scale != 1.0:
            return
        self._scale_logged, self._scale_logged_t = scale, t
        detail = (f"the robot's safety speed scale is {scale:.2f}: σ capped at {scale:.2f}"
                  if scale < 1.0 else "the robot's safety speed scale is back to 1: σ uncapped")
        self._event(t, "robot", "safety_scale", detail)

    def _log_stream_counts(self, t: float) -> None:
        self._last_missing_log = t
        if self.robot_state:
            gaps = self._last_gaps
            if gaps > self._gaps_logged:
                self._event(t, "robot", "sequence_gaps",
                            f"the bridge missed {gaps - self._gaps_logged:g} controller statuses "
                            f"in the last second ({gaps:g} in total)")
                self._gaps_logged = gaps
        for source in ("status", "ft"):
            stats = self.stream_stats(source)
            missing = stats.missing - self._missing_logged[source]
            if missing > 0:
                self._event(t, source, "missing",
                            f"{missing} messages missing from the sequence in the last second "
                            f"({stats.missing} in total, {stats.received} received)")
            self._missing_logged[source] = stats.missing
            bad = stats.undecodable - self._undecodable_logged[source]
            if bad > 0:
                self._event(t, source, "undecodable", f"{bad} undecodable messages dropped")
                self._undecodable_logged[source] = stats.undecodable

    def flush_log(self, context: Context) -> None:
        """Log what the last samples changed and the final stream counts (call after a run)."""
        own = self.GetMyContextFromRoot(context)
        self._raised = True   # a loss is logged, not raised, from here
        self._log(own)
        self._log_stream_counts(own.get_time())
        for source in ("status", "ft"):
            stats = self.stream_stats(source)
            unlisted = stats.out_of_order - self._order_logged[source]
            if unlisted > 0:
                self._event(own.get_time(), source, "out_of_order",
                            f"{unlisted} more out-of-order or replayed messages not listed "
                            f"(at most {MAX_ORDER_EVENTS} rows per stream)")

    def counters(self, context: Context) -> dict:
        """Accepted/rejected/ignored message counts and stream statistics, for the summary."""
        own = self.GetMyContextFromRoot(context)
        x, i = self._x(own), self._i
        out = {
            "status_accepted": int(x[i["n_status"]]),
            "status_rejected": int(x[i["n_status_rejected"]]),
            "status_implausible": int(x[i["n_status_implausible"]]),
            "status_ignored": int(x[i["n_status_old"]]),
            "ft_accepted": int(x[i["n_ft"]]),
            "ft_rejected": int(x[i["n_ft_rejected"]]),
            "ft_ignored": int(x[i["n_ft_old"]]),
        }
        for source in ("status", "ft"):
            stats = self.stream_stats(source)
            out[f"{source}_received"] = stats.received
            out[f"{source}_missing"] = stats.missing
            out[f"{source}_undecodable"] = stats.undecodable
            out[f"{source}_out_of_order"] = stats.out_of_order
            out[f"{source}_late"] = stats.late
            out[f"{source}_replayed"] = stats.replayed
        if self.robot_state:
            stats = self.robot_stream.stats
            out["robot_state_accepted"] = int(x[i["n_robot"]])
            out["robot_state_rejected"] = int(x[i["n_robot_rejected"]])
            out["robot_state_received"] = stats.received
            out["robot_state_missing"] = stats.missing
            out["robot_state_undecodable"] = stats.undecodable
            out["robot_safety_scale"] = float(x[i["robot_scale"]])
            out["robot_safety_scale_min"] = float(x[i["robot_scale_min"]])
            out["robot_sequence_gaps"] = int(x[i["robot_gaps"]])
        out["holds"] = sum(1 for e in self.events if e.cause == "hold")
        out["lost"] = _lost_reason(int(x[i["lost"]]), int(x[i["robot_end"]]))
        return out


def _lost_reason(lost: int, end_code: int = 0) -> str:
    """The reason of the lost bits, ``+``-joined; the bridge's end code names its own (e.g.
    ``status_lost``: the bridge lost the controller's status stream)."""
    names = []
    if lost & ROBOT_BRIDGE_ENDED:
        names.append(BRIDGE_END.get(end_code, "bridge_ended"))
    names += [name for bit, name in ((ROBOT_E_STOP, "e_stop"), (STATUS_LOST, "status_lost"),
                                     (FT_LOST, "ft_lost"), (ROBOT_STATE_LOST, "robot_state_lost"))
              if lost & bit]
    return "+".join(dict.fromkeys(names))
