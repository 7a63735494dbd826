"""The execution-side Drake LeafSystems (the controller side of the diagram, plus simulated
sensing and the simulated partner).

- :class:`ScaledTrajectorySource`: ``s(k+1) = s(k) + σ(k) Δt``, outputs ``τ(s)``, ``τ'(s) σ``.
- :class:`ForceProjectionSigmoid`: ``σ = 1/(1 + e^(−m f·t̂))``, the paper's velocity scaling.
- :class:`WrenchCompensation`: the human's force in world from the wrist F/T reading.
- :class:`FtSensorModel`: sampled, noisy, quantized, saturating F/T sensor.
- :class:`SimulatedHuman`: the partner as a delayed impedance following their own timing.
- :func:`frame_position_path`: TCP / handle path ``p(s)`` by forward kinematics.
- :mod:`.kinematic_loop`: a plant-free surrogate of the closed loop.
"""

from cowlift_drake.systems.force_scaling import (
    DEFAULT_SLOPE_PER_N,
    ForceProjectionSigmoid,
    ForceScalingParams,
)
from cowlift_drake.systems.frame_path import frame_position_path
from cowlift_drake.systems.ft_sensor import FtSensorModel, FtSensorParams
from cowlift_drake.systems.partner.human import HumanParams, SimulatedHuman
from cowlift_drake.systems.scaled_trajectory import ScaledTrajectorySource
from cowlift_drake.systems.wrench_compensation import (
    CalibrationError,
    PayloadEstimate,
    WrenchCompensation,
    identify_payload,
    payload_wrench,
    tare,
)

__all__ = [
    "DEFAULT_SLOPE_PER_N",
    "CalibrationError",
    "ForceProjectionSigmoid",
    "ForceScalingParams",
    "FtSensorModel",
    "FtSensorParams",
    "HumanParams",
    "PayloadEstimate",
    "ScaledTrajectorySource",
    "SimulatedHuman",
    "WrenchCompensation",
    "frame_position_path",
    "identify_payload",
    "payload_wrench",
    "tare",
]
