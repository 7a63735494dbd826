"""Grasp and release on the simulated station with the hardware's step logic
(:class:`SimulatedGripperSteps`, moved here from ``execution.py``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.systems.analysis import Simulator

from cowlift_drake.link.gripper_protocol import (
    GripperError,
    encode_command,
    grasp_done,
    release_done,
    state_of,
)
from cowlift_drake.scenario import Scenario
from cowlift_drake.station.simulated import (
    get_gripper,
    get_plant,
)


@dataclass
class SimulatedGripperStep:
    """How a simulated grasp or release ended (as
    :class:`~cowlift_drake.link.gripper.GripperStep` on hardware): the final state,
    whether an object is held, its simulated duration (s) and end time (s, steps' clock)."""

    kind: str
    state: object
    object_detected: bool
    duration_s: float
    at_s: float


class SimulatedGripperSteps:
    """Grasp and release on the simulated station (``station.grasp: constraint``), with the
    hardware's step logic: a request on ``gripper.command`` (opening 0 mm to close, the
    stroke to open; force 0 = the configured one), then the station simulated, the robot
    holding ``q``, until ``gripper.status`` answers it
    (:func:`~cowlift_drake.link.gripper_protocol.grasp_done` /
    :func:`~cowlift_drake.link.gripper_protocol.release_done`, the predicates
    :class:`~cowlift_drake.link.gripper.GripperLink` waits on), within
    ``station.step_timeout_s`` of simulated time, else
    :class:`~cowlift_drake.link.gripper_protocol.GripperError` (also for a fault: a NaN opening).

    The part's constraints follow the status (:mod:`cowlift_drake.station.grasp`): the grasp
    constraint on (and the table's support off) once the status shows the object held, then
    ``station.grasp_settle_s`` of standing still before the carry; at the
    place the fixture's clamps on before the opening, the grasp off as soon as the status
    shows the fingers no longer holding. The steps run on their own context of ``station``
    (the transport loop's station subsystem); :meth:`to_loop` / :meth:`from_loop` copy the
    station's state and parameters (constraint statuses included) into and out of the loop's
    context around the carry."""

    def __init__(self, scenario: Scenario, station, loop_context, q_hold: np.ndarray):
        self.scenario = scenario
        self.station = station
        self.plant = get_plant(station)
        self.gripper = get_gripper(station)
        self.attachment = self.gripper.attachment
        # The station's own context (a subsystem's: look-ups through the station, not the root).
        self.context = station.CreateDefaultContext()
        self.context.SetStateAndParametersFrom(station.GetMyContextFromRoot(loop_context))
        self._carry_start_s = 0.0
        self.hold(q_hold)
        station.GetInputPort("human.handle_spatial_force").FixValue(self.context, np.zeros(6))
        self.simulator = Simulator(station, self.context)
        self.simulator.Initialize()

    def hold(self, q: np.ndarray) -> None:
        """Command the robot to stay at ``q`` (rad)."""
        self.station.GetInputPort("robot.position_commanded").FixValue(
            self.context, np.asarray(q, dtype=float))

    def status(self):
        return state_of(self.station.GetOutputPort("gripper.status").Eval(self.context))

    def _plant_context(self):
        return self.station.GetMutableSubsystemContext(self.plant, self.context)

    def _request(self, kind: str, opening_mm: float, done, on_state=None
                 ) -> SimulatedGripperStep:
        t0 = self.context.get_time()
        self.station.GetInputPort("gripper.command").FixValue(
            self.context, encode_command(round(t0 * 1e6), opening_mm, 0.0))
        period = self.gripper.period_s
        timeout = self.scenario.station.step_timeout_s
        while True:
            self.simulator.AdvanceTo(self.context.get_time() + period)
            state = self.status()
            if state.faulted:
                raise GripperError(f"{kind}: the simulated gripper reports a fault (NaN "
                                   "opening on gripper.status)")
            if on_state is not None:
                on_state(state)
            if done(state):
                t = self.context.get_time()
                return SimulatedGripperStep(kind, state, state.object_held, t - t0, t)
            if self.context.get_time() - t0 > timeout:
                raise GripperError(
                    f"{kind}: the simulated gripper did not answer within "
                    f"station.step_timeout_s = {timeout:g} s (opening {state.opening_mm:.1f} "
                    f"mm, speed {state.speed_mm_s:g} mm/s)")

    def grasp(self) -> SimulatedGripperStep:
        """Close; on an object, the grasp constraint takes the part from the table."""
        step = self._request("grasp", 0.0, grasp_done)
        if step.object_detected:
            self.attachment.set_held(self.plant, self._plant_context(), grasp=True)
            settle = self.scenario.station.grasp_settle_s
            if settle > 0.0:   # the arm takes the part's weight before the carry
                self.simulator.AdvanceTo(self.context.get_time() + settle)
                step.duration_s += settle
                step.at_s = self.context.get_time()
        return step

    def release(self) -> SimulatedGripperStep:
        """Clamp the part in the fixture (if it is held), then open fully."""
        plant_context = self._plant_context()
        grasped = self.attachment.grasped(self.plant, plant_context)
        if grasped:
            self.attachment.set_held(self.plant, plant_context, grasp=True, clamp=True)

        def follow(state) -> None:
            if grasped and not state.object_held:   # the fingers let go
                self.attachment.set_held(self.plant, plant_context, grasp=False, clamp=True)

        stroke = self.gripper.stroke_mm
        return self._request("release", stroke, lambda st: release_done(st, stroke), follow)

    def to_loop(self, loop_context) -> None:
        """Continue the carry from the steps' station state (the loop's time stays its own)."""
        self.station.GetMyMutableContextFromRoot(loop_context).SetStateAndParametersFrom(
            self.context)
        self._carry_start_s = self.context.get_time()

    def from_loop(self, loop_context) -> None:
        """Continue the steps from the station state the carry ended in (the steps' clock
        advanced by the carry's duration)."""
        self.context.SetStateAndParametersFrom(self.station.GetMyContextFromRoot(loop_context))
        self.context.SetTime(self._carry_start_s + loop_context.get_time())
        self.simulator.Initialize()
