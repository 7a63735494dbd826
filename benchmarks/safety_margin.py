"""Benchmark: executed TCP speed under a pushing partner, protective-stop reaction, monitor cost.

On transport 1 of the default scenario (simulated station, closed loop of ``run_transport``):

1. **Overshoot vs push amplitude** (0–250 N): scripted partners
   (:class:`~cowlift_drake.systems.partner.scripted.ScriptedPartner`: step bursts of 0.25 s every
   second along the motion, a 2 Hz square wave along the motion, step bursts downward) in
   ``dmp`` (σ ≡ 1: the robot keeps its nominal speed, the worst case) and ``dmp_v``. For each:
   the peak measured TCP speed sampled every controller period (4 ms) before any protective stop,
   its ratio to the plan's peak and to the 0.20 m/s nominal limit, and whether/why the stop
   tripped. The peer, in the same run: the previous configuration (plans at 0.98 × limits,
   simulated servo damping 1/20 of today's).
2. **Reaction time** of the protective stop to an overpowering partner (200 and 250 N, steps
   and 1000 N/s ramps, downward and along the motion): time from the force onset and from the
   first sample at which a joint's actuator saturates (``k_p |q_c − q| + |g(q)| ≥ τ_max``, the
   static torque demand of the simulated driver, from the 10 ms log) to the trip.
3. **Monitor cost per tick**: the wall time spent in the protective stop's own callbacks (its
   4 ms update with the input evaluations it triggers, and its feed-through outputs), from an
   instrumented subclass, as a fraction of the loop's wall time.

Targets (issue 13): 0 runs over 0.20 m/s without a trip; trip within 50 ms; monitor ≤ 5 % of the
loop's wall time. Writes ``benchmarks/results/safety_margin.json``.

Run: ``.venv/bin/python -m benchmarks.safety_margin [--quick]``. Not a test.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from benchmarks._common import machine, write_json
from cowlift_drake.execution import make_protective_stop, run_transport
from cowlift_drake.paths import DEFAULT_SCENARIO
from cowlift_drake.planning.transport import TIMING_MARGIN, TransportPlanner
from cowlift_drake.scenario import load_scenario
from cowlift_drake.systems.partner.scripted import ForceScript, ScriptedPartner
from cowlift_drake.systems.protective_stop import ProtectiveStop, ProtectiveStopMonitor

NOMINAL_M_S = 0.20

#: The configuration before issue 13 (the peer): plan margin and servo damping.
PREVIOUS = {"timing_margin": 0.02, "kd_scale": 1.0 / 20.0}


def saturation_onset_s(log: dict, plant, robot, kp, effort) -> float | None:
    """First logged time (s) at which a joint's static torque demand reaches its effort limit.

    ``u_i = k_p,i (q_c,i − q_i) − g_i(q)`` (PD on the tracking error plus the gravity
    feed-forward, N·m; damping left out: quasi-static) against ``τ_max,i``; ``None`` if never.
    """
    context = plant.CreateDefaultContext()
    q = np.column_stack([log[f"q{i}_rad"] for i in range(1, 7)])
    qc = np.column_stack([log[f"qd{i}_rad"] for i in range(1, 7)])
    kp, effort = np.asarray(kp, float), np.asarray(effort, float)
    for k in range(q.shape[0]):
        plant.SetPositions(context, robot, q[k])
        g = plant.GetVelocitiesFromArray(robot, plant.CalcGravityGeneralizedForces(context))
        u = kp * (qc[k] - q[k]) - g
        if np.any(np.abs(u) >= effort):
            return float(log["t_s"][k])
    return None


def robot_effort_limits(plant, robot) -> np.ndarray:
    """Effort limits (N·m) of the robot's actuators, in joint order."""
    limits = [plant.get_joint_actuator(i).effort_limit()
              for i in plant.GetJointActuatorIndices(robot)]
    return np.asarray(limits, float)


def configured(scenario, *, kd_scale: float = 1.0):
    return dataclasses.replace(scenario, driver=dataclasses.replace(
        scenario.driver, kd=[k * kd_scale for k in scenario.driver.kd]))


def plan(scenario, timing_margin: float):
    return TransportPlanner(scenario, timing_margin=timing_margin).plan(0, "dmp")


def push_cases(amplitudes) -> list[tuple[str, ForceScript]]:
    cases = []
    for a in amplitudes:
        cases.append((f"bursts_along_{a:g}N", ForceScript(
            amplitude_N=a, waveform="bursts", direction="along_motion", fallback=(0, 1, 0),
            frequency_hz=1.0, burst_s=0.25)))
        cases.append((f"square_along_{a:g}N", ForceScript(
            amplitude_N=a, waveform="square", direction="along_motion", fallback=(0, 1, 0),
            frequency_hz=2.0)))
        cases.append((f"bursts_down_{a:g}N", ForceScript(
            amplitude_N=a, waveform="bursts", direction="fixed", fallback=(0, 0, -1),
            frequency_hz=1.0, burst_s=0.25)))
    return cases


def one_run(scenario, planned, mode, script, rate=np.inf):
    run = run_transport(scenario, planned, mode,
                        human=ScriptedPartner(script, force_rate_limit_N_s=rate))
    s = run.summary
    trip = s["protective_stop"]
    return run, {
        "peak_before_trip_m_s": s["max_tcp_speed_monitored_m_s"],
        "planned_peak_m_s": planned.summary()["max_tcp_speed_m_s"],
        "ratio_to_plan": s["max_tcp_speed_monitored_m_s"] / planned.summary()["max_tcp_speed_m_s"],
        "ratio_to_nominal": s["max_tcp_speed_monitored_m_s"] / NOMINAL_M_S,
        "tripped": trip is not None,
        "cause": None if trip is None else trip["cause"],
        "trip_t_s": None if trip is None else trip["t_s"],
        "completed": s["completed"],
        "over_nominal_without_trip": trip is None and s["max_tcp_speed_monitored_m_s"] > NOMINAL_M_S,
    }


class TimedMonitor(ProtectiveStopMonitor):
    """A ProtectiveStopMonitor that adds up the wall time of its own callbacks (s)."""

    def __init__(self, *args, **kwargs):
        self.spent_s = 0.0
        self.calls = 0
        self.position_calls = 0
        self.tcp_velocity_s = 0.0   # of spent_s: evaluating the TCP velocity input
        super().__init__(*args, **kwargs)

    def _timed(self, fn, *args):
        t0 = time.perf_counter()
        try:
            return fn(*args)
        finally:
            self.spent_s += time.perf_counter() - t0
            self.calls += 1

    def _update(self, context, discrete_state):
        def update():
            # The TCP velocity first: computed here if the velocity-scaling law has not read it
            # yet at this instant, a cache hit otherwise (and then a hit for the law).
            t0 = time.perf_counter()
            self._v_tcp.Eval(context)
            self.tcp_velocity_s += time.perf_counter() - t0
            return super(TimedMonitor, self)._update(context, discrete_state)
        return self._timed(update)

    def _calc_stop_position(self, context, output):
        self.position_calls += 1
        return self._timed(super()._calc_stop_position, context, output)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer amplitudes (a smoke run)")
    ap.add_argument("--only", choices=("cost",), help="only the monitor-cost part (the rest is "
                    "read from the previous JSON)")
    args = ap.parse_args()
    base = load_scenario(DEFAULT_SCENARIO)
    base = dataclasses.replace(base, simulation=dataclasses.replace(
        base.simulation, duration_limit_s=12.0))
    amplitudes = [0, 40, 250] if args.quick else [0, 20, 40, 60, 80, 100, 120, 150, 200, 250]
    current = base
    previous = configured(base, kd_scale=PREVIOUS["kd_scale"])
    planned_now = plan(current, TIMING_MARGIN)
    planned_prev = plan(previous, PREVIOUS["timing_margin"])

    overshoot, reaction = [], []
    previous_json = None
    if args.only == "cost":
        import json

        from benchmarks._common import RESULTS_DIR
        previous_json = json.loads((RESULTS_DIR / "safety_margin.json").read_text())
        overshoot, reaction = previous_json["overshoot"], previous_json["reaction"]
    for mode in ("dmp", "dmp_v") if args.only is None else ():
        for name, script in push_cases(amplitudes):
            row = {"mode": mode, "case": name, "amplitude_N": script.amplitude_N}
            _, row["current"] = one_run(current, planned_now, mode, script)
            _, row["previous"] = one_run(previous, planned_prev, mode, script)
            overshoot.append(row)
            c, p = row["current"], row["previous"]
            print(f"{mode:6s} {name:22s} peak {c['peak_before_trip_m_s']:.4f} m/s "
                  f"(x{c['ratio_to_plan']:.3f} plan) trip {c['cause']}   | previous "
                  f"{p['peak_before_trip_m_s']:.4f} (x{p['ratio_to_plan']:.3f}) trip {p['cause']}",
                  flush=True)

    # Reaction time to an overpowering partner.
    planner = TransportPlanner(current)
    plant, robot = planner.plant, planner.model.robot
    effort = robot_effort_limits(plant, robot)
    for amplitude in (200.0, 250.0) if args.only is None else ():
        for label, script in (
                ("down", ForceScript(amplitude_N=amplitude, waveform="constant",
                                     direction="fixed", fallback=(0, 0, -1), start_s=2.0)),
                ("along", ForceScript(amplitude_N=amplitude, waveform="constant",
                                      direction="along_motion", fallback=(0, 1, 0),
                                      start_s=2.0))):
            for rate in (np.inf, 1000.0):
                run, row = one_run(current, planned_now, "dmp", script, rate)
                onset = saturation_onset_s(run.log, plant, robot, current.driver.kp, effort)
                trip_t = row["trip_t_s"]
                row.update({
                    "case": f"{label}_{amplitude:g}N_rate_{rate:g}", "force_onset_s": 2.0,
                    "saturation_onset_s": onset,
                    "trip_after_force_onset_s": None if trip_t is None else trip_t - 2.0,
                    "trip_after_saturation_s": None if (trip_t is None or onset is None)
                    else trip_t - onset,
                })
                reaction.append(row)
                print(f"reaction {row['case']:28s} trip {row['cause']} at {trip_t} "
                      f"(saturation {onset}); after saturation {row['trip_after_saturation_s']}",
                      flush=True)

    # Cost of the monitor.
    cost = []
    for mode in ("dmp", "dmp_v", "dmp", "dmp_v"):
        reference = make_protective_stop(current, plant, robot)
        stop = ProtectiveStop(
            6, period_s=reference.period_s, monitor_class=TimedMonitor,
            tcp_speed_m_s=current.limits.tcp_speed_m_s,
            tcp_speed_cap_m_s=current.limits.tcp_speed_cap_m_s,
            velocity_limit_rad_s=reference.velocity_limit_rad_s,
            accel_limit_rad_s2=reference.accel_limit_rad_s2, params=current.safety)
        timed = stop.monitor
        run = run_transport(current, planned_now, mode, protective_stop=stop)
        ticks = run.duration_s / current.simulation.controller_period_s
        cost.append({"mode": mode, "loop_wall_s": run.wall_time_s, "monitor_s": timed.spent_s,
                     "fraction": timed.spent_s / run.wall_time_s,
                     "tcp_velocity_s": timed.tcp_velocity_s,
                     "fraction_without_shared_tcp_velocity":
                         (timed.spent_s - timed.tcp_velocity_s) / run.wall_time_s,
                     "per_tick_us": 1e6 * timed.spent_s / ticks, "callbacks": timed.calls,
                     "real_time_factor": run.summary["real_time_factor"]})
        print(f"cost {mode}: monitor {timed.spent_s:.3f} s of {run.wall_time_s:.3f} s "
              f"({100 * timed.spent_s / run.wall_time_s:.1f} %; without the TCP velocity it "
              f"shares with the scaling law "
              f"{100 * (timed.spent_s - timed.tcp_velocity_s) / run.wall_time_s:.1f} %), "
              f"{1e6 * timed.spent_s / ticks:.1f} µs per 4 ms tick", flush=True)

    cur = [r["current"] for r in overshoot]
    summary = {
        "runs": len(cur),
        "over_nominal_without_trip": sum(r["over_nominal_without_trip"] for r in cur),
        "previous_over_nominal_without_trip": sum(
            r["previous"]["over_nominal_without_trip"] for r in overshoot),
        "max_ratio_to_plan_without_trip": max(r["ratio_to_plan"] for r in cur if not r["tripped"]),
        "previous_max_ratio_to_plan_without_trip": max(
            r["previous"]["ratio_to_plan"] for r in overshoot if not r["previous"]["tripped"]),
        "max_peak_without_trip_m_s": max(r["peak_before_trip_m_s"] for r in cur
                                         if not r["tripped"]),
        "max_peak_before_trip_m_s": max(r["peak_before_trip_m_s"] for r in cur),
        "max_trip_after_saturation_s": max(
            (r["trip_after_saturation_s"] for r in reaction
             if r["trip_after_saturation_s"] is not None), default=None),
        "untripped_overpowering_runs": sum(
            1 for r in reaction if r["saturation_onset_s"] is not None and not r["tripped"]),
        "max_monitor_fraction": max(c["fraction"] for c in cost),
        "max_monitor_fraction_without_shared_tcp_velocity": max(
            c["fraction_without_shared_tcp_velocity"] for c in cost),
    }
    print(summary)
    path = write_json("safety_margin.json", {
        "machine": machine(), "planned_peak_m_s": planned_now.summary()["max_tcp_speed_m_s"],
        "previous_planned_peak_m_s": planned_prev.summary()["max_tcp_speed_m_s"],
        "previous_configuration": PREVIOUS, "summary": summary, "overshoot": overshoot,
        "reaction": reaction, "cost": cost,
    })
    print(f"written: {path}")


if __name__ == "__main__":
    main()
