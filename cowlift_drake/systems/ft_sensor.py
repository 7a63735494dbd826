"""FtSensorModel: what a real wrist F/T sensor (Robotiq FT 300) makes of the true wrench.

Sampling with a zero-order hold, additive offset and Gaussian noise, quantization and range
saturation, all configurable and deterministic for a given seed; and a schedule of injected sensor
faults (:class:`SensorFault`: NaN, saturation, dropout), the public hook for robustness tests and
fault studies (``MakeStation(scenario, ft_model=[SensorFault(...)])``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
from pydrake.math import RollPitchYaw
from pydrake.systems.framework import Context, DiscreteValues, LeafSystem

from cowlift_drake.errors import CowliftError
from cowlift_drake.params import FtSensorParams as FtSensorParams  # re-exported
from cowlift_drake.systems._noise import IndexedNoise

#: Noise stream of the sensor (:class:`~._noise.IndexedNoise`); the partner uses another one.
NOISE_STREAM = 1


#: The kinds of :class:`SensorFault`.
FAULT_KINDS = ("nan", "saturation", "dropout")


@dataclass(frozen=True)
class SensorFault:
    """One injected fault of the FT sensor, active on the samples ``t_k`` with
    ``start_s ≤ t_k < start_s + duration_s``.

    ``kind``:

    - ``"nan"``: the reading is NaN (a broken link); ``fault`` = 1, ``watchdog_fault`` = 1 (as the
      hardware watchdog flags a non-finite FT message).
    - ``"saturation"``: every component reads its range limit, with the sign of the reading
      (``+`` for 0); ``fault`` = 1 (as the hardware watchdog flags an out-of-range reading, which
      does not hold the robot by itself: ``watchdog_fault`` = 0).
    - ``"dropout"``: no new sample, the reading holds its last value; ``fault`` = 1,
      ``watchdog_fault`` = 1 (stale data; the hardware watchdog flags it after its timeout, the
      model at once).
    """

    kind: str
    start_s: float
    duration_s: float

    def __post_init__(self):
        if self.kind not in FAULT_KINDS:
            raise CowliftError(f"SensorFault: kind must be one of {FAULT_KINDS}, got {self.kind!r}")
        if not (math.isfinite(self.start_s) and self.start_s >= 0):
            raise CowliftError(f"SensorFault: start_s must be finite and ≥ 0, got {self.start_s!r}")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise CowliftError(
                f"SensorFault: duration_s must be finite and > 0, got {self.duration_s!r}")

    def active(self, t_s: float) -> bool:
        """Whether the fault applies to the sample at ``t_s`` (1 ns tolerance on both ends)."""
        return self.start_s - 1e-9 <= t_s < self.start_s + self.duration_s - 1e-9


def _rotation_or_none(rpy_deg: Sequence[float], name: str,
                      transpose: bool = False) -> list[list[float]] | None:
    """``R(rpy)`` (or its transpose) as nested lists; ``None`` for the identity (all zero)."""
    rpy = np.asarray(rpy_deg, dtype=float).reshape(-1)
    if rpy.shape != (3,) or not np.all(np.isfinite(rpy)):
        raise CowliftError(f"FtSensorModel: {name} must be 3 finite numbers, got {rpy_deg!r}")
    if not np.any(rpy):
        return None
    R = RollPitchYaw(np.radians(rpy)).ToRotationMatrix().matrix()
    return (R.T if transpose else R).tolist()


def _rotate_wrench(R: list[list[float]], w: Sequence[float]) -> list[float]:
    """``[R τ; R f]`` of a ``[τ; f]`` wrench, on plain floats."""
    out = []
    for k in (0, 3):
        out += [R[j][0] * w[k] + R[j][1] * w[k + 1] + R[j][2] * w[k + 2] for j in range(3)]
    return out


class FtSensorModel(LeafSystem):
    """Sampled, noisy, quantized, saturating force/torque sensor (``[τ; f]``, N·m and N).

    At each sample ``k`` (every ``period_s``, default 0.01 s = 100 Hz; first sample at t = 0 by an
    initialization event) and for each component ``i`` (``i < 3`` torques, ``i ≥ 3`` forces)::

        y_i = w_i(t_k) + offset_i + σ_i n_i(k),   n_i(k) ~ N(0, 1)
        y_i ← resolution_i · round(y_i / resolution_i)                 (quantization)
        y_i ← clip(y_i, −range_i, +range_i)                            (saturation)

    and the output holds ``y`` until the next sample (zero-order hold).

    Mounting (simulation truth and the bridge's correction; both off by default, and then the
    stages below are skipped, so the numbers are those of a sensor without them): the physical
    sensor frame P is rotated by ``R_SP = R(mounting_rpy_deg)`` in the model's sensor frame S,
    so the sensor measures ``w_P = R_SPᵀ w`` (torque and force each) and the offset, noise,
    quantization and saturation above apply to ``w_P``, in P. What leaves the model is what
    ``cowlift ft300-bridge`` publishes: ``y = R(reported_rpy_deg) · y_P`` (the scenario's
    ``hardware.ft300.mounting_rpy_deg``, the calibrated mounting); a correct calibration makes
    the two rotations cancel. ``R(rpy) = R_z(yaw) R_y(pitch) R_x(roll)`` (Drake's
    ``RollPitchYaw``). ``saturated`` is 1.0 when a
    component reached its range in the last sample (or the true input was non-finite, in which case
    the reading is NaN, as a broken link would give). The noise of sample ``k`` comes from a
    counter-based generator keyed by ``(seed, k)`` (:class:`~._noise.IndexedNoise`), so a
    simulation is repeatable and independent of how often it is restarted. A resolution or noise of 0 switches that stage off.

    ``faults``: a schedule of :class:`SensorFault` applied to the samples they cover (first
    active fault wins); without one the model is exactly the sensor above.

    .. pydrake_system::

        name: FtSensorModel
        input_ports:
        - wrench_true
        output_ports:
        - wrench_measured
        - saturated
        - watchdog_fault

    Ports:

    - input ``wrench_true`` (6): the true wrench, e.g. the simulated station's ``ft.wrench_true``.
    - output ``wrench_measured`` (6): the sensor's reading.
    - output ``saturated`` (1): 1.0 / 0.0 (saturated, non-finite, or a scheduled fault); the
      station's ``ft.fault``.
    - output ``watchdog_fault`` (1): 1.0 while a scheduled ``"nan"`` or ``"dropout"`` fault is
      active (what the hardware watchdog would hold on), else 0.0; the simulated station's
      ``watchdog.fault``.
    """

    def __init__(
        self,
        period_s: float = 0.01,
        force_resolution_N: float = 0.01,
        torque_resolution_Nm: float = 0.001,
        force_noise_N: float = 0.1,
        torque_noise_Nm: float = 0.005,
        force_range_N: float = 300.0,
        torque_range_Nm: float = 30.0,
        offset: Sequence[float] = (0.0,) * 6,
        seed: int = 0,
        faults: Sequence[SensorFault] = (),
        mounting_rpy_deg: Sequence[float] = (0.0, 0.0, 0.0),
        reported_rpy_deg: Sequence[float] = (0.0, 0.0, 0.0),
    ):
        super().__init__()
        checks = (
            ("period_s", period_s, period_s > 0, "> 0"),
            ("force_resolution_N", force_resolution_N, force_resolution_N >= 0, "≥ 0"),
            ("torque_resolution_Nm", torque_resolution_Nm, torque_resolution_Nm >= 0, "≥ 0"),
            ("force_noise_N", force_noise_N, force_noise_N >= 0, "≥ 0"),
            ("torque_noise_Nm", torque_noise_Nm, torque_noise_Nm >= 0, "≥ 0"),
            ("force_range_N", force_range_N, force_range_N > 0, "> 0"),
            ("torque_range_Nm", torque_range_Nm, torque_range_Nm > 0, "> 0"),
        )
        for name, value, ok, expected in checks:
            if not (math.isfinite(value) and ok):
                raise CowliftError(
                    f"FtSensorModel: {name} must be a finite number {expected}, got {value!r}"
                )
        off = np.asarray(offset, dtype=float).reshape(-1)
        if off.shape != (6,) or not np.all(np.isfinite(off)):
            raise CowliftError(f"FtSensorModel: offset must be 6 finite numbers, got {offset!r}")
        if int(seed) != seed or seed < 0:
            raise CowliftError(f"FtSensorModel: seed must be an integer ≥ 0, got {seed!r}")
        self._R_mount = _rotation_or_none(mounting_rpy_deg, "mounting_rpy_deg", transpose=True)
        self._R_report = _rotation_or_none(reported_rpy_deg, "reported_rpy_deg")
        self._period = float(period_s)
        # Per component (torques, then forces), as plain floats for the sample loop.
        self._offset_list = off.tolist()
        self._noise_list = [float(torque_noise_Nm)] * 3 + [float(force_noise_N)] * 3
        self._resolution_list = [float(torque_resolution_Nm)] * 3 + [float(force_resolution_N)] * 3
        self._range_list = [float(torque_range_Nm)] * 3 + [float(force_range_N)] * 3
        self._seed = int(seed)
        self._noisy = any(x > 0 for x in self._noise_list)
        self._gen = IndexedNoise(self._seed, 6, stream=NOISE_STREAM)
        self._faults = tuple(faults)
        for fault in self._faults:
            if not isinstance(fault, SensorFault):
                raise CowliftError(f"FtSensorModel: faults must be SensorFault, got {fault!r}")

        self._in = self.DeclareVectorInputPort("wrench_true", 6)
        # State: the reading (6) and the saturation flag (1); the outputs are the state itself.
        self._reading = self.DeclareDiscreteState(6)
        self._saturated = self.DeclareDiscreteState(1)
        self._watchdog = self.DeclareDiscreteState(1)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, period_s, self._update)
        self.DeclareStateOutputPort("wrench_measured", self._reading)
        self.DeclareStateOutputPort("saturated", self._saturated)
        self.DeclareStateOutputPort("watchdog_fault", self._watchdog)

    @classmethod
    def from_params(cls, params: FtSensorParams, faults: Sequence[SensorFault] = (),
                    reported_rpy_deg: Sequence[float] = (0.0, 0.0, 0.0)) -> FtSensorModel:
        """The model of ``params``; ``reported_rpy_deg``: the bridge's mounting correction
        (``hardware.ft300.mounting_rpy_deg``)."""
        return cls(**asdict(params), faults=faults, reported_rpy_deg=reported_rpy_deg)

    @property
    def faults(self) -> tuple[SensorFault, ...]:
        return self._faults

    def fault_at(self, t_s: float) -> SensorFault | None:
        """The scheduled fault that applies to the sample at ``t_s`` (``None``: none)."""
        return next((f for f in self._faults if f.active(t_s)), None)

    @property
    def period_s(self) -> float:
        return self._period

    def measure(self, wrench_true: np.ndarray, k: int) -> tuple[np.ndarray, bool]:
        """Sample ``k`` of the sensor as a pure function: ``(reading (6), saturated)``."""
        # Plain floats: on 6-vectors numpy's per-call overhead is most of the cost.
        w = [float(x) for x in wrench_true]
        if not all(math.isfinite(x) for x in w):
            return np.full(6, np.nan), True
        if self._R_mount is not None:
            w = _rotate_wrench(self._R_mount, w)
        n = self._gen(int(k)).tolist() if self._noisy else [0.0] * 6
        y = []
        saturated = False
        for i in range(6):
            v = w[i] + self._offset_list[i] + self._noise_list[i] * n[i]
            res = self._resolution_list[i]
            if res > 0:
                v = round(v / res) * res   # half to even, as numpy's round
            lim = self._range_list[i]
            if abs(v) >= lim:
                saturated = True
                v = lim if v > 0 else -lim
            y.append(v)
        if self._R_report is not None:
            y = _rotate_wrench(self._R_report, y)
        return np.array(y), saturated

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        k = round(context.get_time() / self._period)
        fault = self.fault_at(context.get_time()) if self._faults else None
        if fault is None:
            y, saturated = self.measure(self._in.Eval(context), k)
            watchdog = False
        elif fault.kind == "dropout":
            y = context.get_discrete_state(self._reading).value()   # no new sample: held
            saturated = watchdog = True
        elif fault.kind == "nan":
            y, saturated, watchdog = np.full(6, np.nan), True, True
        else:   # "saturation": every component at its range, with the sign of the reading
            y, _ = self.measure(self._in.Eval(context), k)
            y = np.array([lim if not v < 0 else -lim for v, lim in zip(
                y.tolist(), self._range_list, strict=True)])
            saturated, watchdog = True, False
        discrete_state.get_mutable_vector(self._reading).SetFromVector(y)
        discrete_state.get_mutable_vector(self._saturated).SetAtIndex(0, float(saturated))
        discrete_state.get_mutable_vector(self._watchdog).SetAtIndex(0, float(watchdog))
