"""Conditions for the real-time control loops: no garbage-collector pauses, a short GIL switch
interval, optional priority.

- Python's cyclic garbage collector stops the process while it scans the heap; in a process
  holding a Drake diagram and a planner that takes tens of milliseconds, enough for the
  watchdog to see stale data. :func:`realtime_loop` collects once, freezes the surviving objects
  (``gc.freeze``: never scanned again) and disables the collector for the loop (reference
  counting still frees almost everything), then restores it.
- Python's GIL switch interval drops from 5 ms to :data:`GIL_SWITCH_INTERVAL_S` (0.1 ms), so
  the thread that releases the commands on time (:mod:`~cowlift_drake.link.outbox`) waits at
  most that long for a main thread running Python code.
- On a dedicated control PC the controller and the bridge should also run at a real-time
  priority, so that other processes cannot delay a command; ``hardware.realtime_priority`` (0 =
  off) asks for Linux ``SCHED_FIFO``. It needs ``CAP_SYS_NICE`` (or root); if refused, the loop
  runs at normal priority and a warning says so. The loops sleep between ticks (Drake's
  real-time pacing), so a real-time priority does not take a core away from others.
"""

from __future__ import annotations

import gc
import logging
import os
import sys
from contextlib import contextmanager

LOGGER = logging.getLogger("cowlift_drake.hardware")

#: Python's GIL switch interval inside a real-time loop (s; CPython's default is 5 ms): a thread
#: that wakes up to release a command waits at most this long for a busy main thread.
GIL_SWITCH_INTERVAL_S = 1.0e-4


@contextmanager
def realtime_priority(priority: int):
    """Run the body with ``SCHED_FIFO`` at ``priority`` (1–99) if ``priority > 0``; restore the
    previous policy afterwards. Yields whether the real-time policy is in effect."""
    if priority <= 0 or not hasattr(os, "sched_setscheduler"):
        yield False
        return
    # Every thread of the process (LCM's receive thread too), not only the calling one.
    threads = _threads()
    saved = {}
    try:
        for tid in threads:
            saved[tid] = (os.sched_getscheduler(tid), os.sched_getparam(tid))
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(int(priority)))
    except (PermissionError, OSError) as exc:
        _restore(saved)
        LOGGER.warning("real-time priority %d refused (%s); running at normal priority",
                       priority, exc)
        yield False
        return
    try:
        yield True
    finally:
        _restore(saved)


def _threads() -> list[int]:
    try:
        return sorted(int(t) for t in os.listdir("/proc/self/task"))
    except OSError:
        return [0]


def _restore(saved: dict) -> None:
    for tid, (policy, param) in saved.items():
        try:
            os.sched_setscheduler(tid, policy, param)
        except OSError:   # the thread has ended
            pass


@contextmanager
def realtime_loop(priority: int = 0):
    """No garbage-collector pauses (and ``SCHED_FIFO`` at ``priority`` if > 0) for the body."""
    was_enabled = gc.isenabled()
    switch_interval = sys.getswitchinterval()
    gc.collect()
    gc.freeze()
    gc.disable()
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
    try:
        with realtime_priority(priority) as realtime:
            yield realtime
    finally:
        sys.setswitchinterval(switch_interval)
        gc.unfreeze()
        if was_enabled:
            gc.enable()
