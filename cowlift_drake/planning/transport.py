"""Personalized transport planning: scenario → joint path → timed, checked trajectory.

:class:`TransportPlanner` holds what one scenario needs for planning (the workcell model, the
collision checker, the speed limits and the DMP learned from the scenario's demonstration) and
plans each transport the paper's way:

1. resolve the transport's start and goal configurations (joint values, or IK of the pick/place
   TCP poses seeded from the demonstration's start/goal so the DMP stays on the demo's branch);
2. generate the path: the DMP rollout to the new start/goal, keeping only the positions (planner
   ``"dmp"``), or the BiTRRT path (planner ``"bitrrt"``);
3. re-time it within the joint and TCP speed limits (TOPPRA, verified by dense sampling);
4. check it for collisions against the scene; a colliding plan is refused
   (:class:`~cowlift_drake.errors.CollisionError`) unless ``require_collision_free=False``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from cowlift_drake.dmp.demo import Demo, check_joint_limits, load_demo
from cowlift_drake.dmp.primitive import Dmp
from cowlift_drake.errors import CowliftError, PlanningError, ScenarioError
from cowlift_drake.modes import PLANNERS  # ("dmp", "bitrrt")
from cowlift_drake.planning.collision import (
    CollisionReport,
    check_trajectory,
    describe_collision,
    make_collision_checker,
    require_collision_free,
)
from cowlift_drake.planning.ik import solve_tcp_ik
from cowlift_drake.planning.kinematics import BatchedFrameKinematics
from cowlift_drake.planning.ompl_setup import BiTRRTConfig, plan_bitrrt
from cowlift_drake.planning.repair import (
    RepairProblem,
    describe_failed_repair,
    repair_if_colliding,
)
from cowlift_drake.planning.timing import SpeedLimits, TimedPath, speed_limits_from_plant, time_path
from cowlift_drake.scenario import PoseConfig, Scenario
from cowlift_drake.systems.dmp_generator import generate_path
from cowlift_drake.workcell import WorkcellModel, build_workcell_model, missing_station_frame

#: Fraction every limit is shrunk by for TOPPRA: the plan targets 0.94 × 0.20 m/s = 0.188 m/s so
#: that the *executed* TCP speed stays below the nominal limit too, with a partner pushing: the
#: position loop overshoots the command by ~0.5 % and a push adds its deflection rate on top;
#: measured (benchmarks/safety_margin.py, BENCHMARKS.md) at most +5.3 % over the plan for step
#: pushes up to 250 N that do not overpower a joint, so 6 % keeps the executed speed ≤ 0.20 m/s
#: (the hard cap is 0.25 m/s; the protective stop trips above 1.05 × 0.20 m/s for > 20 ms).
TIMING_MARGIN = 0.06


@dataclass
class TransportQuery:
    """Start and goal of one transport (rad) and where they came from."""

    index: int
    name: str
    q_start: np.ndarray
    q_goal: np.ndarray


@dataclass
class PlannedTransport:
    """A timed, checked transport plan.

    ``path`` is the geometric joint path (N × n, rad) that was timed; ``timed.trajectory`` is q(t).
    """

    query: TransportQuery
    planner: str
    path: np.ndarray
    timed: TimedPath
    collision: CollisionReport
    planning_time_s: float
    info: dict = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        return float(self.timed.duration_s)

    def summary(self) -> dict:
        """One row of the ``cowlift plan`` table (SI units)."""
        rep = self.timed.report
        dq = np.diff(self.path, axis=0)
        return {
            "transport": self.query.name,
            "planner": self.planner,
            "duration_s": self.duration_s,
            "joint_path_length_rad": float(np.linalg.norm(dq, axis=1).sum()),
            "tcp_path_length_m": float(self.info.get("tcp_path_length_m", math.nan)),
            "max_tcp_speed_m_s": float(rep.max_tcp_speed_m_s),
            "tcp_speed_limit_m_s": float(self.info.get("tcp_speed_limit_m_s", math.nan)),
            "max_joint_speed_ratio": float(rep.max_joint_speed_ratio),
            "min_clearance_m": (
                math.nan if self.collision.min_clearance_m is None
                else float(self.collision.min_clearance_m)
            ),
            "collision_free": bool(self.collision.collision_free),
            "planning_time_s": self.planning_time_s,
        }


def joint_out_of_range(q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> str:
    """``"joint j = …° is outside its range […, …]°"`` for the first joint of ``q`` outside
    ``[lower, upper]`` (rad, one per joint; j counts from 1), or ``""`` if all are inside."""
    bad = np.flatnonzero((q < lower) | (q > upper))
    if not bad.size:
        return ""
    j = int(bad[0])
    return (f"joint {j + 1} = {math.degrees(q[j]):.1f}° is outside its range "
            f"[{math.degrees(lower[j]):.1f}, {math.degrees(upper[j]):.1f}]°")


def pose_from_config(model: WorkcellModel, pose: PoseConfig, where: str) -> RigidTransform:
    """World TCP pose of a scenario :class:`PoseConfig` (see its docstring)."""
    xyz = np.zeros(3) if pose.xyz is None else np.asarray(pose.xyz, float)
    if pose.frame is None:
        rpy = np.radians(pose.rpy_deg) if pose.rpy_deg is not None else np.array([np.pi, 0, 0])
        return RigidTransform(RollPitchYaw(rpy), xyz)
    if "::" not in pose.frame:
        raise ScenarioError(f"{where}.frame: expected '<model>::<frame>', got {pose.frame!r}")
    instance, name = pose.frame.split("::", 1)
    try:
        frame = model.frame(instance, name)
    except ScenarioError as exc:
        raise ScenarioError(f"{where}.frame: {exc}") from None
    ctx = model.plant.CreateDefaultContext()
    X_WF = model.plant.CalcRelativeTransform(ctx, model.plant.world_frame(), frame)
    rpy = np.radians(pose.rpy_deg) if pose.rpy_deg is not None else np.zeros(3)
    return X_WF @ RigidTransform(RollPitchYaw(rpy), xyz)


class TransportPlanner:
    """Plans the transports of one scenario (see the module docstring).

    Building it loads the workcell model and the demonstration and learns the DMP (a few hundred
    ms); planning a transport then takes a fraction of a second.
    """

    def __init__(self, scenario: Scenario, *, demo: Demo | None = None,
                 timing_margin: float = TIMING_MARGIN):
        self.scenario = scenario
        #: Fraction every limit is shrunk by for the timing (:data:`TIMING_MARGIN`).
        self.timing_margin = float(timing_margin)
        try:
            self.model = build_workcell_model(scenario.directives, packages=scenario.packages)
        except ScenarioError as exc:
            message = str(exc) if str(exc).startswith("directives") else f"directives: {exc}"
            raise ScenarioError(f"{scenario.source}: {message}") from None
        missing = missing_station_frame(self.model.plant)
        if missing is not None:  # the execution needs it; refuse before anything is planned
            raise ScenarioError(
                f"{scenario.source}: directives: the scene has no frame {missing!r}, which the "
                "execution station needs"
            )
        self.plant = self.model.plant
        self.plant_context = self.plant.CreateDefaultContext()
        self.checker = make_collision_checker(
            self.model,
            edge_step_size_rad=scenario.collision.edge_step_size_rad,
            env_padding_m=scenario.collision.env_padding_m,
        )
        self.limits = self._limits()
        # Batched TCP kinematics for timing, verification and TCP path lengths (None: the model
        # has a joint it does not support, and Drake is called per sample instead).
        self.tcp_kinematics = BatchedFrameKinematics.build(self.plant, self.plant_context,
                                                    [self.model.tcp_frame])
        n = self.plant.num_positions(self.model.robot)
        # The demo's columns are the robot's positions in order; each sample within its range.
        ranges = list(zip(self.plant.GetPositionLowerLimits()[:n],
                          self.plant.GetPositionUpperLimits()[:n], strict=True))
        if demo is None:
            self.demo = load_demo(scenario.demo_path, joint_limits_rad=ranges)
        else:
            self.demo = demo
            check_joint_limits(demo.q, demo.joint_names, ranges, "demo")
        cfg = scenario.dmp
        self.dmp = Dmp.fit(
            self.demo.t_s, self.demo.q, n_basis=cfg.n_basis, alpha_y=cfg.alpha_y,
            beta_y=cfg.beta_y, alpha_x=cfg.alpha_x, formulation=cfg.formulation,
            **({} if cfg.smoothing_window_s is None
               else {"smoothing_window_s": cfg.smoothing_window_s}),
            joint_names=self.demo.joint_names,
            source=str(scenario.demo_path) if demo is None else "demo",
        )
        self._queries: dict[int, TransportQuery] = {}

    def _limits(self) -> SpeedLimits:
        lim = self.scenario.limits
        limits = speed_limits_from_plant(
            self.plant, self.model.robot,
            tcp_speed_m_s=lim.tcp_speed_m_s,
            tcp_speed_cap_m_s=lim.tcp_speed_cap_m_s,
            tcp_acceleration_m_s2=lim.tcp_acceleration_m_s2,
            joint_acceleration_rad_s2=(
                None if lim.joint_acceleration_rad_s2 is None
                else np.asarray(lim.joint_acceleration_rad_s2, float)
            ),
        )
        if lim.joint_velocity_fraction != 1.0:
            limits.joint_velocity_rad_s = limits.joint_velocity_rad_s * lim.joint_velocity_fraction
        return limits

    # -- queries --------------------------------------------------------------------------------
    def query(self, index: int) -> TransportQuery:
        """Start/goal configurations of transport ``index`` (0-based), cached."""
        if index in self._queries:
            return self._queries[index]
        transports = self.scenario.transports
        if not 0 <= index < len(transports):
            raise ScenarioError(
                f"transport {index + 1} does not exist; the scenario has {len(transports)}"
            )
        t = transports[index]
        where = f"{self.scenario.source}: transports[{index}]"
        name = t.name or f"transport_{index + 1}"
        q_start = self._end_config(t.q_start_deg, t.pick, self.demo.q[0], f"{where}.pick")
        q_goal = self._end_config(t.q_goal_deg, t.place, self.demo.q[-1], f"{where}.place")
        ends = (("start", q_start, "q_start_deg" if t.q_start_deg is not None else "pick"),
                ("goal", q_goal, "q_goal_deg" if t.q_goal_deg is not None else "place"))
        for label, q, given in ends:
            if not self.checker.CheckConfigCollisionFree(q):
                deg = np.round(np.degrees(q), 1).tolist()
                raise ScenarioError(
                    f"{where}.{given}: the {label} configuration {deg}° is in collision: "
                    f"{describe_collision(self.checker, q)}"
                )
        query = TransportQuery(index=index, name=name, q_start=q_start, q_goal=q_goal)
        self._queries[index] = query
        return query

    def _end_config(self, q_deg, pose: PoseConfig | None, seed: np.ndarray, where: str):
        if q_deg is not None:
            q = np.radians(np.asarray(q_deg, float))
            outside = joint_out_of_range(q, self.plant.GetPositionLowerLimits(),
                                         self.plant.GetPositionUpperLimits())
            if outside:
                raise ScenarioError(f"{where.rsplit('.', 1)[0]}: {outside}")
            return q
        assert pose is not None  # validated by the scenario loader
        X_WT = pose_from_config(self.model, pose, where)
        try:
            return solve_tcp_ik(self.plant, self.model.tcp_frame, X_WT, seed, what=where)
        except PlanningError as exc:
            raise ScenarioError(str(exc)) from None

    # -- paths ----------------------------------------------------------------------------------
    def dmp_path(self, q_start: np.ndarray, q_goal: np.ndarray) -> np.ndarray:
        """The DMP rollout's positions from ``q_start`` to ``q_goal`` (N × n, rad); see
        :func:`cowlift_drake.systems.dmp_generator.generate_path`. Only the positions are kept:
        the timing is redone within the speed limits."""
        try:
            return generate_path(self.dmp, q_start, q_goal,
                                 path_dt_s=self.scenario.dmp.path_dt_s)
        except CowliftError as exc:
            raise PlanningError(str(exc)) from None

    def plan(self, index: int, planner: str = "dmp", *, seed: int | None = None,
             require_collision_free: bool = True, bitrrt_config=None) -> PlannedTransport:
        """Plan transport ``index`` with ``planner`` ("dmp" or "bitrrt"); see the module docstring."""
        if planner not in PLANNERS:
            raise PlanningError(f"unknown planner {planner!r}; expected one of {PLANNERS}")
        query = self.query(index)
        t0 = time.perf_counter()
        info: dict = {}
        if planner == "dmp":
            path = self.dmp_path(query.q_start, query.q_goal)
            problem = self._repair_problem(path)
            # A path inside the padding at a repair check point collides: it is repaired
            # without being timed first. Any other is timed and checked as always.
            if problem is None or not problem.collides_at_checks():
                planned = self.finish(query, planner, path, t0, info,
                                      require_collision_free=False)
                if planned.collision.collision_free or problem is None:
                    if require_collision_free:  # (a free DMP path: exactly the unrepaired plan)
                        require_collision_free_report(planned.collision, query.name)
                    return planned
            path, info = self._repair(path, problem)
        else:
            path, info = self._bitrrt_path(query, seed, bitrrt_config)
        return self.finish(query, planner, path, t0, info, require_collision_free)

    def finish(self, query: TransportQuery, planner: str, path: np.ndarray, t0: float,
               info: dict, require_collision_free: bool = True) -> PlannedTransport:
        """Time, verify and collision-check a joint path (steps 3 and 4)."""
        timed = time_path(self.plant, self.plant_context, self.model.tcp_frame, path, self.limits,
                          margin=self.timing_margin, kinematics=self.tcp_kinematics)
        report = check_trajectory(self.checker, timed.trajectory)
        info = dict(info)
        info["tcp_path_length_m"] = self.tcp_path_length(path)
        info["tcp_speed_limit_m_s"] = self.limits.tcp_speed_m_s
        planned = PlannedTransport(
            query=query, planner=planner, path=path, timed=timed, collision=report,
            planning_time_s=time.perf_counter() - t0, info=info,
        )
        if require_collision_free:
            require_collision_free_report(report, query.name, failed_repair_note(info))
        return planned

    def _repair_problem(self, path: np.ndarray) -> RepairProblem | None:
        """The repair problem of a DMP path (``None`` with ``dmp.repair.enabled: false``)."""
        if not self.scenario.dmp.repair.enabled:
            return None
        return RepairProblem(self.checker, self.tcp_kinematics, self.tcp_positions, path,
                             self.scenario.dmp.repair, self.plant.GetPositionLowerLimits(),
                             self.plant.GetPositionUpperLimits())

    def _repair(self, path: np.ndarray, problem: RepairProblem) -> tuple[np.ndarray, dict]:
        """A DMP path that collides (at a check point of ``problem``, or in its timed plan),
        repaired (:mod:`cowlift_drake.planning.repair`); ``plan`` keeps a free one, or any with
        ``dmp.repair.enabled: false``, unchanged."""

        return repair_if_colliding(
            self.checker, self.tcp_kinematics, self.tcp_positions, path, self.scenario.dmp.repair,
            lower=self.plant.GetPositionLowerLimits(), upper=self.plant.GetPositionUpperLimits(),
            precheck=False, problem=problem)

    def _bitrrt_path(self, query: TransportQuery, seed: int | None, config):

        config = dataclasses.replace(config or BiTRRTConfig())  # never mutate the caller's
        if seed is not None:
            config.seed = seed
        result = plan_bitrrt(
            self.checker, query.q_start, query.q_goal,
            lower=self.plant.GetPositionLowerLimits(), upper=self.plant.GetPositionUpperLimits(),
            config=config,
        )
        return np.asarray(result.path), {"bitrrt": result}

    def tcp_positions(self, path: np.ndarray) -> np.ndarray:
        """TCP positions (m, world) along a joint path."""
        path = np.asarray(path, float)
        if self.tcp_kinematics is not None:
            return self.tcp_kinematics.evaluate(path)[0][0]
        out = np.empty((len(path), 3))
        for i, q in enumerate(path):
            self.plant.SetPositions(self.plant_context, q)
            out[i] = self.model.tcp_frame.CalcPoseInWorld(self.plant_context).translation()
        return out

    def tcp_path_length(self, path: np.ndarray) -> float:
        p = self.tcp_positions(path)
        return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def require_collision_free_report(report: CollisionReport, name: str, note: str = "") -> None:
    """Refuse a colliding plan (CollisionError naming the transport; ``note`` appended)."""
    try:
        require_collision_free(report)
    except PlanningError as exc:
        raise type(exc)(f"transport {name!r}: {exc}" + (f"; {note}" if note else "")) from None


def failed_repair_note(info: dict) -> str:
    """How far a failed DMP repair got ("" when none was tried or it succeeded)."""
    rep = info.get("repair")
    if not rep or rep["repaired"]:
        return ""

    return describe_failed_repair(rep)
