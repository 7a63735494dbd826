"""Collision checking of joint paths and trajectories against the workcell.

A ``pydrake.planning.SceneGraphCollisionChecker`` is built over the bodies that move with the arm
(robot, FT sensor, gripper, lip) against the static scene (floor, table, fixture). Collisions
between bodies that are adjacent (joined by a joint) or welded together are filtered, as the
plant filters them; every other robot–robot pair (e.g. lip vs upper arm) is checked.

:func:`check_trajectory` samples a trajectory q(t) (or a polyline of joint samples) so densely
that consecutive samples are at most ``max_step_rad`` apart in joint-space arc length (Euclidean
norm of Δq, rad; defaults to the checker's edge step) — and no denser: samples sit at equal arc
length, ≈ length/step + 1 of them — checks every sample, names the first colliding body pair and
reports the smallest robot–environment and robot–robot distances. The samples that measure the
clearance give their collision verdict from it (the checker's own criterion, distance ≤
padding), the others go to ``CheckConfigsCollisionFree``; each clearance query only reaches as
far as the running minimum (a farther pair cannot lower it), so it costs about one collision
check instead of more than two.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.common import Parallelism
from pydrake.multibody.tree import BodyIndex
from pydrake.planning import RobotCollisionType, SceneGraphCollisionChecker
from pydrake.trajectories import Trajectory

from cowlift_drake.errors import CollisionError, PlanningError
from cowlift_drake.workcell import WorkcellModel, build_workcell_model

#: Default horizon of the clearance computation (m): farther pairs are not evaluated, so a
#: reported clearance equal to the horizon means "at least this". Cost grows with it.
CLEARANCE_HORIZON_M = 0.2

_SELF = RobotCollisionType.kSelfCollision


def make_collision_checker(
    model: WorkcellModel,
    *,
    edge_step_size_rad: float = 0.01,
    env_padding_m: float = 0.0,
) -> SceneGraphCollisionChecker:
    """A collision checker for ``model``'s arm (+ FT, gripper, lip) against its scene.

    The checker owns its own copy of the workcell, rebuilt from ``model.directives`` (the
    caller's diagram is left untouched). ``edge_step_size_rad`` is the step of edge checks in
    joint space (Euclidean, rad); ``env_padding_m`` inflates every robot–environment pair (m).
    """
    if not (math.isfinite(edge_step_size_rad) and edge_step_size_rad > 0.0):
        raise PlanningError(f"edge_step_size_rad must be positive, got {edge_step_size_rad}")
    if not (math.isfinite(env_padding_m) and env_padding_m >= 0.0):
        raise PlanningError(f"env_padding_m must be >= 0, got {env_padding_m}")
    own = build_workcell_model(model.directives, time_step_s=model.time_step_s,
                               packages=model.packages)
    return SceneGraphCollisionChecker(
        model=own.diagram,
        robot_model_instances=own.robot_instances,
        edge_step_size=edge_step_size_rad,
        env_collision_padding=env_padding_m,
        self_collision_padding=0.0,
    )


@dataclass
class CollisionReport:
    """Result of :func:`check_trajectory`.

    ``first_collision_index`` indexes the dense samples (``n_samples`` of them);
    ``first_collision_time_s`` is the trajectory time (or the interpolated ``times_s`` of a
    q path; ``None`` for a q path without times). ``body_pair`` is ("model::body" of the robot,
    "model::body" of the other body). ``min_clearance_m`` is the smallest robot–environment
    signed distance over the samples (negative: penetration; capped at the clearance horizon);
    ``min_self_clearance_m`` the same for robot–robot pairs that are checked.
    """

    collision_free: bool
    n_samples: int
    first_collision_time_s: float | None
    first_collision_index: int | None
    body_pair: tuple[str, str] | None
    min_clearance_m: float | None
    min_self_clearance_m: float | None = None
    first_collision_q: np.ndarray | None = None
    max_step_rad: float = 0.0

    def summary(self) -> str:
        if self.collision_free:
            clr = (
                ""
                if self.min_clearance_m is None
                else f", min clearance {self.min_clearance_m:.3f} m"
            )
            return f"collision-free over {self.n_samples} samples{clr}"
        where = (
            f"t = {self.first_collision_time_s:.3f} s"
            if self.first_collision_time_s is not None
            else f"sample {self.first_collision_index}"
        )
        a, b = self.body_pair or ("?", "?")
        return f"collision at {where}: {a} vs {b}"


def body_name(checker: SceneGraphCollisionChecker, body_index) -> str:
    """``"model_instance::body"`` of a body of the checker's plant."""
    plant = checker.plant()
    body = plant.get_body(body_index)
    return f"{plant.GetModelInstanceName(body.model_instance())}::{body.name()}"


def _dense_q_path(
    q_path: np.ndarray, times_s: np.ndarray | None, step: float
) -> tuple[np.ndarray, np.ndarray | None]:
    """Linear interpolation of the rows of ``q_path`` with ‖Δq‖ ≤ step between samples."""
    seg = np.diff(q_path, axis=0)
    lengths = np.linalg.norm(seg, axis=1)
    counts = np.maximum(1, np.ceil(lengths / step).astype(int))
    samples = [q_path[:1]]
    times = [times_s[:1]] if times_s is not None else None
    for i, n in enumerate(counts):
        a = (np.arange(1, n + 1) / n)[:, None]
        samples.append(q_path[i] + a * seg[i])
        if times is not None:
            times.append(times_s[i] + a[:, 0] * (times_s[i + 1] - times_s[i]))
    return np.vstack(samples), (np.concatenate(times) if times is not None else None)


def _subdivide(t: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """``t`` with interval i split into ``counts[i]`` equal parts (counts ≥ 1)."""
    extra = np.maximum(counts, 1) - 1
    if not np.any(extra):
        return t
    i = np.repeat(np.arange(len(extra)), extra)
    start = np.concatenate([[0], np.cumsum(extra)[:-1]])
    j = np.arange(int(extra.sum())) - np.repeat(start, extra) + 1
    new = t[i] + (t[i + 1] - t[i]) * j / np.repeat(np.maximum(counts, 1), extra)
    return np.union1d(t, new)


def _refine_until(traj: Trajectory, t: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """``t`` with points added until ‖q(t_{k+1}) − q(t_k)‖ ≤ step everywhere; (t, q(t))."""
    for _ in range(30):
        q = np.asarray(traj.vector_values(t)).T
        d = np.linalg.norm(np.diff(q, axis=0), axis=1)
        if not np.any(d > step):
            return t, q
        t = _subdivide(t, np.ceil(d / step).astype(int))
    raise PlanningError("check_trajectory: the trajectory could not be sampled finely enough")


#: Arc-length resampling aims at this fraction of the step, so that the chords almost never
#: need the final refinement.
_ARC_FILL = 0.98


def _dense_trajectory(traj: Trajectory, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Times t_k and q(t_k) at most ``step`` apart in joint-space arc length, as few as that allows.

    The arc length ℓ = ∫‖q̇‖ dt is measured on a sampling fine enough that each piece is
    ≤ step/2, each piece counted as max(chord, Δt · mean ‖q̇‖ of its ends) — the chord alone
    would miss a path that turns back between two samples. The samples are then placed at equal
    arc length ≈ 0.98 step (ℓ⁻¹ interpolated linearly), and any chord still longer than
    ``step`` is split: about ℓ(T)/step + 1 samples, and a colliding stretch longer than ``step``
    always holds one.
    """
    t0, t1 = traj.start_time(), traj.end_time()
    velocity = traj.MakeDerivative(1)
    t = np.linspace(t0, t1, max(2, math.ceil((t1 - t0) / 0.05) + 1))
    piece = 0.5 * step
    for _ in range(30):
        q = np.asarray(traj.vector_values(t)).T
        speed = np.linalg.norm(np.asarray(velocity.vector_values(t)), axis=0)
        chord = np.linalg.norm(np.diff(q, axis=0), axis=1)
        arc = np.maximum(chord, np.diff(t) * 0.5 * (speed[1:] + speed[:-1]))
        if not np.any(arc > piece):
            break
        t = _subdivide(t, np.ceil(arc / piece).astype(int))
    else:
        raise PlanningError("check_trajectory: the trajectory could not be sampled finely enough")
    length = np.concatenate([[0.0], np.cumsum(arc)])
    n = max(1, math.ceil(length[-1] / (_ARC_FILL * step)))
    t_out = np.interp(np.linspace(0.0, length[-1], n + 1), length, t)
    t_out[0], t_out[-1] = t0, t1
    t_out = np.unique(t_out)
    if len(t_out) < 2:
        t_out = np.array([t0, t1])
    return _refine_until(traj, t_out, step)


class _ClearanceTracker:
    """Smallest robot–environment and robot–robot distances (geometric, m) over samples.

    A pair can lower a running minimum M only if its distance is below M, i.e. its checker
    distance (geometric − padding) is below M − padding; each query asks for no more than that
    (``influence``), which returns the same minima as the full horizon at a fraction of the
    cost. A returned checker distance ≤ 0 is a collision (the checker's own criterion:
    distance ≤ padding).
    """

    def __init__(self, checker: SceneGraphCollisionChecker, horizon: float):
        self.checker = checker
        self.horizon = horizon
        self.min_env = horizon
        self.min_self = horizon
        self.padding = np.asarray(checker.GetPaddingMatrix())
        plant = checker.plant()
        robot = np.array([checker.IsPartOfRobot(plant.get_body(BodyIndex(b)))
                          for b in range(plant.num_bodies())])
        pad_env = self.padding[np.ix_(robot, ~robot)]
        pad_self = self.padding[np.ix_(robot, robot)]
        self.pad_env_min = float(pad_env.min()) if pad_env.size else 0.0
        self.pad_self_min = float(pad_self.min()) if pad_self.size else 0.0
        self.uniform_env = checker.MaybeGetUniformRobotEnvironmentPadding()
        self.uniform_self = checker.MaybeGetUniformRobotRobotPadding()

    def influence(self) -> float:
        wanted = max(self.min_env - self.pad_env_min, self.min_self - self.pad_self_min)
        return min(self.horizon, max(wanted, 1e-6))

    def add(self, q: np.ndarray) -> bool:
        """Update the minima with configuration ``q``; True if ``q`` is collision-free."""
        clearance = self.checker.CalcRobotClearance(q, self.influence())
        if clearance.size() == 0:
            return True
        d = np.asarray(clearance.distances())
        self_mask = np.array([k == _SELF for k in clearance.collision_types()])
        if self.uniform_env is not None and self.uniform_self is not None:
            geometric = d + np.where(self_mask, self.uniform_self, self.uniform_env)
        else:  # the checker subtracts the padding; add it back for geometric distances
            r = np.array([int(i) for i in clearance.robot_indices()])
            o = np.array([int(i) for i in clearance.other_indices()])
            geometric = d + self.padding[r, o]
        if np.any(~self_mask):
            self.min_env = min(self.min_env, float(geometric[~self_mask].min()))
        if np.any(self_mask):
            self.min_self = min(self.min_self, float(geometric[self_mask].min()))
        return bool(d.min() > 0.0)


def check_trajectory(
    checker: SceneGraphCollisionChecker,
    trajectory_or_q_path: Trajectory | np.ndarray,
    *,
    times_s: np.ndarray | None = None,
    max_step_rad: float | None = None,
    compute_clearance: bool = True,
    clearance_horizon_m: float = CLEARANCE_HORIZON_M,
    clearance_stride: int = 4,
) -> CollisionReport:
    """Check a trajectory q(t) or a joint polyline (N × n, rad) sample by sample.

    Samples are spaced so that the joint-space arc length between neighbours (hence ‖Δq‖₂) is
    at most ``max_step_rad`` (default: the checker's edge step), at equal arc length. A q path
    is interpolated linearly between its rows (every row is a sample); ``times_s`` (N,
    increasing) gives the rows' times for reporting. With ``compute_clearance`` the robot's
    signed distances (up to ``clearance_horizon_m``) are evaluated at every
    ``clearance_stride``-th sample (and the last) for ``min_clearance_m`` and
    ``min_self_clearance_m`` (m, geometric: the padding added back), and those samples' collision
    verdicts come from the same query; every other sample is checked by the checker. The verdict
    uses every sample; the clearance figure is the coarser measurement (default stride 4, i.e.
    every ~0.04 rad).
    """
    if clearance_stride < 1:
        raise PlanningError(f"check_trajectory: clearance_stride must be ≥ 1, got {clearance_stride}")
    step = checker.edge_step_size() if max_step_rad is None else float(max_step_rad)
    if not (math.isfinite(step) and step > 0.0):
        raise PlanningError(f"check_trajectory: max_step_rad must be positive, got {step}")
    horizon = float(clearance_horizon_m)
    if not (math.isfinite(horizon) and horizon > 0.0):
        raise PlanningError(f"check_trajectory: clearance_horizon_m must be positive: {horizon}")
    n = checker.plant().num_positions()
    if isinstance(trajectory_or_q_path, Trajectory):
        if trajectory_or_q_path.rows() != n or trajectory_or_q_path.cols() != 1:
            raise PlanningError(
                f"check_trajectory: trajectory is {trajectory_or_q_path.rows()}×"
                f"{trajectory_or_q_path.cols()}, the plant has {n} positions"
            )
        t, q = _dense_trajectory(trajectory_or_q_path, step)
    else:
        q_path = np.asarray(trajectory_or_q_path, dtype=float)
        if q_path.ndim != 2 or q_path.shape[1] != n or q_path.shape[0] < 1:
            raise PlanningError(
                f"check_trajectory: q path has shape {q_path.shape}, expected (N, {n})"
            )
        if not np.all(np.isfinite(q_path)):
            row = int(np.flatnonzero(~np.all(np.isfinite(q_path), axis=1))[0])
            raise PlanningError(f"check_trajectory: q path row {row} is not finite")
        if times_s is not None:
            times_s = np.asarray(times_s, dtype=float)
            if times_s.shape != (q_path.shape[0],) or np.any(np.diff(times_s) < 0):
                raise PlanningError(
                    f"check_trajectory: times_s must be {q_path.shape[0]} non-decreasing values"
                )
        q, t = _dense_q_path(q_path, times_s, step)

    free = np.ones(len(q), bool)
    min_env = min_self = None
    if compute_clearance:
        # The clearance samples give their collision verdict too (a checker distance < 0); the
        # first and last go first, where the arm is closest to the table and the fixture.
        stride = np.unique(np.concatenate([np.arange(0, len(q), clearance_stride), [len(q) - 1]]))
        order = np.concatenate([stride[:1], stride[-1:], stride[1:-1]]) if len(stride) > 1 \
            else stride
        tracker = _ClearanceTracker(checker, horizon)
        for k in order:
            free[k] = tracker.add(q[k])
        min_env, min_self = tracker.min_env, tracker.min_self
        rest = np.setdiff1d(np.arange(len(q)), stride, assume_unique=True)
    else:
        rest = np.arange(len(q))
    if rest.size:
        free[rest] = np.asarray(
            checker.CheckConfigsCollisionFree(q[rest], parallelize=Parallelism(False)), bool
        )
    colliding = np.flatnonzero(~free)
    first = int(colliding[0]) if colliding.size else None
    pair = None
    if first is not None:
        pair = _colliding_pair(checker, q[first])

    return CollisionReport(
        collision_free=first is None,
        n_samples=len(q),
        first_collision_time_s=(None if first is None or t is None else float(t[first])),
        first_collision_index=first,
        body_pair=pair,
        min_clearance_m=min_env,
        min_self_clearance_m=min_self,
        first_collision_q=None if first is None else q[first].copy(),
        max_step_rad=step,
    )


def _colliding_pair(checker: SceneGraphCollisionChecker, q: np.ndarray) -> tuple[str, str]:
    """The most penetrating unfiltered pair at ``q`` (distance minus padding, as the checker)."""
    clearance = checker.CalcRobotClearance(q, 1e-3)
    best, best_d = None, math.inf
    for r, o, d in zip(
        clearance.robot_indices(), clearance.other_indices(), clearance.distances(), strict=True
    ):
        if d < best_d:
            best, best_d = (r, o), d
    if best is None:  # should not happen: the checker reported a collision
        return ("?", "?")
    return (body_name(checker, best[0]), body_name(checker, best[1]))


def describe_collision(checker: SceneGraphCollisionChecker, q: np.ndarray) -> str:
    """Which bodies collide at ``q`` and how: ``"crx25ia::link_3 vs table::top (penetration
    12.0 mm)"``, or, for a pair closer than the checker's padding without touching, ``"... (8.0
    mm apart, within the 50.0 mm padding)"``. The pair is the checker's most penetrating
    unfiltered one (its distance minus padding, as the checker decides)."""
    clearance = checker.CalcRobotClearance(q, 1e-3)
    padding = np.asarray(checker.GetPaddingMatrix())
    best, best_d = None, math.inf
    for r, o, d in zip(
        clearance.robot_indices(), clearance.other_indices(), clearance.distances(), strict=True
    ):
        if d < best_d:
            best, best_d = (int(r), int(o)), float(d)
    if best is None:
        return "no colliding pair reported by the collision checker"
    pad = float(padding[best[0], best[1]])
    geometric = best_d + pad
    a, b = body_name(checker, BodyIndex(best[0])), body_name(checker, BodyIndex(best[1]))
    if geometric < 0.0 or pad <= 0.0:
        return f"{a} vs {b} (penetration {-geometric * 1e3:.1f} mm)"
    return f"{a} vs {b} ({geometric * 1e3:.1f} mm apart, within the {pad * 1e3:.1f} mm padding)"


def require_collision_free(report: CollisionReport) -> None:
    """Raise CollisionError (naming the body pair and time/sample) unless collision-free."""
    if not report.collision_free:
        raise CollisionError(f"trajectory refused: {report.summary()}")
