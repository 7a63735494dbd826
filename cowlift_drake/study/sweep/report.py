"""A sweep's outputs: the tidy results table, a figure per factor, ``report.md``.

The table has one row per run, in design order (point, repetition, transport): ``run_id``,
``point_id``, one column per factor (its value at the point; a profile's name), ``user``,
``mode``, ``transport``, ``repetition``, ``status``, then every per-run index the study
computes (:data:`INDEX_COLUMNS`, SI units: durations in s, heights and clearances in m, speeds in
m/s, σ dimensionless) and the error of a failed run. Wall-clock times are never tabulated, so
the table of a sweep is the same file whatever the engine, the worker count and the order.

Format: Parquet (``results.parquet``, :mod:`pyarrow`; a notebook reads it with
``pandas.read_parquet``) when pyarrow is installed, otherwise CSV (``results.csv``, full
``repr`` precision). ``figures/<factor>.png``: each numeric index against the factor, a dot per
run and the mean per level (a line for a numeric factor). ``report.md``: the base, the design,
the counts, each index's mean per level of each factor, the failed runs.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from cowlift_drake.fileio import atomic_path, write_csv_atomic, write_text_atomic
from cowlift_drake.outputs.run_report import agg_pyplot, save_figure
from cowlift_drake.study.store import OK

#: Per-run indexes of a run record (as the study computes them), in table order.
INDEX_COLUMNS = (
    "completed", "duration_s", "planned_duration_s", "duration_ratio", "mean_tcp_height_m",
    "height_ratio", "mean_tcp_radius_m", "max_tcp_speed_m_s", "max_tracking_error_rad",
    "sigma_mean", "sigma_min", "sigma_p10", "sigma_start", "sigma_middle", "sigma_end",
    "time_below_sigma_0_5_s", "faults", "min_clearance_m",
)
#: Indexes drawn against each factor.
FIGURE_INDEXES = ("duration_s", "duration_ratio", "mean_tcp_height_m", "max_tcp_speed_m_s",
                  "sigma_mean", "sigma_min", "time_below_sigma_0_5_s", "min_clearance_m")
#: Indexes in the report's per-level table.
REPORT_INDEXES = ("duration_s", "mean_tcp_height_m", "sigma_mean", "min_clearance_m")


def has_pyarrow() -> bool:
    try:
        import pyarrow
        import pyarrow.parquet  # noqa: F401
    except ImportError:
        return False
    return True


def table_columns(sweep) -> list[str]:
    return ["run_id", "point_id", *(f.column for f in sweep.factors), "user", "mode",
            "transport", "repetition", "status", *INDEX_COLUMNS, "error_type", "error"]


def _factor_value(f, v: Any) -> Any:
    if f.categorical:
        return None if v is None else str(v)
    return float(v)


def table_rows(sweep, records: list[dict]) -> list[dict]:
    """One dict per run (the table's columns)."""
    rows = []
    for r in records:
        row = {"run_id": r["run_id"], "point_id": r["point_id"]}
        for f in sweep.factors:
            row[f.column] = _factor_value(f, r["point"].get(f.column))
        row.update(user=r.get("user") or "", mode=r["mode"], transport=r["transport"],
                   repetition=int(r["repetition"]), status=r.get("status", ""))
        for c in INDEX_COLUMNS:
            if c == "height_ratio":
                h, z = r.get("height_m"), r.get("mean_tcp_height_m")
                row[c] = float(z) / float(h) if h and z is not None else math.nan
            elif c == "completed":
                row[c] = bool(r.get(c, False))
            elif c == "faults":
                row[c] = int(r.get(c, -1))
            else:
                v = r.get(c)
                row[c] = math.nan if v is None else float(v)
        row["error_type"] = r.get("error_type", "")
        row["error"] = (r.get("error") or "").splitlines()[0][:200] if r.get("error") else ""
        rows.append(row)
    return rows


def write_results_table(sweep, rows: list[dict], out_dir: Path) -> Path:
    """``results.parquet`` (pyarrow) or ``results.csv``; returns the path written."""
    cols = table_columns(sweep)
    if has_pyarrow():
        import pyarrow as pa
        import pyarrow.parquet as pq

        types = {"repetition": pa.int64(), "faults": pa.int64(), "completed": pa.bool_()}
        arrays = []
        for c in cols:
            values = [row[c] for row in rows]
            if c in types:
                t = types[c]
            elif c in INDEX_COLUMNS or (c in {f.column for f in sweep.factors}
                                        and not _factor(sweep, c).categorical):
                t = pa.float64()
            else:
                t = pa.string()
            arrays.append(pa.array(values, type=t))
        table = pa.Table.from_arrays(arrays, names=cols)
        path = Path(out_dir) / "results.parquet"
        with atomic_path(path, suffix=".parquet") as tmp:
            pq.write_table(table, tmp, compression="zstd")
        return path
    path = Path(out_dir) / "results.csv"
    write_csv_atomic(path, cols, ([row[c] for c in cols] for row in rows), lineterminator="\n")
    return path


def _factor(sweep, column: str):
    return next(f for f in sweep.factors if f.column == column)


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "factor"


def _levels(f, rows: list[dict]) -> list[Any]:
    values = {row[f.column] for row in rows if row[f.column] is not None}
    return sorted(values) if not f.categorical else sorted(values, key=str)


def plot_factor(f, rows: list[dict], path: Path) -> None:
    """Each of :data:`FIGURE_INDEXES` against factor ``f`` (module docstring)."""
    plt = agg_pyplot()
    ncols = 4
    nrows = math.ceil(len(FIGURE_INDEXES) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.0 * ncols, 3.0 * nrows), squeeze=False)
    levels = _levels(f, rows)
    pos = {lv: i for i, lv in enumerate(levels)}
    ok = [r for r in rows if r["status"] != "failed"]
    for ax, index in zip(axes.flat, FIGURE_INDEXES, strict=False):
        xs = [pos[r[f.column]] if f.categorical else r[f.column] for r in ok]
        ys = [r[index] for r in ok]
        ax.plot(xs, ys, "o", ms=4, alpha=0.6, color="tab:blue")
        means = []
        for lv in levels:
            vals = [r[index] for r in ok if r[f.column] == lv and math.isfinite(r[index])]
            means.append(float(np.mean(vals)) if vals else math.nan)
        if len(levels) <= 50:
            mx = list(range(len(levels))) if f.categorical else levels
            ax.plot(mx, means, "-" if not f.categorical else "s", color="tab:red", lw=1.5,
                    label="mean")
        if f.categorical:
            ax.set_xticks(range(len(levels)), [str(lv) for lv in levels], rotation=30)
        ax.set_xlabel(f.column)
        ax.set_ylabel(index)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(FIGURE_INDEXES):]:
        ax.set_visible(False)
    fig.suptitle(f"per-run indexes against {f.column} ({len(ok)} runs)")
    fig.subplots_adjust(left=0.06, right=0.99, bottom=0.14, top=0.9, wspace=0.35, hspace=0.45)
    save_figure(fig, path)
    plt.close(fig)


def _fmt(x: Any) -> str:
    if isinstance(x, float):
        return "—" if not math.isfinite(x) else f"{x:.4g}"
    return str(x)


def write_report(sweep, base, points, rows: list[dict], table: Path, figures: list[Path],
                 out_dir: Path) -> None:
    n_ok = sum(r["status"] == OK for r in rows)
    n_failed = sum(r["status"] == "failed" for r in rows)
    lines = [
        "# Parameter sweep", "",
        f"- sweep file: `{sweep.source}`",
        f"- base: {'study' if sweep.study else 'scenario'} `{sweep.base_path}`"
        + (f" with {list(base.overrides)}" if base.overrides else ""),
        f"- design: {sweep.design}, {len(points)} points × {len(base.transports)} "
        f"transport(s) × {sweep.repetitions} repetition(s) = {len(points) * len(base.transports) * sweep.repetitions} runs",
        f"- runs in the table: {len(rows)} ({n_ok} ok, {len(rows) - n_ok - n_failed} "
        f"incomplete, {n_failed} failed)",
        f"- table: `{table.name}` (one row per run)", "",
        "## Factors", "",
    ]
    for f in sweep.factors:
        what = (f"profiles {list(f.profiles)}" if f.profiles is not None
                else f"field `{f.path}`" if f.path else "levels")
        lines.append(f"- **{f.column}**: {what}; levels {[_fmt(v) for v in _levels(f, rows)]}")
    for f in sweep.factors:
        lines += ["", f"## Mean per level of {f.column}", "",
                  "| " + " | ".join([f.column, "runs", *REPORT_INDEXES]) + " |",
                  "|" + "---|" * (2 + len(REPORT_INDEXES))]
        for lv in _levels(f, rows):
            rs = [r for r in rows if r[f.column] == lv and r["status"] != "failed"]
            cells = [_fmt(lv), str(len(rs))]
            for index in REPORT_INDEXES:
                vals = [r[index] for r in rs if math.isfinite(r[index])]
                cells.append(_fmt(float(np.mean(vals))) if vals else "—")
            lines.append("| " + " | ".join(cells) + " |")
        fig = next((p for p in figures if p.stem == _slug(f.column)), None)
        if fig is not None:
            lines += ["", f"![{f.column}](figures/{fig.name})"]
    failed = [r for r in rows if r["status"] == "failed"]
    if failed:
        lines += ["", "## Failed runs", ""]
        lines += [f"- `{r['run_id']}`: {r['error_type']}: {r['error']}" for r in failed]
    write_text_atomic(Path(out_dir) / "report.md", "\n".join(lines) + "\n")


def write_sweep_outputs(sweep, base, points, records: list[dict], out_dir: Path) -> Path:
    """The table, the figures and ``report.md``; returns the table's path."""
    out_dir = Path(out_dir)
    rows = table_rows(sweep, records)
    table = write_results_table(sweep, rows, out_dir)
    figures = []
    if rows:
        for f in sweep.factors:
            path = out_dir / "figures" / f"{_slug(f.column)}.png"
            plot_factor(f, rows, path)
            figures.append(path)
    write_report(sweep, base, points, rows, table, figures, out_dir)
    return table
