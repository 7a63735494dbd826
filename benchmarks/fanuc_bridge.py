"""Benchmark: the Stream Motion bridge's status → command latency, beside a bare echo loop.

Against ``cowlift fake-fanuc`` (a subprocess, no partner, on loopback) at 8 ms and 4 ms:

- the bridge: :class:`~cowlift_drake.devices.fanuc.bridge.FanucBridge` in this process, with
  a controller side (another process, as ``cowlift run --hardware`` is) publishing a constant
  command at the start position every period on LCM, so every status goes through the whole tick
  (LCM receive, the gate's checks and playback, shaping, the command, then the LCM
  publications);
- the peer, under the same load (a fresh fake, right after, the controller process publishing
  as well): a bare loop doing the same bring-up (RMI, Start) that answers every status with a
  command echoing its sequence number and position, and nothing else.

Latency: from the return of the status's ``recv`` to the return of the command's ``send``
(``time.perf_counter``), per answered status: p50, p99, max (ms); the bridge publishes on LCM
after the send. Sequence errors and late
commands are the fake's counts (``stale`` / ``late`` commands, MOTN-601 alarms) and the side's
own (statuses skipped because a newer one was queued); the fake's own timing (its ``timing``
report: deadline → status sent, status → command as it saw it, its simulation step) and the
load average before and after each side are recorded with them.

Scheduling: normal priority by default; ``--realtime-priority P`` runs the fake at
``SCHED_FIFO`` P and the bridge and the peer alike at 2P (as the process tests do; the
controller side stays at normal priority), the way docs/hardware.md says to run a bridge on a
cell (``hardware.realtime_priority``). Both sides run inside the same
:func:`~cowlift_drake.link.realtime.realtime_loop` (no garbage-collector pauses), which the
bridge always uses.

Run: ``PYTHONPATH=. .venv/bin/python benchmarks/fanuc_bridge.py [--periods 10000]
[--realtime-priority 10]`` (about 2 × 10⁴ × (8 + 4) ms ≈ 4 min); writes
``benchmarks/results/fanuc_bridge.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cowlift_drake.devices.fanuc import stream_motion as sm  # noqa: E402
from cowlift_drake.devices.fanuc.rmi import RmiClient  # noqa: E402
from cowlift_drake.paths import DEFAULT_SCENARIO  # noqa: E402


def _fake(period_ms: int, tmp: Path, priority: int = 0):
    ports = tmp / f"ports_{period_ms}.json"
    report = tmp / f"fake_{period_ms}.json"
    cmd = [sys.executable, "-m", "cowlift_drake.cli", "fake-fanuc", str(DEFAULT_SCENARIO),
           "--human", "none", "--port", "0", "--rmi-port", "0", "--ready-file", str(ports),
           "--report", str(report), "--sampling-ms", str(period_ms), "--quiet",
           # A stall of this shared machine must not end the session (the robot stands still:
           # coasting at zero velocity is harmless); what is late is counted all the same.
           "--coast", "3600",
           # Limits in "smooth" mode (newer firmware): an excess is counted ("smoothed"), and
           # both sides stay on their motion path for the whole run.
           "--limit-mode", "smooth", "--set", f"hardware.realtime_priority={priority}"]
    proc = subprocess.Popen(cmd, cwd=ROOT)
    while not ports.exists():
        if proc.poll() is not None:
            raise SystemExit("fake-fanuc did not start")
        time.sleep(0.1)
    p = json.loads(ports.read_text())
    return proc, p["port"], p["rmi_port"], report


def _stats(lat_s: list[float]) -> dict:
    a = np.asarray(lat_s) * 1e3
    return {"n": int(a.size), "p50_ms": float(np.percentile(a, 50)),
            "p99_ms": float(np.percentile(a, 99)), "max_ms": float(a.max())}


#: The controller side: publishes a constant command every period (µs, argv[3]) on LCM until
#: terminated (the bridge refuses a controller side at another period than the stream's).
_CONTROLLER = """
import json, sys, time
import numpy as np
from pydrake.lcm import DrakeLcm
from cowlift_drake.link.protocol import encode_command
url, q0, period_us = sys.argv[1], np.array(json.loads(sys.argv[2])), int(sys.argv[3])
lcm = DrakeLcm(url)
k, t0 = 0, time.perf_counter()
while True:
    lcm.Publish("COWLIFT_COMMAND", encode_command(k * period_us, q0, True).encode())
    k += 1
    time.sleep(max(0.0, t0 + k * period_us * 1e-6 - time.perf_counter()))
"""


def _controller(url: str, q0, period_ms: int) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", _CONTROLLER, url,
                             json.dumps([float(x) for x in q0]), str(period_ms * 1000)],
                            cwd=ROOT)


def run_bridge(period_ms: int, periods: int, port: int, rmi_port: int, url: str,
               priority: int = 0) -> dict:
    from cowlift_drake.devices.fanuc.bridge import FanucBridge
    from cowlift_drake.planning.transport import TransportPlanner
    from cowlift_drake.scenario import load_scenario

    T = period_ms * 1e-3
    scenario = load_scenario(DEFAULT_SCENARIO, overrides=[
        f'hardware.lcm_url="{url}"', f"hardware.status_period_s={T}",
        f"simulation.controller_period_s={T}",
        "hardware.fanuc.ready_hold_s=0.3", "hardware.fanuc.stream_timeout_s=5",
        f"hardware.realtime_priority={priority}"])
    q0 = TransportPlanner(scenario).query(0).q_start
    bridge = FanucBridge(scenario, "127.0.0.1", port=port, rmi_port=rmi_port,
                         keep_latency=True)
    controller = _controller(url, q0, period_ms)
    try:
        report = bridge.run(duration_s=periods * T)
    finally:
        controller.terminate()
        controller.wait(timeout=30)
    return {"latency": _stats([x * 1e-6 for x in report.latency_us]),
            "skipped_statuses": report.skipped_statuses,
            "sequence_errors": report.sequence_errors,
            "motion_commands": report.motion_commands,
            "ahead_commands": getattr(report, "ahead_commands", 0), "gate": report.gate,
            "events": [e["cause"] for e in report.events]}


def run_peer(period_ms: int, periods: int, port: int, rmi_port: int, priority: int = 0) -> dict:
    import select
    import socket

    from cowlift_drake.link.realtime import realtime_loop

    rmi = RmiClient("127.0.0.1", rmi_port)
    rmi.connect()
    rmi.call_program("STREAM_MOTN")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.connect(("127.0.0.1", port))
    sock.send(sm.encode_capability(sm.Capability()))     # as the bridge: a reply, then Start
    select.select([sock], [], [], 2.0)
    sm.decode_capability(sock.recv(2048))
    time.sleep(0.2)
    sock.send(sm.encode_start())
    with realtime_loop(priority):
        lat, skipped = _echo(sock, periods)
    rmi.abort()
    sock.send(sm.encode_stop())
    rmi.close()
    return {"latency": _stats(lat), "skipped_statuses": skipped}


def _echo(sock, periods: int) -> tuple[list[float], int]:
    """The peer's loop: answer ``periods`` statuses by echoing each one's sequence number and
    position; (latencies in s, statuses skipped for a newer one)."""
    import select

    lat, skipped, answered = [], 0, 0
    while answered < periods:
        ready, _, _ = select.select([sock], [], [], 5.0)
        if not ready:
            break
        data = sock.recv(2048)
        t_rx = time.perf_counter()
        while True:                          # the newest queued status, as the bridge does
            r, _, _ = select.select([sock], [], [], 0)
            if not r:
                break
            data = sock.recv(2048)
            skipped += 1
            t_rx = time.perf_counter()
        st = sm.decode_status(data)
        sock.send(sm.encode_command(sm.Command(st.sequence_no, st.joints_deg,
                                               do_motion=st.ready)))
        lat.append(time.perf_counter() - t_rx)
        answered += 1
    return lat, skipped


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--periods", type=int, default=10000)
    parser.add_argument("--rates-ms", type=int, nargs="+", default=[8, 4])
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/fanuc_bridge.json")
    parser.add_argument("--realtime-priority", type=int, default=0, metavar="P",
                        help="SCHED_FIFO: the fake at P, the bridge and the peer at 2P "
                        "(default 0: normal priority)")
    args = parser.parse_args()
    prio = args.realtime_priority
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for i, period in enumerate(args.rates_ms):
            row = {}
            for side in ("bridge", "peer"):
                (tmp / side).mkdir(exist_ok=True)
                proc, port, rmi_port, fake_report = _fake(period, tmp / side, prio)
                load = os.getloadavg()[0]
                url = f"udpm://239.241.129.92:{24100 + 2 * i + (side == 'peer')}?ttl=0"
                load_controller = None
                try:
                    if side == "bridge":
                        row[side] = run_bridge(period, args.periods, port, rmi_port, url,
                                               2 * prio)
                    else:
                        # The same load: the controller process publishes beside the peer.
                        load_controller = _controller(url, np.zeros(6), period)
                        row[side] = run_peer(period, args.periods, port, rmi_port, 2 * prio)
                finally:
                    if load_controller is not None:
                        load_controller.terminate()
                        load_controller.wait(timeout=30)
                    time.sleep(0.5)
                    proc.terminate()
                    proc.wait(timeout=30)
                row[side]["load_average"] = [round(load, 2), round(os.getloadavg()[0], 2)]
                fake = json.loads(fake_report.read_text())
                c = fake["commands"]
                row[side]["fake"] = {"late": c.get("late", 0), "stale": c.get("stale", 0),
                                     "smoothed": c.get("smoothed", 0),
                                     "coasted": c.get("coasted", 0),
                                     "stalls": c.get("stalls", 0),
                                     "alarms": [a["code"] for a in fake["alarms"]],
                                     "timing": fake.get("timing", {})}
            row["p99_ratio"] = row["bridge"]["latency"]["p99_ms"] / row["peer"]["latency"][
                "p99_ms"]
            row["realtime_priority"] = {"fake": prio, "bridge_and_peer": 2 * prio}
            results[f"{period}ms"] = row
            print(json.dumps({f"{period}ms": row}, indent=1), flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
