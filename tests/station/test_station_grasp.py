"""The simulated station's grasp and release (``station.grasp: constraint``; issue 16): the
simulated 2F-140, the part's constraints, the transport's grasp → carry → release steps."""

from __future__ import annotations

import math

import numpy as np
import pytest
from drake import lcmt_schunk_wsg_command
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator

from cowlift_drake.cli import main
from cowlift_drake.errors import ScenarioError
from cowlift_drake.execution import payload_in_sensor_frame, run_transport
from cowlift_drake.link.gripper_protocol import (
    GraspRefused,
    GripperError,
    encode_command,
    grasp_done,
    release_done,
    state_of,
)
from cowlift_drake.paths import DEFAULT_SCENARIO
from cowlift_drake.planning.transport import TransportPlanner
from cowlift_drake.scenario import load_scenario
from cowlift_drake.station.gripper import SimulatedGripper2F140, speed_counts_to_mm_s
from cowlift_drake.station.ports import FT_SENSOR_FRAME, station_frame
from cowlift_drake.station.simulated import (
    MakeStation,
    get_gripper,
    get_plant,
    set_initial_configuration,
    with_welded_part,
)
from cowlift_drake.station.simulated_gripper_steps import SimulatedGripperSteps

CONSTRAINT = ["station.grasp=constraint"]   # the default scenario's; explicit here
WELD = ["station.grasp=weld"]


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(DEFAULT_SCENARIO, overrides=CONSTRAINT)


@pytest.fixture(scope="module")
def planned(scenario):
    return TransportPlanner(scenario).plan(0, "dmp")


# --- the simulated 2F-140 alone --------------------------------------------------------------

def _gripper_sim(**kwargs):
    gripper = SimulatedGripper2F140(**kwargs)
    context = gripper.CreateDefaultContext()
    simulator = Simulator(gripper, context)
    simulator.Initialize()
    port = gripper.GetInputPort("command")

    def request(opening_mm, force_N=0.0):
        port.FixValue(context, encode_command(0, opening_mm, force_N))

    def run_until(done, limit_s=3.0):
        trace = []
        t0 = context.get_time()
        while context.get_time() - t0 < limit_s:
            simulator.AdvanceTo(context.get_time() + gripper.period_s)
            state = state_of(gripper.GetOutputPort("status").Eval(context))
            trace.append(state)
            if done(state):
                return context.get_time() - t0, trace
        raise AssertionError(f"not done within {limit_s} s: {trace[-1]}")

    return gripper, context, request, run_until


def test_the_fingers_travel_at_the_configured_speed_and_stop_on_the_part():
    gripper, _, request, run_until = _gripper_sim(speed_counts=128, part_width_mm=40.0)
    v = speed_counts_to_mm_s(128)
    assert v == pytest.approx(30.0 + 220.0 * 128 / 255)
    request(0.0)
    took, trace = run_until(grasp_done)
    final = trace[-1]
    assert final.object_held and final.opening_mm == 40.0 and final.stopped
    assert final.force_N == pytest.approx(gripper.default_force_N)   # force 0: the configured
    # Travel over the 100 mm to the part at v, within a status period (plus the stop's report).
    assert abs(took - 100.0 / v) <= 2 * gripper.period_s + 1e-9
    moving = [s for s in trace if not s.stopped]
    assert moving and all(s.speed_mm_s == -v and s.force_N == 0.0 for s in moving)
    openings = [s.opening_mm for s in trace]
    assert np.all(np.diff(openings) <= 0.0)
    # The request (0 mm) is below the part: the fingers stay on it, holding.
    for _ in range(5):
        _, more = run_until(lambda s: True)
        assert more[-1].object_held and more[-1].opening_mm == 40.0
    # Opening lets go at once.
    request(140.0)
    took, trace = run_until(lambda s: release_done(s, 140.0))
    assert not trace[0].object_held and trace[0].speed_mm_s == v
    assert abs(took - 100.0 / v) <= 2 * gripper.period_s + 1e-9


def test_without_a_part_the_fingers_close_on_nothing_and_faults_show_as_nan():
    _, _, request, run_until = _gripper_sim(part_width_mm=0.0, speed_counts=255)
    request(0.0, force_N=100.0)
    _, trace = run_until(grasp_done)
    assert trace[-1].opening_mm == 0.0 and not trace[-1].object_held
    request(math.nan)   # ignored, as the bridge does
    _, trace = run_until(lambda s: True)
    assert trace[-1].opening_mm == 0.0 and trace[-1].stopped

    _, _, request, run_until = _gripper_sim(faulted=True)
    request(0.0)
    _, trace = run_until(lambda s: True)
    assert trace[-1].faulted and not trace[-1].object_held


def test_an_unconnected_command_leaves_the_fingers_where_they_are():
    gripper = SimulatedGripper2F140(initial_held=True, part_width_mm=30.0)
    context = gripper.CreateDefaultContext()
    Simulator(gripper, context).AdvanceTo(0.2)
    state = state_of(gripper.GetOutputPort("status").Eval(context))
    assert state.object_held and state.opening_mm == 30.0
    assert isinstance(gripper.GetInputPort("command").Allocate().get_value(),
                      lcmt_schunk_wsg_command)


# --- the scenario section ----------------------------------------------------------------------

@pytest.mark.parametrize("override, field", [
    ("station.grasp=glue", "station.grasp"),
    ("station.part_grasp_width_mm=140", "station.part_grasp_width_mm"),
    ("station.part_grasp_width_mm=-1", "station.part_grasp_width_mm"),
])
def test_the_station_section_is_checked_at_load_time(override, field):
    with pytest.raises(ScenarioError) as err:
        load_scenario(DEFAULT_SCENARIO, overrides=[override])
    text = str(err.value)
    assert "\n" not in text and field in text and str(DEFAULT_SCENARIO.name) in text


def test_the_default_scenario_grasps_and_the_robot_doubles_keep_the_weld():
    default = load_scenario(DEFAULT_SCENARIO)
    assert default.station.grasp == "constraint"
    welded = with_welded_part(default)   # driver-sim's and fake-fanuc's station
    assert welded.station.grasp == "weld" and default.station.grasp == "constraint"
    assert welded.station.part_grasp_width_mm == default.station.part_grasp_width_mm
    assert with_welded_part(welded) is welded
    plant = get_plant(MakeStation(welded))
    assert plant.num_positions() == 6   # the robot's joints alone


def test_supports_need_the_constraint_model():
    weld = load_scenario(DEFAULT_SCENARIO, overrides=WELD)
    q = np.zeros(6)
    with pytest.raises(ScenarioError, match=r"station\.grasp"):
        MakeStation(weld, pick_place_q=(q, q))


# --- the part's constraints in the station -----------------------------------------------------

def _handle(station, context):   # a copy: Eval returns the cache entry itself
    return RigidTransform(station.GetOutputPort("lip.handle_pose").Eval(context))


def _tcp(station, context):
    return RigidTransform(station.GetOutputPort("tcp.pose").Eval(context))


def test_the_part_follows_the_gripper_only_while_grasped(scenario, planned):
    q0 = planned.timed.trajectory.value(0).ravel()
    moved = q0 + np.array([0.05, 0, 0, 0, 0, 0])
    station = MakeStation(scenario, pick_place_q=(q0, q0))   # picked and placed at q0
    context = station.CreateDefaultContext()
    set_initial_configuration(station, context, q0)
    steps = SimulatedGripperSteps(scenario, station, context, q0)
    ctx = steps.context

    def hold(q, duration_s=0.4):
        steps.hold(q)
        steps.simulator.AdvanceTo(ctx.get_time() + duration_s)

    X_WH0 = _handle(station, ctx)
    assert X_WH0.IsNearlyEqualTo(_handle(station, context), 1e-9)
    # Before the grasp: the robot moves, the part stays on the table.
    hold(moved)
    assert np.linalg.norm(_tcp(station, ctx).translation() - _tcp(station, context).translation()
                          ) > 0.02
    assert _handle(station, ctx).IsNearlyEqualTo(X_WH0, 1e-4)
    hold(q0)
    grasp = steps.grasp()
    assert grasp.object_detected and grasp.state.opening_mm == 40.0
    attachment = get_gripper(station).attachment
    plant = get_plant(station)
    assert attachment.grasped(plant, station.GetSubsystemContext(plant, ctx))
    X_TH = _tcp(station, ctx).inverse() @ _handle(station, ctx)
    # Grasped: the part moves with the gripper.
    hold(moved)
    assert np.linalg.norm(_handle(station, ctx).translation() - X_WH0.translation()) > 0.02
    X_TH_moved = _tcp(station, ctx).inverse() @ _handle(station, ctx)
    assert np.linalg.norm(X_TH_moved.translation() - X_TH.translation()) < 5e-4
    # Release at the place (here: q0): the fixture's clamps keep it when the robot leaves.
    hold(q0, 0.6)
    release = steps.release()
    assert not release.object_detected and release.state.opening_mm == 140.0
    assert not attachment.grasped(plant, station.GetSubsystemContext(plant, ctx))
    X_WH_placed = _handle(station, ctx)
    hold(moved)
    assert _handle(station, ctx).IsNearlyEqualTo(X_WH_placed, 1e-4)


def test_the_ft_reading_while_carrying_is_the_welded_models(scenario, planned):
    """The weld constraint's force reaches the sensor's weld reaction: the same wrench as the
    welded part, at rest and along a motion."""
    q0 = planned.timed.trajectory.value(0).ravel()
    stations = [MakeStation(load_scenario(DEFAULT_SCENARIO, overrides=WELD)), MakeStation(scenario)]
    contexts = []
    for station in stations:   # the constraint station without a pick starts grasped
        context = station.CreateDefaultContext()
        set_initial_configuration(station, context, q0)
        station.GetInputPort("human.handle_spatial_force").FixValue(context, np.zeros(6))
        contexts.append(context)
    sims = [Simulator(s, c) for s, c in zip(stations, contexts, strict=True)]
    dt = scenario.simulation.controller_period_s
    worst_static, worst_moving = np.zeros(2), np.zeros(2)
    for k in range(300):   # 0.2 s at rest, then a smooth 1 s move of joint 1 by 0.15 rad
        u = min(max((k * dt - 0.2) / 1.0, 0.0), 1.0)
        q = q0 + np.array([0.15 * (1 - math.cos(math.pi * u)) / 2, 0, 0, 0, 0, 0])
        wrenches = []
        for station, context, sim in zip(stations, contexts, sims, strict=True):
            station.GetInputPort("robot.position_commanded").FixValue(context, q)
            sim.AdvanceTo(dt * (k + 1))
            wrenches.append(station.GetOutputPort("ft.wrench_true").Eval(context))
        d = np.abs(wrenches[0] - wrenches[1])
        err = np.array([d[3:].max(), d[:3].max()])   # force (N), torque (N·m)
        if k < 25:
            continue   # the constraint's first steps: the part settles by tens of µm
        if k * dt < 0.2:
            worst_static = np.maximum(worst_static, err)
        else:
            worst_moving = np.maximum(worst_moving, err)
    assert np.linalg.norm(wrenches[0][3:]) > 60.0   # the part's weight is in the reading
    # The payload the compensation (and calibrate-ft's truth) takes from each station's model.
    (m_weld, c_weld), (m_free, c_free) = (
        payload_in_sensor_frame(get_plant(st), station_frame(get_plant(st), FT_SENSOR_FRAME))
        for st in stations)
    assert m_free == pytest.approx(m_weld) and np.allclose(c_free, c_weld, atol=1e-9)
    assert worst_static[0] < 0.01 and worst_static[1] < 0.01
    assert worst_moving[0] < 0.5 and worst_moving[1] < 0.05


# --- a simulated transport -------------------------------------------------------------------

def test_grasp_carry_release_in_order(scenario, planned):
    lines: list[str] = []
    run = run_transport(scenario, planned, "dmp", log=lines.append)
    assert run.completed
    assert [s["step"] for s in run.steps] == ["grasp", "carry", "carry", "release"]
    times = [s["t_s"] for s in run.steps]
    assert times == sorted(times)
    assert "object held at 40.0 mm" in run.steps[0]["detail"]
    assert "opened to 140.0 mm" in run.steps[3]["detail"]
    assert run.summary["gripper_steps"] == run.steps
    assert lines == [f"{planned.query.name}: {s['step']}: {s['detail']}" for s in run.steps]
    # The indexes are the carry's: its log starts at t = 0 and its duration is the plan's (σ ≡ 1).
    assert run.log["t_s"][0] == 0.0
    assert abs(run.duration_s - planned.duration_s) <= scenario.simulation.controller_period_s
    assert times[2] - times[1] == pytest.approx(run.log["t_s"][-1], abs=0.06)
    assert run.summary["max_tracking_error_rad"] < 5e-3


def test_the_welded_part_is_the_carry_alone_with_the_grasps_numbers(scenario, planned):
    """``station.grasp: weld`` (a scenario that omits the field): no gripper steps, and the
    carry's numbers are those of the default scenario's grasped part (docs/hardware.md)."""
    welded = load_scenario(DEFAULT_SCENARIO, overrides=WELD)
    weld_run = run_transport(welded, planned, "dmp_v")
    grasp_run = run_transport(scenario, planned, "dmp_v")
    assert weld_run.completed and grasp_run.completed
    assert weld_run.steps == [] and "gripper_steps" not in weld_run.summary
    assert [s["step"] for s in grasp_run.steps] == ["grasp", "carry", "carry", "release"]
    period = scenario.simulation.controller_period_s
    assert abs(weld_run.duration_s - grasp_run.duration_s) <= period + 1e-9
    a, b = weld_run.summary, grasp_run.summary
    assert abs(a["mean_tcp_height_m"] - b["mean_tcp_height_m"]) < 1e-4
    assert abs(a["max_tcp_speed_m_s"] - b["max_tcp_speed_m_s"]) < 2e-3
    assert abs(a["max_tracking_error_rad"] - b["max_tracking_error_rad"]) < 2e-4


def test_a_grasp_without_an_object_refuses_the_transport(planned, capsys, tmp_path):
    empty = load_scenario(DEFAULT_SCENARIO,
                          overrides=[*CONSTRAINT, "station.part_grasp_width_mm=0"])
    lines: list[str] = []
    with pytest.raises(GraspRefused, match="no object") as err:
        run_transport(empty, planned, "dmp_v", log=lines.append)
    assert "\n" not in str(err.value) and planned.query.name in str(err.value)
    assert [line.split(": ")[1] for line in lines] == ["grasp", "release"]   # no carry
    # The command: the steps on the console, one error line, exit status 2, nothing written.
    out = tmp_path / "run"
    assert main(["run", str(DEFAULT_SCENARIO), "--transport", "1", "--quiet", "--out", str(out),
                 "--set", "station.part_grasp_width_mm=0"]) == 2   # the default scenario grasps
    captured = capsys.readouterr()
    assert captured.out.splitlines() == [
        f"{planned.query.name}: grasp: no object (fingers closed to 0.0 mm)",
        f"{planned.query.name}: release: opened to 140.0 mm after the failed grasp"]
    error = captured.err.strip()
    assert "\n" not in error and "refusing to move it" in error
    assert not (out / f"{planned.query.name}_dmp_v").exists()


def test_a_faulted_gripper_is_an_error_before_anything_moves(scenario, planned):
    with pytest.raises(GripperError, match="fault"):
        run_transport(scenario, planned, "dmp", gripper_faulted=True)
