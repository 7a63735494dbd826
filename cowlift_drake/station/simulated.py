"""The station: the robot side of the diagram, simulated or (``hardware=True``) over LCM.

:func:`MakeStation` returns a Drake ``Diagram`` whose exported ports have the same names in both
variants, so the controller side (trajectory source, velocity scaling) is wired once. The ports,
their sizes, units and meaning are one table, :data:`cowlift_drake.station.ports.PORTS`; both
variants export through it and are checked against it when built. The simulated station also
exports the simulation-only ``ft.wrench_true`` (the ideal wrench, before the sensor model).

The simulated diagram::

    robot.position_commanded ─► command_interpolator ─► plant (+ gravity_feedforward) ─► q, q̇,
    human.handle_spatial_force ─► human_force_applier ─┘     plant.state, poses (frame_kinematics)
    plant reaction forces ─► ft_reaction ─► ft.wrench_true
                                        └─► ft_sensor (FtSensorModel) ─► ft.wrench_sensor,
                                                                 ft.fault, watchdog.fault

The simulated robot is a discrete ``MultibodyPlant`` (the scenario's ``plant:`` section, Drake's ``MultibodyPlantConfig``; step 4 ms) whose
joint actuators have implicit PD gains (``driver.kp``/``driver.kd``; stiff, like an industrial
position controller), fed with ``[q_c, q̇_c]`` where q̇_c is the discrete derivative of the command
at the controller period, plus a gravity feed-forward ``u = −τ_g(q)`` (Drake's
``InverseDynamics`` in gravity-compensation mode). The effort limits of the
model saturate the result. The ideal FT 300 wrench comes from the reaction force of the weld
between sensor and gripper (Drake has no wrist F/T system); the sensor model inside the station
(:class:`~cowlift_drake.systems.ft_sensor.FtSensorModel`, the scenario's ``ft_sensor`` section:
sampling, offset, noise, quantization, saturation) makes the reading ``ft.wrench_sensor`` and its
fault flag ``ft.fault`` of it, as the real sensor does on hardware.

**Sensor-fault hook.** ``MakeStation(scenario, ft_model=...)`` takes either an ``FtSensorModel``
of the caller's (any system with its ports) or a fault schedule, a sequence of
:class:`~cowlift_drake.systems.ft_sensor.SensorFault` (``"nan"``, ``"saturation"``,
``"dropout"`` at given times), applied by the scenario's sensor model: robustness tests and fault
studies inject sensor faults through it. ``watchdog.fault`` is 0 unless a scheduled ``"nan"`` or
``"dropout"`` is active (what the hardware watchdog holds on). ``robot.safety_scale`` is 1 (the
simulated controller never reduces its speed; on hardware the controller's safety speed scale).
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Sequence

import numpy as np
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (
    AddMultibodyPlant,
)
from pydrake.multibody.tree import JointActuatorIndex, PdControllerGains
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import Diagram, DiagramBuilder, System
from pydrake.systems.primitives import (
    ConstantVectorSource,
    Demultiplexer,
    StateInterpolatorWithDiscreteDerivative,
)

from cowlift_drake.errors import ScenarioError
from cowlift_drake.link.station import MakeHardwareStation
from cowlift_drake.scenario import Scenario
from cowlift_drake.station.grasp import PartAttachment, add_part_attachment, place_part
from cowlift_drake.station.gripper import SimulatedGripper2F140
from cowlift_drake.station.ports import (  # noqa: F401  (the frame names: re-exported)
    FT_SENSOR_FRAME,
    FT_TOOL_MODEL,
    HANDLE_FRAME,
    PART_GRASP_FRAME,
    TCP_FRAME,
    check_station_ports,
    export_input,
    export_output,
    station_frame,
)
from cowlift_drake.station.systems import (
    FrameKinematics,
    HandleForceApplier,
    WrenchFromReaction,
)
from cowlift_drake.systems.ft_sensor import FtSensorModel, SensorFault
from cowlift_drake.workcell import process_workcell_directives

#: What ``MakeStation``'s ``ft_model`` takes: the sensor model, or a fault schedule for the
#: scenario's sensor model.
FtModelArg = FtSensorModel | Sequence[SensorFault] | None


def _tool_weld(plant, sensor_frame, scenario: Scenario):
    """The weld joint whose parent body is the FT sensor body and child is the tool."""
    sensor_body = sensor_frame.body()
    for j in plant.GetJointIndices():
        joint = plant.get_joint(j)
        if joint.parent_body().index() == sensor_body.index() and joint.num_velocities() == 0:
            return joint
    raise ScenarioError(
        f"{scenario.source}: directives: no weld joint from the FT sensor body "
        f"{sensor_body.name()!r} to a tool; weld the gripper to the sensor"
    )


def add_scene(builder: DiagramBuilder, scenario: Scenario, time_step_s: float | None = None):
    """Add plant + scene graph with the scenario's directives; return (plant, scene_graph)."""
    config = copy.copy(scenario.plant)
    if time_step_s is not None:
        config.time_step = time_step_s
    plant, scene_graph = AddMultibodyPlant(config, builder)
    process_workcell_directives(plant, Parser(plant), scenario.directives,
                                packages=scenario.packages)
    return plant, scene_graph


def with_welded_part(scenario: Scenario) -> Scenario:
    """``scenario`` with ``station.grasp: weld``: for a simulated station that holds the part
    throughout and has no gripper steps of its own, i.e. the robot doubles ``driver-sim`` and
    ``fake-fanuc`` (on a cell the gripper is a device with its own bridge, and their plant's
    positions are the robot's joints alone)."""
    if scenario.station.grasp == "weld":
        return scenario
    return dataclasses.replace(scenario,
                               station=dataclasses.replace(scenario.station, grasp="weld"))


def make_ft_model(scenario: Scenario, ft_model: FtModelArg = None):
    """The simulated station's sensor model: ``ft_model`` itself if it is a system, else the
    scenario's :class:`FtSensorModel` with the fault schedule ``ft_model`` (``None``: none)."""
    # What the bridge would apply to the reading: the calibrated mounting (docs/hardware.md).
    reported = scenario.hardware.ft300.mounting_rpy_deg
    if ft_model is None:
        return FtSensorModel.from_params(scenario.ft_sensor, reported_rpy_deg=reported)
    if isinstance(ft_model, System):
        return ft_model
    return FtSensorModel.from_params(scenario.ft_sensor, faults=tuple(ft_model),
                                     reported_rpy_deg=reported)


def MakeStation(
    scenario: Scenario, hardware: bool = False, meshcat: Meshcat | None = None, *,
    ft_model: FtModelArg = None, pick_place_q: tuple[np.ndarray, np.ndarray] | None = None,
    gripper_faulted: bool = False,
) -> Diagram:
    """Build the station diagram for ``scenario`` (ports: :mod:`cowlift_drake.station.ports`).

    ``station.grasp: constraint`` (simulated station; :mod:`cowlift_drake.station.grasp`): the
    lip is a free body held by SAP weld constraints; ``pick_place_q`` (the plan's start and
    goal, rad) places the table's support at the pick and the fixture's clamps at the place
    (without it the lip starts, and stays, in the gripper). ``gripper_faulted``: the simulated
    2F-140 reports a fault (tests of the steps' error path).

    ``hardware=True`` returns the LCM interface with the same port names (``hardware.lcm``).
    ``ft_model`` (simulated station only): the sensor model, or a fault schedule (a sequence of
    :class:`~cowlift_drake.systems.ft_sensor.SensorFault`) for the scenario's sensor model; any
    system given must have an input ``wrench_true`` (6) and outputs ``wrench_measured`` (6),
    ``saturated`` (1) and ``watchdog_fault`` (1), as :class:`FtSensorModel`.
    """
    if hardware:
        if ft_model is not None:
            raise ScenarioError("MakeStation: ft_model is for the simulated station (the real "
                                "sensor measures on hardware)")
        return MakeHardwareStation(scenario, meshcat=meshcat)

    if pick_place_q is not None and scenario.station.grasp != "constraint":
        raise ScenarioError(f"{scenario.source}: station.grasp: pick_place_q needs 'constraint' "
                            f"(got {scenario.station.grasp!r})")
    builder = DiagramBuilder()
    plant, scene_graph = add_scene(builder, scenario)
    try:
        robot = plant.GetModelInstanceByName(scenario.robot_model_instance)
    except RuntimeError:
        raise ScenarioError(
            f"{scenario.source}: robot_model_instance: no model instance named "
            f"{scenario.robot_model_instance!r} in the directives"
        ) from None
    actuators = [JointActuatorIndex(i) for i in range(plant.num_actuators())
                 if plant.get_joint_actuator(JointActuatorIndex(i)).model_instance() == robot]
    n = len(actuators)
    if len(scenario.driver.kp) != n:
        raise ScenarioError(f"{scenario.source}: driver.kp: expected {n} gains, one per joint")
    for i, actuator_index in enumerate(actuators):
        plant.get_joint_actuator(actuator_index).set_controller_gains(
            PdControllerGains(p=scenario.driver.kp[i], d=scenario.driver.kd[i])
        )
    tcp = station_frame(plant, TCP_FRAME, scenario.source)
    sensor = station_frame(plant, FT_SENSOR_FRAME, scenario.source)
    handle = station_frame(plant, HANDLE_FRAME, scenario.source)
    weld = _tool_weld(plant, sensor, scenario)
    attachment: PartAttachment | None = None
    if scenario.station.grasp == "constraint":
        attachment = add_part_attachment(plant, scene_graph, scenario, tcp,
                                         station_frame(plant, PART_GRASP_FRAME, scenario.source),
                                         pick_place_q)
    plant.Finalize()

    # Command: q_c → [q_c, q̇_c] at the controller period.
    interp = builder.AddNamedSystem(
        "command_interpolator",
        StateInterpolatorWithDiscreteDerivative(
            n, scenario.simulation.controller_period_s, suppress_initial_transient=True
        ),
    )
    builder.Connect(interp.get_output_port(), plant.get_desired_state_input_port(robot))
    export_input(builder, interp.get_input_port(), "robot.position_commanded")

    if scenario.driver.gravity_feedforward and attachment is not None:
        # The robot controller's payload setting: τ_g of the welded model (lip in the gripper).
        gravity = builder.AddNamedSystem("gravity_feedforward", InverseDynamics(
            attachment.control_plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation
        ))
        builder.Connect(plant.get_state_output_port(robot),
                        gravity.get_input_port_estimated_state())
        builder.Connect(gravity.get_output_port_generalized_force(),
                        plant.get_actuation_input_port(robot))
    elif scenario.driver.gravity_feedforward:
        # u = −τ_g(q) (payload included), in C++: Drake's InverseDynamics in gravity mode.
        if plant.num_velocities() != n:
            raise ScenarioError(
                f"{scenario.source}: directives: gravity feed-forward needs the robot to be the "
                f"only moving model ({plant.num_velocities()} velocities, {n} robot joints)"
            )
        gravity = builder.AddNamedSystem("gravity_feedforward", InverseDynamics(
            plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation
        ))
        builder.Connect(plant.get_state_output_port(),
                        gravity.get_input_port_estimated_state())
        builder.Connect(gravity.get_output_port_generalized_force(),
                        plant.get_actuation_input_port(robot))
    else:
        zero = builder.AddNamedSystem("zero_actuation", ConstantVectorSource(np.zeros(n)))
        builder.Connect(zero.get_output_port(), plant.get_actuation_input_port(robot))

    demux = builder.AddNamedSystem("robot_state_demux", Demultiplexer([n, n]))
    builder.Connect(plant.get_state_output_port(robot), demux.get_input_port())
    export_output(builder, demux.get_output_port(0), "robot.position_measured")
    export_output(builder, demux.get_output_port(1), "robot.velocity_estimated")

    # The ideal wrench (weld reaction) and, from it, the sensor's reading and fault flags.
    reaction = builder.AddNamedSystem("ft_reaction", WrenchFromReaction(plant, weld, sensor))
    builder.Connect(plant.get_reaction_forces_output_port(),
                    reaction.GetInputPort("reaction_forces"))
    export_output(builder, reaction.GetOutputPort("wrench"), "ft.wrench_true")
    ft = builder.AddNamedSystem("ft_sensor", make_ft_model(scenario, ft_model))
    builder.Connect(reaction.GetOutputPort("wrench"), ft.GetInputPort("wrench_true"))
    export_output(builder, ft.GetOutputPort("wrench_measured"), "ft.wrench_sensor")
    export_output(builder, ft.GetOutputPort("saturated"), "ft.fault")
    export_output(builder, ft.GetOutputPort("watchdog_fault"), "watchdog.fault")
    # The simulated robot controller never reduces its speed (hardware: the robot-state channel).
    scale = builder.AddNamedSystem("safety_scale", ConstantVectorSource([1.0]))
    export_output(builder, scale.get_output_port(), "robot.safety_scale")

    kin = builder.AddNamedSystem(
        "frame_kinematics", FrameKinematics(plant, {"tcp": tcp, "ft": sensor, "lip.handle": handle})
    )
    builder.Connect(plant.get_state_output_port(), kin.GetInputPort("state"))
    export_output(builder, kin.GetOutputPort("tcp.pose"), "tcp.pose")
    export_output(builder, kin.GetOutputPort("tcp.velocity"), "tcp.velocity")
    export_output(builder, kin.GetOutputPort("ft.pose"), "ft.pose")
    export_output(builder, kin.GetOutputPort("lip.handle.pose"), "lip.handle_pose")
    export_output(builder, kin.GetOutputPort("lip.handle.velocity"), "lip.handle_velocity")

    applier = builder.AddNamedSystem("human_force_applier", HandleForceApplier(plant, handle))
    builder.Connect(applier.GetOutputPort("applied"), plant.get_applied_spatial_force_input_port())
    export_input(builder, applier.GetInputPort("spatial_force"), "human.handle_spatial_force")

    gcfg = scenario.hardware.gripper
    gripper = builder.AddNamedSystem("gripper", SimulatedGripper2F140(
        stroke_mm=gcfg.stroke_mm, speed_counts=gcfg.speed, force_counts=gcfg.force,
        part_width_mm=scenario.station.part_grasp_width_mm, period_s=gcfg.status_period_s,
        # Without a pick, the part starts in the gripper (welded, or grasped): closed on it.
        initial_held=pick_place_q is None, faulted=gripper_faulted))
    gripper.attachment = attachment
    export_input(builder, gripper.GetInputPort("command"), "gripper.command")
    export_output(builder, gripper.GetOutputPort("status"), "gripper.status")

    export_output(builder, plant.get_state_output_port(), "plant.state")
    export_output(builder, scene_graph.get_query_output_port(), "query_object")

    if meshcat is not None:
        MeshcatVisualizer.AddToBuilder(
            builder, scene_graph, meshcat, MeshcatVisualizerParams(role=Role.kIllustration)
        )

    diagram = builder.Build()
    diagram.set_name("cowlift_station")
    check_station_ports(diagram, hardware=False, n_joints=n,
                        plant_state_size=plant.num_multibody_states())
    return diagram


def get_plant(station: Diagram):
    """The station's MultibodyPlant (simulated station only)."""
    return station.GetSubsystemByName("plant")


def get_gripper(station: Diagram) -> SimulatedGripper2F140:
    """The simulated station's 2F-140 (its ``attachment``: the part's constraints, ``None``
    with ``station.grasp: weld``)."""
    return station.GetSubsystemByName("gripper")


def set_initial_configuration(station: Diagram, root_context, q0: np.ndarray,
                              robot_model_instance: str = "crx25ia") -> None:
    """Put the simulated robot at ``q0`` at rest and hold it there (command = q0).

    ``root_context`` is the context of the outermost diagram that contains ``station``.
    """
    plant = get_plant(station)
    plant_context = plant.GetMyMutableContextFromRoot(root_context)
    robot = plant.GetModelInstanceByName(robot_model_instance)
    plant.SetPositions(plant_context, robot, q0)
    plant.SetVelocities(plant_context, robot, np.zeros_like(q0))
    attachment = get_gripper(station).attachment
    if attachment is not None:   # station.grasp: constraint: the free lip, where it is held
        place_part(attachment, plant, plant_context)
    interp = station.GetSubsystemByName("command_interpolator")
    interp.set_initial_position(interp.GetMyMutableContextFromRoot(root_context), q0)
