"""Figures and replay of one run: what a researcher looks at after ``cowlift run``.

- ``speed_override.png``: speed override σ (%) and the aligned wrench ρ = f·t̂ (N) over time, the
  paper's "comparison between aligned wrench and speed override" figure.
- ``tcp_path.png``: the executed TCP path, top view (x–y) and side view (arc length–z), with the
  planned path.
- ``replay.html``: a self-contained Meshcat replay of the simulation (if recorded), framed on the
  cell from the partner's side, with the partner's hand and force, the planned and executed TCP
  paths and σ on screen (:mod:`cowlift_drake.outputs.replay_scene`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cowlift_drake.fileio import save_figure_atomic, write_text_atomic
from cowlift_drake.outputs.replay_scene import dress_replay, sigma_overlay, with_overlay


def agg_pyplot():
    """``matplotlib.pyplot`` on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: Path) -> None:
    """Save ``fig`` as a 120 dpi PNG, atomically."""
    save_figure_atomic(fig, path, dpi=120)


def plot_speed_override(log: dict, path: Path, title: str = "") -> None:
    plt = agg_pyplot()
    fig, ax1 = plt.subplots(figsize=(8, 3.6), constrained_layout=True)
    t = log["t_s"]
    ax1.plot(t, 100 * log["sigma"], color="tab:blue", label="speed override σ applied")
    if not np.allclose(log["sigma"], log["sigma_law"]):
        ax1.plot(t, 100 * log["sigma_law"], color="tab:blue", alpha=0.35, lw=1,
                 label="σ from the force law")
    ax1.set_xlabel("time [s]")
    ax1.set_ylabel("speed override [%]", color="tab:blue")
    ax1.set_ylim(-5, 105)
    ax2 = ax1.twinx()
    ax2.plot(t, log["rho_N"], color="tab:red", lw=1, label="aligned wrench ρ = f·t̂")
    ax2.set_ylabel("aligned wrench [N]", color="tab:red")
    lim = max(5.0, float(np.max(np.abs(log["rho_N"]))) * 1.1) if len(t) else 5.0
    ax2.set_ylim(-lim, lim)
    ax2.axhline(0, color="tab:red", lw=0.5, alpha=0.5)
    lines = [ln for ln in ax1.get_lines() + ax2.get_lines()
             if not ln.get_label().startswith("_")]
    ax1.legend(lines, [ln.get_label() for ln in lines], loc="lower right", fontsize=8)
    ax1.set_title(title or "speed override and aligned wrench")
    save_figure(fig, path)
    plt.close(fig)


def plot_tcp_path(log: dict, planned_xyz: np.ndarray | None, path: Path, title: str = "") -> None:
    plt = agg_pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.8), constrained_layout=True)
    x, y, z = log["tcp_x_m"], log["tcp_y_m"], log["tcp_z_m"]
    ax1.plot(y, x, color="tab:red", label="executed")
    ax1.plot([0], [0], "ks", label="robot base")
    if planned_xyz is not None:
        ax1.plot(planned_xyz[:, 1], planned_xyz[:, 0], "k--", lw=0.8, label="planned")
    ax1.set_xlabel("y [m]")
    ax1.set_ylabel("x [m]")
    ax1.set_aspect("equal", adjustable="datalim")
    ax1.set_title("top view")
    ax1.legend(fontsize=8)
    arc = np.concatenate([[0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    ax2.plot(arc, z, color="tab:red")
    if planned_xyz is not None:
        parc = np.concatenate([[0], np.cumsum(np.hypot(*np.diff(planned_xyz[:, :2], axis=0).T))])
        ax2.plot(parc, planned_xyz[:, 2], "k--", lw=0.8)
    ax2.set_xlabel("horizontal arc length [m]")
    ax2.set_ylabel("TCP height z [m]")
    ax2.set_title("side view")
    fig.suptitle(title)
    save_figure(fig, path)
    plt.close(fig)


def write_run_outputs(folder: Path, run, planner, meshcat=None) -> None:
    """Plots (and the Meshcat replay) of ``run`` into ``folder``."""
    title = f"{run.planned.query.name} — {run.mode}"
    plot_speed_override(run.log, folder / "speed_override.png", title)
    planned_xyz = planner.tcp_positions(run.planned.path) if planner is not None else None
    plot_tcp_path(run.log, planned_xyz, folder / "tcp_path.png", title)
    if meshcat is not None:
        overlay = ""
        if planner is not None:   # the camera, hand, force, paths and σ (replay_scene.py)

            dress_replay(meshcat, run, planner)
            overlay = sigma_overlay(run.log["t_s"], run.log["sigma"])
        html = with_overlay(meshcat.StaticHtml(), overlay) if overlay else meshcat.StaticHtml()
        write_text_atomic(folder / "replay.html", html, suffix=".html")
