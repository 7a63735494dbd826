"""``cowlift record-demo``: record a hand-guided teaching session from the status stream (or,
with ``--source rmi``, from FANUC RMI's joint readings: :func:`record_demo_rmi`).

The robot bridge publishes the joint status while the user guides the robot by hand (the robot in
its lead-through mode; with ``cowlift driver-sim --hand-guide`` a scripted motion). The recorder
subscribes to the status channel, converts the wire's joint convention, rejects malformed
messages, and keeps the samples between a start and a stop, which come either

- from motion detection (default): recording starts when the fastest joint exceeds
  ``start_speed_rad_s`` (keeping the ``pre_roll_s`` before, so the demo starts at rest) and stops
  once every joint has stayed below ``stop_speed_rad_s`` for ``still_s`` (the rest at the end is
  kept, so the demo ends at rest); or
- on command: each line on standard input (Enter) toggles start/stop.

The result is written in the demonstration format of :mod:`cowlift_drake.dmp.demo` (``t_s`` from the
bridge's clock, one column per joint in rad), ready for ``cowlift dmp`` or a scenario's ``demo``.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass

import numpy as np
from drake import lcmt_iiwa_status
from pydrake.lcm import DrakeLcm, DrakeLcmInterface

from cowlift_drake.devices.fanuc.rmi import RmiClient, RmiError
from cowlift_drake.dmp.demo import Demo
from cowlift_drake.errors import CowliftError
from cowlift_drake.link.config import HardwareConfig
from cowlift_drake.link.protocol import decode_status, from_wire

TRIGGERS = ("motion", "enter")


class RecordingError(CowliftError):
    """Nothing (or too little) was recorded, or the status stream is absent."""


@dataclass
class RecorderParams:
    """Start/stop rules of :class:`DemoRecorder` (rad/s and s)."""

    trigger: str = "motion"
    start_speed_rad_s: float = 0.05
    stop_speed_rad_s: float = 0.01
    still_s: float = 0.5
    pre_roll_s: float = 0.3
    min_duration_s: float = 0.5

    def __post_init__(self) -> None:
        if self.trigger not in TRIGGERS:
            raise CowliftError(f"trigger {self.trigger!r}: expected one of {TRIGGERS}")
        for name in ("start_speed_rad_s", "stop_speed_rad_s", "still_s", "min_duration_s"):
            if not getattr(self, name) > 0:
                raise CowliftError(f"{name}: expected a number > 0, got {getattr(self, name)!r}")
        if self.pre_roll_s < 0:
            raise CowliftError(f"pre_roll_s: expected a number ≥ 0, got {self.pre_roll_s!r}")
        if self.stop_speed_rad_s > self.start_speed_rad_s:
            raise CowliftError("stop_speed_rad_s must not exceed start_speed_rad_s")


class DemoRecorder:
    """State machine ``waiting → recording → done`` over joint samples ``(t_s, q, v)``.

    Motion trigger: with ``speed = max_i |v_i|``, start at the first sample with
    ``speed > start_speed_rad_s`` (the samples of the preceding ``pre_roll_s`` are included);
    stop at the first sample after ``min_duration_s`` of recording at which ``speed <
    stop_speed_rad_s`` has held for ``still_s``. Enter trigger: :meth:`toggle` starts and stops.
    """

    def __init__(self, params: RecorderParams | None = None):
        self.params = params if params is not None else RecorderParams()
        self.state = "waiting"
        self._pre: deque = deque()
        self.t: list[float] = []
        self.q: list[np.ndarray] = []
        self._still_since: float | None = None
        self._toggles = 0
        self._lock = threading.Lock()

    def toggle(self) -> None:
        """Manual start/stop (thread-safe; applied at the next sample)."""
        with self._lock:
            self._toggles += 1

    def add(self, t_s: float, q: np.ndarray, v: np.ndarray) -> None:
        p = self.params
        if self.state == "done":
            return
        with self._lock:
            toggles, self._toggles = self._toggles, 0
        speed = float(np.max(np.abs(v)))
        if self.state == "waiting":
            start = toggles > 0 if p.trigger == "enter" else speed > p.start_speed_rad_s
            self._pre.append((t_s, q))
            while self._pre and t_s - self._pre[0][0] > p.pre_roll_s:
                self._pre.popleft()
            if not start:
                return
            self.state = "recording"
            for ti, qi in self._pre if p.trigger == "motion" else [(t_s, q)]:
                self.t.append(ti)
                self.q.append(qi)
            self._pre.clear()
            return
        self.t.append(t_s)
        self.q.append(q)
        if p.trigger == "enter":
            if toggles > 0:
                self.state = "done"
            return
        if speed < p.stop_speed_rad_s:
            if self._still_since is None:
                self._still_since = t_s
            if (t_s - self._still_since >= p.still_s
                    and t_s - self.t[0] >= p.min_duration_s + p.still_s):
                self.state = "done"
        else:
            self._still_since = None

    def demo(self, joint_names) -> Demo:
        if len(self.t) < 2:
            raise RecordingError(
                "nothing was recorded: "
                + ("no motion was detected" if self.params.trigger == "motion"
                   else "recording was not started")
            )
        t = np.asarray(self.t)
        return Demo(t_s=t - t[0], q=np.vstack(self.q), joint_names=tuple(joint_names))


def record_demo(
    config: HardwareConfig,
    n_joints: int,
    params: RecorderParams,
    *,
    lcm: DrakeLcmInterface | None = None,
    wait_s: float = 30.0,
    max_duration_s: float = 600.0,
    joint_names=None,
    log=None,
) -> tuple[Demo, dict]:
    """Record from the status channel until the recorder is done; return the demo and counts.

    Raises :class:`RecordingError` if no status arrives within ``wait_s`` or nothing was
    recorded. ``max_duration_s`` (wall clock) bounds the whole session.
    """
    lcm = lcm if lcm is not None else DrakeLcm(config.resolved_url())
    recorder = DemoRecorder(params)
    counts = {"received": 0, "rejected": 0, "duplicates": 0}
    last = {"utime": None}
    reasons: list[str] = []

    def on_status(data: bytes) -> None:
        try:
            msg = lcmt_iiwa_status.decode(data)
        except Exception:  # not a status message: count and ignore
            counts["rejected"] += 1
            return
        counts["received"] += 1
        if last["utime"] is not None and msg.utime <= last["utime"]:
            counts["duplicates"] += 1
            return
        decoded, reason = decode_status(msg, n_joints, config.fanuc_j3_convention)
        if decoded is None:
            counts["rejected"] += 1
            if len(reasons) < 5:
                reasons.append(reason)
            return
        last["utime"] = msg.utime
        recorder.add(msg.utime * 1e-6, decoded.q, decoded.v)

    lcm.Subscribe(config.status_channel, on_status)
    if params.trigger == "enter":
        def read_stdin() -> None:
            for _line in sys.stdin:
                recorder.toggle()
                if log:
                    log("recording toggled")
        threading.Thread(target=read_stdin, daemon=True).start()

    t0 = time.monotonic()
    state = recorder.state
    try:
        while recorder.state != "done":
            lcm.HandleSubscriptions(50)
            now = time.monotonic()
            if counts["received"] == 0 and now - t0 > wait_s:
                raise RecordingError(
                    f"no status message on {config.status_channel!r} ({config.resolved_url()}) "
                    f"within {wait_s:g} s: is the robot bridge running?"
                )
            if now - t0 > max_duration_s:
                break
            if recorder.state != state and log:
                span = recorder.t[-1] - recorder.t[0] if recorder.t else math.nan
                log(f"{recorder.state} ({len(recorder.t)} samples, {span:.2f} s)")
            state = recorder.state
    except KeyboardInterrupt:
        pass
    names = joint_names or [f"joint_{i + 1}" for i in range(n_joints)]
    demo = recorder.demo(names)
    counts["samples"] = demo.n_samples
    counts["reasons"] = reasons
    return demo, counts


#: FRC_ReadJointAngles' period (s): about 15 Hz is what a real controller answers.
RMI_PERIOD_S = 1.0 / 15.0
#: The demo's sample period after resampling (s).
RESAMPLE_PERIOD_S = 0.01


def resample_demo(demo: Demo, period_s: float) -> Demo:
    """``demo`` on a uniform grid ``t_k = k · period_s`` (s): shape-preserving piecewise cubic
    (PCHIP: no overshoot between the readings, so a rest stays a rest) through its samples."""
    from scipy.interpolate import PchipInterpolator

    t = demo.t_s - demo.t_s[0]
    grid = np.arange(0.0, t[-1] + 1e-9, period_s)
    q = PchipInterpolator(t, demo.q, axis=0)(grid)
    return Demo(t_s=grid, q=q, joint_names=demo.joint_names)


def record_demo_rmi(
    host: str,
    port: int,
    n_joints: int,
    params: RecorderParams,
    *,
    period_s: float = RMI_PERIOD_S,
    resample_s: float = RESAMPLE_PERIOD_S,
    timeout_s: float = 2.0,
    max_duration_s: float = 600.0,
    joint_names=None,
    log=None,
) -> tuple[Demo, dict]:
    """Record a hand-guided demonstration through FANUC RMI (``cowlift record-demo --source
    rmi``): hand-guiding is impossible while ``STREAM_MOTN`` runs, so the joints are read with
    ``FRC_ReadJointAngles`` every ``period_s`` (≈ 15 Hz).

    Each reply gives J1..J6 in degrees (0.001° resolution) in RMI's convention, J3 relative to
    J2; the model's joints are ``q = from_wire(radians(J), fanuc_j3=True)`` (``q3 = J3 + J2``),
    stamped with this host's clock at the reply (s). The speed the motion trigger needs is the
    finite difference of consecutive readings. The recording (start/stop as
    :class:`DemoRecorder`) is resampled to ``resample_s`` (:func:`resample_demo`).

    Raises :class:`RecordingError` if the controller does not answer (``timeout_s`` per reply)
    or nothing was recorded; ``max_duration_s`` (wall clock) bounds the session.
    """

    if not (period_s > 0 and resample_s > 0):
        raise RecordingError("record-demo: the RMI period and the resample period must be > 0")
    recorder = DemoRecorder(params)
    counts = {"received": 0, "rejected": 0, "duplicates": 0}
    client = RmiClient(host, port, timeout_s)
    try:
        client.connect()
    except RmiError as exc:
        raise RecordingError(f"record-demo: {exc} (is the controller's RMI option running?)"
                             ) from None
    t0 = time.monotonic()
    prev: tuple[float, np.ndarray] | None = None
    state = recorder.state
    try:
        next_at = t0
        while recorder.state != "done" and time.monotonic() - t0 <= max_duration_s:
            try:
                degrees, _tag = client.read_joint_angles()
            except RmiError as exc:
                raise RecordingError(f"record-demo: {exc}") from None
            t = time.monotonic()
            counts["received"] += 1
            wire = np.radians(np.asarray(degrees[:n_joints], dtype=float))
            if not np.all(np.isfinite(wire)):
                counts["rejected"] += 1
                continue
            q = from_wire(wire, True)
            if prev is not None and t - prev[0] > 1e-6:
                recorder.add(t, q, (q - prev[1]) / (t - prev[0]))
            prev = (t, q)
            if recorder.state != state and log:
                span = recorder.t[-1] - recorder.t[0] if recorder.t else math.nan
                log(f"{recorder.state} ({len(recorder.t)} readings, {span:.2f} s)")
            state = recorder.state
            next_at += period_s
            time.sleep(max(0.0, next_at - time.monotonic()))
            next_at = max(next_at, time.monotonic() - period_s)
    except KeyboardInterrupt:
        pass
    finally:
        client.close()
    names = joint_names or [f"joint_{i + 1}" for i in range(n_joints)]
    raw = recorder.demo(names)
    demo = resample_demo(raw, resample_s)
    counts["readings"] = raw.n_samples
    counts["samples"] = demo.n_samples
    counts["reasons"] = []
    return demo, counts
