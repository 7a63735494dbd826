"""Running a study: every user × mode × transport (× repetition), in parallel, resumable.

The output folder's layout (``study.json``, ``demos/``, ``runs/``, ``variability/``) and its
readers are in :mod:`.store`; this module writes through them.

Work is split into one task per user (their demo is taught and their DMP learned once, then
their runs are done in their mode order) plus one variability task; the tasks run on the
engine of :mod:`.engine` (in this process with ``workers=1``, on a local Dask cluster of
``workers`` processes, or on an existing Dask cluster with ``scheduler``; each worker builds its
own Drake and OMPL objects). A task carries the resolved study and scenario and returns its
results (the demo, each run's record and log, the variability plans); this process writes them,
so workers need no shared file system.

- Resumable: a run whose result file exists is not redone (files are written atomically, tmp +
  rename, so an interrupted study leaves no half result); failed runs are kept as done unless
  ``retry_failed``. Results of a different study (another fingerprint) are refused.
- Reproducible: every seed derives from the study seed and the run's key
  (:func:`~.config.derive_seed`), planning and simulation are deterministic given their seeds,
  so the same study gives the same numbers whatever the number of workers or the order.
  Wall-clock fields (``wall_time_s``, ``planning_time_s``) are recorded but never tabulated.
- A failed run (planning refused, simulation error) is recorded with its error type and message
  and the study goes on; a task that cannot be done at all (its workers keep dying) has its runs
  recorded as failed with ``stage: worker``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cowlift_drake.dmp.demo import save_demo
from cowlift_drake.errors import CowliftError
from cowlift_drake.execution import run_transport
from cowlift_drake.fileio import write_json_atomic, write_npz_atomic
from cowlift_drake.modes import parse_mode, planner_of
from cowlift_drake.planning.transport import TransportPlanner
from cowlift_drake.study.config import RunKey, StudyConfig, derive_seed, load_study, mode_order
from cowlift_drake.study.config import run_keys as all_run_keys
from cowlift_drake.study.config import transport_names as study_transports
from cowlift_drake.study.engine import TaskFunction, open_engine
from cowlift_drake.study.indexes import sigma_phases
from cowlift_drake.study.report import write_outputs
from cowlift_drake.study.store import (
    FAILED,
    INCOMPLETE,
    OK,
    StudyOutputError,
    demo_path,
    log_path,
    read_result,
    read_variability,
    result_path,
    study_meta_path,
    variability_path,
)
from cowlift_drake.study.users import make_user, teach_demo
from cowlift_drake.workcell import build_workcell_model

#: Log columns kept per run (``runs/.../*.npz``).
LOG_KEEP = ("t_s", "progress", "sigma", "sigma_law", "rho_N", "tcp_x_m", "tcp_y_m", "tcp_z_m",
            "tcp_speed_m_s")
#: Planned TCP paths are stored with at most this many points.
MAX_PATH_POINTS = 200
#: A study progress callback: ``progress(done, total, failed, run_id)``.
StudyProgress = Callable[[int, int, int, str], None]


@dataclass
class StudyRun:
    """What :func:`run_study` did: run ids executed now, skipped (already done), failed."""

    out_dir: Path
    executed: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    variability_done: bool = False
    wall_time_s: float = 0.0


# ------------------------------------------------------------------------------- files
def _write_json(path: Path, data) -> None:
    write_json_atomic(path, data)


def _write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    write_npz_atomic(path, arrays, compressed=True)


def study_fingerprint(study: StudyConfig) -> str:
    """SHA-256 of the resolved study and the bytes of its base scenario and demo-free inputs."""
    d = dataclasses.asdict(study)
    d.pop("source", None)
    if not d.get("scenario_overrides"):
        d.pop("scenario_overrides", None)   # no overrides: the fingerprint of earlier versions
    d["scenario"] = None
    h = hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode())
    h.update(study.scenario_path.read_bytes())
    return h.hexdigest()


def _prepare_out_dir(out_dir: Path, study: StudyConfig) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    meta_path = study_meta_path(out_dir)
    fp = study_fingerprint(study)
    if meta_path.is_file():
        try:
            old = json.loads(meta_path.read_text()).get("fingerprint")
        except (OSError, json.JSONDecodeError):
            old = None
        if old != fp:
            raise StudyOutputError(
                f"{out_dir}: holds results of a different study (or of this one before its file "
                f"or {study.scenario_path.name} changed); use another --out folder"
            )
        return
    d = dataclasses.asdict(study)
    _write_json(meta_path, {"fingerprint": fp, "study_file": study.source,
                            "scenario_file": str(study.scenario_path), "study": d})


# ------------------------------------------------------------------------------- worker side
def _transport_index(scenario, name: str) -> int:
    for i, t in enumerate(scenario.transports):
        if (t.name or f"transport_{i + 1}") == name:
            return i
    raise CowliftError(f"no transport named {name!r}")


def failure_record(exc: BaseException) -> dict:
    """A failure's ``error_type``, ``error`` (message) and ``traceback`` (last 4000 chars)."""
    return {"error_type": type(exc).__name__, "error": str(exc) or repr(exc),
            "traceback": "".join(traceback.format_exception(exc))[-4000:]}


def _subsample(points: np.ndarray, n: int = MAX_PATH_POINTS) -> list[list[float]]:
    points = np.asarray(points, float)
    if len(points) > n:
        idx = np.unique(np.linspace(0, len(points) - 1, n).round().astype(int))
        points = points[idx]
    return points.round(6).tolist()


def _record(key: RunKey, study: StudyConfig, user, order: list[str]) -> dict:
    planner, scaled = parse_mode(key.mode)
    return {
        "run_id": key.run_id, **key.as_dict(), "planner": planner, "scaled": scaled,
        "order": order.index(key.mode) + 1, "height_m": user.height_m, "sex": user.sex,
        "prefers_low_path": user.prefers_low_path,
        "seeds": {"human": derive_seed(study.seed, "human", key.user, key.mode, key.transport,
                                       key.repetition),
                  "bitrrt": (derive_seed(study.seed, "bitrrt", key.user, key.mode,
                                         key.transport, key.repetition)
                             if planner == "bitrrt" else None)},
    }


def _measure(run, planner) -> dict:
    """The run's deterministic measurements (SI units)."""

    s = run.summary
    log = run.log
    moving = log["t_s"] <= run.duration_s
    radius = np.hypot(log["tcp_x_m"][moving], log["tcp_y_m"][moving])
    out = {k: s[k] for k in (
        "completed", "duration_s", "planned_duration_s", "duration_ratio", "mean_tcp_height_m",
        "max_tcp_speed_m_s", "max_tracking_error_rad", "sigma_mean", "sigma_min", "sigma_p10",
        "time_below_sigma_0_5_s", "faults", "min_clearance_m")}
    out["mean_tcp_radius_m"] = float(np.mean(radius)) if radius.size else math.nan
    out.update(sigma_phases(log["progress"][moving], log["sigma"][moving]))
    plan = run.planned.summary()
    out["plan"] = {k: v for k, v in plan.items() if k != "planning_time_s"}
    out["tcp_path_m"] = _subsample(planner.tcp_positions(run.planned.path))
    return out


def build_planner(study: StudyConfig, scenario, user) -> tuple[object, object]:
    """Teach ``user``'s demo in the scenario's workcell and build the transport planner with
    it: ``(demo, planner)`` (raises if the user cannot teach)."""

    model = build_workcell_model(scenario.directives, packages=scenario.packages)
    demo = teach_demo(user, model, study)
    return demo, TransportPlanner(scenario, demo=demo)


def execute_run(scenario, planner, rec: dict, human, dmp_plans: dict | None = None
                ) -> dict[str, np.ndarray] | None:
    """Plan and simulate the run described by ``rec`` (its ``mode``, ``transport`` and
    ``seeds``) and complete ``rec`` in place with its status and measurements (or its failure:
    ``stage``, ``error_type``, ``error``, ``traceback``); return the compact log
    (:data:`LOG_KEEP` columns) or None for a failed run. Never raises for a failing run.

    ``dmp_plans``: a cache of DMP plans by transport (a DMP plan does not depend on a seed).
    """

    wall0 = time.perf_counter()
    stage = "planning"
    try:
        planner_name, _ = parse_mode(rec["mode"])
        index = _transport_index(scenario, rec["transport"])
        if planner_name == "dmp":
            cache = {} if dmp_plans is None else dmp_plans
            if rec["transport"] not in cache:
                cache[rec["transport"]] = planner.plan(index, "dmp")
            planned = cache[rec["transport"]]
        else:
            planned = planner.plan(index, planner_name, seed=rec["seeds"]["bitrrt"])
        plan_wall = time.perf_counter() - wall0
        stage = "execution"
        run = run_transport(scenario, planned, rec["mode"], human=human)
        rec.update(_measure(run, planner))
        rec["status"] = OK if run.completed else INCOMPLETE
        rec["wall_time_s"] = {"planning": plan_wall, "simulation": run.wall_time_s}
        return {c: np.asarray(run.log[c]) for c in LOG_KEEP}
    except Exception as exc:
        rec.update(status=FAILED, stage=stage, **failure_record(exc))
        rec["wall_time_s"] = {"total": time.perf_counter() - wall0}
        return None


def _user_task_items(task: dict):
    """Worker: teach the user's demo, learn the DMP, do the pending runs (see the module doc).

    Yields ``("demo", user, demo)`` then ``("run", key, record, log)`` per run (``log`` None
    for a failed run); never raises for a failing run.
    """

    study, scenario = task["study"], task["scenario"]
    keys = [RunKey(**k) for k in task["keys"]]
    user = make_user(study, study.user(task["user"]), scenario.human)
    order = mode_order(study, user.name)
    try:
        demo, planner = build_planner(study, scenario, user)
    except Exception as exc:  # the user could not teach: all their runs fail
        for key in keys:
            rec = _record(key, study, user, order)
            rec.update(status=FAILED, stage="teaching", **failure_record(exc))
            yield ("run", key, rec, None)
        return
    yield ("demo", user.name, demo)
    dmp_plans: dict[str, object] = {}
    for key in keys:
        rec = _record(key, study, user, order)
        log = execute_run(scenario, planner, rec, user.human_params(rec["seeds"]["human"]),
                          dmp_plans)
        yield ("run", key, rec, log)


def _variability_task_items(task: dict):
    """Worker: ``n_plans`` plans of one query per planner (DMP with the variability user's
    demo, BiTRRT with seeds derived from ``(seed, "variability", k)``); yields
    ``("variability", planner, k, record)``."""

    study, scenario = task["study"], task["scenario"]
    user = make_user(study, study.user(task["user"]), scenario.human)
    index = _transport_index(scenario, task["transport"])
    try:
        _, planner = build_planner(study, scenario, user)
    except Exception as exc:
        planner, setup_error = None, exc
    for planner_name, k in task["plans"]:
        rec = {"planner": planner_name, "k": k, "user": user.name,
               "transport": task["transport"],
               "seed": derive_seed(study.seed, "variability", planner_name, k)}
        try:
            if planner is None:
                raise setup_error
            planned = planner.plan(index, planner_name, seed=rec["seed"])
            rec.update(status=OK, duration_s=planned.duration_s,
                       tcp_path_m=_subsample(planner.tcp_positions(planned.path)),
                       joint_path_rad=_subsample(planned.path))
        except Exception as exc:
            rec.update(status=FAILED, **failure_record(exc))
        yield ("variability", planner_name, k, rec)


# ------------------------------------------------------------------------------- driver side
def plan_tasks(study: StudyConfig, scenario, out_dir: Path, *, users: list[str] | None = None,
               retry_failed: bool = False) -> tuple[list[tuple[str, dict]], list[str]]:
    """The pending tasks (``(kind, task)``) and the run ids already done. Each task carries
    the resolved study and scenario (``--set`` overrides applied), so that a worker reads no
    file of the study."""
    transports = study_transports(study, scenario)
    skipped: list[str] = []
    by_user: dict[str, list[dict]] = {}
    for key in all_run_keys(study, transports, users):
        rec = read_result(out_dir, key)
        if rec is not None and not (retry_failed and rec.get("status") == FAILED):
            skipped.append(key.run_id)
            continue
        by_user.setdefault(key.user, []).append(key.as_dict())
    common = {"study": study, "scenario": scenario}
    tasks = [("user", {**common, "user": u, "keys": ks}) for u, ks in by_user.items()]
    var = study.variability
    if var.n_plans > 0 and users is None:
        plans = []
        planners = sorted({planner_of(m) for m in study.modes})
        for p in planners:
            for k in range(var.n_plans):
                old = read_variability(out_dir, p, k)
                if old is None or (retry_failed and old.get("status") == FAILED):
                    plans.append((p, k))
        if plans:
            tasks.append(("variability", {
                **common, "user": var.user or study.users[0].name,
                "transport": var.transport or transports[0], "plans": plans}))
    return tasks, skipped


def _task_size(kind: str, task: dict) -> int:
    return len(task["keys"]) if kind == "user" else len(task["plans"])


def run_study(study_path: str | Path, out_dir: str | Path, *, workers: int = 1,
              scheduler: str | None = None, dashboard: bool = False,
              users: list[str] | None = None, retry_failed: bool = False,
              progress: StudyProgress | None = None, analyze: bool = True,
              on_result: Callable[[str, str], None] | None = None,
              scenario_overrides: list[str] | None = None) -> StudyRun:
    """Run (or resume) the study in ``study_path`` into ``out_dir``; see the module docstring.

    ``workers`` / ``scheduler`` / ``dashboard``: the engine (:func:`.engine.open_engine`: in
    this process, a local Dask cluster of ``workers`` processes, or the Dask scheduler at
    ``scheduler``). ``users`` restricts the study to those users (the variability task then is
    not run); ``analyze`` writes the tables, figures and ``report.md`` when every run is done.
    ``progress(done, total, failed, run_id)`` is called after every finished run (counts of
    this call's runs), ``on_result(run_id, status)`` too, each after the run's files are
    written.
    """
    t0 = time.perf_counter()
    study, scenario = load_study(study_path, overrides=scenario_overrides)
    if workers < 1:
        raise CowliftError(f"--workers {workers}: expected at least 1")
    if users is not None:
        for name in users:
            study.user(name)  # raises for an unknown name
    out_dir = Path(out_dir)
    _prepare_out_dir(out_dir, study)
    tasks, skipped = plan_tasks(study, scenario, out_dir, users=users,
                                retry_failed=retry_failed)
    if workers > 1 or scheduler:
        # Longest tasks first keeps every worker busy until the end (in this process: the
        # study's order, users first).
        tasks.sort(key=lambda kt: -_task_size(*kt))
    total = sum(_task_size(k, t) for k, t in tasks)
    result = StudyRun(out_dir=out_dir, skipped=skipped)
    counts = {"done": 0, "failed": 0}
    reported: set[str] = set()

    def handle(run_id: str, status: str) -> None:
        reported.add(run_id)
        counts["done"] += 1
        counts["failed"] += status == FAILED
        if progress is not None:
            progress(counts["done"], total, counts["failed"], run_id)
        if run_id.startswith("variability/"):
            result.variability_done = True
        else:
            result.executed.append(run_id)
            if status == FAILED:
                result.failed.append(run_id)
        if on_result is not None:
            on_result(run_id, status)

    def on_item(i: int, item) -> None:
        _write_item(out_dir, item, handle)

    def on_error(i: int, exc: BaseException) -> None:
        _record_crashed_task(tasks[i], exc, out_dir, reported, handle)

    with open_engine(workers, scheduler, n_tasks=len(tasks), dashboard=dashboard) as engine:
        engine.run(STUDY_TASK, [{**t, "kind": k} for k, t in tasks], on_item, on_error)
    result.wall_time_s = time.perf_counter() - t0
    if analyze:
        write_outputs(study, scenario, out_dir)
    return result


def _study_task_items(task: dict):
    """One task function for both kinds of study task (``task["kind"]``)."""
    if task["kind"] == "user":
        yield from _user_task_items(task)
    else:
        yield from _variability_task_items(task)


#: The study's task function (a user's teaching + runs, or the variability plans).
STUDY_TASK = TaskFunction(_study_task_items)


def _write_item(out_dir: Path, item, handle) -> None:
    """Client side: write one result item of a task (atomic files), then report it."""
    kind = item[0]
    if kind == "demo":

        _, user, demo = item
        path = demo_path(out_dir, user)
        path.parent.mkdir(parents=True, exist_ok=True)
        save_demo(path, demo)
    elif kind == "run":
        _, key, rec, log = item
        if log is not None:
            _write_npz(log_path(out_dir, key), log)
        _write_json(result_path(out_dir, key), rec)
        handle(key.run_id, rec["status"])
    elif kind == "variability":
        _, planner_name, k, rec = item
        _write_json(variability_path(out_dir, planner_name, k), rec)
        handle(f"variability/{planner_name}__{k}", rec["status"])
    else:  # pragma: no cover - a programming error
        raise ValueError(f"unknown result item {kind!r}")


def _record_crashed_task(kind_task, exc: BaseException, out_dir: Path, reported: set[str],
                         handle) -> None:
    """A task could not be done (its workers died, or it raised past its retries; a failing
    run is recorded by the worker): record its unfinished runs as failed so the study still
    completes."""
    kind, task = kind_task
    if kind != "user":
        return
    for k in task["keys"]:
        key = RunKey(**k)
        if key.run_id in reported or result_path(out_dir, key).is_file():
            continue
        rec = {"run_id": key.run_id, **key.as_dict(), "status": FAILED, "stage": "worker",
               **failure_record(exc)}
        _write_json(result_path(out_dir, key), rec)
        handle(key.run_id, FAILED)
