"""How far one path is from another (the repaired or BiTRRT path from the DMP path).

Both paths are resampled at M points of equal normalized arc length λ ∈ [0, 1] (TCP arc length
for TCP figures, joint-space arc length for joint figures) and compared point by point:

    RMS = sqrt(1/M Σ_k ‖a(λ_k) − b(λ_k)‖²),   max = max_k ‖a(λ_k) − b(λ_k)‖,
    Δz̄ = 1/M Σ_k (z_a(λ_k) − z_b(λ_k))       (mean TCP height change, m),

so two paths that share a start and goal are compared at equal progress, whatever their
sampling. Units: m for TCP positions, rad for joint positions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Resampling points of :func:`resample_by_arc`.
N_RESAMPLE = 200


def resample_by_arc(x: np.ndarray, n: int = N_RESAMPLE) -> np.ndarray:
    """``n`` points of the polyline ``x`` (K × d) at equal arc length, its ends included
    (repeated points — zero-length segments — are dropped first; a polyline of zero length
    gives ``n`` copies of its first point)."""
    x = np.asarray(x, float)
    seg = np.linalg.norm(np.diff(x, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0.0:
        return np.repeat(x[:1], n, axis=0)
    keep = np.concatenate([[True], seg > 0])
    s, x = s[keep], x[keep]
    u = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(u, s, x[:, i]) for i in range(x.shape[1])])


@dataclass
class PathDeviation:
    """Deviation of a path from a reference path (see the module docstring)."""

    tcp_rms_m: float
    tcp_max_m: float
    joint_rms_rad: float
    joint_max_rad: float
    mean_height_change_m: float

    def as_dict(self) -> dict:
        return {"tcp_rms_from_dmp_m": self.tcp_rms_m, "tcp_max_from_dmp_m": self.tcp_max_m,
                "joint_rms_from_dmp_rad": self.joint_rms_rad,
                "joint_max_from_dmp_rad": self.joint_max_rad,
                "mean_tcp_height_change_m": self.mean_height_change_m}


def path_deviation(tcp: np.ndarray, q: np.ndarray, tcp_ref: np.ndarray,
                   q_ref: np.ndarray) -> PathDeviation:
    """Deviation of the path (``tcp`` K × 3 m, ``q`` K × n rad) from the reference path."""
    a, b = resample_by_arc(tcp), resample_by_arc(tcp_ref)
    qa, qb = resample_by_arc(q), resample_by_arc(q_ref)
    dp = np.linalg.norm(a - b, axis=1)
    dq = np.linalg.norm(qa - qb, axis=1)
    return PathDeviation(
        tcp_rms_m=float(np.sqrt(np.mean(dp ** 2))), tcp_max_m=float(dp.max()),
        joint_rms_rad=float(np.sqrt(np.mean(dq ** 2))), joint_max_rad=float(dq.max()),
        mean_height_change_m=float(np.mean(a[:, 2] - b[:, 2])),
    )
