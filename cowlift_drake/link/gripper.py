"""The controller's side of the gripper: grasp and release over the gripper's LCM channels
(:mod:`~cowlift_drake.link.gripper_protocol`), answered by ``cowlift gripper-bridge``.

:meth:`GripperLink.grasp` publishes a close request (opening 0 mm, the scenario's force) and
waits, up to ``hardware.gripper.grasp_timeout_s``, for a status that shows the fingers stopped:
on an object (``actual_force > 0``: success) or closed on nothing. :meth:`GripperLink.release`
publishes an open request (``stroke_mm``) and waits for the fingers to stop at the opening.
Statuses that arrive within three status periods of the request (plus 50 ms) count only if
they show the fingers moving, so a status older than the request is not taken for its answer.
A NaN opening (the bridge's fault report) or no status in time raises :class:`GripperError`,
naming the fault's cause when the bridge gives one
(:func:`~cowlift_drake.link.gripper_protocol.fault_cause`: e.g. a lost activation, which
the bridge does not repair by itself).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from pydrake.lcm import DrakeLcm, DrakeLcmInterface

from cowlift_drake.link.config import HardwareConfig
from cowlift_drake.link.gripper_protocol import (
    GripperError,
    GripperState,
    decode_status,
    encode_command,
    fault_cause,
    grasp_done,
    release_done,
)


@dataclass
class GripperStep:
    """How a grasp or a release ended: the final state, whether an object is held, the time it
    took (s, from the request to the answer) and the wall time of the answer (``time.time``)."""

    kind: str
    state: GripperState
    object_detected: bool
    duration_s: float
    at_s: float


class GripperLink:
    """Grasp and release through the gripper bridge (module docstring)."""

    def __init__(self, config: HardwareConfig, *, lcm: DrakeLcmInterface | None = None):
        self.config = config
        self.cfg = config.gripper
        self.lcm = lcm if lcm is not None else DrakeLcm(config.resolved_url())
        self._states: list[tuple[float, GripperState]] = []
        self._bridge_seen = False
        self.lcm.Subscribe(self.cfg.status_channel, self._on_status)

    def _on_status(self, data: bytes) -> None:
        try:
            self._states.append((time.monotonic(), decode_status(data)))
        except Exception:   # a malformed message is ignored (the wait times out instead)
            pass

    def _poll(self) -> None:
        """Handle what arrived, then sleep 5 ms. (``DrakeLcm.HandleSubscriptions`` holds the GIL
        while it waits, which would stall the controller's other threads: never wait in it.)"""
        while self.lcm.HandleSubscriptions(0) > 0:
            pass
        time.sleep(0.005)

    def wait_for_bridge(self, timeout_s: float | None = None) -> GripperState:
        """Block until a status arrives (default ``hardware.connect_timeout_s``): the bridge
        has activated the gripper and listens. Raises :class:`GripperError` otherwise, or if
        the status reports a fault."""
        timeout_s = self.config.connect_timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + timeout_s
        while not self._states:
            if time.monotonic() > deadline:
                raise GripperError(
                    f"no gripper status on {self.cfg.status_channel!r} "
                    f"({self.config.resolved_url()}) within {timeout_s:g} s: is 'cowlift "
                    "gripper-bridge' running?")
            self._poll()
        state = self._states[-1][1]
        if state.faulted:
            raise GripperError(f"the gripper bridge reports a fault on "
                               f"{self.cfg.status_channel!r}: {fault_cause(state.fault_code)}")
        self._bridge_seen = True
        return state

    def _request(self, kind: str, opening_mm: float, done) -> GripperStep:
        cfg = self.cfg
        if not self._bridge_seen:
            self.wait_for_bridge()
        while self.lcm.HandleSubscriptions(0) > 0:
            pass
        self._states.clear()
        t_sent = time.monotonic()
        self.lcm.Publish(cfg.command_channel,
                         encode_command(int(t_sent * 1e6), opening_mm, 0.0).encode())
        settle = 3 * cfg.status_period_s + 0.05
        seen_motion = False
        last: GripperState | None = None
        while time.monotonic() - t_sent < cfg.grasp_timeout_s:
            self._poll()
            states, self._states = self._states, []
            for arrived, state in states:
                last = state
                if state.faulted:
                    raise GripperError(
                        f"{kind}: the gripper bridge reports a fault on "
                        f"{cfg.status_channel!r}: {fault_cause(state.fault_code)}")
                seen_motion |= not state.stopped
                if (seen_motion or arrived - t_sent >= settle) and done(state):
                    return GripperStep(kind, state, state.object_held,
                                       time.monotonic() - t_sent, time.time())
        detail = ("no status at all: is 'cowlift gripper-bridge' running?" if last is None
                  else f"last opening {last.opening_mm:.1f} mm, speed {last.speed_mm_s:g} mm/s")
        raise GripperError(f"{kind}: no answer from the gripper on {cfg.status_channel!r} within "
                           f"hardware.gripper.grasp_timeout_s = {cfg.grasp_timeout_s:g} s "
                           f"({detail})")

    def grasp(self) -> GripperStep:
        """Close; ``object_detected`` if the fingers stopped on an object."""
        return self._request("grasp", 0.0, grasp_done)

    def release(self) -> GripperStep:
        """Open fully."""
        stroke = self.cfg.stroke_mm
        return self._request("release", stroke, lambda s: release_done(s, stroke))
