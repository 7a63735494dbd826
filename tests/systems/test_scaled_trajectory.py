"""ScaledTrajectorySource: s(k+1) = s(k) + σ(k) Δt, τ(s), τ'(s) σ, end hold, limits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource
from pydrake.trajectories import PathParameterizedTrajectory, PiecewisePolynomial

from cowlift_drake.errors import CowliftError, LimitViolationError
from cowlift_drake.systems import ScaledTrajectorySource
from cowlift_drake.systems._path_util import TrajectoryError
from tests.systems.helpers import FAST, SLOW, joint_trajectory, out

PERIOD = 0.004


def constant_sigma_diagram(trajectory, sigma: float, **kwargs):
    builder = DiagramBuilder()
    src = builder.AddSystem(ScaledTrajectorySource(trajectory, PERIOD, **kwargs))
    sig = builder.AddSystem(ConstantVectorSource([sigma]))
    builder.Connect(sig.get_output_port(), src.GetInputPort("sigma"))
    return builder.Build(), src


def test_nominal_sigma_reaches_done_at_planned_duration():
    traj = joint_trajectory(duration_s=2.0)
    diagram, src = constant_sigma_diagram(traj, 1.0)
    sim = Simulator(diagram)
    root = sim.get_mutable_context()
    sim.Initialize()
    done_at = None
    for k in range(int(3.0 / PERIOD)):
        # Sample mid-period (no ambiguity with event times): updates at 0, Δt, ..., kΔt are done.
        t = (k + 0.5) * PERIOD
        sim.AdvanceTo(t)
        if done_at is None and out(src, "done", root)[0] == 1.0:
            done_at = t
        if done_at is None:
            # Before the end, the output follows the plan exactly at σ = 1.
            s = out(src, "s", root)[0]
            assert s == pytest.approx((k + 1) * PERIOD, abs=1e-9)
            np.testing.assert_allclose(out(src, "position", root), traj.value(s)[:, 0], atol=1e-12)
            np.testing.assert_allclose(
                out(src, "velocity", root), traj.EvalDerivative(s, 1)[:, 0], atol=1e-12
            )
    assert done_at is not None
    assert abs(done_at - traj.end_time()) <= PERIOD + 1e-9
    # Held at the last point with zero velocity.
    np.testing.assert_allclose(out(src, "position", root), traj.value(2.0)[:, 0], atol=1e-12)
    np.testing.assert_array_equal(out(src, "velocity", root), np.zeros(6))
    assert out(src, "progress", root)[0] == pytest.approx(1.0)
    assert out(src, "s", root)[0] == pytest.approx(2.0)


@SLOW
@given(
    sigmas=st.lists(
        st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(0.0, 1.0)),
        min_size=1, max_size=30,
    )
)
def test_s_advances_by_clamped_sigma_dt_each_step(sigmas):
    traj = joint_trajectory(duration_s=0.08)   # 20 periods: some runs hit the end
    src = ScaledTrajectorySource(traj, PERIOD)
    sim = Simulator(src)
    ctx = sim.get_mutable_context()
    port = src.GetInputPort("sigma")
    expected = 0.0
    for k, sigma in enumerate(sigmas):
        port.FixValue(ctx, [sigma])
        sim.AdvanceTo((k + 0.5) * PERIOD)   # the update at t = kΔt used this σ
        applied = 0.0 if not math.isfinite(sigma) else min(max(sigma, 0.0), 1.0)
        expected = min(expected + applied * PERIOD, traj.end_time())
        s = src.GetOutputPort("s").Eval(ctx)[0]
        assert s == pytest.approx(expected, abs=1e-12)
        v = src.GetOutputPort("velocity").Eval(ctx)
        if s < traj.end_time() - 1e-9:
            np.testing.assert_allclose(v, traj.EvalDerivative(s, 1)[:, 0] * applied, atol=1e-12)
        else:
            np.testing.assert_array_equal(v, np.zeros(6))
        assert 0.0 <= src.GetOutputPort("progress").Eval(ctx)[0] <= 1.0


@FAST
@given(s=st.floats(-1.0, 3.0), sigma=st.floats(allow_nan=True, allow_infinity=True))
def test_step_pure_function_clamps(s, sigma):
    src = ScaledTrajectorySource(joint_trajectory(2.0), PERIOD, sigma_max=0.8)
    s_next, applied = src.step(s, sigma)
    assert 0.0 <= applied <= 0.8
    assert 0.0 <= s_next <= 2.0
    if math.isfinite(sigma) and 0.0 <= s <= 2.0:
        assert s_next == pytest.approx(min(s + min(max(sigma, 0), 0.8) * PERIOD, 2.0), abs=1e-15)


def test_half_speed_takes_twice_as_long_and_velocity_is_scaled():
    traj = joint_trajectory(duration_s=1.0)
    diagram, src = constant_sigma_diagram(traj, 0.5)
    sim = Simulator(diagram)
    root = sim.get_mutable_context()
    sim.AdvanceTo(1.0)
    s = out(src, "s", root)[0]
    assert s == pytest.approx(0.5, abs=1e-9)
    np.testing.assert_allclose(out(src, "velocity", root), 0.5 * traj.EvalDerivative(s, 1)[:, 0])
    assert out(src, "done", root)[0] == 0.0
    sim.AdvanceTo(2.0)
    assert out(src, "done", root)[0] == 1.0
    state = out(src, "state", root)
    np.testing.assert_allclose(state[:6], traj.value(1.0)[:, 0])
    np.testing.assert_array_equal(state[6:], np.zeros(6))


def test_sigma_input_from_a_trajectory_source_and_velocity_matches_position_steps():
    traj = joint_trajectory(duration_s=2.0)
    sigma_of_t = PiecewisePolynomial.FirstOrderHold([0.0, 2.0], [[1.0, 0.2]])
    builder = DiagramBuilder()
    src = builder.AddSystem(ScaledTrajectorySource(traj, PERIOD))
    sig = builder.AddSystem(TrajectorySource(sigma_of_t))
    builder.Connect(sig.get_output_port(), src.GetInputPort("sigma"))
    sim = Simulator(builder.Build())
    root = sim.get_mutable_context()
    sim.AdvanceTo(1.0 - 0.5 * PERIOD)
    q0, s0 = out(src, "position", root), out(src, "s", root)[0]
    sim.AdvanceTo(1.0 + 0.5 * PERIOD)
    q1, s1, v1 = out(src, "position", root), out(src, "s", root)[0], out(src, "velocity", root)
    # The step taken at t = 1.0 used σ(1.0) = 0.6.
    assert s1 - s0 == pytest.approx(0.6 * PERIOD, abs=1e-12)
    # velocity = τ'(s) σ, and it agrees with the position change over the step.
    np.testing.assert_allclose(v1, 0.6 * traj.EvalDerivative(s1, 1)[:, 0], atol=1e-12)
    mid = traj.EvalDerivative(0.5 * (s0 + s1), 1)[:, 0]
    np.testing.assert_allclose((q1 - q0) / PERIOD, 0.6 * mid, rtol=1e-5, atol=1e-9)


def test_tangent_defined_at_rest_start_and_end():
    traj = joint_trajectory(duration_s=2.0)
    assert np.allclose(traj.EvalDerivative(0.0, 1), 0.0)   # rest-to-rest: τ'(0) = 0
    tcp_path = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
        [0.0, 1.0, 2.0], np.array([[0.0, 0.5, 1.0], [0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]),
        np.zeros(3), np.zeros(3),
    )
    diagram, src = constant_sigma_diagram(traj, 1.0, tcp_path=tcp_path)
    sim = Simulator(diagram)
    root = sim.get_mutable_context()
    t0 = out(src, "tangent", root)
    chord = traj.value(0.01)[:, 0] - traj.value(0.0)[:, 0]
    assert np.linalg.norm(t0) == pytest.approx(1.0)
    assert t0 @ chord / np.linalg.norm(chord) > 0.999
    np.testing.assert_allclose(out(src, "tcp_tangent", root), [1.0, 0.0, 0.0], atol=1e-9)
    sim.AdvanceTo(2.5)
    np.testing.assert_allclose(out(src, "tcp_tangent", root), [1.0, 0.0, 0.0], atol=1e-9)
    assert np.linalg.norm(out(src, "tangent", root)) == pytest.approx(1.0)


def test_set_s_resumes_midway():
    traj = joint_trajectory(duration_s=2.0)
    diagram, src = constant_sigma_diagram(traj, 1.0)
    sim = Simulator(diagram)
    root = sim.get_mutable_context()
    src.set_s(root, 1.5)
    sim.AdvanceTo(0.2)
    assert out(src, "s", root)[0] == pytest.approx(1.7, abs=1e-9)
    src.set_s(root, 5.0)
    assert out(src, "s", root)[0] == 2.0


def test_works_with_path_parameterized_trajectory():
    path = joint_trajectory(duration_s=1.0)
    time_scaling = PiecewisePolynomial.FirstOrderHold([0.0, 3.0], [[0.0, 1.0]])
    traj = PathParameterizedTrajectory(path, time_scaling)
    diagram, src = constant_sigma_diagram(traj, 1.0)
    sim = Simulator(diagram)
    root = sim.get_mutable_context()
    sim.AdvanceTo(1.5)
    np.testing.assert_allclose(out(src, "position", root), path.value(0.5)[:, 0], atol=1e-12)
    np.testing.assert_allclose(
        out(src, "velocity", root), path.EvalDerivative(0.5, 1)[:, 0] / 3.0, atol=1e-12
    )
    assert src.duration_s == pytest.approx(3.0)


def test_faster_than_nominal_needs_flag_and_limits():
    traj = joint_trajectory(duration_s=2.0)
    with pytest.raises(CowliftError, match="allow_faster"):
        ScaledTrajectorySource(traj, sigma_max=1.2)
    with pytest.raises(CowliftError, match="velocity_limits"):
        ScaledTrajectorySource(traj, sigma_max=1.2, allow_faster=True)
    peak = np.max(
        np.abs(np.column_stack([traj.EvalDerivative(t, 1) for t in np.linspace(0, 2, 2001)])),
        axis=1,
    )
    ok = ScaledTrajectorySource(traj, sigma_max=1.2, allow_faster=True,
                                velocity_limits=1.25 * peak)
    assert ok.sigma_max == 1.2
    with pytest.raises(LimitViolationError, match="row"):
        ScaledTrajectorySource(traj, sigma_max=1.2, allow_faster=True,
                               velocity_limits=1.1 * peak)


def test_bad_arguments_are_refused():
    traj = joint_trajectory(duration_s=2.0)
    with pytest.raises(CowliftError, match="period_s"):
        ScaledTrajectorySource(traj, period_s=0.0)
    with pytest.raises(CowliftError, match="sigma_max"):
        ScaledTrajectorySource(traj, sigma_max=-1.0)
    with pytest.raises(TrajectoryError, match="column-vector"):
        ScaledTrajectorySource(PiecewisePolynomial(np.eye(2)))
    with pytest.raises(TrajectoryError, match="Trajectory"):
        ScaledTrajectorySource(np.zeros(6))
    short_tcp = PiecewisePolynomial.FirstOrderHold([0.0, 1.0], np.zeros((3, 2)))
    with pytest.raises(CowliftError, match="time axis"):
        ScaledTrajectorySource(traj, tcp_path=short_tcp)
    with pytest.raises(TrajectoryError, match="3 rows"):
        ScaledTrajectorySource(traj, tcp_path=traj)


def test_done_time_is_recorded_once_when_s_reaches_the_end():
    traj = PiecewisePolynomial.FirstOrderHold([0.0, 0.1], np.array([[0.0, 1.0]]))
    src = ScaledTrajectorySource(traj, period_s=0.004)
    builder = DiagramBuilder()
    builder.AddSystem(src)
    one = builder.AddSystem(ConstantVectorSource([1.0]))
    builder.Connect(one.get_output_port(), src.GetInputPort("sigma"))
    sim = Simulator(builder.Build())
    root = sim.get_mutable_context()
    sim.AdvanceTo(0.05)
    assert src.done_time_s(root) is None
    sim.AdvanceTo(0.3)
    # σ ≡ 1: s = t, so the end (T = 0.1 s) is reached at the end of the 25th period.
    assert src.done_time_s(root) == pytest.approx(0.1, abs=1e-9)
    src.set_s(root, 0.0)
    assert src.done_time_s(root) is None
