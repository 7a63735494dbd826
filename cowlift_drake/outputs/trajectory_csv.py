"""Atomic CSV/JSON writers and the timed-trajectory CSV (the command line is in
:mod:`cowlift_drake.cli`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cowlift_drake.fileio import write_csv_atomic, write_json_atomic  # re-exported


def save_trajectory_csv(path: Path, planned, rate_hz: float = 100.0) -> None:
    """Samples of the timed trajectory q(t), q̇(t) at ``rate_hz`` (t_s, q_i_rad, v_i_rad_s)."""
    traj = planned.timed.trajectory
    t = np.linspace(traj.start_time(), traj.end_time(),
                    max(2, round(planned.duration_s * rate_hz) + 1))
    q = np.array([traj.value(ti).ravel() for ti in t])
    v = np.array([traj.EvalDerivative(ti, 1).ravel() for ti in t])
    n = q.shape[1]
    header = ["t_s"] + [f"q{i + 1}_rad" for i in range(n)] + [f"v{i + 1}_rad_s" for i in range(n)]
    write_csv_atomic(path, header, (np.concatenate([[ti], qi, vi]) for ti, qi, vi in
                                    zip(t, q, v, strict=True)))


__all__ = ["save_trajectory_csv", "write_csv_atomic", "write_json_atomic"]
