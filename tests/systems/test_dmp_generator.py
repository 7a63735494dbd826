"""DmpGenerator: the path output (cached), start/goal from parameters or ports, online rollout."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from cowlift_drake.dmp.demo import minimum_jerk_demo
from cowlift_drake.dmp.primitive import Dmp
from cowlift_drake.errors import DmpError
from cowlift_drake.systems.dmp_generator import DmpGenerator, generate_path


@pytest.fixture(scope="module")
def dmp():
    demo = minimum_jerk_demo([0.0, 0.2, -0.3, 0.0, 1.0, 0.5], [1.0, -0.3, 0.4, 0.01, 0.6, -0.5],
                             bump_rad=[0.3, 0.2, 0.0, 0.3, 0.0, 0.1], n_samples=500)
    return Dmp.fit(demo.t_s, demo.q, n_basis=30)


def test_path_reaches_goal_and_starts_at_start(dmp):
    start = dmp.y0 + 0.1
    goal = dmp.goal - 0.2
    path = generate_path(dmp, start, goal)
    assert np.allclose(path[0], start)
    assert np.array_equal(path[-1], goal)
    # The step onto g is below the tolerance: no kink at the end.
    assert np.max(np.abs(path[-1] - path[-2])) < 5e-3


def test_path_output_from_parameters_is_cached(dmp):
    gen = DmpGenerator(dmp, dmp.y0, dmp.goal + 0.1)
    calls = []
    original = gen.compute_path
    gen.compute_path = lambda s, g: calls.append(1) or original(s, g)
    ctx = gen.CreateDefaultContext()
    p1 = gen.GetOutputPort("path").Eval(ctx)
    ctx.SetTime(3.0)
    p2 = gen.GetOutputPort("path").Eval(ctx)
    assert len(calls) == 1 and p1 is p2
    assert np.allclose(p1[-1], dmp.goal + 0.1)
    gen.set_start_goal(ctx, dmp.y0, dmp.goal - 0.1)
    p3 = gen.GetOutputPort("path").Eval(ctx)
    assert len(calls) == 2 and np.allclose(p3[-1], dmp.goal - 0.1)


def test_input_ports_override_parameters(dmp):
    builder = DiagramBuilder()
    gen = builder.AddSystem(DmpGenerator(dmp))
    goal = dmp.goal + 0.05
    src = builder.AddSystem(ConstantVectorSource(goal))
    builder.Connect(src.get_output_port(), gen.GetInputPort("goal"))
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    path = gen.GetOutputPort("path").Eval(gen.GetMyContextFromRoot(ctx))
    assert np.array_equal(path[-1], goal)
    assert np.allclose(path[0], dmp.y0)


def test_online_rollout_matches_batch_rollout(dmp):
    period = 0.004
    gen = DmpGenerator(dmp, online=True, period_s=period)
    sim = Simulator(gen)
    sim.Initialize()
    t_end = 2.0
    sim.AdvanceTo(t_end)
    ctx = sim.get_context()
    y_online = gen.GetOutputPort("position").Eval(ctx)
    # Updates at t = 0, Δt, …, t_end − Δt have taken effect: the state is y(t_end).
    t = np.arange(round(t_end / period) + 1) * period
    y_batch = np.asarray(dmp.rollout(t).y)[-1]
    assert np.max(np.abs(y_online - y_batch)) < 1e-6


def test_bad_parameters_are_refused(dmp):
    with pytest.raises(DmpError, match="path_dt_s"):
        DmpGenerator(dmp, path_dt_s=0.0)
    with pytest.raises(DmpError, match="goal"):
        DmpGenerator(dmp, goal=np.full(dmp.n_joints + 1, 0.1))
