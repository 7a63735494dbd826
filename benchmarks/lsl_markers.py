"""LSL markers and the 100 Hz robot stream in the controller's loop (issue 17).

Two measurements on the simulated station's transport loop (default scenario, first transport,
mode ``dmp_v``, ``--duration-s`` of controller time):

1. **Marker timestamp error against the controller's clock.** The loop runs in real time
   (``Simulator.set_target_realtime_rate(1)``, as ``run --hardware`` does). A publisher in the loop
   (the robot stream's ports, every scaling period of 10 ms) pushes the 100 Hz robot sample and,
   every ``--marker-every`` ticks, a ``transport_start`` marker stamped ``local_clock()`` at the
   moment it acts. The controller's clock of tick k is ``c_k = c_0 + t_k`` (LSL time of the
   real-time start plus the controller time t_k). An inlet receives the markers; the error is
   ``stamp_received + time_correction − c_k``: it includes how late the loop runs behind its
   real-time schedule. Also against the instant the tick actually started (``local_clock()`` read
   first thing in the tick): the stamping delay inside the tick. Reported: p50, p99, max of
   |error| (target p99 ≤ 1 ms), the push-to-receive change of the stamp (expected 0: LSL carries
   stamps exactly) and the real-time rate the loop achieved.
2. **Cost of the robot stream per tick.** (a) instrumented: CPU time (``time.thread_time``) spent
   in the robot sample's push per tick, against the loop's CPU per scaling tick (main thread CPU
   over the run ÷ ticks) in the same real-time run; (b) A/B: the same transport at full speed
   (real-time rate 0) without and with the robot stream, ``--repeats`` alternations, median CPU
   time of the runs. Target: ≤ 2 % of the loop's CPU.
3. **Robot stream before/after (issue 17's last gaps), same run.** Real-time runs alternating
   ``--repeats`` times between the session-5 stream (:class:`BeforePublisher`: four ``Eval`` per
   tick, :class:`BeforeOutlet`: one ``push_sample`` per tick) and the current one
   (:class:`~cowlift_drake.systems.robot_stream.RobotStreamPublisher`: the inputs multiplexed,
   one ``Eval``; :class:`~cowlift_drake.lab.lsl_outlets.RobotOutlet`: samples buffered with their
   stamps, one ``push_chunk`` per 10 ticks): CPU (``time.thread_time``) inside the publisher's
   event per tick against the loop's CPU per tick of the same run; medians over the repeats.

Run: ``.venv/bin/python -m benchmarks.lsl_markers [--duration-s 4 --repeats 3]``; writes
``benchmarks/results/lsl_markers.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import time

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import EventStatus, LeafSystem

from benchmarks._common import machine, write_json
from cowlift_drake.execution import build_transport_diagram, run_transport
from cowlift_drake.lab.lsl_outlets import MarkerOutlet, RobotOutlet, import_pylsl
from cowlift_drake.paths import DEFAULT_SCENARIO
from cowlift_drake.planning.transport import TransportPlanner
from cowlift_drake.scenario import load_scenario
from cowlift_drake.station.simulated import set_initial_configuration
from cowlift_drake.systems.robot_stream import RobotSamplePusher, RobotStreamPublisher


class MarkingPublisher(LeafSystem):
    """The robot stream's ports; every period pushes the robot sample (timed) and every
    ``every``-th period a marker, recording (controller time, stamp)."""

    def __init__(self, robot: RobotOutlet, markers: MarkerOutlet, period_s: float, every: int):
        super().__init__()
        self._robot, self._markers, self._every = robot, markers, every
        self._clock = import_pylsl().local_clock
        for name, size in (("sigma", 1), ("rho", 1), ("tcp_velocity", 6), ("progress", 1)):
            self.DeclareVectorInputPort(name, size)
        self.DeclareDiscreteState(1)   # as RobotStreamPublisher: at the start of the tick
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self._publish)
        self.ticks = 0
        self.push_cpu_s = 0.0
        self.eval_cpu_s = 0.0
        self.marks: list[tuple[float, float]] = []

    def _publish(self, context, discrete_state) -> EventStatus:
        acted = self._clock()   # the controller acts: its tick starts now (LSL clock)
        c0 = time.thread_time()
        v = self.get_input_port(2).Eval(context)
        sample = [float(self.get_input_port(0).Eval(context)[0]),
                  float(self.get_input_port(1).Eval(context)[0]),
                  math.sqrt(v[3] ** 2 + v[4] ** 2 + v[5] ** 2),
                  float(self.get_input_port(3).Eval(context)[0])]
        c1 = time.thread_time()
        self._robot.sink(sample)
        c2 = time.thread_time()
        self.eval_cpu_s += c1 - c0
        self.push_cpu_s += c2 - c1
        if self.ticks % self._every == 0:
            _, stamp = self._markers.push("transport_start", mode="dmp_v", trial=self.ticks)
            self.marks.append((context.get_time(), stamp, acted))
        self.ticks += 1
        return EventStatus.Succeeded()


class BeforeOutlet:
    """The session-5 robot outlet (the peer of part 3): one ``push_sample`` per tick, stamped
    by liblsl at the push."""

    def __init__(self, name: str):
        from cowlift_drake.lab.lsl_outlets import ROBOT_CHANNELS, ROBOT_TYPE, stream_info

        pylsl = import_pylsl()
        self.outlet = pylsl.StreamOutlet(stream_info(name, ROBOT_TYPE, ROBOT_CHANNELS, 100.0,
                                                     "float32", name))
        self._push = self.outlet.push_sample

    def sink(self, sample) -> None:
        self._push(sample)

    def flush(self) -> None:
        """Nothing buffered."""


class BeforePublisher(LeafSystem):
    """The session-5 RobotStreamPublisher: four named inputs, four ``Eval`` per tick, a list of
    floats, the counter read from the context and set."""

    def __init__(self, sink, period_s: float):
        super().__init__()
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


class _Clocked:
    """CPU time (``time.thread_time``) spent in ``_push``, per class (one run at a time)."""

    cpu_s = 0.0
    calls = 0

    def _push(self, context, discrete_state):
        c0 = time.thread_time()
        status = super()._push(context, discrete_state)
        _Clocked.cpu_s += time.thread_time() - c0
        _Clocked.calls += 1
        return status


class TimedBefore(_Clocked, BeforePublisher):
    pass


class _TimedPusher(_Clocked, RobotSamplePusher):
    pass


class TimedAfter(RobotStreamPublisher):
    pusher_class = _TimedPusher


def realtime_simulator(scenario, planned, publisher):
    """The simulator of a ``dmp_v`` loop with ``publisher`` as its robot stream, at
    the plan's start, paced at real time and initialized."""
    loop = build_transport_diagram(scenario, planned, "dmp_v", robot_stream=publisher)
    context = loop.diagram.CreateDefaultContext()
    set_initial_configuration(loop.station, context, planned.timed.trajectory.value(0).ravel(),
                              scenario.robot_model_instance)
    sim = Simulator(loop.diagram, context)
    sim.set_target_realtime_rate(1.0)
    sim.Initialize()
    return sim


def cost_run(scenario, planned, publisher, outlet) -> dict:
    """One real-time run with ``publisher`` in the loop: its CPU per tick and the loop's."""
    sim = realtime_simulator(scenario, planned, publisher)
    _Clocked.cpu_s, _Clocked.calls = 0.0, 0
    sim.ResetStatistics()
    cpu0 = time.thread_time()
    sim.AdvanceTo(scenario.simulation.duration_limit_s)
    loop_cpu = time.thread_time() - cpu0
    outlet.flush()
    ticks = _Clocked.calls
    return {"ticks": ticks, "stream_cpu_us_per_tick": 1e6 * _Clocked.cpu_s / ticks,
            "loop_cpu_us_per_tick": 1e6 * loop_cpu / ticks,
            "share_of_loop_cpu": _Clocked.cpu_s / loop_cpu,
            "real_time_rate_achieved": float(sim.get_actual_realtime_rate())}


def before_after(scenario, planned, repeats: int) -> dict:
    """Section 3 of the module docstring."""
    tag = f"{os.getpid()}-ba"
    before_out = BeforeOutlet(f"bench-robot-before-{tag}")
    after_out = RobotOutlet(f"bench-robot-after-{tag}", source_id=f"bench-robot-after-{tag}")
    period = scenario.simulation.scaling_period_s
    runs = {"before": [], "after": []}
    for _ in range(repeats):
        runs["before"].append(cost_run(scenario, planned, TimedBefore(before_out.sink, period),
                                       before_out))
        runs["after"].append(cost_run(scenario, planned, TimedAfter(after_out.sink, period),
                                      after_out))
    med = {k: {f: float(np.median([r[f] for r in v])) for f in v[0]} for k, v in runs.items()}
    return {"runs": runs, "median": med,
            "cpu_ratio_after_before": (med["after"]["stream_cpu_us_per_tick"]
                                       / med["before"]["stream_cpu_us_per_tick"])}


def realtime_run(scenario, planned, every: int) -> dict:
    pylsl = import_pylsl()
    tag = f"{os.getpid()}-{time.monotonic_ns()}"
    robot = RobotOutlet(f"bench-robot-{tag}", source_id=f"bench-robot-{tag}")
    markers = MarkerOutlet(f"bench-markers-{tag}", source_id=f"bench-markers-{tag}")
    found = pylsl.resolve_byprop("name", f"bench-markers-{tag}", 1, 10.0)
    inlet = pylsl.StreamInlet(found[0], max_buflen=60)
    inlet.open_stream(10.0)
    pub = MarkingPublisher(robot, markers, scenario.simulation.scaling_period_s, every)
    sim = realtime_simulator(scenario, planned, pub)
    context = sim.get_context()
    pub.push_cpu_s, pub.eval_cpu_s, pub.marks = 0.0, 0.0, []
    sim.ResetStatistics()
    c0 = pylsl.local_clock() - context.get_time()
    cpu0 = time.thread_time()
    sim.AdvanceTo(scenario.simulation.duration_limit_s)
    loop_cpu = time.thread_time() - cpu0
    correction = inlet.time_correction(timeout=5.0)
    marks = {round(m[0] / scenario.simulation.scaling_period_s): m for m in pub.marks}
    received = {}
    deadline = time.monotonic() + 10.0
    while len(received) < len(marks) and time.monotonic() < deadline:
        chunk, ts = inlet.pull_chunk(timeout=0.2)
        for sample, stamp in zip(chunk, ts, strict=True):
            tick = int(sample[0].rsplit("trial=", 1)[1])   # = round(t / period)
            if tick in marks:
                received[tick] = stamp
    keys = sorted(received)
    stamps = np.array([received[k] for k in keys])
    pushed = np.array([marks[k][1] for k in keys])
    ctrl = np.array([c0 + marks[k][0] for k in keys])
    err = np.abs(stamps + correction - ctrl)
    acted = np.array([marks[k][2] for k in keys])
    err_tick = np.abs(stamps + correction - acted)
    ticks = pub.ticks
    return {
        "markers": len(keys), "markers_pushed": len(pub.marks),
        "marker_error_ms": {"p50": 1e3 * float(np.percentile(err, 50)),
                            "p99": 1e3 * float(np.percentile(err, 99)),
                            "max": 1e3 * float(np.max(err))},
        "marker_error_vs_tick_start_ms": {
            "p50": 1e3 * float(np.percentile(err_tick, 50)),
            "p99": 1e3 * float(np.percentile(err_tick, 99)),
            "max": 1e3 * float(np.max(err_tick))},
        "stamp_change_push_to_receive_s": float(np.max(np.abs(stamps - pushed))),
        "time_correction_s": float(correction),
        "ticks": ticks,
        "robot_push_cpu_us_per_tick": 1e6 * pub.push_cpu_s / ticks,
        "robot_inputs_eval_cpu_us_per_tick": 1e6 * pub.eval_cpu_s / ticks,
        "loop_cpu_us_per_tick": 1e6 * loop_cpu / ticks,
        "robot_push_share_of_loop_cpu": pub.push_cpu_s / loop_cpu,
        "robot_inputs_eval_share_of_loop_cpu": pub.eval_cpu_s / loop_cpu,
        "real_time_rate_achieved": float(sim.get_actual_realtime_rate()),
    }


def ab_runs(scenario, planned, repeats: int) -> dict:
    tag = f"{os.getpid()}-ab"
    robot = RobotOutlet(f"bench-robot-{tag}", source_id=f"bench-robot-{tag}")
    cpu = {"without": [], "with": []}
    for _ in range(repeats):
        for key in ("without", "with"):
            stream = (RobotStreamPublisher(robot.sink, scenario.simulation.scaling_period_s)
                      if key == "with" else None)
            c0 = time.process_time()
            run_transport(scenario, planned, "dmp_v", robot_stream=stream, settle_s=0.0)
            cpu[key].append(time.process_time() - c0)
    med = {k: float(np.median(v)) for k, v in cpu.items()}
    return {"cpu_s": cpu, "median_cpu_s": med,
            "overhead_share": (med["with"] - med["without"]) / med["without"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=4.0)
    ap.add_argument("--marker-every", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    scenario = load_scenario(DEFAULT_SCENARIO)
    scenario = dataclasses.replace(scenario, simulation=dataclasses.replace(
        scenario.simulation, duration_limit_s=args.duration_s))
    planned = TransportPlanner(scenario).plan(0, "dmp")
    rt = realtime_run(scenario, planned, args.marker_every)
    ab = ab_runs(scenario, planned, args.repeats)
    ba = before_after(scenario, planned, args.repeats)
    load = os.getloadavg()
    result = {"machine": machine(), "args": vars(args), "load_average": load, "realtime": rt,
              "ab": ab, "before_after": ba}
    path = write_json("lsl_markers.json", result)
    e = rt["marker_error_ms"]
    e2 = rt["marker_error_vs_tick_start_ms"]
    print(f"markers: {rt['markers']} of {rt['markers_pushed']}; |stamp − controller schedule "
          f"c0 + t_k| p50 {e['p50']:.3f} ms, p99 {e['p99']:.3f} ms, max {e['max']:.3f} ms; "
          f"|stamp − tick start| p50 {e2['p50']:.3f} ms, p99 {e2['p99']:.3f} ms; stamp change "
          f"push→receive {rt['stamp_change_push_to_receive_s']:.1e} s; real-time rate "
          f"{rt['real_time_rate_achieved']:.3f}")
    print(f"robot stream: push {rt['robot_push_cpu_us_per_tick']:.1f} µs + reading its inputs "
          f"{rt['robot_inputs_eval_cpu_us_per_tick']:.1f} µs CPU per tick vs loop "
          f"{rt['loop_cpu_us_per_tick']:.1f} µs per tick = "
          f"{100 * rt['robot_push_share_of_loop_cpu']:.2f} % + "
          f"{100 * rt['robot_inputs_eval_share_of_loop_cpu']:.2f} % (instrumented, real time); "
          f"A/B at "
          f"full speed: {ab['median_cpu_s']['without']:.3f} s → {ab['median_cpu_s']['with']:.3f} "
          f"s CPU ({100 * ab['overhead_share']:+.2f} %)")
    for key in ("before", "after"):
        m = ba["median"][key]
        print(f"robot stream {key}: {m['stream_cpu_us_per_tick']:.1f} µs CPU per tick in the "
              f"publisher vs loop {m['loop_cpu_us_per_tick']:.1f} µs = "
              f"{100 * m['share_of_loop_cpu']:.2f} % (median of {args.repeats} real-time runs, "
              f"rate {m['real_time_rate_achieved']:.2f})")
    print(f"after/before CPU per tick: {ba['cpu_ratio_after_before']:.2f}; load average "
          f"{load[0]:.2f}, {load[1]:.2f}, {load[2]:.2f}")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
