"""Plans for the study's runs: the DMP path of a user's demo or a seeded BiTRRT path.

Both come straight from :meth:`TransportPlanner.plan` (the DMP plan with the planner's demo and
DMP, the BiTRRT plan with the run's seed). The DMP path's goal tail needs no special handling
here: :func:`cowlift_drake.systems.dmp_generator.generate_path` already cuts the rollout's
asymptotic creep 5 mrad before the goal and ends it with one straight step to g.
"""

from __future__ import annotations

import numpy as np

from cowlift_drake.planning.transport import PlannedTransport, TransportPlanner


def plan_run(planner: TransportPlanner, index: int, planner_name: str, *,
             seed: int | None = None) -> PlannedTransport:
    """A timed, collision-checked plan of transport ``index`` with ``planner_name``
    (``"dmp"`` or ``"bitrrt"``; the seed is used by BiTRRT only). Raises like
    :meth:`TransportPlanner.plan` (PlanningError, CollisionError, LimitViolationError)."""
    if planner_name == "dmp":
        return planner.plan(index, "dmp")
    return planner.plan(index, planner_name, seed=seed)


def resample_polyline(points: np.ndarray, n: int) -> np.ndarray:
    """``n`` points equally spaced in arc length along the polyline ``points`` (K × d)."""
    points = np.asarray(points, float)
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return np.repeat(points[:1], n, axis=0)
    keep = np.concatenate([[True], seg > 0])
    s, pts = s[keep], points[keep]
    u = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(u, s, pts[:, j]) for j in range(points.shape[1])])
