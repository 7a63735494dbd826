"""Time-optimal path parameterization by reachability analysis (TOPP-RA), in numpy.

The method of Pham & Pham, "A new approach to Time-Optimal Path Parameterization based on
Reachability Analysis" (IEEE T-RO 2018), specialised to constraints that are symmetric boxes,
which is all that :func:`cowlift_drake.planning.timing.time_path` needs. Along a path q(s) on
the grid s_0 < … < s_N (Δ_i = s_{i+1} − s_i), the state is x = ṡ² and the control u = s̈,
constant on each interval, so that x_{i+1} = x_i + 2 Δ_i u_i. The constraints at a grid point are

    x ≤ x̄_i                          (velocity limits: |q_j'| ṡ ≤ v_j → x̄ = (v_j / |q_j'|)²)
    |α_r u + β_r x| ≤ g_r,  g_r > 0   (acceleration rows: q̈_j = q_j' u + q_j'' x, likewise a_TCP)

and, with first-order interpolation (``interpolation=True``, TOPP-RA's default and Drake's
``kInterpolation``), the rows of point i+1 are imposed on interval i with x_{i+1} = x + 2Δ_i u.
Because every box contains 0, (x, u) = (0, 0) is always feasible, so every controllable set is
an interval K_i = [0, k_i]. Eliminating u exactly (Fourier–Motzkin: each row bounds u between
m_r x − h_r and m_r x + h_r with m_r = −β_r/α_r, h_r = g_r/|α_r|) gives

    k_i = min( S_i,  min_r (k_{i+1}/(2Δ_i) + h_r) / (m_r + 1/(2Δ_i))  over m_r > −1/(2Δ_i) ),

where S_i collects x̄_i, the rows with α_r = 0 (x ≤ g_r/|β_r|) and all pairs of rows
((m_r − m_r') x ≤ h_r + h_r'). The backward pass computes k_N = 0, …, k_0; the forward pass
starts at x_0 = 0 and takes the largest u with x_{i+1} ∈ K_{i+1} (the greedy, time-optimal
choice). The durations are Δt_i = 2Δ_i / (√x_i + √x_{i+1}) and s(t) is the piecewise quadratic
with s̈ = u_i (built as a cubic Hermite spline through (t_i, s_i, √x_i), which reproduces it).

Units: s in the path's unit (rad of arc length here), t in s, x in (unit/s)², u in unit/s².
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.trajectories import PiecewisePolynomial

from cowlift_drake.errors import PlanningError

#: |α| below this (relative to the row's other terms) makes a row a pure bound on x.
_ALPHA_EPS = 1e-12


def solve_toppra(
    grid: np.ndarray,
    x_max: np.ndarray,
    alpha: np.ndarray,
    beta: np.ndarray,
    bound: np.ndarray,
    *,
    interpolation: bool = True,
) -> np.ndarray:
    """x_i = ṡ² at the grid points (N + 1,) of the fastest parameterization at rest at both ends.

    ``grid`` (N + 1,) increasing; ``x_max`` (N + 1,) upper bounds of x (inf for none);
    ``alpha``, ``beta`` (N + 1, m) and ``bound`` (m,) or (N + 1, m), all bounds > 0: the rows
    |alpha u + beta x| ≤ bound at every grid point. Raises PlanningError if the data are
    malformed or no parameterization exists.
    """
    grid = np.asarray(grid, float)
    n_pts = len(grid)
    if grid.ndim != 1 or n_pts < 2 or np.any(np.diff(grid) <= 0.0):
        raise PlanningError("solve_toppra: the grid must hold ≥ 2 increasing path parameters")
    alpha = np.asarray(alpha, float).reshape(n_pts, -1)
    beta = np.asarray(beta, float).reshape(n_pts, -1)
    bound = np.broadcast_to(np.asarray(bound, float), alpha.shape)
    x_max = np.asarray(x_max, float).reshape(n_pts)
    if beta.shape != alpha.shape:
        raise PlanningError(f"solve_toppra: alpha {alpha.shape} and beta {beta.shape} differ")
    if not (np.all(bound > 0.0) and np.all(np.isfinite(bound))):
        raise PlanningError("solve_toppra: every acceleration bound must be positive and finite")
    if not (np.all(np.isfinite(alpha)) and np.all(np.isfinite(beta))):
        raise PlanningError("solve_toppra: the path derivatives are not finite")
    if np.any(np.isnan(x_max)) or np.any(x_max < 0.0):
        raise PlanningError("solve_toppra: the velocity bounds must be ≥ 0")
    delta = np.diff(grid)
    w = 0.5 / delta  # 1 / (2Δ_i)

    # Rows of interval i: those of point i and, with interpolation, those of point i+1.
    a_rows, b_rows, g_rows = alpha[:-1], beta[:-1], bound[:-1]
    if interpolation:
        a_rows = np.hstack([a_rows, alpha[1:] + 2.0 * delta[:, None] * beta[1:]])
        b_rows = np.hstack([b_rows, beta[1:]])
        g_rows = np.hstack([g_rows, bound[1:]])
    scale = np.abs(b_rows) + g_rows
    pure = np.abs(a_rows) <= _ALPHA_EPS * scale
    safe_a = np.where(pure, 1.0, a_rows)
    m = np.where(pure, 0.0, -b_rows / safe_a)  # u ∈ [m x − h, m x + h]
    h = np.where(pure, np.inf, g_rows / np.abs(safe_a))

    # S_i: velocity bound, pure rows, pairs of rows, and the lower end 0 of K_{i+1}.
    with np.errstate(divide="ignore", invalid="ignore"):
        s_static = np.minimum(x_max[:-1], np.min(np.where(pure, g_rows / np.abs(b_rows),
                                                          np.inf), axis=1))
        dm = m[:, :, None] - m[:, None, :]  # (m_r − m_r') x ≤ h_r + h_r'
        pair = np.where(dm > 0.0, (h[:, :, None] + h[:, None, :]) / dm, np.inf)
        s_static = np.minimum(s_static, pair.reshape(len(delta), -1).min(axis=1))
        e = -w[:, None] - m  # from u ≥ −x w: (−w − m_r) x ≤ h_r
        s_static = np.minimum(s_static, np.min(np.where(e > 0.0, h / e, np.inf), axis=1))
        # Dynamic part: m_r x − h_r ≤ (k_{i+1} − x) w  →  x ≤ (k_{i+1} w + h_r) / (m_r + w).
        d = m + w[:, None]
        active = (d > 0.0) & ~pure
        P = np.where(active, w[:, None] / np.where(active, d, 1.0), 0.0)
        Q = np.where(active, h / np.where(active, d, 1.0), np.inf)

    # Backward pass: controllable sets K_i = [0, k_i]. Rows with Q ≥ S_i never bind (P ≥ 0).
    k = np.empty(n_pts)
    k[-1] = 0.0
    P_b, Q_b, off_b = _ragged(P, Q, Q < s_static[:, None])
    s_list = s_static.tolist()
    k_next = 0.0
    for i in range(n_pts - 2, -1, -1):
        k_i = s_list[i]
        for j in range(off_b[i], off_b[i + 1]):
            value = P_b[j] * k_next + Q_b[j]
            if value < k_i:
                k_i = value
        if not k_i >= 0.0:  # also catches NaN
            raise PlanningError(
                f"solve_toppra: no feasible speed at grid point {i} (s = {grid[i]:.4g})"
            )
        k[i] = k_next = k_i

    # Forward pass: the greedy largest u keeping x_{i+1} in K_{i+1}, i.e.
    # x_{i+1} = min(k_{i+1}, min_r (1 + 2Δ_i m_r) x_i + 2Δ_i h_r). Rows whose value stays
    # ≥ k_{i+1} over x_i ∈ [0, k_i] (affine: check both ends) never bind.
    A = 1.0 + 2.0 * delta[:, None] * m
    B = 2.0 * delta[:, None] * h
    with np.errstate(invalid="ignore"):
        lowest = np.minimum(B, A * k[:-1, None] + B)
    A_f, B_f, off_f = _ragged(A, B, (lowest < k[1:, None]) & ~pure)
    x = np.empty(n_pts)
    x[0] = x_i = 0.0
    k_list = k.tolist()
    for i in range(n_pts - 1):
        x_next = k_list[i + 1]
        for j in range(off_f[i], off_f[i + 1]):
            value = A_f[j] * x_i + B_f[j]
            if value < x_next:
                x_next = value
        x[i + 1] = x_i = max(x_next, 0.0)

    if not np.all(np.isfinite(x)):
        i = int(np.flatnonzero(~np.isfinite(x))[0])
        raise PlanningError(
            f"solve_toppra: nothing bounds the speed at grid point {i} (s = {grid[i]:.4g})"
        )
    # A posteriori: the solution must satisfy every row (u_i from x_i, x_{i+1}).
    u = (x[1:] - x[:-1]) * w
    lhs = np.abs(a_rows * u[:, None] + b_rows * x[:-1, None])
    excess = lhs - g_rows * (1.0 + 1e-6) - 1e-12
    if np.any(excess > 0.0):
        i, r = np.unravel_index(np.argmax(excess), excess.shape)
        raise PlanningError(
            f"solve_toppra: the solution violates row {r} at grid point {i} by "
            f"{excess[i, r]:.3g} (numerical failure)"
        )
    if np.any(x > x_max * (1.0 + 1e-9) + 1e-15):
        raise PlanningError("solve_toppra: the solution exceeds a velocity bound (numerical failure)")
    return x


def _ragged(a: np.ndarray, b: np.ndarray, keep: np.ndarray):
    """The kept entries of the rows of ``a`` and ``b`` as flat lists, row i at off[i]:off[i+1]."""
    rows, cols = np.nonzero(keep)
    off = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=len(keep)))])
    return a[rows, cols].tolist(), b[rows, cols].tolist(), off.tolist()


def time_scaling_from_x(grid: np.ndarray, x: np.ndarray) -> PiecewisePolynomial:
    """s(t) (a 1 × 1 piecewise polynomial, t from 0) for x = ṡ² at the grid points.

    Δt_i = 2Δ_i / (√x_i + √x_{i+1}); raises PlanningError if an interval has ṡ = 0 at both
    ends (the path would stop there: infinite duration).
    """
    grid = np.asarray(grid, float)
    sd = np.sqrt(np.maximum(np.asarray(x, float), 0.0))
    denom = sd[:-1] + sd[1:]
    if np.any(denom <= 0.0):
        i = int(np.flatnonzero(denom <= 0.0)[0])
        raise PlanningError(
            f"time scaling: ṡ = 0 at both ends of interval {i} (s = {grid[i]:.4g}): the path "
            "has a point where it must stop"
        )
    dt = 2.0 * np.diff(grid) / denom
    t = np.concatenate([[0.0], np.cumsum(dt)])
    if not math.isfinite(t[-1]):
        raise PlanningError("time scaling: the duration is not finite")
    return PiecewisePolynomial.CubicHermite(t, grid[None, :], sd[None, :])
