"""Benchmark: the whole personalized plan of one transport, and collision checks per second.

For the default scenario, in one run: median wall time of ``TransportPlanner.plan(i, "dmp")``
(DMP rollout to the new start/goal + TOPPRA timing with dense verification + dense collision
check with clearance) over the three transports × ``--repeats``; the same for the baseline,
``plan(i, "bitrrt")`` (BiTRRT + simplification + the same timing and check), as the side-by-side
peer; and the collision checker's rate on configurations along the planned paths and on uniformly
random configurations (single thread), and the DMP plan's stages on their own (rollout, timing
with verification, collision check). Target: a DMP transport planned and checked in < 0.2 s
median. Writes ``benchmarks/results/planning.json``.

Run: ``.venv/bin/python -m benchmarks.planning [--repeats 5]``. Not a test.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from pydrake.common import Parallelism

from benchmarks._common import machine, write_json
from cowlift_drake.paths import DEFAULT_SCENARIO
from cowlift_drake.planning.collision import check_trajectory
from cowlift_drake.planning.timing import time_path
from cowlift_drake.planning.transport import TIMING_MARGIN, TransportPlanner
from cowlift_drake.scenario import load_scenario


def _time(fn, repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    scenario = load_scenario(DEFAULT_SCENARIO)
    t0 = time.perf_counter()
    planner = TransportPlanner(scenario)
    setup_s = time.perf_counter() - t0
    n = len(scenario.transports)
    for i in range(n):
        planner.query(i)  # IK once; not part of the per-plan time

    dmp_times, bitrrt_times = [], []
    for r in range(args.repeats):
        for i in range(n):
            dmp_times += _time(lambda i=i: planner.plan(i, "dmp"), 1)
            bitrrt_times += _time(lambda i=i, r=r: planner.plan(i, "bitrrt", seed=100 * r + i), 1)

    stages: dict[str, list[float]] = {"dmp_path_s": [], "time_path_s": [], "collision_s": []}
    n_collision_samples = []
    for _ in range(args.repeats):
        for i in range(n):
            q = planner.query(i)
            t = time.perf_counter()
            path = planner.dmp_path(q.q_start, q.q_goal)
            t1 = time.perf_counter()
            timed = time_path(planner.plant, planner.plant_context, planner.model.tcp_frame, path,
                              planner.limits, margin=TIMING_MARGIN,
                              kinematics=planner.tcp_kinematics)
            t2 = time.perf_counter()
            report = check_trajectory(planner.checker, timed.trajectory)
            t3 = time.perf_counter()
            stages["dmp_path_s"].append(t1 - t)
            stages["time_path_s"].append(t2 - t1)
            stages["collision_s"].append(t3 - t2)
            n_collision_samples.append(report.n_samples)

    checker = planner.checker
    along = np.vstack([planner.plan(i, "dmp").path for i in range(n)])
    lo, hi = planner.plant.GetPositionLowerLimits(), planner.plant.GetPositionUpperLimits()
    rng = np.random.default_rng(0)
    random_q = rng.uniform(lo, hi, size=(5000, len(lo)))
    serial = Parallelism(False)

    def rate(qs):
        t = time.perf_counter()
        checker.CheckConfigsCollisionFree(qs, parallelize=serial)
        return len(qs) / (time.perf_counter() - t)

    along_rate = statistics.median(rate(along) for _ in range(3))
    random_rate = statistics.median(rate(random_q) for _ in range(3))
    result = {
        "workload": "default scenario, 3 transports, plan(i) = path + TOPPRA timing + dense "
                    "verification + dense collision check with clearance",
        "repeats": args.repeats,
        "setup_s": setup_s,
        "ours_dmp": {"median_plan_s": statistics.median(dmp_times), "p90_plan_s":
                     float(np.percentile(dmp_times, 90)), "n": len(dmp_times)},
        "bitrrt": {"median_plan_s": statistics.median(bitrrt_times), "p90_plan_s":
                   float(np.percentile(bitrrt_times, 90)), "n": len(bitrrt_times)},
        "speedup_dmp_vs_bitrrt": statistics.median(bitrrt_times) / statistics.median(dmp_times),
        "dmp_stages_median_s": {k: statistics.median(v) for k, v in stages.items()},
        "dmp_collision_samples": n_collision_samples[:n],
        "collision_checks_per_s": {"along_paths": along_rate, "random_configs": random_rate,
                                   "n_along": len(along), "n_random": len(random_q)},
        "target_median_plan_s": 0.2,
        "machine": machine(),
    }
    path = write_json("planning.json", result)
    print(f"DMP plan median {result['ours_dmp']['median_plan_s'] * 1e3:.0f} ms "
          f"(p90 {result['ours_dmp']['p90_plan_s'] * 1e3:.0f} ms); BiTRRT plan median "
          f"{result['bitrrt']['median_plan_s'] * 1e3:.0f} ms; ratio "
          f"{result['speedup_dmp_vs_bitrrt']:.1f}×; checks/s along paths {along_rate:.0f}, "
          f"random {random_rate:.0f}; DMP stages (median ms) "
          + ", ".join(f"{k[:-2]} {statistics.median(v) * 1e3:.0f}" for k, v in stages.items())
          + f"; wrote {path}")


if __name__ == "__main__":
    main()
