"""Synthetic kinesthetic demonstrations: a person hand-guides the TCP along their preferred path.

Until real recordings exist (``cowlift record-demo``), a demonstration is synthesized the way a
user would teach it: the TCP moves from near a pick pose to near a place pose along a personal
Cartesian path, then the joint trajectory is obtained by IK and sampled like a joint status stream.

The preferred path (world frame, u ∈ [0, 1] the path parameter)::

    p(u) = p0 + (p1 − p0) u + h_lift · b(u) ẑ + d_in · b(u) r̂_in
    b(u) = sin(π u)^k                                      (k: ``bump_sharpness``)

``h_lift`` (m) is how far above the straight line the user carries the part (taller users carry it
higher), ``d_in`` (m) how much they pull it toward the robot base (``r̂_in`` points from the chord's
midpoint to the base axis, horizontal). The TCP points down; its yaw is interpolated linearly
from the start to the goal orientation (the part keeps pointing toward the partner). Timing along the path is
a minimum-jerk profile ``u(t) = 10ξ³ − 15ξ⁴ + 6ξ⁵``, ``ξ = t/T``. Hand-guiding noise is a smooth,
zero-mean joint perturbation (sum of a few low-frequency sines that vanish at both ends, amplitude
``noise_rad``) plus encoder quantization (``quantum_rad``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw
from scipy.interpolate import CubicSpline

from cowlift_drake.dmp.demo import Demo
from cowlift_drake.planning.ik import solve_tcp_ik
from cowlift_drake.workcell import WorkcellModel


@dataclass
class TeachingStyle:
    """How a user teaches the transport (see the module docstring for the path model)."""

    lift_m: float = 0.30
    toward_base_m: float = 0.15
    bump_sharpness: float = 1.0
    duration_s: float = 10.0
    sample_rate_hz: float = 100.0
    noise_rad: float = 0.002
    quantum_rad: float = 1e-5
    n_ik_waypoints: int = 41


def tcp_path_points(p0: np.ndarray, p1: np.ndarray, style: TeachingStyle, u: np.ndarray
                    ) -> np.ndarray:
    """The preferred TCP path ``p(u)`` (m, world) at parameters ``u`` (module docstring)."""
    p0 = np.asarray(p0, float)
    p1 = np.asarray(p1, float)
    u = np.asarray(u, float)[:, None]
    b = np.sin(np.pi * u) ** style.bump_sharpness
    mid = 0.5 * (p0 + p1)
    inward = -np.array([mid[0], mid[1], 0.0])
    norm = np.linalg.norm(inward)
    inward = inward / norm if norm > 1e-9 else np.zeros(3)
    return p0 + (p1 - p0) * u + style.lift_m * b * np.array([0, 0, 1.0]) \
        + style.toward_base_m * b * inward


def _tcp_pose(p: np.ndarray, yaw0: float, yaw1: float, u: float) -> RigidTransform:
    yaw = yaw0 + (yaw1 - yaw0) * u
    return RigidTransform(RollPitchYaw(np.pi, 0.0, yaw), p)


def synthesize_demo(
    model: WorkcellModel,
    X_WT_start: RigidTransform,
    X_WT_goal: RigidTransform,
    q_seed: np.ndarray,
    style: TeachingStyle | None = None,
    *,
    seed: int = 0,
) -> Demo:
    """A hand-guided demonstration from ``X_WT_start`` to ``X_WT_goal`` in joint space.

    ``q_seed`` picks the IK branch (the first waypoint is seeded with it, each next one with the
    previous solution). Returns a :class:`~cowlift_drake.dmp.demo.Demo` sampled at
    ``style.sample_rate_hz`` over ``style.duration_s``.
    """
    style = style or TeachingStyle()
    rng = np.random.default_rng(seed)
    plant = model.plant
    p0 = X_WT_start.translation()
    p1 = X_WT_goal.translation()
    # Yaw of the TCP relative to the gripper-down orientation with the part along +x.
    rpy0 = RollPitchYaw(X_WT_start.rotation())
    rpy1 = RollPitchYaw(X_WT_goal.rotation())
    yaw0, yaw1 = rpy0.yaw_angle(), np.unwrap([rpy0.yaw_angle(), rpy1.yaw_angle()])[1]
    u_wp = np.linspace(0.0, 1.0, style.n_ik_waypoints)
    pts = tcp_path_points(p0, p1, style, u_wp)
    q_wp = []
    q_prev = np.asarray(q_seed, float)
    for k, (u, p) in enumerate(zip(u_wp, pts, strict=True)):
        X = X_WT_start if k == 0 else X_WT_goal if k == len(u_wp) - 1 else \
            _tcp_pose(p, yaw0, yaw1, u)
        q_prev = solve_tcp_ik(plant, model.tcp_frame, X, q_prev,
                              what=f"demo waypoint {k} (u={u:.2f})")
        q_wp.append(q_prev)
    q_wp = np.array(q_wp)
    spline = CubicSpline(u_wp, q_wp, axis=0, bc_type="clamped")

    t = np.arange(0.0, style.duration_s + 1e-9, 1.0 / style.sample_rate_hz)
    xi = t / t[-1]
    u_t = 10 * xi**3 - 15 * xi**4 + 6 * xi**5
    q = spline(u_t)
    n = q.shape[1]
    # Smooth hand-guiding perturbation that vanishes at both ends.
    wobble = np.zeros_like(q)
    for _ in range(3):
        freq = rng.uniform(0.5, 2.0)
        amp = rng.normal(0.0, style.noise_rad, size=n)
        wobble += np.sin(np.pi * freq * xi)[:, None] * np.sin(np.pi * xi)[:, None] * amp
    q = q + wobble
    if style.quantum_rad > 0:
        q = np.round(q / style.quantum_rad) * style.quantum_rad
    names = tuple(plant.GetJointByName(f"joint_{i + 1}", model.robot).name() for i in range(n))
    return Demo(t_s=t, q=q, joint_names=names)
