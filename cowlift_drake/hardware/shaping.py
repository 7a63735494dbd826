"""Velocity-, acceleration- and jerk-limited tracking of a joint setpoint, one step per period.

Used by ``cowlift fanuc-bridge`` to shape its commands against the controller's threshold tables
and by ``cowlift fake-fanuc``'s "smooth" limit mode. Per joint, with T the period and x the
target::

    e   = x − (q + v_x T)            (v_x = (x − x_prev) / T, the target's own speed)
    w   = sign(e) · min(|e| / T, w_b(|e|)),  w_b: the speed a jerk-limited stop covers in |e|
    v_d = clamp(v_x + w, ±v_lim)
    a   = clamp((v_d − v) / T, ±a_lim),  then clamp(a, a_prev ± j_lim T)
    v   = clamp(v + a T, ±v_lim),  a = (v − v_prev) / T,  q = q + v T

A target that already moves within the limits passes unchanged (q = x).
"""

from __future__ import annotations

import numpy as np


class JerkShaper:
    """Limited tracking of a setpoint (module docstring). State: the last output ``q`` (rad),
    ``v`` (rad/s), ``a`` (rad/s²) and the last target ``x_prev``."""

    #: Fraction of the acceleration limit the braking law plans with (the rest is room for the
    #: jerk limit's rounding of the deceleration).
    BRAKING_FRACTION = 0.5
    #: Time constants (in periods) of the feedback on the position and velocity error.
    POSITION_TAU = 25.0
    VELOCITY_TAU = 12.0

    def __init__(self, q0: np.ndarray, period_s: float, v_lim: np.ndarray, a_lim: np.ndarray,
                 j_lim: np.ndarray):
        self.T = float(period_s)
        self.v_lim, self.a_lim, self.j_lim = (np.asarray(x, float) for x in (v_lim, a_lim, j_lim))
        self.reset(q0)
        #: Steps whose output differed from the target (the limits were active).
        self.limited = 0

    def reset(self, q: np.ndarray) -> None:
        """At rest at ``q``."""
        self.q = np.array(q, float, copy=True)
        self.v = np.zeros_like(self.q)
        self.a = np.zeros_like(self.q)
        self.x_prev = self.q.copy()
        self.vx_prev = np.zeros_like(self.q)

    def step(self, target: np.ndarray, steps: int = 1) -> np.ndarray:
        """One period toward ``target``; ``steps`` > 1: the ``steps − 1`` periods before were
        not answered, and the controller coasted through them at the last velocity."""
        T = self.T
        for _ in range(steps - 1):
            self.q = self.q + self.v * T
        x = np.asarray(target, float)
        v_x = (x - self.x_prev) / (T * steps)
        a_x = (v_x - self.vx_prev) / T
        self.x_prev, self.vx_prev = x.copy(), v_x
        e = x - (self.q + v_x * T)          # where the target will be vs where we would be
        # The speed from which a jerk-limited stop (deceleration ramping to a_b at j) covers
        # |e|: w² / (2 a_b) + w a_b / (2 j) = |e|.
        a_b = self.BRAKING_FRACTION * self.a_lim
        c = a_b * a_b / self.j_lim
        brake = 0.5 * (np.sqrt(c * c + 8.0 * a_b * np.abs(e)) - c)
        w_d = np.sign(e) * np.minimum(np.abs(e) / (self.POSITION_TAU * T), brake)
        w = self.v - (v_x - a_x * T)        # our speed relative to the target's previous one
        a = a_x + (w_d - w) / (self.VELOCITY_TAU * T)
        if np.max(np.abs(e)) < 1e-12 and np.max(np.abs(w)) < 1e-12:
            a = a_x                          # on the target: feed-forward only
        a = np.clip(a, -self.a_lim, self.a_lim)
        a = np.clip(a, self.a - self.j_lim * T, self.a + self.j_lim * T)
        v = np.clip(self.v + a * T, -self.v_lim, self.v_lim)
        q = self.q + v * T
        if np.max(np.abs(q - x)) > 1e-6:
            self.limited += 1
        self.a, self.v, self.q = (v - self.v) / T, v, q
        return self.q
