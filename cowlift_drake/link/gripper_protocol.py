"""The gripper's LCM protocol between the controller and ``cowlift gripper-bridge``.

Two channels (``hardware.gripper.command_channel`` / ``status_channel``) carry Drake's shipped
parallel-gripper messages:

=============================  ============================  =====================  ===========
channel (default)              type                          direction              content
=============================  ============================  =====================  ===========
``COWLIFT_GRIPPER_COMMAND``    ``lcmt_schunk_wsg_command``   controller → bridge    a request
``COWLIFT_GRIPPER_STATUS``     ``lcmt_schunk_wsg_status``    bridge → controller    the state
=============================  ============================  =====================  ===========

Field use (openings in mm between the fingers, 0 = closed, ``stroke_mm`` = fully open):

- command: ``utime`` (µs, controller clock), ``target_position_mm`` (the requested opening; 0
  closes, ``stroke_mm`` opens), ``force`` (N; ≤ 0 means the scenario's
  ``hardware.gripper.force``). The bridge maps the opening to the 2F-140's position
  ``rPR = round(255 − (255 − p_open) · w / stroke_mm)`` (0 for ``w ≥ stroke_mm``: a full
  opening is requested as 0, as in the manual's example) and a force to
  ``rFR = round(255 · (F − 10) / 115)`` (its 10–125 N range), both clipped to 0–255.
- status (every ``hardware.gripper.status_period_s``): ``utime`` (µs, bridge clock, strictly
  increasing), ``actual_position_mm`` (the opening from gPO,
  ``w = stroke_mm · (255 − gPO) / (255 − p_open)``; **NaN while the bridge reports a fault**),
  ``actual_speed_mm_per_s`` (0 when the fingers are stopped, otherwise their speed, negative
  when closing), ``actual_force`` (N: the grip force request when the fingers stopped on an
  object, gOBJ = 1 or 2, so **> 0 means an object is held**; 0 otherwise; **while the opening
  is NaN, minus the fault's cause code**, :data:`FAULT_CAUSES`, :func:`fault_cause`).

``p_open`` is the gripper's **open stop**: the position gPO it reports when it stopped at a
full-open request (gOBJ = 3 with gPR = 0). Robotiq's manual (2F-85/2F-140, Modbus example,
"open the gripper") shows that reply with gPO = 13, "the fingers have reached their software
limit": the fingers never report 0. Until the gripper has reported it, ``p_open`` = 0 (the
nominal scale); from then on the open stop reads as ``stroke_mm``.

A grasp is *done* when a status shows the fingers stopped (speed 0) either on an object
(force > 0) or at the request (no object); a release when they stopped at or beyond the
requested opening (``stroke_mm``: the open stop the gripper reported). The result is a state,
not an event, so a status older than the request cannot be mistaken for its answer unless it
already shows the requested outcome.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from drake import lcmt_schunk_wsg_command, lcmt_schunk_wsg_status

from cowlift_drake.errors import CowliftError

#: gFLT codes (Robotiq 2F manual, "Fault status").
FAULTS = {
    0x00: "no fault",
    0x05: "action delayed: the activation must complete first",
    0x07: "the activation bit must be set before an action",
    0x08: "maximum operating temperature exceeded",
    0x09: "no communication for at least one second",
    0x0A: "under minimum operating voltage",
    0x0B: "automatic release in progress",
    0x0C: "internal fault",
    0x0D: "activation fault",
    0x0E: "overcurrent",
    0x0F: "automatic release completed",
}


class GripperError(CowliftError):
    """The gripper did not answer, reported a fault, or did not finish in time."""


def fault_text(code: int) -> str:
    """``"0x0E (overcurrent)"``."""
    return f"0x{code:02X} ({FAULTS.get(code, 'unknown fault')})"

#: The 2F-140's grip force range (N) that rFR 0…255 spans.
FORCE_RANGE_N = (10.0, 125.0)
#: Position tolerance (mm) of "at the request".
POSITION_TOLERANCE_MM = 2.0


#: Cause codes of a fault status (NaN opening; ``actual_force`` = −code). A gripper fault gFLT
#: is ``GRIPPER_FAULT_BASE + gFLT``; 0 (or a non-negative force) is a fault without a cause.
FAULT_LOST_ACTIVATION = 1
FAULT_NO_ANSWER = 2
FAULT_MOTION_TIMEOUT = 3
GRIPPER_FAULT_BASE = 0x100
FAULT_CAUSES = {
    FAULT_LOST_ACTIVATION: "the gripper lost its activation (gSTA ≠ 3, e.g. a power cycle); "
                           "it is not re-activated while it may hold the part: take the part "
                           "out of the fingers, then restart 'cowlift gripper-bridge'",
    FAULT_NO_ANSWER: "the gripper does not answer on its serial line",
    FAULT_MOTION_TIMEOUT: "the fingers did not stop within hardware.gripper.motion_timeout_s",
}


def opening_to_counts(opening_mm: float, stroke_mm: float, open_counts: int = 0) -> int:
    """rPR of an opening: ``round(255 − (255 − p_open) · w / stroke)``, clipped to 0–255;
    0 for ``w ≥ stroke`` (fully open)."""
    if not math.isfinite(opening_mm):
        raise ValueError(f"opening {opening_mm!r} mm is not finite")
    if opening_mm >= stroke_mm:
        return 0
    span = 255.0 - open_counts
    return int(min(max(round(255.0 - span * opening_mm / stroke_mm), 0), 255))


def counts_to_opening(counts: int, stroke_mm: float, open_counts: int = 0) -> float:
    """The opening (mm) of a position in counts, ``stroke · (255 − c) / (255 − p_open)``:
    ``stroke_mm`` at the open stop ``p_open`` (module docstring), 0 at 255."""
    return stroke_mm * (255.0 - counts) / (255.0 - open_counts)


def force_to_counts(force_N: float) -> int:
    """rFR of a grip force (N), over :data:`FORCE_RANGE_N`, clipped to 0–255."""
    lo, hi = FORCE_RANGE_N
    return int(min(max(round(255.0 * (force_N - lo) / (hi - lo)), 0), 255))


def counts_to_force(counts: int) -> float:
    """The grip force (N) of rFR."""
    lo, hi = FORCE_RANGE_N
    return lo + (hi - lo) * counts / 255.0


def encode_command(utime: int, opening_mm: float, force_N: float = 0.0
                   ) -> lcmt_schunk_wsg_command:
    msg = lcmt_schunk_wsg_command()
    msg.utime = int(utime)
    msg.target_position_mm = float(opening_mm)
    msg.force = float(force_N)
    return msg


def encode_status(utime: int, opening_mm: float, speed_mm_s: float, force_N: float
                  ) -> lcmt_schunk_wsg_status:
    msg = lcmt_schunk_wsg_status()
    msg.utime = int(utime)
    msg.actual_position_mm = float(opening_mm)
    msg.actual_speed_mm_per_s = float(speed_mm_s)
    msg.actual_force = float(force_N)
    return msg


@dataclass(frozen=True)
class GripperState:
    """A decoded status message."""

    utime: int
    opening_mm: float
    speed_mm_s: float
    force_N: float

    @property
    def faulted(self) -> bool:
        return not math.isfinite(self.opening_mm)

    @property
    def stopped(self) -> bool:
        return self.speed_mm_s == 0.0

    @property
    def object_held(self) -> bool:
        return self.stopped and self.force_N > 0.0 and not self.faulted

    @property
    def fault_code(self) -> int:
        """The cause code of a fault status (:data:`FAULT_CAUSES`); 0 if none is given."""
        if not self.faulted or not self.force_N < 0.0:
            return 0
        return round(-self.force_N)


def fault_status_force(code: int) -> float:
    """``actual_force`` of a fault status with cause ``code``."""
    return -float(code)


def fault_cause(code: int) -> str:
    """The text of a cause code: ``"gripper fault 0x0E (overcurrent)"``, ``"the gripper lost its
    activation ..."``; a fault without a cause names the bridge's log."""
    if code >= GRIPPER_FAULT_BASE:
        return f"gripper fault {fault_text(code - GRIPPER_FAULT_BASE)}"
    return FAULT_CAUSES.get(code, "a fault without a cause code: see the bridge's log")


def state_of(msg: lcmt_schunk_wsg_status) -> GripperState:
    """The :class:`GripperState` of a status message (the simulated station's status port
    carries the message itself)."""
    return GripperState(int(msg.utime), float(msg.actual_position_mm),
                        float(msg.actual_speed_mm_per_s), float(msg.actual_force))


def decode_status(data: bytes) -> GripperState:
    return state_of(lcmt_schunk_wsg_status.decode(data))


def grasp_done(state: GripperState) -> bool:
    """A close request is answered: the fingers stopped on an object, or closed on nothing
    (within :data:`POSITION_TOLERANCE_MM` of 0)."""
    return state.stopped and (state.object_held or state.opening_mm <= POSITION_TOLERANCE_MM)


def release_done(state: GripperState, stroke_mm: float) -> bool:
    """An open request (to ``stroke_mm``) is answered: the fingers stopped, nothing held, at
    the opening (within :data:`POSITION_TOLERANCE_MM`)."""
    return (state.stopped and not state.object_held
            and state.opening_mm >= stroke_mm - POSITION_TOLERANCE_MM)


class GraspRefused(CowliftError):
    """The grasp at the pick did not report an object: the transport is refused (on hardware
    and in the simulated station alike)."""
