"""The mini study on a real Dask cluster: ``dask scheduler`` + two ``dask worker`` processes on
loopback, started here; one worker is killed while it holds a task. The tables are the same
bytes as the 2-worker local cluster's (``mini_a``), no run is lost and none is reported twice.
"""

import json
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from cowlift_drake.study.engine import WORKER_THREAD_ENV, EngineError, open_engine
from cowlift_drake.study.runner import run_study

from .conftest import MINI, TABLES

WALL_CLOCK = {"wall_time_s"}
START_TIMEOUT_S = 120.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(procs) -> None:
    """Workers first, then the scheduler: SIGTERM, then SIGKILL after 5 s."""
    for p in reversed(procs):
        if p.poll() is None:
            p.terminate()
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=10)


@pytest.fixture
def dask_cluster(tmp_path):
    """``(address, client, pids)``: a scheduler and two single-threaded workers without a
    nanny (a killed worker stays dead), on free loopback ports."""
    from distributed import Client

    address = f"tcp://127.0.0.1:{_free_port()}"
    env = {**os.environ, **WORKER_THREAD_ENV}
    logs = tmp_path / "dask_logs"
    logs.mkdir()
    procs = []
    try:
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port",
             address.rsplit(":", 1)[1], "--no-dashboard"],
            env=env, stdout=subprocess.DEVNULL, stderr=open(logs / "scheduler.log", "w")))
        for i in range(2):
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "dask", "worker", address, "--nthreads", "1",
                 "--no-nanny", "--host", "127.0.0.1", "--no-dashboard", "--name", f"w{i}"],
                env=env, stdout=subprocess.DEVNULL,
                stderr=open(logs / f"worker{i}.log", "w")))
        client = Client(address, timeout=START_TIMEOUT_S)
        client.wait_for_workers(2, timeout=START_TIMEOUT_S)
        pids = client.run(os.getpid)  # worker address -> process id
        assert sorted(pids.values()) == sorted(p.pid for p in procs[1:])
        yield address, client, pids
        client.close()
    finally:
        _stop(procs)


def test_mini_study_on_a_real_cluster_survives_a_killed_worker(mini_a, dask_cluster,
                                                                tmp_path):
    address, client, pids = dask_cluster
    out = tmp_path / "mini_cluster"
    reported: list[str] = []
    killed: dict = {}

    def kill_a_busy_worker(run_id: str, status: str) -> None:
        reported.append(run_id)
        if killed:
            return
        # The first results are in: kill a worker that is working on a task now.
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            busy = {w: ts for w, ts in client.processing().items() if ts and w in pids}
            if busy:
                victim, held = next(iter(busy.items()))
                os.kill(pids[victim], signal.SIGKILL)
                killed.update(worker=victim, tasks=list(held))
                return
            time.sleep(0.05)

    result = run_study(MINI, out, scheduler=address, on_result=kill_a_busy_worker)
    assert killed, "no worker was busy when the first results came in"
    # The killed worker is gone; its task was done by the other one.
    assert killed["worker"] not in client.scheduler_info()["workers"]
    assert len(client.scheduler_info()["workers"]) == 1

    out_a, _ = mini_a
    run_files = sorted(p.relative_to(out).as_posix() for p in (out / "runs").rglob("*")
                       if p.is_file())
    run_files_a = sorted(p.relative_to(out_a).as_posix() for p in (out_a / "runs").rglob("*")
                         if p.is_file())
    assert run_files == run_files_a                     # nothing lost, no stray file
    assert len(reported) == len(set(reported)) == 8      # 4 runs + 4 variability plans, once
    assert sorted(result.executed) == sorted(r for r in reported
                                             if not r.startswith("variability/"))
    assert not result.failed
    for table in TABLES:
        assert (out / table).read_bytes() == (out_a / table).read_bytes(), table
    for rec_a in sorted((out_a / "runs").rglob("*.json")):
        a = json.loads(rec_a.read_text())
        b = json.loads((out / rec_a.relative_to(out_a)).read_text())
        assert {k: v for k, v in a.items() if k not in WALL_CLOCK} == \
            {k: v for k, v in b.items() if k not in WALL_CLOCK}, rec_a.name


def test_an_unreachable_scheduler_is_a_one_line_error():
    address = f"tcp://127.0.0.1:{_free_port()}"   # nothing listens there
    with pytest.raises(EngineError, match=r"^--scheduler tcp://127\.0\.0\.1:\d+: cannot "):
        with open_engine(scheduler=address, connect_timeout_s=2.0):
            pass
