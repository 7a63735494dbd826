"""``cowlift gripper-bridge``: the Robotiq 2F-140 on its serial line, behind the gripper's LCM
channels (:mod:`~cowlift_drake.hardware.gripper_protocol`).

At start the bridge opens the port (Modbus RTU, :class:`~cowlift_drake.hardware.robotiq.Robotiq2F140`)
and activates the gripper (rACT 0 then 1, until gSTA = 3 within
``hardware.gripper.activation_timeout_s``; a fault or a timeout ends the bridge with an error).
Then, every ``hardware.gripper.status_period_s``, it takes the newest command that arrived (if
any) and sends it as a move request (opening → rPR, force → rFR, the scenario's speed), reads
the status (FC03) and publishes it. A move that has not stopped within
``hardware.gripper.motion_timeout_s`` (until the next command), a gripper fault (gFLT ≠ 0,
while the gripper reports it) or :data:`COMM_FAILURES` serial requests in a row without an
answer (until one is answered again) is reported once on the log and published as a NaN
opening (what the controller refuses on); the bridge keeps running. Commands that arrive
during a fault are dropped (logged); a gripper fault is cleared by restarting the bridge, which
re-activates the gripper.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from drake import lcmt_schunk_wsg_command
from pydrake.lcm import DrakeLcm, DrakeLcmInterface

from cowlift_drake.hardware.config import GripperConfig
from cowlift_drake.hardware.gripper_protocol import (
    counts_to_force,
    counts_to_opening,
    encode_status,
    force_to_counts,
    opening_to_counts,
)
from cowlift_drake.hardware.robotiq import (
    GripperError,
    GripperStatus,
    Robotiq2F140,
    fault_text,
)

#: Serial requests in a row without an answer before the bridge reports a fault (one lost
#: answer, e.g. noise on the line, is retried at the next period).
COMM_FAILURES = 3


@dataclass
class GripperBridgeReport:
    """Counters of a bridge run."""

    commands: int = 0
    statuses: int = 0
    faults: list[str] = field(default_factory=list)
    grasps: int = 0
    objects_detected: int = 0


class GripperBridge:
    """The bridge loop (module docstring). ``log(text)`` receives one line per event."""

    def __init__(self, cfg: GripperConfig, port: str, *, lcm: DrakeLcmInterface | None = None,
                 lcm_url: str = "", log: Callable[[str], None] = print):
        self.cfg = cfg
        self.port = port
        self.lcm = lcm if lcm is not None else DrakeLcm(lcm_url)
        self.log = log
        self.report = GripperBridgeReport()
        self.stop_requested = False
        self._pending: lcmt_schunk_wsg_command | None = None
        self._request: tuple[int, int] | None = None   # (position, rFR) of the current move
        self._move_started = 0.0
        self._fault = ""

    def _on_command(self, data: bytes) -> None:
        try:
            self._pending = lcmt_schunk_wsg_command.decode(data)
        except Exception:   # a malformed message is not a command
            self.log("gripper-bridge: ignored a malformed command message")

    def _set_fault(self, text: str) -> None:
        if text != self._fault:
            if text:
                self.report.faults.append(text)
                self.log(f"gripper-bridge: FAULT: {text}")
            else:
                self.log(f"gripper-bridge: fault cleared ({self._fault})")
            self._fault = text

    def _send(self, client: Robotiq2F140, cmd: lcmt_schunk_wsg_command) -> None:
        cfg = self.cfg
        if not math.isfinite(cmd.target_position_mm):
            self.log("gripper-bridge: ignored a command with a non-finite opening")
            return
        position = opening_to_counts(cmd.target_position_mm, cfg.stroke_mm)
        force = force_to_counts(cmd.force) if cmd.force > 0 else cfg.force
        client.request(position, speed=cfg.speed, force=force)
        self._request, self._move_started = (position, force), time.monotonic()
        self.report.commands += 1
        what = "close" if cmd.target_position_mm < cfg.stroke_mm / 2 else "open"
        self.report.grasps += what == "close"
        self.log(f"gripper-bridge: {what} to {cmd.target_position_mm:.1f} mm (rPR {position}, "
                 f"rSP {cfg.speed}, rFR {force})")

    def _publish(self, status: GripperStatus | None, t0: float) -> None:
        cfg = self.cfg
        utime = int((time.monotonic() - t0) * 1e6)
        if status is None and not self._fault:
            return   # a lost answer: nothing new to say (the fault follows if it persists)
        if self._fault or status is None or not status.activated:
            msg = encode_status(utime, math.nan, 0.0, 0.0)
        else:
            moving = status.moving
            speed = (30.0 + 220.0 * cfg.speed / 255.0) if moving else 0.0
            if moving and status.position_request > status.position:
                speed = -speed   # closing
            force = 0.0
            if status.object_held and not moving:
                force = counts_to_force(self._request[1] if self._request else cfg.force)
            msg = encode_status(utime, counts_to_opening(status.position, cfg.stroke_mm),
                                speed, force)
        self.lcm.Publish(cfg.status_channel, msg.encode())
        self.report.statuses += 1

    def run(self, duration_s: float | None = None) -> GripperBridgeReport:
        """Activate, then bridge until :attr:`stop_requested` or ``duration_s``. Raises
        :class:`GripperError` if the port cannot be opened or the activation fails."""
        cfg = self.cfg
        with Robotiq2F140(self.port, slave_id=cfg.slave_id, baudrate=cfg.baudrate,
                          timeout_s=cfg.modbus_timeout_s) as client:
            status = client.activate(cfg.activation_timeout_s)
            self.log(f"gripper-bridge: activated on {self.port} (slave {cfg.slave_id}); "
                     f"commands on {cfg.command_channel!r}, status on {cfg.status_channel!r}")
            self.lcm.Subscribe(cfg.command_channel, self._on_command)
            t0 = time.monotonic()
            next_t = t0
            was_held = status.object_held
            failures, comm_error, motion_fault = 0, "", ""
            while not self.stop_requested:
                if duration_s is not None and time.monotonic() - t0 >= duration_s:
                    break
                cmd = None
                try:
                    if self._pending is not None:
                        cmd, self._pending = self._pending, None
                        if self._fault:
                            self.log(f"gripper-bridge: dropped a command during the fault "
                                     f"({self._fault})")
                        else:
                            self._send(client, cmd)
                            motion_fault = ""
                        cmd = None
                    status = client.read_status()
                    failures = 0
                except GripperError as exc:
                    failures, comm_error, status = failures + 1, str(exc), None
                    if cmd is not None and self._pending is None:
                        self._pending = cmd   # not sent: again at the next period
                if status is not None and (self._request is not None and status.moving and
                                           time.monotonic() - self._move_started
                                           > cfg.motion_timeout_s):
                    motion_fault = f"the fingers did not stop within {cfg.motion_timeout_s:g} s"
                if status is not None and status.fault:
                    self._set_fault(f"gripper fault {fault_text(status.fault)}")
                elif failures >= COMM_FAILURES:
                    self._set_fault(f"{COMM_FAILURES} or more requests in a row without an "
                                    f"answer: {comm_error}")
                elif failures == 0:
                    self._set_fault(motion_fault)
                if status is not None:
                    held = status.object_held and not status.moving
                    if held and not was_held:
                        self.report.objects_detected += 1
                        self.log(f"gripper-bridge: object detected at "
                                 f"{counts_to_opening(status.position, cfg.stroke_mm):.1f} mm")
                    was_held = held
                self._publish(status, t0)
                next_t += cfg.status_period_s
                if next_t < time.monotonic():   # late: no catching up in a burst
                    next_t = time.monotonic()
                self.lcm.HandleSubscriptions(0)
                while (remaining := next_t - time.monotonic()) > 0:
                    self.lcm.HandleSubscriptions(max(int(remaining * 1000), 1))
        return self.report
