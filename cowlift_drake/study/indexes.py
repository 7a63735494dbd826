"""The paper's trajectory indexes, and the study's extra ones, as plain functions.

Input rows are dicts with at least ``user``, ``mode`` and the measured field (one row per
finished run; failed runs are left out by the caller). Units: s, m.

- Time index (paper eq. 12): ``T_i,mode`` = mean duration of user i's runs in ``mode``;
  ``T_avg,mode = (1/n) Σ_i T_i,mode`` over the n users with such runs; the spread reported with it
  is the sample standard deviation (ddof = 1) of the ``T_i,mode`` over users.
- Increase with scaling, per planner p: ``T_avg,p_v / T_avg,p − 1``.
- Height index (paper eq. 13): ``R_height,i,p = Z_avg,i,p / U_height,i`` with ``Z_avg,i,p`` the
  mean over user i's runs with planner p, scaled and unscaled pooled, of the run's mean TCP height
  (time average over the transport, m, world z; floor at z = 0).
- Height trend: Pearson's r between ``R_height`` and the users' heights, per planner.
- Path variability of one query: the paths (TCP positions) are resampled at ``n`` points equally
  spaced in arc length; with p̄_k the mean path, the spread is
  ``rms = sqrt(mean_{j,k} ‖p_j,k − p̄_k‖²)`` and ``max = max_{j,k} ‖p_j,k − p̄_k‖``.
- Speed override (σ) per phase of the path: mean σ while the nominal progress s/T is below
  ``edge`` (start), above ``1 − edge`` (near the fixture) and in between.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from cowlift_drake.errors import AnalysisError
from cowlift_drake.modes import parse_mode
from cowlift_drake.planning.deviation import resample_by_arc


@dataclass
class TimeStat:
    """``T_avg,mode`` (s) with its spread over users, and over runs, and ``T_i,mode`` per user."""

    mode: str
    mean_s: float
    std_s: float
    n_users: int
    n_runs: int
    std_runs_s: float
    per_user_s: dict[str, float] = field(default_factory=dict)


def _std(values: Sequence[float]) -> float:
    return float(np.std(values, ddof=1)) if len(values) >= 2 else math.nan


def _by(rows: Iterable[Mapping], *keys: str, value: str) -> dict[tuple, list[float]]:
    out: dict[tuple, list[float]] = defaultdict(list)
    for r in rows:
        v = float(r[value])
        if not math.isfinite(v):
            raise AnalysisError(f"run {r.get('run_id', r)}: {value} is {v}")
        out[tuple(r[k] for k in keys)].append(v)
    return out


def time_index(rows: Iterable[Mapping], modes: Sequence[str] | None = None) -> dict[str, TimeStat]:
    """``T_avg,mode`` for each mode (rows need ``user``, ``mode``, ``duration_s``)."""
    rows = list(rows)
    groups = _by(rows, "mode", "user", value="duration_s")
    modes = list(modes) if modes is not None else sorted({m for m, _ in groups})
    out = {}
    for mode in modes:
        per_user = {u: float(np.mean(v)) for (m, u), v in groups.items() if m == mode}
        runs = [x for (m, _), v in groups.items() if m == mode for x in v]
        t = list(per_user.values())
        out[mode] = TimeStat(
            mode=mode, mean_s=float(np.mean(t)) if t else math.nan, std_s=_std(t),
            n_users=len(t), n_runs=len(runs), std_runs_s=_std(runs),
            per_user_s=dict(sorted(per_user.items())),
        )
    return out


def scaling_increase(stats: Mapping[str, TimeStat]) -> dict[str, float]:
    """Relative increase of ``T_avg`` with velocity scaling, per planner (0.35 = +35 %)."""
    out = {}
    for mode, st in stats.items():
        planner, scaled = parse_mode(mode)
        if scaled or f"{planner}_v" not in stats:
            continue
        out[planner] = stats[f"{planner}_v"].mean_s / st.mean_s - 1.0
    return out


def height_average(rows: Iterable[Mapping]) -> dict[str, dict[str, float]]:
    """``Z_avg,i,p`` (m): user → planner → mean of ``mean_tcp_height_m`` over the user's runs
    with that planner, scaled and unscaled pooled (rows need ``user``, ``mode``,
    ``mean_tcp_height_m``)."""
    pooled: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for (user, mode), v in _by(rows, "user", "mode", value="mean_tcp_height_m").items():
        pooled[user][parse_mode(mode)[0]].extend(v)
    return {u: {p: float(np.mean(v)) for p, v in sorted(d.items())}
            for u, d in sorted(pooled.items())}


def height_ratio(rows: Iterable[Mapping], heights_m: Mapping[str, float]
                 ) -> dict[str, dict[str, float]]:
    """``R_height,i,p = Z_avg,i,p / U_height,i``: user → planner → ratio."""
    out = {}
    for user, by_planner in height_average(rows).items():
        if user not in heights_m:
            raise AnalysisError(f"height_ratio: no height for user {user!r}")
        h = float(heights_m[user])
        if not h > 0:
            raise AnalysisError(f"height_ratio: user {user!r} has height {h}")
        out[user] = {p: z / h for p, z in by_planner.items()}
    return out


def pearson(x: Sequence[float], y: Sequence[float]) -> float:
    """Pearson's correlation coefficient (nan with fewer than 3 pairs or a constant series)."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    if x.shape != y.shape:
        raise AnalysisError(f"pearson: {x.size} x values but {y.size} y values")
    if x.size < 3:
        return math.nan
    dx, dy = x - x.mean(), y - y.mean()
    den = math.sqrt(float(dx @ dx) * float(dy @ dy))
    return float(dx @ dy) / den if den > 0 else math.nan


def height_trend(values: Mapping[str, Mapping[str, float]], heights_m: Mapping[str, float],
                 exclude: Iterable[str] = ()) -> dict[str, float]:
    """Pearson's r between a per-user value (user → planner → value, e.g. ``R_height``) and the
    users' heights, per planner, leaving out the users in ``exclude``."""
    exclude = set(exclude)
    planners = sorted({p for d in values.values() for p in d})
    out = {}
    for p in planners:
        users = [u for u in values if u not in exclude and p in values[u]]
        out[p] = pearson([heights_m[u] for u in users], [values[u][p] for u in users])
    return out


def mean_std_paths(paths: Sequence[np.ndarray], n: int = 100) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard deviation (per coordinate, ddof = 0) of paths resampled at ``n``
    points equally spaced in arc length; both ``n × d``."""
    if not paths:
        raise AnalysisError("mean_std_paths: no paths")
    stack = np.stack([resample_by_arc(p, n) for p in paths])
    return stack.mean(axis=0), stack.std(axis=0)


def path_spread(paths: Sequence[np.ndarray], n: int = 100) -> dict[str, float]:
    """Spread of repeated plans of one query (module docstring): ``rms_m``, ``max_m``."""
    if not paths:
        raise AnalysisError("path_spread: no paths")
    stack = np.stack([resample_by_arc(p, n) for p in paths])
    dev = np.linalg.norm(stack - stack.mean(axis=0), axis=2)
    return {"n_paths": len(paths), "rms_m": float(np.sqrt(np.mean(dev**2))),
            "max_m": float(dev.max())}


def sigma_phases(progress: np.ndarray, sigma: np.ndarray, edge: float = 0.15) -> dict[str, float]:
    """Mean speed override σ at the start, in the middle and near the end of the path
    (``progress`` = s/T in [0, 1], samples while moving)."""
    progress = np.asarray(progress, float)
    sigma = np.asarray(sigma, float)
    masks = {"start": progress < edge, "middle": (progress >= edge) & (progress <= 1 - edge),
             "end": progress > 1 - edge}
    return {f"sigma_{k}": float(np.mean(sigma[m])) if np.any(m) else math.nan
            for k, m in masks.items()}


def speed_override_stats(rows: Iterable[Mapping], modes: Sequence[str]) -> dict[str, dict]:
    """Per mode, means over runs of ``sigma_mean``, ``sigma_start``/``middle``/``end``,
    ``time_below_sigma_0_5_s`` and the lowest ``sigma_min``."""
    rows = list(rows)
    out = {}
    for mode in modes:
        rs = [r for r in rows if r["mode"] == mode]
        if not rs:
            continue
        entry = {"n_runs": len(rs)}
        for k in ("sigma_mean", "sigma_start", "sigma_middle", "sigma_end",
                  "time_below_sigma_0_5_s"):
            vals = [float(r[k]) for r in rs if k in r and math.isfinite(float(r[k]))]
            entry[k] = float(np.mean(vals)) if vals else math.nan
        entry["sigma_min"] = float(min(float(r["sigma_min"]) for r in rs))
        out[mode] = entry
    return out
