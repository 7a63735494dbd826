"""Benchmark: our Python BiTRRT against OMPL's native C++ RRTConnect, same checkers and budget.

Scenes and queries (all drawn from one seeded generator, so the query set is reproducible):

- ``workcell``: the default cowl-lip workcell (CRX-25iA + FT 300 + 2F-140 + lip, table, fixture,
  floor) with the project's collision checker (``make_collision_checker``, 0.01 rad edge
  step); ``--queries`` (default 50) random pairs of collision-free joint configurations drawn
  uniformly within the joint limits.
- ``narrow_passage``: ``tests/data/narrow_passage.dmd.yaml`` (a 0.05 m sphere on x/y/z slides,
  a wall with a 0.2 m window); ``--narrow-queries`` (default 20) random collision-free pairs,
  one on each side of the wall, so every path has to thread the window.

Each query is planned by both planners with the same seed (query index + ``--seed``), the
same validity and motion checkers, the same time limit (``--time-limit``, default 5 s, planning
plus simplification) and the same post-processing (OMPL ``PathSimplifier`` then interpolation).
Reported per scene and planner: success rate, median and p90 planning time (failures count as
the time limit), median path length (Euclidean in configuration space) before and after
simplification, median simplification time; and the BiTRRT / RRTConnect ratios. Both run
with OMPL's defaults as MoveIt would (BiTRRT's step is 0.035 x the space's extent, RRTConnect's
0.2 x); a diagnostic third run, BiTRRT with RRTConnect's step, separates the effect of that
parameter from the cost of a Python planner (skipped on queries known to be infeasible).

Run: ``.venv/bin/python benchmarks/bitrrt_vs_ompl.py`` (about seven minutes on one core);
writes ``benchmarks/results/bitrrt_vs_ompl.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from cowlift_drake.errors import PlanningError  # noqa: E402
from cowlift_drake.planning.ompl_setup import (  # noqa: E402
    BiTRRTConfig,
    plan_bitrrt,
    plan_rrtconnect,
)

RESULTS = REPO / "benchmarks" / "results" / "bitrrt_vs_ompl.json"
TEST_DATA = REPO / "tests" / "data"


def workcell_checker():
    from cowlift_drake.planning.collision import make_collision_checker
    from cowlift_drake.workcell import build_workcell_model

    return make_collision_checker(build_workcell_model(), edge_step_size_rad=0.01)


def narrow_passage_checker():
    from tests.planning.narrow_passage import narrow_passage_checker as scene

    return scene()


def random_free(checker, rng, accept: Callable[[np.ndarray], bool] = lambda q: True):
    plant = checker.plant()
    lo, hi = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    while True:
        q = rng.uniform(lo, hi)
        if accept(q) and checker.CheckConfigCollisionFree(q):
            return q


def workcell_queries(checker, rng, n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(random_free(checker, rng), random_free(checker, rng)) for _ in range(n)]


def narrow_queries(checker, rng, n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    before = lambda q: q[0] < -0.15  # noqa: E731
    behind = lambda q: q[0] > 0.15  # noqa: E731
    return [
        (random_free(checker, rng, before), random_free(checker, rng, behind)) for _ in range(n)
    ]


def run_one(plan, checker, qa, qb, seed: int, time_limit_s: float, range_: float = 0.0) -> dict:
    config = BiTRRTConfig(seed=seed, time_limit_s=time_limit_s, range=range_)
    t0 = time.perf_counter()
    try:
        r = plan(checker, qa, qb, config=config)
    except PlanningError as exc:
        return {
            "success": False,
            "planning_time_s": time.perf_counter() - t0,
            "error": str(exc).splitlines()[0][:200],
        }
    return {
        "success": True,
        "planning_time_s": r.planning_time_s,
        "simplify_time_s": r.simplify_time_s,
        "raw_length": r.raw_length,
        "simplified_length": r.simplified_length,
        "n_nodes": r.n_nodes,
        "n_waypoints": len(r.waypoints),
    }


def summarize(runs: list[dict], time_limit_s: float, both: list[bool]) -> dict:
    ok = [r for r in runs if r["success"]]
    times = [r["planning_time_s"] if r["success"] else time_limit_s for r in runs]
    both_times = [r["planning_time_s"] for r, b in zip(runs, both, strict=True) if b]

    def med(key: str) -> float | None:
        return float(np.median([r[key] for r in ok])) if ok else None

    return {
        "n": len(runs),
        "successes": len(ok),
        "success_rate": len(ok) / len(runs) if runs else math.nan,
        "median_planning_time_s": float(np.median(times)),
        "p90_planning_time_s": float(np.percentile(times, 90)),
        "median_raw_length": med("raw_length"),
        "median_simplified_length": med("simplified_length"),
        "median_simplify_time_s": med("simplify_time_s"),
        "median_nodes": med("n_nodes"),
        "median_planning_time_s_both_solved": (
            float(np.median(both_times)) if both_times else None
        ),
        "p90_planning_time_s_both_solved": (
            float(np.percentile(both_times, 90)) if both_times else None
        ),
    }


def ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None or b == 0 else a / b


def crosses_j3_fold(qa: np.ndarray, qb: np.ndarray) -> bool:
    """True when one end has the CRX forearm folded past the upper arm (q3 < -130 deg) and the
    other not: in this workcell such pairs lie in different free components (the forearm would
    have to pass through the upper arm), so no planner can connect them."""
    fold = math.radians(-130.0)
    return bool((qa[2] < fold) != (qb[2] < fold))


def bench_scene(
    name: str, checker, queries, seed: int, time_limit_s: float, workcell: bool = False
) -> dict:
    runs: dict[str, list[dict]] = {"BiTRRT": [], "RRTConnect": []}
    matched: list[dict] = []  # diagnostic: BiTRRT with RRTConnect's step length
    plant = checker.plant()
    extent = float(np.linalg.norm(plant.GetPositionUpperLimits() - plant.GetPositionLowerLimits()))
    for k, (qa, qb) in enumerate(queries):
        fold = workcell and crosses_j3_fold(qa, qb)
        for planner, plan in (("BiTRRT", plan_bitrrt), ("RRTConnect", plan_rrtconnect)):
            run = run_one(plan, checker, qa, qb, seed + k, time_limit_s)
            run["q_start"] = np.round(qa, 6).tolist()
            run["q_goal"] = np.round(qb, 6).tolist()
            if workcell:
                run["crosses_j3_fold"] = fold
            runs[planner].append(run)
        if not fold:  # known-infeasible queries would only burn the time limit again
            m = run_one(plan_bitrrt, checker, qa, qb, seed + k, time_limit_s, 0.2 * extent)
            m["query_index"] = k
            matched.append(m)
        b, c = runs["BiTRRT"][-1], runs["RRTConnect"][-1]
        print(
            f"{name} {k:3d}: BiTRRT {b['success']!s:5} {b['planning_time_s']:.3f} s | "
            f"RRTConnect {c['success']!s:5} {c['planning_time_s']:.3f} s"
            + (f" | BiTRRT r=0.2 {matched[-1]['planning_time_s']:.3f} s" if not fold else ""),
            flush=True,
        )
    both = [
        rb["success"] and rc["success"]
        for rb, rc in zip(runs["BiTRRT"], runs["RRTConnect"], strict=True)
    ]
    neither = [
        not (rb["success"] or rc["success"])
        for rb, rc in zip(runs["BiTRRT"], runs["RRTConnect"], strict=True)
    ]
    summary: dict = {p: summarize(r, time_limit_s, both) for p, r in runs.items()}
    summary["n_both_solved"] = int(sum(both))
    summary["n_neither_solved"] = int(sum(neither))
    if workcell:
        summary["n_neither_solved_crossing_j3_fold"] = int(
            sum(n and r["crosses_j3_fold"] for n, r in zip(neither, runs["BiTRRT"], strict=True))
        )
        summary["n_crossing_j3_fold"] = int(sum(r["crosses_j3_fold"] for r in runs["BiTRRT"]))
    b, c = summary["BiTRRT"], summary["RRTConnect"]
    summary["ratio_bitrrt_over_rrtconnect"] = {
        key: ratio(b[key], c[key])
        for key in (
            "success_rate",
            "median_planning_time_s",
            "p90_planning_time_s",
            "median_planning_time_s_both_solved",
            "p90_planning_time_s_both_solved",
            "median_raw_length",
            "median_simplified_length",
        )
    }
    both_m = [both[m["query_index"]] for m in matched]
    summary["diagnostic_bitrrt_range_0.2_extent"] = {
        "note": (
            "BiTRRT with range = 0.2 x extent (RRTConnect's default step) instead of OMPL's "
            "BiTRRT default 0.035 x extent; run on the queries not crossing the J3 fold only"
        ),
        "summary": summarize(matched, time_limit_s, both_m),
        "runs": matched,
    }
    summary["runs"] = runs
    return summary


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--queries", type=int, default=50, help="workcell query pairs")
    ap.add_argument("--narrow-queries", type=int, default=20, help="narrow-passage query pairs")
    ap.add_argument("--time-limit", type=float, default=5.0, help="per query and planner, s")
    ap.add_argument("--seed", type=int, default=2024)
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args(argv)

    import ompl
    import pydrake

    from cowlift_drake.planning.ompl_setup import configure_ompl_output

    configure_ompl_output()
    rng = np.random.default_rng(args.seed)
    scenes = {}
    t0 = time.perf_counter()
    wc = workcell_checker()
    scenes["workcell"] = bench_scene(
        "workcell",
        wc,
        workcell_queries(wc, rng, args.queries),
        args.seed,
        args.time_limit,
        workcell=True,
    )
    npc = narrow_passage_checker()
    scenes["narrow_passage"] = bench_scene(
        "narrow_passage",
        npc,
        narrow_queries(npc, rng, args.narrow_queries),
        args.seed + 10_000,
        args.time_limit,
    )
    report = {
        "benchmark": "bitrrt_vs_ompl",
        "description": (
            "cowlift_drake BiTRRT (Python ompl.base.Planner subclass) vs OMPL's C++ RRTConnect; "
            "same Drake SceneGraphCollisionChecker validity/motion checks, same time limit "
            "(planning + simplification) and PathSimplifier post-processing. Planning time "
            "percentiles count failures at the time limit (the *_both_solved ones use only "
            "queries both planners solved); lengths are Euclidean in configuration space (rad "
            "for the workcell, m for the narrow passage). Workcell queries are uniform random "
            "collision-free joint configurations; pairs with one end's q3 below -130 deg (forearm "
            "folded past the upper arm) and the other above lie in different free components, "
            "so no planner solves them (crosses_j3_fold)."
        ),
        "settings": {
            "workcell_queries": args.queries,
            "narrow_passage_queries": args.narrow_queries,
            "time_limit_s": args.time_limit,
            "seed": args.seed,
            "bitrrt_parameters": (
                "OMPL's BiTRRT defaults: range 0.035 x extent (0.2 x 0.175), temp_change_factor "
                "0.1, init_temperature 100, frontier_threshold 0.01 x extent, "
                "frontier_node_ratio 0.1, cost_threshold inf, connection range 0.1 x extent; "
                "no objective (mechanical work, unit state cost)"
            ),
            "rrtconnect_range": "OMPL default (0.2 x extent)",
        },
        "environment": {
            "python": platform.python_version(),
            "machine": platform.machine(),
            "processor": platform.processor(),
            "ompl": getattr(ompl, "__version__", "2.0.1"),
            "drake": getattr(pydrake, "__version__", "unknown"),
        },
        "wall_time_s": time.perf_counter() - t0,
        "scenes": scenes,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    for name, s in scenes.items():
        b, c, r = s["BiTRRT"], s["RRTConnect"], s["ratio_bitrrt_over_rrtconnect"]
        print(
            f"{name}: success {b['success_rate']:.2f} vs {c['success_rate']:.2f} "
            f"(both {s['n_both_solved']}, neither {s['n_neither_solved']}); median time "
            f"{b['median_planning_time_s']:.3f} vs {c['median_planning_time_s']:.3f} s "
            f"(x{r['median_planning_time_s']:.2f}), on both-solved "
            f"{b['median_planning_time_s_both_solved']:.3f} vs "
            f"{c['median_planning_time_s_both_solved']:.3f} s; p90 "
            f"{b['p90_planning_time_s']:.3f} vs {c['p90_planning_time_s']:.3f} s; "
            f"simplified length {b['median_simplified_length']:.3f} vs "
            f"{c['median_simplified_length']:.3f}"
        )
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
