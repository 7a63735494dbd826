"""SigmaGate: the speed override σ the trajectory source receives, gated by the safety layer's
holds and the watchdog, with the slew and hold limits of :func:`hold_rates` (moved here from
``execution.py``; the equations are in the class docstring)."""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import LeafSystem

from cowlift_drake.errors import CowliftError


class SigmaGate(LeafSystem):
    r"""Holds the robot on a fault and restarts it gently (hardware watchdog).

    Every controller period Δt, with ``hold_rate_per_s`` = ∞ (the default)::

        σ_out(k) = 0                                          if fault(k) > 0.5 (or not finite)
        σ_out(k) = min(σ_in(k), σ_out(k−1) + r Δt)             otherwise

    so a hold is immediate and the restart after it is slew-limited at ``rate_per_s`` (r; default
    2.5 /s = 0.5 m/s² ÷ 0.20 m/s, the TCP acceleration limit at nominal speed) instead of a step
    back to full speed.

    **Jerk-limited hold** (finite ``hold_rate_per_s`` R and ``hold_accel_per_s2`` Q, e.g. from
    :func:`hold_rates`; what ``cowlift run --hardware`` uses): on a fault (a non-finite σ_in
    still gives σ = 0 at once) σ is brought to 0 by a
    second-order tracker whose rate w = σ̇ and its change obey ``|w| ≤ R`` and
    ``|Δw/Δt| ≤ Q``: it speeds the decrease up at Q to at most R and brakes so that it comes
    to rest on the target (the speed at most ``w_b`` with ``w_b²/(2 Q_b) + w_b Δt/2`` = the
    remaining distance, the discrete braking distance at ``Q_b = 0.9 Q``; σ ≥ 0, at rest at
    0). The
    restart after the hold uses the same tracker towards σ_in with the rate bound min(r, R),
    until it reaches σ_in; from then on, and whenever σ_in is below the tracker,
    ``σ_out = min(σ_in, σ_out(k−1) + r Δt)`` as above (σ_in's own dynamics are the
    velocity-scaling law's). Since the trajectory source advances ``ṡ = σ``, the commanded
    joints obey ``q̈ = τ″(s) σ² + τ′(s) σ̇`` and ``q‴ = τ‴(s) σ³ + 3 τ″(s) σ σ̇ + τ′(s) σ̈``:
    bounding |σ̇| by R and |σ̈| by Q bounds the hold's joint acceleration and jerk
    (:func:`hold_rates` picks R and Q for given limits).

    **Speed cap** (input ``sigma_cap``; on hardware the robot controller's safety speed scale;
    not connected: 1): σ_out ≤ c with c = clamp(sigma_cap, 0, 1) (a non-finite cap counts as 0). The target is
    ``min(max(σ_in, 0), c)``; while the cap is what binds (c < σ_in) and σ_out is at or above
    it, σ is brought down to c by the same tracker as a hold (|σ̇| ≤ R, |σ̈| ≤ Q), and when the
    cap rises again σ follows it up with the restart's tracker (rate ≤ min(r, R)): a change of
    the cap is jerk-limited like a hold. Without the jerk-limited hold (R = Q = ∞) the cap
    applies at once.

    .. pydrake_system::

        name: SigmaGate
        input_ports:
        - sigma
        - fault
        - sigma_cap
        output_ports:
        - sigma

    Ports: inputs ``sigma`` (1), ``fault`` (1) and ``sigma_cap`` (1, may stay unconnected);
    output ``sigma`` (1, from the state: one period of delay, no feed-through).
    """

    def __init__(self, period_s: float, rate_per_s: float = 2.5, *,
                 hold_rate_per_s: float = math.inf, hold_accel_per_s2: float = math.inf):
        super().__init__()
        if not (period_s > 0 and rate_per_s > 0 and hold_rate_per_s > 0
                and hold_accel_per_s2 > 0):
            raise CowliftError("SigmaGate: period_s, rate_per_s and the hold's rates must be > 0")
        self._dt = float(period_s)
        self._step = rate_per_s * period_s
        self._smooth = math.isfinite(hold_rate_per_s) and math.isfinite(hold_accel_per_s2)
        self._R = float(hold_rate_per_s)
        self._R_up = min(float(rate_per_s), self._R)
        self._Q = float(hold_accel_per_s2)
        self._sigma = self.DeclareVectorInputPort("sigma", 1)
        self._fault = self.DeclareVectorInputPort("fault", 1)
        self._cap = self.DeclareVectorInputPort("sigma_cap", 1)
        # [σ_out, w = σ̇ (1/s), recovering (1: the tracker runs)]
        self._out = self.DeclareDiscreteState(3)
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self._update)
        self.DeclareVectorOutputPort(
            "sigma", 1,
            lambda c, o: o.SetAtIndex(0, c.get_discrete_state(self._out).value()[0]),
            {self.xd_ticket()},
        )

    #: Fraction of Q the tracker plans its braking with (:meth:`_track`).
    BRAKING_FRACTION = 0.9

    @property
    def hold_rates(self) -> tuple[float, float]:
        """(R, Q): the hold's bounds on |σ̇| (1/s) and |σ̈| (1/s²); ∞ for the immediate hold."""
        return self._R, self._Q

    def _track(self, sigma: float, w: float, target: float, rate: float) -> tuple[float, float]:
        """One step of the rate- and acceleration-limited tracker towards ``target``."""
        dt, Q = self._dt, self._Q
        e = target - sigma
        if abs(e) <= 1e-12 and abs(w) <= Q * dt:
            return target, 0.0
        direction = 1.0 if e > 0 else -1.0
        speed = w * direction            # > 0: moving towards the target
        d, dq = abs(e), Q * dt
        # The fastest speed from which braking at Q_b = f Q, one step of Q_b Δt per period,
        # ends on the target: w_b² / (2 Q_b) + w_b Δt / 2 = d (and at most d / Δt: no step
        # past it); f < 1 leaves room for the rounding of the last steps. The speed changes by
        # at most Q Δt per period and stays within the rate bound (or comes down to it at Q).
        db = self.BRAKING_FRACTION * dq
        w_b = db * (math.sqrt(0.25 + 2.0 * d / (db * dt)) - 0.5)
        # (v ≤ (d/Δt + QΔt)/2: the step after this one can still end on the target.)
        speed = max(min(speed + dq, rate, w_b, d / dt, 0.5 * (d / dt + dq)), speed - dq)
        new = sigma + direction * speed * dt
        if (target - new) * direction <= 1e-12:
            return target, 0.0           # arrived
        return new, direction * speed

    def _update(self, context, discrete_state) -> None:
        fault = self._fault.Eval(context)[0]
        sigma_in = self._sigma.Eval(context)[0]
        cap = 1.0
        if self._cap.HasValue(context):
            c = float(self._cap.Eval(context)[0])
            cap = min(max(c, 0.0), 1.0) if math.isfinite(c) else 0.0
        previous, w, recovering = context.get_discrete_state(self._out).value()
        held = not (fault <= 0.5) or not np.isfinite(sigma_in)
        if not self._smooth or not np.isfinite(sigma_in):
            # (a non-finite σ_in is a computation failure, not a fault hold: σ = 0 at once)
            value = 0.0 if held else min(max(sigma_in, 0.0), previous + self._step, cap)
            state = (value, 0.0 if held else (value - previous) / self._dt, 0.0)
        elif held:
            value, w = self._track(previous, w, 0.0, self._R)
            state = (value, w, 1.0)
        else:
            wanted = max(sigma_in, 0.0)
            target = min(wanted, cap)
            capping = cap < wanted
            if capping and previous >= target - 1e-12:
                # The cap binds: down to it (or staying on it) with the hold's tracker; its
                # release is the restart's tracker (recovering).
                value, w = self._track(previous, w, target, self._R)
                recovering = 1.0
            elif recovering and previous < target:
                value, w = self._track(previous, w, target, self._R_up)
                if value >= target:
                    value, w, recovering = target, 0.0, 1.0 if capping else 0.0
            else:
                value = min(target, previous + self._step)
                w, recovering = (value - previous) / self._dt, 0.0
            state = (value, w, recovering)
        discrete_state.get_mutable_vector(self._out).SetFromVector(np.asarray(state))


#: :func:`hold_rates` leaves at least this fraction of each limit to the hold, if the plan itself
#: uses more (then the bound is the plan's own plus this fraction).
HOLD_BUDGET_FLOOR = 0.1


def hold_rates(trajectory, accel_limit_rad_s2, jerk_limit_rad_s3: float, sigma_max: float = 1.0,
               samples: int = 2000) -> tuple[float, float]:
    r"""The bounds (R in 1/s, Q in 1/s²) of a jerk-limited hold (:class:`SigmaGate`) of
    ``trajectory`` τ (joint positions, rad, of nominal time s) within joint accelerations
    ``a_i`` (rad/s²) and a jerk ``j`` (rad/s³).

    With ``V_i, A_i, J_i`` the largest |τ′_i|, |τ″_i|, |τ‴_i| along τ (``samples`` points)
    and σ ≤ σ_max, the joint motion during a hold obeys ``|q̈_i| ≤ A_i σ_max² + V_i R`` and
    ``|q‴_i| ≤ J_i σ_max³ + 3 A_i σ_max R + V_i Q`` (:class:`SigmaGate`), so::

        R = min_i (a_i − A_i σ_max²) / V_i
        Q = min_i (j − J_i σ_max³ − 3 A_i σ_max R) / V_i

    keeps them within ``a_i`` and ``j``. Each budget is at least :data:`HOLD_BUDGET_FLOOR` of
    its limit (a plan that already uses more than 90 % of a limit gets that much on top).
    Joints that do not move along τ do not bound R, Q; a static τ gives (∞, ∞).
    """
    t0, t1 = float(trajectory.start_time()), float(trajectory.end_time())
    ts = np.linspace(t0, t1, max(int(samples), 10))
    peaks = []
    for order in (1, 2, 3):
        d = trajectory.MakeDerivative(order)
        peaks.append(np.max(np.abs(np.hstack([d.value(t) for t in ts])), axis=1))
    V, A, J = peaks
    a = np.broadcast_to(np.asarray(accel_limit_rad_s2, dtype=float), V.shape)
    j = float(jerk_limit_rad_s3)
    sm = float(sigma_max)
    moving = V > 1e-9
    if not np.any(moving):
        return math.inf, math.inf
    budget_a = np.maximum(a - A * sm ** 2, HOLD_BUDGET_FLOOR * a)
    R = float(np.min(budget_a[moving] / V[moving]))
    budget_j = np.maximum(j - J * sm ** 3 - 3.0 * A * sm * R, HOLD_BUDGET_FLOOR * j)
    Q = float(np.min(budget_j[moving] / V[moving]))
    return R, Q
