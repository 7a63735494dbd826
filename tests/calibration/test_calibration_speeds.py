"""The hardware calibration's pose-to-pose motion, executed by the simulated robot bridge's real
command gate and plant (``cowlift driver-sim``'s diagram, commands over in-memory LCM), against
the plan's joint speeds.

A turn of the tool about its own axis barely moves the TCP, so only the joint limits bound its
timing: TOP-RA times it at 94 % of J6's limit, while the bridges clamp the executed setpoint at
85 % (``CommandGateCore.EXECUTION_SPEED_MARGIN``): the robot then moves at the clamp, not as
planned, and falls behind the plan (the "86 % of the joint limits" a hardware calibration run
showed is that clamp plus the servo's overshoot). Timed within
``HARDWARE_JOINT_SPEED_FRACTION`` of the limits, as ``calibrate-ft --hardware`` times its moves,
the executed joint speeds are the plan's, also when the controller is late (a stall of the
command stream on a loaded machine: the jitter buffer plays the late part back at most 10 %
faster).
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator

from cowlift_drake.calibration.defaults import (
    HARDWARE_JOINT_SPEED_FRACTION,
    HARDWARE_TCP_SPEED_FRACTION,
)
from cowlift_drake.calibration.procedure import (
    add_approach,
    as_planned_transport,
    calibration_trajectory,
    plan_poses,
)
from cowlift_drake.devices.driver_sim import DriverSim
from cowlift_drake.link.config import hardware_config
from cowlift_drake.link.protocol import encode_command
from cowlift_drake.paths import DEFAULT_SCENARIO
from cowlift_drake.planning.transport import TransportPlanner
from cowlift_drake.scenario import load_scenario
from cowlift_drake.station.simulated import set_initial_configuration

#: A turn about the tool axis (J6 only) from the first transport's start.
J6_TURN = ((0.0, 0.0, 0.0), (0.0, 0.0, 90.0))


@pytest.fixture(scope="module")
def setup():
    scenario = load_scenario(DEFAULT_SCENARIO)
    planner = TransportPlanner(scenario)
    return scenario, planner, planner.query(0).q_start


def _execute(scenario, planner, base, fraction, tcp_fraction=1.0, stall=None,
             robot_offset=None, offsets=J6_TURN):
    """Plan the poses (default the J6 turn) within ``fraction`` of the joint speed limits and
    ``tcp_fraction`` of the TCP speed, send the commands as the controller does (one per
    controller period, ``utime`` = t + phase; during ``stall`` = (at, for) nothing, then
    everything owed at once) to the driver's diagram and return (plan peak |q̇|/v_max, executed
    peak from the status velocities, the largest distance of the executed joints from the plan
    (rad, best common delay), the gate's counts, the driver's peak TCP speed (m/s))."""
    v_max = planner.plant.GetVelocityUpperLimits()
    plan = plan_poses(planner, base=base, offsets_deg=offsets, joint_speed_fraction=fraction,
                      tcp_speed_fraction=tcp_fraction)
    q_robot = base if robot_offset is None else base + robot_offset
    plan = add_approach(planner, plan, q_robot, fraction, tcp_fraction)
    motion = calibration_trajectory(plan, 0.3, v_max)
    lcm = DrakeLcm("memq://")
    driver = DriverSim(scenario, planned=as_planned_transport(planner, motion), partner=False,
                       lcm=lcm)
    driver.status_pub.rows = []
    driver.status_pub.enabled = True
    context = driver.diagram.CreateDefaultContext()
    set_initial_configuration(driver.station, context, driver.q0,
                              scenario.robot_model_instance)
    driver.gate.set_initial_position(context, driver.q0)
    simulator = Simulator(driver.diagram, context)
    simulator.Initialize()
    cfg = hardware_config(scenario)
    T = scenario.simulation.controller_period_s
    owed = []
    traj = motion.trajectory
    for k in range(int(np.ceil(motion.duration_s / T))):
        t = k * T
        owed.append(encode_command(round((t + cfg.command_phase * T) * 1e6),
                                   traj.value(min(t, motion.duration_s)).ravel(),
                                   cfg.fanuc_j3_convention))
        if stall is None or not (stall[0] <= t < stall[0] + stall[1]):
            for msg in owed:
                lcm.Publish(cfg.command_channel, msg.encode())
            owed = []
        simulator.AdvanceTo(t + T)
    rows = np.asarray(driver.status_pub.rows)
    t, q, v = rows[:, 0], rows[:, 1:7], rows[:, 7:13]
    executed = float(np.max(np.abs(v) / v_max))
    lag = min(max(np.max(np.abs(q[i] - traj.value(max(t[i] - d, 0.0)).ravel()))
                  for i in range(len(t)))
              for d in np.arange(0.0, 0.061, 0.004))
    return (motion.peak_joint_speed_ratio, executed, lag, driver.gate.counts(context),
            driver.status_pub.max_tcp_speed_m_s)


def test_a_tool_axis_turn_timed_at_the_joint_limit_is_not_executed_as_planned(setup):
    scenario, planner, base = setup
    planned, executed, lag, counts, _ = _execute(scenario, planner, base, 1.0)
    assert counts["rejected"] == 0
    assert planned > 0.9                  # TOP-RA: the joint limit (with its margin)
    assert 0.8 < executed < 0.9           # the gate's clamp (85 %) and the servo
    assert executed < 0.95 * planned      # not the plan's speed (measured: 0.86 vs 0.94)
    assert lag > 0.02                     # the robot falls behind the plan (measured 0.035 rad)


def test_calibration_moves_are_executed_at_the_plans_joint_speeds(setup):
    scenario, planner, base = setup
    planned, executed, lag, counts, _ = _execute(scenario, planner, base,
                                                 HARDWARE_JOINT_SPEED_FRACTION,
                                                 HARDWARE_TCP_SPEED_FRACTION)
    assert counts["rejected"] == 0
    assert planned <= HARDWARE_JOINT_SPEED_FRACTION + 1e-6
    assert 0.95 * planned <= executed <= 1.05 * planned    # measured: 0.475 vs 0.47
    assert lag < 0.012                                     # measured: 0.005 rad
    # A late controller (100 ms without commands, then all of them at once) during a tilt and
    # turn, with the robot 5 mrad from the base (the approach move starts where it is): at most
    # the jitter buffer's catch-up (10 %) and the servo's overshoot above the plan, and the TCP
    # below the protective stop's overspeed threshold (5 % above the nominal speed).
    planned, executed, _, counts, tcp = _execute(
        scenario, planner, base, HARDWARE_JOINT_SPEED_FRACTION, HARDWARE_TCP_SPEED_FRACTION,
        stall=(0.8, 0.1), robot_offset=np.full(6, 0.005),
        offsets=((0.0, 0.0, 0.0), (0.0, 45.0, 90.0)))
    assert counts["rejected"] == 0
    assert executed <= 1.15 * planned, (executed, planned)
    over = scenario.limits.tcp_speed_m_s * (1 + scenario.safety.overspeed_margin_fraction)
    assert tcp < over, (tcp, over)


def test_sampling_windows_and_the_faults_that_refuse_them():
    """Which watchdog events make a pose's readings untrustworthy (``calibrate-ft --hardware``
    then refuses and writes nothing): data faults inside the window, not a stale gap, not
    events outside it."""
    from cowlift_drake.calibration.hardware_run import (
        DATA_FAULTS,
        CalibrationRunError,
        window_faults,
        window_times,
    )
    from cowlift_drake.link.watchdog import FaultEvent

    t = np.arange(0.0, 3.0, 0.01)
    s = np.minimum(t, 1.0) + np.maximum(t - 2.0, 0.0)     # held (σ = 0) from 1 s to 2 s
    assert window_times(t, s, 0.5, 1.0) == pytest.approx((0.5, 2.0))
    with pytest.raises(CalibrationRunError, match="never rested"):
        window_times(t, s, 5.0, 6.0)
    events = [FaultEvent(0.2, "ft", "out_of_range", "saturated"),
              FaultEvent(0.7, "ft", "stale", "gap"),
              FaultEvent(0.8, "watchdog", "hold", "ft stale"),
              FaultEvent(1.1, "ft", "non_finite", "NaN"),
              FaultEvent(1.5, "robot", "contact_stop", "flag")]
    found = window_faults(events, 0.5, 2.0)
    assert len(found) == 2 and "non_finite" in found[0] and "contact_stop" in found[1]
    assert window_faults(events, 0.3, 0.9) == []
    assert {"out_of_range", "non_finite", "lost", "e_stop"} <= DATA_FAULTS
    assert "stale" not in DATA_FAULTS
