"""Benchmark: cowlift_drake.dmp.primitive against movement_primitives and pydmps on one workload.

Workload (the issue's): 6 joints, a 10 s demonstration of 2000 samples (minimum-jerk plus a
via-point bump, :func:`cowlift_drake.dmp.demo.minimum_jerk_demo`), 50 basis functions, a 10 s open-loop
rollout at 1 kHz from the demonstration's own start to its own goal.

For each library, in one process and run: median wall time of learning (fit from the demo) and of
the rollout, and the reproduction RMSE of the rollout against the demonstrated motion evaluated at
the rollout's own time stamps. movement_primitives uses its default step function (RK4 in Cython);
pydmps runs its 10 000 Euler steps (``dt = 1e-4`` of its unit run time). The result is written to
``benchmarks/results/dmp_vs_peers.json``.

Run: ``.venv/bin/python -m benchmarks.dmp_vs_peers [--repeats 7] [--out PATH]``. Not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from cowlift_drake.dmp.demo import Demo, minimum_jerk_demo
from cowlift_drake.dmp.primitive import Dmp

RESULT_PATH = Path(__file__).resolve().parent / "results" / "dmp_vs_peers.json"

N_JOINTS = 6
DURATION_S = 10.0
N_SAMPLES = 2000
N_BASIS = 50
ROLLOUT_DT_S = 0.001
Q_START = [0.0, -0.3, 0.5, 0.0, 0.8, -0.2]
Q_GOAL = [1.2, 0.2, -0.4, 0.01, 0.3, 0.9]
BUMP_RAD = [0.3, 0.25, -0.2, 0.3, 0.1, 0.15]


def workload() -> tuple[Demo, Callable[[np.ndarray], np.ndarray]]:
    """The demonstration and the demonstrated motion as a function of time (fine interpolant)."""
    demo = minimum_jerk_demo(Q_START, Q_GOAL, duration_s=DURATION_S, n_samples=N_SAMPLES,
                             bump_rad=BUMP_RAD)  # fmt: skip
    fine = minimum_jerk_demo(Q_START, Q_GOAL, duration_s=DURATION_S, n_samples=200_001,
                             bump_rad=BUMP_RAD)  # fmt: skip

    def truth(t_s: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(t_s, fine.t_s, fine.q[:, j]) for j in range(N_JOINTS)], 1)

    return demo, truth


def median_time(func: Callable[[], Any], repeats: int) -> tuple[float, Any]:
    """Median wall time (s) of ``repeats`` calls after one warm-up call, and the last result."""
    result = func()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = func()
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)))


def bench_ours(demo: Demo, truth, repeats: int) -> dict[str, Any]:
    learn_s, dmp = median_time(lambda: Dmp.fit(demo.t_s, demo.q, n_basis=N_BASIS), repeats)
    rollout_s, roll = median_time(lambda: dmp.rollout(dt_s=ROLLOUT_DT_S), repeats)
    lwr = Dmp.fit(demo.t_s, demo.q, n_basis=N_BASIS, regression="lwr")
    state = dmp.initial_state()
    start = time.perf_counter()
    for _ in range(1000):
        state = dmp.step(state, ROLLOUT_DT_S)
    step_s = (time.perf_counter() - start) / 1000
    return {
        "learn_s": learn_s,
        "rollout_s": rollout_s,
        "rmse_rad": rmse(roll.y, truth(roll.t_s)),
        "n_rollout_samples": int(roll.t_s.size),
        "settings": "formulation='robust', regression='least_squares', default smoothing (0.1 s)",
        "rmse_lwr_rad": rmse(lwr.rollout(dt_s=ROLLOUT_DT_S).y, truth(roll.t_s)),
        "step_call_s": step_s,
    }


def _import_movement_primitives_dmp() -> tuple[Any, str]:
    """``movement_primitives.dmp._dmp`` and how it was imported.

    ``movement_primitives.dmp/__init__`` also imports the Cartesian DMPs, which need
    ``pytransform3d``; the joint-space ``DMP`` does not. If ``pytransform3d`` is missing, the
    subpackage is registered without running its ``__init__`` and ``_dmp`` is imported from it
    (same code, same Cython step functions).
    """
    import importlib

    try:
        return importlib.import_module("movement_primitives.dmp._dmp"), "package import"
    except ModuleNotFoundError as exc:
        if exc.name != "pytransform3d":
            raise
    import types

    import movement_primitives

    for name in [m for m in sys.modules if m.startswith("movement_primitives.dmp")]:
        del sys.modules[name]
    package = types.ModuleType("movement_primitives.dmp")
    package.__path__ = [str(Path(movement_primitives.__file__).parent / "dmp")]
    sys.modules["movement_primitives.dmp"] = package
    module = importlib.import_module("movement_primitives.dmp._dmp")
    return module, "movement_primitives.dmp._dmp without the subpackage __init__ (no pytransform3d)"


def bench_movement_primitives(demo: Demo, truth, repeats: int) -> dict[str, Any]:
    import movement_primitives

    mp_dmp, how = _import_movement_primitives_dmp()
    DMP = mp_dmp.DMP
    DEFAULT_DMP_STEP_FUNCTION = mp_dmp.DEFAULT_DMP_STEP_FUNCTION

    def learn():
        dmp = DMP(n_dims=N_JOINTS, execution_time=DURATION_S, dt=ROLLOUT_DT_S,
                  n_weights_per_dim=N_BASIS)  # fmt: skip
        dmp.imitate(demo.t_s, demo.q)
        return dmp

    learn_s, dmp = median_time(learn, repeats)
    rollout_s, (t_roll, y_roll) = median_time(dmp.open_loop, repeats)
    return {
        "version": movement_primitives.__version__,
        "learn_s": learn_s,
        "rollout_s": rollout_s,
        "rmse_rad": rmse(y_roll, truth(t_roll)),
        "n_rollout_samples": len(t_roll),
        "step_function": DEFAULT_DMP_STEP_FUNCTION,
        "import": how,
    }


def bench_pydmps(demo: Demo, truth, repeats: int) -> dict[str, Any]:
    try:
        import pydmps
        from pydmps.dmp_discrete import DMPs_discrete
    except ImportError as exc:  # optional peer
        return {"error": f"not installed: {exc}"}
    steps = round(DURATION_S / ROLLOUT_DT_S)

    def learn():
        dmp = DMPs_discrete(n_dmps=N_JOINTS, n_bfs=N_BASIS, dt=1.0 / steps)
        dmp.imitate_path(y_des=demo.q.T)
        return dmp

    learn_s, dmp = median_time(learn, repeats)

    def rollout():
        dmp.reset_state()
        return dmp.rollout()

    rollout_s, (y_roll, _, _) = median_time(rollout, repeats)
    t_roll = ROLLOUT_DT_S * np.arange(1, y_roll.shape[0] + 1)  # pydmps records after each step
    return {
        "version": getattr(pydmps, "__version__", "0.2"),
        "learn_s": learn_s,
        "rollout_s": rollout_s,
        "rmse_rad": rmse(y_roll, truth(t_roll)),
        "n_rollout_samples": int(y_roll.shape[0]),
    }


def run(repeats: int) -> dict[str, Any]:
    demo, truth = workload()
    ours = bench_ours(demo, truth, repeats)
    mp = bench_movement_primitives(demo, truth, repeats)
    pyd = bench_pydmps(demo, truth, max(3, repeats // 2))
    result: dict[str, Any] = {
        "workload": {
            "n_joints": N_JOINTS,
            "demo_duration_s": DURATION_S,
            "demo_samples": N_SAMPLES,
            "n_basis": N_BASIS,
            "rollout_duration_s": DURATION_S,
            "rollout_dt_s": ROLLOUT_DT_S,
            "rmse_reference": "demonstrated motion at the rollout's time stamps",
        },
        "repeats": repeats,
        "ours": ours,
        "movement_primitives": mp,
        "pydmps": pyd,
        "speedup_rollout": mp["rollout_s"] / ours["rollout_s"],
        "speedup_learn": mp["learn_s"] / ours["learn_s"],
        "targets": {
            "rollout_speedup_at_least_20": mp["rollout_s"] / ours["rollout_s"] >= 20.0,
            "learn_no_slower": ours["learn_s"] <= mp["learn_s"],
            "rmse_no_worse": ours["rmse_rad"] <= mp["rmse_rad"],
        },
        "machine": {
            "python": sys.version.split()[0],
            "numpy": np.__version__,
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "load_average_1min": os.getloadavg()[0],
        },
        "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    if "error" not in pyd:
        result["speedup_rollout_vs_pydmps"] = pyd["rollout_s"] / ours["rollout_s"]
        result["speedup_learn_vs_pydmps"] = pyd["learn_s"] / ours["learn_s"]
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=7, help="timed calls per measurement")
    parser.add_argument("--out", type=Path, default=RESULT_PATH, help="JSON result path")
    args = parser.parse_args(argv)
    result = run(max(1, args.repeats))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    for name in ("ours", "movement_primitives", "pydmps"):
        entry = result[name]
        if "error" in entry:
            print(f"{name:20s} {entry['error']}")
            continue
        print(f"{name:20s} learn {entry['learn_s'] * 1e3:8.2f} ms   rollout "
              f"{entry['rollout_s'] * 1e3:8.2f} ms   RMSE {entry['rmse_rad']:.2e} rad")  # fmt: skip
    print(f"speedup vs movement_primitives: rollout {result['speedup_rollout']:.1f}x, learn "
          f"{result['speedup_learn']:.2f}x; written to {args.out}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
