"""SimulatedHuman: the partner holding the far end of the part, as a delayed impedance.

The person follows their *own* intended progress along the planned handle path (a preferred
timing with personal slow-downs) and holds their hand there through an arm impedance, so they push
when they want to go faster than the robot and pull when they want to go slower; they also carry a
share of the part's weight.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import Value
from pydrake.math import RigidTransform
from pydrake.systems.framework import Context, DiscreteValues, LeafSystem
from pydrake.trajectories import Trajectory

from cowlift_drake.params import HALF_LIP_WEIGHT_N as HALF_LIP_WEIGHT_N  # re-exported
from cowlift_drake.params import HumanParams as HumanParams  # re-exported
from cowlift_drake.systems._noise import IndexedNoise
from cowlift_drake.systems._path_util import NominalPath

#: Noise stream of the partner's force (:class:`~._noise.IndexedNoise`; the FT sensor uses 1).
NOISE_STREAM = 2

def _min_jerk(x: float) -> float:
    """Minimum-jerk position profile ``10x³ − 15x⁴ + 6x⁵`` on [0, 1], clamped outside."""
    x = min(max(x, 0.0), 1.0)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


class SimulatedHuman(LeafSystem):
    """A person holding the part's far end: delayed impedance toward their intended progress.

    The person knows the planned handle path ``p(s)`` (world, m; ``s`` = nominal time, s, on the
    axis of the robot trajectory) and keeps an intended progress ``s_h`` along it. Every
    ``period_s`` (Δt) they update (k = sample index, t = k Δt)::

        r(k)     = pace · ramp(t) · place(s_h) · wait(λ)                  (preferred rate, 1)
        ramp(t)  = minjerk((t − ready_time_s) / ramp_time_s)               (0 while getting ready)
        place    = placement_pace + (1 − placement_pace) · minjerk(d / placement_distance_m),
                   d = ‖p(s_h) − p(T)‖                                    (slow fine placement)
        wait(λ)  = clamp(1 − λ / max_lead_m, 0, 1),  λ = (p(s_h) − p_H) · t̂(s_h)  (lead on part)
        s_h(k+1) = min(s_h(k) + r(k) Δt, T)

    and apply the force (world, at the handle)::

        f_imp(k) = K (p(s_h) − p_H) + D (p'(s_h) r − v_H)                 (arm impedance)
        f(k)     = f_imp(k − n_d) + [0, 0, carried_weight_N] − pull_back_N · t̂(s_h)
                   + noise(k) + tremor(t),   then ‖f‖ clipped to max_force_N

    with ``p_H``, ``v_H`` the measured handle position and velocity, ``t̂`` the path's unit tangent
    and ``n_d = round(reaction_delay_s / Δt)`` (the impedance force is delayed; the weight and the
    noise are not). Noise is N(0, force_noise_N²) per axis from a generator keyed by (seed, k);
    tremor is ``A sin(2π f t + φ_i)`` per axis with phases drawn from the seed. Deterministic for a
    given seed.

    With the paper's law (σ = 0.5 at zero force) a passive partner halves the speed; this partner
    pushes (ρ > 0) while the part lags behind their intention and pulls while it runs ahead, so
    they speed the robot up in cruise and slow it at the start (getting ready) and near the
    fixture, as the paper's users did.

    .. pydrake_system::

        name: SimulatedHuman
        input_ports:
        - handle_pose
        - handle_velocity
        output_ports:
        - spatial_force
        - force
        - intended_s

    Ports (outputs depend on the state only):

    - input ``handle_pose`` (abstract ``RigidTransform`` X_WH) and ``handle_velocity`` (6,
      ``[ω; v]`` in world, m/s).
    - output ``spatial_force`` (6, ``[τ; f]`` world at the handle origin, τ = 0), ``force`` (3, N),
      ``intended_s`` (1, the person's intended nominal time s_h, s).
    """

    def __init__(self, handle_path: Trajectory, params: HumanParams | None = None):
        super().__init__()
        self.params = params if params is not None else HumanParams()
        self.params.validate()
        p = self.params
        self._path = NominalPath(handle_path, "SimulatedHuman handle_path", rows=3)
        self._goal = self._path.value(self._path.duration_s)
        self._dt = float(p.period_s)
        self._n_delay = round(p.reaction_delay_s / self._dt)
        phases = np.random.default_rng([int(p.seed), 1]).uniform(0.0, 2.0 * math.pi, 3)
        self._tremor_phase = phases
        self._tremor_phase_list = phases.tolist()

        self._pose = self.DeclareAbstractInputPort("handle_pose", Value(RigidTransform()))
        self._velocity = self.DeclareVectorInputPort("handle_velocity", 6)
        self._noise = IndexedNoise(int(p.seed), 3, stream=NOISE_STREAM)
        self._weight = np.array([0.0, 0.0, p.carried_weight_N])
        # State groups (the outputs are the state itself): s_h; the force f (3) and the same as a
        # spatial force [0; f] (6); the delay buffer of impedance forces (3 n_d, oldest first).
        f0 = np.array(self._limit(self._weight))
        self._s = self.DeclareDiscreteState(1)
        self._f = self.DeclareDiscreteState(f0)
        self._F = self.DeclareDiscreteState(np.concatenate([np.zeros(3), f0]))
        self._buffer = self.DeclareDiscreteState(max(3 * self._n_delay, 1))
        self.DeclarePeriodicDiscreteUpdateEvent(self._dt, 0.0, self._update)
        self.DeclareStateOutputPort("spatial_force", self._F)
        self.DeclareStateOutputPort("force", self._f)
        self.DeclareStateOutputPort("intended_s", self._s)

    @property
    def duration_s(self) -> float:
        return self._path.duration_s

    def _limit(self, f) -> list[float]:
        """``f`` with its magnitude clipped to ``max_force_N`` (plain floats)."""
        f = [float(x) for x in f]
        n = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
        cap = self.params.max_force_N
        return [x * (cap / n) for x in f] if n > cap else f

    def preferred_rate(self, t: float, s_h: float, lead_m: float,
                       p_des: np.ndarray | None = None) -> float:
        """The person's preferred progress rate ``r`` (dimensionless, see the class docstring).

        ``p_des`` is ``p(s_h)`` if the caller has it already.
        """
        p = self.params
        ramp = _min_jerk((t - p.ready_time_s) / p.ramp_time_s)
        here = self._path.value(s_h) if p_des is None else p_des
        g = self._goal
        d = math.sqrt((here[0] - g[0]) ** 2 + (here[1] - g[1]) ** 2 + (here[2] - g[2]) ** 2)
        place = p.placement_pace + (1.0 - p.placement_pace) * _min_jerk(
            d / p.placement_distance_m
        )
        wait = min(max(1.0 - lead_m / p.max_lead_m, 0.0), 1.0)
        return p.pace * ramp * place * wait

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        # Plain floats: on 3-vectors numpy's per-call overhead is most of the cost.
        p = self.params
        t = context.get_time()
        k = round(t / self._dt)
        s_h = float(context.get_discrete_state(self._s).get_value()[0])
        X_WH: RigidTransform = self._pose.Eval(context)
        p_H = X_WH.translation().tolist()
        v_H = self._velocity.Eval(context)[3:].tolist()

        p_des = self._path.value(s_h).tolist()
        t_hat = self._path.unit_tangent(s_h).tolist()
        lead = sum((p_des[i] - p_H[i]) * t_hat[i] for i in range(3))
        rate = self.preferred_rate(t, s_h, lead, p_des)
        dp = self._path.derivative(s_h).tolist()
        K, D = p.stiffness_N_m, p.damping_N_s_m
        f_cmd = [K * (p_des[i] - p_H[i]) + D * (dp[i] * rate - v_H[i]) for i in range(3)]
        if not all(math.isfinite(x) for x in f_cmd):
            f_cmd = [0.0, 0.0, 0.0]   # the person lets go of a diverged simulation, not push NaN

        if self._n_delay > 0:
            buffer = context.get_discrete_state(self._buffer).get_value().tolist()
            f_imp = buffer[:3]
            new_buffer = buffer[3:] + f_cmd
        else:
            f_imp, new_buffer = f_cmd, [0.0]

        f = [f_imp[0] - p.pull_back_N * t_hat[0], f_imp[1] - p.pull_back_N * t_hat[1],
             f_imp[2] + p.carried_weight_N - p.pull_back_N * t_hat[2]]
        if p.force_noise_N > 0:
            n = self._noise(k)
            f = [f[i] + p.force_noise_N * float(n[i]) for i in range(3)]
        if p.tremor_amplitude_N > 0:
            w = 2.0 * math.pi * p.tremor_frequency_hz * t
            f = [f[i] + p.tremor_amplitude_N * math.sin(w + self._tremor_phase_list[i])
                 for i in range(3)]
        f = self._limit(f)
        discrete_state.get_mutable_vector(self._s).SetAtIndex(
            0, min(s_h + rate * self._dt, self._path.duration_s))
        discrete_state.get_mutable_vector(self._f).SetFromVector(np.array(f))
        discrete_state.get_mutable_vector(self._F).SetFromVector(np.array([0.0, 0.0, 0.0, *f]))
        discrete_state.get_mutable_vector(self._buffer).SetFromVector(np.array(new_buffer))
