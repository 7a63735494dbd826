"""OMPL problem setup over Drake's collision checker, post-processing and the planning entry points."""

from __future__ import annotations

import itertools
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from cowlift_drake.errors import CollisionError, PlanningError
from cowlift_drake.planning.bitrrt import PlannerParameterError
from cowlift_drake.planning.ompl_setup import (
    BiTRRTConfig,
    InvalidQueryError,
    NoPathFoundError,
    clearance_objective,
    interpolate_path,
    make_problem,
    plan_bitrrt,
    plan_rrtconnect,
    verify_path,
)
from tests.planning.narrow_passage import narrow_passage_checker

DATA = Path(__file__).resolve().parents[1] / "data"
REPO = Path(__file__).resolve().parents[2]
Q_A = np.array([-0.6, -0.5, -0.4])
Q_B = np.array([0.6, 0.8, 0.7])


@pytest.fixture(scope="module")
def checker():
    return narrow_passage_checker()


def test_problem_uses_model_limits_and_drake_checks(checker):
    problem = make_problem(checker)
    assert problem.si.getStateDimension() == 3
    np.testing.assert_array_equal(problem.lower, [-1.0, -1.0, -1.0])
    np.testing.assert_array_equal(problem.upper, [1.0, 1.0, 1.0])
    rng = np.random.default_rng(0)
    qs = rng.uniform(-1, 1, size=(200, 3))
    agree_state = agree_motion = 0
    for q1, q2 in itertools.pairwise(qs):
        s1, s2 = problem.state(q1), problem.state(q2)
        # Through OMPL's C++ SpaceInformation, which calls back into the Python validators.
        agree_state += problem.si.isValid(s1) == checker.CheckConfigCollisionFree(q1)
        agree_motion += problem.si.checkMotion(s1, s2) == checker.CheckEdgeCollisionFree(q1, q2)
    assert agree_state == agree_motion == 199
    assert problem.validity.n_checks >= 199
    assert problem.motion.n_checks >= 199
    # Out of the bounds is invalid even where nothing collides.
    assert not problem.validity.is_valid_array(np.array([0.5, 0.5, 1.01]))


def test_custom_limits_are_validated(checker):
    with pytest.raises(InvalidQueryError, match="joint 1"):
        make_problem(checker, [-1, 0.5, -1], [1, 0.5, 1])
    with pytest.raises(InvalidQueryError, match="shape"):
        make_problem(checker, [-1, -1], [1, 1])
    with pytest.raises(InvalidQueryError, match="finite"):
        make_problem(checker, [-1, -np.inf, -1], [1, 1, 1])


def test_start_outside_limits_names_the_joint(checker):
    with pytest.raises(InvalidQueryError, match=r"q_start\[2\] = 1\.5 is outside"):
        plan_bitrrt(checker, [0.5, 0.5, 1.5], Q_B)


def test_goal_in_collision_names_the_colliding_bodies(checker):
    with pytest.raises(InvalidQueryError, match="q_goal") as info:
        plan_bitrrt(checker, Q_A, [0.0, -0.6, -0.6])
    message = str(info.value)
    assert "xyz_sphere::ball" in message
    assert "window_wall::wall" in message
    assert isinstance(info.value, PlanningError)


def test_malformed_query_is_rejected(checker):
    with pytest.raises(InvalidQueryError, match="shape"):
        plan_bitrrt(checker, [0.0, 0.0], Q_B)
    with pytest.raises(InvalidQueryError, match="finite"):
        plan_rrtconnect(checker, [0.0, np.nan, 0.0], Q_B)


def test_unreachable_goal_is_a_clear_error_within_the_time_limit(checker):
    # With z capped below the window the far side cannot be reached.
    config = BiTRRTConfig(seed=1, time_limit_s=0.3)
    for plan in (plan_bitrrt, plan_rrtconnect):
        with pytest.raises(NoPathFoundError, match=r"no path .* within time_limit_s = 0\.3 s"):
            plan(checker, [-0.6, -0.5, -0.4], [0.6, 0.8, -0.4], upper=[1, 1, 0], config=config)


def test_interpolation_keeps_waypoints_and_bounds_the_step():
    w = np.array([[0.0, 0.0], [0.1, -0.05], [0.1, -0.05 + 1e-9], [0.5, 0.3]])
    dense = interpolate_path(w, 0.02)
    assert np.max(np.abs(np.diff(dense, axis=0))) <= 0.02 + 1e-15
    for q in w:
        assert np.any(np.all(dense == q, axis=1))
    assert np.array_equal(dense[0], w[0]) and np.array_equal(dense[-1], w[-1])
    with pytest.raises(PlannerParameterError):
        interpolate_path(w, 0.0)


def test_verify_path_refuses_a_path_through_the_wall(checker):
    through = interpolate_path(np.array([[-0.5, -0.5, -0.5], [0.5, -0.5, -0.5]]), 0.02)
    with pytest.raises(CollisionError, match="segment"):
        verify_path(checker, through)
    verify_path(checker, interpolate_path(np.array([Q_A, [-0.6, 0.5, 0.5]]), 0.02))


def test_rrtconnect_uses_the_same_checkers_and_pipeline(checker):
    result = plan_rrtconnect(checker, Q_A, Q_B, config=BiTRRTConfig(seed=2, time_limit_s=20))
    assert result.planner == "RRTConnect"
    assert np.array_equal(result.path[0], Q_A) and np.array_equal(result.path[-1], Q_B)
    assert all(
        checker.CheckEdgeCollisionFree(a, b)
        for a, b in zip(result.path[:-1], result.path[1:], strict=True)
    )
    assert result.n_nodes >= 2
    assert result.simplified_length <= result.raw_length + 1e-9


def test_simplification_shortens_and_can_be_disabled(checker):
    simplified = plan_bitrrt(checker, Q_A, Q_B, config=BiTRRTConfig(seed=4, time_limit_s=20))
    raw = plan_bitrrt(
        checker, Q_A, Q_B, config=BiTRRTConfig(seed=4, time_limit_s=20, simplify=False)
    )
    np.testing.assert_array_equal(raw.waypoints, raw.raw_path)
    np.testing.assert_array_equal(raw.raw_path, simplified.raw_path)
    assert simplified.simplified_length < raw.simplified_length
    assert simplified.simplify_time_s > 0.0 and raw.simplify_time_s == 0.0


def test_clearance_objective_grows_near_obstacles(checker):
    cost = clearance_objective(checker, influence_distance_m=0.2, min_clearance_m=0.01)
    far = cost.fn(np.array([-0.8, -0.5, -0.5]))  # 0.75 m of free space to the wall
    near = cost.fn(np.array([-0.12, -0.5, -0.5]))  # 0.02 m from the wall face (x = -0.05)
    assert far == pytest.approx(1 / 0.2)
    assert near == pytest.approx(1 / 0.02, rel=1e-3)
    with pytest.raises(PlannerParameterError):
        clearance_objective(checker, influence_distance_m=0.01, min_clearance_m=0.02)


def test_bitrrt_with_clearance_objective_plans(checker):
    cost = clearance_objective(checker)
    result = plan_bitrrt(
        checker, Q_A, [-0.6, 0.6, 0.6], config=BiTRRTConfig(seed=3, time_limit_s=10), objective=cost
    )
    assert np.array_equal(result.path[-1], [-0.6, 0.6, 0.6])
    assert result.tree_mean_state_cost >= 1 / 0.2


_SCRIPT = textwrap.dedent(
    """
    from ompl import base as ob, geometric as og
    from cowlift_drake.planning.bitrrt import BiTRRT
    from cowlift_drake.planning.ompl_setup import configure_ompl_output
    configure_ompl_output()
    space = ob.RealVectorStateSpace(2)
    bounds = ob.RealVectorBounds(2)
    bounds.setLow(-1.0)
    bounds.setHigh(1.0)
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)
    si.setStateValidityChecker(lambda s: True)
    ss = og.SimpleSetup(si)
    a, b = si.allocState(), si.allocState()
    a[0], a[1], b[0], b[1] = 0.0, 0.0, 0.5, 0.5
    ss.setStartAndGoalStates(a, b)
    ss.setPlanner(BiTRRT(si))
    # OMPL objects still alive at exit: nanobind reports "leaked instances" at finalization.
    print("solved", bool(ss.solve(1.0)))
    """
)


@pytest.mark.parametrize("debug", [False, True])
def test_ompl_and_nanobind_output_is_silenced_unless_debugging(debug):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    env.pop("COWLIFT_OMPL_DEBUG", None)
    if debug:
        env["COWLIFT_OMPL_DEBUG"] = "1"
    run = subprocess.run(
        [sys.executable, "-c", _SCRIPT], env=env, capture_output=True, text=True, timeout=120
    )
    assert run.returncode == 0, run.stderr
    assert "solved True" in run.stdout
    if debug:  # the report and OMPL's log are there to see
        assert "nanobind: leaked" in run.stderr
        assert "Info:" in run.stdout + run.stderr
    else:
        assert "nanobind" not in run.stderr
        assert "Info:" not in run.stdout + run.stderr
        assert run.stderr.strip() == ""
