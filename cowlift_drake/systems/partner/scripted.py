"""ScriptedPartner: a partner whose force follows a script, whatever the robot does.

For robustness tests, margin measurements and users' "what if the person pushes like this" studies:
a drop-in replacement of :class:`~cowlift_drake.systems.partner.human.SimulatedHuman` (same ports) for
``run_transport(..., human=ScriptedPartner(...))``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import Value
from pydrake.math import RigidTransform
from pydrake.systems.framework import Context, DiscreteValues, LeafSystem

from cowlift_drake.errors import CowliftError
from cowlift_drake.systems.partner.human import HALF_LIP_WEIGHT_N

#: Waveforms of :class:`ForceScript` (amplitude A, frequency f, burst length d, start time t0).
WAVEFORMS = ("constant", "bursts", "square", "chirp")

#: Directions: along the motion (the handle's velocity, or ``fallback`` at rest), or fixed.
DIRECTIONS = ("along_motion", "against_motion", "fixed")


@dataclass
class ForceScript:
    """One scripted force ``f(t) = a(t) · d(t)`` (world, N) added to the carried weight.

    ``a(t)`` (N) by ``waveform``, for ``t ≥ start_s`` (0 before):

    - ``constant``: ``A``;
    - ``bursts``: ``A`` during the first ``burst_s`` of every ``1/frequency_hz`` period, else 0;
    - ``square``: ``+A`` for the first half of every period, ``−A`` for the second;
    - ``chirp``: ``A sin(2π (f₀ τ + (f₁ − f₀) τ² / (2 T)))``, τ = t − start_s, f₀ =
      ``frequency_hz``, f₁ = ``chirp_end_hz`` reached at τ = ``chirp_duration_s`` (T).

    ``d(t)``: ``along_motion`` (``v_H/‖v_H‖`` of the measured handle velocity, or ``fallback``
    while ‖v_H‖ < 0.01 m/s), ``against_motion`` (its opposite) or ``fixed`` (``fallback``,
    normalized). ``fallback`` defaults to the world x axis.
    """

    amplitude_N: float = 40.0
    waveform: str = "bursts"
    direction: str = "along_motion"
    fallback: tuple[float, float, float] = (1.0, 0.0, 0.0)
    frequency_hz: float = 1.0
    burst_s: float = 0.25
    start_s: float = 0.0
    chirp_end_hz: float = 6.0
    chirp_duration_s: float = 10.0

    def validate(self) -> None:
        if self.waveform not in WAVEFORMS:
            raise CowliftError(f"ForceScript.waveform: expected one of {WAVEFORMS}, "
                               f"got {self.waveform!r}")
        if self.direction not in DIRECTIONS:
            raise CowliftError(f"ForceScript.direction: expected one of {DIRECTIONS}, "
                               f"got {self.direction!r}")
        for name in ("amplitude_N", "frequency_hz", "burst_s", "start_s", "chirp_end_hz",
                     "chirp_duration_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise CowliftError(f"ForceScript.{name}: expected a finite number ≥ 0, got {v!r}")
        if self.waveform != "constant" and self.frequency_hz <= 0:
            raise CowliftError("ForceScript.frequency_hz: expected a number > 0")
        if not np.linalg.norm(self.fallback) > 0:
            raise CowliftError("ForceScript.fallback: expected a non-zero 3-vector")

    def amplitude(self, t: float) -> float:
        """``a(t)`` in N."""
        tau = t - self.start_s
        if tau < 0:
            return 0.0
        A, f = self.amplitude_N, self.frequency_hz
        if self.waveform == "constant":
            return A
        if self.waveform == "bursts":
            return A if (tau % (1.0 / f)) < self.burst_s else 0.0
        if self.waveform == "square":
            return A if (tau % (1.0 / f)) < 0.5 / f else -A
        T = max(self.chirp_duration_s, 1e-9)
        tc = min(tau, T)
        phase = f * tc + (self.chirp_end_hz - f) * tc * tc / (2.0 * T)
        if tau > T:
            phase += self.chirp_end_hz * (tau - T)
        return A * math.sin(2.0 * math.pi * phase)


class ScriptedPartner(LeafSystem):
    """A partner applying ``[0, 0, carried_weight_N] + Σ_j a_j(t) d_j(t)`` at the handle.

    Every ``period_s`` (10 ms, the simulated partner's rate) the force is recomputed from the
    scripts (:class:`ForceScript`) and the measured handle velocity; it is held in between.

    .. pydrake_system::

        name: ScriptedPartner
        input_ports:
        - handle_pose
        - handle_velocity
        output_ports:
        - force
        - spatial_force

    Ports (as :class:`~cowlift_drake.systems.partner.human.SimulatedHuman`; outputs from the state):

    - input ``handle_pose`` (abstract ``RigidTransform``, unused) and ``handle_velocity`` (6,
      ``[ω; v]`` world, m/s).
    - output ``spatial_force`` (6, ``[0; f]`` world, N·m and N) and ``force`` (3, N).
    """

    def __init__(self, scripts: list[ForceScript] | ForceScript, *,
                 carried_weight_N: float = HALF_LIP_WEIGHT_N, period_s: float = 0.01,
                 force_rate_limit_N_s: float = math.inf):
        super().__init__()
        self.scripts = [scripts] if isinstance(scripts, ForceScript) else list(scripts)
        for s in self.scripts:
            s.validate()
        #: Each script's unit fallback direction (world).
        self._fallbacks = [np.asarray(s.fallback, float) / np.linalg.norm(s.fallback)
                           for s in self.scripts]
        if not (math.isfinite(carried_weight_N) and math.isfinite(period_s) and period_s > 0):
            raise CowliftError("ScriptedPartner: carried_weight_N finite and period_s > 0 needed")
        if not force_rate_limit_N_s > 0:
            raise CowliftError("ScriptedPartner: force_rate_limit_N_s must be > 0 (inf = steps)")
        self._weight = float(carried_weight_N)
        self._max_step = float(force_rate_limit_N_s) * float(period_s)
        self.DeclareAbstractInputPort("handle_pose", Value(RigidTransform()))
        self._v = self.DeclareVectorInputPort("handle_velocity", 6)
        f0 = np.array([0.0, 0.0, self._weight])
        self._f = self.DeclareDiscreteState(f0)
        self._F = self.DeclareDiscreteState(np.concatenate([np.zeros(3), f0]))
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self._update)
        self.DeclareStateOutputPort("force", self._f)
        self.DeclareStateOutputPort("spatial_force", self._F)

    def force(self, t: float, v_H: np.ndarray) -> np.ndarray:
        """The force (world, N) at time ``t`` for a handle velocity ``v_H`` (m/s)."""
        f = np.array([0.0, 0.0, self._weight])
        speed = float(np.linalg.norm(v_H))
        for s, fallback in zip(self.scripts, self._fallbacks, strict=True):
            a = s.amplitude(t)
            if a == 0.0:
                continue
            if s.direction == "fixed":
                d = fallback
            else:
                d = v_H / speed if speed >= 0.01 else fallback
                if s.direction == "against_motion":
                    d = -d
            f = f + a * d
        return f

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        v_H = np.asarray(self._v.Eval(context))[3:]
        f = self.force(context.get_time(), v_H)
        if math.isfinite(self._max_step):
            previous = context.get_discrete_state(self._f).get_value()
            step = f - previous
            n = float(np.linalg.norm(step))
            if n > self._max_step:
                f = previous + step * (self._max_step / n)
        discrete_state.get_mutable_vector(self._f).SetFromVector(f)
        discrete_state.get_mutable_vector(self._F).SetFromVector(np.concatenate([np.zeros(3), f]))
