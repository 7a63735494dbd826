"""``cowlift driver-sim``: a simulated robot bridge that speaks the controller's LCM protocol.

The stand-in for a real robot bridge (and the reference for anyone writing one): the simulated
station (plant, joint position driver, wrist FT 300 with its sensor model) with the simulated
partner, behind the same three channels a bridge to a real controller would serve (see
:mod:`cowlift_drake.link.protocol` and ``docs/hardware.md``)::

    COWLIFT_COMMAND ─► LcmSubscriberSystem ─► DriverCommandGate ─► station.robot.position_commanded
    station.robot.position_measured / velocity_estimated ─► StatusPublisher ─► COWLIFT_STATUS
    station.ft.wrench_sensor (the station's FtSensorModel) ─► FtPublisher ─► COWLIFT_FT
    SimulatedHuman ⇄ station (handle pose/velocity → force on the handle)

Life cycle: until the first command arrives the bridge publishes status and FT of the robot at
rest at the transport's start (nothing is simulated, the partner waits); the first command starts
the simulation in real time (driver time t = 0), so the partner and the controller start
together. It runs until ``duration_s`` of driver time, until no command has arrived for
``idle_exit_s``, or until stopped (SIGTERM/SIGINT), and then writes a JSON report.

Driver-side safety (:class:`DriverCommandGate`): a command with the wrong joint count, non-finite
values, a position beyond a joint limit, or a step implying a joint speed above its limit or a TCP
speed above the ISO cap is rejected (the robot keeps executing the accepted ones) and reported
with time and cause; the executed setpoint is jitter-buffered and speed-clamped.

Fault injection on the wire (:class:`WireFaults`, for tests): drop a fraction of the status
messages, stall the status stream, send NaN FT readings, send status with a wrong joint count.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from drake import lcmt_iiwa_command
from pydrake.common.value import Value
from pydrake.lcm import DrakeLcm, DrakeLcmInterface
from pydrake.systems.framework import (
    BasicVector,
    Context,
    Diagram,
    DiagramBuilder,
    DiscreteValues,
    EventStatus,
    LeafSystem,
)
from pydrake.systems.lcm import LcmInterfaceSystem, LcmSubscriberSystem
from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from cowlift_drake.dmp.demo import Demo
from cowlift_drake.errors import CowliftError
from cowlift_drake.execution import make_simulator
from cowlift_drake.fileio import write_json_atomic
from cowlift_drake.link.command_gate import CommandGateCore
from cowlift_drake.link.config import HardwareConfig, hardware_config
from cowlift_drake.link.protocol import (
    encode_ft,
    encode_status,
    utime_us,
)
from cowlift_drake.link.realtime import realtime_loop
from cowlift_drake.link.station import LcmPoller
from cowlift_drake.link.streams import StreamMonitor, TolerantSerializer
from cowlift_drake.link.watchdog import FaultEvent
from cowlift_drake.scenario import Scenario
from cowlift_drake.station.simulated import (
    MakeStation,
    get_plant,
    set_initial_configuration,
    with_welded_part,
)
from cowlift_drake.systems.frame_path import frame_position_path
from cowlift_drake.systems.partner.human import HumanParams, SimulatedHuman

LOGGER = logging.getLogger("cowlift_drake.hardware.driver")

Window = tuple[float, float]


@dataclass
class WireFaults:
    """Faults injected on the wire by the driver (times: driver time t, s, from the start).

    - ``drop_status_ratio`` (0): each status message is dropped with this probability
      (Bernoulli, generator seeded with ``drop_seed``).
    - ``stall_status`` (None): ``(at_s, for_s)``: no status is published in [at, at + for).
    - ``nan_ft`` (None): ``(at_s, for_s)``: FT messages carry NaN in that window.
    - ``wrong_joints`` (None): ``(at_s, for_s)``: status messages carry ``wrong_joint_count``
      joints in that window.
    """

    drop_status_ratio: float = 0.0
    drop_seed: int = 0
    stall_status: Window | None = None
    nan_ft: Window | None = None
    wrong_joints: Window | None = None
    wrong_joint_count: int = 7

    def __post_init__(self) -> None:
        if not (0.0 <= self.drop_status_ratio < 1.0):
            raise CowliftError(
                f"drop-status ratio must be in [0, 1), got {self.drop_status_ratio!r}"
            )
        for name in ("stall_status", "nan_ft", "wrong_joints"):
            w = getattr(self, name)
            if w is not None and not (len(w) == 2 and w[0] >= 0 and w[1] > 0):
                raise CowliftError(f"{name}: expected (at_s ≥ 0, for_s > 0), got {w!r}")

    @staticmethod
    def active(window: Window | None, t: float | None) -> bool:
        return window is not None and t is not None and window[0] <= t < window[0] + window[1]


class TcpPoint:
    """Forward kinematics of one frame's origin (the TCP), for the bridge's TCP speed checks:
    ``p(q)`` (m, world) on a private plant context.

    The last :data:`MEMO` results are remembered by the exact bytes of ``q``: each check
    compares a new configuration with the previous one, whose TCP the check before computed,
    so half the evaluations (about 25 µs each) are lookups in the FANUC bridge's tick."""

    #: How many results are remembered.
    MEMO = 4

    def __init__(self, plant, frame, model_instance):
        self._plant = plant
        self._frame = frame
        self._instance = model_instance
        self._context = plant.CreateDefaultContext()
        self._memo: dict[bytes, np.ndarray] = {}

    def __call__(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        key = q.tobytes()
        p = self._memo.get(key)
        if p is None:
            self._plant.SetPositions(self._context, self._instance, q)
            p = self._frame.CalcPoseInWorld(self._context).translation()
            if len(self._memo) >= self.MEMO:
                del self._memo[next(iter(self._memo))]
            self._memo[key] = p
        return p.copy()


class DriverCommandGate(LeafSystem):
    """The bridge's command check and execution: only commands a robot could safely execute get
    through, and they are executed on a steady time base.

    Checks. Every ``update_period_s`` (Δt, the plant step) it samples the newest command
    message. A message with a new ``utime`` u is decoded (wire → model joint convention) and
    accepted only if it has ``n`` joints, finite values, every joint within ``[lower + margin,
    upper − margin]``, and an implied joint speed

        |q_i − q_prev,i| / Δu ≤ fraction · v_max,i,   Δu = u − u_prev

    (u in the controller's clock, so network jitter and lost messages do not fake speeds: the
    step is played back over Δu, below), and, with ``tcp``, a TCP speed ``|p(q) − p(q_prev)| /
    Δu`` at most ``tcp_speed_cap_m_s`` (the ISO 10218 reduced speed, as a cobot controller's
    safety function checks it). A command not newer than the last accepted one is out
    of order. The stream starts afresh from the current setpoint (the step checked over one
    command period, the time the start ramp takes) on the first command and when u is more
    than :attr:`RESTART_S` older than the last (the controller restarted). A rejected command
    is not executed; each rejection is appended to :attr:`events` and logged.

    Execution (a jitter buffer with a regulated clock, as a real bridge's interpolator works).
    The setpoint follows the accepted commands ``(u_k, q_k)`` at a playback time c (controller
    clock) that trails the newest command by the buffer fill ``f = u_newest − c``::

        c ← min(c + r Δt, u_newest),   r = 1 + clamp(G (f − B), −0.1, 0.1)
        target = linear interpolation of the commands at c
        setpoint ← setpoint + clamp(target − setpoint, ± m · fraction · v_max Δt)

    with B = ``driver_buffer_s``, G = :attr:`GAIN` (1/s) and m = :attr:`EXECUTION_SPEED_MARGIN`
    (room for the servo's overshoot). So late, bunched or lost commands (up to about
    B) do not make the robot stop and go, a controller that stalls for up to
    :attr:`HISTORY_S` is followed along its path (the robot pauses, then plays the missed part
    back at most 10 % faster), the playback speed stays within 10 % of the commanded one while
    the clocks of the two machines wander, and the setpoint never moves a joint faster than
    ``m`` times its limit, nor the TCP faster than ``m`` times the cap. If the playback falls more than :attr:`HISTORY_S` behind, the
    bridge declares the stream lost: it holds and accepts only a command it can start from
    (as on the first command).

    Commands are received every ``update_period_s``; the setpoint moves every
    ``playback_period_s`` (default: the same; the driver uses the plant step).

    .. pydrake_system::

        name: DriverCommandGate
        input_ports:
        - command_message
        output_ports:
        - position

    Ports: input ``command_message`` (abstract ``lcmt_iiwa_command``); output ``position``
    (n, rad, the setpoint).
    """
    #: The constants of the core (:class:`~cowlift_drake.link.command_gate.CommandGateCore`).
    RESTART_S = CommandGateCore.RESTART_S
    GAIN = CommandGateCore.GAIN
    MAX_RATE_DEVIATION = CommandGateCore.MAX_RATE_DEVIATION
    HISTORY_S = CommandGateCore.HISTORY_S
    EXECUTION_SPEED_MARGIN = CommandGateCore.EXECUTION_SPEED_MARGIN

    def __init__(self, q0: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                 v_max: np.ndarray, command_period_s: float, config: HardwareConfig,
                 update_period_s: float = 0.001, tcp: TcpPoint | None = None,
                 tcp_speed_cap_m_s: float = math.inf, playback_period_s: float | None = None):
        super().__init__()
        # Commands are received every update; the setpoint moves every `_every` updates.
        self._every = 1 if playback_period_s is None else max(
            1, round(playback_period_s / update_period_s))
        self._n = n = len(q0)
        self._dt = float(update_period_s)
        #: The checks and the jitter buffer (the state layout is the core's).
        self.core = CommandGateCore(n, lower, upper, v_max, command_period_s, config, tcp=tcp,
                                    tcp_speed_cap_m_s=tcp_speed_cap_m_s)
        self._in = self.DeclareAbstractInputPort("command_message", Value(lcmt_iiwa_command()))
        self.DeclareDiscreteState(self.core.initial(np.asarray(q0, float)))
        self.DeclarePeriodicDiscreteUpdateEvent(update_period_s, 0.0, self._update)
        self.DeclareVectorOutputPort("position", n, self._calc, {self.xd_ticket()})

    @property
    def events(self) -> list[FaultEvent]:
        return self.core.events

    @property
    def max_speed_ratio(self) -> float:
        return self.core.max_speed_ratio

    def set_initial_position(self, root_context: Context, q0: np.ndarray) -> None:
        self.GetMyMutableContextFromRoot(root_context).SetDiscreteState(
            self.core.initial(np.asarray(q0, float)))

    def counts(self, context: Context) -> dict:
        return self.core.counts(
            self.GetMyContextFromRoot(context).get_discrete_state_vector().value())

    def check(self, q: np.ndarray, q_prev: np.ndarray, dt_s: float) -> str:
        """The reason ``q`` must be rejected (model convention, rad), or ``""``."""
        return self.core.check(q, q_prev, dt_s)

    def _calc(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(context.get_discrete_state_vector().value()[self.core.sp])

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        # The update buffer starts as a copy of the current state; change it in place.
        x = discrete_state.get_mutable_vector().get_mutable_value()
        msg: lcmt_iiwa_command = self._in.Eval(context)
        if (not (msg.utime == 0 and msg.num_joints == 0)
                and msg.utime != self.core.utime_seen(x)):
            self.core.receive(msg, x, context.get_time())
        if not self.core.active(x) or round(context.get_time() / self._dt) % self._every:
            return
        self.core.play(x, context.get_time(), self._dt * self._every)


class _Publisher(LeafSystem):
    """Base of the driver's periodic publishers: driver clock and counters.

    .. pydrake_system::

        name: _Publisher
        input_ports: []
        output_ports: []

    No ports of its own (the subclasses declare their inputs).
    """

    def __init__(self, lcm: DrakeLcmInterface, channel: str, period_s: float, offset_s: float):
        super().__init__()
        self._lcm = lcm
        self._channel = channel
        self.utime_base_us = 0
        #: Periodic publication is off until the bridge starts (not from Initialize()).
        self.enabled = False
        self.counts: dict[str, int] = {"published": 0}
        self.wall_s: dict[str, tuple[float, float]] = {}
        self.DeclarePeriodicPublishEvent(period_s, offset_s, self._periodic)

    def _periodic(self, context: Context) -> EventStatus:
        if not self.enabled:
            return EventStatus.DidNothing()
        t = context.get_time()
        self.publish(context, self.utime_base_us + utime_us(t), t)
        return EventStatus.Succeeded()

    def _count(self, key: str) -> None:
        """Count an injected fault and remember when (wall clock, ``time.perf_counter``) the
        first and last affected message would have gone out."""
        self.counts[key] = self.counts.get(key, 0) + 1
        now = time.perf_counter()
        first, _ = self.wall_s.get(key, (now, now))
        self.wall_s[key] = (first, now)

    def publish(self, context: Context, utime: int, t_fault: float | None) -> None:
        raise NotImplementedError


class StatusPublisher(_Publisher):
    """Publishes ``lcmt_iiwa_status`` every ``status_period_s`` (wire joint convention).

    ``utime`` = driver clock (µs). Injects the status faults of :class:`WireFaults` and keeps
    the safety figures of the executed motion: :attr:`max_speed_ratio` = max |q̇_i| / v_max,i,
    :attr:`max_tcp_speed_m_s` = max ‖v_TCP‖ and :attr:`min_limit_margin_rad` = min distance of
    any joint to its limits (at the status samples).

    .. pydrake_system::

        name: StatusPublisher
        input_ports:
        - position
        - velocity
        - commanded
        - tcp_velocity
        output_ports: []

    Ports: inputs ``position`` (n), ``velocity`` (n), ``commanded`` (n), model convention, and
    (optional) ``tcp_velocity`` (6, ``[ω; v]`` world).
    """

    def __init__(self, lcm, config: HardwareConfig, n: int, faults: WireFaults,
                 lower: np.ndarray, upper: np.ndarray, v_max: np.ndarray):
        super().__init__(lcm, config.status_channel, config.status_period_s, 0.0)
        self._fanuc = config.fanuc_j3_convention
        self._faults = faults
        self._rng = np.random.default_rng(faults.drop_seed)
        self._lower, self._upper, self._v_max = lower, upper, v_max
        self.max_speed_ratio = 0.0
        self.max_speed_at: tuple[float, int] | None = None   # (driver time s, joint 1-based)
        self.min_limit_margin_rad = math.inf
        #: If a list: one row [t, q (n), q̇ (n), setpoint (n)] per status sample (driver time).
        self.rows: list[np.ndarray] | None = None
        self.max_tcp_speed_m_s = 0.0
        self._q = self.DeclareVectorInputPort("position", n)
        self._v = self.DeclareVectorInputPort("velocity", n)
        self._qc = self.DeclareVectorInputPort("commanded", n)
        self._tcp_v = self.DeclareVectorInputPort("tcp_velocity", 6)

    def publish(self, context: Context, utime: int, t_fault: float | None) -> None:
        q, v = self._q.Eval(context), self._v.Eval(context)
        if self.rows is not None and t_fault is not None:
            self.rows.append(np.concatenate([[t_fault], q, v, self._qc.Eval(context)]))
        if self._tcp_v.HasValue(context):
            self.max_tcp_speed_m_s = max(self.max_tcp_speed_m_s,
                                         float(np.linalg.norm(self._tcp_v.Eval(context)[3:])))
        ratio = np.abs(v) / self._v_max
        if ratio.max() > self.max_speed_ratio:
            self.max_speed_ratio = float(ratio.max())
            self.max_speed_at = (context.get_time(), int(np.argmax(ratio)) + 1)
        self.min_limit_margin_rad = min(self.min_limit_margin_rad, float(
            np.min(np.minimum(q - self._lower, self._upper - q))))
        f = self._faults
        if t_fault is not None:
            if f.active(f.stall_status, t_fault):
                self._count("stalled")
                return
            if f.drop_status_ratio > 0 and self._rng.random() < f.drop_status_ratio:
                self._count("dropped")
                return
        joints = None
        if f.active(f.wrong_joints, t_fault):
            joints = f.wrong_joint_count
            self._count("wrong_joints")
        msg = encode_status(utime, q, v, self._qc.Eval(context), self._fanuc, num_joints=joints)
        self._lcm.Publish(self._channel, msg.encode())
        self.counts["published"] += 1


class FtPublisher(_Publisher):
    """Publishes ``lcmt_force_torque`` every ``ft_period_s`` (offset: one plant step after the
    sensor model's sample, so the newest sample goes out). Injects NaN bursts.

    .. pydrake_system::

        name: FtPublisher
        input_ports:
        - wrench
        output_ports: []

    Ports: input ``wrench`` (6, ``[τ; f]`` sensor frame, N·m and N).
    """

    def __init__(self, lcm, config: HardwareConfig, faults: WireFaults, offset_s: float):
        super().__init__(lcm, config.ft_channel, config.ft_period_s, offset_s)
        self._faults = faults
        self._w = self.DeclareVectorInputPort("wrench", 6)

    def publish(self, context: Context, utime: int, t_fault: float | None) -> None:
        w = self._w.Eval(context)
        if self._faults.active(self._faults.nan_ft, t_fault):
            w = np.full(6, np.nan)
            self._count("nan")
        self._lcm.Publish(self._channel, encode_ft(utime, w).encode())
        self.counts["published"] += 1


def add_simulated_partner(builder: DiagramBuilder, station: Diagram, scenario: Scenario,
                          planned=None, human: HumanParams | None = None) -> None:
    """Connect the station's ``human.handle_spatial_force``: the simulated partner following
    ``planned``'s handle path (``human``: their parameters, ``None`` = the scenario's), or no
    force at all when ``planned`` is ``None``. Shared by ``driver-sim`` and ``fake-fanuc``."""
    plant = get_plant(station)
    if planned is not None:
        robot = plant.GetModelInstanceByName(scenario.robot_model_instance)
        handle = plant.GetFrameByName("handle", plant.GetModelInstanceByName("cowl_lip"))
        handle_path = frame_position_path(plant, handle, planned.timed.trajectory,
                                          model_instance=robot)
        person = builder.AddNamedSystem("human", SimulatedHuman(
            handle_path, human if human is not None else scenario.human))
        builder.Connect(station.GetOutputPort("lip.handle_pose"),
                        person.GetInputPort("handle_pose"))
        builder.Connect(station.GetOutputPort("lip.handle_velocity"),
                        person.GetInputPort("handle_velocity"))
        force = person.GetOutputPort("spatial_force")
    else:
        force = builder.AddNamedSystem("no_partner",
                                       ConstantVectorSource(np.zeros(6))).get_output_port()
    builder.Connect(force, station.GetInputPort("human.handle_spatial_force"))


def hand_guide_trajectory(demo: Demo, lead_in_s: float, tail_s: float) -> PiecewisePolynomial:
    """The scripted hand-guided motion: rest at the demo's start for ``lead_in_s``, the demo's
    joint path (cubic through its samples, re-based to start at ``lead_in_s``), then rest."""
    t = demo.t_s - demo.t_s[0] + lead_in_s
    q = demo.q
    times = np.concatenate([[0.0], t, [t[-1] + tail_s]])
    samples = np.vstack([q[0], q, q[-1]]).T
    keep = np.concatenate([[True], np.diff(times) > 1e-9])
    return PiecewisePolynomial.CubicShapePreserving(times[keep], samples[:, keep], True)


@dataclass
class DriverReport:
    """What a driver-sim run did (written as JSON by ``cowlift driver-sim --report``)."""

    started: bool = False
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    #: Driver time over wall time while simulating (after the first command); < 1 means the
    #: simulation could not keep up with real time.
    realtime_factor: float = 0.0
    stop_reason: str = ""
    commands: dict = field(default_factory=dict)
    status: dict = field(default_factory=dict)
    ft: dict = field(default_factory=dict)
    faults_injected: dict = field(default_factory=dict)
    rejections: list = field(default_factory=list)
    max_joint_speed_ratio: float = 0.0
    max_joint_speed_at: list = field(default_factory=list)
    max_tcp_speed_m_s: float = 0.0
    min_joint_limit_margin_rad: float = math.inf
    q_final_rad: list = field(default_factory=list)

    def to_json(self) -> dict:
        d = asdict(self)
        d["min_joint_limit_margin_rad"] = (None if math.isinf(self.min_joint_limit_margin_rad)
                                           else self.min_joint_limit_margin_rad)
        return d


class DriverSim:
    """The simulated robot bridge (module docstring).

    ``planned`` (a :class:`~cowlift_drake.planning.transport.PlannedTransport`) gives the start
    configuration and the path the simulated partner follows; ``human`` their parameters
    (``None``: the scenario's; pass :meth:`HumanParams.passive` for a partner without intent).
    With ``hand_guide`` (a :class:`~cowlift_drake.dmp.demo.Demo`) there is no partner and commands
    are ignored: the robot follows the scripted hand-guided motion (``lead_in_s`` at rest,
    the demo, ``tail_s`` at rest), as in a teaching session.
    """

    def __init__(self, scenario: Scenario, *, planned=None, human: HumanParams | None = None,
                 hand_guide: Demo | None = None, faults: WireFaults | None = None,
                 lcm: DrakeLcmInterface | None = None, config: HardwareConfig | None = None,
                 lead_in_s: float = 1.0, tail_s: float = 1.5, partner: bool = True):
        if (planned is None) == (hand_guide is None):
            raise CowliftError("DriverSim: give either a planned transport or a hand_guide demo")
        self.scenario = scenario
        self.config = cfg = config if config is not None else hardware_config(scenario)
        self.faults = faults if faults is not None else WireFaults()
        self.lcm = lcm if lcm is not None else DrakeLcm(cfg.resolved_url())
        self.hand_guided = hand_guide is not None
        period = scenario.simulation.controller_period_s

        builder = DiagramBuilder()
        self.station = station = builder.AddNamedSystem(
            "station", MakeStation(with_welded_part(scenario)))
        plant = get_plant(station)
        robot = plant.GetModelInstanceByName(scenario.robot_model_instance)
        n = plant.num_positions(robot)
        lower = plant.GetPositionLowerLimits()[:n]
        upper = plant.GetPositionUpperLimits()[:n]
        v_max = plant.GetVelocityUpperLimits()[:n]

        builder.AddNamedSystem("lcm", LcmInterfaceSystem(self.lcm))
        builder.AddNamedSystem("lcm_poller", LcmPoller(cfg.lcm_poll_period_s))
        self._cmd_monitor = StreamMonitor(self.lcm, cfg.command_channel, lcmt_iiwa_command,
                                          "utime", period)
        self.gate = None
        if hand_guide is not None:
            self.duration_s = lead_in_s + hand_guide.duration_s + tail_s
            traj = hand_guide_trajectory(hand_guide, lead_in_s, tail_s)
            self.q0 = np.asarray(hand_guide.q[0], float)
            source = builder.AddNamedSystem("hand_guide", TrajectorySource(traj))
            command = source.get_output_port()
        else:
            self.duration_s = math.inf
            self.q0 = planned.timed.trajectory.value(0).ravel()
            sub = builder.AddNamedSystem("command_subscriber", LcmSubscriberSystem(
                cfg.command_channel, TolerantSerializer(lcmt_iiwa_command), self.lcm))
            tcp = TcpPoint(plant, plant.GetFrameByName(
                "tcp", plant.GetModelInstanceByName("gripper")), robot)
            self.gate = builder.AddNamedSystem("command_gate", DriverCommandGate(
                self.q0, lower, upper, v_max, period, cfg,
                update_period_s=min(scenario.plant.time_step, cfg.lcm_poll_period_s),
                playback_period_s=scenario.plant.time_step, tcp=tcp,
                tcp_speed_cap_m_s=scenario.limits.tcp_speed_cap_m_s))
            builder.Connect(sub.get_output_port(), self.gate.GetInputPort("command_message"))
            command = self.gate.GetOutputPort("position")
        builder.Connect(command, station.GetInputPort("robot.position_commanded"))

        add_simulated_partner(builder, station, scenario, planned if partner else None, human)

        self.status_pub = builder.AddNamedSystem("status_publisher", StatusPublisher(
            self.lcm, cfg, n, self.faults, lower, upper, v_max))
        builder.Connect(station.GetOutputPort("robot.position_measured"),
                        self.status_pub.GetInputPort("position"))
        builder.Connect(station.GetOutputPort("robot.velocity_estimated"),
                        self.status_pub.GetInputPort("velocity"))
        builder.Connect(command, self.status_pub.GetInputPort("commanded"))
        builder.Connect(station.GetOutputPort("tcp.velocity"),
                        self.status_pub.GetInputPort("tcp_velocity"))
        self.ft_pub = builder.AddNamedSystem("ft_publisher", FtPublisher(
            self.lcm, cfg, self.faults, scenario.plant.time_step))
        # The reading of the sensor model inside the simulated station (scenario ft_sensor).
        builder.Connect(station.GetOutputPort("ft.wrench_sensor"),
                        self.ft_pub.GetInputPort("wrench"))
        self.diagram: Diagram = builder.Build()
        self.diagram.set_name("cowlift_driver_sim")

        self.stop_requested = False

    # ---- running ------------------------------------------------------------------------------
    def _wait_for_first_command(self, context: Context, max_wait_s: float) -> bool:
        """Publish the robot at rest until a command arrives (phase 1). True if one did."""
        cfg = self.config
        period_us = utime_us(cfg.status_period_s)
        ft_every = max(1, round(cfg.ft_period_s / cfg.status_period_s))
        status_context = self.status_pub.GetMyContextFromRoot(context)
        ft_context = self.ft_pub.GetMyContextFromRoot(context)
        t0 = time.perf_counter()
        k = 0
        while self._cmd_monitor.stats.received == 0 and not self.stop_requested:
            k += 1
            deadline = t0 + k * cfg.status_period_s
            if deadline - t0 > max_wait_s:
                break
            remaining = deadline - time.perf_counter()
            if remaining > 0:
                self.lcm.HandleSubscriptions(int(remaining * 1000))
            remaining = deadline - time.perf_counter()
            if remaining > 0:
                time.sleep(remaining)
            self.status_pub.publish(status_context, k * period_us, None)
            if k % ft_every == 0:
                self.ft_pub.publish(ft_context, k * period_us, None)
        # The simulation's first publication is at t = one period (t = 0 passed, disabled, in
        # Initialize()): it carries base + period = (k + 1) periods, the next in the sequence.
        base = k * period_us
        self.status_pub.utime_base_us = base
        self.ft_pub.utime_base_us = base
        return self._cmd_monitor.stats.received > 0

    def run(self, duration_s: float | None = None, *, idle_exit_s: float | None = None,
            max_wait_s: float = math.inf) -> DriverReport:
        """Run the bridge (module docstring) and return its report.

        ``duration_s``: driver time to simulate after the start (default: until stopped; with
        ``hand_guide`` the scripted motion's length); ``idle_exit_s``: stop when no command has
        arrived for this long (wall clock); ``max_wait_s``: give up waiting for the first command.
        """
        report = DriverReport()
        context = self.diagram.CreateDefaultContext()
        set_initial_configuration(self.station, context, self.q0,
                                  self.scenario.robot_model_instance)
        if self.gate is not None:
            self.gate.set_initial_position(context, self.q0)
        simulator = make_simulator(self.diagram, context, self.scenario.simulator,
                                   realtime=True)   # the robot's stand-in runs in real time
        reason = {"value": "duration"}

        def monitor(_root) -> EventStatus:
            if self.stop_requested:
                reason["value"] = "stopped"
                return EventStatus.ReachedTermination(self.diagram, "stopped")
            last = self._cmd_monitor.stats.last_arrival_s
            if (idle_exit_s is not None and last is not None
                    and time.perf_counter() - last > idle_exit_s):
                reason["value"] = "idle"
                return EventStatus.ReachedTermination(self.diagram, "no commands")
            return EventStatus.Succeeded()

        simulator.set_monitor(monitor)
        end = self.duration_s if duration_s is None else duration_s
        wall0 = time.perf_counter()
        # From the first status on, nothing may pause the loop (garbage collection included).
        with realtime_loop(self.config.realtime_priority):
            simulator.Initialize()
            if self.hand_guided:
                started = True
                base = utime_us(self.config.status_period_s)
                self.status_pub.utime_base_us = self.ft_pub.utime_base_us = base
            else:
                started = self._wait_for_first_command(context, max_wait_s)
            report.started = started
            if started and not self.stop_requested:
                self.status_pub.enabled = self.ft_pub.enabled = True
                simulator.ResetStatistics()   # the real-time clock starts now
                wall_start = time.perf_counter()
                simulator.AdvanceTo(end)
                running = time.perf_counter() - wall_start
                report.realtime_factor = context.get_time() / running if running > 0 else 0.0
                report.stop_reason = reason["value"]
            else:
                report.stop_reason = "stopped" if self.stop_requested else "no command"
        report.wall_time_s = time.perf_counter() - wall0
        report.sim_time_s = context.get_time()
        self._fill_report(report, context)
        return report

    def _fill_report(self, report: DriverReport, context: Context) -> None:
        if self.gate is not None:
            report.commands = self.gate.counts(context)
            report.rejections = [asdict(e) for e in self.gate.events]
        stats = self._cmd_monitor.stats
        report.commands.update({"messages": stats.received, "missing": stats.missing,
                                "undecodable": stats.undecodable,
                                "out_of_order": stats.out_of_order})
        report.status = dict(self.status_pub.counts)
        report.ft = dict(self.ft_pub.counts)
        report.faults_injected = {
            "status_dropped": self.status_pub.counts.get("dropped", 0),
            "status_stalled": self.status_pub.counts.get("stalled", 0),
            "status_wrong_joints": self.status_pub.counts.get("wrong_joints", 0),
            "ft_nan": self.ft_pub.counts.get("nan", 0),
            "config": asdict(self.faults),
            # When (time.perf_counter, CLOCK_MONOTONIC: comparable across processes on this
            # machine) the first and last affected message were due.
            "wall_s": {**self.status_pub.wall_s, **self.ft_pub.wall_s},
        }
        report.max_joint_speed_ratio = self.status_pub.max_speed_ratio
        report.max_joint_speed_at = list(self.status_pub.max_speed_at or [])
        report.max_tcp_speed_m_s = self.status_pub.max_tcp_speed_m_s
        report.min_joint_limit_margin_rad = self.status_pub.min_limit_margin_rad
        plant = get_plant(self.station)
        q = plant.GetPositions(plant.GetMyContextFromRoot(context))
        report.q_final_rad = [float(x) for x in q]


def log_columns(n: int = 6) -> list[str]:
    """Columns of the driver's motion log (``cowlift driver-sim --log``)."""
    return (["t_s"] + [f"q{i}_rad" for i in range(1, n + 1)]
            + [f"v{i}_rad_s" for i in range(1, n + 1)]
            + [f"setpoint{i}_rad" for i in range(1, n + 1)])


def write_report(path: Path, report: DriverReport) -> None:
    """Write the report as JSON (atomically)."""
    write_json_atomic(path, report.to_json(), default=None, permissions=None)


