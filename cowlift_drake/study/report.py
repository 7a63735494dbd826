"""``report.md`` of a study: cohort, indexes beside the paper's, figures, failed runs.

:func:`write_outputs` writes everything a finished study folder gets: the tables
(:mod:`.analysis`), the figures (:mod:`.figures`) and ``report.md``.
"""

from __future__ import annotations

import math
from pathlib import Path

from cowlift_drake.study.analysis import (
    MODE_LABEL,
    collect_records,
    collect_variability,
    compute_indexes,
    time_table_markdown,
    write_tables,
    write_text_atomic,
)
from cowlift_drake.study.config import StudyConfig, mode_order
from cowlift_drake.study.figures import write_figures
from cowlift_drake.study.store import OK
from cowlift_drake.study.users import make_user


def _f(x, fmt=".3f") -> str:
    return "–" if x is None or not math.isfinite(float(x)) else format(float(x), fmt)


def write_report(study: StudyConfig, scenario, records: list[dict], idx: dict,
                 figures: dict[str, str], out_dir: Path) -> Path:

    lines: list[str] = []
    add = lines.append
    n_users = len(study.users)
    n_f = sum(u.sex == "female" for u in study.users)
    add("# Simulated study report")
    add("")
    add(f"Study file: `{Path(study.source).name}` (seed {study.seed}), base scenario "
        f"`{Path(scenario.source).name}`. {n_users} simulated users ({n_f} female, "
        f"{n_users - n_f} male), modes {', '.join(MODE_LABEL.get(m, m) for m in study.modes)}"
        f" in a random order per user, {len(records)} runs stored "
        f"({idx['n_ok']} ok, {idx['n_failed']} failed, {idx['n_incomplete']} incomplete).")
    add("")
    add("Each user teaches one synthetic kinesthetic demonstration (IK of their preferred "
        "Cartesian path with hand-guiding noise); the DMP learned from it plans their DMP and "
        "DMP_V transports, BiTRRT (seeded per run) plans the others; every plan is re-timed "
        "within the speed limits and collision checked, then executed in closed loop with a "
        "simulated partner whose timing preference is the user's. See `docs/study.md`.")
    add("")
    add("## Cohort")
    add("")
    add("| user | sex | height [cm] | arm [m] | preferred top z [m] | pace | ready [s] | "
        "placement pace | mode order |")
    add("|---|---|---|---|---|---|---|---|---|")

    for cfg in study.users:
        u = make_user(study, cfg, scenario.human)
        note = " (prefers a low path)" if u.prefers_low_path else ""
        add(f"| {u.name}{note} | {u.sex} | {100 * u.height_m:.0f} | {u.arm_length_m:.2f} | "
            f"{u.top_height_m:.2f} | {u.human.pace:.2f} | {u.human.ready_time_s:.2f} | "
            f"{u.human.placement_pace:.2f} | "
            f"{', '.join(MODE_LABEL.get(m, m) for m in mode_order(study, u.name))} |")
    add("")
    add("## Transport duration (Table I)")
    add("")
    lines.extend(time_table_markdown(idx).rstrip("\n").split("\n"))
    if "durations" in figures:
        add("")
        add(f"![durations]({figures['durations']})")
    add("")
    add("## Height index")
    add("")
    add("R_height = Z_avg / U_height per user and planner (DMP pools DMP and DMP_V runs, BiTRRT "
        "pools BiTRRT and BiTRRT_V), Z_avg the time-averaged TCP height (m above the floor).")
    add("")
    add("| user | height [cm] | Z_avg DMP [m] | Z_avg BiTRRT [m] | R DMP | R BiTRRT | "
        "base distance DMP [m] | base distance BiTRRT [m] |")
    add("|---|---|---|---|---|---|---|---|")
    for u in sorted(study.users, key=lambda u: u.height_m):
        z = idx["z_avg_m"].get(u.name, {})
        r = idx["r_height"].get(u.name, {})
        rad = idx["mean_tcp_radius_m"].get(u.name, {})
        add(f"| {u.name}{' (low path)' if u.prefers_low_path else ''} | "
            f"{100 * u.height_m:.0f} | {_f(z.get('dmp', math.nan))} | "
            f"{_f(z.get('bitrrt', math.nan))} | {_f(r.get('dmp', math.nan))} | "
            f"{_f(r.get('bitrrt', math.nan))} | {_f(rad.get('dmp', math.nan))} | "
            f"{_f(rad.get('bitrrt', math.nan))} |")
    add("")
    tr = idx["height_trend_r"]
    tr_all = idx["height_trend_r_all_users"]
    zt = idx["z_avg_trend_r"]
    add("Pearson r of R_height with user height (without the low-path user; with all users): "
        + "; ".join(f"{MODE_LABEL.get(p, p)} {_f(tr[p], '+.2f')} ({_f(tr_all.get(p), '+.2f')})"
                    for p in tr) + ".")
    add("Pearson r of Z_avg (absolute height) with user height, without the low-path user: "
        + "; ".join(f"{MODE_LABEL.get(p, p)} {_f(zt[p], '+.2f')}" for p in zt) + ".")
    add("Paper: the ratio rises with height for DMP, not for BiTRRT; one 176 cm user preferred "
        "a low path.")
    if "height_ratio" in figures:
        add("")
        add(f"![height ratio]({figures['height_ratio']})")
    add("")
    add("## Trajectories")
    add("")
    if "trajectories" in figures:
        add("Planned TCP paths of all users for one section, DMP (red) and BiTRRT (blue), all "
            "and mean ± std (the paper's trajectory comparison: DMP paths higher and closer to "
            "the robot base).")
        add("")
        add(f"![trajectories]({figures['trajectories']})")
        add("")
    var = idx["variability"]
    if var:
        add("Path variability: repeated plans of one query with different seeds (TCP spread "
            "around the mean path, equal arc-length samples).")
        add("")
        add("| planner | transport | plans | TCP spread rms [m] | TCP spread max [m] | "
            "joint spread rms [rad] | duration [s] |")
        add("|---|---|---|---|---|---|---|")
        for p, v in var.items():
            add(f"| {MODE_LABEL.get(p, p)} | {v.get('transport', '')} | {v.get('n_paths', 0)} "
                f"| {_f(v.get('rms_m', math.nan), '.4f')} | {_f(v.get('max_m', math.nan), '.4f')}"
                f" | {_f(v.get('joint_rms_rad', math.nan), '.4f')} | "
                f"{_f(v.get('duration_mean_s', math.nan), '.2f')} ± "
                f"{_f(v.get('duration_std_s', math.nan), '.2f')} |")
        add("")
    add("## Speed override")
    add("")
    add("| mode | runs | σ mean | σ min | σ start (s/T < 0.15) | σ middle | σ end (s/T > 0.85)"
        " | time with σ < 0.5 [s] |")
    add("|---|---|---|---|---|---|---|---|")
    for m, s in idx["speed_override"].items():
        add(f"| {MODE_LABEL.get(m, m)} | {s['n_runs']} | {_f(s['sigma_mean'], '.2f')} | "
            f"{_f(s['sigma_min'], '.2f')} | {_f(s['sigma_start'], '.2f')} | "
            f"{_f(s['sigma_middle'], '.2f')} | {_f(s['sigma_end'], '.2f')} | "
            f"{_f(s['time_below_sigma_0_5_s'], '.2f')} |")
    add("")
    add("Paper: users slowed the robot at the start (getting ready) and near the fixture "
        "(fine placement).")
    if "speed_override" in figures:
        add("")
        add(f"![speed override]({figures['speed_override']})")
    bad = [r for r in records if r.get("status") != OK]
    add("")
    add("## Runs that did not finish")
    add("")
    if not bad:
        add("None.")
    for r in bad:
        msg = (r.get("error") or "did not complete within simulation.duration_limit_s")
        add(f"- `{r['run_id']}`: {r.get('status')} ({r.get('stage', 'execution')}, "
            f"{r.get('error_type', '')}): {msg.splitlines()[0][:300]}")
    add("")
    add("Tables: `table_time.csv`, `table_time.md`, `table_height.csv`, `table_variability.csv`, "
        "`table_speed_override.csv`, `table_runs.csv`; all indexes: `indexes.json`.")
    path = Path(out_dir) / "report.md"
    write_text_atomic(path, "\n".join(lines) + "\n")
    return path


def write_outputs(study: StudyConfig, scenario, out_dir: Path) -> dict:
    """Tables, figures and ``report.md`` of the study in ``out_dir``; returns the indexes."""
    out_dir = Path(out_dir)
    records = collect_records(study, scenario, out_dir)
    variability = collect_variability(study, out_dir)
    idx = compute_indexes(study, records, variability)
    write_tables(study, records, idx, out_dir)
    figures = write_figures(study, scenario, records, variability, idx, out_dir)
    write_report(study, scenario, records, idx, figures, out_dir)
    return idx
