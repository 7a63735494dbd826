"""The controller side against an LCM robot bridge (``cowlift run SCENARIO --hardware``, in
:mod:`cowlift_drake.cli.hardware`).

The same closed loop as the simulated run (:func:`cowlift_drake.execution.build_transport_diagram`
with ``hardware=True``: trajectory source, wrench compensation, velocity scaling, and a gate that
holds σ = 0 while the watchdog reports a fault), run in real time against whatever speaks the
protocol of :mod:`cowlift_drake.link.protocol` (``cowlift driver-sim``, or a bridge to a real
controller). Before moving it waits for the bridge's first status and FT messages and refuses to
start unless the robot is at the plan's start. Outputs are those of the simulated run (``log.csv``,
``summary.json``, plots) plus ``faults.csv`` (time, source, cause, detail of every fault).

With the gripper (:func:`run_gripper_transport`, ``cowlift run --hardware --gripper``) a
transport is three steps, in order: **grasp** at the pick (close through ``cowlift
gripper-bridge``; success = the fingers stopped on an object), **carry** (the closed loop above)
and **release** at the place (open). The robot must be at the plan's start before the grasp,
and a grasp that reports no object refuses the transport (:class:`GraspRefused`: the robot
does not move; the fingers are opened again). A carry that did not complete is not followed by a release: the part stays held.
"""

from __future__ import annotations

import time
from contextlib import closing
from dataclasses import dataclass, field

import numpy as np

from cowlift_drake.errors import CowliftError, ScenarioError
from cowlift_drake.execution import (
    Progress,
    TransportRun,
    advance_until_done,
    build_transport_diagram,
    make_simulator,
    summarize,
)
from cowlift_drake.link.config import hardware_config
from cowlift_drake.link.gripper_protocol import GraspRefused  # noqa: F401  (re-exported)
from cowlift_drake.link.protocol import BRIDGE_END, decode_ft, decode_status
from cowlift_drake.link.realtime import realtime_loop
from cowlift_drake.link.station import (
    freeze_kinematic_plant,
    get_outbox,
    get_receiver,
    get_watchdog,
    take_received,
    take_robot_state,
    wait_for_bridge,
    wait_for_motion_possible,
)
from cowlift_drake.link.watchdog import FaultEvent, StreamLost
from cowlift_drake.planning.transport import PlannedTransport
from cowlift_drake.scenario import Scenario
from cowlift_drake.station.gripper_steps import grasp_carry_release

FAULT_COLUMNS = ["t_s", "source", "cause", "detail"]


class BridgeError(CowliftError):
    """The robot bridge is absent, or the robot is not where the plan starts."""


@dataclass
class HardwareRun(TransportRun):
    """A transport run against a robot bridge: the simulated run's fields plus the fault log,
    the watchdog's counters and the command timing."""

    faults: list[FaultEvent] = field(default_factory=list)
    #: The gripper steps of :func:`run_gripper_transport`, in order: ``{"step", "wall_s",
    #: "detail"}`` (empty without the gripper).
    steps: list[dict] = field(default_factory=list)
    counters: dict = field(default_factory=dict)
    timing: dict = field(default_factory=dict)
    #: (wall, controller time) of every command publication: ``time.perf_counter`` (s) and s.
    clock: tuple[np.ndarray, np.ndarray] = (np.zeros(0), np.zeros(0))
    #: ``utime`` (µs) of the newest accepted status at every command publication.
    published_status_utime: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    #: Why the run ended: ``completed``, ``status_lost`` / ``ft_lost`` / ``robot_state_lost`` /
    #: ``e_stop`` (the robot-state channel reported an E-stop) (the watchdog gave up on
    #: a stream, see ``hardware.stream_give_up_s``), ``interrupted`` or ``duration_limit``.
    end_reason: str = ""
    end_detail: str = ""

    def controller_time(self, wall_s: float) -> float:
        """The controller time (s) at a ``time.perf_counter`` instant during the run."""
        return float(np.interp(wall_s, self.clock[0], self.clock[1]))


def _check_start(loop, context, scenario: Scenario, planned: PlannedTransport, cfg) -> None:
    """Refuse to start without data from the bridge or away from the plan's start."""
    status, ft = take_received(loop.station)
    if status is None:
        raise BridgeError(
            f"no status message on {cfg.status_channel!r} ({cfg.resolved_url()}) within "
            f"{cfg.connect_timeout_s:g} s: is the robot bridge (e.g. 'cowlift driver-sim') running?"
        )
    if ft is None:
        raise BridgeError(
            f"no FT message on {cfg.ft_channel!r} ({cfg.resolved_url()}) within "
            f"{cfg.connect_timeout_s:g} s"
        )
    n = len(planned.query.q_start)
    decoded, reason = decode_status(status, n, cfg.fanuc_j3_convention)
    if decoded is None:
        raise BridgeError(f"the bridge's first status message is malformed: {reason}")
    wrench = decode_ft(ft)
    if not np.all(np.isfinite(wrench)):
        raise BridgeError("the bridge's first FT message has non-finite values")
    q0 = planned.timed.trajectory.value(0).ravel()
    err = np.abs(decoded.q - q0)
    worst = int(np.argmax(err))
    if err[worst] > cfg.start_tolerance_rad:
        raise BridgeError(
            f"transport {planned.query.name!r}: the robot is not at the start of the plan: joint "
            f"{worst + 1} is at {decoded.q[worst]:.4f} rad, the plan starts at {q0[worst]:.4f} "
            f"rad (|Δ| = {err[worst]:.4f} > hardware.start_tolerance_rad = "
            f"{cfg.start_tolerance_rad:g}); move the robot there first"
        )
    robot_state = None
    if cfg.robot_state_channel:
        robot_state = take_robot_state(loop.station, min(cfg.connect_timeout_s, 2.0))
        if robot_state is None:
            raise BridgeError(
                f"hardware.robot_state_channel = {cfg.robot_state_channel!r}: no valid robot-state "
                f"message on it ({cfg.resolved_url()}): does the bridge publish one ('cowlift "
                "fanuc-bridge' does; 'cowlift driver-sim' does not: set "
                "hardware.robot_state_channel: \"\")?")
        if robot_state[1]["e_stop"] > 0.5:
            raise BridgeError("the robot reports an E-stop (robot-state channel): release it "
                              "and reset the controller first")
    get_watchdog(loop.station).set_initial_status(context, decoded, int(ft.timestamp), wrench,
                                                  robot_state)


def _wait_for_motion(station, cfg) -> None:
    """Wait until the robot-state channel says motion is possible (``BridgeError`` if the
    bridge ended its session instead, or after ``connect_timeout_s + fanuc.ready_timeout_s``)."""
    timeout = cfg.connect_timeout_s + cfg.fanuc.ready_timeout_s
    flags = wait_for_motion_possible(station, timeout)
    end = int(flags.get("bridge_end", 0.0)) if flags is not None else 0
    if end:
        raise BridgeError(f"the robot bridge ended its session before the first motion: "
                          f"{BRIDGE_END.get(end, end)} (robot-state channel "
                          f"{cfg.robot_state_channel!r}; the bridge's log says why)")
    if flags is None or flags["motion_possible"] < 0.5:
        seen = ("no robot-state message" if flags is None else
                ", ".join(f"{k} {v:g}" for k, v in flags.items()))
        raise BridgeError(f"the robot bridge did not report motion possible within {timeout:g} s "
                          f"(hardware.connect_timeout_s + hardware.fanuc.ready_timeout_s): "
                          f"{seen}")


def run_hardware_transport(
    scenario: Scenario,
    planned: PlannedTransport,
    mode: str,
    *,
    meshcat=None,
    progress: Progress | None = None,
    settle_s: float = 0.2,
    robot_stream=None,
) -> HardwareRun:
    """Execute one planned transport against the robot bridge, in real time.

    Runs until the trajectory is done (plus ``settle_s``) or ``simulation.duration_limit_s``,
    until a protective stop has brought the robot to rest, or until the watchdog gives up on a
    lost stream (``hardware.stream_give_up_s``; the run is then not completed,
    :attr:`HardwareRun.end_reason` says which stream); Ctrl-C stops early (the bridge keeps the
    last setpoint). Raises :class:`BridgeError` if no bridge answers or the robot is not at the
    plan's start, and ScenarioError (before building anything) for a simulation-only scenario
    (:func:`refuse_simulation_only`).

    ``progress(fraction, t_s)`` is called between the 50 ms chunks of the real-time loop
    (:func:`~cowlift_drake.execution.advance_until_done`), never inside one: keep it cheap.
    ``robot_stream``: an optional publisher of the loop's state (the lab session's LSL robot
    stream, see :func:`~cowlift_drake.execution.build_transport_diagram`).
    """

    refuse_simulation_only(scenario)
    cfg = hardware_config(scenario)
    loop = build_transport_diagram(scenario, planned, mode, meshcat=meshcat, hardware=True,
                                   robot_stream=robot_stream)
    context = loop.diagram.CreateDefaultContext()
    freeze_kinematic_plant(loop.station, context)
    simulator = make_simulator(loop.diagram, context, scenario.simulator, realtime=True)
    watchdog = get_watchdog(loop.station)
    outbox = get_outbox(loop.station)
    interrupted = False
    lost: StreamLost | None = None
    # From the first status on, nothing may pause the loop (garbage collection included).
    # The station's receive thread starts in wait_for_bridge (inheriting the loop's scheduling
    # policy) and is closed with the loop.
    with realtime_loop(cfg.realtime_priority), closing(get_receiver(loop.station).queues):
        if not wait_for_bridge(loop.station, cfg.connect_timeout_s):
            queues = get_receiver(loop.station).queues
            missing = [f"{what} on {channel!r}" for what, channel in
                       (("status", cfg.status_channel), ("FT", cfg.ft_channel))
                       if not queues.pending(channel)]
            raise BridgeError(
                f"no {' and no '.join(missing)} from the robot bridge within "
                f"hardware.connect_timeout_s = {cfg.connect_timeout_s:g} s on "
                f"{cfg.resolved_url()}; is it (e.g. 'cowlift driver-sim') running"
                + (", and the FT stream (a v4 FANUC session or cowlift ft300-bridge)?"
                   if missing == [f"FT on {cfg.ft_channel!r}"] else "?"))
        if cfg.robot_state_channel:
            # The plan's clock starts when the robot can move (not while the bridge's ready
            # hold runs: the first motion would then lag the plan by that wait).
            _wait_for_motion(loop.station, cfg)
        simulator.Initialize()
        _check_start(loop, context, scenario, planned, cfg)
        # The logger's t = 0 sample was taken by Initialize() before the first status arrived.
        loop.logger.clear(context)
        loop.logger.sample_now(context)
        if meshcat is not None:
            meshcat.StartRecording(set_visualizations_while_recording=False)
        simulator.ResetStatistics()   # real time starts now
        wall0 = time.perf_counter()
        # Commands leave from their own thread at their wall-clock instants (hardware.outbox).
        outbox.streamer.start(wall0, cfg.resolved_url())
        done_at = None
        try:
            done_at = advance_until_done(simulator, loop, context,
                                         scenario.simulation.duration_limit_s, settle_s,
                                         progress)
        except KeyboardInterrupt:
            done_at = loop.source.done_time_s(context)
            interrupted = True
        except StreamLost as exc:   # the watchdog gave up: the robot holds, the run ends
            lost = exc
        finally:
            outbox.streamer.stop()
    wall = time.perf_counter() - wall0
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
    watchdog.flush_log(context)
    if interrupted:
        watchdog.events.append(FaultEvent(context.get_time(), "controller", "interrupted",
                                          "stopped by the user; the bridge holds the last setpoint"))
    if lost is not None:
        holds = ("the robot was stopped by its controller" if lost.reason.startswith("e_stop")
                 else "the bridge holds the last setpoint")
        watchdog.events.append(FaultEvent(lost.t_s, "controller", "stopped",
                                          f"{lost.reason}: the run ends (not completed); "
                                          f"{holds}"))
    trip = loop.protective_stop.trip_report(context)
    if trip is not None:
        watchdog.events.append(FaultEvent(
            trip["t_s"], "protective_stop", trip["cause"],
            f"{trip['value']:.6g} > {trip['threshold']:.6g}; stopped from the measured state in "
            f"{trip['stop_duration_s']:.3f} s (latched)"))
        watchdog.events.sort(key=lambda e: e.t_s)
    completed = done_at is not None and lost is None
    duration = float(done_at) if completed else float(context.get_time())
    if lost is not None:
        end_reason, end_detail = lost.reason, lost.detail
    elif interrupted:
        end_reason, end_detail = "interrupted", "stopped by the user"
    elif trip is not None:
        end_reason = "protective_stop"
        end_detail = f"{trip['cause']} at t = {trip['t_s']:.3f} s (latched)"
    elif completed:
        end_reason, end_detail = "completed", ""
    else:
        end_reason = "duration_limit"
        end_detail = (f"not done within simulation.duration_limit_s = "
                      f"{scenario.simulation.duration_limit_s:g} s")
    return HardwareRun(
        mode=mode, planned=planned, log=loop.logger.table(context), completed=completed,
        duration_s=duration, wall_time_s=wall, faults=list(watchdog.events),
        counters=watchdog.counters(context), timing=outbox.streamer.jitter_ms(),
        clock=(np.asarray(outbox.streamer.wall_s), np.asarray(outbox.streamer.sim_s)),
        published_status_utime=np.asarray(outbox.status_utime, dtype=np.int64),
        end_reason=end_reason, end_detail=end_detail,
        protective_stop=trip, monitored_peak_m_s=loop.protective_stop.peak_speeds(context),
    )


def read_robot_position(scenario: Scenario, n_joints: int) -> np.ndarray:
    """Wait (``hardware.connect_timeout_s``) for one status from the robot bridge and return
    its measured joint positions (rad, model convention); :class:`BridgeError` if none."""
    from drake import lcmt_iiwa_status
    from pydrake.lcm import DrakeLcm

    cfg = hardware_config(scenario)
    lcm = DrakeLcm(cfg.resolved_url())
    got: list = []
    lcm.Subscribe(cfg.status_channel, got.append)
    deadline = time.monotonic() + cfg.connect_timeout_s
    while not got:
        if time.monotonic() > deadline:
            raise BridgeError(
                f"no status message on {cfg.status_channel!r} ({cfg.resolved_url()}) within "
                f"{cfg.connect_timeout_s:g} s: is the robot bridge (e.g. 'cowlift driver-sim') "
                "running?")
        while lcm.HandleSubscriptions(0) > 0:
            pass
        time.sleep(0.005)
    decoded, reason = decode_status(lcmt_iiwa_status.decode(got[-1]), n_joints,
                                    cfg.fanuc_j3_convention)
    if decoded is None:
        raise BridgeError(f"the bridge's status message is malformed: {reason}")
    return decoded.q


def robot_offset(scenario: Scenario, q_ref: np.ndarray) -> tuple[np.ndarray, int, float]:
    """``(q, worst, |Δ|)``: the robot's measured joints (rad, :func:`read_robot_position`),
    the joint farthest from ``q_ref`` and that distance (rad), for the start checks that
    compare it with ``hardware.start_tolerance_rad``."""
    q_ref = np.asarray(q_ref, float)
    q = read_robot_position(scenario, len(q_ref))
    err = np.abs(q - q_ref)
    worst = int(np.argmax(err))
    return q, worst, float(err[worst])


def require_robot_near(scenario: Scenario, q_ref: np.ndarray, *, what: str, ref_name: str,
                       hint: str = "") -> np.ndarray:
    """The robot's measured joints (rad, :func:`robot_offset`), or :class:`BridgeError` unless
    every joint is within ``hardware.start_tolerance_rad`` of ``q_ref``: the one start check of
    ``run --hardware`` and ``calibrate-ft --hardware``. The message is ``"<what>: joint i is at
    … rad, <ref_name> … rad (|Δ| = … > tolerance); move the robot there first<hint>"``."""
    tolerance = hardware_config(scenario).start_tolerance_rad
    q_ref = np.asarray(q_ref, float)
    q, worst, delta = robot_offset(scenario, q_ref)
    if delta > tolerance:
        raise BridgeError(
            f"{what}: joint {worst + 1} is at {q[worst]:.4f} rad, {ref_name} "
            f"{q_ref[worst]:.4f} rad (|Δ| = {delta:.4f} > hardware.start_tolerance_rad = "
            f"{tolerance:g}); move the robot there first{hint}")
    return q


def check_robot_at_start(scenario: Scenario, planned: PlannedTransport) -> None:
    """Refuse, with :class:`BridgeError`, unless the robot is within
    ``hardware.start_tolerance_rad`` of the plan's start (:func:`require_robot_near`): what the
    closed loop checks too, here before the gripper moves."""
    require_robot_near(scenario, planned.timed.trajectory.value(0).ravel(),
                       what=f"transport {planned.query.name!r}: the robot is not at the start "
                            "of the plan",
                       ref_name="the plan starts at")


def run_gripper_transport(
    scenario: Scenario,
    planned: PlannedTransport,
    mode: str,
    gripper,
    *,
    log=None,
    **kwargs,
) -> HardwareRun:
    """Grasp, carry, release (module docstring; the sequence is
    :func:`cowlift_drake.station.gripper_steps.grasp_carry_release`, which the simulated station runs
    too). ``gripper``: a
    :class:`~cowlift_drake.link.gripper.GripperLink`; ``log(text)`` gets one line per
    step; ``kwargs`` go to :func:`run_hardware_transport`. Raises :class:`GraspRefused` if the
    grasp reports no object, :class:`BridgeError` if the robot is not at the start, and
    :class:`~cowlift_drake.link.gripper_protocol.GripperError` if the gripper does not answer."""
    say = log or (lambda text: None)
    steps: list[dict] = []
    name = planned.query.name

    def step(kind: str, detail: str) -> None:
        steps.append({"step": kind, "wall_s": time.time(), "detail": detail})
        say(f"{name}: {kind}: {detail}")

    check_robot_at_start(scenario, planned)
    run = grasp_carry_release(
        gripper, lambda: run_hardware_transport(scenario, planned, mode, **kwargs), step,
        name=name, mode=mode, nominal_s=planned.duration_s)
    run.steps = steps
    return run


def summarize_hardware(run: HardwareRun, scenario: Scenario) -> dict:
    """The simulated run's summary (:func:`cowlift_drake.execution.summarize`) plus hardware
    fields: fault counts by cause, message counters and command period jitter (ms)."""

    summary = summarize(run, scenario)
    by_cause: dict[str, int] = {}
    for e in run.faults:
        key = f"{e.source}.{e.cause}"
        by_cause[key] = by_cause.get(key, 0) + 1
    summary["hardware"] = {
        "lcm_url": hardware_config(scenario).resolved_url(),
        "end_reason": run.end_reason,
        "end_detail": run.end_detail,
        "fault_events": by_cause,
        "messages": run.counters,
        "command_jitter_ms": run.timing,
        "held_s": _held_time(run),
    }
    if run.steps:
        summary["hardware"]["gripper_steps"] = run.steps
    return summary


def _held_time(run: HardwareRun) -> float:
    """Total time the watchdog held the robot (s), from the hold/resume events."""
    total, start = 0.0, None
    for e in run.faults:
        if e.cause == "hold":
            start = e.t_s
        elif e.cause == "resume" and start is not None:
            total += e.t_s - start
            start = None
    if start is not None and run.log["t_s"].size:
        total += float(run.log["t_s"][-1]) - start
    return total


def refuse_simulation_only(scenario: Scenario) -> None:
    """Refuse, before connecting to anything, a scenario that is for simulation only
    (``velocity_scaling.paper_exact_simulation_only``: the paper's law without a slew limit)."""
    if scenario.velocity_scaling.paper_exact_simulation_only:
        raise ScenarioError(
            f"{scenario.source}: velocity_scaling.paper_exact_simulation_only: true is for "
            "simulation only (σ without a slew limit can ask for more than the TCP acceleration "
            "limit); refusing to run it on hardware"
        )
