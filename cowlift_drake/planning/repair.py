"""Repair of a colliding DMP path: the nearest collision-free path that keeps the taught shape.

The DMP path q_d(s) (N samples, s ∈ [0, 1] its normalized joint-space arc length) is displaced by
a clamped cubic spline Δ(s) through m interior knots (Δ = 0 and Δ' = 0 at both ends: same start,
goal and end tangents):

    q(s_j) = q_d(s_j) + Σ_k B_jk Δ_k,      B = the spline's (linear) interpolation matrix,

and the knot values Δ ∈ R^{m×n} (rad) solve, by sequential quadratic programming (SQP),

    min  w_q/N Σ_j ‖q_j − q_d,j‖² + w_p/|C| Σ_{j∈C} ‖p(q_j) − p(q_d,j)‖²
             + w_z/|C| Σ_{j∈C} (z(q_j) − z(q_d,j))² + w_s Σ_k ‖Δ_{k+1} − 2Δ_k + Δ_{k−1}‖²
    s.t. d_i(q_j) ≥ b_j        the ≤ 3 closest pairs i at every check point j ∈ C,
         |Σ_{j∈C} ω_j (z(q_j) − z(q_d,j))| ≤ h    (mean TCP height change, ω_j: TCP arc weights),
         q_lo ≤ q_j ≤ q_hi,    |Δ_k| ≤ Δ_max,

with p(q) the TCP position (m), z its height, d_i the collision checker's signed distance of pair
i minus its padding (m, ``SceneGraphCollisionChecker.CalcRobotClearance``, with its Jacobian
∂d_i/∂q) and b_j = the margin (m), or the DMP path's own distance at j when that is smaller but
not negative (near the pick and the place the DMP path is already closer than the margin to the
table and the fixture, and stays). Each SQP step linearizes p, z and d_i at the current path
(d_i + ∂d_i/∂q · B_j δ ≥ b_j), adds a trust region |δ| ≤ r and solves the QP with an exact ℓ₁
penalty on the linearized violations (Clarabel); a step is accepted if the ℓ₁ merit (true cost +
PENALTY × violations) drops (r doubles), else r halves; once feasible, at most
``refine_iterations`` more steps are taken. Check points C are every ``check_stride``-th
DMP sample; after convergence every other sample is checked and a colliding one becomes a check
point, until the dense path is free. The caller then times it and re-checks it with the dense
trajectory checker (never trusting the optimizer).
"""

from __future__ import annotations

import math
import time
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
#: The dense pass checks every this-many DMP samples (a DMP path's samples are ~0.003 rad
#: apart, so 3 keeps the pass within the checker's 0.01 rad edge step).
DENSE_STRIDE = 3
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


@dataclass
class RepairResult:
    """Outcome of :func:`repair_path`.

    ``path`` (N × n, rad) the best path found (the DMP path displaced); ``success`` whether its
    every sample is collision-free by the checker; ``worst_distance_m`` the smallest checker
    distance (geometric − padding, m; negative: inside the padding) over its check points;
    ``iterations`` SQP steps; ``time_s`` wall time; ``reason`` why it stopped when it failed.
    """

    path: np.ndarray
    success: bool
    worst_distance_m: float
    iterations: int
    time_s: float
    reason: str = ""


def arc_parameter(q: np.ndarray) -> np.ndarray:
    """Normalized joint-space arc length s_j ∈ [0, 1] of the rows of ``q``."""
    seg = np.linalg.norm(np.diff(q, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    return s / s[-1] if s[-1] > 0 else np.linspace(0.0, 1.0, len(q))


def spline_basis(s: np.ndarray, n_knots: int) -> np.ndarray:
    """B (len(s) × n_knots): Δ(s_j) = Σ_k B_jk Δ_k for a uniform cubic B-spline on [0, 1] whose
    first two and last two control points are zero (Δ = Δ' = 0 at s = 0 and 1); ``n_knots`` free
    control points. Each row has at most 4 non-zeros (a local basis: sparse QPs)."""
    n_ctrl = n_knots + 4
    inner = np.linspace(0.0, 1.0, n_ctrl - 2)
    t = np.concatenate([[0.0] * 3, inner, [1.0] * 3])
    D = BSpline.design_matrix(np.clip(s, 0.0, 1.0), t, 3).toarray()
    return D[:, 2:-2]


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
        r = np.fromiter((int(i) for i in c.robot_indices()), int, len(d))
        o = np.fromiter((int(i) for i in c.other_indices()), int, len(d))
        inside = (d < 0.0) & (d + self.padding[r, o] > 0.0)
        return d, np.where(inside[:, None], -J, J)

    def min_at(self, q: np.ndarray) -> float:
        d, _ = self.at(q)
        return float(d.min()) if d.size else self.influence


def repair_path(checker: SceneGraphCollisionChecker, tcp: BatchedFrameKinematics | None,
                tcp_positions, q_dmp: np.ndarray, config, *, lower: np.ndarray,
                upper: np.ndarray) -> RepairResult:
    """The nearest collision-free displacement of ``q_dmp`` (see the module docstring).

    ``tcp_positions(q) -> (K, 3)`` gives TCP positions (m); ``tcp`` (optional) the batched TCP
    kinematics for the Jacobians (``None``: finite differences). ``config`` is a
    :class:`~cowlift_drake.scenario.RepairConfig`.
    """
    t0 = time.perf_counter()
    q_dmp = np.asarray(q_dmp, float)
    N, n = q_dmp.shape
    m = int(config.n_knots)
    B = spline_basis(arc_parameter(q_dmp), m)
    clear = CheckerClearance(checker, float(config.margin_m) + ACTIVE_M)
    margin = float(config.margin_m)
    stride = int(config.check_stride)
    checks = sorted(set(range(0, N, stride)) | {N - 1})
    d_dmp = {j: clear.min_at(q_dmp[j]) for j in checks}
    p_dmp = np.asarray(tcp_positions(q_dmp))

    def bound(j: int) -> float:
        d = d_dmp.get(j)
        if d is None:
            d = d_dmp[j] = clear.min_at(q_dmp[j])
        return margin if d < 0.0 else min(margin, d)

    # Fixed quadratic terms: joint deviation over all samples and knot smoothness.
    BtB = B.T @ B / N
    D2 = np.zeros((m, m + 2))
    for k in range(m):
        D2[k, k:k + 3] = (1.0, -2.0, 1.0)
    D2 = D2[:, 1:-1]  # the end knots are zero
    H_fixed = np.kron(config.weight_joint * BtB + config.weight_smooth * (D2.T @ D2), np.eye(n))
    delta = np.zeros((m, n))
    radius = TRUST_RADIUS_RAD
    dev = float(config.max_joint_deviation_rad)
    best = (math.inf, delta.copy())  # (worst violation, Δ)
    iterations = 0
    reason = ""
    deadline = t0 + float(config.time_limit_s)

    z_mean_dmp = float(_arc_weights(p_dmp, list(range(N))) @ p_dmp[:, 2])  # over its arc
    w_tcp = np.array([config.weight_tcp, config.weight_tcp,
                      config.weight_tcp + config.weight_height])

    def evaluate(dl: np.ndarray, idx: list[int]):
        """(q, clearance rows, worst violation, merit) at the check points ``idx``; merit =
        the true cost + PENALTY × the summed violations (the ℓ₁ merit of the SQP)."""
        q = q_dmp[idx] + B[idx] @ dl
        rows = [clear.at(qj) for qj in q]
        v = np.array([bound(j) - (r[0].min() if r[0].size else math.inf)
                      for j, r in zip(idx, rows, strict=True)])
        x = dl.reshape(-1)
        dp = np.asarray(tcp_positions(q)) - p_dmp[idx]
        cost = x @ H_fixed @ x + float(np.sum(dp ** 2 * w_tcp)) / len(idx)
        p_q = dp + p_dmp[idx]
        dz = abs(float(_arc_weights(p_q, list(range(len(idx)))) @ p_q[:, 2]) - z_mean_dmp)
        merit = cost + PENALTY * (float(np.sum(np.maximum(v - VIOLATION_TOL_M, 0.0)))
                                  + max(dz - HEIGHT_AIM * float(config.max_mean_height_change_m),
                                        0.0))
        return q, rows, float(v.max()) if v.size else -math.inf, merit

    feasible_steps = 0  # accepted steps since the first feasible point
    for _outer in range(6):
        idx = list(checks)
        q, rows, viol, merit = evaluate(delta, idx)
        while iterations < config.max_iterations:
            if time.perf_counter() > deadline:
                reason = f"time limit {config.time_limit_s:g} s reached"
                break
            iterations += 1
            Bc = B[idx]
            # TCP position Jacobians at the check points (3 × n each).
            p_now, Jp = _tcp_jacobians(tcp, tcp_positions, q)
            # Quadratic cost ½ xᵀHx + gᵀx in x = vec(Δ_new) (row-major: knot k, joint i), the
            # TCP residual r_j = p_now,j − p_dmp,j + Jp_j B_j (x − x_now) weighted by w.
            w = np.array([1.0, 1.0, 1.0]) * config.weight_tcp
            w[2] += config.weight_height
            w = w / len(idx)
            x_now = delta.reshape(-1)
            shift = Bc @ delta  # (C, n): the current displacement at the check points
            r0 = p_now - p_dmp[idx] - np.einsum("jai,ji->ja", Jp, shift)
            M = np.einsum("jai,a,jab->jib", Jp, w, Jp)
            H = 2.0 * H_fixed + 2.0 * np.einsum("jk,jl,jib->kilb", Bc, Bc, M).reshape(m * n,
                                                                                         m * n)
            g = 2.0 * (Bc.T @ np.einsum("jai,a,ja->ji", Jp, w, r0)).reshape(-1)
            A_rows, lbs = [], []
            for jj, j in enumerate(idx):
                d, J = rows[jj]
                near = np.flatnonzero(d < bound(j) + ACTIVE_M)
                if near.size == 0:
                    continue
                near = near[np.argsort(d[near])[:MAX_PAIRS]]
                d, J = d[near], J[near]
                A_rows.append((Bc[jj][None, :, None] * J[:, None, :]).reshape(len(d), m * n))
                lbs.append(bound(j) - d + J @ shift[jj])
            # Mean TCP height (weighted by the DMP path's TCP arc length) within ±h of the DMP
            # path's: two linear rows ā·x ≷ ….
            wz = _arc_weights(p_now, list(range(len(idx))))  # the current path's own arc
            a = (Bc.T @ (wz[:, None] * Jp[:, 2, :])).reshape(-1)
            z_gap = float(wz @ p_now[:, 2]) - z_mean_dmp
            h = HEIGHT_AIM * float(config.max_mean_height_change_m)
            A_rows.append(np.vstack([a, -a]))
            lbs.append(np.array([-h - z_gap + a @ x_now, -h + z_gap - a @ x_now]))
            prices = np.full(sum(len(r) for r in A_rows), PENALTY)
            prices[-2:] = HEIGHT_PENALTY
            # Joint limits at the check points.
            Gq = sparse.kron(sparse.csr_matrix(Bc), sparse.eye(n), format="csc")
            lo = np.maximum(x_now - radius, -dev)
            hi = np.minimum(x_now + radius, dev)
            x_new, _ = _penalty_qp(H, g, A_rows, lbs, prices, Gq,  # unsolved: x_now, rejected
                                    (lower[None, :] - q_dmp[idx]).reshape(-1),
                                    (upper[None, :] - q_dmp[idx]).reshape(-1), lo, hi, x_now)
            cand = x_new.reshape(m, n)
            q_c, rows_c, viol_c, merit_c = evaluate(cand, idx)
            step = float(np.max(np.abs(x_new - x_now)))
            if merit_c < merit:
                gain = merit - merit_c
                delta, q, rows, viol, merit = cand, q_c, rows_c, viol_c, merit_c
                if viol < best[0] or viol <= VIOLATION_TOL_M:
                    best = (viol, delta.copy())
                if viol <= VIOLATION_TOL_M:
                    feasible_steps += 1
                    if (step < STEP_TOL_RAD or gain < MERIT_RTOL * merit
                            or feasible_steps > config.refine_iterations):
                        break
                radius = min(2.0 * radius, TRUST_RADIUS_RAD)
            else:
                radius *= 0.5
                if viol <= VIOLATION_TOL_M and radius < STEP_TOL_RAD:
                    break  # feasible, and no better point nearby
                if radius < 1e-4:
                    reason = "the trust region shrank to nothing (no feasible descent)"
                    break
        else:
            reason = reason or f"{config.max_iterations} iterations reached"
        if viol > VIOLATION_TOL_M:
            delta = best[1]
            break
        # Dense pass: every sample of the displaced path; colliding ones become check points.
        path = q_dmp + B @ delta
        dense = np.unique(np.r_[np.arange(0, N, DENSE_STRIDE), N - 1])
        free = np.asarray(checker.CheckConfigsCollisionFree(path[dense],
                                                            parallelize=Parallelism(False)), bool)
        bad = dense[~free]
        if bad.size == 0:
            worst = min((float(r[0].min()) for r in rows if r[0].size), default=clear.influence)
            return RepairResult(path=path, success=True, worst_distance_m=worst,
                                iterations=iterations, time_s=time.perf_counter() - t0)
        new = set(bad.tolist()) | {max(0, b - 1) for b in bad} | {min(N - 1, b + 1) for b in bad}
        checks = sorted(set(checks) | new)
        reason = "the dense pass still found colliding samples"
        if reason and (iterations >= config.max_iterations or time.perf_counter() > deadline):
            break
    path = q_dmp + B @ best[1]
    worst = min(clear.min_at(qj) for qj in path[list(checks)])
    return RepairResult(path=path, success=False, worst_distance_m=worst, iterations=iterations,
                        time_s=time.perf_counter() - t0, reason=reason)


def _tcp_jacobians(tcp: BatchedFrameKinematics | None, tcp_positions, q: np.ndarray):
    """TCP positions (K × 3) and translational Jacobians (K × 3 × n) at the rows of ``q``."""
    K, n = q.shape
    if tcp is not None:  # J e_i = the TCP velocity for q̇ = e_i
        J = np.empty((K, 3, n))
        for i in range(n):
            v = np.zeros((K, n))
            v[:, i] = 1.0
            p0, vel, _ = tcp.evaluate(q, v)[0]
            J[:, :, i] = vel
        return p0, J
    p0 = np.asarray(tcp_positions(q))
    eps = 1e-6
    J = np.empty((K, 3, n))
    for i in range(n):
        dq = q.copy()
        dq[:, i] += eps
        J[:, :, i] = (np.asarray(tcp_positions(dq)) - p0) / eps
    return p0, J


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
                        upper: np.ndarray, precheck: bool = True) -> tuple[np.ndarray, dict]:
    """``(path, info)``: the DMP path itself when repair is off or the path is free by the
    checker (``info`` empty: the plan is exactly the unrepaired one), else the repaired path
    (or, if no repair was found, the DMP path) with ``info["repair"]`` = {``repaired``, the
    :class:`~cowlift_drake.planning.deviation.PathDeviation` fields, ``worst_distance_m``,
    ``repair_time_s``, ``iterations``, ``reason``, ``dmp_path``}. ``precheck=False``: the caller
    already found the path colliding (the planner's dense check of its timed plan)."""

    if not config.enabled:
        return q_dmp, {}
    if precheck and check_trajectory(checker, q_dmp, compute_clearance=False).collision_free:
        return q_dmp, {}
    result = repair_path(checker, tcp, tcp_positions, q_dmp, config, lower=lower, upper=upper)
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
            "iterations": result.iterations, "reason": result.reason,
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
