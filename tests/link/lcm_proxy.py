"""A fault-injecting LCM proxy between a robot bridge and the controller (a test utility).

Run as a process of its own::

    python -m tests.link.lcm_proxy --bridge-url URL_A --controller-url URL_B [faults]
        [--report FILE]

It receives every packet of both LCM URLs (UDP multicast, a socket per side, as LCM's own
receiver does: :func:`cowlift_drake.link.streams.open_udpm_socket`) and republishes with
``DrakeLcm``: status and FT from the bridge side (``cowlift driver-sim --lcm-url URL_A``) to the
controller side (the scenario's ``hardware.lcm_url`` = URL_B), commands the other way. Nothing
is mocked: both peers speak real LCM over UDP to it.

Fault times are seconds after the first command the proxy forwards (≈ the controller's time:
its first command leaves at 1.75 periods); before that everything passes. Faults:

- ``--replay AT:FOR``: from AT for FOR s, each new status from the bridge is withheld and one of
  the last two statuses forwarded before AT is sent in its place, alternately (a bridge
  replaying two old messages: the stamps go back, the measured q is frozen).
- ``--reorder AT:N[:EVERY]``: from AT, N pairs of consecutive statuses are swapped (the older
  one is held back and sent right after the newer one), one pair every EVERY (25) messages.
- ``--jump AT:JOINT:RAD``: the first status at or after AT gets RAD added to the measured
  position of JOINT (1-based, wire convention), a one-message spike.
- ``--drop-status AT`` / ``--drop-ft AT``: from AT on, the stream is not forwarded any more.

The report (JSON, written at exit: SIGTERM/SIGINT, or ``--duration``) has the forwarded counts
and, per fault, the ``utime`` of the affected messages and when they were sent
(``time.perf_counter``, CLOCK_MONOTONIC: comparable with the controller's clock records).
"""

from __future__ import annotations

import argparse
import json
import selectors
import signal
import struct
import time
from pathlib import Path

from drake import lcmt_iiwa_status
from pydrake.lcm import DrakeLcm

from cowlift_drake.link.streams import open_udpm_socket, parse_lcm_packet

STATUS, FT, COMMAND = b"COWLIFT_STATUS", b"COWLIFT_FT", b"COWLIFT_COMMAND"


def _window(text: str) -> tuple[float, ...]:
    return tuple(float(v) for v in text.split(":"))


def _stamp(payload: bytes) -> int:
    """The message's first field (``utime`` / ``timestamp``, µs), after the 8-byte fingerprint."""
    return struct.unpack_from(">q", payload, 8)[0]


class Proxy:
    def __init__(self, args: argparse.Namespace):
        self.args = args
        self.to_controller = DrakeLcm(args.controller_url)
        self.to_bridge = DrakeLcm(args.bridge_url)
        self.bridge_sock = open_udpm_socket(args.bridge_url)
        self.controller_sock = open_udpm_socket(args.controller_url)
        self.t0: float | None = None
        self.forwarded = {"status": 0, "ft": 0, "command": 0}
        self.last_status: list[bytes] = []     # the last two forwarded before a replay
        self.replay_sent = 0
        self.replay = {"withheld": 0, "sent": 0, "wall_s": [None, None], "utimes": []}
        self.reorder = {"pairs": [], "held": None, "since_pair": 0}
        self.jump = None
        self.dropped = {"status": 0, "ft": 0, "from_wall_s": {}}
        self.stop = False

    def _time(self, now: float) -> float | None:
        return None if self.t0 is None else now - self.t0

    def _send_status(self, payload: bytes) -> None:
        self.to_controller.Publish(STATUS.decode(), payload)
        self.forwarded["status"] += 1

    def status(self, payload: bytes, now: float) -> None:
        a = self.args
        t = self._time(now)
        if t is not None and a.drop_status is not None and t >= a.drop_status:
            self.dropped["status"] += 1
            self.dropped["from_wall_s"].setdefault("status", now)
            return
        if t is not None and a.replay is not None and a.replay[0] <= t < sum(a.replay):
            old = self.last_status[self.replay_sent % len(self.last_status)]
            self.replay_sent += 1
            r = self.replay
            r["withheld"] += 1
            r["sent"] += 1
            r["utimes"].append(_stamp(old))
            r["wall_s"][0] = r["wall_s"][0] or now
            self.to_controller.Publish(STATUS.decode(), old)
            r["wall_s"][1] = time.perf_counter()
            return
        if t is not None and a.jump is not None and self.jump is None and t >= a.jump[0]:
            msg = lcmt_iiwa_status.decode(payload)
            joint = int(a.jump[1]) - 1
            positions = list(msg.joint_position_measured)
            positions[joint] += a.jump[2]
            msg.joint_position_measured = positions
            self._send_status(msg.encode())
            self.jump = {"utime": int(msg.utime), "joint": joint + 1, "rad": a.jump[2],
                         "wall_s": time.perf_counter()}
            self._remember(payload)
            return
        ro = self.reorder
        if t is not None and a.reorder is not None and t >= a.reorder[0] and (
                len(ro["pairs"]) < int(a.reorder[1])):
            every = int(a.reorder[2]) if len(a.reorder) > 2 else 25
            if ro["held"] is not None:
                self._send_status(payload)
                self._send_status(ro["held"])
                ro["pairs"].append({"late_utime": _stamp(ro["held"]),
                                    "newer_utime": _stamp(payload),
                                    "wall_s": time.perf_counter()})
                ro["held"], ro["since_pair"] = None, 0
                self._remember(payload)
                return
            if not ro["pairs"] or ro["since_pair"] >= every:
                ro["held"] = payload
                return
            ro["since_pair"] += 1
        self._send_status(payload)
        self._remember(payload)

    def _remember(self, payload: bytes) -> None:
        self.last_status = [*self.last_status, payload][-2:]

    def ft(self, payload: bytes, now: float) -> None:
        t = self._time(now)
        if t is not None and self.args.drop_ft is not None and t >= self.args.drop_ft:
            self.dropped["ft"] += 1
            self.dropped["from_wall_s"].setdefault("ft", now)
            return
        self.to_controller.Publish(FT.decode(), payload)
        self.forwarded["ft"] += 1

    def command(self, payload: bytes, now: float) -> None:
        if self.t0 is None:
            self.t0 = now
        self.to_bridge.Publish(COMMAND.decode(), payload)
        self.forwarded["command"] += 1

    def run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self.bridge_sock, selectors.EVENT_READ, {STATUS: self.status, FT: self.ft})
        sel.register(self.controller_sock, selectors.EVENT_READ, {COMMAND: self.command})
        end = time.monotonic() + self.args.duration
        while not self.stop and time.monotonic() < end:
            for key, _ in sel.select(timeout=0.1):
                data = key.fileobj.recv(65536)
                now = time.perf_counter()
                parsed = parse_lcm_packet(data)
                if parsed is None:
                    continue
                handler = key.data.get(parsed[0])
                if handler is not None:
                    handler(parsed[1], now)

    def report(self) -> dict:
        return {"t0_wall_s": self.t0, "forwarded": self.forwarded, "replay": self.replay,
                "reorder": self.reorder["pairs"], "jump": self.jump, "dropped": self.dropped}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="lcm_proxy", description=__doc__.split("\n")[0])
    p.add_argument("--bridge-url", required=True)
    p.add_argument("--controller-url", required=True)
    p.add_argument("--replay", type=_window, metavar="AT:FOR")
    p.add_argument("--reorder", type=_window, metavar="AT:N[:EVERY]")
    p.add_argument("--jump", type=_window, metavar="AT:JOINT:RAD")
    p.add_argument("--drop-status", type=float, metavar="AT")
    p.add_argument("--drop-ft", type=float, metavar="AT")
    p.add_argument("--duration", type=float, default=300.0, help="exit after this long (s)")
    p.add_argument("--report", type=Path)
    args = p.parse_args(argv)
    proxy = Proxy(args)

    def stop(signum, frame):
        proxy.stop = True

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    print("proxy: forwarding", flush=True)
    proxy.run()
    if args.report:
        args.report.write_text(json.dumps(proxy.report(), indent=1))
    print(f"proxy: done {proxy.forwarded}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
