"""The execution engine of studies and sweeps: tasks run in this process or on a Dask cluster.

A *task function* takes one task (a picklable dict) and returns the list of its result items;
it never writes a file. The caller (the *client*: :mod:`.runner`, :mod:`.sweep`) receives each
task's items and writes them, atomically, into its output folder, so the workers need no shared
file system: the inputs travel inside the task (the resolved study and scenario objects, see
:func:`dumps_task`) and the results come back through Dask.

Engines (:func:`open_engine`):

- ``workers=1`` and no scheduler: :class:`SerialEngine`, the task functions called in this
  process (each item is handed over as soon as it is produced, so progress is per run);
- ``workers=N`` (N ≥ 2): a :class:`distributed.LocalCluster` of N worker processes with one
  thread each (Drake, OMPL and BLAS limited to one thread each, :data:`WORKER_THREAD_ENV`),
  started for the call and closed after it;
- ``scheduler="tcp://host:port"``: an existing cluster (``dask scheduler`` / ``dask worker``,
  ``dask-jobqueue``); the cluster is left running.

Both Dask engines are :class:`DaskEngine`: every task is one ``Client.submit`` (``pure=False``,
``retries`` re-runs for an exception escaping the task), its result handed to the client as it
completes. A worker that dies while it holds a task (killed, out of memory) loses only that
task: the scheduler gives it to another worker (up to Dask's
``distributed.scheduler.allowed-failures`` deaths, then the future fails with
``KilledWorker`` and the client records the task's runs as failed). Since a task's results
reach the client only when the task is finished, a re-run task can never leave half or
duplicated results. Results are written by run key, and tables are built from the files in key
order, so the outputs are byte-identical whatever the engine, the worker count and the order of
completion.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import pickle
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any, Protocol

from cowlift_drake.errors import CowliftError

#: Thread pools limited to one thread in the workers (inherited environment, read when the
#: libraries load): with one process per core, multi-threaded BLAS / OpenMP / Drake workers only
#: contend for the cores (measured: simulations 3-5x slower with 2 workers without this).
WORKER_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
                     "MKL_NUM_THREADS": "1", "DRAKE_NUM_THREADS": "1"}
#: Re-runs of a task whose function raised (a failing *run* is a result, not an exception).
TASK_RETRIES = 1
#: Seconds to wait for an existing scheduler to answer.
CONNECT_TIMEOUT_S = 30.0
#: Loggers of Dask quieted to errors for users (``cowlift --debug`` keeps them).
DASK_LOGGERS = ("distributed", "dask", "tornado", "bokeh")

#: Called with ``(task_index, item)`` for each result item, in the task's order.
OnItem = Callable[[int, Any], None]
#: Called with ``(task_index, exception)`` when a task could not be done at all.
OnTaskError = Callable[[int, BaseException], None]


class EngineError(CowliftError):
    """The engine could not start (bad ``--workers``, unreachable ``--scheduler``)."""


@dataclass(frozen=True)
class TaskFunction:
    """A task function built from a generator function ``items(task)``: called (on a worker)
    it returns ``list(items(task))``; :class:`SerialEngine` iterates ``items`` directly."""

    items: Callable[[dict], Iterator[Any]]

    def __call__(self, payload: bytes) -> list:
        quiet_worker()
        return list(self.items(pickle.loads(payload)))


class Engine(Protocol):
    """Runs tasks and hands their result items to the client."""

    n_workers: int

    def run(self, fn: TaskFunction, tasks: list[dict], on_item: OnItem,
            on_error: OnTaskError) -> None: ...


def quiet_worker() -> None:
    """Drake's INFO lines and Dask's worker chatter are noise in a worker; keep warnings."""
    logging.getLogger("drake").setLevel(logging.WARNING)
    for name in DASK_LOGGERS:
        logging.getLogger(name).setLevel(logging.ERROR)


class SerialEngine:
    """Every task in this process, in order, each item handed over as soon as it is made.
    An exception from ``on_item`` (Ctrl-C, a callback stopping the study) ends the call, with
    every item before it handed over; an exception escaping a task function (a bug: failing
    runs are results) propagates with its traceback (``on_error`` is for lost workers)."""

    n_workers = 1

    def run(self, fn: TaskFunction, tasks: list[dict], on_item: OnItem,
            on_error: OnTaskError) -> None:
        quiet_worker()
        for i, task in enumerate(tasks):
            for item in fn.items(task):
                on_item(i, item)


class DaskEngine:
    """Tasks submitted to a :class:`distributed.Client` (module docstring)."""

    def __init__(self, client, *, retries: int = TASK_RETRIES):
        self.client = client
        self.retries = int(retries)

    @property
    def n_workers(self) -> int:
        return len(self.client.scheduler_info().get("workers", {}))

    def run(self, fn: TaskFunction, tasks: list[dict], on_item: OnItem,
            on_error: OnTaskError) -> None:
        from distributed import as_completed

        if not tasks:
            return
        futures = [self.client.submit(fn, dumps_task(task), pure=False, retries=self.retries,
                                      key=f"cowlift-task-{i}-{os.urandom(6).hex()}")
                   for i, task in enumerate(tasks)]
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            # with_results: the results are gathered in the background as tasks finish (one
            # round trip per batch, not per task); a failed task yields its exception.
            for fut, res in as_completed(futures, with_results=True, raise_errors=False):
                i = index[fut.key]
                if fut.status == "finished":
                    fut.release()
                    for item in res:
                        on_item(i, item)
                else:  # an error: (type, exception, traceback); a cancellation: the error
                    on_error(i, res[1] if isinstance(res, tuple) else res)
        finally:
            pending = [f for f in futures if f.status == "pending"]
            if pending:
                self.client.cancel(pending)


@contextlib.contextmanager
def worker_environment() -> Iterator[None]:
    """:data:`WORKER_THREAD_ENV` in ``os.environ`` (values already set are kept) while worker
    processes are started, so that they inherit it."""
    saved = {k: os.environ.get(k) for k in WORKER_THREAD_ENV}
    for k, v in WORKER_THREAD_ENV.items():
        os.environ.setdefault(k, v)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def quiet_dask() -> None:
    """Dask's INFO/WARNING lines (cluster start, closing comms) are noise for users."""
    for name in DASK_LOGGERS:
        logging.getLogger(name).setLevel(logging.ERROR)


@contextlib.contextmanager
def open_engine(workers: int = 1, scheduler: str | None = None, *, n_tasks: int | None = None,
                dashboard: bool = False,
                connect_timeout_s: float = CONNECT_TIMEOUT_S) -> Iterator[Engine]:
    """The engine for ``workers`` / ``scheduler`` (module docstring), closed after the block.

    ``n_tasks``: a local cluster is not made larger than the number of tasks (or started at
    all for one task or none). ``dashboard``: serve the Dask dashboard of a local cluster on a
    free port (its address is logged as a warning of this module's logger, which Python prints
    on stderr); off by default.
    """
    if workers < 1:
        raise EngineError(f"--workers {workers}: expected at least 1")
    if scheduler:
        from distributed import Client

        quiet_dask()
        try:
            client = Client(scheduler, timeout=connect_timeout_s)
        except (OSError, TimeoutError, ValueError) as exc:
            raise EngineError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
        try:
            yield DaskEngine(client)
        finally:
            client.close()
        return
    n = workers if n_tasks is None else min(workers, n_tasks)
    if n <= 1:
        yield SerialEngine()
        return
    from distributed import Client, LocalCluster

    quiet_dask()
    with worker_environment():
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=":0" if dashboard else None,
                               silence_logs=logging.ERROR, host="127.0.0.1")
    if dashboard:
        logging.getLogger(__name__).warning("Dask dashboard: %s", cluster.dashboard_link)
    try:
        with Client(cluster) as client:
            yield DaskEngine(client)
    finally:
        cluster.close()


# ------------------------------------------------------------------------------- transfer
def _drake_struct_from_yaml(module: str, qualname: str, text: str):
    import importlib

    from pydrake.common.yaml import yaml_load_typed

    cls = importlib.import_module(module)
    for part in qualname.split("."):
        cls = getattr(cls, part)
    return yaml_load_typed(schema=cls, data=text)


class _TaskPickler(pickle.Pickler):
    """Pickles Drake's serializable structs (``ModelDirective``, ``MultibodyPlantConfig``, …:
    pybind classes with ``__fields__``, which have no pickle support) as their YAML."""

    def reducer_override(self, obj):
        t = type(obj)
        if t.__module__.startswith("pydrake") and hasattr(t, "__fields__"):
            from pydrake.common.yaml import yaml_dump_typed

            return _drake_struct_from_yaml, (t.__module__, t.__qualname__,
                                             yaml_dump_typed(obj))
        return NotImplemented


def dumps_task(task: dict) -> bytes:
    """``task`` pickled for a worker. A :class:`~cowlift_drake.scenario.Scenario` holds Drake
    structs (its ``directives``, its plant configuration) that have no pickle support: they are
    sent as their YAML (``yaml_dump_typed`` / ``yaml_load_typed``, lossless for the schema's
    fields). The task travels as these bytes, so the scheduler never unpickles Drake objects."""
    buf = io.BytesIO()
    _TaskPickler(buf, protocol=pickle.HIGHEST_PROTOCOL).dump(task)
    return buf.getvalue()
