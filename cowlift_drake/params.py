"""The parameter sets of the loop's systems, as plain dataclasses a scenario loads from YAML.

They live here, at the scenario's layer, so that ``scenario.py`` can hold them without importing
the systems (which sit above it and import these back): :class:`ForceScalingParams`
(:class:`~cowlift_drake.systems.force_scaling.ForceProjectionSigmoid`), :class:`FtSensorParams`
(:class:`~cowlift_drake.systems.ft_sensor.FtSensorModel`), :class:`HumanParams`
(:class:`~cowlift_drake.systems.partner.human.SimulatedHuman`) and :class:`ProtectiveStopParams`
(:class:`~cowlift_drake.systems.protective_stop.ProtectiveStop`). Each system module re-exports
its own, so ``from cowlift_drake.systems.partner.human import HumanParams`` keeps working.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from cowlift_drake.errors import CowliftError

#: σ(ρ = 10 N) = 0.95 ⇒ m = ln(0.95/0.05) / 10 N ≈ 0.2944 N⁻¹ (see ForceProjectionSigmoid).
DEFAULT_SLOPE_PER_N = math.log(0.95 / 0.05) / 10.0


@dataclass
class ForceScalingParams:
    """Parameters of :class:`ForceProjectionSigmoid` (plain numbers, loadable from YAML).

    Field meanings and defaults are documented on :class:`ForceProjectionSigmoid`.
    ``lowpass_tau_s = 0`` and ``sigma_rate_limit_per_s = inf`` switch those stages off.

    ``paper_exact_simulation_only`` (false): the paper's law exactly, no slew limit; simulation
    only, refused by ``cowlift run --hardware``. A scenario loads a slew limit that is off
    (``.inf``) or lets σ alone ask for more than the TCP acceleration limit
    (``sigma_rate_limit_per_s × limits.tcp_speed_m_s > limits.tcp_acceleration_m_s2``) only
    with this set. It is a scenario switch, not a parameter of the law.
    """

    slope_per_N: float = DEFAULT_SLOPE_PER_N
    deadband_N: float = 0.0
    lowpass_tau_s: float = 0.0
    sigma_rate_limit_per_s: float = math.inf
    sigma_max: float = 1.0
    rest_speed_m_s: float = 0.01
    force_limit_N: float = 300.0
    fault_hold_s: float = 0.5
    paper_exact_simulation_only: bool = False


@dataclass
class FtSensorParams:
    """Parameters of :class:`FtSensorModel`; defaults are the Robotiq FT 300's figures.

    ``torque_noise_Nm`` (0.005 N·m) is an assumption of the same relative size as the force noise.

    Simulation truth for ``cowlift calibrate-ft`` (what a real sensor has and nobody knows until
    it is calibrated; defaults: none, so the reading is the model's sensor-frame wrench):

    - ``offset`` ([0]*6, ``[τ; f]`` N·m and N): the sensor's true bias, in its physical frame.
    - ``mounting_rpy_deg`` ([0, 0, 0]): the true rotation of the physical sensor frame P in the
      model's sensor frame S (roll, pitch, yaw in degrees, as ``hardware.ft300.mounting_rpy_deg``):
      the physical sensor reads ``R_SPᵀ w_S``.
    """

    period_s: float = 0.01
    force_resolution_N: float = 0.01
    torque_resolution_Nm: float = 0.001
    force_noise_N: float = 0.1
    torque_noise_Nm: float = 0.005
    force_range_N: float = 300.0
    torque_range_Nm: float = 30.0
    offset: list[float] = field(default_factory=lambda: [0.0] * 6)
    seed: int = 0
    mounting_rpy_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])


#: Half the weight of the paper's 6 kg cowl-lip section (N): the person's share.
HALF_LIP_WEIGHT_N = 0.5 * 6.0 * 9.81


@dataclass
class HumanParams:
    """One simulated user (plain numbers, loadable from a YAML scenario). SI units.

    Intended progress (nominal-time units, see :class:`SimulatedHuman`):

    - ``pace`` (1.0): preferred progress rate relative to the planned timing, ṡ_h in free cruise.
    - ``ready_time_s`` (0.7 s): time spent getting ready at the start, holding still.
    - ``ramp_time_s`` (1.0 s): after that, the rate rises along a minimum-jerk profile over this
      time.
    - ``placement_distance_m`` (0.30 m) / ``placement_pace`` (0.4): within this distance of the
      goal the rate falls smoothly to ``placement_pace × pace`` at the goal (fine placement).
    - ``max_lead_m`` (0.25 m): the person does not get further ahead of the part than this; the
      intended progress slows linearly to a stop as the lead along the path approaches it.

    Force:

    - ``stiffness_N_m`` (300 N/m), ``damping_N_s_m`` (25 N·s/m): the arm's impedance toward the
      intended handle position and velocity.
    - ``reaction_delay_s`` (0.15 s): delay of the impedance force (perception + motor response).
    - ``force_noise_N`` (0.5 N, per axis, white at the human's rate), ``tremor_amplitude_N``
      (0.3 N per axis) at ``tremor_frequency_hz`` (9 Hz, physiological tremor).
    - ``carried_weight_N`` (29.43 N = half of 6 kg): the upward force carrying their share.
    - ``pull_back_N`` (0 N): a constant pull against the path direction (see :meth:`pull_back`).
    - ``max_force_N`` (60 N): the total force's magnitude is clipped to this (nobody pushes 300 N).

    ``period_s`` (0.01 s) is the update period; ``seed`` (int) keys the noise and tremor phases.
    """

    pace: float = 1.0
    ready_time_s: float = 0.7
    ramp_time_s: float = 1.0
    placement_distance_m: float = 0.30
    placement_pace: float = 0.4
    max_lead_m: float = 0.25
    stiffness_N_m: float = 300.0
    damping_N_s_m: float = 25.0
    reaction_delay_s: float = 0.15
    force_noise_N: float = 0.5
    tremor_amplitude_N: float = 0.3
    tremor_frequency_hz: float = 9.0
    carried_weight_N: float = HALF_LIP_WEIGHT_N
    pull_back_N: float = 0.0
    max_force_N: float = 60.0
    period_s: float = 0.01
    seed: int = 0

    @classmethod
    def passive(cls, **changes) -> HumanParams:
        """A person who only carries their share and goes along (no intention): σ stays ≈ 0.5."""
        base = dict(stiffness_N_m=0.0, damping_N_s_m=0.0, force_noise_N=0.0,
                    tremor_amplitude_N=0.0)
        return cls(**{**base, **changes})

    @classmethod
    def pull_back(cls, **changes) -> HumanParams:
        """A person who does not want to move and pulls back (20 N): the robot stops (σ → 0)."""
        return cls(**{**dict(pace=0.0, pull_back_N=20.0), **changes})

    def validate(self) -> None:
        """Raise :class:`CowliftError` naming the first field out of range."""
        positive = ("period_s", "max_force_N", "ramp_time_s", "placement_distance_m",
                    "max_lead_m")
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "seed":
                if int(value) != value or value < 0:
                    raise CowliftError(f"HumanParams.seed: expected an integer ≥ 0, got {value!r}")
                continue
            if not math.isfinite(value):
                raise CowliftError(f"HumanParams.{f.name}: expected a finite number, got {value!r}")
            if f.name in positive and value <= 0:
                raise CowliftError(f"HumanParams.{f.name}: expected a number > 0, got {value!r}")
            if value < 0:
                raise CowliftError(f"HumanParams.{f.name}: expected a number ≥ 0, got {value!r}")
        if self.placement_pace > 1:
            raise CowliftError(
                "HumanParams.placement_pace: expected a number in [0, 1], got "
                f"{self.placement_pace}"
            )


@dataclass
class ProtectiveStopParams:
    """Thresholds of :class:`ProtectiveStop` (SI units; the scenario's ``safety`` section).

    - ``tracking_error_rad`` (one per joint, rad; default 9.5, 9.5, 9.0, 9.5, 9.5, 14 mrad): bound
      on ``|q_i − q_c,i|`` (measured vs commanded joint position). A joint position loop yields
      elastically under a partner's force: the simulated driver's deflection at full actuator
      effort is ``τ_max,i/k_p,i`` (7.5, 7.5, 7.0, 7.5, 7.5, 12 mrad for the CRX-25iA's 1500, 1500,
      700, 150, 150, 120 N·m and the default gains), and the defaults add 2 mrad of tracking lag
      (≤ 2.6 mrad measured in nominal runs). A larger error means that joint's actuator is
      saturated and giving way: the partner, not the robot, is moving the arm. A real
      controller's position loop is stiffer (integral action), so the same bounds are
      conservative on hardware.
    - ``overspeed_margin_fraction`` (0.05) and ``overspeed_time_s`` (0.02 s): the TCP speed may
      exceed the nominal limit ``limits.tcp_speed_m_s`` by at most this fraction, for at most
      this long (a sustained overspeed trips; the hard cap trips at once).
    - ``stop_time_min_s`` (0.1 s) and ``stop_jerk_rad_s3`` (50 rad/s³): the shape of the stop
      that follows a trip (see :class:`ProtectiveStop`).
    - ``hardware_command_lag_s`` (0.2 s): on hardware the measured position lags the command by
      the bridge's buffer, the network and the controller (84–180 ms measured on a CRX), so there
      the tracking error is taken against the nearest command of the last 0.2 s
      (``min_j maxᵢ |qᵢ − q_c,ᵢ(t − j Δt)| / e_max,ᵢ``); in simulation against the current one.
    - ``monitor_period_s`` (``None``: ``simulation.scaling_period_s``, 10 ms): how often the
      measured motion is sampled. At the velocity-scaling rate the TCP velocity the monitor reads
      is the one the scaling law reads at the same instant (computed once); 4 ms (the controller
      period) samples every command at ~2.5× the cost.
    """

    tracking_error_rad: list[float] = field(
        default_factory=lambda: [0.0095, 0.0095, 0.009, 0.0095, 0.0095, 0.014])
    hardware_command_lag_s: float = 0.2
    monitor_period_s: float | None = None
    overspeed_margin_fraction: float = 0.05
    overspeed_time_s: float = 0.02
    stop_time_min_s: float = 0.1
    stop_jerk_rad_s3: float = 50.0

    def validate(self) -> None:
        """Raise :class:`CowliftError` naming the first field out of range."""
        bounds = self.tracking_error_rad
        if isinstance(bounds, int | float) and not isinstance(bounds, bool):
            bounds = [float(bounds)]
        if not isinstance(bounds, list | tuple) or not bounds:
            raise CowliftError(f"safety.tracking_error_rad: expected a list of numbers, one per "
                               f"joint, got {self.tracking_error_rad!r}")
        for i, b in enumerate(bounds):
            if not (isinstance(b, int | float) and not isinstance(b, bool) and math.isfinite(b)
                    and 0 < b <= 0.5):
                raise CowliftError(f"safety.tracking_error_rad[{i}]: expected a finite number in "
                                   f"(0, 0.5] rad, got {b!r}")
        checks = (
            ("overspeed_margin_fraction", 0.0, 0.25),
            ("overspeed_time_s", 0.0, 0.2),
            ("stop_time_min_s", 0.0, 2.0),
            ("stop_jerk_rad_s3", 0.0, math.inf),
            ("monitor_period_s", 0.0, 0.02),
            ("hardware_command_lag_s", 0.0, 1.0),
        )
        open_low = ("stop_jerk_rad_s3", "monitor_period_s")
        for name, low, high in checks:
            v = getattr(self, name)
            if v is None and name == "monitor_period_s":
                continue
            ok = (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                  and low <= v <= high and (v > low or name not in open_low))
            if not ok:
                raise CowliftError(
                    f"safety.{name}: expected a finite number in "
                    f"{'(' if name in open_low else '['}{low:g}, {high:g}], got {v!r}"
                )
