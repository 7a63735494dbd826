"""The closed loop on the real station: the four modes' behaviour, asserted on the diagram's outputs.

Tolerances (documented in the README): joint tracking ≤ 5 mrad with the scenario's partner;
executed TCP speed ≤ the 0.20 m/s nominal limit (plans target 0.188 m/s); path deviation of a
stopped robot ≤ 5 mrad. The guarantees under arbitrary partners are in tests/test_safety.py.
"""

import dataclasses

import numpy as np
import pytest
from pydrake.common.value import Value
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from cowlift_drake.errors import CowliftError, PlanningError
from cowlift_drake.execution import build_transport_diagram, parse_mode, run_transport
from cowlift_drake.paths import DEFAULT_SCENARIO
from cowlift_drake.scenario import load_scenario
from cowlift_drake.systems.partner.human import HumanParams

TRACKING_TOL_RAD = 5e-3
PATH_TOL_RAD = 5e-3


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(DEFAULT_SCENARIO)



@pytest.fixture(scope="module")
def run_nominal(scenario, planned):
    return run_transport(scenario, planned, "dmp")


@pytest.fixture(scope="module")
def run_scaled(scenario, planned):
    return run_transport(scenario, planned, "dmp_v")


def _short(scenario, duration_s):
    return dataclasses.replace(
        scenario,
        simulation=dataclasses.replace(scenario.simulation, duration_limit_s=duration_s),
    )


def _q(log, prefix="q"):
    return np.column_stack([log[f"{prefix}{i}_rad"] for i in range(1, 7)])


def _distance_to_path(q, path):
    d = np.linalg.norm(q[:, None, :] - path[None, :, :], axis=2)
    return d.min(axis=1)


def test_nominal_mode_executes_the_planned_duration(run_nominal, planned, scenario):
    dt = scenario.simulation.controller_period_s
    assert run_nominal.completed
    assert abs(run_nominal.duration_s - planned.duration_s) <= dt + 1e-9
    assert np.all(run_nominal.log["sigma"] == 1.0)


def test_nominal_mode_tracks_and_ends_at_goal(run_nominal, planned):
    log = run_nominal.log
    q, qd = _q(log), _q(log, "qd")
    assert np.max(np.abs(q - qd)) <= TRACKING_TOL_RAD
    # The command ends exactly on the goal; the arm within its static deflection under the
    # partner's hold (≈ 1–2 mrad at the wrist).
    assert np.max(np.abs(qd[-1] - planned.query.q_goal)) <= 1e-9
    assert np.max(np.abs(q[-1] - planned.query.q_goal)) <= 3e-3


def test_nominal_mode_respects_tcp_speed_limit(run_nominal, scenario):
    assert run_nominal.summary["max_tcp_speed_m_s"] <= scenario.limits.tcp_speed_m_s
    assert run_nominal.summary["max_tcp_speed_m_s"] > 0.9 * scenario.limits.tcp_speed_m_s


def test_s_advances_by_sigma_dt_in_closed_loop(run_scaled, scenario):
    # Logged every 10 ms = 2.5 controller ticks: Δs over a log step is the sum of the applied σΔt,
    # which is bounded by the σ range over the step.
    log = run_scaled.log
    ds = np.diff(log["s_s"])
    dt_log = np.diff(log["t_s"])
    assert np.all(ds >= -1e-12)
    assert np.all(ds <= dt_log * 1.0 + scenario.simulation.controller_period_s + 1e-9)


def test_scaled_mode_completes_longer_than_nominal(run_scaled, run_nominal, planned):
    assert run_scaled.completed
    assert np.max(np.abs(_q(run_scaled.log, "qd")[-1] - planned.query.q_goal)) <= 1e-9
    assert np.max(np.abs(_q(run_scaled.log)[-1] - planned.query.q_goal)) <= 3e-3
    ratio = run_scaled.duration_s / run_nominal.duration_s
    # The paper measured +35 % for DMP; the default simulated partner should be in that range.
    assert 1.15 <= ratio <= 1.7, ratio
    log = run_scaled.log
    sig = log["sigma"]
    t = log["t_s"]
    # The partner slows the robot at the start (getting ready) and near the fixture.
    assert np.mean(sig[(t > 0.3) & (t < 1.5)]) < 0.6
    assert np.mean(sig[(t > 4.0) & (t < 8.0)]) > 0.8
    assert np.mean(sig[t > run_scaled.duration_s - 1.5]) < 0.7


def test_scaled_mode_respects_limits_and_tracks(run_scaled, scenario):
    assert run_scaled.summary["max_tcp_speed_m_s"] <= scenario.limits.tcp_speed_m_s
    log = run_scaled.log
    assert np.max(np.abs(_q(log) - _q(log, "qd"))) <= TRACKING_TOL_RAD
    assert np.all((log["sigma"] >= 0.0) & (log["sigma"] <= 1.0))


def test_pulling_back_stops_the_robot_on_the_path(scenario, planned):
    run = run_transport(_short(scenario, 5.0), planned, "dmp_v", human=HumanParams.pull_back())
    log = run.log
    assert not run.completed
    assert log["progress"][-1] < 0.05
    assert np.max(log["sigma"][log["t_s"] > 2.0]) < 0.05
    assert np.max(log["tcp_speed_m_s"][log["t_s"] > 3.0]) < 0.01
    assert np.max(_distance_to_path(_q(log), planned.path)) < PATH_TOL_RAD


class RandomPartner(LeafSystem):
    """A partner whose force is random: a new 3-D force every ``hold_s`` (|f| up to 60 N, and a
    250 N jolt now and then), whatever the robot does."""

    def __init__(self, seed: int, hold_s: float = 0.15):
        super().__init__()
        self._rng = np.random.default_rng(seed)
        self.DeclareAbstractInputPort("handle_pose", Value(RigidTransform()))
        self.DeclareVectorInputPort("handle_velocity", 6)
        self._f = self.DeclareDiscreteState(3)
        self.DeclarePeriodicDiscreteUpdateEvent(hold_s, 0.0, self._update)
        self.DeclareVectorOutputPort("force", 3, lambda c, o: o.SetFromVector(
            c.get_discrete_state(self._f).value()), {self.xd_ticket()})
        self.DeclareVectorOutputPort("spatial_force", 6, lambda c, o: o.SetFromVector(
            np.concatenate([np.zeros(3), c.get_discrete_state(self._f).value()])),
            {self.xd_ticket()})

    def _update(self, context, discrete_state):
        f = self._rng.uniform(-60.0, 60.0, size=3)
        if self._rng.random() < 0.05:
            f = f / np.linalg.norm(f) * 250.0
        discrete_state.get_mutable_vector(self._f).SetFromVector(f)


@pytest.mark.parametrize("seed", [1, 2])
def test_tcp_speed_within_limit_whatever_the_partner_does(scenario, planned, seed):
    run = run_transport(_short(scenario, 6.0), planned, "dmp_v", human=RandomPartner(seed))
    log = run.log
    assert np.all((log["sigma"] >= 0.0) & (log["sigma"] <= 1.0))
    trip = run.summary["protective_stop"]
    before = log["t_s"] < (trip["t_s"] if trip else np.inf)
    assert np.max(log["tcp_speed_m_s"][before]) <= (
        scenario.limits.tcp_speed_m_s if trip is None else scenario.limits.tcp_speed_cap_m_s)
    # The partner's jolts deflect the joints elastically; within each joint's protective-stop
    # bound (9–14 mrad), or the stop has tripped.
    error = np.abs(_q(log) - _q(log, "qd"))[before]
    assert np.all(error <= np.asarray(scenario.safety.tracking_error_rad))


def test_refuses_a_colliding_plan(scenario, planner, planned):
    colliding = dataclasses.replace(
        planned, collision=dataclasses.replace(planned.collision, collision_free=False)
    )
    with pytest.raises(PlanningError, match="collides"):
        build_transport_diagram(scenario, colliding, "dmp_v")


def test_mode_must_match_the_plan(scenario, planned):
    with pytest.raises(PlanningError, match="bitrrt"):
        build_transport_diagram(scenario, planned, "bitrrt_v")
    with pytest.raises(CowliftError, match="unknown mode"):
        parse_mode("fast")


def test_sigma_gate_holds_at_once_and_restarts_slew_limited():
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from cowlift_drake.systems.sigma_gate import SigmaGate

    builder = DiagramBuilder()
    gate = builder.AddSystem(SigmaGate(0.004, rate_per_s=2.5))
    sigma = builder.AddSystem(ConstantVectorSource([1.0]))
    fault = builder.AddSystem(ConstantVectorSource([0.0]))
    builder.Connect(sigma.get_output_port(), gate.GetInputPort("sigma"))
    builder.Connect(fault.get_output_port(), gate.GetInputPort("fault"))
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    out = gate.GetOutputPort("sigma")
    gate_ctx = gate.GetMyContextFromRoot(ctx)
    sim.AdvanceTo(0.2)  # ramping: 2.5 /s × 0.2 s
    assert out.Eval(gate_ctx)[0] == pytest.approx(0.5, abs=0.011)
    sim.AdvanceTo(1.0)
    assert out.Eval(gate_ctx)[0] == pytest.approx(1.0)
    fault.get_mutable_source_value(fault.GetMyMutableContextFromRoot(ctx)).SetFromVector([1.0])
    sim.AdvanceTo(1.01)
    assert out.Eval(gate_ctx)[0] == 0.0
    fault.get_mutable_source_value(fault.GetMyMutableContextFromRoot(ctx)).SetFromVector([0.0])
    sim.AdvanceTo(1.11)
    assert 0.0 < out.Eval(gate_ctx)[0] <= 0.26


def test_logged_tcp_position_is_the_station_tcp_pose(scenario, planned, run_scaled):
    # The log computes the TCP column from the logged q by forward kinematics; it must equal
    # what the station's tcp.pose port reports for that q.
    loop = build_transport_diagram(scenario, planned, "dmp_v")
    context = loop.diagram.CreateDefaultContext()
    plant = loop.station.GetSubsystemByName("plant")
    robot = plant.GetModelInstanceByName(scenario.robot_model_instance)
    pc = plant.GetMyMutableContextFromRoot(context)
    log = run_scaled.log
    q = _q(log)
    for k in np.linspace(0, len(q) - 1, 7).astype(int):
        plant.SetPositions(pc, robot, q[k])   # (the default scenario's lip is a free body)
        X = loop.station.GetOutputPort("tcp.pose").Eval(
            loop.station.GetMyContextFromRoot(context))
        np.testing.assert_allclose(
            [log["tcp_x_m"][k], log["tcp_y_m"][k], log["tcp_z_m"][k]], X.translation(),
            atol=1e-12)
    # One row per log period from t = 0 to the end of the run.
    np.testing.assert_allclose(np.diff(log["t_s"]), scenario.simulation.log_period_s,
                               atol=1e-9)
    assert log["t_s"][0] == 0.0


def test_logged_tcp_speed_and_force_are_the_station_and_compensation_outputs(scenario, planned):
    # The log computes the TCP speed afterwards from the logged q and q̇, and logs the force part
    # of the compensated wrench: both must equal what the station's tcp.velocity and the
    # compensation's force_world report at that sample.
    from pydrake.systems.analysis import Simulator

    from cowlift_drake.station.simulated import set_initial_configuration

    loop = build_transport_diagram(scenario, planned, "dmp_v")
    context = loop.diagram.CreateDefaultContext()
    set_initial_configuration(loop.station, context, planned.timed.trajectory.value(0).ravel())
    sim = Simulator(loop.diagram, context)
    sim.Initialize()
    sim.AdvanceTo(2.0)          # stops after the log's sample at t = 2.0, before the next update
    log = loop.logger.table(context)
    assert log["t_s"][-1] == pytest.approx(2.0)
    V = loop.station.GetOutputPort("tcp.velocity").Eval(loop.station.GetMyContextFromRoot(context))
    assert log["tcp_speed_m_s"][-1] == pytest.approx(float(np.linalg.norm(V[3:])), abs=1e-12)
    assert log["tcp_speed_m_s"][-1] > 0.02          # the robot is moving at t = 2 s
    comp = loop.diagram.GetSubsystemByName("wrench_compensation")
    f = comp.GetOutputPort("force_world").Eval(comp.GetMyContextFromRoot(context))
    np.testing.assert_allclose([log["f_x_N"][-1], log["f_y_N"][-1], log["f_z_N"][-1]], f,
                               atol=1e-12)


def test_velocity_scaling_runs_at_the_scaling_period(scenario, planned):
    loop = build_transport_diagram(scenario, planned, "dmp_v")
    assert loop.sigmoid.period_s == scenario.simulation.scaling_period_s == pytest.approx(0.01)
    assert loop.source.period_s == scenario.simulation.controller_period_s
    faster = dataclasses.replace(
        scenario, simulation=dataclasses.replace(scenario.simulation, scaling_period_s=0.004))
    assert build_transport_diagram(faster, planned, "dmp_v").sigmoid.period_s == 0.004


def test_an_injected_nan_reading_holds_the_robot_and_it_recovers(scenario, planned):
    """The station's sensor-fault hook: a NaN FT reading from 1.5 s to 1.8 s sets the sigmoid's
    fault and σ = 0 at once; σ restarts after ``fault_hold_s`` of valid readings and the transport
    goes on; the protective stop does not trip."""
    from cowlift_drake.systems.ft_sensor import SensorFault

    run = run_transport(_short(scenario, 4.0), planned, "dmp_v",
                        ft_model=[SensorFault("nan", 1.5, 0.3)])
    log = run.log
    t, sigma, fault = log["t_s"], log["sigma"], log["fault"]
    hold = scenario.velocity_scaling.fault_hold_s
    assert np.all(fault[t < 1.49] == 0) and sigma[(t > 1.0) & (t < 1.49)].min() > 0.2
    during = (t >= 1.52) & (t <= 1.8 + hold - 0.02)
    assert np.all(fault[during] == 1) and np.all(sigma[during] == 0.0)
    s_hold = log["s_s"][during]
    assert s_hold.max() - s_hold.min() < 1e-9               # the path parameter stands still
    after = t >= 1.8 + hold + 0.5
    assert np.all(fault[after] == 0) and sigma[after].max() > 0.2
    assert log["s_s"][-1] > s_hold.max() + 0.05               # and moves on after the fault
    assert run.summary["faults"] == 1 and run.protective_stop is None
