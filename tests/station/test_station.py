"""The simulated station: ports, holding a configuration, the FT reading of the held lip."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from cowlift_drake.dmp.demo import load_demo
from cowlift_drake.paths import DEFAULT_SCENARIO
from cowlift_drake.scenario import load_scenario
from cowlift_drake.station.simulated import MakeStation, get_plant, set_initial_configuration

G = 9.81

EXPECTED_PORTS_IN = {"robot.position_commanded", "human.handle_spatial_force", "gripper.command"}
EXPECTED_PORTS_OUT = {
    "robot.position_measured", "robot.velocity_estimated", "ft.wrench_sensor", "ft.pose",
    "tcp.pose", "tcp.velocity", "lip.handle_pose", "lip.handle_velocity",
    "ft.fault", "watchdog.fault", "ft.wrench_true", "gripper.status",
}


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(DEFAULT_SCENARIO)


def _hold(scenario, human_force_6, duration_s=1.0):
    station = MakeStation(scenario)
    q0 = load_demo(scenario.demo_path).q[0]
    builder = DiagramBuilder()
    st = builder.AddSystem(station)
    cmd = builder.AddSystem(ConstantVectorSource(q0))
    builder.Connect(cmd.get_output_port(), st.GetInputPort("robot.position_commanded"))
    hum = builder.AddSystem(ConstantVectorSource(np.asarray(human_force_6, float)))
    builder.Connect(hum.get_output_port(), st.GetInputPort("human.handle_spatial_force"))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    set_initial_configuration(station, context, q0)
    Simulator(diagram, context).AdvanceTo(duration_s)
    return station, station.GetMyContextFromRoot(context), q0


def _tool_mass(station):
    plant = get_plant(station)
    total = 0.0
    for name in ("gripper", "cowl_lip"):
        instance = plant.GetModelInstanceByName(name)
        total += sum(plant.get_body(b).default_mass() for b in plant.GetBodyIndices(instance))
    return total


def test_station_exports_the_documented_ports(scenario):
    station = MakeStation(scenario)
    names_in = {station.get_input_port(i).get_name() for i in range(station.num_input_ports())}
    names_out = {station.get_output_port(i).get_name() for i in range(station.num_output_ports())}
    assert EXPECTED_PORTS_IN == names_in
    assert EXPECTED_PORTS_OUT <= names_out


def test_robot_holds_commanded_configuration(scenario):
    station, ctx, q0 = _hold(scenario, np.zeros(6))
    q = station.GetOutputPort("robot.position_measured").Eval(ctx)
    v = station.GetOutputPort("robot.velocity_estimated").Eval(ctx)
    assert np.max(np.abs(q - q0)) < 1e-3
    assert np.max(np.abs(v)) < 1e-3


def test_ft_reads_the_weight_of_the_held_tool(scenario):
    station, ctx, _ = _hold(scenario, np.zeros(6))
    wrench_S = station.GetOutputPort("ft.wrench_true").Eval(ctx)
    R_WS = station.GetOutputPort("ft.pose").Eval(ctx).rotation()
    f_W = R_WS @ wrench_S[3:]
    weight = _tool_mass(station) * G
    assert weight > 6 * G  # lip (~6 kg) plus gripper
    assert f_W[2] == pytest.approx(-weight, rel=0.02)
    assert np.hypot(f_W[0], f_W[1]) < 0.02 * weight


def test_ft_reads_the_robot_share_when_the_human_carries_part(scenario):
    # The human lifts the handle with half the lip's weight and pushes 20 N along +x.
    station, ctx, _ = _hold(scenario, [0, 0, 0, 20.0, 0, 0.5 * 6.0 * G])
    plant = get_plant(station)
    lip = plant.GetModelInstanceByName("cowl_lip")
    lip_mass = sum(plant.get_body(b).default_mass() for b in plant.GetBodyIndices(lip))
    wrench_S = station.GetOutputPort("ft.wrench_true").Eval(ctx)
    R_WS = station.GetOutputPort("ft.pose").Eval(ctx).rotation()
    f_W = R_WS @ wrench_S[3:]
    share = _tool_mass(station) * G - 0.5 * 6.0 * G
    assert lip_mass == pytest.approx(6.0, rel=0.1)
    assert f_W[2] == pytest.approx(-share, rel=0.02)
    assert f_W[0] == pytest.approx(20.0, rel=0.02)


def test_compensated_wrench_recovers_the_partner_force(scenario):
    """Station FT (weld reaction → the FT 300 model inside the station) → compensation: the
    partner's own force comes out in world, the payload's weight and the expected support share
    removed."""
    from cowlift_drake.execution import payload_in_sensor_frame
    from cowlift_drake.systems.wrench_compensation import WrenchCompensation

    support = np.array(scenario.wrench_compensation.support_force_W_N)
    intent = np.array([6.0, -4.0, 1.5])
    station = MakeStation(scenario)
    plant = get_plant(station)
    sensor_frame = plant.GetFrameByName("ft_sensor", plant.GetModelInstanceByName("ft300"))
    mass, p_SCm = payload_in_sensor_frame(plant, sensor_frame)
    q0 = load_demo(scenario.demo_path).q[0]
    builder = DiagramBuilder()
    st = builder.AddSystem(station)
    cmd = builder.AddSystem(ConstantVectorSource(q0))
    builder.Connect(cmd.get_output_port(), st.GetInputPort("robot.position_commanded"))
    hum = builder.AddSystem(ConstantVectorSource(np.concatenate([np.zeros(3), support + intent])))
    builder.Connect(hum.get_output_port(), st.GetInputPort("human.handle_spatial_force"))
    comp = builder.AddSystem(WrenchCompensation(payload_mass_kg=mass, p_SCm_S=p_SCm,
                                                support_force_W_N=support))
    builder.Connect(st.GetOutputPort("ft.wrench_sensor"), comp.GetInputPort("wrench_sensor"))
    builder.Connect(st.GetOutputPort("ft.pose"), comp.GetInputPort("sensor_pose"))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    set_initial_configuration(station, context, q0)
    Simulator(diagram, context).AdvanceTo(0.5)
    f = comp.GetOutputPort("force_world").Eval(comp.GetMyContextFromRoot(context))
    assert np.max(np.abs(f - intent)) < 0.5  # FT noise 0.1 N, quantization 0.01 N
