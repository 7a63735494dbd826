"""Repair of a colliding DMP path (planning/repair.py) and scenario obstacles (obstacles.py)."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from cowlift_drake.errors import CollisionError, ScenarioError
from cowlift_drake.paths import DEFAULT_SCENARIO
from cowlift_drake.planning import repair
from cowlift_drake.planning.collision import check_trajectory, make_collision_checker
from cowlift_drake.planning.deviation import path_deviation
from cowlift_drake.planning.repair import CheckerClearance
from cowlift_drake.planning.transport import (
    TransportPlanner,
    failed_repair_note,
    require_collision_free_report,
)
from cowlift_drake.scenario import load_scenario

# One obstacle each, all on transport 1 (section_1), start and goal free, the DMP path colliding:
CELLS = {
    # the lip's far end at the top of the arc
    "top_of_arc": "[{name: top, shape: box, size: [0.1, 0.1, 0.1], xyz: [0.7, -0.2, 1.25]}]",
    # a post beside the path, early on the way
    "beside": "[{name: post, shape: cylinder, size: [0.05, 0.6], xyz: [0.8, 0.2, 1.1]}]",
    # a box just above the lift-off from the pick (the DMP path meets it at ~22 %)
    "near_pick": "[{name: near, shape: box, size: [0.12, 0.12, 0.12], xyz: [0.85, 0.45, 1.1]}]",
}


# A post across transport 3 (cell 22 of benchmarks/clutter.py): from the zero start the SQP stalls
# about 10 cm inside the padding; only a start on the post's far side gets around it.
WIDE_DETOUR = "[{name: post, shape: cylinder, size: [0.054, 0.581], xyz: [0.53, 0.034, 1.205]}]"
# A post beside the lift-off of transport 2 (cell 7): the DMP path enters the padding within the
# first 1 % of its arc, where the displacement (zero at the ends, with zero slope) barely moves.
NEAR_START = "[{name: post, shape: cylinder, size: [0.045, 0.685], xyz: [0.732, 0.521, 1.052]}]"


@functools.cache
def _planner(obstacles: str, *more: str) -> TransportPlanner:
    return TransportPlanner(load_scenario(DEFAULT_SCENARIO,
                                          overrides=[f"obstacles={obstacles}", *more]))


@pytest.fixture(scope="module")
def default_planner():
    return TransportPlanner(load_scenario(DEFAULT_SCENARIO))


@pytest.mark.parametrize("cell", sorted(CELLS))
def test_repair_bends_around_the_obstacle(cell):
    planner = _planner(CELLS[cell])
    q = planner.query(0)
    dmp = planner.dmp_path(q.q_start, q.q_goal)
    assert not check_trajectory(planner.checker, dmp, compute_clearance=False).collision_free
    planned = planner.plan(0, "dmp")  # refuses a colliding plan: this one is timed and free
    rep = planned.info["repair"]
    assert rep["repaired"]
    assert planned.collision.collision_free
    assert planned.collision.min_clearance_m >= planner.scenario.collision.env_padding_m
    np.testing.assert_array_equal(planned.path[0], q.q_start)
    np.testing.assert_array_equal(planned.path[-1], q.q_goal)
    # An independent re-check at half the edge step, by a checker built anew.
    recheck = make_collision_checker(planner.model, edge_step_size_rad=0.005,
                                     env_padding_m=planner.scenario.collision.env_padding_m)
    assert check_trajectory(recheck, planned.timed.trajectory).collision_free
    dev = path_deviation(planner.tcp_positions(planned.path), planned.path,
                         planner.tcp_positions(dmp), dmp)
    assert dev.tcp_rms_m == pytest.approx(rep["tcp_rms_from_dmp_m"])
    assert 0.0 < dev.tcp_rms_m < 0.15
    assert abs(dev.mean_height_change_m) < 0.05
    if cell != "top_of_arc":
        return
    # BiTRRT's path in the same cell is far from the taught one; the repair stays close.
    rrt = planner.plan(0, "bitrrt", seed=3)
    dev_rrt = path_deviation(planner.tcp_positions(rrt.path), rrt.path,
                             planner.tcp_positions(dmp), dmp)
    assert dev.tcp_rms_m < 0.35 * dev_rrt.tcp_rms_m


def test_no_repair_within_the_bounds_is_refused_with_the_best_attempt():
    planner = _planner(CELLS["top_of_arc"], "dmp.repair.max_joint_deviation_rad=0.02")
    planned = planner.plan(0, "dmp", require_collision_free=False)
    rep = planned.info["repair"]
    assert not rep["repaired"] and rep["worst_distance_m"] < 0.0
    np.testing.assert_array_equal(planned.path, rep["dmp_path"])  # the DMP path, unrepaired
    assert not planned.collision.collision_free
    # What plan(..., require_collision_free=True) raises for it:
    with pytest.raises(CollisionError) as err:
        require_collision_free_report(planned.collision, "section_1",
                                      failed_repair_note(planned.info))
    text = str(err.value)
    assert "transport 'section_1'" in text and "top::body" in text
    assert "no repair found within dmp.repair's bounds" in text
    assert f"{-rep['worst_distance_m'] * 1e3:.1f} mm inside the padding" in text


def test_repair_off_refuses_as_before():
    planner = _planner(CELLS["top_of_arc"], "dmp.repair.enabled=false")
    with pytest.raises(CollisionError) as err:
        planner.plan(0, "dmp")
    assert "repair" not in str(err.value)


def test_default_cell_plans_are_unchanged(default_planner):
    for i in range(3):
        q = default_planner.query(i)
        planned = default_planner.plan(i, "dmp")
        assert "repair" not in planned.info
        np.testing.assert_array_equal(planned.path, default_planner.dmp_path(q.q_start, q.q_goal))


def test_clearance_jacobian_matches_finite_differences():
    """The checker's distance Jacobian, sign-corrected inside the padding (Drake 1.51 flips it
    there), is the derivative of the distance: checked at DMP samples outside the padding,
    inside it and touching the obstacle."""
    planner = _planner(CELLS["top_of_arc"])
    q = planner.query(0)
    dmp = planner.dmp_path(q.q_start, q.q_goal)
    clear = CheckerClearance(planner.checker, 0.1)
    plant = planner.checker.plant()
    seen = set()
    for j in range(430, 560, 8):
        d, J = clear.at(dmp[j])
        c = planner.checker.CalcRobotClearance(dmp[j], 0.1)
        for k in range(len(d)):
            other = plant.get_body(c.other_indices()[k])
            if plant.GetModelInstanceName(other.model_instance()) != "top":
                continue
            key = (int(c.robot_indices()[k]), int(c.other_indices()[k]))
            u = J[k] / np.linalg.norm(J[k])
            eps = 1e-5
            d2, _ = clear.at(dmp[j] + eps * u)
            c2 = planner.checker.CalcRobotClearance(dmp[j] + eps * u, 0.1)
            match = [d2[i] for i in range(len(d2))
                     if (int(c2.robot_indices()[i]), int(c2.other_indices()[i])) == key]
            fd = min(match, key=lambda x: abs(x - d[k])) - d[k]
            assert fd / eps == pytest.approx(np.linalg.norm(J[k]), rel=0.05, abs=1e-3)
            seen.add("outside" if d[k] > 0 else "inside" if d[k] > -0.05 else "touching")
    assert {"outside", "inside"} <= seen


@pytest.mark.parametrize(("value", "message"), [
    ("[{shape: cone, size: [0.1], xyz: [1, 1, 1]}]", "obstacles[0].shape: expected one of"),
    ("[{shape: cylinder, size: [0.1], xyz: [1, 1, 1]}]", "obstacles[0].size: expected 2"),
    ("[{shape: sphere, size: [-0.1], xyz: [1, 1, 1]}]", "obstacles[0].size[0]: "),
    ("[{name: a, shape: sphere, size: [0.1], xyz: [2, 2, 1]}, "
     "{name: a, shape: sphere, size: [0.1], xyz: [2, -2, 1]}]", "obstacles[1].name: 'a' is used"),
    ("[{shape: sphere, size: [0.1], xyz: [1, 1]}]", "obstacles[0].xyz: expected 3"),
])
def test_bad_obstacles_are_one_line_errors(value, message):
    with pytest.raises(ScenarioError) as err:
        load_scenario(DEFAULT_SCENARIO, overrides=[f"obstacles={value}"])
    text = str(err.value)
    assert message in text and str(DEFAULT_SCENARIO) in text and "\n" not in text


def test_obstacles_become_welded_models():
    planner = _planner("[{name: ball, shape: sphere, size: [0.1], xyz: [2.0, 2.0, 0.5]}, "
                       "{shape: box, size: [0.1, 0.2, 0.3], xyz: [-2.0, 2.0, 0.5], "
                       "rpy_deg: [0, 0, 90]}]")
    plant = planner.plant
    ctx = plant.CreateDefaultContext()
    for name, xyz in (("ball", [2.0, 2.0, 0.5]), ("obstacle_2", [-2.0, 2.0, 0.5])):
        body = plant.GetBodyByName("body", plant.GetModelInstanceByName(name))
        np.testing.assert_allclose(body.EvalPoseInWorld(ctx).translation(), xyz)
    # A far obstacle leaves the default cell's path alone.
    assert "repair" not in planner.plan(0, "dmp").info


@pytest.mark.slow
def test_repaired_transport_runs_closed_loop_in_dmp_v():
    """A repaired transport in mode dmp_v, simulated with the scenario's default partner: it
    completes within every limit (no protective stop) and the measured TCP path stays within
    5 mm of the repaired plan's."""
    from cowlift_drake.execution import run_transport

    planner = _planner(CELLS["top_of_arc"])
    planned = planner.plan(0, "dmp")
    assert planned.info["repair"]["repaired"]
    run = run_transport(planner.scenario, planned, "dmp_v")
    s = run.summary
    assert s["completed"] and s["protective_stops"] == 0, s
    assert s["max_tcp_speed_m_s"] <= planner.scenario.limits.tcp_speed_m_s
    # Distance of every logged TCP position to the plan's TCP path (densely sampled).
    t = np.linspace(planned.timed.trajectory.start_time(), planned.timed.trajectory.end_time(),
                    4000)
    plan_tcp = planner.tcp_positions(np.asarray(planned.timed.trajectory.vector_values(t)).T)
    measured = np.column_stack([run.log[k] for k in ("tcp_x_m", "tcp_y_m", "tcp_z_m")])
    gap = np.min(np.linalg.norm(measured[:, None, :] - plan_tcp[None, ::4, :], axis=2), axis=1)
    print(f"measured TCP path within {gap.max() * 1e3:.2f} mm of the plan")
    assert gap.max() < 0.005, gap.max()


def test_cowlift_plan_reports_the_repair(tmp_path, capsys):
    import json

    from cowlift_drake.cli import main

    ob = CELLS["top_of_arc"]
    assert main(["plan", str(DEFAULT_SCENARIO), "--transport", "1", "--set", f"obstacles={ob}",
                 "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "repaired" in out and "TCP rms/max from DMP [m]" in out
    (row,) = json.loads((tmp_path / "plan_dmp.json").read_text())
    assert row["repaired"] is True and row["collision_free"] is True
    assert 0.0 < row["tcp_rms_from_dmp_m"] <= row["tcp_max_from_dmp_m"] < 0.3
    assert 0.0 < row["joint_rms_from_dmp_rad"] <= row["joint_max_from_dmp_rad"]
    assert abs(row["mean_tcp_height_change_m"]) <= 0.05
    assert row["min_clearance_m"] >= 0.05 and row["planning_time_s"] > 0.0
    assert (tmp_path / "section_1_dmp.csv").is_file()


def _problem(planner, index):
    q = planner.query(index)
    dmp = planner.dmp_path(q.q_start, q.q_goal)
    return repair.RepairProblem(planner.checker, planner.tcp_kinematics, planner.tcp_positions, dmp,
                           planner.scenario.dmp.repair, planner.plant.GetPositionLowerLimits(),
                           planner.plant.GetPositionUpperLimits())


def test_only_the_multistart_repairs_a_post_needing_a_wide_detour(monkeypatch):
    planner = _planner(WIDE_DETOUR, "dmp.repair.time_limit_s=30")  # (no wall-clock verdict)
    planned = planner.plan(2, "dmp")
    rep = planned.info["repair"]
    assert rep["repaired"] and rep["starts"] > 1 and planned.collision.collision_free
    recheck = make_collision_checker(planner.model, edge_step_size_rad=0.005,
                                     env_padding_m=planner.scenario.collision.env_padding_m)
    assert check_trajectory(recheck, planned.timed.trajectory).collision_free
    assert rep["tcp_rms_from_dmp_m"] < 0.25 and abs(rep["mean_tcp_height_change_m"]) <= 0.05
    # From the zero start alone (no other starts) the same cell is refused.
    monkeypatch.setattr(repair, "_starts", lambda prob, checks: iter(()))
    single = planner.plan(2, "dmp", require_collision_free=False)
    assert not single.info["repair"]["repaired"]
    assert single.info["repair"]["worst_distance_m"] < -0.05


def test_repair_near_the_start_with_the_margin_ramped_to_the_ends():
    planner = _planner(NEAR_START, "dmp.repair.time_limit_s=30")
    prob = _problem(planner, 1)
    cfg = planner.scenario.dmp.repair
    early = [j for j in range(prob.N) if 0.0 < prob.s[j] < repair.END_RAMP_S
             and prob.clear.min_at(prob.q_dmp[j]) < 0.0]
    assert early  # the DMP path is inside the padding close to its start ...
    for j in early:  # ... where the margin asked is ramped down toward the fixed end
        assert prob.bound(j) == pytest.approx(cfg.margin_m * prob.s[j] / repair.END_RAMP_S)
    assert prob.bound(prob.N // 2) == cfg.margin_m or prob.d_dmp[prob.N // 2] >= 0.0
    planned = planner.plan(1, "dmp")
    assert planned.info["repair"]["repaired"] and planned.collision.collision_free


def test_spline_knots_are_clamped_and_closer_at_the_ends():
    t = repair.spline_knots(16)
    assert len(t) == 16 + 8 and np.all(np.diff(t) >= 0.0)
    np.testing.assert_array_equal(t[:4], 0.0)
    np.testing.assert_array_equal(t[-4:], 1.0)
    gaps = np.diff(t[3:-3])
    assert gaps[0] < gaps[len(gaps) // 2] and gaps[-1] < gaps[len(gaps) // 2]
    B = repair.spline_basis(np.linspace(0.0, 1.0, 200), 16)
    assert np.all(B >= 0.0) and np.all(B.sum(axis=1) <= 1.0 + 1e-12)
    np.testing.assert_array_equal(B[0], 0.0)
    np.testing.assert_array_equal(B[-1], 0.0)


def test_left_out_joint_limit_rows_cannot_bind():
    """A joint-limit row left out of the QP is met by every Δ in the step's box."""
    planner = _planner(CELLS["top_of_arc"])
    prob = _problem(planner, 0)
    idx = list(range(0, prob.N, 12))
    Bc = prob.B[idx]
    rng = np.random.default_rng(0)
    lo = np.full((prob.m, prob.n), -1.5)
    hi = np.full((prob.m, prob.n), 1.5)
    G, _, _ = prob._joint_limit_rows(Bc, idx, lo, hi)
    assert 0 < G.shape[0] < len(idx) * prob.n  # some rows are needed, not all
    kept = {tuple(r) for r in np.asarray(G.todense())}
    full, f_lo, f_hi = (np.kron(Bc, np.eye(prob.n)),
                        (prob.lower[None, :] - prob.q_dmp[idx]).reshape(-1),
                        (prob.upper[None, :] - prob.q_dmp[idx]).reshape(-1))
    left = [r for r in range(full.shape[0]) if tuple(full[r]) not in kept]
    # B ≥ 0: each row's extremes over the box are at Δ = hi and Δ = lo; and random points.
    for x in [hi.reshape(-1), lo.reshape(-1), *rng.uniform(-1.5, 1.5, (50, prob.m * prob.n))]:
        y = full[left] @ x
        assert np.all(y >= f_lo[left] - 1e-12) and np.all(y <= f_hi[left] + 1e-12)


def test_batched_tcp_jacobians_match_finite_differences():
    planner = _planner(CELLS["top_of_arc"])
    q = planner.query(0)
    dmp = planner.dmp_path(q.q_start, q.q_goal)[::150]
    p, J = repair._tcp_jacobians(planner.tcp_kinematics, planner.tcp_positions, dmp)
    p_fd, J_fd = repair._tcp_jacobians(None, planner.tcp_positions, dmp)
    np.testing.assert_allclose(p, p_fd, atol=1e-12)
    np.testing.assert_allclose(J, J_fd, atol=1e-5)


def test_banded_tcp_hessian_matches_the_dense_sum():
    """Σ_j kron(B_jᵀ B_j, M_j), assembled by bands, equals the dense sum over all (k, l)."""
    planner = _planner(CELLS["top_of_arc"])
    prob = _problem(planner, 0)
    rng = np.random.default_rng(1)
    Bc = prob.B[prob.checks]
    J = rng.normal(size=(len(prob.checks), 3, prob.n))
    M = np.einsum("jai,jab->jib", J, J)  # symmetric blocks, as Jᵀ W J
    dense = np.einsum("jk,jl,jib->kilb", Bc, Bc, M).reshape(prob.m * prob.n, prob.m * prob.n)
    np.testing.assert_allclose(repair._banded_kron_sum(Bc, M), dense, rtol=1e-12, atol=1e-12)
    # the band assumption: no row of B has non-zeros farther apart than the cubic's 4
    nz = [np.flatnonzero(row) for row in prob.B if row.any()]
    assert max(r[-1] - r[0] for r in nz) < repair._BASIS_WIDTH


def test_a_candidate_stops_being_queried_once_it_cannot_be_accepted(monkeypatch):
    """The lazy evaluation of a candidate step gives the full evaluation's accept/reject
    decision (merit below the current point's), and its merit when it completes."""
    planner = _planner(CELLS["top_of_arc"])
    prob = _problem(planner, 0)
    idx = prob.checks
    rng = np.random.default_rng(2)
    queries = []
    at = prob.clear.at
    monkeypatch.setattr(prob.clear, "at", lambda q: queries.append(1) or at(q))
    current = prob.evaluate(0.05 * rng.normal(size=(prob.m, prob.n)), idx)
    order = np.argsort(-current.v)
    saved = 0
    for scale in (0.01, 0.05, 0.2):
        for _ in range(3):
            cand = 0.05 * rng.normal(size=(prob.m, prob.n)) + scale * rng.normal(size=(prob.m,
                                                                                       prob.n))
            queries.clear()
            full = prob.evaluate(cand, idx)
            n_full = len(queries)
            queries.clear()
            lazy = prob.evaluate(cand, idx, above=current.merit, order=order)
            assert (lazy.merit < current.merit) == (full.merit < current.merit)
            if lazy.rows is None:
                assert lazy.merit >= current.merit and len(queries) <= n_full
                saved += n_full - len(queries)
            else:
                assert lazy.merit == pytest.approx(full.merit, rel=1e-12)
                np.testing.assert_allclose(lazy.v, full.v)
    assert saved > 0  # some candidates were rejected early


def test_lazy_bump_amplitudes_choose_as_querying_every_point():
    """_bump picks the smallest amplitude whose worst distance over the window is ≥ margin,
    else the one of largest worst distance — as a brute-force search over every point."""
    planner = _planner(WIDE_DETOUR)
    prob = _problem(planner, 2)
    deep = [j for j in prob.checks if prob.dmp_distance(j) < 0.0]
    s_a, s_b = prob.s[min(deep)], prob.s[max(deep)]
    window = [j for j in prob.checks if s_a - 0.1 <= prob.s[j] <= s_b + 0.1]
    window.sort(key=prob.dmp_distance)
    t = repair.spline_knots(prob.m)
    xi = np.array([t[i + 1:i + 4].mean() for i in range(prob.m + 4)])[2:-2]
    phi = np.exp(-0.5 * ((xi - 0.5 * (s_a + s_b)) / 0.1) ** 2)
    rng = np.random.default_rng(3)
    for scale in (0.3, 1.0, 3.0):  # small bumps free nothing; large ones free the stretch
        v = scale * rng.normal(size=prob.n)
        best, chosen = None, None
        for a in repair.START_AMPLITUDES_M:
            dl = np.clip(a * phi[:, None] * v[None, :], -1.5, 1.5)
            worst = min(prob.clear.min_at(q) for q in prob.path_at(dl, window))
            if best is None or worst > best:
                best, chosen = worst, dl
            if worst >= prob.margin:
                chosen = dl
                break
        np.testing.assert_array_equal(repair._bump(prob, phi, v, window), chosen)


def test_a_path_inside_the_padding_at_a_check_point_is_repaired_without_timing_it(monkeypatch):
    planner = _planner(CELLS["top_of_arc"])
    timed = []
    finish = planner.finish
    monkeypatch.setattr(planner, "finish", lambda *a, **k: timed.append(a[2]) or finish(*a, **k))
    q = planner.query(0)
    dmp = planner.dmp_path(q.q_start, q.q_goal)
    assert planner._repair_problem(dmp).collides_at_checks()
    planned = planner.plan(0, "dmp")
    assert planned.info["repair"]["repaired"]
    assert len(timed) == 1 and timed[0] is planned.path  # only the repaired path was timed


def test_a_free_dmp_path_is_free_at_its_check_points(default_planner):
    for i in range(3):
        q = default_planner.query(i)
        dmp = default_planner.dmp_path(q.q_start, q.q_goal)
        assert not default_planner._repair_problem(dmp).collides_at_checks()
