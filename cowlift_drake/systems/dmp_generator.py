"""DmpGenerator: a learned DMP as a Drake system that produces the personalized path.

The paper keeps only the *path* of the DMP rollout (the timing is redone within the speed limits),
so the main output is the path, computed once per (start, goal) and cached by Drake::

    path = [y(t_0), y(t_1), …, y(t_K)],  t_k = k Δt,  y from the DMP's exact batch rollout to
    (y0 = start, g = goal), cut where ‖y − g‖∞ < goal_tolerance_rad (≤ 2τ) and ended on g.

Optionally (``online=True``) it also integrates the DMP as discrete state with
:meth:`Dmp.step` every ``period_s`` — the classical online DMP, exposed for comparison and for
users who want to modulate the DMP directly (the paper does not; execution goes through the
checked, re-timed path).

Ports:

- input ``start`` (n, rad) and ``goal`` (n, rad), optional: when connected they override the
  numeric parameters ``start``/``goal`` (set at construction, or with :meth:`set_start_goal`).
- output ``path`` (abstract ``numpy.ndarray`` K × n, rad): the path above; cached, recomputed only
  when the start, goal or parameters change.
- outputs ``position`` (n, rad) and ``velocity`` (n, rad/s), only with ``online=True``: the online
  rollout's state; ``phase`` (1) its canonical-system phase x.

References: the DMP of :mod:`cowlift_drake.dmp.primitive` — Ijspeert et al., "Dynamical Movement
Primitives: Learning Attractor Models for Motor Behaviors," Neural Computation 25(2), 2013,
doi:10.1162/NECO_a_00393; its robust formulation, Pastor et al., ICRA 2009,
doi:10.1109/ROBOT.2009.5152385.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import Value
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from cowlift_drake.dmp.primitive import Dmp, DmpState
from cowlift_drake.errors import DmpError

#: Where the DMP path is cut before its goal (rad, max-norm): the rollout's last millimetres
#: creep toward g along a direction that can differ from the approach (a near-cusp that forces
#: TOPPRA to a stop); ending the path with a straight step of at most this size avoids it.
GOAL_TOLERANCE_RAD = 5e-3


def generate_path(dmp: Dmp, start: np.ndarray, goal: np.ndarray, *, path_dt_s: float = 0.01,
                  goal_tolerance_rad: float = GOAL_TOLERANCE_RAD) -> np.ndarray:
    """Positions of the DMP rollout from ``start`` to ``goal`` (K × n, rad).

    The transformation system reaches g only asymptotically (at t = τ it still lags by a few
    mrad for a moved goal), so the rollout runs up to 2τ on a ``path_dt_s`` grid and is cut at
    the first sample with ``‖y − g‖∞ < goal_tolerance_rad``, and ``g`` itself is appended (a
    step below the tolerance, invisible to the timing). Raises :class:`DmpError` if
    the rollout does not get that close.
    """
    start = np.asarray(start, float)
    goal = np.asarray(goal, float)
    t = np.arange(0.0, 2.0 * dmp.duration_s + 0.5 * path_dt_s, path_dt_s)
    y = np.asarray(dmp.rollout(t, y0=start, goal=goal).y)
    err = np.max(np.abs(y - goal), axis=1)
    close = np.flatnonzero(err < goal_tolerance_rad)
    if close.size == 0:
        raise DmpError(
            f"the DMP rollout does not reach the goal within {t[-1]:.1f} s "
            f"(final error {err[-1]:.2e} rad > {goal_tolerance_rad:.1e} rad)"
        )
    return np.vstack([y[: close[0] + 1], goal[None, :]])


class DmpGenerator(LeafSystem):
    """A learned :class:`~cowlift_drake.dmp.primitive.Dmp` producing paths (see the module docstring).

    .. pydrake_system::

        name: DmpGenerator
        input_ports:
        - start
        - goal
        output_ports:
        - path
        - position (optional)
        - velocity (optional)
        - phase (optional)

    The outputs ``position``, ``velocity`` and ``phase`` exist only with ``online=True``; the
    ports' sizes, units and meaning are in the module docstring.
    """

    def __init__(
        self,
        dmp: Dmp,
        start: np.ndarray | None = None,
        goal: np.ndarray | None = None,
        *,
        path_dt_s: float = 0.01,
        goal_tolerance_rad: float = GOAL_TOLERANCE_RAD,
        online: bool = False,
        period_s: float = 0.004,
    ):
        super().__init__()
        n = dmp.n_joints
        if not (np.isfinite(path_dt_s) and path_dt_s > 0):
            raise DmpError(f"DmpGenerator: path_dt_s must be > 0, got {path_dt_s!r}")
        if not (np.isfinite(period_s) and period_s > 0):
            raise DmpError(f"DmpGenerator: period_s must be > 0, got {period_s!r}")
        self._dmp = dmp
        self._dt = float(path_dt_s)
        self._tol = float(goal_tolerance_rad)
        self._period = float(period_s)
        start = dmp.y0 if start is None else np.asarray(start, float)
        goal = dmp.goal if goal is None else np.asarray(goal, float)
        for name, v in (("start", start), ("goal", goal)):
            if v.shape != (n,) or not np.all(np.isfinite(v)):
                raise DmpError(f"DmpGenerator: {name} must be {n} finite values, got {v!r}")
        self._start_param = self.DeclareNumericParameter(BasicVector(start))
        self._goal_param = self.DeclareNumericParameter(BasicVector(goal))
        self._start_in = self.DeclareVectorInputPort("start", n)
        self._goal_in = self.DeclareVectorInputPort("goal", n)
        self.DeclareAbstractOutputPort(
            "path", lambda: Value(np.zeros((0, n))), self._calc_path,
            prerequisites_of_calc={self.all_parameters_ticket(), self.all_input_ports_ticket()},
        )
        self._online = online
        if online:
            # State: [y (n), yd (n), t (1)].
            self._x = self.DeclareDiscreteState(2 * n + 1)
            self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
            self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self._update)
            self.DeclareVectorOutputPort(
                "position", n, lambda c, o: o.SetFromVector(self._xv(c)[:n]), {self.xd_ticket()}
            )
            self.DeclareVectorOutputPort(
                "velocity", n, lambda c, o: o.SetFromVector(self._xv(c)[n:2 * n]),
                {self.xd_ticket()},
            )
            self.DeclareVectorOutputPort(
                "phase", 1,
                lambda c, o: o.SetAtIndex(0, float(self._dmp.phase(self._xv(c)[-1]))),
                {self.xd_ticket()},
            )

    # -- start / goal --------------------------------------------------------------------------
    def set_start_goal(self, context: Context, start: np.ndarray, goal: np.ndarray) -> None:
        """Set the start/goal parameters (used where the input ports are not connected)."""
        context.get_mutable_numeric_parameter(0).SetFromVector(np.asarray(start, float))
        context.get_mutable_numeric_parameter(1).SetFromVector(np.asarray(goal, float))

    def start_goal(self, context: Context) -> tuple[np.ndarray, np.ndarray]:
        start = (self._start_in.Eval(context) if self._start_in.HasValue(context)
                 else context.get_numeric_parameter(0).get_value())
        goal = (self._goal_in.Eval(context) if self._goal_in.HasValue(context)
                else context.get_numeric_parameter(1).get_value())
        return np.array(start, float), np.array(goal, float)

    # -- path ----------------------------------------------------------------------------------
    def compute_path(self, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """The path to ``goal`` from ``start`` (see :func:`generate_path`), K × n rad."""
        return generate_path(self._dmp, start, goal, path_dt_s=self._dt,
                             goal_tolerance_rad=self._tol)

    def _calc_path(self, context: Context, output) -> None:
        output.set_value(self.compute_path(*self.start_goal(context)))

    # -- online rollout ------------------------------------------------------------------------
    def _xv(self, context: Context) -> np.ndarray:
        return context.get_discrete_state(self._x).value()

    def _initialize(self, context: Context, discrete_state) -> None:
        start, _ = self.start_goal(context)
        n = self._dmp.n_joints
        discrete_state.get_mutable_vector(self._x).SetFromVector(
            np.concatenate([start, np.zeros(n), [0.0]])
        )

    def _update(self, context: Context, discrete_state) -> None:
        n = self._dmp.n_joints
        xv = self._xv(context)
        start, goal = self.start_goal(context)
        state = DmpState(t_s=float(xv[-1]), y=xv[:n], yd=xv[n:2 * n],
                         x=float(self._dmp.phase(xv[-1])), y0=start, goal=goal,
                         tau_s=self._dmp.duration_s)
        nxt = self._dmp.step(state, self._period)
        discrete_state.get_mutable_vector(self._x).SetFromVector(
            np.concatenate([nxt.y, nxt.yd, [nxt.t_s]])
        )
