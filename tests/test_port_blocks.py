"""Every system documents its ports in one Drake-style ``.. pydrake_system::`` block (issue 14).

(a) Every ``LeafSystem``/``Diagram`` subclass of the package (found from the source, so a new
system without a block fails here) has exactly one block that parses as YAML, with ``name`` the
class name and ``input_ports``/``output_ports`` lists of port names; a name may end in
`` (optional)`` (the port exists only with some constructor arguments) or contain a ``<...>``
placeholder (ports named from constructor arguments).

(b) For every system that is cheap to construct, the listed names are the constructed system's
port names, in declaration order, when constructed with the arguments that create every optional
port (placeholders expanded with the names given to the constructor).
"""

from __future__ import annotations

import ast
import re
import textwrap
from pathlib import Path

import numpy as np
import pytest
import yaml

PACKAGE = Path(__file__).resolve().parents[1] / "cowlift_drake"
DIRECTIVE = ".. pydrake_system::"
OPTIONAL = " (optional)"
PORT_NAME = re.compile(r"^[A-Za-z0-9_.<>]+( \(optional\))?$")

#: The systems known when this test was written: the source scan must find at least these.
KNOWN = {
    "ScaledTrajectorySource", "ForceProjectionSigmoid", "WrenchCompensation", "FtSensorModel",
    "SimulatedHuman", "ScriptedPartner", "ProtectiveStop", "ProtectiveStopMonitor", "SigmaGate",
    "DmpGenerator", "PointKinematics", "WrenchFromReaction", "FrameKinematics",
    "HandleForceApplier", "CommandEncoder", "LcmPoller", "HardwareWatchdog", "CommandOutbox",
    "LcmReceiver", "DriverCommandGate", "_Publisher", "StatusPublisher", "FtPublisher",
}


def _system_classes() -> dict[str, tuple[Path, str]]:
    """``{class name: (file, docstring)}`` of every class deriving, directly or through another
    class of the package, from ``LeafSystem`` or ``Diagram``."""
    classes = []                                       # (name, file, base names, docstring)
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ClassDef):
                bases = {b.id if isinstance(b, ast.Name) else getattr(b, "attr", "")
                         for b in node.bases}
                classes.append((node.name, path, bases, ast.get_docstring(node) or ""))
    bases_of_systems = {"LeafSystem", "Diagram"}
    systems: dict[str, tuple[Path, str]] = {}
    while True:
        found = {c[0]: c for c in classes if bases_of_systems & c[2]}
        if set(found) <= set(systems):
            break
        bases_of_systems |= set(found)
        for name, path, _, doc in found.values():
            systems[name] = (path, doc)
    for name in systems:
        copies = [c[1] for c in classes if c[0] == name and bases_of_systems & c[2]]
        assert len(copies) == 1, f"two systems named {name}: {copies}"
    return dict(sorted(systems.items()))


SYSTEMS = _system_classes()


def port_block(docstring: str) -> dict:
    """The parsed ``.. pydrake_system::`` block of a (cleaned) docstring; exactly one allowed."""
    lines = docstring.splitlines()
    starts = [i for i, line in enumerate(lines) if line.strip() == DIRECTIVE]
    assert len(starts) == 1, f"expected one {DIRECTIVE} block, found {len(starts)}"
    indent = len(lines[starts[0]]) - len(lines[starts[0]].lstrip())
    body = []
    for line in lines[starts[0] + 1:]:
        if line.strip() and len(line) - len(line.lstrip()) <= indent:
            break
        body.append(line)
    block = yaml.safe_load(textwrap.dedent("\n".join(body)))
    assert isinstance(block, dict), block
    return block


def listed(block: dict, key: str, expand: dict[str, list[str]] | None = None) -> list[str]:
    """The names of ``block[key]`` without `` (optional)``; placeholders expanded by ``expand``
    (``{"<frame>": ["ft", "tcp"]}``; a run of entries with the same placeholder is repeated per
    value, as a loop declares them: ``ft.pose, ft.velocity, tcp.pose, ...``) or dropped."""
    names: list[str] = []
    run: list[str] = []                                # consecutive entries of one placeholder
    run_placeholder = None

    def flush():
        if run_placeholder is not None and expand and run_placeholder in expand:
            names.extend(entry.replace(run_placeholder, value)
                         for value in expand[run_placeholder] for entry in run)
        run.clear()

    for entry in block[key]:
        name = entry.removesuffix(OPTIONAL)
        match = re.search(r"<[^>]+>", name)
        placeholder = match.group() if match else None
        if placeholder != run_placeholder:
            flush()
            run_placeholder = placeholder
        if placeholder is None:
            names.append(name)
        else:
            run.append(name)
    flush()
    return names


def test_the_scan_finds_every_known_system():
    assert KNOWN <= set(SYSTEMS), sorted(KNOWN - set(SYSTEMS))


@pytest.mark.parametrize("name", sorted(SYSTEMS))
def test_docstring_has_one_port_block(name):
    path, docstring = SYSTEMS[name]
    block = port_block(docstring)
    assert set(block) == {"name", "input_ports", "output_ports"}, (path, block)
    assert block["name"] == name
    for key in ("input_ports", "output_ports"):
        assert isinstance(block[key], list), (key, block[key])
        for entry in block[key]:
            assert isinstance(entry, str) and PORT_NAME.match(entry), (key, entry)
        assert len(set(listed(block, key))) == len(listed(block, key)), f"{key}: a name twice"


# ---- (b) the blocks against constructed systems -------------------------------------------------

N = 6
V_MAX = np.radians([80, 80, 120, 180, 180, 180])
A_MAX = np.array([2.5, 1.25, 4.0, 8.0, 10.0, 10.0])
LOWER, UPPER = np.full(N, -3.0), np.full(N, 3.0)


def _trajectory(rows: int, duration_s: float = 2.0):
    from tests.systems.helpers import joint_trajectory
    return joint_trajectory(duration_s, n=rows)


def _scaled_trajectory_source():
    from cowlift_drake.systems import ScaledTrajectorySource
    return ScaledTrajectorySource(_trajectory(N), 0.004, tcp_path=_trajectory(3)), {}


def _force_projection_sigmoid():
    from cowlift_drake.systems import ForceProjectionSigmoid
    return ForceProjectionSigmoid(), {}


def _wrench_compensation():
    from cowlift_drake.systems import WrenchCompensation
    return WrenchCompensation(), {}


def _ft_sensor_model():
    from cowlift_drake.systems import FtSensorModel
    return FtSensorModel(), {}


def _simulated_human():
    from cowlift_drake.systems import SimulatedHuman
    return SimulatedHuman(_trajectory(3, 5.0)), {}


def _scripted_partner():
    from cowlift_drake.systems.partner.scripted import ForceScript, ScriptedPartner
    return ScriptedPartner(ForceScript()), {}


def _protective_stop_args():
    return dict(period_s=0.004, tcp_speed_m_s=0.20, tcp_speed_cap_m_s=0.25,
                velocity_limit_rad_s=V_MAX, accel_limit_rad_s2=A_MAX)


def _protective_stop():
    from cowlift_drake.systems.protective_stop import ProtectiveStop
    return ProtectiveStop(N, **_protective_stop_args()), {}


def _protective_stop_monitor():
    from cowlift_drake.systems.protective_stop import ProtectiveStopMonitor
    return ProtectiveStopMonitor(N, **_protective_stop_args()), {}


def _sigma_gate():
    from cowlift_drake.systems.sigma_gate import SigmaGate
    return SigmaGate(0.004), {}


def _dmp_generator():
    from cowlift_drake.dmp.demo import minimum_jerk_demo
    from cowlift_drake.dmp.primitive import Dmp
    from cowlift_drake.systems.dmp_generator import DmpGenerator
    demo = minimum_jerk_demo([0.0] * N, [0.5] * N, n_samples=200)
    return DmpGenerator(Dmp.fit(demo.t_s, demo.q, n_basis=10), online=True), {}


def _point_kinematics():
    from cowlift_drake.systems.kinematic_loop import PointKinematics
    return PointKinematics(), {}


def _welded_plant():
    """A finalized plant of two bodies: ``sensor`` free, ``tool`` welded to it by ``weld``."""
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import SpatialInertia
    plant = MultibodyPlant(time_step=0.0)
    inertia = SpatialInertia.SolidSphereWithMass(1.0, 0.1)
    sensor = plant.AddRigidBody("sensor", inertia)
    tool = plant.AddRigidBody("tool", inertia)
    weld = plant.WeldFrames(sensor.body_frame(), tool.body_frame(), RigidTransform())
    plant.Finalize()
    return plant, weld, sensor.body_frame(), tool.body_frame()


def _wrench_from_reaction():
    from cowlift_drake.station.systems import WrenchFromReaction
    plant, weld, sensor, _ = _welded_plant()
    return WrenchFromReaction(plant, weld, sensor), {}


def _frame_kinematics():
    from cowlift_drake.station.systems import FrameKinematics
    plant, _, sensor, tool = _welded_plant()
    return FrameKinematics(plant, {"ft": sensor, "tcp": tool}), {"<frame>": ["ft", "tcp"]}


def _handle_force_applier():
    from cowlift_drake.station.systems import HandleForceApplier
    plant, _, _, tool = _welded_plant()
    return HandleForceApplier(plant, tool), {}


def _command_encoder():
    from cowlift_drake.link.station import CommandEncoder
    return CommandEncoder(N, True), {}


def _lcm_poller():
    from cowlift_drake.link.station import LcmPoller
    return LcmPoller(0.004), {}


def _hardware_watchdog():
    from cowlift_drake.link.config import HardwareConfig
    from cowlift_drake.link.watchdog import HardwareWatchdog
    return HardwareWatchdog(HardwareConfig(), 0.004, N), {}


def _command_outbox():
    from cowlift_drake.link.outbox import CommandOutbox
    # The streamer is used only by the publish event, never at construction.
    return CommandOutbox(None, 0.004, 0.001), {}


def _lcm_receiver():
    from cowlift_drake.link.streams import LcmReceiver
    outputs = {"status_messages": "STATUS", "ft_messages": "FT"}
    return LcmReceiver(None, outputs, 0.004), {"<output_name>": list(outputs)}


def _driver_command_gate():
    from cowlift_drake.devices.driver_sim import DriverCommandGate
    from cowlift_drake.link.config import HardwareConfig
    return DriverCommandGate(np.zeros(N), LOWER, UPPER, V_MAX, 0.004, HardwareConfig()), {}


def _lcm():
    from pydrake.lcm import DrakeLcm
    return DrakeLcm("memq://")


def _publisher():
    from cowlift_drake.devices.driver_sim import _Publisher
    return _Publisher(_lcm(), "CHANNEL", 0.01, 0.0), {}


def _status_publisher():
    from cowlift_drake.devices.driver_sim import StatusPublisher, WireFaults
    from cowlift_drake.link.config import HardwareConfig
    return StatusPublisher(_lcm(), HardwareConfig(), N, WireFaults(), LOWER, UPPER, V_MAX), {}


def _ft_publisher():
    from cowlift_drake.devices.driver_sim import FtPublisher, WireFaults
    from cowlift_drake.link.config import HardwareConfig
    return FtPublisher(_lcm(), HardwareConfig(), WireFaults(), 0.001), {}


def _robot_stream_publisher():
    from cowlift_drake.systems.robot_stream import RobotStreamPublisher
    return RobotStreamPublisher(lambda sample: None, 0.01), {}


#: Class name → a factory returning ``(system with every optional port, placeholder values)``.
CONSTRUCTED = {
    "ScaledTrajectorySource": _scaled_trajectory_source,
    "ForceProjectionSigmoid": _force_projection_sigmoid,
    "WrenchCompensation": _wrench_compensation,
    "FtSensorModel": _ft_sensor_model,
    "SimulatedHuman": _simulated_human,
    "ScriptedPartner": _scripted_partner,
    "ProtectiveStop": _protective_stop,
    "ProtectiveStopMonitor": _protective_stop_monitor,
    "SigmaGate": _sigma_gate,
    "DmpGenerator": _dmp_generator,
    "PointKinematics": _point_kinematics,
    "WrenchFromReaction": _wrench_from_reaction,
    "FrameKinematics": _frame_kinematics,
    "HandleForceApplier": _handle_force_applier,
    "CommandEncoder": _command_encoder,
    "LcmPoller": _lcm_poller,
    "HardwareWatchdog": _hardware_watchdog,
    "CommandOutbox": _command_outbox,
    "LcmReceiver": _lcm_receiver,
    "DriverCommandGate": _driver_command_gate,
    "_Publisher": _publisher,
    "StatusPublisher": _status_publisher,
    "FtPublisher": _ft_publisher,
    "RobotStreamPublisher": _robot_stream_publisher,
}


def test_constructed_systems_are_scanned_systems():
    assert set(CONSTRUCTED) <= set(SYSTEMS)


@pytest.mark.parametrize("name", sorted(CONSTRUCTED))
def test_port_block_matches_constructed_system(name):
    system, expand = CONSTRUCTED[name]()
    assert type(system).__name__ == name
    block = port_block(SYSTEMS[name][1])
    inputs = [system.get_input_port(i).get_name() for i in range(system.num_input_ports())]
    outputs = [system.get_output_port(i).get_name() for i in range(system.num_output_ports())]
    assert listed(block, "input_ports", expand) == inputs
    assert listed(block, "output_ports", expand) == outputs


def test_optional_ports_are_absent_without_their_arguments():
    """`` (optional)`` marks ports that some constructions do not have (checked for two)."""
    from cowlift_drake.systems import ScaledTrajectorySource
    source = ScaledTrajectorySource(_trajectory(N), 0.004)
    assert not source.HasOutputPort("tcp_tangent")
    assert "tcp_tangent (optional)" in port_block(SYSTEMS["ScaledTrajectorySource"][1])[
        "output_ports"]
    from cowlift_drake.dmp.demo import minimum_jerk_demo
    from cowlift_drake.dmp.primitive import Dmp
    from cowlift_drake.systems.dmp_generator import DmpGenerator
    demo = minimum_jerk_demo([0.0] * N, [0.5] * N, n_samples=200)
    generator = DmpGenerator(Dmp.fit(demo.t_s, demo.q, n_basis=10))
    assert [generator.get_output_port(i).get_name()
            for i in range(generator.num_output_ports())] == ["path"]
