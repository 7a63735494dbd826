"""A plant-free surrogate of the closed execution loop, for tests, calibration and quick studies.

The robot is replaced by perfect tracking of the commanded handle position: the trajectory being
executed *is* the 3-D handle path ``p(s)`` (world, m), so the handle sits at ``p(s)`` and moves
with ``p'(s) σ``. The rest is the real controller side::

    SimulatedHuman ─spatial_force→ FtSensorModel ─→ WrenchCompensation ─wrench_world→
        ForceProjectionSigmoid ─sigma→ ScaledTrajectorySource ─position, velocity→
        PointKinematics ─handle_pose, handle_velocity→ SimulatedHuman

The sensor frame is the world frame here and there is no payload, so the compensation only removes
the person's carried weight share (``support_force_W_N``). The station-based loop (MultibodyPlant,
joint driver, real wrist sensor) is built elsewhere; this one runs about ten times faster than real
time (a 11 s transport in about 1 s of one core).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import Value
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import (
    BasicVector,
    Context,
    Diagram,
    DiagramBuilder,
    EventStatus,
    LeafSystem,
)
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource, VectorLogSink
from pydrake.trajectories import PiecewisePolynomial, Trajectory

from cowlift_drake.errors import CowliftError
from cowlift_drake.systems.force_scaling import ForceProjectionSigmoid, ForceScalingParams
from cowlift_drake.systems.ft_sensor import FtSensorModel, FtSensorParams
from cowlift_drake.systems.partner.human import HumanParams, SimulatedHuman
from cowlift_drake.systems.scaled_trajectory import ScaledTrajectorySource
from cowlift_drake.systems.wrench_compensation import WrenchCompensation


class PointKinematics(LeafSystem):
    """Pose and spatial velocity of a point that follows a commanded position exactly.

    .. pydrake_system::

        name: PointKinematics
        input_ports:
        - position
        - velocity
        output_ports:
        - pose
        - spatial_velocity

    Inputs ``position`` (3, m) and ``velocity`` (3, m/s); outputs ``pose`` (abstract
    ``RigidTransform``, identity rotation, translation = position) and ``spatial_velocity``
    (6, ``[ω; v] = [0; velocity]``). Direct feed-through, no state.
    """

    def __init__(self):
        super().__init__()
        self._p = self.DeclareVectorInputPort("position", 3)
        self._v = self.DeclareVectorInputPort("velocity", 3)
        self.DeclareAbstractOutputPort("pose", lambda: Value(RigidTransform()), self._calc_pose)
        self.DeclareVectorOutputPort("spatial_velocity", 6, self._calc_velocity)

    def _calc_pose(self, context: Context, output) -> None:
        output.set_value(RigidTransform(self._p.Eval(context)))

    def _calc_velocity(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(np.concatenate([np.zeros(3), self._v.Eval(context)]))


def example_transport_path(
    speed_m_s: float = 0.20, acceleration_m_s2: float = 0.5, sample_period_s: float = 0.02
) -> PiecewisePolynomial:
    """A handle path of the size of the paper's transport, timed like the planner would.

    Geometry: a 100° arc of radius 0.85 m around the robot base at 0.9 m height, lifted by 0.25 m
    in the middle (about 1.55 m long). Timing: trapezoidal speed along the arc length (cruise
    ``speed_m_s``, ramps at ``acceleration_m_s2``), about 8.2 s with the defaults. Returns a cubic
    spline with zero end velocities, starting at t = 0.
    """
    if not (speed_m_s > 0 and acceleration_m_s2 > 0 and sample_period_s > 0):
        raise CowliftError("example_transport_path: speed, acceleration and period must be > 0")

    def geometry(u: np.ndarray) -> np.ndarray:
        theta = np.deg2rad(-60.0 + 100.0 * u)
        return np.vstack([0.85 * np.cos(theta), 0.85 * np.sin(theta),
                          0.9 + 0.25 * np.sin(np.pi * u)])

    u = np.linspace(0.0, 1.0, 4001)
    pts = geometry(u)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=1), axis=0))])
    length = float(arc[-1])
    t_ramp = speed_m_s / acceleration_m_s2
    if acceleration_m_s2 * t_ramp**2 > length:  # triangle profile
        t_ramp = math.sqrt(length / acceleration_m_s2)
        speed_m_s = acceleration_m_s2 * t_ramp
    duration = 2.0 * t_ramp + (length - acceleration_m_s2 * t_ramp**2) / speed_m_s
    n = max(math.ceil(duration / sample_period_s), 8)
    times = np.linspace(0.0, duration, n + 1)

    def distance(t: float) -> float:
        if t < t_ramp:
            return 0.5 * acceleration_m_s2 * t * t
        if t > duration - t_ramp:
            r = duration - t
            return length - 0.5 * acceleration_m_s2 * r * r
        return 0.5 * acceleration_m_s2 * t_ramp**2 + speed_m_s * (t - t_ramp)

    u_t = np.interp([distance(t) for t in times], arc, u)
    return PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
        times, geometry(u_t), np.zeros(3), np.zeros(3)
    )


@dataclass
class SurrogateLoop:
    """The diagram of :func:`build_surrogate_loop` and its named parts."""

    diagram: Diagram
    source: ScaledTrajectorySource
    sigmoid: ForceProjectionSigmoid | None
    human: SimulatedHuman
    ft_sensor: FtSensorModel
    logs: dict[str, VectorLogSink]


def build_surrogate_loop(
    handle_path: Trajectory,
    human: HumanParams | None = None,
    scaling: ForceScalingParams | None = None,
    *,
    velocity_scaling: bool = True,
    ft_sensor: FtSensorParams | None = None,
    period_s: float = 0.004,
    log_period_s: float = 0.01,
) -> SurrogateLoop:
    """Wire the surrogate loop (see the module docstring); ``velocity_scaling=False`` feeds σ = 1.

    Logs (``VectorLogSink`` every ``log_period_s``): ``s``, ``sigma``, ``rho``, ``fault``,
    ``human_force`` (3, world), ``measured_force`` (3, compensated, world).
    """
    human = human if human is not None else HumanParams()
    builder = DiagramBuilder()
    source = builder.AddNamedSystem("source", ScaledTrajectorySource(handle_path, period_s))
    point = builder.AddNamedSystem("handle", PointKinematics())
    person = builder.AddNamedSystem("human", SimulatedHuman(handle_path, human))
    ft = builder.AddNamedSystem("ft", FtSensorModel.from_params(ft_sensor or FtSensorParams()))
    comp = builder.AddNamedSystem(
        "compensation",
        WrenchCompensation(support_force_W_N=(0.0, 0.0, human.carried_weight_N)),
    )
    pose = builder.AddNamedSystem("sensor_pose", ConstantValueSource(Value(RigidTransform())))
    builder.Connect(source.GetOutputPort("position"), point.GetInputPort("position"))
    builder.Connect(source.GetOutputPort("velocity"), point.GetInputPort("velocity"))
    builder.Connect(point.GetOutputPort("pose"), person.GetInputPort("handle_pose"))
    builder.Connect(point.GetOutputPort("spatial_velocity"),
                    person.GetInputPort("handle_velocity"))
    builder.Connect(person.GetOutputPort("spatial_force"), ft.GetInputPort("wrench_true"))
    builder.Connect(ft.GetOutputPort("wrench_measured"), comp.GetInputPort("wrench_sensor"))
    builder.Connect(pose.get_output_port(), comp.GetInputPort("sensor_pose"))

    sigmoid = None
    logs: dict[str, VectorLogSink] = {}

    def log(name: str, port) -> None:
        sink = builder.AddNamedSystem(f"log_{name}", VectorLogSink(port.size(), log_period_s))
        builder.Connect(port, sink.get_input_port())
        logs[name] = sink

    if velocity_scaling:
        sigmoid = builder.AddNamedSystem(
            "sigmoid",
            ForceProjectionSigmoid.from_params(scaling or ForceScalingParams(), period_s,
                                               wrench_size=6, velocity_size=3),
        )
        builder.Connect(comp.GetOutputPort("wrench_world"), sigmoid.GetInputPort("wrench"))
        builder.Connect(source.GetOutputPort("velocity"), sigmoid.GetInputPort("tcp_velocity"))
        builder.Connect(source.GetOutputPort("tangent"), sigmoid.GetInputPort("path_tangent"))
        builder.Connect(ft.GetOutputPort("saturated"), sigmoid.GetInputPort("sensor_fault"))
        builder.Connect(sigmoid.GetOutputPort("sigma"), source.GetInputPort("sigma"))
        for name in ("sigma", "rho", "fault"):
            log(name, sigmoid.GetOutputPort(name))
    else:
        one = builder.AddNamedSystem("sigma_one", ConstantVectorSource([1.0]))
        builder.Connect(one.get_output_port(), source.GetInputPort("sigma"))
    log("s", source.GetOutputPort("s"))
    log("human_force", person.GetOutputPort("force"))
    log("measured_force", comp.GetOutputPort("force_world"))
    return SurrogateLoop(builder.Build(), source, sigmoid, person, ft, logs)


@dataclass
class SurrogateRun:
    """Result of :func:`run_surrogate_loop`: completion time (s; ``inf`` if not done) and logs."""

    duration_s: float
    done: bool
    nominal_duration_s: float
    times: np.ndarray
    s: np.ndarray
    sigma: np.ndarray | None
    human_force: np.ndarray

    @property
    def slowdown(self) -> float:
        """Completion time over the nominal duration (1.0 = as planned)."""
        return self.duration_s / self.nominal_duration_s


def run_surrogate_loop(loop: SurrogateLoop, time_limit_s: float = 60.0) -> SurrogateRun:
    """Simulate until the source reports ``done`` or ``time_limit_s``; return the run."""
    simulator = Simulator(loop.diagram)
    root = simulator.get_mutable_context()
    src_ctx = loop.source.GetMyContextFromRoot(root)
    done_port = loop.source.GetOutputPort("done")

    def monitor(context: Context) -> EventStatus:
        if done_port.Eval(src_ctx)[0] > 0.5:
            return EventStatus.ReachedTermination(loop.source, "transport done")
        return EventStatus.DidNothing()

    simulator.set_monitor(monitor)
    simulator.Initialize()
    simulator.AdvanceTo(time_limit_s)
    done = bool(done_port.Eval(src_ctx)[0] > 0.5)
    t_end = root.get_time()
    log_s = loop.logs["s"].FindLog(root)
    sigma = None
    if "sigma" in loop.logs:
        sigma = loop.logs["sigma"].FindLog(root).data()[0]
    return SurrogateRun(
        duration_s=t_end if done else math.inf,
        done=done,
        nominal_duration_s=loop.source.duration_s,
        times=log_s.sample_times(),
        s=log_s.data()[0],
        sigma=sigma,
        human_force=loop.logs["human_force"].FindLog(root).data(),
    )
