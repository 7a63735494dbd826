"""Benchmark: repairing the DMP path in cluttered cells, beside BiTRRT in the same run.

Cells: the default scenario plus one seeded obstacle each — a box (0.08–0.20 m), a post (a
vertical cylinder, r 0.03–0.06 m, 0.3–0.8 m tall) or a shelf (a flat box 0.3–0.6 × 0.2–0.4 ×
0.02–0.04 m) — centred near the cowl lip's body at a seeded point between 25 % and 75 % of one
of the three transports' DMP path (offset up to 6 cm), so the DMP path collides; candidates whose
start or goal collides, or whose DMP path is free, are skipped (the next seed is drawn). For
each cell: ``plan(i, "dmp")`` (the repair, timed and checked by the planner's dense checker) and
``plan(i, "bitrrt")``; the deviation of both from the DMP path (planning/deviation.py); and an
independent re-check of the repaired trajectory by a second checker built from the cell's
directives at half the edge step (0.005 rad).

Targets (issue 25): repaired ≥ 95 % of the cells; RMS TCP distance from the DMP path ≤ 0.35×
BiTRRT's on every solved cell; mean TCP height within 5 cm of the DMP path's; planning time
median < 1 s and p95 < 3 s; 0 collisions in the re-check.

Run: ``nice -n 5 .venv/bin/python -m benchmarks.clutter [--cells 30]``; writes
``benchmarks/results/clutter.json``. ``--only N [--profile]`` plans only cell N (its time, and
cProfile's top functions) and writes nothing. Not a test.
"""

from __future__ import annotations

import argparse
import cProfile
import math
import pstats
import time

import numpy as np

from benchmarks._common import machine, write_json
from cowlift_drake.errors import CowliftError, ScenarioError
from cowlift_drake.paths import DEFAULT_SCENARIO
from cowlift_drake.planning.collision import check_trajectory, make_collision_checker
from cowlift_drake.planning.deviation import path_deviation
from cowlift_drake.planning.dmp_coupling import coupled_path
from cowlift_drake.planning.transport import TransportPlanner
from cowlift_drake.scenario import load_scenario


def _obstacle(rng: np.random.Generator, centre: np.ndarray) -> dict:
    kind = rng.choice(["box", "post", "shelf"])
    xyz = (centre + rng.uniform(-0.06, 0.06, 3)).round(3).tolist()
    if kind == "box":
        return {"name": "box", "shape": "box", "size": rng.uniform(0.08, 0.2, 3).round(3).tolist(),
                "xyz": xyz, "rpy_deg": [0.0, 0.0, round(float(rng.uniform(0, 90)), 1)]}
    if kind == "post":
        return {"name": "post", "shape": "cylinder",
                "size": [round(float(rng.uniform(0.03, 0.06)), 3),
                         round(float(rng.uniform(0.3, 0.8)), 3)], "xyz": xyz}
    size = [rng.uniform(0.3, 0.6), rng.uniform(0.2, 0.4), rng.uniform(0.02, 0.04)]
    return {"name": "shelf", "shape": "box", "size": np.round(size, 3).tolist(), "xyz": xyz,
            "rpy_deg": [0.0, 0.0, round(float(rng.uniform(0, 90)), 1)]}


def _yaml(ob: dict) -> str:
    items = ", ".join(f"{k}: {v}" for k, v in ob.items())
    return "obstacles=[{" + items + "}]"


def _lip_centres(planner: TransportPlanner, path: np.ndarray) -> np.ndarray:
    plant, ctx = planner.plant, planner.plant_context
    body = plant.GetBodyByName("body", plant.GetModelInstanceByName("cowl_lip"))
    out = []
    for q in path:
        plant.SetPositions(ctx, q)
        X = body.EvalPoseInWorld(ctx)
        out.append(X.translation() + X.rotation().matrix() @ np.array([0.35, 0.0, -0.02]))
    return np.asarray(out)


def _coupling(planner: TransportPlanner, i: int, dmp: np.ndarray, tcp_dmp: np.ndarray) -> dict:
    """The comparison approach: the DMP rollout with the obstacle coupling term
    (planning/dmp_coupling.py), timed and checked by the same planner."""
    q = planner.query(i)
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        path = coupled_path(planner.dmp, planner.checker, q.q_start, q.q_goal,
                            path_dt_s=planner.scenario.dmp.path_dt_s)
        planned = planner.finish(q, "dmp", path, t0, {})
    except CowliftError as exc:
        return {"ok": False, "planning_time_s": time.perf_counter() - t0,
                "planning_cpu_s": time.process_time() - c0, "error": str(exc)}
    return {"ok": True, "planning_time_s": time.perf_counter() - t0,
            "planning_cpu_s": time.process_time() - c0,
            **path_deviation(planner.tcp_positions(planned.path), planned.path, tcp_dmp,
                             dmp).as_dict()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cells", type=int, default=30)
    ap.add_argument("--seed", type=int, default=25)
    ap.add_argument("--only", type=int, default=None, metavar="N",
                    help="draw the cells as usual but plan only cell N (1-based, as printed), "
                         "under cProfile with --profile; nothing is written")
    ap.add_argument("--profile", action="store_true",
                    help="with --only: print cProfile's top functions of the DMP plan")
    args = ap.parse_args()
    if args.only is not None:
        args.cells = args.only
    base = TransportPlanner(load_scenario(DEFAULT_SCENARIO))
    rng = np.random.default_rng(args.seed)
    cells, tried = [], 0
    while len(cells) < args.cells and tried < 20 * args.cells:
        tried += 1
        i = int(rng.integers(0, 3))
        q = base.query(i)
        dmp = base.dmp_path(q.q_start, q.q_goal)
        k = int(rng.uniform(0.25, 0.75) * (len(dmp) - 1))
        ob = _obstacle(rng, _lip_centres(base, dmp[k:k + 1])[0])
        try:
            scenario = load_scenario(DEFAULT_SCENARIO, overrides=[_yaml(ob)])
            planner = TransportPlanner(scenario)
            planner.query(i)
        except ScenarioError:
            continue  # start or goal in collision
        if check_trajectory(planner.checker, dmp, compute_clearance=False).collision_free:
            continue
        cell = {"transport": i + 1, "obstacle": ob}
        if args.only is not None:
            if len(cells) + 1 == args.only:
                _plan_one(planner, i, ob, args.only, args.profile)
                return
            cells.append(cell)
            continue
        tcp_dmp = planner.tcp_positions(dmp)
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            planned = planner.plan(i, "dmp")
            cell["repair"] = {
                "ok": True, "planning_time_s": time.perf_counter() - t0,
                "planning_cpu_s": time.process_time() - c0,
                **path_deviation(planner.tcp_positions(planned.path), planned.path, tcp_dmp,
                                 dmp).as_dict(),
                "min_clearance_m": planned.collision.min_clearance_m,
                "starts": planned.info["repair"]["starts"],
                "iterations": planned.info["repair"]["iterations"],
            }
            recheck = make_collision_checker(planner.model, edge_step_size_rad=0.005,
                                             env_padding_m=scenario.collision.env_padding_m)
            cell["repair"]["recheck_free"] = bool(
                check_trajectory(recheck, planned.timed.trajectory).collision_free)
        except CowliftError as exc:
            cell["repair"] = {"ok": False, "planning_time_s": time.perf_counter() - t0,
                              "planning_cpu_s": time.process_time() - c0, "error": str(exc)}
        cell["coupling"] = _coupling(planner, i, dmp, tcp_dmp)
        t0 = time.perf_counter()
        try:
            rrt = planner.plan(i, "bitrrt", seed=len(cells))
            cell["bitrrt"] = {
                "ok": True, "planning_time_s": time.perf_counter() - t0,
                **path_deviation(planner.tcp_positions(rrt.path), rrt.path, tcp_dmp,
                                 dmp).as_dict(),
            }
        except CowliftError as exc:
            cell["bitrrt"] = {"ok": False, "planning_time_s": time.perf_counter() - t0,
                              "error": str(exc)}
        cells.append(cell)
        r, b, cp = cell["repair"], cell["bitrrt"], cell["coupling"]
        print(f"cell {len(cells):2d} T{i + 1} {ob['name']:<5} repair "
              f"{'ok ' if r['ok'] else 'NO '} {r['planning_time_s']:5.2f} s "
              f"rms {r.get('tcp_rms_from_dmp_m', math.nan):.3f} m "
              f"dz {r.get('mean_tcp_height_change_m', math.nan):+.3f} m | coupling "
              f"{'ok ' if cp['ok'] else 'NO '} rms {cp.get('tcp_rms_from_dmp_m', math.nan):.3f}"
              f" m | bitrrt "
              f"{'ok ' if b['ok'] else 'NO '} {b['planning_time_s']:5.2f} s "
              f"rms {b.get('tcp_rms_from_dmp_m', math.nan):.3f} m", flush=True)
    summary = summarize(cells)
    summary["candidates_drawn"] = tried
    path = write_json("clutter.json", {"machine": machine(), "summary": summary, "cells": cells})
    for key, value in summary.items():
        print(f"{key}: {value}")
    print(f"wrote {path}")


def _plan_one(planner: TransportPlanner, i: int, ob: dict, n: int, profile: bool) -> None:
    """``--only N``: the DMP plan of one cell, its wall and CPU time (and its profile)."""
    prof = cProfile.Profile() if profile else None
    t0, c0 = time.perf_counter(), time.process_time()
    if prof is not None:
        prof.enable()
    planned = planner.plan(i, "dmp", require_collision_free=False)
    if prof is not None:
        prof.disable()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    rep = planned.info.get("repair", {})
    print(f"cell {n} T{i + 1} {ob}: repaired {rep.get('repaired')}, "
          f"rms {rep.get('tcp_rms_from_dmp_m', math.nan):.3f} m, starts {rep.get('starts')}, "
          f"iterations {rep.get('iterations')}, {wall:.2f} s wall, {cpu:.2f} s CPU")
    if prof is not None:
        for key in ("cumulative", "tottime"):
            pstats.Stats(prof).sort_stats(key).print_stats(25)


def summarize(cells: list[dict]) -> dict:
    ok = [c for c in cells if c["repair"]["ok"]]
    both = [c for c in ok if c["bitrrt"]["ok"]]
    ratios = [c["repair"]["tcp_rms_from_dmp_m"] / c["bitrrt"]["tcp_rms_from_dmp_m"] for c in both]
    rt = [c["repair"]["planning_time_s"] for c in cells]
    rc = [c["repair"]["planning_cpu_s"] for c in cells]
    cp = [c for c in cells if c["coupling"]["ok"]]
    bt = [c["bitrrt"]["planning_time_s"] for c in cells]
    return {
        "cells": len(cells),
        "repaired_fraction": len(ok) / len(cells),
        "bitrrt_success_fraction": sum(c["bitrrt"]["ok"] for c in cells) / len(cells),
        "rms_ratio_median": float(np.median(ratios)) if ratios else math.nan,
        "rms_ratio_max": float(np.max(ratios)) if ratios else math.nan,
        "cells_ratio_le_0_35": sum(r <= 0.35 for r in ratios),
        "repair_tcp_rms_median_m": float(np.median([c["repair"]["tcp_rms_from_dmp_m"]
                                                    for c in ok])) if ok else math.nan,
        "bitrrt_tcp_rms_median_m": float(np.median([c["bitrrt"]["tcp_rms_from_dmp_m"]
                                                    for c in cells if c["bitrrt"]["ok"]])),
        "repair_max_abs_height_change_m": float(max(
            abs(c["repair"]["mean_tcp_height_change_m"]) for c in ok)) if ok else math.nan,
        "repair_time_median_s": float(np.median(rt)),
        "repair_time_p95_s": float(np.percentile(rt, 95)),
        "bitrrt_time_median_s": float(np.median(bt)),
        "bitrrt_time_p95_s": float(np.percentile(bt, 95)),
        "repair_cpu_median_s": float(np.median(rc)),
        "repair_cpu_p95_s": float(np.percentile(rc, 95)),
        "repair_within_5cm_height": sum(abs(c["repair"]["mean_tcp_height_change_m"]) <= 0.05
                                        for c in ok),
        "coupling_success_fraction": len(cp) / len(cells),
        "coupling_tcp_rms_median_m": float(np.median([c["coupling"]["tcp_rms_from_dmp_m"]
                                                      for c in cp])) if cp else math.nan,
        "coupling_time_median_s": float(np.median([c["coupling"]["planning_time_s"]
                                                   for c in cells])),
        "recheck_collisions": sum(not c["repair"].get("recheck_free", True) for c in ok),
        "repair_multistart_cells": sum(c["repair"].get("starts", 1) > 1 for c in ok),
    }


if __name__ == "__main__":
    main()
