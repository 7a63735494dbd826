"""Benchmark: the controller loop over LCM against ``cowlift driver-sim``, at 125 Hz and 250 Hz.

Three processes on this machine (loopback multicast, ``ttl=0``):

- the robot bridge, ``cowlift driver-sim`` (simulated plant and partner), at the same controller
  period as the controller;
- a listener that only timestamps (``time.perf_counter``, CLOCK_MONOTONIC, shared by all
  processes) every command and status message as it arrives, i.e. what a bridge would see on
  the wire;
- the controller (this process): ``run_hardware_transport`` of transport 1 in mode ``dmp``
  (σ ≡ 1, so every rate runs the same 9.4 s trajectory), in real time.

The peer, in the same run and under the same load (its own bridge and listener): the thinnest
controller a Python process can be, a loop that sleeps until the next period (``time.sleep``)
and publishes the planned position for that instant, with no Drake diagram. Its jitter is the
floor the machine itself sets (timer wake-up, scheduling, a virtual CPU that the host takes
away); the controller's jitter is reported beside it as a ratio.

With ``--realtime-priority P`` (P > 0) the processes get ``SCHED_FIFO`` in the order a control
PC would give them: the listener (the measuring instrument) P + 2, the controller (or the peer)
P + 1, the bridge P. On a real cell the bridge is the robot's own controller, not a process on
the same two cores.

Reported per rate (ms):

- command period jitter |Δt − T| between consecutive commands (consecutive ``utime``), on the wire
  (listener) and at publication (controller): p50, p99, max;
- end-to-end status → command latency: from the arrival on the wire of a status message to the
  arrival of the first command the controller published after accepting it (the watchdog's
  newest accepted status is recorded at every publication);
- lost messages and the bridge's real-time factor, which explain outliers on a loaded machine.

Run: ``.venv/bin/python benchmarks/hardware_loop.py [--rates 125 250] [--realtime-priority 0 P]``
(about 70 s per rate and priority); writes ``benchmarks/results/hardware_loop.json``. Target at
250 Hz: p99 jitter ≤ 1 ms.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks._common import machine, write_json  # noqa: E402

SCENARIO = REPO / "scenarios" / "cowl_lip_transport.yaml"


def _stats_ms(x: np.ndarray) -> dict:
    x = np.asarray(x, float)
    if x.size == 0:
        return {"n": 0}
    return {"n": int(x.size), "p50": round(float(np.percentile(x, 50)), 4),
            "p99": round(float(np.percentile(x, 99)), 4), "max": round(float(np.max(x)), 4)}


def listen(url: str, out: Path, duration_s: float, priority: int) -> None:
    """The listener process: arrival times of commands and status messages, to a JSON file
    (above the loops it watches when priorities are set: module docstring)."""
    from drake import lcmt_iiwa_command, lcmt_iiwa_status
    from pydrake.lcm import DrakeLcm

    from cowlift_drake.link.realtime import realtime_loop

    lcm = DrakeLcm(url)
    arrivals = {"command": [], "status": []}

    def on(kind, lcm_type):
        def handler(data):
            now = time.perf_counter()
            arrivals[kind].append((lcm_type.decode(data).utime, now))
        return handler

    lcm.Subscribe("COWLIFT_COMMAND", on("command", lcmt_iiwa_command))
    lcm.Subscribe("COWLIFT_STATUS", on("status", lcmt_iiwa_status))
    stop = {"flag": False}
    signal.signal(signal.SIGTERM, lambda *_: stop.update(flag=True))
    end = time.perf_counter() + duration_s
    with realtime_loop(priority):
        while not stop["flag"] and time.perf_counter() < end:
            lcm.HandleSubscriptions(5)
    out.write_text(json.dumps(arrivals))


def _wait_for_status(url: str, timeout_s: float = 120.0) -> None:
    """The bridge plans and builds its simulation first; wait until it publishes status."""
    from pydrake.lcm import DrakeLcm

    lcm = DrakeLcm(url)
    seen: list = []
    lcm.Subscribe("COWLIFT_STATUS", seen.append)
    deadline = time.perf_counter() + timeout_s
    while not seen and time.perf_counter() < deadline:
        lcm.HandleSubscriptions(100)


def stream_floor(url: str, planned, period: float, phase: float, fanuc_j3: bool,
                 priority: int) -> dict:
    """The peer controller: sleep until each period, publish the planned q for that instant.

    Same wire protocol and timing as the controller (first command at (1 + phase) periods, one
    per period, ``utime`` = controller time), no diagram, no watchdog, no scaling. Returns the
    publication wall times (``time.perf_counter``) and controller times."""
    from pydrake.lcm import DrakeLcm

    from cowlift_drake.link.protocol import encode_command, utime_us
    from cowlift_drake.link.realtime import realtime_loop

    lcm = DrakeLcm(url)
    traj = planned.timed.trajectory
    end = float(traj.end_time())
    offset = period * (1.0 + phase)
    n = int(np.ceil((end + 0.2) / period))
    times = offset + period * np.arange(n)
    q = np.column_stack([traj.value(min(max(t - period, 0.0), end)).ravel() for t in times]).T
    messages = [encode_command(utime_us(t), q[k], fanuc_j3).encode() for k, t in enumerate(times)]
    wall, sim = [], []
    with realtime_loop(priority):
        start = time.perf_counter() - offset
        for k, t in enumerate(times):
            remaining = start + t - time.perf_counter()
            if remaining > 0:
                time.sleep(remaining)
            lcm.Publish("COWLIFT_COMMAND", messages[k])
            wall.append(time.perf_counter())
            sim.append(t)
            lcm.HandleSubscriptions(0)
    return {"wall": np.asarray(wall), "sim": np.asarray(sim)}


def _priorities(priority: int) -> dict:
    """SCHED_FIFO priorities (0 = normal) of listener, controller and bridge (module docstring)."""
    if priority <= 0:
        return {"listener": 0, "controller": 0, "bridge": 0}
    return {"listener": priority + 2, "controller": priority + 1, "bridge": priority}


def run_rate(rate_hz: float, priority: int, port: int, controller: str = "cowlift") -> dict:
    """One run at ``rate_hz``: ``controller`` is ``"cowlift"`` (the project's controller) or
    ``"floor"`` (the peer, :func:`stream_floor`)."""
    from cowlift_drake.link.config import hardware_config
    from cowlift_drake.link.run import run_hardware_transport
    from cowlift_drake.planning.transport import TransportPlanner
    from cowlift_drake.scenario import load_scenario

    period = 1.0 / rate_hz
    url = f"udpm://239.241.129.92:{port}?ttl=0"
    scenario = load_scenario(SCENARIO)
    scenario.simulation = dataclasses.replace(scenario.simulation, controller_period_s=period)
    prio = _priorities(priority)
    scenario.hardware = dataclasses.replace(hardware_config(scenario), lcm_url=url,
                                            realtime_priority=prio["controller"])
    planned = TransportPlanner(scenario).plan(0, "dmp")

    tmp = Path(tempfile.mkdtemp(prefix="hardware_loop_"))
    arrivals_path, report_path = tmp / "arrivals.json", tmp / "driver.json"
    listener = subprocess.Popen([sys.executable, __file__, "--listen", url, "--out",
                                 str(arrivals_path), "--duration", "120",
                                 "--realtime-priority", str(prio["listener"])], cwd=REPO)
    driver = subprocess.Popen(
        [sys.executable, "-m", "cowlift_drake.cli", "driver-sim", str(SCENARIO), "--mode", "dmp",
         "--lcm-url", url, "--controller-period", str(period), "--exit-after-idle", "1.0",
         "--max-wait", "60", "--report", str(report_path), "--quiet",
         "--realtime-priority", str(prio["bridge"])],
        cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait_for_status(url)
        load_before = os.getloadavg()
        if controller == "floor":
            cfg = scenario.hardware
            floor = stream_floor(url, planned, period, cfg.command_phase,
                                 cfg.fanuc_j3_convention, prio["controller"])
        else:
            run = run_hardware_transport(scenario, planned, "dmp")
        load_after = os.getloadavg()
        driver.wait(timeout=60)
    finally:
        for proc in (driver, listener):
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
    arrivals = json.loads(arrivals_path.read_text())
    report = json.loads(report_path.read_text())

    period_us = round(period * 1e6)
    cmd = np.array(arrivals["command"], float)           # (utime, arrival)
    st = {int(u): t for u, t in arrivals["status"]}
    consecutive = np.diff(cmd[:, 0]) == period_us
    wire_jitter = np.abs(np.diff(cmd[:, 1]) - period)[consecutive] * 1e3

    if controller == "floor":
        wall, sim = floor["wall"], floor["sim"]
    else:
        wall, sim = np.asarray(run.clock[0]), np.asarray(run.clock[1])
    pub_jitter = np.abs(np.diff(wall) - np.diff(sim))[5:] * 1e3
    result = {
        "controller": controller,
        "rate_hz": rate_hz,
        "period_ms": period * 1e3,
        "realtime_priority": priority,
        "priorities": prio,
        "commands_on_wire": int(cmd.shape[0]),
        "command_jitter_wire_ms": _stats_ms(wire_jitter),
        "command_jitter_publish_ms": _stats_ms(pub_jitter),
        "commands_lost_at_listener": int(np.sum(np.diff(cmd[:, 0]) / period_us - 1).round()),
        "driver_realtime_factor": round(report["realtime_factor"], 3),
        "driver_rejected_commands": report["commands"]["rejected"],
        "load_average_1min_before_after": [round(load_before[0], 2), round(load_after[0], 2)],
    }
    if controller == "floor":
        return result
    cmd_arrival = {int(u): t for u, t in arrivals["command"]}
    latencies = []
    seen = None
    for u_cmd, u_status in zip(np.round(sim * 1e6).astype(int),
                               run.published_status_utime.tolist(), strict=True):
        if u_status == seen:
            continue
        seen = u_status
        if u_status in st and u_cmd in cmd_arrival:
            latencies.append((cmd_arrival[u_cmd] - st[u_status]) * 1e3)
    result.update({
        "transport_duration_s": run.duration_s,
        "completed": run.completed,
        "status_to_command_latency_ms": _stats_ms(np.array(latencies)),
        "watchdog_holds": run.counters.get("holds", 0),
    })
    return result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rates", type=float, nargs="+", default=[125.0, 250.0])
    parser.add_argument("--realtime-priority", type=int, nargs="+", default=[0],
                        help="SCHED_FIFO priorities for controller and bridge to compare "
                        "(0 = off)")
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--listen", help=argparse.SUPPRESS)
    parser.add_argument("--out", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--duration", type=float, default=120.0, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.listen:
        listen(args.listen, args.out, args.duration, args.realtime_priority[0])
        return 0
    runs = []
    port = 22000 + os.getpid() % 20000
    configs = [(p, r) for p in args.realtime_priority for r in args.rates]
    for k in range(args.repeats):
        for priority, rate in configs:
            pair = {}
            for controller in ("cowlift", "floor"):   # back to back: the same machine state
                port += 1
                result = run_rate(rate, priority, port, controller)
                result["repeat"] = k
                runs.append(result)
                pair[controller] = result
            j, f = pair["cowlift"]["command_jitter_wire_ms"], pair["floor"]["command_jitter_wire_ms"]
            lat = pair["cowlift"]["status_to_command_latency_ms"]
            ratio = j["p99"] / f["p99"] if f.get("p99") else float("nan")
            pair["cowlift"]["p99_jitter_vs_floor"] = round(ratio, 3)
            print(f"{rate:5.0f} Hz (priority {priority}): jitter on the wire p50 {j['p50']:.3f} "
                  f"p99 {j['p99']:.3f} max {j['max']:.3f} ms; peer (bare sleep-and-publish loop) "
                  f"p50 {f['p50']:.3f} p99 {f['p99']:.3f} max {f['max']:.3f} ms; p99 ratio "
                  f"{ratio:.2f}; status→command latency p50 {lat['p50']:.2f} p99 {lat['p99']:.2f} "
                  f"ms; driver RTF {pair['cowlift']['driver_realtime_factor']}")
    path = write_json("hardware_loop.json", {
        "benchmark": "hardware_loop",
        "description": __doc__.split("\n\n")[0],
        "machine": machine(),
        "target": "250 Hz: command period jitter p99 <= 1 ms",
        "peer": "floor: a bare Python loop (time.sleep + publish of the planned q), same load",
        "runs": runs,
    })
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
