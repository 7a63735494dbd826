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

The step runs in the bridge's real-time tick, once per status: it works on plain Python floats
per joint (a few microseconds for six joints, against about 0.1 ms for the same arithmetic as
some thirty numpy operations on 6-vectors); every operation is the same IEEE double operation in
the same order, so the result is bit for bit what the vector form gives.
"""

from __future__ import annotations

import math

import numpy as np


class _FloatVector:
    """A per-joint vector attribute of :class:`JerkShaper`: kept in ``_<name>`` as a list of
    floats (the step's arithmetic), read as a new numpy array, written from any sequence;
    ``after_set``: the name of a method to call after a write."""

    def __init__(self, *, writable: bool = True, after_set: str | None = None):
        self.writable, self.after_set = writable, after_set

    def __set_name__(self, owner, name: str) -> None:
        self.name, self.attr = name, "_" + name

    def __get__(self, obj, owner=None):
        return self if obj is None else np.array(getattr(obj, self.attr))

    def __set__(self, obj, value) -> None:
        if not self.writable:
            raise AttributeError(f"{self.name} is read-only")
        setattr(obj, self.attr, _floats(value))
        if self.after_set is not None:
            getattr(obj, self.after_set)()


class JerkShaper:
    """Limited tracking of a setpoint (module docstring). State: the last output ``q`` (rad),
    ``v`` (rad/s), ``a`` (rad/s²) and the last target ``x_prev`` (numpy arrays when read or
    set; kept as floats inside). The limits ``v_lim``, ``a_lim``, ``j_lim`` (rad/s, rad/s²,
    rad/s³) may be replaced (e.g. a slower speed limit for a splice)."""

    #: Fraction of the acceleration limit the braking law plans with (the rest is room for the
    #: jerk limit's rounding of the deceleration).
    BRAKING_FRACTION = 0.5
    #: Time constants (in periods) of the feedback on the position and velocity error.
    POSITION_TAU = 25.0
    VELOCITY_TAU = 12.0

    def __init__(self, q0: np.ndarray, period_s: float, v_lim: np.ndarray, a_lim: np.ndarray,
                 j_lim: np.ndarray):
        self.T = float(period_s)
        self._v_lim: list[float] = []
        self._a_lim: list[float] = []
        self._j_lim: list[float] = []
        self.v_lim, self.a_lim, self.j_lim = v_lim, a_lim, j_lim
        self.reset(q0)
        #: Steps whose output differed from the target (the limits were active).
        self.limited = 0

    # ---- state and limits as arrays (_FloatVector: floats inside, numpy arrays outside) ----
    q = _FloatVector()
    v = _FloatVector()
    a = _FloatVector()
    x_prev = _FloatVector(writable=False)
    v_lim = _FloatVector()
    a_lim = _FloatVector(after_set="_braking")
    j_lim = _FloatVector(after_set="_braking")

    def _braking(self) -> None:
        """Per joint: a_b = f · a_lim, c = a_b² / j_lim, 8 a_b (the braking law's constants)."""
        if len(self._a_lim) != len(self._j_lim):
            return                  # during __init__, before both are set
        self._a_b = [self.BRAKING_FRACTION * a for a in self._a_lim]
        self._c = [ab * ab / j for ab, j in zip(self._a_b, self._j_lim, strict=True)]
        self._a_b8 = [8.0 * ab for ab in self._a_b]

    def reset(self, q: np.ndarray) -> None:
        """At rest at ``q``."""
        self._q = _floats(q)
        n = len(self._q)
        self._v = [0.0] * n
        self._a = [0.0] * n
        self._x_prev = list(self._q)
        self._vx_prev = [0.0] * n

    def stopping_point(self) -> np.ndarray:
        """Where each joint comes to rest braking from its speed as :meth:`step` does
        (deceleration ramping to ``a_b`` at ``j_lim``): ``q + sign(v) (v² / (2 a_b) +
        |v| a_b / (2 j))`` (rad)."""
        return np.array([qi + math.copysign(vi * vi / (2.0 * ab) + abs(vi) * ab / (2.0 * j), vi)
                         for qi, vi, ab, j in zip(self._q, self._v, self._a_b, self._j_lim,
                                                  strict=True)])

    def track(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> None:
        """At ``q`` (rad), ``v`` (rad/s), ``a`` (rad/s²) as after following a target that moved
        exactly so (its last position ``q``, its speed ``v``): the next :meth:`step` toward a
        target that goes on within the limits returns it unchanged."""
        self._q, self._v, self._a = _floats(q), _floats(v), _floats(a)
        self._x_prev, self._vx_prev = list(self._q), list(self._v)

    def retarget(self, target: np.ndarray) -> None:
        """Make ``target`` the target at rest (no feed-forward of its jump): the next
        :meth:`step` toward it brakes or moves there within the limits."""
        self._x_prev = _floats(target)
        self._vx_prev = [0.0] * len(self._x_prev)

    def step(self, target: np.ndarray, steps: int = 1) -> np.ndarray:
        """One period toward ``target``; ``steps`` > 1: the ``steps − 1`` periods before were
        not answered, and the controller coasted through them at the last velocity. Returns
        the new ``q`` (a new array)."""
        T = self.T
        q0, v0, a0 = self._q, self._v, self._a
        for _ in range(steps - 1):
            q0 = [qi + vi * T for qi, vi in zip(q0, v0, strict=True)]
        x = _floats(target)
        n = len(x)
        Ts = T * steps
        ptT = self.POSITION_TAU * T
        vtT = self.VELOCITY_TAU * T
        v_x = [(x[i] - self._x_prev[i]) / Ts for i in range(n)]
        a_x = [(v_x[i] - self._vx_prev[i]) / T for i in range(n)]
        # e: where the target will be vs where we would be; w: our speed relative to the
        # target's previous one.
        e = [x[i] - (q0[i] + v_x[i] * T) for i in range(n)]
        w = [v0[i] - (v_x[i] - a_x[i] * T) for i in range(n)]
        on_target = (max(abs(ei) for ei in e) < 1e-12 and max(abs(wi) for wi in w) < 1e-12)
        q, v, a = [0.0] * n, [0.0] * n, [0.0] * n
        limited = False
        for i in range(n):
            if on_target:
                ai = a_x[i]                  # on the target: feed-forward only
            else:
                # The speed from which a jerk-limited stop (deceleration ramping to a_b at j)
                # covers |e|: w² / (2 a_b) + w a_b / (2 j) = |e|.
                ae = abs(e[i])
                c = self._c[i]
                brake = 0.5 * (math.sqrt(c * c + self._a_b8[i] * ae) - c)
                sign = 1.0 if e[i] > 0.0 else (-1.0 if e[i] < 0.0 else 0.0)
                w_d = sign * min(ae / ptT, brake)
                ai = a_x[i] + (w_d - w[i]) / vtT
            a_lim, j_step, v_lim = self._a_lim[i], self._j_lim[i] * T, self._v_lim[i]
            ai = min(max(ai, -a_lim), a_lim)
            ai = min(max(ai, a0[i] - j_step), a0[i] + j_step)
            vi = min(max(v0[i] + ai * T, -v_lim), v_lim)
            qi = q0[i] + vi * T
            if abs(qi - x[i]) > 1e-6:
                limited = True
            q[i], v[i], a[i] = qi, vi, (vi - v0[i]) / T
        if limited:
            self.limited += 1
        self._x_prev, self._vx_prev = x, v_x
        self._q, self._v, self._a = q, v, a
        return np.array(q)


def _floats(value) -> list[float]:
    """A 1-D array-like as a new list of Python floats."""
    return np.asarray(value, dtype=float).reshape(-1).tolist()
