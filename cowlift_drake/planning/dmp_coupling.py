"""A DMP with an obstacle coupling term: the comparison approach of benchmarks/clutter.py.

The DMP's transformation system (cowlift_drake/dmp/primitive.py, unchanged) gets a repulsive coupling
acceleration from the collision checker's distances, in joint space (a potential-field coupling
in the spirit of Park et al. 2008 / Hoffmann et al. 2009, with the checker's signed distances
d_i(q) (geometric − padding, m) and their Jacobians ∇d_i (1/rad·m) in place of a point
obstacle), active only for pairs closer than the margin m scaled by the phase x(t) (1 → 0.01),
so that the pick's and the place's own closeness to the table and the fixture (a few mm
beyond the padding) does not push the rollout away from its goal:

    ÿ = ÿ_DMP(t, y, ẏ) + C(t, y),   C = k Σ_{i: d_i < m x(t)} ((m x(t) − d_i) / λ) ∇d_i(y)
                                                                                  (rad/s²),

integrated by semi-implicit Euler on the rollout grid (Δt = ``dmp.path_dt_s``) up to 2τ and cut
at the goal as the plain rollout is. ``k`` (rad/s²), ``λ`` (m) and ``m`` (m) are the gain, the
length scale and the margin. The coupled path is then timed and re-checked by the planner like
any other: the coupling guarantees nothing.
"""

from __future__ import annotations

import numpy as np

from cowlift_drake.dmp.primitive import Dmp
from cowlift_drake.errors import PlanningError
from cowlift_drake.planning.repair import CheckerClearance
from cowlift_drake.systems.dmp_generator import GOAL_TOLERANCE_RAD

#: Coupling gain k (rad/s²), length scale λ (m) and margin m (m).
GAIN_RAD_S2 = 3.0
DECAY_M = 0.01
MARGIN_M = 0.02


def coupled_path(dmp: Dmp, checker, start: np.ndarray, goal: np.ndarray, *,
                 path_dt_s: float = 0.01, gain: float = GAIN_RAD_S2, decay_m: float = DECAY_M,
                 margin_m: float = MARGIN_M) -> np.ndarray:
    """The coupled rollout's positions from ``start`` to ``goal`` (K × n, rad)."""
    clear = CheckerClearance(checker, margin_m)
    y = np.asarray(start, float).copy()
    yd = np.zeros_like(y)
    goal = np.asarray(goal, float)
    out = [y.copy()]
    t = 0.0
    while t < 2.0 * dmp.duration_s:
        acc = dmp.acceleration(t, y, yd, y0=start, goal=goal)
        d, J = clear.at(y)
        m = margin_m * float(dmp.phase(t))
        push = np.maximum(m - d, 0.0) / decay_m
        if np.any(push > 0.0):
            acc = acc + gain * (push[:, None] * J).sum(axis=0)
        yd = yd + path_dt_s * acc
        y = y + path_dt_s * yd
        t += path_dt_s
        out.append(y.copy())
        if np.max(np.abs(y - goal)) < GOAL_TOLERANCE_RAD:
            out.append(goal.copy())
            return np.asarray(out)
    raise PlanningError(f"the coupled DMP rollout does not reach the goal within {t:.1f} s "
                        f"(error {np.max(np.abs(y - goal)):.2e} rad)")
