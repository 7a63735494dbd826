"""Figures of a study (PNG, matplotlib Agg), the paper's figures for the simulated cohort.

- ``trajectories_<transport>.png``: the paper's "trajectory comparison": planned TCP paths of
  DMP (red) and BiTRRT (blue) for one section, all of them in 3D and their mean ± std (3D mean
  paths, and side views: height z and distance from the robot base axis along the path).
- ``height_ratio.png``: ``R_height`` per user against user height for both planners (the
  low-path user marked), with least-squares lines over the other users.
- ``speed_override_<user>_<transport>_<mode>.png``: speed override σ and aligned wrench ρ of one
  scaled run over time (the paper's speed-override figure), via
  :func:`cowlift_drake.outputs.run_report.plot_speed_override`.
- ``durations.png``: transport duration per mode (runs and mean ± std), with the paper's values.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from cowlift_drake.modes import MODES, get_mode, planner_of
from cowlift_drake.outputs.run_report import agg_pyplot, plot_speed_override, save_figure
from cowlift_drake.planning.deviation import resample_by_arc
from cowlift_drake.study import indexes as ix
from cowlift_drake.study.analysis import MODE_LABEL, PAPER_TIME_S
from cowlift_drake.study.config import RunKey, StudyConfig
from cowlift_drake.study.config import transport_names as study_transports
from cowlift_drake.study.store import OK, log_path, read_log

COLORS = {"dmp": "tab:red", "bitrrt": "tab:blue"}
LABELS = {m.planner: m.label for m in MODES if not m.scaled}


def _paths_by_planner(records: list[dict], transport: str) -> dict[str, list[np.ndarray]]:
    out: dict[str, list[np.ndarray]] = {"dmp": [], "bitrrt": []}
    seen = set()
    for r in records:
        if r.get("status") != OK or r["transport"] != transport or "tcp_path_m" not in r:
            continue
        # DMP and DMP_V of a user execute the same DMP plan: draw it once.
        ident = (r["user"], r["transport"], r.get("repetition", 0)) if r["planner"] == "dmp" \
            else r["run_id"]
        if (r["planner"], ident) in seen:
            continue
        seen.add((r["planner"], ident))
        out.setdefault(r["planner"], []).append(np.asarray(r["tcp_path_m"], float))
    return out


def plot_trajectory_comparison(paths: dict[str, list[np.ndarray]], path: Path,
                               title: str = "") -> None:
    plt = agg_pyplot()
    fig = plt.figure(figsize=(12, 8.5), constrained_layout=True)
    ax_all = fig.add_subplot(2, 2, 1, projection="3d")
    ax_avg = fig.add_subplot(2, 2, 2, projection="3d")
    ax_z = fig.add_subplot(2, 2, 3)
    ax_r = fig.add_subplot(2, 2, 4)
    u = np.linspace(0.0, 1.0, 100)
    for planner, ps in paths.items():
        if not ps:
            continue
        c = COLORS.get(planner, "k")
        for k, p in enumerate(ps):
            ax_all.plot(p[:, 0], p[:, 1], p[:, 2], color=c, lw=0.8, alpha=0.6,
                        label=f"{LABELS.get(planner, planner)} ({len(ps)})" if k == 0 else None)
        mean, std = ix.mean_std_paths(ps, len(u))
        ax_avg.plot(mean[:, 0], mean[:, 1], mean[:, 2], color=c, lw=2,
                    label=f"{LABELS.get(planner, planner)} mean")
        # ± std as a faint envelope of offset copies (std per coordinate).
        for sgn in (-1.0, 1.0):
            e = mean + sgn * std
            ax_avg.plot(e[:, 0], e[:, 1], e[:, 2], color=c, lw=0.8, ls="--", alpha=0.6)
        stack = np.stack([resample_by_arc(p, len(u)) for p in ps])
        z = stack[:, :, 2]
        r = np.hypot(stack[:, :, 0], stack[:, :, 1])
        for ax, vals in ((ax_z, z), (ax_r, r)):
            m, s = vals.mean(axis=0), vals.std(axis=0)
            ax.plot(u, m, color=c, lw=2, label=f"{LABELS.get(planner, planner)} mean ± std")
            ax.fill_between(u, m - s, m + s, color=c, alpha=0.2)
    for ax, name in ((ax_all, "(a) all trajectories"), (ax_avg, "(b) average ± std")):
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        ax.scatter([0], [0], [0], color="k", marker="s", label="robot base")
        ax.set_title(name)
        ax.legend(fontsize=8, loc="upper left")
    ax_z.set_ylabel("TCP height z [m]")
    ax_r.set_ylabel("distance from the robot base axis [m]")
    for ax in (ax_z, ax_r):
        ax.set_xlabel("normalized arc length along the path")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    ax_z.set_title("(c) side view: height")
    ax_r.set_title("(d) top view: distance from the base")
    fig.suptitle(title)
    save_figure(fig, path)
    plt.close(fig)


def plot_height_ratio(study: StudyConfig, idx: dict, path: Path) -> None:
    plt = agg_pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.5), constrained_layout=True)
    low = set(idx["low_path_users"])
    for planner in ("dmp", "bitrrt"):
        pts = [(u.height_m, idx["r_height"][u.name][planner], u.name) for u in study.users
               if planner in idx["r_height"].get(u.name, {})]
        if not pts:
            continue
        c = COLORS[planner]
        r = idx["height_trend_r"].get(planner, math.nan)
        xs = np.array([p[0] for p in pts])
        ys = np.array([p[1] for p in pts])
        is_low = np.array([p[2] in low for p in pts])
        ax.scatter(100 * xs[~is_low], ys[~is_low], color=c,
                   label=f"{LABELS[planner]} (r = {r:+.2f} without the low-path user)")
        if is_low.any():
            ax.scatter(100 * xs[is_low], ys[is_low], color=c, marker="x", s=70,
                       label=f"{LABELS[planner]}, user preferring a low path")
        if (~is_low).sum() >= 2:
            k, b = np.polyfit(xs[~is_low], ys[~is_low], 1)
            xx = np.linspace(xs.min(), xs.max(), 10)
            ax.plot(100 * xx, k * xx + b, color=c, lw=1, alpha=0.7)
        for x, y, name in pts:
            ax.annotate(name, (100 * x, y), textcoords="offset points", xytext=(3, 3),
                        fontsize=7, color=c)
    ax.set_xlabel("user height [cm]")
    ax.set_ylabel("R_height = Z_avg / U_height")
    ax.set_title("Ratio between average trajectory height and user height")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    save_figure(fig, path)
    plt.close(fig)


def plot_durations(idx: dict, records: list[dict], path: Path) -> None:

    plt = agg_pyplot()
    modes = idx["modes"]
    fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    for i, m in enumerate(modes):
        d = [r["duration_s"] for r in records if r.get("status") == OK and r["mode"] == m]
        c = COLORS.get(planner_of(m), "k")
        ax.scatter(np.full(len(d), i - 0.12) + np.linspace(-0.05, 0.05, len(d)), d, s=8,
                   color=c, alpha=0.5)
        st = idx["time"][m]
        ax.errorbar(i - 0.12, st["mean_s"], yerr=st["std_s"], fmt="o", color=c, capsize=4,
                    label="this study (mean ± std over users)" if i == 0 else None)
        if m in PAPER_TIME_S:
            pm, ps = PAPER_TIME_S[m]
            ax.errorbar(i + 0.15, pm, yerr=ps, fmt="s", color="gray", capsize=4,
                        label="paper" if i == 0 else None)
    ax.set_xticks(range(len(modes)), [MODE_LABEL.get(m, m) for m in modes])
    ax.set_ylabel("transport duration [s]")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    save_figure(fig, path)
    plt.close(fig)


def speed_override_mode(study: StudyConfig) -> str:
    """The mode of the speed-override figure: ``outputs.speed_override_mode`` if the study has
    it, else its first scaled mode, else its first mode."""
    wanted = study.outputs.speed_override_mode
    if wanted in study.modes:
        return wanted
    return next((m for m in study.modes if get_mode(m).scaled), study.modes[0])


def write_figures(study: StudyConfig, scenario, records: list[dict], variability: dict,
                  idx: dict, out_dir: Path) -> dict[str, str]:
    """Write the figures; returns name → file path relative to ``out_dir``."""
    out_dir = Path(out_dir)
    fig_dir = out_dir / "figures"
    figures: dict[str, str] = {}
    transports = study_transports(study, scenario)
    tr = study.outputs.figure_transport or transports[0]
    paths = _paths_by_planner(records, tr)
    if any(paths.values()):
        p = fig_dir / f"trajectories_{tr}.png"
        plot_trajectory_comparison(
            paths, p, f"{tr}: planned TCP paths, DMP (red) vs BiTRRT (blue), all users")
        figures["trajectories"] = str(p.relative_to(out_dir))
    if idx["r_height"]:
        p = fig_dir / "height_ratio.png"
        plot_height_ratio(study, idx, p)
        figures["height_ratio"] = str(p.relative_to(out_dir))
    if idx["n_ok"]:
        p = fig_dir / "durations.png"
        plot_durations(idx, records, p)
        figures["durations"] = str(p.relative_to(out_dir))
    mode = speed_override_mode(study)
    user = study.outputs.speed_override_user or study.users[0].name
    key = RunKey(user, mode, tr, 0)
    rec = next((r for r in records if r["run_id"] == key.run_id), None)
    if rec is not None and rec.get("status") == OK and log_path(out_dir, key).is_file():
        p = fig_dir / f"speed_override_{user}_{tr}_{mode}.png"
        plot_speed_override(read_log(out_dir, key), p,
                            f"{user} ({100 * rec['height_m']:.0f} cm), {tr}, {mode}: speed "
                            "override vs aligned wrench")
        figures["speed_override"] = str(p.relative_to(out_dir))
    return figures
