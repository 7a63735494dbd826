"""The numpy TOPP-RA: closed-form cases, agreement with Drake's Toppra, refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cowlift_drake.errors import PlanningError
from cowlift_drake.planning.timing import speed_limits_from_plant, time_path
from cowlift_drake.planning.topp import solve_toppra, time_scaling_from_x
from cowlift_drake.workcell import build_workcell_model
from tests.planning.test_timing import VIAS, dmp_like_path


def straight_line(length: float, v: float, a: float, n: int, interpolation: bool):
    """q(s) = s on [0, length]: q' = 1, q'' = 0, |q̇| ≤ v, |q̈| ≤ a."""
    grid = np.linspace(0.0, length, n)
    x = solve_toppra(grid, np.full(n, v * v), np.ones((n, 1)), np.zeros((n, 1)), np.array([a]),
                     interpolation=interpolation)
    return grid, x, time_scaling_from_x(grid, x)


@pytest.mark.parametrize("interpolation", [True, False])
def test_straight_line_is_bang_coast_bang(interpolation):
    # Long enough to reach v: T = L/v + v/a; too short: T = 2 √(L/a), peak speed √(L a).
    grid, x, s_of_t = straight_line(2.0, 0.5, 1.0, 2001, interpolation)
    assert s_of_t.end_time() == pytest.approx(2.0 / 0.5 + 0.5 / 1.0, rel=1e-3)
    assert np.sqrt(x).max() == pytest.approx(0.5, rel=1e-9)
    assert x[0] == 0.0 and x[-1] == 0.0
    # Reachability exactly: ṡ² = 2 a s while accelerating.
    early = grid < 0.1
    np.testing.assert_allclose(x[early], 2.0 * 1.0 * grid[early], rtol=1e-9, atol=1e-12)
    _, x_short, short = straight_line(0.1, 0.5, 1.0, 1001, interpolation)
    assert short.end_time() == pytest.approx(2.0 * math.sqrt(0.1 / 1.0), rel=1e-3)
    assert np.sqrt(x_short).max() == pytest.approx(math.sqrt(0.1), rel=2e-3)
    # s(t) ends on the path's end and is monotone.
    t = np.linspace(0.0, short.end_time(), 500)
    s = np.asarray(short.vector_values(t))[0]
    assert s[-1] == pytest.approx(0.1, abs=1e-12) and np.all(np.diff(s) >= -1e-15)


def test_agrees_with_drake_toppra_on_the_same_grid():
    model = build_workcell_model()
    limits = speed_limits_from_plant(model.plant, model.robot)
    context = model.plant.CreateDefaultContext()
    for path in (dmp_like_path(), VIAS):
        ours = time_path(model.plant, context, model.tcp_frame, path, limits)
        drake = time_path(model.plant, context, model.tcp_frame, path, limits, backend="drake")
        print(f"T numpy {ours.duration_s:.4f} s, Drake {drake.duration_s:.4f} s")
        # Same algorithm and constraints; Drake leaves out the last grid point's acceleration
        # rows on the last interval, so ours may be marginally slower, never faster.
        assert ours.duration_s == pytest.approx(drake.duration_s, rel=5e-3)
        assert ours.duration_s >= drake.duration_s * (1.0 - 1e-6)
        assert ours.report.n_grid_points == drake.report.n_grid_points
        assert ours.report.max_tcp_speed_m_s <= limits.tcp_speed_m_s


def test_velocity_bounds_and_stops():
    # A zero velocity bound in the middle: the path must stop there, which is refused.
    grid = np.linspace(0.0, 1.0, 11)
    x_max = np.full(11, 1.0)
    x_max[5] = 0.0
    x = solve_toppra(grid, x_max, np.ones((11, 1)), np.zeros((11, 1)), np.array([1.0]))
    assert x[5] == 0.0 and np.all(x <= x_max)
    with pytest.raises(PlanningError, match="must stop"):
        time_scaling_from_x(grid, np.zeros(11))


def test_malformed_inputs_are_refused():
    ones = np.ones((3, 1))
    with pytest.raises(PlanningError, match="increasing"):
        solve_toppra(np.array([0.0, 0.0, 1.0]), np.ones(3), ones, 0 * ones, np.array([1.0]))
    with pytest.raises(PlanningError, match="positive and finite"):
        solve_toppra(np.linspace(0, 1, 3), np.ones(3), ones, 0 * ones, np.array([0.0]))
    with pytest.raises(PlanningError, match="not finite"):
        solve_toppra(np.linspace(0, 1, 3), np.ones(3), ones * np.nan, 0 * ones, np.array([1.0]))
    with pytest.raises(PlanningError, match="velocity bounds"):
        solve_toppra(np.linspace(0, 1, 3), -np.ones(3), ones, 0 * ones, np.array([1.0]))
    with pytest.raises(PlanningError, match="backend"):
        model = build_workcell_model()
        time_path(model.plant, model.plant.CreateDefaultContext(), model.tcp_frame, VIAS,
                  speed_limits_from_plant(model.plant, model.robot), backend="scipy")


def test_an_unbounded_speed_is_refused():
    # No velocity bound and a path with q' = 0 somewhere: the acceleration rows vanish there.
    grid = np.linspace(0.0, 1.0, 5)
    alpha = np.array([[1.0], [0.0], [0.0], [0.0], [1.0]])
    with pytest.raises(PlanningError, match="nothing bounds the speed"):
        solve_toppra(grid, np.full(5, np.inf), alpha, np.zeros((5, 1)), np.array([1.0]),
                     interpolation=False)
