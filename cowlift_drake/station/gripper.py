"""The simulated station's Robotiq 2F-140: finger travel on a request, object detection on the
part's grasp width; the same messages as the gripper bridge's LCM channels.

:class:`SimulatedGripper2F140` speaks the message types and field meanings of
:mod:`cowlift_drake.link.gripper_protocol` (Drake's ``lcmt_schunk_wsg_command`` /
``lcmt_schunk_wsg_status``; openings in mm, 0 = closed, ``stroke_mm`` = fully open), so the
controller's step logic (:func:`~cowlift_drake.link.gripper_protocol.grasp_done`,
:func:`~cowlift_drake.link.gripper_protocol.release_done`) reads both the same way.

Model, every period Δt (``hardware.gripper.status_period_s``, 20 ms), with the opening w (mm),
the request r = clip(command.target_position_mm, 0, S) (S = ``stroke_mm``, 140 mm), the finger
speed v = 30 + 220 · speed/255 mm/s (``hardware.gripper.speed`` in counts, the 2F-140's
30–250 mm/s range, as the bridge reports it) and the part's grasp width W
(``station.part_grasp_width_mm``; 0 = no part)::

    closing (r < w):   w ← max(w − v Δt, r), and if W > 0 and w − v Δt ≤ W < w:  w ← W, held
    opening (r > w):   w ← min(w + v Δt, r), not held
    status:            position w; speed −v closing, +v opening, 0 once stopped;
                       force F (N) while held and stopped, 0 otherwise; NaN position if faulted

with F = the command's ``force`` (N) if > 0, else ``hardware.gripper.force`` (counts, 10–125 N).
A held grasp keeps the fingers at W (a request below W does not move them). A command with a
non-finite opening is ignored (as the bridge does). ``faulted=True`` models a gripper that
failed its activation: every status has a NaN opening and the fingers never move.
``initial_held``: the fingers start closed on the part (W, held, the default force), else
fully open.
"""

from __future__ import annotations

import math

from drake import lcmt_schunk_wsg_command, lcmt_schunk_wsg_status
from pydrake.common.value import Value
from pydrake.systems.framework import LeafSystem

from cowlift_drake.link.gripper_protocol import counts_to_force, encode_status

#: The 2F-140's finger speed range (mm/s) that rSP 0…255 spans (REFERENCE §7).
SPEED_RANGE_MM_S = (30.0, 250.0)


def speed_counts_to_mm_s(counts: int) -> float:
    """The finger speed (mm/s) of rSP: ``30 + 220 · rSP/255``."""
    lo, hi = SPEED_RANGE_MM_S
    return lo + (hi - lo) * counts / 255.0


class SimulatedGripper2F140(LeafSystem):
    """A simulated 2F-140: the model of the module docstring.

    .. pydrake_system::

        name: SimulatedGripper2F140
        input_ports:
        - command
        output_ports:
        - status

    Ports: input ``command`` (abstract ``lcmt_schunk_wsg_command``; unconnected or without a
    value: no request, the fingers stay), output ``status`` (abstract
    ``lcmt_schunk_wsg_status``, from the state: one period of delay, as a polled status).
    State (discrete, 4): opening (mm), signed speed (mm/s), held (0/1), grip force (N).
    """

    def __init__(self, *, stroke_mm: float = 140.0, speed_counts: int = 128,
                 force_counts: int = 128, part_width_mm: float = 40.0,
                 period_s: float = 0.02, initial_held: bool = False,
                 faulted: bool = False):
        super().__init__()
        if not (stroke_mm > 0 and period_s > 0 and 0 <= part_width_mm < stroke_mm):
            raise ValueError(f"SimulatedGripper2F140: need stroke_mm > 0, period_s > 0 and "
                             f"0 ≤ part_width_mm < stroke_mm (got {stroke_mm}, {period_s}, "
                             f"{part_width_mm})")
        self.stroke_mm = float(stroke_mm)
        self.speed_mm_s = speed_counts_to_mm_s(speed_counts)
        self.default_force_N = counts_to_force(force_counts)
        self.part_width_mm = float(part_width_mm)
        self.period_s = float(period_s)
        self.faulted = bool(faulted)
        held = initial_held and self.part_width_mm > 0.0
        x0 = ([self.part_width_mm, 0.0, 1.0, self.default_force_N] if held
              else [self.stroke_mm, 0.0, 0.0, 0.0])
        self._command = self.DeclareAbstractInputPort("command", Value(lcmt_schunk_wsg_command()))
        self._state = self.DeclareDiscreteState(x0)
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self._update)
        self.DeclareAbstractOutputPort("status", lambda: Value(lcmt_schunk_wsg_status()),
                                       self._status, {self.xd_ticket()})

    def set_opening(self, context, opening_mm: float, *, held: bool = False,
                    force_N: float = 0.0) -> None:
        """Set the fingers at rest at ``opening_mm`` (``held``: closed on the part)."""
        context.SetDiscreteState([float(opening_mm), 0.0, 1.0 if held else 0.0,
                                  float(force_N) if held else 0.0])

    def _update(self, context, discrete_state) -> None:
        w, _, held, force = context.get_discrete_state_vector().CopyToVector()
        if self.faulted or not self._command.HasValue(context):
            discrete_state.set_value([w, 0.0, held, force])
            return
        cmd = self._command.Eval(context)
        target = cmd.target_position_mm
        if not math.isfinite(target):
            discrete_state.set_value([w, 0.0, held, force])
            return
        r = min(max(float(target), 0.0), self.stroke_mm)
        step = self.speed_mm_s * self.period_s
        width = self.part_width_mm
        if r < w - 1e-9 and not (held and w <= width + 1e-9):
            nxt = max(w - step, r)
            if width > 0.0 and nxt <= width < w:
                grip = float(cmd.force) if cmd.force > 0.0 else self.default_force_N
                discrete_state.set_value([width, -self.speed_mm_s, 1.0, grip])
            else:
                discrete_state.set_value([nxt, -self.speed_mm_s if nxt > r else 0.0, 0.0, 0.0])
        elif r > w + 1e-9:
            nxt = min(w + step, r)
            discrete_state.set_value([nxt, self.speed_mm_s if nxt < r else 0.0, 0.0, 0.0])
        else:
            # At the request, or held on the part: stopped. The status shows the move's last
            # period (speed ≠ 0) once, then the fingers at rest.
            discrete_state.set_value([w, 0.0, held, force])

    def _status(self, context, output) -> None:
        w, speed, held, force = context.get_discrete_state_vector().CopyToVector()
        utime = round(context.get_time() * 1e6)
        if self.faulted:
            output.set_value(encode_status(utime, math.nan, 0.0, 0.0))
            return
        stopped = speed == 0.0
        output.set_value(encode_status(utime, w, speed,
                                       force if (held > 0.5 and stopped) else 0.0))
