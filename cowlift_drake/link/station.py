"""MakeHardwareStation: the station's port names, backed by LCM instead of a simulated plant.

``MakeStation(scenario, hardware=True)`` calls :func:`MakeHardwareStation`. The diagram::

    robot.position_commanded ─► CommandEncoder ─► CommandOutbox ─► CommandStreamer (its own
                                                  thread) ─► COWLIFT_COMMAND
    COWLIFT_STATUS, COWLIFT_FT (and hardware.robot_state_channel, if set) ─► UdpmReceiver (its own socket and thread: every message)
        ─► LcmReceiver (each period's messages) ─► HardwareWatchdog ─► q, v, wrench, ft.fault,
                                                                        watchdog.fault
                                              [q; v] ─► FrameKinematics(plant) ─► poses, velocities
                                              q ─► MultibodyPositionToGeometryPose ─► SceneGraph

Exported ports: the table :data:`cowlift_drake.station.ports.PORTS` without its simulation-only
ports (checked when the station is built); on hardware they mean:

====================================  ======  ==============================================
port                                  kind    meaning (units)
====================================  ======  ==============================================
``robot.position_commanded``          in 6    joint position command q_c (rad, model/URDF)
``human.handle_spatial_force``        in 6    accepted and ignored (a real person pushes)
``robot.position_measured``           out 6   last accepted measured q (rad)
``robot.velocity_estimated``          out 6   last accepted q̇ (rad/s)
``ft.wrench_sensor``                  out 6   last accepted FT reading [τ; f], sensor frame
``ft.pose``, ``tcp.pose``             out     X_WS, X_WT from forward kinematics of q
``tcp.velocity``                      out 6   V_WT = [ω; v] world, from q and q̇
``lip.handle_pose`` / ``…velocity``   out     the part's handle frame (kinematics)
``plant.state``                       out 12  [q; q̇] as measured
``query_object``                      out     SceneGraph query object (poses from q)
``ft.fault``                          out 1   1.0: FT stale, non-finite or out of range
``watchdog.fault``                    out 1   1.0: hold (stale/malformed data), latched
``robot.safety_scale``                out 1   the robot-state channel's safety speed scale
                                              (0–1; 1 without the channel): σ ≤ it
====================================  ======  ==============================================

The subsystem ``"plant"`` is the scenario's workcell ``MultibodyPlant``, used for kinematics
only: the station never simulates it (its discrete period is :data:`KINEMATIC_PLANT_PERIOD_S`,
far longer than any run; :func:`freeze_kinematic_plant` locks its joints so that its own,
unused state stays put). Channels, rates and thresholds come from the scenario's ``hardware``
section (:class:`~cowlift_drake.link.config.HardwareConfig`).
"""

from __future__ import annotations

import functools
import time

from drake import lcmt_force_torque, lcmt_iiwa_command, lcmt_iiwa_status, lcmt_robot_state
from pydrake.common.value import Value
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Role, SceneGraph
from pydrake.lcm import DrakeLcm, DrakeLcmInterface
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JointIndex
from pydrake.systems.framework import Context, Diagram, DiagramBuilder, EventStatus, LeafSystem
from pydrake.systems.primitives import PassThrough
from pydrake.systems.rendering import MultibodyPositionToGeometryPose

from cowlift_drake.errors import ScenarioError
from cowlift_drake.link.config import HardwareConfig, hardware_config
from cowlift_drake.link.outbox import CommandOutbox, CommandStreamer
from cowlift_drake.link.protocol import decode_robot_state, encode_command, utime_us
from cowlift_drake.link.streams import LcmReceiver, message_queues
from cowlift_drake.link.watchdog import HardwareWatchdog
from cowlift_drake.scenario import Scenario
from cowlift_drake.station.ports import (
    FT_SENSOR_FRAME,
    HANDLE_FRAME,
    TCP_FRAME,
    check_station_ports,
    export_input,
    export_output,
    station_frame,
)
from cowlift_drake.station.systems import FrameKinematics
from cowlift_drake.workcell import process_workcell_directives

#: Discrete period of the kinematics-only plant: longer than any run, so it never steps after t=0.
KINEMATIC_PLANT_PERIOD_S = 1.0e6


class CommandEncoder(LeafSystem):
    """Joint position command → ``lcmt_iiwa_command`` in the wire's joint convention.

    ``utime`` = the controller time t in µs (Drake's convention); ``joint_position`` =
    ``to_wire(q_c)`` (``J3 = q3 − q2`` with the FANUC convention).

    .. pydrake_system::

        name: CommandEncoder
        input_ports:
        - position
        output_ports:
        - message

    Ports: input ``position`` (n, rad); output ``message``.
    """

    def __init__(self, n_joints: int, fanuc_j3_convention: bool):
        super().__init__()
        self._fanuc = fanuc_j3_convention
        self._position = self.DeclareVectorInputPort("position", n_joints)
        self.DeclareAbstractOutputPort("message", lambda: Value(lcmt_iiwa_command()), self._calc,
                                       {self.time_ticket(), self.all_input_ports_ticket()})

    def _calc(self, context: Context, output) -> None:
        q = self._position.Eval(context)
        output.set_value(encode_command(utime_us(context.get_time()), q, self._fanuc))


class LcmPoller(LeafSystem):
    """A no-op publish event every ``period_s``: Drake's ``LcmInterfaceSystem`` handles received
    messages only between simulator steps, and each subscription queues one message, so the
    diagram must step at least as often as messages arrive.

    .. pydrake_system::

        name: LcmPoller
        input_ports: []
        output_ports: []

    No ports.
    """

    def __init__(self, period_s: float):
        super().__init__()
        self.DeclarePeriodicPublishEvent(period_s, 0.0, lambda context: EventStatus.DidNothing())


def _joint_names(plant: MultibodyPlant, n: int) -> list[str]:
    """The names of the plant's one-dof joints, in the order of their positions."""
    names = [f"joint_{k + 1}" for k in range(n)]
    for j in range(plant.num_joints()):
        joint = plant.get_joint(JointIndex(j))
        if joint.num_positions() == 1 and joint.position_start() < n:
            names[joint.position_start()] = joint.name()
    return names


def MakeHardwareStation(
    scenario: Scenario,
    meshcat: Meshcat | None = None,
    *,
    lcm: DrakeLcmInterface | None = None,
    config: HardwareConfig | None = None,
) -> Diagram:
    """The LCM-backed station for ``scenario`` (ports in the module docstring).

    ``lcm`` defaults to ``DrakeLcm(config.resolved_url())``; ``config`` to the scenario's
    ``hardware`` section (defaults if it has none). The command is published every
    ``simulation.controller_period_s``, ``hardware.command_phase`` of a period after the
    controller's update (the first at t = (1 + phase) periods, so that nothing is sent before
    the caller has checked the bridge's first status); at the same period the watchdog takes
    every status and FT message that arrived (``lcm_receiver``: with a ``udpm://`` URL its own
    socket and thread, see :mod:`~cowlift_drake.link.streams`; :func:`wait_for_bridge`,
    :func:`take_received` before a run, :func:`close_station` after it). In a real-time run, start the release thread right after the simulator's
    real-time origin, ``get_outbox(station).streamer.start(time.perf_counter(), url)`` after
    ``Simulator.ResetStatistics()``, and stop it after the run (``run_hardware_transport`` does
    both); otherwise every command is published when the diagram hands it over.
    """
    cfg = config if config is not None else hardware_config(scenario)
    period = scenario.simulation.controller_period_s
    builder = DiagramBuilder()
    export = functools.partial(export_output, builder, hardware=True)    # by the port table
    export_in = functools.partial(export_input, builder, hardware=True)

    scene_graph = builder.AddNamedSystem("scene_graph", SceneGraph())
    plant = MultibodyPlant(time_step=KINEMATIC_PLANT_PERIOD_S)
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    process_workcell_directives(plant, Parser(plant), scenario.directives,
                                packages=scenario.packages)
    if not plant.HasModelInstanceNamed(scenario.robot_model_instance):
        raise ScenarioError(
            f"{scenario.source}: robot_model_instance: no model instance named "
            f"{scenario.robot_model_instance!r} in the directives"
        )
    frames = {key: station_frame(plant, scoped, scenario.source) for key, scoped in
              (("tcp", TCP_FRAME), ("ft", FT_SENSOR_FRAME), ("lip.handle", HANDLE_FRAME))}
    plant.Finalize()
    builder.AddNamedSystem("plant", plant)
    robot = plant.GetModelInstanceByName(scenario.robot_model_instance)
    n = plant.num_positions(robot)
    if plant.num_positions() != n or plant.num_velocities() != n:
        raise ScenarioError(
            f"{scenario.source}: directives: the hardware station measures only the robot's "
            f"{n} joints, but the scene has {plant.num_positions()} positions; weld every other "
            "body"
        )

    lcm = lcm if lcm is not None else DrakeLcm(cfg.resolved_url())
    # Every status and FT message, in arrival order: a DrakeLcm subscription would keep only the
    # first message arriving between two simulator steps (hardware.streams). With a udpm URL a
    # socket and thread of their own receive; the diagram takes each period's messages.
    # With hardware.robot_state_channel set, the robot-state messages too (the watchdog holds on
    # the robot's flags and re-syncs against the command).
    streams = {"status_messages": cfg.status_channel, "ft_messages": cfg.ft_channel}
    if cfg.robot_state_channel:
        streams["robot_state_messages"] = cfg.robot_state_channel
    queues = message_queues(lcm, list(streams.values()))
    receiver = builder.AddNamedSystem("lcm_receiver", LcmReceiver(queues, streams, period))
    watchdog = builder.AddNamedSystem("watchdog", HardwareWatchdog(
        cfg, period, n, velocity_limits=plant.GetVelocityUpperLimits(),
        joint_names=_joint_names(plant, n), robot_state=bool(cfg.robot_state_channel)))
    for name in streams:
        builder.Connect(receiver.GetOutputPort(name), watchdog.GetInputPort(name))

    encoder = builder.AddNamedSystem("command_encoder",
                                     CommandEncoder(n, cfg.fanuc_j3_convention))
    commanded = builder.AddNamedSystem("position_commanded", PassThrough(n))
    builder.Connect(commanded.get_output_port(), encoder.GetInputPort("position"))
    # Commands leave at a fixed phase of the period after the controller's update, released on
    # time by a thread of their own (hardware.outbox). The first one at t = (1 + phase) periods:
    # nothing is published by Simulator.Initialize(), so a caller can check the bridge's first
    # status (robot at the plan's start?) before anything is commanded.
    offset = period + cfg.command_phase * period
    outbox = builder.AddNamedSystem("command_outbox", CommandOutbox(
        CommandStreamer(lcm, cfg.command_channel), period, offset))
    builder.Connect(encoder.GetOutputPort("message"), outbox.GetInputPort("message"))
    builder.Connect(watchdog.GetOutputPort("status_utime"), outbox.GetInputPort("status_utime"))
    if cfg.robot_state_channel:
        builder.Connect(commanded.get_output_port(), watchdog.GetInputPort("position_commanded"))
    export_in(commanded.get_input_port(), "robot.position_commanded")
    ignored = builder.AddNamedSystem("ignored_human_force", PassThrough(6))
    export_in(ignored.get_input_port(), "human.handle_spatial_force")

    export(watchdog.GetOutputPort("position_measured"), "robot.position_measured")
    export(watchdog.GetOutputPort("velocity_estimated"), "robot.velocity_estimated")
    export(watchdog.GetOutputPort("wrench"), "ft.wrench_sensor")
    export(watchdog.GetOutputPort("ft.fault"), "ft.fault")
    export(watchdog.GetOutputPort("watchdog.fault"), "watchdog.fault")
    export(watchdog.GetOutputPort("safety_scale"), "robot.safety_scale")
    export(watchdog.GetOutputPort("state"), "plant.state")

    kin = builder.AddNamedSystem("frame_kinematics", FrameKinematics(plant, frames))
    builder.Connect(watchdog.GetOutputPort("state"), kin.GetInputPort("state"))
    export(kin.GetOutputPort("tcp.pose"), "tcp.pose")
    export(kin.GetOutputPort("tcp.velocity"), "tcp.velocity")
    export(kin.GetOutputPort("ft.pose"), "ft.pose")
    export(kin.GetOutputPort("lip.handle.pose"), "lip.handle_pose")
    export(kin.GetOutputPort("lip.handle.velocity"), "lip.handle_velocity")

    to_pose = builder.AddNamedSystem("positions_to_poses", MultibodyPositionToGeometryPose(plant))
    builder.Connect(watchdog.GetOutputPort("position_measured"), to_pose.get_input_port())
    builder.Connect(to_pose.get_output_port(), scene_graph.get_source_pose_port(plant.get_source_id()))
    builder.Connect(scene_graph.get_query_output_port(), plant.get_geometry_query_input_port())
    export(scene_graph.get_query_output_port(), "query_object")
    if meshcat is not None:
        MeshcatVisualizer.AddToBuilder(
            builder, scene_graph, meshcat, MeshcatVisualizerParams(role=Role.kIllustration)
        )

    diagram = builder.Build()
    diagram.set_name("cowlift_hardware_station")
    check_station_ports(diagram, hardware=True, n_joints=n)
    return diagram


def freeze_kinematic_plant(station: Diagram, root_context: Context) -> None:
    """Lock every joint of the station's kinematics-only ``plant`` in ``root_context``, so its own
    (unused) state stays where it is instead of being stepped once at t = 0."""
    plant = station.GetSubsystemByName("plant")
    plant_context = plant.GetMyMutableContextFromRoot(root_context)
    for j in range(plant.num_joints()):
        joint = plant.get_joint(JointIndex(j))
        if joint.num_velocities() > 0:
            joint.Lock(plant_context)


def get_outbox(station: Diagram) -> CommandOutbox:
    """The station's command outbox (its ``streamer`` releases the commands)."""
    return station.GetSubsystemByName("command_outbox")


def get_watchdog(station: Diagram) -> HardwareWatchdog:
    return station.GetSubsystemByName("watchdog")


def get_receiver(station: Diagram) -> LcmReceiver:
    """The station's message receiver (``.queues`` holds what arrived and is not yet taken)."""
    return station.GetSubsystemByName("lcm_receiver")


def wait_for_bridge(station: Diagram, timeout_s: float) -> bool:
    """Block until a status and an FT message have arrived, or ``timeout_s`` (False)."""
    cfg = get_watchdog(station).config
    return get_receiver(station).queues.wait_for([cfg.status_channel, cfg.ft_channel], timeout_s)


def take_robot_state(station: Diagram, timeout_s: float) -> tuple[int, dict] | None:
    """With ``hardware.robot_state_channel`` set: wait up to ``timeout_s`` for a robot-state
    message, take every one that arrived and return ``(utime, flags)`` of the newest valid one
    (``None`` if there is none)."""
    cfg = get_watchdog(station).config
    queues = get_receiver(station).queues
    queues.wait_for([cfg.robot_state_channel], timeout_s)
    queues.poll()
    newest = None
    for _, data in queues.drain(cfg.robot_state_channel):
        try:
            msg = lcmt_robot_state.decode(data)
        except Exception:   # undecodable: skipped
            continue
        flags = decode_robot_state(msg)
        if flags is not None:
            newest = (int(msg.utime), flags)
    return newest


def wait_for_motion_possible(station: Diagram, timeout_s: float) -> dict | None:
    """With ``hardware.robot_state_channel`` set: wait up to ``timeout_s`` until the newest
    robot state says motion is possible, or that the bridge ended its session
    (``bridge_end`` ≠ 0); returns those flags, or the newest flags seen (``None``: none) at the
    timeout. The controller side starts its plan's clock only then (docs/hardware.md)."""
    deadline = time.monotonic() + timeout_s
    newest = None
    while True:
        got = take_robot_state(station, min(0.1, max(deadline - time.monotonic(), 0.0)))
        if got is not None:
            newest = got[1]
            if newest["motion_possible"] > 0.5 or newest.get("bridge_end", 0.0) != 0.0:
                return newest
        if time.monotonic() >= deadline:
            return newest


def take_received(station: Diagram) -> tuple[lcmt_iiwa_status | None, lcmt_force_torque | None]:
    """Take every message that arrived so far (before a run: the watchdog never sees them) and
    return the last decodable status and FT messages (``None`` if there is none)."""
    cfg = get_watchdog(station).config
    queues = get_receiver(station).queues
    queues.poll()
    out = []
    for channel, lcm_type in ((cfg.status_channel, lcmt_iiwa_status),
                              (cfg.ft_channel, lcmt_force_torque)):
        newest = None
        for _, data in queues.drain(channel):
            try:
                newest = lcm_type.decode(data)
            except Exception:   # undecodable: skipped
                continue
        out.append(newest)
    return tuple(out)


def close_station(station: Diagram) -> None:
    """Stop the station's receive thread and close its socket (after a run)."""
    get_receiver(station).queues.close()


__all__ = [
    "KINEMATIC_PLANT_PERIOD_S",
    "CommandEncoder",
    "LcmPoller",
    "MakeHardwareStation",
    "close_station",
    "freeze_kinematic_plant",
    "get_outbox",
    "get_receiver",
    "get_watchdog",
    "take_received",
    "wait_for_bridge",
    "wait_for_motion_possible",
]
