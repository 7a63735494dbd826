"""RobotStreamPublisher: pushes the loop's σ, ρ, TCP speed and progress to a sample sink.

Every ``period_s`` (the scaling period, 10 ms → the 100 Hz robot stream of the lab session) a
periodic event reads its inputs and calls ``sink(sample)`` once with::

    sample = (σ, ρ, ‖v_WT‖, s/T)

σ the speed scale commanded to the trajectory source (1), ρ the partner's force projection
(N, :class:`~cowlift_drake.systems.force_scaling.ForceProjectionSigmoid`), ‖v_WT‖ the TCP's
linear speed in world (m/s; the last three entries of ``tcp_velocity`` = [ω; v]) and the
nominal progress s/T in [0, 1], all at the start of tick k, before the loop's updates at t_k: the
values the controller acts on at t_k. The event is a periodic discrete update (with no state to
update: the publisher is stateless): at the start of the tick every input is already in the
cache (the sigmoid and the protective stop read the same values in their updates at t_k),
whereas a publish event, dispatched after the step, would recompute the kinematics of the new
state — four times the cost. It changes nothing, so the loop's numbers are the same with and
without the publisher.

It runs inside the real-time loop, where between two ticks the loop's own work evicts the caches
and every call into C++ (pybind, ctypes) costs some 10–20 µs of CPU: so it makes one. The four
named inputs go through a (C++) ``Multiplexer`` into one 9-vector
``[σ, ρ, ω_x, ω_y, ω_z, v_x, v_y, v_z, s/T]``, read by one ``Eval`` per tick (instead of four),
no state is written (the session-5 counter cost two more calls), the event's status object is
made once, and the sink gets a tuple of those numbers. The sink stamps the sample (the LSL outlet of
:mod:`cowlift_drake.lab.lsl_outlets` with ``pylsl.local_clock()`` at the call: the moment the
controller acts, buffered and pushed in chunks); it must be cheap.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from pydrake.systems.framework import Diagram, DiagramBuilder, EventStatus, LeafSystem
from pydrake.systems.primitives import Multiplexer

from cowlift_drake.errors import CowliftError

#: Channel names (and units) of a sample, in order.
CHANNELS: tuple[tuple[str, str], ...] = (
    ("sigma", "1"), ("rho", "N"), ("tcp_speed", "m/s"), ("progress", "1"))

#: The publisher's inputs and their sizes, in the order of the multiplexed vector.
INPUTS: tuple[tuple[str, int], ...] = (("sigma", 1), ("rho", 1), ("tcp_velocity", 6),
                                       ("progress", 1))


class RobotSamplePusher(LeafSystem):
    """Calls ``sink((σ, ρ, ‖v‖, progress))`` every ``period_s`` from one 9-vector input
    (module docstring).

    .. pydrake_system::

        name: RobotSamplePusher
        input_ports:
        - loop_state
        output_ports: []

    Ports: input ``loop_state`` (9: σ, ρ [N], ω [rad/s], v [m/s], s/T); no outputs. No state.
    """

    def __init__(self, sink: Callable[[Sequence[float]], object], period_s: float):
        super().__init__()
        if not (period_s > 0 and math.isfinite(period_s)):
            raise CowliftError(f"RobotStreamPublisher: period_s = {period_s!r} must be > 0")
        self._sink = sink
        self._state = self.DeclareVectorInputPort("loop_state", sum(n for _, n in INPUTS))
        self._succeeded = EventStatus.Succeeded()
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self._push)

    def _push(self, context, discrete_state) -> EventStatus:
        x = self._state.Eval(context)
        self._sink((x[0], x[1], math.hypot(x[5], x[6], x[7]), x[8]))
        return self._succeeded


class RobotStreamPublisher(Diagram):
    """Calls ``sink((σ, ρ, ‖v‖, progress))`` every ``period_s`` (module docstring): a
    ``Multiplexer`` of the four named inputs into a :class:`RobotSamplePusher`.

    .. pydrake_system::

        name: RobotStreamPublisher
        input_ports:
        - sigma
        - rho
        - tcp_velocity
        - progress
        output_ports: []

    Ports: inputs ``sigma`` (1), ``rho`` (1, N), ``tcp_velocity`` (6, [ω; v] in rad/s, m/s),
    ``progress`` (1); no outputs. No state.
    """

    #: The pusher's class (a subclass may instrument it, e.g. benchmarks/lsl_markers.py).
    pusher_class = RobotSamplePusher

    def __init__(self, sink: Callable[[Sequence[float]], object], period_s: float):
        super().__init__()
        builder = DiagramBuilder()
        mux = builder.AddNamedSystem("inputs", Multiplexer([n for _, n in INPUTS]))
        self._pusher = builder.AddNamedSystem("push", self.pusher_class(sink, period_s))
        builder.Connect(mux.get_output_port(0), self._pusher.get_input_port(0))
        for i, (name, _) in enumerate(INPUTS):
            builder.ExportInput(mux.get_input_port(i), name)
        builder.BuildInto(self)
        self.set_name("robot_stream_publisher")
