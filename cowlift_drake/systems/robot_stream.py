"""RobotStreamPublisher: pushes the loop's σ, ρ, TCP speed and progress to a sample sink.

Every ``period_s`` (the scaling period, 10 ms → the 100 Hz robot stream of the lab session) a
periodic event reads its inputs and calls ``sink(sample)`` once with::

    sample = [σ, ρ, ‖v_WT‖, s/T]

σ the speed scale commanded to the trajectory source (1), ρ the partner's force projection
(N, :class:`~cowlift_drake.systems.force_scaling.ForceProjectionSigmoid`), ‖v_WT‖ the TCP's
linear speed in world (m/s; the last three entries of ``tcp_velocity`` = [ω; v]) and the
nominal progress s/T in [0, 1], all at the start of tick k, before the loop's updates at t_k: the
values the controller acts on at t_k. The event is a discrete update of the publisher's own
counter ``n(k+1) = n(k) + 1`` (samples pushed): at the start of the tick every input is already
in the cache (the sigmoid and the protective stop read the same values in their updates at
t_k), whereas a publish event, dispatched after the step, would recompute the kinematics of the
new state — four times the cost. Nothing else reads the counter, so the loop's numbers are the
same with and without the publisher. The sink stamps the sample (the LSL outlet of
:mod:`cowlift_drake.hardware.lsl` with ``pylsl.local_clock()`` at the call: the moment the
controller acts); it must be cheap (one ``push_sample``), it runs inside the real-time loop.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from pydrake.systems.framework import EventStatus, LeafSystem

from cowlift_drake.errors import CowliftError

#: Channel names (and units) of a sample, in order.
CHANNELS: tuple[tuple[str, str], ...] = (
    ("sigma", "1"), ("rho", "N"), ("tcp_speed", "m/s"), ("progress", "1"))


class RobotStreamPublisher(LeafSystem):
    """Calls ``sink([σ, ρ, ‖v‖, progress])`` every ``period_s`` (module docstring).

    .. pydrake_system::

        name: RobotStreamPublisher
        input_ports:
        - sigma
        - rho
        - tcp_velocity
        - progress
        output_ports: []

    Ports: inputs ``sigma`` (1), ``rho`` (1, N), ``tcp_velocity`` (6, [ω; v] in rad/s, m/s),
    ``progress`` (1); no outputs. State: the count of samples pushed (1).
    """

    def __init__(self, sink: Callable[[Sequence[float]], object], period_s: float):
        super().__init__()
        if not (period_s > 0 and math.isfinite(period_s)):
            raise CowliftError(f"RobotStreamPublisher: period_s = {period_s!r} must be > 0")
        self._sink = sink
        self._sigma = self.DeclareVectorInputPort("sigma", 1)
        self._rho = self.DeclareVectorInputPort("rho", 1)
        self._velocity = self.DeclareVectorInputPort("tcp_velocity", 6)
        self._progress = self.DeclareVectorInputPort("progress", 1)
        self._count = self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self._push)

    def _push(self, context, discrete_state) -> EventStatus:
        v = self._velocity.Eval(context)
        self._sink([float(self._sigma.Eval(context)[0]), float(self._rho.Eval(context)[0]),
                    math.sqrt(v[3] * v[3] + v[4] * v[4] + v[5] * v[5]),
                    float(self._progress.Eval(context)[0])])
        count = context.get_discrete_state(self._count).value()[0]
        discrete_state.get_mutable_vector(self._count).SetAtIndex(0, count + 1.0)
        return EventStatus.Succeeded()

    def samples_pushed(self, context) -> int:
        """How many samples this publisher pushed (its state in ``context``, the root's or its
        own)."""
        own = self.GetMyContextFromRoot(context) if context.get_system_id() != \
            self.get_system_id() else context
        return int(own.get_discrete_state(self._count).value()[0])
