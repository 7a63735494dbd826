"""Tests of cowlift_drake.dmp.primitive: reproduction, generalization, the g ≈ y0 case, rollout/step
agreement, accuracy against an independent integrator, files, bad input, and properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from cowlift_drake.dmp.demo import minimum_jerk, minimum_jerk_demo
from cowlift_drake.dmp.primitive import (
    FILE_VERSION,
    Dmp,
    DmpState,
    basis_centers_widths,
    demo_derivatives,
    foh_matrices,
    phase,
)
from cowlift_drake.errors import CowliftError, DemoError, DmpError

Q_START = np.array([0.0, -0.3, 0.5, 0.0, 0.8, -0.2])
Q_GOAL = np.array([1.2, 0.2, -0.4, 0.01, 0.3, 0.9])
BUMP = np.array([0.3, 0.25, -0.2, 0.3, 0.1, 0.15])
NAMES = ("J1", "J2", "J3", "J4", "J5", "J6")


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2)))


@pytest.fixture(scope="module")
def demo6():
    """The issue's workload: 6 DoF, 10 s, 2000 samples, a via-point bump."""
    return minimum_jerk_demo(
        Q_START, Q_GOAL, duration_s=10.0, n_samples=2000, bump_rad=BUMP, joint_names=NAMES
    )


@pytest.fixture(scope="module")
def dmp6(demo6):
    return Dmp.from_demo(demo6, n_basis=50)


# ------------------------------------------------------------------------------ equations
def test_basis_and_phase_follow_the_documented_rule():
    c, h = basis_centers_widths(5, math.log(100.0))
    assert c[0] == 1.0
    assert c[-1] == pytest.approx(0.01, rel=1e-12)  # x(τ) = 0.01 with the default α_x
    np.testing.assert_allclose(c, np.exp(-math.log(100.0) * np.arange(5) / 4), rtol=1e-15)
    np.testing.assert_allclose(h[:-1], 1.0 / np.diff(c) ** 2, rtol=1e-15)
    assert h[-1] == h[-2]
    assert phase(10.0, 10.0, math.log(100.0)) == pytest.approx(0.01, rel=1e-12)
    assert phase(0.0, 10.0, 3.0) == 1.0


def test_defaults(dmp6, demo6):
    assert dmp6.alpha_y == 25.0
    assert dmp6.beta_y == 25.0 / 4.0
    assert dmp6.alpha_x == pytest.approx(math.log(100.0))
    assert dmp6.formulation == "robust"
    assert dmp6.fit_info["regression"] == "least_squares"
    assert dmp6.fit_info["smoothing_window_s"] == pytest.approx(0.1)
    assert dmp6.duration_s == pytest.approx(10.0)
    assert dmp6.n_joints == 6 and dmp6.n_basis == 50
    assert dmp6.joint_names == NAMES
    np.testing.assert_allclose(dmp6.y0, demo6.q[0], atol=1e-5)
    np.testing.assert_allclose(dmp6.goal, demo6.q[-1], atol=1e-5)


def test_foh_matrices_match_the_matrix_exponential():
    for beta_y in (25.0 / 4.0, 2.0, 20.0):  # critically, over- and under-damped
        tau, dt = 7.0, 0.004
        phi, g1, g2 = foh_matrices(dt, tau, 25.0, beta_y)
        a = np.array([[0.0, 1.0], [-25.0 * beta_y / tau**2, -25.0 / tau]])
        big = np.zeros((4, 4))
        big[:2, :2] = a * dt
        big[1, 2] = dt
        big[2, 3] = 1.0
        e = expm(big)
        np.testing.assert_allclose(phi[0], e[:2, :2], atol=1e-15)
        np.testing.assert_allclose(g1[0], e[:2, 2], atol=1e-15)
        np.testing.assert_allclose(g2[0], e[:2, 3], atol=1e-13)


# ------------------------------------------------------------------------------ reproduction
@pytest.mark.parametrize("formulation", ["robust", "paper"])
def test_reproduction_rmse_on_the_issue_workload(demo6, formulation):
    dmp = Dmp.from_demo(demo6, n_basis=50, formulation=formulation)
    roll = dmp.rollout(demo6.t_s)
    np.testing.assert_array_equal(roll.t_s, demo6.t_s)
    error = rmse(roll.y, demo6.q)
    assert error <= 1.5e-4, error
    assert error <= 1e-5  # measured 1.5e-6 rad
    assert np.max(np.abs(roll.y[-1] - demo6.q[-1])) <= 1e-5
    assert np.max(np.abs(roll.yd[-1])) <= 1e-4


def test_lwr_is_the_papers_equation_6(demo6):
    """With regression='lwr' each weight is w_i = Σψ_i s f_d / Σψ_i s² (trapezoid-weighted)."""
    dmp = Dmp.from_demo(demo6, n_basis=30, formulation="paper", regression="lwr")
    t = demo6.t_s - demo6.t_s[0]
    y, yd, ydd = demo_derivatives(t, demo6.q, dmp.fit_info["smoothing_window_s"])
    tau, ay, by = dmp.duration_s, dmp.alpha_y, dmp.beta_y
    g, y0 = y[-1], y[0]
    f_d = tau**2 * ydd - ay * (by * (g - y) - tau * yd)
    x = np.exp(-dmp.alpha_x * t / tau)
    dt = np.diff(t)
    q = np.concatenate(([dt[0] / 2], (dt[:-1] + dt[1:]) / 2, [dt[-1] / 2]))
    for j in range(6):
        s = x * (g[j] - y0[j])
        for i in (0, 7, 29):
            psi = np.exp(-dmp.widths[i] * (x - dmp.centers[i]) ** 2)
            expected = np.sum(q * psi * s * f_d[:, j]) / np.sum(q * psi * s * s)
            assert dmp.weights[i, j] == pytest.approx(expected, rel=1e-9)
    # the documented accuracy of the paper's LWR on this workload (smoothing bias of the kernels)
    lwr50 = Dmp.from_demo(demo6, n_basis=50, regression="lwr")
    error = rmse(lwr50.rollout(demo6.t_s).y, demo6.q)
    assert 1e-3 < error < 5e-3, error


def test_uneven_time_stamps_and_clock_offset():
    rng = np.random.default_rng(3)
    base = np.linspace(0.0, 8.0, 1600)
    t = base + rng.uniform(-0.4, 0.4, base.size) * 0.005
    t[0], t[-1] = 0.0, 8.0
    s = t / 8.0
    shape = np.where(np.abs(s - 0.5) < 0.3, (1 - ((s - 0.5) / 0.3) ** 2) ** 5, 0.0)
    q = np.stack([0.2 + 0.9 * minimum_jerk(s) + 0.25 * shape, -0.5 * minimum_jerk(s)], axis=1)
    t_clock = t + 1234.5  # a recorder's clock
    dmp = Dmp.fit(t_clock, q, n_basis=50)
    assert dmp.duration_s == pytest.approx(8.0)
    roll = dmp.rollout(t_clock)  # the DMP starts at t_s[0]
    assert rmse(roll.y, q) <= 1.5e-4


def test_noisy_demo_needs_the_default_smoothing(demo6):
    rng = np.random.default_rng(7)
    noisy = demo6.q + 1e-4 * rng.standard_normal(demo6.q.shape)
    smoothed = Dmp.fit(demo6.t_s, noisy)
    raw = Dmp.fit(demo6.t_s, noisy, smoothing_window_s=0.0)
    err_smoothed = rmse(smoothed.rollout(demo6.t_s).y, demo6.q)
    err_raw = rmse(raw.rollout(demo6.t_s).y, demo6.q)
    assert err_smoothed <= 5e-4, err_smoothed  # measured ≈ 1.1e-4 rad
    assert err_raw > 20 * err_smoothed, (err_raw, err_smoothed)


def test_demo_derivatives_on_uneven_grid():
    rng = np.random.default_rng(5)
    t = np.sort(np.concatenate(([0.0, math.pi], rng.uniform(0.0, math.pi, 800))))
    q = np.stack([np.sin(t), 2.0 * np.sin(t)], axis=1)  # ÿ = 0 at both ends (natural spline)
    y, yd, ydd = demo_derivatives(t, q, 0.0)
    np.testing.assert_allclose(y, q, atol=1e-12)  # window 0 interpolates
    np.testing.assert_allclose(yd[:, 0], np.cos(t), atol=1e-4)
    np.testing.assert_allclose(ydd[:, 1], -2.0 * np.sin(t), atol=2e-3)
    y_s, _, ydd_s = demo_derivatives(t, q, 0.05)
    assert np.max(np.abs(y_s - q)) < 1e-5  # slow content passes the smoothing spline
    np.testing.assert_allclose(ydd_s[:, 0], -np.sin(t), atol=5e-3)


# ------------------------------------------------------------------------------ generalization
@pytest.mark.parametrize(("start_frac", "goal_frac"), [(0.0, 0.1), (0.0, -0.1), (0.05, 0.1)])
def test_generalization_reaches_new_goal_and_keeps_shape(demo6, dmp6, start_frac, goal_frac):
    """A moderate change: the goal (and start) move by a fraction of each joint's range of motion
    in the demo (0.03–0.12 rad here), alternating in sign over the joints."""
    motion = np.ptp(demo6.q, axis=0) * np.array([1, -1, 1, -1, 1, -1])
    y0_new = dmp6.y0 + start_frac * motion
    goal_new = dmp6.goal + goal_frac * motion
    t_end = dmp6.settle_time_s(y0_new, goal_new, tol_rad=2e-4)
    assert dmp6.duration_s < t_end < 2.5 * dmp6.duration_s
    roll = dmp6.rollout(y0=y0_new, goal=goal_new, t_end_s=t_end)
    np.testing.assert_allclose(roll.y[0], y0_new, atol=1e-15)
    assert np.max(np.abs(roll.y[-1] - goal_new)) <= 1e-3
    assert np.max(np.abs(roll.yd[-1])) <= 1e-3
    # shape over the movement [0, τ]: correlation of the normalized profiles per joint
    own = dmp6.rollout(dt_s=0.001)
    moved = dmp6.rollout(y0=y0_new, goal=goal_new, dt_s=0.001)
    for j in range(6):
        a = (own.y[:, j] - own.y[:, j].mean()) / own.y[:, j].std()
        b = (moved.y[:, j] - moved.y[:, j].mean()) / moved.y[:, j].std()
        corr = float(np.mean(a * b))
        assert corr >= 0.99, (j, corr)


def test_robust_rollout_is_the_demo_plus_a_phase_blend(dmp6):
    """Linearity: y_new = y_demo + Δg − (Δg − Δy0) z, z the unit response (module docstring)."""
    dy0 = np.array([0.1, 0.0, -0.2, 0.05, 0.0, 0.3])
    dg = np.array([-0.2, 0.4, 0.0, 0.05, 0.1, -0.1])
    own = dmp6.rollout(dt_s=0.002, t_end_s=15.0)
    moved = dmp6.rollout(y0=dmp6.y0 + dy0, goal=dmp6.goal + dg, dt_s=0.002, t_end_s=15.0)
    unit = Dmp(weights=np.zeros((50, 1)), y0=[1.0], goal=[0.0], duration_s=dmp6.duration_s)
    z = unit.rollout(dt_s=0.002, t_end_s=15.0).y
    np.testing.assert_allclose(moved.y, own.y + dg - (dg - dy0) * z, atol=1e-10)


def test_paper_form_is_an_exact_rescaling(demo6):
    dmp = Dmp.from_demo(demo6, formulation="paper")
    y0_new = dmp.y0 + 0.1
    goal_new = dmp.goal + np.array([0.2, 0.1, -0.1, 0.0, 0.05, 0.3])
    own = dmp.rollout(dt_s=0.002)
    moved = dmp.rollout(y0=y0_new, goal=goal_new, dt_s=0.002)
    k = (goal_new - y0_new) / (dmp.goal - dmp.y0)
    np.testing.assert_allclose(moved.y, y0_new + k * (own.y - dmp.y0), atol=1e-9)
    assert np.max(np.abs(moved.y[-1] - goal_new)) <= 1e-3
    assert dmp.settle_time_s(y0_new, goal_new) == dmp.duration_s


def test_g_close_to_y0_robust_stays_near_min_jerk_paper_blows_up():
    """A joint with g − y0 = 0.01 rad and a 0.3 rad bump, regenerated to g' − y0 = ±0.5 rad."""
    demo = minimum_jerk_demo([0.2], [0.21], duration_s=10.0, n_samples=2000, bump_rad=[0.3])
    robust = Dmp.from_demo(demo, formulation="robust")
    paper = Dmp.from_demo(demo, formulation="paper")
    for delta in (0.5, -0.5):
        goal = robust.y0 + delta
        t_end = robust.settle_time_s(goal=goal)
        roll = robust.rollout(goal=goal, t_end_s=t_end, dt_s=0.002)
        straight = robust.y0[0] + delta * minimum_jerk(roll.t_s / robust.duration_s)
        deviation = np.max(np.abs(roll.y[:, 0] - straight))
        assert deviation <= 1.0, deviation
        assert deviation < 0.5  # measured 0.45 / 0.15 rad: the 0.3 rad bump ± the phase lag
        assert abs(roll.y[-1, 0] - goal[0]) <= 1e-3
        # the bump keeps its sign: the path rises above the straight line near the via point
        rise = roll.y[:, 0] - straight
        assert rise.max() > 0.1
        assert abs(roll.t_s[np.argmax(rise)] - 4.5) < 0.5

        bad = paper.rollout(goal=paper.y0 + delta, dt_s=0.002)
        straight_p = paper.y0[0] + delta * minimum_jerk(bad.t_s / paper.duration_s)
        dev_p = bad.y[:, 0] - straight_p
        assert np.max(np.abs(dev_p)) > 10.0  # the bump is scaled by 0.5/0.01 = 50: ≈ 15 rad
        # and mirrored when the new goal is on the other side of the start
        assert np.sign(dev_p[np.argmax(np.abs(dev_p))]) == np.sign(delta)


# ------------------------------------------------------------------------------ rollout / step
def test_step_function_matches_batch_rollout(dmp6):
    y0_new, goal_new, tau = dmp6.y0 - 0.1, dmp6.goal + 0.2, 12.0
    roll = dmp6.rollout(y0=y0_new, goal=goal_new, tau=tau, dt_s=0.001)
    dt = float(roll.t_s[1] - roll.t_s[0])
    state = dmp6.initial_state(y0_new, goal_new, tau)
    ys, yds = [state.y], [state.yd]
    for _ in range(roll.t_s.size - 1):
        state = dmp6.step(state, dt)
        ys.append(state.y)
        yds.append(state.yd)
    assert state.t_s == pytest.approx(tau)
    assert state.x == pytest.approx(roll.x[-1])
    assert np.max(np.abs(np.array(ys) - roll.y)) <= 1e-6  # measured ≈ 2e-11
    assert np.max(np.abs(np.array(yds) - roll.yd)) <= 1e-6
    acc = dmp6.acceleration(state.t_s, state.y, state.yd, y0=y0_new, goal=goal_new, tau=tau)
    np.testing.assert_allclose(acc, roll.ydd[-1], atol=1e-9)


def test_batch_rollout_against_an_independent_integrator(dmp6):
    y0_new, goal_new = dmp6.y0 + 0.1, dmp6.goal - 0.2

    def rhs(t, s):
        return np.concatenate([s[6:], dmp6.acceleration(t, s[:6], s[6:], y0=y0_new, goal=goal_new)])

    sol = solve_ivp(
        rhs, (0.0, 15.0), np.concatenate([y0_new, np.zeros(6)]), method="DOP853",
        rtol=1e-11, atol=1e-12, dense_output=True,
    )  # fmt: skip
    roll = dmp6.rollout(y0=y0_new, goal=goal_new, dt_s=0.001, t_end_s=15.0)
    ref = sol.sol(roll.t_s).T
    assert np.max(np.abs(roll.y - ref[:, :6])) <= 1e-6  # measured ≈ 4e-8 rad at 1 kHz
    assert np.max(np.abs(roll.yd - ref[:, 6:])) <= 1e-6
    # an uneven grid with the same spacing, rolled out by the per-step path
    rng = np.random.default_rng(11)
    t_uneven = np.cumsum(np.concatenate(([0.0], rng.uniform(0.0005, 0.0015, 14000))))
    t_uneven = t_uneven[t_uneven <= 15.0]
    uneven = dmp6.rollout(t_uneven, y0=y0_new, goal=goal_new)
    assert np.max(np.abs(uneven.y - sol.sol(t_uneven).T[:, :6])) <= 1e-6
    # stepping with the same uneven steps gives the same result
    state = dmp6.initial_state(y0_new, goal_new)
    for dt in np.diff(t_uneven[:300]):
        state = dmp6.step(state, float(dt))
    np.testing.assert_allclose(state.y, uneven.y[299], atol=1e-12)


def test_ydd_and_x_outputs_are_consistent(dmp6):
    roll = dmp6.rollout(dt_s=0.001)
    np.testing.assert_allclose(roll.x, np.exp(-dmp6.alpha_x * roll.t_s / dmp6.duration_s))
    # velocity is the derivative of position, acceleration that of velocity
    np.testing.assert_allclose(np.gradient(roll.y, roll.t_s, axis=0)[1:-1], roll.yd[1:-1],
                               atol=2e-6)  # fmt: skip
    np.testing.assert_allclose(np.gradient(roll.yd, roll.t_s, axis=0)[1:-1], roll.ydd[1:-1],
                               atol=2e-4)  # fmt: skip


def test_temporal_scaling_stretches_the_same_path(dmp6):
    fast = dmp6.rollout(dt_s=0.002)
    slow = dmp6.rollout(tau=2.0 * dmp6.duration_s, dt_s=0.004)
    np.testing.assert_allclose(slow.t_s, 2.0 * fast.t_s)
    np.testing.assert_allclose(slow.y, fast.y, atol=1e-10)
    np.testing.assert_allclose(slow.yd, 0.5 * fast.yd, atol=1e-10)


def test_default_grid(dmp6):
    roll = dmp6.rollout(dt_s=0.003)  # 10 s is not a multiple of 3 ms: largest step that fits
    assert roll.t_s[0] == 0.0 and roll.t_s[-1] == pytest.approx(10.0)
    steps = np.diff(roll.t_s)
    assert np.all(steps <= 0.003 + 1e-15)
    np.testing.assert_allclose(steps, steps[0], rtol=1e-9)
    single = dmp6.rollout([2.0])
    np.testing.assert_array_equal(single.y[0], dmp6.y0)


def test_stays_on_goal_after_tau(dmp6):
    roll = dmp6.rollout(dt_s=0.005, t_end_s=30.0)
    tail = roll.t_s >= dmp6.duration_s
    assert np.max(np.abs(roll.y[tail] - dmp6.goal)) <= 1e-4  # measured ≈ 4e-5 rad
    assert np.all(np.isfinite(roll.y))


# ------------------------------------------------------------------------------ files
def test_save_load_round_trip(tmp_path, dmp6):
    path = tmp_path / "demo.dmp.npz"
    dmp6.save(path)
    assert [p.name for p in tmp_path.iterdir()] == ["demo.dmp.npz"]  # no temporary left
    loaded = Dmp.load(path)
    np.testing.assert_array_equal(loaded.weights, dmp6.weights)
    np.testing.assert_array_equal(loaded.y0, dmp6.y0)
    np.testing.assert_array_equal(loaded.goal, dmp6.goal)
    assert loaded.joint_names == dmp6.joint_names
    assert loaded.formulation == dmp6.formulation
    assert loaded.fit_info == dmp6.fit_info
    assert (loaded.alpha_y, loaded.beta_y, loaded.alpha_x, loaded.duration_s) == (
        dmp6.alpha_y, dmp6.beta_y, dmp6.alpha_x, dmp6.duration_s
    )  # fmt: skip
    np.testing.assert_array_equal(loaded.rollout(dt_s=0.01).y, dmp6.rollout(dt_s=0.01).y)
    with np.load(path) as data:
        assert int(data["version"]) == FILE_VERSION
        assert str(data["format"]) == "cowlift_dmp"


def _rewrite(src, dst, **changes):
    with np.load(src) as data:
        contents = {k: data[k] for k in data.files}
    for key, value in changes.items():
        if value is None:
            contents.pop(key)
        else:
            contents[key] = value
    np.savez(dst, **contents)


def test_load_rejects_bad_files(tmp_path, dmp6):
    good = tmp_path / "good.npz"
    dmp6.save(good)
    cases = {
        "version.npz": ({"version": np.array(FILE_VERSION + 1)}, "version 2 is not supported"),
        "nokey.npz": ({"weights": None}, "missing key 'weights'"),
        "format.npz": ({"format": np.array("other")}, "format is 'other'"),
        "nan.npz": ({"weights": np.full((50, 6), np.nan)}, "must be finite"),
        "names.npz": ({"joint_names": np.array(["a", "b"])}, "2 joint names given for 6"),
        "basis.npz": ({"centers": np.ones(50)}, "'centers' do not match"),
    }
    for name, (changes, message) in cases.items():
        _rewrite(good, tmp_path / name, **changes)
        with pytest.raises(DmpError, match=message) as info:
            Dmp.load(tmp_path / name)
        assert name in str(info.value)
    (tmp_path / "junk.npz").write_text("not a zip")
    with pytest.raises(DmpError, match=r"junk\.npz: not a DMP"):
        Dmp.load(tmp_path / "junk.npz")
    with pytest.raises(DmpError, match="no such DMP file"):
        Dmp.load(tmp_path / "missing.npz")


# ------------------------------------------------------------------------------ bad input
def _demo_arrays(n_samples=200, n_joints=3):
    t = np.linspace(0.0, 2.0, n_samples)
    q = np.outer(minimum_jerk(t / 2.0), np.arange(1, n_joints + 1) * 0.3)
    return t, q


@pytest.mark.parametrize(
    ("mutate", "error", "message"),
    [
        (lambda t, q: q.__setitem__((17, 1), np.nan), DemoError, r"sample 17: joint 'j2' is nan"),
        (lambda t, q: q.__setitem__((3, 2), np.inf), DemoError, r"sample 3: joint 'j3' is inf"),
        (lambda t, q: t.__setitem__(40, np.nan), DemoError, r"sample 40: time stamp t_s is nan"),
        (lambda t, q: t.__setitem__(12, t[11]), DemoError, r"sample 12: .*\(duplicated\)"),
        (lambda t, q: t.__setitem__(12, t[10]), DemoError, r"sample 12: .*\(decreasing\)"),
    ],
)
def test_fit_rejects_bad_samples(mutate, error, message):
    t, q = _demo_arrays()
    mutate(t, q)
    with pytest.raises(error, match=message):
        Dmp.fit(t, q, n_basis=20)


def test_fit_rejects_bad_parameters():
    t, q = _demo_arrays()
    with pytest.raises(DemoError, match="30 samples; at least 50 are needed"):
        Dmp.fit(t[:30], q[:30], n_basis=50)
    with pytest.raises(DemoError, match="200 time stamps but 199 joint samples"):
        Dmp.fit(t, q[:-1])
    with pytest.raises(DemoError, match=r"\(N samples, n joints\)"):
        Dmp.fit(t, q[:, 0])
    for n_basis in (1, 0, -3):
        with pytest.raises(DmpError, match="n_basis must be >= 2"):
            Dmp.fit(t, q, n_basis=n_basis)
    with pytest.raises(DmpError, match="n_basis must be an integer"):
        Dmp.fit(t, q, n_basis=2.5)
    with pytest.raises(DmpError, match="formulation must be one of"):
        Dmp.fit(t, q, formulation="ijspeert")
    with pytest.raises(DmpError, match="regression must be one of"):
        Dmp.fit(t, q, regression="gmr")
    for name in ("alpha_y", "beta_y", "alpha_x"):
        with pytest.raises(DmpError, match=f"{name} must be finite and > 0"):
            Dmp.fit(t, q, **{name: -1.0})
    with pytest.raises(DmpError, match="smoothing_window_s must be finite and >= 0"):
        Dmp.fit(t, q, smoothing_window_s=-0.1)
    with pytest.raises(DemoError, match="2 joint names for 3 joint columns"):
        Dmp.fit(t, q, joint_names=["a", "b"])
    flat = q.copy()
    flat[:, 1] = 0.4
    with pytest.raises(DmpError, match=r"joint 'j2' moves 0 rad .* use formulation='robust'"):
        Dmp.fit(t, flat, formulation="paper")
    Dmp.fit(t, flat, formulation="robust")  # the robust form learns a joint at rest


def test_generation_rejects_bad_start_goal_and_durations(dmp6):
    with pytest.raises(DmpError, match="goal has 3 joint values but the DMP has 6 joints"):
        dmp6.rollout(goal=[0.0, 0.0, 0.0])
    with pytest.raises(DmpError, match="y0 has 7 joint values"):
        dmp6.initial_state(y0=np.zeros(7))
    with pytest.raises(DmpError, match=r"goal\[4\] \(joint 'J5'\) is nan"):
        dmp6.rollout(goal=[0, 0, 0, 0, np.nan, 0])
    for tau in (0.0, -1.0, np.inf):
        with pytest.raises(DmpError, match="tau must be finite and > 0"):
            dmp6.rollout(tau=tau)
    with pytest.raises(DmpError, match="dt_s must be finite and > 0"):
        dmp6.rollout(dt_s=0.0)
    with pytest.raises(DmpError, match="t_end_s must be finite and > 0"):
        dmp6.rollout(t_end_s=-2.0)
    with pytest.raises(DmpError, match=r"t_s\[3\] = 0.2 s follows t_s\[2\] = 0.2 s"):
        dmp6.rollout([0.0, 0.1, 0.2, 0.2])
    with pytest.raises(DmpError, match=r"t_s\[1\] is nan"):
        dmp6.rollout([0.0, np.nan])
    with pytest.raises(DmpError, match="dt_s must be finite and > 0"):
        dmp6.step(dmp6.initial_state(), -0.001)
    other = Dmp(weights=np.zeros((50, 2)), y0=[0, 0], goal=[1, 1], duration_s=1.0)
    with pytest.raises(DmpError, match=r"state\.y has 2 joint values but the DMP has 6"):
        dmp6.step(other.initial_state(), 0.001)
    with pytest.raises(DmpError, match="must be a DmpState"):
        dmp6.step((0.0, dmp6.y0), 0.001)
    assert issubclass(DmpError, ValueError) and issubclass(DemoError, CowliftError)


# ------------------------------------------------------------------------------ properties
@st.composite
def smooth_demos(draw):
    n_joints = draw(st.integers(1, 6))
    start = np.array(draw(st.lists(st.floats(-2, 2), min_size=n_joints, max_size=n_joints)))
    goal = np.array(draw(st.lists(st.floats(-2, 2), min_size=n_joints, max_size=n_joints)))
    bump = np.array(draw(st.lists(st.floats(-0.5, 0.5), min_size=n_joints, max_size=n_joints)))
    half_width = draw(st.floats(0.12, 0.4))
    center = draw(st.floats(half_width, 1.0 - half_width))
    duration = draw(st.floats(0.5, 20.0))
    n_samples = draw(st.integers(200, 1500))
    return minimum_jerk_demo(start, goal, duration_s=duration, n_samples=n_samples,
                             bump_rad=bump, bump_center=center, bump_half_width=half_width)  # fmt: skip


PROPERTY_SETTINGS = settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)


@PROPERTY_SETTINGS
@given(demo=smooth_demos(), shift=st.floats(-0.3, 0.3))
def test_property_fit_rollout(demo, shift):
    dmp = Dmp.from_demo(demo)
    roll = dmp.rollout(demo.t_s)
    assert np.all(np.isfinite(roll.y))
    # a bump of 0.5 rad and half-width 0.12 of the duration is the hardest: ≈ 1.1e-4 rad
    assert rmse(roll.y, demo.q) <= 3e-4
    # a moved goal is reached by the settle time
    goal = dmp.goal + shift
    moved = dmp.rollout(goal=goal, t_end_s=dmp.settle_time_s(goal=goal), dt_s=dmp.duration_s / 2000)
    assert np.max(np.abs(moved.y[-1] - goal)) <= 1e-3  # the hardest demo above: ≈ 2.4e-4
    # stepping agrees with the batch rollout on its grid
    short = moved.t_s[:200]
    state = dmp.initial_state(goal=goal)
    for dt in np.diff(short):
        state = dmp.step(state, float(dt))
    np.testing.assert_allclose(state.y, moved.y[199], atol=1e-9)


@PROPERTY_SETTINGS
@given(demo=smooth_demos(), factor=st.floats(0.25, 4.0))
def test_property_time_scaling_and_files(demo, factor, tmp_path_factory):
    dmp = Dmp.from_demo(demo)
    base = dmp.rollout(dt_s=dmp.duration_s / 500)
    scaled = dmp.rollout(tau=factor * dmp.duration_s, dt_s=factor * dmp.duration_s / 500)
    np.testing.assert_allclose(scaled.y, base.y, atol=1e-9)
    path = tmp_path_factory.mktemp("dmp") / "p.npz"
    dmp.save(path)
    again = Dmp.load(path)
    np.testing.assert_array_equal(again.rollout(dt_s=dmp.duration_s / 100).y,
                                  dmp.rollout(dt_s=dmp.duration_s / 100).y)  # fmt: skip
    assert isinstance(again.initial_state(), DmpState)


# ------------------------------------------------------------------------------ inside Drake
def _drake_dmp_systems(dmp: Dmp, y0: np.ndarray, goal: np.ndarray, period_s: float):
    """Two small LeafSystems driven by the DMP: discrete state updated with ``Dmp.step`` and
    continuous state integrated from ``Dmp.acceleration``; both output ``y`` on port "y"."""
    from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

    n = dmp.n_joints

    class DiscreteDmp(LeafSystem):
        def __init__(self):
            super().__init__()
            self._state = self.DeclareDiscreteState(np.concatenate([y0, np.zeros(n)]))
            self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self._update)
            self.DeclareStateOutputPort("y_yd", self._state)

        def _update(self, context, discrete_state):
            s = context.get_discrete_state(self._state).get_value()
            t = context.get_time()
            state = DmpState(t_s=t, y=s[:n], yd=s[n:], x=float(dmp.phase(t)), y0=y0,
                             goal=goal, tau_s=dmp.duration_s)  # fmt: skip
            nxt = dmp.step(state, period_s)
            discrete_state.get_mutable_vector(self._state).SetFromVector(
                np.concatenate([nxt.y, nxt.yd])
            )
            return EventStatus.Succeeded()

    class ContinuousDmp(LeafSystem):
        def __init__(self):
            super().__init__()
            self.DeclareContinuousState(n, n, 0)
            self.DeclareVectorOutputPort("y", BasicVector(n), self._output)

        def DoCalcTimeDerivatives(self, context, derivatives):
            s = context.get_continuous_state_vector().CopyToVector()
            acc = dmp.acceleration(context.get_time(), s[:n], s[n:], y0=y0, goal=goal)
            derivatives.get_mutable_vector().SetFromVector(np.concatenate([s[n:], acc]))

        def _output(self, context, output):
            output.SetFromVector(context.get_continuous_state_vector().CopyToVector()[:n])

    return DiscreteDmp(), ContinuousDmp()


def test_step_and_acceleration_drive_drake_systems(dmp6):
    from pydrake.systems.analysis import Simulator

    y0_new, goal_new, period = dmp6.y0 + 0.05, dmp6.goal - 0.1, 0.002
    roll = dmp6.rollout(y0=y0_new, goal=goal_new, dt_s=period)
    discrete, continuous = _drake_dmp_systems(dmp6, y0_new, goal_new, period)

    sim = Simulator(discrete)
    sim.AdvanceTo(dmp6.duration_s)
    ctx = sim.get_context()
    y_end = discrete.GetOutputPort("y_yd").Eval(ctx)[:6]
    np.testing.assert_allclose(y_end, roll.y[-1], atol=1e-9)  # same exact update as the batch

    sim = Simulator(continuous)
    ctx = sim.get_mutable_context()
    ctx.SetContinuousState(np.concatenate([y0_new, np.zeros(6)]))
    integrator = sim.get_mutable_integrator()
    integrator.set_target_accuracy(1e-8)
    sim.AdvanceTo(dmp6.duration_s / 2)
    y_mid = continuous.GetOutputPort("y").Eval(ctx)
    mid = np.argmin(np.abs(roll.t_s - dmp6.duration_s / 2))
    assert np.max(np.abs(y_mid - roll.y[mid])) <= 1e-6  # measured ≈ 9e-8 rad
