"""RobotStreamPublisher: pushes the loop's σ, ρ, TCP speed and progress to a sample sink.

Every ``period_s`` (the scaling period, 10 ms → the 100 Hz robot stream of the lab session) a
periodic publish event reads its inputs and calls ``sink(sample)`` once with::

    sample = [σ, ρ, ‖v_WT‖, s/T]

σ the speed scale commanded to the trajectory source (1), ρ the partner's force projection
(N, :class:`~cowlift_drake.systems.force_scaling.ForceProjectionSigmoid`), ‖v_WT‖ the TCP's
linear speed in world (m/s; the last three entries of ``tcp_velocity`` = [ω; v]) and the
nominal progress s/T in [0, 1]. A publish event changes no state, so the loop's numbers are the
same with and without it. The sink stamps the sample (the LSL outlet of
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
    ``progress`` (1); no outputs.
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
        self.DeclarePeriodicPublishEvent(period_s, 0.0, self._publish)

    def _publish(self, context) -> EventStatus:
        v = self._velocity.Eval(context)
        self._sink([float(self._sigma.Eval(context)[0]), float(self._rho.Eval(context)[0]),
                    math.sqrt(v[3] * v[3] + v[4] * v[4] + v[5] * v[5]),
                    float(self._progress.Eval(context)[0])])
        return EventStatus.Succeeded()
