"""One port table for both stations: each exports exactly the table's ports, with its sizes; the
simulated station's sensor model (and its fault hook) is inside the station."""

import numpy as np
import pytest
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from cowlift_drake.dmp.demo import load_demo
from cowlift_drake.errors import CowliftError
from cowlift_drake.link.config import HardwareConfig
from cowlift_drake.link.station import MakeHardwareStation
from cowlift_drake.paths import DEFAULT_SCENARIO
from cowlift_drake.scenario import load_scenario
from cowlift_drake.station.ports import PORTS, export_output, port_sizes
from cowlift_drake.station.simulated import MakeStation, set_initial_configuration
from cowlift_drake.systems.ft_sensor import FtSensorModel, SensorFault

N = 6


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(DEFAULT_SCENARIO)


def _table(hardware):
    return {(p.direction, p.name): p.resolved_size(N) for p in PORTS
            if not (hardware and p.simulation_only)}


def test_the_table_itself():
    names = [p.name for p in PORTS]
    assert len(names) == len(set(names))
    assert {p.name for p in PORTS if p.direction == "in"} == {
        "robot.position_commanded", "human.handle_spatial_force", "gripper.command"}
    assert [p.name for p in PORTS if p.simulation_only] == [
        "ft.wrench_true", "gripper.command", "gripper.status"]
    sizes = _table(hardware=False)
    assert sizes[("out", "plant.state")] == 12
    assert sizes[("out", "ft.wrench_sensor")] == 6 and sizes[("out", "tcp.pose")] is None
    assert all(p.units is not None and p.meaning for p in PORTS)


@pytest.mark.parametrize("grasp, free_lip_states", [("weld", 0), ("constraint", 7 + 6)])
def test_simulated_station_ports_equal_the_table(grasp, free_lip_states):
    # With station.grasp: constraint (the default scenario's) plant.state has the free lip's
    # quaternion, position and spatial velocity besides the robot's 2n.
    station = MakeStation(load_scenario(DEFAULT_SCENARIO, overrides=[f"station.grasp={grasp}"]))
    expected = _table(hardware=False)
    expected[("out", "plant.state")] += free_lip_states
    assert port_sizes(station) == expected


def test_hardware_station_ports_equal_the_table(scenario):
    station = MakeHardwareStation(scenario, lcm=DrakeLcm("memq://"),
                                  config=HardwareConfig(lcm_url="memq://"))
    assert port_sizes(station) == _table(hardware=True)


def test_exports_outside_the_table_are_refused():
    builder = DiagramBuilder()
    src = builder.AddSystem(ConstantVectorSource(np.zeros(6)))
    with pytest.raises(CowliftError, match="not in the port table"):
        export_output(builder, src.get_output_port(), "ft.wrench_raw")
    with pytest.raises(CowliftError, match="simulation-only"):
        export_output(builder, src.get_output_port(), "ft.wrench_true", hardware=True)


def _hold(scenario, ft_model=None, duration_s=0.6, samples=()):
    """Hold the robot at the demo's start; return {t: (reading, ft.fault, watchdog.fault,
    ideal)} at the times ``samples``."""
    station = MakeStation(scenario, ft_model=ft_model)
    q0 = load_demo(scenario.demo_path).q[0]
    builder = DiagramBuilder()
    st = builder.AddSystem(station)
    cmd = builder.AddSystem(ConstantVectorSource(q0))
    builder.Connect(cmd.get_output_port(), st.GetInputPort("robot.position_commanded"))
    hum = builder.AddSystem(ConstantVectorSource(np.zeros(6)))
    builder.Connect(hum.get_output_port(), st.GetInputPort("human.handle_spatial_force"))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    set_initial_configuration(station, context, q0)
    sim = Simulator(diagram, context)
    out = {}
    for t in (*samples, duration_s):
        sim.AdvanceTo(t)
        ctx = station.GetMyContextFromRoot(context)
        out[t] = tuple(np.array(station.GetOutputPort(name).Eval(ctx)) for name in (
            "ft.wrench_sensor", "ft.fault", "watchdog.fault", "ft.wrench_true"))
    return out


def test_simulated_station_reads_through_its_sensor_model_and_reports_no_fault(scenario):
    reading, ft_fault, watchdog, ideal = _hold(scenario)[0.6]
    assert ft_fault[0] == 0.0 and watchdog[0] == 0.0
    assert np.max(np.abs(reading[3:] - ideal[3:])) < 1.0      # FT 300 noise 0.1 N
    assert not np.array_equal(reading, ideal)                  # but it is the sensor's reading
    assert np.all(np.abs(np.round(reading[3:] / 0.01) * 0.01 - reading[3:]) < 1e-9)  # quantized


def test_fault_schedule_hook_nan_saturation_dropout(scenario):
    schedule = [SensorFault("nan", 0.1, 0.05), SensorFault("saturation", 0.2, 0.05),
                SensorFault("dropout", 0.3, 0.1)]
    out = _hold(scenario, ft_model=schedule, samples=(0.095, 0.125, 0.225, 0.295, 0.335, 0.5))
    r, ff, wd, _ = out[0.095]
    assert np.all(np.isfinite(r)) and ff[0] == 0.0 and wd[0] == 0.0
    r, ff, wd, _ = out[0.125]
    assert np.all(np.isnan(r)) and ff[0] == 1.0 and wd[0] == 1.0
    r, ff, wd, _ = out[0.225]
    limits = np.array([scenario.ft_sensor.torque_range_Nm] * 3 + [scenario.ft_sensor.force_range_N]
                      * 3)
    assert np.array_equal(np.abs(r), limits) and ff[0] == 1.0 and wd[0] == 0.0
    before, _, _, _ = out[0.295]
    r, ff, wd, _ = out[0.335]
    assert np.array_equal(r, before) and ff[0] == 1.0 and wd[0] == 1.0   # held, stale
    r, ff, wd, _ = out[0.5]
    assert np.all(np.isfinite(r)) and ff[0] == 0.0 and wd[0] == 0.0      # recovered


def test_the_hook_takes_a_sensor_model_and_is_simulation_only(scenario):
    model = FtSensorModel.from_params(scenario.ft_sensor)
    station = MakeStation(scenario, ft_model=model)
    assert station.GetSubsystemByName("ft_sensor") is model
    with pytest.raises(CowliftError, match="simulated station"):
        MakeStation(scenario, hardware=True, ft_model=[SensorFault("nan", 1.0, 0.1)])
    with pytest.raises(CowliftError, match="kind"):
        SensorFault("stuck", 1.0, 0.1)
    with pytest.raises(CowliftError, match="duration_s"):
        SensorFault("nan", 1.0, 0.0)
