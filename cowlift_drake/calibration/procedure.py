"""``cowlift calibrate-ft``: visit static poses, record the wrist F/T readings, fit the sensor's
bias, mounting rotation and payload (:mod:`cowlift_drake.calibration.fit`), or check a calibration.

The poses are the base configuration (default: the first transport's start) with the wrist
joints J4, J5, J6 offset by :data:`DEFAULT_WRIST_OFFSETS_DEG`, and the robot goes back to the
base at the end. Every move between two of them is a joint-space straight line, timed by the
project's timing (TOPPRA within the scenario's joint and TCP limits, :meth:`TransportPlanner.finish`)
and collision-checked like a transport: a pose outside the joint limits or in collision, or a
colliding move, is refused before anything moves. At each pose the robot rests for
``settle_s``, then the readings of ``sample_s`` (every sample of the 100 Hz sensor) are averaged,
and the sensor frame's orientation ``R_WS`` is taken from the measured joint positions through
the model's kinematics.

:func:`record_simulated` runs this on the simulated station (the scenario's ``ft_sensor``
section, including its simulation truth ``offset`` and ``mounting_rpy_deg``); the readings it
returns are those the controller receives (after the mounting rotation the scenario's
``hardware.ft300.mounting_rpy_deg`` applies, as ``cowlift ft300-bridge`` does on a cell).
:func:`check_calibration` compares what the wrench compensation would leave of the static
readings with thresholds.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import yaml
from pydrake.systems.framework import BasicVector, Context, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource
from pydrake.trajectories import PiecewisePolynomial

from cowlift_drake.calibration.defaults import (
    CHECK_FORCE_RMS_N,
    CHECK_TORQUE_RMS_NM,
    DEFAULT_WRIST_OFFSETS_DEG,
)
from cowlift_drake.calibration.fit import AXES, FtCalibration, check_residuals, fit_calibration
from cowlift_drake.errors import CowliftError, PlanningError
from cowlift_drake.execution import make_simulator, payload_in_sensor_frame
from cowlift_drake.fileio import write_text_atomic
from cowlift_drake.planning.collision import check_trajectory, describe_collision
from cowlift_drake.planning.timing import TimedPath, TimingReport
from cowlift_drake.planning.transport import (
    PlannedTransport,
    TransportPlanner,
    TransportQuery,
    joint_out_of_range,
    require_collision_free_report,
)
from cowlift_drake.scenario import Scenario
from cowlift_drake.station.ports import FT_SENSOR_FRAME, station_frame
from cowlift_drake.station.simulated import MakeStation, set_initial_configuration
from cowlift_drake.workcell import build_workcell_model

#: Points of the straight joint-space line between two poses, before the timing.
LINE_POINTS = 50

#: A progress callback ``progress(done, total)`` over the poses.
PoseProgress = Callable[[int, int], None]


@dataclass
class PosePlan:
    """The checked plan of one calibration run: the pose configurations (rad) and the timed,
    collision-checked moves (``moves[k]`` reaches ``poses[k]``; the last one returns to the
    base)."""

    base: np.ndarray
    poses: list[np.ndarray]
    moves: list[TimedPath | None]
    #: On hardware: the timed, checked move from where the robot is to ``base`` (``None``: the
    #: robot is at the base), run before the first pose.
    approach: TimedPath | None = None

    @property
    def motion_s(self) -> float:
        moves = [*self.moves, self.approach]
        return float(sum(m.duration_s for m in moves if m is not None))


@dataclass
class StaticRecord:
    """Static readings at each pose: ``q`` (K × n, rad, measured), ``R_WS`` (K × 3 × 3),
    ``mean``/``std`` of the readings (K × 6, ``[τ; f]`` N·m, N, as the controller receives them),
    ``samples`` per pose and the mounting rotation applied to them (``applied_rpy_deg``)."""

    q: np.ndarray
    R_WS: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    samples: int
    applied_rpy_deg: np.ndarray

    def mean_noise(self) -> tuple[float, float]:
        """The noise of one mean reading (torque N·m, force N), from the spread of the samples
        (floored at 1e-5 so a noiseless simulation still weights the axes)."""
        n = max(self.samples, 1)
        torque = max(float(np.mean(self.std[:, :3])) / math.sqrt(n), 1e-5)
        force = max(float(np.mean(self.std[:, 3:])) / math.sqrt(n), 1e-5)
        return torque, force


def _timing_planner(planner: TransportPlanner, joint_speed_fraction: float,
                    tcp_speed_fraction: float = 1.0) -> TransportPlanner:
    """``planner`` (same plant, checker and kinematics) with its joint speed limits scaled by
    ``joint_speed_fraction`` and its nominal TCP speed by ``tcp_speed_fraction``, for the
    timing."""
    for name, value in (("joint_speed_fraction", joint_speed_fraction),
                        ("tcp_speed_fraction", tcp_speed_fraction)):
        if not (0.0 < value <= 1.0):
            raise PlanningError(f"calibration poses: {name} must be in (0, 1], got {value!r}")
    if joint_speed_fraction == 1.0 and tcp_speed_fraction == 1.0:
        return planner
    slower = copy.copy(planner)
    slower.limits = dataclasses.replace(
        planner.limits,
        joint_velocity_rad_s=planner.limits.joint_velocity_rad_s * joint_speed_fraction,
        tcp_speed_m_s=planner.limits.tcp_speed_m_s * tcp_speed_fraction)
    return slower


def plan_poses(planner: TransportPlanner, *, base: np.ndarray | None = None,
               offsets_deg: Sequence[Sequence[float]] = DEFAULT_WRIST_OFFSETS_DEG,
               joint_speed_fraction: float = 1.0,
               tcp_speed_fraction: float = 1.0) -> PosePlan:
    """The calibration poses and the timed, collision-checked moves through them (module
    docstring), the moves timed within ``joint_speed_fraction`` of the joint speed limits and
    ``tcp_speed_fraction`` of the nominal TCP speed
    (:data:`~cowlift_drake.calibration.defaults.HARDWARE_JOINT_SPEED_FRACTION` and
    :data:`~cowlift_drake.calibration.defaults.HARDWARE_TCP_SPEED_FRACTION` on hardware).
    Raises :class:`PlanningError` naming the pose for a configuration outside the joint limits
    or in collision, or a move that collides."""
    timing = _timing_planner(planner, joint_speed_fraction, tcp_speed_fraction)
    plant = planner.plant
    lo, hi = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    q_base = (planner.demo.q[len(planner.demo.q) // 2].copy() if base is None
              else np.asarray(base, float))
    n = len(q_base)
    if n < 6:
        raise PlanningError(f"calibration poses: expected a 6-joint robot, got {n} joints")
    poses = []
    for k, offset in enumerate(offsets_deg):
        if len(offset) != 3:
            raise PlanningError(f"calibration pose {k + 1}: expected 3 wrist offsets (J4, J5, "
                                f"J6, deg), got {list(offset)}")
        q = q_base.copy()
        q[3:6] += np.radians(np.asarray(offset, float))
        outside = joint_out_of_range(q, lo, hi)
        if outside:
            raise PlanningError(
                f"calibration pose {k + 1} (wrist offsets {list(offset)}°): {outside}")
        if not planner.checker.CheckConfigCollisionFree(q):
            raise PlanningError(
                f"calibration pose {k + 1} (wrist offsets {list(offset)}°) is in collision: "
                f"{describe_collision(planner.checker, q)}")
        poses.append(q)
    moves, q_prev = [], q_base
    for k, q in enumerate([*poses, q_base]):
        name = f"calibration_move_{k + 1}"
        if np.allclose(q, q_prev):
            moves.append(None)
            continue
        path = np.linspace(q_prev, q, LINE_POINTS)
        query = TransportQuery(index=-1, name=name, q_start=q_prev, q_goal=q)
        moves.append(timing.finish(query, "dmp", path, time.perf_counter(), {}).timed)
        q_prev = q
    return PosePlan(base=q_base, poses=poses, moves=moves)


#: Below this largest joint difference (rad) from the base the robot counts as at the base
#: (no approach move: TOP-RA has nothing to time).
APPROACH_MIN_RAD = 1e-4


def add_approach(planner: TransportPlanner, plan: PosePlan, q_robot: np.ndarray,
                 joint_speed_fraction: float = 1.0, tcp_speed_fraction: float = 1.0) -> PosePlan:
    """``plan`` starting where the robot is: a straight joint-space move from ``q_robot`` (rad,
    measured) to the base, timed within the limits and collision-checked like the others, so
    that the first command is the robot's own position (a bridge would otherwise take the
    offset in one step at its speed clamp). No move if the largest difference is below
    :data:`APPROACH_MIN_RAD`. The caller refuses a robot that is not near the base.
    ``joint_speed_fraction``, ``tcp_speed_fraction``: as :func:`plan_poses`."""
    q_robot = np.asarray(q_robot, float)
    if np.max(np.abs(q_robot - plan.base)) < APPROACH_MIN_RAD:
        return plan
    query = TransportQuery(index=-1, name="calibration_approach", q_start=q_robot,
                           q_goal=plan.base)
    approach = _timing_planner(planner, joint_speed_fraction, tcp_speed_fraction).finish(
        query, "dmp", np.linspace(q_robot, plan.base, LINE_POINTS), time.perf_counter(),
        {}).timed
    return PosePlan(base=plan.base, poses=plan.poses, moves=plan.moves, approach=approach)


class PoseSequenceSource(LeafSystem):
    """Joint position command of a calibration run: the timed moves one after the other, with a
    rest of ``dwell_s`` at each pose.

    ``q_c(t) = move_k(t − t_k)`` while move k runs (``t_k`` its start), else the end of the last
    move (the pose, held).

    .. pydrake_system::

        name: PoseSequenceSource
        input_ports: []
        output_ports:
        - position

    Output ``position`` (n, rad); no state, no input.
    """

    def __init__(self, base: np.ndarray, moves: Sequence[TimedPath | None], dwell_s: float):
        super().__init__()
        self._base = np.asarray(base, float)
        self._segments = []   # (t_start, t_end, trajectory)
        t = 0.0
        for move in moves:
            if move is not None:
                self._segments.append((t, t + move.duration_s, move.trajectory))
                t += move.duration_s
            t += dwell_s
        #: Start of each pose's rest (s), one per move.
        self.rest_starts: list[float] = []
        t = 0.0
        for move in moves:
            t += 0.0 if move is None else move.duration_s
            self.rest_starts.append(t)
            t += dwell_s
        self.end_s = t
        self.DeclareVectorOutputPort("position", len(self._base), self._calc)

    def command(self, t: float) -> np.ndarray:
        q = self._base
        for t0, t1, traj in self._segments:
            if t < t0:
                break
            q = traj.value(min(t - t0, t1 - t0)).ravel()
        return q

    def _calc(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self.command(context.get_time()))


#: Sample period (s) of the calibration run's single trajectory (:func:`calibration_trajectory`).
TRAJECTORY_SAMPLE_S = 0.004


@dataclass
class CalibrationTrajectory:
    """The whole calibration motion as one trajectory q(t) of the robot's joints: the timed
    moves of a :class:`PosePlan` one after the other, with a rest of ``dwell_s`` at each pose.

    ``rest_starts[k]`` (s) is when the robot reaches ``poses[k]`` and rests there until
    ``rest_starts[k] + dwell_s``; ``peak_joint_speed_ratio`` is the plan's largest
    ``|q̇_i| / v_max,i`` (the moves' timing reports, against the robot's own limits), against
    which the executed motion is compared."""

    trajectory: PiecewisePolynomial
    rest_starts: list[float]
    dwell_s: float
    peak_joint_speed_ratio: float
    #: The timing report of the fastest move (its joint speeds are the plan's peak).
    peak_report: TimingReport

    @property
    def duration_s(self) -> float:
        return float(self.trajectory.end_time() - self.trajectory.start_time())


def calibration_trajectory(plan: PosePlan, dwell_s: float, joint_speed_limits_rad_s: np.ndarray,
                           sample_s: float = TRAJECTORY_SAMPLE_S) -> CalibrationTrajectory:
    """One q(t) through the plan, for the closed loop of ``cowlift run --hardware`` (a
    :class:`~cowlift_drake.systems.scaled_trajectory.ScaledTrajectorySource` advancing
    ``s += σ Δt``, so that a watchdog hold slows it down and never makes it jump).

    Each timed move ``q_k(t)`` is sampled every ``sample_s`` (and at both ends) with its
    velocity ``q̇_k(t)`` and joined as a cubic Hermite spline (position and velocity equal to
    the move's at every sample, so its speeds are the move's); a rest is a constant segment
    (zero velocity at both ends, where the TOPP-RA moves start and end at rest). The moves'
    own timing is kept: nothing is re-timed or re-fitted through the poses.
    ``joint_speed_limits_rad_s``: the robot's joint speed limits, for the plan's peak ratio."""
    if not (dwell_s > 0 and sample_s > 0):
        raise CowliftError(f"calibration_trajectory: dwell_s and sample_s must be > 0, got "
                           f"{dwell_s}, {sample_s}")
    start = plan.base if plan.approach is None else plan.approach.trajectory.value(0).ravel()
    times, q, v = [0.0], [start], [np.zeros_like(plan.base)]
    rest_starts, t, peak, peak_report = [], 0.0, -1.0, None
    current = start
    for k, move in enumerate([plan.approach, *plan.moves]):
        if k == 0:   # the approach: no rest of its own (the first pose's rest follows it)
            if move is None:
                continue
        if move is not None:
            traj = move.trajectory
            d = move.duration_s
            n = max(math.ceil(d / sample_s), 2)
            for tau in np.linspace(0.0, d, n + 1)[1:]:
                times.append(t + tau)
                q.append(traj.value(tau).ravel())
                v.append(traj.EvalDerivative(tau, 1).ravel() if tau < d else
                         np.zeros_like(plan.base))
            t += d
            current = q[-1]
            ratio = float(np.max(np.asarray(move.report.max_joint_speed_rad_s)
                                 / np.asarray(joint_speed_limits_rad_s, float)))
            if ratio > peak:
                peak, peak_report = ratio, move.report
        if k == 0:
            continue
        rest_starts.append(t)
        t += dwell_s
        times.append(t)
        q.append(current)
        v.append(np.zeros_like(plan.base))
    if peak_report is None:
        raise PlanningError("calibration poses: every pose is the base; nothing to move "
                            "(give wrist offsets that tilt the sensor)")
    trajectory = PiecewisePolynomial.CubicHermite(np.asarray(times), np.asarray(q).T,
                                                  np.asarray(v).T)
    return CalibrationTrajectory(trajectory=trajectory, rest_starts=rest_starts,
                                 dwell_s=float(dwell_s), peak_joint_speed_ratio=peak,
                                 peak_report=peak_report)


def as_planned_transport(planner: TransportPlanner, motion: CalibrationTrajectory):
    """The calibration motion as a :class:`~cowlift_drake.planning.transport.PlannedTransport`
    of the ``dmp`` planner (what ``cowlift run --hardware``'s loop executes), collision-checked
    along the joined trajectory; raises :class:`PlanningError` if it collides."""

    traj = motion.trajectory
    q0, q1 = traj.value(traj.start_time()).ravel(), traj.value(traj.end_time()).ravel()
    query = TransportQuery(index=-1, name="calibrate_ft", q_start=q0, q_goal=q1)
    report = check_trajectory(planner.checker, traj, compute_clearance=False)
    require_collision_free_report(report, query.name)
    timing = dataclasses.replace(motion.peak_report, duration_s=motion.duration_s)
    timed = TimedPath(trajectory=traj, path=traj, time_scaling=traj,
                      duration_s=motion.duration_s, report=timing)
    samples = np.column_stack([traj.value(t).ravel() for t in np.linspace(
        traj.start_time(), traj.end_time(), 200)]).T
    return PlannedTransport(query=query, planner="dmp", path=samples, timed=timed,
                            collision=report, planning_time_s=0.0, info={})


def record_simulated(scenario: Scenario, plan: PosePlan, *, settle_s: float = 0.6,
                     sample_s: float = 1.0, progress: PoseProgress | None = None,
                     ) -> StaticRecord:
    """Run ``plan`` on the simulated station and average the static readings at each pose (the
    module docstring); nobody touches the part."""
    if not (settle_s >= 0 and sample_s > 0):
        raise CowliftError(f"settle_s must be ≥ 0 and sample_s > 0, got {settle_s}, {sample_s}")
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", MakeStation(scenario))
    source = builder.AddNamedSystem(
        "calibration_poses", PoseSequenceSource(plan.base, plan.moves, settle_s + sample_s))
    builder.Connect(source.get_output_port(), station.GetInputPort("robot.position_commanded"))
    nobody = builder.AddNamedSystem("no_partner", ConstantVectorSource(np.zeros(6)))
    builder.Connect(nobody.get_output_port(), station.GetInputPort("human.handle_spatial_force"))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    set_initial_configuration(station, context, plan.base, scenario.robot_model_instance)
    simulator = make_simulator(diagram, context, scenario.simulator)
    simulator.Initialize()
    station_context = station.GetMyContextFromRoot(context)
    period = scenario.ft_sensor.period_s
    n_samples = max(round(sample_s / period), 1)
    q_all, R_all, mean, std = [], [], [], []
    total = len(plan.poses)
    for k in range(total):
        t0 = source.rest_starts[k] + settle_s
        samples = []
        for i in range(n_samples):   # one per sensor sample, half a period after it
            simulator.AdvanceTo(t0 + (i + 0.5) * period)
            samples.append(station.GetOutputPort("ft.wrench_sensor").Eval(station_context))
        q_all.append(station.GetOutputPort("robot.position_measured").Eval(station_context))
        R_all.append(station.GetOutputPort("ft.pose").Eval(station_context).rotation().matrix())
        samples = np.asarray(samples)
        mean.append(samples.mean(axis=0))
        std.append(samples.std(axis=0))
        if progress is not None:
            progress(k + 1, total)
    simulator.AdvanceTo(source.end_s)   # back to the base
    return StaticRecord(q=np.asarray(q_all), R_WS=np.asarray(R_all), mean=np.asarray(mean),
                        std=np.asarray(std), samples=n_samples,
                        applied_rpy_deg=np.asarray(scenario.hardware.ft300.mounting_rpy_deg,
                                                   float))


def fit_record(record: StaticRecord, rotation: str = "rpy") -> FtCalibration:
    """:func:`~cowlift_drake.calibration.fit.fit_calibration` of a record, weighted by its noise."""
    torque, force = record.mean_noise()
    return fit_calibration(record.R_WS, record.mean, applied_rpy_deg=record.applied_rpy_deg,
                           rotation=rotation, force_noise_N=force, torque_noise_Nm=torque)


def model_payload(scenario: Scenario) -> tuple[float, np.ndarray]:
    """The payload the compensation uses: the measured one of ``wrench_compensation`` where
    set, else the robot model's gripper + part (mass kg, centre of mass in S, m)."""

    comp = scenario.wrench_compensation
    model = build_workcell_model(scenario.directives, packages=scenario.packages)
    plant = model.plant
    mass, com = payload_in_sensor_frame(plant, station_frame(plant, FT_SENSOR_FRAME,
                                                             scenario.source))
    if comp.payload_mass_kg is not None:
        mass = float(comp.payload_mass_kg)
    if comp.payload_com_m is not None:
        com = np.asarray(comp.payload_com_m, float)
    return mass, np.asarray(com, float)


@dataclass
class CheckResult:
    """``--check``: per-axis RMS of what the compensation leaves at rest, and the verdict."""

    residual_rms: np.ndarray
    force_threshold_N: float
    torque_threshold_Nm: float

    @property
    def passed(self) -> bool:
        return bool(np.all(self.residual_rms[:3] <= self.torque_threshold_Nm)
                    and np.all(self.residual_rms[3:] <= self.force_threshold_N))

    def lines(self) -> list[str]:
        out = []
        for i, axis in enumerate(AXES):
            limit = self.torque_threshold_Nm if i < 3 else self.force_threshold_N
            unit = "N·m" if i < 3 else "N"
            verdict = "ok" if self.residual_rms[i] <= limit else "FAIL"
            out.append(f"  {axis}: {self.residual_rms[i]:.4f} {unit} (≤ {limit:g}) {verdict}")
        return out


def check_calibration(scenario: Scenario, record: StaticRecord, *,
                      force_threshold_N: float = CHECK_FORCE_RMS_N,
                      torque_threshold_Nm: float = CHECK_TORQUE_RMS_NM) -> CheckResult:
    """What the scenario's compensation (bias, payload, and the mounting the readings were
    rotated by) leaves of the static readings, per axis RMS over the poses, against
    thresholds."""
    mass, com = model_payload(scenario)
    resid = check_residuals(record.R_WS, record.mean, bias_S=scenario.wrench_compensation.bias,
                            mass_kg=mass, com_S_m=com)
    return CheckResult(residual_rms=np.sqrt(np.mean(resid**2, axis=0)),
                       force_threshold_N=force_threshold_N,
                       torque_threshold_Nm=torque_threshold_Nm)


def write_fragment(path, calibration: FtCalibration, scenario_source: str = "") -> None:
    """Write the calibration's scenario fragment (YAML, atomically): the fields
    ``wrench_compensation.bias``/``payload_mass_kg``/``payload_com_m`` and
    ``hardware.ft300.mounting_rpy_deg``, to merge into the scenario."""
    rms = ", ".join(f"{a} {v:.4g}" for a, v in zip(AXES, calibration.residual_rms, strict=True))
    header = (
        f"# cowlift calibrate-ft{' of ' + scenario_source if scenario_source else ''}: "
        f"{calibration.n_poses} poses, rotation fit '{calibration.rotation}'\n"
        f"# residual RMS (N·m, N): {rms}; condition number "
        f"{calibration.condition_number:.3g}\n"
        "# Merge these fields into the scenario (or pass them with --set).\n")
    body = yaml.safe_dump(calibration.fragment(), sort_keys=False, default_flow_style=None)
    write_text_atomic(path, header + body)


def fragment_overrides(fragment: dict) -> dict:
    """A fragment as ``load_scenario`` overrides (``{"key.path": value}``)."""
    out: dict = {}

    def walk(node, prefix):
        for key, value in node.items():
            path = f"{prefix}.{key}" if prefix else key
            if isinstance(value, dict):
                walk(value, path)
            else:
                out[path] = value

    walk(fragment, "")
    return out
