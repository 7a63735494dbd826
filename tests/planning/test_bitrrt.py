"""BiTRRT planner: OMPL integration, parameters, narrow passage, seeding, transition test."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from ompl import base as ob
from ompl import geometric as og

from cowlift_drake.errors import PlanningError
from cowlift_drake.paths import DEFAULT_DEMO
from cowlift_drake.planning.bitrrt import BiTRRT, PlannerParameterError, StateCostObjective
from cowlift_drake.planning.collision import check_trajectory, make_collision_checker
from cowlift_drake.planning.ik import solve_tcp_ik
from cowlift_drake.planning.ompl_setup import (
    BiTRRTConfig,
    clearance_objective,
    make_problem,
    plan_bitrrt,
)
from cowlift_drake.workcell import build_workcell_model
from tests.planning.narrow_passage import narrow_passage_checker

DATA = Path(__file__).resolve().parents[1] / "data"
# Through the 0.2 m window of the narrow-passage scene (wall at x = 0).
Q_BEFORE_WALL = np.array([-0.6, -0.5, -0.4])
Q_BEHIND_WALL = np.array([0.6, 0.8, 0.7])


@pytest.fixture(scope="module")
def checker():
    return narrow_passage_checker()


def _disc_world() -> tuple[ob.SpaceInformation, og.SimpleSetup]:
    """Unit square minus a disc of radius 0.3 at the centre: a pure-OMPL problem."""
    space = ob.RealVectorStateSpace(2)
    bounds = ob.RealVectorBounds(2)
    bounds.setLow(0.0)
    bounds.setHigh(1.0)
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    ss.setStateValidityChecker(lambda s: (s[0] - 0.5) ** 2 + (s[1] - 0.5) ** 2 > 0.09)
    si = ss.getSpaceInformation()
    si.setStateValidityCheckingResolution(0.002)
    start, goal = si.allocState(), si.allocState()
    start[0], start[1] = 0.1, 0.1
    goal[0], goal[1] = 0.9, 0.9
    ss.setStartAndGoalStates(start, goal)
    return si, ss


def test_defaults_are_ompls_and_derived_from_the_extent():
    si, _ = _disc_world()
    si.setup()
    planner = BiTRRT(si)
    assert planner.getName() == "BiTRRT"
    assert (planner.range, planner.temp_change_factor, planner.init_temperature) == (0, 0.1, 100)
    assert (planner.frontier_threshold, planner.frontier_node_ratio) == (0.0, 0.1)
    assert planner.cost_threshold == math.inf
    planner.setup()
    extent = math.sqrt(2.0)
    assert planner.effective_range == pytest.approx(0.2 * 0.175 * extent)
    assert planner.effective_frontier_threshold == pytest.approx(0.01 * extent)
    # 10 longest valid segments: the validity-checking resolution (0.002 here) times the extent.
    assert planner.connection_range == pytest.approx(10 * 0.002 * extent)
    planner.range = 0.05
    planner.frontier_threshold = 0.002
    planner.setup()
    assert planner.effective_range == 0.05
    assert planner.effective_frontier_threshold == 0.002


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("range", -0.1),
        ("range", math.nan),
        ("range", math.inf),
        ("temp_change_factor", -1.0),
        ("init_temperature", 0.0),
        ("init_temperature", -5.0),
        ("frontier_threshold", -1e-3),
        ("frontier_node_ratio", -0.01),
        ("frontier_node_ratio", 1.5),
        ("frontier_node_ratio", math.nan),
        ("cost_threshold", 0.0),
        ("cost_threshold", math.nan),
        ("seed", -3),
        ("seed", 1.5),
    ],
)
def test_bad_parameter_values_are_rejected_by_name(name, value):
    si, _ = _disc_world()
    planner = BiTRRT(si)
    before = getattr(planner, name)
    with pytest.raises(PlannerParameterError, match=name) as info:
        setattr(planner, name, value)
    assert isinstance(info.value, PlanningError)
    assert isinstance(info.value, ValueError)
    assert getattr(planner, name) == before or (name == "seed" and before is None)


def test_bad_config_values_are_rejected_by_plan_bitrrt(checker):
    with pytest.raises(PlannerParameterError, match="frontier_node_ratio"):
        plan_bitrrt(
            checker, Q_BEFORE_WALL, Q_BEHIND_WALL, config=BiTRRTConfig(frontier_node_ratio=2)
        )
    with pytest.raises(PlannerParameterError, match="range"):
        plan_bitrrt(checker, Q_BEFORE_WALL, Q_BEHIND_WALL, config=BiTRRTConfig(range=-1))
    with pytest.raises(PlannerParameterError, match="time_limit_s"):
        plan_bitrrt(checker, Q_BEFORE_WALL, Q_BEHIND_WALL, config=BiTRRTConfig(time_limit_s=0))


def test_is_a_working_ompl_planner_in_simple_setup():
    si, ss = _disc_world()
    planner = BiTRRT(si)
    planner.seed = 3
    ss.setPlanner(planner)
    status = ss.solve(5.0)
    assert status.getStatus() == ob.PlannerStatus.EXACT_SOLUTION
    path = ss.getSolutionPath()
    assert path.check()  # every state and motion valid per OMPL's own checks
    first, last = path.getState(0), path.getState(path.getStateCount() - 1)
    assert (first[0], first[1]) == (0.1, 0.1)
    assert (last[0], last[1]) == (0.9, 0.9)
    # The straight line crosses the disc: the path must go around it.
    assert path.length() > math.dist((0.1, 0.1), (0.9, 0.9)) + 0.02
    n_start, n_goal = planner.tree_states()
    assert len(n_start) == planner.stats["n_start_tree"] >= 1
    assert len(n_goal) == planner.stats["n_goal_tree"] >= 1
    # Without an objective no step is filtered by cost (mechanical work, unit state cost).
    assert planner.stats["n_transition_rejected"] == 0
    assert planner.temperature == 100.0


def test_finds_a_path_through_the_narrow_passage(checker):
    result = plan_bitrrt(
        checker, Q_BEFORE_WALL, Q_BEHIND_WALL, config=BiTRRTConfig(seed=11, time_limit_s=20)
    )
    path = result.path
    assert result.planning_time_s < 20
    assert np.array_equal(path[0], Q_BEFORE_WALL)
    assert np.array_equal(path[-1], Q_BEHIND_WALL)
    # Densely collision free, re-checked here independently of the planner.
    assert np.max(np.abs(np.diff(path, axis=0))) <= 0.02 + 1e-12
    assert all(checker.CheckEdgeCollisionFree(a, b) for a, b in itertools.pairwise(path))
    # It crosses the wall plane inside the window (centre ±0.05 m free for the ball's centre).
    k = int(np.argmax(path[:, 0] >= 0.0))
    assert abs(path[k, 1] - 0.3) < 0.05 + 1e-9
    assert abs(path[k, 2] - 0.2) < 0.05 + 1e-9
    assert result.simplified_length <= result.raw_length + 1e-9
    assert result.tree_sizes is not None and min(result.tree_sizes) >= 1


def test_same_seed_same_path_different_seed_different_path(checker):
    config = BiTRRTConfig(seed=5, time_limit_s=20)
    a = plan_bitrrt(checker, Q_BEFORE_WALL, Q_BEHIND_WALL, config=config)
    b = plan_bitrrt(checker, Q_BEFORE_WALL, Q_BEHIND_WALL, config=config)
    c = plan_bitrrt(
        checker, Q_BEFORE_WALL, Q_BEHIND_WALL, config=BiTRRTConfig(seed=6, time_limit_s=20)
    )
    assert np.array_equal(a.raw_path, b.raw_path)
    assert np.array_equal(a.path, b.path)
    assert a.tree_sizes == b.tree_sizes
    assert a.raw_path.shape != c.raw_path.shape or not np.array_equal(a.raw_path, c.raw_path)
    assert a.path.shape != c.path.shape or not np.array_equal(a.path, c.path)


def _grow_trees(checker, objective_fn, seed: int, iterations: int) -> tuple[BiTRRT, np.ndarray]:
    """Run BiTRRT for exactly ``iterations`` iterations on an unreachable goal; all tree nodes."""
    # z limited below the window: the far side cannot be reached, the trees only explore.
    problem = make_problem(checker, [-1.0, -1.0, -1.0], [1.0, 1.0, 0.0])
    si = problem.si
    pdef = ob.ProblemDefinition(si)
    pdef.setStartAndGoalStates(
        problem.state(np.array([-0.6, -0.5, -0.4])), problem.state(np.array([0.6, 0.8, -0.6]))
    )
    if objective_fn is not None:
        pdef.setOptimizationObjective(StateCostObjective(si, objective_fn))
    planner = BiTRRT(si)
    planner.seed = seed
    planner.setProblemDefinition(pdef)
    planner.setup()
    calls = [0]

    def stop() -> bool:
        calls[0] += 1
        return calls[0] > iterations

    status = planner.solve(ob.PlannerTerminationCondition(stop))
    assert status.getStatus() == ob.PlannerStatus.TIMEOUT
    return planner, np.concatenate(planner.tree_states())


def test_transition_test_with_clearance_cost_keeps_trees_in_low_cost_regions(checker):
    cost = clearance_objective(checker, influence_distance_m=0.3, min_clearance_m=0.01)
    plain_means, cost_means = [], []
    for seed in (1, 2, 3):
        plain, nodes_plain = _grow_trees(checker, None, seed, 600)
        aware, nodes_aware = _grow_trees(checker, cost.fn, seed, 600)
        assert plain.stats["n_transition_rejected"] == 0
        assert aware.stats["n_transition_rejected"] > 0
        assert aware.temperature != 100.0  # the temperature adapted
        plain_means.append(np.mean([cost.fn(q) for q in nodes_plain]))
        cost_means.append(np.mean([cost.fn(q) for q in nodes_aware]))
        # The planner's own bookkeeping agrees with the re-evaluated cost.
        assert aware.stats["tree_mean_state_cost"] == pytest.approx(cost_means[-1], rel=1e-9)
    assert np.mean(cost_means) < 0.9 * np.mean(plain_means), (plain_means, cost_means)


def test_cost_threshold_rejects_every_costlier_motion(checker):
    # State cost = height z; with a threshold of 0.05 no accepted motion climbs 0.05 or more.
    problem = make_problem(checker, [-1.0, -1.0, -1.0], [1.0, 1.0, 0.0])
    si = problem.si
    pdef = ob.ProblemDefinition(si)
    pdef.setStartAndGoalStates(
        problem.state(np.array([-0.6, -0.5, -0.5])), problem.state(np.array([0.6, 0.8, -0.5]))
    )
    objective = StateCostObjective(si, lambda q: float(q[2]))
    pdef.setOptimizationObjective(objective)
    planner = BiTRRT(si)
    planner.seed = 8
    planner.cost_threshold = 0.05
    planner.range = 0.1
    planner.setProblemDefinition(pdef)
    planner.setup()
    calls = [0]

    def stop() -> bool:
        calls[0] += 1
        return calls[0] > 400

    planner.solve(ob.PlannerTerminationCondition(stop))
    n_edges = 0
    trees = zip(planner.tree_states(), planner.tree_parents(), strict=True)
    for k, (states, parents) in enumerate(trees):
        for child, parent in enumerate(parents):
            if parent >= 0:
                n_edges += 1
                # In the direction the path runs: toward the child in the start tree (k = 0),
                # from the child toward the goal in the goal tree (k = 1).
                a, b = (parent, child) if k == 0 else (child, parent)
                assert objective.motion_cost(states[a], states[b]) < 0.05
    assert n_edges > 50
    assert planner.stats["n_transition_rejected"] > 0


@pytest.fixture(scope="module")
def workcell():
    """The default workcell, its collision checker and the three transports' joint queries."""
    model = build_workcell_model()
    checker = make_collision_checker(model, edge_step_size_rad=0.01)
    demo = np.loadtxt(DEFAULT_DEMO, delimiter=",", comments="#", skiprows=2)
    q_demo_start, q_demo_goal = demo[0, 1:], demo[-1, 1:]  # IK seeds: the demo's branch
    ctx = model.plant.CreateDefaultContext()
    queries = [
        (
            solve_tcp_ik(model.plant, model.tcp_frame, pick.CalcPoseInWorld(ctx), q_demo_start),
            solve_tcp_ik(model.plant, model.tcp_frame, place.CalcPoseInWorld(ctx), q_demo_goal),
        )
        for pick, place in zip(model.pick_frames(), model.place_frames(), strict=True)
    ]
    return model, checker, queries


@pytest.mark.parametrize("section", [0, 1, 2])
def test_plans_the_three_cowl_lip_transports(workcell, section):
    model, checker, queries = workcell
    q_start, q_goal = queries[section]
    config = BiTRRTConfig(seed=section, time_limit_s=5.0)
    result = plan_bitrrt(
        checker,
        q_start,
        q_goal,
        lower=model.plant.GetPositionLowerLimits(),
        upper=model.plant.GetPositionUpperLimits(),
        config=config,
    )
    assert result.planning_time_s + result.simplify_time_s < 5.0 + 0.5
    assert np.array_equal(result.path[0], q_start) and np.array_equal(result.path[-1], q_goal)
    assert result.path.shape[1] == 6
    assert np.max(np.abs(np.diff(result.path, axis=0))) <= 0.02 + 1e-12
    # The project's dense trajectory check (another module) agrees: no collision anywhere.
    report = check_trajectory(checker, result.path, max_step_rad=0.005)
    assert report.collision_free, report.summary()
    assert report.min_clearance_m is not None and report.min_clearance_m > 0.0
