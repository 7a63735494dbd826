"""The robot bridges' command checks and jitter buffer, as a plain core (no Drake system).

:class:`CommandGateCore` is what :class:`~cowlift_drake.devices.driver_sim.DriverCommandGate`
(the LeafSystem of ``cowlift driver-sim``) and ``cowlift fanuc-bridge`` both step: it accepts or
rejects each ``lcmt_iiwa_command`` (:meth:`CommandGateCore.receive`) and moves the executed
setpoint along the accepted commands on a regulated playback clock
(:meth:`CommandGateCore.play`). The equations are in the LeafSystem's docstring (checks:
joint count, finite values, joint limits with margin, implied joint speed over the controller's
``utime`` step, TCP speed; execution: ``c ← min(c + r Δt, u_newest)``, ``r = 1 + clamp(G (f −
B), ±0.1)``, linear interpolation at c, step clamp at ``m · v_max Δt``).

The state is one float vector ``x`` (the LeafSystem keeps it as its discrete state, the FANUC
bridge as a numpy array): ``u`` (K command times, s of controller time), ``q`` (K·n), the
setpoint (n), then ``[c, utime_seen, received, accepted, rejected, active, head]``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable

import numpy as np
from drake import lcmt_iiwa_command

from cowlift_drake.link.config import HardwareConfig
from cowlift_drake.link.protocol import decode_command
from cowlift_drake.link.watchdog import FaultEvent

LOGGER = logging.getLogger("cowlift_drake.hardware.driver")


class CommandGateCore:
    """Command checks and jitter-buffered execution (module docstring), stepped by its owner.

    ``tcp`` (optional): ``p(q)`` (m) of the TCP for the TCP speed checks; ``source``: the name
    the fault events carry (``"driver"``).
    """

    #: A command this much older than the last accepted one means the controller restarted.
    RESTART_S = 0.5
    #: Gain of the playback-clock regulation (1/s): a fill error of 10 ms changes r by 2 %.
    GAIN = 2.0
    #: Largest relative deviation of the playback rate from real time.
    MAX_RATE_DEVIATION = 0.1
    #: How much command history is kept beyond the buffer (s): the longest lag after which the
    #: robot still continues along the commanded path.
    HISTORY_S = 2.0
    #: The setpoint's speed is clamped to this fraction of the checked limits (joint and TCP):
    #: room for the servo's overshoot when the commanded speed steps (about 15 % with the
    #: simulated driver's gains, e.g. when a hold ends).
    EXECUTION_SPEED_MARGIN = 0.85

    def __init__(self, n: int, lower: np.ndarray, upper: np.ndarray, v_max: np.ndarray,
                 command_period_s: float, config: HardwareConfig,
                 tcp: Callable[[np.ndarray], np.ndarray] | None = None,
                 tcp_speed_cap_m_s: float = math.inf, source: str = "driver"):
        self._n = n
        self._tcp = tcp
        self._tcp_cap = float(tcp_speed_cap_m_s)
        self._lower = np.asarray(lower, float) + config.driver_position_margin_rad
        self._upper = np.asarray(upper, float) - config.driver_position_margin_rad
        self._v_max = np.asarray(v_max, float) * config.driver_speed_limit_fraction
        self._period = float(command_period_s)
        self._buffer = float(config.driver_buffer_s)
        self._fanuc = config.fanuc_j3_convention
        self._source = source
        self.events: list[FaultEvent] = []
        self._last_kind: tuple | None = None
        self._last_logged = -math.inf
        self._repeats = 0
        self.max_speed_ratio = 0.0
        # Commands kept (a ring buffer): the buffer plus the history, plus three.
        self.K = K = math.ceil((self._buffer + self.HISTORY_S) / self._period) + 3
        self._u, self._qb = slice(0, K), slice(K, K + K * n)
        self.sp = slice(K + K * n, K + K * n + n)
        self.tail = K + K * n + n

    @property
    def size(self) -> int:
        """Length of the state vector."""
        return self.tail + 7

    def initial(self, q0: np.ndarray) -> np.ndarray:
        """The state at rest at ``q0`` with nothing received."""
        x = np.zeros(self.size)
        x[self._qb] = np.tile(np.asarray(q0, float), self.K)
        x[self.sp] = q0
        x[self.tail + 1] = -1.0
        x[self.tail + 6] = self.K - 1
        return x

    def counts(self, x: np.ndarray) -> dict:
        d = self.tail
        return {"received": int(x[d + 2]), "accepted": int(x[d + 3]), "rejected": int(x[d + 4]),
                "max_speed_ratio": self.max_speed_ratio}

    def active(self, x: np.ndarray) -> bool:
        """True while a command stream is being executed (False before the first command and
        after the stream was declared lost)."""
        return bool(x[self.tail + 5])

    def utime_seen(self, x: np.ndarray) -> int:
        """``utime`` of the last command received (−1: none)."""
        return int(x[self.tail + 1])

    def check(self, q: np.ndarray, q_prev: np.ndarray, dt_s: float) -> str:
        """The reason ``q`` must be rejected (model convention, rad), or ``""``."""
        for i in range(self._n):
            if not (self._lower[i] <= q[i] <= self._upper[i]):
                return (f"joint {i + 1} command {q[i]:.4f} rad is beyond its limits "
                        f"[{self._lower[i]:.4f}, {self._upper[i]:.4f}] rad")
        speed = np.abs(q - q_prev) / dt_s
        ratio = speed / self._v_max
        worst = int(np.argmax(ratio))
        if ratio[worst] > 1.0 + 1e-9:
            return (f"joint {worst + 1} would move at {speed[worst]:.3f} rad/s, above its limit "
                    f"{self._v_max[worst]:.3f} rad/s (step {q[worst] - q_prev[worst]:+.4f} rad "
                    f"in {dt_s * 1e3:.1f} ms)")
        if self._tcp is not None and math.isfinite(self._tcp_cap):
            v_tcp = float(np.linalg.norm(self._tcp(q) - self._tcp(q_prev))) / dt_s
            if v_tcp > self._tcp_cap + 1e-9:
                return (f"the TCP would move at {v_tcp:.3f} m/s, above the cap "
                        f"{self._tcp_cap:.3f} m/s (step in {dt_s * 1e3:.1f} ms)")
        self.max_speed_ratio = max(self.max_speed_ratio, float(ratio[worst]))
        return ""

    def entry(self, x: np.ndarray, i: int) -> np.ndarray:
        n = self._n
        return x[self.K + i * n: self.K + (i + 1) * n]

    def _interpolate(self, x: np.ndarray, head: int, c: float) -> np.ndarray | None:
        """The commands interpolated at playback time c (walking back from the newest), or
        ``None`` if c is older than everything kept."""
        K = self.K
        i = head
        if c >= x[i]:
            return self.entry(x, i)
        for _ in range(K - 1):
            j = i - 1 if i > 0 else K - 1
            if x[j] <= c:
                w = (c - x[j]) / (x[i] - x[j]) if x[i] > x[j] else 1.0
                qj = self.entry(x, j)
                return qj + w * (self.entry(x, i) - qj)
            i = j
        return None

    def report(self, t: float, cause: str, detail: str) -> None:
        """Log a fault; repeats of the same kind within a second are counted, not logged."""
        kind = (cause, detail.split(" ")[0] + detail.split(" ")[-1])
        if self._last_kind == kind and t - self._last_logged < 1.0:
            self._repeats += 1
            return
        if self._repeats:
            detail = f"{detail} ({self._repeats} similar before, not logged)"
        self._last_kind, self._last_logged, self._repeats = kind, t, 0
        self.events.append(FaultEvent(t, self._source, cause, detail))
        LOGGER.warning("t = %.3f s: %s %s: %s", t, self._source, cause.replace("_", " "), detail)

    def receive(self, msg: lcmt_iiwa_command, x: np.ndarray, t: float) -> bool:
        """Check one command and, if it is accepted, add it to the buffer. True if accepted."""
        n, d, K = self._n, self.tail, self.K
        x[d + 1] = msg.utime
        x[d + 2] += 1
        u_new = msg.utime * 1e-6
        head = int(x[d + 6])
        u_last = x[head]
        q, reason = decode_command(msg, n, self._fanuc)
        restart = not x[d + 5] or u_new < u_last - self.RESTART_S
        if q is not None and not restart and u_new <= u_last:
            reason = (f"command utime {msg.utime} µs is not newer than the last accepted "
                      f"one ({round(u_last * 1e6)} µs): out of order")
        elif q is not None:
            dt = self._period if restart else u_new - u_last
            reason = self.check(q, x[self.sp] if restart else self.entry(x, head), dt)
        if reason:
            x[d + 4] += 1
            self.report(t, "rejected_command", reason)
            return False
        x[d + 3] += 1
        if restart:
            # (Re)start: the buffer holds the current setpoint up to this command.
            x[self._u] = u_new - self._period * np.arange(K - 1, -1, -1)
            x[self._qb] = np.tile(x[self.sp], K)
            self.entry(x, K - 1)[:] = q
            x[d + 6] = K - 1
            x[d] = u_new - self._buffer
            x[d + 5] = 1.0
        else:
            head = head + 1 if head < K - 1 else 0
            x[head] = u_new
            self.entry(x, head)[:] = q
            x[d + 6] = head
        return True

    def play(self, x: np.ndarray, t: float, dt: float) -> None:
        """Advance the playback clock by ``dt`` (s) of this side's time and move the setpoint
        (``x[sp]``) toward the commands interpolated there (no-op while inactive)."""
        d = self.tail
        if not x[d + 5]:
            return
        head = int(x[d + 6])
        newest = x[head]
        fill = newest - x[d]
        dev = min(max(self.GAIN * (fill - self._buffer), -self.MAX_RATE_DEVIATION),
                  self.MAX_RATE_DEVIATION)
        c = min(x[d] + (1.0 + dev) * dt, newest)
        target = self._interpolate(x, head, c)
        if target is None:
            x[d + 5] = 0.0      # the history is exhausted: hold, restart on a reachable command
            self.report(t, "stream_lost",
                        f"the playback fell more than {self.HISTORY_S:g} s behind the command "
                        "stream; holding")
            return
        x[d] = c
        v_step = self.EXECUTION_SPEED_MARGIN * self._v_max * dt
        sp = x[self.sp]
        step = np.clip(target - sp, -v_step, v_step)
        if self._tcp is not None and math.isfinite(self._tcp_cap) and np.any(step):
            # The TCP too: scale the step so that the TCP moves at most m · cap.
            dp = float(np.linalg.norm(self._tcp(sp + step) - self._tcp(sp)))
            allowed = self.EXECUTION_SPEED_MARGIN * self._tcp_cap * dt
            if dp > allowed:
                step *= allowed / dp
        sp += step

    def skip_to_newest(self, x: np.ndarray, move_setpoint: bool = True) -> None:
        """After a hold of the robot (playback paused while commands kept arriving): move the
        playback clock to ``u_newest − buffer`` (never back) and, with ``move_setpoint``, the
        setpoint to the commands interpolated there, so the robot does not replay the held
        period with its lag. The owner moves the robot to the new setpoint at a limited speed
        (the FANUC bridge's re-sync splice); without ``move_setpoint`` :meth:`play` moves the
        setpoint there, speed-clamped. No-op while inactive."""
        d = self.tail
        if not x[d + 5]:
            return
        head = int(x[d + 6])
        c = max(x[d], x[head] - self._buffer)
        target = self._interpolate(x, head, c)
        if target is None:
            return
        x[d] = c
        if move_setpoint:
            x[self.sp] = target

    def newest_command_age_s(self, x: np.ndarray) -> float:
        """How far the playback clock trails the newest accepted command (s)."""
        return float(x[int(x[self.tail + 6])] - x[self.tail])
