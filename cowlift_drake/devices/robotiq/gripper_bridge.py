"""``cowlift gripper-bridge``: the Robotiq 2F-140 on its serial line, behind the gripper's LCM
channels (:mod:`~cowlift_drake.link.gripper_protocol`).

At start the bridge opens the port (Modbus RTU, :class:`~cowlift_drake.devices.robotiq.gripper.Robotiq2F140`)
and activates the gripper (rACT 0 then 1, until gSTA = 3 within
``hardware.gripper.activation_timeout_s``; a fault or a timeout ends the bridge with an error).
Then, every ``hardware.gripper.status_period_s``, it takes the newest command that arrived (if
any) and sends it as a move request (opening → rPR, force → rFR, the scenario's speed), reads
the status (FC03) and publishes it. Faults are reported once on the log and published as a NaN
opening (what the controller refuses on) with the cause's code in ``actual_force``
(:data:`~cowlift_drake.link.gripper_protocol.FAULT_CAUSES`); commands that arrive during a
fault are dropped (logged) and nothing is written to the gripper. The bridge keeps running:

- a gripper fault (gFLT ≠ 0): while the gripper reports it;
- :data:`COMM_FAILURES` serial requests in a row without an answer: until one is answered
  again. A silent gripper is reported within :func:`silent_report_time_s`
  (``COMM_FAILURES · modbus_timeout_s + 3 · status_period_s``, 0.66 s at the defaults);
- a move that has not stopped within ``hardware.gripper.motion_timeout_s``: until the next
  command;
- **a lost activation** (gSTA ≠ 3 after the start, e.g. a power cycle): **latched**. The bridge
  never re-activates the gripper by itself — an activation sweeps the fingers through their
  stroke (REFERENCE §7) and drops a part they hold — and sends it no further request (no rACT,
  no rGTO). Re-activation is an operator's action: take the part out of the fingers, then
  restart the bridge (which activates at start).

The published opening follows the gripper's **open stop** (the gPO it reports at gOBJ = 3 after
a full-open request, gPR = 0; 13 in Robotiq's manual example): see
:mod:`~cowlift_drake.link.gripper_protocol`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from drake import lcmt_schunk_wsg_command
from pydrake.lcm import DrakeLcm, DrakeLcmInterface

from cowlift_drake.devices.robotiq.gripper import (
    OBJ_AT_REQUEST,
    GripperStatus,
    NotActivated,
    Robotiq2F140,
)
from cowlift_drake.link.config import GripperConfig
from cowlift_drake.link.gripper_protocol import (
    FAULT_LOST_ACTIVATION,
    FAULT_MOTION_TIMEOUT,
    FAULT_NO_ANSWER,
    GRIPPER_FAULT_BASE,
    GripperError,
    counts_to_force,
    counts_to_opening,
    encode_status,
    fault_status_force,
    fault_text,
    force_to_counts,
    opening_to_counts,
)

#: Serial requests in a row without an answer before the bridge reports a fault (one lost
#: answer, e.g. noise on the line, is retried at the next period).
COMM_FAILURES = 3


def silent_report_time_s(cfg: GripperConfig) -> float:
    """The longest time (s) from the gripper's last answer to the bridge's fault report
    (a NaN status): :data:`COMM_FAILURES` unanswered requests of ``modbus_timeout_s`` each
    (sent once: no pymodbus retry), plus up to one status period before the first of them, one
    for the report to go out and one of scheduling delay on a loaded machine:
    ``COMM_FAILURES · modbus_timeout_s + 3 · status_period_s`` (0.66 s at the defaults;
    measured 0.60–0.61 s, ``tests/devices/robotiq/test_gripper_faults.py``)."""
    return COMM_FAILURES * cfg.modbus_timeout_s + 3.0 * cfg.status_period_s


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
        self._fault_code = 0
        self._latched = False   # a lost activation: cleared only by a restart
        #: The open stop (counts): gPO at gOBJ = 3 after a full-open request (gPR = 0).
        self.open_counts = 0

    def _on_command(self, data: bytes) -> None:
        try:
            self._pending = lcmt_schunk_wsg_command.decode(data)
        except Exception:   # a malformed message is not a command
            self.log("gripper-bridge: ignored a malformed command message")

    def _set_fault(self, text: str, code: int = 0) -> None:
        if self._latched:
            return
        if text != self._fault:
            if text:
                self.report.faults.append(text)
                self.log(f"gripper-bridge: FAULT: {text}")
            else:
                self.log(f"gripper-bridge: fault cleared ({self._fault})")
            self._fault, self._fault_code = text, code

    def _lose_activation(self, status: GripperStatus | None) -> None:
        """Latch the lost-activation fault (module docstring)."""
        if self._latched:
            return
        seen = f"gSTA = {status.sta}, gACT = {int(status.act)}" if status else "gSTA ≠ 3"
        if status is not None and status.fault:
            seen += f", gFLT {fault_text(status.fault)}"
        self._set_fault(f"the gripper lost its activation ({seen}: a power cycle?); requests "
                        "stopped, no re-activation while the part may be in the fingers: take "
                        "it out, then restart the bridge", FAULT_LOST_ACTIVATION)
        self._latched = True

    def _send(self, client: Robotiq2F140, cmd: lcmt_schunk_wsg_command) -> None:
        cfg = self.cfg
        if not math.isfinite(cmd.target_position_mm):
            self.log("gripper-bridge: ignored a command with a non-finite opening")
            return
        position = opening_to_counts(cmd.target_position_mm, cfg.stroke_mm, self.open_counts)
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
            code = self._fault_code if self._fault else FAULT_LOST_ACTIVATION
            msg = encode_status(utime, math.nan, 0.0, fault_status_force(code))
        else:
            moving = status.moving
            speed = (30.0 + 220.0 * cfg.speed / 255.0) if moving else 0.0
            if moving and status.position_request > status.position:
                speed = -speed   # closing
            force = 0.0
            if status.object_held and not moving:
                force = counts_to_force(self._request[1] if self._request else cfg.force)
            msg = encode_status(utime, self._opening(status.position), speed, force)
        self.lcm.Publish(cfg.status_channel, msg.encode())
        self.report.statuses += 1

    def _opening(self, counts: int) -> float:
        return counts_to_opening(counts, self.cfg.stroke_mm, self.open_counts)

    def _learn_open_stop(self, status: GripperStatus) -> None:
        """The gripper stopped at a full-open request (gOBJ = 3, gPR = 0): its gPO is the open
        stop (module docstring)."""
        if (status.gto and status.obj == OBJ_AT_REQUEST and status.position_request == 0
                and status.position < 128 and status.position != self.open_counts):
            self.log(f"gripper-bridge: open stop at position {status.position} (was "
                     f"{self.open_counts}): it reads as {self.cfg.stroke_mm:g} mm")
            self.open_counts = status.position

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
                except NotActivated as exc:
                    failures, status = 0, None
                    self._lose_activation(None)
                    self.log(f"gripper-bridge: dropped a command ({exc})")
                except GripperError as exc:
                    failures, comm_error, status = failures + 1, str(exc), None
                    if cmd is not None and self._pending is None:
                        self._pending = cmd   # not sent: again at the next period
                if status is not None and (self._request is not None and status.moving and
                                           time.monotonic() - self._move_started
                                           > cfg.motion_timeout_s):
                    motion_fault = f"the fingers did not stop within {cfg.motion_timeout_s:g} s"
                if status is not None and not status.activated:
                    self._lose_activation(status)
                elif status is not None and status.fault:
                    self._set_fault(f"gripper fault {fault_text(status.fault)}",
                                    GRIPPER_FAULT_BASE + status.fault)
                elif failures >= COMM_FAILURES:
                    self._set_fault(f"{COMM_FAILURES} or more requests in a row without an "
                                    f"answer: {comm_error}", FAULT_NO_ANSWER)
                elif failures == 0:
                    self._set_fault(motion_fault, FAULT_MOTION_TIMEOUT if motion_fault else 0)
                if status is not None and status.activated:
                    self._learn_open_stop(status)
                if status is not None:
                    held = status.object_held and not status.moving
                    if held and not was_held:
                        self.report.objects_detected += 1
                        self.log(f"gripper-bridge: object detected at "
                                 f"{self._opening(status.position):.1f} mm")
                    was_held = held
                self._publish(status, t0)
                next_t += cfg.status_period_s
                if next_t < time.monotonic():   # late: no catching up in a burst
                    next_t = time.monotonic()
                self.lcm.HandleSubscriptions(0)
                while (remaining := next_t - time.monotonic()) > 0:
                    self.lcm.HandleSubscriptions(max(int(remaining * 1000), 1))
        return self.report
