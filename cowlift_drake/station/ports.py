"""The station's vocabulary: the frames it relies on and its port table, shared by both variants.

Both :func:`cowlift_drake.station.simulated.MakeStation` (simulated) and
:func:`cowlift_drake.link.station.MakeHardwareStation` (LCM) export their ports through
:func:`export_input` / :func:`export_output`, which refuse a name that is not in :data:`PORTS`
(or a simulation-only port on hardware), and check the finished diagram with
:func:`check_station_ports`: each variant exports exactly the table's ports (minus the
simulation-only ones on hardware), with the table's sizes. This module imports nothing of the
package but :mod:`cowlift_drake.errors`.

The port table (``n`` = the robot's joints, 6 for the CRX-25iA; sizes as written are vectors,
"abstract" ports carry the named type):

=================================  ===  ========  ===========================================
port                               dir  size      meaning (units)
=================================  ===  ========  ===========================================
``robot.position_commanded``       in   n         joint position command q_c (rad)
``human.handle_spatial_force``     in   6         human's spatial force [τ; f] on the lip's
                                                  handle, world frame, at the handle origin
                                                  (N·m, N); ignored on hardware
``robot.position_measured``        out  n         joint positions q (rad)
``robot.velocity_estimated``       out  n         joint velocities q̇ (rad/s)
``ft.wrench_sensor``               out  6         the FT 300's reading [τ; f] of the wrench the
                                                  tool exerts on it, sensor frame, about its
                                                  origin (N·m, N): sampled, noisy, quantized,
                                                  saturating (the sensor model, simulated)
``ft.fault``                       out  1         1.0: the reading is unusable (saturated,
                                                  non-finite, stale)
``watchdog.fault``                 out  1         1.0: hold, measurements not current
                                                  (hardware: stale/malformed messages, latched;
                                                  simulated: 0 unless a fault schedule says so)
``robot.safety_scale``             out  1         the robot controller's safety speed scale,
                                                  0–1 (hardware: the robot-state channel's, 1
                                                  without it; simulated: 1); the hardware loop
                                                  caps σ at it
``ft.pose``                        out  abstract  X_WS, sensor frame in world (RigidTransform)
``tcp.pose``                       out  abstract  X_WT, TCP frame in world (RigidTransform)
``tcp.velocity``                   out  6         V_WT = [ω; v] in world (rad/s, m/s)
``lip.handle_pose``                out  abstract  X_WH, the lip's handle frame (RigidTransform)
``lip.handle_velocity``            out  6         V_WH = [ω; v] in world (rad/s, m/s)
``plant.state``                    out  2n        [q; q̇] (the simulated plant's full state)
``query_object``                   out  abstract  SceneGraph QueryObject (hardware: poses from q)
``ft.wrench_true``                 out  6         SIMULATION ONLY (a "cheat" port): the ideal
                                                  wrench from the weld's reaction force, before
                                                  the sensor model (N·m, N)
``gripper.command``                in   abstract  SIMULATION ONLY: the simulated 2F-140's request
                                                  (``lcmt_schunk_wsg_command``: opening mm, N);
                                                  on hardware the same message goes on
                                                  ``hardware.gripper.command_channel``
``gripper.status``                 out  abstract  SIMULATION ONLY: its state
                                                  (``lcmt_schunk_wsg_status``: opening mm, speed
                                                  mm/s, force N > 0 = object held, NaN = fault);
                                                  on hardware ``hardware.gripper.status_channel``
=================================  ===  ========  ===========================================
"""

from __future__ import annotations

from dataclasses import dataclass

from cowlift_drake.errors import CowliftError, ScenarioError

#: Names of the frames the station relies on (``<model instance>::<frame>``).
TCP_FRAME = "gripper::tcp"
FT_SENSOR_FRAME = "ft300::ft_sensor"
HANDLE_FRAME = "cowl_lip::handle"
#: The part's frame the gripper holds (``station.grasp: constraint`` attaches it to the TCP).
PART_GRASP_FRAME = "cowl_lip::grasp"
#: The model instance welded to the FT sensor (the tool whose weight the sensor carries).
FT_TOOL_MODEL = "gripper"
#: The frames every station needs, in this order.
STATION_FRAMES: tuple[str, ...] = (TCP_FRAME, FT_SENSOR_FRAME, HANDLE_FRAME)


def split_frame(scoped: str) -> tuple[str, str]:
    """``"model::frame"`` → ``("model", "frame")``."""
    model, name = scoped.split("::")
    return model, name


def station_frame(plant, scoped: str, source: str = ""):
    """The frame ``"model::frame"`` of ``plant`` (a ``MultibodyPlant``); a missing one is a
    :class:`~cowlift_drake.errors.ScenarioError` naming the scenario file ``source``."""
    model, name = split_frame(scoped)
    if not plant.HasModelInstanceNamed(model) or not plant.HasFrameNamed(
            name, plant.GetModelInstanceByName(model)):
        raise ScenarioError(f"{source}: directives: the station needs frame {scoped!r}, which "
                            "the scene does not have")
    return plant.GetFrameByName(name, plant.GetModelInstanceByName(model))


@dataclass(frozen=True)
class PortSpec:
    """One exported port of the station.

    ``size``: an int, a multiple of the robot's joint count (``"n"``, ``"2n"``), or ``None`` for
    an abstract-valued port (``type`` names its value type).
    """

    name: str
    direction: str            # "in" or "out"
    size: int | str | None
    units: str
    meaning: str
    simulation_only: bool = False
    type: str = "vector"

    def resolved_size(self, n_joints: int) -> int | None:
        """The vector size for a robot of ``n_joints`` joints (``None``: abstract)."""
        if self.size is None or isinstance(self.size, int):
            return self.size
        factor = self.size.removesuffix("n")
        return (int(factor) if factor else 1) * n_joints


#: The station's exported ports, in the order the stations export them.
PORTS: tuple[PortSpec, ...] = (
    PortSpec("robot.position_commanded", "in", "n", "rad", "joint position command q_c"),
    PortSpec("human.handle_spatial_force", "in", 6, "N·m, N",
             "human's spatial force [τ; f] on the lip's handle, world frame, at the handle origin "
             "(ignored on hardware: a real person pushes)"),
    PortSpec("robot.position_measured", "out", "n", "rad", "joint positions q"),
    PortSpec("robot.velocity_estimated", "out", "n", "rad/s", "joint velocities q̇"),
    PortSpec("ft.wrench_sensor", "out", 6, "N·m, N",
             "the FT sensor's reading [τ; f], sensor frame, about its origin"),
    PortSpec("ft.fault", "out", 1, "1",
             "1.0: the FT reading is unusable (saturated, non-finite or stale)"),
    PortSpec("watchdog.fault", "out", 1, "1",
             "1.0: hold, the measurements are not current"),
    PortSpec("robot.safety_scale", "out", 1, "1",
             "the robot controller's safety speed scale, 0-1 (hardware: from the robot-state "
             "channel, 1 without it; simulated: 1); the hardware loop caps σ at it"),
    PortSpec("plant.state", "out", "2n", "rad, rad/s", "[q; q̇]"),
    PortSpec("tcp.pose", "out", None, "m", "X_WT, TCP frame in world", type="RigidTransform"),
    PortSpec("tcp.velocity", "out", 6, "rad/s, m/s", "V_WT = [ω; v] of the TCP in world"),
    PortSpec("ft.pose", "out", None, "m", "X_WS, sensor frame in world", type="RigidTransform"),
    PortSpec("lip.handle_pose", "out", None, "m", "X_WH, the lip's handle frame in world",
             type="RigidTransform"),
    PortSpec("lip.handle_velocity", "out", 6, "rad/s, m/s",
             "V_WH = [ω; v] of the lip's handle in world"),
    PortSpec("query_object", "out", None, "", "SceneGraph query object", type="QueryObject"),
    PortSpec("ft.wrench_true", "out", 6, "N·m, N",
             "SIMULATION ONLY: the ideal wrench (weld reaction force) before the sensor model",
             simulation_only=True),
    PortSpec("gripper.command", "in", None, "mm, N",
             "SIMULATION ONLY: the simulated 2F-140's request (opening, grip force); on hardware "
             "the same message is published on hardware.gripper.command_channel",
             simulation_only=True, type="lcmt_schunk_wsg_command"),
    PortSpec("gripper.status", "out", None, "mm, mm/s, N",
             "SIMULATION ONLY: the simulated 2F-140's state (opening, speed, force > 0 = object "
             "held, NaN opening = fault); on hardware hardware.gripper.status_channel",
             simulation_only=True, type="lcmt_schunk_wsg_status"),
)

PORTS_BY_NAME: dict[str, PortSpec] = {p.name: p for p in PORTS}


def station_ports(hardware: bool) -> tuple[PortSpec, ...]:
    """The ports a station variant exports (hardware: without the simulation-only ones)."""
    return tuple(p for p in PORTS if not (hardware and p.simulation_only))


def _spec(name: str, direction: str, hardware: bool) -> PortSpec:
    spec = PORTS_BY_NAME.get(name)
    if spec is None or spec.direction != direction:
        raise CowliftError(f"station port {name!r} ({direction}) is not in the port table "
                           "(cowlift_drake.station.ports.PORTS)")
    if hardware and spec.simulation_only:
        raise CowliftError(f"station port {name!r} is simulation-only")
    return spec


def export_input(builder, port, name: str, *, hardware: bool = False):
    """``builder.ExportInput(port, name)`` for a name of the table's inputs."""
    _spec(name, "in", hardware)
    return builder.ExportInput(port, name)


def export_output(builder, port, name: str, *, hardware: bool = False):
    """``builder.ExportOutput(port, name)`` for a name of the table's outputs."""
    _spec(name, "out", hardware)
    return builder.ExportOutput(port, name)


def port_sizes(diagram) -> dict[tuple[str, str], int | None]:
    """``(direction, name) → size`` of a diagram's ports (``None``: abstract)."""
    from pydrake.systems.framework import PortDataType

    out: dict[tuple[str, str], int | None] = {}
    for direction, count, get in (("in", diagram.num_input_ports(), diagram.get_input_port),
                                  ("out", diagram.num_output_ports(), diagram.get_output_port)):
        for i in range(count):
            port = get(i)
            vector = port.get_data_type() == PortDataType.kVectorValued
            out[(direction, port.get_name())] = port.size() if vector else None
    return out


def expected_port_sizes(hardware: bool, n_joints: int,
                        plant_state_size: int | None = None) -> dict[tuple[str, str], int | None]:
    """``(direction, name) → size`` the table prescribes (``plant_state_size`` overrides
    ``plant.state``'s 2n: a simulated plant's state includes every moving body)."""
    out = {}
    for p in station_ports(hardware):
        size = p.resolved_size(n_joints)
        if p.name == "plant.state" and plant_state_size is not None:
            size = plant_state_size
        out[(p.direction, p.name)] = size
    return out


def check_station_ports(diagram, *, hardware: bool, n_joints: int,
                        plant_state_size: int | None = None) -> None:
    """Raise :class:`CowliftError` unless ``diagram`` exports exactly the table's ports for its
    variant, with the table's sizes."""
    actual = port_sizes(diagram)
    expected = expected_port_sizes(hardware, n_joints, plant_state_size)
    if actual != expected:
        missing = sorted(set(expected) - set(actual))
        extra = sorted(set(actual) - set(expected))
        sizes = sorted(k for k in set(actual) & set(expected) if actual[k] != expected[k])
        raise CowliftError(
            f"{'hardware' if hardware else 'simulated'} station ports differ from the port "
            f"table: missing {missing}, not in the table {extra}, wrong size "
            f"{[(k, actual[k], expected[k]) for k in sizes]}"
        )


__all__ = [
    "FT_SENSOR_FRAME",
    "FT_TOOL_MODEL",
    "HANDLE_FRAME",
    "PART_GRASP_FRAME",
    "PORTS",
    "PORTS_BY_NAME",
    "STATION_FRAMES",
    "TCP_FRAME",
    "PortSpec",
    "check_station_ports",
    "expected_port_sizes",
    "export_input",
    "export_output",
    "port_sizes",
    "split_frame",
    "station_frame",
    "station_ports",
]
