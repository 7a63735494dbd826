"""Running a parameter sweep (:mod:`.sweep_config`): one task per (point, transport, repetition).

Each task carries its point's resolved scenario (the base with the point's overrides, loaded
and checked here before anything runs), the base study (a user teaches their demo in the
point's workcell) or the base scenario's demo, and the run's seeds; the worker plans and
simulates the transport and returns the record and the compact log, which this process writes
(:mod:`.engine`: in this process, a local Dask cluster, or an existing one). Output folder::

    sweep.json                          the resolved sweep, its points and a fingerprint
    runs/p<point>/<transport>__r<k>.json   one result per run (the "done" marker)
    runs/p<point>/<transport>__r<k>.npz    its compact log
    results.parquet (or results.csv)    the tidy table, one row per run (:mod:`.sweep_report`)
    figures/<factor>.png, report.md

Seeds: a run's human-noise and BiTRRT seeds derive from ``(seed, label, user, mode,
transport, repetition)`` exactly as in a study (the study's seed for a study base, the sweep's
for a scenario base), not from the point: every point sees the same partner noise (common
random numbers), so a difference between points is the factors' effect, and a point equal to
the base study reproduces its runs. Resumable and reproducible as a study (:mod:`.runner`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import pickle
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from cowlift_drake.dmp.demo import load_demo
from cowlift_drake.fileio import write_json_atomic, write_npz_atomic
from cowlift_drake.modes import parse_mode
from cowlift_drake.planning.transport import TransportPlanner
from cowlift_drake.study.config import derive_seed
from cowlift_drake.study.engine import TaskFunction, open_engine
from cowlift_drake.study.runner import StudyProgress, build_planner, execute_run, failure_record
from cowlift_drake.study.store import FAILED, StudyOutputError, read_result_file
from cowlift_drake.study.sweep.config import (
    MODE_FACTOR,
    USER_FACTOR,
    Point,
    SweepBase,
    SweepConfig,
    design_points,
    load_sweep,
    point_scenario,
)
from cowlift_drake.study.sweep.report import write_sweep_outputs
from cowlift_drake.study.users import make_user

SWEEP_FILE = "sweep.json"


@dataclass
class SweepRun:
    """What :func:`run_sweep` did: run ids executed now, skipped (already done), failed."""

    out_dir: Path
    n_points: int = 0
    executed: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    wall_time_s: float = 0.0


def sweep_run_id(point: Point, transport: str, repetition: int) -> str:
    """``p<point>/<transport>__r<k>``."""
    return f"{point.point_id}/{transport}__r{repetition}"


def sweep_result_path(out_dir: Path, run_id: str) -> Path:
    return Path(out_dir) / "runs" / f"{run_id}.json"


def sweep_log_path(out_dir: Path, run_id: str) -> Path:
    return Path(out_dir) / "runs" / f"{run_id}.npz"


def read_sweep_result(out_dir: Path, run_id: str) -> dict | None:
    """The stored result of ``run_id`` (None if the run has not finished)."""
    return read_result_file(sweep_result_path(out_dir, run_id))


def sweep_fingerprint(sweep: SweepConfig, base: SweepBase) -> str:
    """SHA-256 of the resolved sweep and the bytes of its base files."""
    d = dataclasses.asdict(sweep)
    d.pop("source", None)
    h = hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode())
    h.update(sweep.base_path.read_bytes())
    h.update(base.scenario_path.read_bytes())
    return h.hexdigest()


def _prepare_out_dir(out_dir: Path, sweep: SweepConfig, base: SweepBase,
                     points: list[Point]) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    meta = out_dir / SWEEP_FILE
    fp = sweep_fingerprint(sweep, base)
    if meta.is_file():
        try:
            old = json.loads(meta.read_text()).get("fingerprint")
        except (OSError, json.JSONDecodeError):
            old = None
        if old != fp:
            raise StudyOutputError(
                f"{out_dir}: holds results of a different sweep (or of this one before its "
                f"file or its base changed); use another --out folder")
        return
    write_json_atomic(meta, {
        "fingerprint": fp, "sweep_file": sweep.source, "base_file": str(sweep.base_path),
        "sweep": dataclasses.asdict(sweep),
        "points": [{"point_id": p.point_id, **dict(p.values)} for p in points]})


def _run_seed(sweep: SweepConfig, base: SweepBase) -> int:
    return base.study.seed if base.study is not None else sweep.seed


def _run_record(sweep: SweepConfig, base: SweepBase, point: Point, transport: str,
                repetition: int) -> dict:
    mode = point.value(MODE_FACTOR, sweep.mode)
    user = point.value(USER_FACTOR, sweep.user if sweep.user is not None else
                       (base.users[0] if base.study is not None else None))
    planner, scaled = parse_mode(mode)
    seed = _run_seed(sweep, base)
    label = user or ""
    return {
        "run_id": sweep_run_id(point, transport, repetition), "point_id": point.point_id,
        "point": dict(point.values), "user": user, "mode": mode, "transport": transport,
        "repetition": repetition, "planner": planner, "scaled": scaled,
        "seeds": {"human": derive_seed(seed, "human", label, mode, transport, repetition),
                  "bitrrt": (derive_seed(seed, "bitrrt", label, mode, transport, repetition)
                             if planner == "bitrrt" else None)},
    }


#: Planners kept per worker process (most recent last), keyed by :func:`planner_key`.
PLANNER_CACHE_SIZE = 4
_planners: OrderedDict[str, object] = OrderedDict()


def planner_key(scenario, demo_key: object) -> str:
    """SHA-256 of everything :class:`~cowlift_drake.planning.transport.TransportPlanner` reads
    from a scenario (directives, DMP, transports, limits, collision settings, source) and of
    the demonstration (``demo_key``): points that differ only in the velocity scaling or the
    partner share one planner (its plans depend on their seed only, not on earlier plans)."""
    from pydrake.common.yaml import yaml_dump_typed

    parts = ([yaml_dump_typed(d) for d in scenario.directives],
             dataclasses.asdict(scenario.dmp), [dataclasses.asdict(t) for t in
                                                scenario.transports],
             dataclasses.asdict(scenario.limits), dataclasses.asdict(scenario.collision),
             scenario.source, demo_key)
    return hashlib.sha256(pickle.dumps(parts)).hexdigest()


def _cached_planner(key: str, build: Callable[[], object]):
    if key in _planners:
        _planners.move_to_end(key)
        return _planners[key]
    planner = build()
    _planners[key] = planner
    while len(_planners) > PLANNER_CACHE_SIZE:
        _planners.popitem(last=False)
    return planner


def _sweep_task_items(task: dict):
    """Worker: one run of one point (teach the user's demo or take the scenario's, plan,
    simulate, measure); yields ``("sweep_run", record, log)``; never raises for a failing run.
    """

    rec, scenario, study = dict(task["record"]), task["scenario"], task["study"]
    try:
        if study is not None:

            user = make_user(study, study.user(rec["user"]), scenario.human)
            if task["human_overrides"]:  # the point's partner wins over the user's timing
                human = dataclasses.replace(user.human, **task["human_overrides"])
                human.validate()
                user = dataclasses.replace(user, human=human)
            rec["height_m"] = user.height_m
            body = dataclasses.replace(user, human=None)
            key = planner_key(scenario, (repr(body), dataclasses.asdict(study.teaching)))
            planner = _cached_planner(key, lambda: build_planner(study, scenario, user)[1])
            human = user.human_params(rec["seeds"]["human"])
        else:
            demo = task["demo"]
            key = planner_key(scenario, (demo.t_s.tobytes(), demo.q.tobytes(),
                                         tuple(demo.joint_names)))
            planner = _cached_planner(key, lambda: TransportPlanner(scenario, demo=demo))
            human = dataclasses.replace(scenario.human, seed=rec["seeds"]["human"])
    except Exception as exc:
        rec.update(status=FAILED, stage="teaching", **failure_record(exc))
        yield ("sweep_run", rec, None)
        return
    log = execute_run(scenario, planner, rec, human)
    yield ("sweep_run", rec, log)


#: The sweep's task function (one run of one point).
SWEEP_TASK = TaskFunction(_sweep_task_items)


def point_scenarios(sweep: SweepConfig, base: SweepBase, points: list[Point]) -> list:
    """Every point's scenario, loaded and checked (before any run)."""
    return [point_scenario(sweep, base, p) for p in points]


def plan_sweep(sweep: SweepConfig, base: SweepBase, points: list[Point], scenarios: list,
               out_dir: Path, *, retry_failed: bool = False) -> tuple[list[dict], list[str]]:
    """The pending tasks and the run ids already done (a scenario base's demo is read here
    and travels with the task)."""
    demos: dict[Path, object] = {}
    tasks, skipped = [], []
    for point, scenario in zip(points, scenarios, strict=True):
        demo = None if base.study is not None else _scenario_demo(scenario, demos)
        for rep in range(sweep.repetitions):
            for tr in base.transports:
                rec = _run_record(sweep, base, point, tr, rep)
                old = read_sweep_result(out_dir, rec["run_id"])
                if old is not None and not (retry_failed and old.get("status") == FAILED):
                    skipped.append(rec["run_id"])
                    continue
                tasks.append({"record": rec, "scenario": scenario, "study": base.study,
                              "demo": demo, "human_overrides": human_overrides(point)})
    return tasks, skipped


def human_overrides(point: Point) -> dict:
    """The point's overrides of ``human.<field>``: with a study base they are applied over the
    user's own timing preference (``pace``, ``ready_time_s``, ``placement_pace``), so that a
    partner factor or profile varies what it names for every user."""
    return {k.split(".", 1)[1]: v for k, v in point.overrides
            if k.startswith("human.") and k.count(".") == 1}


def _scenario_demo(scenario, cache: dict):

    path = Path(scenario.demo_path)
    if path not in cache:
        cache[path] = load_demo(path)
    return cache[path]


def run_sweep(sweep_path: str | Path, out_dir: str | Path, *, workers: int = 1,
              scheduler: str | None = None, dashboard: bool = False,
              retry_failed: bool = False, progress: StudyProgress | None = None,
              on_result: Callable[[str, str], None] | None = None,
              scenario_overrides: list[str] | None = None, analyze: bool = True) -> SweepRun:
    """Run (or resume) the sweep in ``sweep_path`` into ``out_dir`` (module docstring).

    ``progress(done, total, failed, run_id)`` and ``on_result(run_id, status)`` are called
    after each run's files are written; ``analyze`` writes the table, figures and
    ``report.md`` when every run is done.
    """
    t0 = time.perf_counter()
    sweep, base = load_sweep(sweep_path, overrides=scenario_overrides)
    points = design_points(sweep)
    out_dir = Path(out_dir)
    scenarios = point_scenarios(sweep, base, points)
    _prepare_out_dir(out_dir, sweep, base, points)
    tasks, skipped = plan_sweep(sweep, base, points, scenarios, out_dir,
                                retry_failed=retry_failed)
    result = SweepRun(out_dir=out_dir, n_points=len(points), skipped=skipped)
    total = len(tasks)
    counts = {"done": 0, "failed": 0}

    def on_item(i: int, item) -> None:
        _, rec, log = item
        run_id = rec["run_id"]
        if log is not None:
            write_npz_atomic(sweep_log_path(out_dir, run_id), log, compressed=True)
        write_json_atomic(sweep_result_path(out_dir, run_id), rec)
        _handle(run_id, rec["status"])

    def _handle(run_id: str, status: str) -> None:
        counts["done"] += 1
        counts["failed"] += status == FAILED
        result.executed.append(run_id)
        if status == FAILED:
            result.failed.append(run_id)
        if progress is not None:
            progress(counts["done"], total, counts["failed"], run_id)
        if on_result is not None:
            on_result(run_id, status)

    def on_error(i: int, exc: BaseException) -> None:
        rec = dict(tasks[i]["record"])
        rec.update(status=FAILED, stage="worker", **failure_record(exc))
        write_json_atomic(sweep_result_path(out_dir, rec["run_id"]), rec)
        _handle(rec["run_id"], FAILED)

    with open_engine(workers, scheduler, n_tasks=len(tasks), dashboard=dashboard) as engine:
        engine.run(SWEEP_TASK, tasks, on_item, on_error)
    result.wall_time_s = time.perf_counter() - t0
    if analyze:
        records = []
        for point in points:
            for rep in range(sweep.repetitions):
                for tr in base.transports:
                    rec = read_sweep_result(out_dir, sweep_run_id(point, tr, rep))
                    if rec is not None:
                        records.append(rec)
        write_sweep_outputs(sweep, base, points, records, out_dir)
    return result
