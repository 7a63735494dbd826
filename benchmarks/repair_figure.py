"""The docs figure of one repaired path: DMP, repaired and BiTRRT TCP paths in a cluttered cell.

The default scenario with one box at the top of section_1's arc (the cell of
tests/planning/test_repair.py): (a) the three TCP paths in 3D with the box's outline, (b) TCP
height along the normalized arc length, (c) the top view. Writes ``docs/figures/repair_path.png``.

Run: ``.venv/bin/python -m benchmarks.repair_figure``.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

from cowlift_drake.outputs.run_report import agg_pyplot, save_figure
from cowlift_drake.paths import DEFAULT_SCENARIO
from cowlift_drake.planning.deviation import path_deviation, resample_by_arc
from cowlift_drake.planning.transport import TransportPlanner
from cowlift_drake.scenario import load_scenario

BOX = {"xyz": [0.7, -0.2, 1.25], "size": [0.1, 0.1, 0.1]}
OUT = Path(__file__).resolve().parents[1] / "docs" / "figures" / "repair_path.png"


def main() -> None:
    ob = f"obstacles=[{{name: box, shape: box, size: {BOX['size']}, xyz: {BOX['xyz']}}}]"
    planner = TransportPlanner(load_scenario(DEFAULT_SCENARIO, overrides=[ob]))
    q = planner.query(0)
    dmp = planner.dmp_path(q.q_start, q.q_goal)
    repaired = planner.plan(0, "dmp").path
    rrt = planner.plan(0, "bitrrt", seed=3).path
    paths = {"DMP (collides)": (dmp, "tab:red", "--"), "repaired DMP": (repaired, "tab:green", "-"),
             "BiTRRT": (rrt, "tab:blue", "-")}
    tcp_dmp = planner.tcp_positions(dmp)
    plt = agg_pyplot()
    fig = plt.figure(figsize=(13, 4.6), constrained_layout=True)
    ax3 = fig.add_subplot(1, 3, 1, projection="3d")
    axz = fig.add_subplot(1, 3, 2)
    axt = fig.add_subplot(1, 3, 3)
    u = np.linspace(0.0, 1.0, 200)
    for label, (path, color, ls) in paths.items():
        p = planner.tcp_positions(path)
        dev = path_deviation(p, path, tcp_dmp, dmp)
        text = label if path is dmp else f"{label}: RMS {dev.tcp_rms_m:.3f} m from DMP"
        ax3.plot(p[:, 0], p[:, 1], p[:, 2], color=color, ls=ls, lw=2, label=text)
        axz.plot(u, resample_by_arc(p)[:, 2], color=color, ls=ls, lw=2, label=text)
        axt.plot(p[:, 0], p[:, 1], color=color, ls=ls, lw=2, label=text)
    c, h = np.asarray(BOX["xyz"]), 0.5 * np.asarray(BOX["size"])
    corners = np.array([c + h * np.array(s) for s in itertools.product((-1, 1), repeat=3)])
    for a, b in itertools.combinations(range(8), 2):
        if np.count_nonzero(corners[a] != corners[b]) == 1:
            ax3.plot(*zip(corners[a], corners[b], strict=True), color="k", lw=1)
    axt.add_patch(plt.Rectangle((c[0] - h[0], c[1] - h[1]), 2 * h[0], 2 * h[1], color="0.4",
                                alpha=0.6))
    axt.annotate("box", (c[0], c[1] - h[1]), xytext=(c[0] - 0.05, c[1] - 0.2), fontsize=8,
                 arrowprops={"arrowstyle": "->"})
    ax3.set_xlabel("x [m]")
    ax3.set_ylabel("y [m]")
    ax3.set_zlabel("z [m]")
    ax3.set_title("(a) TCP paths, section_1, box at the arc's top")
    ax3.legend(fontsize=7, loc="upper left")
    axz.set_xlabel("normalized TCP arc length")
    axz.set_ylabel("TCP height z [m]")
    axz.set_title("(b) height profile")
    axt.set_xlabel("x [m]")
    axt.set_ylabel("y [m]")
    axt.set_aspect("equal")
    axt.set_title("(c) top view (the lip extends +x from the TCP)")
    axz.legend(fontsize=7)
    for ax in (axz, axt):
        ax.grid(alpha=0.3)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, OUT)
    plt.close(fig)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
