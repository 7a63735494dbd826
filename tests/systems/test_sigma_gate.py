"""The jerk-limited hold of the hardware loop (SigmaGate with hold_rates): the commanded joint
stream of a hold and of its restart stays within the robot's joint acceleration and jerk limits
(finite differences of the commands, one per controller period), while the immediate hold of
before does not."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from cowlift_drake.execution import make_protective_stop
from cowlift_drake.paths import DEFAULT_SCENARIO
from cowlift_drake.planning.transport import TransportPlanner
from cowlift_drake.scenario import load_scenario
from cowlift_drake.systems.scaled_trajectory import ScaledTrajectorySource
from cowlift_drake.systems.sigma_gate import SigmaGate, hold_rates
from cowlift_drake.workcell import build_workcell_model

PERIOD = 0.004


@pytest.fixture(scope="module")
def setup():
    scenario = load_scenario(DEFAULT_SCENARIO)
    planned = TransportPlanner(scenario).plan(0, "dmp")
    model = build_workcell_model(scenario.directives)
    plant = model.plant
    robot = plant.GetModelInstanceByName(scenario.robot_model_instance)
    accel = make_protective_stop(scenario, plant, robot, hardware=True).accel_limit_rad_s2
    return scenario, planned.timed.trajectory, accel, scenario.safety.stop_jerk_rad_s3


def _commands(traj, gate, fault_at_s, fault_for_s, end_s):
    """The commanded joint positions, one per period, with σ_in = 1 and a fault window."""
    builder = DiagramBuilder()
    gate = builder.AddSystem(gate)
    sigma = builder.AddSystem(ConstantVectorSource([1.0]))
    fault = builder.AddSystem(ConstantVectorSource([0.0]))
    source = builder.AddSystem(ScaledTrajectorySource(traj, period_s=PERIOD))
    builder.Connect(sigma.get_output_port(), gate.GetInputPort("sigma"))
    builder.Connect(fault.get_output_port(), gate.GetInputPort("fault"))
    builder.Connect(gate.GetOutputPort("sigma"), source.GetInputPort("sigma"))
    sim = Simulator(builder.Build())
    ctx = sim.get_mutable_context()
    fault_ctx = fault.GetMyMutableContextFromRoot(ctx)
    src_ctx = source.GetMyContextFromRoot(ctx)
    q = []
    for k in range(round(end_s / PERIOD)):
        t = k * PERIOD
        held = fault_at_s <= t < fault_at_s + fault_for_s
        fault.get_mutable_source_value(fault_ctx).SetFromVector([1.0 if held else 0.0])
        sim.AdvanceTo(t + 0.5 * PERIOD)   # the update at t has run
        q.append(source.GetOutputPort("position").Eval(src_ctx).copy())
    return np.array(q)


def _peaks(q, start_s, end_s):
    """Largest |q̈_i| and |q‴_i| (finite differences) between two times."""
    a = np.diff(q, n=2, axis=0) / PERIOD ** 2
    j = np.diff(q, n=3, axis=0) / PERIOD ** 3
    k0, k1 = int(start_s / PERIOD), int(end_s / PERIOD)
    return np.max(np.abs(a[k0:k1]), axis=0), float(np.max(np.abs(j[k0:k1])))


def test_a_hold_and_its_restart_stay_within_the_acceleration_and_jerk_limits(setup):
    scenario, traj, accel, jerk = setup
    rate, q_rate = hold_rates(traj, accel, jerk, scenario.velocity_scaling.sigma_max)
    assert 0 < rate < np.inf and 0 < q_rate < np.inf
    # Fault at 3 s (σ = 1 by then), held 1 s, restarted, 1.5 s more.
    gate = SigmaGate(PERIOD, 2.5, hold_rate_per_s=rate, hold_accel_per_s2=q_rate)
    q = _commands(traj, gate, 3.0, 1.0, 5.5)
    a_hold, j_hold = _peaks(q, 2.9, 5.5)
    assert np.all(a_hold <= accel * (1 + 1e-6)), (a_hold, accel)
    assert j_hold <= jerk * (1 + 1e-6), j_hold
    # The robot did stop during the hold (the check is not empty) and moved again after it.
    v = np.diff(q, axis=0) / PERIOD
    k_rest = int(3.9 / PERIOD)
    assert np.max(np.abs(v[k_rest])) < 1e-9
    assert np.max(np.abs(v[int(3.2 / PERIOD)])) > 0.01
    assert np.max(np.abs(v[int(5.4 / PERIOD)])) > 0.05
    # The stop takes what the bounds imply (about 1/R + R/Q), not one period.
    moving = np.max(np.abs(v[int(3.0 / PERIOD):k_rest]), axis=1) > 1e-9
    stop_s = np.count_nonzero(moving) * PERIOD
    assert 0.5 / rate < stop_s < 2.0 / rate + 2 * rate / q_rate, stop_s


def test_the_immediate_hold_exceeds_them(setup):
    _, traj, accel, jerk = setup
    q = _commands(traj, SigmaGate(PERIOD, 2.5), 3.0, 1.0, 4.5)
    a_hold, j_hold = _peaks(q, 2.9, 4.5)
    assert np.any(a_hold > accel) or j_hold > jerk
    assert j_hold > 10 * jerk
