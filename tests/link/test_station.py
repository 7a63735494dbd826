"""MakeStation(hardware=True): the simulated station's ports over LCM (in process, memq://)."""

import numpy as np
import pytest
from drake import lcmt_iiwa_command, lcmt_iiwa_status
from pydrake.lcm import DrakeLcm
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from cowlift_drake.link.config import HardwareConfig
from cowlift_drake.link.protocol import encode_ft, encode_status, from_wire
from cowlift_drake.link.station import (
    MakeHardwareStation,
    freeze_kinematic_plant,
    get_watchdog,
)
from cowlift_drake.station.ports import PORTS
from cowlift_drake.station.simulated import MakeStation

Q_STATUS = np.array([0.8, -0.1, 0.2, 0.0, -1.5, -0.8])
Q_CMD = np.array([0.81, -0.1, 0.25, 0.0, -1.5, -0.8])


def _ports(diagram, kind):
    n = diagram.num_input_ports() if kind == "in" else diagram.num_output_ports()
    get = diagram.get_input_port if kind == "in" else diagram.get_output_port
    return {get(i).get_name() for i in range(n)}


@pytest.fixture(scope="module")
def loop(scenario):
    """Station + constant command on memq://, fed by messages published from the test."""
    lcm = DrakeLcm("memq://")
    cfg = HardwareConfig(lcm_url="memq://", connect_timeout_s=0.5)
    station = MakeHardwareStation(scenario, lcm=lcm, config=cfg)
    builder = DiagramBuilder()
    builder.AddNamedSystem("station", station)
    cmd = builder.AddSystem(ConstantVectorSource(Q_CMD))
    builder.Connect(cmd.get_output_port(), station.GetInputPort("robot.position_commanded"))
    diagram = builder.Build()
    commands = []
    lcm.Subscribe(cfg.command_channel, lambda data: commands.append(
        lcmt_iiwa_command.decode(data)))
    lcm.Publish(cfg.status_channel, b"\x00garbage that does not decode")
    lcm.Publish(cfg.status_channel, encode_status(4000, Q_STATUS, 0 * Q_STATUS, Q_STATUS,
                                                  True).encode())
    lcm.Publish(cfg.ft_channel, encode_ft(4000, np.array([0, 0, 0, 0, 0, -40.0])).encode())
    context = diagram.CreateDefaultContext()
    freeze_kinematic_plant(station, context)
    sim = Simulator(diagram, context)
    sim.Initialize()
    n_at_init = len(commands)
    for k in range(2, 100):    # 0.4 s of fresh messages (> resume_after_s)
        lcm.Publish(cfg.status_channel, encode_status(4000 * k, Q_STATUS, 0 * Q_STATUS,
                                                      Q_STATUS, True).encode())
        if k % 2 == 0:
            lcm.Publish(cfg.ft_channel, encode_ft(4000 * k, np.array([0, 0, 0, 0, 0, -40.0]))
                        .encode())
        sim.AdvanceTo(k * 0.004)
    return dict(station=station, context=context, commands=commands, n_at_init=n_at_init,
                cfg=cfg)


def test_same_port_names_as_the_simulated_station_but_its_simulation_only_ports(scenario, loop):
    sim_station = MakeStation(scenario)
    hw = loop["station"]
    sim_only = {p.name for p in PORTS if p.simulation_only}
    # The ideal FT reading and the simulated 2F-140's ports (on hardware the gripper is driven
    # over its own LCM channels, outside the diagram).
    assert sim_only == {"ft.wrench_true", "gripper.command", "gripper.status"}
    assert _ports(hw, "in") == _ports(sim_station, "in") - sim_only
    assert _ports(hw, "out") == _ports(sim_station, "out") - sim_only
    assert {"ft.fault", "watchdog.fault"} <= _ports(hw, "out")
    plant = hw.GetSubsystemByName("plant")
    assert isinstance(plant, MultibodyPlant)
    for model, frame in (("gripper", "tcp"), ("ft300", "ft_sensor"), ("cowl_lip", "handle")):
        assert plant.HasFrameNamed(frame, plant.GetModelInstanceByName(model))


def test_measured_state_and_kinematics_come_from_the_status(loop):
    station = loop["station"]
    root = loop["context"]
    context = station.GetMyContextFromRoot(root)
    q = station.GetOutputPort("robot.position_measured").Eval(context)
    expected = Q_STATUS   # encoded to the wire (J3 - J2) by the test, decoded by the station
    np.testing.assert_allclose(q, expected, atol=1e-12)
    plant = station.GetSubsystemByName("plant")
    plant_context = plant.CreateDefaultContext()
    plant.SetPositions(plant_context, expected)
    tcp = plant.GetFrameByName("tcp", plant.GetModelInstanceByName("gripper"))
    X_WT = station.GetOutputPort("tcp.pose").Eval(context)
    np.testing.assert_allclose(X_WT.GetAsMatrix4(),
                               tcp.CalcPoseInWorld(plant_context).GetAsMatrix4(), atol=1e-12)
    np.testing.assert_allclose(station.GetOutputPort("ft.wrench_sensor").Eval(context)[5], -40.0)
    assert station.GetOutputPort("watchdog.fault").Eval(context)[0] == 0.0   # fresh data
    assert station.GetOutputPort("ft.fault").Eval(context)[0] == 0.0
    # The kinematics-only plant is never stepped: its locked state stays at the default.
    np.testing.assert_allclose(plant.GetPositions(plant.GetMyContextFromRoot(root)),
                               np.zeros(6))


def test_commands_in_the_wire_convention_after_the_first_period(loop):
    commands = loop["commands"]
    assert loop["n_at_init"] == 0            # nothing is sent by Simulator.Initialize()
    assert len(commands) >= 30
    utimes = [c.utime for c in commands]
    assert utimes[0] == 7000                 # first at 1.75 periods (command_phase 0.75)
    assert np.all(np.diff(utimes) == 4000)
    last = commands[-1]
    assert last.num_joints == 6 and last.num_torques == 0
    np.testing.assert_allclose(last.joint_position[2], Q_CMD[2] - Q_CMD[1])   # J3 = q3 − q2
    np.testing.assert_allclose(from_wire(np.array(last.joint_position), True), Q_CMD)


def test_undecodable_message_is_counted_not_fatal(loop):
    counters = get_watchdog(loop["station"]).counters(loop["context"])
    assert counters["status_undecodable"] == 1
    assert counters["status_rejected"] == 0 and counters["status_accepted"] >= 30


def test_receiver_takes_every_message_of_a_burst_in_arrival_order():
    """Over real UDP multicast: 200 status messages published back to back between two
    periods all reach the watchdog's input, in order (a DrakeLcm subscription keeps the first
    of them only), with undecodable and other-channel packets kept apart."""
    import time

    from cowlift_drake.link.streams import LcmReceiver, UdpmReceiver
    from tests.procs import unique_url

    url = unique_url()
    receiver = UdpmReceiver(url, ["COWLIFT_STATUS", "COWLIFT_FT"])
    try:
        system = LcmReceiver(receiver, {"status_messages": "COWLIFT_STATUS",
                                        "ft_messages": "COWLIFT_FT"}, 0.004)
        sim = Simulator(system)
        sim.Initialize()
        receiver.start()
        sender = DrakeLcm(url)
        for k in range(1, 201):
            sender.Publish("COWLIFT_STATUS", encode_status(4000 * k, Q_STATUS, 0 * Q_STATUS,
                                                           Q_STATUS, True).encode())
        sender.Publish("COWLIFT_STATUS", b"garbage")
        sender.Publish("COWLIFT_COMMAND", b"not for the receiver")
        sender.Publish("COWLIFT_FT", encode_ft(4000, np.zeros(6)).encode())
        assert receiver.wait_for(["COWLIFT_FT"], 5.0)
        time.sleep(0.05)
        sim.AdvanceTo(0.004)
        context = sim.get_context()
        batch = system.GetOutputPort("status_messages").Eval(context)
        assert batch.seq == 1 and len(batch.messages) == 201
        utimes = [lcmt_iiwa_status.decode(data).utime for _, data in batch.messages[:200]]
        assert utimes == [4000 * k for k in range(1, 201)]
        assert batch.messages[-1][1] == b"garbage"
        arrivals = [t for t, _ in batch.messages]
        assert arrivals == sorted(arrivals)
        assert len(system.GetOutputPort("ft_messages").Eval(context).messages) == 1
        sim.AdvanceTo(0.008)   # the next period: nothing new
        batch = system.GetOutputPort("status_messages").Eval(sim.get_context())
        assert batch.seq == 2 and batch.messages == ()
    finally:
        receiver.close()
