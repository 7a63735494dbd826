"""PNG figures like the paper's (matplotlib, object API with the Agg canvas; no pyplot state).

- :func:`plot_scores`: normalised questionnaire scores per measure and mode, with brackets and stars
  for the pairs with p < 0.05.
- :func:`plot_ranking`: aggregate ranking per mode.
- :func:`plot_velocity_histogram`: answers to "The robot velocity was adequate" per mode.
- :func:`plot_boxplot`: SCL or θ/α index per mode (outliers hidden, as in the paper), with stars.
- :func:`plot_eda_timeseries`: one subject's EDA with the transport phases shaded by mode.
- :func:`plot_scalp_maps`: θ and α power over the scalp during a few transports (the paper's
  head figure).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from cowlift_drake.analysis.modes import MODE_COLORS, REST
from cowlift_drake.analysis.phases import Phase
from cowlift_drake.analysis.signals import scalp
from cowlift_drake.analysis.stats import PairTest, SubjectModeTable
from cowlift_drake.fileio import save_figure_atomic

DPI = 150


def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    if fig.get_layout_engine() is None:   # a figure with colour bars brings its own
        fig.tight_layout()
    return save_figure_atomic(fig, path, dpi=DPI)


def _brackets(ax, x_of: dict[str, float], tests: Sequence[PairTest], y0: float, step: float
              ) -> float:
    """Draw a bracket with stars for each significant pair; returns the top y used."""
    y = y0
    for t in sorted((t for t in tests if t.stars),
                    key=lambda t: abs(x_of[t.mode_a] - x_of[t.mode_b])):
        xa, xb = x_of[t.mode_a], x_of[t.mode_b]
        ax.plot([xa, xa, xb, xb], [y, y + step * 0.3, y + step * 0.3, y], lw=0.8, color="k")
        ax.text((xa + xb) / 2, y + step * 0.3, t.stars, ha="center", va="bottom", fontsize=8)
        y += step
    return y


def plot_scores(tables: Sequence[SubjectModeTable], tests: dict[str, list[PairTest]],
                path: Path) -> Path:
    """Grouped bars: mean ± std of the normalised score of each measure and mode."""
    modes = tables[0].modes
    fig = Figure(figsize=(max(6.0, 1.9 * len(tables)), 4.4))
    ax = fig.add_subplot()
    width = 0.8 / len(modes)
    top = 1.0
    for g, table in enumerate(tables):
        x_of = {}
        for j, mode in enumerate(modes):
            x = g + (j - (len(modes) - 1) / 2) * width
            col = table.column(mode)
            col = col[np.isfinite(col)]
            mean = float(col.mean()) if col.size else np.nan
            std = float(col.std(ddof=1)) if col.size > 1 else 0.0
            ax.bar(x, mean, width, yerr=std, color=MODE_COLORS.get(mode), capsize=2,
                   label=mode if g == 0 else None, error_kw={"lw": 0.8})
            x_of[mode] = x
        top = max(top, _brackets(ax, x_of, tests.get(table.name, []), 1.05, 0.07))
    ax.set_xticks(range(len(tables)))
    ax.set_xticklabels([_wrap(t.name) for t in tables], fontsize=8)
    ax.set_ylabel("normalized score")
    ax.set_ylim(0, top + 0.05)
    ax.legend(ncol=len(modes), fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.18))
    return _save(fig, path)


def _wrap(text: str, width: int = 16) -> str:
    words, lines, line = text.split(), [], ""
    for w in words:
        if line and len(line) + 1 + len(w) > width:
            lines.append(line)
            line = w
        else:
            line = f"{line} {w}".strip()
    return "\n".join([*lines, line])


def plot_ranking(normalized: dict[str, float], path: Path) -> Path:
    """Bars of the aggregate ranking per mode (normalised by its maximum)."""
    fig = Figure(figsize=(4.5, 3.2))
    ax = fig.add_subplot()
    modes = list(normalized)
    ax.bar(modes, [normalized[m] for m in modes], color=[MODE_COLORS.get(m) for m in modes])
    for i, m in enumerate(modes):
        ax.text(i, normalized[m] + 0.01, f"{normalized[m]:.2f}", ha="center", va="bottom",
                fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("ranking score (normalized)")
    return _save(fig, path)


def plot_velocity_histogram(hist: dict[str, np.ndarray], categories: Sequence[str],
                            path: Path) -> Path:
    """Grouped bars: number of answers per velocity category and mode."""
    fig = Figure(figsize=(6.0, 3.4))
    ax = fig.add_subplot()
    modes = list(hist)
    width = 0.8 / len(modes)
    for j, mode in enumerate(modes):
        x = np.arange(len(categories)) + (j - (len(modes) - 1) / 2) * width
        ax.bar(x, hist[mode], width, color=MODE_COLORS.get(mode), label=mode)
    ax.set_xticks(range(len(categories)))
    ax.set_xticklabels(categories)
    ax.set_ylabel("answers")
    ax.yaxis.get_major_locator().set_params(integer=True)
    ax.legend(fontsize=8)
    ax.set_title("The robot velocity was adequate", fontsize=9)
    return _save(fig, path)


def plot_boxplot(table: SubjectModeTable, tests: Sequence[PairTest], path: Path, ylabel: str
                 ) -> Path:
    """Box plot per mode (outliers hidden) with the significant pairs annotated."""
    fig = Figure(figsize=(4.8, 3.8))
    ax = fig.add_subplot()
    data, modes = [], []
    for mode in table.modes:
        col = table.column(mode)
        data.append(col[np.isfinite(col)])
        modes.append(mode)
    box = ax.boxplot(data, showfliers=False, patch_artist=True, widths=0.6,
                     medianprops={"color": "k"})
    for patch, mode in zip(box["boxes"], modes, strict=True):
        patch.set_facecolor(MODE_COLORS.get(mode))
    ax.set_xticks(range(1, len(modes) + 1))
    ax.set_xticklabels(modes)
    finite = np.concatenate([d for d in data if d.size]) if any(d.size for d in data) else [0, 1]
    lo, hi = float(np.min(finite)), float(np.max(finite))
    span = max(hi - lo, 1e-9)
    top = _brackets(ax, {m: i + 1 for i, m in enumerate(modes)}, tests, hi + 0.05 * span,
                    0.09 * span)
    ax.set_ylim(lo - 0.05 * span, top + 0.05 * span)
    ax.set_ylabel(ylabel)
    return _save(fig, path)


def plot_eda_timeseries(time_s: np.ndarray, raw_uS: np.ndarray, cleaned_uS: np.ndarray,
                        phases: Sequence[Phase], subject: str, path: Path) -> Path:
    """EDA of one subject: raw (grey) and cleaned (black), phases shaded by mode."""
    fig = Figure(figsize=(8.0, 3.2))
    ax = fig.add_subplot()
    handles = {}
    for p in phases:
        color = "0.85" if p.mode == REST else MODE_COLORS.get(p.mode, "0.7")
        ax.axvspan(p.start_s, p.end_s, color=color, alpha=0.45, lw=0)
        handles.setdefault(p.mode, Patch(color=color, alpha=0.45, label=p.mode))
    ax.plot(time_s, raw_uS, color="0.6", lw=0.5, label="raw")
    ax.plot(time_s, cleaned_uS, color="k", lw=1.0, label="cleaned")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("EDA [µS]")
    ax.set_title(f"subject {subject}", fontsize=9)
    ax.legend(handles=[*ax.get_legend_handles_labels()[0], *handles.values()], fontsize=7,
              loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    return _save(fig, path)


def plot_scalp_maps(panels: Sequence[tuple[str, dict[str, dict[str, float]]]], path: Path
                    ) -> Path:
    """θ (top row) and α (bottom row) band power over the scalp, one column per panel.

    ``panels``: ``(title, {electrode: {"theta": P, "alpha": P}})`` with powers in µV², e.g. two
    transports of one subject. Each row shares one colour scale, so the columns compare; the
    map between electrodes is :func:`cowlift_drake.analysis.signals.scalp.interpolate`'s.
    """
    bands = (("theta", "θ 4–8 Hz"), ("alpha", "α 8–13 Hz"))
    n = len(panels)
    fig = Figure(figsize=(2.8 * n + 1.2, 5.6), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, n, squeeze=False)
    circle = np.linspace(0.0, 2.0 * np.pi, 200)
    for row, (band, band_label) in enumerate(bands):
        maps = [scalp.interpolate({e: p[band] for e, p in powers.items()})
                for _, powers in panels]
        lo = min(float(np.nanmin(v)) for _, _, v in maps)
        hi = max(float(np.nanmax(v)) for _, _, v in maps)
        for col, ((title, powers), (x, y, v)) in enumerate(zip(panels, maps, strict=True)):
            ax = axes[row][col]
            image = ax.pcolormesh(x, y, v, cmap="viridis", vmin=lo, vmax=hi, shading="auto")
            ax.plot(np.cos(circle), np.sin(circle), color="k", lw=1.2)
            ax.plot([-0.09, 0.0, 0.09], [0.995, 1.1, 0.995], color="k", lw=1.2)   # nose
            for side in (-1.0, 1.0):                                              # ears
                ax.plot(side * (1.0 + 0.05 * np.sin(np.linspace(0, np.pi, 20))),
                        np.linspace(0.15, -0.15, 20), color="k", lw=1.2)
            for name in powers:
                ex, ey = scalp.ELECTRODES_XY[name]
                ax.plot(ex, ey, "o", ms=4, color="w", mec="k")
                ax.annotate(name, (ex, ey), xytext=(0, 6), textcoords="offset points",
                            ha="center", fontsize=8, color="w")
            ax.set_aspect("equal")
            ax.set_xlim(-1.2, 1.2)
            ax.set_ylim(-1.15, 1.2)
            ax.axis("off")
            if row == 0:
                ax.set_title(title, fontsize=9)
        bar = fig.colorbar(image, ax=list(axes[row]), shrink=0.85)
        bar.set_label(f"{band_label} power [µV²]")
    return _save(fig, path)
