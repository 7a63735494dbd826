"""Scaling of ``cowlift sweep`` on Dask: 1 vs 2 local workers, and the engine's overhead per task.

Part 1, the sweep: a grid of ``--points`` points (``velocity_scaling.slope_per_N`` ×
``human.pace``) × 1 transport of the default scenario in mode ``dmp_v`` (≥ 200 closed-loop
transports), each transport cut at ``--duration`` s of simulated time with ``--set
simulation.duration_limit_s`` (so the benchmark fits in minutes on 2 cores; every run still
builds its station, plans with the cached planner and simulates the closed loop). It is run
from an empty folder on a local Dask cluster (``LocalCluster``, one thread per worker, the
engine's thread limits) of 1 worker, then of 2 workers, and in this process (``--workers 1``,
the in-process loop). Target: 2 workers ≥ 1.8× one worker. The tables of all runs must be the
same bytes.

Part 2, the overhead: ``--noop`` no-op tasks (each returns a result of the size of a real run:
a record and a 9 × 300 log) through the same engine on a 1-worker local cluster, against the
same no-op loop in this process; overhead per task = (Dask wall − in-process wall) / tasks
(scheduling, serialization, transfer and the client's handling). Target ≤ 20 ms per task.

Projection of a 10⁴-transport sweep on 64 workers (written into the JSON):
``T ≈ ⌈N / W⌉ · c + N · o + t_start`` with ``c`` the per-task cost measured on one worker
(its CPU seconds per run; for full-length transports ``--full-transport-s``, the CPU cost of
one unshortened run measured by the study benchmark, 4.1 s), ``o`` the per-task overhead
(pessimistic: as if the scheduler and the client handled tasks one after the other, so
``N · o`` is not divided by ``W``) and ``t_start`` the cluster start-up measured here.

Run: ``.venv/bin/python -m benchmarks.sweep_scaling [--points 200] [--duration 1.0]
[--noop 500] [--skip-in-process]``; writes ``benchmarks/results/sweep_scaling.json``. The machine
is shared: the load average is recorded before and after every part.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks._common import machine, write_json
from cowlift_drake.paths import SCENARIOS_DIR
from cowlift_drake.study.engine import (
    DaskEngine,
    SerialEngine,
    TaskFunction,
    quiet_dask,
    worker_environment,
)
from cowlift_drake.study.sweep.run import run_sweep

SCENARIO = SCENARIOS_DIR / "cowl_lip_transport.yaml"
PROJECT_N, PROJECT_W = 10_000, 64


def _sweep_file(folder: Path, n_points: int, duration_s: float) -> Path:
    n_slope = 10
    n_pace = math.ceil(n_points / n_slope)
    text = f"""\
scenario: {SCENARIO}
scenario_overrides: [simulation.duration_limit_s={duration_s}, hardware.stream_give_up_s=0.5]
seed: 1
mode: dmp_v
transports: [section_1]
factors:
- {{path: velocity_scaling.slope_per_N, range: {{start: 0.1, stop: 0.6, num: {n_slope}}}}}
- {{path: human.pace, range: {{start: 0.7, stop: 1.3, num: {n_pace}}}}}
"""
    path = folder / "sweep.yaml"
    path.write_text(text)
    return path


def _load() -> float:
    return round(os.getloadavg()[0], 2)


def _local_cluster(n: int):
    from distributed import LocalCluster

    with worker_environment():
        return LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                            dashboard_address=None, silence_logs=logging.ERROR,
                            host="127.0.0.1")


def _time_sweep(sweep: Path, out: Path, n_workers: int | None) -> dict:
    """One sweep from an empty folder: on a local cluster of ``n_workers`` or in process."""
    shutil.rmtree(out, ignore_errors=True)
    load0 = _load()
    t0 = time.perf_counter()
    cluster, start_s, cpu_s = None, 0.0, float("nan")
    if n_workers is None:
        cpu0 = time.process_time()
        res = run_sweep(sweep, out, workers=1)
        cpu_s = time.process_time() - cpu0
    else:
        from distributed import Client

        cluster = _local_cluster(n_workers)
        start_s = time.perf_counter() - t0
        try:
            with Client(cluster) as client:
                cpu0 = sum(client.run(time.process_time).values())
                res = run_sweep(sweep, out, scheduler=cluster.scheduler_address)
                cpu_s = sum(client.run(time.process_time).values()) - cpu0
        finally:
            cluster.close()
    wall = time.perf_counter() - t0
    return {"engine": "in-process" if n_workers is None else f"dask, {n_workers} worker(s)",
            "workers": n_workers, "runs": len(res.executed), "failed": len(res.failed),
            "wall_s": round(wall, 2), "cluster_start_s": round(start_s, 2),
            "per_run_s": round(wall / max(1, len(res.executed)), 3),
            "worker_cpu_s": round(cpu_s, 1),
            "cpu_per_run_s": round(cpu_s / max(1, len(res.executed)), 3),
            "load_before": load0, "load_after": _load(),
            "table": (out / "results.parquet").read_bytes()}


def _noop_items(task: dict):
    """A no-op task: a run-sized result (a record and a 9 × 300 log of float64)."""
    rng = np.random.default_rng(task["i"])
    yield ("sweep_run", {"run_id": f"p{task['i']:05d}/noop__r0", "status": "ok",
                         "duration_s": 1.0},
           {f"c{k}": rng.standard_normal(300) for k in range(9)})


NOOP = TaskFunction(_noop_items)


def _time_noop(n_tasks: int) -> dict:
    from distributed import Client

    tasks = [{"i": i} for i in range(n_tasks)]
    got = []

    def on_item(i, item):
        got.append(i)

    load0 = _load()
    t0 = time.perf_counter()
    SerialEngine().run(NOOP, tasks, on_item, lambda i, e: None)
    serial = time.perf_counter() - t0
    assert len(got) == n_tasks
    quiet_dask()
    cluster = _local_cluster(1)
    try:
        with Client(cluster) as client:
            engine = DaskEngine(client)
            engine.run(NOOP, tasks[:20], on_item, lambda i, e: None)  # warm-up (imports)
            got.clear()
            t0 = time.perf_counter()
            engine.run(NOOP, tasks, on_item, lambda i, e: None)
            dask_s = time.perf_counter() - t0
    finally:
        cluster.close()
    assert sorted(got) == list(range(n_tasks))
    return {"tasks": n_tasks, "in_process_s": round(serial, 4), "dask_1_worker_s": round(dask_s, 3),
            "overhead_per_task_ms": round(1e3 * (dask_s - serial) / n_tasks, 3),
            "load_before": load0, "load_after": _load()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--points", type=int, default=200, help="sweep points (transports)")
    ap.add_argument("--duration", type=float, default=1.0,
                    help="simulated seconds per transport (simulation.duration_limit_s)")
    ap.add_argument("--noop", type=int, default=500, help="no-op tasks for the overhead")
    ap.add_argument("--full-transport-s", type=float, default=4.1,
                    help="CPU seconds of one full-length run (study benchmark, 1 thread)")
    ap.add_argument("--skip-in-process", action="store_true")
    args = ap.parse_args()

    overhead = _time_noop(args.noop)
    print(f"overhead: {overhead['overhead_per_task_ms']:.2f} ms per task "
          f"({overhead['tasks']} no-op tasks, load {overhead['load_before']})")
    folder = Path(tempfile.mkdtemp(prefix="sweep_scaling_"))
    try:
        sweep = _sweep_file(folder, args.points, args.duration)
        runs = []
        for n in (1, 2, None):
            if n is None and args.skip_in_process:
                continue
            r = _time_sweep(sweep, folder / f"out_{n}", n)
            print(f"{r['engine']}: {r['runs']} runs in {r['wall_s']:.1f} s "
                  f"({r['per_run_s']:.2f} s per run, {r['cpu_per_run_s']:.2f} CPU-s per run in "
                  f"the workers, start {r['cluster_start_s']:.1f} s), "
                  f"load {r['load_before']} -> {r['load_after']}")
            runs.append(r)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    identical = len({r.pop("table") for r in runs}) == 1
    one, two = runs[0], runs[1]
    speedup = one["wall_s"] / two["wall_s"]
    # Per-task cost on one worker: its CPU seconds per run (what a dedicated core takes; the
    # wall time per run on a loaded machine is longer), else the wall time without the start.
    c_wall = (one["wall_s"] - one["cluster_start_s"]) / one["runs"]
    c_short = one["cpu_per_run_s"] if math.isfinite(one["cpu_per_run_s"]) else c_wall
    c_full = args.full_transport_s
    o = overhead["overhead_per_task_ms"] / 1e3
    t_start = two["cluster_start_s"]
    proj = {"transports": PROJECT_N, "workers": PROJECT_W,
            "per_task_cost_measured_s": round(c_short, 3),
            "per_task_wall_on_1_worker_s": round(c_wall, 3),
            "per_task_cost_full_transport_s": round(c_full, 3),
            "overhead_per_task_s": round(o, 5),
            "wall_s_shortened": round(math.ceil(PROJECT_N / PROJECT_W) * c_short
                                      + PROJECT_N * o + t_start, 1),
            "wall_s_full": round(math.ceil(PROJECT_N / PROJECT_W) * c_full
                                 + PROJECT_N * o + t_start, 1)}
    data = {"machine": machine(), "args": vars(args), "overhead": overhead, "sweeps": runs,
            "speedup_2_vs_1_worker": round(speedup, 3), "tables_identical": identical,
            "projection": proj,
            "targets": {"speedup_2_vs_1": 1.8, "overhead_per_task_ms": 20.0}}
    path = write_json("sweep_scaling.json", data)
    print(f"2 workers vs 1: {speedup:.2f}x (target 1.8x); tables identical: {identical}")
    print(f"projection, {PROJECT_N} transports on {PROJECT_W} workers: "
          f"{proj['wall_s_full'] / 60:.1f} min full-length "
          f"({proj['wall_s_shortened'] / 60:.1f} min at {args.duration} s)")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
