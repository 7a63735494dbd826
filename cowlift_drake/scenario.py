"""Scenarios: everything a user tunes, as YAML loaded into dataclasses.

A scenario is loaded with :func:`load_scenario`, which walks the YAML against the schema below
(so an unknown key, a duplicate key, a wrong type or a missing file is reported as
``<file>: <field.path>: <expected>``), builds it (Drake's ``yaml_load_typed`` for the model
directives) and checks it before anything runs: every numeric field against its documented
range (:data:`FIELD_RANGES`), the relations between fields (:func:`validate_scenario`: the speed
cap's margin :data:`MIN_CAP_MARGIN_FRACTION`, the σ slew limit against the TCP acceleration
limit, ...) and the robot model instance. The scene is given as Drake model directives
(``add_model``, ``add_weld``, ...; ``package://cowlift_models/...`` resolves to the shipped
``models/`` folder, ``package://<name>/...`` to a user's package listed in ``packages``).
Relative file paths (``demo``, ``packages``, the ``file`` of ``add_model`` / ``add_directives``)
resolve against the scenario file's folder — also when they come from ``--set`` — and those in
a directives file the scenario includes against that file's folder (:func:`_resolve_directives`).

Units: SI (m, s, rad, N) unless a field name says otherwise (``_deg``: degrees, used for
human-facing joint configurations and orientations).

Example (the shipped ``scenarios/cowl_lip_transport.yaml`` is the reference)::

    directives:
    - add_directives: {file: package://cowlift_models/workcell.dmd.yaml}
    demo: demos/cowl_lip_demo.csv
    dmp: {n_basis: 50, formulation: robust}
    transports:
    - name: section_1
      pick: {frame: table::pick_1}
      place: {frame: fixture::place_1}
    limits: {tcp_speed_m_s: 0.20}
"""

import dataclasses
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from pydrake.multibody.parsing import ModelDirective
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import GetIntegrationSchemes, SimulatorConfig

from cowlift_drake.errors import CowliftError, ScenarioError
from cowlift_drake.iso import ISO_10218_REDUCED_SPEED_M_S
from cowlift_drake.link.config import (
    HARDWARE_FIELD_RANGES,
    HardwareConfig,
    validate_hardware_config,
)
from cowlift_drake.obstacles import ObstacleConfig, obstacle_directives
from cowlift_drake.params import (
    ForceScalingParams,
    FtSensorParams,
    HumanParams,
    ProtectiveStopParams,
)
from cowlift_drake.scenario_files import resolve_directive_files, resolve_path
from cowlift_drake.schema import MIN_STEP, Overrides, Range, check_ranges, load_typed_yaml
from cowlift_drake.workcell import (
    ROBOT_INSTANCE,
    directive_model_instances,
)

#: The hard cap must exceed the nominal TCP speed by at least this fraction:
#: ``limits.tcp_speed_cap_m_s ≥ limits.tcp_speed_m_s × (1 + MIN_CAP_MARGIN_FRACTION)``. The
#: executed TCP speed can overshoot the nominal (the position loop's lag, a partner pushing the
#: part) and the cap must cover that overshoot; 10 % until the executed overshoot is measured.
MIN_CAP_MARGIN_FRACTION = 0.10

#: Relative tolerance of the σ-rate × nominal speed ≤ TCP acceleration check (rounding only).
_ACCELERATION_BOUND_RTOL = 1e-9


@dataclass
class RepairConfig:
    """The nearest collision-free path to a colliding DMP path (docs/planning.md).

    ``enabled``: repair (true) or refuse (false) a DMP path that collides or comes within
    ``collision.env_padding_m``. ``margin_m``: extra clearance (m) beyond the padding the
    optimizer asks for at its check points (the dense re-check decides). ``n_knots``: knots of
    the displacement spline; ``check_stride``: as many check points as every k-th DMP sample
    would give, spread evenly in the path's arc length s.
    ``max_joint_deviation_rad``: bound of each joint's displacement from the DMP path (rad);
    ``max_mean_height_change_m``: bound of the change of the path's mean TCP height (m; a
    collision-free repair beyond it is refused).
    ``weight_joint`` (1/rad²), ``weight_tcp`` (1/m²), ``weight_height`` (1/m²) and
    ``weight_smooth`` (1/rad²): the cost's weights (see the module). ``max_iterations`` of the
    sequential QP, ``refine_iterations`` steps it may take after its first collision-free point
    (each brings the path closer to the DMP path; fewer plan faster), and ``time_limit_s`` of
    the whole repair (s of the planning thread's CPU time, not of the wall clock: a loaded
    machine or a busy Dask worker then gets the same repair as a quiet one).
    """

    enabled: bool = True
    margin_m: float = 0.01
    n_knots: int = 16
    check_stride: int = 12
    max_joint_deviation_rad: float = 1.5
    max_mean_height_change_m: float = 0.05
    weight_joint: float = 1.0
    weight_tcp: float = 20.0
    weight_height: float = 40.0
    weight_smooth: float = 50.0
    max_iterations: int = 40
    refine_iterations: int = 3
    time_limit_s: float = 5.0


@dataclass
class DmpConfig:
    """DMP parameters (see :mod:`cowlift_drake.dmp.primitive`).

    ``alpha_x``/``beta_y`` of ``None`` take the DMP module's defaults (x(T) ≈ 0.01, β_y = α_y/4).
    ``path_dt_s`` is the time step of the rollout whose *path* is kept (the timing is redone).
    """

    n_basis: int = 50
    alpha_y: float = 25.0
    beta_y: float | None = None
    alpha_x: float | None = None
    formulation: str = "robust"
    smoothing_window_s: float | None = None
    path_dt_s: float = 0.01
    #: Repair of a colliding DMP path (:mod:`cowlift_drake.planning.repair`); only used when the
    #: DMP path collides, so a cell whose DMP paths are free plans exactly as without it.
    repair: RepairConfig = field(default_factory=RepairConfig)


@dataclass
class PoseConfig:
    """A TCP pose in the world: a named model frame (``"table::pick_1"``) and/or an explicit pose.

    With ``frame`` set, ``xyz``/``rpy_deg`` (default zero) are an offset expressed in that frame;
    without it they are the pose in world (``rpy_deg`` defaults to gripper pointing down).
    """

    frame: str | None = None
    xyz: list[float] | None = None
    rpy_deg: list[float] | None = None


@dataclass
class TransportConfig:
    """One collaborative transport: from a pick pose above the table to a place pose.

    Either poses (``pick``/``place``, solved by IK seeded from the demo's start/goal) or joint
    configurations (``q_start_deg``/``q_goal_deg``) may be given; a joint configuration wins.
    """

    name: str = ""
    pick: PoseConfig | None = None
    place: PoseConfig | None = None
    q_start_deg: list[float] | None = None
    q_goal_deg: list[float] | None = None


@dataclass
class LimitsConfig:
    """Speed limits. Joint velocity limits come from the robot model (datasheet), scaled by
    ``joint_velocity_fraction``; ``joint_acceleration_rad_s2`` of ``None`` takes the timing module's
    documented default. TCP speed: ``tcp_speed_m_s`` is the nominal speed the timing targets,
    ``tcp_speed_cap_m_s`` the hard cap (≤ 0.25 m/s, ISO 10218 reduced speed)."""

    tcp_speed_m_s: float = 0.20
    tcp_speed_cap_m_s: float = ISO_10218_REDUCED_SPEED_M_S
    tcp_acceleration_m_s2: float = 0.5
    joint_velocity_fraction: float = 1.0
    joint_acceleration_rad_s2: list[float] | None = None


@dataclass
class CollisionConfig:
    """Collision checking of planned paths (Drake's SceneGraphCollisionChecker)."""

    edge_step_size_rad: float = 0.01
    env_padding_m: float = 0.0


@dataclass
class DriverConfig:
    """Simulated joint-position driver: the plant's implicit PD per actuator plus gravity
    feed-forward. Gains in N·m/rad and N·m·s/rad, one per joint.

    The damping stands for an industrial servo's stiff velocity loop (the PD's desired velocity
    is the command's derivative, so damping adds no lag). It sets how fast a partner's push can
    move the arm on top of its command: a force step ΔF at the part deflects the position loop,
    and the deflection's rate adds to the TCP speed, ≈ ΔF/c for a joint damping c. Measured on
    the default transport in ``dmp`` (σ ≡ 1, benchmarks/safety_margin.py): with the earlier
    damping (1/20 of these values) a 40 N step push along the motion added 0.018 m/s (9 %) and a
    120 N one 0.055 m/s; with these the executed speed stays within 4 % of the plan for any step
    or square-wave push up to 250 N that does not overpower a joint.
    """

    kp: list[float] = field(
        default_factory=lambda: [2.0e5, 2.0e5, 1.0e5, 2.0e4, 2.0e4, 1.0e4]
    )
    kd: list[float] = field(
        default_factory=lambda: [8.0e4, 8.0e4, 4.0e4, 8.0e3, 8.0e3, 4.0e3]
    )
    gravity_feedforward: bool = True


@dataclass
class SimulationConfig:
    """Loop settings: controller period (250 Hz default), scaling period, duration limit.

    The plant's own settings (its discrete step among them) are the ``plant:`` section, Drake's
    ``MultibodyPlantConfig``; the simulator's, the ``simulator:`` section (``SimulatorConfig``).

    ``scaling_period_s`` (10 ms) is the period of the velocity-scaling law (force → σ, on the
    simulated and on the real robot): the FT 300 streams at 100 Hz, so each reading is used once;
    the trajectory source still advances ``s`` every controller period with the latest σ (held
    between samples of the law).

    ``time_step_s`` is the former name of ``plant.time_step``, still read from older scenario
    files: :func:`load_scenario` moves it into ``plant.time_step`` (refusing a file that gives
    both with different values) and leaves it ``None``, so the plant step has one home.
    """

    time_step_s: float | None = None
    controller_period_s: float = 0.004
    scaling_period_s: float = 0.01
    duration_limit_s: float = 60.0
    log_period_s: float = 0.01


@dataclass
class WrenchCompensationConfig:
    """What is removed from the wrist reading before it reaches the sigmoid.

    The payload (gripper + part: mass and centre of mass) is taken from the robot model unless
    measured values are given (``cowlift calibrate-ft`` writes them):

    - ``payload_mass_kg`` (``None``: the model's gripper + part mass): the measured mass the
      sensor carries, kg.
    - ``payload_com_m`` (``None``: the model's): its measured centre of mass in the model's
      sensor frame, m. Each of the two falls back to the model on its own.

    ``support_force_W_N`` is the share of the part's weight the partner is expected to carry
    (world frame, N; default half of the 6 kg lip, upward): a force they apply, but not an intent
    to move. ``bias`` is the sensor's tare ([τ; f] in the sensor frame, N·m and N).
    """

    support_force_W_N: list[float] = field(default_factory=lambda: [0.0, 0.0, 29.43])
    bias: list[float] = field(default_factory=lambda: [0.0] * 6)
    payload_mass_kg: float | None = None
    payload_com_m: list[float] | None = None


#: The simulated station's ways of attaching the part (``station.grasp``).
GRASP_MODELS = ("weld", "constraint")


@dataclass
class StationConfig:
    """The simulated station's part attachment and gripper (docs/hardware.md, "The gripper in
    simulation"; the hardware station ignores this section: its model stays welded).

    - ``grasp`` (``"weld"`` when omitted; the default scenario sets ``"constraint"``):
      ``"weld"``: the part is welded to ``gripper::tcp`` as the directives say, and a simulated
      transport is the carry alone. ``"constraint"``: that weld is removed, the lip is a free body attached by
      SAP weld constraints (the gripper's, active while the fingers hold it; the table's support
      at the pick; the fixture's clamps at the place), and a simulated transport is grasp →
      carry → release, as ``cowlift run --hardware --gripper``.
    - ``part_grasp_width_mm`` (40 mm): the width of the lip's flange between the fingers, where
      a closing simulated 2F-140 stops with an object detected; ``0``: nothing between the
      fingers (they close to 0 mm and the grasp finds no object). Below
      ``hardware.gripper.stroke_mm``.
    - ``step_timeout_s`` (5 s, simulated time): a grasp or release whose fingers have not
      stopped within this is an error.
    - ``grasp_settle_s`` (0.2 s, simulated time): how long the robot stands still after the
      grasp before the carry starts: the arm takes the part's weight off the table (its gravity
      feed-forward carries the part throughout, like a controller's fixed payload setting, so
      before the grasp the arm stands about 0.3 mm high) and the reading settles.
    """

    grasp: str = "weld"
    part_grasp_width_mm: float = 40.0
    step_timeout_s: float = 5.0
    grasp_settle_s: float = 0.2


@dataclass
class Scenario:
    """The whole scenario (see the module docstring).

    Every YAML key is a field below, except ``source`` (set by :func:`load_scenario` to the
    file's path; a ``source:`` key in a file is refused as an unknown key). Every numeric field
    has the range given in :data:`FIELD_RANGES`, checked at load time with the relations of
    :func:`validate_scenario`.
    """

    directives: list[ModelDirective] = field(default_factory=list)
    #: The user's own model packages: ``package.xml`` paths (relative to the scenario's
    #: folder), registered with Drake's ``PackageMap`` so ``package://<name>/...`` works in the
    #: directives and in the model files. A package named ``cowlift_models`` (the shipped one),
    #: ``drake`` or ``drake_models``, or two with one name, is refused. Made absolute by
    #: :func:`load_scenario`.
    packages: list[str] = field(default_factory=list)
    robot_model_instance: str = "crx25ia"
    demo: str = ""
    dmp: DmpConfig = field(default_factory=DmpConfig)
    transports: list[TransportConfig] = field(default_factory=list)
    #: Boxes, cylinders and spheres welded to the world (:mod:`cowlift_drake.obstacles`),
    #: appended to ``directives`` by :func:`load_scenario`.
    obstacles: list[ObstacleConfig] = field(default_factory=list)
    limits: LimitsConfig = field(default_factory=LimitsConfig)
    collision: CollisionConfig = field(default_factory=CollisionConfig)
    driver: DriverConfig = field(default_factory=DriverConfig)
    simulation: SimulationConfig = field(default_factory=SimulationConfig)
    #: The simulated robot's plant (Drake's ``MultibodyPlantConfig``, applied by
    #: ``AddMultibodyPlant``; the simulated station and ``driver-sim``). A ``plant:`` section
    #: changes only the keys it gives. Scenario defaults: ``time_step: 0.004`` (the controller
    #: period: the joint PD is implicit in Drake's SAP solver, so the stiff position loop is
    #: stable at that step, and the tracking error, ≈ 2 mrad at the joints, is the same as with
    #: 1 ms while the simulation runs ~3× faster) and ``discrete_contact_approximation:
    #: lagged``; the rest Drake's defaults. The step must be discrete (> 0) and the
    #: approximation one of SAP's (``sap``, ``similar``, ``lagged``), which the implicit joint PD
    #: needs.
    plant: MultibodyPlantConfig = field(default_factory=lambda: MultibodyPlantConfig(
        time_step=0.004, discrete_contact_approximation="lagged"))
    #: The simulator (Drake's ``SimulatorConfig``, applied with ``ApplySimulatorConfig``; the
    #: defaults are Drake's). ``cowlift run`` simulates as fast as it can unless
    #: ``target_realtime_rate`` is set; processes that talk to hardware (``run --hardware``,
    #: ``driver-sim``, the bridges) always run at 1.0 (real time), whatever it says.
    simulator: SimulatorConfig = field(default_factory=SimulatorConfig)
    #: The paper's velocity scaling law σ = 1/(1 + exp(−m f·t̂)) and its documented options.
    #: Scenario default: σ slew-limited to 2.5 /s (= TCP acceleration 0.5 m/s² / nominal speed
    #: 0.20 m/s, so σ alone never asks for more than the TCP acceleration limit) and ρ low-passed
    #: with τ = 0.05 s. Without them the loop force → σ → acceleration → payload inertia seen by
    #: the wrist sensor → force oscillates (σ jumps 0 ↔ 1 in one tick); with them off it is the
    #: paper's law exactly (``sigma_rate_limit_per_s: .inf``, ``lowpass_tau_s: 0``), which loads
    #: only with ``paper_exact_simulation_only: true`` (refused by ``cowlift run --hardware``).
    #: A ``velocity_scaling:`` section changes only the keys it gives; the others keep these.
    velocity_scaling: ForceScalingParams = field(
        default_factory=lambda: ForceScalingParams(sigma_rate_limit_per_s=2.5, lowpass_tau_s=0.05)
    )
    wrench_compensation: WrenchCompensationConfig = field(
        default_factory=WrenchCompensationConfig
    )
    #: The protective stop on the measured motion (systems/protective_stop.py; README "Safety").
    safety: ProtectiveStopParams = field(default_factory=ProtectiveStopParams)
    #: The simulated partner (ignored on hardware).
    human: HumanParams = field(default_factory=HumanParams)
    #: The simulated FT 300 (sampling, resolution, noise, range).
    ft_sensor: FtSensorParams = field(default_factory=FtSensorParams)
    #: The LCM interface to a robot bridge (``MakeStation(..., hardware=True)``, docs/hardware.md).
    hardware: HardwareConfig = field(default_factory=HardwareConfig)
    #: The simulated station's part attachment and gripper model (``grasp: weld`` by default).
    station: StationConfig = field(default_factory=StationConfig)
    #: Set by :func:`load_scenario`: the file the scenario came from. Not a YAML field: a
    #: ``source:`` key in a file is refused as an unknown key.
    source: str = field(default="", metadata={
        "yaml": False, "why": "set by load_scenario to the file's own path, not a YAML field"})

    @property
    def base_dir(self) -> Path:
        return Path(self.source).parent if self.source else Path.cwd()

    @property
    def demo_path(self) -> Path:
        return resolve_path(self.demo, self.base_dir)


_POS = Range(lo=0.0, lo_strict=True)
_NONNEG = Range(lo=0.0)
_FRACTION = Range(lo=0.0, hi=1.0, lo_strict=True)
_SEED = Range(lo=0, hi=2**63 - 1, integer=True, why="a 64-bit seed")


def _period(hi: float, why: str = "") -> Range:
    return Range(lo=MIN_STEP, hi=hi, why=why)


#: The documented range of every numeric field of a scenario, keyed by field path (list items:
#: ``[]``; lists: the range of each item, and ``length`` where it is fixed; joint vectors have
#: one item per robot joint, checked by :func:`validate_scenario`). A numeric field missing
#: here must still be finite. Relations between fields (nominal speed vs cap, slew limit vs
#: acceleration, timeouts vs periods, ...) are checked by :func:`validate_scenario`.
FIELD_RANGES: dict[str, Range] = {
    # dmp: basis count, gains (1/s), smoothing window and rollout step (s)
    "dmp.n_basis": Range(lo=2, hi=1000, integer=True,
                         why="the widths use neighbouring centres; more over-fit any demo"),
    "dmp.alpha_y": _POS,
    "dmp.beta_y": _POS,
    "dmp.alpha_x": Range(lo=0.0, hi=50.0, lo_strict=True,
                         why="x(T) = e^(−α_x); beyond 50 the basis centres underflow"),
    "dmp.smoothing_window_s": Range(lo=0.0, hi=2.0,
                                    why="a longer window smooths the motion itself away"),
    "dmp.path_dt_s": _period(0.1, "a coarser rollout loses the path's shape"),
    # dmp.repair (m, count, rad, weights, s)
    "dmp.repair.margin_m": Range(lo=0.0, hi=0.2),
    "dmp.repair.n_knots": Range(lo=4, hi=200, integer=True),
    "dmp.repair.check_stride": Range(lo=1, hi=50, integer=True),
    "dmp.repair.max_joint_deviation_rad": Range(lo=0.0, hi=math.pi, lo_strict=True),
    "dmp.repair.max_mean_height_change_m": Range(lo=0.0, hi=2.0, lo_strict=True),
    "dmp.repair.weight_joint": _NONNEG,
    "dmp.repair.weight_tcp": _NONNEG,
    "dmp.repair.weight_height": _NONNEG,
    "dmp.repair.weight_smooth": _POS,
    "dmp.repair.max_iterations": Range(lo=1, hi=1000, integer=True),
    "dmp.repair.refine_iterations": Range(lo=0, hi=1000, integer=True),
    "dmp.repair.time_limit_s": Range(lo=0.0, hi=600.0, lo_strict=True),
    # transports: poses (m, degrees) and joint configurations (degrees; joint limits are the
    # robot model's, checked by the planner)
    "transports[].pick.xyz": Range(length=3),
    "transports[].pick.rpy_deg": Range(length=3),
    "transports[].place.xyz": Range(length=3),
    "transports[].place.rpy_deg": Range(length=3),
    "transports[].q_start_deg": Range(),
    "transports[].q_goal_deg": Range(),
    # obstacles: shape sizes (m; the count per shape is checked by obstacles.check_obstacles),
    # centre (m) and orientation (degrees) in world
    "obstacles[].size": Range(lo=0.0, hi=20.0, lo_strict=True, why="a shape within the cell"),
    "obstacles[].xyz": Range(length=3),
    "obstacles[].rpy_deg": Range(length=3),
    # limits (m/s, m/s², fraction, rad/s²)
    "limits.tcp_speed_m_s": Range(lo=0.01, why="a slower transport takes minutes"),
    "limits.tcp_speed_cap_m_s": Range(lo=0.0, hi=ISO_10218_REDUCED_SPEED_M_S, lo_strict=True,
                                      why="the ISO 10218 reduced speed; refusing"),
    "limits.tcp_acceleration_m_s2": Range(lo=0.01, why="a lower one takes minutes to start"),
    "limits.joint_velocity_fraction": Range(lo=0.01, hi=1.0),
    "limits.joint_acceleration_rad_s2": Range(lo=0.01),
    # collision (rad, m)
    "collision.edge_step_size_rad": _period(
        0.05, "collision samples farther apart can step over an obstacle"),
    "collision.env_padding_m": Range(lo=0.0, hi=0.5),
    # driver gains (N·m/rad, N·m·s/rad; one per joint)
    "driver.kp": Range(lo=0.0, lo_strict=True, why="a joint without stiffness is not driven"),
    "driver.kd": _NONNEG,
    # simulation (s)
    "simulation.time_step_s": _period(0.01, "the stiff joint driver is tested up to 4 ms"),
    # plant.* and simulator.* (Drake structs) are checked by _check_drake_sections
    "simulation.controller_period_s": _period(0.1),
    "simulation.scaling_period_s": _period(0.1),
    "simulation.duration_limit_s": _period(3600.0),
    "simulation.log_period_s": _period(1.0),
    # velocity_scaling (1/N, N, s, 1/s, 1, m/s, N, s)
    "velocity_scaling.slope_per_N": _POS,
    "velocity_scaling.deadband_N": _NONNEG,
    "velocity_scaling.lowpass_tau_s": Range(lo=0.0, why="0 = off"),
    "velocity_scaling.sigma_rate_limit_per_s": Range(lo=0.0, lo_strict=True, inf_ok=True),
    "velocity_scaling.sigma_max": Range(lo=0.0, hi=1.0, lo_strict=True,
                                        why="the paper never runs faster than nominal"),
    "velocity_scaling.rest_speed_m_s": _NONNEG,
    "velocity_scaling.force_limit_N": _POS,
    "velocity_scaling.fault_hold_s": _NONNEG,
    # wrench_compensation (N; [τ; f] in N·m and N)
    "wrench_compensation.support_force_W_N": Range(length=3),
    "wrench_compensation.bias": Range(length=6),
    "wrench_compensation.payload_mass_kg": Range(lo=0.0, lo_strict=True, hi=100.0,
                                                 why="what a wrist sensor can carry"),
    "wrench_compensation.payload_com_m": Range(lo=-1.0, hi=1.0, length=3,
                                               why="within 1 m of the sensor"),
    # human (see HumanParams: rates 1, s, m, N/m, N·s/m, N, Hz)
    "human.pace": _NONNEG,
    "human.ready_time_s": _NONNEG,
    "human.ramp_time_s": _POS,
    "human.placement_distance_m": _POS,
    "human.placement_pace": Range(lo=0.0, hi=1.0),
    "human.max_lead_m": _POS,
    "human.stiffness_N_m": _NONNEG,
    "human.damping_N_s_m": _NONNEG,
    "human.reaction_delay_s": Range(lo=0.0, hi=2.0, why="a person reacts within 2 s"),
    "human.force_noise_N": _NONNEG,
    "human.tremor_amplitude_N": _NONNEG,
    "human.tremor_frequency_hz": _NONNEG,
    "human.carried_weight_N": _NONNEG,
    "human.pull_back_N": _NONNEG,
    "human.max_force_N": _POS,
    "human.period_s": _period(0.1),
    "human.seed": _SEED,
    # ft_sensor (s, N, N·m; offset [τ; f])
    "ft_sensor.period_s": _period(0.1),
    "ft_sensor.force_resolution_N": _NONNEG,
    "ft_sensor.torque_resolution_Nm": _NONNEG,
    "ft_sensor.force_noise_N": _NONNEG,
    "ft_sensor.torque_noise_Nm": _NONNEG,
    "ft_sensor.force_range_N": _POS,
    "ft_sensor.torque_range_Nm": _POS,
    "ft_sensor.offset": Range(length=6),
    "ft_sensor.seed": _SEED,
    "ft_sensor.mounting_rpy_deg": Range(lo=-180.0, hi=180.0, length=3,
                                        why="roll, pitch, yaw in degrees"),
    "station.part_grasp_width_mm": _NONNEG,
    "station.step_timeout_s": _POS,
    "station.grasp_settle_s": Range(lo=0.0, hi=5.0),
    # hardware (see HardwareConfig: s, fraction, N, N·m, rad, ports, mm, degrees)
    **{f"hardware.{key}": rule for key, rule in HARDWARE_FIELD_RANGES.items()},
    # safety: the protective stop on the measured motion (systems/protective_stop.py)
    "safety.tracking_error_rad": Range(lo=0.0, hi=0.5, lo_strict=True,
                                       why="a bound on a joint's tracking error (rad)"),
    "safety.overspeed_margin_fraction": Range(lo=0.0, hi=0.25),
    "safety.overspeed_time_s": Range(lo=0.0, hi=0.2, why="a sustained overspeed must trip fast"),
    "safety.stop_time_min_s": Range(lo=0.0, hi=2.0),
    "safety.stop_jerk_rad_s3": _POS,
    "safety.monitor_period_s": _period(0.02, why="the stop must see the motion at least at 50 Hz"),
    "safety.hardware_command_lag_s": Range(lo=0.0, hi=1.0),
}


#: A transport name: it becomes part of output file and folder names.
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")


def _vector(value: list[float] | None, n: int, where: str) -> None:
    if value is not None and len(value) != n:
        raise ValueError(f"{where}: expected {n} numbers, got {len(value)}")


def _check_speed_limits(s: Scenario) -> None:
    """Limits that would defeat the safety margins: nominal TCP speed vs the hard cap, and the
    σ slew limit vs the TCP acceleration limit."""
    lim, vs = s.limits, s.velocity_scaling
    if lim.tcp_speed_m_s > lim.tcp_speed_cap_m_s:
        raise ValueError(
            f"limits.tcp_speed_m_s: {lim.tcp_speed_m_s} m/s is above the cap "
            f"limits.tcp_speed_cap_m_s = {lim.tcp_speed_cap_m_s} m/s"
        )
    highest = lim.tcp_speed_cap_m_s / (1.0 + MIN_CAP_MARGIN_FRACTION)
    if lim.tcp_speed_m_s > highest * (1.0 + 1e-12):
        raise ValueError(
            f"limits.tcp_speed_m_s: {lim.tcp_speed_m_s} m/s is within "
            f"{MIN_CAP_MARGIN_FRACTION * 100:g} % of the cap limits.tcp_speed_cap_m_s = "
            f"{lim.tcp_speed_cap_m_s} m/s; expected at most {highest:.4f} m/s (cap ≥ nominal × "
            f"{1 + MIN_CAP_MARGIN_FRACTION:g}): the executed TCP speed can overshoot the nominal "
            "under a pushing partner, and the cap must cover that"
        )
    if vs.paper_exact_simulation_only:
        return
    rate = vs.sigma_rate_limit_per_s
    highest_rate = lim.tcp_acceleration_m_s2 / lim.tcp_speed_m_s
    switch = ("or set velocity_scaling.paper_exact_simulation_only: true for the paper's law "
              "exactly (simulation only)")
    if not math.isfinite(rate):
        raise ValueError(
            f"velocity_scaling.sigma_rate_limit_per_s: {rate} (no slew limit) lets σ jump 0 → 1 "
            f"in one sample and ask for more than limits.tcp_acceleration_m_s2 = "
            f"{lim.tcp_acceleration_m_s2} m/s²; expected at most {highest_rate:.4g} /s "
            f"(= tcp_acceleration_m_s2 / tcp_speed_m_s), {switch}"
        )
    if rate * lim.tcp_speed_m_s > lim.tcp_acceleration_m_s2 * (1.0 + _ACCELERATION_BOUND_RTOL):
        raise ValueError(
            f"velocity_scaling.sigma_rate_limit_per_s: {rate} /s × limits.tcp_speed_m_s = "
            f"{lim.tcp_speed_m_s} m/s asks for {rate * lim.tcp_speed_m_s:.4g} m/s², more than "
            f"limits.tcp_acceleration_m_s2 = {lim.tcp_acceleration_m_s2} m/s²; expected at most "
            f"{highest_rate:.4g} /s (= tcp_acceleration_m_s2 / tcp_speed_m_s), {switch}"
        )


#: Plant step range (s): discrete (the implicit joint PD needs SAP), at most 10 ms (the stiff
#: joint driver is tested up to 4 ms).
PLANT_TIME_STEP_RANGE = _period(0.01, "a discrete step; the stiff joint driver is tested up to 4 ms")
#: Discrete contact approximations that support the implicit joint PD (Drake's SAP family).
SAP_APPROXIMATIONS = ("sap", "similar", "lagged")


def _check_drake_sections(s: Scenario) -> None:
    """``plant:`` and ``simulator:`` values Drake would only refuse when the diagram is built
    or the simulator configured (or not at all)."""
    problem = PLANT_TIME_STEP_RANGE.error(s.plant.time_step)
    if problem:
        raise ValueError(f"plant.time_step: {problem}")
    if s.plant.discrete_contact_approximation not in SAP_APPROXIMATIONS:
        raise ValueError(
            f"plant.discrete_contact_approximation: {s.plant.discrete_contact_approximation!r}: "
            f"expected one of {list(SAP_APPROXIMATIONS)} (the joint driver's implicit PD needs "
            "Drake's SAP solver)"
        )
    for name in ("penetration_allowance", "stiction_tolerance", "sap_near_rigid_threshold"):
        problem = _NONNEG.error(getattr(s.plant, name))
        if problem:
            raise ValueError(f"plant.{name}: {problem}")
    sim = s.simulator
    if sim.integration_scheme not in GetIntegrationSchemes():
        raise ValueError(
            f"simulator.integration_scheme: {sim.integration_scheme!r}: expected one of "
            f"{GetIntegrationSchemes()}"
        )
    for name, rule in (("max_step_size", _POS), ("accuracy", _POS),
                       ("target_realtime_rate", _NONNEG), ("start_time", _NONNEG)):
        problem = rule.error(getattr(sim, name))
        if problem:
            raise ValueError(f"simulator.{name}: {problem}")


def fold_legacy_time_step(s: Scenario) -> None:
    """Move the former ``simulation.time_step_s`` into ``plant.time_step`` (in place).

    Refused when the plant section gives another step too (which one would win is a guess)."""
    legacy = s.simulation.time_step_s
    if legacy is None:
        return
    default = Scenario.__dataclass_fields__["plant"].default_factory().time_step
    if s.plant.time_step not in (default, legacy):
        raise ValueError(
            f"simulation.time_step_s: {legacy} s and plant.time_step: {s.plant.time_step} s "
            "both give the plant step; keep plant.time_step only (simulation.time_step_s is "
            "its former name)"
        )
    s.plant.time_step = float(legacy)
    s.simulation.time_step_s = None


def validate_scenario(s: Scenario, n_joints: int = 6) -> None:
    """Check values the schema cannot (ranges, lengths, relations, files); raise
    ``ValueError("<field.path>: ...")``.

    Every numeric field against :data:`FIELD_RANGES` (finite, sign, bounds, list lengths), the
    joint vectors' lengths (``n_joints``), then the relations: a transport's ends, the speed
    limits' safety margins (:data:`MIN_CAP_MARGIN_FRACTION`; the σ slew limit times the nominal
    speed within the TCP acceleration limit unless ``velocity_scaling.paper_exact_simulation_only``),
    the deadband below the force limit, the tare within the sensor's range, the hardware
    section's timeouts vs periods, and the demonstration file.
    """
    if not s.transports:
        raise ValueError("transports: expected at least one transport")
    for i, t in enumerate(s.transports):
        where = f"transports[{i}]"
        _vector(t.q_start_deg, n_joints, f"{where}.q_start_deg")
        _vector(t.q_goal_deg, n_joints, f"{where}.q_goal_deg")
        for end in ("pick", "place"):
            pose: PoseConfig | None = getattr(t, end)
            if pose is not None:
                _vector(pose.xyz, 3, f"{where}.{end}.xyz")
                _vector(pose.rpy_deg, 3, f"{where}.{end}.rpy_deg")
    _vector(s.limits.joint_acceleration_rad_s2, n_joints, "limits.joint_acceleration_rad_s2")
    _vector(s.driver.kp, n_joints, "driver.kp")
    _vector(s.driver.kd, n_joints, "driver.kd")
    _vector(s.safety.tracking_error_rad, n_joints, "safety.tracking_error_rad")
    check_ranges(s, FIELD_RANGES)
    if s.simulation.time_step_s is not None:
        raise ValueError(
            "simulation.time_step_s: the former name of plant.time_step; set plant.time_step "
            "(load_scenario moves it from older files)"
        )
    if s.dmp.formulation not in ("paper", "robust"):
        raise ValueError(
            f"dmp.formulation: expected 'paper' or 'robust', got {s.dmp.formulation!r}"
        )

    names: dict[str, int] = {}
    for i, t in enumerate(s.transports):
        where = f"transports[{i}]"
        if t.name and not _NAME_RE.match(t.name):
            raise ValueError(
                f"{where}.name: {t.name!r}: expected letters, digits, '_', '-' or '.', starting "
                "with a letter or digit (it names the output files)"
            )
        name = t.name or f"transport_{i + 1}"
        if name in names:
            raise ValueError(
                f"{where}.name: {name!r} is also transports[{names[name]}]'s name; names must "
                "differ (each transport writes its own output folder)"
            )
        names[name] = i
        if t.q_start_deg is None and t.pick is None:
            raise ValueError(f"{where}: give either pick or q_start_deg")
        if t.q_goal_deg is None and t.place is None:
            raise ValueError(f"{where}: give either place or q_goal_deg")
        for end in ("pick", "place"):
            pose = getattr(t, end)
            if pose is not None and pose.frame is None and pose.xyz is None:
                raise ValueError(f"{where}.{end}: give a frame, an xyz position or both")

    _check_speed_limits(s)
    _check_drake_sections(s)

    vs = s.velocity_scaling
    if vs.deadband_N >= vs.force_limit_N:
        raise ValueError(
            f"velocity_scaling.deadband_N: {vs.deadband_N} N is not below "
            f"velocity_scaling.force_limit_N = {vs.force_limit_N} N: no force would ever count"
        )
    ft = s.ft_sensor
    for i, b in enumerate(s.wrench_compensation.bias):
        limit, name = ((ft.torque_range_Nm, "torque_range_Nm") if i < 3
                       else (ft.force_range_N, "force_range_N"))
        if abs(b) > limit:
            raise ValueError(
                f"wrench_compensation.bias[{i}]: {b} is beyond the sensor's range "
                f"ft_sensor.{name} = {limit}: a tare must be a reading the sensor can give"
            )
    try:
        s.human.validate()
    except CowliftError as exc:
        raise ValueError(str(exc).replace("HumanParams.", "human.", 1)) from None
    try:
        s.safety.validate()
    except CowliftError as exc:
        raise ValueError(str(exc)) from None
    try:
        validate_hardware_config(s.hardware, duration_limit_s=s.simulation.duration_limit_s)
    except ScenarioError as exc:
        raise ValueError(str(exc)) from None

    st = s.station
    if st.grasp not in GRASP_MODELS:
        raise ValueError(f"station.grasp: expected one of {list(GRASP_MODELS)}, got {st.grasp!r}")
    if st.part_grasp_width_mm >= s.hardware.gripper.stroke_mm:
        raise ValueError(
            f"station.part_grasp_width_mm: {st.part_grasp_width_mm} mm is not below "
            f"hardware.gripper.stroke_mm = {s.hardware.gripper.stroke_mm} mm: the open fingers "
            "would not clear the part")

    if not s.demo:
        raise ValueError("demo: expected the path of a demonstration CSV file")
    if not s.demo_path.is_file():
        raise ValueError(f"demo: file {s.demo_path} does not exist")


def load_scenario(filename: str | Path, *, overrides: Overrides | None = None) -> Scenario:
    """Load and validate a scenario file; errors are :class:`ScenarioError` naming file+field.

    ``overrides`` layer changes over the file, as Drake's ``--scenario_text``: a list of
    ``"key.path=value"`` strings (``cowlift ... --set``; the value is YAML) or a mapping
    ``{"key.path": value}``, e.g. ``["limits.tcp_speed_m_s=0.15",
    "transports[1].place.frame=world"]`` (list indices 0-based, as in error messages). They are
    applied to the raw YAML before the schema and range checks, so a bad value is refused
    naming its field; a key path that names no field is refused naming the override.
    """
    path = Path(filename).resolve()
    scenario: Scenario = load_typed_yaml(Scenario, path, overrides=overrides)
    scenario.source = str(path)
    if not scenario.directives:
        raise ScenarioError(f"{path}: directives: expected at least one model directive")
    resolve_directive_files(scenario)
    try:
        check_ranges(scenario.simulation, FIELD_RANGES, "simulation")
        fold_legacy_time_step(scenario)
        validate_scenario(scenario)
        _check_robot_instance(scenario)
        # Obstacles: checked after the ranges, appended as (absolute file://) directives.
        scenario.directives = scenario.directives + obstacle_directives(scenario.obstacles)
    except ValueError as exc:
        raise ScenarioError(f"{path}: {exc}") from None
    return scenario


def _check_robot_instance(scenario: Scenario) -> None:
    """``robot_model_instance`` must be a model instance the directives add, and the one the
    planner moves (:data:`cowlift_drake.workcell.ROBOT_INSTANCE`): otherwise the plan and the
    station would drive different models. Checked from the directives alone (no model file is
    parsed); frames inside the models are checked when the planner builds the workcell."""

    name = scenario.robot_model_instance
    instances = directive_model_instances(scenario.directives, scenario.packages)
    if instances is not None and name not in instances:
        raise ValueError(
            f"robot_model_instance: {name!r}: expected a model instance the directives add "
            f"(they add {sorted(instances)})"
        )
    if name != ROBOT_INSTANCE:
        raise ValueError(
            f"robot_model_instance: {name!r}: expected {ROBOT_INSTANCE!r}, the robot the "
            "planner's workcell model moves (the plan and the station must drive one model)"
        )


def replace(scenario: Scenario, **changes) -> Scenario:
    """A copy of ``scenario`` with top-level fields replaced (``dataclasses.replace``)."""
    return dataclasses.replace(scenario, **changes)
