"""FT 300 bridge: frame-to-LCM latency and CPU per frame at 100 Hz, beside a bare peer (issue 16).

Three processes per run, on the pty double:

- the **double** (``--role double``): the simulated FT 300 streaming 100 Hz frames whose Fx
  count is the frame's index, recording the monotonic time of each frame's write to the pty;
- the **reader** under test: ``cowlift ft300-bridge`` (parser, sample clock, rotation,
  supervision) or the **peer** (``--role peer``): a bare loop that starts the stream, reads,
  cuts 16-byte frames at the header, checks the CRC and publishes ``lcmt_force_torque``;
- this process: an LCM socket receiver stamping each message's arrival (the same
  ``CLOCK_MONOTONIC`` as the double's, so the two stamps subtract).

Latency = arrival on LCM − write of the frame to the pty (pty transfer, the reader, LCM
loopback, the receiver's wake-up). CPU per frame = the reader's CPU time (all its threads,
``/proc/<pid>/task/*/schedstat``, ns) over the measured window / the frames it published in it.
Runs alternate bridge and peer, same load; ``--burst-ms 16`` emulates a default USB latency
timer.

    PYTHONPATH=. .venv/bin/python -m benchmarks.ft300_bridge --seconds 10 --repeats 2
"""

from __future__ import annotations

import argparse
import json
import os
import select
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _cpu_ns(pid: int) -> int:
    total = 0
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            total += int((task / "schedstat").read_text().split()[0])
        except (OSError, ValueError, IndexError):
            pass
    return total


def role_double(link: Path, seconds: float, burst_ms: float, out: Path, priority: int) -> None:
    from cowlift_drake.devices.robotiq.ft300_fake import Ft300Faults, Ft300Sim

    class TimedSim(Ft300Sim):
        """Records the write time of every 16-byte frame."""

        def __init__(self, *a, **k):
            self.times: list[float] = []
            super().__init__(*a, **k)

        def _write(self, data: bytes) -> None:   # one frame per write without bursts
            t = time.monotonic()
            super()._write(data)
            n = len(data) // 16 if len(data) % 16 == 0 else 0
            self.times.extend([t] * n)

    index = [0]

    def counter(_t: float) -> np.ndarray:     # Fx count = frame index (mod 30000)
        index[0] += 1
        return np.array([0.0, 0.0, 0.0, (index[0] % 30000) / 100.0, 0.0, 0.0])

    sim = TimedSim(counter, Ft300Faults(burst_ms=burst_ms), link=link)
    signal.signal(signal.SIGTERM, lambda *_: sim.stop())   # ended by the benchmark
    sim.run(seconds, realtime_priority=priority)
    np.save(out, np.array(sim.times))


def role_peer(port: str, url: str, seconds: float, priority: int) -> None:
    """The bare read-and-publish loop (the same select + read as the bridge)."""
    import serial
    from drake import lcmt_force_torque
    from pydrake.lcm import DrakeLcm

    from cowlift_drake.devices.robotiq.modbus_rtu import crc16_modbus, write_request

    if priority > 0:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    ser = serial.Serial(port, 19200, timeout=0.01)
    ser.write(b"\xff" * 50)
    time.sleep(0.1)
    ser.reset_input_buffer()
    ser.write(write_request(9, 410, [0x0200]))
    ser.read(8)
    lcm = DrakeLcm(url)
    unpack = struct.Struct("<6hH").unpack_from
    buf = b""
    end = time.monotonic() + seconds
    fd = ser.fileno()
    while time.monotonic() < end:
        ready, _, _ = select.select([fd], [], [], 0.01)     # as the bridge reads
        if ready:
            buf += os.read(fd, 4096)
        while len(buf) >= 16:
            i = buf.find(b"\x20\x4e")
            if i < 0:
                buf = b""
                break
            if len(buf) - i < 16:
                buf = buf[i:]
                break
            frame, buf = buf[i:i + 16], buf[i + 16:]
            *c, crc = unpack(frame, 2)
            if crc16_modbus(frame[:14]) != crc:
                continue
            msg = lcmt_force_torque()
            msg.timestamp = int(time.monotonic() * 1e6)
            msg.fx, msg.fy, msg.fz = c[0] / 100, c[1] / 100, c[2] / 100
            msg.tx, msg.ty, msg.tz = c[3] / 1000, c[4] / 1000, c[5] / 1000
            lcm.Publish("COWLIFT_FT", msg.encode())


def role_bridge_api(port: str, url: str, seconds: float, priority: int) -> None:
    """The bridge through its API in a process that imports only it (no scenario loading)."""
    from cowlift_drake.devices.robotiq.ft300_bridge import Ft300Bridge
    from cowlift_drake.link.config import HardwareConfig

    Ft300Bridge(HardwareConfig(lcm_url=url, realtime_priority=priority), port=port).run(seconds)


def measure(kind: str, seconds: float, burst_ms: float, priority: int) -> dict:
    from drake import lcmt_force_torque

    from cowlift_drake.link.streams import UdpmReceiver

    tmp = Path(tempfile.mkdtemp(prefix="ft300_bench_"))
    port = 21000 + (os.getpid() * 7 + int(time.time() * 10)) % 30000
    url = f"udpm://239.241.129.92:{port}?ttl=0"
    link, times = tmp / "tty", tmp / "times.npy"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    py = sys.executable
    double = subprocess.Popen([py, "-m", "benchmarks.ft300_bridge", "--role", "double",
                               "--link", str(link), "--seconds", str(seconds + 120),
                               "--burst-ms", str(burst_ms), "--out", str(times),
                               "--realtime-priority", str(priority)],
                              cwd=ROOT, env=env)
    while not link.exists():
        time.sleep(0.05)
    rx = UdpmReceiver(url, ["COWLIFT_FT"])
    rx.start()
    if kind == "bridge":
        scenario = tmp / "scenario.yaml"
        scenario.write_text((ROOT / "scenarios" / "cowl_lip_transport.yaml").read_text()
                            .replace("demo: demos/", f"demo: {ROOT / 'scenarios'}/demos/")
                            + f'\nhardware:\n  lcm_url: "{url}"\n'
                            f"  realtime_priority: {priority}\n")
        cmd = [py, "-m", "cowlift_drake.cli", "ft300-bridge", str(scenario), "--port",
               str(link), "--duration", str(seconds + 4), "--quiet",
               "--report", str(tmp / "bridge.json")]
    else:
        cmd = [py, "-m", "benchmarks.ft300_bridge", "--role", kind, "--link", str(link),
               "--url", url, "--seconds", str(seconds + 4),
               "--realtime-priority", str(priority)]
    reader = subprocess.Popen(cmd, cwd=ROOT, env=env)
    # Skip start-up (imports, stream start): measure a window once frames flow.
    deadline = time.monotonic() + 60
    while not rx.pending("COWLIFT_FT"):
        if time.monotonic() > deadline:
            raise RuntimeError(f"{kind}: no FT message")
        time.sleep(0.01)
    time.sleep(1.0)
    rx.drain("COWLIFT_FT")
    cpu0, t0 = _cpu_ns(reader.pid), time.monotonic()
    time.sleep(seconds)
    cpu1, t1 = _cpu_ns(reader.pid), time.monotonic()
    got = rx.drain("COWLIFT_FT")
    reader.wait(timeout=60)
    double.terminate()
    double.wait(timeout=60)
    rx.close()
    written = np.load(times)
    bridge_report = (json.loads((tmp / "bridge.json").read_text()) if kind == "bridge"
                     else None)
    shutil.rmtree(tmp, ignore_errors=True)
    arrivals, latencies = [], []
    for t_arrival, payload in got:
        k = round(lcmt_force_torque.decode(payload).fx * 100)   # frame index mod 30000
        candidates = np.arange(k - 1, len(written), 30000)
        candidates = candidates[candidates >= 0]
        if len(candidates) == 0:
            continue
        t_write = written[candidates]
        t_write = t_write[t_write <= t_arrival]
        if len(t_write):
            latencies.append(t_arrival - t_write.max())
            arrivals.append(t_arrival)
    if not latencies:
        raise RuntimeError(f"{kind}: {len(got)} messages, {len(written)} frames written: no match")
    lat = np.array(latencies) * 1e3
    frames = len(got)
    extra = {}
    if bridge_report is not None:
        report = bridge_report
        extra = {k: report[k] for k in ("gaps", "stream_restarts", "reanchors")}
        extra["parser"] = report["parser"]
    return {
        **extra,
        "reader": kind, "seconds": round(t1 - t0, 3), "frames": frames,
        "rate_hz": round(frames / (t1 - t0), 2),
        "latency_ms": {"p50": round(float(np.percentile(lat, 50)), 3),
                       "p99": round(float(np.percentile(lat, 99)), 3),
                       "max": round(float(lat.max()), 3)},
        "cpu_us_per_frame": round((cpu1 - cpu0) / 1e3 / max(frames, 1), 1),
        "cpu_fraction": round((cpu1 - cpu0) / 1e9 / (t1 - t0), 4),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--role", choices=("bench", "double", "peer", "bridge-api"),
                   default="bench")
    p.add_argument("--readers", default="bridge,peer",
                   help="comma-separated: bridge (the CLI), bridge-api (the class in a light "
                   "process), peer")
    p.add_argument("--link", type=Path)
    p.add_argument("--url")
    p.add_argument("--out", type=Path)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--burst-ms", type=float, default=0.0)
    p.add_argument("--realtime-priority", type=int, default=0,
                   help="SCHED_FIFO priority of the double, the reader and the receiver "
                   "(the bridge's hardware.realtime_priority; 0 = off)")
    args = p.parse_args(argv)
    if args.role == "double":
        role_double(args.link, args.seconds, args.burst_ms, args.out, args.realtime_priority)
        return 0
    if args.role == "peer":
        role_peer(str(args.link), args.url, args.seconds, args.realtime_priority)
        return 0
    if args.role == "bridge-api":
        role_bridge_api(str(args.link), args.url, args.seconds, args.realtime_priority)
        return 0
    from benchmarks._common import machine, write_json
    from cowlift_drake.link.realtime import realtime_priority

    runs = []
    with realtime_priority(args.realtime_priority):
        _runs(args, runs)
    out = {"machine": machine(), "burst_ms": args.burst_ms,
           "realtime_priority": args.realtime_priority, "runs": runs,
           "command": " ".join(["python -m benchmarks.ft300_bridge", *(argv or sys.argv[1:])])}
    tag = (("_burst" if args.burst_ms else "")
           + (f"_fifo{args.realtime_priority}" if args.realtime_priority else "")
           + ("" if args.readers == "bridge,peer" else "_" + args.readers.replace(",", "_"))
           + ("" if args.seconds == 10 else f"_{args.seconds:g}s"))
    path = write_json(f"ft300_bridge{tag}.json", out)
    print(f"wrote {path}")
    return 0


def _runs(args, runs: list) -> None:
    for r in range(args.repeats):
        readers = args.readers.split(",")
        for kind in (readers if r % 2 == 0 else readers[::-1]):
            load = os.getloadavg()[0]
            result = measure(kind, args.seconds, args.burst_ms, args.realtime_priority)
            result["load_1min"] = round(load, 2)
            result["repeat"] = r
            runs.append(result)
            print(json.dumps(result), flush=True)


if __name__ == "__main__":
    sys.exit(main())
