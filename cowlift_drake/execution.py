"""The closed loop of a collaborative transport (``cowlift run``: :mod:`cowlift_drake.cli.run`).

:func:`build_transport_diagram` wires, for one planned transport and one mode::

    station.ft.wrench_sensor ─► WrenchCompensation ─► ForceProjectionSigmoid ─σ──────────────┐
    station.ft.pose ────────────┘  station.ft.fault ──────┘ ▲ station.tcp.velocity            │
                                                            └ path tangent ◄──┐               ▼
    station.robot.position_commanded ◄──────────── position ── ScaledTrajectorySource (s += σΔt)
    station.human.handle_spatial_force ◄── SimulatedHuman ◄── station.lip.handle_pose/velocity

Rates: the trajectory source (and with it the command) every ``simulation.controller_period_s``
(4 ms); the FT reading (the sensor model inside the simulated station, the real sensor on
hardware), compensation, sigmoid and simulated partner every 10 ms (the FT 300's 100 Hz;
``simulation.scaling_period_s`` for the sigmoid), σ held in between. Sensing is wired the same
way for both stations (the port table of :mod:`cowlift_drake.station.ports`).

Modes (the paper's four): ``dmp``, ``bitrrt`` (σ ≡ 1, nominal timing) and ``dmp_v``,
``bitrrt_v`` (σ from the partner's force). The sigmoid runs in every mode, so its σ and ρ are
logged even when they do not drive the robot. Planning happens before: only a plan that passed
the timing and collision checks (:class:`~cowlift_drake.planning.transport.PlannedTransport`) can
be executed, and execution only moves along it, slower or at nominal speed.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource

from cowlift_drake.errors import PlanningError
from cowlift_drake.modes import MODES as _MODE_TABLE
from cowlift_drake.modes import parse_mode
from cowlift_drake.outputs.run_log import RunLogger
from cowlift_drake.planning.timing import speed_limits_from_plant
from cowlift_drake.planning.transport import PlannedTransport
from cowlift_drake.scenario import Scenario
from cowlift_drake.station.gripper_steps import grasp_carry_release
from cowlift_drake.station.ports import FT_SENSOR_FRAME, HANDLE_FRAME, TCP_FRAME, station_frame
from cowlift_drake.station.simulated import (
    FtModelArg,
    MakeStation,
    get_gripper,
    get_plant,
    set_initial_configuration,
)
from cowlift_drake.station.simulated_gripper_steps import SimulatedGripperSteps
from cowlift_drake.systems.force_scaling import ForceProjectionSigmoid
from cowlift_drake.systems.frame_path import frame_position_path
from cowlift_drake.systems.partner.human import HumanParams, SimulatedHuman
from cowlift_drake.systems.protective_stop import ProtectiveStop
from cowlift_drake.systems.scaled_trajectory import ScaledTrajectorySource
from cowlift_drake.systems.sigma_gate import SigmaGate, hold_rates
from cowlift_drake.systems.wrench_compensation import WrenchCompensation

#: mode → (planner, velocity scaling on), from the one table in :mod:`cowlift_drake.modes`.
MODES: dict[str, tuple[str, bool]] = {m.name: (m.planner, m.scaled) for m in _MODE_TABLE}

#: A progress callback: ``progress(fraction, t_s)``, the nominal progress s/T in [0, 1] and the
#: (simulated or controller) time in s.
Progress = Callable[[float, float], None]

#: Exit status of ``cowlift run`` when a protective stop tripped in any transport (1: a
#: transport did not complete for another reason; 2: refused input).
EXIT_PROTECTIVE_STOP = 3

#: Simulated time (s) between two looks at whether the transport is done (``run_transport``).
ADVANCE_CHUNK_S = 0.05


@dataclass
class TransportLoop:
    """The assembled closed loop and the systems a caller may want to inspect."""

    diagram: object
    station: object
    source: ScaledTrajectorySource
    sigmoid: ForceProjectionSigmoid
    human: LeafSystem | None
    logger: RunLogger
    mode: str
    planned: PlannedTransport
    protective_stop: ProtectiveStop | None = None
    #: The robot model the loop's kinematics come from (the plan's paths, the protective stop's
    #: limits, the log's TCP, the payload): the station's plant, or with ``station.grasp:
    #: constraint`` the welded control plant (the station's plant has the free lip besides).
    model_plant: object = None


def make_protective_stop(scenario: Scenario, plant, robot, *,
                         hardware: bool = False) -> ProtectiveStop:
    """The :class:`ProtectiveStop` of ``scenario`` (``safety`` section; speeds from ``limits``;
    joint speed limits from the robot model, accelerations from ``limits`` or the timing's
    documented defaults; on hardware the tracking error allows
    ``safety.hardware_command_lag_s`` of command-to-motion lag)."""
    # The robot's own limits (not the planning fraction): what the stop may use to brake.
    limits = speed_limits_from_plant(
        plant, robot, joint_acceleration_rad_s2=scenario.limits.joint_acceleration_rad_s2)
    period = scenario.safety.monitor_period_s or scenario.simulation.scaling_period_s
    return ProtectiveStop(
        plant.num_velocities(robot), period_s=period,
        tcp_speed_m_s=scenario.limits.tcp_speed_m_s,
        tcp_speed_cap_m_s=scenario.limits.tcp_speed_cap_m_s,
        velocity_limit_rad_s=limits.joint_velocity_rad_s,
        accel_limit_rad_s2=limits.joint_acceleration_rad_s2, params=scenario.safety,
        command_lag_s=scenario.safety.hardware_command_lag_s if hardware else 0.0,
    )


def payload_in_sensor_frame(plant, sensor_frame, instance_names=("gripper", "cowl_lip")):
    """Mass (kg) and centre of mass in the sensor frame (m) of what the FT sensor carries."""
    context = plant.CreateDefaultContext()
    instances = [plant.GetModelInstanceByName(n) for n in instance_names
                 if plant.HasModelInstanceNamed(n)]
    mass = plant.CalcTotalMass(context, instances)
    p_WCm = plant.CalcCenterOfMassPositionInWorld(context, instances)
    X_WS = sensor_frame.CalcPoseInWorld(context)
    return float(mass), X_WS.inverse() @ p_WCm


def build_transport_diagram(
    scenario: Scenario,
    planned: PlannedTransport,
    mode: str,
    *,
    human: HumanParams | LeafSystem | None = None,
    meshcat=None,
    hardware: bool = False,
    protective_stop: ProtectiveStop | None = None,
    ft_model: FtModelArg = None,
    robot_stream: LeafSystem | None = None,
    gripper_faulted: bool = False,
) -> TransportLoop:
    """Assemble station + trajectory source + sensing + velocity scaling + simulated human.

    With ``hardware=True`` the station is the LCM interface (``MakeStation(..., hardware=True)``,
    same port names): the partner is a real person, so no simulated human is added. Both stations
    export the FT reading (``ft.wrench_sensor``, sampled by the sensor model inside the simulated
    station, by the real sensor on hardware) and its ``ft.fault``, wired identically here.

    ``ft_model``: the simulated station's sensor model or a fault schedule
    (:func:`~cowlift_drake.station.simulated.MakeStation`'s hook for injected sensor faults).

    ``human``: the partner's parameters (default ``scenario.human``), or any LeafSystem with the
    same ports as :class:`SimulatedHuman` (inputs ``handle_pose``, ``handle_velocity``; outputs
    ``spatial_force`` (6) and ``force`` (3)), e.g. a scripted or random force for tests
    (:class:`~cowlift_drake.systems.partner.scripted.ScriptedPartner`).

    ``protective_stop``: the monitor on the measured motion; default
    :func:`make_protective_stop` of the scenario. It is always in the loop: a caller may pass
    another instance (e.g. an instrumented subclass), never none.

    ``robot_stream``: optional, a system with the inputs of
    :class:`~cowlift_drake.systems.robot_stream.RobotStreamPublisher` (``sigma``, ``rho``,
    ``tcp_velocity``, ``progress``), wired to the σ the trajectory source receives, the
    sigmoid's ρ, the station's TCP velocity and the source's progress (the lab session's 100 Hz
    LSL robot stream). Off by default; a publish-only system changes none of the loop's numbers.

    ``station.grasp: constraint`` (simulated station): the station gets the plan's start and goal
    for the part's support and clamps (:mod:`cowlift_drake.station.grasp`) and the wrench
    compensation the welded model's payload; ``gripper_faulted`` makes its simulated 2F-140
    report a fault (tests). The gripper steps are :func:`run_transport`'s.
    """
    planner, scaled = parse_mode(mode)
    if planned.planner != planner:
        raise PlanningError(
            f"mode {mode!r} executes a {planner} plan, but the plan came from {planned.planner!r}"
        )
    if not planned.collision.collision_free:
        raise PlanningError(
            f"transport {planned.query.name!r}: the plan collides with the scene; refusing to "
            "execute it"
        )
    traj = planned.timed.trajectory
    sim = scenario.simulation
    builder = DiagramBuilder()
    grasp_steps = not hardware and scenario.station.grasp == "constraint"
    station_kwargs = {}
    if grasp_steps:   # the part waits on the table at the pick, the fixture at the place
        station_kwargs["pick_place_q"] = (traj.value(traj.start_time()).ravel(),
                                          traj.value(traj.end_time()).ravel())
        if gripper_faulted:
            station_kwargs["gripper_faulted"] = True
    station = builder.AddNamedSystem(
        "station", MakeStation(scenario, hardware=hardware, meshcat=meshcat, ft_model=ft_model,
                               **station_kwargs)
    )
    plant = get_plant(station)
    if grasp_steps:
        # The lip is a free body in the station's plant: the kinematics of the plan (paths, the
        # protective stop's limits, the log's TCP, the payload) are the welded model's.
        plant = get_gripper(station).attachment.control_plant
    robot = plant.GetModelInstanceByName(scenario.robot_model_instance)
    tcp_frame, handle_frame, sensor_frame = (station_frame(plant, f, scenario.source) for f in
                                             (TCP_FRAME, HANDLE_FRAME, FT_SENSOR_FRAME))
    tcp_path = frame_position_path(plant, tcp_frame, traj, model_instance=robot)
    handle_path = frame_position_path(plant, handle_frame, traj, model_instance=robot)

    source = builder.AddNamedSystem("trajectory_source", ScaledTrajectorySource(
        traj, period_s=sim.controller_period_s, sigma_max=scenario.velocity_scaling.sigma_max,
        tcp_path=tcp_path,
    ))
    if protective_stop is None:
        protective_stop = make_protective_stop(scenario, plant, robot, hardware=hardware)
    stop = builder.AddNamedSystem("protective_stop", protective_stop)
    builder.Connect(source.GetOutputPort("position"), stop.GetInputPort("position_desired"))
    builder.Connect(station.GetOutputPort("robot.position_measured"),
                    stop.GetInputPort("position_measured"))
    builder.Connect(station.GetOutputPort("robot.velocity_estimated"),
                    stop.GetInputPort("velocity_measured"))
    builder.Connect(station.GetOutputPort("tcp.velocity"), stop.GetInputPort("tcp_velocity"))
    builder.Connect(stop.GetOutputPort("position"),
                    station.GetInputPort("robot.position_commanded"))

    # The protective stop waits while the measurements are not current (simulated: 0 unless a
    # fault schedule says otherwise).
    builder.Connect(station.GetOutputPort("watchdog.fault"),
                    stop.GetInputPort("measurement_fault"))
    ft_reading = station.GetOutputPort("ft.wrench_sensor")
    ft_fault = station.GetOutputPort("ft.fault")
    mass, p_SCm = payload_in_sensor_frame(plant, sensor_frame)
    measured = scenario.wrench_compensation   # measured payload (calibrate-ft), if given
    if measured.payload_mass_kg is not None:
        mass = float(measured.payload_mass_kg)
    if measured.payload_com_m is not None:
        p_SCm = np.asarray(measured.payload_com_m, dtype=float)
    comp = builder.AddNamedSystem("wrench_compensation", WrenchCompensation(
        payload_mass_kg=mass, p_SCm_S=p_SCm, bias=scenario.wrench_compensation.bias,
        support_force_W_N=scenario.wrench_compensation.support_force_W_N,
    ))
    builder.Connect(ft_reading, comp.GetInputPort("wrench_sensor"))
    builder.Connect(station.GetOutputPort("ft.pose"), comp.GetInputPort("sensor_pose"))

    vs = dataclasses.asdict(scenario.velocity_scaling)
    sigmoid = builder.AddNamedSystem("velocity_scaling", ForceProjectionSigmoid(
        **{k: vs[k] for k in ("slope_per_N", "deadband_N", "lowpass_tau_s",
                              "sigma_rate_limit_per_s", "sigma_max", "rest_speed_m_s")},
        force_limit_N=vs["force_limit_N"], fault_hold_s=vs["fault_hold_s"],
        period_s=sim.scaling_period_s, wrench_size=6, velocity_size=6,
    ))
    builder.Connect(comp.GetOutputPort("wrench_world"), sigmoid.GetInputPort("wrench"))
    builder.Connect(station.GetOutputPort("tcp.velocity"), sigmoid.GetInputPort("tcp_velocity"))
    builder.Connect(source.GetOutputPort("tcp_tangent"), sigmoid.GetInputPort("path_tangent"))
    builder.Connect(ft_fault, sigmoid.GetInputPort("sensor_fault"))
    if scaled:
        sigma_port = sigmoid.GetOutputPort("sigma")
    else:
        sigma_port = builder.AddNamedSystem("nominal_sigma",
                                            ConstantVectorSource([1.0])).get_output_port()
    if hardware:
        # The watchdog (stale or malformed status/FT messages) holds position in every mode.
        # ... and stops within the robot's joint acceleration and jerk limits (a CRX reads a
        # high jerk as a contact): the protective stop's limits, hold_rates().
        rate, accel = hold_rates(traj, protective_stop.accel_limit_rad_s2,
                                 scenario.safety.stop_jerk_rad_s3,
                                 scenario.velocity_scaling.sigma_max)
        # ... and never faster than the robot controller's safety speed scale (the robot-state
        # channel; 1 without it), reached with the same limits.
        gate = builder.AddNamedSystem("watchdog_gate", SigmaGate(
            sim.controller_period_s, scenario.velocity_scaling.sigma_rate_limit_per_s
            if math.isfinite(scenario.velocity_scaling.sigma_rate_limit_per_s) else 2.5,
            hold_rate_per_s=rate, hold_accel_per_s2=accel))
        builder.Connect(sigma_port, gate.GetInputPort("sigma"))
        builder.Connect(station.GetOutputPort("watchdog.fault"), gate.GetInputPort("fault"))
        builder.Connect(station.GetOutputPort("robot.safety_scale"),
                        gate.GetInputPort("sigma_cap"))
        sigma_port = gate.GetOutputPort("sigma")
    builder.Connect(sigma_port, stop.GetInputPort("sigma_desired"))
    sigma_port = stop.GetOutputPort("sigma")
    builder.Connect(sigma_port, source.GetInputPort("sigma"))

    person = None
    if hardware:
        human_force = builder.AddNamedSystem(
            "no_simulated_human", ConstantVectorSource(np.full(3, np.nan))
        ).get_output_port()
    else:
        if isinstance(human, LeafSystem):
            person = builder.AddNamedSystem("human", human)
        else:
            params = human if human is not None else scenario.human
            person = builder.AddNamedSystem("human", SimulatedHuman(handle_path, params))
        builder.Connect(station.GetOutputPort("lip.handle_pose"),
                        person.GetInputPort("handle_pose"))
        builder.Connect(station.GetOutputPort("lip.handle_velocity"),
                        person.GetInputPort("handle_velocity"))
        builder.Connect(person.GetOutputPort("spatial_force"),
                        station.GetInputPort("human.handle_spatial_force"))
        human_force = person.GetOutputPort("force")

    if robot_stream is not None:
        stream = builder.AddNamedSystem("robot_stream", robot_stream)
        builder.Connect(sigma_port, stream.GetInputPort("sigma"))
        builder.Connect(sigmoid.GetOutputPort("rho"), stream.GetInputPort("rho"))
        builder.Connect(station.GetOutputPort("tcp.velocity"), stream.GetInputPort("tcp_velocity"))
        builder.Connect(source.GetOutputPort("progress"), stream.GetInputPort("progress"))

    logger = RunLogger(builder, sim.log_period_s, plant, robot, tcp_frame)
    for signal, src in (
        ("s", source.GetOutputPort("s")), ("progress", source.GetOutputPort("progress")),
        ("sigma", sigma_port), ("sigma_law", sigmoid.GetOutputPort("sigma")),
        ("rho", sigmoid.GetOutputPort("rho")),
        ("q", station.GetOutputPort("robot.position_measured")),
        ("q_d", stop.GetOutputPort("position")),
        ("v", station.GetOutputPort("robot.velocity_estimated")),
        ("wrench", comp.GetOutputPort("wrench_world")),   # the sigmoid's input: no extra call
        ("human_force", human_force),
        ("fault", sigmoid.GetOutputPort("fault")),
        ("stop", stop.GetOutputPort("cause")),
    ):
        logger.connect(builder, signal, src)

    diagram = builder.Build()
    diagram.set_name(f"transport_{mode}")
    return TransportLoop(diagram=diagram, station=station, source=source, sigmoid=sigmoid,
                         human=person, logger=logger, mode=mode, planned=planned,
                         protective_stop=stop, model_plant=plant)


@dataclass
class TransportRun:
    """The result of one simulated transport."""

    mode: str
    planned: PlannedTransport
    log: dict[str, np.ndarray]
    completed: bool
    duration_s: float
    wall_time_s: float
    summary: dict = field(default_factory=dict)
    #: :meth:`ProtectiveStop.trip_report` at the end of the run (``None``: it did not trip).
    protective_stop: dict | None = None
    #: Peak measured TCP speed (m/s) the protective stop sampled (every controller period)
    #: before its trip (whole run if none) and after it.
    monitored_peak_m_s: tuple[float, float] = (math.nan, math.nan)
    #: The gripper steps, in order (``station.grasp: constraint``; empty otherwise):
    #: ``{"step", "t_s", "detail"}``, ``t_s`` the step's end on the steps' own simulated clock
    #: (the carry's log keeps its t = 0 at the carry's start).
    steps: list[dict] = field(default_factory=list)


def make_simulator(diagram, context, config: SimulatorConfig, *,
                   realtime: bool = False) -> Simulator:
    """A :class:`Simulator` for ``diagram`` configured by the scenario's ``simulator:`` section
    (Drake's ``ApplySimulatorConfig``). ``realtime``: a process that talks to hardware (or
    stands in for it) runs at a real-time rate of 1.0, whatever the section says."""
    simulator = Simulator(diagram, context)
    ApplySimulatorConfig(config, simulator)
    if realtime:
        simulator.set_target_realtime_rate(1.0)
    return simulator


def run_transport(
    scenario: Scenario,
    planned: PlannedTransport,
    mode: str,
    *,
    human: HumanParams | LeafSystem | None = None,
    meshcat=None,
    progress: Progress | None = None,
    settle_s: float = 0.2,
    protective_stop: ProtectiveStop | None = None,
    ft_model: FtModelArg = None,
    robot_stream: LeafSystem | None = None,
    log: Callable[[str], None] | None = None,
    gripper_faulted: bool = False,
) -> TransportRun:
    """Simulate one transport in ``mode`` until the trajectory is done (plus ``settle_s``), a
    protective stop has brought the robot to rest (plus ``settle_s``), or
    ``simulation.duration_limit_s``; return the log and the summary.

    ``progress(fraction, t_s)``: called every :data:`ADVANCE_CHUNK_S` of simulated time with
    the nominal progress s/T in [0, 1] and the simulated time (s).
    ``ft_model``: the station's sensor model or a fault schedule (see :func:`MakeStation`).
    ``robot_stream``: an optional publisher of the loop's state (:func:`build_transport_diagram`).

    With ``station.grasp: constraint`` a transport is three steps, as ``cowlift run --hardware
    --gripper``: **grasp** at the pick (:class:`SimulatedGripperSteps`; no object →
    :class:`~cowlift_drake.link.gripper_protocol.GraspRefused`, the robot never moved),
    **carry** (the closed loop; its log, duration and indexes are the carry's alone, t = 0 at
    its start) and **release** at the place (after a completed carry only). The steps are in
    :attr:`TransportRun.steps` and the summary's ``gripper_steps``; ``log(text)`` gets one line
    per step. ``gripper_faulted``: the simulated gripper reports a fault (tests)."""
    loop = build_transport_diagram(scenario, planned, mode, human=human, meshcat=meshcat,
                                   protective_stop=protective_stop, ft_model=ft_model,
                                   robot_stream=robot_stream, gripper_faulted=gripper_faulted)
    context = loop.diagram.CreateDefaultContext()
    traj = planned.timed.trajectory
    set_initial_configuration(loop.station, context, traj.value(0).ravel(),
                              scenario.robot_model_instance)
    if scenario.station.grasp != "constraint":
        return _simulate_carry(scenario, loop, context, meshcat, progress, settle_s)
    # station.grasp: constraint: grasp at the pick (the robot holds the plan's start), carry,
    # release at the place (the robot holds the plan's goal): the hardware's sequence.
    steps: list[dict] = []
    name = planned.query.name
    gripper = SimulatedGripperSteps(scenario, loop.station, context, traj.value(0).ravel())

    def step(kind: str, detail: str) -> None:
        steps.append({"step": kind, "t_s": gripper.context.get_time(), "detail": detail})
        if log is not None:
            log(f"{name}: {kind}: {detail}")

    def carry() -> TransportRun:
        gripper.to_loop(context)
        run = _simulate_carry(scenario, loop, context, meshcat, progress, settle_s)
        gripper.from_loop(context)
        gripper.hold(traj.value(traj.end_time()).ravel())
        return run

    run = grasp_carry_release(
        gripper, carry, step, name=name, mode=mode, nominal_s=planned.duration_s,
        refusal_hint=f"; station.part_grasp_width_mm = {scenario.station.part_grasp_width_mm:g}")
    run.steps = steps
    run.summary["gripper_steps"] = steps
    return run


def _simulate_carry(scenario: Scenario, loop: TransportLoop, context, meshcat,
                    progress: Progress | None, settle_s: float) -> TransportRun:
    """The closed loop of :func:`run_transport` from ``context`` (initialized here)."""
    simulator = make_simulator(loop.diagram, context, scenario.simulator)
    limit = scenario.simulation.duration_limit_s
    if meshcat is not None:
        meshcat.StartRecording(set_visualizations_while_recording=False)
    wall0 = time.perf_counter()
    simulator.Initialize()
    done_at = advance_until_done(simulator, loop, context, limit, settle_s, progress)
    wall = time.perf_counter() - wall0
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
    log = loop.logger.table(context)
    completed = done_at is not None
    duration = float(done_at) if completed else float(context.get_time())
    run = TransportRun(mode=loop.mode, planned=loop.planned, log=log, completed=completed,
                       duration_s=duration, wall_time_s=wall,
                       protective_stop=loop.protective_stop.trip_report(context),
                       monitored_peak_m_s=loop.protective_stop.peak_speeds(context))
    run.summary = summarize(run, scenario)
    return run


def summarize(run: TransportRun, scenario: Scenario) -> dict:
    """``summary.json`` of a run (SI units)."""
    log = run.log
    moving = log["t_s"] <= run.duration_s
    q_err = np.abs(np.column_stack([log[f"q{i}_rad"] - log[f"qd{i}_rad"] for i in range(1, 7)]))
    sig = log["sigma"][moving]
    return {
        "transport": run.planned.query.name,
        "mode": run.mode,
        "planner": run.planned.planner,
        "completed": run.completed,
        "duration_s": run.duration_s,
        "planned_duration_s": run.planned.duration_s,
        "duration_ratio": run.duration_s / run.planned.duration_s,
        "mean_tcp_height_m": float(np.mean(log["tcp_z_m"][moving])),
        "max_tcp_speed_m_s": float(np.max(log["tcp_speed_m_s"])),
        "max_tcp_speed_monitored_m_s": run.monitored_peak_m_s[0],
        "tcp_speed_limit_m_s": scenario.limits.tcp_speed_m_s,
        "tcp_speed_cap_m_s": scenario.limits.tcp_speed_cap_m_s,
        "max_tracking_error_rad": float(np.max(q_err)),
        "sigma_mean": float(np.mean(sig)) if sig.size else math.nan,
        "sigma_min": float(np.min(sig)) if sig.size else math.nan,
        "sigma_p10": float(np.percentile(sig, 10)) if sig.size else math.nan,
        "time_below_sigma_0_5_s": float(np.sum(sig < 0.5) * scenario.simulation.log_period_s),
        "faults": int(np.sum(np.diff(np.concatenate([[0], log["fault"]])) > 0.5)),
        "protective_stops": 0 if run.protective_stop is None else 1,
        "protective_stop": run.protective_stop,
        "collision_free": bool(run.planned.collision.collision_free),
        "min_clearance_m": run.planned.summary()["min_clearance_m"],
        "wall_time_s": run.wall_time_s,
        "real_time_factor": run.duration_s / run.wall_time_s if run.wall_time_s > 0 else math.nan,
    }


def advance_until_done(simulator: Simulator, loop: TransportLoop, context, limit_s: float,
                       settle_s: float, progress: Progress | None = None) -> float | None:
    """Advance ``simulator`` until ``settle_s`` after the trajectory source is done, or after
    the stop that follows a protective-stop trip, or to ``limit_s``; return the time the source
    reached the end (``None`` if it did not); ``progress(fraction, t_s)`` is called after every
    chunk (see :func:`run_transport`).

    The run advances in chunks of :data:`ADVANCE_CHUNK_S` and looks at the source between them:
    a per-step monitor would cost a Python call every step (in a real-time run, CPU time taken
    from the command period). It stops within a chunk of ``done + settle_s``.
    """
    done_at = None
    stop = loop.protective_stop
    while context.get_time() < limit_s:
        simulator.AdvanceTo(min(context.get_time() + ADVANCE_CHUNK_S, limit_s))
        done_at = loop.source.done_time_s(context)
        if progress is not None:
            progress(float(loop.source.GetOutputPort("progress").Eval(
                loop.source.GetMyContextFromRoot(context))[0]), context.get_time())
        if done_at is not None and context.get_time() >= done_at + settle_s - 1e-9:
            break
        trip = stop.trip_report(context) if stop is not None else None
        if trip is not None and context.get_time() >= (
                trip["t_s"] + trip["stop_duration_s"] + settle_s - 1e-9):
            break   # a protective stop latched: the transport cannot go on
    return done_at
