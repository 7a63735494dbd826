"""``cowlift calibrate-ft SCENARIO --hardware``: the static-pose calibration run through the
robot bridge, on the controller side of ``cowlift run --hardware``.

The poses (:func:`~cowlift_drake.calibration.procedure.plan_poses`: planned, collision-checked, each
move timed by TOPP-RA within
:data:`~cowlift_drake.calibration.defaults.HARDWARE_JOINT_SPEED_FRACTION` of the joint speed
limits, so that the bridges, which execute at most 85 % of them, execute the plan, and
:data:`~cowlift_drake.calibration.defaults.HARDWARE_TCP_SPEED_FRACTION` of the nominal TCP
speed, so that a late stream played back 10 % faster stays below the protective stop's
overspeed threshold) become
**one** trajectory (:func:`~cowlift_drake.calibration.procedure.calibration_trajectory`: the moves'
own timing, a rest of ``settle_s + sample_s`` at each pose), preceded, if the robot is not
exactly at the base, by a timed approach move from its measured position
(:func:`~cowlift_drake.calibration.procedure.add_approach`: the first command is where the robot
is). That trajectory is executed as a ``dmp`` transport by
:func:`~cowlift_drake.link.run.run_hardware_transport`: the same hardware station,
watchdog, σ gate (a hold brings σ to 0 jerk-limited: the motion pauses and resumes along the
plan, it never jumps), protective stop and command release as ``cowlift run --hardware``.
Before anything moves the robot must be within ``hardware.start_tolerance_rad`` of the base
(:func:`require_robot_at`, :class:`~cowlift_drake.link.run.BridgeError` otherwise).

While it runs, every FT message on ``hardware.ft_channel`` (``cowlift ft300-bridge``, or the
simulated robot bridge's sensor) is also taken by a listener of its own
(:class:`BridgeListener`, arrival time on ``time.perf_counter``), and so is every status (its
measured joint speeds). Pose k's readings are those that arrived while the trajectory's
nominal time ``s`` was in ``[r_k + settle_s, r_k + settle_s + sample_s]`` (``r_k`` the start
of its rest; the run's wall/controller clock maps arrivals to controller time), so a hold
during a rest only lengthens it. ``R_WS`` comes from the mean measured joints of the window
through the model.

Refused, with nothing written (:class:`CalibrationRunError`): a run that did not complete
(a lost stream, Ctrl-C, the duration limit), a protective stop, a watchdog fault of
:data:`DATA_FAULTS` inside a sampling window (non-finite or saturated readings, a malformed or
implausible status, the robot's flags), or a window with fewer than half the expected
readings (a stream gap). Holds and stale streams outside the windows are counted
(``holds``) and reported: the motion paused and resumed along the plan.

``executed_peak_ratio``: the largest measured ``|q̇_i| / v_max,i`` over the bridge's status
messages, printed beside the plan's ``peak_joint_speed_ratio``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cowlift_drake.calibration.defaults import (
    HARDWARE_JOINT_SPEED_FRACTION,
    HARDWARE_TCP_SPEED_FRACTION,
)
from cowlift_drake.calibration.procedure import (
    PosePlan,
    StaticRecord,
    add_approach,
    as_planned_transport,
    calibration_trajectory,
)
from cowlift_drake.errors import CowliftError
from cowlift_drake.link.config import hardware_config
from cowlift_drake.link.protocol import decode_ft, decode_status
from cowlift_drake.link.run import (
    HardwareRun,
    require_robot_near,
    run_hardware_transport,
)
from cowlift_drake.link.streams import message_queues
from cowlift_drake.link.watchdog import CAUSE_NAMES, FaultEvent
from cowlift_drake.planning.transport import TransportPlanner
from cowlift_drake.scenario import Scenario
from cowlift_drake.station.ports import FT_SENSOR_FRAME, station_frame

#: Fault causes of the watchdog that make a sampling window's readings untrustworthy: every
#: cause but a stream's staleness (a gap: fewer readings, counted) — non-finite or saturated
#: readings, malformed or implausible status, a lost stream, the robot's own flags.
DATA_FAULTS = frozenset(cause for _, cause in CAUSE_NAMES.values() if cause != "stale")


class CalibrationRunError(CowliftError):
    """The hardware calibration run cannot be trusted (it is refused, nothing is written)."""


class BridgeListener:
    """Every ``lcmt_force_torque`` on ``ft_channel`` and ``lcmt_iiwa_status`` on
    ``status_channel`` of ``cfg``'s URL, kept as bytes with their arrival time
    (``time.perf_counter``) by a receiver of its own
    (:func:`~cowlift_drake.link.streams.message_queues`: with a ``udpm://`` URL a socket
    and a thread that hold the GIL for microseconds per packet — a thread blocking in
    ``DrakeLcm.HandleSubscriptions`` would hold it, and starve the real-time loop, for as long
    as it waits); decoded after the run: :meth:`ft` = list of ``(arrival_s, wrench [τ; f])``,
    :meth:`speeds` = the measured joint velocities (rad/s, model convention) of every valid
    status."""

    def __init__(self, cfg, n_joints: int):
        from pydrake.lcm import DrakeLcm

        self._cfg, self._n = cfg, n_joints
        self._queues = message_queues(DrakeLcm(cfg.resolved_url()),
                                      [cfg.ft_channel, cfg.status_channel])
        self._ft: tuple = ()
        self._status: tuple = ()

    def __enter__(self) -> BridgeListener:
        self._queues.start()
        return self

    def __exit__(self, *exc) -> None:
        self._queues.poll()
        self._ft = self._queues.drain(self._cfg.ft_channel)
        self._status = self._queues.drain(self._cfg.status_channel)
        self._queues.close()

    def ft(self) -> list[tuple[float, np.ndarray]]:
        from drake import lcmt_force_torque

        out = []
        for arrival, data in self._ft:
            try:
                out.append((arrival, decode_ft(lcmt_force_torque.decode(data))))
            except Exception:   # undecodable: the watchdog reports it
                continue
        return out

    def speeds(self) -> np.ndarray:
        from drake import lcmt_iiwa_status

        out = []
        for _, data in self._status:
            try:
                decoded, _ = decode_status(lcmt_iiwa_status.decode(data), self._n,
                                           self._cfg.fanuc_j3_convention)
            except Exception:
                continue
            if decoded is not None:
                out.append(decoded.v)
        return np.asarray(out, float).reshape(-1, self._n)


@dataclass
class HardwareRecord:
    """A hardware calibration run: the static readings and what the run did."""

    record: StaticRecord
    run: HardwareRun
    plan_peak_ratio: float
    executed_peak_ratio: float
    motion_s: float
    holds: int = 0
    windows_s: list[tuple[float, float]] = field(default_factory=list)


def window_times(t: np.ndarray, s: np.ndarray, a: float, b: float) -> tuple[float, float]:
    """Controller times (s) at which the nominal time s first reaches ``a`` and last is ≤ ``b``."""
    inside = np.flatnonzero((s >= a - 1e-9) & (s <= b + 1e-9))
    if inside.size == 0:
        raise CalibrationRunError(f"the run never rested in [{a:.3f}, {b:.3f}] s of the plan")
    return float(t[inside[0]]), float(t[inside[-1]])


def window_faults(faults: list[FaultEvent], t0: float, t1: float) -> list[str]:
    """The fault events of :data:`DATA_FAULTS` in [t0, t1] (controller time, s), as text."""
    return [f"{e.source} {e.cause} at t = {e.t_s:.3f} s: {e.detail}"
            for e in sorted(faults, key=lambda e: e.t_s)
            if t0 <= e.t_s <= t1 and e.cause in DATA_FAULTS]


def require_robot_at(scenario: Scenario, base: np.ndarray) -> np.ndarray:
    """The robot's measured joints (rad, one status from the bridge), or
    :class:`~cowlift_drake.link.run.BridgeError` unless every joint is within
    ``hardware.start_tolerance_rad`` of ``base`` (the first pose), as ``cowlift run
    --hardware`` refuses a robot away from the plan's start."""
    return require_robot_near(
        scenario, base, what="calibrate-ft: the robot is not at the first pose (the base)",
        ref_name="the base is", hint=" (or give --base-deg)")


def record_hardware(scenario: Scenario, planner: TransportPlanner, plan: PosePlan, *,
                    settle_s: float = 0.6, sample_s: float = 1.0,
                    joint_speed_fraction: float = HARDWARE_JOINT_SPEED_FRACTION,
                    tcp_speed_fraction: float = HARDWARE_TCP_SPEED_FRACTION,
                    log=None) -> HardwareRecord:
    """Run the calibration poses on the robot behind the bridge and average the readings at
    rest (module docstring). ``plan`` should be timed with ``joint_speed_fraction`` and
    ``tcp_speed_fraction`` (:func:`~cowlift_drake.calibration.procedure.plan_poses`), as the approach
    move is; ``log(text)`` gets progress lines. Raises :class:`BridgeError` (no bridge, robot
    away from the base) before anything moves, :class:`CalibrationRunError` after a run that
    cannot be trusted."""
    if not (settle_s >= 0 and sample_s > 0):
        raise CowliftError(f"settle_s must be ≥ 0 and sample_s > 0, got {settle_s}, {sample_s}")
    say = log or (lambda text: None)
    cfg = hardware_config(scenario)
    n = len(plan.base)
    q_robot = require_robot_at(scenario, plan.base)
    plan = add_approach(planner, plan, q_robot, joint_speed_fraction, tcp_speed_fraction)
    v_max = planner.plant.GetVelocityUpperLimits()[:n]
    motion = calibration_trajectory(plan, settle_s + sample_s, v_max)
    planned = as_planned_transport(planner, motion)
    say(f"{len(plan.poses)} poses, {motion.duration_s:.1f} s (moves timed at up to "
        f"{100 * motion.peak_joint_speed_ratio:.0f} % of the joint speed limits)")
    with BridgeListener(cfg, n) as listener:
        run = run_hardware_transport(scenario, planned, "dmp", settle_s=0.2)
    if run.protective_stop is not None:
        trip = run.protective_stop
        where = f" of joint {trip['joint']}" if "joint" in trip else ""
        raise CalibrationRunError(
            f"calibrate-ft: protective stop ({trip['cause']}{where} at t = {trip['t_s']:.3f} s: "
            f"{trip['value']:.4g} > {trip['threshold']:.4g}); nothing written")
    if not run.completed:
        raise CalibrationRunError(
            f"calibrate-ft: the run did not complete ({run.end_reason}"
            f"{': ' + run.end_detail if run.end_detail else ''}); nothing written")
    log_t, log_s = run.log["t_s"], run.log["s_s"]
    q_log = np.column_stack([run.log[f"q{i}_rad"] for i in range(1, n + 1)])
    speeds = listener.speeds()
    executed = float(np.max(np.abs(speeds) / v_max)) if speeds.size else float("nan")
    ft = listener.ft()
    arrivals = np.array([a for a, _ in ft])
    readings = np.array([w for _, w in ft]).reshape(-1, 6)
    t_arrival = (np.interp(arrivals, run.clock[0], run.clock[1]) if arrivals.size
                 else arrivals)
    expected = sample_s / cfg.ft_period_s
    plant, ctx = planner.plant, planner.plant.CreateDefaultContext()
    sensor = station_frame(plant, FT_SENSOR_FRAME, scenario.source)
    q_all, R_all, mean, std, windows = [], [], [], [], []
    counts = []
    # One rest per pose; the last rest (back at the base) is not sampled.
    for k, rest in enumerate(motion.rest_starts[:len(plan.poses)]):
        t0, t1 = window_times(log_t, log_s, rest + settle_s, rest + settle_s + sample_s)
        faults = window_faults(run.faults, t0, t1)
        if faults:
            raise CalibrationRunError(
                f"calibrate-ft: pose {k + 1}: a watchdog fault while sampling ({faults[0]}); "
                "nothing written")
        take = (t_arrival >= t0) & (t_arrival <= t1)
        got = readings[take]
        if got.shape[0] < 0.5 * expected or not np.all(np.isfinite(got)):
            raise CalibrationRunError(
                f"calibrate-ft: pose {k + 1}: {got.shape[0]} valid FT readings in "
                f"[{t0:.3f}, {t1:.3f}] s, expected about {expected:.0f}; nothing written")
        in_log = (log_t >= t0) & (log_t <= t1)
        q = q_log[in_log].mean(axis=0) if np.any(in_log) else q_log[np.argmin(
            np.abs(log_t - t0))]
        plant.SetPositions(ctx, q)
        q_all.append(q)
        R_all.append(sensor.CalcPoseInWorld(ctx).rotation().matrix())
        mean.append(got.mean(axis=0))
        std.append(got.std(axis=0))
        counts.append(got.shape[0])
        windows.append((t0, t1))
        say(f"pose {k + 1}/{len(plan.poses)} recorded ({got.shape[0]} readings)")
    record = StaticRecord(q=np.asarray(q_all), R_WS=np.asarray(R_all), mean=np.asarray(mean),
                          std=np.asarray(std), samples=int(min(counts)),
                          applied_rpy_deg=np.asarray(cfg.ft300.mounting_rpy_deg, float))
    holds = sum(1 for e in run.faults if e.cause == "hold")
    return HardwareRecord(record=record, run=run,
                          plan_peak_ratio=motion.peak_joint_speed_ratio,
                          executed_peak_ratio=executed, motion_s=motion.duration_s,
                          holds=holds, windows_s=windows)


__all__ = ["DATA_FAULTS", "BridgeListener", "CalibrationRunError", "HardwareRecord",
           "record_hardware", "require_robot_at", "window_faults", "window_times"]

