"""Suite-wide test configuration: which tests share a pytest-xdist worker.

With ``pytest -n 2 --dist loadgroup`` (the README's and CI's command) the tests are spread over
two worker processes, except the groups below, each of which runs on one worker in file order:

- ``realtime``: everything under ``tests/devices``, ``tests/link``, ``tests/calibration`` and
  ``tests/lab`` — the multi-process
  real-time tests (bridges, doubles, LCM, UDP, serial ptys, LSL discovery) run one at a time, so
  two of them never compete for the cores or see each other's multicast traffic;
- ``study``: everything under ``tests/study`` — they share the session-scoped mini study
  (``tests/study/conftest.py``), which is then computed once, not once per worker.

A test of the ``realtime`` group that fails is run again, up to :data:`REALTIME_RERUNS` times
(pytest-rerunfailures' ``flaky``; pytest reports each attempt as ``R``, names the test under
"rerun test summary info" (``-raR`` in pyproject.toml) and counts it in the summary line, "N
rerun"): on the 2-core VMs the suite runs on since session 8 a multi-process test fails now and
then because a process missed its period (4–5 of some thirty in a CI run, a different one each
time, each passing alone), not because of what it tests. A test that fails every attempt fails
the run.

The real-time tests run their loops in real time beside the other worker's CPU-bound tests, and
a real-time process whose threads are not all ``SCHED_FIFO`` (the controller's LCM receive
threads, say) would share the cores with them as an equal. So under xdist a worker runs every
test outside the ``realtime`` group at niceness :data:`BACKGROUND_NICENESS` (threads and child
processes started in the test inherit it) and the ``realtime`` tests at the niceness it started
with: the kernel then gives the real-time test's processes a core whenever they wake. Raising
niceness back needs ``CAP_SYS_NICE`` (CI runs as root); a worker without it never lowers its
priority, and the run is as it would be without this hook.
"""

import os
from pathlib import Path

import pytest

# ``planner`` and ``planned`` (the first transport of the module's own ``scenario`` fixture),
# for every module that defines ``scenario``: tests/fixtures.py.
from tests.fixtures import planned, planner  # noqa: F401

TESTS = Path(__file__).resolve().parent
GROUPS = {"devices": "realtime", "link": "realtime", "calibration": "realtime",
          "lab": "realtime", "study": "study"}
#: The niceness of an xdist worker's tests outside the ``realtime`` group (module docstring).
BACKGROUND_NICENESS = 19
#: How many times a failed ``realtime`` test is run again (module docstring; ``COWLIFT_TEST_RERUNS``
#: to change, e.g. 0 to see every failure).
REALTIME_RERUNS = int(os.environ.get("COWLIFT_TEST_RERUNS", "2"))


def pytest_collection_modifyitems(config, items):
    for item in items:
        try:
            top = Path(str(item.fspath)).resolve().relative_to(TESTS).parts[0]
        except ValueError:
            continue
        group = GROUPS.get(top)
        if group is not None:
            item.add_marker(pytest.mark.xdist_group(group))
        if group == "realtime":
            item.add_marker(pytest.mark.flaky(reruns=REALTIME_RERUNS, reruns_delay=1))


def _group(item) -> str | None:
    marker = item.get_closest_marker("xdist_group")
    return marker.args[0] if marker is not None and marker.args else None


def _set_niceness(value: int) -> None:
    """Every thread of this process at niceness ``value`` (Linux: niceness is per thread)."""
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        tids = [0]
    for tid in tids:
        try:
            os.setpriority(os.PRIO_PROCESS, tid, value)
        except ProcessLookupError:   # the thread has ended
            pass
        except PermissionError:      # not allowed after all: leave the rest as they are
            return


def _can_restore_niceness() -> bool:
    """Whether this process may lower its niceness again (``CAP_SYS_NICE``): tried, one step."""
    start = os.getpriority(os.PRIO_PROCESS, 0)
    if start >= BACKGROUND_NICENESS:
        return False
    try:
        os.setpriority(os.PRIO_PROCESS, 0, start + 1)
        os.setpriority(os.PRIO_PROCESS, 0, start)
    except PermissionError:
        return False
    return True


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    config = item.config
    if not hasattr(config, "workerinput"):   # not an xdist worker: sequential, leave it
        return
    if not hasattr(config, "_cowlift_niceness"):
        config._cowlift_niceness = (os.getpriority(os.PRIO_PROCESS, 0)
                                    if hasattr(os, "setpriority") and _can_restore_niceness()
                                    else None)
        config._cowlift_niceness_now = config._cowlift_niceness
    start = config._cowlift_niceness
    if start is None:
        return
    wanted = start if _group(item) == "realtime" else max(start, BACKGROUND_NICENESS)
    if wanted != config._cowlift_niceness_now:   # only when the group changes
        _set_niceness(wanted)
        config._cowlift_niceness_now = wanted
