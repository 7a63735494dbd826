"""Collision checking of transport paths in the default workcell (real Drake checker, no mocks)."""

from __future__ import annotations

import itertools
import math
import time

import numpy as np
import pytest
from pydrake.common import Parallelism
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.planning import RobotCollisionType
from pydrake.solvers import Solve
from pydrake.trajectories import PiecewisePolynomial

from cowlift_drake.errors import CollisionError, PlanningError
from cowlift_drake.planning.collision import (
    CLEARANCE_HORIZON_M,
    _ClearanceTracker,
    _dense_trajectory,
    body_name,
    check_trajectory,
    make_collision_checker,
    require_collision_free,
)
from cowlift_drake.workcell import build_workcell_model

#: Found with the same IK (seeded below); kept to cross-check the IK result.
Q_PICK_1 = np.array([1.1484, -0.0663, -0.1148, 0.0, -1.5223, -1.1483])
Q_PLACE_1 = np.array([-0.8904, 0.2103, 0.3205, 0.0, -1.6809, 0.8905])
#: Wrist folded so that the lip sweeps into the upper arm (found by random search).
Q_LIP_IN_UPPER_ARM = np.array([-1.992, 0.66, -2.709, 1.274, 2.008, -0.602])


@pytest.fixture(scope="module")
def model():
    return build_workcell_model()


@pytest.fixture(scope="module")
def checker(model):
    return make_collision_checker(model, edge_step_size_rad=0.01)


def solve_ik(model, X_WT: RigidTransform, seed: np.ndarray) -> np.ndarray:
    plant = model.plant
    ik = InverseKinematics(plant, with_joint_limits=True)
    p = X_WT.translation()
    ik.AddPositionConstraint(model.tcp_frame, np.zeros(3), plant.world_frame(), p - 1e-5, p + 1e-5)
    ik.AddOrientationConstraint(
        model.tcp_frame, RotationMatrix(), plant.world_frame(), X_WT.rotation(), 1e-4
    )
    prog = ik.get_mutable_prog()
    prog.AddQuadraticErrorCost(np.eye(6), seed, ik.q())
    prog.SetInitialGuess(ik.q(), seed)
    result = Solve(prog)
    assert result.is_success()
    return result.GetSolution(ik.q())


def seed_for(X_WT: RigidTransform) -> np.ndarray:
    """Elbow up, gripper down, J6 undoing J1 so the lip keeps pointing along +x."""
    x, y, _ = X_WT.translation()
    q1 = np.arctan2(y, x)
    return np.array([q1, 0.3, 0.3, 0.0, -1.6, -q1])


@pytest.fixture(scope="module")
def transport(model):
    """IK configs of pick_1, place_1 and a lift–traverse–lower arc between them."""
    context = model.plant.CreateDefaultContext()
    X_pick = model.pick_frames()[0].CalcPoseInWorld(context)
    X_place = model.place_frames()[0].CalcPoseInWorld(context)
    q_pick = solve_ik(model, X_pick, seed_for(X_pick))
    q_place = solve_ik(model, X_place, seed_for(X_place))
    R = X_pick.rotation()
    up = np.array([0.0, 0.0, 0.25])
    above_pick = X_pick.translation() + up
    above_place = X_place.translation() + up
    middle = 0.5 * (above_pick + above_place) + [0.0, 0.0, 0.05]
    qs = [q_pick]
    for p in (above_pick, middle, above_place):
        qs.append(solve_ik(model, RigidTransform(R, p), qs[-1]))
    qs.append(q_place)
    return {"q_pick": q_pick, "q_place": q_place, "arc": np.array(qs), "X_pick": X_pick}


def test_ik_configs_match_the_reported_ones(transport):
    np.testing.assert_allclose(transport["q_pick"], Q_PICK_1, atol=2e-3)
    np.testing.assert_allclose(transport["q_place"], Q_PLACE_1, atol=2e-3)


def test_all_poses_can_be_lifted_with_the_gripper_down(model, checker):
    """Every pick/place pose and the same pose 0.40 m higher: reachable, collision-free."""
    context = model.plant.CreateDefaultContext()
    for frame in model.pick_frames() + model.place_frames():
        X = frame.CalcPoseInWorld(context)
        q = solve_ik(model, X, seed_for(X))
        assert checker.CheckConfigCollisionFree(q), frame.name()
        assert abs(q[5] + q[0]) < 0.05  # J6 undoes J1: the lip keeps its heading
        lifted = RigidTransform(X.rotation(), X.translation() + np.array([0.0, 0.0, 0.40]))
        assert checker.CheckConfigCollisionFree(solve_ik(model, lifted, q)), frame.name()


def test_pick_place_and_arc_are_collision_free(checker, transport):
    arc = transport["arc"]
    assert all(checker.CheckConfigCollisionFree(q) for q in arc)
    report = check_trajectory(checker, arc)
    assert report.collision_free
    assert report.first_collision_index is None and report.body_pair is None
    # Dense enough: at least path length / step samples.
    length = np.linalg.norm(np.diff(arc, axis=0), axis=1).sum()
    assert report.n_samples >= length / 0.01
    # The lip starts 55 mm above the table and clears everything by at least 2 cm on the way.
    assert 0.02 < report.min_clearance_m < 0.06
    # The only self pair within reach is the FT body 15 mm in front of the J6 housing.
    assert report.min_self_clearance_m == pytest.approx(0.015, abs=1e-6)
    require_collision_free(report)  # does not raise


def test_timed_arc_trajectory_is_sampled_within_the_step(checker, transport):
    arc = transport["arc"]
    times = np.linspace(0.0, 8.0, len(arc))
    traj = PiecewisePolynomial.CubicShapePreserving(times, arc.T, zero_end_point_derivatives=True)
    report = check_trajectory(checker, traj, max_step_rad=0.005, compute_clearance=False)
    assert report.collision_free and report.min_clearance_m is None
    length = np.linalg.norm(np.diff(arc, axis=0), axis=1).sum()
    assert report.n_samples >= length / 0.005
    assert report.max_step_rad == 0.005


def test_path_through_the_table_is_refused_with_the_body_pair(model, checker, transport):
    X_low = RigidTransform(
        transport["X_pick"].rotation(), transport["X_pick"].translation() - [0.0, 0.0, 0.20]
    )
    q_low = solve_ik(model, X_low, transport["q_pick"])
    path = np.array([transport["q_pick"], q_low, transport["q_pick"]])
    report = check_trajectory(checker, path, times_s=np.array([0.0, 2.0, 4.0]))
    assert not report.collision_free
    # The lip's underside (55 mm above the top) hits the table first, about 55/200 of the way.
    assert report.body_pair == ("cowl_lip::body", "table::top")
    assert 0.3 < report.first_collision_time_s < 0.9
    assert report.min_clearance_m < 0.0
    assert not checker.CheckConfigCollisionFree(report.first_collision_q)
    with pytest.raises(CollisionError, match=r"cowl_lip::body vs table::top"):
        require_collision_free(report)
    # The straight edge check of the checker agrees.
    assert not checker.CheckEdgeCollisionFree(transport["q_pick"], q_low)


def test_environment_padding_inflates_the_scene(model, transport):
    padded = make_collision_checker(model, env_padding_m=0.08)
    # The lip is 55 mm above the table at pick_1: free without padding, colliding with 80 mm.
    assert not padded.CheckConfigCollisionFree(transport["q_pick"])
    report = check_trajectory(padded, transport["q_pick"][None, :])
    assert not report.collision_free
    assert report.body_pair == ("cowl_lip::body", "table::top")
    assert report.min_clearance_m == pytest.approx(0.055, abs=2e-3)  # geometric, not padded


def _colliding_pairs(checker, q):
    clearance = checker.CalcRobotClearance(q, 0.0)
    return [
        (body_name(checker, r), body_name(checker, o), kind)
        for r, o, d, kind in zip(
            clearance.robot_indices(),
            clearance.other_indices(),
            clearance.distances(),
            clearance.collision_types(),
            strict=True,
        )
        if d < 0.0
    ]


def test_adjacent_and_welded_bodies_are_filtered_but_others_checked(checker):
    plant = checker.plant()
    arm = [f"link_{i}" for i in range(1, 7)]
    robot = plant.GetModelInstanceByName("crx25ia")

    def body(model_name, name):
        return plant.GetBodyByName(name, plant.GetModelInstanceByName(model_name))

    chain = [plant.GetBodyByName("base_link", robot)] + [plant.GetBodyByName(n, robot) for n in arm]
    tool = [body("ft300", "body"), body("gripper", "base"), body("cowl_lip", "body")]
    for a, b in itertools.pairwise(chain):
        assert checker.IsCollisionFilteredBetween(a, b)
    for a, b in itertools.combinations([chain[-1], *tool], 2):  # welded together
        assert checker.IsCollisionFilteredBetween(a, b)
    for name in ("link_2", "link_3", "link_4"):
        assert not checker.IsCollisionFilteredBetween(tool[2], plant.GetBodyByName(name, robot))
    assert not checker.IsCollisionFilteredBetween(chain[5], tool[0])  # J5 housing vs FT

    adjacent = {
        frozenset((f"crx25ia::{a.name()}", f"crx25ia::{b.name()}"))
        for a, b in itertools.pairwise(chain)
    }
    welded = {
        frozenset(p)
        for p in itertools.combinations(
            ["crx25ia::link_6", "ft300::body", "gripper::base", "cowl_lip::body"], 2
        )
    }
    rng = np.random.default_rng(11)
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    n_self = 0
    for _ in range(300):
        q = rng.uniform(lower, upper)
        for a, b, kind in _colliding_pairs(checker, q):
            if kind == RobotCollisionType.kSelfCollision:
                n_self += 1
                assert frozenset((a, b)) not in adjacent | welded, (a, b, q)
    assert n_self > 0  # non-adjacent self-collisions do happen and are reported
    # The arm is free of self-collision at zero and at a tool-down pose.
    assert not _colliding_pairs(checker, np.zeros(6))
    assert not _colliding_pairs(checker, Q_PICK_1)


def test_lip_against_upper_arm_is_a_self_collision(checker):
    assert not checker.CheckConfigCollisionFree(Q_LIP_IN_UPPER_ARM)
    pairs = _colliding_pairs(checker, Q_LIP_IN_UPPER_ARM)
    assert {frozenset(p[:2]) for p in pairs} == {frozenset(("crx25ia::link_2", "cowl_lip::body"))}
    assert all(p[2] == RobotCollisionType.kSelfCollision for p in pairs)
    report = check_trajectory(checker, Q_LIP_IN_UPPER_ARM[None, :])
    assert not report.collision_free and report.first_collision_index == 0
    assert set(report.body_pair) == {"crx25ia::link_2", "cowl_lip::body"}
    assert report.min_self_clearance_m < -0.02


def test_collision_check_rate(checker, transport):
    """Configs/s for a single thread along the transport (reported; loose floor for CI)."""
    q = np.linspace(transport["q_pick"], transport["q_place"], 2000)
    t0 = time.perf_counter()
    checker.CheckConfigsCollisionFree(q, parallelize=Parallelism(False))
    rate = len(q) / (time.perf_counter() - t0)
    print(f"collision checks: {rate:.0f} configs/s")
    assert rate > 300


def test_bad_inputs_raise(model, checker):
    with pytest.raises(PlanningError, match="shape"):
        check_trajectory(checker, np.zeros((3, 5)))
    with pytest.raises(PlanningError, match="row 1"):
        check_trajectory(checker, np.array([np.zeros(6), np.full(6, np.nan)]))
    with pytest.raises(PlanningError, match="times_s"):
        check_trajectory(checker, np.zeros((2, 6)), times_s=np.array([1.0, 0.0]))
    with pytest.raises(PlanningError, match="edge_step_size_rad"):
        make_collision_checker(model, edge_step_size_rad=0.0)
    with pytest.raises(PlanningError, match="env_padding_m"):
        make_collision_checker(model, env_padding_m=-0.1)


def test_trajectory_samples_are_within_the_step_and_not_more(checker, transport):
    """Samples at equal joint-space arc length: every chord ≤ the step, ≈ length/step samples."""
    arc = transport["arc"]
    traj = PiecewisePolynomial.CubicShapePreserving(
        np.linspace(0.0, 8.0, len(arc)), arc.T, zero_end_point_derivatives=True
    )
    fine = np.asarray(traj.vector_values(np.linspace(0.0, 8.0, 200001))).T
    length = np.linalg.norm(np.diff(fine, axis=0), axis=1).sum()
    for step in (0.01, 0.0037):
        t, q = _dense_trajectory(traj, step)
        chords = np.linalg.norm(np.diff(q, axis=0), axis=1)
        assert chords.max() <= step
        assert length / step < len(q) <= math.ceil(length / (0.98 * step)) + 3
        np.testing.assert_allclose(q, np.asarray(traj.vector_values(t)).T, atol=1e-12)
        assert t[0] == 0.0 and t[-1] == 8.0


def test_clearance_verdicts_match_the_checker(checker):
    """The clearance samples decide collision like the checker itself, also once the query's
    influence distance has shrunk to the running minimum."""
    tracker = _ClearanceTracker(checker, CLEARANCE_HORIZON_M)
    rng = np.random.default_rng(5)
    plant = checker.plant()
    qs = rng.uniform(plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits(), (300, 6))
    qs = np.vstack([Q_PICK_1, Q_PLACE_1, qs, Q_LIP_IN_UPPER_ARM])
    ours = np.array([tracker.add(q) for q in qs])
    theirs = np.asarray(checker.CheckConfigsCollisionFree(qs, parallelize=Parallelism(False)))
    np.testing.assert_array_equal(ours, theirs)
    assert ours.sum() > 10 and (~ours).sum() > 10
    assert tracker.influence() < CLEARANCE_HORIZON_M


def test_running_minimum_influence_gives_the_full_horizon_clearance(checker, transport):
    q = np.linspace(transport["q_pick"], transport["q_place"], 60)
    tracker = _ClearanceTracker(checker, CLEARANCE_HORIZON_M)
    for qk in q:
        tracker.add(qk)
    padding = np.asarray(checker.GetPaddingMatrix())
    env = own = CLEARANCE_HORIZON_M
    for qk in q:  # brute force: every pair within the full horizon
        c = checker.CalcRobotClearance(qk, CLEARANCE_HORIZON_M)
        for r, o, d, kind in zip(c.robot_indices(), c.other_indices(), c.distances(),
                                 c.collision_types(), strict=True):
            d = d + padding[int(r), int(o)]
            if kind == RobotCollisionType.kSelfCollision:
                own = min(own, d)
            else:
                env = min(env, d)
    assert tracker.min_env == pytest.approx(env, abs=1e-12)
    assert tracker.min_self == pytest.approx(own, abs=1e-12)


def test_a_collision_longer_than_the_step_is_found_at_any_sampling_phase(
    model, checker, transport
):
    """A dip into the table whose colliding stretch is 1.2 steps long is found wherever the
    samples fall (clearance on or off), however short the dip."""
    q_pick = transport["q_pick"]
    X_low = RigidTransform(
        transport["X_pick"].rotation(), transport["X_pick"].translation() - [0.0, 0.0, 0.20]
    )
    q_low = solve_ik(model, X_low, q_pick)
    lo, hi = 0.0, 1.0  # bisection for the first colliding point on q_pick → q_low
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if checker.CheckConfigCollisionFree(q_pick + mid * (q_low - q_pick)):
            lo = mid
        else:
            hi = mid
    step = checker.edge_step_size()
    direction = (q_low - q_pick) / np.linalg.norm(q_low - q_pick)
    q_edge = q_pick + hi * (q_low - q_pick)
    q_tip = q_edge + 0.6 * step * direction  # in 0.6 step, out again: 1.2 steps in collision
    assert not checker.CheckConfigCollisionFree(q_tip)
    side = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    detected = []
    for offset in np.linspace(0.0, step, 7):
        vias = np.array([q_pick - (0.05 + offset) * side, q_pick, q_tip, q_pick])
        lengths = np.linalg.norm(np.diff(vias, axis=0), axis=1)
        times = np.concatenate([[0.0], np.cumsum(lengths)]) / 0.5  # 0.5 rad/s throughout
        traj = PiecewisePolynomial.FirstOrderHold(times, vias.T)
        for clearance in (True, False):
            report = check_trajectory(checker, traj, compute_clearance=clearance)
            detected.append(not report.collision_free)
            if not report.collision_free:
                assert report.body_pair == ("cowl_lip::body", "table::top")
    assert all(detected)
