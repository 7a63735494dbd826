"""Command release: the controller computes a command, a thread of its own sends it on time.

Drake's simulator sleeps (real-time pacing) at the *start* of a step and handles publish events
at its *end*, after every update, the LCM poll and the message handling of that step. A command
published by a Drake publish event therefore leaves whenever that work happens to finish, and
on a loaded machine that varies by milliseconds from one period to the next. Here the diagram
only *hands over* the encoded command (:class:`CommandOutbox`, a periodic publish event at the
command's time), and :class:`CommandStreamer` releases it from a dedicated thread that sleeps
until the command's wall-clock instant and then only publishes, like the thinnest possible
control loop. pydrake releases the GIL while the simulator runs C++ code, so the release thread
waits at most for the end of one Python callback.

Timing (controller period T, ``hardware.command_phase`` φ): the controller updates at t_k = kT;
the command computed from that update carries ``utime`` = t_k + φT and leaves at the wall-clock
instant t_k + φT (wall origin: the simulator's real-time origin). If the diagram hands a
command over late (its update took longer than φT), it leaves at once: it is never dropped,
repeated or reordered. If the thread fails, the next hand-over raises: the run stops with the
error, and the bridge, receiving nothing more, holds. Without :meth:`CommandStreamer.start` (a
diagram simulated as fast as possible, e.g. in tests over ``memq://``) each command is
published at hand-over.
"""

from __future__ import annotations

import queue
import threading
import time

import numpy as np
from drake import lcmt_iiwa_command
from pydrake.common.value import Value
from pydrake.lcm import DrakeLcm, DrakeLcmInterface
from pydrake.systems.framework import Context, EventStatus, LeafSystem

__all__ = ["CommandOutbox", "CommandStreamer"]


class CommandStreamer:
    """Publishes encoded commands on ``channel`` at their wall-clock instants (module docstring).

    Records, per command, the wall time of its publication (``time.perf_counter``,
    CLOCK_MONOTONIC, comparable across processes) in :attr:`wall_s` and its controller time in
    :attr:`sim_s`.
    """

    def __init__(self, lcm: DrakeLcmInterface, channel: str):
        self._lcm = lcm
        self._channel = channel
        self.wall_s: list[float] = []
        self.sim_s: list[float] = []
        self._queue: queue.SimpleQueue | None = None
        self._thread: threading.Thread | None = None
        self._origin_s = 0.0
        self._error: BaseException | None = None

    @property
    def running(self) -> bool:
        return self._thread is not None

    @property
    def error(self) -> BaseException | None:
        """What stopped the release thread, if it failed (``None`` otherwise)."""
        return self._error

    def start(self, wall_origin_s: float, url: str) -> None:
        """Release commands from a thread from now on: controller time t leaves at wall time
        ``wall_origin_s + t``. The thread publishes through its own ``DrakeLcm(url)`` (its own
        socket), so it never shares LCM state with the diagram's subscriptions. A thread
        inherits the scheduling policy of the one that starts it (``SCHED_FIFO`` inside
        :func:`~cowlift_drake.link.realtime.realtime_loop`)."""
        if self._thread is not None:
            raise RuntimeError("CommandStreamer.start: already started")
        self._origin_s = float(wall_origin_s)
        self._queue = queue.SimpleQueue()
        thread_lcm = DrakeLcm(url)
        self._thread = threading.Thread(target=self._run, args=(thread_lcm,),
                                        name="cowlift-command-release", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Send what is still queued, then end the thread (no-op if not started)."""
        if self._thread is None:
            return
        self._queue.put(None)
        self._thread.join()
        self._thread = None
        self._queue = None
        if self._error is not None:
            error, self._error = self._error, None
            raise RuntimeError(f"the command release thread failed: {error}") from error

    def submit(self, t_s: float, data: bytes) -> None:
        """Hand over the command for controller time ``t_s`` (encoded message bytes)."""
        if self._thread is None:
            self._lcm.Publish(self._channel, data)
            self.wall_s.append(time.perf_counter())
            self.sim_s.append(t_s)
        elif self._error is not None:   # nothing would leave: stop the loop rather than queue
            raise RuntimeError(f"the command release thread failed: {self._error}")
        else:
            self._queue.put((t_s, data))

    def _run(self, lcm: DrakeLcm) -> None:
        try:
            while True:
                item = self._queue.get()
                if item is None:
                    return
                t_s, data = item
                remaining = self._origin_s + t_s - time.perf_counter()
                if remaining > 0:
                    time.sleep(remaining)
                lcm.Publish(self._channel, data)
                self.wall_s.append(time.perf_counter())
                self.sim_s.append(t_s)
        except BaseException as exc:   # reported by stop(); the diagram's watchdogs stay in charge
            self._error = exc

    def jitter_ms(self, skip: int = 5) -> dict:
        """Statistics of |Δt_wall − Δt_controller| between successive publications (ms)."""
        wall = np.diff(np.asarray(self.wall_s[skip:]))
        sim = np.diff(np.asarray(self.sim_s[skip:]))
        if wall.size == 0:
            return {"n": 0}
        dev = np.abs(wall - sim) * 1e3
        return {"n": int(dev.size), "p50": float(np.percentile(dev, 50)),
                "p99": float(np.percentile(dev, 99)), "max": float(np.max(dev)),
                "period_mean_ms": float(np.mean(wall) * 1e3)}


class CommandOutbox(LeafSystem):
    """Hands each command to a :class:`CommandStreamer` at the command's time.

    A periodic publish event (``period_s``, ``offset_s``) encodes the ``message`` input
    (``lcmt_iiwa_command``; its ``utime`` is the event's time) and submits it. It also records
    the ``status_utime`` input (the newest status the watchdog had accepted, µs) in
    :attr:`status_utime`, one per command, for latency measurements.

    .. pydrake_system::

        name: CommandOutbox
        input_ports:
        - message
        - status_utime
        output_ports: []

    Ports: inputs ``message`` (abstract), ``status_utime`` (1). Attribute :attr:`streamer`.
    """

    def __init__(self, streamer: CommandStreamer, period_s: float, offset_s: float):
        super().__init__()
        self.streamer = streamer
        self.status_utime: list[int] = []
        self._message = self.DeclareAbstractInputPort("message", Value(lcmt_iiwa_command()))
        self._utime = self.DeclareVectorInputPort("status_utime", 1)
        self.DeclarePeriodicPublishEvent(period_s, offset_s, self._hand_over)

    def _hand_over(self, context: Context) -> EventStatus:
        data = self._message.Eval(context).encode()
        self.status_utime.append(int(self._utime.Eval(context)[0]))
        self.streamer.submit(context.get_time(), data)
        return EventStatus.Succeeded()
