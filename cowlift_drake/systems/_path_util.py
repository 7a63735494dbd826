"""Helpers shared by the execution systems: a trajectory evaluated on a relative time axis.

Every execution system sees a trajectory through its *nominal time* ``s ∈ [0, T]`` (seconds),
measured from the trajectory's own ``start_time()``; ``τ(s) = trajectory.value(t0 + s)``.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.trajectories import Trajectory

from cowlift_drake.errors import CowliftError

#: Below this norm of dτ/ds the tangent is taken from a chord instead (the path is at rest there).
_REST_DERIVATIVE_NORM = 1e-9


class TrajectoryError(CowliftError):
    """A trajectory handed to an execution system is unusable (wrong shape, empty, non-finite)."""


class NominalPath:
    """A column-vector ``Trajectory`` on the nominal-time axis ``s ∈ [0, duration_s]``.

    ``value(s)`` and ``derivative(s)`` clamp ``s`` into the domain. ``unit_tangent(s)`` is the unit
    direction of motion along increasing ``s``: ``τ'(s)/‖τ'(s)‖`` where the path moves, and where
    it is at rest (``τ'(s) ≈ 0``, e.g. at the start and end of a time-optimal timing) the direction
    of the chord to the next point that differs, ``τ(s+h) − τ(s)`` (``τ(s) − τ(s−h)`` at the end),
    so it is defined at start. A path that never moves has the zero vector as tangent.
    """

    def __init__(self, trajectory: Trajectory, name: str, rows: int | None = None):
        if not isinstance(trajectory, Trajectory):
            raise TrajectoryError(
                f"{name}: expected a pydrake.trajectories.Trajectory, got "
                f"{type(trajectory).__name__}"
            )
        if trajectory.cols() != 1:
            raise TrajectoryError(
                f"{name}: expected a column-vector trajectory, got {trajectory.rows()}×"
                f"{trajectory.cols()}"
            )
        if rows is not None and trajectory.rows() != rows:
            raise TrajectoryError(
                f"{name}: expected {rows} rows, got {trajectory.rows()}"
            )
        self.t0 = float(trajectory.start_time())
        self.duration_s = float(trajectory.end_time()) - self.t0
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise TrajectoryError(
                f"{name}: expected a positive finite duration, got {self.duration_s!r} s"
            )
        self.rows = int(trajectory.rows())
        self._traj = trajectory
        self._dtraj = trajectory.MakeDerivative(1) if trajectory.has_derivative() else None
        for s in (0.0, 0.5 * self.duration_s, self.duration_s):
            if not np.all(np.isfinite(self.value(s))):
                raise TrajectoryError(f"{name}: non-finite value at s = {s:.6g} s")

    def clamp(self, s: float) -> float:
        return min(max(s, 0.0), self.duration_s)

    def value(self, s: float) -> np.ndarray:
        return self._traj.value(self.t0 + self.clamp(s))[:, 0]

    def derivative(self, s: float) -> np.ndarray:
        t = self.t0 + self.clamp(s)
        if self._dtraj is not None:
            return self._dtraj.value(t)[:, 0]
        return self._traj.EvalDerivative(t, 1)[:, 0]

    def unit_tangent(self, s: float) -> np.ndarray:
        s = self.clamp(s)
        d = self.derivative(s)
        n = float(np.linalg.norm(d))
        if n > _REST_DERIVATIVE_NORM:
            return d / n
        # At rest: the chord to the first point ahead that differs (behind, if none ahead does).
        here = self.value(s)
        for sign in (1.0, -1.0):
            h = 1e-4 * self.duration_s
            while True:
                chord = sign * (self.value(s + sign * h) - here)
                n = float(np.linalg.norm(chord))
                if n > _REST_DERIVATIVE_NORM:
                    return chord / n
                if h >= self.duration_s:
                    break
                h *= 4.0
        return np.zeros(self.rows)


def cross3_list(a, b) -> list[float]:
    """``a × b`` for 3-vectors (any sequences), as a list of floats."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return [a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0]


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a × b`` for 3-vectors (``np.cross`` costs ~100 µs per call, this ~2 µs)."""
    return np.array(cross3_list(a, b))


def all_finite(x: np.ndarray) -> bool:
    """Whether every entry of ``x`` is finite."""
    return bool(np.isfinite(x).all())


def stable_sigmoid(x: float) -> float:
    """``1/(1 + e^(−x))`` without overflow for large ``|x|``."""
    if x >= 0.0:
        return 1.0 / (1.0 + math.exp(-x))
    e = math.exp(x)
    return e / (1.0 + e)
