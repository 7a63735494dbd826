"""TOPPRA re-timing of transport paths within joint and TCP limits, verified independently."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.trajectories import PiecewisePolynomial

from cowlift_drake.errors import LimitViolationError, PlanningError
from cowlift_drake.planning import timing
from cowlift_drake.planning.timing import (
    DEFAULT_JOINT_ACCELERATION_RAD_S2,
    SPEED_TOLERANCE,
    SpeedLimits,
    speed_limits_from_plant,
    time_path,
    verify_limits,
)
from cowlift_drake.workcell import build_workcell_model

#: pick_1 → above pick_1 → midway → above place_1 → place_1 (IK, gripper down; see
#: tests/planning/test_collision.py).
VIAS = np.array(
    [
        [1.148, -0.066, -0.115, 0.0, -1.522, -1.148],
        [1.148, -0.035, 0.252, 0.0, -1.857, -1.148],
        [0.079, -0.246, 0.224, 0.0, -2.042, -0.079],
        [-0.890, 0.302, 0.795, 0.0, -2.063, 0.890],
        [-0.890, 0.210, 0.320, 0.0, -1.681, 0.890],
    ]
)
DATASHEET_SPEED_RAD_S = np.radians([80.0, 80.0, 120.0, 180.0, 180.0, 180.0])


@pytest.fixture(scope="module")
def model():
    return build_workcell_model()


@pytest.fixture(scope="module")
def limits(model):
    return speed_limits_from_plant(model.plant, model.robot)


def dmp_like_path(n: int = 800) -> np.ndarray:
    """A smooth path through the vias, sampled like a DMP rollout (N × 6)."""
    s = np.linspace(0.0, 1.0, len(VIAS))
    spline = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
        s, VIAS.T, np.zeros((6, 1)), np.zeros((6, 1))
    )
    return np.asarray(spline.vector_values(np.linspace(0.0, 1.0, n))).T


def independent_check(model, trajectory, dt=2e-3):
    """Joint speeds by derivative and TCP speed by finite differences of FK (m/s)."""
    plant = model.plant
    context = plant.CreateDefaultContext()
    t = np.arange(trajectory.start_time(), trajectory.end_time(), dt)
    t = np.append(t, trajectory.end_time())
    q = np.asarray(trajectory.vector_values(t)).T
    qd = np.asarray(trajectory.MakeDerivative(1).vector_values(t)).T
    p = np.empty((len(t), 3))
    for k, qk in enumerate(q):
        plant.SetPositions(context, qk)
        p[k] = model.tcp_frame.CalcPoseInWorld(context).translation()
    tcp_speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(t)
    return q, qd, tcp_speed


def assert_within_limits(model, timed, limits, label):
    q, qd, tcp_speed = independent_check(model, timed.trajectory)
    joint_ratio = np.max(np.abs(qd) / limits.joint_velocity_rad_s)
    rep = timed.report
    print(
        f"{label}: T = {timed.duration_s:.2f} s, joint speed ratio {joint_ratio:.4f}, "
        f"TCP {tcp_speed.max():.4f} m/s (report {rep.max_tcp_speed_m_s:.4f}), joint acc ratio "
        f"{rep.max_joint_acceleration_ratio:.3f}, TCP acc {rep.max_tcp_acceleration_m_s2:.3f} "
        f"m/s², path deviation {rep.max_path_deviation_rad:.4f} rad, grid {rep.n_grid_points}"
    )
    assert joint_ratio <= 1.0 + 1e-3
    assert tcp_speed.max() <= 0.20 * (1.0 + 1e-3)
    assert rep.max_tcp_speed_m_s <= 0.20 * (1.0 + 1e-3)
    assert rep.max_joint_speed_ratio == pytest.approx(joint_ratio, rel=1e-2)
    # Time-optimal: the TCP limit is the active one and is reached.
    assert tcp_speed.max() > 0.19
    assert rep.max_tcp_acceleration_m_s2 <= 0.5 * 1.02
    assert rep.max_joint_acceleration_ratio <= 1.02
    # Starts and ends at rest on the path's end points.
    np.testing.assert_allclose(q[0], VIAS[0], atol=1e-9)
    np.testing.assert_allclose(q[-1], VIAS[-1], atol=1e-9)
    np.testing.assert_allclose(qd[0], 0.0, atol=1e-6)
    np.testing.assert_allclose(qd[-1], 0.0, atol=1e-6)
    # No velocity jumps: q̇ is continuous at 2 ms resolution.
    assert np.max(np.abs(np.diff(qd, axis=0))) < 0.02
    return joint_ratio, tcp_speed.max()


def test_limits_from_plant_follow_the_datasheet(model, limits):
    np.testing.assert_allclose(limits.joint_velocity_rad_s, DATASHEET_SPEED_RAD_S, rtol=1e-9)
    np.testing.assert_allclose(limits.joint_acceleration_rad_s2, DEFAULT_JOINT_ACCELERATION_RAD_S2)
    assert (limits.tcp_speed_m_s, limits.tcp_speed_cap_m_s, limits.tcp_acceleration_m_s2) == (
        0.20,
        0.25,
        0.5,
    )
    custom = speed_limits_from_plant(
        model.plant, model.robot, tcp_speed_m_s=0.1, joint_acceleration_rad_s2=np.full(6, 1.0)
    )
    assert custom.tcp_speed_m_s == 0.1
    np.testing.assert_allclose(custom.joint_acceleration_rad_s2, 1.0)


def test_impossible_or_malformed_limits_are_refused(model, limits):
    v, a = limits.joint_velocity_rad_s, limits.joint_acceleration_rad_s2
    with pytest.raises(PlanningError, match="ISO 10218"):
        SpeedLimits(v, a, tcp_speed_m_s=0.2, tcp_speed_cap_m_s=0.3)
    with pytest.raises(PlanningError, match="exceeds the cap"):
        speed_limits_from_plant(
            model.plant, model.robot, tcp_speed_m_s=0.24, tcp_speed_cap_m_s=0.22
        )
    with pytest.raises(PlanningError, match="tcp_acceleration_m_s2"):
        SpeedLimits(v, a, tcp_acceleration_m_s2=-1.0)
    with pytest.raises(PlanningError, match="joint_velocity_rad_s"):
        SpeedLimits(np.array([1.0, np.inf]), np.ones(2))
    with pytest.raises(PlanningError, match="have 6 and 5"):
        SpeedLimits(v, a[:5])
    # A limit raised after construction is caught when timing.
    bad = SpeedLimits(v, a)
    bad.tcp_speed_cap_m_s = 0.5
    with pytest.raises(PlanningError, match="ISO 10218"):
        time_path(model.plant, model.plant.CreateDefaultContext(), model.tcp_frame, VIAS, bad)
    with pytest.raises(PlanningError, match="plant 6"):
        time_path(
            model.plant,
            model.plant.CreateDefaultContext(),
            model.tcp_frame,
            VIAS,
            SpeedLimits(v[:5], a[:5]),
        )


def test_smooth_dmp_like_path_is_timed_within_limits(model, limits):
    context = model.plant.CreateDefaultContext()
    timed = time_path(model.plant, context, model.tcp_frame, dmp_like_path(), limits)
    assert_within_limits(model, timed, limits, "smooth")
    assert timed.report.max_path_deviation_rad < 1e-4  # dense smooth input is kept
    # A 1.4 m transport at 0.2 m/s with lift and lowering: about the paper's 9–12 s.
    assert 8.0 < timed.duration_s < 14.0
    assert timed.path.end_time() == pytest.approx(
        np.linalg.norm(np.diff(dmp_like_path(), axis=0), axis=1).sum(), rel=1e-9
    )


def test_piecewise_linear_path_with_corners_is_timed_within_limits(model, limits):
    context = model.plant.CreateDefaultContext()
    timed = time_path(model.plant, context, model.tcp_frame, VIAS, limits)
    assert_within_limits(model, timed, limits, "corners")
    # Corners are rounded within about the resampling step (0.02 rad).
    assert 1e-4 < timed.report.max_path_deviation_rad < 0.02
    # The trajectory passes close to every via (the corners).
    q = np.asarray(timed.trajectory.vector_values(np.linspace(0.0, timed.duration_s, 4001))).T
    for via in VIAS:
        assert np.min(np.linalg.norm(q - via, axis=1)) < 0.02


def test_sharp_joint_space_corners_and_slow_accelerations(model):
    """90° corners in joint space with 0.3 rad/s² joints: no velocity jump, limits verified."""
    zigzag = np.array(
        [
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            [0.8, 0.0, 0.0, 0.0, 0.0, 0.0],
            [0.8, 0.4, 0.0, 0.0, 0.0, 0.0],
            [0.0, 0.4, 0.0, 1.2, 0.0, 0.0],
        ]
    )
    limits = speed_limits_from_plant(
        model.plant, model.robot, joint_acceleration_rad_s2=np.full(6, 0.3)
    )
    context = model.plant.CreateDefaultContext()
    timed = time_path(model.plant, context, model.tcp_frame, zigzag, limits)
    rep = timed.report
    print(
        f"zigzag: T = {timed.duration_s:.2f} s, joint speed ratio {rep.max_joint_speed_ratio:.4f}, "
        f"TCP {rep.max_tcp_speed_m_s:.4f} m/s, joint acc ratio "
        f"{rep.max_joint_acceleration_ratio:.4f}, grid {rep.n_grid_points}"
    )
    _, qd, tcp_speed = independent_check(model, timed.trajectory)
    assert np.max(np.abs(qd) / limits.joint_velocity_rad_s) <= 1.0 + 1e-3
    assert tcp_speed.max() <= 0.20 * (1.0 + 1e-3)
    assert rep.max_joint_acceleration_ratio <= 1.02
    assert np.max(np.abs(np.diff(qd, axis=0))) < 0.01  # continuous velocity through corners
    # At each corner the moving joint hands over to the next: both are slow there.
    for corner in zigzag[1:-1]:
        t = np.linspace(0.0, timed.duration_s, 20001)
        q = np.asarray(timed.trajectory.vector_values(t)).T
        k = int(np.argmin(np.linalg.norm(q - corner, axis=1)))
        speed = np.linalg.norm(timed.trajectory.EvalDerivative(t[k], 1))
        assert speed < 0.15


def test_slower_tcp_speed_takes_longer(model, limits):
    context = model.plant.CreateDefaultContext()
    fast = time_path(model.plant, context, model.tcp_frame, dmp_like_path(), limits)
    slow_limits = speed_limits_from_plant(model.plant, model.robot, tcp_speed_m_s=0.1)
    slow = time_path(model.plant, context, model.tcp_frame, dmp_like_path(), slow_limits)
    assert slow.report.max_tcp_speed_m_s <= 0.1 * (1 + 1e-3)
    assert 1.6 < slow.duration_s / fast.duration_s < 2.05


def test_verify_limits_refuses_a_too_fast_trajectory(model, limits):
    context = model.plant.CreateDefaultContext()
    timed = time_path(model.plant, context, model.tcp_frame, dmp_like_path(), limits)
    t = np.linspace(0.0, timed.duration_s, 400)
    q = np.asarray(timed.trajectory.vector_values(t))
    # The same motion in 80 % of the time: 25 % faster than allowed at the TCP.
    rushed = PiecewisePolynomial.CubicShapePreserving(0.8 * t, q, zero_end_point_derivatives=True)
    with pytest.raises(LimitViolationError, match="TCP speed"):
        verify_limits(model.plant, context, model.tcp_frame, rushed, limits)
    report = verify_limits(
        model.plant, context, model.tcp_frame, rushed, limits, raise_on_violation=False
    )
    assert report.max_tcp_speed_ratio == pytest.approx(1.25, rel=0.03)
    assert any("TCP speed" in v for v in report.violations)
    # Joint speed violation with a generous TCP budget is named by joint.
    very_rushed = PiecewisePolynomial.CubicShapePreserving(
        0.02 * t, q, zero_end_point_derivatives=True
    )
    with pytest.raises(LimitViolationError, match=r"joint \d speed"):
        verify_limits(model.plant, context, model.tcp_frame, very_rushed, limits)


def test_bad_paths_are_refused(model, limits):
    context = model.plant.CreateDefaultContext()
    with pytest.raises(PlanningError, match="shape"):
        time_path(model.plant, context, model.tcp_frame, VIAS[:, :5], limits)
    with pytest.raises(PlanningError, match="zero length"):
        time_path(model.plant, context, model.tcp_frame, np.array([VIAS[0], VIAS[0]]), limits)
    outside = VIAS.copy()
    outside[2, 2] = 5.0  # J3 range is ±270° = ±4.712 rad
    with pytest.raises(PlanningError, match="row 2, joint 3"):
        time_path(model.plant, context, model.tcp_frame, outside, limits)
    with pytest.raises(PlanningError, match="not finite"):
        time_path(
            model.plant, context, model.tcp_frame, np.vstack([VIAS, np.full(6, np.nan)]), limits
        )


def test_trajectory_is_twice_differentiable(model, limits):
    context = model.plant.CreateDefaultContext()
    timed = time_path(model.plant, context, model.tcp_frame, VIAS, limits)
    t = np.linspace(0.0, timed.duration_s, 501)
    qdd = np.asarray(timed.trajectory.MakeDerivative(2).vector_values(t))
    assert np.all(np.isfinite(qdd))
    assert np.max(np.abs(qdd)) <= math.sqrt(6) * np.max(DEFAULT_JOINT_ACCELERATION_RAD_S2)


def test_wrist_rotation_is_limited_by_the_joint_speed_and_the_handle(model, limits):
    """Turning J6 only: the TCP (on the J6 axis) stays put, J6 runs at its speed limit; with the
    handle frame limited too, the lip's far end keeps to 0.2 m/s."""
    q0 = np.array([0.0, 0.3, 0.3, 0.0, -1.6, 0.0])
    q1 = q0 + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 3.0])
    path = np.array([q0, q1])
    context = model.plant.CreateDefaultContext()
    timed = time_path(model.plant, context, model.tcp_frame, path, limits)
    rep = timed.report
    print(
        f"J6 only: T = {timed.duration_s:.2f} s, joint speed ratio {rep.max_joint_speed_ratio:.4f}"
    )
    assert 0.99 < rep.max_joint_speed_ratio <= 1.0 + 1e-3
    assert rep.max_tcp_speed_m_s < 1e-6
    guarded = time_path(
        model.plant,
        context,
        model.tcp_frame,
        path,
        limits,
        extra_speed_frames=[model.handle_frame],
    )
    assert guarded.report.max_extra_frame_speed_m_s <= 0.20 * (1 + 1e-3)
    assert guarded.report.max_extra_frame_speed_m_s > 0.19
    # The handle is ~0.44 m from the J6 axis: 3 rad at 0.2 m/s takes ≥ 0.44·3/0.2 ≈ 6.6 s.
    assert guarded.duration_s > 6.0 > timed.duration_s


def _tcp_speeds_by_drake(model, trajectory, times):
    """‖J_v(q) q̇‖ at ``times``, one Drake call per sample (independent of verify_limits)."""
    plant = model.plant
    context = plant.CreateDefaultContext()
    world = plant.world_frame()
    out = []
    for t in times:
        q = trajectory.value(t)[:, 0]
        qd = trajectory.EvalDerivative(t, 1)[:, 0]
        plant.SetPositions(context, q)
        J = plant.CalcJacobianTranslationalVelocity(
            context, JacobianWrtVariable.kV, model.tcp_frame, np.zeros(3), world, world
        )
        out.append(np.linalg.norm(J @ qd))
    return np.array(out)


def _with_speed_bump(timed, t_center, height, width_s=0.02, dt=1e-3):
    """q(t) = path(σ(t)) with σ̇ = ṡ (1 + height·exp(−((t − t_c)/w)²)): a short TCP speed peak."""
    s_of_t, path = timed.time_scaling, timed.path
    t = np.arange(0.0, timed.duration_s, dt)
    t = np.append(t, timed.duration_s)
    sd = np.asarray(s_of_t.MakeDerivative(1).vector_values(t))[0]
    sd = sd * (1.0 + height * np.exp(-(((t - t_center) / width_s) ** 2)))
    sigma = np.concatenate([[0.0], np.cumsum(0.5 * (sd[1:] + sd[:-1]) * np.diff(t))])
    sigma = np.minimum(sigma, path.end_time())
    q = np.asarray(path.vector_values(sigma))
    qd = np.asarray(path.MakeDerivative(1).vector_values(sigma)) * sd
    return PiecewisePolynomial.CubicHermite(t, q, qd)


def test_a_tcp_speed_peak_between_coarse_samples_is_refused(model, limits):
    """Verification samples coarsely only where the speed certificate allows: a 3 % TCP speed
    peak lasting ~50 ms between two samples 0.2 s apart is found (and refused), while the same
    trajectory without the peak passes with the same coarse sampling."""
    context = model.plant.CreateDefaultContext()
    timed = time_path(model.plant, context, model.tcp_frame, dmp_like_path(), limits)
    n_coarse = 51
    coarse = np.linspace(0.0, timed.duration_s, n_coarse)
    # A peak centred between two coarse samples where the TCP cruises at its limit.
    cruise = _tcp_speeds_by_drake(model, timed.trajectory, coarse)
    k = int(np.argmax(cruise[1:-2] * cruise[2:-1])) + 1
    t_peak = coarse[k] + 0.45 * (coarse[k + 1] - coarse[k])  # off the refinement grid
    bumped = _with_speed_bump(timed, t_peak, height=0.03)
    smooth = _with_speed_bump(timed, t_peak, height=0.0)
    # The coarse samples alone see nothing: every sampled TCP speed is within the limit ...
    at_coarse = _tcp_speeds_by_drake(model, bumped, coarse)
    assert at_coarse.max() <= limits.tcp_speed_m_s
    # ... but the peak is there, above the limit and its tolerance.
    fine = np.linspace(coarse[k], coarse[k + 1], 201)
    assert _tcp_speeds_by_drake(model, bumped, fine).max() > limits.tcp_speed_m_s * 1.01
    with pytest.raises(LimitViolationError, match="TCP speed"):
        verify_limits(model.plant, context, model.tcp_frame, bumped, limits, n_samples=n_coarse)
    with pytest.raises(LimitViolationError, match="TCP speed"):
        verify_limits(model.plant, context, model.tcp_frame, bumped, limits)
    report = verify_limits(
        model.plant, context, model.tcp_frame, smooth, limits, n_samples=n_coarse
    )
    assert report.max_tcp_speed_m_s <= limits.tcp_speed_m_s * (1.0 + 1e-3)
    assert report.n_samples > n_coarse  # refined where the speed is close to its limit


def test_the_iso_cap_is_never_exceeded_even_within_the_tolerance(model):
    """With the nominal TCP speed at the 0.25 m/s cap, 0.05 % over the cap is refused although it
    is inside the relative tolerance of the nominal speed."""
    cap_limits = speed_limits_from_plant(model.plant, model.robot, tcp_speed_m_s=0.25)
    context = model.plant.CreateDefaultContext()
    timed = time_path(model.plant, context, model.tcp_frame, dmp_like_path(), cap_limits)
    assert 0.248 < timed.report.max_tcp_speed_m_s <= 0.25
    t = np.linspace(0.0, timed.duration_s, 2000)
    q = np.asarray(timed.trajectory.vector_values(t))
    qd = np.asarray(timed.trajectory.MakeDerivative(1).vector_values(t))
    peak = timed.report.max_tcp_speed_m_s
    factor = 0.25 * 1.0005 / peak  # the peak lands 0.05 % over the cap
    faster = PiecewisePolynomial.CubicHermite(t / factor, q, qd * factor)
    report = verify_limits(model.plant, context, model.tcp_frame, faster, cap_limits,
                           raise_on_violation=False)
    assert 0.25 < report.max_tcp_speed_m_s < 0.25 * (1.0 + SPEED_TOLERANCE)
    assert any("cap 0.2500" in v for v in report.violations)


def test_batched_and_per_sample_verification_agree(model, limits):
    """The batched kinematics measure the same extremes as Drake per sample (the fallback)."""
    context = model.plant.CreateDefaultContext()
    timed = time_path(model.plant, context, model.tcp_frame, VIAS, limits)
    fast = timed.report
    slow = verify_limits(model.plant, context, model.tcp_frame, timed.trajectory, limits,
                         kinematics=None)
    per_sample = timing._verify(
        timing._Sampler(model.plant, context, [model.tcp_frame], None, timed.trajectory),
        timed.trajectory, limits, None, True, False,
    )
    for rep in (slow, per_sample):
        assert rep.max_tcp_speed_m_s == pytest.approx(fast.max_tcp_speed_m_s, rel=1e-9)
        assert rep.max_tcp_acceleration_m_s2 == pytest.approx(fast.max_tcp_acceleration_m_s2,
                                                              rel=1e-9)
        assert rep.max_joint_acceleration_ratio == pytest.approx(
            fast.max_joint_acceleration_ratio, rel=1e-9)
