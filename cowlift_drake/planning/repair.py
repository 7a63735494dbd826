"""Repair of a colliding DMP path: the nearest collision-free path that keeps the taught shape.

The DMP path q_d(s) (N samples, s ∈ [0, 1] its normalized joint-space arc length) is displaced by
a clamped cubic B-spline Δ(s) with m free control points (its breakpoints drawn toward the ends;
Δ = 0 and Δ' = 0 at both ends: same start, goal and end tangents):

    q(s_j) = q_d(s_j) + Σ_k B_jk Δ_k,      B = the spline's (linear) interpolation matrix,

and the knot values Δ ∈ R^{m×n} (rad) solve, by sequential quadratic programming (SQP),

    min  w_q/N Σ_j ‖q_j − q_d,j‖² + w_p/|C| Σ_{j∈C} ‖p(q_j) − p(q_d,j)‖²
             + w_z/|C| Σ_{j∈C} (z(q_j) − z(q_d,j))² + w_s Σ_k ‖Δ_{k+1} − 2Δ_k + Δ_{k−1}‖²
    s.t. d_i(q_j) ≥ b_j        the ≤ 3 closest pairs i at every check point j ∈ C,
         |Σ_{j∈C} ω_j (z(q_j) − z(q_d,j))| ≤ h    (mean TCP height change, ω_j: TCP arc weights),
         q_lo ≤ q_j ≤ q_hi,    |Δ_k| ≤ Δ_max,

with p(q) the TCP position (m), z its height, d_i the collision checker's signed distance of pair
i minus its padding (m, ``SceneGraphCollisionChecker.CalcRobotClearance``, with its Jacobian
∂d_i/∂q) and b_j = the margin (m) ramped to 0 over the first and last END_RAMP_S of s, or the
DMP path's own distance at j when that is smaller but not negative (near the pick and the place the DMP path is already closer than the margin to the
table and the fixture, and stays). Each SQP step linearizes p, z and d_i at the current path
(d_i + ∂d_i/∂q · B_j δ ≥ b_j), adds a trust region |δ| ≤ r and solves the QP with an exact ℓ₁
penalty on the linearized violations (Clarabel); a step is accepted if the ℓ₁ merit (true cost +
PENALTY × violations) drops (r doubles), else r halves; once feasible, at most
``refine_iterations`` more steps are taken. Check points C: as many as every
``check_stride``-th DMP sample would give, spread evenly in s (the DMP path's samples crowd at its
slow ends); after convergence samples of the displaced path no farther apart than the checker's edge
step (joint-space arc length) are checked and a colliding one becomes a check point, until the
dense path is free. The SQP runs from Δ = 0 and, if that fails or lands farther than
MULTISTART_RMS_M from the DMP path, from other starts (:func:`_starts`: bumps through the obstacle
or around it); the collision-free result of least cost is kept (:func:`repair_path`). The caller
then times it and re-checks it with the dense trajectory checker (never trusting the optimizer).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from pydrake.common import Parallelism
from pydrake.planning import SceneGraphCollisionChecker
from pydrake.solvers import ClarabelSolver, MathematicalProgram
from scipy import sparse
from scipy.interpolate import BSpline

from cowlift_drake.planning.collision import check_trajectory
from cowlift_drake.planning.deviation import path_deviation
from cowlift_drake.planning.kinematics import BatchedFrameKinematics

#: Pairs within this (m) of their bound enter the QP as constraints.
ACTIVE_M = 0.04
#: At most this many pairs (the closest) per check point enter the QP.
MAX_PAIRS = 3
#: The optimizer aims at this fraction of ``max_mean_height_change_m`` (its mean over the check
#: points approximates the reported mean over the TCP arc length, which must meet the bound).
HEIGHT_AIM = 0.8
#: Price of the mean-height rows' violation in each QP (per m): above the clearance rows', so the
#: steps turn sideways around an obstacle before they climb over it.
HEIGHT_PENALTY = 1e3
#: Price (per m of linearized violation) of the ℓ₁ penalty in each QP.
PENALTY = 1e3
_SOLVER = ClarabelSolver()
#: Initial trust region (rad per knot value and step).
TRUST_RADIUS_RAD = 0.15
#: A violation below this (m) counts as satisfied at the check points.
VIOLATION_TOL_M = 1e-3
#: The SQP stops once feasible and a step moves no knot value by more than this (rad).
STEP_TOL_RAD = 3e-3
#: ... or once feasible and a step lowers the merit by less than this fraction.
MERIT_RTOL = 0.1
#: A repair from the zero start farther than this (RMS TCP distance from the DMP path, m, over
#: the check points) is tried again from the other starts (:func:`_starts`).
MULTISTART_RMS_M = 0.16
#: A kept repair farther than this from the DMP path (RMS TCP distance, m, at the check points)
#: is polished: up to POLISH_STEPS more SQP steps from it, kept if still free and of less cost.
POLISH_RMS_M = 0.07
POLISH_STEPS = 6
#: A start still infeasible after this many steps and costlier than a collision-free one stops.
GIVE_UP_STEPS = 2
#: ... and one still more than GIVE_UP_DEEP_M (m) inside its bounds after GIVE_UP_DEEP_STEPS
#: (a start that must still cross the obstacle). Set between the benchmark's starts after one
#: step: those that went on to a kept result were ≤ 5.3 cm inside, the others ≥ 10.8 cm.
GIVE_UP_DEEP_STEPS = 1
GIVE_UP_DEEP_M = 0.08
#: The clearance asked beyond the padding ramps from 0 at either end of the path to margin_m
#: over this much of the normalized arc length s (the spline's displacement vanishes there).
END_RAMP_S = 0.05
#: How far the spline's breakpoints are drawn toward the ends (0: uniform; see spline_knots).
KNOT_COSINE = 0.5
#: A start still more than STALL_VIOL_M (m) inside its bounds after STALL_STEPS steps yields
#: to the next start (and is resumed if no start succeeds).
STALL_STEPS = 6
STALL_VIOL_M = 0.02
#: Smallest width σ of the starts' bump in s (normalized arc length).
START_SIGMA = 0.06
#: The starts' amplitudes tried, in m of TCP motion at the bump's peak.
START_AMPLITUDES_M = (0.1, 0.2, 0.3, 0.45, 0.6)


@dataclass
class RepairResult:
    """Outcome of :func:`repair_path`.

    ``path`` (N × n, rad) the best path found (the DMP path displaced); ``success`` whether its
    every sample is collision-free by the checker; ``worst_distance_m`` the smallest checker
    distance (geometric − padding, m; negative: inside the padding) over its check points;
    ``iterations`` SQP steps (all starts); ``time_s`` wall time (the limit is CPU time); ``reason`` why it stopped when
    it failed; ``starts`` the SQP runs (the starts tried and a resumed one; not the polish).
    """

    path: np.ndarray
    success: bool
    worst_distance_m: float
    iterations: int
    time_s: float
    reason: str = ""
    starts: int = 1


def arc_parameter(q: np.ndarray) -> np.ndarray:
    """Normalized joint-space arc length s_j ∈ [0, 1] of the rows of ``q``."""
    seg = np.linalg.norm(np.diff(q, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    return s / s[-1] if s[-1] > 0 else np.linspace(0.0, 1.0, len(q))


def spline_basis(s: np.ndarray, n_knots: int) -> np.ndarray:
    """B (len(s) × n_knots): Δ(s_j) = Σ_k B_jk Δ_k for a uniform cubic B-spline on [0, 1] whose
    first two and last two control points are zero (Δ = Δ' = 0 at s = 0 and 1); ``n_knots`` free
    control points. Each row has at most 4 non-zeros (a local basis: sparse QPs)."""
    t = spline_knots(n_knots)
    D = BSpline.design_matrix(np.clip(s, 0.0, 1.0), t, 3).toarray()
    return D[:, 2:-2]


def check_points(s: np.ndarray, stride: int) -> list[int]:
    """The check points C: the samples nearest to K = ⌈N/stride⌉ + 1 values of s spread evenly
    over [0, 1] (s the normalized arc length of the N samples; first and last included)."""
    N = len(s)
    k = math.ceil(N / stride) + 1
    idx = np.clip(np.searchsorted(s, np.linspace(0.0, 1.0, k)), 0, N - 1)
    return sorted(set(idx.tolist()) | {0, N - 1})


def spaced_samples(q: np.ndarray, step_rad: float) -> np.ndarray:
    """Indices of the rows of ``q`` kept so that consecutive kept rows are at most ``step_rad``
    apart in joint-space arc length along ``q`` (or adjacent), the first and last included."""
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(q, axis=0), axis=1))])
    keep, last = [0], 0.0
    for j in range(1, len(q)):
        if arc[j] - last > step_rad:  # row j − 1 is the farthest within the step
            if keep[-1] != j - 1:
                keep.append(j - 1)
                last = arc[j - 1]
            if arc[j] - last > step_rad:  # adjacent rows farther apart than the step
                keep.append(j)
                last = arc[j]
    if keep[-1] != len(q) - 1:
        keep.append(len(q) - 1)
    return np.asarray(keep)


def spline_knots(n_knots: int) -> np.ndarray:
    """The clamped knot vector of :func:`spline_basis`: breakpoints u_i = (1 − KNOT_COSINE) i/K +
    KNOT_COSINE (1 − cos(π i/K))/2, i = 0 … K (K = n_knots + 1), each end repeated 3 more times —
    closer together near s = 0 and 1, where the zero end control points leave the displacement
    little room (it grows as s² from each end)."""
    u = np.linspace(0.0, 1.0, n_knots + 2)
    inner = (1.0 - KNOT_COSINE) * u + KNOT_COSINE * 0.5 * (1.0 - np.cos(np.pi * u))
    return np.concatenate([[0.0] * 3, inner, [1.0] * 3])


class CheckerClearance:
    """Checker distances (minus padding) and their Jacobians at configurations."""

    def __init__(self, checker: SceneGraphCollisionChecker, influence_m: float):
        self.checker = checker
        self.influence = influence_m
        self.padding = np.asarray(checker.GetPaddingMatrix())

    def at(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c = self.checker.CalcRobotClearance(q, self.influence)
        if c.size() == 0:
            return np.empty(0), np.empty((0, len(q)))
        d = np.asarray(c.distances())
        J = np.asarray(c.jacobians())
        # Drake 1.51's RobotClearance Jacobian has the wrong sign where a pair is inside its
        # padding without touching (−padding < d < 0; measured against finite differences:
        # d = +0.0054 m and d = −0.0628 m (touching) give +J, d = −0.0103 m gives −J for the
        # same pair; tests/planning/test_repair.py checks the corrected one).
        neg = np.flatnonzero(d < 0.0)
        if neg.size == 0:  # (the body indices are only needed for pairs inside the padding)
            return d, J
        robots, others = c.robot_indices(), c.other_indices()
        pad = np.array([self.padding[int(robots[k]), int(others[k])] for k in neg])
        flip = neg[d[neg] + pad > 0.0]
        J = J.copy()
        J[flip] *= -1.0
        return d, J

    def min_at(self, q: np.ndarray) -> float:
        d, _ = self.at(q)
        return float(d.min()) if d.size else self.influence


@dataclass
class _Point:
    """The displaced path at a set of check points: ``q`` (C × n, rad), ``rows`` the clearance
    (distances, Jacobians) per point, ``viol`` the worst violation (m), ``cost`` the true cost,
    ``merit`` = cost + PENALTY × the summed violations (the SQP's ℓ₁ merit) and ``v`` the
    violations b_j − min_i d_i(q_j) (m) per point. A candidate whose evaluation stopped once its
    merit could no longer beat ``above`` (:meth:`RepairProblem.evaluate`) has ``rows`` None,
    ``viol`` inf and a lower bound of its merit."""

    q: np.ndarray
    rows: list | None
    viol: float
    cost: float
    merit: float
    v: np.ndarray | None = None


@dataclass
class _Attempt:
    """One SQP run from one start: the knot values ``delta`` (m × n, rad), whether its dense
    pass found the path free, its worst violation (m), its steps and why it stopped."""

    delta: np.ndarray
    success: bool
    viol: float
    iterations: int
    reason: str
    checks: list
    worst: float = math.nan  # smallest clearance (m) at its last check points, if successful


class RepairProblem:
    """The repair problem of one DMP path (see the module docstring): the spline basis, the
    clearance bounds b_j, the fixed quadratic cost terms and the merit evaluation."""

    def __init__(self, checker, tcp, tcp_positions, q_dmp, config, lower, upper):
        self.checker, self.tcp, self.tcp_positions, self.config = checker, tcp, tcp_positions, config
        self.q_dmp = q_dmp
        self.N, self.n = q_dmp.shape
        self.m = int(config.n_knots)
        self.s = arc_parameter(q_dmp)
        self.B = spline_basis(self.s, self.m)
        self.clear = CheckerClearance(checker, float(config.margin_m) + ACTIVE_M)
        self.margin = float(config.margin_m)
        self.lower, self.upper = lower, upper
        self.d_dmp: dict[int, float] = {}  # the DMP path's smallest distance at sample j
        self._dmp_rows: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._b: dict[int, float] = {}  # b_j, once computed
        self._dense: dict[bytes, np.ndarray] = {}  # dense_bad's answers
        self.checks = check_points(self.s, int(config.check_stride))
        self.p_dmp = np.asarray(tcp_positions(q_dmp))
        # Fixed quadratic terms: joint deviation over all samples and knot smoothness.
        m, n = self.m, self.n
        Bs = sparse.csr_matrix(self.B)  # (a sparse product: no BLAS threads, see below)
        BtB = (Bs.T @ Bs).toarray() / self.N
        D2 = np.zeros((m, m + 2))
        for k in range(m):
            D2[k, k:k + 3] = (1.0, -2.0, 1.0)
        D2 = D2[:, 1:-1]  # the end knots are zero
        #: K (m × m): vec(Δ)ᵀ H_fixed vec(Δ) = Σ_i Δ_{:,i}ᵀ K Δ_{:,i}, H_fixed = kron(K, I_n).
        self.K_fixed = config.weight_joint * BtB + config.weight_smooth * (D2.T @ D2)
        self.H_fixed = np.kron(self.K_fixed, np.eye(n))
        self.z_mean_dmp = float(_arc_weights(self.p_dmp, list(range(self.N))) @ self.p_dmp[:, 2])
        self.w_tcp = np.array([config.weight_tcp, config.weight_tcp,
                               config.weight_tcp + config.weight_height])
        self.h = HEIGHT_AIM * float(config.max_mean_height_change_m)

    def bound(self, j: int) -> float:
        """b_j (m): the margin ramped to zero over the first and last END_RAMP_S of s,

            b_j = margin · min(1, min(s_j, 1 − s_j) / END_RAMP_S),

        (next to the fixed ends the spline can hardly move the path), or the DMP path's own
        distance at j when that is smaller but ≥ 0."""
        b = self._b.get(j)
        if b is None:
            d = self.dmp_distance(j)
            ramp = min(1.0, min(self.s[j], 1.0 - self.s[j]) / END_RAMP_S)
            b = self.margin * ramp
            b = self._b[j] = b if d < 0.0 else min(b, d)
        return b

    def dmp_rows(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        """The clearance (distances, Jacobians) of the DMP path's sample j, queried once: it is
        the zero start's, and b_j and the multi-start's bumps need its smallest distance."""
        rows = self._dmp_rows.get(j)
        if rows is None:
            rows = self._dmp_rows[j] = self.clear.at(self.q_dmp[j])
            d = rows[0]
            self.d_dmp[j] = float(d.min()) if d.size else self.clear.influence
        return rows

    def dmp_distance(self, j: int) -> float:
        """The smallest checker distance (m, minus padding) of the DMP path's sample j."""
        self.dmp_rows(j)
        return self.d_dmp[j]

    def collides_at_checks(self) -> bool:
        """Whether the DMP path is inside the padding (a checker distance < 0, the checker's own
        collision criterion) at one of every PRECHECK_STRIDE-th check point: a cheap test,
        before any timing, that the plan collides (~1/3 of the check points' queries, ~10 ms for
        a free path; a colliding path's queries are the repair's own). A path free there may
        still collide elsewhere: the planner times and checks it as always."""
        return any(self.dmp_distance(j) < 0.0 for j in self.checks[::PRECHECK_STRIDE])

    def path_at(self, dl: np.ndarray, idx: list[int]) -> np.ndarray:
        """q_j = q_d,j + B_j Δ (rad) at the samples ``idx`` for the knot values ``dl``."""
        return self.q_dmp[idx] + self.B[idx] @ dl

    def _cost(self, dl: np.ndarray, p_q: np.ndarray, idx: list[int]) -> float:
        """The true cost (no clearance terms) of the knot values ``dl`` whose TCP positions at
        the points ``idx`` are ``p_q`` (m):

            vec(Δ)ᵀ H_fixed vec(Δ) + 1/|C| Σ_{j∈C} Σ_a w_a (p_a,j − p_a(q_d,j))²,

        H_fixed holding the joint deviation w_q/N ‖B Δ‖² and the smoothness term."""
        dp = p_q - self.p_dmp[idx]
        fixed = float(np.sum(dl * (self.K_fixed @ dl)))  # = vec(Δ)ᵀ H_fixed vec(Δ)
        return fixed + float(np.sum(dp ** 2 * self.w_tcp)) / len(idx)

    def cost(self, dl: np.ndarray, idx: list[int]) -> float:
        """The true cost (no clearance terms) of the knot values ``dl`` at the points ``idx``."""
        return self._cost(dl, np.asarray(self.tcp_positions(self.path_at(dl, idx))), idx)

    def evaluate(self, dl: np.ndarray, idx: list[int], above: float = math.inf,
                 order: np.ndarray | None = None) -> _Point:
        """The path displaced by the knot values ``dl`` at the check points ``idx`` (the DMP
        path's own clearance is reused for Δ = 0).

        The merit's clearance terms are non-negative, so the points are queried in ``order``
        (default: as given; the SQP passes the current point's most violated first) only until
        the merit summed so far reaches ``above`` (the current point's merit): such a candidate
        is rejected whatever the remaining points give, and is returned unfinished."""
        q = self.path_at(dl, idx)
        p_q = np.asarray(self.tcp_positions(q))
        cost = self._cost(dl, p_q, idx)
        dz = abs(float(_arc_weights(p_q, list(range(len(idx)))) @ p_q[:, 2]) - self.z_mean_dmp)
        if np.any(dl):
            rows = self._rows_below(q, idx, cost + PENALTY * max(dz - self.h, 0.0), above,
                                    range(len(idx)) if order is None else order)
            if rows is None:
                return _Point(q, None, math.inf, cost, above)
        else:
            rows = [self.dmp_rows(j) for j in idx]
        v = np.array([self.bound(j) - (r[0].min() if r[0].size else math.inf)
                      for j, r in zip(idx, rows, strict=True)])
        merit = cost + PENALTY * (float(np.sum(np.maximum(v - VIOLATION_TOL_M, 0.0)))
                                  + max(dz - self.h, 0.0))
        return _Point(q, rows, float(v.max()) if v.size else -math.inf, cost, merit, v)

    def _rows_below(self, q, idx, base, above, order):
        """The clearance rows at the points ``q`` (queried in ``order``), or None as soon as
        ``base`` + PENALTY × the violations beyond VIOLATION_TOL_M summed so far reaches
        ``above``."""
        if base >= above:  # the cost and the height term alone: no query needed
            return None
        rows: list = [None] * len(idx)
        excess = 0.0
        for jj in order:
            rows[jj] = self.clear.at(q[jj])
            d = rows[jj][0]
            if d.size:
                excess += max(self.bound(idx[jj]) - float(d.min()) - VIOLATION_TOL_M, 0.0)
                if base + PENALTY * excess >= above:
                    return None
        return rows

    def step(self, delta: np.ndarray, pt: _Point, idx: list[int], radius: float) -> np.ndarray:
        """One trust-region QP step from ``delta`` (m × n): the new knot values."""
        cfg, m, n = self.config, self.m, self.n
        Bc = self.B[idx]
        p_now, Jp = _tcp_jacobians(self.tcp, self.tcp_positions, pt.q)
        # Quadratic cost ½ xᵀHx + gᵀx in x = vec(Δ_new) (row-major: knot k, joint i), the TCP
        # residual r_j = p_now,j − p_dmp,j + Jp_j B_j (x − x_now) weighted by w.
        w = self.w_tcp / len(idx)
        x_now = delta.reshape(-1)
        shift = Bc @ delta  # (C, n): the current displacement at the check points
        r0 = p_now - self.p_dmp[idx] - np.einsum("jai,ji->ja", Jp, shift)
        M = np.einsum("jai,a,jab->jib", Jp, w, Jp)
        H = 2.0 * self.H_fixed + 2.0 * _banded_kron_sum(Bc, M)
        g = 2.0 * (Bc.T @ np.einsum("jai,a,ja->ji", Jp, w, r0)).reshape(-1)
        A_rows, lbs = [], []
        dev = float(cfg.max_joint_deviation_rad)
        lo = np.maximum(x_now - radius, -dev)  # the step's box on x
        hi = np.minimum(x_now + radius, dev)
        for jj, j in enumerate(idx):
            d, J = pt.rows[jj]
            b = self.bound(j)
            near = np.flatnonzero(d < b + ACTIVE_M)
            if near.size == 0:
                continue
            near = near[np.argsort(d[near])[:MAX_PAIRS]]
            d, J = d[near], J[near]
            row = (Bc[jj][None, :, None] * J[:, None, :]).reshape(len(d), m * n)
            lb = b - d + J @ shift[jj]
            keep = _can_bind(row, lb, lo, hi)
            A_rows.append(row[keep])
            lbs.append(lb[keep])
        # Mean TCP height (weighted by the current path's own TCP arc length) within ±h of the
        # DMP path's: two linear rows ā·x ≷ ….
        wz = _arc_weights(p_now, list(range(len(idx))))
        a = (Bc.T @ (wz[:, None] * Jp[:, 2, :])).reshape(-1)
        z_gap = float(wz @ p_now[:, 2]) - self.z_mean_dmp
        A_rows.append(np.vstack([a, -a]))
        lbs.append(np.array([-self.h - z_gap + a @ x_now, -self.h + z_gap - a @ x_now]))
        prices = np.full(sum(len(r) for r in A_rows), PENALTY)
        prices[-2:] = HEIGHT_PENALTY
        Gq, q_lo, q_hi = self._joint_limit_rows(Bc, idx, lo.reshape(m, n), hi.reshape(m, n))
        x_new, _ = _penalty_qp(H, g, A_rows, lbs, prices, Gq, q_lo, q_hi, lo, hi,
                                x_now)  # unsolved: x_now, rejected
        return x_new.reshape(m, n)

    def _joint_limit_rows(self, Bc, idx, lo, hi):
        """The joint-limit rows q_lo − q_d,j ≤ (B_j Δ)_i ≤ q_hi − q_d,j that the box lo ≤ Δ ≤ hi
        can reach: B ≥ 0, so (B_j Δ)_i lies within [B_j lo_i, B_j hi_i]; a row whose joint stays
        inside its limits over that whole interval cannot bind and is left out (exact)."""
        n = self.n
        qd = self.q_dmp[idx]
        need = ((qd + Bc @ hi > self.upper[None, :]) | (qd + Bc @ lo < self.lower[None, :]))
        rows = np.flatnonzero(need.reshape(-1))  # row j·n + i of kron(B_C, I_n)
        jj, ii = np.divmod(rows, n)
        m = Bc.shape[1]
        cols = np.arange(m)[None, :] * n + ii[:, None]  # Δ_k,i sits at column k·n + i
        G = sparse.csc_matrix((Bc[jj].ravel(), (np.repeat(np.arange(len(rows)), m),
                                                cols.ravel())), shape=(len(rows), m * n))
        G.eliminate_zeros()
        return (G, (self.lower[None, :] - qd).reshape(-1)[rows],
                (self.upper[None, :] - qd).reshape(-1)[rows])

    def dense_bad(self, delta: np.ndarray) -> np.ndarray:
        """The samples of :func:`spaced_samples` (at the checker's edge step) of the displaced
        path that collide; remembered per knot values (a polish that accepts no step ends at
        the knot values already checked)."""
        key = delta.tobytes()
        bad = self._dense.get(key)
        if bad is None:
            path = self.q_dmp + self.B @ delta
            dense = spaced_samples(path, self.checker.edge_step_size())
            free = np.asarray(self.checker.CheckConfigsCollisionFree(
                path[dense], parallelize=Parallelism(False)), bool)
            bad = self._dense[key] = dense[~free]
        return bad

    def tcp_rms(self, delta: np.ndarray, idx: list[int]) -> float:
        """RMS TCP distance (m) of the displaced path from the DMP path at the points ``idx``."""
        q = self.q_dmp[idx] + self.B[idx] @ delta
        dp = np.asarray(self.tcp_positions(q)) - self.p_dmp[idx]
        return float(np.sqrt(np.mean(np.sum(dp ** 2, axis=1))))


def _sqp(prob: RepairProblem, delta: np.ndarray, checks: list[int], deadline: float,
         give_up_cost: float = math.inf, stall: bool = False,
         refine: int | None = None) -> _Attempt:
    """The trust-region SQP from the knot values ``delta``, then the dense pass (module
    docstring); at most ``max_iterations`` steps and until ``deadline`` (``time.thread_time``,
    this thread's CPU time, s: the same repair on a loaded machine as on a quiet one). A run
    still infeasible after GIVE_UP_STEPS steps (or still more than GIVE_UP_DEEP_M inside its
    bounds after GIVE_UP_DEEP_STEPS) whose cost is above ``give_up_cost`` (the best collision-free
    start's) stops: it would not be kept. With ``stall``, a run still more than
    STALL_VIOL_M inside its bounds after STALL_STEPS steps stops too (the next start may do
    better; :func:`repair_path` resumes the best such run if none succeeds). ``refine``: the
    steps allowed once feasible (default ``refine_iterations``)."""
    cfg = prob.config
    radius = TRUST_RADIUS_RAD
    best = (math.inf, delta.copy())  # (worst violation, Δ)
    iterations = 0
    reason = ""
    feasible_steps = 0  # accepted steps since the first feasible point
    refine_steps = cfg.refine_iterations if refine is None else refine
    checks = list(checks)
    for _outer in range(6):
        idx = list(checks)
        pt = prob.evaluate(delta, idx)
        if pt.viol < best[0]:
            best = (pt.viol, delta.copy())
        while iterations < cfg.max_iterations:
            if time.thread_time() > deadline:
                reason = f"time limit {cfg.time_limit_s:g} s reached"
                break
            if pt.cost > give_up_cost and (
                    (iterations >= GIVE_UP_STEPS and pt.viol > VIOLATION_TOL_M)
                    or (iterations >= GIVE_UP_DEEP_STEPS and pt.viol > GIVE_UP_DEEP_M)):
                reason = "costlier than the best start"
                break
            if stall and iterations >= STALL_STEPS and pt.viol > STALL_VIOL_M:
                reason = "stalled"
                break
            iterations += 1
            cand = prob.step(delta, pt, idx, radius)
            pc = prob.evaluate(cand, idx, above=pt.merit, order=np.argsort(-pt.v))
            step = float(np.max(np.abs(cand - delta)))
            if pc.merit < pt.merit:
                gain = pt.merit - pc.merit
                delta, pt = cand, pc
                if pt.viol < best[0] or pt.viol <= VIOLATION_TOL_M:
                    best = (pt.viol, delta.copy())
                if pt.viol <= VIOLATION_TOL_M:
                    feasible_steps += 1
                    if (step < STEP_TOL_RAD or gain < MERIT_RTOL * pt.merit
                            or feasible_steps > refine_steps):
                        break
                radius = min(2.0 * radius, TRUST_RADIUS_RAD)
            else:
                radius *= 0.5
                # A box that still holds the rejected step gives the same QP solution (it stays
                # feasible, and optimal for the smaller box), hence the same rejected candidate:
                # those halvings are counted as steps without solving them again.
                while 0.0 < step <= radius and iterations < cfg.max_iterations:
                    radius *= 0.5
                    iterations += 1
                if pt.viol <= VIOLATION_TOL_M and radius < STEP_TOL_RAD:
                    break  # feasible, and no better point nearby
                if radius < 1e-4:
                    reason = "the trust region shrank to nothing (no feasible descent)"
                    break
        else:
            reason = reason or f"{cfg.max_iterations} iterations reached"
        if pt.viol > VIOLATION_TOL_M:
            return _Attempt(best[1], False, best[0], iterations, reason, checks)
        bad = prob.dense_bad(delta)
        if bad.size == 0:
            worst = min((float(r[0].min()) for r in pt.rows if r[0].size),
                        default=prob.clear.influence)
            return _Attempt(delta, True, pt.viol, iterations, "", checks, worst)
        N = prob.N
        new = set(bad.tolist()) | {max(0, b - 1) for b in bad} | {min(N - 1, b + 1) for b in bad}
        checks = sorted(set(checks) | new)
        reason = "the dense pass still found colliding samples"
        if iterations >= cfg.max_iterations or time.thread_time() > deadline:
            break
    return _Attempt(best[1], False, best[0], iterations, reason, checks)


def _starts(prob: RepairProblem, checks: list[int]) -> Iterator[np.ndarray]:
    """Initial knot values besides zero: a bump in s around the DMP path's colliding stretch,

        Δ_k = a φ(ξ_k) v,   φ(ξ) = exp(−½ ((ξ − s_c)/σ)²),

    (ξ_k the knots' Greville abscissae, s_c the stretch's middle, σ half its length, at least
    START_SIGMA) along joint directions v that move the TCP (J_p the TCP Jacobian at the deepest
    colliding check point j*, J_p⁺ its pseudo-inverse): to either side horizontally across the
    TCP's travel (J_p⁺ u_⊥), ±the base joint's rotation, and against the worst pair's distance
    gradient ∂d/∂q (through the obstacle, to its far side; tried first). The amplitude a is the smallest of
    START_AMPLITUDES_M (TCP m along v) that frees the stretch's check points, else the one
    leaving the most clearance."""
    deep = [j for j in checks if prob.dmp_distance(j) < 0.0]
    if not deep:
        return
    d_at = {j: prob.d_dmp[j] for j in deep}
    j_star = min(d_at, key=d_at.get)
    s_a, s_b = prob.s[min(deep)], prob.s[max(deep)]
    s_c, sigma = 0.5 * (s_a + s_b), max(0.5 * (s_b - s_a), START_SIGMA)
    n_ctrl = prob.m + 4
    t = spline_knots(prob.m)
    xi = np.array([t[i + 1:i + 4].mean() for i in range(n_ctrl)])[2:-2]
    phi = np.exp(-0.5 * ((xi - s_c) / sigma) ** 2)
    _, Jp = _tcp_jacobians(prob.tcp, prob.tcp_positions, prob.q_dmp[j_star:j_star + 1])
    Jp = Jp[0]
    travel = prob.p_dmp[min(j_star + 1, prob.N - 1)] - prob.p_dmp[max(j_star - 1, 0)]
    side = np.cross([0.0, 0.0, 1.0], travel)
    side = side / (np.linalg.norm(side) or 1.0)
    lat = np.linalg.pinv(Jp) @ side
    d, J = prob.dmp_rows(j_star)
    grad = J[int(np.argmin(d))]
    e1 = np.eye(prob.n)[0]
    window = [j for j in checks if prob.s[j] >= s_a - sigma and prob.s[j] <= s_b + sigma]
    window.sort(key=prob.dmp_distance)  # the DMP path's deepest points first
    for v in (-grad, lat, -lat, e1, -e1):
        speed = float(np.linalg.norm(Jp @ v))
        if speed < 1e-9:
            continue
        yield _bump(prob, phi, v / speed, window)  # v: one m of TCP motion per unit amplitude


def _bump(prob: RepairProblem, phi: np.ndarray, v: np.ndarray, window: list[int]) -> np.ndarray:
    """The knot values a φ v (clipped to ±Δ_max) of the smallest amplitude a of
    START_AMPLITUDES_M whose worst distance over the check points ``window`` is ≥ margin_m,
    else of the one whose worst distance is largest.

    Lazily: each amplitude's points are queried (``window``'s order) only until one is below the
    margin — that amplitude cannot free the stretch — and only if none frees it are the
    amplitudes' remaining points queried, as far as needed to find the largest worst distance
    (one whose running minimum is at or below the best so far cannot be it). The same choice as
    querying every point of every amplitude."""
    dev = prob.config.max_joint_deviation_rad
    tried = []  # [Δ, q at the window, points queried, running minimum]
    for a in START_AMPLITUDES_M:
        dl = np.clip(a * phi[:, None] * v[None, :], -dev, dev)
        entry = [dl, prob.path_at(dl, window), 0, math.inf]
        tried.append(entry)
        if _query_until(prob, entry, prob.margin) >= prob.margin:
            return dl
    best = None  # (worst distance, Δ)
    for entry in tried:
        worst = _query_until(prob, entry, -math.inf if best is None else best[0], strict=False)
        if best is None or worst > best[0]:
            best = (worst, entry[0])
    return best[1]


def _query_until(prob: RepairProblem, entry: list, floor: float, strict: bool = True) -> float:
    """Continue querying the points of ``entry`` ([Δ, q, points queried, running minimum]) until
    all are queried or the running minimum is below ``floor`` (``strict=False``: at or below);
    the running minimum (m)."""
    q = entry[1]
    while entry[2] < len(q):
        entry[3] = min(entry[3], prob.clear.min_at(q[entry[2]]))
        entry[2] += 1
        if entry[3] < floor or (not strict and entry[3] <= floor):
            break
    return entry[3]


def repair_path(checker: SceneGraphCollisionChecker, tcp: BatchedFrameKinematics | None,
                tcp_positions, q_dmp: np.ndarray, config, *, lower: np.ndarray,
                upper: np.ndarray, problem: RepairProblem | None = None) -> RepairResult:
    """The nearest collision-free displacement of ``q_dmp`` (see the module docstring).

    ``tcp_positions(q) -> (K, 3)`` gives TCP positions (m); ``tcp`` (optional) the batched TCP
    kinematics for the Jacobians (``None``: finite differences). ``config`` is a
    :class:`~cowlift_drake.scenario.RepairConfig`. The SQP runs from zero; if that fails, or
    its result's RMS TCP distance from the DMP path exceeds MULTISTART_RMS_M, it runs again from
    each of :func:`_starts` until one lands within it, while time remains (a start that stalls yields to the next; the
    least violating stalled one is resumed if none succeeds), and the collision-free result of
    least cost (over the first check points) is kept — polished by more steps toward the DMP
    path when it is farther than POLISH_RMS_M from it.
    """
    t0, t0_wall = time.thread_time(), time.perf_counter()
    q_dmp = np.asarray(q_dmp, float)
    if problem is None:
        problem = RepairProblem(checker, tcp, tcp_positions, q_dmp, config, lower, upper)
    prob = problem
    checks = prob.checks
    for j in checks:
        prob.bound(j)
    deadline = t0 + float(config.time_limit_s)
    zero = np.zeros((prob.m, prob.n))
    attempts = [_sqp(prob, zero, checks, deadline, stall=True)]
    first = attempts[0]
    if not first.success or prob.tcp_rms(first.delta, checks) > MULTISTART_RMS_M:
        for start in _starts(prob, checks):
            if time.thread_time() > deadline or any(
                    a.success and prob.tcp_rms(a.delta, checks) <= MULTISTART_RMS_M
                    for a in attempts):
                break
            costs = [prob.cost(a.delta, checks) for a in attempts if a.success]
            attempts.append(_sqp(prob, start, checks, deadline, min(costs, default=math.inf),
                                 stall=True))
    stalled = [a for a in attempts if a.reason == "stalled"]
    if stalled and not any(a.success for a in attempts) and time.thread_time() < deadline:
        again = min(stalled, key=lambda a: a.viol)  # resumed without the stall rule
        attempts.append(_sqp(prob, again.delta, again.checks, deadline))
    iterations = sum(a.iterations for a in attempts)
    good = [a for a in attempts if a.success]
    if good:
        keep = min(good, key=lambda a: prob.cost(a.delta, checks))
        if prob.tcp_rms(keep.delta, checks) > POLISH_RMS_M and time.thread_time() < deadline:
            polished = _sqp(prob, keep.delta, keep.checks, deadline, refine=POLISH_STEPS)
            iterations += polished.iterations
            if polished.success and prob.cost(polished.delta, checks) < prob.cost(keep.delta,
                                                                                   checks):
                keep = polished
        path = q_dmp + prob.B @ keep.delta
        return RepairResult(path=path, success=True, worst_distance_m=keep.worst,
                            iterations=iterations, time_s=time.perf_counter() - t0_wall,
                            starts=len(attempts))
    keep = min(attempts, key=lambda a: a.viol)
    path = q_dmp + prob.B @ keep.delta
    worst = min(prob.clear.min_at(qj) for qj in path[keep.checks])
    return RepairResult(path=path, success=False, worst_distance_m=worst, iterations=iterations,
                        time_s=time.perf_counter() - t0_wall, reason=keep.reason,
                        starts=len(attempts))


def _tcp_jacobians(tcp: BatchedFrameKinematics | None, tcp_positions, q: np.ndarray):
    """TCP positions (K × 3) and translational Jacobians (K × 3 × n) at the rows of ``q``."""
    K, n = q.shape
    if tcp is not None:  # J e_i = the TCP velocity for q̇ = e_i: all n × K in one batch
        v = np.repeat(np.eye(n), K, axis=0)  # row i·K + k: e_i
        p0, vel, _ = tcp.evaluate(np.tile(q, (n, 1)), v)[0]
        return p0[:K], vel.reshape(n, K, 3).transpose(1, 2, 0)
    p0 = np.asarray(tcp_positions(q))
    eps = 1e-6
    J = np.empty((K, 3, n))
    for i in range(n):
        dq = q.copy()
        dq[:, i] += eps
        J[:, :, i] = (np.asarray(tcp_positions(dq)) - p0) / eps
    return p0, J


def _can_bind(rows: np.ndarray, lb: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Which linearized clearance rows a·x ≥ lb can be violated by some x in the step's box
    lo ≤ x ≤ hi: the least value of a·x there is Σ_c a_c (lo_c if a_c > 0 else hi_c). A row
    whose least value already meets lb has a zero slack at every point of the box, so leaving it
    out of the QP changes neither its solution nor its optimal value (about two thirds of the
    rows here; the solve took ~20 % less time)."""
    least = np.sum(rows * np.where(rows > 0.0, lo, hi), axis=1)
    return least < lb


#: :meth:`RepairProblem.collides_at_checks` queries every this-many-th check point.
PRECHECK_STRIDE = 3


#: The rows of the spline basis B have at most this many consecutive non-zeros (cubic).
_BASIS_WIDTH = 4


def _banded_kron_sum(Bc: np.ndarray, M: np.ndarray) -> np.ndarray:
    """Σ_j kron(B_jᵀ B_j, M_j) (mn × mn; row k·n + i, column l·n + b) for the basis rows
    ``Bc`` (C × m) and the n × n blocks ``M`` (C × n × n).

    A row B_j has at most _BASIS_WIDTH consecutive non-zeros, so only the blocks with
    |k − l| < _BASIS_WIDTH are non-zero: block (k, k + o) = Σ_j B_jk B_j,k+o M_j, one small
    (m × C)(C × n²) product per offset o (the full (m² × C)(C × n²) product is 4× the work, and
    large enough for OpenBLAS to start threads whose spinning costs more CPU time than the
    product; measured: 2× the repair's CPU time on a 2-core VM)."""
    C, m = Bc.shape
    n = M.shape[1]
    H = np.zeros((m, n, m, n))
    Mr = M.reshape(C, n * n)
    for o in range(min(_BASIS_WIDTH, m)):
        block = ((Bc[:, :m - o] * Bc[:, o:]).T @ Mr).reshape(m - o, n, n)
        k = np.arange(m - o)
        H[k, :, k + o, :] = block
        if o:
            H[k + o, :, k, :] = block  # (M_j is symmetric)
    return H.reshape(m * n, m * n)


def _arc_weights(p: np.ndarray, idx: list[int]) -> np.ndarray:
    """Weights (sum 1) of the check points ``idx`` in a mean over the TCP arc length of ``p``."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    si = s[idx]
    edges = np.concatenate([[si[0]], 0.5 * (si[1:] + si[:-1]), [si[-1]]])
    w = np.diff(edges)
    return w / w.sum() if w.sum() > 0 else np.full(len(idx), 1.0 / len(idx))


def _penalty_qp(H, g, A_rows, lbs, prices, Gq, q_lo, q_hi, lo, hi, x_now):
    """One SQP step: min ½xᵀHx + gᵀx + μ Σ t  s.t. A x + t ≥ lb, t ≥ 0, joint limits, box —
    the linearized clearance constraints with an exact ℓ₁ penalty (μ = :data:`PENALTY`), so the
    step exists even where the linearization cannot be met inside the trust region; ``prices``
    per row)."""
    prog = MathematicalProgram()
    x = prog.NewContinuousVariables(len(x_now), "x")
    prog.AddQuadraticCost(H, g, x, is_convex=True)
    prog.AddBoundingBoxConstraint(lo, hi, x)
    if Gq.shape[0]:
        prog.AddLinearConstraint(Gq, q_lo, q_hi, x)
    if A_rows:
        A = np.vstack(A_rows)
        lb = np.concatenate(lbs)
        k = A.shape[0]
        t = prog.NewContinuousVariables(k, "t")
        prog.AddBoundingBoxConstraint(0.0, np.inf, t)
        prog.AddLinearCost(np.asarray(prices, float), t)
        prog.AddLinearConstraint(sparse.hstack([sparse.csc_matrix(A), sparse.eye(k)],
                                               format="csc"),
                                 lb, np.full(k, np.inf), np.concatenate([x, t]))
    result = _SOLVER.Solve(prog)
    if not result.is_success():
        return x_now, False
    return result.GetSolution(x), True


def repair_if_colliding(checker: SceneGraphCollisionChecker, tcp: BatchedFrameKinematics | None,
                        tcp_positions, q_dmp: np.ndarray, config, *, lower: np.ndarray,
                        upper: np.ndarray, precheck: bool = True,
                        problem: RepairProblem | None = None) -> tuple[np.ndarray, dict]:
    """``(path, info)``: the DMP path itself when repair is off or the path is free by the
    checker (``info`` empty: the plan is exactly the unrepaired one), else the repaired path
    (or, if no repair was found, the DMP path) with ``info["repair"]`` = {``repaired``, the
    :class:`~cowlift_drake.planning.deviation.PathDeviation` fields, ``worst_distance_m``,
    ``repair_time_s``, ``iterations``, ``starts`` (SQP runs), ``reason``, ``dmp_path``}. ``precheck=False``: the caller
    already found the path colliding (the planner's dense check of its timed plan, or
    :meth:`RepairProblem.collides_at_checks`); ``problem``: the :class:`RepairProblem` of
    ``q_dmp`` already built for that test (its clearance queries are reused)."""

    if not config.enabled:
        return q_dmp, {}
    if precheck and check_trajectory(checker, q_dmp, compute_clearance=False).collision_free:
        return q_dmp, {}
    result = repair_path(checker, tcp, tcp_positions, q_dmp, config, lower=lower, upper=upper,
                         problem=problem)
    dev = path_deviation(np.asarray(tcp_positions(result.path)), result.path,
                         np.asarray(tcp_positions(q_dmp)), q_dmp)
    ok = result.success
    if ok and abs(dev.mean_height_change_m) > config.max_mean_height_change_m:
        ok = False  # collision-free, but outside the scenario's bound on the height profile
        result.reason = (f"its mean TCP height changes by {dev.mean_height_change_m:+.3f} m, "
                         f"beyond dmp.repair.max_mean_height_change_m = "
                         f"{config.max_mean_height_change_m:g} m")
    path = result.path if ok else q_dmp
    info = {"repaired": bool(ok), **dev.as_dict(),
            "worst_distance_m": result.worst_distance_m, "repair_time_s": result.time_s,
            "iterations": result.iterations, "starts": result.starts, "reason": result.reason,
            "dmp_path": q_dmp, "attempt_path": result.path}
    return path, {"repair": info}


def describe_failed_repair(info: dict) -> str:
    """One line on a failed repair: how far its best attempt got."""
    d = info["worst_distance_m"]
    where = (f"{-d * 1e3:.1f} mm inside the padding" if d < 0
             else "collision-free" if info["reason"].startswith("its mean TCP height")
             else "free at its check points but not between them")
    return (f"no repair found within dmp.repair's bounds: the best attempt stays {where} "
            f"({info['reason'] or 'stopped'}; {info['iterations']} iterations, "
            f"{info['repair_time_s']:.2f} s)")
