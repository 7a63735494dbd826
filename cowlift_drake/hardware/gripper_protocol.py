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
  ``rPR = round(255 · (1 − w / stroke_mm))`` and a force to ``rFR = round(255 · (F − 10) / 115)``
  (its 10–125 N range), both clipped to 0–255.
- status (every ``hardware.gripper.status_period_s``): ``utime`` (µs, bridge clock, strictly
  increasing), ``actual_position_mm`` (the opening from gPO; **NaN while the gripper is faulted
  or not activated**), ``actual_speed_mm_per_s`` (0 when the fingers are stopped, otherwise
  their speed, negative when closing), ``actual_force`` (N: the grip force request when the
  fingers stopped on an object, gOBJ = 1 or 2, so **> 0 means an object is held**; 0 otherwise).

A grasp is *done* when a status shows the fingers stopped (speed 0) either on an object
(force > 0) or at the request (no object); a release when they stopped at or beyond the
requested opening. The result is a state, not an event, so a status older than the request
cannot be mistaken for its answer unless it already shows the requested outcome.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from drake import lcmt_schunk_wsg_command, lcmt_schunk_wsg_status

from cowlift_drake.errors import CowliftError

#: The 2F-140's grip force range (N) that rFR 0…255 spans.
FORCE_RANGE_N = (10.0, 125.0)
#: Position tolerance (mm) of "at the request".
POSITION_TOLERANCE_MM = 2.0


def opening_to_counts(opening_mm: float, stroke_mm: float) -> int:
    """rPR of an opening: ``round(255 · (1 − w / stroke))``, clipped to 0–255."""
    if not math.isfinite(opening_mm):
        raise ValueError(f"opening {opening_mm!r} mm is not finite")
    return int(min(max(round(255.0 * (1.0 - opening_mm / stroke_mm)), 0), 255))


def counts_to_opening(counts: int, stroke_mm: float) -> float:
    """The opening (mm) of a position in counts."""
    return stroke_mm * (1.0 - counts / 255.0)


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
